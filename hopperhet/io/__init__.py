"""Input and output: the H5MD run file (:mod:`.h5md`), the provenance it records (:mod:`.provenance`) and the
JSON-safe form of results (:mod:`.jsonable`)."""
from hopperhet.io.h5md import CheckpointError, FileError, TrajectoryFile, is_h5md, open_hdf5
from hopperhet.io.provenance import collect_provenance, finish_provenance

__all__ = ["CheckpointError", "FileError", "TrajectoryFile", "is_h5md", "open_hdf5", "collect_provenance", "finish_provenance"]
