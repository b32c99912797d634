"""Hopper flow measurement: arrays in, results out (no file I/O here).

Shapes: F frames, N disks.  positions, velocities [F, N, 2] (d_s, d_s / sqrt(d_s/g));
present [F, N] bool; diameters [N] (d_s); times [F].  Absent disks may hold NaN.

* :func:`free_surface`: the height of the dense pile's top (where re-inserted disks go).
* :func:`accumulate_fields` / :class:`FieldSums` / :class:`FlowFields`: time-averaged
  velocity and packing-fraction fields on a rectangular grid, summable chunk by chunk.
* :func:`region_velocity`, :func:`flow_velocity`: v_f(t), the mean velocity of the disks in
  a region per frame (the analysis uses :func:`flow_velocity` too, so the simulator's
  measurement never imports :mod:`hopperhet.analysis`).
* :func:`find_analysis_region`: the analysis region A from the time-averaged fields
  (MODEL.md: in the channel, ~2 d from the walls, away from the funnel and the free
  surface, where the time-averaged v_y is uniform within 10%).
* :func:`steady_onset`: when the filling transient ends, from the run's history series
  (outflow count and v_y in the region at every synchronisation), by MSER-5.
* :func:`block_mean`, :func:`discharge_rate`: block-averaged means with standard errors.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Region = tuple[float, float, float, float]


# --------------------------------------------------------------------------- free surface
def free_surface(positions: np.ndarray, present: np.ndarray, diameters: np.ndarray, x_lo: float, x_hi: float,
                 *, strip: float | None = None, dense_fraction: float = 0.5) -> float:
    """Height of the top of the dense pile (d_s); NaN when no disk is present.

    positions [N, 2], present [N] bool, diameters [N]; the channel spans [x_lo, x_hi].
    Horizontal strips of height ``strip`` (default 2 d_max) from the lowest centre up; the
    packing fraction of a strip is the area of the disks whose centres lie in it over the
    strip's area.  The pile's top strip is the highest one holding at least
    ``dense_fraction`` of the densest strip's packing fraction; the surface is the highest
    centre in or below it.  Disks falling after re-insertion are sparse (a few per strip
    against ~20 in a dense one), so unlike the highest centre this does not ride up on them.
    """
    use = np.asarray(present, bool) & np.all(np.isfinite(positions), axis=-1)
    if not use.any():
        return math.nan
    y = positions[use, 1]
    area = 0.25 * math.pi * np.asarray(diameters, dtype=np.float64)[use] ** 2
    h = 2.0 * float(np.max(diameters)) if strip is None else float(strip)
    y_min = float(y.min())
    k = np.floor((y - y_min) / h).astype(np.int64)
    phi = np.bincount(k, weights=area) / (h * (x_hi - x_lo))
    dense = np.flatnonzero(phi >= dense_fraction * phi.max())
    top = int(dense[-1])
    return float(y[k <= top].max())


# --------------------------------------------------------------------------- fields
@dataclass(frozen=True)
class Grid:
    """Cell edges: x_edges [nx + 1], y_edges [ny + 1] (d_s), increasing."""

    x_edges: np.ndarray
    y_edges: np.ndarray

    @classmethod
    def uniform(cls, x_lo: float, x_hi: float, y_lo: float, y_hi: float, cell: float) -> "Grid":
        nx = max(1, int(round((x_hi - x_lo) / cell)))
        ny = max(1, int(math.ceil((y_hi - y_lo) / cell)))
        return cls(np.linspace(x_lo, x_hi, nx + 1), y_lo + cell * np.arange(ny + 1))

    @property
    def shape(self) -> tuple[int, int]:
        return len(self.y_edges) - 1, len(self.x_edges) - 1

    @property
    def cell_area(self) -> np.ndarray:
        """[ny, nx] area of each cell."""
        return np.outer(np.diff(self.y_edges), np.diff(self.x_edges))

    def cell_index(self, xy: np.ndarray) -> np.ndarray:
        """Flat cell index (iy * nx + ix) of points [..., 2]; -1 outside the grid or NaN."""
        ny, nx = self.shape
        with np.errstate(invalid="ignore"):
            ix = np.searchsorted(self.x_edges, xy[..., 0], side="right") - 1
            iy = np.searchsorted(self.y_edges, xy[..., 1], side="right") - 1
            ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny) & np.isfinite(xy[..., 0]) & np.isfinite(xy[..., 1])
        return np.where(ok, iy * nx + ix, -1)


@dataclass
class FieldSums:
    """Per-cell sums over frames, additive over chunks of frames (``a + b``).

    ``n`` [ny, nx] disk samples; ``v`` [ny, nx, 2] summed velocities; ``v2`` [ny, nx, 2]
    summed squared velocities; ``area`` [ny, nx] summed disk areas; ``frames`` the number
    of frames summed.
    """

    grid: Grid
    n: np.ndarray
    v: np.ndarray
    v2: np.ndarray
    area: np.ndarray
    frames: int

    def __add__(self, other: "FieldSums") -> "FieldSums":
        return FieldSums(self.grid, self.n + other.n, self.v + other.v, self.v2 + other.v2,
                         self.area + other.area, self.frames + other.frames)

    def fields(self, open_fraction: np.ndarray | None = None) -> "FlowFields":
        """Time averages; ``open_fraction`` [ny, nx] is the part of each cell inside the hopper."""
        with np.errstate(invalid="ignore", divide="ignore"):
            v = self.v / self.n[..., None]
            var = self.v2 / self.n[..., None] - v ** 2
            open_area = self.grid.cell_area * (1.0 if open_fraction is None else open_fraction)
            phi = np.where(open_area > 0, self.area / (max(self.frames, 1) * open_area), np.nan)
        v[self.n == 0] = np.nan
        return FlowFields(self.grid, v[..., 0], v[..., 1], np.sqrt(np.maximum(var, 0.0)).mean(axis=-1), phi,
                          self.n.astype(np.int64), self.frames)


@dataclass(frozen=True)
class FlowFields:
    """Time-averaged fields on ``grid`` (all [ny, nx]).

    vx, vy: mean velocity of the disk samples in the cell (NaN where none); v_rms: the mean
    over x and y of the velocity's standard deviation; phi: packing fraction (area of the
    disks whose centres lie in the cell per frame over the cell's open area); samples: the
    number of (frame, disk) samples; frames: frames averaged.
    """

    grid: Grid
    vx: np.ndarray
    vy: np.ndarray
    v_rms: np.ndarray
    phi: np.ndarray
    samples: np.ndarray
    frames: int


def accumulate_fields(grid: Grid, positions: np.ndarray, velocities: np.ndarray, diameters: np.ndarray,
                      present: np.ndarray) -> FieldSums:
    """Sums over the frames given (see :class:`FieldSums`); centres bin the disks into cells."""
    ny, nx = grid.shape
    use = np.asarray(present, bool)
    cell = grid.cell_index(positions)
    use = use & (cell >= 0) & np.all(np.isfinite(velocities), axis=-1)
    c = cell[use]
    v = velocities[use]
    area = np.broadcast_to(0.25 * math.pi * np.asarray(diameters, dtype=np.float64) ** 2, use.shape)[use]
    m = ny * nx
    n = np.bincount(c, minlength=m).astype(np.float64)
    vs = np.stack([np.bincount(c, weights=v[:, k], minlength=m) for k in range(2)], axis=-1)
    v2 = np.stack([np.bincount(c, weights=v[:, k] ** 2, minlength=m) for k in range(2)], axis=-1)
    a = np.bincount(c, weights=area, minlength=m)
    return FieldSums(grid, n.reshape(ny, nx), vs.reshape(ny, nx, 2), v2.reshape(ny, nx, 2), a.reshape(ny, nx),
                     int(positions.shape[0]))


def open_fraction(grid: Grid, inside, sub: int = 8) -> np.ndarray:
    """[ny, nx] fraction of each cell inside the domain; ``inside(xy [k, 2]) -> bool [k]``
    (e.g. ``SceneGeometry.inside``), sampled on a ``sub`` x ``sub`` sub-grid per cell."""
    ny, nx = grid.shape
    fx = (np.arange(sub) + 0.5) / sub
    xs = grid.x_edges[:-1, None] + np.diff(grid.x_edges)[:, None] * fx[None, :]  # [nx, sub]
    ys = grid.y_edges[:-1, None] + np.diff(grid.y_edges)[:, None] * fx[None, :]  # [ny, sub]
    X = np.broadcast_to(xs[None, :, None, :], (ny, nx, sub, sub))
    Y = np.broadcast_to(ys[:, None, :, None], (ny, nx, sub, sub))
    ok = inside(np.column_stack([X.ravel(), Y.ravel()]))
    return ok.reshape(ny, nx, sub * sub).mean(axis=-1)


# --------------------------------------------------------------------------- v_f(t)
def region_velocity(positions: np.ndarray, velocities: np.ndarray, present: np.ndarray,
                    region: Region) -> tuple[np.ndarray, np.ndarray]:
    """v_f(t) [F, 2] (NaN where the region is empty) and the number of disks used [F].

    v_f(t) = mean of v_i(t) over the disks i present with centres in the closed rectangle
    ``region`` = (x0, x1, y0, y1) at frame t.
    """
    x0, x1, y0, y1 = region
    with np.errstate(invalid="ignore"):
        x, y = positions[..., 0], positions[..., 1]
        inside = np.asarray(present, bool) & (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
    return flow_velocity(velocities, np.all(np.isfinite(velocities), axis=-1), inside)


def flow_velocity(velocities: np.ndarray, valid: np.ndarray, in_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """v_f(t) [F, 2] (NaN where no disk qualifies) and the number of disks used [F].

    v_f(t) = (1/n(t)) sum_i v_i(t) over disks i present in A with a valid velocity.
    """
    use = valid & in_a
    count = use.sum(axis=1)
    total = np.where(use[..., None], velocities, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        v_f = total / count[:, None]
    v_f[count == 0] = np.nan
    return v_f, count


# --------------------------------------------------------------------------- region A
@dataclass(frozen=True)
class RegionEstimate:
    """The analysis region found from the fields, and why.

    region (x0, x1, y0, y1); v_ref: the median of the time-averaged v_y of the region's
    rows; row_deviation, column_deviation: the largest |<v_y> - v_ref| / |v_ref| of the
    region's rows and columns; surface: the free surface of the time-averaged packing
    (top of the rows at >= half the densest row's packing); funnel_top: the funnel's
    upper edge; phi_mean: the mean packing fraction inside the region.
    """

    region: Region
    v_ref: float
    row_deviation: float
    column_deviation: float
    surface: float
    funnel_top: float
    phi_mean: float

    def to_dict(self) -> dict:
        return {"region": list(self.region), "v_ref": self.v_ref, "row_deviation": self.row_deviation,
                "column_deviation": self.column_deviation, "surface": self.surface, "funnel_top": self.funnel_top,
                "phi_mean": self.phi_mean}


def find_analysis_region(fields: FlowFields, *, width: float, funnel_top: float, diameter: float,
                         wall_margin: float = 2.0, surface_margin: float = 2.0, funnel_margin: float = 2.0,
                         tolerance: float = 0.1, min_samples: int = 20, min_side: float = 4.0,
                         dense_fraction: float = 0.5) -> RegionEstimate:
    """The analysis region A from time-averaged fields (documented heuristic, *assumed*).

    The channel is |x| <= width / 2 above ``funnel_top``; d = ``diameter`` (the mean one).

    1. Band: columns of cells lying within |x| <= width/2 - wall_margin d.
    2. Rows: rows of cells with bottom edge >= funnel_top + funnel_margin d; the free surface
       is the top of the contiguous run of rows above the funnel whose packing (mean over
       the band) is >= ``dense_fraction`` times the densest row's; rows must end
       ``surface_margin`` d below it.
    3. Profiles: <v_y>(y) = sample-weighted row means over the band, <v_y>(x) = column
       means over the rows kept; v_ref = the median row mean.  A row (column) is uniform
       when |<v_y> - v_ref| <= tolerance |v_ref| and it holds >= ``min_samples`` samples.
    4. A = the longest run of uniform rows; the band then sheds non-uniform edge columns
       (symmetrically, one at a time), and rows are chosen again for the narrower band.

    Raises ValueError when no region of at least ``min_side`` d a side qualifies, or there
    is no net flow (|v_ref| below 1e-6).
    """
    g = fields.grid
    d = float(diameter)
    half = 0.5 * width - wall_margin * d
    cols = np.flatnonzero((g.x_edges[:-1] >= -half - 1e-9) & (g.x_edges[1:] <= half + 1e-9))
    if len(cols) == 0:
        raise ValueError(f"the channel (width {width:g}) is too narrow for {wall_margin:g} d wall margins")
    above = g.y_edges[:-1] >= funnel_top - 1e-9
    phi_rows = _row_mean(np.nan_to_num(fields.phi[:, cols]), np.ones_like(fields.phi[:, cols]))
    if not np.any(above & (phi_rows > 0)):
        raise ValueError("no disks above the funnel")
    phi_max = float(np.max(phi_rows[above]))
    surface_row = None
    for r in np.flatnonzero(above):
        if phi_rows[r] >= dense_fraction * phi_max:
            surface_row = r
        elif surface_row is not None:
            break
    surface = float(g.y_edges[surface_row + 1])
    rows_ok = above & (g.y_edges[:-1] >= funnel_top + funnel_margin * d - 1e-9) & \
        (g.y_edges[1:] <= surface - surface_margin * d + 1e-9)
    while True:
        info = _best_rows(fields, cols, rows_ok, tolerance, min_samples)
        if info is None:
            raise ValueError("no rows above the funnel and below the surface with a uniform time-averaged v_y "
                             f"(tolerance {tolerance:g})")
        r0, r1, v_ref, row_dev = info
        n_c = fields.samples[r0:r1][:, cols].sum(axis=0)
        vy_c = np.nansum(fields.vy[r0:r1][:, cols] * fields.samples[r0:r1][:, cols], axis=0) / np.maximum(n_c, 1)
        col_dev = np.abs(vy_c - v_ref) / abs(v_ref)
        bad = (col_dev > tolerance) | (n_c < min_samples)
        if not bad.any():
            break
        narrower = cols[1:-1]
        if (bad[0] or bad[-1]) and len(narrower) and \
                g.x_edges[narrower[-1] + 1] - g.x_edges[narrower[0]] >= min_side * d - 1e-9:
            cols = narrower
            continue
        raise ValueError(f"the time-averaged v_y varies across the channel by {float(np.max(col_dev)):.0%} of "
                         f"v_ref = {v_ref:.3g} (tolerance {tolerance:g})")
    x0, x1 = float(g.x_edges[cols[0]]), float(g.x_edges[cols[-1] + 1])
    y0, y1 = float(g.y_edges[r0]), float(g.y_edges[r1])
    if min(x1 - x0, y1 - y0) < min_side * d - 1e-9:
        raise ValueError(f"the uniform-flow region {(x0, x1, y0, y1)} is smaller than {min_side:g} d a side")
    phi_in = fields.phi[r0:r1][:, cols]
    return RegionEstimate((x0, x1, y0, y1), float(v_ref), float(row_dev), float(np.max(col_dev)), surface,
                          float(funnel_top), float(np.nanmean(phi_in)))


def _row_mean(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    w = weights.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(w > 0, (values * weights).sum(axis=1) / w, np.nan)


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


def _best_rows(fields: FlowFields, cols, rows_ok, tolerance, min_samples):
    n_r = fields.samples[:, cols].sum(axis=1)
    vy_r = _row_mean(np.nan_to_num(fields.vy[:, cols]), fields.samples[:, cols].astype(np.float64))
    cand = rows_ok & (n_r >= min_samples)
    if not cand.any():
        return None
    v_ref = float(np.median(vy_r[cand]))
    if not abs(v_ref) > 1e-6:
        raise ValueError(f"no net flow in the channel (median <v_y> = {v_ref:g})")
    dev = np.abs(vy_r - v_ref) / abs(v_ref)
    ok = cand & (dev <= tolerance)
    r0, r1 = longest_true_run(ok)
    if r1 == r0:
        return None
    v_ref = float(np.median(vy_r[r0:r1]))
    return r0, r1, v_ref, float(np.max(np.abs(vy_r[r0:r1] - v_ref) / abs(v_ref)))


# --------------------------------------------------------------------------- steady state
@dataclass(frozen=True)
class SteadyOnset:
    """The end of the filling transient.

    onset: the later of the two series' truncation points (time units); rate_onset,
    vf_onset: MSER-5 truncation points of the outflow rate and of v_y in the region;
    rate, rate_err: the mean outflow rate (disks per time) after ``onset`` and its block
    standard error; vy, vy_err: likewise the mean v_y in the region; batch: batch width.
    """

    onset: float
    rate_onset: float
    vf_onset: float
    rate: float
    rate_err: float
    vy: float
    vy_err: float
    batch: float

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def mser(x: np.ndarray) -> int:
    """MSER truncation index of a series of batch means (White 1997): the d <= n/2 that
    minimises sum_{i >= d} (x_i - mean(x[d:]))^2 / (n - d)^2."""
    x = np.asarray(x, dtype=np.float64)
    n = len(x)
    if n < 4:
        return 0
    best, arg = math.inf, 0
    for d in range(0, n // 2 + 1):
        tail = x[d:]
        m = tail.mean()
        v = float(((tail - m) ** 2).sum()) / (n - d) ** 2
        if v < best:
            best, arg = v, d
    return arg


def steady_onset(times: np.ndarray, exited: np.ndarray, vy_region: np.ndarray, *, batch: float = 1.0,
                 n_blocks: int = 10) -> SteadyOnset:
    """Steady-state onset from the history series (one value per synchronisation).

    times [K] increasing; exited [K] cumulative disks that left; vy_region [K] mean v_y in
    the region (NaN where empty).  Both series are cut into batches of ``batch`` time
    units (batch means: the outflow rate = exits in the batch / batch; the mean v_y), and
    MSER is applied to each (MSER-5 when a batch is 5 synchronisations).  The onset is the
    later truncation point.  Raises ValueError with fewer than 4 batches.
    """
    t = np.asarray(times, dtype=np.float64)
    ex = np.asarray(exited, dtype=np.float64)
    vy = np.asarray(vy_region, dtype=np.float64)
    edges = t[0] + batch * np.arange(int(math.floor((t[-1] - t[0]) / batch + 1e-9)) + 1)
    if len(edges) < 5:
        raise ValueError(f"a history of {t[-1] - t[0]:g} time units is too short for batches of {batch:g}")
    idx = np.searchsorted(t, edges - 1e-9 * batch)
    rate = np.diff(ex[idx]) / batch
    vmeans = np.array([np.nanmean(vy[a:b]) if np.isfinite(vy[a:b]).any() else np.nan
                       for a, b in zip(idx[:-1], idx[1:])])
    d_rate = mser(rate)
    fin = np.isfinite(vmeans)
    d_vf = mser(vmeans[fin])
    vf_start = edges[np.flatnonzero(fin)[d_vf]] if fin.any() else edges[0]
    rate_start = edges[d_rate]
    onset = float(max(rate_start, vf_start))
    k0 = int(np.searchsorted(edges, onset - 1e-9 * batch))
    r_mean, r_err = block_mean(rate[k0:], n_blocks)
    tail = vmeans[k0:]
    v_mean, v_err = block_mean(tail[np.isfinite(tail)], n_blocks)
    return SteadyOnset(onset, float(rate_start), float(vf_start), r_mean, r_err, v_mean, v_err, float(batch))


# --------------------------------------------------------------------------- block averages
def block_mean(x: np.ndarray, n_blocks: int = 10) -> tuple[float, float]:
    """(mean, standard error) of a time series from ``n_blocks`` contiguous block means.

    SE = std(block means, ddof=1) / sqrt(n_blocks); blocks as equal as np.array_split
    makes them; a trailing remainder is shared out.  NaN error with fewer than 2 blocks.
    """
    x = np.asarray(x, dtype=np.float64)
    if len(x) == 0:
        return math.nan, math.nan
    n = max(1, min(int(n_blocks), len(x)))
    means = np.array([b.mean() for b in np.array_split(x, n)])
    err = float(means.std(ddof=1) / math.sqrt(n)) if n >= 2 else math.nan
    return float(x.mean()), err


def discharge_rate(times: np.ndarray, exited: np.ndarray, t_start: float, t_end: float | None = None,
                   n_blocks: int = 10) -> tuple[float, float]:
    """Q = disks leaving per time unit over [t_start, t_end] and its block standard error.

    times [K], exited [K] cumulative.  The interval is cut into ``n_blocks`` equal blocks
    (at the synchronisation times nearest their edges); Q = total exits / duration; the
    error is the standard error of the blocks' rates.
    """
    t = np.asarray(times, dtype=np.float64)
    ex = np.asarray(exited, dtype=np.float64)
    t_end = float(t[-1]) if t_end is None else float(t_end)
    edges = np.linspace(t_start, t_end, n_blocks + 1)
    idx = np.clip(np.searchsorted(t, edges - 1e-9), 0, len(t) - 1)
    dt = t[idx[-1]] - t[idx[0]]
    if not dt > 0:
        raise ValueError(f"no time between t = {t_start:g} and {t_end:g}")
    q = float((ex[idx[-1]] - ex[idx[0]]) / dt)
    rates = np.diff(ex[idx]) / np.diff(t[idx])
    err = float(rates.std(ddof=1) / math.sqrt(len(rates))) if len(rates) >= 2 else math.nan
    return q, err
