"""Input and output: the H5MD run file (:mod:`.h5md`), the provenance it records (:mod:`.provenance`) and the
JSON-safe form of results (:mod:`.jsonable`)."""
from hopperhet.io.h5md import CheckpointError, TrajectoryFile, is_h5md
from hopperhet.io.provenance import collect_provenance, finish_provenance

__all__ = ["CheckpointError", "TrajectoryFile", "is_h5md", "collect_provenance", "finish_provenance"]
