"""paper_figures/run_chain.py --short, end to end: sweep -> analyze -> figures -> report.

The chain runs the installed ``hopperhet`` console script in child processes (one Taichi
thread each), from a folder outside the work tree so that the repository's ``cli/`` folder
cannot shadow the installed ``hopperhet.cli`` (as in test_reproducibility.py).  About a
minute on two idle cores: four 200-disk runs of 30 time units, their analyses, every
figure and the report.
"""
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
CHAIN_TIMEOUT_S = 900  # a safety net: the chain takes about a minute, a few on a busy machine
STEMS = ("D6_seed1", "D6_seed2", "D12_seed1", "D12_seed2")


ENV = dict(os.environ, HOPPERHET_THREADS="1", HDF5_USE_FILE_LOCKING="FALSE")


@pytest.fixture(scope="module")
def short_chain(tmp_path_factory):
    """The short chain run once: (its work folder, the finished process)."""
    work = tmp_path_factory.mktemp("chain") / "chain"
    done = subprocess.run([sys.executable, str(REPO / "paper_figures" / "run_chain.py"), "--short", "--workdir",
                           str(work)], env=ENV, cwd=tempfile.gettempdir(), capture_output=True, text=True,
                          timeout=CHAIN_TIMEOUT_S)
    return work, done


def test_short_chain_makes_runs_results_figures_and_report(short_chain):
    work, done = short_chain
    assert done.returncode == 0, (done.stdout[-3000:], done.stderr[-3000:])
    for stem in STEMS:
        for folder in ("runs", "results", "results_paper"):
            path = work / folder / f"{stem}.h5"
            assert path.is_file() and path.stat().st_size > 0, path
    for stem in ("fig1", "fig1_colour", "fig2", "fig3", "fig4", "fig5", "scaling"):
        for suffix in (".png", ".pdf", ".data.npz", ".caption.txt"):
            assert (work / "figures" / f"{stem}{suffix}").is_file(), f"{stem}{suffix}"
    text = (work / "REPORT.md").read_text()
    head = text.split("## Runs", 1)[0]
    assert "SMOKE TEST" in head and "mean nothing physically" in head
    assert "called by `python paper_figures/run_chain.py --short --workdir" in head
    assert "**Scale: NOT the paper's.**" in head and "- N = 200 (paper: 1000)" in head
    assert "- total time = 30 (paper: 1000)" in head and "- seeds: 1, 2" in head
    assert "SHA-256: matches" in head  # the run files found and checked
    assert "| # | quantity | v_f | paper [ref] | hopperhet | criterion | verdict |" in text
    assert "[png](figures/fig4.png)" in text and "missing" not in text.split("## Figures", 1)[1]
    assert "report.py " in done.stdout.splitlines()[-2]  # the last step (its output: the report's path)


