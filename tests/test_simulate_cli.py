"""``hopperhet simulate`` through typer's CliRunner: a valid run file, a summary, exit code 2 on bad input.

Every bad input is refused before any file is written, with exit code 2 and a message that
names the offending parameter.  One small box scene (60 disks) is shared by the tests that
run, so its kernels compile once per test process.
"""
import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from hopperhet.cli.app import app

runner = CliRunner()

#: a small box: 60 disks, 1 time unit, a frame every 0.1 (11 frames)
BOX = ["--scene", "box", "--set", "particles.n=60", "--set", "box.width=10", "--set", "run.total_time=1",
       "--set", "run.discard_time=0", "--set", "run.dt_snap=0.1", "--quiet"]


def simulate(*args):
    """Run ``hopperhet simulate ARGS`` in this process (no --threads: the runtime is shared)."""
    single = len(app.registered_commands) == 1 and app.registered_callback is None and not app.registered_groups
    return runner.invoke(app, ([] if single else ["simulate"]) + [str(a) for a in args])


def _error(result) -> str:
    return result.stderr if result.stderr_bytes is not None else result.output


@pytest.fixture(scope="module")
def box_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "box.h5"
    result = simulate("-o", out, *BOX)
    return out, result


def test_completeness_check_reads_only(box_run, tmp_path):
    """is_complete on a finished file: no write (mtime kept), and it works on a read-only copy."""
    import os
    import shutil
    import stat

    from hopperhet.simulation import is_complete, stored_state

    out, result = box_run
    assert result.exit_code == 0, _error(result)
    copy = tmp_path / "ro.h5"
    shutil.copyfile(out, copy)
    os.utime(copy, (1000.0, 1000.0))
    copy.chmod(stat.S_IRUSR)
    try:
        assert is_complete(copy)
        config, k = stored_state(copy)
        assert k == config.run.n_sync
        assert copy.stat().st_mtime == 1000.0
    finally:
        copy.chmod(stat.S_IRUSR | stat.S_IWUSR)


def test_box_run_writes_a_valid_file(box_run):
    from hopperhet.analysis import load_trajectory
    from hopperhet.io.h5md import is_h5md
    from hopperhet.simulation import is_complete, read_config

    out, result = box_run
    assert result.exit_code == 0, _error(result)
    assert is_h5md(out) and is_complete(out)
    cfg = read_config(out)
    assert cfg.scene == "box" and cfg.particles.n == 60 and cfg.run.total_time == 1.0
    traj = load_trajectory(out)
    assert traj.n_frames == 11 and traj.n_disks == 60
    np.testing.assert_allclose(traj.times, 0.1 * np.arange(11), rtol=0, atol=1e-12)
    assert np.all(np.isfinite(traj.positions))
    with h5py.File(out, "r") as f:
        lo, hi = f["particles/disks/box/lo"][()], f["particles/disks/box/hi"][()]
        r = 0.5 * f["particles/disks/diameter"][()]
        pos = f["particles/disks/position/value"][()]
        assert np.all(pos >= lo + r[:, None] - 1e-9) and np.all(pos <= hi - r[:, None] + 1e-9)
        assert np.all(f["observables/overlap/value"][()] < 1e-9)
        counts = f["observables/events/value"][()]
        assert np.all(np.diff(counts, axis=0) >= 0)  # cumulative
        assert "provenance_json" in f["parameters"].attrs or "provenance_json" in f["parameters"]


def test_summary_reports_events_rate_energy_and_overlap(box_run):
    out, result = box_run
    assert result.exit_code == 0, _error(result)
    text = result.stdout
    assert f"wrote {out}" in text and "11 snapshots" in text
    assert "events:" in text and "pair" in text and "wall" in text  # events by kind
    assert "collisions + wall hits" in text and "M events/s" in text  # both counts and the rate
    assert "energy: kinetic" in text and "potential" in text and "dissipated" in text
    assert "deepest overlap:" in text


