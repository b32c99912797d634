"""The hopper scene: population, containment, the outlet rule, reproducibility, steady outflow,
clogging, the flow measurement stored in the run file, and configuration errors.

One small hopper (300 disks, W = 15, D = 5) is run once per session and shared; the other
runs use the same disk count and grid, so the engine's kernels compile once
(``hopperhet.engine.pool``).  Pure functions of ``hopperhet.flow`` are checked on
synthetic arrays.
"""
import json
import math
import time

import h5py
import numpy as np
import pytest

from hopperhet import flow
from hopperhet.config import ConfigError, SimulationConfig
from hopperhet.engine import events as ev
from hopperhet.scenes import build_scene
from hopperhet.simulation import ClogError, run_simulation

N = 300
#: 300 disks, W = 15, D = 5: about 20 disks leave per time unit once the pile has settled (t ~ 5)
SMALL = ["particles.n=300", "hopper.width=15", "hopper.opening=5", "run.dt_snap=0.1"]
T_MAIN = 30.0


def _config(*extra):
    return SimulationConfig().with_overrides([*SMALL, f"run.total_time={T_MAIN}", "run.discard_time=2", *extra])


@pytest.fixture(scope="module")
def main_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("hopper") / "main.h5"
    cfg = _config()
    t0 = time.perf_counter()
    summary = run_simulation(cfg, path)
    return {"path": path, "config": cfg, "summary": summary, "wall": time.perf_counter() - t0}


@pytest.fixture(scope="module")
def wide_run(tmp_path_factory):
    """The second opening: D = 6.5 (same grid as D = 5)."""
    path = tmp_path_factory.mktemp("hopper") / "wide.h5"
    cfg = SimulationConfig().with_overrides([*SMALL, "hopper.opening=6.5", "run.total_time=10", "run.discard_time=0",
                                             "run.seed=3"])
    run_simulation(cfg, path)
    return {"path": path, "config": cfg}


def _read(path):
    with h5py.File(path, "r") as h5:
        return {
            "pos": h5["particles/disks/position/value"][()],
            "time": h5["particles/disks/position/time"][()],
            "present": h5["observables/disks/present/value"][()] != 0,
            "reins": h5["observables/disks/reinsertions/value"][()],
            "events": h5["observables/events/value"][()],
            "queue": h5["observables/queue/value"][()],
            "diameter": h5["particles/disks/diameter"][()],
            "par": {k: v[()] for k, v in h5["parameters"].items() if isinstance(v, h5py.Dataset)},
            "attrs": dict(h5["parameters"].attrs),
        }


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as h5:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and name.split("/")[0] in ("particles", "observables"):
                out[name] = obj[()]
        h5.visititems(visit)
    return out


# --------------------------------------------------------------------------- population
def test_disks_in_the_hopper_plus_the_queue_are_n_at_every_snapshot(main_run):
    r = _read(main_run["path"])
    assert len(r["time"]) == round((T_MAIN - 2) / 0.1) + 1
    np.testing.assert_array_equal(r["present"].sum(axis=1) + r["queue"], N)
    assert np.all(np.isnan(r["pos"][~r["present"]]))
    assert not np.any(np.isnan(r["pos"][r["present"]]))


def test_outflows_equal_reinsertions_plus_queue_growth(main_run):
    r = _read(main_run["path"])
    exited, inserted = r["events"][:, ev.EXIT], r["events"][:, ev.INSERT]
    assert exited[-1] > 100
    # cumulative from t = 0 (the queue starts empty) and between any two snapshots
    np.testing.assert_array_equal(exited, inserted + r["queue"])
    np.testing.assert_array_equal(np.diff(exited), np.diff(inserted) + np.diff(r["queue"]))
    # per-disk re-insertions since the previous snapshot add up to the scene's count
    np.testing.assert_array_equal(r["reins"][1:].sum(axis=1), np.diff(inserted))
    assert r["reins"].min() >= 0
    # a re-inserted disk is present at the snapshot after (unless it left again at once)
    assert r["present"][1:][r["reins"][1:] > 0].mean() > 0.9
    # every outlet crossing is either reflected or leaves
    np.testing.assert_array_equal(r["events"][:, ev.OUTLET], r["events"][:, ev.REFLECT] + exited)


