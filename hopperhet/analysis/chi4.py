"""The self-overlap Q(t) at a probe length a and its four-point susceptibility chi_4(t).

For an origin t0 and a disk i in A at t0 (an *item*, as for tau_R), followed with the same
flow-subtracted steps and up to the same segment end:

    q_i(t0, t) = 1  if |R_i(t0, t0 + t)| < a,  else 0        (R: the running sum of steps)

known while the disk is followed (t0 + t at or before its segment end), unknown after (the
item is then *censored* at that lag).  With n_o(t) the items of origin o known at lag t,

    Q_o(t)   = (1 / n_o(t)) sum_i q_i(t0_o, t)
    Q(t)     = sum_o n_o Q_o / sum_o n_o                       (the mean overlap)
    chi_4(t) = sum_o n_o (Q_o - Q)^2 / (number of origins with n_o(t) > 0)

so that for independent disks chi_4 = <Q (1 - Q)> (the binomial variance times n, over n) and
collective, spatially correlated relaxation makes it larger (Toninelli et al., PRE 71,
041505, 2005).  The peak of chi_4(t) gives the time t* of the most heterogeneous relaxation
at scale a and its height the number of disks relaxing together.  The fraction of items
censored at each lag is returned beside it; where it is large, Q(t) is biased towards the
disks that stay in A, as tau_R is.  The error of chi_4 is a jackknife over blocks of
consecutive origins.  Like any variance about a mean taken from the same samples, chi_4 is
biased low where the origins are few independent stretches of the record: by about 15% for
independent walkers at a lag of a third of a 400-frame record sampled every 7 frames, by a
few per cent at lags of a tenth of it (tests/test_analysis_chi4.py).

Its length: the analysis coarse-grains the overlap field q_i(t0, t*) at the peak like tau_R
(the same boxes, m2(l), xi_4 = the integral of m2 over l, its permutation null and the excess
xi_4 - xi_4,null, on every m-th origin as the null's samples), so that xi_4 stands beside xi*.

The Taichi kernel walks each item forward once, parallel over items, each writing only its
own row, so the result does not depend on the thread count.
"""

import functools
from dataclasses import dataclass

import numpy as np

from ._taichi import ensure_taichi
from .msd import lag_times
from .origins import Origins

#: q value of an item at a lag past its segment end.
UNKNOWN = -1


@functools.cache
def _kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def walk_overlap(steps: nd(dtype=ti.f64, ndim=3), frame: nd(dtype=ti.i32, ndim=1),
                     disk: nd(dtype=ti.i32, ndim=1), end: nd(dtype=ti.i32, ndim=1),
                     lags: nd(dtype=ti.i32, ndim=1), a2: nd(dtype=ti.f64, ndim=1), q: nd(dtype=ti.i8, ndim=3)):
        nlag = lags.shape[0]
        na = a2.shape[0]
        for k in range(frame.shape[0]):
            f0 = frame[k]
            i = disk[k]
            e = end[k]
            rx = ti.cast(0.0, ti.f64)
            ry = ti.cast(0.0, ti.f64)
            f = f0
            for m in range(nlag):
                target = f0 + lags[m]
                if target > e:
                    for b in range(na):
                        q[k, b, m] = ti.cast(UNKNOWN, ti.i8)
                else:
                    while f < target:
                        f += 1
                        rx += steps[i, f, 0]
                        ry += steps[i, f, 1]
                    d2 = rx * rx + ry * ry
                    for b in range(na):
                        q[k, b, m] = ti.cast(ti.select(d2 < a2[b], 1, 0), ti.i8)

    return walk_overlap


@functools.cache
def _count_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def overlap_counts(q: nd(dtype=ti.i8, ndim=2), offsets: nd(dtype=ti.i32, ndim=1),
                       known: nd(dtype=ti.i64, ndim=2), ones: nd(dtype=ti.i64, ndim=2)):
        nlag = q.shape[1]
        for o in range(offsets.shape[0] - 1):  # one origin per work item
            for m in range(nlag):
                known[o, m] = 0
                ones[o, m] = 0
            for k in range(offsets[o], offsets[o + 1]):
                for m in range(nlag):
                    v = q[k, m]
                    known[o, m] += ti.select(v >= 0, 1, 0)
                    ones[o, m] += ti.select(v == 1, 1, 0)

    return overlap_counts


def overlap_counts(q: np.ndarray, origins: Origins) -> tuple[np.ndarray, np.ndarray]:
    """(known, ones) [n_o, nlag] i64: per origin and lag, the items of ``q`` [n_items, nlag] that
    are known (q >= 0) and those that overlap (q = 1)."""
    q = np.ascontiguousarray(q, dtype=np.int8)
    known = np.zeros((origins.n_t0, q.shape[1]), np.int64)
    ones = np.zeros_like(known)
    if origins.n_t0 and q.shape[1]:
        _count_kernel()(q, origins.offsets, known, ones)
    return known, ones


