"""A large hopper's event rate over a long run, with the disks re-sorted into cell order and without.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_mixing [--time 200] [--n 10000] [--width 64]
                                                          [--opening 20] [--modes auto,never] [--out PATH]

The hopper re-inserts every disk that leaves at a random place on top, so disks that are
neighbours in memory drift apart in space as the run goes on, and without a re-sort the cost
per event climbs to the random-order cost (benchmarks/bench_order.py: at N = 1e5 about 1.4x the
placement order's).  This runs the default hopper scaled to ``--n`` disks (the width scaled as
sqrt(N) from W = 20 at N = 1000, an opening of fast flow so that many disks pass through) from
its initial fill for ``--time`` time units, synchronising every 0.5, once with each
``run.sort_disks`` mode (``auto`` sorts above SORT_MIN_N disks; ``never``), each in a fresh child
process, one after the other on one thread.

Recorded per synchronisation: wall time, events popped, disks exited so far, and the mean
distance in space between disks that are neighbours in memory (places k and k + 1; about a
diameter in cell order, a third of the box when mixed).  The summary compares the event rate
(events per wall second, the sort's own cost included) over the first and the last 20 time
units after t = 10 (the fill settles before), and the fraction of disks re-inserted at least
once.  The two modes run the same trajectory: exact time ties are broken by identity, not by
place (``EventEngine.rank``), so the rows' event counts must agree at every t.  (Before ties went
by identity, the popped-event counts differed by 1-2 from t = 8.5 and the trajectories from
t = 13: ``results/mixing_partial.json``.)  Results go to ``benchmarks/results/mixing.json``
with the machine and versions; each child also streams its rows to :func:`rows_path` as it
goes, so a run cut short keeps what it measured.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import POPPED, child_json, machine_info

HERE = Path(__file__).resolve().parent
DT = 0.5
WINDOW = 20.0  # time units at the start (after SETTLE) and at the end whose rates are compared
SETTLE = 10.0


def rows_path(mode: str) -> Path:
    """Where a child streams its rows as it goes (JSON lines), so that a run cut short keeps them."""
    return Path(tempfile.gettempdir()) / f"hopperhet_bench_mixing_{mode}.jsonl"


def child(mode: str, n: int, width: float, opening: float, total_time: float) -> dict:
    from hopperhet.config import SimulationConfig
    from hopperhet.simulation import Simulation

    cfg = SimulationConfig().with_overrides([
        'scene="hopper"', f"particles.n={n}", f"hopper.width={width!r}", f"hopper.opening={opening!r}",
        f"run.total_time={total_time!r}", "run.discard_time=0", f"run.dt_snap={DT!r}", f'run.sort_disks="{mode}"'])
    sim = Simulation(cfg)
    t_compile = time.perf_counter()
    sim.start()
    sim.engine.run(0.0, 1)  # compiles the event loop before the clock starts
    t_compile = time.perf_counter() - t_compile
    e = sim.engine
    rows = []
    w0 = time.perf_counter()
    with open(rows_path(mode), "w", encoding="utf-8") as stream:  # kept if the run is cut short
        for k in range(1, cfg.run.n_sync + 1):
            sim.advance(k)
            fr = sim.frame()
            sim.prepare(k)
            c = e.event_counts()
            pos = fr["pos"][e.ident]  # in place order: the order in memory
            gap = np.linalg.norm(np.diff(pos, axis=0), axis=1)
            rows.append({"t": k * DT, "wall_s": time.perf_counter() - w0, "events": sum(c[x] for x in POPPED),
                         "exited": c["exited"], "memory_neighbour_distance": float(np.nanmean(gap))})
            stream.write(json.dumps(rows[-1]) + "\n")
            stream.flush()
    reinserted = float(np.mean(e.disk_array("reins_total") > 0))
    return {"mode": mode, "sorting": bool(e.sorting), "compile_s": t_compile, "rows": rows,
            "fraction_reinserted": reinserted}


def _rate(rows, t0, t1) -> float:
    a = min(rows, key=lambda r: abs(r["t"] - t0))
    b = min(rows, key=lambda r: abs(r["t"] - t1))
    return (b["events"] - a["events"]) / (b["wall_s"] - a["wall_s"])


def summarise(run: dict) -> dict:
    rows = run["rows"]
    t_end = rows[-1]["t"]
    start, end = _rate(rows, SETTLE, SETTLE + WINDOW), _rate(rows, t_end - WINDOW, t_end)
    at = {r["t"]: r for r in rows}
    return {"mode": run["mode"], "sorting": run["sorting"],
            "events_per_s_start": start, "events_per_s_end": end, "end_over_start": end / start,
            "ns_per_event_start": 1e9 / start, "ns_per_event_end": 1e9 / end,
            "memory_neighbour_distance_start": at[min(at, key=lambda t: abs(t - SETTLE))]["memory_neighbour_distance"],
            "memory_neighbour_distance_end": rows[-1]["memory_neighbour_distance"],
            "fraction_reinserted": run["fraction_reinserted"], "wall_s": rows[-1]["wall_s"],
            "events": rows[-1]["events"], "exited": rows[-1]["exited"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time", type=float, default=200.0)
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--width", type=float, default=64.0)
    ap.add_argument("--opening", type=float, default=20.0)
    ap.add_argument("--modes", default="auto,never")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "mixing.json")
    ap.add_argument("--child", nargs=5, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        mode, n, width, opening, total = args.child
        print(json.dumps(child(mode, int(n), float(width), float(opening), float(total))))
        return 0
    if args.time < SETTLE + 2 * WINDOW:
        raise SystemExit(f"--time must be at least {SETTLE + 2 * WINDOW:g} (settling, then two windows of {WINDOW:g})")
    record = {"benchmark": "a large hopper's event rate over a long run, sorted and unsorted", **machine_info(),
              "scene": {"n": args.n, "width": args.width, "opening": args.opening, "time": args.time, "dt_sync": DT},
              "runs": {}, "summary": {}}
    for mode in args.modes.split(","):
        run = child_json("bench_mixing", "--child", mode, args.n, args.width, args.opening, args.time,
                         what=f"child {mode}")
        record["runs"][mode] = run
        s = record["summary"][mode] = summarise(run)
        print(f"{mode:6s} (sorting {s['sorting']}): {s['ns_per_event_start']:.0f} ns per event over t = "
              f"{SETTLE:g}..{SETTLE + WINDOW:g}, {s['ns_per_event_end']:.0f} over the last {WINDOW:g} (end/start rate "
              f"{s['end_over_start']:.2f}); memory neighbours {s['memory_neighbour_distance_start']:.1f} -> "
              f"{s['memory_neighbour_distance_end']:.1f} d apart; {100 * s['fraction_reinserted']:.0f}% of disks "
              f"re-inserted", flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
