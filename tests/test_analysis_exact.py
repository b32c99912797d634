"""Cases with exact answers, and the planted-heterogeneity check of xi(r)."""
import math

import numpy as np
import pytest

from hopperhet.analysis import AnalysisError, AnalysisSettings, SettingsError, Trajectory, run_analysis
from hopperhet.analysis.coarse import xi_peak
from hopperhet.analysis.pipeline import prepare
from hopperhet.analysis.relaxation import first_passage_times
from hopperhet.analysis.synthetic import planted_domains


def lattice(n_side=4, spacing=1.5):
    g = np.arange(n_side) * spacing
    xx, yy = np.meshgrid(g, g)
    return np.stack([xx.ravel(), yy.ravel()], axis=1)


def item_tau(traj, settings):
    prep = prepare(traj, settings)
    tau, ncross = first_passage_times(traj.times, prep.steps, prep.origins, settings.r_values())
    return prep, tau, ncross


def test_ballistic_motion_gives_r_over_v():
    """Half the disks fly at velocity +u, half at -u (so v_f = 0): tau_R = r / |u| exactly."""
    n_frames, dt = 40, 0.25
    u = np.array([0.3, 0.4])  # |u| = 0.5
    start = lattice()
    sign = np.where(np.arange(len(start)) % 2 == 0, 1.0, -1.0)
    times = dt * np.arange(n_frames)
    pos = start[None] + sign[None, :, None] * u[None, None, :] * times[:, None, None]
    vel = np.broadcast_to(sign[None, :, None] * u, pos.shape)
    traj = Trajectory(positions=pos, times=times, velocities=vel, region=(-100.0, 100.0, -100.0, 100.0))
    settings = AnalysisSettings(stride=5)
    prep, tau, ncross = item_tau(traj, settings)
    r = settings.r_values()
    np.testing.assert_allclose(prep.v_f, 0.0, atol=1e-15)
    # an origin at frame t0 has (F - 1 - t0) dt of record left: r reached iff r <= |u| * that
    left = (n_frames - 1 - prep.origins.frame) * dt * 0.5
    expected = np.where(r[None, :] <= left[:, None] + 1e-12, r[None, :] / 0.5, np.nan)
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)
    res = run_analysis(traj, settings)
    np.testing.assert_allclose(res.tau_mean[0], r / 0.5, rtol=1e-12)
    # every disk at speed 1/2 relative to the flow: MSD = (t/2)^2 exactly
    np.testing.assert_allclose(res.msd["all"], (0.5 * res.msd_lag_time) ** 2, rtol=1e-12)
    assert res.exponent_short == pytest.approx(2.0, abs=1e-9)


def test_translating_lattice_has_no_flow_subtracted_motion():
    """A lattice translating uniformly: v_f is the motion, R = 0, every tau censored, MSD = 0.

    (With acceleration a, centred differences leave dr = a dt^2 per step: the paper's
    dr = r(t) - r(t - dt) - v_f(t - dt) dt is exact only for uniform motion.)"""
    n_frames, dt = 30, 0.1
    times = dt * np.arange(n_frames)
    shift = np.stack([0.7 * times, -1.3 * times], axis=1)
    pos = lattice()[None] + shift[:, None, :]
    traj = Trajectory(positions=pos, times=times, region=(-50.0, 50.0, -50.0, 50.0))
    settings = AnalysisSettings(stride=4)
    res = run_analysis(traj, settings)
    assert np.all(np.isnan(res.tau_mean))
    np.testing.assert_array_equal(res.censored_fraction, 1.0)
    np.testing.assert_array_equal(res.n_samples, 0)
    assert np.nanmax(res.msd["all"]) < 1e-24
    assert math.isnan(res.r_c) and math.isnan(res.xi_star)
    assert res.tau_c_values.size == 0
    np.testing.assert_allclose(res.v_f, np.broadcast_to([0.7, -1.3], res.v_f.shape), atol=1e-12)


