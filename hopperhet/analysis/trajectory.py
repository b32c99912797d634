"""Analysis input: the :class:`Trajectory` record and the H5MD loader.

A trajectory is F snapshots of N disks in 2D.  Shapes and units (d_s = 1, time sqrt(d_s/g)):

* ``positions``   [F, N, 2] f64, disk centres; NaN allowed only where ``present`` is False.
* ``times``       [F] f64, strictly increasing.
* ``present``     [F, N] bool or None (None: every disk present in every frame).  False means
  the disk is not in the system at that frame (e.g. waiting in the re-insertion queue).
* ``reinserted``  [F, N] bool or None (None: never).  True at frame f means disk i jumped
  (was re-inserted) between frames f-1 and f: a followed segment ends there; the jump is
  never counted as motion.
* ``velocities``  [F, N, 2] f64 or None (None: the analysis uses finite differences).
* ``diameters``   [N] f64 or None.
* ``collisions``  [F, N] i64 or None: collisions of disk i between frames f-1 and f (frame 0:
  since the record began); the collision-rate maps (:mod:`hopperhet.analysis.collisions`) need it.
* ``region``      (x0, x1, y0, y1) or None: the analysis region A the simulator proposed.
* ``source``      free text, usually the path the record was read from.

:func:`load_trajectory` reads hopperhet's run files and any H5MD 1.x file with 2D positions
and explicit ``step``/``time`` arrays.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import warnings
from dataclasses import dataclass

import numpy as np


class TrajectoryError(ValueError):
    """The input record is malformed: the message says what is wrong and where."""


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Trajectory:
    """F snapshots of N disks in 2D (see the module docstring for shapes and meanings).

    Arrays are converted to C-contiguous f64 / bool copies and made read-only, so a
    Trajectory never changes after it is built.  Construction validates shapes, finiteness
    and time order and raises :class:`TrajectoryError` with a clear message.
    """

    positions: np.ndarray
    times: np.ndarray
    present: np.ndarray | None = None
    reinserted: np.ndarray | None = None
    velocities: np.ndarray | None = None
    diameters: np.ndarray | None = None
    region: tuple[float, float, float, float] | None = None
    source: str = ""
    collisions: np.ndarray | None = None

    def __post_init__(self):
        set_ = lambda name, v: object.__setattr__(self, name, v)  # noqa: E731
        pos = np.array(self.positions, dtype=np.float64, copy=True)
        if pos.ndim != 3:
            raise TrajectoryError(f"positions must have shape [F, N, 2]; got {pos.ndim} dimensions {pos.shape}")
        if pos.shape[2] != 2:
            raise TrajectoryError(
                f"positions must be 2D ([F, N, 2]); got {pos.shape[2]} spatial dimensions (shape {pos.shape})")
        n_frames, n_disks = pos.shape[:2]
        if n_frames < 2:
            raise TrajectoryError(f"a trajectory needs at least 2 frames; got {n_frames}")
        if n_disks < 1:
            raise TrajectoryError("a trajectory needs at least 1 disk; got 0")
        times = np.array(self.times, dtype=np.float64, copy=True)
        if times.shape != (n_frames,):
            raise TrajectoryError(f"times must have shape [F] = ({n_frames},); got {times.shape}")
        if not np.all(np.isfinite(times)):
            raise TrajectoryError("times contain NaN or infinite values")
        dt = np.diff(times)
        if np.any(dt <= 0):
            f = int(np.argmax(dt <= 0)) + 1
            raise TrajectoryError(
                f"times must be strictly increasing; times[{f}] = {times[f]!r} <= times[{f - 1}] = {times[f - 1]!r}")
        present = None
        if self.present is not None:
            present = np.array(self.present, copy=True)
            if present.shape != (n_frames, n_disks):
                raise TrajectoryError(f"present must have shape [F, N] = ({n_frames}, {n_disks}); got {present.shape}")
            present = present.astype(bool)
        reinserted = None
        if self.reinserted is not None:
            reinserted = np.array(self.reinserted, copy=True)
            if reinserted.shape != (n_frames, n_disks):
                raise TrajectoryError(
                    f"reinserted must have shape [F, N] = ({n_frames}, {n_disks}); got {reinserted.shape}")
            reinserted = reinserted.astype(bool)
        mask = np.ones((n_frames, n_disks), bool) if present is None else present
        bad = mask & ~np.all(np.isfinite(pos), axis=2)
        if bad.any():
            f, i = (int(v[0]) for v in np.nonzero(bad))
            raise TrajectoryError(f"positions are NaN or infinite where the disk is present (frame {f}, disk {i})")
        vel = None
        if self.velocities is not None:
            vel = np.array(self.velocities, dtype=np.float64, copy=True)
            if vel.shape != pos.shape:
                raise TrajectoryError(f"velocities must have the shape of positions {pos.shape}; got {vel.shape}")
            badv = mask & ~np.all(np.isfinite(vel), axis=2)
            if badv.any():
                f, i = (int(v[0]) for v in np.nonzero(badv))
                raise TrajectoryError(f"velocities are NaN or infinite where the disk is present (frame {f}, disk {i})")
        diam = None
        if self.diameters is not None:
            diam = np.array(self.diameters, dtype=np.float64, copy=True)
            if diam.shape != (n_disks,):
                raise TrajectoryError(f"diameters must have shape [N] = ({n_disks},); got {diam.shape}")
        coll = None
        if self.collisions is not None:
            coll = np.array(self.collisions, dtype=np.int64, copy=True)
            if coll.shape != (n_frames, n_disks):
                raise TrajectoryError(f"collisions must have shape [F, N] = ({n_frames}, {n_disks}); got {coll.shape}")
            if np.any(coll < 0):
                raise TrajectoryError("collisions must be counts >= 0")
        region = None
        if self.region is not None:
            from .region import validate_region

            try:
                region = validate_region(self.region)
            except ValueError as exc:
                raise TrajectoryError(f"region: {exc}") from None
        for name, value in (("positions", pos), ("times", times), ("present", present),
                            ("reinserted", reinserted), ("velocities", vel), ("diameters", diam),
                            ("collisions", coll)):
            set_(name, None if value is None else _readonly(np.ascontiguousarray(value)))
        set_("region", region)
        set_("source", str(self.source))

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_disks(self) -> int:
        return self.positions.shape[1]

    def present_mask(self) -> np.ndarray:
        """[F, N] bool: ``present``, or all True."""
        if self.present is None:
            return np.ones((self.n_frames, self.n_disks), bool)
        return self.present

    def reinserted_mask(self) -> np.ndarray:
        """[F, N] bool: ``reinserted``, or all False."""
        if self.reinserted is None:
            return np.zeros((self.n_frames, self.n_disks), bool)
        return self.reinserted

    def select_frames(self, frames: slice) -> "Trajectory":
        """The frames ``frames`` (a forward slice: ``slice(0, None, k)`` samples every k-th
        snapshot, dt_snap -> k dt_snap).  A disk re-inserted or absent at any skipped frame
        is marked re-inserted at the next kept one, so a subsampled record never counts a
        re-insertion as motion (the same rule as ``load_trajectory(..., frames=...)``)."""
        positions, times, present, reinserted, velocities, collisions = _select_frames(
            frames, self.positions, self.times, self.present, self.reinserted, self.velocities, self.collisions)
        return dataclasses.replace(self, positions=positions, times=times, present=present, reinserted=reinserted,
                                   velocities=velocities, collisions=collisions)

    def replace(self, **changes) -> "Trajectory":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 22) -> str:
    """Hex SHA-256 checksum of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


