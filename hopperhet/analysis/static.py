"""The static part of the mobility: the time-averaged tau_R(r) map over A.

A disk that starts near the bottom of A in a hopper relaxes faster, on average, than one near
the top, at every t0: that is a property of the place (a mobility gradient set by the
geometry), not a fluctuation that comes and goes.  Coarse graining cannot tell it from
dynamical heterogeneity, so it inflates m2 at every l.  This module measures it and, on
request, removes it:

    map(r; cell)  = mean of tau_R^j(r; t0) over every uncensored (t0, j) whose position at
                    t0 lies in the cell (square cells of side ``cell`` d tiling A from its
                    lower left corner; the last row and column may be cut by A's edge)
    tau'^i(r; t0) = tau_R^i(r; t0) - map(r; cell of i at t0)

and the share of the single-disk variance the map explains,
R^2(r) = 1 - var(tau - map) / var(tau), over the uncensored samples.  The subtraction is
reported as its own estimate (``AnalysisResult.static_removed``), never in place of the
plain one.
"""
import functools
import math
from dataclasses import dataclass

import numpy as np

from ._taichi import ensure_taichi
from .origins import Origins


@dataclass(frozen=True)
class StaticMap:
    """``values`` [ny, nx, nr] the map (NaN where a cell has no sample), ``x_edges``
    [nx + 1], ``y_edges`` [ny + 1], ``explained`` [nr] R^2, ``per_item`` [n_items, nr] the
    map at each sample's cell."""

    values: np.ndarray
    x_edges: np.ndarray
    y_edges: np.ndarray
    explained: np.ndarray
    per_item: np.ndarray


def _edges(lo: float, hi: float, cell: float) -> np.ndarray:
    n = max(1, int(math.ceil((hi - lo) / cell - 1e-9)))
    edges = lo + cell * np.arange(n + 1)
    edges[-1] = hi
    return edges


@functools.cache
def _kernels():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.func
    def cell_of(x: ti.f64, edges: ti.template(), n: ti.i32) -> ti.i32:
        """np.searchsorted(edges, x, side="right") - 1, clipped to [0, n - 1]: the edges at or below x, less one."""
        c = -1
        for e in range(n + 1):
            if edges[e] <= x:
                c += 1
        return ti.max(0, ti.min(c, n - 1))

    @ti.kernel
    def cells(position: nd(dtype=ti.f64, ndim=2), xe: nd(dtype=ti.f64, ndim=1), ye: nd(dtype=ti.f64, ndim=1),
              flat: nd(dtype=ti.i32, ndim=1)):
        nx = xe.shape[0] - 1
        ny = ye.shape[0] - 1
        for k in range(position.shape[0]):
            flat[k] = cell_of(position[k, 1], ye, ny) * nx + cell_of(position[k, 0], xe, nx)

    @ti.kernel
    def sums(tau: nd(dtype=ti.f64, ndim=2), flat: nd(dtype=ti.i32, ndim=1), total: nd(dtype=ti.f64, ndim=2),
             count: nd(dtype=ti.i64, ndim=2)):
        inf = ti.cast(ti.math.inf, ti.f64)
        ti.loop_config(serialize=True)  # in item order, as np.bincount adds its weights: the same sums to the bit
        for k in range(tau.shape[0]):
            c = flat[k]
            for q in range(tau.shape[1]):
                v = tau[k, q]
                if ti.abs(v) < inf:  # finite (NaN fails too)
                    total[c, q] = total[c, q] + v
                    count[c, q] = count[c, q] + 1

    @ti.kernel
    def lookup(tau: nd(dtype=ti.f64, ndim=2), flat: nd(dtype=ti.i32, ndim=1), values: nd(dtype=ti.f64, ndim=2),
               per_item: nd(dtype=ti.f64, ndim=2)):
        inf = ti.cast(ti.math.inf, ti.f64)
        for k in range(tau.shape[0]):
            c = flat[k]
            for q in range(tau.shape[1]):
                v = ti.cast(ti.math.nan, ti.f64)
                if ti.abs(tau[k, q]) < inf:
                    v = values[c, q]
                per_item[k, q] = v

    return cells, sums, lookup


def static_map(tau: np.ndarray, origins: Origins, region, cell: float, *, explained: bool = True) -> StaticMap:
    """The time-averaged map of ``tau`` [n_items, nr] over ``region`` (module docstring).

    Taichi kernels find each sample's cell (in parallel), add the samples per cell in item
    order (one thread: np.bincount's sums to the bit) and read the map back at each sample.
    A sample's cell is the last whose lower edge is at or below its position (clipped into A:
    the samples lie in A).  ``explained=False`` leaves R^2 NaN and skips its two variances."""
    x0, x1, y0, y1 = region
    xe, ye = _edges(x0, x1, cell), _edges(y0, y1, cell)
    nx, ny = len(xe) - 1, len(ye) - 1
    tau = np.ascontiguousarray(tau, dtype=np.float64)
    n, nr = tau.shape
    total = np.zeros((ny * nx, nr))
    count = np.zeros((ny * nx, nr), np.int64)
    per_item = np.empty(tau.shape)
    if n:
        cells, sums, lookup = _kernels()
        flat = np.empty(n, np.int32)
        cells(np.ascontiguousarray(origins.position, dtype=np.float64), xe, ye, flat)
        sums(tau, flat, total, count)
    with np.errstate(invalid="ignore", divide="ignore"):
        values = np.where(count > 0, total / count, np.nan)
    if n:
        lookup(tau, flat, values, per_item)
    r2 = np.full(nr, np.nan)
    if explained:
        finite = np.isfinite(tau)
        for q in range(nr):
            ok = finite[:, q]
            var = float(np.var(tau[ok, q])) if ok.any() else 0.0
            if var > 0:
                r2[q] = 1.0 - float(np.var(tau[ok, q] - per_item[ok, q])) / var
    return StaticMap(values.reshape(ny, nx, nr), xe, ye, r2, per_item)


def remove_static(tau: np.ndarray, smap: StaticMap) -> np.ndarray:
    """tau' = tau - the map at each sample's cell (censored entries stay NaN)."""
    return tau - smap.per_item
