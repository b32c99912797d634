"""Power-law fits y = A t^alpha by least squares on log y against log t."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PowerLawFit:
    """alpha and A of y = A t^alpha; ``window`` = (first, last) t actually used; ``n_points``."""

    exponent: float
    prefactor: float
    window: tuple[float, float]
    n_points: int


NO_FIT = PowerLawFit(math.nan, math.nan, (math.nan, math.nan), 0)


def fit_power_law(t: np.ndarray, y: np.ndarray, window: tuple[float, float], min_points: int = 3) -> PowerLawFit:
    """Fit log y = log A + alpha log t over the points with window[0] <= t <= window[1].

    Points with non-finite or non-positive t or y are dropped.  Fewer than ``min_points``
    usable points give :data:`NO_FIT` (NaN).  Ordinary least squares, unweighted.
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    lo, hi = window
    with np.errstate(invalid="ignore"):
        use = np.isfinite(t) & np.isfinite(y) & (t > 0) & (y > 0) & (t >= lo) & (t <= hi)
    if use.sum() < min_points:
        return NO_FIT
    x, z = np.log(t[use]), np.log(y[use])
    xm, zm = x.mean(), z.mean()
    sxx = ((x - xm) ** 2).sum()
    if sxx <= 0:
        return NO_FIT
    alpha = float(((x - xm) * (z - zm)).sum() / sxx)
    return PowerLawFit(alpha, float(math.exp(zm - alpha * xm)), (float(t[use].min()), float(t[use].max())),
                       int(use.sum()))
