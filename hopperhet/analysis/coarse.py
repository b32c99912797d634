"""Coarse-grained relaxation times, m2(r, l), xi(r), r_c and xi* (Hurley & Harrowell 1995).

For an origin t0 and a disk i in A at t0 (a *centre*):

    tau_R^i(r, l) = mean of tau_R^j(r) over the uncensored disks j in A at t0 inside the
                    l x l box B_i(l) of centre i (j = i included)

Two box rules (``box``):

* ``"clip"`` (the paper's wording): B_i(l) = {max(|x_j - x_i|, |y_j - y_i|) <= l / 2}, clipped
  to A (only disks in A at t0 count).  A box on a disk near A's edge is partly outside A, so
  no box ever covers A and m2(r, L) > 0 at the largest l.
* ``"shift"``: the same l x l box slid, along each axis, just far enough to lie inside A
  (along an axis where l exceeds A's side, it spans that side).  Every box then holds the
  full l x l area of A, and a box with l >= both sides is all of A, where
  tau_R^i(r, l) = tau_bar(r; t0) and m2 = 0: the paper's m2(r, L) = 0.

At l = 1 the value is the disk's own tau_R^i(r) by definition (MODEL.md: "l = 1 reproduces
the single-disk value"); it is NaN when i itself is censored.  With tau_bar(r; t0) the mean
over uncensored disks in A at t0 and the sum over centres i uncensored at r:

    m2(r, l) = sum_{t0, i} (tau_R^i(r, l) - tau_bar)^2 / sum_{t0, i} (tau_R^i(r, 1) - tau_bar)^2
    xi(r)    = integral_{l_0}^{l_max} m2(r, l) dl   (trapezoid rule on the l grid, l_0 = 1)
    r_c      = argmax_r xi, refined by the vertex of the parabola through the grid peak and
               its two neighbours (kept on the grid when the peak is at a grid end);
    xi*      = the parabola's value at its vertex (xi at the grid peak when not refined).

The permutation null (tau_R shuffled among the M uncensored disks of each origin, positions
and censoring kept) has an exact expectation: the box mean of n of the M values drawn
without replacement deviates from tau_bar by

    E[(tau_R^i(r, l) - tau_bar)^2] = sigma^2 (M - n) / (n (M - 1)),   sigma^2 = (1/M) sum (tau - tau_bar)^2

with n the uncensored disks in B_i(l), while the denominator of m2 is a permutation invariant.
So m2_null = sum_{t0, i} sigma^2 (M - n_i) / (n_i (M - 1)) / denominator exactly, with no sampling.

Algorithm: one kernel launch per chunk of whole origins (about ``chunk_items`` centres).
Each centre visits every disk in A at the same t0 inside the y extent of its largest box
(a window of a y-sorted copy of the positions, ncross and tau; every smaller box lies inside
the largest), bins it on the l grid (the smallest l whose box holds it: boxes are nested in l
under both rules; for a slid box the smallest half side that holds the disk is closed-form)
and adds the disk's crossed tau values to that bin; cumulative sums over bins then give every
l at once, with no search per l.  A centre needs r only where it is itself uncensored
(q < ncross), so it stops there (the maps, which show every r, do not).  The work is
O(n_A^2 nr) per origin; inside :func:`shared_neighbour_bins` later passes over the same
origins and l grid read the bins the first one stored.  Each centre writes only its own
values; a second kernel, parallel over (origin, l), sums each origin's squared deviations (and
their null expectation) over its centres in a fixed order and fills the histograms; the
per-origin sums are added into their blocks in origin order, so results depend neither on the
thread count nor on ``chunk_items``.
"""

import contextlib
import contextvars
import functools
import hashlib
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ._taichi import ensure_taichi
from .origins import Origins
from .relaxation import mean_per_origin, origin_statistics


#: Loop slots per work item of :func:`_kernels`' deviation pass, one used and the rest empty
#: (load balance only): its nl items (41 for a paper record) become some thousands of
#: iterations, enough for Taichi's CPU range-for, which hands them out in blocks of hundreds,
#: to spread them over every thread.
PAD = 128


