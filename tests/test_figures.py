"""The figures (hopperhet.figures), ``hopperhet figures`` and the paper_figures/ scripts, on
small synthetic results (channel_flow / planted_domains + run_analysis)."""
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

import hopperhet
from hopperhet.analysis import AnalysisSettings, run_analysis, save_results
from hopperhet.analysis.synthetic import channel_flow, planted_domains, write_h5md
from hopperhet.analysis.trajectory import file_sha256
from hopperhet.cli.app import app
from hopperhet.figures import (FIGURE_SUFFIXES, FIGURES, OUTPUT_STEMS, group_by_vf, make_figures, make_movie,
                               planned_outputs)
from hopperhet.figures.common import mean_sem
from hopperhet.figures.distributions import rebin_density

REPO = Path(__file__).resolve().parents[1]
SETTINGS = AnalysisSettings(r_grid=(0.1, 1.0, 0.1), stride=20, msd_points_per_decade=8)
runner = CliRunner()


def _flow(v_f, seed):
    return channel_flow(n_disks=250, n_frames=300, width=12, height=30, v_f=v_f, dt=0.1, domain=3,
                        step_slow=0.02, step_fast=0.1, seed=seed, collision_rate=50.0)


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    """A run file (synthetic H5MD plus a /parameters config_toml as the simulator writes) and its result."""
    path = tmp_path_factory.mktemp("run") / "run.h5"
    traj = _flow(0.45, 0)
    write_h5md(traj, path)
    with h5py.File(path, "a") as f:
        f["parameters"].attrs["config_toml"] = ('scene = "hopper"\n[particles]\nn = 250\n[hopper]\nopening = 6.5\n'
                                                '[run]\ntotal_time = 30.0\ndiscard_time = 0.0\ndt_snap = 0.1\n'
                                                'seed = 7\n')
    res = run_analysis(traj.replace(source=str(path)), SETTINGS, threads=2, input_sha256=file_sha256(path))
    return path, res


@pytest.fixture(scope="module")
def results(run_file):
    """Three flow velocities: 0.45 (two seeds, one of them the run file's), 1.13 and 2.05."""
    return [run_file[1]] + [run_analysis(_flow(v, s), SETTINGS, threads=2) for v, s in ((0.45, 1), (1.13, 0),
                                                                                       (2.05, 0))]


@pytest.fixture(scope="module")
def result_files(results, tmp_path_factory):
    folder = tmp_path_factory.mktemp("results")
    paths = []
    for k, res in enumerate(results):
        paths.append(folder / f"res{k}.h5")
        save_results(res, paths[-1])
    return paths


def assert_figure_files(outdir, stem):
    png, pdf, npz, txt = (Path(outdir) / f"{stem}{s}" for s in FIGURE_SUFFIXES)
    for p in (png, pdf, npz, txt):
        assert p.exists() and p.stat().st_size > 0, p
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert pdf.read_bytes()[:5] == b"%PDF-"
    with np.load(npz) as data:
        assert len(data.files) > 0
    text = txt.read_text()
    assert f"hopperhet {hopperhet.__version__}" in text
    return text


# ----------------------------------------------------------------------------- helpers
def test_runs_are_grouped_by_vf_within_ten_percent(results):
    base = results[0]
    vs = [1.0, 1.05, 0.45, 1.2, math.nan, 0.46]
    fake = [dataclasses.replace(base, v_f_mean=v) for v in vs]
    groups = group_by_vf(fake)
    assert [g.n_runs for g in groups] == [2, 2, 1, 1]
    assert groups[0].v_f == pytest.approx(0.455) and groups[1].v_f == pytest.approx(1.025)
    assert math.isnan(groups[-1].v_f)
    assert [g.n_runs for g in group_by_vf(results)] == [2, 1, 1]


def test_mean_sem_ignores_missing_points():
    mean, sem, n = mean_sem([np.array([1.0, 2.0, np.nan]), np.array([3.0, np.nan, np.nan])])
    assert mean[:2] == pytest.approx([2.0, 2.0]) and math.isnan(mean[2])
    assert sem[0] == pytest.approx(np.std([1, 3], ddof=1) / math.sqrt(2))
    assert math.isnan(sem[1]) and list(n) == [2, 1, 0]


