"""xi* and r_c against the analysis region's width: the larger systems of issue 17, item 4.

    python paper_figures/size_scan.py RESULTS.h5 ... -o paper_figures/regime/size_scan_xi.json
        [--figure paper_figures/regime/size_scan] [--with EARLIER_RECORD.json]

For each results file (``hopperhet analyze``; its run file gives N, the channel width W and the
opening D) the record holds the region A (width and height), v_f, the corrected estimator's
r_c, xi* and xi_excess* with their jackknife errors, whether r_c is a measured peak
(``r_c_valid``) or a bound (``r_c_bound``, with the last valid r, ``r_valid_max``), and the
excess xi(r) - xi_null(r) at r = 0.45 (the paper's r_c) and r = 1 with its errors, so that
runs of any length of r grid compare at the same r, and the recorded span (a run stopped
before its total time is analysed over the frames it holds, and named so in the caption).  Runs whose v_f agree within 10% share a
colour; a run scaled in height (region taller than wide by more than 3) is drawn as a square.

The figure (NAME.png, .pdf, .data.npz, .caption.txt): three panels against the region's
width: the excess at r = 0.45 and at r = 1; xi* (open markers: a bound, r_c not measured);
r_c (open: the bound).  Error bars are the jackknife errors of each run.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from hopperhet.io.jsonable import to_jsonable

AT_R = (0.45, 1.0)
VF_TOLERANCE = 0.10
TALL = 3.0  # height / width above which a region counts as scaled in height


def _at(res, r_value: float) -> dict:
    r = np.asarray(res.r)
    k = int(np.argmin(np.abs(r - r_value)))
    if abs(r[k] - r_value) > 1e-9:
        return {"xi_excess": math.nan, "xi_excess_err": math.nan, "censored": math.nan}
    return {"xi_excess": float(res.xi_excess[k]), "xi_excess_err": float(res.xi_excess_err[k]),
            "censored": float(res.censored_fraction[k])}


def measure(path: Path) -> dict:
    """One run's row of the record (see the module docstring)."""
    from hopperhet.analysis import load_results
    from hopperhet.io import RunFile

    res = load_results(path)
    with RunFile.open(res.input_path) as run:
        config = run.config_dict
    hopper = config.get("hopper", {})
    x0, x1, y0, y1 = (float(v) for v in res.region)
    s = res.summary
    return {
        "results": str(path), "run": res.input_path, "n": config.get("particles", {}).get("n"),
        "width": hopper.get("width"), "opening": hopper.get("opening"),
        "total_time": config.get("run", {}).get("total_time"), "v_f": float(res.v_f_mean),
        "recorded": [float(res.flow_time[0]), float(res.flow_time[-1])],  # a killed run ends before total_time
        "region": [x0, x1, y0, y1], "region_width": x1 - x0, "region_height": y1 - y0,
        "scaled_in_height": (y1 - y0) > TALL * (x1 - x0),
        **{k: s.get(k) for k in ("r_c", "r_c_err", "xi_star", "xi_star_err", "xi_excess_star",
                                 "xi_excess_star_err", "r_c_valid", "r_c_bound", "r_valid_max")},
        "at_r": {f"{r:g}": _at(res, r) for r in AT_R},
    }


def _stopped(row: dict) -> str:
    """' (stopped at t = ..., recorded from ...)' for a run that ended before its total time."""
    rec = row.get("recorded")
    if rec is None or rec[1] >= float(row["total_time"]) - 1e-9:
        return ""
    return f" (stopped at t = {rec[1]:.4g}, recorded from {rec[0]:.4g})"


def figure(rows: list[dict], stem: Path) -> list[Path]:
    from hopperhet.figures.common import cluster_by_value, group_colors, new_figure, save_figure

    groups = cluster_by_value(rows, lambda r: r["v_f"], VF_TOLERANCE)
    colors = group_colors(len(groups))
    fig = new_figure((7.0, 2.8))
    axes = fig.subplots(1, 3)
    data: dict = {}
    for gi, (group, color) in enumerate(zip(groups, colors)):
        vf = float(np.mean([r["v_f"] for r in group]))
        for row in group:
            w = row["region_width"]
            marker = "s" if row["scaled_in_height"] else "o"
            for r_key, fill in (("0.45", color), ("1", "white")):
                at = row["at_r"][r_key]
                axes[0].errorbar(w, at["xi_excess"], yerr=at["xi_excess_err"], fmt=marker, color=color,
                                 mfc=fill, ms=4, capsize=2)
            valid = bool(row["r_c_valid"])
            axes[1].errorbar(w, row["xi_star"], yerr=row["xi_star_err"], fmt=marker, color=color,
                             mfc=color if valid else "white", ms=4, capsize=2)
            axes[2].errorbar(w, row["r_c"], yerr=row["r_c_err"], fmt=marker, color=color,
                             mfc=color if valid else "white", ms=4, capsize=2)
        axes[2].plot([], [], "o", color=color, ms=4, label=f"$v_f$ = {vf:.2f}")
        data[f"group{gi}_v_f"] = vf
        data[f"group{gi}_region_width"] = np.array([r["region_width"] for r in group])
        data[f"group{gi}_xi_star"] = np.array([r["xi_star"] for r in group], dtype=float)
        data[f"group{gi}_r_c"] = np.array([r["r_c"] for r in group], dtype=float)
    axes[0].set_ylabel(r"$\xi - \xi_{null}$")
    axes[0].set_title("$r$ = 0.45 (filled), 1 (open)", fontsize=8)
    axes[1].set_ylabel(r"$\xi^*$")
    axes[1].set_title("open: a bound", fontsize=8)
    axes[2].set_ylabel(r"$r_c$")
    axes[2].set_title("open: a bound", fontsize=8)
    for ax in axes:
        ax.set_xlabel("width of region A ($d_s$)")
    axes[2].legend(fontsize=7, frameon=False)
    caption = ("xi* and r_c against the width of the analysis region A (issue 17, item 4). Each point is one "
               "run with its jackknife error; circles: regions at most 3 times as tall as wide (the channels scaled in "
               "width, and N = 4000 at W = 40, scaled in width and height), squares: runs scaled in height only. Open markers in the middle and right panels: r_c is not a "
               "measured peak (r_c_valid false) and the value is a bound at the last r where c(r) <= c_max. "
               "Runs: " + "; ".join(f"N = {r['n']}, W = {r['width']:g}, D = {r['opening']:g}, T = {r['total_time']:g}"
                                    + _stopped(r) + f", v_f = {r['v_f']:.2f}" for r in rows) + ".")
    return save_figure(fig, stem.parent, stem.name, data, caption)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", type=Path, help="hopperhet analyze results files (their run files must exist)")
    ap.add_argument("-o", "--output", type=Path, required=True, help="the JSON record")
    ap.add_argument("--figure", type=Path, default=None, help="the figure's path without suffix (default: none)")
    ap.add_argument("--with", dest="earlier", type=Path, default=None, metavar="RECORD",
                    help="keep the runs of this earlier record (a run measured again here replaces its row)")
    args = ap.parse_args(argv)
    from disagreements import with_earlier  # the sibling script (run as python paper_figures/size_scan.py)

    rows = with_earlier([measure(p) for p in args.results], args.earlier)
    record = {"description": "xi* and r_c against the analysis region's width (issue 17, item 4); "
                             "made by python paper_figures/size_scan.py", "at_r": list(AT_R), "runs": rows}
    args.output.write_text(json.dumps(to_jsonable(record), indent=1) + "\n")
    print(f"wrote {args.output}")
    if args.figure is not None:
        for path in figure(rows, args.figure):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
