"""Collision-rate maps and their cross-correlation with tau_R^c (issue 15, items 1 and 2).

The paper leaves open whether its frequently colliding chains coincide with the slow or the
fast regions of tau_R^c.  Here, for an item (origin t0, disk i in A at t0, as for tau_R) and
a window of w frames,

    rate_i(t0) = (collisions of i in the frames t0 + 1 .. t0 + w) / (t_{t0 + w} - t_{t0})

known when the disk is followed over the whole window (its segment end at or after
t0 + w), else censored (NaN): a disk that leaves A or is re-inserted meanwhile has no rate.
Both fields are coarse-grained with the analysis's own l x l boxes
(:func:`hopperhet.analysis.coarse.coarse_values_all`: the box mean over the known disks of the
origin, the box rule of the settings), on every m-th origin.  At each l

    C(l) = sum (X - <X>_o)(Y - <Y>_o) / sqrt(sum (X - <X>_o)^2 sum (Y - <Y>_o)^2)

over the (origin, centre) pairs where both coarse values X (rate) and Y (tau_R^c) are
finite, <.>_o the mean over those of the centre's origin: a Pearson correlation of the
fluctuations about each origin's mean.  C < 0 means fast-relaxing (small tau_R^c) boxes
collide more.  Its null: the rates permuted among the known items of each origin (positions
and censoring kept, :func:`hopperhet.analysis.null.shuffled_tau`), K samples; its error: a
jackknife over blocks of consecutive origins.  A static pattern (the hopper's mobility
gradients, with depth and across the channel) correlates the two fields with no dynamics, so the
analysis also reports C(l) after removing each field's time-averaged map
(:mod:`hopperhet.analysis.static`).

Chains (:func:`on_chains`).  The run file records how often each disk collides, not with
whom, so a chain is read from the snapshot: at each origin the disks whose rate is at or above
the ``quantile`` of the origin's known rates ("frequent"), linked where two are within contact
(centre distance below (R_i + R_j)(1 + gap)), form clusters; a cluster of at least
``min_size`` disks is a chain.  The thresholds are parameters, and the analysis reports the
results over a small grid of them, so that a conclusion can be checked not to hang on one.

Chain lifetime (:func:`persistence`).  The paper ties <tau_R^c> ~ 1/v_f to the lifetime of
the chains.  A chain's life is read from how long its disks stay on one: chains are found at
every frame from the collisions in the next frame (the finest window the record resolves;
a longer window would make the membership of origins closer than it trivially alike), and
with m_i(f) = 1 on a chain, 0 looked at and not (disks in A, followed over the frame),

    A(k) = Pearson correlation of (m_i(f), m_i(f + k)) over the start frames f and disks i
           known at both,

A(0) = 1.  The lifetime is the lag where A falls to 1/e (linear interpolation; NaN if it
stays above over the lags), with a jackknife error over blocks of consecutive starts.  A
frame's collision count is a sample: its counting noise is independent from frame to frame,
so it lowers A at every lag k >= 1 by the same factor (A(1) is about 0.5 in the hopper's runs
at frame lengths 0.005 and 0.05 alike).  The lifetime beyond that noise is the lag time from
lag 1 until A(k) / A(1) falls to 1/e (for A = rho lambda^k it is -dt / ln lambda whatever the
noise's rho).  Both depend on the frame length, which sets what counts as frequent: compare
them across flows at one frame length.  The same with the rate above its time-averaged map
tells a chain that moves on from a place that always collides more (the depth gradient),
whose membership never decays.

The per-origin work runs in Taichi kernels, one origin (for the sums of the lifetime, one lag
and start) per work item: the thresholds (:func:`segment_quantiles`, np.quantile's to the bit),
the clusters (union-find; a component does not depend on the order of its links) and the
lifetime's integer sums, so every result is the same whatever the thread count.
"""
import functools
import math
from dataclasses import dataclass

import numpy as np

from . import coarse
from ._taichi import ensure_taichi
from .null import shuffled_tau, subset_origins
from .origins import Origins


