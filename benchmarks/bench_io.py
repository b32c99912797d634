"""Benchmark of the run file's per-synchronisation cost: a frame, and a checkpoint.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_io [--sizes 1000,10000] [--syncs 400]
                                                      [--out benchmarks/results/io.json]

For each N the box scene is built (N disks at area fraction 0.7), a run file is created the
way ``run_simulation`` creates it, and the writer (``hopperhet.simulation._Runner``) is
driven through ``--syncs`` synchronisations without moving the disks, so only I/O is timed:

* ``frame_us``: one recorded snapshot (``TrajectoryFile.append_frame``: positions,
  velocities, per-disk and scene observables, flushed), the cost paid at every dt_snap;
* ``checkpoint_us``: one restart point (engine state to NumPy, the run history appended,
  the two-slot checkpoint written and flushed twice), the cost paid every
  ``run.checkpoint_interval``; measured at the end of the run, when the history is longest.

Divide by the wall time between synchronisations (events per dt_snap over the event rate)
to get the overhead of ``run.checkpoint_interval = 0`` (a checkpoint at every snapshot).
Results go to ``benchmarks/results/io.json`` with the machine and versions.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import box_overrides, machine_info

HERE = Path(__file__).resolve().parent


def measure(n: int, syncs: int, folder: str) -> dict:
    from hopperhet.config import SimulationConfig
    from hopperhet.simulation import Simulation, _create_file, _Runner

    cfg = SimulationConfig().with_overrides([*box_overrides(n, 0.7), "run.checkpoint_interval=1e9"])
    sim = Simulation(cfg)
    sim.start()
    f, prov = _create_file(Path(folder) / f"io_{n}.h5", sim, True, None)
    runner = _Runner(sim, f, prov, None)
    info = sim.engine.synchronise(0.0)
    frame_s = []
    with f:
        for k in range(1, syncs + 1):
            t0 = time.perf_counter()
            runner.sync(k, info, final=False)  # appends a frame (no checkpoint: the interval is huge)
            frame_s.append(time.perf_counter() - t0)
        ckpt_s = []
        for _ in range(20):
            t0 = time.perf_counter()
            runner.checkpoint(syncs - 1)  # the history holds syncs entries
            ckpt_s.append(time.perf_counter() - t0)
        size = os.path.getsize(f.path)
    frame_s.sort()
    ckpt_s.sort()
    return {"n": n, "syncs": syncs, "frame_us": {"median": 1e6 * frame_s[len(frame_s) // 2], "min": 1e6 * frame_s[0]},
            "checkpoint_us": {"median": 1e6 * ckpt_s[len(ckpt_s) // 2], "min": 1e6 * ckpt_s[0]},
            "history_length": syncs, "file_bytes": size}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,10000")
    ap.add_argument("--syncs", type=int, default=400)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "io.json")
    args = ap.parse_args(argv)
    from hopperhet.runtime import ensure_taichi

    ensure_taichi(1)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for n in (int(s) for s in args.sizes.split(",")):
            r = measure(n, args.syncs, folder)
            rows.append(r)
            print(f"N = {n:>6}: frame {r['frame_us']['median']:8.0f} us, checkpoint {r['checkpoint_us']['median']:8.0f} us "
                  f"(median; history {r['history_length']} long)")
    out = {"benchmark": "run file cost per synchronisation (frame) and per checkpoint", **machine_info(),
           "command": " ".join(sys.argv), "results": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0 if all(math.isfinite(r["checkpoint_us"]["median"]) for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
