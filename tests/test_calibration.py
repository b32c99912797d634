"""The calibration: the Beverloo fit, the shipped table and its interpolation, the calibrate CLI.

The CLI test replaces the simulation by a fake runner that writes the two things
:func:`hopperhet.calibration.measure_run` reads from a run file (the configuration and the
stored flow analysis), from a planted Beverloo law, so it runs in a second.
"""
import json
import math

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from hopperhet import calibration as cal
from hopperhet.cli.app import app
from hopperhet.config import ConfigError

D_MEAN = 1.1


@pytest.mark.parametrize("C,k", [(0.7, 1.4), (2.0, 0.5), (0.3, 2.5)])
def test_beverloo_fit_recovers_c_and_k_from_exact_data(C, k):
    D = np.array([5.0, 7.0, 9.0, 12.0, 15.0])
    fit = cal.beverloo_fit(D, cal.beverloo(D, C, k, D_MEAN), d=D_MEAN)
    assert fit.C == pytest.approx(C, rel=1e-8) and fit.k == pytest.approx(k, rel=1e-8, abs=1e-8)
    assert fit.n_points == 5 and fit.d == D_MEAN
    assert fit.opening(float(cal.beverloo(10.0, C, k, D_MEAN))) == pytest.approx(10.0, rel=1e-8)


def test_beverloo_fit_of_noisy_data_is_within_its_errors():
    rng = np.random.default_rng(7)
    D = np.linspace(6.0, 16.0, 8)
    C, k = 0.65, 1.5
    hits = 0
    for _ in range(20):
        q = cal.beverloo(D, C, k, D_MEAN)
        err = 0.03 * q
        fit = cal.beverloo_fit(D, q + err * rng.normal(size=len(D)), err, d=D_MEAN)
        hits += abs(fit.k - k) <= 2 * fit.k_err and abs(fit.C - C) <= 2 * fit.C_err
        assert math.isfinite(fit.chi2_reduced)
    assert hits >= 16  # ~95% of the fits fall within 2 sigma


def test_beverloo_fit_refuses_bad_input():
    with pytest.raises(ValueError):
        cal.beverloo_fit([5.0], [1.0])
    with pytest.raises(ValueError):
        cal.beverloo_fit([5.0, 6.0, 7.0], [1.0, -2.0, 3.0])


def _table(points):
    return {"entries": [{"opening": D, "v_f": v} for D, v in points]}


def test_opening_for_vf_interpolates_and_refuses_out_of_range():
    table = _table([(6.0, 0.4), (9.0, 1.0), (15.0, 2.2), (9.0, 1.2)])  # two seeds at D = 9 are averaged
    assert cal.opening_for_vf(0.4, table) == 6.0
    assert cal.opening_for_vf(1.1, table) == pytest.approx(9.0)
    assert cal.opening_for_vf(0.75, table) == pytest.approx(6.0 + 3.0 * 0.35 / 0.7)
    for bad in (0.39, 2.3, float("nan")):
        with pytest.raises(ConfigError) as info:
            cal.opening_for_vf(bad, table)
        assert info.value.parameter == "--vf"
    with pytest.raises(ConfigError, match="no table"):
        cal.opening_for_vf(1.0, {"entries": []})


def test_shipped_table_covers_the_paper_velocities():
    table = cal.load_table()
    entries = table["entries"]
    assert len(entries) >= 5
    for e in entries:
        assert set(cal.TABLE_FIELDS) <= set(e)
        assert e["n"] == 1000 and e["v_f_err"] > 0 and e["Q"] > 0
    # the default geometry's table is made at the paper's length, two seeds at each opening
    assert table["made_with"]["total_time"] == [1000.0] and table["made_with"]["discard_time"] == [500.0]
    assert table["made_with"]["seeds"] == [1, 2]
    for D in {e["opening"] for e in entries}:
        assert sorted(e["seed"] for e in entries if e["opening"] == D) == [1, 2]
    openings = []
    for vf in (0.45, 1.13, 2.05):
        D = cal.opening_for_vf(vf)
        assert 3.0 < D < 25.0
        openings.append(D)
    assert openings == sorted(openings)  # a faster flow needs a wider opening
    v = [e["v_f"] for e in sorted(entries, key=lambda e: e["v_f"])]
    assert sum(0.45 < x < 2.05 for x in v) >= 2  # values in between
    with pytest.raises(ConfigError):
        cal.opening_for_vf(max(v) * 1.5)


