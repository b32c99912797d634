"""The corrected estimators on records whose answer is known (issue: heterogeneity against
censoring and static gradients).

* planted fast/slow domains of side S = 2, 4, 8 and a no-domain control;
* a caged-hopping record with a known cage-escape distance 2a, for two a;
* the same record carried by a uniform drift (flow subtraction recovers it) and by a shear
  (the region checks flag it);
* a purely static mobility gradient (the static-removed estimate finds no excess);
* the exact null against sampled shuffles and a brute-force reference, and the box rules.
"""
import math

import numpy as np
import pytest

from hopperhet.analysis import AnalysisSettings, Trajectory, run_analysis
from hopperhet.analysis.synthetic import caged_hopping, planted_domains, with_flow


def combined_error(res):
    sd = np.nan_to_num(res.xi_null_sd)
    return np.sqrt(res.xi_excess_err ** 2 + sd ** 2)


@pytest.fixture(scope="module")
def planted():
    out = {}
    for s in (None, 2.0, 4.0, 8.0):
        traj = planted_domains(side=32, domain=s, n_frames=300, seed=3)
        out[s] = run_analysis(traj, AnalysisSettings(region=traj.region, r_grid=(0.05, 1.0, 0.05), null_samples=4))
    return out


def test_planted_domains_excess_grows_with_the_domain_side(planted):
    stars = [planted[s].xi_excess_star for s in (2.0, 4.0, 8.0)]
    assert all(planted[s].r_c_valid for s in (2.0, 4.0, 8.0))
    assert stars[0] < stars[1] < stars[2], stars
    assert stars[0] > 5 * planted[2.0].xi_excess_star_err


def test_no_domain_control_has_no_valid_peak_and_no_excess(planted):
    """No spurious heterogeneity: xi never exceeds its null by more than 3 errors.  Measured:
    at large r the excess turns slightly negative (about -5% of xi_null; |excess| <= 0.055), because
    censoring at A's edges narrows the spread of tau_R where boxes hold few disks, which the
    exchangeable null does not know; it stays below 10% of the null."""
    res = planted[None]
    assert not res.r_c_valid and res.r_c_bound in ("none", "lower", "upper") and res.r_c_reason
    assert any("r_c is not measured" in w for w in res.warnings)
    valid = res.censored_fraction <= 0.5
    assert np.all(res.xi_excess[valid] <= 3 * combined_error(res)[valid])
    assert np.all(np.abs(res.xi_excess[valid]) <= 0.1 * res.xi_null[valid])
    # the paper's raw rule still sees a "peak" at the grid end: censoring, not heterogeneity
    assert res.r_c_raw == pytest.approx(res.r[-1]) and res.xi_star_raw > 10 * np.max(np.abs(res.xi_excess[valid]))


@pytest.mark.parametrize("a", [0.1, 0.15])
def test_caged_hopping_recovers_the_cage_scale(a):
    """The excess is nil while only the rattle (spatially random) can carry a disk to r < 2a,
    steps up at the escape distance 2a, and peaks at hop + 2a = 5a, the farthest a single hop
    can reach (measured: the issue expected the maximum just past 2a; in this model it is the
    onset that sits there)."""
    traj = caged_hopping(side=20, cage=a, n_frames=800, seed=1, rate_slow=0.1, rate_fast=1.0, lifetime=10.0)
    res = run_analysis(traj, AnalysisSettings(region=traj.region, r_grid=(0.025, 1.0, 0.025), null_samples=4))
    valid = res.censored_fraction <= 0.5
    top = np.max(res.xi_excess[valid])
    rattle = res.r <= a  # a rattle reaches r within a few frames: tau_R is the rattle's
    assert np.all(np.abs(res.xi_excess[rattle]) <= 3 * combined_error(res)[rattle] + 0.02 * top)
    onset = float(res.r[np.argmax(res.xi_excess >= 0.5 * top)])
    assert 2 * a - 0.05 <= onset <= 2 * a + 0.025, onset
    assert res.r_c_valid, res.r_c_reason
    assert res.r_c == pytest.approx(5 * a, rel=0.15)


