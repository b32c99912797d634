"""The optional movie: the flow of a run file, disks coloured by their critical relaxation time.

The results keep per-disk relaxation times only for the map snapshot (/maps: the disks in
A at the middle origin t0, by position, without disk indices).  The movie therefore finds
those disks in the run file by their position at the map frame (exact to 1e-6 d_s), colours
each by its tau_R at the grid value of r nearest r_c (``r_c_grid``, the same tau_R^c
approximation as Fig. 1b), and follows them from t0 for about one crossing time t_cross
(or to the end of the record).  Every other disk is drawn light grey; disks out of the box
(waiting for re-insertion) are not drawn.  Written as a GIF with
:class:`matplotlib.animation.PillowWriter`.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Callable

import numpy as np

from ..analysis.results import AnalysisResult
from .common import _replace_atomically, caption, group_by_vf, nearest_index, new_figure, write_caption, write_data
from .maps import CENSORED, draw_disks, log_norm

MOVIE_SUFFIXES = (".gif", ".data.npz", ".caption.txt")
OTHER = "#e4e4e4"


class MovieError(ValueError):
    """The run file cannot be read, or is not the run the results were computed from."""


def _read_frames(path, frames_wanted: Callable[[int, np.ndarray], np.ndarray]):
    """(frame indices, times [K], positions [K, N, 2], present [K, N], diameter [N]) of a run file."""
    from hopperhet.io import FileError, RunFile

    try:
        with RunFile.open(path) as run:
            times_all = run.times()
            frames = np.asarray(frames_wanted(len(times_all), times_all), dtype=np.int64)
            positions = run.positions(frames)
            present = run.present(frames)
            diameter = run.diameter
    except FileError as exc:
        raise MovieError(str(exc)) from None
    if present is None:
        present = np.ones(positions.shape[:2], bool)
    if diameter is None:
        diameter = np.ones(positions.shape[1])
    return frames, times_all[frames], positions, present, diameter


def view_limits(points: np.ndarray, region, pad: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """(lower-left, upper-right) of the view: every x; y from the lowest disk up to the 95th
    percentile of y, but at most max(10, half A's height) above region A (so the sparse
    re-inserted disks falling from far above do not shrink the picture); always including
    A; ``pad`` d_s around."""
    x0, x1, y0, y1 = region
    if not len(points):
        return np.array([x0 - pad, y0 - pad]), np.array([x1 + pad, y1 + pad])
    top = min(float(np.percentile(points[:, 1], 95)), y1 + max(10.0, 0.5 * (y1 - y0)))
    lo = np.minimum([points[:, 0].min(), points[:, 1].min()], [x0, y0]) - pad
    hi = np.maximum([points[:, 0].max(), top], [x1, y1]) + pad
    return lo, hi


def match_disks(snapshot: np.ndarray, map_positions: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """For each map disk, the index of the disk at the same position in ``snapshot`` [N, 2]
    (-1 when none lies within ``tol``)."""
    out = np.full(len(map_positions), -1, np.int64)
    ok = np.isfinite(snapshot).all(axis=1)
    idx = np.flatnonzero(ok)
    for start in range(0, len(map_positions), 256):
        block = map_positions[start:start + 256]
        d2 = ((block[:, None, :] - snapshot[idx][None, :, :]) ** 2).sum(axis=-1)
        j = d2.argmin(axis=1)
        hit = d2[np.arange(len(block)), j] <= tol ** 2
        out[start:start + len(block)] = np.where(hit, idx[j], -1)
    return out


def make_movie(run_path, result: AnalysisResult, outdir, *, n_frames: int = 100, fps: int = 10,
               check_checksum: bool = True, progress: Callable[[float], None] | None = None) -> list[Path]:
    """Write movie.gif, movie.data.npz and movie.caption.txt (see the module docstring).

    Raises :class:`MovieError` when the run file cannot be read, or (with
    ``check_checksum``) its SHA-256 differs from the one the results recorded.
    """
    from matplotlib import colormaps
    from matplotlib.animation import PillowWriter
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LogNorm, to_rgba_array

    from ..analysis.trajectory import file_sha256

    run_path = Path(run_path)
    if not run_path.is_file():
        raise MovieError(f"{run_path}: no such run file")
    if n_frames < 1:
        raise MovieError(f"n_frames = {n_frames} is not allowed: expected an integer >= 1")
    if check_checksum and result.input_sha256 and file_sha256(run_path) != result.input_sha256:
        raise MovieError(f"{run_path} is not the run these results were computed from (SHA-256 differs from the "
                         f"results' input_sha256; they came from {result.input_path or 'an unrecorded input'})")
    notes: list[str] = []
    t_cross = float(result.t_cross)

    def wanted(n_total: int, times: np.ndarray) -> np.ndarray:
        start = min(max(int(result.map_frame), 0), n_total - 1)
        end = n_total - 1
        if math.isfinite(t_cross) and t_cross > 0:
            end = int(min(end, np.searchsorted(times, times[start] + t_cross)))
        if end == n_total - 1 and not (math.isfinite(t_cross) and times[-1] - times[start] >= t_cross):
            notes.append("the record ends before one crossing time after t0: the movie runs to its end")
        return np.unique(np.linspace(start, max(start, end), n_frames).round().astype(np.int64))

    frames, times, positions, present, diameter = _read_frames(run_path, wanted)
    ir = nearest_index(result.r, result.r_c_grid if math.isfinite(result.r_c_grid) else 0.4)
    disk = np.asarray(result.map_disk)
    if disk.size == len(result.map_positions) and disk.size and disk.max() < positions.shape[1]:
        match = disk.astype(np.int64)  # the results name the disks
    else:  # older results: find the map disks by position
        match = match_disks(positions[0], np.asarray(result.map_positions))
    if (match < 0).any():
        notes.append(f"{int((match < 0).sum())} of the {len(match)} map disks were not found at the map frame of "
                     "the run file (drawn as other disks)")
    if len(match) and (match < 0).all():
        notes.append("no map disk matches the run file's positions at the map frame: is this the right run?")
    tau = np.full(positions.shape[1], np.nan)
    in_map = np.zeros(positions.shape[1], bool)
    ok = match >= 0
    if len(match):
        tau[match[ok]] = np.asarray(result.map_tau)[ok, ir]
        in_map[match[ok]] = True
    good = np.isfinite(tau) & (tau > 0)
    norm = log_norm(tau[good])
    cmap = colormaps["viridis"]
    colours = to_rgba_array([cmap(norm(v)) if g else (CENSORED if m else OTHER) for v, g, m in
                             zip(tau, good, in_map)]).reshape(-1, 4)
    lo, hi = view_limits(positions[present], result.region)

    fig = new_figure((4.2, 5.6))
    ax = fig.add_subplot()
    fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.7).set_label(
        rf"$\tau_R(r = {result.r[ir]:.2f})$ at $t_0$", fontsize=8)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    gif, npz, txt = (outdir / f"movie{s}" for s in MOVIE_SUFFIXES)

    def write(tmp):
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, tmp, dpi=80):
            for k in range(len(frames)):
                for coll in list(ax.collections) + list(ax.patches):
                    coll.remove()
                p = present[k]
                draw_disks(ax, positions[k][p], diameter[p], colours[p], result.region)
                ax.set_xlim(lo[0], hi[0])
                ax.set_ylim(lo[1], hi[1])
                ax.set_title(f"$t - t_0 = {times[k] - times[0]:.2f}$", fontsize=9)
                writer.grab_frame()
                if progress is not None:
                    progress((k + 1) / len(frames))

    _replace_atomically(gif, write)
    write_data(npz, dict(frames=frames, times=times, tau=tau, in_map=in_map, r=result.r[ir], t_cross=t_cross))
    groups = group_by_vf([result])
    title = f"Movie. The flow of {run_path.name}, disks coloured by tau_R at r = {result.r[ir]:.3g} (~ r_c)."
    desc = (f"{len(frames)} frames from t0 = {times[0]:.4g} (the map snapshot of the results) to {times[-1]:.4g}, "
            f"{fps} frames per second. The disks of the map snapshot (in A at t0) are coloured by log10 tau_R(r) at "
            "the r grid value nearest r_c, found in the run file by their t0 positions and followed by identity; "
            "grey: censored at that r; light grey: the other disks. Dashed: the analysis region A.")
    write_caption(txt, caption(title, desc, groups, notes).replace("\n\nData:", f"\n\nRun file: {os.fspath(run_path)}"
                                                                   "\n\nData:", 1))
    return [gif, npz, txt]
