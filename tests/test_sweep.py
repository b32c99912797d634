"""``hopperhet sweep``: the plan from the options, the local pool, skip / resume / rerun, dask.

Every run is a tiny box (50 disks, no gravity, t = 2) in a process of its own, so Taichi is
never initialised in the test process.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from hopperhet import sweep as sw
from hopperhet.cli.app import app
from hopperhet.config import ConfigError, SimulationConfig
from hopperhet.simulation import is_complete, read_config

runner = CliRunner()
TINY = ['scene="box"', "particles.n=50", "run.total_time=2", "run.discard_time=0", "run.dt_snap=0.1",
        "box.gravity=0"]
TINY_SETS = [a for s in TINY for a in ("--set", s)]


def invoke(*args):
    return runner.invoke(app, ["sweep", *(str(a) for a in args)])


def tiny_config(**_) -> SimulationConfig:
    return SimulationConfig().with_overrides(TINY)


def record(outdir) -> dict:
    return json.loads((outdir / sw.PLAN_FILE).read_text())


def stat(path):
    st = os.stat(path)
    return st.st_ino, st.st_mtime_ns, st.st_size


# --------------------------------------------------------------------------- the plan
def test_plan_names_and_configs_from_vf_grid_and_seeds(tmp_path, monkeypatch):
    monkeypatch.setattr("hopperhet.calibration.opening_for_vf", lambda vf, config=None: 4.0 + vf)
    base = SimulationConfig().with_overrides(["particles.n=100"])
    plan = sw.plan_sweep(base, tmp_path, vf=[0.45, 2.05], seeds=[1, 2], grid={"run.dt_snap": [0.05, 0.1]})
    assert [r.name for r in plan.runs] == [f"vf{v}_dt_snap{m}_seed{s}" for v in (0.45, 2.05) for m in (0.05, 0.1)
                                           for s in (1, 2)]
    run = plan.runs[-1]
    assert run.config.hopper.opening == 6.05 and run.config.run.dt_snap == 0.1 and run.config.run.seed == 2
    assert run.config.particles.n == 100 and run.output == tmp_path / "vf2.05_dt_snap0.1_seed2.h5"
    assert run.params == {"vf": 2.05, "dt_snap": 0.1, "seed": 2}
    with pytest.raises(ConfigError, match="collisions.mu"):  # another mu is another flow: the table does not hold
        sw.plan_sweep(base, tmp_path, vf=[0.45], seeds=[1], grid={"collisions.mu": [0.8, 0.9]})
    assert SimulationConfig.from_toml(run.config_toml) == run.config
    opened = sw.plan_sweep(base, tmp_path, grid={"hopper.opening": [6.0, 8.5]}, seeds=[3])
    assert [r.name for r in opened.runs] == ["D6_seed3", "D8.5_seed3"]


@pytest.mark.parametrize("kwargs,parameter", [
    ({"vf": []}, "--vf"),
    ({"seeds": [1, 1]}, "--seeds"),
    ({"seeds": [1.5]}, "--seeds"),
    ({"grid": {"run.seed": [1, 2]}}, "run.seed"),
    ({"grid": {"hopper.opening": [6.0, 30.0]}}, "hopper.opening"),
    ({"vf": [1.0], "grid": {"hopper.opening": [6.0]}}, "--vf"),
    ({"vf": [9.0]}, "--vf"),  # outside the calibrated range
])
def test_bad_plans_name_the_option(tmp_path, kwargs, parameter):
    with pytest.raises(ConfigError) as info:
        sw.plan_sweep(SimulationConfig(), tmp_path, **kwargs)
    assert info.value.parameter == parameter


def test_cli_plan_from_options(tmp_path):
    result = invoke("-o", tmp_path / "out", "--dry-run", "--openings", "6,8", "--seeds", "1", "--seeds", "2",
                    "--set", "particles.n=200")
    assert result.exit_code == 0, result.output
    plan = json.loads(result.stdout)
    assert [r["name"] for r in plan["runs"]] == ["D6_seed1", "D6_seed2", "D8_seed1", "D8_seed2"]
    cfg = SimulationConfig.from_toml(plan["runs"][3]["config_toml"])
    assert (cfg.hopper.opening, cfg.run.seed, cfg.particles.n) == (8.0, 2, 200)
    assert {r["status"] for r in plan["runs"]} == {"pending"}
    assert not (tmp_path / "out").exists()  # a dry run writes nothing
    result = invoke("-o", tmp_path / "out", "--dry-run", *TINY_SETS)  # the box: seeds only, 1 2 3 by default
    assert [r["name"] for r in json.loads(result.stdout)["runs"]] == ["seed1", "seed2", "seed3"]


def test_cli_space_separated_values_go_to_the_one_multi_value_option(tmp_path):
    def names(*args):
        result = invoke("-o", tmp_path / "out", "--dry-run", *args)
        assert result.exit_code == 0, result.output
        return [r["name"] for r in json.loads(result.stdout)["runs"]]

    spaced = names("--vf", "0.45", "1.13", "2.05", "--set", "particles.n=200")
    assert spaced == names("--vf", "0.45,1.13,2.05", "--set", "particles.n=200")
    assert spaced == [f"vf{v}_seed{s}" for v in (0.45, 1.13, 2.05) for s in (1, 2, 3)]
    assert names("--openings", "6", "8", "--set", "particles.n=200") == names("--openings", "6,8") \
        == [f"D{d}_seed{s}" for d in (6, 8) for s in (1, 2, 3)]
    assert names("--seeds", "5", "6", *TINY_SETS) == ["seed5", "seed6"]
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args,option", [
    (["--vf", "9"], "--vf"),  # outside the calibrated range
    (["--vf", "0.45", "1.13", "--seeds", "1", "2"], "1.13"),  # space-separated with two such options: ambiguous
    (["--openings", "6", "8", "--set", "particles.n=200", "run.total_time=3"], "run.total_time=3"),
    (["runs"], "runs"),  # a stray argument (the output folder is -o)
    (["--vf", "abc"], "--vf"),
    (["--seeds", "1,x"], "--seeds"),
    (["--seeds", "1,1", "--openings", "6"], "--seeds"),
    (["--openings", "6", "--vf", "1"], "--openings"),
    (["--openings", "30"], "--openings"),
    (["--openings", "6", "--set", "hopper.opening=[6,7]"], "--openings"),
    (["--set", 'scene="box"', "--vf", "1"], "--vf"),
    (["--set", "run.seed=[1,2]", "--openings", "6"], "run.seed"),
    (["--set", "collisions.mu=2", "--openings", "6"], "collisions.mu"),
    (["--set", "nonsense=1", "--openings", "6"], "nonsense"),
    (["--config", "missing.toml", "--openings", "6"], "--config"),
    (["--workers", "0", "--openings", "6"], "--workers"),
    (["--scheduler", "tcp://127.0.0.1:1", "--local-pool", "--openings", "6"], "--scheduler"),
])
def test_bad_options_exit_2_and_name_the_option(tmp_path, args, option):
    result = invoke("-o", tmp_path / "out", *args)
    assert result.exit_code == 2, result.output
    assert option in result.output
    assert not (tmp_path / "out").exists()


def test_backend_choice(monkeypatch):
    with sw.make_backend(workers=2, local_pool=True) as backend:
        assert isinstance(backend, sw.LocalPool) and backend.workers == 2
    monkeypatch.setattr(sw, "dask_available", lambda: False)
    with sw.make_backend(workers=1) as backend:
        assert isinstance(backend, sw.LocalPool)
    with pytest.raises(ConfigError, match="hopperhet\\[dask\\]"):
        sw.make_backend(scheduler="tcp://127.0.0.1:1")


def test_a_task_reports_failures_instead_of_raising(tmp_path):
    result = sw.run_task("scene = 'nowhere'\n", str(tmp_path / "x.h5"))
    assert result["status"] == "failed" and "scene" in result["message"]
    assert not (tmp_path / "x.h5").exists()


# --------------------------------------------------------------------------- the local pool
@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A two-run sweep (seeds 1, 2) through the local pool, and the CLI's answer."""
    outdir = tmp_path_factory.mktemp("sweep")
    result = invoke("-o", outdir, "--seeds", "1,2", "--local-pool", "--workers", "2", *TINY_SETS)
    return outdir, result


