"""The measured reasons behind the report's disagreements with the paper (issue 17, item 3).

For each results file (and its run file), per run and per flow velocity:

1. **No peak in xi(r), so no r_c.**  Whether the excess xi(r) - xi_null(r) rises at every step
   of the r grid up to the last r where the censored fraction c(r) <= c_max (``r_valid_max``),
   its value and slope there, c(r) at the paper's r_c = 0.45, and the first interior local
   maximum of the excess with the depth of the dip after it in units of their combined error
   (a shoulder that the significance test of the analysis does not count as a peak);
2. **No cage.**  The smallest local log-log slope of the MSD of all disks, and of the slow
   disks, over lags 0.1 <= t <= t_cross / 2 (a cage shows as a slope well below 1: a
   plateau); without one nothing sets a length for xi(r) to pick out;
3. **The long-time exponent above 1.2: the static drift field**, as follows.

The MSD is of flow-subtracted displacements: the region's mean velocity v_f times t is taken
off every disk's displacement.  Where the time-averaged velocity field u(x, y) is not uniform
in region A (residual shear across the channel), a disk that keeps to a column of mean
velocity u drifts by (u - <u>) t relative to that frame, which adds up to

    MSD_drift(t) = < |u(x, y) - <u>|^2 >_A  t^2

to the MSD: a ballistic term that raises the fitted exponent.  This script reads, for each
results file, its run file's flow fields (``/parameters/flow_vx``, ``flow_vy``,
``flow_samples`` on the ``flow_x_edges`` x ``flow_y_edges`` grid: time averages over the
steady frames, written by the simulator), takes the sample-weighted variance of u over the
cells whose centres lie in the results' region A, and fits the log-log slope of
MSD(t) - MSD_drift(t) over the analysis' own long-time window.  MSD_drift is an upper bound
on the drift's share: a disk does not keep its column for ever (it moves along y by
v_f t and across x by diffusion), so the corrected exponent is a lower estimate.

    python paper_figures/disagreements.py RESULTS.h5 ... -o paper_figures/disagreements.json [--with EARLIER.json]

It reads the files only; the record gives per run and per flow velocity (runs within 10%)
the quantities of 1 and 2, the rms of the drift field in A (also relative to v_f), the
drift's share of the MSD at the window's two ends, and the exponent before and after
removing MSD_drift.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from hopperhet.io.jsonable import to_jsonable


def read_run(run_path: str) -> tuple[dict, dict]:
    """(the run's flow fields by name, its scene: N, channel width W, opening D)."""
    from hopperhet.io import RunFile

    with RunFile.open(run_path) as run:
        fields = {k: run.parameter(f"flow_{k}") for k in ("vx", "vy", "x_edges", "y_edges", "samples")}
        config = run.config_dict
    hopper = config.get("hopper", {})
    return fields, {"n": config.get("particles", {}).get("n"), "width": hopper.get("width"),
                    "opening": hopper.get("opening")}


def drift_variance(fields: dict, region) -> tuple[float, float]:
    """(sample-weighted variance of the time-averaged velocity over the flow cells of
    ``region``, the mean v_y there) from the run file's flow fields (:func:`read_run`)."""
    vx, vy, xe, ye, n = (fields[k] for k in ("vx", "vy", "x_edges", "y_edges", "samples"))
    x0, x1, y0, y1 = region
    xc, yc = 0.5 * (xe[1:] + xe[:-1]), 0.5 * (ye[1:] + ye[:-1])
    cells = (xc[None, :] >= x0) & (xc[None, :] <= x1) & (yc[:, None] >= y0) & (yc[:, None] <= y1) & (n > 0)
    if not cells.any():
        raise ValueError(f"no flow cell centre inside region {tuple(region)}")
    w = n[cells].astype(np.float64)
    var = sum(float(np.average((c - np.average(c, weights=w)) ** 2, weights=w)) for c in (vx[cells], vy[cells]))
    return var, float(np.average(vy[cells], weights=w))


def log_slope(t: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(y) & (y > 0)
    return float(np.polyfit(np.log(t[ok]), np.log(y[ok]), 1)[0]) if ok.sum() >= 3 else math.nan


#: r at which every run's xi and excess are compared (the paper's r_c at v_f = 0.45, 1 d, and
#: the default grid's end, where the paper's argmax of xi falls here).
COMMON_R = (0.45, 1.0, 1.5)


def min_local_slope(t: np.ndarray, y: np.ndarray, lo: float, hi: float) -> float:
    """The smallest log-log slope between neighbouring lags of ``y(t)`` in [lo, hi]."""
    ok = np.isfinite(y) & (y > 0) & (t >= lo) & (t <= hi)
    t, y = t[ok], y[ok]
    return float(np.min(np.diff(np.log(y)) / np.diff(np.log(t)))) if t.size >= 2 else math.nan


def peak_facts(res) -> dict:
    """Item 1 of the module docstring."""
    r, ex, c = (np.asarray(a, dtype=np.float64) for a in (res.r, res.xi_excess, res.censored_fraction))
    valid = r <= res.r_valid_max + 1e-12
    rv, ev = r[valid], ex[valid]
    steps = np.diff(ev)
    shoulder = None
    err = np.asarray(res.xi_excess_err, dtype=np.float64)[valid]
    for i in range(1, ev.size - 1):
        if ev[i] > ev[i - 1] and ev[i] >= ev[i + 1]:
            j = i + int(np.argmin(ev[i:]))  # the lowest point after it
            dip = ev[i] - ev[j]
            sigma = math.hypot(err[i], err[j])
            shoulder = {"r": float(rv[i]), "xi_excess": float(ev[i]), "err": float(err[i]), "dip_to_r": float(rv[j]),
                        "dip": float(dip), "dip_over_sigma": float(dip / sigma) if sigma > 0 else math.nan}
            break
    at = {f"{x:g}": {"xi": float(np.interp(x, r, res.xi)), "xi_excess": float(np.interp(x, r, ex)),
                     "xi_excess_err": float(np.interp(x, r, res.xi_excess_err)), "censored": float(np.interp(x, r, c))}
          for x in COMMON_R if x <= r[-1]}
    return {"first_local_max": shoulder, "at_r": at,"r_valid_max": float(res.r_valid_max), "xi_excess_rises_at_every_step": bool(np.all(steps > 0)),
            "xi_excess_at_r_valid_max": float(ev[-1]) if ev.size else math.nan,
            "xi_excess_slope_at_r_valid_max": float(steps[-1] / np.diff(rv)[-1]) if steps.size else math.nan,
            "censored_fraction_at_0.45": float(np.interp(0.45, r, c)), "r_c_valid": bool(res.r_c_valid)}


def cage_facts(res) -> dict:
    """Item 2 of the module docstring."""
    lag = np.asarray(res.msd_lag_time, dtype=np.float64)
    hi = 0.5 * float(res.t_cross)
    return {"msd_window": [0.1, hi],
            "msd_min_local_slope": min_local_slope(lag, np.asarray(res.msd["all"]), 0.1, hi),
            "slow_msd_min_local_slope": min_local_slope(lag, np.asarray(res.msd["slow"]), 0.1, hi)}


def measure(results_path: Path) -> dict:
    from hopperhet.analysis import load_results

    res = load_results(results_path)
    fields, scene = read_run(res.input_path)
    var, vy = drift_variance(fields, res.region)
    lag, msd = np.asarray(res.msd_lag_time), np.asarray(res.msd["all"])
    a, b = res.window_long
    window = (lag >= a) & (lag <= b)
    t, m = lag[window], msd[window]
    drift = var * t ** 2
    return {"results": str(results_path), "run": res.input_path, "v_f": float(res.v_f_mean),
            "region": [float(x) for x in res.region], "region_width": float(res.region[1] - res.region[0]),
            "region_height": float(res.region[3] - res.region[2]), **scene, **peak_facts(res),
            **cage_facts(res),
            "window_long": [float(a), float(b)],
            "drift_rms": math.sqrt(var), "drift_rms_over_vf": math.sqrt(var) / abs(vy),
            "drift_share_at_window": [float(drift[0] / m[0]), float(drift[-1] / m[-1])],
            "exponent_long": float(res.exponent_long), "exponent_fit_here": log_slope(t, m),
            "exponent_drift_removed": log_slope(t, m - drift)}


def with_earlier(rows: list[dict], record: Path | None) -> list[dict]:
    """The runs of an earlier record (its ``runs``) followed by ``rows``; an earlier run that
    ``rows`` measures again (the same run file) is replaced.  So a record grows by the new runs
    without its older run and results files, which may be gone."""
    if record is None:
        return rows
    import json

    new = {r["run"] for r in rows}
    earlier = [r for r in json.loads(Path(record).read_text())["runs"] if r["run"] not in new]
    return earlier + rows


def by_velocity(rows: list[dict], tolerance: float = 0.10) -> list[dict]:
    """Runs whose v_f agree within ``tolerance`` (relative), with means and standard errors."""
    from hopperhet.figures.common import cluster_by_value

    groups = cluster_by_value(rows, lambda r: r["v_f"], tolerance)

    def stat(values):
        v = np.asarray([x for x in values if math.isfinite(x)])
        return [float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan]
    keys = ("r_valid_max", "xi_excess_at_r_valid_max", "xi_excess_slope_at_r_valid_max", "censored_fraction_at_0.45",
            "msd_min_local_slope", "slow_msd_min_local_slope", "drift_rms_over_vf", "exponent_long",
            "exponent_drift_removed")
    return [{"v_f": stat([r["v_f"] for r in g]), "n_runs": len(g),
             "xi_excess_rises_at_every_step": sum(r["xi_excess_rises_at_every_step"] for r in g),
             "r_c_valid": sum(r["r_c_valid"] for r in g),
             **{k: stat([r[k] for r in g]) for k in keys}} for g in groups]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", nargs="+", type=Path, help="hopperhet analyze results files (their run files must exist)")
    ap.add_argument("-o", "--output", type=Path, required=True, help="the JSON record")
    ap.add_argument("--with", dest="earlier", type=Path, default=None, metavar="RECORD",
                    help="keep the runs of this earlier record (a run measured again here replaces its row)")
    args = ap.parse_args(argv)
    rows = with_earlier([measure(p) for p in args.results], args.earlier)
    record = {"description": __doc__.split("\n\n")[0], "runs": rows, "by_velocity": by_velocity(rows)}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    import json

    args.output.write_text(json.dumps(to_jsonable(record), indent=1) + "\n")
    for g in record["by_velocity"]:
        print(f"v_f = {g['v_f'][0]:.3g} ({g['n_runs']} runs): xi_excess rising at every step in "
              f"{g['xi_excess_rises_at_every_step']} runs up to r_valid_max {g['r_valid_max'][0]:.3g} "
              f"(slope there {g['xi_excess_slope_at_r_valid_max'][0]:.3g}); min local MSD slope "
              f"{g['msd_min_local_slope'][0]:.3f}, slow disks {g['slow_msd_min_local_slope'][0]:.3f}; drift rms "
              f"{g['drift_rms_over_vf'][0]:.1%} of v_f; long-time exponent {g['exponent_long'][0]:.3f} -> "
              f"{g['exponent_drift_removed'][0]:.3f} without it")
    print(args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
