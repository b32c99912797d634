"""paper_figures/report.py: REPORT.md from synthetic results with planted numbers.

One small analysis (planted_domains + run_analysis) is the base; every number the report
compares (r_c, xi*, exponents, MSD curves, <tau_R^c> v_f, v_f) is then planted with
dataclasses.replace, so each row's verdict is known in advance.  Run files are minimal
HDF5 files holding only /parameters config_toml and provenance_json, as the simulator
writes them.
"""
import dataclasses
import importlib.util
import json
import re
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from hopperhet.analysis import AnalysisSettings, run_analysis, save_results
from hopperhet.analysis.synthetic import planted_domains
from hopperhet.analysis.trajectory import file_sha256

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("paper_report", REPO / "paper_figures" / "report.py")
report = importlib.util.module_from_spec(_spec)
sys.modules["paper_report"] = report  # dataclasses look their module up
_spec.loader.exec_module(report)

LAG = np.geomspace(0.05, 20.0, 40)

#: (v_f, seed, r_c, r_c_err, xi*, xi*_err, short exponent, long exponent)
PLANTED = [
    (0.45, 1, 0.44, 0.02, 5.5, 0.2, 1.79, 1.00),
    (0.46, 2, 0.46, 0.02, 5.7, 0.2, 1.81, 1.02),
    (1.13, 1, 0.40, 0.01, 5.2, 0.1, 1.80, 1.10),
    (2.05, 1, 0.30, 0.01, 3.0, 0.1, 1.80, 1.50),
]


@pytest.fixture(scope="module")
def base():
    return run_analysis(planted_domains(side=10, domain=4, n_frames=60, seed=3),
                        AnalysisSettings(stride=10, r_grid=(0.05, 0.5, 0.05)))


def write_run_file(path, *, n, total, discard, seed, dt_snap=0.05, opening=8.0, vf=None):
    config = (f'scene = "hopper"\n[particles]\nn = {n}\n[hopper]\nopening = {opening}\n'
              f"[run]\ntotal_time = {total}\ndiscard_time = {discard}\ndt_snap = {dt_snap}\nseed = {seed}\n")
    prov = {"packages": {"hopperhet": "0.1.0"}, "source": {"commit": "c0ffee" * 6 + "abcd", "dirty": False},
            "seed": seed, "command_line": ["hopperhet", "simulate"] + (["--vf", str(vf)] if vf else [])}
    with h5py.File(path, "w") as f:
        p = f.create_group("parameters")
        p.attrs["config_toml"] = config
        p.attrs["provenance_json"] = json.dumps(prov)


def planted(base, run_path, v_f, seed, r_c, r_c_err, xi, xi_err, short, long_, *, span=(10.0, 30.0), dt=0.05):
    all_ = LAG ** long_
    msd = {"all": all_, "slow": np.full(LAG.size, r_c ** 2), "fast": 2.0 * all_, "hh_slow": all_, "hh_fast": all_}
    count = {k: np.full(LAG.size, 10) for k in msd}
    t = np.arange(span[0], span[1] + dt / 2, dt)
    return dataclasses.replace(
        base, v_f_mean=v_f, r_c=r_c, r_c_err=r_c_err, xi_star=xi, xi_star_err=xi_err, exponent_short=short,
        exponent_long=long_, msd_lag_time=LAG, msd=msd, msd_count=count, window_long=(1.0, 5.0), t_cross=10.0,
        tau_c_mean=3.0 / v_f, tau_c_mean_times_vf=3.0, flow_time=t, input_path=str(run_path),
        input_sha256=file_sha256(run_path) if Path(run_path).exists() else "")


def make_results(base, folder, planted_rows, **run_kw):
    """Run files in folder/runs, results files in folder/results (names carry no v_f)."""
    (folder / "runs").mkdir(parents=True)
    (folder / "results").mkdir()
    span = run_kw.pop("span", (10.0, 30.0))
    paths = []
    for k, (v_f, seed, *numbers) in enumerate(planted_rows):
        run = folder / "runs" / f"run{k}.h5"
        write_run_file(run, seed=seed, vf=round(v_f, 2), **run_kw)
        res = planted(base, run, v_f, seed, *numbers, span=span)
        paths.append(folder / "results" / f"res{k}.h5")
        save_results(res, paths[-1])
    return paths


