"""The run file: an H5MD 1.1 trajectory of the disks, its observables, parameters and checkpoints.

This module writes it (:class:`TrajectoryFile`); :class:`hopperhet.io.runfile.RunFile` reads
it back.  Layout (read as-is by the analysis code)::

    /h5md                      attrs version = [1, 1]; groups author (attr name), creator (attrs name, version)
    /particles/disks/box       attrs dimension = 2, boundary = ["none", "none"]; datasets edges [2], lo [2], hi [2]
    /particles/disks/position  step [F] i64, time [F] f64, value [F, N, 2] f64   (unit d_s; time unit t_g)
    /particles/disks/velocity  step [F] i64, time [F] f64, value [F, N, 2] f64   (unit "d_s t_g-1")
    /particles/disks/species   [N] i32;  diameter [N] f64 (d_s);  mass [N] f64 (m_s)
    /observables/disks/<name>  step [F], time [F], value [F, N]        (per-disk observables)
    /observables/<name>        step [F], time [F], value [F] or [F, k] (scene observables)
    /parameters                attrs config_toml, provenance_json (str); datasets added by the caller
    /parameters/config         the configuration once more, key by key: attrs of one group per section
    /parameters/units          attrs d_s, m_s, t_g: what each unit symbol means
    /checkpoint                hopperhet-private restart slots a and b; attr current names the valid one

Self-description.  Every ``value`` and ``time`` dataset, and the fixed diameter, mass and box
datasets, carry an H5MD ``unit`` attribute (space-separated symbols with integer powers, as
in H5MD's units module: ``d_s`` the small-disk diameter, ``m_s`` its mass, ``t_g`` =
sqrt(d_s / g)); a dimensionless or counting value has none.  A ``value`` whose rows are named
quantities (the energy terms, the event counters) has a ``columns`` attribute listing them.
A disk that is not in the hopper (waiting for re-insertion: ``/observables/disks/present``
is 0) has NaN position and velocity, as the ``absent`` attribute of /particles/disks says; so
two identical files compare equal with ``np.array_equal(a, b, equal_nan=True)``.

Crash safety.  The file uses the default (earliest) HDF5 file format and is flushed after every
frame, so a process killed between frames leaves a file that any HDF5 reader opens, holding
every frame written before the kill, and that :meth:`TrajectoryFile.open_append` reopens.
Rows are written before the metadata that makes them visible, and frame datasets left at
unequal lengths are cut to the shortest on reopening.  SWMR mode and ``libver="latest"`` are
avoided on purpose: a killed writer leaves their file-consistency flags set, and HDF5 then
refuses to open the file, for reading or writing, until ``h5clear`` has been run on it.
Checkpoints use two slots written alternately in place (see :meth:`TrajectoryFile.write_checkpoint`).
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
from h5py import h5s

import hopperhet
from hopperhet.io.hdf5 import FileError, open_hdf5  # noqa: F401  (also imported from here)
from hopperhet.io.runfile import (CHECKPOINT, DISKS, N_FRAMES_ATTR, OBSERVABLES, PARAMETERS, RUN_FORMAT, SLOTS,  # noqa: F401
                                  CheckpointError, RunFile, _current_slot, check_run_format, peek_time)

H5MD_VERSION = (1, 1)
#: Target size of one value chunk in bytes (the frame axis is chunked to reach it).
CHUNK_BYTES = 64 * 1024
#: Most frames in one value chunk.
MAX_CHUNK_FRAMES = 1024
#: Frames in one chunk of a step or time dataset.
TIME_CHUNK = 1024

_DISKS = f"/particles/{DISKS}"
_DISK_OBS = f"{OBSERVABLES}/{DISKS}"
_CONFIG = "config"  # /parameters/config
_RESERVED_PARAMETERS = (_CONFIG, "units")  # groups of /parameters, not names for parameter datasets
#: The unit symbols of the ``unit`` attributes (written to /parameters/units).
UNIT_SYMBOLS = {"d_s": "diameter of the small disks", "m_s": "mass of the small disks",
                "t_g": "sqrt(d_s / g), g the gravitational acceleration"}
TIME_UNIT = "t_g"
#: The ``absent`` attribute of /particles/disks: how a disk outside the hopper is stored.
ABSENT_DISKS = ("NaN: a disk that is not in the hopper (waiting for re-insertion; /observables/disks/present = 0) "
                "has NaN position and velocity in that frame")

def is_h5md(path) -> bool:
    """True if ``path`` is an HDF5 file with an ``/h5md`` group carrying a ``version`` attribute."""
    try:
        if not h5py.is_hdf5(path):
            return False
        with h5py.File(path, "r") as h5:
            return "h5md" in h5 and "version" in h5["h5md"].attrs
    except OSError:
        return False


def _fixed_bytes(*texts: str) -> np.ndarray:
    """Fixed-length byte strings, as H5MD asks for its string attributes."""
    return np.array([t.encode("utf-8") for t in texts], dtype=np.bytes_)


def _value_chunks(frame_shape: tuple[int, ...], dtype: np.dtype) -> tuple[int, ...]:
    """Chunk shape (frames, *frame_shape) with about CHUNK_BYTES per chunk, at least one frame."""
    frame_bytes = max(1, math.prod(frame_shape) * dtype.itemsize)
    frames = max(1, min(MAX_CHUNK_FRAMES, CHUNK_BYTES // frame_bytes))
    return (frames,) + frame_shape


def _check_name(name: str, what: str) -> None:
    if not isinstance(name, str) or not name or "/" in name or name in (".", ".."):
        raise ValueError(f"{what} name {name!r} is not allowed: expected a non-empty name without '/'")


def _numeric_dtype(dtype, what: str) -> np.dtype:
    dtype = np.dtype(dtype)
    if dtype.kind not in "biuf":
        raise ValueError(f"{what} has dtype {dtype}; expected a bool, integer or float dtype")
    return dtype


def _as_row(array, dtype: np.dtype, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``array`` as a C-contiguous [1, *shape] array of ``dtype``; ValueError if it does not fit.

    Casting follows numpy's ``same_kind`` rule (no float -> int); an integer array cast to a
    narrower integer type must hold values that the narrower type represents.
    """
    array = np.asarray(array)
    if array.shape != shape:
        raise ValueError(f"{what} has shape {array.shape}; expected {shape}")
    if not np.can_cast(array.dtype, dtype, casting="same_kind"):
        raise ValueError(f"{what} has dtype {array.dtype}, which does not cast to {dtype}")
    if dtype.kind in "iu" and array.dtype.kind in "iu" and array.size and not np.can_cast(array.dtype, dtype):
        info = np.iinfo(dtype)
        if array.min() < info.min or array.max() > info.max:
            raise ValueError(f"{what} holds values outside the range of {dtype}")
    return np.ascontiguousarray(array, dtype=dtype).reshape((1,) + shape)


