"""Benchmark of what a synchronisation costs in the paper's hopper, serialized against parallel loops.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_sync [--vf 1.13] [--warm 30] [--syncs 200]
                                                        [--out benchmarks/results/sync.json]

The paper's hopper (N = 1000, opening for ``--vf`` from the shipped table) is run from the
start to t = ``--warm`` (filled and flowing), then ``--syncs`` synchronisations of the run
protocol are timed the way :func:`hopperhet.simulation._drive` does them, phase by phase:

* ``events``: the event loop up to the next synchronisation time (``EventEngine.run``);
* ``synchronise``: every disk advanced to the common time, the state scanned;
* ``record``: the frame taken and written, the history appended, a checkpoint every
  ``run.checkpoint_interval`` (``_Runner.sync``);
* ``prepare``: the insertion surface, cells, queue, every prediction and the calendar rebuilt.

Each mode (``HOPPERHET_SYNC_LOOPS`` = serial, parallel) runs in a fresh child process; both
must end in the same state (the SHA-256 of the final restart state is compared), so the
table is a pure cost comparison.  The overhead of a synchronisation is what the three
non-event phases add to the event loop: with dt_snap = 0.05 there are 20,000 of them in the
paper's run.  Results go to ``benchmarks/results/sync.json`` with the machine and versions.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import POPPED, ROOT, machine_info, module_command

HERE = Path(__file__).resolve().parent

PHASES = ("events", "synchronise", "record", "prepare")


def child(vf: float, warm: float, syncs: int, folder: str) -> dict:
    from hopperhet.calibration import opening_for_vf
    from hopperhet.config import SimulationConfig
    from hopperhet.simulation import HISTORY, Simulation, _create_file, _Runner

    opening = opening_for_vf(vf)
    cfg0 = SimulationConfig().with_overrides([f"hopper.opening={opening!r}"])
    dt = cfg0.run.dt_snap
    k_warm = int(round(warm / dt))
    cfg = cfg0.with_overrides([f"run.total_time={(k_warm + syncs) * dt!r}", f"run.discard_time={warm!r}"])
    sim = Simulation(cfg)
    sim.start()
    sim.engine.run(0.0, 0)  # compile before timing
    f, prov = _create_file(Path(folder) / "sync.h5", sim, True, None)
    runner = _Runner(sim, f, prov, None, {name: [] for name in HISTORY})
    info = sim.engine.synchronise(0.0)
    runner.sync(0, info, final=False)
    sim.prepare(0)
    t0 = time.perf_counter()
    for k in range(1, k_warm + 1):  # fill and start flowing (the run protocol, not timed by phase)
        info = sim.advance(k)
        runner.sync(k, info, final=False)
        sim.prepare(k)
    warm_s = time.perf_counter() - t0
    e = sim.engine
    totals = dict.fromkeys(PHASES, 0.0)
    events0 = int(sum(e.event_counts()[k] for k in POPPED))
    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    for k in range(k_warm + 1, k_warm + syncs + 1):
        t = cfg.run.sync_time(k)
        a = time.perf_counter()
        while e.run(t, cfg.run.batch_events) == cfg.run.batch_events:
            pass
        b = time.perf_counter()
        info = e.synchronise(t)
        sim.k = k
        c = time.perf_counter()
        runner.sync(k, info, final=False)
        d = time.perf_counter()
        sim.prepare(k)
        z = time.perf_counter()
        for name, dt_s in zip(PHASES, (b - a, c - b, d - c, z - d)):
            totals[name] += dt_s
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    events = int(sum(e.event_counts()[k] for k in POPPED)) - events0
    state = e.get_state()
    digest = hashlib.sha256()
    for key in sorted(state):
        digest.update(key.encode())
        digest.update(repr(state[key]).encode() if not hasattr(state[key], "tobytes") else state[key].tobytes())
    f.close()
    overhead = sum(totals[p] for p in PHASES[1:])
    return {
        "mode": os.environ.get("HOPPERHET_SYNC_LOOPS", "auto"), "serial_sync": e.serial_sync,
        "v_f_target": vf, "opening": opening, "n": e.n, "warm_time": warm, "warm_wall_s": warm_s, "syncs": syncs,
        "events": events, "wall_s": wall, "cpu_s": cpu,
        "per_sync_ms": {p: 1e3 * totals[p] / syncs for p in PHASES},
        "overhead_ms_per_sync": 1e3 * overhead / syncs,
        "overhead_fraction": overhead / wall,
        "loop_events_per_s": events / totals["events"],
        "overall_events_per_s": events / wall,
        "state_sha256": digest.hexdigest(),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vf", type=float, default=1.13)
    ap.add_argument("--warm", type=float, default=30.0, help="time run before the timed synchronisations")
    ap.add_argument("--syncs", type=int, default=200)
    ap.add_argument("--modes", default="serial,parallel")
    ap.add_argument("--out", default=str(HERE / "results" / "sync.json"))
    ap.add_argument("--child", metavar="FOLDER", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print("RESULT " + json.dumps(child(args.vf, args.warm, args.syncs, args.child)))
        return 0
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_sync_") as folder:
        for mode in args.modes.split(","):
            env = dict(os.environ, HOPPERHET_SYNC_LOOPS=mode)
            cmd = module_command("bench_sync", "--child", folder, "--vf", args.vf, "--warm", args.warm,
                                 "--syncs", args.syncs)
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=str(ROOT))
            if proc.returncode != 0:
                print(proc.stderr[-3000:], file=sys.stderr)
                return 1
            row = json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1][7:])
            rows.append(row)
            ph = row["per_sync_ms"]
            print(f"{mode:8s}: events {ph['events']:.2f} ms, synchronise {ph['synchronise']:.3f} ms, record "
                  f"{ph['record']:.3f} ms, prepare {ph['prepare']:.3f} ms per synchronisation; overhead "
                  f"{100 * row['overhead_fraction']:.1f}% of wall; loop {row['loop_events_per_s'] / 1e6:.3f} M/s, "
                  f"overall {row['overall_events_per_s'] / 1e6:.3f} M events/s")
    same = len({r["state_sha256"] for r in rows}) == 1
    print("final states identical:", same)
    out = {"benchmark": "cost of one synchronisation of the paper's hopper, serialized against parallel loops",
           **machine_info(), "same_final_state": same, "runs": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