def test_local_pool_sweep_writes_complete_runs_and_the_plan(finished):
    outdir, result = finished
    assert result.exit_code == 0, result.output
    rec = record(outdir)
    assert rec["backend"] == "local pool of 2 workers"
    assert [(r["name"], r["status"]) for r in rec["runs"]] == [("seed1", "done"), ("seed2", "done")]
    for r, seed in zip(rec["runs"], (1, 2)):
        assert r["output"] == str(outdir / f"seed{seed}.h5") and is_complete(r["output"])
        assert read_config(r["output"]) == SimulationConfig.from_toml(r["config_toml"]) \
            == tiny_config().with_overrides([f"run.seed={seed}"])
        assert r["summary"]["time"] == pytest.approx(2.0) and r["summary"]["frames"] == 21
        with h5py.File(r["output"]) as f:
            assert json.loads(f["parameters"].attrs["provenance_json"])["threads"] == 1


def test_rerun_skips_finished_runs_without_touching_them(finished):
    outdir, _ = finished
    before = {p.name: stat(p) for p in outdir.glob("*.h5")}
    result = invoke("-o", outdir, "--seeds", "1,2", "--local-pool", "--workers", "2", *TINY_SETS)
    assert result.exit_code == 0, result.output
    assert "seed1: skipped" in result.output and "seed2: skipped" in result.output
    assert {p.name: stat(p) for p in outdir.glob("*.h5")} == before
    assert [r["status"] for r in record(outdir)["runs"]] == ["skipped", "skipped"]


