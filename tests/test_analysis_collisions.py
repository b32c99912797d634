"""Collision rates per item and their cross-correlation with tau_R^c: a direct computation of the
rates, a planted anticorrelation that the measure finds and its shuffled null does not, and
independent fields that give no correlation."""
import numpy as np
import pytest

from hopperhet.analysis.collisions import collision_rates, cross_correlation
from hopperhet.analysis.origins import Origins, build_origins, origin_frames


def _lattice(side=14, f=60, seed=0):
    rng = np.random.default_rng(seed)
    xy = np.stack(np.meshgrid(np.arange(side, dtype=float), np.arange(side, dtype=float)), -1).reshape(-1, 2)
    n = len(xy)
    positions = np.broadcast_to(xy, (f, n, 2)).copy()
    in_a = np.ones((f, n), bool)
    end = np.minimum(np.arange(f)[:, None] + rng.integers(3, 40, (f, n)), f - 1)
    return positions, build_origins(in_a, end, positions, origin_frames(f, 4)), rng


def test_rates_are_collisions_over_the_window_where_the_disk_is_followed():
    positions, origins, rng = _lattice(side=5, f=30)
    collisions = rng.integers(0, 4, (30, 25))
    times = np.cumsum(rng.uniform(0.5, 1.5, 30))
    for w in (1, 6):  # a frame's count itself; the running sums' difference
        rate = collision_rates(collisions, times, origins, w)
        for k in range(origins.n_items):
            f0, i, e = origins.frame[k], origins.disk[k], origins.end[k]
            if f0 + w <= e and f0 + w < 30:
                assert rate[k] == collisions[f0 + 1:f0 + w + 1, i].sum() / (times[f0 + w] - times[f0])
            else:
                assert np.isnan(rate[k])
    with pytest.raises(ValueError, match="window"):
        collision_rates(collisions, times, origins, 0)


def _smooth_field(origins, rng, scale=3.0):
    """Per item: a smooth random field of position (a few d across), fresh at each origin."""
    out = np.empty(origins.n_items)
    for o in range(origins.n_t0):
        a, b = origins.offsets[o], origins.offsets[o + 1]
        x, y = origins.position[a:b].T
        phase = rng.uniform(0, 2 * np.pi, 2)
        out[a:b] = np.sin(x / scale + phase[0]) + np.cos(y / scale + phase[1])
    return out


def test_a_planted_anticorrelation_is_found_and_its_null_is_not(taichi_runtime):
    positions, origins, rng = _lattice()
    field = _smooth_field(origins, rng)
    tau_c = 5.0 + field + 0.3 * rng.normal(size=origins.n_items)
    rate = 3.0 - field + 0.3 * rng.normal(size=origins.n_items)  # fast (small tau) regions collide more
    rate[rng.random(origins.n_items) < 0.2] = np.nan  # censored
    tau_c[rng.random(origins.n_items) < 0.2] = np.nan
    l_values = np.array([1.0, 2.0, 3.0, 5.0])
    res = cross_correlation(rate, tau_c, origins, l_values, box="clip", origin_stride=1, null_samples=4)
    assert np.all(res.C < -0.5)
    assert np.all(res.C[1:] < res.C[0])  # averaging over boxes removes the independent noise
    assert np.all(np.abs(res.null_mean) < 0.15) and np.all(np.isfinite(res.C_err))
    assert np.all(res.n_pairs > 0)


def test_independent_fields_are_not_correlated(taichi_runtime):
    positions, origins, rng = _lattice(seed=2)
    tau_c = 5.0 + _smooth_field(origins, rng)
    rate = 3.0 + _smooth_field(origins, rng)
    res = cross_correlation(rate, tau_c, origins, np.array([1.0, 2.0, 4.0]), box="clip", origin_stride=1,
                            null_samples=2)
    assert np.all(np.abs(res.C) < 4 * res.C_err + 0.1)


def _clusters(pos, radius, gap):
    """NumPy reference: connected-component labels of disks linked where within (R_i + R_j)(1 + gap)."""
    n = len(pos)
    labels = np.arange(n)
    if n < 2:
        return labels
    d = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1))
    i, j = np.nonzero(np.triu(d < (radius[:, None] + radius[None, :]) * (1.0 + gap), 1))
    while True:  # each pass hands every link the smaller label of its two ends
        low = np.minimum(labels[i], labels[j])
        new = labels.copy()
        np.minimum.at(new, i, low)
        np.minimum.at(new, j, low)
        new = new[new]
        if np.array_equal(new, labels):
            return labels
        labels = new


