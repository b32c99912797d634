"""The collision-rate correlation and chi_4 of each run, as one JSON record (issue 15).

    python paper_figures/chains.py RESULTS.h5 ... -o paper_figures/chains/RECORD.json

For each results file (``hopperhet analyze`` of a run with per-disk collision counts) the
record holds the run's v_f, r_c (and whether it is a bound), the collision-rate window, C(l)
with its error and its permuted null, the same with both time-averaged maps removed
(:mod:`hopperhet.analysis.collisions`), the share of each mobility group on chains over the
chain criteria's grid, the chain lifetime (the membership autocorrelation of one-frame chains
and where it falls to 1/e, by the rate and by the rate above its map) with <tau_R^c> v_f and
the lifetime times v_f beside it, and chi_4's peak (t*, chi_4*) at each probe length
(:mod:`hopperhet.analysis.chi4`).  It reads the results files only.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from hopperhet.io.jsonable import to_jsonable

COLLISION_KEYS = ("window", "rate_mean", "censored_fraction", "origin_stride", "l", "C", "C_err", "null_mean",
                  "null_sd", "C_static_removed", "C_static_removed_err", "null_mean_static_removed", "groups",
                  "chain_quantile", "chain_gap", "on_chain_share", "on_chain_share_static_removed")
#: the chain-lifetime keys (results analysed since the chain lifetime was measured)
LIFETIME_KEYS = ("chain_lag_time", "chain_n_pairs", "chain_A", "chain_A_err", "chain_A_static_removed",
                 "chain_A_err_static_removed", "chain_lifetime", "chain_lifetime_err", "chain_lifetime_static_removed",
                 "chain_lifetime_err_static_removed", "chain_lifetime_beyond_noise", "chain_lifetime_beyond_noise_err",
                 "chain_lifetime_beyond_noise_static_removed", "chain_lifetime_beyond_noise_err_static_removed")


def measure(path: Path) -> dict:
    from hopperhet.analysis import load_results

    res = load_results(path)
    row = {"results": str(path), "run": res.input_path, "v_f": float(res.v_f_mean), "r_c": float(res.r_c),
           "r_c_bound": res.r_c_bound, "tau_c_mean": float(res.tau_c_mean)}
    if res.collisions is not None:
        row["collisions"] = {k: res.collisions[k] for k in COLLISION_KEYS + LIFETIME_KEYS if k in res.collisions}
        if "chain_lifetime" in res.collisions:  # the paper's clue: is <tau_R^c> v_f constant, and the lifetime's?
            v = float(res.v_f_mean)
            row["tau_c_mean_times_v_f"] = float(res.tau_c_mean) * v
            row["chain_lifetime_times_v_f"] = float(res.collisions["chain_lifetime"]) * v
            row["chain_lifetime_static_removed_times_v_f"] = float(res.collisions["chain_lifetime_static_removed"]) * v
            if "chain_lifetime_beyond_noise" in res.collisions:
                row["chain_lifetime_beyond_noise_times_v_f"] = float(res.collisions["chain_lifetime_beyond_noise"]) * v
            row["frame_time"] = float(res.flow_time[1] - res.flow_time[0])
    if res.chi4 is not None:
        row["chi4"] = {k: res.chi4[k] for k in ("a", "t_star", "chi4_star", "c_max", "xi4", "xi4_err", "xi4_null",
                                                "xi4_excess", "xi4_excess_err")}
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", type=Path, help="hopperhet analyze results files")
    ap.add_argument("-o", "--output", type=Path, required=True, help="the JSON record")
    args = ap.parse_args(argv)
    record = {"description": __doc__.split("\n\n")[0], "runs": [measure(p) for p in args.results]}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(to_jsonable(record), indent=1) + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
