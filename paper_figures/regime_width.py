"""Why the region's width flips at W = 20: the residual shear of each candidate band (issue 17).

The flow heuristic (:func:`hopperhet.analysis.region.region_from_profile`, step 4) starts from
the channel minus 2 d wall margins and sheds a column (``bin_height`` d = 2.2 d_s) at each side
while the time-averaged v_y of the band's columns deviates from their median by more than the
v_y tolerance (10%).  At W = 20 the bands are 15.7, 11.3 and 6.9 d_s wide, and the criterion's
10 d sits between the last two, so a run meets the width criterion exactly when the 11.3 d band's
column deviation is at most 0.10.  This script measures that deviation (and each column's v_y
relative to the band's median) for every W = 20 run of the regime scan, over the rows of the
run's own region, and writes ``OUT/width_probe.json``.  It only reads the scan's record.

    python paper_figures/regime_width.py --out paper_figures/regime
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from hopperhet.io.jsonable import to_jsonable


def band_profiles(path: Path, region, n_bands: int = 3) -> list[dict]:
    """Column v_y of the bands the heuristic tries, widest first, over ``region``'s rows."""
    from hopperhet.analysis import AnalysisSettings, load_trajectory
    from hopperhet.analysis import flow
    from hopperhet.analysis.pipeline import FlowSample
    from hopperhet.analysis.region import column_deviation

    traj = load_trajectory(path)
    settings = AnalysisSettings()
    present, reinserted = traj.present_mask(), traj.reinserted_mask()
    vel, ok = flow.disk_velocities(traj.positions, traj.times, present, reinserted, traj.velocities,
                                   settings.velocity_source)
    sample = FlowSample.of(traj, vel, ok)
    d = sample.d
    h = settings.region_tolerances().bin_height * d
    pos = sample.positions[sample.valid]
    wall_lo, wall_hi = float(pos[:, 0].min()) - d / 2, float(pos[:, 0].max()) + d / 2
    x0, x1 = wall_lo + 2.0 * d, wall_hi - 2.0 * d
    _, _, y0, y1 = region
    out = []
    for k in range(n_bands):
        band = (x0 + k * h, x1 - k * h, y0, y1)
        if band[1] - band[0] < 4 * d:
            break
        p, v, valid = sample.positions, sample.velocities, sample.valid
        sel = valid & (p[..., 0] >= band[0]) & (p[..., 0] <= band[1]) & (p[..., 1] >= y0) & (p[..., 1] <= y1)
        n_col = max(1, int(math.ceil((band[1] - band[0]) / h - 1e-9)))
        col = np.clip(((p[sel][:, 0] - band[0]) // h).astype(np.int64), 0, n_col - 1)
        counts = np.bincount(col, minlength=n_col)
        vy = np.bincount(col, weights=v[sel][:, 1], minlength=n_col) / np.maximum(counts, 1)
        out.append({"band": band, "width": band[1] - band[0],
                    "column_deviation": column_deviation(p, v, valid, band, h),
                    "column_v_y_over_median": (vy / np.median(vy)).tolist()})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("paper_figures/regime"))
    ap.add_argument("--width", type=float, default=20.0, help="channel width W of the runs probed")
    args = ap.parse_args(argv)
    record = json.loads((args.out / "regime_scan.json").read_text())
    calibrated = {(r["scene_key"], r["opening"]) for r in record["runs"] if r.get("role") == "calibrated"}
    rows = []
    for r in record["runs"]:
        if r["scene"]["width"] != args.width or "region" not in r or (r["scene_key"], r["opening"]) not in calibrated:
            continue
        bands = band_profiles(Path(r["file"]), r["region"])
        rows.append({"scene_key": r["scene_key"], "seed": r["seed"], "opening": r["opening"], "file": r["file"],
                     "region_width": r["region_width"], "bands": bands})
        print(f"{r['scene_key']} seed {r['seed']}: region {r['region_width']:.1f} d; column deviation "
              + ", ".join(f"{b['width']:.1f} d: {b['column_deviation']:.3f}" for b in bands), flush=True)
    summary = {}
    for key in dict.fromkeys(x["scene_key"] for x in rows):
        dev = [b["column_deviation"] for x in rows if x["scene_key"] == key for b in x["bands"] if 11.0 < b["width"] < 11.6]
        summary[key] = {"n_runs": len(dev), "deviation_11_3": dev, "mean": float(np.mean(dev)) if dev else None,
                        "over_tolerance": int(sum(v > 0.10 for v in dev))}
    (args.out / "width_probe.json").write_text(json.dumps(to_jsonable(
        {"description": __doc__.split("\n\n")[1].replace("\n", " "), "v_y_tolerance": 0.10, "runs": rows,
         "summary": summary}), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