def test_what_a_rerun_does_with_each_kind_of_file(finished, tmp_path):
    done, _ = finished
    seed1 = tiny_config().with_overrides(["run.seed=1"])
    path = tmp_path / "seed1.h5"
    shutil.copy2(done / "seed1.h5", path)
    path.chmod(0o444)  # a finished file may be read-only: it is still recognised and skipped
    assert sw.is_finished(sw.PlannedRun("seed1", seed1, path))
    assert sw._action(seed1, path) == ("skipped", None)
    assert sw._action(seed1.with_overrides(["run.total_time=3"]), path) == ("extended", 3.0)
    with pytest.raises(sw.PlanMismatchError, match="run.total_time = 2.0 \\(planned 1.0\\)"):
        sw._action(seed1.with_overrides(["run.total_time=1"]), path)
    assert sw._action(seed1, tmp_path / "none.h5") == ("done", None)


_INTERRUPTED_RUN = textwrap.dedent("""
    import sys
    from hopperhet.config import SimulationConfig
    from hopperhet.simulation import run_simulation

    class Stop(Exception):
        pass

    def stop(p):
        if p.time > 1.2:
            raise Stop

    try:
        run_simulation(SimulationConfig.from_toml(sys.stdin.read()), sys.argv[1], threads=1, progress=stop)
    except Stop:
        pass
    else:
        sys.exit("the run was not interrupted")
""")


