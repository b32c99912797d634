"""Input and output, the only code that touches HDF5: the run file, written by
:class:`~.h5md.TrajectoryFile` (:mod:`.h5md`) and read by :class:`~.runfile.RunFile`
(:mod:`.runfile`), the provenance it records (:mod:`.provenance`), the analysis results file
(:mod:`.results`), small HDF5 files as plain values and one-line open errors (:mod:`.hdf5`),
and the JSON-safe form of results (:mod:`.jsonable`)."""
from hopperhet.io.h5md import TrajectoryFile, is_h5md, peek_time
from hopperhet.io.hdf5 import FileError, open_hdf5, read_tree, write_tree
from hopperhet.io.provenance import collect_provenance, finish_provenance
from hopperhet.io.results import read_results_file, write_results_file
from hopperhet.io.runfile import CheckpointError, RunFile

__all__ = ["CheckpointError", "FileError", "RunFile", "TrajectoryFile", "is_h5md", "open_hdf5", "peek_time",
           "read_results_file", "read_tree", "write_results_file", "write_tree", "collect_provenance",
           "finish_provenance"]