def test_each_shipped_table_is_found_by_its_geometry_and_no_other():
    from hopperhet.config import SimulationConfig

    tables = cal.shipped_tables()
    assert len(tables) >= 1
    keys = [tuple(t["made_with"][k] for k in cal.GEOMETRY_KEYS) for t in tables]
    assert len(set(keys)) == len(keys)  # one table per geometry
    for t in tables:
        cfg = SimulationConfig().with_overrides([f"hopper.{k}={str(t['made_with'][k]).lower()}"
                                                 for k in cal.GEOMETRY_KEYS])
        assert cal.load_table(config=cfg) == t
        d = cal.opening_for_vf(1.13, config=cfg)
        assert d == cal.opening_for_vf(1.13, t) and 0 < d < cfg.hopper.width
    other = SimulationConfig().with_overrides(["hopper.width=31.5"])
    with pytest.raises(ConfigError, match="width = 31.5") as info:
        cal.opening_for_vf(1.13, config=other)
    assert info.value.parameter == "--vf" and "hopper.opening" in str(info.value)
    with pytest.warns(RuntimeWarning, match="N = 1000"):  # the table used at another N says so
        cal.opening_for_vf(1.13, config=SimulationConfig().with_overrides(["particles.n=400"]))
    for change in ("collisions.mu=0.6", "collisions.mu_wall=0.9", "collisions.wall_normal_restitution=0.9",
                   "collisions.v_cut=0.01"):  # another collision rule is another flow: no table, not a guess
        key = change.split(".")[1].split("=")[0]
        with pytest.raises(ConfigError, match=f"{key} = {change.split('=')[1]}") as info:
            cal.opening_for_vf(1.13, config=SimulationConfig().with_overrides([change]))
        assert info.value.parameter == "--vf"


def test_sweep_refuses_vf_with_a_swept_geometry(tmp_path):
    from hopperhet import sweep as sw
    from hopperhet.config import SimulationConfig

    with pytest.raises(ConfigError, match="hopper.width") as info:
        sw.plan_sweep(SimulationConfig(), tmp_path, vf=[1.13], grid={"hopper.width": [20.0, 25.0]})
    assert info.value.parameter == "--vf"


def test_predict_opening_inverts_a_planted_law():
    pts = [cal.CalibrationPoint(D, float(cal.beverloo(D, 0.05, 1.5, D_MEAN)), 0.01, 1, 150.0, 50.0, 1000, 1.0, 0.1)
           for D in (6.0, 9.0, 12.0, 15.0)]
    target = float(cal.beverloo(10.5, 0.05, 1.5, D_MEAN))
    assert cal.predict_opening(pts, target, d=D_MEAN) == pytest.approx(10.5, rel=1e-6)
    assert cal.predict_opening(pts[:2], 0.5 * (pts[0].v_f + pts[1].v_f), d=D_MEAN) == pytest.approx(7.5)
    with pytest.raises(ValueError):
        cal.predict_opening(pts[:1], 1.0)


# --------------------------------------------------------------------------- the CLI with a fake runner
C_Q, K, PHI_W = 0.65, 1.5, 0.8 * 25.0 / (math.pi * (1.0 + 1.44) / 8.0)


def _fake_runner(config, path):
    """Write the parts of a run file that measure_run reads, from a planted Beverloo law."""
    D = config.hopper.opening
    q = float(cal.beverloo(D, C_Q, K, D_MEAN))
    flow = {"v_f": q / PHI_W, "v_f_err": 0.01 * q / PHI_W, "Q": q, "Q_err": 0.02 * q, "region": [-8, 8, 12, 40],
            "region_source": "flow", "t_start": config.run.discard_time, "steady_onset": {"onset": 8.0}}
    with h5py.File(path, "w") as h5:
        p = h5.create_group("parameters")
        p.attrs["config_toml"] = config.to_toml()
        p.attrs["flow_analysis_json"] = json.dumps(flow)
    _fake_runner.calls.append(D)
    return "ran"


