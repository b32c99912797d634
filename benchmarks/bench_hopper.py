"""Benchmark of the paper's hopper runs: N = 1000, T = 1000 (first 500 discarded), at v_f = 0.45, 1.13, 2.05.

    python -m benchmarks.bench_hopper [--time 1000] [--discard T/2] [--vf 0.45,1.13,2.05]
                                      [--threads 1] [--keep DIR] [-o RESULTS.json]

Each run is a fresh child process (its own Taichi runtime, so peak memory is its own):

1. the opening D comes from the shipped calibration table (:func:`hopperhet.calibration.opening_for_vf`);
2. the engine's kernels are compiled first on a throw-away simulation of the same scene
   (timed as ``compile_s``), so the run's wall time and event rate exclude compilation;
3. :func:`hopperhet.simulation.run_simulation` writes the run file; recorded are the wall
   time and the process CPU time (a shared machine inflates the first, not the second),
   events popped and events per second and per CPU second, simulated time per wall second, the peak
   resident memory (``ru_maxrss``), the run file's size, and the run's own flow measurement
   (v_f, Q) against the target.

Results go to ``benchmarks/results/hopper.json`` (``hopper_T<time>.json`` for a shorter
``--time``), with the machine, the load average when each run started (the machine may be
shared) and the versions.  Run files are deleted unless ``--keep DIR``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time

from benchmarks.common import ROOT, module_command

HERE = os.path.dirname(os.path.abspath(__file__))


def child(vf: float, total_time: float, discard_time: float, out_path: str, threads: int | None) -> dict:
    """One timed run in this (fresh) process."""
    t0 = time.perf_counter()
    from hopperhet.calibration import opening_for_vf
    from hopperhet.config import SimulationConfig
    from hopperhet.simulation import Simulation, run_simulation

    opening = opening_for_vf(vf)
    cfg = SimulationConfig().with_overrides([f"hopper.opening={opening!r}", f"run.total_time={total_time!r}",
                                             f"run.discard_time={discard_time!r}"])
    t_import = time.perf_counter()
    warm = Simulation(cfg, threads=threads)  # compiles every kernel; the run below re-uses them
    warm.start()
    warm.engine.run(0.0, 1)
    warm.engine.synchronise(0.0)
    del warm
    t_compiled = time.perf_counter()
    cpu0 = time.process_time()
    summary = run_simulation(cfg, out_path, overwrite=True, threads=threads)
    cpu_run = time.process_time() - cpu0
    t_end = time.perf_counter()
    d = summary.to_dict()
    flow = d.get("flow", {})
    return {
        "v_f_target": vf, "opening": opening, "n": cfg.particles.n, "total_time": total_time,
        "discard_time": discard_time, "frames": d["frames"],
        "wall_s": {"import": t_import - t0, "compile": t_compiled - t_import, "run": summary.wall_seconds,
                   "total": t_end - t0},
        "cpu_s": {"run": cpu_run},
        "events_total": d["events_total"], "events_per_second": d["events_per_second"],
        "events_per_cpu_second": d["events_total"] / cpu_run if cpu_run > 0 else None,
        "events_per_time_unit": d["events_total"] / total_time,
        "time_units_per_wall_second": total_time / summary.wall_seconds,
        "events": d["events"],
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
        "file_bytes": os.path.getsize(out_path),
        "deepest_overlap": d["deepest_overlap"],
        "measured": {k: flow.get(k) for k in ("v_f", "v_f_err", "Q", "Q_err", "region", "region_source")}
                    | {"steady_onset": (flow.get("steady_onset") or {}).get("onset")},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--time", type=float, default=1000.0, help="total time of each run (paper: 1000)")
    ap.add_argument("--discard", type=float, default=None, help="discarded start (default: half of --time)")
    ap.add_argument("--vf", default="0.45,1.13,2.05", help="target flow velocities, comma-separated")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--keep", default=None, help="keep the run files in this folder")
    ap.add_argument("-o", "--output", default=None, help="results JSON")
    ap.add_argument("--child", nargs=2, metavar=("VF", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    discard = 0.5 * args.time if args.discard is None else args.discard
    if args.child:
        print("RESULT " + json.dumps(child(float(args.child[0]), args.time, discard, args.child[1], args.threads)))
        return 0
    targets = [float(v) for v in args.vf.replace(",", " ").split()]
    out = args.output or os.path.join(HERE, "results", "hopper.json" if args.time == 1000.0
                                      else f"hopper_T{args.time:g}.json")
    # absolute: the children run in ROOT
    folder = os.path.abspath(args.keep) if args.keep else tempfile.mkdtemp(prefix="bench_hopper_")
    os.makedirs(folder, exist_ok=True)
    runs = []
    for vf in targets:
        path = os.path.join(folder, f"hopper_vf{vf:g}.h5")
        cmd = module_command("bench_hopper", "--child", vf, path, "--time", args.time, "--discard", discard,
                             *(["--threads", args.threads] if args.threads else []))
        load = os.getloadavg()
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=str(ROOT))
        if proc.returncode != 0:
            runs.append({"v_f_target": vf, "error": proc.stderr[-2000:]})
            print(f"v_f = {vf:g}: failed\n{proc.stderr[-2000:]}", file=sys.stderr)
            continue
        res = json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1][7:])
        res["load_average_at_start"] = load
        res["child_wall_s"] = time.perf_counter() - t0
        runs.append(res)
        m = res["measured"]
        print(f"v_f = {vf:g} (D = {res['opening']:.3f}): {res['wall_s']['run']:.1f} s, "
              f"{res['events_per_second'] / 1e6:.3f} M events/s, {res['events_per_time_unit'] / 1e6:.2f} M events "
              f"per time unit, {res['peak_rss_gb']:.2f} GB, {res['file_bytes'] / 1e6:.1f} MB; measured v_f = "
              f"{m['v_f']:.3g} +- {m['v_f_err']:.2g}, Q = {m['Q']:.3g}")
        if not args.keep:
            os.remove(path)
    if not args.keep:
        os.rmdir(folder)
    from hopperhet.io.provenance import package_versions

    result = {
        "benchmark": f"hopperhet hopper runs, N = 1000, T = {args.time:g} (first {discard:g} discarded), "
                     "opening from the shipped calibration table",
        "paper_protocol": args.time == 1000.0,
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpu_count": os.cpu_count(), "threads": args.threads or os.environ.get("HOPPERHET_THREADS")},
        "versions": package_versions(),
        "runs": runs,
    }
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as fh:
        json.dump(result, fh, indent=2)
        fh.write("\n")
    print(f"wrote {out}")
    return 0 if all("error" not in r for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