# --------------------------------------------------------------------------- containment
@pytest.mark.parametrize("which", ["main_run", "wide_run"])
def test_no_disk_centre_outside_the_walls(which, request):
    run = request.getfixturevalue(which)
    r = _read(run["path"])
    geometry = build_scene(run["config"]).geometry
    half_w = 0.5 * run["config"].hopper.width
    radius = 0.5 * r["diameter"]
    for f in range(len(r["time"])):
        on = r["present"][f]
        xy = r["pos"][f][on]
        assert geometry.inside(xy, 0.0).all(), f"a centre outside the walls at t = {r['time'][f]}"
        assert geometry.inside(xy, radius[on] - 1e-9).all(), f"a disk through a wall at t = {r['time'][f]}"
        assert np.all(np.abs(xy[:, 0]) <= half_w) and np.all(xy[:, 1] >= 0.0)
    # the highest centre stays near the pile: the insertion line does not ride up on falling disks
    top = np.nanmax(r["pos"][:, :, 1])
    assert top < geometry.hi[1], f"highest centre {top} above the grid top {geometry.hi[1]}"


# --------------------------------------------------------------------------- outlet rule
def test_reflected_fraction_of_outlet_crossings_is_p(main_run, wide_run):
    n_ref = n_out = 0
    for run in (main_run, wide_run):
        counts = _read(run["path"])["events"][-1]
        n_ref += int(counts[ev.REFLECT])
        n_out += int(counts[ev.OUTLET])
    p = main_run["config"].hopper.p_reflect
    sigma = math.sqrt(p * (1 - p) / n_out)
    assert n_out > 300
    assert abs(n_ref / n_out - p) <= 3 * sigma, (n_ref, n_out)


# --------------------------------------------------------------------------- reproducibility
def test_same_seed_gives_identical_datasets(main_run, tmp_path):
    """A shorter run with the same seed (on the re-bound, already compiled engine) equals the
    main run's first frames bit for bit."""
    path = tmp_path / "again.h5"
    run_simulation(_config("run.total_time=6"), path)
    a, b = _datasets(main_run["path"]), _datasets(path)
    assert set(a) == set(b)
    for name, value in b.items():
        np.testing.assert_array_equal(a[name][: len(value)], value, err_msg=name)
        assert a[name].dtype == value.dtype
    hist_a, hist_b = _read(main_run["path"])["par"], _read(path)["par"]
    k = len(hist_b["history_time"])
    for name in ("time", "exited", "reflected", "inserted", "kinetic", "potential"):
        np.testing.assert_array_equal(hist_a[f"history_{name}"][:k], hist_b[f"history_{name}"], err_msg=name)


def test_different_seeds_give_different_flows_with_the_same_mean_outflow(main_run, tmp_path):
    path = tmp_path / "seed2.h5"
    run_simulation(_config("run.seed=2"), path)
    a, b = _read(main_run["path"]), _read(path)
    assert not np.array_equal(a["pos"][-1], b["pos"][-1], equal_nan=True)
    fa, fb = json.loads(a["attrs"]["flow_analysis_json"]), json.loads(b["attrs"]["flow_analysis_json"])
    assert fa["Q"] > 0 and fb["Q"] > 0
    err = math.hypot(fa["Q_err"], fb["Q_err"])
    assert abs(fa["Q"] - fb["Q"]) <= 3 * err, (fa["Q"], fb["Q"], err)


