"""The self-overlap and chi_4 against a direct NumPy computation, and against the two limits
that bracket it: independent disks (chi_4 = Q (1 - Q)) and disks that move together
(chi_4 = n Q (1 - Q))."""
import numpy as np
import pytest

from hopperhet.analysis.chi4 import UNKNOWN, chi4, self_overlap
from hopperhet.analysis.origins import build_origins, origin_frames


def _record(n=40, f=240, seed=0, together=False):
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, 0.08, (n, f, 2))
    if together:  # every disk takes the same steps: one collective displacement per origin
        steps[:] = steps[:1]
    steps[:, 0] = 0.0
    in_a = np.ones((f, n), bool)
    end = np.minimum(np.arange(f)[:, None] + rng.integers(20, 200, (f, n)), f - 1)
    pos = np.cumsum(steps, axis=1).transpose(1, 0, 2)
    return steps, build_origins(in_a, end, pos, origin_frames(f, 7))


def _direct(steps, origins, a, lags):
    """q by explicit sums of the steps, then Q and chi_4 by loops over origins."""
    q = np.full((origins.n_items, len(lags)), UNKNOWN, np.int8)
    for k in range(origins.n_items):
        f0, i, e = origins.frame[k], origins.disk[k], origins.end[k]
        for m, lag in enumerate(lags):
            if f0 + lag <= e:
                r = steps[i, f0 + 1:f0 + lag + 1].sum(axis=0)
                q[k, m] = int(np.hypot(*r) < a)
    Q, chi = np.zeros(len(lags)), np.zeros(len(lags))
    for m in range(len(lags)):
        per = [q[origins.offsets[o]:origins.offsets[o + 1], m] for o in range(origins.n_t0)]
        per = [p[p >= 0] for p in per]
        Q[m] = sum(p.sum() for p in per) / sum(p.size for p in per)
        chi[m] = sum(p.size * (p.mean() - Q[m]) ** 2 for p in per if p.size) / sum(p.size > 0 for p in per)
    return q, Q, chi


def test_overlap_and_chi4_match_the_direct_computation(taichi_runtime):
    steps, origins = _record()
    lags = np.array([1, 2, 5, 9, 20, 40, 80])
    both = self_overlap(steps, origins, [0.5, 0.2], lags)  # one walk, two probe lengths
    q = both[:, 0]
    q_ref, Q_ref, chi_ref = _direct(steps, origins, 0.5, lags)
    np.testing.assert_array_equal(q, q_ref)
    np.testing.assert_array_equal(both[:, 1], _direct(steps, origins, 0.2, lags)[0])
    res = chi4(q, origins, np.arange(steps.shape[1], dtype=float) * 0.1, lags, 0.5)
    np.testing.assert_allclose(res.Q, Q_ref, rtol=1e-12)
    np.testing.assert_allclose(res.chi4, chi_ref, rtol=1e-12)
    np.testing.assert_allclose(res.lag_time, lags * 0.1, rtol=1e-12)
    known = (q >= 0).sum(axis=0)
    np.testing.assert_allclose(res.censored, 1.0 - known / origins.n_items)
    assert np.all(np.diff(res.censored) >= 0)  # later lags: more items past their end


def test_chi4_lies_between_independent_and_collective_relaxation(taichi_runtime):
    lags = np.array([20, 40, 80, 120])
    alone, together = (_record(n=60, f=400, seed=3, together=t) for t in (False, True))
    r_alone = chi4(self_overlap(alone[0], alone[1], 0.6, lags)[:, 0], alone[1], np.arange(400.0), lags, 0.6)
    r_together = chi4(self_overlap(together[0], together[1], 0.6, lags)[:, 0], together[1], np.arange(400.0), lags,
                      0.6)
    mid = (r_alone.Q > 0.05) & (r_alone.Q < 0.95) & (r_together.Q > 0.05) & (r_together.Q < 0.95)
    assert mid.sum() >= 2  # lags where the overlap has decayed part-way in both records
    binomial = r_alone.Q * (1.0 - r_alone.Q)
    assert np.all((np.abs(r_alone.chi4 - binomial) < 4 * r_alone.chi4_err + 0.05 * binomial)[mid])
    # moving together, each origin's overlap is all 0 or all 1 among its known disks: chi_4 ~ n Q (1 - Q)
    q = self_overlap(together[0], together[1], 0.6, lags)[:, 0]
    known = np.array([[(q[a:b, m] >= 0).sum() for m in range(len(lags))]
                      for a, b in zip(together[1].offsets[:-1], together[1].offsets[1:])])
    n_known = known.sum(axis=0) / (known > 0).sum(axis=0)  # mean known disks over origins with any
    collective = n_known * r_together.Q * (1.0 - r_together.Q)
    assert np.all((r_together.chi4 > 5 * r_alone.chi4)[mid])
    np.testing.assert_allclose(r_together.chi4[mid], collective[mid], rtol=0.5)
    assert r_together.peak >= 0 and r_together.chi4_star == r_together.chi4[r_together.peak]


def test_overlap_refuses_bad_input(taichi_runtime):
    steps, origins = _record(n=5, f=30)
    with pytest.raises(ValueError, match="lags"):
        self_overlap(steps, origins, 0.5, np.array([3, 2]))
    with pytest.raises(ValueError, match="a = "):
        self_overlap(steps, origins, [0.5, 0.0], np.array([1, 2]))