@functools.cache
def _kernels(shift: bool):
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.func
    def centred_bin(d, l_half: ti.template(), l0, inv_step):
        """The first bin b with d <= l_half[b] (nl when d exceeds every half side)."""
        nl = l_half.shape[0]
        res = nl
        if d <= l_half[nl - 1]:
            # a guess from the first grid spacing, corrected by walking (exact for any increasing grid)
            b = ti.min(ti.max(ti.cast(ti.ceil((d - l0) * inv_step), ti.i32), 0), nl - 1)
            while b > 0 and d <= l_half[b - 1]:
                b -= 1
            while d > l_half[b]:
                b += 1
            res = b
        return res

    @ti.func
    def slid_half(c, p, lo, hi):
        """The smallest half side h whose box of centre c, slid inside [lo, hi], holds p (one axis).

        The box [a, a + 2h], a = clamp(c - h, lo, hi - 2h), holds p >= c iff p - c <= h or
        p - lo <= 2h (its top edge is clamp(c + h, lo + 2h, hi) and p <= hi), and p < c iff
        c - p <= h or hi - p <= 2h; once 2h >= hi - lo (the box spans [lo, hi]) both hold.
        """
        # a select, not a branch: p >= c is a coin toss over a centre's neighbours
        return ti.select(p >= c, ti.min(p - c, 0.5 * (p - lo)), ti.min(c - p, 0.5 * (hi - p)))

    @ti.kernel
    def coarse_grain_chunk(pos: nd(dtype=ti.f64, ndim=2), tau: nd(dtype=ti.f64, ndim=2),
                           ncross: nd(dtype=ti.i32, ndim=1), origin: nd(dtype=ti.i32, ndim=1),
                           offsets: nd(dtype=ti.i32, ndim=1), x_sorted: nd(dtype=ti.f64, ndim=1),
                           y_sorted: nd(dtype=ti.f64, ndim=1), nc_sorted: nd(dtype=ti.i32, ndim=1),
                           tau_sorted: nd(dtype=ti.f64, ndim=1), l_half: nd(dtype=ti.f64, ndim=1),
                           inv_step: ti.f64, bounds: nd(dtype=ti.f64, ndim=1), own_index: ti.i32,
                           first: ti.i32, count: ti.i32, all_r: ti.i32, out: nd(dtype=ti.f64, ndim=1),
                           cnt: nd(dtype=ti.i32, ndim=1), run: nd(dtype=ti.f64, ndim=1), bins: nd(dtype=ti.i32, ndim=1),
                           n_c: ti.i32, n_w: ti.i32, cache_mode: ti.i32, cache_lo: nd(dtype=ti.i32, ndim=1),
                           cache_m: nd(dtype=ti.i32, ndim=1), cache_bins: nd(dtype=ti.i8, ndim=1)):
        # flat C-order arrays (a row's offset computed once, not per element): tau_sorted
        # [n_items, nr], out [nl, n_c, nr], cnt [nl, n_c, nr + 1], run [count, 2, nr], bins
        # [count, n_w].  Centre c writes only its own rows: plain stores, no atomics.
        # cache_mode (shared_neighbour_bins): 0 bin the neighbours, 1 bin them and store the window and
        # the bins of item k (cache_lo, cache_m [n_items], cache_bins [n_items, n_w]), 2 read them.
        nr = tau.shape[1]
        nl = l_half.shape[0]
        x0, x1, y0, y1 = bounds[0], bounds[1], bounds[2], bounds[3]
        for c in range(count):
            k = first + c
            nck = ncross[k]
            # m2 needs a centre's values only where it is uncensored (q < nck); the maps need all r
            nq = nr
            if all_r == 0:
                nq = nck
            for b in range(nl):
                row_o = (b * n_c + c) * nr
                row_c = (b * n_c + c) * (nr + 1)
                for q in range(nq):
                    out[row_o + q] = 0.0
                for q in range(nq + 1):
                    cnt[row_c + q] = 0
            row_b = c * n_w
            lo = 0
            m = 0
            if cache_mode == 2:  # the window and bins that an earlier pass over these origins stored
                lo = cache_lo[k]
                m = cache_m[k]
                for s in range(m):
                    bins[row_b + s] = ti.cast(cache_bins[k * n_w + s], ti.i32)
            else:
                t = origin[k]
                xk = pos[k, 0]
                yk = pos[k, 1]
                l0 = l_half[0]
                # the largest box holds every smaller one (boxes are nested in l): its y extent
                h_max = l_half[nl - 1]
                y_lo = yk - h_max
                y_hi = yk + h_max
                if ti.static(shift):
                    if 2.0 * h_max >= y1 - y0:
                        y_lo, y_hi = y0, y1
                    else:
                        y_lo = ti.min(ti.max(yk - h_max, y0), y1 - 2.0 * h_max)
                        y_hi = y_lo + 2.0 * h_max
                    y_lo = ti.min(y_lo, yk)  # the centre always (its own bin is 0, whatever the round-off)
                    y_hi = ti.max(y_hi, yk)
                # the disks of origin t with y_lo <= y <= y_hi: a window of the y-sorted list
                lo = offsets[t]
                hi = offsets[t + 1]
                while lo < hi:
                    mid = (lo + hi) // 2
                    if y_sorted[mid] < y_lo:
                        lo = mid + 1
                    else:
                        hi = mid
                jj = lo
                # first every neighbour's bin, into the centre's row of bins, then the adds: the
                # binning's long chain of arithmetic then feeds no address, and successive
                # neighbours overlap (positions, ncross and tau copied in y order: they stream)
                while jj < offsets[t + 1] and y_sorted[jj] <= y_hi:
                    d = 0.0
                    if ti.static(shift):
                        d = ti.max(slid_half(xk, x_sorted[jj], x0, x1), slid_half(yk, y_sorted[jj], y0, y1))
                    else:
                        d = ti.max(ti.abs(x_sorted[jj] - xk), ti.abs(y_sorted[jj] - yk))
                    bins[row_b + m] = centred_bin(d, l_half, l0, inv_step)
                    m += 1
                    jj += 1
                if cache_mode == 1:
                    cache_lo[k] = lo
                    cache_m[k] = m
                    for s in range(m):
                        cache_bins[k * n_w + s] = ti.cast(bins[row_b + s], ti.i8)
            for s in range(m):
                b = bins[row_b + s]
                if b < nl:
                    jj = lo + s
                    nc = ti.min(nc_sorted[jj], nq)  # a neighbour crossed beyond nq counts as crossed at nq
                    row_o = (b * n_c + c) * nr
                    row_t = jj * nr
                    for q in range(nc):
                        out[row_o + q] = out[row_o + q] + tau_sorted[row_t + q]
                    i_c = (b * n_c + c) * (nr + 1) + nc
                    cnt[i_c] = cnt[i_c] + 1
            # one pass over (l, r): running sums over bins give the box l_b (all bins <= b);
            # disk j counts for r index q iff q < ncross_j, a suffix sum of cnt over ncross.
            # The box's uncensored count n(b, q) replaces the consumed cnt[b, c, q + 1]
            # (1 for the own value at l = 1), for the permutation null.
            row_s = c * 2 * nr  # run[c, 0, :] the sums, run[c, 1, :] the counts
            for q in range(nq):
                run[row_s + q] = 0.0
                run[row_s + nr + q] = 0.0
            for b in range(nl):
                row_o = (b * n_c + c) * nr
                row_c = (b * n_c + c) * (nr + 1)
                acc = 0
                for qq in range(nq):
                    q = nq - 1 - qq
                    acc += cnt[row_c + q + 1]
                    run[row_s + q] = run[row_s + q] + out[row_o + q]
                    run[row_s + nr + q] = run[row_s + nr + q] + acc
                    n = run[row_s + nr + q]
                    val = ti.cast(ti.math.nan, ti.f64)
                    used = ti.cast(n, ti.i32)
                    if b == own_index:
                        used = 0
                        if q < nck:
                            val = tau[k, q]
                            used = 1
                    elif n > 0:
                        val = run[row_s + q] / n
                    out[row_o + q] = val
                    cnt[row_c + q + 1] = used

    @ti.kernel
    def accumulate_deviations(values: nd(dtype=ti.f64, ndim=1), used: nd(dtype=ti.i32, ndim=1),
                              ncross: nd(dtype=ti.i32, ndim=1), offsets: nd(dtype=ti.i32, ndim=1),
                              tau_bar: nd(dtype=ti.f64, ndim=1), tau_var: nd(dtype=ti.f64, ndim=1),
                              n_unc: nd(dtype=ti.i32, ndim=1), first_origin: ti.i32, first: ti.i32,
                              dev2: nd(dtype=ti.f64, ndim=1), null2: nd(dtype=ti.f64, ndim=1),
                              hist: nd(dtype=ti.i64, ndim=1), hist_lo: ti.f64, hist_width: ti.f64,
                              with_hist: ti.i32, with_null: ti.i32, inv_n: nd(dtype=ti.f64, ndim=1),
                              n_o: ti.i32, nl: ti.i32, n_c: ti.i32, nr: ti.i32, nb: ti.i32):
        # flat C-order arrays (a row's offset computed once, not per element): values [nl, n_c, nr],
        # used [nl, n_c, nr + 1], tau_bar, tau_var, n_unc [n_t0, nr], dev2, null2 [n_o, nl, nr],
        # hist [nr, nl, nb].  One l per work item, over the chunk's origins in order and each
        # origin's centres in order: each item owns its rows dev2[:, b, :], null2[:, b, :] and
        # hist[:, b, :], so the sums are deterministic and need no atomics (PAD: load balance).
        for p in range(nl * PAD):
            if p % PAD == 0:
                b = p // PAD
                for o in range(n_o):
                    t = first_origin + o
                    row_t = t * nr
                    row_o = (o * nl + b) * nr
                    for q in range(nr):
                        dev2[row_o + q] = 0.0
                        null2[row_o + q] = 0.0
                    for k in range(offsets[t], offsets[t + 1]):
                        c = k - first
                        row_v = (b * n_c + c) * nr
                        row_u = (b * n_c + c) * (nr + 1) + 1
                        for q in range(ncross[k]):
                            dev = values[row_v + q] - tau_bar[row_t + q]
                            dev2[row_o + q] = dev2[row_o + q] + dev * dev  # this item's row: no atomic
                            # E over permutations of the box mean's squared deviation: n of the origin's
                            # M uncensored values drawn without replacement, sigma^2 (M - n) / (n (M - 1)),
                            # summed here as (M - n) / n (inv_n[n] = 1 / n, inv_n[0] = 0), times
                            # sigma^2 / (M - 1) once per origin below
                            if with_null != 0:
                                n = used[row_u + q]
                                null2[row_o + q] = null2[row_o + q] + ti.cast(n_unc[row_t + q] - n, ti.f64) * inv_n[n]
                            if with_hist != 0:
                                ib = ti.cast(ti.floor((dev - hist_lo) / hist_width), ti.i32)
                                ib = ti.min(ti.max(ib, 0), nb - 1)
                                h = (q * nl + b) * nb + ib
                                hist[h] = hist[h] + 1  # this item's row: no atomic
                    for q in range(nr):
                        m = n_unc[row_t + q]
                        null2[row_o + q] = ti.select(m > 1, null2[row_o + q] * (tau_var[row_t + q] / (m - 1.0)), 0.0)

    return coarse_grain_chunk, accumulate_deviations


