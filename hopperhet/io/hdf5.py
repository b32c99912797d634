"""Plain HDF5: opening a file with one-line errors (:func:`open_hdf5`), and a small file
written or read whole as plain values (:func:`write_tree`, :func:`read_tree`), as the
analysis results file (:mod:`hopperhet.io.results`) and the synthetic trajectories of
:mod:`hopperhet.analysis.synthetic` are.

A tree is two dicts: ``datasets`` maps a dataset's path ("grid/r", no leading slash) to its
value, and ``attrs`` maps a group's path ("" for the root) to its attributes, one entry for
every group, also one without attributes.
"""
from __future__ import annotations

import os
import re
from collections.abc import Mapping
from typing import Any

import h5py
import numpy as np


class FileError(ValueError):
    """A file cannot be read as what it should be; the message is one line naming the file."""


_TRUNCATED = re.compile(r"truncated file: eof = (\d+).*stored_eof = (\d+)")


def open_hdf5(path, mode: str = "r", *, what: str = "an HDF5 file") -> h5py.File:
    """``h5py.File(path, mode)``, with every failure to open an existing file as one
    :class:`FileError` line: missing, not HDF5, truncated (how many of its bytes are there),
    locked or otherwise unreadable.  ``what`` names the expected kind, with its article."""
    path = os.fspath(path)
    if mode in ("r", "r+") and not os.path.exists(path):
        raise FileError(f"{path}: no such file")
    if mode in ("r", "r+") and os.path.isdir(path):
        raise FileError(f"{path}: a directory, not {what}")
    try:
        return h5py.File(path, mode)
    except OSError as exc:
        text = str(exc)
        cut = _TRUNCATED.search(text)
        if cut:
            have, want = int(cut.group(1)), int(cut.group(2))
            raise FileError(f"{path}: truncated HDF5 file ({have:,} of its {want:,} bytes; an interrupted copy or "
                            f"download?)") from None
        if "signature not found" in text:
            raise FileError(f"{path}: not an HDF5 file (so not {what})") from None
        if "lock" in text.lower():
            raise FileError(f"{path}: locked by another process (is a run still writing it?)") from None
        raise FileError(f"{path}: cannot be opened as {what} ({text.splitlines()[0] if text else exc!r})") from None


def write_tree(path, datasets: Mapping[str, Any], attrs: Mapping[str, Mapping[str, Any]]) -> None:
    """Write the tree (``datasets``, ``attrs``; see the module docstring) as a new HDF5 file at
    ``path``, replacing one there.  Values are stored as h5py stores them (a str attribute as
    a variable-length string, a bool as HDF5's boolean enum, a list as an array); groups are
    made as their paths need them."""
    with h5py.File(path, "w") as f:
        for where, values in attrs.items():
            group = f.require_group(where) if where else f
            for name, value in values.items():
                group.attrs[name] = value
        for where, value in datasets.items():
            f[where] = value


def read_tree(h5: h5py.Group) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
    """The tree of the open file ``h5`` (see the module docstring): every dataset read whole as
    an array, every attribute as h5py returns it (str, numpy scalar or array)."""
    datasets: dict[str, np.ndarray] = {}
    attrs: dict[str, dict[str, Any]] = {"": dict(h5.attrs.items())}

    def visit(name: str, obj) -> None:
        if isinstance(obj, h5py.Dataset):
            datasets[name] = np.asarray(obj[()])
        else:
            attrs[name] = dict(obj.attrs.items())
    h5.visititems(visit)
    return datasets, attrs
