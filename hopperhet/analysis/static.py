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
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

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


def static_map(tau: np.ndarray, origins: Origins, region, cell: float) -> StaticMap:
    """The time-averaged map of ``tau`` [n_items, nr] over ``region`` (module docstring)."""
    x0, x1, y0, y1 = region
    xe, ye = _edges(x0, x1, cell), _edges(y0, y1, cell)
    nx, ny = len(xe) - 1, len(ye) - 1
    ix = np.clip(np.searchsorted(xe, origins.position[:, 0], side="right") - 1, 0, nx - 1)
    iy = np.clip(np.searchsorted(ye, origins.position[:, 1], side="right") - 1, 0, ny - 1)
    flat = iy * nx + ix
    nr = tau.shape[1]
    finite = np.isfinite(tau)
    values = np.full((ny * nx, nr), np.nan)
    explained = np.full(nr, np.nan)
    per_item = np.full(tau.shape, np.nan)
    for q in range(nr):
        ok = finite[:, q]
        if not ok.any():
            continue
        sums = np.bincount(flat[ok], weights=tau[ok, q], minlength=nx * ny)
        counts = np.bincount(flat[ok], minlength=nx * ny)
        with np.errstate(invalid="ignore", divide="ignore"):
            values[:, q] = np.where(counts > 0, sums / counts, np.nan)
        per_item[ok, q] = values[flat[ok], q]
        var = float(np.var(tau[ok, q]))
        if var > 0:
            explained[q] = 1.0 - float(np.var(tau[ok, q] - per_item[ok, q])) / var
    return StaticMap(values.reshape(ny, nx, nr), xe, ye, explained, per_item)


def remove_static(tau: np.ndarray, smap: StaticMap) -> np.ndarray:
    """tau' = tau - the map at each sample's cell (censored entries stay NaN)."""
    return tau - smap.per_item