@functools.cache
def _rate_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def rates(total: nd(dtype=ti.i64, ndim=2), times: nd(dtype=ti.f64, ndim=1), frame: nd(dtype=ti.i32, ndim=1),
              disk: nd(dtype=ti.i32, ndim=1), end: nd(dtype=ti.i32, ndim=1), window: ti.i32, running: ti.i32,
              rate: nd(dtype=ti.f64, ndim=1)):
        for k in range(frame.shape[0]):  # one item per work item
            f0 = frame[k]
            f1 = f0 + window
            r = ti.cast(ti.math.nan, ti.f64)
            if f1 <= end[k] and f1 < times.shape[0]:
                i = disk[k]
                count = total[f1, i]
                if running != 0:  # running sums: the window's count is their difference
                    count = count - total[f0, i]
                r = ti.cast(count, ti.f64) / (times[f1] - times[f0])
            rate[k] = r

    return rates


def collision_rates(collisions: np.ndarray, times: np.ndarray, origins: Origins, window: int) -> np.ndarray:
    """rate [n_items] (NaN where censored) over ``window`` frames after each item's origin
    (module docstring); ``collisions`` [F, N] per-frame counts (Trajectory.collisions).  A
    Taichi kernel, one item per work item, reads the window's count: one frame's count itself
    for a window of one, else the difference of the running sums (integers: exact)."""
    if not (isinstance(window, (int, np.integer)) and window >= 1):
        raise ValueError(f"window = {window!r}: expected a number of frames >= 1")
    counts = np.ascontiguousarray(collisions, dtype=np.int64)
    if window > 1:
        counts = np.cumsum(counts, axis=0)
    rate = np.empty(origins.n_items)
    if origins.n_items:
        i32 = functools.partial(np.ascontiguousarray, dtype=np.int32)
        _rate_kernel()(counts, np.ascontiguousarray(times, dtype=np.float64), i32(origins.frame), i32(origins.disk),
                       i32(origins.end), int(window), int(window > 1), rate)
    return rate


@dataclass(frozen=True)
class CrossCorrelation:
    """C(l) [nl] with its jackknife error, the null's samples [K, nl], and the pairs used [nl]."""

    l: np.ndarray
    C: np.ndarray
    C_err: np.ndarray
    null: np.ndarray
    n_pairs: np.ndarray
    origin_stride: int

    @property
    def null_mean(self) -> np.ndarray:
        return self.null.mean(axis=0) if len(self.null) else np.full(self.C.shape, np.nan)

    @property
    def null_sd(self) -> np.ndarray:
        return self.null.std(axis=0, ddof=1) if len(self.null) > 1 else np.full(self.C.shape, np.nan)


@functools.cache
def _moments_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def moments(x: nd(dtype=ti.f64, ndim=3), y: nd(dtype=ti.f64, ndim=3), y_of: nd(dtype=ti.i32, ndim=1),
                offsets: nd(dtype=ti.i32, ndim=1), out: nd(dtype=ti.f64, ndim=4)):
        inf = ti.cast(ti.math.inf, ti.f64)
        for f, j, q in ti.ndrange(x.shape[1], offsets.shape[0] - 1, x.shape[2]):  # one (field, origin, l)
            g = y_of[f]
            a = offsets[j]
            b = offsets[j + 1]
            # NumPy's sums over the origin's centres, operation for operation: from the first
            # centre's term, the terms of centres without both values known being 0.0
            n = 0
            sx = 0.0
            sy = 0.0
            for c in range(a, b):
                ok = ti.abs(x[c, f, q]) < inf and ti.abs(y[c, g, q]) < inf
                vx = ti.select(ok, x[c, f, q], 0.0)
                vy = ti.select(ok, y[c, g, q], 0.0)
                n += ti.select(ok, 1, 0)
                if c == a:
                    sx = vx
                    sy = vy
                else:
                    sx = sx + vx
                    sy = sy + vy
            mx = sx / ti.cast(n, ti.f64)
            my = sy / ti.cast(n, ti.f64)
            sxy = 0.0
            sxx = 0.0
            syy = 0.0
            for c in range(a, b):
                ok = ti.abs(x[c, f, q]) < inf and ti.abs(y[c, g, q]) < inf
                dx = ti.select(ok, x[c, f, q] - mx, 0.0)
                dy = ti.select(ok, y[c, g, q] - my, 0.0)
                if c == a:
                    sxy = dx * dy
                    sxx = dx * dx
                    syy = dy * dy
                else:
                    sxy = sxy + dx * dy
                    sxx = sxx + dx * dx
                    syy = syy + dy * dy
            out[f, j, 0, q] = ti.cast(n, ti.f64)
            out[f, j, 1, q] = sxy
            out[f, j, 2, q] = sxx
            out[f, j, 3, q] = syy

    return moments


