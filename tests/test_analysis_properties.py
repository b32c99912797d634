"""Hypothesis properties: monotonicity in r, and invariance under relabelling and rigid motions."""
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st

from hopperhet.analysis import AnalysisSettings, Trajectory, run_analysis
from hopperhet.analysis.pipeline import prepare
from hopperhet.analysis.relaxation import first_passage_times

FAST = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# follow = "paper": the extended policy grows A along y, the flow's direction in a hopper, so it
# is not invariant under a quarter turn by design
OPTS = AnalysisSettings(r_grid=(0.05, 0.6, 0.05), l_grid=(1.0, 4.0, 1.0), stride=4, hist_bins=10,
                        map_l=(1.0, 2.0), n_blocks=2, follow="paper")


def walkers(seed, n_frames=30, n_disks=16, drift=(0.0, -0.05)):
    """Drifting random walkers in a 6 x 6 box with region (1, 5, 1, 5); recorded velocities."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(0.5, 5.5, (n_disks, 2))
    vel = rng.normal(0.0, 0.8, (n_frames, n_disks, 2)) + np.array(drift)
    dt = 0.1
    pos = start + np.cumsum(vel * dt, axis=0)
    reinserted = rng.random((n_frames, n_disks)) < 0.01
    return Trajectory(positions=pos, times=dt * np.arange(n_frames), velocities=vel, reinserted=reinserted,
                      region=(1.0, 5.0, 1.0, 5.0))


def assert_same(a, b, tol=1e-9):
    for name in ("tau_mean", "censored_fraction", "m2", "xi", "v_f_abs", "msd_all"):
        x, y = _get(a, name), _get(b, name)
        np.testing.assert_allclose(x, y, rtol=tol, atol=tol, err_msg=name)
    np.testing.assert_array_equal(a.n_samples, b.n_samples)
    np.testing.assert_allclose(np.sort(a.tau_c_values), np.sort(b.tau_c_values), rtol=tol, atol=tol)
    np.testing.assert_allclose([a.r_c, a.xi_star], [b.r_c, b.xi_star], rtol=tol, atol=tol)


def _get(res, name):
    if name == "v_f_abs":
        return np.linalg.norm(res.v_f, axis=1)
    if name == "msd_all":
        return res.msd["all"]
    return getattr(res, name)


@FAST
@given(seed=st.integers(0, 2**31 - 1))
def test_tau_is_non_decreasing_in_r(seed):
    traj = walkers(seed)
    prep = prepare(traj, OPTS)
    tau, ncross = first_passage_times(traj.times, prep.steps, prep.origins, OPTS.r_values())
    for k in range(len(tau)):
        crossed = tau[k, : ncross[k]]
        assert np.all(np.isfinite(crossed)) and np.all(np.isnan(tau[k, ncross[k]:]))
        assert np.all(np.diff(crossed) >= 0)
        assert np.all(crossed > 0)


@FAST
@given(seed=st.integers(0, 2**31 - 1), perm_seed=st.integers(0, 2**31 - 1))
def test_disk_order_does_not_matter(seed, perm_seed):
    traj = walkers(seed)
    perm = np.random.default_rng(perm_seed).permutation(traj.n_disks)
    shuffled = traj.replace(positions=traj.positions[:, perm], velocities=traj.velocities[:, perm],
                            reinserted=traj.reinserted[:, perm])
    assert_same(run_analysis(traj, OPTS), run_analysis(shuffled, OPTS))


@FAST
@given(seed=st.integers(0, 2**31 - 1), dx=st.floats(-100, 100), dy=st.floats(-100, 100))
def test_translation_changes_nothing(seed, dx, dy):
    traj = walkers(seed)
    x0, x1, y0, y1 = traj.region
    moved = traj.replace(positions=traj.positions + np.array([dx, dy]), region=(x0 + dx, x1 + dx, y0 + dy, y1 + dy))
    assert_same(run_analysis(traj, OPTS), run_analysis(moved, OPTS), tol=1e-8)


@FAST
@given(seed=st.integers(0, 2**31 - 1), turns=st.integers(1, 3))
def test_rotation_by_quarter_turns_changes_nothing(seed, turns):
    """(x, y) -> (-y, x) applied ``turns`` times, to positions, velocities and the region."""
    traj = walkers(seed)
    pos, vel, region = traj.positions, traj.velocities, traj.region
    for _ in range(turns):
        pos = np.stack([-pos[..., 1], pos[..., 0]], axis=-1)
        vel = np.stack([-vel[..., 1], vel[..., 0]], axis=-1)
        x0, x1, y0, y1 = region
        region = (-y1, -y0, x0, x1)
    turned = traj.replace(positions=pos, velocities=vel, region=region)
    assert_same(run_analysis(traj, OPTS), run_analysis(turned, OPTS))
