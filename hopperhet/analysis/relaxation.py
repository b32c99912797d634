"""First-passage relaxation times tau_R^i(r; t0) for a whole r grid in one pass.

tau_R^i(r; t0) = the first t - t0 with |R_i(t0, t)| >= r (MODEL.md), R the running sum of
flow-subtracted steps.  Between snapshots |R| is interpolated linearly in time: if r is
first reached between frames f-1 and f,

    tau = (t_{f-1} - t0) + (r - |R_{f-1}|) / (|R_f| - |R_{f-1}|) (t_f - t_{f-1}),

exact for straight-line motion at constant speed, and non-decreasing in r.  The disk is
followed only up to its segment end (it leaves A, vanishes, is re-inserted, v_f is unknown
or the record ends); an r not reached by then is *censored*: tau = NaN.  Because |R| is
compared against an increasing grid, the crossed r form a prefix: ``ncross[k]`` r values
crossed, the rest censored.

One Taichi-parallel kernel launch handles every (t0, disk) item; each item walks forward
once and records all r.  Each item writes only its own outputs, so the result does not
depend on the thread count.
"""

import functools

import numpy as np

from ._taichi import ensure_taichi
from .origins import Origins


@functools.cache
def _kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def walk_first_passage(times: nd(dtype=ti.f64, ndim=1), steps: nd(dtype=ti.f64, ndim=3),
                           frame: nd(dtype=ti.i32, ndim=1), disk: nd(dtype=ti.i32, ndim=1),
                           end: nd(dtype=ti.i32, ndim=1), r: nd(dtype=ti.f64, ndim=1),
                           tau: nd(dtype=ti.f64, ndim=2), ncross: nd(dtype=ti.i32, ndim=1)):
        nr = r.shape[0]
        for k in range(frame.shape[0]):
            a = frame[k]
            i = disk[k]
            e = end[k]
            t0 = times[a]
            rx = ti.cast(0.0, ti.f64)  # explicit f64: correct even if Taichi runs with default_fp=f32
            ry = ti.cast(0.0, ti.f64)
            prev = ti.cast(0.0, ti.f64)
            j = 0
            f = a + 1
            while f <= e and j < nr:
                rx += steps[i, f, 0]
                ry += steps[i, f, 1]
                cur = ti.sqrt(rx * rx + ry * ry)
                while j < nr and cur >= r[j]:
                    frac = (r[j] - prev) / (cur - prev)
                    tau[k, j] = (times[f - 1] - t0) + frac * (times[f] - times[f - 1])
                    j += 1
                prev = cur
                f += 1
            ncross[k] = j

    return walk_first_passage