@pytest.fixture(scope="module")
def cage_flows():
    base = caged_hopping(side=16, cage=0.1, n_frames=500, seed=2, rate_slow=0.1, rate_fast=1.0, lifetime=10.0)
    follow = (-100.0, 100.0, -200.0, 100.0)  # follow everywhere: censoring by the record's end only
    settings = AnalysisSettings(region=(2.0, 14.0, 2.0, 14.0), follow_region=follow, r_grid=(0.05, 0.8, 0.05),
                                null_samples=2, region_margin=0.0)
    # a drift of 2.5 d over the record: A's edges trade a few disks, the rest is flow subtraction
    return {name: run_analysis(t, settings) for name, t in
            (("still", base), ("drift", with_flow(base, 0.05)), ("shear", with_flow(base, 0.05, shear=0.1)))}


def test_flow_subtraction_recovers_the_drift_free_answer(cage_flows):
    still, drift = cage_flows["still"], cage_flows["drift"]
    assert abs(np.nanmean(drift.v_f[:, 1]) + 0.05) < 0.005  # v_f(t) itself carries the rattle's noise
    err = np.sqrt(still.xi_err ** 2 + drift.xi_err ** 2)
    assert np.all(np.abs(drift.xi - still.xi) <= 3 * err + 1e-9)
    assert drift.r_c == pytest.approx(still.r_c, abs=2 * math.hypot(still.r_c_err, drift.r_c_err) + 0.05)


def test_a_shear_is_flagged_by_the_region_checks(cage_flows):
    """v_y across the flow: the drift's columns differ by the rattle's noise alone (about 19%
    of its slow 0.05 drift here), the shear's by 0.1 per d across 12 d."""
    shear, drift = cage_flows["shear"], cage_flows["drift"]
    assert "v_y_columns" in shear.region_checks["failed"]
    assert shear.region_checks["v_y_columns_deviation"] > 10 * drift.region_checks["v_y_columns_deviation"]
    assert any("v_y varies across the flow" in w for w in shear.warnings)


def test_a_static_gradient_is_removed_by_the_static_estimate():
    """Mobility set by height alone (a static map, no dynamics): xi exceeds the null (the
    gradient is a spatial correlation), but once the time-averaged map is subtracted nothing
    is left."""
    rng = np.random.default_rng(5)
    side, n_frames = 24, 300
    g = np.arange(side) + 0.5
    xx, yy = np.meshgrid(g, g, indexing="xy")
    start = np.stack([xx.ravel(), yy.ravel()], axis=1)
    sigma = 0.01 + 0.06 * start[:, 1] / side  # fast at the top, slow at the bottom, for ever
    steps = rng.normal(size=(n_frames - 1, len(start), 2)) * sigma[None, :, None]
    pos = start + np.concatenate([np.zeros((1, len(start), 2)), np.cumsum(steps, axis=0)])
    traj = Trajectory(positions=pos, times=0.1 * np.arange(n_frames), region=(0.0, side, 0.0, side),
                      diameters=np.ones(len(start)))
    res = run_analysis(traj, AnalysisSettings(region=traj.region, r_grid=(0.05, 0.6, 0.05), null_samples=2,
                                              subtract_static=True))
    valid = res.censored_fraction <= 0.5
    assert np.all(res.xi_excess[valid] > 3 * combined_error(res)[valid])
    st = res.static_removed
    err = np.sqrt(st["xi_excess_err"] ** 2 + np.nan_to_num(st["xi_null_sd"]) ** 2)
    assert np.all(st["xi_excess"][valid] < 0.25 * res.xi_excess[valid])
    assert np.nanmax(st["explained_variance"][valid]) > 0.3
    assert not st["r_c_valid"] or st["xi_excess_star"] < 0.25 * res.xi_excess_star
    assert np.all(np.isfinite(err[valid]))


# ----------------------------------------------------------------------------- the null itself
def _small_record(seed):
    rng = np.random.default_rng(seed)
    n, f = 40, 60
    start = rng.uniform(0, 6, (n, 2))
    pos = start + np.cumsum(rng.normal(0, 0.08, (f, n, 2)), axis=0)
    return Trajectory(positions=pos, times=0.1 * np.arange(f), region=(0.5, 5.5, 0.5, 5.5), diameters=np.ones(n))