def self_overlap(steps: np.ndarray, origins: Origins, a, lags: np.ndarray) -> np.ndarray:
    """q [n_items, na, nlag] i8 for the probe lengths ``a`` [na] (a number: na = 1): 1 where item
    k's disk is within a of its t0 position ``lags[m]`` frames later, 0 where it is not,
    :data:`UNKNOWN` past its segment end.  One walk per item serves every a.

    ``steps`` [N, F, 2] flow-subtracted steps (disk-major, as for :func:`first_passage_times`);
    ``lags`` [nlag] strictly increasing positive frame counts.
    """
    lags = np.ascontiguousarray(lags, dtype=np.int32)
    if lags.ndim != 1 or lags.size == 0 or np.any(lags <= 0) or np.any(np.diff(lags) <= 0):
        raise ValueError("lags must be a non-empty, strictly increasing grid of positive frame counts")
    a = np.atleast_1d(np.asarray(a, dtype=np.float64))
    if a.ndim != 1 or a.size == 0 or not np.all(np.isfinite(a) & (a > 0)):
        raise ValueError(f"a = {a.tolist()!r}: expected positive probe lengths")
    q = np.full((origins.n_items, a.size, lags.size), UNKNOWN, dtype=np.int8)
    if origins.n_items == 0:
        return q
    if steps.size >= 2**31 or q.size >= 2**31:
        raise ValueError("arrays beyond 2^31 elements are not supported by the kernels; use fewer frames")
    _kernel()(np.ascontiguousarray(steps), origins.frame, origins.disk, origins.end, lags,
              np.ascontiguousarray(a * a), q)
    return q


@dataclass(frozen=True)
class Chi4:
    """Q(t), chi_4(t) and their support on a lag grid (module docstring).

    ``lag`` [nlag] frames; ``lag_time`` [nlag] their mean duration; ``Q``, ``chi4``,
    ``chi4_err`` [nlag]; ``censored`` [nlag] the share of items unknown at each lag;
    ``peak``: the lag index of chi_4's largest value among lags with ``censored <= c_max``
    (-1 when none), ``t_star`` and ``chi4_star`` its time and height.
    """

    a: float
    lag: np.ndarray
    lag_time: np.ndarray
    Q: np.ndarray
    chi4: np.ndarray
    chi4_err: np.ndarray
    censored: np.ndarray
    c_max: float
    peak: int
    t_star: float
    chi4_star: float


def _chi4_of(known: np.ndarray, ones: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Q, chi_4) [nlag] from per-origin known counts and overlap sums [n_o, nlag]."""
    with np.errstate(invalid="ignore", divide="ignore"):
        q_o = ones / known
        Q = ones.sum(axis=0) / known.sum(axis=0)
        dev = np.where(known > 0, known * (q_o - Q) ** 2, 0.0)
        return Q, dev.sum(axis=0) / (known > 0).sum(axis=0)


def chi4(q: np.ndarray, origins: Origins, times: np.ndarray, lags: np.ndarray, a: float, *,
         c_max: float = 0.5, n_blocks: int = 10) -> Chi4:
    """Q(t) and chi_4(t) at one probe length from its overlaps ``q`` [n_items, nlag] (a slice
    ``[:, b, :]`` of :func:`self_overlap`'s; module docstring), with a jackknife error over
    ``n_blocks`` blocks of consecutive origins."""
    lags = np.asarray(lags, dtype=np.int64)
    known, ones = (c.astype(np.float64) for c in overlap_counts(q, origins))  # [n_o, nlag]
    n_o = origins.n_t0
    Q, chi = _chi4_of(known, ones)
    blocks = np.array_split(np.arange(n_o), max(min(n_blocks, n_o), 1))
    err = np.full(lags.size, np.nan)
    if len(blocks) > 1:
        keep = np.ones(n_o, bool)
        jack = []
        for b in blocks:
            keep[:] = True
            keep[b] = False
            jack.append(_chi4_of(known[keep], ones[keep])[1])
        jack = np.asarray(jack)
        g = len(blocks)
        err = np.sqrt((g - 1) / g * ((jack - jack.mean(axis=0)) ** 2).sum(axis=0))
    n_items = max(origins.n_items, 1)
    censored = 1.0 - known.sum(axis=0) / n_items
    lag_time = lag_times(np.asarray(times, dtype=np.float64), origins.t0_frames, lags)
    ok = np.isfinite(chi) & (censored <= c_max)
    peak = int(np.flatnonzero(ok)[np.argmax(chi[ok])]) if ok.any() else -1
    return Chi4(a=float(a), lag=lags, lag_time=lag_time, Q=Q, chi4=chi, chi4_err=err, censored=censored,
                c_max=float(c_max), peak=peak, t_star=float(lag_time[peak]) if peak >= 0 else float("nan"),
                chi4_star=float(chi[peak]) if peak >= 0 else float("nan"))