# --------------------------------------------------------------------------- steady outflow
def test_outflow_is_steady_in_the_second_half(main_run):
    par = _read(main_run["path"])["par"]
    t, exited = par["history_time"], par["history_exited"]
    q = [np.interp(T_MAIN * f, t, exited) for f in (0.5, 0.75, 1.0)]
    n1, n2 = q[1] - q[0], q[2] - q[1]
    assert n1 > 20 and n2 > 20
    assert abs(n1 - n2) <= 4 * math.sqrt(n1 + n2), (n1, n2)
    onset = flow.steady_onset(t, exited, par["history_vy_region"])
    assert 0.0 <= onset.onset <= 0.5 * T_MAIN
    assert onset.rate > 0 and onset.rate_err < 0.2 * onset.rate


def test_flow_analysis_is_stored_in_the_run_file(main_run):
    r = _read(main_run["path"])
    fa = json.loads(r["attrs"]["flow_analysis_json"])
    par = r["par"]
    ny, nx = len(par["flow_y_edges"]) - 1, len(par["flow_x_edges"]) - 1
    for name in ("flow_vx", "flow_vy", "flow_phi", "flow_samples", "flow_v_rms"):
        assert par[name].shape == (ny, nx), name
    assert par["flow_vf"].shape == (len(r["time"]), 2)
    np.testing.assert_array_equal(par["analysis_region"], fa["region"])
    x0, x1, y0, y1 = fa["region"]
    cfg = main_run["config"]
    d = float(np.mean(r["diameter"]))
    assert -0.5 * cfg.hopper.width + 2 * d - 1e-9 <= x0 < x1 <= 0.5 * cfg.hopper.width - 2 * d + 1e-9
    assert y0 >= fa.get("region_estimate", {}).get("funnel_top", 0.0)
    assert fa["v_f"] > 0 and fa["v_f_err"] < 0.2 * fa["v_f"]
    assert fa["Q"] > 0
    assert main_run["summary"].to_dict()["flow"]["v_f"] == fa["v_f"]
    if fa["region_source"] == "flow":
        est = fa["region_estimate"]
        assert est["row_deviation"] <= 0.1 + 1e-9 and est["column_deviation"] <= 0.1 + 1e-9
        assert y1 <= est["surface"] - 2 * d + 1e-9
    else:
        np.testing.assert_array_equal(par["analysis_region"], par["analysis_region_geometry"])


# --------------------------------------------------------------------------- clogging
def test_run_file_describes_itself_to_an_h5md_reader(main_run):
    """pyh5md (an H5MD reader that knows nothing of hopperhet) finds the disks' trajectory and
    its units; the observables name their columns, the configuration is there key by key, and
    the NaN convention for absent disks is stated and holds."""
    pyh5md = pytest.importorskip("pyh5md")
    cfg = main_run["config"]
    with pyh5md.File(str(main_run["path"]), "r") as f:
        disks = f.particles_group("disks")
        position = pyh5md.element(disks, "position")
        velocity = pyh5md.element(disks, "velocity")
        assert position.element_type == "TimeElement" and position.value.shape[1:] == (N, 2)
        assert position.value.attrs["unit"] == "d_s" and velocity.value.attrs["unit"] == "d_s t_g-1"
        assert position.time.attrs["unit"] == "t_g"
        assert np.allclose(np.diff(position.time[()]), cfg.run.dt_snap)
        assert pyh5md.element(disks, "diameter").attrs["unit"] == "d_s"
        assert pyh5md.element(disks, "mass").attrs["unit"] == "m_s"
        energy = pyh5md.element(f["observables"], "energy")
        assert list(energy.value.attrs["columns"]) == ["kinetic", "potential", "dissipated"]
        assert energy.value.attrs["unit"] == "m_s d_s+2 t_g-2"
        events = f["observables/events/value"]
        assert list(events.attrs["columns"])[ev.PAIR] == "pair" and len(events.attrs["columns"]) == ev.N_COUNTS
        config = f["parameters/config"]
        assert config.attrs["scene"] == "hopper" and config["particles"].attrs["n"] == N
        assert config["hopper"].attrs["opening"] == cfg.hopper.opening
        assert config["run"].attrs["total_time"] == cfg.run.total_time
        assert set(f["parameters/units"].attrs) == {"d_s", "m_s", "t_g"}
        assert "NaN" in disks.attrs["absent"]
        present = f["observables/disks/present/value"][()] != 0
        pos = position.value[()]
        np.testing.assert_array_equal(np.isnan(pos).any(axis=-1), ~present)  # NaN exactly where absent
        assert np.isnan(pos[~present]).all() and np.isfinite(pos[present]).all()


