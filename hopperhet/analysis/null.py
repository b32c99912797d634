"""The permutation null of xi(r): what xi would be if tau_R had no spatial correlation.

Null hypothesis: given where the disks of an origin sit and which of them are censored at r,
their relaxation times tau_R^i(r) are spatially random.  A null sample shuffles tau_R(r)
among the uncensored disks of each origin (MODEL.md "Censoring and the null") and repeats the
coarse graining; xi_null(r) is the mean over such shuffles and its spread the null's noise.

* The mean needs no sampling: :mod:`hopperhet.analysis.coarse` sums its exact expectation
  (``CoarseSums.null_numerator``) in the same pass as the data.
* The spread comes from ``K`` sampled shuffles, :func:`sampled_null_xi`, evaluated on every
  m-th origin (``null_origin_stride``) and pooled over origins.  Shuffle k orders
  the items of every origin by the counter-based hash of (seed, ``hopperhet.rng.STREAM_NULL``, k n_items + item)
  (:mod:`hopperhet.rng`); at each r the uncensored items take each other's values in that
  order.  That is a uniform random permutation of each origin's uncensored set at every r,
  bitwise the same whatever the thread count.

xi_excess(r) = xi(r) - xi_null(r) is the part of xi that spatial correlation carries.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .coarse import coarse_sums
from .origins import Origins

def shuffled_tau(tau: np.ndarray, ncross: np.ndarray, origins: Origins, seed: int, sample: int, *,
                 item_ids: np.ndarray | None = None, n_total: int | None = None) -> np.ndarray:
    """tau [n_items, nr] with every column's uncensored values permuted within each origin.

    Censored entries (NaN, q >= ncross) stay where they are; shuffle ``sample`` of ``seed``.
    Each item's random key comes from its number: ``item_ids`` (default 0..n_items-1) among
    ``n_total`` items (default n_items), so that shuffling a subset of whole origins of a larger
    set, given their numbers there, permutes them as shuffling the whole set would.
    """
    from hopperhet.rng import STREAM_NULL, hash64

    n_items = origins.n_items
    ids = np.arange(n_items, dtype=np.uint64) if item_ids is None else np.asarray(item_ids, dtype=np.uint64)
    total = n_items if n_total is None else int(n_total)
    keys = hash64(seed, STREAM_NULL, np.uint64(sample) * np.uint64(total) + ids)
    order = origins.order_within(keys)  # grouped by origin, random within each
    out = np.array(tau, dtype=np.float64, copy=True)
    ncross_order = ncross[order]
    for q in range(tau.shape[1]):
        src = order[ncross_order > q]  # uncensored items, grouped by origin, in shuffled order
        dst = np.nonzero(ncross > q)[0]  # the same items, grouped by origin, in item order
        out[dst, q] = tau[src, q]
    return out


@dataclass(frozen=True)
class NullSamples:
    """``xi`` [K, nr]: each sampled shuffle's xi(r) (over the sampled origins, scaled to all of
    them); ``sd`` [nr]: the spread of xi_null over shuffles of all origins (NaN for K < 2);
    ``seed``; ``origin_stride`` m: shuffles were evaluated on every m-th origin."""

    xi: np.ndarray
    sd: np.ndarray
    seed: int
    origin_stride: int

    @property
    def k(self) -> int:
        return int(self.xi.shape[0])


def subset_origins(origins: Origins, stride: int) -> tuple[Origins, np.ndarray, np.ndarray]:
    """(every ``stride``-th origin as an :class:`Origins`, their indices, the item mask)."""
    sel = np.arange(0, origins.n_t0, stride)
    mask = np.zeros(origins.n_t0, bool)
    mask[sel] = True
    items = mask[origins.origin]
    counts = origins.counts()[sel]
    offsets = np.zeros(sel.size + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])
    sub = Origins(t0_frames=origins.t0_frames[sel], offsets=offsets, frame=origins.frame[items],
                  origin=np.repeat(np.arange(sel.size, dtype=np.int32), counts),
                  disk=origins.disk[items], end=origins.end[items],
                  position=np.ascontiguousarray(origins.position[items]))
    return sub, sel, items


def sampled_null_xi(tau: np.ndarray, ncross: np.ndarray, tau_bar: np.ndarray, origins: Origins,
                    l_values: np.ndarray, denominator: np.ndarray, k: int, seed: int, *, origin_stride: int = 1,
                    box: str = "clip", region=None, chunk_items: int = 4096, progress=None) -> NullSamples:
    """``k`` shuffles (module docstring) on every ``origin_stride``-th origin.

    Origins are shuffled independently, so the variance of xi_null over shuffles is the sum of
    the origins' own variances: each sampled origin's contribution to xi (its numerator over
    ``denominator`` [nr], the data's, a permutation invariant) gets its variance over the k
    shuffles (ddof 1), and their sum, scaled by n_t0 / n_sampled, is sd^2.  Pooling over
    origins makes sd precise with few shuffles, and the stride makes them cheap.
    """
    nr = tau.shape[1]
    if k == 0:
        return NullSamples(np.zeros((0, nr)), np.full(nr, np.nan), int(seed), int(origin_stride))
    sub, sel, items = subset_origins(origins, origin_stride)
    tau_s, ncross_s, tau_bar_s = tau[items], ncross[items], tau_bar[sel]
    blocks = np.arange(sub.n_t0, dtype=np.int32)
    l_values = np.asarray(l_values, dtype=np.float64)
    dl = np.diff(l_values)
    per_origin = np.empty((k, sub.n_t0, nr))
    # the k shuffles as columns of one field, interleaved by r (column q k + s: shuffle s at r_q),
    # so that an item censored beyond r_q is censored beyond column q k + k - 1: a prefix, as one
    # shuffle's; one coarse-graining then serves them all, each column as alone
    perms = np.stack([shuffled_tau(tau_s, ncross_s, sub, seed, s) for s in range(k)], axis=2)  # [n, nr, k]
    sums = coarse_sums(perms.reshape(len(tau_s), nr * k), k * np.asarray(ncross_s, dtype=np.int32),
                       np.repeat(tau_bar_s, k, axis=1), sub, l_values, blocks, sub.n_t0, box=box, region=region,
                       histograms=False, null_expectation=False, chunk_items=chunk_items, progress=progress)
    for s in range(k):
        num = sums.numerator[:, s::k, :]  # [n_sub, nr, nl]
        with np.errstate(invalid="ignore", divide="ignore"):
            per_origin[s] = ((num[:, :, 1:] + num[:, :, :-1]) * 0.5 * dl).sum(axis=-1) / denominator[None, :]
    scale = origins.n_t0 / sub.n_t0
    xi = scale * per_origin.sum(axis=1)
    sd = np.sqrt(scale * per_origin.var(axis=0, ddof=1).sum(axis=0)) if k > 1 else np.full(nr, np.nan)
    return NullSamples(xi=xi, sd=sd, seed=int(seed), origin_stride=int(origin_stride))