# ----------------------------------------------------------------------------- H5MD loader
def _pick_particles_group(f, group: str | None, path: str):
    if "particles" not in f:
        raise TrajectoryError(f"{path}: no /particles group, so no positions to analyse")
    particles = f["particles"]
    names = [k for k in particles.keys() if hasattr(particles[k], "keys")]
    if group is not None:
        if group not in names:
            raise TrajectoryError(f"{path}: no particles group {group!r}; the file has {sorted(names)}")
        return particles[group], group
    if len(names) == 1:
        return particles[names[0]], names[0]
    if not names:
        raise TrajectoryError(f"{path}: /particles holds no particles group")
    raise TrajectoryError(f"{path}: several particles groups {sorted(names)}; choose one with group=")


def _time_element(parent, name: str, where: str, path: str, *, required: bool):
    """Return (step, time, value) datasets of an H5MD time-dependent element, or None."""
    if name not in parent:
        if required:
            raise TrajectoryError(f"{path}: no {where}/{name} element (no positions to analyse)")
        return None
    el = parent[name]
    if not hasattr(el, "keys"):
        raise TrajectoryError(
            f"{path}: {where}/{name} is a time-independent dataset; a trajectory needs a time-dependent "
            "H5MD element with step, time and value")
    if "value" not in el:
        raise TrajectoryError(f"{path}: {where}/{name} has no value dataset")
    if "time" not in el:
        raise TrajectoryError(f"{path}: {where}/{name} has no time array; an explicit time dataset is required")
    if el["time"].shape == () or ("step" in el and el["step"].shape == ()):
        raise TrajectoryError(
            f"{path}: {where}/{name} uses the fixed time-step H5MD form (scalar step/time); this loader needs "
            "explicit step and time arrays, one entry per frame")
    return el.get("step"), el["time"], el["value"]


