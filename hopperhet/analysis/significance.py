"""r_c and xi* where they can be measured: the censoring bound, the null and the peak's test.

MODEL.md ("Censoring and the null"): xi(r) rises with the censored fraction c(r) even for
spatially random tau_R, so the peak that defines r_c is looked for in the excess over the
permutation null, and only where few samples are censored:

* the valid r are those with c(r) <= c_max (c is non-decreasing in r, so they are the start
  of the grid up to r_valid);
* r_c is the argmax of xi_excess(r) = xi(r) - xi_null(r) over the valid r, refined by the
  parabola through the grid peak and its neighbours (:func:`hopperhet.analysis.coarse.xi_peak`);
  xi* = xi at r_c and xi_excess* = xi_excess at r_c (the parabolas through the same three
  grid points; the grid values when the peak is not refined);
* ``r_c_valid`` is true only when at least 3 r are valid, the grid peak is strictly inside
  them, and xi_excess at the grid peak exceeds twice the combined error
  sqrt(SE_jackknife(xi_excess)^2 + sd_null^2) there.  Otherwise r_c and xi* are bounds:
  ``bound`` = "lower" (the peak is at r_valid: r_c >= r_c reported), "upper" (at the first r:
  r_c <= it) or "none" (no significant excess: r_c is not determined, xi_excess* is at most
  twice its error), and ``reason`` says which condition failed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .coarse import xi_peak


def valid_r(censored_fraction: np.ndarray, c_max: float) -> np.ndarray:
    """[nr] bool: c(r) <= c_max (NaN: not valid)."""
    c = np.asarray(censored_fraction, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.isfinite(c) & (c <= c_max)


def _parabola_at(x: np.ndarray, y: np.ndarray, at: float) -> float:
    """The parabola through three points (x, y), evaluated at ``at``."""
    x0, x1, x2 = x
    y0, y1, y2 = y
    return float(y0 * (at - x1) * (at - x2) / ((x0 - x1) * (x0 - x2))
                 + y1 * (at - x0) * (at - x2) / ((x1 - x0) * (x1 - x2))
                 + y2 * (at - x0) * (at - x1) / ((x2 - x0) * (x2 - x1)))


@dataclass(frozen=True)
class PeakEstimate:
    """The corrected peak (module docstring).  ``index`` is the grid peak's index in the full
    r grid (-1 if none); ``r_valid`` the largest valid r (NaN if none)."""

    r_c: float
    r_c_grid: float
    xi_star: float
    xi_excess_star: float
    index: int
    n_valid: int
    r_valid: float
    valid: bool
    bound: str
    reason: str


def estimate_peak(r: np.ndarray, xi: np.ndarray, xi_null: np.ndarray, valid: np.ndarray,
                  excess_err: np.ndarray | None = None, null_sd: np.ndarray | None = None) -> PeakEstimate:
    """The peak of xi_excess over the valid r and its test (module docstring).

    Without ``excess_err`` the significance condition is not tested (``valid`` then only
    says where the peak lies; used for the jackknife's leave-one-out estimates).
    """
    r = np.asarray(r, dtype=np.float64)
    excess = np.asarray(xi, dtype=np.float64) - np.asarray(xi_null, dtype=np.float64)
    use = np.asarray(valid, bool) & np.isfinite(excess)
    idx = np.nonzero(use)[0]
    n_valid = int(idx.size)
    r_valid = float(r[idx[-1]]) if n_valid else math.nan
    if n_valid == 0:
        return PeakEstimate(math.nan, math.nan, math.nan, math.nan, -1, 0, math.nan, False, "none",
                            "no r has a censored fraction c(r) <= c_max")
    peak = xi_peak(r[idx], excess[idx])
    k = peak.index
    full = int(idx[k])
    if peak.refined:
        tri = idx[k - 1:k + 2]
        xi_star = _parabola_at(r[tri], np.asarray(xi, dtype=np.float64)[tri], peak.r_c)
    else:
        xi_star = float(xi[full])
    interior = 0 < k < n_valid - 1
    bound, reason = "", ""
    if n_valid < 3:
        bound, reason = "none", f"only {n_valid} r value(s) have c(r) <= c_max (up to r = {r_valid:g})"
    elif not interior:
        if k == n_valid - 1:
            bound = "lower"
            reason = (f"xi_excess is largest at the last valid r = {r_valid:g} (c(r) <= c_max ends there"
                      f"{'' if r_valid < r[-1] else ', with the grid'}): r_c >= {r_valid:g}")
        else:
            bound = "upper"
            reason = f"xi_excess is largest at the first r = {r[idx[0]]:g}: r_c <= {r[idx[0]]:g}"
    elif excess_err is not None:
        err = float(excess_err[full])
        sd = 0.0 if null_sd is None or not math.isfinite(float(null_sd[full])) else float(null_sd[full])
        combined = math.sqrt(err * err + sd * sd) if math.isfinite(err) else math.nan
        if not excess[full] > 2.0 * combined:
            bound = "none"
            reason = (f"xi_excess = {excess[full]:.3g} at r = {r[full]:g} is not above twice its error "
                      f"{combined:.3g}: no significant peak")
    return PeakEstimate(peak.r_c, peak.r_c_grid, xi_star, peak.xi_star, full, n_valid, r_valid,
                        bound == "" and excess_err is not None, bound or "", reason)