def test_run_length_benchmark_on_the_chains_runs(short_chain, tmp_path):
    """benchmarks/bench_length_paper.py (made for the paper chain's runs) on the short chain's runs."""
    import json

    work, done = short_chain
    assert done.returncode == 0
    out = tmp_path / "length.json"
    runs = [str(work / "runs" / f"{stem}.h5") for stem in STEMS]
    bench = subprocess.run([sys.executable, "-m", "benchmarks.bench_length_paper", *runs,
                            "--lengths", "10,20", "--output", str(out)], env=ENV, cwd=str(REPO),
                           capture_output=True, text=True, timeout=CHAIN_TIMEOUT_S)
    assert bench.returncode == 0, bench.stderr[-3000:]
    record = json.loads(out.read_text())
    assert out.with_suffix(".png").is_file()
    groups = {round(g["opening"]): g for g in record["groups"]}
    assert sorted(groups) == [6, 12]  # one group per opening, its two seeds
    for g in groups.values():
        assert sorted(f["seed"] for f in g["files"]) == [1, 2]
        rows = g["study"]["rows"]
        assert [r["length"] for r in rows] == [10.0, 20.0] and all(r["n_runs"] == 2 for r in rows)
        assert g["study"]["per_run"][0]["frames"] == 201  # T = 10 at dt_snap = 0.05
    # a length beyond the record is refused with the file named
    bad = subprocess.run([sys.executable, "-m", "benchmarks.bench_length_paper", runs[0],
                          "--lengths", "40", "--output", str(tmp_path / "bad.json")], env=ENV,
                         cwd=str(REPO), capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "longer than" in bad.stderr and "D6_seed1.h5" in bad.stderr


def _load_chain():
    import importlib.util

    spec = importlib.util.spec_from_file_location("run_chain", REPO / "paper_figures" / "run_chain.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["run_chain"] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_paper_plan_is_one_sweep_then_an_analysis_per_run(tmp_path):
    chain = _load_chain()
    steps = chain.plan("paper", tmp_path, hopperhet=["hh"])
    sweep = steps[0]
    assert sweep.stage == "sweep" and sweep.output is None
    argv = list(sweep.argv)
    assert argv[:4] == ["hh", "sweep", "-o", str(tmp_path / "runs")]
    assert argv[argv.index("--vf") + 1] == "0.45,1.13,2.05" and argv[argv.index("--seeds") + 1] == "1,2,3"
    for s in ("particles.n=1000", "run.total_time=1000", "run.discard_time=500"):
        assert s in argv
    analyses = [s for s in steps if s.stage == "analyze"]
    names = [s.output.name for s in analyses]
    assert names == [f"vf{v}_seed{k}.h5" for v in ("0.45", "1.13", "2.05") for k in (1, 2, 3) for _ in range(2)]
    assert all(s.source == tmp_path / "runs" / s.output.name for s in analyses)
    # each run twice: the defaults into results/, the paper's estimator into results_paper/
    assert [s.output.parent.name for s in analyses] == ["results", "results_paper"] * 9
    assert all(list(s.argv[-4:]) == ["--follow", "paper", "--box", "clip"] for s in analyses[1::2])
    assert not any("--follow" in s.argv for s in analyses[0::2])
    report = list(steps[-1].argv)
    cut = report.index("--paper-estimator")
    assert report[cut + 1:cut + 10] == [str(tmp_path / "results_paper" / n) for n in names[1::2]]
    assert [s.stage for s in steps[-2:]] == ["figures", "report"]


def test_analysis_is_redone_when_its_run_is_newer(tmp_path):
    chain = _load_chain()
    step = [s for s in chain.plan("short", tmp_path, hopperhet=["hh"]) if s.stage == "analyze"][0]
    assert not step.up_to_date()  # nothing there
    step.source.parent.mkdir(parents=True)
    step.output.parent.mkdir(parents=True)
    step.source.write_bytes(b"run")
    step.output.write_bytes(b"results")
    os.utime(step.source, (1000.0, 1000.0))
    os.utime(step.output, (2000.0, 2000.0))
    assert step.up_to_date()
    os.utime(step.source, (3000.0, 3000.0))  # the sweep resumed or remade the run
    assert not step.up_to_date()
    # the sweep step is never skipped: it skips finished runs itself
    assert not chain.plan("short", tmp_path, hopperhet=["hh"])[0].up_to_date()


def test_size_scan_record_and_figure_from_the_chains_results(short_chain, tmp_path):
    """paper_figures/size_scan.py on the short chain's results: one row per run with its scene,
    region and the estimator's bounds, and the figure's four files."""
    import json

    work, done = short_chain
    assert done.returncode == 0
    results = sorted(str(p) for p in (work / "results").glob("*.h5"))
    out = tmp_path / "size.json"
    run = subprocess.run([sys.executable, str(REPO / "paper_figures" / "size_scan.py"), *results, "-o", str(out),
                          "--figure", str(tmp_path / "fig" / "size_scan")], env=ENV, cwd=tempfile.gettempdir(),
                         capture_output=True, text=True, timeout=CHAIN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr[-3000:]
    rows = json.loads(out.read_text())["runs"]
    assert sorted(round(r["opening"]) for r in rows) == [6, 6, 12, 12] and {r["n"] for r in rows} == {200}
    for r in rows:
        x0, x1, y0, y1 = r["region"]
        assert r["region_width"] == x1 - x0 > 0 and r["region_height"] == y1 - y0 > 0
        assert r["r_c_valid"] in (True, False) and set(r["at_r"]) == {"0.45", "1"}
        if not r["r_c_valid"]:
            assert r["r_c_bound"] in ("lower", "upper", "none")
        if r["r_c_bound"] == "lower":  # the bound sits at the last valid r
            assert abs(r["r_c"] - r["r_valid_max"]) < 1e-9
    for suffix in (".png", ".pdf", ".data.npz", ".caption.txt"):
        assert (tmp_path / "fig" / f"size_scan{suffix}").is_file()
    # --with: the earlier record's runs are kept, and a run measured again replaces its row
    earlier = json.loads(out.read_text())
    earlier["runs"].append(dict(rows[0], run="/gone/run.h5", results="/gone/results.h5", opening=99.0))
    (tmp_path / "earlier.json").write_text(json.dumps(earlier))
    grown = tmp_path / "grown.json"
    run = subprocess.run([sys.executable, str(REPO / "paper_figures" / "size_scan.py"), results[0], "-o", str(grown),
                          "--with", str(tmp_path / "earlier.json")], env=ENV, cwd=tempfile.gettempdir(),
                         capture_output=True, text=True, timeout=CHAIN_TIMEOUT_S)
    assert run.returncode == 0, run.stderr[-3000:]
    grown_rows = json.loads(grown.read_text())["runs"]
    assert len(grown_rows) == len(rows) + 1 and [r["run"] for r in grown_rows].count(rows[0]["run"]) == 1
    assert grown_rows[-1] == rows[0] and any(r["opening"] == 99.0 for r in grown_rows)


def test_the_chains_results_hold_chi4_and_the_collision_correlation(short_chain):
    """Simulated runs carry per-disk collision counts, so their analysis reports the coarse-grained
    cross-correlation of the collision rate with tau_R^c (a correlation in [-1, 1], with its
    null's samples) beside chi_4 at each probe length."""
    from hopperhet.analysis import load_results

    work, done = short_chain
    assert done.returncode == 0
    for path in sorted((work / "results").glob("*.h5")):
        res = load_results(path)
        c = res.collisions
        assert c is not None and c["window"] > 0 and 0.0 <= c["censored_fraction"] < 1.0
        finite = np.isfinite(c["C"])
        assert finite.any() and np.all(np.abs(c["C"][finite]) <= 1.0 + 1e-12)
        assert c["null_samples"].shape == (res.settings["null_samples"], len(c["l"]))
        share = np.asarray(c["on_chain_share"])
        assert share.shape == (len(c["chain_quantile"]), len(c["groups"].split(",")))
        ok = np.isfinite(share)
        assert ok.any() and np.all((share[ok] >= 0) & (share[ok] <= 1))
        assert res.chi4 is not None and res.chi4["Q"].shape[0] == len(res.chi4["a"])