def _frame_count(name: str, step, time, value) -> int:
    lengths = [len(time), value.shape[0]] + ([len(step)] if step is not None else [])
    return min(lengths), max(lengths)


def load_trajectory(path: str | os.PathLike, group: str | None = None, frames: slice | None = None) -> Trajectory:
    """Read a Trajectory from an H5MD 1.x file (hopperhet's run files or any other).

    Reads ``/particles/<group>/position/{step,time,value}`` (value [F, N, 2]), and when
    present ``velocity`` (same form), ``diameter`` [N] (a dataset or an element's value at
    frame 0), ``/observables/<group>/present`` ([F, N] i8), ``reinsertions`` ([F, N] i32,
    re-insertions since the previous frame; ``reinserted = count > 0``) and ``collisions``
    ([F, N], collisions since the previous frame; summed over skipped frames), and the analysis
    region ``/parameters/analysis_region`` [4] = (x0, x1, y0, y1).  Missing observables give
    None.  ``group`` picks the particles group when there are several.

    A truncated file from a killed run (value, time and step of unequal lengths) is read up
    to the last frame complete in every element, with a ``warnings.warn``.  ``frames`` (a
    slice) then selects frames; with a slice step > 1, ``reinserted`` at a kept frame is the
    OR of ``reinserted`` and ``not present`` over the skipped frames since the previous kept
    one, so a disk that left in between is never followed across the gap.

    Raises :class:`TrajectoryError` for: a missing, truncated or unreadable file, not an HDF5 file, not H5MD (no /h5md group or
    major version other than 1), no position element, no explicit time array (including the
    fixed time-step form), positions that are not 2D, steps of the observables that differ
    from those of the positions, times not increasing.
    """
    from hopperhet.io.h5md import FileError, open_hdf5
    from hopperhet.io.runfile import check_run_format

    path = os.fspath(path)
    try:
        handle = open_hdf5(path, what="an H5MD file")
    except FileError as exc:
        raise TrajectoryError(str(exc)) from None
    with handle as f:
        if "h5md" not in f:
            raise TrajectoryError(f"{path}: not an H5MD file (no /h5md group)")
        version = f["h5md"].attrs.get("version")
        if version is not None and int(np.asarray(version).ravel()[0]) != 1:
            raise TrajectoryError(f"{path}: H5MD version {list(np.asarray(version))} is not 1.x")
        try:
            check_run_format(f)
        except FileError as exc:
            raise TrajectoryError(str(exc)) from None
        pg, gname = _pick_particles_group(f, group, path)
        where = f"/particles/{gname}"
        step, time, value = _time_element(pg, "position", where, path, required=True)
        if value.ndim != 3:
            raise TrajectoryError(f"{path}: {where}/position/value must be [F, N, D]; got shape {value.shape}")
        if value.shape[2] != 2:
            raise TrajectoryError(
                f"{path}: positions are {value.shape[2]}D (shape {value.shape}); the analysis needs 2D data")
        elements = {"position": (step, time, value)}
        vel = _time_element(pg, "velocity", where, path, required=False)
        if vel is not None:
            elements["velocity"] = vel
        og = f.get(f"observables/{gname}")
        for obs in ("present", "reinsertions", "collisions"):
            if og is not None and obs in og:
                elements[obs] = _time_element(og, obs, f"/observables/{gname}", path, required=False)
        n_complete, n_max = None, 0
        for name, (s, t, v) in elements.items():
            lo, hi = _frame_count(name, s, t, v)
            n_complete = lo if n_complete is None else min(n_complete, lo)
            n_max = max(n_max, hi)
        if n_complete < n_max:
            warnings.warn(
                f"{path}: truncated record (elements hold between {n_complete} and {n_max} frames); "
                f"analysing the {n_complete} complete frames", RuntimeWarning, stacklevel=2)
        times = np.asarray(time[:n_complete], dtype=np.float64)
        steps = None if step is None else np.asarray(step[:n_complete])
        for name, (s, t, v) in elements.items():
            if name == "position":
                continue
            if steps is not None and s is not None and not np.array_equal(np.asarray(s[:n_complete]), steps):
                raise TrajectoryError(f"{path}: {name} is recorded at other steps than position")
            if s is None and not np.array_equal(np.asarray(t[:n_complete], dtype=np.float64), times):
                raise TrajectoryError(f"{path}: {name} is recorded at other times than position")
        n_disks = value.shape[1]
        positions = np.asarray(value[:n_complete], dtype=np.float64)
        velocities = None
        if "velocity" in elements:
            velocities = np.asarray(elements["velocity"][2][:n_complete], dtype=np.float64)
            if velocities.shape != positions.shape:
                raise TrajectoryError(f"{path}: velocity shape {velocities.shape} differs from position {positions.shape}")
        present = None
        if "present" in elements:
            present = np.asarray(elements["present"][2][:n_complete]) != 0
        reinserted = None
        if "reinsertions" in elements:
            reinserted = np.asarray(elements["reinsertions"][2][:n_complete]) > 0
        collisions = None
        if "collisions" in elements:
            collisions = np.asarray(elements["collisions"][2][:n_complete], dtype=np.int64)
        diameters = None
        if "diameter" in pg:
            d = pg["diameter"]
            d = d["value"][0] if hasattr(d, "keys") else d[()]
            diameters = np.broadcast_to(np.asarray(d, dtype=np.float64), (n_disks,)).copy()
        region = None
        if "parameters" in f and "analysis_region" in f["parameters"]:
            region = tuple(float(x) for x in np.asarray(f["parameters/analysis_region"][()]).ravel())
    if n_complete >= 2:
        dt = np.diff(times)
        if np.any(dt <= 0):
            k = int(np.argmax(dt <= 0)) + 1
            raise TrajectoryError(f"{path}: times are not strictly increasing (time[{k}] = {times[k]!r} <= "
                                  f"time[{k - 1}] = {times[k - 1]!r})")
    if frames is not None:
        positions, times, present, reinserted, velocities, collisions = _select_frames(
            frames, positions, times, present, reinserted, velocities, collisions)
    try:
        return Trajectory(positions=positions, times=times, present=present, reinserted=reinserted,
                          velocities=velocities, diameters=diameters, region=region, source=os.path.abspath(path),
                          collisions=collisions)
    except TrajectoryError as exc:
        raise TrajectoryError(f"{path}: {exc}") from None