def _runner_in_a_narrow_region():
    """A 4 x 4 lattice at rest but for disk 0, which runs along +x at speed 1 and leaves
    A = (-0.5, 1, -0.5, 4.5) after about one time unit; and the r grid 0.5, 1.0, 1.5."""
    n_frames, dt = 30, 0.1
    times = dt * np.arange(n_frames)
    start = lattice(4, 1.2)
    vel = np.zeros((n_frames, len(start), 2))
    vel[:, 0, 0] = 1.0
    pos = start[None] + np.cumsum(vel * dt, axis=0) - vel[:1] * dt
    return Trajectory(positions=pos, times=times, velocities=vel, region=(-0.5, 1.0, -0.5, 4.5)), (0.5, 1.5, 0.5)


def test_disk_leaving_region_is_censored():
    """A disk that leaves A before moving r is censored; the same disk in a big A is not."""
    small, r_grid = _runner_in_a_narrow_region()
    big = small.replace(region=(-0.5, 100.0, -0.5, 4.5))
    _, tau_small, _ = item_tau(small, AnalysisSettings(stride=29, r_grid=r_grid))
    prep, tau_big, _ = item_tau(big, AnalysisSettings(stride=29, r_grid=r_grid))
    k = int(np.nonzero(prep.origins.disk == 0)[0][0])
    assert np.all(np.isfinite(tau_big[k]))
    # disk 0 starts at x = 0 and leaves A (x > 1) after 1 time unit: it moves < 1 relative to the flow
    assert np.isfinite(tau_small[k, 0]) and np.all(np.isnan(tau_small[k, 1:]))
    res = run_analysis(small, AnalysisSettings(stride=29, r_grid=r_grid))
    assert res.censored_fraction[1] > 0


def test_follow_region_follows_a_disk_beyond_a_but_takes_origins_in_a():
    """With follow_region larger than A the disk that leaves A is followed on (not censored);
    follow_region = A is the default; one that does not contain A is refused."""
    small, r_grid = _runner_in_a_narrow_region()
    base = AnalysisSettings(stride=29, r_grid=r_grid)
    follow = AnalysisSettings(stride=29, r_grid=r_grid, follow_region=(-0.5, 100.0, -0.5, 4.5))
    same = AnalysisSettings(stride=29, r_grid=r_grid, follow_region=(-0.5, 1.0, -0.5, 4.5))
    prep0, tau0, _ = item_tau(small, base)
    prep1, tau1, _ = item_tau(small, follow)
    _, tau2, _ = item_tau(small, same)
    np.testing.assert_array_equal(prep1.origins.disk, prep0.origins.disk)  # origins: the disks in A
    k = int(np.nonzero(prep1.origins.disk == 0)[0][0])
    assert np.all(np.isnan(tau0[k, 1:])) and np.all(np.isfinite(tau1[k]))
    np.testing.assert_array_equal(tau2, tau0)
    with pytest.raises(AnalysisError, match="does not contain"):
        run_analysis(small, AnalysisSettings(stride=29, r_grid=r_grid, follow_region=(0.0, 100.0, -0.5, 4.5)))
    with pytest.raises(SettingsError, match="follow_region"):
        AnalysisSettings(follow_region=(1.0, 0.0, 0.0, 1.0))


def test_origin_end_margin_drops_the_last_origins():
    """origin_end_margin keeps only origins at least that long before the record's end; too large
    a margin is refused by name."""
    traj = planted_domains(side=12, domain=4, n_frames=100, seed=7)
    t_end = float(traj.times[-1])
    base = run_analysis(traj, AnalysisSettings(stride=5, r_grid=(0.05, 0.5, 0.05)))
    cut = run_analysis(traj, AnalysisSettings(stride=5, r_grid=(0.05, 0.5, 0.05), origin_end_margin=2.0))
    t0 = np.asarray(traj.times)[cut.t0_frames]
    assert t0.max() <= t_end - 2.0 and cut.n_t0 < base.n_t0
    np.testing.assert_array_equal(cut.t0_frames, base.t0_frames[: cut.n_t0])
    np.testing.assert_array_equal(cut.tau_mean, base.tau_mean[: cut.n_t0])  # the kept origins are unchanged
    with pytest.raises(AnalysisError, match="origin_end_margin"):
        run_analysis(traj, AnalysisSettings(stride=5, origin_end_margin=10 * t_end))
    with pytest.raises(SettingsError, match="origin_end_margin"):
        AnalysisSettings(origin_end_margin=-1.0)