def _on_chains_reference(rate, origins, radius, quantile, gap, min_size, picked):
    on = np.zeros(origins.n_items, bool)
    looked = np.zeros(origins.n_items, bool)
    for o in picked:
        a, b = int(origins.offsets[o]), int(origins.offsets[o + 1])
        idx = a + np.nonzero(np.isfinite(rate[a:b]))[0]
        if idx.size == 0:
            continue
        looked[idx] = True
        freq = idx[rate[idx] >= np.quantile(rate[idx], quantile)]
        labels = _clusters(origins.position[freq], radius[freq], gap)
        _, inverse, counts = np.unique(labels, return_inverse=True, return_counts=True)
        on[freq[counts[inverse] >= min_size]] = True
    return on, looked


def _ragged_origins(rng, n_origins, max_count, side=6.0):
    counts = rng.integers(0, max_count, size=n_origins)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    n = int(offsets[-1])
    return Origins(t0_frames=np.arange(n_origins, dtype=np.int32), offsets=offsets, frame=np.zeros(n, np.int32),
                   origin=np.repeat(np.arange(n_origins), counts).astype(np.int32), disk=np.zeros(n, np.int32),
                   end=np.zeros(n, np.int32), position=rng.random((n, 2)) * side)


def test_segment_quantiles_are_numpys_to_the_bit(taichi_runtime):
    from hopperhet.analysis.collisions import segment_quantiles

    rng = np.random.default_rng(3)
    for trial in range(60):
        origins = _ragged_origins(rng, int(rng.integers(1, 30)), 40)
        n = origins.n_items
        values = rng.normal(size=n) if trial % 3 == 0 else rng.poisson(3.0, n) / rng.choice([1.0, 0.3, 7.0])
        values[rng.random(n) < 0.2] = np.nan  # unknown rates; some origins end up with none
        picked = np.arange(origins.n_t0)
        for q in (0.8, 0.7, 0.9, 0.5, 0.0, 1.0, 0.33):
            got = segment_quantiles(values, origins, picked, q)
            for k, o in enumerate(picked):
                x = values[origins.offsets[o]:origins.offsets[o + 1]]
                x = x[np.isfinite(x)]
                assert got[k] == (np.quantile(x, q) if x.size else np.inf)


def test_chains_match_a_numpy_reference_on_random_packings(taichi_runtime):
    from hopperhet.analysis.collisions import on_chains

    rng = np.random.default_rng(8)
    for trial in range(20):
        origins = _ragged_origins(rng, 12, 60)
        n = origins.n_items
        rate = rng.poisson(2.0, n).astype(float)  # ties at the threshold, as collision counts have
        rate[rng.random(n) < 0.1] = np.nan
        radius = 0.5 * rng.choice([1.0, 1.2], n)
        for quantile, gap, min_size, stride in ((0.8, 0.05, 3, 1), (0.5, 0.1, 2, 3), (0.0, 0.02, 4, 1)):
            on, looked = on_chains(rate, origins, radius, quantile=quantile, gap=gap, min_size=min_size,
                                   origin_stride=stride)
            ref_on, ref_looked = _on_chains_reference(rate, origins, radius, quantile, gap, min_size,
                                                      range(0, origins.n_t0, stride))
            assert np.array_equal(on, ref_on) and np.array_equal(looked, ref_looked)


def test_chains_are_clusters_of_frequent_disks_in_contact():
    from hopperhet.analysis.collisions import on_chains

    # a row of 6 touching disks, a pair, and a lone disk
    pos = np.array([[x, 0.0] for x in range(6)] + [[10.0, 5.0], [11.0, 5.0], [20.0, 20.0]])
    labels = _clusters(pos, np.full(len(pos), 0.5), 0.05)
    assert len(set(labels[:6])) == 1 and labels[6] == labels[7] != labels[0] and labels[8] not in labels[:8]
    # one origin: the row collides most, the rest little; the chain is the row only (min_size 3)
    in_a = np.ones((3, len(pos)), bool)
    origins = build_origins(in_a, np.full((3, len(pos)), 2), np.broadcast_to(pos, (3,) + pos.shape).copy(),
                            np.array([0]))
    rate = np.array([9.0] * 6 + [8.0, 8.0, 1.0])
    rate_missing = rate.copy()
    rate_missing[2] = np.nan  # a censored disk breaks the row into two pieces of 2 and 3
    on, looked = on_chains(rate, origins, np.full(len(pos), 0.5), quantile=0.5, origin_stride=1)
    assert on.tolist() == [True] * 6 + [False] * 3 and looked.all()
    on, looked = on_chains(rate_missing, origins, np.full(len(pos), 0.5), quantile=0.0, origin_stride=1)
    assert on.tolist() == [False, False, False, True, True, True, False, False, False] and not looked[2]