def test_rebin_density_keeps_the_distribution():
    edges = np.linspace(-1, 3, 9)
    density = np.random.default_rng(0).random((2, 8))
    density /= (density * np.diff(edges)).sum(axis=-1, keepdims=True)
    assert rebin_density(edges, density, edges) == pytest.approx(density)
    wide = np.linspace(-2, 4, 31)
    out = rebin_density(edges, density, wide)
    assert (out * np.diff(wide)).sum(axis=-1) == pytest.approx([1.0, 1.0])
    assert np.isnan(rebin_density(edges, np.full(8, np.nan), wide)).all()


# ----------------------------------------------------------------------------- figures
#: Clipped or unreadably small text in any figure fails the figure tests.
LAYOUT_IS_AN_ERROR = pytest.mark.filterwarnings("error::hopperhet.figures.common.FigureLayoutWarning")


@LAYOUT_IS_AN_ERROR
@pytest.mark.parametrize("name", list(FIGURES))
def test_each_figure_writes_png_pdf_data_and_caption(name, results, tmp_path):
    paths = FIGURES[name](results, tmp_path)
    assert sorted(paths) == sorted(planned_outputs([name], tmp_path))
    for stem in OUTPUT_STEMS[name]:
        text = assert_figure_files(tmp_path, stem)
        if name != "fig3":  # fig3 draws the middle v_f only; the run file is one of the slowest
            assert "seed 7" in text and "total time 30" in text  # read from the run file's config_toml
        assert ("3 v_f groups" if name in ("fig4", "fig5", "scaling", "chi4", "chains") else "1 v_f group") in text


@LAYOUT_IS_AN_ERROR
def test_a_single_run_still_makes_every_figure_and_says_what_is_missing(results, tmp_path, capsys):
    seen = []
    written = make_figures(results[2:3], tmp_path, progress=lambda n, f: seen.append((n, f)))
    assert list(written) == list(FIGURES) and seen[-1] == (list(FIGURES)[-1], 1.0)
    for name in FIGURES:
        for stem in OUTPUT_STEMS[name]:
            assert_figure_files(tmp_path, stem)
    fig4 = (tmp_path / "fig4.caption.txt").read_text()
    valid = int(results[2].r_c_valid)
    assert f"only {valid} v_f with a valid r_c" in fig4
    assert valid or "r_c not measured" in fig4  # and why, run by run
    assert "one v_f only" in (tmp_path / "fig5.caption.txt").read_text()
    with np.load(tmp_path / "fig5.data.npz") as fig5:  # no panel (c) repeating (b)'s flow velocity
        assert "b_all" in fig5.files and not any(k.startswith("c_") for k in fig5.files)
    assert "cannot be read" in (tmp_path / "scaling.caption.txt").read_text()
    assert capsys.readouterr().out == ""  # the library never prints
    with pytest.raises(FileExistsError):
        make_figures(results[2:3], tmp_path, only=["fig4"])


def test_layout_check_finds_clipped_and_tiny_text():
    from hopperhet.figures.common import MIN_PRINTED_POINTS, PRINT_WIDTH, layout_problems, new_figure

    fig = new_figure((PRINT_WIDTH, 3.0))
    ax = fig.add_subplot()
    ax.set_xlabel("x / $d_s$")
    assert layout_problems(fig) == []
    ax.text(1.05, 0.5, "beyond the right edge", transform=fig.transFigure)
    ax.set_title("tiny", fontsize=MIN_PRINTED_POINTS - 0.5)
    problems = layout_problems(fig)
    assert len(problems) == 2
    assert "beyond the right edge" in problems[0] and "outside the canvas" in problems[0]
    assert "'tiny'" in problems[1] and "pt when printed" in problems[1]
    # a figure twice the print width is shrunk: its 10 pt text prints at 5 pt
    wide = new_figure((2 * PRINT_WIDTH, 3.0))
    wide.add_subplot().set_xlabel("x", fontsize=10)
    assert any("'x' is 5.0 pt" in p for p in layout_problems(wide))