class _Column:
    """One resizable dataset [F, *row_shape], appended a row at a time.

    Without filters (the default) a row is written with ``write_direct_chunk``: the last chunk
    is kept in memory and written whole, which skips HDF5's chunk cache and selection machinery
    (about three times faster for small rows).  Rows already in that chunk are rewritten with
    the same bytes, so a torn write cannot change a frame written before.
    """

    def __init__(self, dataset: h5py.Dataset):
        self.dataset = dataset
        self.row_shape = dataset.shape[1:]
        self._direct = dataset.id.get_create_plist().get_nfilters() == 0
        self._origin = (0,) * len(self.row_shape)
        self._chunk = np.zeros(dataset.chunks, dtype=dataset.dtype)
        self._row_space = h5s.create_simple((1,) + self.row_shape)
        self._load_last_chunk()

    def __len__(self) -> int:
        return self.dataset.id.shape[0]

    def append(self, index: int, row: np.ndarray) -> None:
        """Grow the dataset to index + 1 rows and write ``row`` [1, *row_shape] as row ``index``."""
        dsid = self.dataset.id
        dsid.set_extent((index + 1,) + self.row_shape)
        if self._direct:
            offset = index % self._chunk.shape[0]
            if offset == 0:
                self._chunk.fill(0)
            self._chunk[offset] = row[0]
            dsid.write_direct_chunk((index - offset,) + self._origin, self._chunk)
        else:
            file_space = dsid.get_space()
            file_space.select_hyperslab((index,) + self._origin, row.shape)
            dsid.write(self._row_space, file_space, row)

    def resize(self, n_rows: int) -> None:
        self.dataset.resize(n_rows, axis=0)
        self._load_last_chunk()

    def _load_last_chunk(self) -> None:
        """Copy the rows of the last, partly filled chunk into memory (zeros after them)."""
        n_rows = len(self)
        start = n_rows - n_rows % self._chunk.shape[0]
        self._chunk.fill(0)
        if n_rows > start:
            self._chunk[:n_rows - start] = self.dataset[start:n_rows]