def _select_frames(frames: slice, positions, times, present, reinserted, velocities, collisions=None):
    if not isinstance(frames, slice):
        raise TypeError("frames must be a slice")
    idx = np.arange(len(times))[frames]
    if frames.step not in (None, 1) and len(idx) > 0:
        if frames.step < 0:
            raise TrajectoryError("frames must run forward in time (slice step > 0)")
        broken = np.zeros(positions.shape[:2], bool)
        if reinserted is not None:
            broken |= reinserted
        if present is not None:
            broken |= ~present
        # gap OR over (prev, cur] for each kept frame after the first
        cum = np.concatenate([np.zeros((1, broken.shape[1]), np.int64), np.cumsum(broken, axis=0)])
        new_re = np.zeros((len(idx), broken.shape[1]), bool)
        new_re[1:] = (cum[idx[1:] + 1] - cum[idx[:-1] + 1]) > 0
        if reinserted is not None:
            new_re[0] = reinserted[idx[0]]
        reinserted = new_re
    elif reinserted is not None:
        reinserted = reinserted[idx]
    if collisions is not None and len(idx) > 0:  # the counts since the previous kept frame
        total = np.cumsum(collisions, axis=0)
        kept = total[idx]
        collisions = np.concatenate([kept[:1], np.diff(kept, axis=0)])
    elif collisions is not None:
        collisions = collisions[idx]
    sel = lambda a: None if a is None else a[idx]  # noqa: E731
    return sel(positions), times[idx], sel(present), reinserted, sel(velocities), collisions