def test_a_run_without_flow_or_peak_is_drawn_anyway(tmp_path):
    res = run_analysis(planted_domains(side=8, domain=4, n_frames=60, seed=1),
                       AnalysisSettings(r_grid=(0.05, 0.3, 0.05), stride=10), threads=2)
    res = dataclasses.replace(res, v_f_mean=math.nan, r_c=math.nan, r_c_grid=math.nan)
    make_figures([res], tmp_path, only=["fig1", "fig3", "fig5"])
    assert "r_c is unknown" in (tmp_path / "fig1.caption.txt").read_text()
    assert "v_f unknown" in assert_figure_files(tmp_path, "fig5")


def test_movie_is_a_gif_of_the_run(run_file, tmp_path):
    path, res = run_file
    gif, npz, txt = make_movie(path, res, tmp_path, n_frames=4)
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    with np.load(npz) as data:
        assert data["frames"].size == 4 and data["in_map"].sum() == len(res.map_positions)
    assert hopperhet.__version__ in txt.read_text()


# ----------------------------------------------------------------------------- CLI
def invoke(*args):
    return runner.invoke(app, ["figures"] + [str(a) for a in args])


def test_cli_makes_figures_from_results_files(result_files, tmp_path):
    out = tmp_path / "figs"
    r = invoke(*result_files, "-o", out, "--only", "fig3,fig4")
    assert r.exit_code == 0, r.output
    for stem in ("fig3", "fig4"):
        assert_figure_files(out, stem)
        assert str(out / f"{stem}.png") in r.stdout
    assert not (out / "fig1.png").exists()
    assert "[ 50%] fig3 done (" in r.stderr and "[100%] fig4 done (" in r.stderr
    quiet = invoke(*result_files, "-o", out, "--only", "fig3", "--overwrite", "--quiet")
    assert quiet.exit_code == 0 and quiet.stderr == "" and str(out / "fig3.png") in quiet.stdout


def test_cli_refuses_existing_figures_unless_overwrite_and_keeps_other_files(result_files, tmp_path):
    out = tmp_path / "figs"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "fig4.png").write_bytes(b"precious")
    r = invoke(result_files[0], "-o", out, "--only", "fig4")
    assert r.exit_code == 2 and "--overwrite" in r.output
    assert (out / "fig4.png").read_bytes() == b"precious" and not (out / "fig4.pdf").exists()
    r = invoke(result_files[0], "-o", out, "--only", "fig4", "--overwrite")
    assert r.exit_code == 0, r.output
    assert_figure_files(out, "fig4")
    assert (out / "notes.txt").read_text() == "mine"
    assert "v_f with a valid r_c" in (out / "fig4.caption.txt").read_text()


def test_cli_bad_inputs(result_files, run_file, tmp_path):
    r = invoke(result_files[0], "-o", tmp_path, "--only", "fig9")
    assert r.exit_code == 2 and "--only" in r.output
    r = invoke(result_files[0], "-o", tmp_path, "--only", "movie")
    assert r.exit_code == 2 and "--movie" in r.output
    r = invoke(run_file[0], "-o", tmp_path / "x", "--only", "fig4")  # a run file, not a results file
    assert r.exit_code == 1 and "not a hopperhet analysis results file (a run file" in r.output
    r = invoke(*result_files, "-o", tmp_path / "y", "--movie", run_file[0])  # which results is the movie's?
    assert r.exit_code == 2 and "--movie-results" in r.output


def test_cli_movie_only_and_wrong_run(result_files, run_file, tmp_path):
    r = invoke(result_files[0], "-o", tmp_path, "--only", "movie", "--movie", run_file[0], "--movie-frames", "3")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "movie.gif").exists() and not (tmp_path / "fig1.png").exists()
    other = tmp_path / "other.h5"
    write_h5md(_flow(0.45, 3), other)
    r = invoke(result_files[0], "-o", tmp_path / "z", "--only", "movie", "--movie", other, "--movie-frames", "3")
    assert r.exit_code == 1 and "not the run" in r.output