@pytest.mark.parametrize("box", ["clip", "shift"])
def test_null_mean_is_the_permutation_expectation(box):
    """Exact null against a brute-force count of each box's uncensored disks and against the
    mean of many sampled shuffles."""
    traj = _small_record(4)
    settings = AnalysisSettings(region=traj.region, r_grid=(0.1, 0.5, 0.1), l_grid=(1.0, 5.0, 0.5), stride=4,
                                null_samples=60, null_origin_stride=1, box=box, n_blocks=3)
    res = run_analysis(traj, settings)
    # brute force from the per-item taus of a second, tiny pipeline pass
    from hopperhet.analysis.pipeline import prepare
    from hopperhet.analysis import relaxation
    prep = prepare(traj, settings)
    o = prep.origins
    tau, ncross = relaxation.first_passage_times(traj.times, prep.steps, o, settings.r_values())
    x0, x1, y0, y1 = prep.region
    num = np.zeros_like(res.m2_null)
    den = np.zeros(tau.shape[1])
    for k in range(o.n_t0):
        lo, hi = o.offsets[k], o.offsets[k + 1]
        p = o.position[lo:hi]
        for q in range(tau.shape[1]):
            unc = np.isfinite(tau[lo:hi, q])
            m = unc.sum()
            if m == 0:
                continue
            w = tau[lo:hi, q][unc] - tau[lo:hi, q][unc].mean()
            var = (w * w).mean()
            den[q] += (w * w).sum()
            for i in np.flatnonzero(unc):
                for b, l in enumerate(res.l):
                    if l == 1.0:
                        n_box = 1
                    else:
                        h = l / 2
                        inside = np.ones(len(p), bool)
                        for ax, (a0, a1) in enumerate(((x0, x1), (y0, y1))):
                            c = p[i, ax]
                            if box == "clip":
                                inside &= np.abs(p[:, ax] - c) <= h
                            elif 2 * h < a1 - a0:
                                s = min(max(c - h, a0), a1 - 2 * h)
                                inside &= (p[:, ax] >= s) & (p[:, ax] <= s + 2 * h)
                        inside[i] = True
                        n_box = int((inside & unc).sum())
                    if m > 1:
                        num[q, b] += var * (m - n_box) / (n_box * (m - 1))
    np.testing.assert_allclose(res.m2_null, num / den[:, None], rtol=1e-11, atol=1e-13)
    sampled = res.xi_null_samples.mean(axis=0)
    assert np.all(np.abs(sampled - res.xi_null) <= 4 * res.xi_null_sd / math.sqrt(60) + 1e-12)


def test_shuffles_are_permutations_within_each_origin_and_reproducible():
    from hopperhet.analysis.null import shuffled_tau
    from hopperhet.analysis.origins import Origins

    rng = np.random.default_rng(0)
    offsets = np.array([0, 5, 12, 12, 20], np.int32)
    origin = np.repeat(np.arange(4), np.diff(offsets)).astype(np.int32)
    ncross = rng.integers(0, 4, 20).astype(np.int32)
    tau = np.where(np.arange(3)[None, :] < ncross[:, None], rng.random((20, 3)), np.nan)
    o = Origins(t0_frames=np.arange(4, dtype=np.int32), offsets=offsets, frame=origin, origin=origin,
                disk=np.arange(20, dtype=np.int32), end=origin, position=np.zeros((20, 2)))
    a = shuffled_tau(tau, ncross, o, seed=7, sample=1)
    np.testing.assert_array_equal(a, shuffled_tau(tau, ncross, o, seed=7, sample=1))
    assert not np.array_equal(a, shuffled_tau(tau, ncross, o, seed=7, sample=2))
    np.testing.assert_array_equal(np.isnan(a), np.isnan(tau))
    for k in range(4):
        for q in range(3):
            sl = slice(offsets[k], offsets[k + 1])
            np.testing.assert_array_equal(np.sort(a[sl, q][np.isfinite(a[sl, q])]),
                                          np.sort(tau[sl, q][np.isfinite(tau[sl, q])]))


def test_shifted_boxes_reach_zero_m2_once_a_box_covers_the_region():
    traj = _small_record(6)
    side = traj.region[1] - traj.region[0]
    res = run_analysis(traj, AnalysisSettings(region=traj.region, r_grid=(0.1, 0.4, 0.1), stride=4, box="shift",
                                              l_grid=(1.0, side, 0.5), null_samples=0))
    np.testing.assert_allclose(res.m2[:, -1], 0.0, atol=1e-20)
    clip = run_analysis(traj, AnalysisSettings(region=traj.region, r_grid=(0.1, 0.4, 0.1), stride=4, box="clip",
                                               l_grid=(1.0, side, 0.5), null_samples=0))
    assert np.all(clip.m2[:, -1] > 0)
    np.testing.assert_allclose(clip.m2[:, 0], res.m2[:, 0])  # l = 1: both are the disk's own value
