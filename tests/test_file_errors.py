"""A file that cannot be what a command needs gives one line naming the file and the fault,
and a non-zero exit status, never a traceback (issue 14, item 2)."""
import shutil

import pytest
from typer.testing import CliRunner

from hopperhet.analysis import AnalysisSettings, run_analysis, save_results
from hopperhet.analysis.synthetic import planted_domains, write_h5md
from hopperhet.cli.app import app
from hopperhet.io import FileError, open_hdf5


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A trajectory (H5MD, no hopperhet parameters), a results file, a text file, a truncated copy."""
    root = tmp_path_factory.mktemp("files")
    traj = planted_domains(side=8, n_frames=40, seed=3)
    run = root / "traj.h5"
    write_h5md(traj, run)
    results = root / "results.h5"
    save_results(run_analysis(traj, AnalysisSettings(stride=4, r_grid=(0.1, 0.4, 0.1), null_samples=0), threads=1),
                 results)
    text = root / "notes.h5"
    text.write_text("not HDF5 at all\n")
    truncated = root / "truncated.h5"
    data = run.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    folder = root / "a_folder.h5"
    folder.mkdir()
    return {"run": run, "results": results, "text": text, "truncated": truncated, "folder": folder,
            "missing": root / "missing.h5", "root": root}


@pytest.mark.parametrize("kind,message", [("missing", "no such file"), ("text", "not an HDF5 file"),
                                          ("truncated", "truncated HDF5 file"), ("folder", "a directory")])
def test_open_hdf5_says_what_is_wrong_in_one_line(files, kind, message):
    with pytest.raises(FileError) as info:
        open_hdf5(files[kind], what="a test file")
    text = str(info.value)
    assert message in text and str(files[kind]) in text and "\n" not in text


def _one_line_error(result, path, fragment):
    lines = [ln for ln in result.output.splitlines() if ln.strip() and not ln.startswith("[Taichi]")]
    assert result.exit_code == 1, result.output
    assert len(lines) == 1 and lines[0].startswith("Error:"), result.output
    assert str(path) in lines[0] and fragment in lines[0]
    assert "Traceback" not in result.output


@pytest.mark.parametrize("kind,fragment", [("truncated", "truncated HDF5 file"), ("text", "not an HDF5 file"),
                                           ("results", "not an H5MD file"), ("missing", "no such file")])
def test_analyze_refuses_a_bad_input_in_one_line(files, kind, fragment, tmp_path):
    out = tmp_path / "out.h5"
    result = CliRunner().invoke(app, ["analyze", str(files[kind]), "-o", str(out)])
    _one_line_error(result, files[kind], fragment)
    assert not out.exists()


@pytest.mark.parametrize("kind,fragment", [("truncated", "truncated HDF5 file"), ("text", "not an HDF5 file"),
                                           ("results", "not a hopperhet run file (an analysis results file)"),
                                           ("run", "not a hopperhet run file")])
def test_resume_refuses_a_file_that_is_no_run_file_in_one_line(files, kind, fragment, tmp_path):
    target = tmp_path / files[kind].name
    shutil.copy(files[kind], target)
    before = target.read_bytes()
    result = CliRunner().invoke(app, ["simulate", "--resume", "-o", str(target)])
    _one_line_error(result, target, fragment)
    assert target.read_bytes() == before  # nothing already written is lost


@pytest.mark.parametrize("kind,fragment", [("run", "not a hopperhet analysis results file (a run file"),
                                           ("truncated", "truncated HDF5 file"), ("text", "not an HDF5 file")])
def test_figures_refuse_a_file_that_is_no_results_file_in_one_line(files, kind, fragment, tmp_path):
    result = CliRunner().invoke(app, ["figures", str(files[kind]), "-o", str(tmp_path / "figs")])
    _one_line_error(result, files[kind], fragment)


def test_a_file_of_a_newer_format_is_refused_in_one_line(files, tmp_path):
    """A run or results file written by a later hopperhet (a format_version above this one's)
    is refused by every command that reads it, the file untouched; this hopperhet's files say
    their format."""
    import h5py

    from hopperhet.io.results import RESULTS_FORMAT
    from hopperhet.io.runfile import RUN_FORMAT

    with h5py.File(files["results"], "r") as f:
        assert f.attrs["format_version"] == RESULTS_FORMAT
    run, results = tmp_path / "newer_run.h5", tmp_path / "newer_results.h5"
    shutil.copy(files["run"], run)
    shutil.copy(files["results"], results)
    with h5py.File(run, "a") as f:
        f["parameters"].attrs["format_version"] = RUN_FORMAT + 1
    with h5py.File(results, "a") as f:
        f.attrs["format_version"] = RESULTS_FORMAT + 1
    before = run.read_bytes()
    for command, path in ((["analyze", str(run), "-o", str(tmp_path / "out.h5")], run),
                          (["simulate", "--resume", "-o", str(run)], run),
                          (["figures", str(results), "-o", str(tmp_path / "figs")], results)):
        result = CliRunner().invoke(app, command)
        _one_line_error(result, path, f"of format {RUN_FORMAT + 1}, newer than hopperhet")
        assert "upgrade hopperhet" in result.output
    assert run.read_bytes() == before and not (tmp_path / "out.h5").exists()


def test_debug_lets_the_file_error_propagate(files, tmp_path, monkeypatch):
    """hopperhet --debug COMMAND: the error that would be one line is raised with its traceback."""
    from hopperhet.analysis.trajectory import TrajectoryError
    from hopperhet.cli import DEBUG_ENV

    monkeypatch.setenv(DEBUG_ENV, "0")  # restored after the test, whatever --debug sets
    result = CliRunner().invoke(app, ["--debug", "analyze", str(files["truncated"]), "-o", str(tmp_path / "o.h5")])
    assert isinstance(result.exception, TrajectoryError) and "truncated HDF5 file" in str(result.exception)
    result = CliRunner().invoke(app, ["--debug", "figures", str(files["text"]), "-o", str(tmp_path / "figs")])
    assert isinstance(result.exception, FileError) and "not an HDF5 file" in str(result.exception)
    monkeypatch.setenv(DEBUG_ENV, "0")
    plain = CliRunner().invoke(app, ["analyze", str(files["truncated"]), "-o", str(tmp_path / "o.h5")])
    assert plain.exit_code == 1 and not isinstance(plain.exception, TrajectoryError)