def test_narrow_opening_clogs_and_is_reported_promptly(tmp_path):
    """D below the smallest diameter: nothing leaves; ClogError after clog_time (simulated),
    with the file holding every snapshot up to the clog, within a bounded wall time."""
    path = tmp_path / "clog.h5"
    cfg = SimulationConfig().with_overrides([*SMALL, "hopper.opening=0.9", "hopper.clog_time=1.5",
                                             "run.total_time=50", "run.discard_time=0"])
    t0 = time.perf_counter()
    with pytest.raises(ClogError, match="clogged"):
        run_simulation(cfg, path)
    wall = time.perf_counter() - t0
    with h5py.File(path, "r") as h5:
        times = h5["particles/disks/position/time"][()]
        events = h5["observables/events/value"][()]
        assert "clogged" in h5["parameters"].attrs
    assert times[-1] == pytest.approx(1.5) and events[-1, ev.EXIT] == 0
    rate = events[-1].sum() / times[-1]
    print(f"clog declared at t = {times[-1]:g} after {wall:.1f} s wall; {rate:.3g} events per time unit")
    assert wall < 300


@pytest.mark.long
def test_jam_over_a_settled_pile_is_declared_after_clog_time(tmp_path):
    """D = 2.2: a few disks leave, an arch forms near t = 2.5 and the pile settles; its event
    rate climbs past 1e7 per time unit (300 disks), yet the clog comes clog_time after the
    last exit (about 80 s wall on a shared 2-core machine, kernel compile included)."""
    path = tmp_path / "jam.h5"
    cfg = SimulationConfig().with_overrides([*SMALL, "hopper.opening=2.2", "hopper.clog_time=6",
                                             "run.total_time=100", "run.discard_time=0"])
    t0 = time.perf_counter()
    with pytest.raises(ClogError) as info:
        run_simulation(cfg, path)
    wall = time.perf_counter() - t0
    with h5py.File(path, "r") as h5:
        times = h5["particles/disks/position/time"][()]
        events = h5["observables/events/value"][()]
    exited = events[:, ev.EXIT]
    last_exit = times[np.flatnonzero(np.diff(exited))[-1] + 1] if exited[-1] else 0.0
    assert times[-1] == pytest.approx(last_exit + 6.0, abs=0.11)
    rate = (events[-1, :ev.OUTLET + 2].sum() - events[-11, :ev.OUTLET + 2].sum()) / (times[-1] - times[-11])
    print(f"{info.value}; {wall:.1f} s wall; settled-pile event rate {rate:.3g} per time unit")
    assert rate > 1e6 and wall < 600


# --------------------------------------------------------------------------- configuration errors
@pytest.mark.parametrize("items,param", [
    (["hopper.opening=15"], "hopper.opening"),  # D = W
    (["hopper.opening=20"], "hopper.opening"),
    (["hopper.opening=0"], "hopper.opening"),
    (["hopper.opening=-1"], "hopper.opening"),
    (["hopper.funnel_angle=0"], "hopper.funnel_angle"),
    (["hopper.funnel_angle=90"], "hopper.funnel_angle"),
    (["hopper.funnel_angle=120"], "hopper.funnel_angle"),
    (["hopper.width=2", "hopper.opening=1"], "hopper.width"),  # narrower than two large disks
    (["hopper.p_reflect=1.5"], "hopper.p_reflect"),
    (["hopper.clog_time=0"], "hopper.clog_time"),
    (["hopper.insert_height=-1"], "hopper.insert_height"),
    (["hopper.initial_packing=0.95"], "hopper.initial_packing"),
    (["hopper.keep_exit_velocity=1"], "hopper.keep_exit_velocity"),
    (["hopper.gravity=0"], "hopper.gravity"),
])
def test_bad_hopper_values_name_the_parameter(items, param):
    with pytest.raises(ConfigError) as info:
        SimulationConfig().with_overrides([*SMALL, *items])
    assert info.value.parameter == param and param in str(info.value)


