"""Bitwise reproducibility of run files: seeds, thread counts, killed-and-resumed runs, extended runs.

"Identical" means every dataset under /particles and /observables (and the history arrays
under /parameters) has the same dtype, shape and bytes; provenance (times, command lines,
thread counts) is allowed to differ.

Taichi fixes its thread count per process, so the 1-versus-2-thread comparison runs the CLI
in two child processes.  A killed run is made by a child process that sends itself SIGKILL
from the library's progress callback once the run is past a checkpoint: a real kill (no
clean-up, no file close) at a reproducible point, with no race against the run finishing.
"""
import os
import signal
import subprocess
import tempfile
import sys
import textwrap

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from hopperhet.cli.app import app

runner = CliRunner()

#: 60 disks in a 10-wide box, 1.5 time units, a frame every 0.1, a checkpoint every time unit
BOX = ['scene="box"', "particles.n=60", "box.width=10", "run.total_time=1.5", "run.discard_time=0.2",
       "run.dt_snap=0.1"]
#: a small hopper (80 disks, W = 8, D = 4) that starts to drain within the run (exits and reflections)
HOPPER = ['scene="hopper"', "particles.n=80", "hopper.width=8", "hopper.opening=4", "run.total_time=3",
          "run.discard_time=0.5", "run.dt_snap=0.1"]
#: a guard against a hung child, not a speed check: a cold compile of the hopper's kernels takes
#: about a minute on an idle machine and took over four in CI beside the other test worker
CHILD_TIMEOUT_S = 600


def _sets(overrides):
    return [a for o in overrides for a in ("--set", o)]


def simulate(*args):
    single = len(app.registered_commands) == 1 and app.registered_callback is None and not app.registered_groups
    result = runner.invoke(app, ([] if single else ["simulate"]) + [str(a) for a in args])
    return result


def _child_env():
    """One thread unless --threads says otherwise (the kernel cache is keyed on the thread count)."""
    return dict(os.environ, HOPPERHET_THREADS="1", HDF5_USE_FILE_LOCKING="FALSE")


#: children run outside the work tree, so 'python -c' imports the installed package, not the source folder
_OUTSIDE = tempfile.gettempdir()


def _cli_command(*args):
    return [sys.executable, "-c", "from hopperhet.cli.app import main; main()", "simulate", *map(str, args)]


def _datasets(path, groups=("particles", "observables", "parameters")) -> dict:
    out = {}
    with h5py.File(path, "r") as f:
        for g in groups:
            def visit(name, obj, g=g):
                if isinstance(obj, h5py.Dataset):
                    out[f"{g}/{name}"] = obj[()]
            f[g].visititems(visit)
    return out


def assert_identical(a_path, b_path, groups=("particles", "observables", "parameters")):
    a, b = _datasets(a_path, groups), _datasets(b_path, groups)
    assert sorted(a) == sorted(b)
    bad = [k for k in a if a[k].dtype != b[k].dtype or a[k].shape != b[k].shape or a[k].tobytes() != b[k].tobytes()]
    assert not bad, f"datasets differ: {bad}"
    assert any(k.endswith("position/value") for k in a)


def _checkpoint(path):
    from hopperhet.io.h5md import TrajectoryFile

    with TrajectoryFile.open_append(path) as f:
        return f.read_checkpoint()


def _assert_same_checkpoint(a_path, b_path):
    (aa, at, an), (ba, bt, bn) = _checkpoint(a_path), _checkpoint(b_path)
    assert an == bn and sorted(aa) == sorted(ba)
    for k in aa:
        assert aa[k].tobytes() == ba[k].tobytes(), k
    for k in at:
        assert at[k] == bt[k] or (at[k] != at[k] and bt[k] != bt[k]), k


def _run(overrides, path, **kw):
    from hopperhet.config import SimulationConfig
    from hopperhet.simulation import run_simulation

    return run_simulation(SimulationConfig().with_overrides(list(overrides)), path, **kw)


