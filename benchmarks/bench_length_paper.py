"""Statistical error against recorded run length, on paper-length runs at every flow velocity.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_length_paper RUN.h5 [RUN.h5 ...]
        [--lengths 62.5,125,250,500] [--output benchmarks/results/error_paper_length.json] [--no-plot]

The run-length part of ``bench_error.py`` (its :func:`bench_error.length_study`), applied to
run files that already exist: typically the paper chain's runs (``paper_figures/run_chain.py
--paper``: N = 1000, T = 1000, the first 500 discarded, three seeds per v_f).  The runs are
grouped by their opening D (one group per flow velocity; the seed is read from each file's
configuration).  Within a group every record is truncated to each length T (its first
T / dt_snap + 1 frames), analysed with the default settings in ONE analysis region (the one
stored in the group's first file, so the spread over seeds is statistical only), and the mean,
standard deviation over seeds, standard error and the runs' own jackknife errors of xi* and r_c
are reported per T, with std = A / sqrt(T) and the truncation bias against the longest record.

bench_error.py answers the same question at v_f = 2.05 with five seeds and records up to 200
time units that it simulates itself; this script extends it to the paper's record length and to
the two slower flows, where a new run costs 13 and 50 CPU minutes.  An r_c at the end of the r
grid (xi still rising there) is flagged and not turned into a length.

The record (JSON: per group the study, its table, the files and their SHA-256, machine and
versions) goes to ``--output``, the plot (xi* against T with the spread over seeds, and that
spread against T beside A / sqrt(T)) beside it as PNG; the tables are printed.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from benchmarks import bench_error  # the run-length study and its helpers
from hopperhet.io.jsonable import to_jsonable

HERE = Path(__file__).resolve().parent


def describe(path: Path) -> dict:
    """Opening, seed, dt_snap, recorded length and analysis region of one run file."""
    from hopperhet.io import RunFile
    from hopperhet.simulation import read_config

    cfg = read_config(path)
    with RunFile.open(path) as run:
        region = tuple(float(v) for v in run.parameter("analysis_region").ravel())
    return {"path": str(path), "seed": cfg.run.seed, "dt_snap": cfg.run.dt_snap, "opening": cfg.hopper.opening,
            "recorded": cfg.run.total_time - cfg.run.discard_time, "region": region}


def plot(record: dict, path: Path) -> None:
    """xi* (mean +- std over seeds, and the mean jackknife error) and std(xi*) against T, per group."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    for g in record["groups"]:
        rows = g["study"]["rows"]
        T = np.array([r["length"] for r in rows], dtype=float)
        nan = float("nan")
        mean = np.array([r["xi_star_mean"] if r["xi_star_mean"] is not None else nan for r in rows], dtype=float)
        std = np.array([r["xi_star_std"] if r["xi_star_std"] is not None else nan for r in rows], dtype=float)
        jk = np.array([r["xi_star_jackknife_mean"] if r["xi_star_jackknife_mean"] is not None else nan
                       for r in rows], dtype=float)
        label = f"v_f = {g['v_f_mean']:.2f} (D = {g['opening']:.2f}, {len(g['files'])} seeds)"
        line = a.errorbar(T, mean, yerr=std, marker="o", capsize=3, label=label)[0]
        b.plot(T, std, "o-", color=line.get_color(), label=f"{label}: std over seeds")
        b.plot(T, jk, "s:", color=line.get_color(), mfc="none", label="mean jackknife error")
        fit = g["study"]["fit_std_A_over_sqrtT"].get("xi_star")
        if fit:
            b.plot(T, fit["A_longest"] / np.sqrt(T), "--", color=line.get_color(), lw=0.8)
    a.set_xscale("log")
    a.set_xlabel("recorded length T")
    a.set_ylabel("xi* (mean +- std over seeds)")
    a.legend(fontsize=7)
    b.set_xscale("log")
    b.set_yscale("log")
    b.set_xlabel("recorded length T")
    b.set_ylabel("error of xi*")
    b.set_title("dashed: A / sqrt(T) through the longest T", fontsize=8)
    b.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run files (hopperhet simulate output)")
    ap.add_argument("--lengths", type=bench_error._floats, default=[62.5, 125.0, 250.0, 500.0],
                    help="recorded lengths T, each a multiple of every run's dt_snap (default 62.5,125,250,500)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--output", type=Path, default=HERE / "results" / "error_paper_length.json")
    ap.add_argument("--no-plot", action="store_true", help="no PNG beside the JSON")
    args = ap.parse_args(argv)
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    from hopperhet.analysis import file_sha256
    from hopperhet.runtime import ensure_taichi

    runs = [describe(p) for p in args.runs]
    for r in runs:
        if max(args.lengths) > r["recorded"] + 1e-9:
            sys.exit(f"--lengths: {max(args.lengths):g} is longer than {r['path']}'s record ({r['recorded']:g})")
        for T in args.lengths:
            if bench_error._multiple(T, r["dt_snap"]) is None:
                sys.exit(f"--lengths: {T:g} is not a multiple of {r['path']}'s dt_snap = {r['dt_snap']:g}")
    threads = ensure_taichi(args.threads)
    record = {"benchmark": "hopperhet statistical error against recorded run length, paper-length runs",
              "command": " ".join(["python", "-m", "benchmarks.bench_length_paper",
                                   *(sys.argv[1:] if argv is None else map(str, argv))]),
              **bench_error.machine_info(threads), "lengths": args.lengths, "groups": []}
    t0 = time.perf_counter()
    for opening in sorted({r["opening"] for r in runs}):
        members = sorted((r for r in runs if r["opening"] == opening), key=lambda r: r["seed"])
        region = members[0]["region"]
        print(f"D = {opening:.4g}: seeds {[m['seed'] for m in members]}, region {region}", flush=True)
        study = bench_error.length_study(members, {"lengths": args.lengths}, region, threads,
                                         lambda *a, **k: print(*a, **k, flush=True))
        v_f = [row["v_f_mean"] for row in study["per_run"] if row["length"] == max(args.lengths)]
        longest = study["rows"][-1]
        group = {"opening": opening, "v_f_mean": sum(v_f) / len(v_f), "region": region,
                 "files": [{"path": m["path"], "seed": m["seed"], "sha256": file_sha256(m["path"])}
                           for m in members],
                 "study": study,
                 "needed_lengths": bench_error.needed_lengths(study, {"xi_star": longest["xi_star_mean"]})}
        group["table"] = bench_error.length_table(*to_jsonable([study, group["needed_lengths"]]))
        print(group["table"], flush=True)
        record["groups"].append(group)
    record["bench_wall_s"] = time.perf_counter() - t0
    record["load_average_at_end"] = list(os.getloadavg())
    record = to_jsonable(record)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=1))
    tmp.replace(args.output)
    print(f"wrote {args.output}")
    if not args.no_plot:
        plot(record, args.output.with_suffix(".png"))
        print(f"wrote {args.output.with_suffix('.png')}")
    return record


if __name__ == "__main__":
    main()
