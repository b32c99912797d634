"""The analysis region A: a rectangle (x0, x1, y0, y1) and the heuristic that finds one.

MODEL.md: A lies in the vertical channel, away from the funnel, the free surface and the
walls (about 2 d from each wall), where the time-averaged v_y is uniform within ~10%.  The
simulator may store one in the run file (``/parameters/analysis_region``); otherwise
:func:`region_from_flow` estimates it from the record, and the user can always override it.
"""
from __future__ import annotations

import math

import numpy as np

Region = tuple[float, float, float, float]


def longest_true_run(ok: np.ndarray) -> tuple[int, int]:
    """(lo, hi): the first longest run of True in the 1D ``ok``, as ok[lo:hi]; (0, 0) if none."""
    best, start = (0, 0), None
    for k in range(len(ok) + 1):
        if k < len(ok) and ok[k]:
            start = k if start is None else start
        elif start is not None:
            if k - start > best[1] - best[0]:
                best = (start, k)
            start = None
    return best


def validate_region(region) -> Region:
    """Return ``region`` as a float 4-tuple (x0, x1, y0, y1); ValueError unless x0 < x1, y0 < y1, finite."""
    try:
        values = tuple(float(v) for v in region)
    except (TypeError, ValueError):
        raise ValueError(f"region {region!r} must be four numbers x0, x1, y0, y1") from None
    if len(values) != 4:
        raise ValueError(f"region {region!r} must be four numbers x0, x1, y0, y1; got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"region {values} must be finite")
    x0, x1, y0, y1 = values
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"region {values} must have x0 < x1 and y0 < y1")
    return values


def in_region(positions: np.ndarray, region: Region) -> np.ndarray:
    """Closed-rectangle membership: [..., 2] positions -> [...] bool (NaN -> False)."""
    x0, x1, y0, y1 = region
    x, y = positions[..., 0], positions[..., 1]
    with np.errstate(invalid="ignore"):
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def region_side_lengths(region: Region) -> tuple[float, float]:
    """(L_x, L_y) = (x1 - x0, y1 - y0)."""
    x0, x1, y0, y1 = region
    return x1 - x0, y1 - y0


def region_from_flow(traj, *, velocity_source: str = "auto", **options) -> Region:
    """Estimate region A from a :class:`~hopperhet.analysis.trajectory.Trajectory`.

    Disk velocities as in the analysis (recorded, else finite differences); d = the median
    diameter (1 if unknown); ``options`` go to :func:`region_from_profile`.
    """
    from .flow import disk_velocities

    vel, valid = disk_velocities(traj.positions, traj.times, traj.present_mask(), traj.reinserted_mask(),
                                 traj.velocities, velocity_source)
    d = 1.0 if traj.diameters is None else float(np.median(traj.diameters))
    return region_from_profile(traj.positions, vel, valid, diameter=d, **options)


def region_from_profile(positions: np.ndarray, velocities: np.ndarray, valid: np.ndarray, *,
                        diameter: float = 1.0, wall_margin: float = 2.0, bin_height: float = 2.0,
                        tolerance: float = 0.1, dense_fraction: float = 0.5) -> Region:
    """Estimate the analysis region from a record (documented heuristic, *assumed*).

    Inputs: ``positions`` and ``velocities`` [F, N, 2], ``valid`` [F, N] bool (disk present
    with a known velocity).  ``diameter`` d sets the length scale (margins in units of d).

    1. Walls: the channel's side walls are taken at x_min - d/2 and x_max + d/2, from the
       extreme x of all valid disk centres; A spans x0 = wall_lo + wall_margin d to
       x1 = wall_hi - wall_margin d.
    2. The band [x0, x1] is cut into horizontal bins of height ``bin_height`` d.  A bin is
       *full width* when disks in it reach within d of both walls over the record (this
       excludes the funnel, where walls close in), and *dense* when its time-averaged number
       density is at least ``dense_fraction`` of the densest bin (this excludes the free
       surface and the dilute outlet jet).
    3. v_ref is the median over full-width dense bins of the time-averaged v_y; a bin is
       *uniform* when |<v_y> - v_ref| <= tolerance |v_ref| (all bins are uniform when
       |v_ref| is below 1e-12 * (x1 - x0), i.e. no net flow).
    4. A is the longest contiguous run of full-width, dense, uniform bins, trimmed by one
       bin at each end when the run has at least 4 bins (away from the funnel and the
       surface).

    Raises ValueError when no bin qualifies.
    """
    pos = positions[valid]
    vel = velocities[valid]
    if pos.shape[0] == 0:
        raise ValueError("no valid disk positions to estimate a region from")
    d = float(diameter)
    x_min, x_max = float(pos[:, 0].min()), float(pos[:, 0].max())
    wall_lo, wall_hi = x_min - d / 2, x_max + d / 2
    x0, x1 = wall_lo + wall_margin * d, wall_hi - wall_margin * d
    if not x0 < x1:
        raise ValueError(f"channel {wall_lo:g}..{wall_hi:g} is too narrow for {wall_margin:g} d margins")
    y_min, y_max = float(pos[:, 1].min()), float(pos[:, 1].max())
    h = bin_height * d
    n_bins = max(1, int(math.ceil((y_max - y_min) / h)))
    edges = y_min + h * np.arange(n_bins + 1)
    b = np.clip(((pos[:, 1] - y_min) // h).astype(np.int64), 0, n_bins - 1)
    band = (pos[:, 0] >= x0) & (pos[:, 0] <= x1)
    counts = np.bincount(b[band], minlength=n_bins).astype(np.float64)
    vy_sum = np.bincount(b[band], weights=vel[band, 1], minlength=n_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        vy = vy_sum / counts
    xlo_bin = np.full(n_bins, np.inf)
    xhi_bin = np.full(n_bins, -np.inf)
    np.minimum.at(xlo_bin, b, pos[:, 0])
    np.maximum.at(xhi_bin, b, pos[:, 0])
    full = (xlo_bin <= x_min + d) & (xhi_bin >= x_max - d)
    dense = counts >= dense_fraction * counts.max()
    ok = full & dense & (counts > 0)
    if not ok.any():
        raise ValueError("no full-width dense part of the channel found")
    v_ref = float(np.median(vy[ok]))
    if abs(v_ref) > 1e-12 * (x1 - x0):
        ok &= np.abs(vy - v_ref) <= tolerance * abs(v_ref)
    lo, hi = longest_true_run(ok)
    if hi - lo == 0:
        raise ValueError("no bin with uniform time-averaged v_y found")
    if hi - lo >= 4:
        lo, hi = lo + 1, hi - 1
    return validate_region((x0, x1, float(edges[lo]), float(edges[hi])))