def first_passage_times(times: np.ndarray, steps: np.ndarray, origins: Origins,
                        r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """tau [n_items, nr] f64 (NaN = censored) and ncross [n_items] i32 for every item.

    ``times`` [F]; ``steps`` [N, F, 2] flow-subtracted steps (disk-major); ``r`` [nr] strictly
    increasing and > 0.
    """
    r = np.ascontiguousarray(r, dtype=np.float64)
    if r.ndim != 1 or r.size == 0 or np.any(r <= 0) or np.any(np.diff(r) <= 0):
        raise ValueError("r must be a non-empty, strictly increasing grid of positive distances")
    tau = np.full((origins.n_items, r.size), np.nan)
    ncross = np.zeros(origins.n_items, np.int32)
    if origins.n_items == 0:
        return tau, ncross
    if steps.size >= 2**31 or tau.size >= 2**31:
        raise ValueError("arrays beyond 2^31 elements are not supported by the kernels; use fewer frames")
    _kernel()(np.ascontiguousarray(times, dtype=np.float64), np.ascontiguousarray(steps), origins.frame,
              origins.disk, origins.end, r, tau, ncross)
    return tau, ncross


@functools.cache
def _statistics_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def origin_statistics(values: nd(dtype=ti.f64, ndim=2), offsets: nd(dtype=ti.i32, ndim=1),
                          ref: nd(dtype=ti.f64, ndim=2), own_ref: ti.i32, second: ti.i32,
                          total: nd(dtype=ti.f64, ndim=2), count: nd(dtype=ti.i64, ndim=2),
                          ss: nd(dtype=ti.f64, ndim=2), lo: nd(dtype=ti.f64, ndim=2), hi: nd(dtype=ti.f64, ndim=2)):
        nr = values.shape[1]
        inf = ti.cast(ti.math.inf, ti.f64)
        for o in range(offsets.shape[0] - 1):  # one origin per work item: its sums in item order
            for q in range(nr):
                total[o, q] = 0.0
                count[o, q] = 0
            for k in range(offsets[o], offsets[o + 1]):
                for q in range(nr):
                    v = values[k, q]
                    if ti.abs(v) < inf:  # finite (NaN fails too)
                        total[o, q] += v
                        count[o, q] += 1
            if second != 0:
                for q in range(nr):
                    ss[o, q] = 0.0
                    lo[o, q] = inf
                    hi[o, q] = -inf
                    if own_ref != 0:
                        ref[o, q] = total[o, q] / ti.cast(count[o, q], ti.f64)
                for k in range(offsets[o], offsets[o + 1]):
                    for q in range(nr):
                        d = values[k, q] - ref[o, q]
                        if ti.abs(d) < inf:  # a finite value about a finite reference
                            ss[o, q] += d * d
                            lo[o, q] = ti.min(lo[o, q], d)
                            hi[o, q] = ti.max(hi[o, q], d)

    return origin_statistics


def origin_statistics(values: np.ndarray, origins: Origins, ref: np.ndarray | None = None, *,
                      deviations: bool = True) -> dict:
    """Per origin and column, over the finite entries of ``values`` [n_items, nr] (NaN: censored):
    ``total`` (their sum, in item order), ``count``, and with ``deviations`` the sum of squared
    deviations ``ss`` and their extremes ``lo`` and ``hi`` over the finite deviations from ``ref``
    [n_t0, nr] (default: the origin's own mean, total / count).  Each [n_t0, nr].

    One Taichi work item per origin adds its values one by one in item order, so the sums do not
    depend on the thread count.  (``np.add.reduceat`` along axis 0, used before, adds in an
    order of its own: the last bits of a mean differ between the two, 2e-15 relative at most on a
    paper-scale record.)
    """
    values = np.ascontiguousarray(values, dtype=np.float64)
    n_o, nr = origins.n_t0, values.shape[1]
    out = {"total": np.zeros((n_o, nr)), "count": np.zeros((n_o, nr), np.int64)}
    if deviations:
        out.update(ss=np.zeros((n_o, nr)), lo=np.full((n_o, nr), np.inf), hi=np.full((n_o, nr), -np.inf))
    own = ref is None
    ref = np.empty((n_o, nr)) if own else np.ascontiguousarray(ref, dtype=np.float64)
    if n_o and nr:
        if values.size >= 2**31:
            raise ValueError("arrays beyond 2^31 elements are not supported by the kernels; use fewer frames")
        spare = np.empty((1, 1))
        _statistics_kernel()(values, origins.offsets, ref, int(own), int(deviations), out["total"], out["count"],
                             out.get("ss", spare), out.get("lo", spare), out.get("hi", spare))
    return out


def mean_per_origin(tau: np.ndarray, origins: Origins) -> np.ndarray:
    """tau_bar(r; t0) [n_t0, nr]: mean over the uncensored disks in A at t0 (NaN if none)."""
    st = origin_statistics(tau, origins, deviations=False)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = st["total"] / st["count"]
    out[st["count"] == 0] = np.nan
    return out


def censoring(ncross: np.ndarray, nr: int) -> tuple[np.ndarray, np.ndarray]:
    """(censored_fraction [nr], n_samples [nr]): per r, the censored share of all items and the uncensored count."""
    n_items = len(ncross)
    n_samples = np.array([(ncross > q).sum() for q in range(nr)], dtype=np.int64)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = 1.0 - n_samples / n_items if n_items else np.full(nr, np.nan)
    return np.asarray(frac, dtype=np.float64), n_samples
