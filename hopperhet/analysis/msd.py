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
:data:`GROUPS` in order.

The kernel runs in parallel over blocks of consecutive origins; each block writes only its
own origins' rows of the per-origin sums.  Inside a block the disks are taken in tiles of
a few disks whose rows of C (contiguous, F frames each) stay in cache while every origin
of the block reads them, and a few lags share each pass over a tile's samples.  The sum
for one (origin, group, lag) carries over from tile to tile, so it always runs over the
disks in increasing order, one f64 addition at a time: results do not depend on the
thread count, the block or the tile size.
"""

import functools

import numpy as np

from ._taichi import ensure_taichi
from .origins import Origins

GROUPS = ("all", "slow", "fast", "hh_slow", "hh_fast")


#: Bytes of ``cumulative`` per disk tile (tile rows of F frames x 2 f64, 4..64 disks): what
#: stays in cache (the L2) while the origins of a block read it.
TILE_BYTES = 2 << 20
#: Lags per pass over a tile's samples (independent sums that share the sample's loads):
#: one group without bit tests, and with them (fewer: compile time grows with lags x groups).
LAG_GROUP = 4
LAG_GROUP_BITS = 2


@functools.cache
def _kernel(n_groups: int, test_bits: bool, lag_group: int):
    """The accumulation kernel for ``n_groups`` groups; without ``test_bits`` every item is
    taken to be in group 0 (the caller has checked), so there is no bit test."""
    ti = ensure_taichi()
    nd = ti.types.ndarray
    ng, nq = n_groups, lag_group
    never = 2**31 - 1  # a frame no segment reaches

    # cursor [n_t0] i32 scratch (each origin's next item); sums [n_t0, ng, nlag] f64 and
    # counts [n_t0, ng, nlag] i32 zero on entry, per-origin sums and sample counts on exit.

    @ti.kernel
    def accumulate_msd(cumulative: nd(dtype=ti.f64, ndim=3), t0_frames: nd(dtype=ti.i32, ndim=1),
                       disk: nd(dtype=ti.i32, ndim=1), end: nd(dtype=ti.i32, ndim=1),
                       groups: nd(dtype=ti.i32, ndim=1), offsets: nd(dtype=ti.i32, ndim=1),
                       lags: nd(dtype=ti.i32, ndim=1), cursor: nd(dtype=ti.i32, ndim=1), block: ti.i32,
                       tile: ti.i32, sums: nd(dtype=ti.f64, ndim=3), counts: nd(dtype=ti.i32, ndim=3)):
        n_t0 = offsets.shape[0] - 1
        nlag = lags.shape[0]
        n_tiles = (cumulative.shape[0] + tile - 1) // tile
        for b in range((n_t0 + block - 1) // block):
            t_lo = b * block
            t_hi = ti.min(n_t0, t_lo + block)
            for t in range(t_lo, t_hi):
                cursor[t] = offsets[t]
            for d in range(n_tiles):
                d_end = (d + 1) * tile
                for t in range(t_lo, t_hi):
                    # this origin's items on disks of tile d: k0 <= k < k1 (disks ascending)
                    a = t0_frames[t]
                    k0 = cursor[t]
                    k1 = k0
                    k_end = offsets[t + 1]
                    span = -1
                    while k1 < k_end and disk[k1] < d_end:
                        span = ti.max(span, end[k1] - a)
                        k1 += 1
                    cursor[t] = k1
                    m = 0
                    while m < nlag and lags[m] <= span:
                        # lags m .. m + nq - 1 together; the sums go on from the earlier tiles
                        f = ti.Vector([never] * nq, dt=ti.i32)
                        acc = ti.Vector([0.0] * (nq * ng), dt=ti.f64)
                        cnt = ti.Vector([0] * (nq * ng), dt=ti.i32)
                        for q in ti.static(range(nq)):
                            if m + q < nlag:
                                if lags[m + q] <= span:
                                    f[q] = a + lags[m + q]
                                    for g in ti.static(range(ng)):
                                        acc[q * ng + g] = sums[t, g, m + q]
                                        cnt[q * ng + g] = counts[t, g, m + q]
                        for k in range(k0, k1):
                            e = end[k]
                            if f[0] <= e:
                                i = disk[k]
                                x0 = cumulative[i, a, 0]
                                y0 = cumulative[i, a, 1]
                                bits = groups[k] if ti.static(test_bits) else 1
                                for q in ti.static(range(nq)):
                                    if f[q] <= e:
                                        dx = cumulative[i, f[q], 0] - x0
                                        dy = cumulative[i, f[q], 1] - y0
                                        s2 = dx * dx + dy * dy
                                        for g in ti.static(range(ng)):
                                            if ti.static(not test_bits):
                                                acc[q * ng + g] += s2
                                                cnt[q * ng + g] += 1
                                            elif (bits >> g) & 1:
                                                acc[q * ng + g] += s2
                                                cnt[q * ng + g] += 1
                        for q in ti.static(range(nq)):
                            if f[q] != never:
                                for g in ti.static(range(ng)):
                                    sums[t, g, m + q] = acc[q * ng + g]
                                    counts[t, g, m + q] = cnt[q * ng + g]
                        m += nq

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
              n_groups: int = len(GROUPS), *, block: int | None = None,
              tile: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(msd [n_groups, nlag], count [n_groups, nlag] i64): see the module docstring.

    ``cumulative`` [N, F, 2] segment-wise running sums of the flow-subtracted steps (see
    :func:`hopperhet.analysis.flow.segment_cumsum`), so R_i(t0, t0 + m) = C[i, t0 + m] - C[i, t0]
    inside a followed segment: O(nlag) work per sample; ``origins`` with each origin's items
    in increasing disk order (as :func:`~hopperhet.analysis.origins.build_origins` makes
    them); ``groups`` [n_items] i32 bit flags (bit g = member of group g); ``lags`` [nlag]
    strictly increasing frame lags >= 1.  MSD is NaN where a group has no sample.

    ``block`` (origins per parallel task; default about 4 per Taichi thread) and ``tile``
    (disks per cache tile; default from :data:`TILE_BYTES`) set only the speed: the
    results are bitwise the same for any values.
    """
    from hopperhet.runtime import taichi_threads

    lags = np.ascontiguousarray(lags, dtype=np.int32)
    if lags.ndim != 1 or lags.size == 0 or lags[0] < 1 or np.any(np.diff(lags) <= 0):
        raise ValueError("lags must be strictly increasing frame lags >= 1")
    n_t0 = origins.n_t0
    sums = np.zeros((n_t0, n_groups, lags.size))
    counts = np.zeros((n_t0, n_groups, lags.size), np.int32)  # <= disks per origin
    if origins.n_items and n_t0:
        cumulative = np.ascontiguousarray(cumulative, dtype=np.float64)
        groups = np.ascontiguousarray(groups, dtype=np.int32)
        test_bits = bool(n_groups > 1 or not np.all(groups & 1))
        kernel = _kernel(n_groups, test_bits, LAG_GROUP_BITS if test_bits else LAG_GROUP)
        if block is None:  # ~4 blocks per thread for the load balance; each re-reads C once
            block = max(16, -(-n_t0 // (4 * (taichi_threads() or 1))))
        if tile is None:
            tile = int(np.clip(TILE_BYTES // (16 * cumulative.shape[1]), 4, 64))
        if block < 1 or tile < 1:
            raise ValueError(f"block = {block}, tile = {tile}: expected integers >= 1")
        kernel(cumulative, origins.t0_frames, origins.disk, origins.end, groups, origins.offsets, lags,
               np.empty(n_t0, np.int32), int(block), int(tile), sums, counts)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_origin = sums / counts
    have = counts > 0
    n_origins = have.sum(axis=0)
    total = np.where(have, per_origin, 0.0).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        msd = total / n_origins
    msd[n_origins == 0] = np.nan
    return msd, counts.sum(axis=0, dtype=np.int64)