class _Series:
    """One time-dependent H5MD element: step [F] i64, time [F] f64 and value [F, *frame_shape]."""

    def __init__(self, group: h5py.Group):
        self.path = group.name
        self.columns = tuple(_Column(group[key]) for key in ("step", "time", "value"))
        self.frame_shape = group["value"].shape[1:]
        self.dtype = group["value"].dtype

    @classmethod
    def create(cls, parent: h5py.Group, name: str, dtype: np.dtype, frame_shape: tuple, gzip,
               unit: str | None = None, columns: tuple[str, ...] | None = None) -> "_Series":
        group = parent.create_group(name)
        for key, kind in (("step", "i8"), ("time", "f8")):
            group.create_dataset(key, shape=(0,), maxshape=(None,), dtype=kind, chunks=(TIME_CHUNK,))
        group["time"].attrs["unit"] = TIME_UNIT
        compression = {} if gzip is None else {"compression": "gzip", "compression_opts": gzip}
        value = group.create_dataset("value", shape=(0,) + frame_shape, maxshape=(None,) + frame_shape,
                                     dtype=dtype, chunks=_value_chunks(frame_shape, dtype), **compression)
        if unit is not None:
            value.attrs["unit"] = unit
        if columns is not None:
            value.attrs["columns"] = list(columns)
        return cls(group)

    def lengths(self) -> list[int]:
        return [len(c) for c in self.columns]

    def append(self, index: int, step: np.ndarray, time: np.ndarray, value: np.ndarray) -> None:
        """Write frame ``index``: step and time [1] arrays, value [1, *frame_shape] of self.dtype."""
        for column, row in zip(self.columns, (step, time, value)):
            column.append(index, row)

    def resize(self, n_frames: int) -> None:
        for column in self.columns:
            column.resize(n_frames)


