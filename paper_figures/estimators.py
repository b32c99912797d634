"""The analysis' estimator choices measured on hopper runs: follow policy, box rule, static map.

    python paper_figures/estimators.py RUN.h5 [RUN2.h5 ...] -o paper_figures/estimators.json

For each run file, the analysis runs with the default settings and each combination of
``follow`` (paper, extended) and ``box`` (clip, shift), always with ``subtract_static`` so
the static-removed estimate comes along.  The record keeps, per combination: the region and
the follow region, c(r), xi(r), xi_null(r), xi_excess(r) and its error, m2(r, L) at the
largest l, r_c / xi* / xi_excess* / r_c_valid / reason, and the same for the static-removed
estimate with the share of the tau_R variance the static map explains.

The defaults are chosen by criteria fixed before these runs were looked at (none is r_c):

* follow: "extended" becomes the default only if, on every run, it widens the valid r range
  (the largest r with c(r) <= c_max) over "paper"; otherwise "paper" stays.
* box: "shift" becomes the default only if, on every run, it brings m2(r, L) at the largest
  l closer to 0 (the paper's m2(r, L) = 0) at every r than "clip" does.
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

COMBOS = (("paper", "clip"), ("extended", "clip"), ("paper", "shift"), ("extended", "shift"))


def measure(path: str) -> dict:
    from hopperhet.analysis import AnalysisSettings, load_trajectory, run_analysis
    from hopperhet.io.jsonable import to_jsonable

    traj = load_trajectory(path)
    out = {"run": os.path.basename(path), "combos": {}}
    for follow, box in COMBOS:
        t = time.perf_counter()
        res = run_analysis(traj, AnalysisSettings(follow=follow, box=box, subtract_static=True))
        st = res.static_removed
        out["combos"][f"{follow}/{box}"] = to_jsonable({
            "seconds": time.perf_counter() - t, "region": res.region,
            "region_source": res.settings["resolved"]["region_source"],
            "follow_region": res.settings["resolved"]["follow_region"], "region_checks_passed": res.region_checks_passed,
            "v_f_mean": res.v_f_mean, "r": res.r, "censored_fraction": res.censored_fraction, "r_valid_max": res.r_valid_max,
            "xi": res.xi, "xi_null": res.xi_null, "xi_excess": res.xi_excess, "xi_excess_err": res.xi_excess_err,
            "m2_at_L": res.m2[:, -1], "L": float(res.l[-1]),
            "r_c": res.r_c, "r_c_err": res.r_c_err, "xi_star": res.xi_star, "xi_excess_star": res.xi_excess_star,
            "r_c_valid": res.r_c_valid, "r_c_reason": res.r_c_reason, "r_c_raw": res.r_c_raw,
            "xi_star_raw": res.xi_star_raw,
            "static_removed": {k: st[k] for k in ("xi", "xi_excess", "xi_excess_err", "r_c", "r_c_err", "xi_star",
                                                  "xi_excess_star", "r_c_valid", "r_c_reason")},
            "static_explained_variance": st["explained_variance"], "static_m2_at_L": st["m2"][:, -1],
        })
    return out


def choose(runs: list[dict]) -> dict:
    """The defaults by the module docstring's criteria."""
    wider = all(run["combos"]["extended/clip"]["r_valid_max"] > run["combos"]["paper/clip"]["r_valid_max"]
                for run in runs)
    closer = all(np.all(np.abs(np.asarray(run["combos"]["paper/shift"]["m2_at_L"], dtype=float))
                        < np.abs(np.asarray(run["combos"]["paper/clip"]["m2_at_L"], dtype=float)))
                 for run in runs)
    return {"follow": "extended" if wider else "paper", "follow_widens_valid_r_on_every_run": wider,
            "box": "shift" if closer else "clip", "shift_brings_m2_at_L_closer_to_0_on_every_run": closer}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("-o", "--output", required=True)
    args = ap.parse_args(argv)
    runs = [measure(p) for p in args.runs]
    record = {"description": __doc__, "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
              "command": "python paper_figures/estimators.py " + " ".join(args.runs) + f" -o {args.output}",
              "load_average": os.getloadavg(), "choice": choose(runs), "runs": runs}
    with open(args.output, "w", encoding="utf-8") as fh:
        json.dump(record, fh, indent=1)
    for run in runs:
        print(run["run"])
        for name, c in run["combos"].items():
            st = c["static_removed"]
            print(f"  {name:15s} r_valid {c['r_valid_max']:.2f}  r_c {c['r_c']:.3g} valid {c['r_c_valid']}  "
                  f"xi_ex* {c['xi_excess_star']:.3g}  m2(L) {np.nanmax(c['m2_at_L']):.3f}  | static: r_c "
                  f"{st['r_c']:.3g} valid {st['r_c_valid']} xi_ex* {st['xi_excess_star']:.3g}")
    print("choice:", record["choice"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