def test_killed_runs_are_resumed_or_rerun_and_others_skipped_or_refused(finished, tmp_path):
    done, _ = finished
    assert (done / "seed2.h5").exists()
    outdir = tmp_path / "again"
    outdir.mkdir()
    shutil.copy2(done / "seed1.h5", outdir / "seed1.h5")  # finished: skipped, untouched
    seed2 = tiny_config().with_overrides(["run.seed=2"])  # interrupted at t ~ 1.2 (checkpoint at t = 1)
    subprocess.run([sys.executable, "-c", _INTERRUPTED_RUN, str(outdir / "seed2.h5")], input=seed2.to_toml(),
                   text=True, check=True, capture_output=True)
    assert not is_complete(outdir / "seed2.h5")
    (outdir / "seed3.h5").write_bytes(b"half a file")  # no run file: run again from t = 0
    shutil.copy2(done / "seed1.h5", outdir / "seed4.h5")  # another configuration: refused
    before = {name: stat(outdir / name) for name in ("seed1.h5", "seed4.h5")}

    result = invoke("-o", outdir, "--seeds", "1,2,3,4", "--local-pool", "--workers", "2", *TINY_SETS)
    assert result.exit_code == 1, result.output
    rec = {r["name"]: r for r in record(outdir)["runs"]}
    assert {k: r["status"] for k, r in rec.items()} == {"seed1": "skipped", "seed2": "resumed", "seed3": "rerun",
                                                        "seed4": "failed"}
    assert "run.seed = 1 (planned 4)" in rec["seed4"]["message"]
    assert "seed4: failed" in result.output
    assert {name: stat(outdir / name) for name in before} == before
    for name in ("seed2", "seed3"):
        assert is_complete(outdir / f"{name}.h5")
    with h5py.File(outdir / "seed2.h5") as resumed, h5py.File(done / "seed2.h5") as straight:
        for group in ("position", "velocity"):  # resuming reproduces the uninterrupted run bit for bit
            a, b = (f[f"particles/disks/{group}/value"][()] for f in (resumed, straight))
            assert a.shape == (21, 50, 2) and np.array_equal(a, b)


# --------------------------------------------------------------------------- dask
def test_dask_local_cluster_sweep(tmp_path):
    pytest.importorskip("distributed", reason="dask.distributed is not installed (pip install 'hopperhet[dask]')")
    outdir = tmp_path / "dask"
    result = invoke("-o", outdir, "--seeds", "5,6", "--workers", "2", *TINY_SETS)
    assert result.exit_code == 0, result.output
    rec = record(outdir)
    assert rec["backend"] == "dask LocalCluster of 2 workers"
    assert [(r["name"], r["status"]) for r in rec["runs"]] == [("seed5", "done"), ("seed6", "done")]
    assert all(is_complete(r["output"]) for r in rec["runs"])


def test_progress_reads_how_far_each_run_has_got(finished, tmp_path, capsys, monkeypatch):
    """The sweep's progress: each run's simulated time read from its file (a finished run of
    total time 2 planned as 4 counts half), runs that ended count whole, missing files nothing;
    off a terminal a plain line every PLAIN_EVERY_S seconds says so."""
    from hopperhet.cli.sweep import _Display
    from hopperhet.io.h5md import peek_time

    outdir, _ = finished
    assert peek_time(outdir / "seed1.h5") == (2.0, 2.0)
    (tmp_path / "junk.h5").write_text("not HDF5")
    assert peek_time(tmp_path / "missing.h5") is None and peek_time(tmp_path / "junk.h5") is None
    longer = tiny_config().with_overrides(["run.total_time=4"])
    runs = [sw.PlannedRun(name="half", config=longer, output=outdir / "seed1.h5", params={}),
            sw.PlannedRun(name="later", config=longer, output=tmp_path / "missing.h5", params={})]
    monkeypatch.setattr(_Display, "PLAIN_EVERY_S", 0.05)
    with _Display(runs, disabled=False) as display:
        assert display.progress() == (0.25, ["half t = 2/4"])
        display.update(sw.RunStatus("later", str(tmp_path / "missing.h5"), "done", wall_seconds=1.0))
        assert display.progress() == (0.75, ["half t = 2/4"])
        import time

        time.sleep(0.3)
    err = capsys.readouterr().err
    assert "sweep: 75% of the simulated time, 1 of 2 runs ended; half t = 2/4;" in err and " left" in err
    with _Display(runs, disabled=True):  # --quiet: no watcher, no lines
        pass
    assert "sweep:" not in capsys.readouterr().err