def _l_half(l_values: np.ndarray) -> tuple[np.ndarray, int]:
    l_values = np.asarray(l_values, dtype=np.float64)
    if l_values.ndim != 1 or l_values.size == 0 or np.any(np.diff(l_values) <= 0) or l_values[0] < 1.0:
        raise ValueError("l must be a non-empty, strictly increasing grid starting at >= 1")
    own = np.nonzero(l_values == 1.0)[0]
    return np.ascontiguousarray(l_values / 2.0), int(own[0]) if own.size else -1


BOXES = ("clip", "shift")


@dataclass(frozen=True)
class CoarseSums:
    """Per-block sums of the coarse-grained deviations.

    * ``numerator``   [n_blocks, nr, nl]: sum over centres of (tau_R^i(r, l) - tau_bar)^2.
    * ``denominator`` [n_blocks, nr]: the same at l = 1 (own values).
    * ``null_numerator`` [n_blocks, nr, nl]: its exact expectation when tau_R is permuted at
      random among the uncensored disks of each origin (:mod:`hopperhet.analysis.null`); the
      denominator does not change under such a permutation.
    * ``hist``        [nr, nl, nbins] i64 counts of tau_R^i(r, l) - tau_bar on ``edges``.
    * ``edges``       [nbins + 1] common bin edges.
    """

    numerator: np.ndarray
    denominator: np.ndarray
    null_numerator: np.ndarray
    hist: np.ndarray
    edges: np.ndarray

    def m2(self, blocks: np.ndarray | None = None, *, null: bool = False) -> np.ndarray:
        """m2 [nr, nl] from all blocks (or from the blocks selected by the boolean mask ``blocks``);
        ``null``: the permutation null's m2 instead."""
        sel = slice(None) if blocks is None else blocks
        num = (self.null_numerator if null else self.numerator)[sel].sum(axis=0)
        return ratio_m2(num, self.denominator[sel].sum(axis=0))

    def density(self) -> np.ndarray:
        """[nr, nl, nbins] histograms normalised as densities (integral 1; NaN where empty)."""
        widths = np.diff(self.edges)
        total = self.hist.sum(axis=-1, keepdims=True).astype(np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = self.hist / (total * widths)
        out[np.broadcast_to(total == 0, out.shape)] = np.nan
        return out


def ratio_m2(numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
    """m2 [nr, nl] = numerator [nr, nl] / denominator [nr] (NaN where the denominator is 0)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        out = numerator / denominator[:, None]
    out[denominator <= 0] = np.nan
    return out


def deviation_range(tau: np.ndarray, tau_bar: np.ndarray, origins: Origins) -> tuple[float, float]:
    """(min, max) of tau_R^i(r) - tau_bar(r; t0) over uncensored items: covers every l, since a
    coarse-grained value is a mean of single-disk values of the same origin."""
    st = origin_statistics(tau, origins, tau_bar)
    if not (st["count"] > 0).any():
        return -1.0, 1.0
    lo, hi = float(st["lo"].min()), float(st["hi"].max())
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    return lo, hi


def origin_moments(tau: np.ndarray, origins: Origins) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau_bar, sigma^2, M), each [n_t0, nr]: the mean (:func:`~.relaxation.mean_per_origin`),
    the population variance (1/M) and the number M of the uncensored values of each origin."""
    st = origin_statistics(tau, origins)
    counts = st["count"]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = st["total"] / counts
        var = st["ss"] / counts
    mean[counts == 0] = np.nan
    var[counts == 0] = 0.0
    return mean, var, counts.astype(np.int32)


def _chunks(origins: Origins, chunk_items: int):
    """(first_origin, end_origin) runs of whole, non-empty origins of at most ``chunk_items`` items
    (one origin alone when it is larger)."""
    offsets = origins.offsets
    n_t0 = origins.n_t0
    k = 0
    while k < n_t0:
        start = k
        k += 1
        while k < n_t0 and offsets[k + 1] - offsets[start] <= chunk_items:
            k += 1
        if offsets[k] > offsets[start]:
            yield start, k


#: Bytes of neighbour bins a value pass may keep for later passes (:func:`shared_neighbour_bins`).
SHARED_BINS_BYTES = 64 << 20
_shared_bins: contextvars.ContextVar = contextvars.ContextVar("hopperhet_shared_bins", default=None)


@contextlib.contextmanager
def shared_neighbour_bins(max_bytes: int = SHARED_BINS_BYTES):
    """Inside the block, value passes over the same origins, l grid and box bin each (centre,
    neighbour) pair once: the first stores every centre's window and its neighbours' bins (a
    byte each; a pass with more than ``max_bytes`` of them does not), later ones read them.  The
    bins depend only on the positions, so every result is bitwise the same.  run_analysis's
    passes on every m-th origin (the null's, chi_4's and the cross-correlations') share one set."""
    token = _shared_bins.set({"max_bytes": int(max_bytes), "stored": {}})
    try:
        yield
    finally:
        _shared_bins.reset(token)


def _bins_key(origins: Origins, l_half: np.ndarray, box: str, region) -> bytes:
    h = hashlib.blake2b(digest_size=16)
    for a in (origins.offsets, origins.position, l_half):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr((box, None if region is None else tuple(float(v) for v in region))).encode())
    return h.digest()


class _ValuePass:
    """The value kernel over chunks of whole origins (:func:`_chunks`, at most ``chunk_cap``
    centres), with its work arrays: after :meth:`run`, ``out`` [nl, chunk_cap + 1, nr] holds the
    chunk's values and ``cnt`` [nl, chunk_cap + 1, nr + 1] their uncensored counts (one spare
    centre per l, so that a centre's rows for successive l do not lie a multiple of 4 KiB apart,
    4096 centres x 30 r x 8 bytes, where they would compete for one L1 set)."""

    def __init__(self, tau, ncross, origins: Origins, l_half: np.ndarray, own: int, box: str, region,
                 chunk_cap: int):
        nr, nl = tau.shape[1], l_half.size
        self.args = _common_args(tau, ncross, origins, l_half, region)
        self.ncross = self.args[2]  # the contiguous i32 copy _common_args made for the kernels
        self.kernel = _kernels(_shift(box, region))[0]
        self.own, self.n_c = own, chunk_cap + 1
        self.out = np.empty((nl, self.n_c, nr))
        self.cnt = np.empty((nl, self.n_c, nr + 1), np.int32)
        self.run_ = np.empty((chunk_cap, 2, nr))
        self.bins = np.empty((chunk_cap, int(origins.counts().max(initial=1))), np.int32)  # neighbours' bins
        # the shared bins (shared_neighbour_bins): 0 none, 1 store them, 2 read them
        self.cache_mode, self._key = 0, None
        self.cache = (np.zeros(1, np.int32), np.zeros(1, np.int32), np.zeros(1, np.int8))
        shared, n, n_w = _shared_bins.get(), origins.n_items, self.bins.shape[1]
        if shared is not None and nl < 127 and 0 < n * n_w <= min(shared["max_bytes"], 2**31 - 1):
            key = _bins_key(origins, l_half, box, region)
            if key in shared["stored"]:
                self.cache_mode, self.cache = 2, shared["stored"][key]
            else:
                self.cache_mode, self._key = 1, key
                self.cache = (np.empty(n, np.int32), np.empty(n, np.int32), np.empty(n * n_w, np.int8))

    def run(self, first: int, count: int, all_r: bool) -> None:
        """Centres first .. first + count - 1 (whole origins); every r with ``all_r``, else each
        centre's uncensored r only."""
        self.kernel(*self.args, self.own, first, count, int(all_r), self.out.ravel(), self.cnt.ravel(),
                    self.run_.ravel(), self.bins.ravel(), self.n_c, self.bins.shape[1], self.cache_mode, *self.cache)

    def finish(self) -> None:
        """After :meth:`run` has covered every item: offer the stored bins to later passes."""
        shared = _shared_bins.get()
        if self.cache_mode == 1 and shared is not None:
            shared["stored"][self._key] = self.cache


def coarse_sums(tau: np.ndarray, ncross: np.ndarray, tau_bar: np.ndarray, origins: Origins,
                l_values: np.ndarray, block_of_origin: np.ndarray, n_blocks: int, *, box: str = "clip",
                region=None, nbins: int = 100, histograms: bool = True, null_expectation: bool = True, chunk_items: int = 4096,
                progress: Callable[[float], None] | None = None) -> CoarseSums:
    """Accumulate m2 numerators/denominators per block, the permutation null's expected
    numerators and the histograms (see module docstring).

    ``tau`` [n_items, nr], ``ncross`` [n_items], ``tau_bar`` [n_t0, nr] (the per-origin mean of
    the uncensored values, as :func:`origin_moments` gives it), ``l_values`` [nl],
    ``block_of_origin`` [n_t0] int in [0, n_blocks).  ``box``: "clip" or "shift" (module
    docstring); "shift" needs ``region``.  ``histograms=False`` skips them (``hist`` all 0 on
    placeholder ``edges``),
    ``null_expectation=False`` the null's expected numerators (all 0).
    ``progress(fraction)`` after each chunk.
    """
    l_half, own = _l_half(l_values)
    nr, nl = tau.shape[1], l_half.size
    lo, hi = deviation_range(tau, tau_bar, origins) if histograms else (0.0, 1.0)
    width = (hi - lo) / nbins
    edges = lo + width * np.arange(nbins + 1)
    edges[-1] = hi
    num = np.zeros((n_blocks, nr, nl))
    null = np.zeros((n_blocks, nr, nl))
    den = np.zeros((n_blocks, nr))
    hist = np.zeros((nr, nl, nbins), np.int64)
    chunk_cap = max(int(chunk_items), int(origins.counts().max(initial=0)))
    values = _ValuePass(tau, ncross, origins, l_half, own, box, region, chunk_cap)
    deviations_kernel = _kernels(_shift(box, region))[1]
    ncross = values.ncross
    tau_bar = np.ascontiguousarray(tau_bar)
    if null_expectation:
        _, tau_var, n_unc = origin_moments(tau, origins)
    else:
        tau_var, n_unc = np.zeros((origins.n_t0, nr)), np.zeros((origins.n_t0, nr), np.int32)
    block_of_origin = np.asarray(block_of_origin)
    with np.errstate(divide="ignore"):
        inv_n = np.where(np.arange(chunk_cap + 2) > 0, 1.0 / np.arange(chunk_cap + 2), 0.0)  # a box's count n <= M
    flat = np.ravel  # the deviation pass takes flat views of these C-contiguous arrays
    done = 0
    for o0, o1 in _chunks(origins, chunk_cap):
        first, count = int(origins.offsets[o0]), int(origins.offsets[o1] - origins.offsets[o0])
        values.run(first, count, all_r=False)
        dev2 = np.empty((o1 - o0, nl, nr))
        null2 = np.empty((o1 - o0, nl, nr))
        deviations_kernel(flat(values.out), flat(values.cnt), ncross, origins.offsets, flat(tau_bar), flat(tau_var),
                          flat(n_unc), o0, first, flat(dev2), flat(null2), flat(hist), lo, width, int(histograms),
                          int(null_expectation), inv_n, o1 - o0, nl, values.n_c, nr, hist.shape[2])
        blocks = block_of_origin[o0:o1]
        np.add.at(num, blocks, dev2.transpose(0, 2, 1))  # in origin order: whatever the threads and chunk_items
        np.add.at(null, blocks, null2.transpose(0, 2, 1))
        done += count
        if progress is not None:
            progress(done / max(origins.n_items, 1))
    values.finish()
    if own < 0:
        np.add.at(den, block_of_origin, origin_statistics(tau, origins, tau_bar)["ss"])
    if own >= 0:
        den = num[:, :, own].copy()
    return CoarseSums(numerator=num, denominator=den, null_numerator=null, hist=hist, edges=edges)


def coarse_values_all(tau: np.ndarray, ncross: np.ndarray, origins: Origins, l_values: np.ndarray, *,
                      box: str = "clip", region=None, chunk_items: int = 4096) -> np.ndarray:
    """tau_R^i(r, l) [n_items, nr, nl] for every item of ``origins`` (each centre among the disks
    of its own origin; every r, as for the maps), any l order: one kernel launch per chunk of
    whole origins."""
    l_values = np.asarray(l_values, dtype=np.float64)
    order = np.argsort(l_values)
    uniq, inverse = np.unique(l_values[order], return_inverse=True)
    l_half, own = _l_half(uniq)
    nr, n = tau.shape[1], origins.n_items
    values = np.empty((n, nr, l_half.size))
    if n:
        chunk_cap = max(int(chunk_items), int(origins.counts().max(initial=0)))
        pass_ = _ValuePass(tau, ncross, origins, l_half, own, box, region, chunk_cap)
        for o0, o1 in _chunks(origins, chunk_cap):
            first, count = int(origins.offsets[o0]), int(origins.offsets[o1] - origins.offsets[o0])
            pass_.run(first, count, all_r=True)
            values[first:first + count] = pass_.out[:, :count].transpose(1, 2, 0)
        pass_.finish()
    if uniq.size != l_values.size or np.any(order != np.arange(l_values.size)):  # back from the sorted, distinct l
        result = np.empty((n, nr, l_values.size))
        result[:, :, order] = values[:, :, inverse]
        values = result
    return values


def coarse_values(tau: np.ndarray, ncross: np.ndarray, origins: Origins, l_values: np.ndarray,
                  origin_index: int, *, box: str = "clip", region=None) -> np.ndarray:
    """tau_R^i(r, l) [n_A, nr, nl] for the disks in A at one origin (for the maps), any l order."""
    first, last = int(origins.offsets[origin_index]), int(origins.offsets[origin_index + 1])
    count = last - first
    one = Origins(t0_frames=origins.t0_frames[origin_index:origin_index + 1],
                  offsets=np.array([0, count], np.int32), frame=origins.frame[first:last],
                  origin=np.zeros(count, np.int32), disk=origins.disk[first:last], end=origins.end[first:last],
                  position=np.ascontiguousarray(origins.position[first:last]))
    return coarse_values_all(tau[first:last], ncross[first:last], one, l_values, box=box, region=region)


def _shift(box: str, region) -> bool:
    if box not in BOXES:
        raise ValueError(f"box = {box!r}: expected one of {', '.join(BOXES)}")
    if box == "shift" and region is None:
        raise ValueError("box = 'shift' needs the region the boxes slide in")
    return box == "shift"


def _common_args(tau, ncross, origins: Origins, l_half, region):
    inv_step = 1.0 / (l_half[1] - l_half[0]) if l_half.size > 1 else 0.0
    by_y = origins.order_within(origins.position[:, 1])  # y order within each origin
    x_sorted = np.ascontiguousarray(origins.position[by_y, 0])
    y_sorted = np.ascontiguousarray(origins.position[by_y, 1])
    ncross = np.ascontiguousarray(ncross, dtype=np.int32)
    bounds = np.asarray((0.0, 0.0, 0.0, 0.0) if region is None else region, dtype=np.float64)
    return (origins.position, np.ascontiguousarray(tau), ncross, origins.origin, origins.offsets, x_sorted, y_sorted,
            ncross[by_y], np.take(tau, by_y, axis=0).ravel(), l_half, inv_step, bounds)


# ------------------------------------------------------------------------ xi, r_c, xi*
def xi_of_r(m2: np.ndarray, l_values: np.ndarray) -> np.ndarray:
    """xi(r) [nr] = trapezoid integral of m2(r, l) over the l grid (NaN if any m2 is NaN)."""
    l_values = np.asarray(l_values, dtype=np.float64)
    if l_values.size < 2:
        return np.zeros(m2.shape[0])
    dl = np.diff(l_values)
    return ((m2[:, 1:] + m2[:, :-1]) * 0.5 * dl).sum(axis=1)


@dataclass(frozen=True)
class Peak:
    """The peak of xi(r): refined r_c and xi*, the grid argmax, and whether it was refined."""

    r_c: float
    xi_star: float
    r_c_grid: float
    index: int
    refined: bool


def xi_peak(r: np.ndarray, xi: np.ndarray) -> Peak:
    """r_c = argmax xi with a parabola through the grid peak and its neighbours.

    The vertex of the parabola through (r_{k-1}, xi_{k-1}), (r_k, xi_k), (r_{k+1}, xi_{k+1})
    (any spacing) gives r_c, clipped to [r_{k-1}, r_{k+1}], and xi* is the parabola's value
    there.  At a grid end, next to a NaN, or for a non-concave triple, r_c = r_k and
    xi* = xi_k.  All NaN: NaN.
    """
    r = np.asarray(r, dtype=np.float64)
    xi = np.asarray(xi, dtype=np.float64)
    finite = np.isfinite(xi)
    if not finite.any():
        return Peak(np.nan, np.nan, np.nan, -1, False)
    k = int(np.nanargmax(np.where(finite, xi, -np.inf)))
    if 0 < k < len(r) - 1 and finite[k - 1] and finite[k + 1]:
        x0, x1, x2 = r[k - 1], r[k], r[k + 1]
        y0, y1, y2 = xi[k - 1], xi[k], xi[k + 1]
        # Lagrange form -> a x^2 + b x + c
        d0 = (x0 - x1) * (x0 - x2)
        d1 = (x1 - x0) * (x1 - x2)
        d2 = (x2 - x0) * (x2 - x1)
        a = y0 / d0 + y1 / d1 + y2 / d2
        b = -(y0 * (x1 + x2) / d0 + y1 * (x0 + x2) / d1 + y2 * (x0 + x1) / d2)
        c = y0 * x1 * x2 / d0 + y1 * x0 * x2 / d1 + y2 * x0 * x1 / d2
        if a < 0:
            xv = float(np.clip(-b / (2 * a), x0, x2))
            return Peak(xv, float(a * xv * xv + b * xv + c), float(x1), k, True)
    return Peak(float(r[k]), float(xi[k]), float(r[k]), k, False)