class TrajectoryFile(RunFile):
    """An open hopperhet run file (H5MD 1.1), for writing.  Make one with :meth:`create` or
    :meth:`open_append`.  It reads what it holds as a :class:`~hopperhet.io.runfile.RunFile`.

    Positions are in d_s, velocities in d_s / sqrt(d_s / g), times in sqrt(d_s / g).
    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, h5: h5py.File):
        """Wrap an open h5py file that already has the run-file layout (internal)."""
        super().__init__(h5, DISKS)
        self._n_disks = int(h5[_DISKS]["species"].shape[0])
        self._position = _Series(h5[_DISKS]["position"])
        self._velocity = _Series(h5[_DISKS]["velocity"])
        self._disk_obs = {k: _Series(g) for k, g in h5[_DISK_OBS].items()}
        self._scene_obs = {k: _Series(g) for k, g in h5[OBSERVABLES].items() if k != "disks"}
        self._n_frames = min(min(s.lengths()) for s in self._series())
        self._parameter_series: dict[str, h5py.Dataset] = {}  # checked by write_parameter_series

    # ----------------------------------------------------------------- opening
    @classmethod
    def create(cls, path, *, species, diameter, mass, box_lo, box_hi, config_toml: str, provenance: dict,
               disk_observables: Mapping[str, object], scene_observables: Mapping[str, tuple] = {},
               units: Mapping[str, str] = {}, columns: Mapping[str, tuple[str, ...]] = {},
               overwrite: bool = False, author: str = "hopperhet user", gzip: int | None = None,
               ) -> "TrajectoryFile":
        """Create a run file at ``path`` with no frames.

        species [N] int, diameter [N] f64 (d_s), mass [N] f64 (m_s); box_lo, box_hi [2] (d_s).
        disk_observables maps a name to the dtype of its [F, N] value; scene_observables maps a
        name to (dtype, shape) of its per-frame value (shape () gives [F], (k,) gives [F, k]).
        provenance is a JSON-serialisable dict.  gzip is None (no compression) or a level 0-9.
        units maps an observable's name to the H5MD unit of its value (see the module
        docstring; none for a dimensionless one); columns maps a scene observable of shape
        (k,) to the k names of its columns.

        An existing ``path`` is refused with FileExistsError, untouched, unless ``overwrite``.
        """
        layout = _Layout.build(species=species, diameter=diameter, mass=mass, box_lo=box_lo, box_hi=box_hi,
                               disk_observables=disk_observables, scene_observables=scene_observables,
                               units=units, columns=columns, config_toml=config_toml, provenance=provenance,
                               author=author, gzip=gzip)
        path = Path(path)
        refusal = f"{path} already exists; pass --overwrite to replace it"
        if not overwrite and os.path.lexists(path):
            raise FileExistsError(refusal)
        try:
            h5 = h5py.File(path, "w" if overwrite else "x")
        except FileExistsError as err:  # created by someone else since the check above
            raise FileExistsError(refusal) from err
        try:
            layout.write(h5)
            h5.flush()
            return cls(h5)
        except BaseException:
            h5.close()
            path.unlink(missing_ok=True)  # our own half-made file, never one that was there before
            raise

    @classmethod
    def open_append(cls, path) -> "TrajectoryFile":
        """Reopen an existing run file to add frames (``--resume``, ``--extend``).

        Frame datasets of unequal length (a run killed inside a frame write) are cut to the
        shortest, so every kept frame is complete in every group.
        """
        if not is_h5md(path):
            raise ValueError(f"{path} is not an H5MD run file")
        try:
            h5 = h5py.File(path, "r+")
        except OSError as err:
            raise OSError(f"cannot open {path} for appending (is another run writing it?): {err}") from err
        try:
            check_run_format(h5)
            run = cls(h5)
        except BaseException:
            h5.close()
            raise
        if any(length != run.n_frames for s in run._series() for length in s.lengths()):
            run.truncate_frames(run.n_frames)
        return run

    # ----------------------------------------------------------------- frames
    @property
    def n_frames(self) -> int:
        """Number of complete frames: the shortest length over all frame datasets."""
        return self._n_frames

    @property
    def disk_observables(self) -> dict[str, np.dtype]:
        """Per-disk observable names and their dtypes."""
        return {k: s.dtype for k, s in self._disk_obs.items()}

    @property
    def scene_observables(self) -> dict[str, tuple[np.dtype, tuple]]:
        """Scene observable names and their (dtype, per-frame shape)."""
        return {k: (s.dtype, s.frame_shape) for k, s in self._scene_obs.items()}

    def append_frame(self, step: int, time: float, position, velocity,
                     disk_observables: Mapping[str, np.ndarray], scene_observables: Mapping[str, np.ndarray] = {},
                     ) -> None:
        """Append one frame to every time-dependent group, then flush the file.

        position, velocity [N, 2] (cast to f64); disk_observables[name] [N] and
        scene_observables[name] of the shape declared at create.  Every declared observable
        must be given.  Raises ValueError, writing nothing, if any input does not fit.
        """
        self._require_open()
        rows = self._frame_rows(step, time, position, velocity, disk_observables, scene_observables)
        index = self._n_frames
        step_row, time_row = rows.pop("step"), rows.pop("time")
        for series, row in rows.values():
            series.append(index, step_row, time_row, row)
        self._h5.flush()
        self._n_frames = index + 1

    def _frame_rows(self, step, time, position, velocity, disk_observables, scene_observables) -> dict:
        """Validate one frame's inputs; return {"step": [1] i64, "time": [1] f64, key: (series, row)}."""
        if isinstance(step, (bool, np.bool_)) or not isinstance(step, (int, np.integer)) \
                or not -2**63 <= step < 2**63:
            raise ValueError(f"step = {step!r} is not allowed: expected a 64-bit integer")
        if isinstance(time, (bool, np.bool_)) or not isinstance(time, (int, float, np.integer, np.floating)) \
                or not math.isfinite(time):
            raise ValueError(f"time = {time!r} is not allowed: expected a finite number")
        n = (self._n_disks,)
        rows = {"step": np.array([step], dtype=np.int64), "time": np.array([time], dtype=np.float64),
                "position": (self._position, _as_row(position, self._position.dtype, n + (2,), "position")),
                "velocity": (self._velocity, _as_row(velocity, self._velocity.dtype, n + (2,), "velocity"))}
        for kind, declared, given in (("disk", self._disk_obs, disk_observables),
                                      ("scene", self._scene_obs, scene_observables)):
            if set(given) != set(declared):
                raise ValueError(f"{kind} observables {sorted(given)} given; expected exactly {sorted(declared)}")
            for name, series in declared.items():
                rows[f"{kind}:{name}"] = (series, _as_row(given[name], series.dtype, series.frame_shape,
                                                          f"{kind} observable {name!r}"))
        return rows

    def truncate_frames(self, n_frames: int) -> None:
        """Cut every frame dataset to its first ``n_frames`` frames (0 <= n_frames <= self.n_frames)."""
        self._require_open()
        if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) \
                or not 0 <= n_frames <= self._n_frames:
            raise ValueError(f"n_frames = {n_frames!r} is not allowed: expected an integer in [0, {self._n_frames}]")
        for series in self._series():
            series.resize(int(n_frames))
        self._h5.flush()
        self._n_frames = int(n_frames)

    def _series(self) -> list[_Series]:
        return [self._position, self._velocity, *self._disk_obs.values(), *self._scene_obs.values()]

    # ----------------------------------------------------------------- parameters
    def set_text(self, name: str, text: str) -> None:
        """(Re)write the string attribute ``name`` of /parameters, then flush."""
        self._require_open()
        _check_name(name, "parameter")
        if not isinstance(text, str):
            raise ValueError(f"text for {name!r} is a {type(text).__name__}; expected a str")
        self._h5[PARAMETERS].attrs[name] = text
        self._h5.flush()

    def set_config(self, config_toml: str) -> None:
        """(Re)write the configuration: the ``config_toml`` attribute of /parameters and its
        key-by-key copy /parameters/config; then flush."""
        self._require_open()
        _write_config(self._h5[PARAMETERS], config_toml)
        self._h5.flush()

    def write_parameter_array(self, name: str, array) -> None:
        """Write ``array`` as dataset /parameters/<name>, replacing one already there; then flush."""
        self._require_open()
        _check_parameter_name(name)
        array = np.asarray(array)
        _numeric_dtype(array.dtype, f"parameter {name!r}")
        group = self._h5[PARAMETERS]
        if name in group:
            del group[name]
        self._parameter_series.pop(name, None)
        group.create_dataset(name, data=array)
        self._h5.flush()

    def write_parameter_series(self, name: str, values, n: int) -> None:
        """Make /parameters/<name> the f64 series ``values[:n]``, appending to a stored prefix.

        An append-only time series (the run history) is kept in a resizable dataset, and only
        the entries past the stored length are written, so a checkpoint at every
        synchronisation costs O(1) rather than O(k).  A stored series longer than ``n`` is
        cut back to ``n`` (a resumed run).  Not flushed: the checkpoint that calls this flushes.
        """
        self._require_open()
        ds = self._parameter_series.get(name)
        if ds is None:  # first call for this name on this open file: check or make the dataset
            _check_parameter_name(name)
            group = self._h5[PARAMETERS]
            ds = group.get(name)
            if ds is not None and (ds.maxshape[0] is not None or ds.dtype != np.float64 or ds.ndim != 1):
                del group[name]
                ds = None
            if ds is None:
                ds = group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(4096,))
            self._parameter_series[name] = ds
        # low-level calls: the high-level resize and slice assignment cost ~0.3 ms a series
        dsid = ds.id
        old = dsid.shape[0]
        dsid.set_extent((n,))
        if n > old:
            rows = np.ascontiguousarray(values[old:n], dtype=np.float64)
            file_space = dsid.get_space()
            file_space.select_hyperslab((old,), (n - old,))
            dsid.write(h5s.create_simple((n - old,)), file_space, rows)

    # ----------------------------------------------------------------- checkpoints
    def write_checkpoint(self, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, int | float | str],
                         n_frames: int) -> None:
        """Store a restart point taken when ``n_frames`` frames had been written.

        The slot not named by /checkpoint attr ``current`` is overwritten in place and flushed;
        only then is ``current`` switched to it and the file flushed again.  A kill at any
        moment leaves at least one slot complete and named by ``current``.
        """
        self._require_open()
        arrays, attrs = self._checked_checkpoint(arrays, attrs, n_frames)
        root = self._h5.require_group(CHECKPOINT)
        current = _current_slot(root)
        slot = SLOTS[1] if current == SLOTS[0] else SLOTS[0]
        self._write_slot(root.require_group(slot), arrays, {**attrs, N_FRAMES_ATTR: int(n_frames)})
        self._h5.flush()
        self._mark_current(root, slot)
        self._h5.flush()

    def _checked_checkpoint(self, arrays, attrs, n_frames) -> tuple[dict, dict]:
        if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) \
                or not 0 <= n_frames <= self._n_frames:
            raise ValueError(f"checkpoint n_frames = {n_frames!r} is not allowed: "
                             f"expected an integer in [0, {self._n_frames}]")
        if N_FRAMES_ATTR in attrs:
            raise ValueError(f"checkpoint attribute name {N_FRAMES_ATTR!r} is reserved")
        checked = {}
        for name, array in arrays.items():
            _check_name(name, "checkpoint array")
            checked[name] = np.asarray(array)
            _numeric_dtype(checked[name].dtype, f"checkpoint array {name!r}")
        for name, value in attrs.items():
            _check_name(name, "checkpoint attribute")
            if not isinstance(value, (int, float, str, np.integer, np.floating)):
                raise ValueError(f"checkpoint attribute {name!r} = {value!r}: expected an int, float or str")
        return checked, dict(attrs)

    @staticmethod
    def _write_slot(group: h5py.Group, arrays: dict[str, np.ndarray], attrs: dict) -> None:
        """Overwrite the slot's datasets in place (recreating one whose shape or dtype changed)."""
        for name in [k for k in group if k not in arrays]:
            del group[name]
        for name, array in arrays.items():
            dataset = group.get(name)
            if dataset is not None and (dataset.shape != array.shape or dataset.dtype != array.dtype):
                del group[name]
                dataset = None
            if dataset is None:
                group.create_dataset(name, data=array)
            elif array.size:
                dataset[...] = array
        for name in [k for k in group.attrs if k not in attrs]:
            del group.attrs[name]
        for name, value in attrs.items():
            _set_attr(group.attrs, name, value)

    @staticmethod
    def _mark_current(root: h5py.Group, slot: str) -> None:
        root.attrs.modify("current", np.bytes_(slot.encode()))

    # ----------------------------------------------------------------- closing
    def flush(self) -> None:
        self._require_open()
        self._h5.flush()


