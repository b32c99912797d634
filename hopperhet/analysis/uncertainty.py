"""Error bars: block jackknife over time origins, and the combination of independent runs.

Jackknife: the origins are cut into ``n_blocks`` contiguous blocks.  Leaving block b out
gives m2_(-b) = (N - N_b) / (D - D_b) from the per-block sums (and the null's m2 from its
per-block expected numerators), hence xi_(-b)(r), xi_excess_(-b)(r), r_c(-b) and xi*_(-b).  For any of these theta,

    SE(theta) = sqrt((n - 1) / n * sum_b (theta_(-b) - mean_b theta_(-b))^2)

Blocks of consecutive origins keep the error honest when neighbouring origins are
correlated (origins closer than the relaxation time share trajectory segments).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .coarse import CoarseSums, xi_of_r, xi_peak
from .significance import estimate_peak


def block_of_origin(n_t0: int, n_blocks: int) -> tuple[np.ndarray, int]:
    """([n_t0] block index of each origin, number of blocks used = min(n_blocks, n_t0))."""
    n = max(1, min(int(n_blocks), int(n_t0)))
    out = np.empty(n_t0, np.int32)
    for b, idx in enumerate(np.array_split(np.arange(n_t0), n)):
        out[idx] = b
    return out, n


@dataclass(frozen=True)
class JackknifeErrors:
    """Jackknife standard errors (NaN with < 2 blocks): ``xi`` and ``xi_excess`` [nr]; the
    corrected peak's ``r_c``, ``xi_star``, ``xi_excess_star``
    (:func:`hopperhet.analysis.significance.estimate_peak` on the same valid r); the paper's
    raw peak of xi over the whole grid, ``r_c_raw`` and ``xi_star_raw``."""

    xi: np.ndarray
    xi_excess: np.ndarray
    r_c: float
    xi_star: float
    xi_excess_star: float
    r_c_raw: float
    xi_star_raw: float


def jackknife(sums: CoarseSums, r: np.ndarray, l_values: np.ndarray, valid: np.ndarray) -> JackknifeErrors:
    """Leave-one-block-out errors of xi(r), xi_excess(r) and both peaks (module docstring).

    ``valid`` [nr] bool: the r where the corrected peak is looked for (fixed from all blocks).
    """
    n = sums.numerator.shape[0]
    nr = sums.numerator.shape[1]
    if n < 2:
        nan = math.nan
        return JackknifeErrors(np.full(nr, nan), np.full(nr, nan), nan, nan, nan, nan, nan)
    rows = {k: [] for k in ("xi", "excess", "r_c", "star", "excess_star", "r_c_raw", "star_raw")}
    for b in range(n):
        keep = np.ones(n, bool)
        keep[b] = False
        xi_b = xi_of_r(sums.m2(keep), l_values)
        null_b = xi_of_r(sums.m2(keep, null=True), l_values)
        raw = xi_peak(r, xi_b)
        est = estimate_peak(r, xi_b, null_b, valid)
        for key, value in (("xi", xi_b), ("excess", xi_b - null_b), ("r_c", est.r_c), ("star", est.xi_star),
                           ("excess_star", est.xi_excess_star), ("r_c_raw", raw.r_c), ("star_raw", raw.xi_star)):
            rows[key].append(value)
    se = {k: _se(np.array(v)) for k, v in rows.items()}
    return JackknifeErrors(se["xi"], se["excess"], float(se["r_c"]), float(se["star"]), float(se["excess_star"]),
                           float(se["r_c_raw"]), float(se["star_raw"]))


def _se(samples: np.ndarray) -> np.ndarray:
    n = samples.shape[0]
    with np.errstate(invalid="ignore"):
        dev = samples - samples.mean(axis=0)
        return np.sqrt((n - 1) / n * (dev ** 2).sum(axis=0))


@dataclass(frozen=True)
class RunCombination:
    """r_c and xi* combined over independent runs.

    ``r_c``/``xi_star`` are inverse-variance weighted means when every run has a finite,
    positive error (``method = "inverse_variance"``), with error 1/sqrt(sum w); otherwise
    plain means with the standard error of the scatter (``method = "mean"``; error NaN for
    one run).  ``*_scatter_err`` is always the scatter's standard error std/sqrt(n).
    """

    n_runs: int
    r_c: float
    r_c_err: float
    xi_star: float
    xi_star_err: float
    r_c_scatter_err: float
    xi_star_scatter_err: float
    method: str


def _combine(values: np.ndarray, errors: np.ndarray) -> tuple[float, float, float, str]:
    values = np.asarray(values, dtype=np.float64)
    errors = np.asarray(errors, dtype=np.float64)
    n = len(values)
    scatter = float(np.std(values, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    if n and np.all(np.isfinite(errors)) and np.all(errors > 0) and np.all(np.isfinite(values)):
        w = 1.0 / errors ** 2
        return float((w * values).sum() / w.sum()), float(1.0 / math.sqrt(w.sum())), scatter, "inverse_variance"
    return float(np.mean(values)) if n else math.nan, scatter, scatter, "mean"


def combine_runs(results: Sequence) -> RunCombination:
    """Combine independent runs' :class:`~hopperhet.analysis.results.AnalysisResult` (or any
    objects with ``r_c``, ``r_c_err``, ``xi_star``, ``xi_star_err``)."""
    if not results:
        raise ValueError("combine_runs needs at least one result")
    rc, rc_e, rc_s, m1 = _combine([r.r_c for r in results], [r.r_c_err for r in results])
    xs, xs_e, xs_s, m2 = _combine([r.xi_star for r in results], [r.xi_star_err for r in results])
    method = m1 if m1 == m2 else f"r_c: {m1}, xi_star: {m2}"
    return RunCombination(len(results), rc, rc_e, xs, xs_e, rc_s, xs_s, method)