def test_channel_too_narrow_for_an_analysis_region_is_refused():
    cfg = SimulationConfig().with_overrides([*SMALL, "hopper.width=6", "hopper.opening=3"])
    with pytest.raises(ConfigError) as info:
        build_scene(cfg)
    assert info.value.parameter == "hopper.width" and "analysis region" in str(info.value)
    build_scene(SimulationConfig().with_overrides([*SMALL, "hopper.width=7.2", "hopper.opening=3"]))


def test_simulate_cli_refuses_a_bad_geometry_with_exit_2(tmp_path):
    from typer.testing import CliRunner

    from hopperhet.cli.app import app

    out = tmp_path / "x.h5"
    result = CliRunner().invoke(app, ["simulate", "-o", str(out), "--set", "hopper.opening=30"])
    assert result.exit_code == 2 and "hopper.opening" in result.output
    result = CliRunner().invoke(app, ["simulate", "-o", str(out), "--set", "hopper.width=5",
                                      "--set", "hopper.opening=2"])
    assert result.exit_code == 2 and "hopper.width" in result.output
    assert not out.exists()


# --------------------------------------------------------------------------- hopperhet.flow on synthetic data
def test_free_surface_ignores_sparse_falling_disks():
    rng = np.random.default_rng(4)
    x = rng.uniform(-7, 7, 400)
    y = rng.uniform(0, 30, 400)  # a dense-ish pile up to y = 30 ...
    falling = np.column_stack([rng.uniform(-7, 7, 6), 34 + 6 * np.arange(6)])  # ... and a sparse stream above
    pos = np.vstack([np.column_stack([x, y]), falling])
    present = np.ones(len(pos), bool)
    d = np.full(len(pos), 1.0)
    s = flow.free_surface(pos, present, d, -7.5, 7.5)
    assert 28.0 <= s <= 30.0
    present[:400] = False
    assert flow.free_surface(pos, present, d, -7.5, 7.5) <= pos[:, 1].max()
    assert math.isnan(flow.free_surface(pos, np.zeros(len(pos), bool), d, -7.5, 7.5))


def _plug_fields(v0=-1.0, slow_edge=0.7):
    """Fields of a plug flow at v0 between y = 10 and the surface at 40, slower in the outer
    two columns on each side, in a W = 20 channel with its funnel top at y = 5."""
    grid = flow.Grid.uniform(-10, 10, 0, 50, 1.0)
    ny, nx = grid.shape
    yc = 0.5 * (grid.y_edges[:-1] + grid.y_edges[1:])
    xc = 0.5 * (grid.x_edges[:-1] + grid.x_edges[1:])
    vy = np.full((ny, nx), v0)
    vy[yc < 10] = 3 * v0  # accelerating towards the opening
    vy[:, np.abs(xc) > 6] *= slow_edge
    phi = np.where(yc[:, None] < 40, 0.8, 0.0) * np.ones((1, nx))
    samples = np.where(phi > 0, 1000, 0)
    vy = np.where(samples > 0, vy, np.nan)
    return flow.FlowFields(grid, np.zeros((ny, nx)), vy, np.ones((ny, nx)), phi, samples, 100)


def test_analysis_region_is_the_uniform_part_of_the_channel():
    est = flow.find_analysis_region(_plug_fields(), width=20, funnel_top=5.0, diameter=1.0)
    x0, x1, y0, y1 = est.region
    assert (x0, x1) == (-6.0, 6.0)  # the slow edge columns are shed
    assert y0 == 10.0 and y1 == 38.0  # above the accelerating part, 2 d below the surface at 40
    assert est.v_ref == -1.0 and est.surface == 40.0
    uniform = flow.find_analysis_region(_plug_fields(slow_edge=1.0), width=20, funnel_top=5.0, diameter=1.0)
    assert uniform.region[:2] == (-8.0, 8.0)  # 2 d from the walls
    with pytest.raises(ValueError, match="no net flow"):
        flow.find_analysis_region(_plug_fields(v0=0.0), width=20, funnel_top=5.0, diameter=1.0)