def _set_attr(attrs: h5py.AttributeManager, name: str, value) -> None:
    """Write an int, float or str attribute, in place when one of the same type is already there."""
    if isinstance(value, str):
        dtype = h5py.string_dtype()
    else:
        dtype = np.asarray(value).dtype
    if name in attrs and attrs.get_id(name).dtype == dtype and attrs.get_id(name).shape == ():
        attrs.modify(name, value)
    else:
        attrs.create(name, value, dtype=dtype)


@dataclass(frozen=True)
class _Layout:
    """Validated time-independent content of a new run file (see the module docstring)."""

    species: np.ndarray          # [N] i32
    diameter: np.ndarray         # [N] f64, d_s
    mass: np.ndarray             # [N] f64, m_s
    lo: np.ndarray               # [2] f64, d_s
    hi: np.ndarray               # [2] f64, d_s
    disk: dict                   # name -> (dtype, (N,))
    scene: dict                  # name -> (dtype, () or (k,))
    units: dict                  # observable name -> unit of its value
    columns: dict                # scene observable name -> names of its k columns
    config_toml: str
    provenance_json: str
    author: str
    gzip: int | None

    @classmethod
    def build(cls, *, species, diameter, mass, box_lo, box_hi, disk_observables, scene_observables,
              units, columns, config_toml, provenance, author, gzip) -> "_Layout":
        species = np.asarray(species)
        if species.ndim != 1 or species.size == 0 or species.dtype.kind not in "iu":
            raise ValueError(f"species has shape {species.shape} and dtype {species.dtype}; expected [N] integers, N >= 1")
        n = species.shape[0]
        lo, hi = _float_vector(box_lo, "box_lo", 2), _float_vector(box_hi, "box_hi", 2)
        if not np.all(np.isfinite(lo) & np.isfinite(hi) & (hi > lo)):
            raise ValueError(f"box_lo = {lo} and box_hi = {hi}: expected finite values with box_hi > box_lo")
        for text, what in ((config_toml, "config_toml"), (author, "author")):
            if not isinstance(text, str):
                raise ValueError(f"{what} is a {type(text).__name__}; expected a str")
        if gzip is not None and (isinstance(gzip, bool) or not isinstance(gzip, int) or not 0 <= gzip <= 9):
            raise ValueError(f"gzip = {gzip!r} is not allowed: expected None or a level 0-9")
        disk = {name: _disk_spec(name, dtype, n) for name, dtype in disk_observables.items()}
        scene = {name: _scene_spec(name, spec) for name, spec in scene_observables.items()}
        for name, unit in units.items():
            if name not in disk and name not in scene:
                raise ValueError(f"units names observable {name!r}, which is not declared")
            if not isinstance(unit, str) or not unit.strip():
                raise ValueError(f"unit of {name!r} is {unit!r}; expected a non-empty str")
        for name, names in columns.items():
            shape = scene.get(name, (None, ()))[1]
            if len(shape) != 1 or len(tuple(names)) != shape[0] or not all(isinstance(x, str) for x in names):
                raise ValueError(f"columns of {name!r} = {names!r}: expected one name per column of a declared "
                                 f"scene observable of shape (k,), got shape {shape}")
        _config_tree(config_toml)  # refuse TOML that cannot be stored key by key before writing anything
        return cls(species=species.astype(np.int32), diameter=_float_vector(diameter, "diameter", n),
                   mass=_float_vector(mass, "mass", n), lo=lo, hi=hi, disk=disk, scene=scene, units=dict(units),
                   columns={k: tuple(v) for k, v in columns.items()},
                   config_toml=config_toml, provenance_json=json.dumps(provenance), author=author, gzip=gzip)

    def write(self, h5: h5py.File) -> None:
        self._write_h5md(h5.create_group("h5md"))
        disks = h5.create_group(_DISKS)
        box = disks.create_group("box")
        box.attrs["dimension"] = np.int32(2)
        box.attrs["boundary"] = _fixed_bytes("none", "none")
        for key, value in (("edges", self.hi - self.lo), ("lo", self.lo), ("hi", self.hi)):
            box.create_dataset(key, data=value).attrs["unit"] = "d_s"
        for key, unit in (("species", None), ("diameter", "d_s"), ("mass", "m_s")):
            dataset = disks.create_dataset(key, data=getattr(self, key))
            if unit is not None:
                dataset.attrs["unit"] = unit
        disks.attrs["absent"] = ABSENT_DISKS
        for key, unit in (("position", "d_s"), ("velocity", f"d_s {TIME_UNIT}-1")):
            _Series.create(disks, key, np.dtype(np.float64), (len(self.species), 2), self.gzip, unit)
        observables = h5.create_group(OBSERVABLES)
        disk_obs = observables.create_group("disks")
        for key, (dtype, shape) in self.disk.items():
            _Series.create(disk_obs, key, dtype, shape, self.gzip, self.units.get(key))
        for key, (dtype, shape) in self.scene.items():
            _Series.create(observables, key, dtype, shape, self.gzip, self.units.get(key), self.columns.get(key))
        parameters = h5.create_group(PARAMETERS)
        parameters.attrs["format_version"] = np.int32(RUN_FORMAT)
        _write_config(parameters, self.config_toml)
        parameters.attrs["provenance_json"] = self.provenance_json
        units = parameters.create_group("units")
        for symbol, meaning in UNIT_SYMBOLS.items():
            units.attrs[symbol] = meaning

    def _write_h5md(self, meta: h5py.Group) -> None:
        meta.attrs["version"] = np.array(H5MD_VERSION, dtype=np.int32)
        meta.create_group("author").attrs["name"] = _fixed_bytes(self.author)[0]
        creator = meta.create_group("creator")
        creator.attrs["name"] = _fixed_bytes("hopperhet")[0]
        creator.attrs["version"] = _fixed_bytes(hopperhet.__version__)[0]