@pytest.mark.parametrize("override, parameter", [
    ("collisions.mu=1.5", "collisions.mu"),
    ("collisions.mu=-0.1", "collisions.mu"),
    ("collisions.mu_wall=2", "collisions.mu_wall"),
    ("particles.d_small=-1", "particles.d_small"),
    ("particles.d_large=0", "particles.d_large"),
    ("box.area_fraction=0.95", "box.area_fraction"),
    ("collisions.mu=nan", "collisions.mu"),
    ("collisions.v_cut=inf", "collisions.v_cut"),
    ("box.width=-inf", "box.width"),
    ("collisions.no_such_key=1", "collisions.no_such_key"),
    ("nosuchsection.mu=1", "nosuchsection.mu"),
    ("particles.n=12.5", "particles.n"),
])
def test_bad_value_exits_2_naming_the_parameter(tmp_path, override, parameter):
    out = tmp_path / "bad.h5"
    result = simulate("-o", out, *BOX, "--set", override)
    assert result.exit_code == 2, (result.exit_code, _error(result))
    assert parameter in _error(result)
    assert not out.exists()


def test_unpackable_area_fraction_in_a_short_box_exits_2(tmp_path):
    """0.8 is a legal fraction, but 60 disks at 0.8 need a 10-wide box 7.19 tall, not 3; and no
    lattice packs them at 0.8 in the 10 x 7.19 box itself."""
    out = tmp_path / "bad.h5"
    result = simulate("-o", out, *BOX, "--set", "box.area_fraction=0.8", "--set", "box.height=3")
    assert result.exit_code == 2, (result.exit_code, _error(result))
    assert "box.height" in _error(result) and "7.186" in _error(result)
    assert not out.exists()
    result = simulate("-o", out, *BOX, "--set", "box.area_fraction=0.8")
    assert result.exit_code == 2, (result.exit_code, _error(result))
    assert "box.area_fraction" in _error(result) and "0.9669 diameters apart" in _error(result)
    assert not out.exists()


