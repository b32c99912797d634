"""The permutation null of xi(r): what xi would be if tau_R had no spatial correlation.

Null hypothesis: given where the disks of an origin sit and which of them are censored at r,
their relaxation times tau_R^i(r) are spatially random.  A null sample shuffles tau_R(r)
among the uncensored disks of each origin (MODEL.md "Censoring and the null") and repeats the
coarse graining; xi_null(r) is the mean over such shuffles and its spread the null's noise.

* The mean needs no sampling: :mod:`hopperhet.analysis.coarse` sums its exact expectation
  (``CoarseSums.null_numerator``) in the same pass as the data.
* The spread comes from ``K`` sampled shuffles, :func:`sampled_null_xi`.  Shuffle k orders
  the items of every origin by the counter-based hash of (seed, ``hopperhet.rng.STREAM_NULL``, k n_items + item)
  (:mod:`hopperhet.rng`); at each r the uncensored items take each other's values in that
  order.  That is a uniform random permutation of each origin's uncensored set at every r,
  bitwise the same whatever the thread count.

xi_excess(r) = xi(r) - xi_null(r) is the part of xi that spatial correlation carries.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .coarse import coarse_sums, ratio_m2, xi_of_r
from .origins import Origins

def shuffled_tau(tau: np.ndarray, ncross: np.ndarray, origins: Origins, seed: int, sample: int) -> np.ndarray:
    """tau [n_items, nr] with every column's uncensored values permuted within each origin.

    Censored entries (NaN, q >= ncross) stay where they are; shuffle ``sample`` of ``seed``.
    """
    from hopperhet.rng import STREAM_NULL, hash64

    n_items = origins.n_items
    keys = hash64(seed, STREAM_NULL, np.uint64(sample) * np.uint64(n_items) + np.arange(n_items, dtype=np.uint64))
    order = np.lexsort((keys, origins.origin))  # grouped by origin, random within each
    out = np.array(tau, dtype=np.float64, copy=True)
    ncross_order = ncross[order]
    for q in range(tau.shape[1]):
        src = order[ncross_order > q]  # uncensored items, grouped by origin, in shuffled order
        dst = np.nonzero(ncross > q)[0]  # the same items, grouped by origin, in item order
        out[dst, q] = tau[src, q]
    return out


@dataclass(frozen=True)
class NullSamples:
    """``xi`` [K, nr]: xi(r) of each sampled shuffle; ``seed``; ``sd`` [nr] their spread
    (std, ddof 1; NaN for K < 2); ``mean`` [nr] their mean."""

    xi: np.ndarray
    seed: int

    @property
    def k(self) -> int:
        return int(self.xi.shape[0])

    @property
    def mean(self) -> np.ndarray:
        return self.xi.mean(axis=0) if self.k else np.full(self.xi.shape[1], np.nan)

    @property
    def sd(self) -> np.ndarray:
        return self.xi.std(axis=0, ddof=1) if self.k > 1 else np.full(self.xi.shape[1], np.nan)


def sampled_null_xi(tau: np.ndarray, ncross: np.ndarray, tau_bar: np.ndarray, origins: Origins,
                    l_values: np.ndarray, denominator: np.ndarray, k: int, seed: int, *, box: str = "clip",
                    region=None, chunk_items: int = 4096, progress=None) -> NullSamples:
    """xi(r) of ``k`` shuffles (module docstring); ``denominator`` [nr] the data's m2 denominator
    (a permutation invariant).  ``progress(fraction)`` after each chunk of each shuffle."""
    nr = tau.shape[1]
    out = np.empty((k, nr))
    one_block = np.zeros(origins.n_t0, np.int32)
    for s in range(k):
        perm = shuffled_tau(tau, ncross, origins, seed, s)
        sums = coarse_sums(perm, ncross, tau_bar, origins, l_values, one_block, 1, box=box, region=region,
                           histograms=False, chunk_items=chunk_items,
                           progress=None if progress is None else (lambda f, s=s: progress((s + f) / k)))
        out[s] = xi_of_r(ratio_m2(sums.numerator[0], denominator), l_values)
    return NullSamples(xi=out, seed=int(seed))