# --------------------------------------------------------------------------- seeds
def _same_trajectory_tool():
    """benchmarks/same_trajectory.py (the README's check that the paper runs are unchanged)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "same_trajectory.py"
    spec = importlib.util.spec_from_file_location("same_trajectory", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.main


def test_same_seed_gives_identical_files(tmp_path):
    for name in ("a", "b"):
        result = simulate("-o", tmp_path / f"{name}.h5", *_sets(BOX), "--seed", "7", "--quiet")
        assert result.exit_code == 0, result.output
    assert_identical(tmp_path / "a.h5", tmp_path / "b.h5")
    assert _same_trajectory_tool()([str(tmp_path / "a.h5"), str(tmp_path / "b.h5")]) == 0


def test_different_seeds_give_different_files(tmp_path):
    for name, seed in (("a", 7), ("b", 8)):
        assert simulate("-o", tmp_path / f"{name}.h5", *_sets(BOX), "--seed", seed, "--quiet").exit_code == 0
    assert _same_trajectory_tool()([str(tmp_path / "a.h5"), str(tmp_path / "b.h5")]) == 1
    a, b = _datasets(tmp_path / "a.h5"), _datasets(tmp_path / "b.h5")
    key = "particles/disks/position/value"
    assert a[key].shape == b[key].shape and not np.array_equal(a[key], b[key])
    assert not np.array_equal(a["particles/disks/species"], b["particles/disks/species"])


# --------------------------------------------------------------------------- threads
@pytest.mark.parametrize("overrides", [BOX, pytest.param(HOPPER, marks=pytest.mark.long)], ids=["box", "hopper"])
def test_serial_and_parallel_synchronisation_give_identical_files(tmp_path, monkeypatch, overrides):
    """The synchronisation kernels serialized (the default for small N) or parallel: same file.
    The hopper form (re-insertion, queue, outlet) compiles the hopper's kernels twice, about
    four minutes of a CI run, so it is behind -m long; CI runs the box form."""
    from hopperhet.engine.engine import serial_sync

    n = int(next(o for o in overrides if o.startswith("particles.n=")).split("=")[1])
    for mode in ("serial", "parallel"):
        monkeypatch.setenv("HOPPERHET_SYNC_LOOPS", mode)
        assert serial_sync(n) == (mode == "serial")
        summary = _run(overrides, tmp_path / f"{mode}.h5")
        if 'scene="hopper"' in overrides:
            assert summary.events["exited"] > 0
    assert_identical(tmp_path / "serial.h5", tmp_path / "parallel.h5")
    _assert_same_checkpoint(tmp_path / "serial.h5", tmp_path / "parallel.h5")


def test_bad_sync_loop_mode_is_named(monkeypatch):
    from hopperhet.runtime import sync_loops

    monkeypatch.setenv("HOPPERHET_SYNC_LOOPS", "fast")
    with pytest.raises(ValueError, match="HOPPERHET_SYNC_LOOPS.*auto, serial, parallel"):
        sync_loops()



@pytest.mark.parametrize("sync_loops", ["auto", "parallel"])
def test_one_and_two_threads_give_identical_files(tmp_path, sync_loops):
    """Also with the synchronisation kernels forced parallel (a scene this small serializes them)."""
    env = dict(_child_env(), HOPPERHET_SYNC_LOOPS=sync_loops)
    procs = {n: subprocess.Popen(_cli_command("-o", tmp_path / f"t{n}.h5", *_sets(BOX), "--threads", n, "--quiet"),
                                 env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=_OUTSIDE)
             for n in (1, 2)}
    for n, p in procs.items():
        try:
            out, err = p.communicate(timeout=CHILD_TIMEOUT_S)
        finally:
            if p.poll() is None:
                p.kill()
                p.wait()
        assert p.returncode == 0, err.decode()
    assert_identical(tmp_path / "t1.h5", tmp_path / "t2.h5")
    import json

    threads = []
    for n in (1, 2):
        with h5py.File(tmp_path / f"t{n}.h5", "r") as f:
            raw = f["parameters"].attrs["provenance_json"]
            threads.append(json.loads(raw if isinstance(raw, str) else raw.decode())["threads"])
    assert threads == [1, 2]


# --------------------------------------------------------------------------- resume / extend
KILLER = textwrap.dedent("""
    import os, signal, sys
    from hopperhet.config import SimulationConfig
    from hopperhet.simulation import run_simulation

    out, kill_at, overrides = sys.argv[1], float(sys.argv[2]), sys.argv[3:]

    def progress(p):
        if p.time >= kill_at and p.frames > 0:
            os.kill(os.getpid(), signal.SIGKILL)

    run_simulation(SimulationConfig().with_overrides(overrides), out, progress=progress)
    sys.exit(3)  # not killed: the test is broken
