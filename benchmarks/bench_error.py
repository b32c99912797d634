"""Run time against error: how long must a hopper run be, and how finely must it be sampled?

    HOPPERHET_THREADS=1 python -m benchmarks.bench_error            # full form (~15 CPU minutes)
    HOPPERHET_THREADS=1 python -m benchmarks.bench_error --quick    # CI form (N = 300, < 1 min)
    options: --workdir DIR (run files, re-used)  --vf 2.05  --discard 50  --seeds 1,2,3,4,5
             --lengths 25,50,100,200  --dt-snaps 0.01,0.02,0.05,0.1,0.2,0.5  --fine-length 100
             --fine-seed 100  --origin-spacing 1.0  --region reference|file|x0,x1,y0,y1
             --threads N  --output PATH.json  --plot PATH.png (--no-plot)

Scene (full form): the hopper at N = 1000 with the opening D of the shipped calibration for the
target flow velocity (``hopperhet simulate --vf 2.05``: the cheapest of the paper's three flows in
events per time unit), every other parameter the paper's / MODEL.md's, and a shortened warm-up
``run.discard_time = 50`` (the filling transient ends near t = 7-15, see the calibration table).

1. **Sampling** (dt_snap).  ONE fine run at dt_snap = 0.01 (``--fine-length`` recorded time units
   after the warm-up, seed ``--fine-seed``).  Every k-th frame of it is exactly the record a run at
   dt_snap = 0.01 k would have written of the same trajectory, so for each dt_snap the record is
   subsampled (:func:`hopperhet.analysis.load_trajectory` with ``frames=slice(0, None, k)``, which
   also ends a followed segment at a re-insertion or absence in a skipped frame) and analysed by
   :func:`hopperhet.analysis.run_analysis`.  The time origins are the same for every dt_snap
   (every ``--origin-spacing`` time units, i.e. ``stride = spacing / dt_snap`` frames), so what
   changes is only the sampling: the linear interpolation of |R| between snapshots and the
   subtraction of v_f(t) dt over longer steps, not the number of origins.  The reference is the
   analysis of the whole fine record, loaded without ``frames``; the dt_snap = 0.01 row goes
   through the subsampling path, so its zero error is a check, not a definition.  Reported per
   dt_snap against the reference: the per-r mean of tau_R (tau_bar(r; t0) averaged over t0),
   max and rms relative error over the r grid; max |xi(r) - xi_ref(r)| / xi*_ref; r_c and its
   error |r_c - r_c,ref|; xi* and its relative error; the load and analysis wall/CPU seconds.
   For scale, the reference's own jackknife errors of r_c and xi* are reported next to them.

2. **Run length**.  Runs of several seeds (``--seeds``) at the default dt_snap = 0.05, each with
   ``max(--lengths)`` recorded time units after the same warm-up.  Each record is truncated to
   each length T (its first T / dt_snap + 1 frames) and analysed with the default settings
   (origins every 10 frames = 0.5 time units).  Reported per T over the seeds: mean, standard
   deviation (ddof = 1) and standard error (std / sqrt(n)) of r_c and xi*, and the mean of the
   runs' own jackknife errors (whether a single run's error bar is honest); the relative spread of
   xi(r) and of the per-r mean of tau_R(r) (median over the r grid, and at r in PROBE_R); and the
   truncation bias: the same seed's value at T against its longest record, averaged over seeds
   (short records lose the slow disks of the origins near their end to censoring).  std =
   A / sqrt(T), with A from the longest T (also fitted to all T), gives the length needed for a
   target accuracy.  An r_c at the end of the r grid (xi still rising there) is flagged: it is not
   resolved, its spread is no error estimate, and no length is given for it.

   Every run's simulation is timed in two parts through the library's progress callback (batches
   of events): the warm-up (t < discard_time) and the recorded part, in wall and CPU seconds
   (``time.process_time``: on a shared machine the CPU seconds are the cost, the wall seconds
   depend on the load, which is recorded).  Reported: seconds per recorded time unit, so that
   cost(T) = warm-up + T x (seconds per recorded time unit); the fine run gives the same numbers
   at dt_snap = 0.01 (synchronisation and frame writing at every snapshot cost extra).

All analyses use ONE analysis region for every run and every length, so the spread over seeds is
statistical only: by default (``--region reference``) the flow-based region the simulator stored
in the fine run's file; ``--region file`` uses each run's own stored region (what
``hopperhet analyze`` does; it then also varies from seed to seed), or give x0,x1,y0,y1.

Run files go to ``--workdir`` (default ``out/bench_error`` in the repository root,
``out/bench_error_quick`` for ``--quick``) with a JSON sidecar holding each run's timings; a
re-run re-uses every complete run file whose stored configuration matches (its recorded timings
are reported again, marked ``reused``); an incomplete or mismatching file is simulated again from
scratch.  Results: ``benchmarks/results/error.json`` and ``error.png`` (``--quick``: inside the
workdir), with the machine, load average, versions, source revision, command line and seeds.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from benchmarks import common
from hopperhet.io.jsonable import to_jsonable

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
FINE_DT = 0.01
LENGTH_DT = 0.05

FULL = dict(n=1000, vf=2.05, scene=[], discard=50.0, seeds=[1, 2, 3, 4, 5], lengths=[25.0, 50.0, 100.0, 200.0],
            dt_snaps=[0.01, 0.02, 0.05, 0.1, 0.2, 0.5], fine_length=100.0, fine_seed=100, origin_spacing=1.0)
#: CI form: the test suite's small hopper (N = 300, W = 15; D = 6.5 shares the compiled kernels of
#: tests/test_hopper.py's D = 5), a short warm-up and short records
QUICK = dict(n=300, vf=None, scene=["hopper.width=15", "hopper.opening=6.5"], discard=5.0, seeds=[1, 2],
             lengths=[5.0, 10.0], dt_snaps=[0.01, 0.02, 0.05, 0.1, 0.2, 0.5], fine_length=10.0, fine_seed=100,
             origin_spacing=1.0)


# --------------------------------------------------------------------------- small helpers
def _floats(text: str) -> list[float]:
    return [float(v) for v in str(text).split(",") if v.strip()]


def _ints(text: str) -> list[int]:
    return [int(v) for v in str(text).split(",") if v.strip()]


def _multiple(a: float, b: float) -> int | None:
    """a / b when it is a positive integer (to 1e-9), else None."""
    q = a / b
    k = int(round(q))
    return k if k >= 1 and abs(q - k) < 1e-9 * max(1.0, q) else None


def machine_info(threads: int) -> dict:
    """CPU model, cores, load, software versions, source revision and date (the engine benchmark's
    record, :func:`benchmarks.common.machine_info`, with the thread count and matplotlib's version)."""
    info = common.machine_info()
    info["machine"]["threads"] = threads
    info["threads"] = threads
    info["versions"].update(common.package_versions(("matplotlib",)))
    return info


# --------------------------------------------------------------------------- runs (cached)
def scene_overrides(p: dict) -> list[str]:
    """--set assignments of the scene (without the run protocol)."""
    out = [f"particles.n={p['n']}", *p["scene"]]
    if p.get("vf") is not None:
        from hopperhet.calibration import opening_for_vf
        from hopperhet.config import SimulationConfig

        out.append(f"hopper.opening={opening_for_vf(p['vf'], config=SimulationConfig().with_overrides(out))!r}")
    return out


def run_config(p: dict, *, seed: int, dt_snap: float, recorded: float):
    from hopperhet.config import SimulationConfig

    return SimulationConfig().with_overrides(
        [*scene_overrides(p), f"run.total_time={p['discard'] + recorded!r}", f"run.discard_time={p['discard']!r}",
         f"run.dt_snap={dt_snap!r}", f"run.seed={seed}"])


def cli_command(p: dict, cfg, path: Path) -> str:
    """The equivalent ``hopperhet simulate`` command line."""
    sets = [s for s in scene_overrides(p) if not (p.get("vf") is not None and s.startswith("hopper.opening="))]
    sets += [f"run.total_time={cfg.run.total_time:g}", f"run.discard_time={cfg.run.discard_time:g}",
             f"run.dt_snap={cfg.run.dt_snap:g}"]
    vf = f" --vf {p['vf']:g}" if p.get("vf") is not None else ""
    return (f"HOPPERHET_THREADS=1 hopperhet simulate{vf} " + " ".join(f"--set {s}" for s in sets)
            + f" --seed {cfg.run.seed} -o {path}")


_COMPILED: set = set()


def _warm_compile(cfg, threads: int) -> float:
    """Compile (or load from Taichi's cache) the scene's kernels once, so run timings exclude it."""
    from hopperhet.simulation import Simulation

    key = (cfg.particles.n, cfg.hopper.width, cfg.hopper.opening)
    if key in _COMPILED:
        return 0.0
    t0 = time.perf_counter()
    warm = Simulation(cfg, threads=threads)
    warm.start()
    warm.engine.run(0.0, 1)
    warm.engine.synchronise(0.0)
    del warm
    _COMPILED.add(key)
    return time.perf_counter() - t0


def ensure_run(workdir: Path, name: str, p: dict, cfg, threads: int, log=print) -> dict:
    """The run file ``workdir/name.h5`` for ``cfg``, simulated unless a complete matching one exists.

    Returns its record: path, command, reused, and the timings (from the sidecar when re-used).
    """
    from hopperhet.simulation import is_complete, read_config, run_simulation

    path = workdir / f"{name}.h5"
    side = workdir / f"{name}.json"
    if path.exists() and side.exists():
        try:
            rec = json.loads(side.read_text())
            # the configuration as read back by this code: fields added since keep their defaults
            if is_complete(path) and read_config(path) == cfg:
                rec["reused"] = True
                log(f"  re-using {path}")
                return rec
        except (OSError, ValueError, KeyError):
            pass
    compile_s = _warm_compile(cfg, threads)
    log(f"  simulating {path} (seed {cfg.run.seed}, dt_snap {cfg.run.dt_snap:g}, T {cfg.run.total_time:g}) ...")
    marks = []  # (sim time, wall, cpu) after each batch of events

    def progress(pr):
        marks.append((pr.time, time.perf_counter(), time.process_time()))

    load0 = list(os.getloadavg())
    w0, c0 = time.perf_counter(), time.process_time()
    summary = run_simulation(cfg, path, overwrite=True, threads=threads, progress=progress,
                             command_line=[sys.executable, *sys.argv])
    w1, c1 = time.perf_counter(), time.process_time()
    d = summary.to_dict()
    discard, total = cfg.run.discard_time, cfg.run.total_time
    # the first batch that ends at or after the end of the warm-up splits the run in two
    split = next((m for m in marks if m[0] >= discard), (total, w1, c1))
    t_split = min(split[0], total)
    rec_time = total - t_split
    rec = {
        "path": str(path), "name": name, "command": cli_command(p, cfg, path), "config_toml": cfg.to_toml(),
        "seed": cfg.run.seed, "dt_snap": cfg.run.dt_snap, "total_time": total, "discard_time": discard,
        "frames": d["frames"], "events_total": d["events_total"], "file_bytes": path.stat().st_size,
        "compile_wall_s": compile_s, "load_average_at_start": load0, "reused": False,
        "simulated_with": machine_info(threads)["source"],
        "simulated_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wall_s": {"total": w1 - w0, "warmup": split[1] - w0, "recorded": w1 - split[1]},
        "cpu_s": {"total": c1 - c0, "warmup": split[2] - c0, "recorded": c1 - split[2]},
        "split_time": t_split, "recorded_time_timed": rec_time,
        "flow": {k: d.get("flow", {}).get(k) for k in ("v_f", "v_f_err", "Q", "Q_err", "region", "region_source")},
    }
    rec["events_per_time_unit"] = d["events_total"] / total
    rec["wall_s_per_recorded_time"] = rec["wall_s"]["recorded"] / rec_time if rec_time > 0 else math.nan
    rec["cpu_s_per_recorded_time"] = rec["cpu_s"]["recorded"] / rec_time if rec_time > 0 else math.nan
    rec["file_mb_per_recorded_time"] = rec["file_bytes"] / 1e6 / (total - discard)
    side.write_text(json.dumps(to_jsonable(rec), indent=1))
    log(f"    {rec['wall_s']['total']:.1f} s wall, {rec['cpu_s']['total']:.1f} s CPU, "
        f"{rec['events_per_time_unit'] / 1e6:.3f} M events per time unit")
    return rec


# --------------------------------------------------------------------------- analysis
def analyse(traj, settings, threads: int):
    """run_analysis with its wall and CPU seconds."""
    from hopperhet.analysis import run_analysis

    w, c = time.perf_counter(), time.process_time()
    res = run_analysis(traj, settings, threads=threads)
    return res, time.perf_counter() - w, time.process_time() - c


def tau_curve(res) -> np.ndarray:
    """Per-r mean of tau_bar(r; t0) over the origins [nr] (NaN where no origin has a value)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(res.tau_mean, axis=0)


def errors_against(res, ref) -> dict:
    """Errors of one analysis against the reference (same r grid)."""
    tau, tau_ref = tau_curve(res), tau_curve(ref)
    ok = np.isfinite(tau) & np.isfinite(tau_ref) & (tau_ref > 0)
    rel = np.abs(tau[ok] - tau_ref[ok]) / tau_ref[ok]
    xi_ok = np.isfinite(res.xi) & np.isfinite(ref.xi)
    scale = ref.xi_star if math.isfinite(ref.xi_star) and ref.xi_star > 0 else float(np.nanmax(ref.xi))
    return {
        "tau_rel_err_max": float(rel.max()) if rel.size else math.nan,
        "tau_rel_err_max_at_r": float(ref.r[ok][int(np.argmax(rel))]) if rel.size else math.nan,
        "tau_rel_err_rms": float(np.sqrt(np.mean(rel ** 2))) if rel.size else math.nan,
        "tau_r_values_compared": int(ok.sum()),
        "tau_rel_err_by_r": np.where(ok, np.abs(tau - tau_ref) / np.where(ok, tau_ref, 1.0), np.nan),
        "xi_err_max_over_xi_star": float(np.max(np.abs(res.xi[xi_ok] - ref.xi[xi_ok])) / scale)
        if xi_ok.any() else math.nan,
        "r_c_abs_err": abs(res.r_c - ref.r_c),
        "xi_star_rel_err": abs(res.xi_star - ref.xi_star) / abs(ref.xi_star) if ref.xi_star else math.nan,
    }


def resolve_region(mode: str, fine_path: Path):
    if mode == "file":
        return None
    if mode == "reference":
        from hopperhet.io import RunFile

        with RunFile.open(fine_path) as run:
            return tuple(float(v) for v in run.parameter("analysis_region").ravel())
    from hopperhet.analysis import parse_region

    return parse_region(mode, "--region")


def sampling_study(fine: dict, p: dict, region, threads: int, log=print) -> dict:
    from hopperhet.analysis import AnalysisSettings, load_trajectory

    path = fine["path"]
    w = time.perf_counter()
    full = load_trajectory(path)
    load_ref = time.perf_counter() - w
    stride_ref = _multiple(p["origin_spacing"], FINE_DT)
    ref, ref_wall, ref_cpu = analyse(full, AnalysisSettings(region=region, stride=stride_ref), threads)
    log(f"  reference: {full.n_frames} frames, {ref.n_t0} origins, r_c = {ref.r_c:.4f} +- {ref.r_c_err:.4f}"
        f"{' (grid edge)' if at_grid_edge(ref) else ''}, "
        f"xi* = {ref.xi_star:.3f} +- {ref.xi_star_err:.3f}  ({ref_wall:.1f} s)")
    fine_times = np.array(full.times)
    del full
    rows, curves = [], {"r": ref.r, "tau_ref": tau_curve(ref), "xi_ref": ref.xi, "tau": [], "xi": []}
    for dt in p["dt_snaps"]:
        k = _multiple(dt, FINE_DT)
        w = time.perf_counter()
        traj = load_trajectory(path, frames=slice(0, None, k))
        load_s = time.perf_counter() - w
        same_times = bool(np.array_equal(traj.times, fine_times[::k]))
        stride = _multiple(p["origin_spacing"], dt)
        res, wall, cpu = analyse(traj, AnalysisSettings(region=region, stride=stride), threads)
        err = errors_against(res, ref)
        same_origins = bool(np.allclose(traj.times[res.t0_frames], fine_times[ref.t0_frames], atol=1e-9, rtol=0)) \
            if res.n_t0 == ref.n_t0 else False
        row = {"dt_snap": dt, "k": k, "frames": traj.n_frames, "stride": stride, "n_t0": res.n_t0,
               "same_times_as_fine": same_times, "same_origins_as_reference": same_origins,
               "r_c": res.r_c, "r_c_err": res.r_c_err, "r_c_grid": res.r_c_grid, "r_c_at_grid_edge": at_grid_edge(res),
               "xi_star": res.xi_star, "xi_star_err": res.xi_star_err, "tau_c_mean": res.tau_c_mean,
               "load_wall_s": load_s, "analysis_wall_s": wall, "analysis_cpu_s": cpu,
               **{key: v for key, v in err.items() if key != "tau_rel_err_by_r"},
               "tau_rel_err_by_r": err["tau_rel_err_by_r"]}
        rows.append(row)
        curves["tau"].append(tau_curve(res))
        curves["xi"].append(res.xi)
        log(f"  dt_snap {dt:g}: {traj.n_frames} frames, r_c = {res.r_c:.4f}, xi* = {res.xi_star:.3f}, "
            f"tau err max {err['tau_rel_err_max']:.2e}  ({wall:.1f} s)")
        del traj
    return {
        "fine_run": fine["name"], "fine_dt_snap": FINE_DT, "recorded_time": fine["total_time"] - fine["discard_time"],
        "origin_spacing": p["origin_spacing"], "region": ref.region,
        "reference": {"frames": len(fine_times), "stride": stride_ref, "n_t0": ref.n_t0, "r_c": ref.r_c,
                      "r_c_err": ref.r_c_err, "r_c_grid": ref.r_c_grid,
                      "r_c_at_grid_edge": at_grid_edge(ref), "r_grid": list(ref.r[[0, -1]]), "xi_star": ref.xi_star,
                      "xi_star_err": ref.xi_star_err, "tau_c_mean": ref.tau_c_mean, "v_f_mean": ref.v_f_mean,
                      "n_disks_in_A_mean": ref.n_disks_in_A_mean, "load_wall_s": load_ref,
                      "analysis_wall_s": ref_wall, "analysis_cpu_s": ref_cpu},
        "rows": rows, "curves": curves,
    }


#: r values at which the spread of xi(r) and tau_bar(r) over seeds is reported
PROBE_R = (0.25, 0.5, 1.0, 1.5)


def at_grid_edge(res) -> bool:
    """True when the grid maximum of xi(r) is the first or last r: r_c is then not resolved."""
    return bool(math.isfinite(res.r_c_grid) and (res.r_c_grid <= res.r[0] + 1e-9 or res.r_c_grid >= res.r[-1] - 1e-9))


def _spread(values: np.ndarray) -> dict:
    """mean, std (ddof 1), SE over the first axis (runs), ignoring NaN."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        n = np.sum(np.isfinite(values), axis=0)
        mean = np.nanmean(values, axis=0)
        std = np.where(n > 1, np.nanstd(values, axis=0, ddof=1), np.nan)
    return {"n": n, "mean": mean, "std": std, "se": std / np.sqrt(np.maximum(n, 1))}


def _median(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=np.float64)
    return float(np.nanmedian(values)) if np.isfinite(values).any() else math.nan


def length_study(runs: list[dict], p: dict, region, threads: int, log=print) -> dict:
    from hopperhet.analysis import AnalysisSettings, load_trajectory

    settings = AnalysisSettings(region=region)
    per_run, curves = [], {}
    for run in runs:
        for T in p["lengths"]:
            n = _multiple(T, run["dt_snap"]) + 1
            w = time.perf_counter()
            traj = load_trajectory(run["path"], frames=slice(0, n))
            load_s = time.perf_counter() - w
            res, wall, cpu = analyse(traj, settings, threads)
            per_run.append({"seed": run["seed"], "length": T, "frames": traj.n_frames, "n_t0": res.n_t0,
                            "region": res.region, "r_c": res.r_c, "r_c_err": res.r_c_err, "r_c_grid": res.r_c_grid,
                            "r_c_at_grid_edge": at_grid_edge(res), "xi_star": res.xi_star,
                            "xi_star_err": res.xi_star_err, "tau_c_mean": res.tau_c_mean, "v_f_mean": res.v_f_mean,
                            "load_wall_s": load_s, "analysis_wall_s": wall, "analysis_cpu_s": cpu})
            curves[(run["seed"], T)] = (res.r, res.xi, res.xi_err, tau_curve(res))
            log(f"  seed {run['seed']} T {T:g}: r_c = {res.r_c:.4f} +- {res.r_c_err:.4f}"
                f"{' (grid edge)' if at_grid_edge(res) else ''}, xi* = {res.xi_star:.3f} +- {res.xi_star_err:.3f}"
                f"  ({wall:.1f} s)")
            del traj
    r_grid = settings.r_values()
    probe_idx = {f"{rp:g}": int(np.argmin(np.abs(r_grid - rp))) for rp in PROBE_R}
    rows = []
    for T in p["lengths"]:
        sel = [r for r in per_run if r["length"] == T]
        row = {"length": T, "n_runs": len(sel),
               "analysis_wall_s_mean": float(np.mean([r["analysis_wall_s"] for r in sel])),
               "r_c_at_grid_edge": int(sum(r["r_c_at_grid_edge"] for r in sel))}
        for q in ("r_c", "xi_star"):
            v = np.array([r[q] for r in sel], dtype=np.float64)
            e = np.array([r[f"{q}_err"] for r in sel], dtype=np.float64)
            fin = v[np.isfinite(v)]
            row[f"{q}_n_finite"] = int(fin.size)
            row[f"{q}_mean"] = float(fin.mean()) if fin.size else math.nan
            row[f"{q}_std"] = float(fin.std(ddof=1)) if fin.size > 1 else math.nan
            row[f"{q}_se"] = row[f"{q}_std"] / math.sqrt(fin.size) if fin.size > 1 else math.nan
            row[f"{q}_jackknife_mean"] = float(np.nanmean(e)) if np.isfinite(e).any() else math.nan
        xi = _spread(np.array([curves[(r["seed"], T)][1] for r in sel], dtype=np.float64))
        xi_jk = _spread(np.array([curves[(r["seed"], T)][2] for r in sel], dtype=np.float64))["mean"]
        tau = _spread(np.array([curves[(r["seed"], T)][3] for r in sel], dtype=np.float64))
        with np.errstate(invalid="ignore", divide="ignore"):
            xi_rel, tau_rel = xi["std"] / xi["mean"], tau["std"] / tau["mean"]
        row["xi_rel_std_median_over_r"] = _median(xi_rel)
        row["tau_rel_std_median_over_r"] = _median(tau_rel)
        row["xi_at_r"] = {k: {"r": float(r_grid[i]), "mean": xi["mean"][i], "std": xi["std"][i], "se": xi["se"][i],
                              "rel_std": xi_rel[i], "jackknife_mean": xi_jk[i]} for k, i in probe_idx.items()}
        row["tau_at_r"] = {k: {"r": float(r_grid[i]), "mean": tau["mean"][i], "std": tau["std"][i],
                               "rel_std": tau_rel[i]} for k, i in probe_idx.items()}
        # truncation bias: the same seed's record at T against its longest record (paired), mean over seeds
        t_max = p["lengths"][-1]
        with np.errstate(invalid="ignore", divide="ignore"):
            d_tau = np.array([curves[(r["seed"], T)][3] / curves[(r["seed"], t_max)][3] - 1.0 for r in sel])
            d_xi = np.array([curves[(r["seed"], T)][1] / curves[(r["seed"], t_max)][1] - 1.0 for r in sel])
        long = {x["seed"]: x for x in per_run if x["length"] == t_max}
        bias = {"tau_rel": _spread(d_tau), "xi_rel": _spread(d_xi)}
        row["bias_vs_longest"] = {
            "tau_rel_median_over_r": _median(bias["tau_rel"]["mean"]),
            "xi_rel_median_over_r": _median(bias["xi_rel"]["mean"]),
            "tau_rel_at_r": {k: {"mean": bias["tau_rel"]["mean"][i], "se": bias["tau_rel"]["se"][i]}
                             for k, i in probe_idx.items()},
            "xi_rel_at_r": {k: {"mean": bias["xi_rel"]["mean"][i], "se": bias["xi_rel"]["se"][i]}
                            for k, i in probe_idx.items()},
            **{f"{q}_rel": (lambda v: {"mean": float(np.mean(v)), "se": float(np.std(v, ddof=1) / math.sqrt(len(v)))
                                       if len(v) > 1 else math.nan})(
                np.array([r[q] / long[r["seed"]][q] - 1.0 for r in sel], dtype=np.float64))
               for q in ("xi_star", "tau_c_mean")},
        }
        row["curves"] = {"r": r_grid, "xi_mean": xi["mean"], "xi_std": xi["std"], "xi_jackknife_mean": xi_jk,
                         "tau_mean": tau["mean"], "tau_std": tau["std"]}
        rows.append(row)
    # std = A / sqrt(T): least squares in log space with the slope fixed at -1/2 (and the free slope)
    series = {"r_c": [r["r_c_std"] for r in rows], "xi_star": [r["xi_star_std"] for r in rows],
              "xi_rel_median": [r["xi_rel_std_median_over_r"] for r in rows],
              "tau_rel_median": [r["tau_rel_std_median_over_r"] for r in rows]}
    for k in probe_idx:
        series[f"xi_rel_at_r{k}"] = [r["xi_at_r"][k]["rel_std"] for r in rows]
    fits = {}
    for q, stds in series.items():
        pts = [(r["length"], float(sd)) for r, sd in zip(rows, stds) if sd is not None and math.isfinite(sd) and sd > 0]
        if pts:
            a = float(np.exp(np.mean([math.log(sd) + 0.5 * math.log(t) for t, sd in pts])))
            slope = float(np.polyfit(np.log([t for t, _ in pts]), np.log([sd for _, sd in pts]), 1)[0]) \
                if len(pts) > 1 else math.nan
            t_long, sd_long = pts[-1]
            fits[q] = {"A": a, "free_slope": slope, "points": len(pts),
                       "A_longest": sd_long * math.sqrt(t_long), "longest_length": t_long}
    n_edge = sum(r["r_c_at_grid_edge"] for r in per_run)
    return {"dt_snap": runs[0]["dt_snap"] if runs else math.nan, "stride": settings.stride,
            "origin_spacing": settings.stride * (runs[0]["dt_snap"] if runs else math.nan),
            "r_grid": list(settings.r_grid), "seeds": [r["seed"] for r in runs], "rows": rows, "per_run": per_run,
            "r_c_at_grid_edge": {"analyses": n_edge, "of": len(per_run)},
            "r_c_resolved": n_edge <= len(per_run) // 2, "fit_std_A_over_sqrtT": fits}


def needed_lengths(length: dict, ref_values: dict) -> dict:
    """Recorded length T for a target std, from std = A / sqrt(T) with A = std sqrt(T) at the longest
    length (``length``; ``length_from_fit_all``: A fitted to every length), relative std for *_rel*.

    r_c is left out when most analyses put it at the end of the r grid (it is then not resolved
    and its spread says nothing)."""
    out = {}
    fits = length["fit_std_A_over_sqrtT"]
    targets = {"xi_rel_median": [0.02, 0.05, 0.1], "tau_rel_median": [0.01, 0.02, 0.05]}
    if length.get("r_c_resolved"):
        targets["r_c"] = [0.005, 0.01, 0.02]
    xs = ref_values.get("xi_star")
    if xs and math.isfinite(xs):
        targets["xi_star"] = [0.02 * xs, 0.05 * xs, 0.1 * xs]
    for q, ts in targets.items():
        if q in fits:
            out[q] = [{"target_std": t, "length": (fits[q]["A_longest"] / t) ** 2,
                       "length_from_fit_all": (fits[q]["A"] / t) ** 2} for t in ts]
    return out


def cost_rows(runs: list[dict]) -> list[dict]:
    keys = ("name", "seed", "dt_snap", "total_time", "discard_time", "frames", "reused", "events_per_time_unit",
            "wall_s", "cpu_s", "wall_s_per_recorded_time", "cpu_s_per_recorded_time", "file_mb_per_recorded_time",
            "load_average_at_start", "compile_wall_s", "simulated_with", "simulated_at", "command", "flow")
    return [{k: r.get(k) for k in keys} for r in runs]


def cost_summary(fine: dict, seeds: list[dict]) -> dict:
    def agg(rs, key):
        v = [r[key] for r in rs if r.get(key) is not None and math.isfinite(r[key])]
        return float(np.mean(v)) if v else math.nan

    return {
        "dt_snap_0.05": {"runs": len(seeds), "cpu_s_per_recorded_time": agg(seeds, "cpu_s_per_recorded_time"),
                         "wall_s_per_recorded_time": agg(seeds, "wall_s_per_recorded_time"),
                         "warmup_cpu_s": float(np.mean([r["cpu_s"]["warmup"] for r in seeds])) if seeds else math.nan,
                         "warmup_wall_s": float(np.mean([r["wall_s"]["warmup"] for r in seeds])) if seeds else math.nan,
                         "events_per_time_unit": agg(seeds, "events_per_time_unit"),
                         "file_mb_per_recorded_time": agg(seeds, "file_mb_per_recorded_time")},
        "dt_snap_0.01": {"runs": 1, "cpu_s_per_recorded_time": fine["cpu_s_per_recorded_time"],
                         "wall_s_per_recorded_time": fine["wall_s_per_recorded_time"],
                         "warmup_cpu_s": fine["cpu_s"]["warmup"], "warmup_wall_s": fine["wall_s"]["warmup"],
                         "events_per_time_unit": fine["events_per_time_unit"],
                         "file_mb_per_recorded_time": fine["file_mb_per_recorded_time"]},
    }


# --------------------------------------------------------------------------- output
def _f(v, fmt):
    return "nan" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def length_table(L: dict, needed: dict) -> str:
    """The run-length part of the tables: :func:`length_study`'s rows ``L`` and the lengths
    ``needed`` (:func:`needed_lengths`) for target errors."""
    e = L["r_c_at_grid_edge"]
    out = [f"Run length: {len(L['seeds'])} seeds {L['seeds']} at dt_snap = {L['dt_snap']:g}, records truncated, "
           f"origins every {L['origin_spacing']:g}; std over seeds (ddof 1), SE = std/sqrt(n), jk = mean of the "
           f"runs' jackknife errors; r_c at the end of the r grid in {e['analyses']} of {e['of']} analyses",
           "  rel std xi / tau: std over seeds / mean, median over the r grid; xi(0.5): at r = 0.5",
           f"{'T':>5} {'n':>2} {'edge':>4} {'r_c mean':>8} {'std':>7} {'jk':>7} {'xi* mean':>8} {'std':>6} "
           f"{'SE':>6} {'jk':>6} {'rel std xi':>10} {'xi(0.5)':>7} {'rel std tau':>11} {'anal. s':>7}"]
    for r in L["rows"]:
        x05 = r["xi_at_r"].get("0.5", {}).get("rel_std")
        out.append(f"{r['length']:>5g} {r['n_runs']:>2d} {r['r_c_at_grid_edge']:>4d} {_f(r['r_c_mean'], '8.4f')} "
                   f"{_f(r['r_c_std'], '7.4f')} {_f(r['r_c_jackknife_mean'], '7.4f')} {_f(r['xi_star_mean'], '8.3f')} "
                   f"{_f(r['xi_star_std'], '6.3f')} {_f(r['xi_star_se'], '6.3f')} "
                   f"{_f(r['xi_star_jackknife_mean'], '6.3f')} {_f(r['xi_rel_std_median_over_r'], '10.3f')} "
                   f"{_f(x05, '7.3f')} {_f(r['tau_rel_std_median_over_r'], '11.3f')} {r['analysis_wall_s_mean']:>7.1f}")
    out.append("  truncation bias (same seed, T against the longest record; mean over seeds): "
               "tau_R(r) median over r / at r = 0.5, xi(r) median over r, xi*")
    for r in L["rows"]:
        b = r["bias_vs_longest"]
        out.append(f"    T = {r['length']:>5g}: tau {_f(b['tau_rel_median_over_r'], '+.3f')} / "
                   f"{_f(b['tau_rel_at_r'].get('0.5', {}).get('mean'), '+.3f')}, "
                   f"xi {_f(b['xi_rel_median_over_r'], '+.3f')}, xi* {_f(b['xi_star_rel']['mean'], '+.3f')} "
                   f"+- {_f(b['xi_star_rel']['se'], '.3f')}")
    for q, f in L["fit_std_A_over_sqrtT"].items():
        name = f"rel. std of {q.replace('_rel', '')}" if "_rel" in q else f"std({q})"
        out.append(f"  {name} ~ {f['A_longest']:.4g} / sqrt(T) from T = {f['longest_length']:g} "
                   f"({f['A']:.4g} / sqrt(T) fitted to all T; free log-log slope {_f(f['free_slope'], '.2f')})")
    for q, items in needed.items():
        name = f"rel. std of {q.replace('_rel', '')}" if "_rel" in q else f"std({q})"
        out.append(f"  T for {name} = " + ", ".join(f"{i['target_std']:.3g}: {i['length']:.0f}" for i in items))
    if not L.get("r_c_resolved"):
        out.append("  r_c: not resolved (the maximum of xi(r) is at the end of the r grid), "
                   "so no length is given for it")
    return "\n".join(out)


def tables(record: dict) -> str:
    s, L, c = record["sampling"], record["run_length"], record["cost"]
    ref = s["reference"]
    edge = " [r_c AT THE END OF THE r GRID: not resolved]" if ref["r_c_at_grid_edge"] else ""
    out = [f"Sampling: one run at dt_snap = {FINE_DT} ({s['recorded_time']:g} recorded time units, seed "
           f"{record['seeds']['fine']}), subsampled; origins every {s['origin_spacing']:g} time units; "
           f"reference r_c = {ref['r_c']:.4f} +- {ref['r_c_err']:.4f} (jackknife){edge}, xi* = {ref['xi_star']:.3f} "
           f"+- {ref['xi_star_err']:.3f}",
           "  tau err: relative error of the per-r mean of tau_R over the r grid (max, at r, rms); dxi: max over r of "
           "|xi - xi_ref| / xi*_ref; * = r_c at a grid end",
           f"{'dt_snap':>7} {'frames':>6} {'tau err max':>11} {'at r':>5} {'tau err rms':>11} {'dxi/xi*':>8} "
           f"{'r_c':>8} {'|dr_c|':>8} {'xi*':>7} {'dxi*/xi*':>8} {'load s':>6} {'anal. s':>7} {'CPU s':>6}"]
    for r in s["rows"]:
        out.append(f"{r['dt_snap']:>7g} {r['frames']:>6d} {_f(r['tau_rel_err_max'], '11.2e')} "
                   f"{_f(r['tau_rel_err_max_at_r'], '5.2f')} {_f(r['tau_rel_err_rms'], '11.2e')} "
                   f"{_f(r['xi_err_max_over_xi_star'], '8.2e')} "
                   f"{_f(r['r_c'], '7.4f')}{'*' if r['r_c_at_grid_edge'] else ' '} "
                   f"{_f(r['r_c_abs_err'], '8.1e')} {_f(r['xi_star'], '7.3f')} "
                   f"{_f(r['xi_star_rel_err'], '8.1e')} {r['load_wall_s']:>6.1f} {r['analysis_wall_s']:>7.1f} "
                   f"{r['analysis_cpu_s']:>6.1f}")
    out += ["", *length_table(L, record["needed_lengths"]).splitlines()]
    out += ["", "Simulation cost (seconds; CPU = process time, wall depends on the machine's load)",
            f"{'dt_snap':>7} {'runs':>4} {'M ev/time':>9} {'warm-up CPU':>11} {'warm-up wall':>12} "
            f"{'CPU/rec. time':>13} {'wall/rec. time':>14} {'MB/rec. time':>12}"]
    for key in ("dt_snap_0.01", "dt_snap_0.05"):
        r = c[key]
        out.append(f"{key[8:]:>7} {r['runs']:>4d} {_f(r['events_per_time_unit'] / 1e6, '9.3f')} "
                   f"{_f(r['warmup_cpu_s'], '11.1f')} {_f(r['warmup_wall_s'], '12.1f')} "
                   f"{_f(r['cpu_s_per_recorded_time'], '13.3f')} {_f(r['wall_s_per_recorded_time'], '14.3f')} "
                   f"{_f(r['file_mb_per_recorded_time'], '12.2f')}")
    return "\n".join(out)


def plot(record: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s, L = record["sampling"], record["run_length"]
    cur = s["curves"]
    r = np.asarray(cur["r"], dtype=float)
    fig, ax = plt.subplots(2, 4, figsize=(20, 8.5))
    dts = [row["dt_snap"] for row in s["rows"]]
    cmap = plt.get_cmap("viridis")
    for i, (dt, xi) in enumerate(zip(dts, cur["xi"])):
        ax[0, 0].plot(r, np.asarray(xi, dtype=float), color=cmap(i / max(1, len(dts) - 1)), label=f"dt_snap {dt:g}")
    ax[0, 0].plot(r, np.asarray(cur["xi_ref"], dtype=float), "k:", lw=1, label="reference")
    ax[0, 0].set(xlabel="r", ylabel="xi(r)", title="xi(r) of the subsampled fine run")
    ax[0, 0].legend(fontsize=8)
    for key, lab, m in (("tau_rel_err_max", "tau_R: max rel. err over r", "o-"),
                        ("tau_rel_err_rms", "tau_R: rms rel. err over r", "o--"),
                        ("xi_err_max_over_xi_star", "max |dxi| / xi*", "s-"),
                        ("r_c_abs_err", "|r_c - r_c,ref|", "^-"),
                        ("xi_star_rel_err", "|dxi*| / xi*", "v-")):
        ys = np.array([row[key] if row[key] is not None else np.nan for row in s["rows"]], dtype=float)
        keep = np.isfinite(ys) & (ys > 0)
        ax[0, 1].plot(np.array(dts)[keep], ys[keep], m, label=lab)
    ref = s["reference"]
    if ref["r_c_err"]:
        ax[0, 1].axhline(ref["r_c_err"], color="C3", ls=":", label="jackknife err of r_c,ref")
    if ref["xi_star_err"] and ref["xi_star"]:
        ax[0, 1].axhline(ref["xi_star_err"] / ref["xi_star"], color="C4", ls=":", label="jackknife err xi*/xi*")
    ax[0, 1].set(xscale="log", yscale="log", xlabel="dt_snap", ylabel="error against dt_snap = 0.01",
                 title="sampling error (same trajectory, same origins)")
    ax[0, 1].legend(fontsize=7)
    ax[0, 2].plot(dts, [row["analysis_wall_s"] for row in s["rows"]], "o-", label="analysis wall")
    ax[0, 2].plot(dts, [row["analysis_cpu_s"] for row in s["rows"]], "s--", label="analysis CPU")
    ax[0, 2].plot(dts, [row["load_wall_s"] for row in s["rows"]], "^:", label="load wall")
    ax[0, 2].set(xscale="log", yscale="log", xlabel="dt_snap", ylabel="seconds",
                 title=f"analysis time ({s['recorded_time']:g} time units recorded)")
    ax[0, 2].legend(fontsize=8)
    seeds = L["seeds"]
    Ts = [row["length"] for row in L["rows"]]
    for i, row in enumerate(L["rows"]):
        cv = row["curves"]
        rr = np.asarray(cv["r"], dtype=float)
        m, sd = np.asarray(cv["xi_mean"], dtype=float), np.asarray(cv["xi_std"], dtype=float)
        col = cmap(i / max(1, len(Ts) - 1))
        ax[1, 0].plot(rr, m, color=col, label=f"T = {row['length']:g}")
        ax[1, 0].fill_between(rr, m - sd, m + sd, color=col, alpha=0.15)
    ax[1, 0].set(xlabel="r", ylabel="xi(r)", title=f"xi(r): mean +- std over {len(seeds)} seeds")
    ax[1, 0].legend(fontsize=8)
    a = ax[1, 1]
    for j, sd in enumerate(seeds):
        pts = [(x["length"], x["xi_star"]) for x in L["per_run"] if x["seed"] == sd and x["xi_star"] is not None]
        if pts:
            a.plot(*zip(*pts), "o-", color=f"C{j}", alpha=0.6, ms=3, lw=0.8, label=f"seed {sd}")
    a.errorbar(Ts, [row["xi_star_mean"] for row in L["rows"]],
               yerr=[row["xi_star_se"] if row["xi_star_se"] is not None else 0 for row in L["rows"]],
               fmt="ks-", capsize=3, label="mean +- SE")
    a.set(xscale="log", xlabel="recorded length T", ylabel="xi*",
          title="xi* per seed" + ("" if L.get("r_c_resolved") else " (r_c at the r-grid end: xi* = xi(r_max))"))
    a.legend(fontsize=7)
    Ta = np.asarray(Ts, dtype=float)
    fits = L["fit_std_A_over_sqrtT"]
    series = [("xi_star", "std(xi*) / mean", [(row["xi_star_std"], row["xi_star_mean"]) for row in L["rows"]]),
              ("xi_rel_median", "rel. std of xi(r), median over r",
               [(row["xi_rel_std_median_over_r"], 1.0) for row in L["rows"]]),
              ("xi_rel_at_r0.5", "rel. std of xi(0.5)",
               [(row["xi_at_r"].get("0.5", {}).get("rel_std"), 1.0) for row in L["rows"]]),
              ("tau_rel_median", "rel. std of tau_R(r), median over r",
               [(row["tau_rel_std_median_over_r"], 1.0) for row in L["rows"]])]
    if L.get("r_c_resolved"):
        series.insert(0, ("r_c", "std(r_c) / mean", [(row["r_c_std"], row["r_c_mean"]) for row in L["rows"]]))
    for j, (key, lab, vals) in enumerate(series):
        ys = np.array([v / m if v is not None and m else np.nan for v, m in vals], dtype=float)
        ax[1, 2].plot(Ta, ys, "o-", color=f"C{j}", label=lab)
        if key in fits:
            scale = 1.0
            if key in ("xi_star", "r_c"):
                scale = vals[-1][1] or 1.0
            ax[1, 2].plot(Ta, fits[key]["A_longest"] / np.sqrt(Ta) / scale, "--", color=f"C{j}", lw=0.8)
    jk = np.array([(row["xi_star_jackknife_mean"] or np.nan) / (row["xi_star_mean"] or np.nan) for row in L["rows"]])
    ax[1, 2].plot(Ta, jk, "k:", label="mean jackknife err(xi*) / xi*")
    ax[1, 2].set(xscale="log", yscale="log", xlabel="recorded length T", ylabel="relative spread over seeds",
                 title="statistical error (dashed: A / sqrt(T) through the longest T)")
    ax[1, 2].legend(fontsize=7)
    for j, (lab, get) in enumerate((("tau_R(r), median over r", lambda b: b["tau_rel_median_over_r"]),
                                    ("tau_R(0.5)", lambda b: b["tau_rel_at_r"].get("0.5", {}).get("mean")),
                                    ("xi(r), median over r", lambda b: b["xi_rel_median_over_r"]),
                                    ("xi*", lambda b: b["xi_star_rel"]["mean"]),
                                    ("<tau_R^c>", lambda b: b["tau_c_mean_rel"]["mean"]))):
        ys = np.array([get(row["bias_vs_longest"]) for row in L["rows"]], dtype=float)
        ax[1, 3].plot(Ta, ys, "o-", color=f"C{j}", label=lab)
    ax[1, 3].axhline(0, color="k", lw=0.5)
    ax[1, 3].set(xscale="log", xlabel="recorded length T", ylabel="mean over seeds of X(T) / X(T_max) - 1",
                 title="truncation bias against the longest record")
    ax[1, 3].legend(fontsize=7)
    for i, row in enumerate(s["rows"]):
        ys = np.asarray(row["tau_rel_err_by_r"], dtype=float)
        ax[0, 3].plot(r, ys, color=cmap(i / max(1, len(dts) - 1)), label=f"dt_snap {row['dt_snap']:g}")
    ax[0, 3].set(yscale="log", xlabel="r", ylabel="|tau - tau_ref| / tau_ref", title="tau_R(r) error by r")
    ax[0, 3].legend(fontsize=7)
    from matplotlib.ticker import NullFormatter

    for a, ticks in ((ax[0, 1], dts), (ax[0, 2], dts), (ax[1, 1], Ts), (ax[1, 2], Ts), (ax[1, 3], Ts)):
        a.set_xticks(ticks)
        a.set_xticklabels([f"{t:g}" for t in ticks])
        a.xaxis.set_minor_formatter(NullFormatter())
    fig.suptitle(record["benchmark"], fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------- main
def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the small CI form (N = 300, short records, 2 seeds)")
    ap.add_argument("--workdir", type=Path, default=None, help="run files (re-used when complete and matching)")
    ap.add_argument("--vf", type=float, default=None, help="target flow velocity (opening from the calibration)")
    ap.add_argument("--discard", type=float, default=None, help="warm-up discarded (run.discard_time)")
    ap.add_argument("--seeds", type=_ints, default=None)
    ap.add_argument("--lengths", type=_floats, default=None, help="recorded lengths T of the run-length study")
    ap.add_argument("--dt-snaps", type=_floats, default=None, help="multiples of 0.01")
    ap.add_argument("--fine-length", type=float, default=None, help="recorded length of the dt_snap = 0.01 run")
    ap.add_argument("--fine-seed", type=int, default=None)
    ap.add_argument("--origin-spacing", type=float, default=None, help="time between origins, sampling study")
    ap.add_argument("--region", default="reference", help="reference | file | x0,x1,y0,y1")
    ap.add_argument("--threads", type=int, default=None,
                    help="Taichi threads (default: $HOPPERHET_THREADS, else all cores; "
                    "run with HOPPERHET_THREADS=1)")
    ap.add_argument("--output", type=Path, default=None)
    ap.add_argument("--plot", type=Path, default=None)
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    return ap.parse_args(argv)


def params(args) -> dict:
    p = dict(QUICK if args.quick else FULL)
    for key, val in (("vf", args.vf), ("discard", args.discard), ("seeds", args.seeds), ("lengths", args.lengths),
                     ("dt_snaps", args.dt_snaps), ("fine_length", args.fine_length), ("fine_seed", args.fine_seed),
                     ("origin_spacing", args.origin_spacing)):
        if val is not None:
            p[key] = val
    if args.vf is not None and args.quick:
        p["scene"] = [s for s in p["scene"] if not s.startswith("hopper.opening=")]
    problems = []
    for dt in p["dt_snaps"]:
        if _multiple(dt, FINE_DT) is None:
            problems.append(f"dt_snap {dt:g} is not a multiple of {FINE_DT}")
        elif _multiple(p["origin_spacing"], dt) is None:
            problems.append(f"origin spacing {p['origin_spacing']:g} is not a multiple of dt_snap {dt:g}")
    if FINE_DT not in p["dt_snaps"]:
        problems.append(f"--dt-snaps must include {FINE_DT} (the reference's own sampling)")
    if _multiple(p["fine_length"], p["origin_spacing"]) is None:
        problems.append("--fine-length must be a multiple of --origin-spacing")
    for T in p["lengths"]:
        if _multiple(T, LENGTH_DT) is None:
            problems.append(f"length {T:g} is not a multiple of {LENGTH_DT}")
    if len(p["seeds"]) < 2:
        problems.append("--seeds needs at least two seeds for a spread")
    if problems:
        raise SystemExit("bench_error.py: " + "; ".join(problems))
    p["dt_snaps"] = sorted(p["dt_snaps"])
    p["lengths"] = sorted(p["lengths"])
    return p


def main(argv=None) -> dict:
    """Run the benchmark; returns the record written to the JSON file."""
    args = parse_args(argv)
    log = (lambda *a, **k: None) if args.quiet else (lambda *a, **k: print(*a, **k, flush=True))
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    p = params(args)
    workdir = args.workdir or ROOT / "out" / ("bench_error_quick" if args.quick else "bench_error")
    workdir.mkdir(parents=True, exist_ok=True)
    results_dir = workdir if args.quick else HERE / "results"
    output = args.output or results_dir / ("error_quick.json" if args.quick else "error.json")
    plot_path = args.plot or output.with_suffix(".png")
    t_start = time.perf_counter()
    from hopperhet.runtime import ensure_taichi

    threads = ensure_taichi(args.threads)  # None: a live runtime's count, else $HOPPERHET_THREADS, else all cores
    info = machine_info(threads)
    log(f"bench_error: {'quick' if args.quick else 'full'} form, workdir {workdir}, {threads} thread(s)")
    log("runs:")
    fine_cfg = run_config(p, seed=p["fine_seed"], dt_snap=FINE_DT, recorded=p["fine_length"])
    fine = ensure_run(workdir, f"fine_seed{p['fine_seed']}_dt{FINE_DT:g}_T{fine_cfg.run.total_time:g}", p, fine_cfg,
                      threads, log)
    seed_runs = []
    for sd in p["seeds"]:
        cfg = run_config(p, seed=sd, dt_snap=LENGTH_DT, recorded=max(p["lengths"]))
        seed_runs.append(ensure_run(workdir, f"seed{sd}_dt{LENGTH_DT:g}_T{cfg.run.total_time:g}", p, cfg, threads, log))
    region = resolve_region(args.region, Path(fine["path"]))
    log(f"analysis region: {region if region is not None else 'each file its own'}")
    log("sampling study:")
    sampling = sampling_study(fine, p, region, threads, log)
    log("run-length study:")
    length = length_study(seed_runs, p, region, threads, log)
    cost = cost_summary(fine, seed_runs)
    scene = scene_overrides(p)
    record = {
        "benchmark": (f"hopperhet run time against error: hopper, {' '.join(scene)}"
                      + (f" (v_f = {p['vf']:g} from the shipped calibration)" if p.get("vf") is not None else "")
                      + f", run.discard_time = {p['discard']:g}, other parameters the paper's"),
        "form": "quick" if args.quick else "full",
        "command": "HOPPERHET_THREADS={} {} -m benchmarks.bench_error {}".format(
            threads, sys.executable, " ".join(sys.argv[1:] if argv is None else argv)).rstrip(),
        "parameters": p, "scene_overrides": scene, "workdir": str(workdir),
        "seeds": {"fine": p["fine_seed"], "run_length": p["seeds"]},
        "analysis_region": region if region is not None else "each run file's own",
        **info,
        "runs": cost_rows([fine, *seed_runs]),
        "cost": cost,
        "sampling": sampling,
        "run_length": length,
        "needed_lengths": needed_lengths(length, sampling["reference"]),
    }
    record["load_average_at_end"] = list(os.getloadavg())
    record["bench_wall_s"] = time.perf_counter() - t_start
    record = to_jsonable(record)
    record["table"] = tables(record)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_suffix(output.suffix + ".tmp")
    tmp.write_text(json.dumps(record, indent=1))
    tmp.replace(output)
    if not args.no_plot:
        plot(record, plot_path)
        record["plot"] = str(plot_path)
    log("")
    log(record["table"])
    log(f"\nwrote {output}" + ("" if args.no_plot else f" and {plot_path}"))
    return record


if __name__ == "__main__":
    main()
    raise SystemExit(0)