def test_fields_from_frames_match_a_direct_average():
    rng = np.random.default_rng(2)
    F, n = 7, 50
    pos = np.column_stack([rng.uniform(-5, 5, F * n), rng.uniform(0, 10, F * n)]).reshape(F, n, 2)
    vel = rng.normal(size=(F, n, 2))
    present = rng.uniform(size=(F, n)) > 0.2
    d = np.where(np.arange(n) % 2, 1.2, 1.0)
    grid = flow.Grid.uniform(-5, 5, 0, 10, 2.5)
    sums = flow.accumulate_fields(grid, pos[:3], vel[:3], d, present[:3]) + \
        flow.accumulate_fields(grid, pos[3:], vel[3:], d, present[3:])
    fields = sums.fields()
    cx = np.clip(((pos[..., 0] + 5) // 2.5).astype(int), 0, 3)
    cy = np.clip((pos[..., 1] // 2.5).astype(int), 0, 3)
    sel = present & (cx == 1) & (cy == 2)
    assert fields.samples[2, 1] == sel.sum()
    assert fields.vy[2, 1] == pytest.approx(vel[..., 1][sel].mean())
    area = (np.pi * d ** 2 / 4)[None, :].repeat(F, 0)[sel].sum()
    assert fields.phi[2, 1] == pytest.approx(area / (F * 2.5 * 2.5))
    v_f, count = flow.region_velocity(pos, vel, present, (-2.5, 0.0, 5.0, 7.5))
    np.testing.assert_array_equal(count, sel.sum(axis=1))
    k = int(np.argmax(count))
    assert v_f[k, 1] == pytest.approx(vel[k][sel[k], 1].mean())


def test_open_fraction_of_cells_cut_by_the_funnel():
    from hopperhet.geometry import hopper_geometry

    geo = hopper_geometry(10.0, 2.0, 45.0, top=20.0)
    grid = flow.Grid.uniform(-5, 5, 0, 10, 1.0)
    frac = flow.open_fraction(grid, geo.inside, sub=16)
    assert frac[9].min() == 1.0  # above the funnel top (y = 4)
    assert frac[0, 4] == 1.0 and frac[0, 0] == 0.0  # in the opening, outside the funnel wall
    assert frac[0, 6] == pytest.approx(0.5, abs=0.05) and frac[2, 8] == pytest.approx(0.5, abs=0.05)  # diagonal cuts


def test_steady_onset_finds_the_end_of_a_ramp():
    t = np.arange(0, 60.0001, 0.05)
    rate = np.where(t < 12, 20 * t / 12, 20.0)
    exited = np.floor(np.cumsum(rate) * 0.05)
    rng = np.random.default_rng(0)
    vy = np.where(t < 12, -3 + 2 * t / 12, -1.0) + 0.05 * rng.normal(size=len(t))
    onset = flow.steady_onset(t, exited, vy)
    assert 10.0 <= onset.onset <= 16.0
    assert onset.rate == pytest.approx(20.0, rel=0.05)
    assert onset.vy == pytest.approx(-1.0, abs=0.02)
    with pytest.raises(ValueError, match="too short"):
        flow.steady_onset(t[:40], exited[:40], vy[:40])


def test_block_mean_and_discharge_rate():
    x = np.repeat(np.arange(10.0), 5)
    mean, err = flow.block_mean(x, 10)
    assert mean == 4.5 and err == pytest.approx(np.std(np.arange(10.0), ddof=1) / math.sqrt(10))
    t = np.linspace(0, 10, 101)
    q, q_err = flow.discharge_rate(t, 3.0 * t, 2.0)
    assert q == pytest.approx(3.0) and q_err == pytest.approx(0.0, abs=1e-9)
