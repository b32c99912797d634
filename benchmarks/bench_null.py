"""How many sampled shuffles the permutation null needs, and on how many origins.

    python -m benchmarks.bench_null [--run RUN.h5] [--threads N] [--output results/null.json]

The null's mean is exact (hopperhet.analysis.null); the shuffles only estimate its spread
sd_null(r), which enters the significance test of r_c beside the jackknife error of
xi_excess.  On one record (default: the paper-scale synthetic channel_flow record of
bench_analysis.py, written to a temporary file; or ``--run``), this measures for each
(K shuffles, every m-th origin) the time and sd_null against a reference (K = 8, m = 1),
and the ratio of sd_null to the jackknife error.  The criterion, fixed before the
measurement: the default is the cheapest (K, m) whose sd_null stays within 25% of the
reference at every r where c(r) <= 0.5 and whose cost is at most one coarse-graining pass.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CASES = ((8, 1), (2, 1), (2, 4), (4, 4), (2, 8), (4, 8), (8, 8))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", help="a run file (default: the synthetic paper-scale record)")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--output", default=os.path.join(HERE, "results", "null.json"))
    args = ap.parse_args(argv)

    from hopperhet.analysis import AnalysisSettings, load_trajectory, relaxation
    from hopperhet.analysis import coarse, null
    from hopperhet.analysis._taichi import ensure_taichi
    from hopperhet.analysis.pipeline import prepare
    from hopperhet.analysis.significance import valid_r
    from hopperhet.analysis.synthetic import channel_flow, write_h5md
    from hopperhet.analysis.uncertainty import block_of_origin, jackknife
    from hopperhet.runtime import taichi_threads

    ensure_taichi(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.run
        if path is None:
            path = os.path.join(tmp, "channel.h5")
            write_h5md(channel_flow(n_disks=1000, n_frames=10_000, seed=0), path)
        traj = load_trajectory(path)
    settings = AnalysisSettings()
    prep = prepare(traj, settings)
    r, l_values = settings.r_values(), settings.l_values(prep.region)
    tau, ncross = relaxation.first_passage_times(traj.times, prep.steps, prep.origins, r)
    tau_bar = relaxation.mean_per_origin(tau, prep.origins)
    blocks, n_blocks = block_of_origin(prep.origins.n_t0, settings.n_blocks)
    load_before = os.getloadavg()
    t = time.perf_counter()
    sums = coarse.coarse_sums(tau, ncross, tau_bar, prep.origins, l_values, blocks, n_blocks)
    t_pass = time.perf_counter() - t
    censored, _ = relaxation.censoring(ncross, r.size)
    valid = valid_r(censored, 0.5)
    err = jackknife(sums, r, l_values, valid).xi_excess
    den = sums.denominator.sum(axis=0)
    rows = []
    for k, m in CASES:
        t = time.perf_counter()
        s = null.sampled_null_xi(tau, ncross, tau_bar, prep.origins, l_values, den, k, 0, origin_stride=m)
        rows.append({"K": k, "origin_stride": m, "seconds": time.perf_counter() - t, "sd": s.sd})
    ref = rows[0]["sd"]
    for row in rows:
        dev = np.abs(row["sd"] / ref - 1.0)[valid]
        row["max_rel_dev_from_reference"] = float(np.max(dev))
        row["cost_in_coarse_passes"] = row["seconds"] / t_pass
        row["median_sd_over_jackknife_err"] = float(np.median((row["sd"] / err)[valid]))
        row["meets_criterion"] = bool(row["max_rel_dev_from_reference"] <= 0.25 and row["cost_in_coarse_passes"] <= 1.0)
    ok = [row for row in rows[1:] if row["meets_criterion"]]
    chosen = min(ok, key=lambda row: row["seconds"]) if ok else None
    out = {
        "benchmark": "permutation-null shuffles: K and the origin stride m against K = 8, m = 1",
        "record": args.run or "synthetic channel_flow(n_disks=1000, n_frames=10000, seed=0)",
        "region": list(prep.region), "n_t0": prep.origins.n_t0, "n_items": prep.origins.n_items,
        "coarse_pass_s": t_pass, "threads": taichi_threads(), "load_average_before_after": [load_before, os.getloadavg()],
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "criterion": "sd within 25% of the reference at every r with c(r) <= 0.5, cost <= 1 coarse pass; cheapest",
        "chosen": None if chosen is None else {"K": chosen["K"], "origin_stride": chosen["origin_stride"]},
        "cases": [{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in row.items()} for row in rows],
        "jackknife_err_xi_excess": err.tolist(), "r": r.tolist(), "censored_fraction": censored.tolist(),
    }
    os.makedirs(os.path.dirname(args.output), exist_ok=True)
    with open(args.output, "w", encoding="utf-8") as fh:
        json.dump(out, fh, indent=1)
    for row in rows:
        print(f"K = {row['K']:2d}, m = {row['origin_stride']}: {row['seconds']:6.1f} s "
              f"({row['cost_in_coarse_passes']:.2f} passes), sd off the reference by <= "
              f"{row['max_rel_dev_from_reference']:.0%}, sd / jackknife err {row['median_sd_over_jackknife_err']:.2f}")
    print("chosen:", out["chosen"], f"(one coarse pass: {t_pass:.1f} s, {out['threads']} thread(s))")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