def test_reinsertion_ends_a_segment():
    """A disk re-inserted mid-record is followed only up to the jump; the jump is no motion."""
    n_frames, dt = 20, 0.1
    times = dt * np.arange(n_frames)
    start = lattice(3, 1.5)
    pos = np.repeat(start[None], n_frames, axis=0)
    pos[10:, 0] += np.array([0.0, 2.0])  # disk 0 jumps by 2 at frame 10
    reinserted = np.zeros((n_frames, len(start)), bool)
    reinserted[10, 0] = True
    traj = Trajectory(positions=pos, times=times, reinserted=reinserted, velocities=np.zeros_like(pos),
                      region=(-1.0, 10.0, -1.0, 10.0))
    prep, tau, _ = item_tau(traj, AnalysisSettings(stride=19))
    assert np.all(np.isnan(tau))
    assert prep.origins.end[0] == 9


def test_m2_is_one_at_l_equal_one():
    res = run_analysis(planted_domains(side=12, domain=4, n_frames=120, seed=5),
                       AnalysisSettings(stride=10, r_grid=(0.05, 0.5, 0.05)))
    assert res.l[0] == 1.0
    finite = np.isfinite(res.m2[:, 0])
    assert finite.all()
    np.testing.assert_array_equal(res.m2[:, 0], 1.0)
    # coarse graining removes variance: m2 < 1 beyond l = 1 on the whole grid
    assert np.all(res.m2[:, -1] < 1.0)


def test_xi_peak_parabola_is_exact_for_a_parabola():
    r = np.linspace(0.1, 1.0, 10)
    xi = 5.0 - 3.0 * (r - 0.437) ** 2
    p = xi_peak(r, xi)
    assert p.refined and p.r_c == pytest.approx(0.437, abs=1e-12) and p.xi_star == pytest.approx(5.0, abs=1e-12)
    assert p.r_c_grid == pytest.approx(0.4)
    edge = xi_peak(r, r)  # peak at the grid end: not refined
    assert not edge.refined and edge.r_c == 1.0


@pytest.fixture(scope="module")
def planted():
    settings = AnalysisSettings(stride=20, r_grid=(0.05, 1.0, 0.05))
    return {s: run_analysis(planted_domains(side=24, domain=s, seed=3), settings) for s in (4, 8)}


def test_planted_domains_give_a_peak_in_xi(planted):
    for s, res in planted.items():
        k = int(np.nanargmax(res.xi))
        assert 0 < k < len(res.r) - 1 and res.xi_peak_interior, f"S = {s}: peak at the grid edge"
        assert res.xi_star > 1.2 * max(res.xi[0], res.xi[-1]), f"S = {s}: no clear peak"
        assert np.isfinite(res.r_c_err) and np.isfinite(res.xi_star_err)


def test_xi_star_grows_with_domain_size(planted):
    assert planted[8].xi_star > 1.5 * planted[4].xi_star