def test_calibrate_cli_writes_its_table_and_plot(tmp_path, monkeypatch):
    _fake_runner.calls = []
    from hopperhet.simulation import Progress

    def fake(cfg, path, threads=None, progress=None):
        for t in (0.0, 15.0, 30.0):  # the simulation's reports: the CLI prints the first past the start and the end
            progress(Progress(time=t, total_time=30.0, events=1000 * int(t), wall_seconds=1.0 + t, frames=0))
        return _fake_runner(cfg, path)

    monkeypatch.setattr(cal, "run_or_reuse", fake)
    out = tmp_path / "cal"
    result = CliRunner().invoke(app, ["calibrate", "--vf", "0.45,1.13", "--vf", "2.05", "--openings", "6 10 14",
                                      "--time", "30", "--seeds", "1", "-o", str(out), "--set", "particles.n=200"])
    assert result.exit_code == 0, result.output
    assert len(_fake_runner.calls) == 6  # 3 starting openings, then one run per target
    table = json.loads((out / "calibration.json").read_text())
    assert (out / "calibration.png").stat().st_size > 10_000
    v = [e["v_f"] for e in table["entries"]]
    assert v == sorted(v) and len(v) == 6
    for e in table["entries"]:
        assert set(cal.TABLE_FIELDS) <= set(e) and e["total_time"] == 30.0 and e["discard_time"] == 10.0
        assert e["n"] == 200 and e["seed"] == 1
    assert table["beverloo_Q"]["k"] == pytest.approx(K, rel=1e-6)
    assert table["beverloo_Q"]["C"] == pytest.approx(C_Q, rel=1e-6)
    for t in table["targets"]:  # the planted law is exact, so each target run hits its v_f
        assert any(abs(e["v_f"] - t["v_f"]) < 1e-3 * t["v_f"] for e in table["entries"])
    assert cal.opening_for_vf(1.13, table) == pytest.approx([t for t in table["targets"] if t["v_f"] == 1.13][0]
                                                            ["opening"], rel=1e-3)
    assert "k = 1.5" in result.output
    assert "D = 6, seed 1: t = 30.00 / 30 (100%)" in result.output  # each run's progress, labelled


def test_calibrate_extend_adds_runs_to_an_earlier_table_and_refuses_another_scene(tmp_path, monkeypatch):
    _fake_runner.calls = []
    monkeypatch.setattr(cal, "run_or_reuse", lambda cfg, path, threads=None, progress=None: _fake_runner(cfg, path))
    args = ["calibrate", "--vf", "1.13", "--time", "30", "--refine", "0", "--set", "particles.n=200", "--quiet"]
    first = CliRunner().invoke(app, [*args, "--openings", "6,10", "-o", str(tmp_path / "a")])
    assert first.exit_code == 0, first.output
    assert _fake_runner.calls == [6.0, 10.0]
    table_a = tmp_path / "a" / "calibration.json"
    second = CliRunner().invoke(app, [*args, "--openings", "10,14", "--seeds", "1,2", "--extend", str(table_a),
                                      "-o", str(tmp_path / "b")])
    assert second.exit_code == 0, second.output
    assert _fake_runner.calls == [6.0, 10.0, 10.0, 14.0, 14.0]  # D = 10 with seed 1 is the first table's run
    table = json.loads((tmp_path / "b" / "calibration.json").read_text())
    assert sorted((e["opening"], e["seed"]) for e in table["entries"]) == [(6.0, 1), (10.0, 1), (10.0, 2), (14.0, 1),
                                                                           (14.0, 2)]
    assert table["made_with"]["seeds"] == [1, 2]
    old = {(e["opening"], e["seed"]): e for e in json.loads(table_a.read_text())["entries"]}
    for e in table["entries"]:  # the earlier runs come through unchanged
        if (e["opening"], e["seed"]) in old:
            assert e == old[(e["opening"], e["seed"])]
    assert table["beverloo_Q"]["k"] == pytest.approx(K, rel=1e-6)  # fitted over all five runs
    other = CliRunner().invoke(app, [*args[:-3], "--set", "particles.n=300", "--openings", "14", "--extend",
                                     str(table_a), "-o", str(tmp_path / "c")])
    assert other.exit_code == 2
    assert "--extend" in other.output and "n = 200 there, 300 here" in other.output
    assert not (tmp_path / "c" / "calibration.json").exists()
    missing = CliRunner().invoke(app, [*args, "--openings", "14", "--extend", str(tmp_path / "none.json"),
                                       "-o", str(tmp_path / "d")])
    assert missing.exit_code == 2 and "--extend" in missing.output


@pytest.mark.parametrize("args,name", [
    (["--vf", "fast"], "--vf"),
    (["--openings", "8"], "--openings"),  # one opening cannot start a refinement
    (["--time", "0"], "--time"),
    (["--discard", "40", "--time", "30"], "--discard"),
    (["--set", "scene=box"], "scene"),
    (["--set", "hopper.opening=40"], "hopper.opening"),
])
def test_calibrate_cli_rejects_bad_options_with_exit_2(tmp_path, args, name):
    result = CliRunner().invoke(app, ["calibrate", "-o", str(tmp_path / "c"), *args])
    assert result.exit_code == 2, result.output
    assert name in result.output
