"""The analysis results file on disk: written and read whole as a tree of plain values
(:mod:`hopperhet.io.hdf5`); its schema and the mapping to
:class:`hopperhet.analysis.results.AnalysisResult` are in :mod:`hopperhet.analysis.results`."""
from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from hopperhet.io.hdf5 import FileError, open_hdf5, read_tree, write_tree

#: The root attribute that marks an analysis results file.
RESULTS_MARK = "summary_json"
#: The layout version of the results files this hopperhet writes, and the newest it reads (the
#: root attribute ``format_version``; a file without one is format 1).
RESULTS_FORMAT = 1


def write_results_file(path, datasets: Mapping[str, Any], attrs: Mapping[str, Mapping[str, Any]]) -> None:
    """Write a results file at ``path`` (overwriting); ``attrs[""]`` must hold :data:`RESULTS_MARK`."""
    if RESULTS_MARK not in attrs.get("", {}):
        raise ValueError(f"a results file needs the root attribute {RESULTS_MARK!r}")
    root = {**attrs[""], "format_version": np.int32(RESULTS_FORMAT)}
    write_tree(path, datasets, {**attrs, "": root})


def read_results_file(path) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
    """The tree (datasets, attrs) of the results file ``path``; :class:`FileError`, one line,
    for a file that is not one (checked before anything is read, so a run file costs nothing)."""
    with open_hdf5(path, what="a hopperhet analysis results file") as f:
        if RESULTS_MARK not in f.attrs:
            kind = "a run file: analyse it first" if "h5md" in f else f"no {RESULTS_MARK} attribute"
            raise FileError(f"{os.fspath(path)}: not a hopperhet analysis results file ({kind})")
        found = f.attrs.get("format_version")
        if found is not None and int(found) > RESULTS_FORMAT:
            import hopperhet

            raise FileError(f"{os.fspath(path)}: a hopperhet analysis results file of format {int(found)}, newer "
                            f"than hopperhet {hopperhet.__version__} reads (formats up to {RESULTS_FORMAT}): upgrade "
                            "hopperhet to read it")
        return read_tree(f)
