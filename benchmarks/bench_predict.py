"""Where the time of an event goes as N grows: one prediction and one calendar update, cache-warm and cold.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_predict [--sizes 1000,10000,100000]
                                                           [--count 200000] [--out PATH]

For each N the benchmark's box (area fraction 0.7, gravity, mu = 0.8; as ``bench_engine.py``)
is run to t = 0.5 and synchronised; then :meth:`EventEngine.repredict` re-predicts ``--count``
disks, timed kernel by kernel (the prediction, then the calendar update), in two orders:

* ``sequential``: disks 0, 1, 2, ... (neighbouring disks are neighbours in memory, the
  hardware prefetches; the cost of the arithmetic);
* ``random``: disks drawn uniformly, as the event loop meets them (each prediction finds the
  disk, its cells and its neighbours cold once N disks no longer fit the caches).

Right after a synchronisation re-predicting changes no event, so the calendar update here
stops early at the leaf, as it does for a partner whose event did not win; the event loop's
update of the disk just popped replays its whole path to the root, and costs more.  An event
of the dense box costs about two predictions and two calendar updates plus the collision
itself; comparing N = 1e5 with 1e3 shows which part grows.  Each N runs in a fresh child
process.  Results go to ``benchmarks/results/predict.json`` with the machine and versions.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from benchmarks.common import ROOT, box_simulation, machine_info, module_command, warm_up

HERE = Path(__file__).resolve().parent


def child(n: int, count: int) -> dict:
    import numpy as np

    sim = box_simulation(n, 0.7, [])
    sim.start()
    e = sim.engine
    _, t = warm_up(e, 0.5)
    orders = {"sequential": (np.arange(count) % n).astype(np.int32),
              "random": np.random.default_rng(1).integers(0, n, count).astype(np.int32)}
    e.repredict(orders["random"][:100])  # compiles both kernels
    out = {"n": n, "count": count, "cells": e.n_cells, "cell_capacity": e.cap}
    for name, order in orders.items():
        best_p = best_c = float("inf")
        for _ in range(3):
            a = time.perf_counter()
            e._predict_listed(t, order)
            b = time.perf_counter()
            e._calendar_listed(order)
            c = time.perf_counter()
            best_p, best_c = min(best_p, b - a), min(best_c, c - b)
        out[name] = {"predict_ns": 1e9 * best_p / count, "calendar_ns": 1e9 * best_c / count}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--count", type=int, default=200_000)
    ap.add_argument("--out", default=str(HERE / "results" / "predict.json"))
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print("RESULT " + json.dumps(child(args.child, args.count)))
        return 0
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        cmd = module_command("bench_predict", "--child", n, "--count", args.count)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, HOPPERHET_THREADS="1"),
                              cwd=str(ROOT))
        if proc.returncode != 0:
            print(proc.stderr[-3000:], file=sys.stderr)
            return 1
        row = json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1][7:])
        rows.append(row)
        print(f"N = {n:>6d}: prediction {row['sequential']['predict_ns']:6.1f} ns in disk order, "
              f"{row['random']['predict_ns']:6.1f} ns in random order; calendar update "
              f"{row['sequential']['calendar_ns']:5.1f} / {row['random']['calendar_ns']:5.1f} ns")
    out = {"benchmark": "one prediction and one calendar update, in disk order and in random order", **machine_info(),
           "runs": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
