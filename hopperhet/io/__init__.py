"""Input and output: the H5MD run file (:mod:`.h5md`) and the provenance it records (:mod:`.provenance`)."""
from hopperhet.io.h5md import CheckpointError, TrajectoryFile, is_h5md
from hopperhet.io.provenance import collect_provenance, finish_provenance

__all__ = ["CheckpointError", "TrajectoryFile", "is_h5md", "collect_provenance", "finish_provenance"]