""")


def _killed_run(tmp_path, overrides, path, kill_at):
    script = tmp_path / "killer.py"
    script.write_text(KILLER)
    p = subprocess.run([sys.executable, str(script), str(path), repr(kill_at), *overrides], env=_child_env(), cwd=_OUTSIDE,
                       capture_output=True, timeout=CHILD_TIMEOUT_S)
    assert p.returncode == -signal.SIGKILL, p.stderr.decode()


def _cli_child(*args):
    p = subprocess.run(_cli_command(*args), env=_child_env(), capture_output=True, timeout=CHILD_TIMEOUT_S,
                       cwd=_OUTSIDE)
    assert p.returncode == 0, p.stderr.decode()[-3000:]
    return p


EVERY_SYNC = "run.checkpoint_interval=0"


@pytest.mark.parametrize("overrides, kill_at", [(BOX, 1.25), (BOX + [EVERY_SYNC], 1.25), (HOPPER, 2.35)],
                         ids=["box", "box-checkpoint-every-sync", "hopper"])
def test_killed_run_resumes_to_the_identical_file(tmp_path, overrides, kill_at):
    """Every step runs in a fresh child process: Taichi's kernel cache is keyed partly on what the
    process allocated before, so fresh processes share cached kernels where this one would not
    (a cold compile of the hopper's kernels takes about a minute)."""
    from hopperhet.simulation import is_complete

    _cli_child("-o", tmp_path / "A.h5", *_sets(overrides), "--quiet")
    _killed_run(tmp_path, overrides, tmp_path / "B.h5", kill_at)
    assert not is_complete(tmp_path / "B.h5")
    with h5py.File(tmp_path / "B.h5", "r") as f:  # the killed file opens and holds frames past the checkpoint
        n_killed = len(f["particles/disks/position/time"])
    _, attrs, n_ckpt = _checkpoint(tmp_path / "B.h5")
    assert 0 < n_ckpt <= n_killed and attrs["k"] * 0.1 <= kill_at
    if EVERY_SYNC in overrides:  # the last frame written before the kill is a restart point
        assert n_ckpt == n_killed
    else:
        assert n_ckpt < n_killed  # once per time unit: the kill lands past the checkpoint
    _cli_child("-o", tmp_path / "B.h5", "--resume", "--quiet")
    assert is_complete(tmp_path / "B.h5")
    assert_identical(tmp_path / "A.h5", tmp_path / "B.h5")
    _assert_same_checkpoint(tmp_path / "A.h5", tmp_path / "B.h5")
    with h5py.File(tmp_path / "A.h5", "r") as f:
        counts = f["observables/events/value"][-1]
    from hopperhet.engine import events as ev

    if "hopper" in overrides[0]:
        assert counts[ev.OUTLET] > 0  # the resumed stretch replays outlet random numbers too


def test_extended_run_equals_a_direct_longer_run(tmp_path):
    short = [*BOX, "run.total_time=1.0"]
    long_ = [*BOX, "run.total_time=1.7"]
    assert simulate("-o", tmp_path / "T1.h5", *_sets(short), "--quiet").exit_code == 0
    result = simulate("-o", tmp_path / "T1.h5", "--extend", "1.7", "--quiet")
    assert result.exit_code == 0, result.output
    assert simulate("-o", tmp_path / "T2.h5", *_sets(long_), "--quiet").exit_code == 0
    assert_identical(tmp_path / "T1.h5", tmp_path / "T2.h5")
    _assert_same_checkpoint(tmp_path / "T1.h5", tmp_path / "T2.h5")
    with h5py.File(tmp_path / "T1.h5", "r") as f:
        assert len(f["particles/disks/position/time"]) == 16  # t = 0.2 .. 1.7