def _check_parameter_name(name: str) -> None:
    _check_name(name, "parameter")
    if name in _RESERVED_PARAMETERS:
        raise ValueError(f"parameter name {name!r} is reserved (/parameters/{name} is a group of the file layout)")


def _config_tree(config_toml: str) -> dict:
    """The configuration TOML as nested dicts of str, bool, int and float values (ValueError
    naming the key for anything else: a per-key copy stores only scalars)."""
    import tomllib

    try:
        tree = tomllib.loads(config_toml) if config_toml.strip() else {}
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"config_toml is not TOML: {err}") from None

    def check(node: dict, where: str) -> None:
        for key, value in node.items():
            if isinstance(value, dict):
                check(value, f"{where}{key}.")
            elif not isinstance(value, (str, bool, int, float)):
                raise ValueError(f"config_toml key {where}{key} = {value!r}: only str, bool, int and float values "
                                 "are stored key by key")
    check(tree, "")
    return tree


def _write_config(parameters: h5py.Group, config_toml: str) -> None:
    """``config_toml`` as the attribute of ``parameters`` and key by key in its group ``config``
    (top-level keys as attributes of the group, each table a subgroup; replaced whole)."""
    tree = _config_tree(config_toml)
    parameters.attrs["config_toml"] = config_toml
    if _CONFIG in parameters:
        del parameters[_CONFIG]

    def write(group: h5py.Group, node: dict) -> None:
        for key, value in node.items():
            if isinstance(value, dict):
                write(group.create_group(key), value)
            elif isinstance(value, str):
                group.attrs[key] = value
            else:
                group.attrs[key] = np.bool_(value) if isinstance(value, bool) else value
    write(parameters.create_group(_CONFIG), tree)


def _disk_spec(name: str, dtype, n: int) -> tuple[np.dtype, tuple[int]]:
    _check_name(name, "disk observable")
    return _numeric_dtype(dtype, f"disk observable {name!r}"), (n,)


def _float_vector(values, what: str, n: int) -> np.ndarray:
    array = np.asarray(values)
    if array.shape != (n,) or array.dtype.kind not in "iuf":
        raise ValueError(f"{what} has shape {array.shape} and dtype {array.dtype}; expected [{n}] numbers")
    return array.astype(np.float64)


def _scene_spec(name: str, spec) -> tuple[np.dtype, tuple[int, ...]]:
    _check_name(name, "scene observable")
    if name == "disks":
        raise ValueError("scene observable name 'disks' is reserved for the per-disk observables")
    try:
        dtype, shape = spec
        shape = tuple(int(k) for k in shape)
    except (TypeError, ValueError):
        raise ValueError(f"scene observable {name!r} = {spec!r}: expected (dtype, shape) with shape () or (k,)") from None
    if len(shape) > 1 or any(k < 1 for k in shape):
        raise ValueError(f"scene observable {name!r} has shape {shape}; expected () or (k,) with k >= 1")
    return _numeric_dtype(dtype, f"scene observable {name!r}"), shape