# ----------------------------------------------------------------------------- scripts
def test_paper_figure_script_and_chain_dry_run(result_files, tmp_path):
    out = tmp_path / "figs"
    done = subprocess.run([sys.executable, str(REPO / "paper_figures" / "fig4_xi.py"), *map(str, result_files),
                           "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert_figure_files(out, "fig4")
    done = subprocess.run([sys.executable, str(REPO / "paper_figures" / "run_chain.py"), "--short", "--dry-run",
                           "--workdir", str(tmp_path / "chain")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 1 + 2 * 4 + 2 and not (tmp_path / "chain").exists()  # each run analysed both ways
    assert " sweep -o " in lines[0] and " --openings 6,12 --seeds 1,2 " in lines[0]
    assert "--set particles.n=200 --set run.total_time=30 --set run.discard_time=10" in lines[0]
    assert lines[0].split(" -o ")[1].split()[0].endswith("chain/runs")
    assert " analyze " in lines[1] and "runs/D6_seed1.h5 -o " in lines[1] and lines[1].endswith("results/D6_seed1.h5")
    assert lines[2].endswith("results_paper/D6_seed1.h5 --follow paper --box clip")
    assert " figures " in lines[-2] and lines[-2].count("results/D") == 4
    assert "report.py " in lines[-1] and lines[-1].count("results/D") == 4 and "--smoke-test" in lines[-1]
    assert lines[-1].count("results_paper/D") == 4 and "--paper-estimator" in lines[-1]
    paper = subprocess.run([sys.executable, str(REPO / "paper_figures" / "run_chain.py"), "--paper", "--dry-run",
                            "--workdir", str(tmp_path / "paper")], capture_output=True, text=True, timeout=60)
    lines = paper.stdout.splitlines()
    assert paper.returncode == 0 and len(lines) == 1 + 2 * 9 + 2 and "--smoke-test" not in lines[-1]
    assert " sweep " in lines[0] and " --vf 0.45,1.13,2.05 --seeds 1,2,3 " in lines[0]
    assert "run.total_time=1000" in lines[0]
    assert sum(" analyze " in x and "vf1.13_seed" in x for x in lines) == 2 * 3
    # the paper's protocol at given openings: the sweep's file names, no --vf
    chain = [sys.executable, str(REPO / "paper_figures" / "run_chain.py"), "--dry-run", "--workdir", str(tmp_path / "d")]
    at = subprocess.run(chain + ["--paper", "--openings", "5.07,9.033"], capture_output=True, text=True, timeout=60)
    lines = at.stdout.splitlines()
    assert at.returncode == 0 and len(lines) == 1 + 2 * 6 + 2 and "--vf" not in lines[0]
    assert " --openings 5.07,9.033 --seeds 1,2,3 " in lines[0] and "run.total_time=1000" in lines[0]
    assert lines[1].endswith("results/D5.07_seed1.h5") and lines[-2].count("results/D9.033_seed") == 3
    for bad in (["--short", "--openings", "6"], ["--paper", "--openings", "5,-1"], ["--paper", "--openings", "x"]):
        refused = subprocess.run(chain + bad, capture_output=True, text=True, timeout=60)
        assert refused.returncode == 2 and "--openings" in refused.stderr and refused.stdout == ""


def test_fig4_inset_and_legend_avoid_the_curves():
    """A rising xi(r) (as the paper-length runs give) fills the upper right: the inset moves to
    the upper left; a curve that leaves the upper right free keeps the inset there."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hopperhet.figures.correlation import _LEGEND_SPOTS, _points_in, place_inset_and_legend

    r = np.linspace(0.05, 1.5, 30)
    for xi, inset_expected in ((3.0 + 3.0 * r, (0.1, 0.6, 0.33, 0.36)),  # rising: upper right is full
                               (np.full_like(r, 1.0), (0.64, 0.6, 0.33, 0.36))):  # flat and low: the paper's spot
        fig, ax = plt.subplots()
        ax.plot(r, xi)
        if np.ptp(xi) == 0:
            ax.set_ylim(0.0, 10.0)
        box, legend = place_inset_and_legend(ax, r, xi)
        assert box == inset_expected
        assert _points_in(ax, r, xi, box) == 0
        assert _points_in(ax, r, xi, _LEGEND_SPOTS[legend]) == 0
        plt.close(fig)
