"""``hopperhet analyze`` through typer's CliRunner."""
import json

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from hopperhet.analysis import load_results
from hopperhet.analysis.synthetic import planted_domains, write_h5md
from hopperhet.cli.app import app

runner = CliRunner()


def invoke(*args):
    """Run ``hopperhet analyze ARGS``.  While ``analyze`` is the only registered command,
    typer runs it as the root command, without the sub-command name."""
    single = len(app.registered_commands) == 1 and app.registered_callback is None and not app.registered_groups
    return runner.invoke(app, ([] if single else ["analyze"]) + [str(a) for a in args])


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("runs") / "run.h5"
    write_h5md(planted_domains(side=10, domain=5, n_frames=60, seed=2), path)
    return path


def test_analyze_writes_results_and_prints_the_summary(run_file, tmp_path):
    out = tmp_path / "res.h5"
    result = invoke(run_file, "-o", out, "--r-grid", "0.05:0.4:0.05", "--stride", "5", "--threads", "2")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout[result.stdout.index("{"):])
    assert (tmp_path / "res.summary.json").exists()
    assert json.loads((tmp_path / "res.summary.json").read_text()) == summary
    res = load_results(out)
    assert res.r.size == 8 and res.region == (0.0, 10.0, 0.0, 10.0)
    assert summary["r_c"] == pytest.approx(res.r_c)
    assert summary["n_t0"] == res.n_t0 == 12
    assert len(summary["input_sha256"]) == 64
    with h5py.File(out) as f:
        assert f.attrs["input_path"] == str(run_file)


def test_existing_output_is_refused_and_untouched(run_file, tmp_path):
    out = tmp_path / "res.h5"
    out.write_bytes(b"precious")
    result = invoke(run_file, "-o", out)
    assert result.exit_code == 2
    assert "--overwrite" in result.output
    assert out.read_bytes() == b"precious"
    result = invoke(run_file, "-o", out, "--overwrite", "--r-grid", "0.1:0.3:0.1", "--stride", "10")
    assert result.exit_code == 0, result.output
    assert load_results(out).r.size == 3


@pytest.mark.parametrize("args,option", [
    (["--r-grid", "0.5:0.1:0.05"], "--r-grid"),
    (["--r-grid", "0:1:0.1"], "--r-grid"),
    (["--r-grid", "a:b"], "--r-grid"),
    (["--l-grid", "0.5:5:0.5"], "--l-grid"),
    (["--region", "1,0,0,1"], "--region"),
    (["--region", "1,2,3"], "--region"),
    (["--region", "100,101,100,101"], "--region"),  # no disk in it
    (["--stride", "0"], "--stride"),
    (["--stride", "100000"], "--stride"),  # longer than the record
    (["--threads", "0"], "--threads"),
    (["--c-max", "1.5"], "--c-max"),
    (["--box", "round"], "--box"),
    (["--follow", "sideways"], "--follow"),
    (["--region-source", "guess"], "--region-source"),
    (["--null-samples", "-1"], "--null-samples"),
    (["--null-origin-stride", "0"], "--null-origin-stride"),
    (["--static-cell", "0"], "--static-cell"),
    (["--chi4-a", "0.4,-1"], "--chi4-a"),
    (["--chi4-a", "big"], "--chi4-a"),
    (["--collision-window", "0"], "--collision-window"),
])
def test_bad_options_exit_2_and_name_the_option(run_file, tmp_path, args, option):
    out = tmp_path / "bad.h5"
    result = invoke(run_file, "-o", out, *args)
    assert result.exit_code == 2, result.output
    assert option in result.output
    assert not out.exists()


def test_unreadable_input_exits_1(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not hdf5")
    result = invoke(bad, "-o", tmp_path / "out.h5")
    assert result.exit_code == 1
    assert "not an HDF5 file" in result.output


def test_help_lists_the_options():
    result = invoke("--help")
    assert result.exit_code == 0
    for option in ("--r-grid", "--l-grid", "--region", "--stride", "--threads", "--overwrite"):
        assert option in result.output


def test_imports_stay_light(tmp_path):
    import subprocess
    import sys

    code = ("import sys, hopperhet.cli.analyze; heavy = [m for m in ('taichi', 'numpy', 'h5py') if m in sys.modules];"
            "import hopperhet.analysis; heavy += [m for m in ('taichi',) if m in sys.modules]; print(heavy)")
    # run outside the work tree, so the installed package is imported, not the source folder
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=tmp_path)
    assert out.stdout.strip() == "[]"


def test_a_failed_condition_is_one_warning_line_and_the_summary_says_why(run_file, tmp_path):
    """A 10 x 10 lattice with 5 x 5 domains over 60 frames: no r_c can be measured, and the
    region (the record's, no funnel or free surface) fails the margin checks."""
    out = tmp_path / "res.h5"
    result = invoke(run_file, "-o", out, "--r-grid", "0.05:0.4:0.05", "--stride", "5", "--subtract-static")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout[result.stdout.index("{"):])
    warnings = [line for line in result.stderr.splitlines() if line.startswith("Warning:")]
    assert any("region checks" in w for w in warnings)
    if not summary["r_c_valid"]:
        assert any(w.startswith("Warning: r_c is not measured: ") and summary["r_c_reason"] in w for w in warnings)
    assert summary["region_checks_passed"] is False
    assert set(summary["static_removed"]) >= {"r_c", "xi_star", "r_c_valid", "xi_excess_star"}
    assert len(warnings) == len(load_results(out).warnings)


def test_progress_off_a_terminal_is_a_line_per_stage_and_nothing_when_quiet(run_file, tmp_path):
    import re

    loud = invoke(run_file, "-o", tmp_path / "a.h5", "--r-grid", "0.05:0.4:0.05", "--stride", "5")
    assert loud.exit_code == 0, loud.output
    stages = re.findall(r"^analysis: (\w+) \((\d+)% done, \d+ s\)$", loud.output, re.M)
    names = [s for s, _ in stages]
    assert {"relaxation", "coarse", "msd"} <= set(names) and len(names) == len(set(names))  # one line each here
    assert [int(p) for _, p in stages] == sorted(int(p) for _, p in stages)
    quiet = invoke(run_file, "-o", tmp_path / "b.h5", "--r-grid", "0.05:0.4:0.05", "--stride", "5", "--quiet")
    assert quiet.exit_code == 0 and "analysis:" not in quiet.output