def _moments(x: np.ndarray, y: np.ndarray, y_of: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """[n_fields, n_origins, 4, nl]: (n, sum dx dy, sum dx^2, sum dy^2) over each origin's
    centres (items ``offsets[j]:offsets[j + 1]`` of ``x`` [n_items, n_fields, nl]) where both
    x and its partner ``y[:, y_of[field], :]`` are finite, about the origin's means over
    those (a Taichi kernel, one (field, origin, l) per work item, adding in NumPy's order)."""
    out = np.zeros((x.shape[1], len(offsets) - 1, 4, x.shape[2]))
    if out.size and x.shape[0]:
        _moments_kernel()(np.ascontiguousarray(x), np.ascontiguousarray(y), np.ascontiguousarray(y_of, dtype=np.int32),
                          np.ascontiguousarray(offsets, dtype=np.int32), out)
    return out


def _corr(m: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return m[1] / np.sqrt(m[2] * m[3])


def cross_correlation(rate: np.ndarray, tau_c: np.ndarray, origins: Origins, l_values: np.ndarray, *,
                      box: str = "shift", region=None, origin_stride: int = 8, null_samples: int = 2,
                      seed: int = 0, n_blocks: int = 5) -> CrossCorrelation:
    """C(l) between the coarse-grained collision rate and tau_R^c (module docstring)."""
    return cross_correlations([(rate, tau_c)], origins, l_values, box=box, region=region, origin_stride=origin_stride,
                              null_samples=null_samples, seed=seed, n_blocks=n_blocks)[0]


def cross_correlations(pairs, origins: Origins, l_values: np.ndarray, *, box: str = "shift", region=None,
                       origin_stride: int = 8, null_samples: int = 2, seed: int = 0,
                       n_blocks: int = 5) -> list[CrossCorrelation]:
    """:func:`cross_correlation` of each (rate, tau_c) of ``pairs``, coarse-graining together the
    fields that share their known items (the rates and their shuffles in one launch, the tau_c in
    another, when each kind has the same known items throughout, as a field and the same field
    with its static map removed do): the same numbers as one call per pair."""
    l_values = np.asarray(l_values, dtype=np.float64)
    sub, picked, items = subset_origins(origins, max(int(origin_stride), 1))
    ids = np.nonzero(items)[0]
    xs, ys = [], []  # per pair, on the picked origins' items: the rate and its shuffles; tau_c
    for rate, tau_c in pairs:
        rate = np.asarray(rate, dtype=np.float64)[items]
        known = np.isfinite(rate).astype(np.int32)
        # the picked origins shuffled alone, each as it would be among all the origins
        xs.append([rate] + [shuffled_tau(rate[:, None], known, sub, seed, s, item_ids=ids,
                                         n_total=origins.n_items)[:, 0] for s in range(int(null_samples))])
        ys.append(np.asarray(tau_c, dtype=np.float64)[items])

    def box_means(fields):
        """[n_sub, len(fields), nl] box means over each field's known items of its origin, every
        picked origin at once; one launch for fields with the same known items."""
        groups: dict[bytes, list[int]] = {}
        for k, f in enumerate(fields):
            groups.setdefault(np.packbits(np.isfinite(f)).tobytes(), []).append(k)

        def means(cols):
            stack = np.stack([fields[k] for k in cols], axis=1)
            known = np.isfinite(stack[:, 0]).astype(np.int32) * len(cols)
            return coarse.coarse_values_all(stack, known, sub, l_values, box=box, region=region)

        if len(groups) == 1:
            return means(next(iter(groups.values())))  # every field, in order: no copy
        out = np.empty((sub.n_items, len(fields), l_values.size))
        for cols in groups.values():
            out[:, cols, :] = means(cols)
        return out

    x_all = box_means([x for group in xs for x in group])
    y_all = box_means(ys)
    n_x = len(xs[0])  # the same for every pair: the rate and its null_samples shuffles
    per_all = _moments(x_all, y_all, np.repeat(np.arange(len(pairs)), n_x), sub.offsets)
    blocks = np.array_split(np.arange(len(picked)), max(min(n_blocks, len(picked)), 1))
    results = []
    for p in range(len(pairs)):
        per = per_all[p * n_x:(p + 1) * n_x]
        total = per.sum(axis=1)
        C = _corr(total[0])
        err = np.full(l_values.size, np.nan)
        if len(blocks) > 1:
            jack = np.array([_corr(total[0] - per[0, b].sum(axis=0)) for b in blocks])
            g = len(blocks)
            err = np.sqrt((g - 1) / g * ((jack - jack.mean(axis=0)) ** 2).sum(axis=0))
        null = np.array([_corr(t) for t in total[1:]]).reshape(-1, l_values.size)
        results.append(CrossCorrelation(l=l_values, C=C, C_err=err, null=null,
                                        n_pairs=total[0, 0].astype(np.int64), origin_stride=int(origin_stride)))
    return results


@functools.cache
def _quantile_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def quantiles(values: nd(dtype=ti.f64, ndim=1), offsets: nd(dtype=ti.i32, ndim=1), picked: nd(dtype=ti.i32, ndim=1),
                  q: ti.f64, scratch: nd(dtype=ti.f64, ndim=1), out: nd(dtype=ti.f64, ndim=1)):
        inf = ti.cast(ti.math.inf, ti.f64)
        for p in range(picked.shape[0]):  # one picked origin per work item, in its own items' slots
            o = picked[p]
            a = offsets[o]
            m = 0
            for k in range(a, offsets[o + 1]):
                if ti.abs(values[k]) < inf:  # finite (NaN fails too)
                    scratch[a + m] = values[k]
                    m += 1
            res = inf
            if m > 0:
                # NumPy's default ("linear") method, operation for operation
                h = ti.cast(m - 1, ti.f64) * q
                below = ti.floor(h)
                gamma = h - below
                lo = ti.cast(below, ti.i32)
                # the lo-th smallest by quickselect (Hoare's partition, middle pivot), which
                # leaves everything after it in scratch at or above it
                left = 0
                right = m - 1
                while left < right:
                    pivot = scratch[a + (left + right) // 2]
                    i = left
                    j = right
                    while i <= j:
                        while scratch[a + i] < pivot:
                            i += 1
                        while scratch[a + j] > pivot:
                            j -= 1
                        if i <= j:
                            w = scratch[a + i]
                            scratch[a + i] = scratch[a + j]
                            scratch[a + j] = w
                            i += 1
                            j -= 1
                    if lo <= j:
                        right = j
                    elif lo >= i:
                        left = i
                    else:
                        break
                lo_v = scratch[a + lo]
                hi_v = inf  # the next order statistic: the least of what is left above (lo_v at the top)
                for k in range(lo + 1, m):
                    hi_v = ti.min(hi_v, scratch[a + k])
                if lo + 1 >= m:
                    hi_v = lo_v
                diff = hi_v - lo_v
                res = lo_v + diff * gamma
                if gamma >= 0.5:
                    res = hi_v - diff * (1.0 - gamma)
            out[p] = res

    return quantiles


def segment_quantiles(values: np.ndarray, origins: Origins, picked: np.ndarray, quantile: float) -> np.ndarray:
    """[len(picked)]: ``np.quantile(v, quantile)`` of each picked origin's finite values v (+inf
    where it has none), from a Taichi kernel, one origin per work item: quickselect for the two
    order statistics, then NumPy's default ("linear") interpolation operation for operation, so
    the thresholds are np.quantile's to the bit (tests/test_analysis_collisions.py).  ``picked``:
    distinct origin indices."""
    picked = np.ascontiguousarray(picked, dtype=np.int32)
    out = np.full(picked.size, np.inf)
    if picked.size and origins.n_items:
        _quantile_kernel()(np.ascontiguousarray(values, dtype=np.float64), origins.offsets, picked, float(quantile),
                           np.empty(origins.n_items), out)
    return out


@functools.cache
def _chain_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def chains(rate: nd(dtype=ti.f64, ndim=1), pos: nd(dtype=ti.f64, ndim=2), radius: nd(dtype=ti.f64, ndim=1),
               offsets: nd(dtype=ti.i32, ndim=1), picked: nd(dtype=ti.i32, ndim=1), threshold: nd(dtype=ti.f64, ndim=1),
               gap: ti.f64, min_size: ti.i32, scratch: nd(dtype=ti.i32, ndim=1), parent: nd(dtype=ti.i32, ndim=1),
               size: nd(dtype=ti.i32, ndim=1), on: nd(dtype=ti.i8, ndim=1)):
        # one picked origin per work item, in its own items' slots of scratch, parent and size
        for p in range(picked.shape[0]):
            o = picked[p]
            a = offsets[o]
            thr = threshold[p]
            # the frequent items (known rate at or above the threshold), compacted into scratch in
            # increasing x (insertion sort), and the largest radius among them
            m = 0
            r_max = 0.0
            for k in range(a, offsets[o + 1]):
                if rate[k] >= thr:  # NaN (unknown) fails
                    x = pos[k, 0]
                    s = m
                    while s > 0:
                        if pos[scratch[a + s - 1], 0] <= x:
                            break
                        scratch[a + s] = scratch[a + s - 1]
                        s -= 1
                    scratch[a + s] = k
                    parent[a + m] = m
                    r_max = ti.max(r_max, radius[k])
                    m += 1
            # no link reaches further in x than (2 r_max)(1 + gap), which bounds every pair's reach
            # (rounding is monotone) while the rounded distance is at least the rounded |dx|: the
            # scan along x stops there with exactly the links of the full double loop
            reach_max = (r_max + r_max) * (1.0 + gap)
            for u in range(m):  # union of every linked pair (links within contact, widened by gap)
                i = scratch[a + u]
                for v in range(u + 1, m):
                    j = scratch[a + v]
                    if pos[j, 0] - pos[i, 0] >= reach_max:
                        break
                    dx = pos[i, 0] - pos[j, 0]
                    dy = pos[i, 1] - pos[j, 1]
                    if ti.sqrt(dx * dx + dy * dy) < (radius[i] + radius[j]) * (1.0 + gap):
                        ru = u  # the two roots (parent holds slot numbers m within the origin)
                        while parent[a + ru] != ru:
                            ru = parent[a + ru]
                        rv = v
                        while parent[a + rv] != rv:
                            rv = parent[a + rv]
                        if ru != rv:
                            lo_r = ti.min(ru, rv)
                            parent[a + ti.max(ru, rv)] = lo_r
            for u in range(m):
                size[a + u] = 0
            for u in range(m):
                r = u
                while parent[a + r] != r:
                    r = parent[a + r]
                parent[a + u] = r  # flattened: every member points at its root
                size[a + r] += 1
            for u in range(m):
                if size[a + parent[a + u]] >= min_size:
                    on[scratch[a + u]] = ti.cast(1, ti.i8)

    return chains


def on_chains(rate: np.ndarray, origins: Origins, radius: np.ndarray, *, quantile: float = 0.8, gap: float = 0.05,
              min_size: int = 3, origin_stride: int = 8, only=None) -> tuple[np.ndarray, np.ndarray]:
    """(on [n_items] bool: the item sits on a chain; looked [n_items] bool: the item was looked
    at, its origin one of every ``origin_stride``-th (or of the origin indices ``only``) and its
    rate known); module docstring.  The clusters come from a Taichi kernel, one origin per work
    item (a component does not depend on the order its links are joined in)."""
    rate = np.ascontiguousarray(rate, dtype=np.float64)
    picked = np.unique(np.asarray(range(0, origins.n_t0, max(int(origin_stride), 1)) if only is None else list(only),
                                  dtype=np.int32))  # each origin once: a work item owns its origin's slots
    known = np.isfinite(rate)
    sel = np.zeros(origins.n_t0, bool)
    sel[picked] = True
    looked = known & sel[origins.origin]
    threshold = segment_quantiles(rate, origins, picked, quantile)
    on = np.zeros(origins.n_items, np.int8)
    if picked.size and origins.n_items:
        scratch = np.empty(origins.n_items, np.int32)
        _chain_kernel()(rate, np.ascontiguousarray(origins.position, dtype=np.float64),
                        np.ascontiguousarray(radius, dtype=np.float64), origins.offsets, picked, threshold, float(gap),
                        int(min_size), scratch, np.empty_like(scratch), np.empty_like(scratch), on)
    return on.astype(bool), looked


@dataclass(frozen=True)
class ChainPersistence:
    """How long a disk stays on a chain: the membership autocorrelation A [K + 1] at lags
    ``lag`` [K + 1] frames (``lag_time``), its jackknife error, the pairs used [K + 1], and the
    lifetime (the first lag time where A <= 1/e, linearly interpolated; NaN when A stays above
    1/e over the lags) with its jackknife error."""

    lag: np.ndarray
    lag_time: np.ndarray
    A: np.ndarray
    A_err: np.ndarray
    n_pairs: np.ndarray
    lifetime: float
    lifetime_err: float
    #: the same beyond the frame's counting noise: from lag 1, the lag time until A <= A(1) / e
    lifetime_beyond_noise: float = math.nan
    lifetime_beyond_noise_err: float = math.nan


@functools.cache
def _membership_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def scatter(on: nd(dtype=ti.i8, ndim=1), looked: nd(dtype=ti.i8, ndim=1), origin: nd(dtype=ti.i32, ndim=1),
                disk: nd(dtype=ti.i32, ndim=1), out: nd(dtype=ti.i8, ndim=2)):
        for k in range(on.shape[0]):  # one item per work item; each (origin, disk) is one item's alone
            if looked[k] != 0:
                out[origin[k], disk[k]] = ti.cast(ti.select(on[k] != 0, 1, 0), ti.i8)

    return scatter


def membership(on: np.ndarray, looked: np.ndarray, origins: Origins, n_disks: int) -> np.ndarray:
    """[n_t0, n_disks] int8 from :func:`on_chains`'s items: 1 on a chain, 0 looked at and not
    on one, -1 not looked at (not in A, censored, or its origin skipped)."""
    out = np.full((origins.n_t0, int(n_disks)), -1, np.int8)
    if origins.n_items:
        _membership_kernel()(np.ascontiguousarray(on, dtype=np.int8), np.ascontiguousarray(looked, dtype=np.int8),
                             np.ascontiguousarray(origins.origin, dtype=np.int32),
                             np.ascontiguousarray(origins.disk, dtype=np.int32), out)
    return out


def _pearson(s: np.ndarray) -> np.ndarray:
    """Pearson correlation from [..., 4] sums (n, sum x, sum y, sum xy) of 0/1 values."""
    n, sx, sy, sxy = s[..., 0], s[..., 1], s[..., 2], s[..., 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        return (n * sxy - sx * sy) / np.sqrt((n * sx - sx * sx) * (n * sy - sy * sy))


def _first_below(lag_time: np.ndarray, a: np.ndarray, level: float) -> float:
    """The first lag time where ``a`` falls to ``level`` (linear interpolation), NaN if never."""
    below = np.nonzero(a <= level)[0]
    if below.size == 0 or below[0] == 0:
        return math.nan if below.size == 0 else float(lag_time[0])
    k = int(below[0])
    t0, t1, a0, a1 = lag_time[k - 1], lag_time[k], a[k - 1], a[k]
    return float(t0 + (a0 - level) / (a0 - a1) * (t1 - t0))


@functools.cache
def _lag_kernels():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def pack(member: nd(dtype=ti.i8, ndim=2), known: nd(dtype=ti.u64, ndim=2), on: nd(dtype=ti.u64, ndim=2)):
        n_disks = member.shape[1]
        for r, w in ti.ndrange(member.shape[0], known.shape[1]):  # one 64-disk word of a row per work item
            kw = ti.cast(0, ti.u64)
            ow = ti.cast(0, ti.u64)
            for b in range(64):
                i = w * 64 + b
                if i < n_disks:
                    m = member[r, i]
                    bit = ti.cast(1, ti.u64) << ti.cast(b, ti.u64)
                    if m >= 0:
                        kw |= bit
                    if m > 0:
                        ow |= bit
            known[r, w] = kw
            on[r, w] = ow

    @ti.kernel
    def lag_sums(known: nd(dtype=ti.u64, ndim=2), on: nd(dtype=ti.u64, ndim=2), starts: nd(dtype=ti.i64, ndim=1),
                 block: nd(dtype=ti.i32, ndim=1), n_lags: ti.i32, out: nd(dtype=ti.i64, ndim=3)):
        for k, j in ti.ndrange(n_lags, starts.shape[0]):  # one (lag, start) per work item
            s = starts[j]
            n = ti.cast(0, ti.i64)
            sx = ti.cast(0, ti.i64)
            sy = ti.cast(0, ti.i64)
            sxy = ti.cast(0, ti.i64)
            for w in range(known.shape[1]):
                a = known[s, w]  # known at s; x = on at s lies within it
                b = known[s + k, w]
                x = on[s, w]
                y = on[s + k, w]
                n += ti.cast(ti.math.popcnt(a & b), ti.i64)
                sx += ti.cast(ti.math.popcnt(x & b), ti.i64)
                sy += ti.cast(ti.math.popcnt(a & y), ti.i64)
                sxy += ti.cast(ti.math.popcnt(x & y), ti.i64)
            blk = block[j]
            # integer sums: exact, so the atomics' order does not matter
            ti.atomic_add(out[blk, k, 0], n)
            ti.atomic_add(out[blk, k, 1], sx)
            ti.atomic_add(out[blk, k, 2], sy)
            ti.atomic_add(out[blk, k, 3], sxy)

    return pack, lag_sums


def persistence(member: np.ndarray, lag_time: np.ndarray, starts: np.ndarray, max_lag: int, *,
                n_blocks: int = 5) -> ChainPersistence:
    """Membership autocorrelation over rows of ``member`` [R, N] (consecutive frames, row
    lag k at ``lag_time[k]``): for each lag k <= max_lag the Pearson correlation of
    (member[s, i], member[s + k, i]) over the start rows ``starts`` and the disks known at
    both; jackknife over blocks of consecutive starts.  The sums (n, sum x, sum y, sum xy) per
    block of starts and lag come from a Taichi kernel, one (lag, start) per work item, that
    counts bits: each row packed into 64-disk words of "known" and "on" (x = 1 lies within
    known), n = |K_s & K_s+k|, sum x = |O_s & K_s+k|, sum y = |K_s & O_s+k|, sum xy = |O_s & O_s+k|."""
    max_lag = int(min(max_lag, member.shape[0] - 1 - int(np.min(starts, initial=0))))
    starts = np.asarray(starts, dtype=np.int64)
    starts = starts[starts + max_lag < member.shape[0]]
    blocks = np.array_split(np.arange(len(starts)), max(min(int(n_blocks), len(starts)), 1))
    block = np.zeros(len(starts), np.int32)
    for b, rows in enumerate(blocks):
        block[rows] = b
    block_sums = np.zeros((len(blocks), max_lag + 1, 4), np.int64)
    if len(starts) and member.shape[1]:
        pack, lag_sums = _lag_kernels()
        words = (member.shape[1] + 63) // 64
        known, on = np.empty((member.shape[0], words), np.uint64), np.empty((member.shape[0], words), np.uint64)
        pack(np.ascontiguousarray(member, dtype=np.int8), known, on)
        lag_sums(known, on, np.ascontiguousarray(starts), block, max_lag + 1, block_sums)
    block_sums = block_sums.astype(np.float64)  # exact: counts far below 2^53
    total = block_sums.sum(axis=0)
    a = _pearson(total)
    lags = np.arange(max_lag + 1)
    lt = np.asarray(lag_time[: max_lag + 1], dtype=np.float64)

    def lives(row):
        """(1/e lag of A, 1/e lag of A / A(1) from lag 1 on)."""
        later = _first_below(lt[1:], row[1:] / row[1], math.exp(-1.0)) - lt[1] if len(row) > 2 else math.nan
        return _first_below(lt, row, math.exp(-1.0)), later

    life, life_n = lives(a)
    a_err, life_err, life_n_err = np.full(a.shape, np.nan), math.nan, math.nan
    if len(blocks) > 1:
        g = len(blocks)
        jack = np.array([_pearson(total - block_sums[b]) for b in range(g)])
        a_err = np.sqrt((g - 1) / g * ((jack - jack.mean(axis=0)) ** 2).sum(axis=0))
        jl = np.array([lives(row) for row in jack])
        for col in range(2):
            if np.all(np.isfinite(jl[:, col])):
                e = float(np.sqrt((g - 1) / g * ((jl[:, col] - jl[:, col].mean()) ** 2).sum()))
                life_err, life_n_err = (e, life_n_err) if col == 0 else (life_err, e)
    return ChainPersistence(lag=lags, lag_time=lt, A=a, A_err=a_err, n_pairs=total[:, 0].astype(np.int64),
                            lifetime=life, lifetime_err=life_err, lifetime_beyond_noise=life_n,
                            lifetime_beyond_noise_err=life_n_err)