def test_origin_statistics_are_the_per_origin_numpy_ones(taichi_runtime):
    """Counts, extremes and the mean's reference exact; sums in item order: equal to a running sum
    in that order, bit for bit, and to NumPy's to round-off."""
    from hopperhet.analysis.coarse import deviation_range, origin_moments
    from hopperhet.analysis.origins import Origins
    from hopperhet.analysis.relaxation import mean_per_origin, origin_statistics

    rng = np.random.default_rng(11)
    counts = rng.integers(0, 50, size=40)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    n = int(offsets[-1])
    origins = Origins(t0_frames=np.arange(40, dtype=np.int32), offsets=offsets, frame=np.zeros(n, np.int32),
                      origin=np.repeat(np.arange(40), counts).astype(np.int32), disk=np.zeros(n, np.int32),
                      end=np.zeros(n, np.int32), position=np.zeros((n, 2)))
    tau = rng.exponential(3.0, (n, 5))
    tau[rng.random(tau.shape) < 0.3] = np.nan
    st = origin_statistics(tau, origins)
    mean, var, m = origin_moments(tau, origins)
    for o in range(40):
        seg = tau[offsets[o]:offsets[o + 1]]
        for q in range(5):
            x = seg[np.isfinite(seg[:, q]), q]
            running = 0.0
            for v in x:
                running += v
            assert st["count"][o, q] == m[o, q] == x.size and st["total"][o, q] == running
            if x.size:
                assert mean[o, q] == running / x.size and mean[o, q] == pytest.approx(x.mean(), rel=1e-14)
                dev = x - mean[o, q]
                assert var[o, q] == pytest.approx(np.mean(dev * dev), rel=1e-12)
                assert (st["lo"][o, q], st["hi"][o, q]) == (dev.min(), dev.max())
            else:
                assert np.isnan(mean[o, q]) and var[o, q] == 0.0
    assert np.array_equal(mean_per_origin(tau, origins), mean, equal_nan=True)
    finite = np.isfinite(tau - mean[origins.origin])
    dev = (tau - mean[origins.origin])[finite]
    assert deviation_range(tau, mean, origins) == (dev.min(), dev.max())


def test_build_origins_gathers_what_numpy_indexing_gives(taichi_runtime):
    """The gather kernel's items are NumPy's nonzero order (origin-major, disks ascending) with
    the frames, segment ends and positions read by fancy indexing."""
    from hopperhet.analysis.origins import build_origins

    rng = np.random.default_rng(5)
    f, n = 23, 70
    in_a = rng.random((f, n)) < 0.6
    in_a[7] = False  # an empty origin
    end = rng.integers(0, f, (f, n)).astype(np.int32)
    positions = rng.normal(size=(f, n, 2))
    t0 = np.array([0, 3, 7, 8, 21], np.int32)
    got = build_origins(in_a, end, positions, t0)
    k, disk = np.nonzero(in_a[t0])
    assert np.array_equal(got.offsets, np.concatenate([[0], np.cumsum(in_a[t0].sum(axis=1))]))
    assert np.array_equal(got.origin, k) and np.array_equal(got.disk, disk)
    assert np.array_equal(got.frame, t0[k]) and np.array_equal(got.end, end[t0[k], disk])
    assert np.array_equal(got.position, positions[t0[k], disk])
    assert all(a.dtype == np.int32 for a in (got.offsets, got.origin, got.disk, got.frame, got.end))


def test_order_within_origins_is_lexsort(taichi_runtime):
    """Origins.order_within is np.lexsort((keys, origin)), ties kept in item order, also for
    integer keys and an empty origin."""
    from hopperhet.analysis.origins import build_origins

    rng = np.random.default_rng(6)
    f = 19
    for n, t0 in ((400, [0, 2, 4, 9, 17]), (20, range(f - 1))):  # few large origins (sorted one by one), many small
        in_a = rng.random((f, n)) < 0.7
        in_a[4] = False
        origins = build_origins(in_a, np.full((f, n), f - 1, np.int32), rng.normal(size=(f, n, 2)),
                                np.array(t0, np.int32))
        for keys in (np.round(rng.normal(size=origins.n_items), 1),  # many ties
                     rng.integers(0, 2**63, origins.n_items, dtype=np.uint64)):
            assert np.array_equal(origins.order_within(keys), np.lexsort((keys, origins.origin)))


