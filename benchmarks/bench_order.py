"""How much the order of the disks in memory costs: the same state, its disks renumbered three ways.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_order [--sizes 1000,100000] [--events 2e6]
                                                         [--repeats 2] [--out PATH]

The box of ``bench_engine.py`` (area fraction 0.7, gravity 1, mu = 0.8, mu_wall = 0.5) is warmed
up to t = 0.5 and synchronised; then its disks are renumbered by a permutation of
their indices, applied to every per-disk array (state, radius, mass), and ``--events``
events are timed from there (:meth:`EventEngine.rebind` and :meth:`EventEngine.set_state`,
which prepares the renumbered state as at a synchronisation).  The orders:

* ``placement``: as placed (lattice rows, bottom to top: neighbours along a row are
  neighbours in memory);
* ``hilbert``: along a Hilbert curve through the positions (on a 4096 x 4096 grid), the
  order HOOMD-blue sorts its particles into;
* ``random``: a seeded random permutation, where a long flow drifts as disks mix (a
  hopper re-inserts every disk that leaves at a random place on top);
* ``random-sorted``: the random permutation, then the engine's own sort into cell order
  (``sort_disks="always"``: :mod:`hopperhet.engine.ordering`, done by every prepare), what
  a long large-N run is kept at.

For every order the record also holds ``prepare_s``, one synchronisation's ``prepare`` after
the timed events (for ``random-sorted`` it includes the sort).

The physics does not depend on the numbering, and without exact time ties neither do the
events: the record says whether every order ran the same event counts.  Each
(order, N, repeat) is a fresh child process, alternating orders.  Results go to
``benchmarks/results/order.json`` with the machine and versions.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import time
from pathlib import Path

import numpy as np

from benchmarks.common import INELASTIC_GRAVITY, box_simulation, child_json, machine_info, warm_up
from hopperhet.engine.ordering import hilbert_index

HERE = Path(__file__).resolve().parent

ORDERS = ("placement", "hilbert", "random", "random-sorted")


def permutation(order: str, pos: np.ndarray) -> np.ndarray:
    n = len(pos)
    if order == "placement":
        return np.arange(n)
    if order in ("random", "random-sorted"):
        return np.random.default_rng(1).permutation(n)
    grid = 1 << 12
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    q = np.floor((pos - lo) / np.maximum(hi - lo, 1e-300) * (grid - 1)).astype(np.int64)
    return np.argsort(hilbert_index(grid, q[:, 0], q[:, 1]), kind="stable")


def child(order: str, n: int, events: int) -> dict:
    sim = box_simulation(n, 0.7, INELASTIC_GRAVITY)
    sim.start()
    e = sim.engine
    warm_up(e, 0.5)
    st = e.get_state()
    perm = permutation(order, np.asarray(st["pos"]))
    e.rebind(dataclasses.replace(e.spec, radius=np.asarray(e.spec.radius)[perm],
                                 mass=np.asarray(e.spec.mass)[perm],
                                 sort_disks="always" if order == "random-sorted" else "never"))
    renumbered = dict(st)
    for key in ("pos", "vel", "present", "ncoll", "reins_total"):
        renumbered[key] = np.asarray(st[key])[perm]
    if st["q_len"]:
        raise RuntimeError("the box has no re-insertion queue to renumber")
    e.set_state(renumbered)
    c0 = e.event_counts()
    w0, u0 = time.perf_counter(), time.process_time()
    ran = e.run(math.inf, events)
    w1, u1 = time.perf_counter(), time.process_time()
    c1 = e.event_counts()
    t = float(e.clock[None])
    e.synchronise(t)
    p0 = time.perf_counter()
    e.prepare(t)
    prepare_s = time.perf_counter() - p0
    return {"order": order, "n": n, "events_run": ran, "wall_s": w1 - w0, "cpu_s": u1 - u0,
            "ns_per_event": 1e9 * (w1 - w0) / ran, "by_kind": {k: c1[k] - c0[k] for k in c1},
            "clock": t, "prepare_s": prepare_s}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1000,100000")
    ap.add_argument("--events", type=float, default=2e6)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", type=Path, default=HERE / "results" / "order.json")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child[0], int(args.child[1]), int(args.child[2]))))
        return 0
    record = {"benchmark": "disk order in memory", **machine_info(), "events_timed": int(args.events),
              "results": {}}
    for n in (int(s) for s in args.sizes.split(",")):
        runs = {o: [] for o in ORDERS}
        for _ in range(args.repeats):
            for o in ORDERS:
                runs[o].append(child_json("bench_order", "--child", o, n, int(args.events), what=f"child {o} N = {n}"))
        med = {o: statistics.median(r["ns_per_event"] for r in runs[o]) for o in ORDERS}
        same = len({json.dumps(r["by_kind"], sort_keys=True) for o in ORDERS for r in runs[o]}) == 1
        record["results"][f"N{n}"] = {"runs": runs, "median_ns_per_event": med, "same_events_in_every_order": same}
        print(f"N = {n:6d}: " + ", ".join(f"{o} {med[o]:.0f} ns" for o in ORDERS)
              + f" per event (medians of {args.repeats}); same events in every order: {same}", flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