def table_rows(text):
    """{(quantity, v_f cell): (hopperhet cell, verdict)} of the comparison table."""
    section = text.split("## Comparison", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        if len(cells) == 7 and cells[0].isdigit():
            rows[(cells[1], cells[2])] = (cells[4], cells[6].strip("*"))
    return rows


@pytest.fixture(scope="module")
def small_report(base, tmp_path_factory):
    folder = tmp_path_factory.mktemp("small")
    paths = make_results(base, folder, PLANTED, n=200, total=30, discard=10)
    (folder / "figures").mkdir()
    (folder / "figures" / "fig4.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    out = folder / "REPORT.md"
    assert report.main([str(folder / "results"), "-o", str(out), "--figures", str(folder / "figures"),
                        "--smoke-test", "--invoked-by", "run_chain.py --short"]) == 0
    return out.read_text(), paths


def test_table_puts_each_statement_beside_hopperhet_with_a_verdict(small_report):
    text, _ = small_report
    rows = table_rows(text)
    print(text)
    assert rows[("r_c", "0.45 (hopperhet 0.455)")] == ("0.45 ± 0.01 (SE over 2 seeds)", "agree")
    assert rows[("r_c", "1.13 (hopperhet 1.13)")] == ("0.4 ± 0.01 (block jackknife, 1 seed)", "agree")
    assert rows[("r_c", "2.05 (hopperhet 2.05)")][1] == "not comparable"  # the paper gives no number
    assert rows[("r_c against v_f", "all")][1] == "agree"  # 0.45 -> 0.40 -> 0.30
    assert rows[("ξ*", "0.45 (hopperhet 0.455)")] == ("5.6 ± 0.1 (SE over 2 seeds)", "agree")
    assert rows[("ξ*", "2.05 (hopperhet 2.05)")] == ("3 ± 0.1 (block jackknife, 1 seed)", "disagree")
    assert rows[("ξ* against v_f", "all")][1] == "disagree"  # xi* falls faster than r_c here
    assert rows[("short-time MSD exponent", "1.13 (hopperhet 1.13)")] == ("1.8 (1 seed, no error stored)", "agree")
    assert rows[("long-time MSD exponent", "1.13 (hopperhet 1.13)")][1] == "agree"
    assert rows[("long-time MSD exponent", "2.05 (hopperhet 2.05)")][1] == "disagree"  # 1.5 > 1.2
    slope, verdict = rows[("slow-disk MSD flat (plateau)", "0.45 (hopperhet 0.455)")]
    assert verdict == "agree" and slope.startswith("log-log slope 0 ± 0 ")
    ratio, verdict = rows[("slow-disk plateau / r_c^2", "0.45 (hopperhet 0.455)")]
    assert verdict == "agree" and ratio.startswith("1 ")
    assert rows[("fast-disk MSD / all-disk MSD", "1.13 (hopperhet 1.13)")] == ("2 (1 seed, no error stored)", "agree")
    assert rows[("<τ_R^c> v_f", "0.45 (hopperhet 0.455)")] == ("3 ± 0 (SE over 2 seeds)", "not comparable")
    assert rows[("<τ_R^c> v_f against v_f", "all")][1] == "agree"
    assert "Summary: " in text and "hopperhet DISAGREES with the paper on: " in text
    assert "ξ* at v_f = 2.05 (hopperhet 2.05)" in text


def test_header_gives_command_protocol_provenance_and_says_not_paper_scale(small_report):
    text, _ = small_report
    head = text.split("## Runs", 1)[0]
    assert "Made by `python " in head and "report.py " in head and "called by `run_chain.py --short`" in head
    assert "SMOKE TEST" in head and "mean nothing physically" in head
    assert "**Scale: NOT the paper's.**" in head
    assert "- N = 200 (paper: 1000)" in head
    assert "- total time = 30 (paper: 1000)" in head and "- discarded time = 10 (paper: 500)" in head
    assert "recorded span 20 time units (paper: 500)" in head
    assert "fewer than 3 seeds at v_f = 0.455 (2), 1.13 (1), 2.05 (1)" in head
    assert "- seeds: 1, 2" in head and "- dt_snap: 0.05" in head
    assert "c0ffeec0ffee" in head and "hopperhet 0.1.0" in head and "SHA-256: matches" in head
    # the paper's statements are quoted with where they are
    assert "**[P6]** Conclusions" in text and "$\\sim 5-6 d$ independent of flow velocity" in text
    assert "$0.9 < \\gamma(v_f) < 1.2$" in text and "t^{1.8}" in text
    # figures: relative links, missing ones said so
    assert "[png](figures/fig4.png)" in text and "- `fig5`: missing" in text


def test_paper_scale_is_stated_when_the_protocol_is_the_papers(base, tmp_path):
    rows = [(v, s, 0.4, 0.01, 5.5, 0.1, 1.8, 1.0) for v in (0.45, 1.13, 2.05) for s in (1, 2, 3)]
    paths = make_results(base, tmp_path, rows, n=1000, total=1000, discard=500, span=(500.0, 1000.0))
    out = tmp_path / "REPORT.md"
    assert report.main([*map(str, paths), "-o", str(out)]) == 0
    text = out.read_text()
    assert "**Scale: the paper's**" in text and "NOT the paper" not in text and "SMOKE TEST" not in text
    rows = table_rows(text)
    assert rows[("r_c", "1.13 (hopperhet 1.13)")] == ("0.4 ± 0 (SE over 3 seeds)", "agree")
    assert rows[("r_c against v_f", "all")][1] == "disagree"  # a flat r_c does not decrease


def test_missing_run_file_is_said_and_the_seed_comes_from_the_name(base, tmp_path):
    res = planted(base, tmp_path / "gone.h5", 0.45, 4, 0.45, 0.01, 5.5, 0.1, 1.8, 1.0)
    path = tmp_path / "vf0.45_seed4.h5"
    save_results(res, path)
    out = tmp_path / "R.md"
    assert report.main([str(path), "-o", str(out)]) == 0
    text = out.read_text()
    assert "**Scale: NOT the paper's.**" in text
    assert "N: unknown for 1 of 1 runs (run file not found)" in text
    assert "seed 4 read from the file name" in text and "- seeds: 4 (some from file names)" in text
    assert table_rows(text)[("r_c", "1.13")] == ("no hopperhet v_f within 10% of 1.13", "not comparable")


def test_bad_input_exits_nonzero(tmp_path, capsys):
    bad = tmp_path / "x.h5"
    bad.write_text("not hdf5")
    assert report.main([str(bad), "-o", str(tmp_path / "R.md")]) == 1
    assert report.main([str(tmp_path / "empty_dir_missing"), "-o", str(tmp_path / "R.md")]) in (1, 2)
    assert not (tmp_path / "R.md").exists()


def test_paper_estimator_results_fill_the_paper_rule_rows(base, tmp_path):
    """--paper-estimator: the same runs analysed the paper's way give the argmax-of-xi rows."""
    paths = make_results(base, tmp_path, PLANTED, n=200, total=30, discard=10)
    (tmp_path / "results_paper").mkdir()
    from hopperhet.analysis import load_results

    for k, p in enumerate(paths):  # the paper's estimator: another argmax of xi, the same runs
        res = load_results(p)
        save_results(dataclasses.replace(res, r_c_raw=0.9 + 0.01 * k, r_c_raw_err=0.02), tmp_path / "results_paper"
                     / p.name)
    out = tmp_path / "REPORT.md"
    assert report.main([str(tmp_path / "results"), "--paper-estimator", str(tmp_path / "results_paper"), "-o",
                        str(out), "--no-verify"]) == 0
    text = out.read_text()
    rows = table_rows(text)
    label = "r_c, paper's estimator (followed only in A, clipped boxes, argmax ξ)"
    value, verdict = rows[(label, "0.45 (hopperhet 0.455)")]
    assert value.startswith("0.905 ± 0.005") and verdict == "disagree"  # seeds at 0.90 and 0.91, paper 0.40-0.50
    assert not any(q == "r_c, paper's rule (argmax ξ)" for q, _ in rows)  # the default analysis' argmax is not used
    assert "analysed with `--follow paper --box clip`" in text.split("## Runs", 1)[0]
    plain = tmp_path / "PLAIN.md"
    assert report.main([str(tmp_path / "results"), "-o", str(plain), "--no-verify"]) == 0
    assert any(q == "r_c, paper's rule (argmax ξ)" for q, _ in table_rows(plain.read_text()))


def test_regime_record_and_discussion_are_added(small_report, tmp_path):
    """--regime: one row per configuration of the scan's record and one per geometry, with the
    criteria stated and the figure linked; --discussion: a Markdown file appended as it is."""
    _, paths = small_report
    folder = paths[0].parent.parent
    crit = {"min_region_width_d": 10.0, "min_region_height_d": 20.0, "min_margin_to_surface_and_funnel_d": 5.0,
            "tolerances": {"v_y": 0.1, "temperature": 0.25, "area_fraction": 0.03}, "ranking": "by area",
            "choice": "the largest fraction meeting all"}
    config = {"scene_key": "W20_a30_ins2_rest_N1000_vf1.13", "opening": 9.033, "v_f_mean": 1.10,
              "region_width": 11.3, "region_height": 28.6, "criteria": {"all": True, "failed": []},
              "region_median_temperature": 0.06, "region_median_area_fraction": 0.84, "passes_per_disk_500": 7.5,
              "msd_min_slope": 1.1, "hh_slow_slope_intermediate": 1.0, "r_c": 1.25, "r_c_valid": False,
              "repeats": [{"meets_all": False}, {"meets_all": True}]}
    failing = dict(config, scene_key="W25_a45_ins2_rest_N1000_vf1.13", region_height=17.6,
                   criteria={"all": False, "failed": ["height"]}, repeats=[])
    record = {"header": {"criteria": crit, "protocol": {"total_time": 150.0, "discard_time": 50.0}},
              "configurations": [config, failing],
              "robustness": [{"geometry": "W20_a30_ins2_rest_N1000", "n_runs": 10, "n_meeting": 7,
                              "fraction_meeting": 0.7, "v_f_covered": [0.45, 1.13, 2.05], "min_region_area": 182.2}]}
    regime = tmp_path / "regime" / "regime_scan.json"
    regime.parent.mkdir()
    regime.write_text(json.dumps(record))
    (regime.parent / "regime_scan.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    discussion = tmp_path / "why.md"
    discussion.write_text("## Why hopperhet disagrees\n\nBecause of a measured reason.\n")
    out = tmp_path / "REPORT.md"
    assert report.main([str(folder / "results"), "-o", str(out), "--no-verify", "--regime", str(regime),
                        "--discussion", str(discussion)]) == 0
    text = out.read_text()
    section = text.split("## The hopper: the regime study", 1)[1].split("\n## ", 1)[0]
    assert "at least 10 d wide and 20 d tall" in section and "the largest fraction meeting all" in section
    assert "| W20_a30_ins2_rest_N1000_vf1.13 | 9.033 | 1.1 | 11.3 × 28.6 | none |" in section
    assert "| 1.25 (no) | 2 of 3 |" in section
    assert "| W25_a45_ins2_rest_N1000_vf1.13 |" in section and "| height |" in section
    assert "| W20_a30_ins2_rest_N1000 | 10 | 7 (70%) | 0.45, 1.13, 2.05 | 182.2 |" in section
    assert "[regime_scan.png](regime/regime_scan.png)" in section
    assert text.rstrip().endswith("Because of a measured reason.")
    with pytest.raises(SystemExit) as refused:
        report.main([str(folder / "results"), "-o", str(tmp_path / "R2.md"), "--regime", str(tmp_path / "no.json")])
    assert refused.value.code == 2 and not (tmp_path / "R2.md").exists()