def test_shared_neighbour_bins_leave_every_pass_bitwise_the_same(taichi_runtime):
    """Inside shared_neighbour_bins the first pass over some origins stores its bins and a later
    pass over the same origins (another field, another censoring, every r) reads them, with
    bitwise the results of passes that bin anew; a pass with another l grid bins anew."""
    from hopperhet.analysis import coarse
    from hopperhet.analysis.origins import build_origins
    from hopperhet.analysis.relaxation import mean_per_origin

    rng = np.random.default_rng(7)
    f, n, region = 12, 150, (0.0, 6.0, 0.0, 9.0)
    positions = np.stack([rng.uniform(0, 6, (f, n)), rng.uniform(0, 9, (f, n))], axis=2)
    origins = build_origins(np.ones((f, n), bool), np.full((f, n), f - 1, np.int32), positions,
                            np.arange(0, f, 3, dtype=np.int32))
    l_values = np.arange(1.0, 6.5, 0.5)
    blocks = np.zeros(origins.n_t0, np.int32)

    def field(nr):
        ncross = rng.integers(0, nr + 1, origins.n_items).astype(np.int32)
        tau = rng.exponential(size=(origins.n_items, nr))
        tau[np.arange(nr)[None, :] >= ncross[:, None]] = np.nan
        return tau, ncross

    def sums(tau, ncross, l=l_values):
        s = coarse.coarse_sums(tau, ncross, mean_per_origin(tau, origins), origins, l, blocks, 1, box="shift",
                               region=region, chunk_items=200)
        return s.numerator, s.null_numerator, s.hist

    a, b, c = field(5), field(3), field(2)
    alone = [sums(*a), sums(*b), coarse.coarse_values_all(*c, origins, l_values, box="shift", region=region),
             sums(*a, l=l_values[:-2])]
    with coarse.shared_neighbour_bins():
        shared = [sums(*a), sums(*b), coarse.coarse_values_all(*c, origins, l_values, box="shift", region=region),
                  sums(*a, l=l_values[:-2])]
        assert len(coarse._shared_bins.get()["stored"]) == 2  # one set per l grid
    for x, y in zip(alone, shared):
        for u, v in zip(x if isinstance(x, tuple) else (x,), y if isinstance(y, tuple) else (y,)):
            assert np.array_equal(u, v, equal_nan=True)
    assert coarse._shared_bins.get() is None


def test_static_map_is_bincounts_to_the_bit(taichi_runtime):
    """The map's per-cell means are np.bincount's (sums in item order), each sample's cell is
    np.searchsorted's, and censored samples stay NaN."""
    from hopperhet.analysis.origins import Origins
    from hopperhet.analysis.static import static_map

    rng = np.random.default_rng(8)
    n, nr, region, cell = 3000, 4, (0.0, 9.5, -2.0, 5.0), 2.0
    pos = np.column_stack([rng.uniform(0.0, 9.5, n), rng.uniform(-2.0, 5.0, n)])
    pos[:5] = [[0.0, -2.0], [9.5, 5.0], [2.0, 0.0], [8.0, 4.0], [9.5, -2.0]]  # on edges and corners
    origins = Origins(t0_frames=np.zeros(1, np.int32), offsets=np.array([0, n], np.int32), frame=np.zeros(n, np.int32),
                      origin=np.zeros(n, np.int32), disk=np.arange(n, dtype=np.int32), end=np.zeros(n, np.int32),
                      position=pos)
    tau = rng.exponential(2.0, (n, nr))
    tau[rng.random(tau.shape) < 0.25] = np.nan
    smap = static_map(tau, origins, region, cell)
    nx, ny = len(smap.x_edges) - 1, len(smap.y_edges) - 1
    ix = np.clip(np.searchsorted(smap.x_edges, pos[:, 0], side="right") - 1, 0, nx - 1)
    iy = np.clip(np.searchsorted(smap.y_edges, pos[:, 1], side="right") - 1, 0, ny - 1)
    flat = iy * nx + ix
    for q in range(nr):
        ok = np.isfinite(tau[:, q])
        sums = np.bincount(flat[ok], weights=tau[ok, q], minlength=nx * ny)
        counts = np.bincount(flat[ok], minlength=nx * ny)
        with np.errstate(invalid="ignore", divide="ignore"):
            ref = np.where(counts > 0, sums / counts, np.nan)
        assert np.array_equal(smap.values[..., q].ravel(), ref, equal_nan=True)
        assert np.array_equal(smap.per_item[ok, q], ref[flat[ok]]) and np.isnan(smap.per_item[~ok, q]).all()
        resid = tau[ok, q] - ref[flat[ok]]
        assert smap.explained[q] == 1.0 - float(np.var(resid)) / float(np.var(tau[ok, q]))
    assert np.isnan(static_map(tau, origins, region, cell, explained=False).explained).all()