def test_the_analysis_finds_a_planted_dynamic_correlation_and_keeps_it_with_the_maps_removed(taichi_runtime):
    """channel_flow's slow domains move with the flow and their disks collide twice as often:
    C(l) > 0, the null ~0, and the correlation survives removing the time-averaged maps (it is
    not static); the slowest disks sit on chains more often than the rest."""
    from hopperhet.analysis import AnalysisSettings, run_analysis
    from hopperhet.analysis.synthetic import channel_flow

    traj = channel_flow(n_disks=400, n_frames=600, width=15, height=40, v_f=0.5, dt=0.1, domain=4, step_slow=0.02,
                        step_fast=0.1, seed=3, collision_rate=50.0)
    res = run_analysis(traj, AnalysisSettings(r_grid=(0.1, 1.0, 0.1), stride=10, msd_points_per_decade=8,
                                              null_origin_stride=2))
    c = res.collisions
    assert np.all(c["C"][:6] > 0.5) and np.all(np.abs(c["null_mean"][:6]) < 0.1)
    assert np.all(c["C_static_removed"][:6] > 0.5)
    names = c["groups"].split(",")
    share = np.asarray(c["on_chain_share"])[0]
    assert share[names.index("hh_slow")] > 2 * share[names.index("hh_fast")]
    # chain persistence: one-frame chains, their membership autocorrelation from 1 at lag 0
    assert c["chain_A"][0] == pytest.approx(1.0) and c["chain_lag_time"][0] == 0.0
    assert len(c["chain_A"]) == len(c["chain_lag_time"]) == len(c["chain_A_static_removed"])


def _markov_membership(n_disks, n_rows, on_rate, off_rate, unknown, seed):
    """[R, N] int8 two-state chains: off -> on with probability on_rate per row, on -> off with
    off_rate, started stationary; a share ``unknown`` of entries is -1.  A(k) = (1 - a - b)^k."""
    rng = np.random.default_rng(seed)
    m = np.empty((n_rows, n_disks), np.int8)
    m[0] = rng.random(n_disks) < on_rate / (on_rate + off_rate)
    for k in range(1, n_rows):
        u = rng.random(n_disks)
        m[k] = np.where(m[k - 1] == 1, u >= off_rate, u < on_rate)
    m[rng.random(m.shape) < unknown] = -1
    return m


def test_chain_persistence_recovers_a_markov_lifetime():
    from hopperhet.analysis.collisions import persistence

    a, b, dt = 0.05, 0.15, 0.5
    member = _markov_membership(2000, 600, a, b, 0.1, seed=4)
    p = persistence(member, dt * np.arange(600), np.arange(0, 560, 5), 30)
    exact = (1.0 - a - b) ** p.lag
    assert p.A[0] == pytest.approx(1.0)
    # A's spread over seeds is 0.0015-0.0032 at these lags (12 seeds; the jackknife error's mean
    # agrees): every lag within 0.01, and the lifetime within its error and the interpolation's
    assert np.all(np.abs(p.A - exact) < 0.01)
    life = -dt / np.log(1.0 - a - b)  # continuous-lag 1/e point of 0.8^k: 2.24; interpolation adds < 2%
    assert abs(p.lifetime - life) < 3 * p.lifetime_err + 0.02 * life
    # the correlation at one lag equals the direct Pearson correlation of the pairs
    k = 3
    x = np.concatenate([member[s] for s in range(0, 560, 5)])
    y = np.concatenate([member[s + k] for s in range(0, 560, 5)])
    ok = (x >= 0) & (y >= 0)
    assert p.A[k] == pytest.approx(np.corrcoef(x[ok], y[ok])[0, 1], abs=1e-12)
    assert p.n_pairs[k] == ok.sum()