def test_unknown_key_in_a_config_file_exits_2(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text('scene = "box"\n[collisions]\nmu = 0.8\nrestitution = 0.5\n')
    out = tmp_path / "bad.h5"
    result = simulate("-o", out, "--config", cfg, "--quiet")
    assert result.exit_code == 2
    assert "collisions.restitution" in _error(result)
    assert not out.exists()


def test_missing_config_file_exits_2(tmp_path):
    result = simulate("-o", tmp_path / "x.h5", "--config", tmp_path / "nope.toml", "--quiet")
    assert result.exit_code == 2 and "--config" in _error(result)


def test_bad_thread_count_exits_2(tmp_path):
    result = simulate("-o", tmp_path / "x.h5", *BOX, "--threads", "0")
    assert result.exit_code == 2 and "--threads" in _error(result)


def test_existing_output_is_refused_and_untouched(tmp_path):
    out = tmp_path / "run.h5"
    out.write_bytes(b"precious bytes")
    result = simulate("-o", out, *BOX)
    assert result.exit_code == 2
    assert str(out) in _error(result) and "--overwrite" in _error(result)
    assert out.read_bytes() == b"precious bytes"


def test_overwrite_replaces_an_existing_output(tmp_path, box_run):
    from hopperhet.io.h5md import is_h5md

    out = tmp_path / "run.h5"
    out.write_bytes(b"old bytes")
    result = simulate("-o", out, *BOX, "--overwrite")
    assert result.exit_code == 0, _error(result)
    assert is_h5md(out)
    with h5py.File(out, "r") as a, h5py.File(box_run[0], "r") as b:  # same seed, same frames
        assert np.array_equal(a["particles/disks/position/value"][()], b["particles/disks/position/value"][()])


def test_resume_of_a_finished_run_exits_2_and_leaves_it(box_run):
    out, _ = box_run
    before = out.read_bytes()
    result = simulate("-o", out, "--resume", "--quiet")
    assert result.exit_code == 2 and "--resume" in _error(result)
    assert out.read_bytes() == before


def test_resume_of_a_missing_file_exits_2(tmp_path):
    result = simulate("-o", tmp_path / "none.h5", "--resume", "--quiet")
    assert result.exit_code == 2 and "does not exist" in _error(result)


def test_extend_to_a_shorter_time_exits_2(box_run):
    out, _ = box_run
    before = out.read_bytes()
    result = simulate("-o", out, "--extend", "0.5", "--quiet")
    assert result.exit_code == 2 and "--extend" in _error(result)
    assert out.read_bytes() == before


def test_resume_with_new_settings_is_refused(box_run):
    out, _ = box_run
    result = simulate("-o", out, "--resume", "--set", "collisions.mu=0.9")
    assert result.exit_code == 2 and "--resume" in _error(result)


def test_analyze_warns_on_an_unfinished_run_and_can_refuse_it(box_run, tmp_path):
    """A run stopped before its total time (here: a finished one whose stored total time is
    doubled, so its last checkpoint is half way) is analysed with a warning saying how far it
    got; --finished-only refuses it, writing nothing."""
    import shutil

    from hopperhet.config import SimulationConfig

    out, result = box_run
    assert result.exit_code == 0, _error(result)
    half = tmp_path / "half.h5"
    shutil.copyfile(out, half)
    with h5py.File(half, "r+") as f:
        cfg = SimulationConfig.from_toml(f["parameters"].attrs["config_toml"])
        f["parameters"].attrs["config_toml"] = cfg.with_overrides([f"run.total_time={2 * cfg.run.total_time!r}"]).to_toml()
    warned = CliRunner().invoke(app, ["analyze", str(half), "-o", str(tmp_path / "a.h5")])
    line = [ln for ln in warned.output.splitlines() if "unfinished run" in ln]
    assert len(line) == 1 and line[0].startswith("Warning:") and f"of run.total_time = {2 * cfg.run.total_time:g}" in line[0]
    assert f"its last checkpoint at t = {cfg.run.total_time:g}" in line[0] and "--resume" in line[0]
    refused = CliRunner().invoke(app, ["analyze", str(half), "-o", str(tmp_path / "b.h5"), "--finished-only"])
    assert refused.exit_code == 1 and "unfinished run" in refused.output and "--finished-only" in refused.output
    assert not (tmp_path / "b.h5").exists()
    finished = CliRunner().invoke(app, ["analyze", str(out), "-o", str(tmp_path / "c.h5"), "--finished-only"])
    assert "unfinished" not in finished.output  # the finished run passes the check


def test_progress_is_plain_lines_off_a_terminal_and_nothing_when_quiet(tmp_path):
    """CliRunner's stderr is no terminal: a line about compiling, then progress lines (every
    5% of the run at most, the last at its end), each with time, rate and time left."""
    import re

    loud = simulate("-o", tmp_path / "loud.h5", *[a for a in BOX if a != "--quiet"])
    assert loud.exit_code == 0, _error(loud)
    text = loud.output
    assert "compiling the kernels" in text and "later runs load them from" in text
    lines = re.findall(r"^t = ([0-9.]+) / ([0-9.]+) \(\d+%\), [0-9.]+ M events/s, \S+ left$", text, re.M)
    assert len(lines) >= 2 and float(lines[-1][0]) == float(lines[-1][1])  # the last one at the end
    done = [float(t) for t, _ in lines]
    assert done == sorted(done) and len(done) <= 21  # at most one per 5% of the run (and the end)
    quiet = simulate("-o", tmp_path / "quiet.h5", *BOX)  # BOX has --quiet
    assert quiet.exit_code == 0 and "compiling the kernels" not in quiet.output
    assert not re.search(r"^t = ", quiet.output, re.M)


@pytest.mark.parametrize("kind, code, headline, tail", [
    ("engine", 1, "Error: ", "The run file holds every snapshot before the fault."),
    ("clog", 3, "Clogged: ", "The run file holds every snapshot up to the clog."),
])
def test_a_stopped_run_is_one_error_family_with_its_exit_code(tmp_path, monkeypatch, kind, code, headline, tail):
    """The engine's fault and a clogged hopper are both SimulationError: the CLI prints the
    error's report and exits with its code, whichever layer raised it."""
    import hopperhet.simulation as simulation
    from hopperhet.engine.engine import EngineError
    from hopperhet.errors import SimulationError

    def stop(*args, **kwargs):
        if kind == "engine":
            raise EngineError(7, "engine stopped at t = 0.5: planted", {3: {"pos": [0.0, 0.0]}})
        raise simulation.ClogError("the hopper clogged: planted")

    monkeypatch.setattr(simulation, "run_simulation", stop)
    result = simulate("-o", tmp_path / "stop.h5", *BOX)
    assert result.exit_code == code, (result.exit_code, _error(result))
    text = _error(result)
    assert headline + ("engine stopped" if kind == "engine" else "the hopper clogged") in text and tail in text
    if kind == "engine":
        assert "Disks involved: {3:" in text
    assert issubclass(EngineError, SimulationError) and issubclass(simulation.ClogError, SimulationError)
