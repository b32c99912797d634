"""Mean squared flow-subtracted displacement, by group of disks.

For a lag of m frames and an origin t0 the sample set is the disks in A at t0 that are
still followed at t0 + m (segment end >= t0 + m; see :mod:`hopperhet.analysis.flow`):

    MSD_g(m; t0) = mean over those disks in group g of |R_i(t0, t0 + m)|^2
    MSD_g(m)     = mean over the origins t0 with at least one sample of MSD_g(m; t0)

(the paper's "average over all particles in a snapshot at time t0, then average over all
snapshots t0").  ``count`` is the total number of (t0, disk) samples behind each lag.  The
lag time is the mean over origins of t_{t0+m} - t_{t0} (= m dt for uniform snapshots).

R is read as a difference of segment-wise running sums (C restarts at 0 wherever a segment
breaks), so each sample costs O(nlag) rather than O(max lag); the rounding differs from a
running sum from t0 by about 1e-16 |C| / |R|.  Groups are bit flags per item:
:data:`GROUPS` in order.  The kernel runs in parallel over origins; each origin handles
its disks serially and writes only its own row, so results do not depend on the thread
count.
"""

import functools

import numpy as np

from ._taichi import ensure_taichi
from .origins import Origins

GROUPS = ("all", "slow", "fast", "hh_slow", "hh_fast")


@functools.cache
def _kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def accumulate_msd(cumulative: nd(dtype=ti.f64, ndim=3), frame: nd(dtype=ti.i32, ndim=1),
                       disk: nd(dtype=ti.i32, ndim=1), end: nd(dtype=ti.i32, ndim=1),
                       groups: nd(dtype=ti.i32, ndim=1), offsets: nd(dtype=ti.i32, ndim=1),
                       lags: nd(dtype=ti.i32, ndim=1), sums: nd(dtype=ti.f64, ndim=3),
                       counts: nd(dtype=ti.i64, ndim=3)):
        n_t0 = offsets.shape[0] - 1
        nlag = lags.shape[0]
        ng = sums.shape[1]
        for t in range(n_t0):
            for g in range(ng):
                for m in range(nlag):
                    sums[t, g, m] = 0.0
                    counts[t, g, m] = 0
            for k in range(offsets[t], offsets[t + 1]):
                a = frame[k]
                i = disk[k]
                e = end[k]
                bits = groups[k]
                m = 0
                while m < nlag and a + lags[m] <= e:
                    dx = cumulative[i, a + lags[m], 0] - cumulative[i, a, 0]
                    dy = cumulative[i, a + lags[m], 1] - cumulative[i, a, 1]
                    s2 = dx * dx + dy * dy
                    for g in range(ng):
                        if (bits >> g) & 1:
                            sums[t, g, m] += s2
                            counts[t, g, m] += 1
                    m += 1

    return accumulate_msd


def lag_frames(max_lag: int, points_per_decade: int = 20) -> np.ndarray:
    """Quasi-logarithmic integer lags 1..max_lag [nlag] i32: unique rounded 10^(k/points_per_decade)."""
    max_lag = max(int(max_lag), 1)
    n = int(np.ceil(np.log10(max_lag) * points_per_decade)) + 1
    lags = np.unique(np.round(np.logspace(0.0, np.log10(max_lag), max(n, 1))).astype(np.int64))
    lags = lags[(lags >= 1) & (lags <= max_lag)]
    if lags[-1] != max_lag:
        lags = np.append(lags, max_lag)
    return lags.astype(np.int32)


def lag_times(times: np.ndarray, t0_frames: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """[nlag] mean over origins (with t0 + m inside the record) of t_{t0+m} - t_{t0}."""
    out = np.full(len(lags), np.nan)
    n = len(times)
    for k, m in enumerate(lags):
        a = t0_frames[t0_frames + m < n]
        if a.size:
            out[k] = float(np.mean(times[a + m] - times[a]))
    return out


def group_msd(cumulative: np.ndarray, origins: Origins, groups: np.ndarray, lags: np.ndarray,
              n_groups: int = len(GROUPS)) -> tuple[np.ndarray, np.ndarray]:
    """(msd [n_groups, nlag], count [n_groups, nlag] i64): see the module docstring.

    ``cumulative`` [N, F, 2] segment-wise running sums of the flow-subtracted steps (see
    :func:`hopperhet.analysis.flow.segment_cumsum`), so R_i(t0, t0 + m) = C[i, t0 + m] - C[i, t0]
    inside a followed segment: O(nlag) work per sample; ``groups`` [n_items] i32 bit flags (bit g =
    member of group g); ``lags`` [nlag] strictly increasing frame lags >= 1.  MSD is NaN
    where a group has no sample.
    """
    lags = np.ascontiguousarray(lags, dtype=np.int32)
    if lags.ndim != 1 or lags.size == 0 or lags[0] < 1 or np.any(np.diff(lags) <= 0):
        raise ValueError("lags must be strictly increasing frame lags >= 1")
    n_t0 = origins.n_t0
    sums = np.zeros((n_t0, n_groups, lags.size))
    counts = np.zeros((n_t0, n_groups, lags.size), np.int64)
    if origins.n_items and n_t0:
        _kernel()(np.ascontiguousarray(cumulative), origins.frame, origins.disk, origins.end,
                  np.ascontiguousarray(groups, dtype=np.int32), origins.offsets, lags, sums, counts)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_origin = sums / counts
    have = counts > 0
    n_origins = have.sum(axis=0)
    total = np.where(have, per_origin, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        msd = total / n_origins
    msd[n_origins == 0] = np.nan
    return msd, counts.sum(axis=0)