def test_persistence_sums_are_the_direct_ones(taichi_runtime):
    """The kernel's per-block sums give what summing (n, x, y, xy) start by start in NumPy gives,
    exactly: A and its jackknife error to the bit."""
    from hopperhet.analysis.collisions import _pearson, persistence

    member = _markov_membership(300, 200, 0.1, 0.2, 0.15, seed=9)
    starts, max_lag = np.arange(0, 170, 3), 25
    p = persistence(member, 0.1 * np.arange(200), starts, max_lag, n_blocks=4)
    sums = np.zeros((len(starts), max_lag + 1, 4))
    for j, s in enumerate(starts):
        x, y = member[s][None, :], member[s: s + max_lag + 1]
        ok = (x >= 0) & (y >= 0)
        xo, yo = np.where(ok, x, 0).astype(np.int64), np.where(ok, y, 0).astype(np.int64)
        sums[j] = np.stack([ok.sum(axis=1), xo.sum(axis=1), yo.sum(axis=1), (xo * yo).sum(axis=1)], axis=1)
    total = sums.sum(axis=0)
    assert np.array_equal(p.A, _pearson(total)) and np.array_equal(p.n_pairs, total[:, 0])
    blocks = np.array_split(np.arange(len(starts)), 4)
    jack = np.array([_pearson(total - sums[b].sum(axis=0)) for b in blocks])
    assert np.array_equal(p.A_err, np.sqrt(3 / 4 * ((jack - jack.mean(axis=0)) ** 2).sum(axis=0)))


def test_a_membership_that_never_changes_has_no_lifetime():
    from hopperhet.analysis.collisions import persistence

    member = np.tile((np.arange(500) % 4 == 0).astype(np.int8), (100, 1))
    p = persistence(member, np.arange(100, dtype=float), np.arange(0, 60, 2), 20)
    assert np.allclose(p.A, 1.0) and np.isnan(p.lifetime)


def test_the_lifetime_beyond_noise_does_not_see_independent_flips():
    """Each observed membership flipped with probability 0.2 independently (counting noise):
    A drops at lag 1 and the 1/e lifetime with it, but A(k) / A(1) keeps the chain's decay."""
    from hopperhet.analysis.collisions import persistence

    a, b, dt = 0.05, 0.15, 0.5
    clean = _markov_membership(2000, 600, a, b, 0.0, seed=5)
    flip = np.random.default_rng(6).random(clean.shape) < 0.2
    noisy = np.where(flip, 1 - clean, clean).astype(np.int8)
    life = -dt / np.log(1.0 - a - b)
    p_clean = persistence(clean, dt * np.arange(600), np.arange(0, 560, 5), 30)
    p_noisy = persistence(noisy, dt * np.arange(600), np.arange(0, 560, 5), 30)
    assert p_noisy.A[1] < 0.6 * p_clean.A[1] and p_noisy.lifetime < 0.5 * life
    for p in (p_clean, p_noisy):
        assert abs(p.lifetime_beyond_noise - life) < 3 * p.lifetime_beyond_noise_err + 0.05 * life


def test_membership_is_the_items_scattered(taichi_runtime):
    from hopperhet.analysis.collisions import membership

    positions, origins, rng = _lattice(side=6, f=40)
    on, looked = rng.random(origins.n_items) < 0.3, rng.random(origins.n_items) < 0.7
    got = membership(on, looked, origins, 36)
    ref = np.full((origins.n_t0, 36), -1, np.int8)
    ref[origins.origin[looked], origins.disk[looked]] = on[looked]
    assert np.array_equal(got, ref)


def test_origin_moments_of_the_cross_correlation_are_numpys_to_the_bit(taichi_runtime):
    """The moments kernel adds in NumPy's order: the same sums as np.where(ok, ., 0).sum(axis=0)."""
    from hopperhet.analysis.collisions import _moments

    rng = np.random.default_rng(4)
    offsets = np.array([0, 1, 40, 40, 97, 160], np.int32)
    x, y = rng.normal(size=(160, 3, 7)), rng.normal(size=(160, 2, 7))
    x[rng.random(x.shape) < 0.2] = np.nan
    y[rng.random(y.shape) < 0.2] = np.nan
    x[:, 2, 3] = np.nan  # a column with nothing known
    y_of = np.array([0, 1, 1])
    got = _moments(x, y, y_of, offsets)
    for f in range(3):
        for j in range(len(offsets) - 1):
            a, b = offsets[j], offsets[j + 1]
            xs, ys = x[a:b, f, :], y[a:b, y_of[f], :]
            ok = np.isfinite(xs) & np.isfinite(ys)
            n = ok.sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                mx, my = np.where(ok, xs, 0.0).sum(axis=0) / n, np.where(ok, ys, 0.0).sum(axis=0) / n
            dx, dy = np.where(ok, xs - mx, 0.0), np.where(ok, ys - my, 0.0)
            ref = np.stack([n, (dx * dy).sum(axis=0), (dx * dx).sum(axis=0), (dy * dy).sum(axis=0)])
            assert np.array_equal(got[f, j], ref, equal_nan=True)
