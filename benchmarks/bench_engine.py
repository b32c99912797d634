"""Benchmark of the event engine: event rates, scaling with N, compile time, memory, specialisation.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_engine [--events 2e6] [--sizes 1000,10000,100000]
                                                          [--quick] [--out benchmarks/results/engine.json]

Every measurement runs in a fresh child process (one Taichi runtime, one thread, its own
``ru_maxrss``), which reports JSON to this parent; the parent prints a table and writes
``benchmarks/results/engine.json`` with the machine (CPU model, cores, load average), the
software versions, the source revision and the date.

Cases
1. scaling: the box scene at area fraction 0.7, gravity 1, mu = 0.8, mu_wall = 0.5, for
   N = 1e3, 1e4, 1e5 disks with box.width = sqrt(N * mean disk area / 0.7) (a square-ish
   pile).  The pile falls until t = 0.5 (a short while), then a fixed number of events
   (default 2e6) is timed in one ``EventEngine.run`` call.  Events are counted two ways:
   every event popped from the calendar (pair, wall, corner, cell crossings, stale) and
   collisions plus wall hits only (pair + wall + corner: how DynamO counts).
2. compile: the N = 1000 box built and run to its first event in a child with an empty
   kernel cache (HOPPERHET_TI_CACHE in a fresh directory: the cold number), then again in
   a second child with that cache (the cached number).
3. specialisation: the compile-time specialised kernel against the general one
   (``EngineSpec(general=True)``: every feature compiled in) on the elastic box without
   gravity and on the inelastic box with gravity, N = 1000.
4. DynamO's comparison scene: 1000 bidisperse elastic disks at area fraction 0.584 (exact) in
   a periodic square box without gravity, as DynamO's; collisions (pair + wall) per CPU second,
   against DynamO's own rate as measured here (``results/dynamo_reference.json``: the figure,
   DynamO's commit, the machine, how it was measured; copied into the record).  The same scene
   with walls instead (``dynamo_scene_walled``, the scene this benchmark ran before periodic
   boundaries) beside it, unless ``--quick``.
5. settled_pile: the dense, rattling pile where the slow hopper flow spends most of its
   events: the box at area fraction 0.8 (exact), N = 1000, gravity, mu = 0.8, at rest at
   t = 0, settled for 5e7 events (to t of about 2; the pile then collides some 3e7 times per
   time unit, since it is truly at 0.8 and no longer at the 0.70 the earlier placement gave),
   then 3e6 events timed; its event mix (``timed.by_kind``) beside it.
6. ``--hopper-mix RUN.h5`` (any hopper run file, for example a v_f = 0.45 paper run): the
   event mix over its recorded frames, read from the file's cumulative event counts
   (``/observables/events``), with the events per time unit.  Nothing is run.

Targets (printed as PASS/FAIL notes, never asserted): >= 2.5e6 events/s at N = 1000 on one
core; N = 1e5 no worse than 1.5x slower per event than N = 1e3; DynamO's scene at least 10x
DynamO's measured rate; the settled pile at >= 3.5e6 events/s (issue 16, item 2).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import tempfile
import time
from pathlib import Path

from benchmarks.common import (COLLISIONS, DYNAMO_SCENE, ELASTIC_NO_GRAVITY, INELASTIC_GRAVITY, POPPED, ROOT,
                               box_simulation, machine_info, module_command, warm_up)

HERE = Path(__file__).resolve().parent
TARGET_RATE_N1000 = 2.5e6
TARGET_SCALING = 1.5
TARGET_SETTLED_PILE = 3.5e6
DYNAMO_REFERENCE = HERE / "results" / "dynamo_reference.json"


def dynamo_reference() -> dict:
    """DynamO's measured rate on its comparison scene, with where it comes from."""
    return json.loads(DYNAMO_REFERENCE.read_text())


# --------------------------------------------------------------------------- child side
def _delta(c1: dict, c0: dict) -> dict:
    return {k: c1[k] - c0[k] for k in c1}


def child(case: dict) -> dict:
    """Build one scene, run it to ``warmup_time`` and time ``events`` events (in this fresh process)."""
    t_start = time.perf_counter()
    from hopperhet.runtime import ensure_taichi

    ensure_taichi(1)
    t_init = time.perf_counter()
    sim = box_simulation(case["n"], case["area_fraction"], case.get("overrides", []), case.get("general", False))
    t_scene = time.perf_counter()
    sim.start()  # compiles (or loads) the synchronisation and prediction kernels
    t_started = time.perf_counter()
    e = sim.engine
    e.run(0.0, 0)  # compiles (or loads) the event loop; runs nothing
    t_loop = time.perf_counter()
    first = e.run(math.inf, 1)
    t_first = time.perf_counter()
    out = {"case": case, "n_cells": e.n_cells, "features": e.features.__dict__,
           "wall_s": {"import_and_init": t_init - t_start, "scene": t_scene - t_init,
                      "start_kernels": t_started - t_scene, "event_loop_kernel": t_loop - t_started,
                      "first_event": t_first - t_loop, "to_first_event": t_first - t_start}}
    if case.get("events", 0) > 0:
        t_w0 = time.perf_counter()
        warm, warm_t = warm_up(e, case.get("warmup_time", 0.0), case.get("warmup_max_events", 0))
        out["warmup"] = {"events": warm + first, "time": warm_t, "wall_s": time.perf_counter() - t_w0}
        c0 = e.event_counts()
        cpu0, w0 = time.process_time(), time.perf_counter()
        ran = e.run(math.inf, int(case["events"]))
        w1, cpu1 = time.perf_counter(), time.process_time()
        d = _delta(e.event_counts(), c0)
        popped, coll = sum(d[k] for k in POPPED), sum(d[k] for k in COLLISIONS)
        t_end = float(e.clock[None])
        info = e.synchronise(t_end)
        out["timed"] = {
            "events_run": ran, "popped": popped, "collisions": coll, "by_kind": d,
            "wall_s": w1 - w0, "cpu_s": cpu1 - cpu0,
            "popped_per_s": popped / (w1 - w0), "collisions_per_s": coll / (w1 - w0),
            "collisions_per_cpu_s": coll / (cpu1 - cpu0) if cpu1 > cpu0 else None,
            "ns_per_popped_event": 1e9 * (w1 - w0) / popped if popped else None,
            "sim_time_from": warm_t, "sim_time_to": t_end,
            "deepest_overlap": max(float(e.max_overlap[None]), info["overlap"]),
        }
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # includes any compilation
    out["rss_at_end_mb"] = _current_rss_mb()
    return out


def _current_rss_mb() -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


# --------------------------------------------------------------------------- parent side
def run_child(case: dict, *, cache: str | None = None, timeout: float = 1800.0, prime: bool = True) -> dict:
    """Run ``case`` in a fresh child.  ``prime`` first runs it to its first event in another child, so
    the measured one loads cached kernels: its peak memory is then the engine's, not the compiler's."""
    if prime:
        run_child({**case, "events": 0}, cache=cache, timeout=timeout, prime=False)
    env = dict(os.environ, HOPPERHET_THREADS="1")
    if cache is not None:
        env["HOPPERHET_TI_CACHE"] = cache
    p = subprocess.run(module_command("bench_engine", "--child", json.dumps(case)), env=env,
                       capture_output=True, text=True, timeout=timeout, cwd=str(ROOT))
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode != 0 or not lines:
        return {"case": case, "failed": f"exit {p.returncode}", "stderr_tail": p.stderr[-3000:]}
    return json.loads(lines[-1])


def hopper_event_mix(path) -> dict:
    """The event mix of a hopper run file over its recorded frames (its cumulative counts by
    kind at the first and last frame), with the events per time unit."""
    import numpy as np

    from hopperhet.engine import events as ev
    from hopperhet.io.runfile import RunFile

    with RunFile.open(path) as run:
        obs = run.datasets("observables")
        config = run.config_dict
    value = next(v for k, v in obs.items() if k.endswith("events/value"))
    time = next(v for k, v in obs.items() if k.endswith("events/time"))
    d = np.asarray(value[-1], dtype=np.int64) - np.asarray(value[0], dtype=np.int64)
    index = {name: k for k, name in ev.NAMES.items()}
    popped = {name: int(d[index[name]]) for name in POPPED}
    total = sum(popped.values())
    span = float(time[-1] - time[0])
    return {"run": str(path), "hopper": config.get("hopper", {}), "n": config.get("particles", {}).get("n"),
            "recorded_time": [float(time[0]), float(time[-1])], "popped": total,
            "events_per_time_unit": total / span if span > 0 else None,
            "fraction": {k: v / total for k, v in popped.items()} if total else {}}


def _rate(r: dict, key: str = "popped_per_s") -> float:
    return r.get("timed", {}).get(key, float("nan"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", type=float, default=2e6, help="events timed per case (default 2e6)")
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--quick", action="store_true", help="scaling and DynamO only, 5e5 events (a smoke test)")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "engine.json")
    ap.add_argument("--hopper-mix", type=Path, default=None, metavar="RUN.h5",
                    help="also record the event mix of this hopper run file (nothing is run for it)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(json.loads(args.child))))
        return 0
    events = int(5e5 if args.quick else args.events)
    sizes = [int(s) for s in args.sizes.split(",")]
    record = {"benchmark": "hopperhet event engine", **machine_info(), "events_timed": events, "results": {}}
    res = record["results"]
    save = lambda: (args.out.parent.mkdir(parents=True, exist_ok=True),  # noqa: E731
                    args.out.write_text(json.dumps(record, indent=2) + "\n"))
    inelastic = {"area_fraction": 0.7, "overrides": INELASTIC_GRAVITY,
                 "warmup_time": 0.5, "warmup_max_events": 5_000_000, "events": events}
    elastic = {"area_fraction": 0.7, "overrides": ELASTIC_NO_GRAVITY,
               "warmup_time": 0.5, "warmup_max_events": 2_000_000, "events": events}

    print(f"machine: {record['machine']['cpu_model']}, {record['machine']['cores']} cores, load "
          f"{record['machine']['load_average_at_start'][0]:.2f}; one thread; {events:,} events timed per case\n")
    for n in sizes:
        res[f"scaling_N{n}"] = run_child({**inelastic, "n": n})
        save()
    dynamo_case = {"n": 1000, "area_fraction": 0.584, "warmup_time": 1.0, "warmup_max_events": 1_000_000,
                   "events": max(events, 5_000_000) if not args.quick else events, "overrides": DYNAMO_SCENE}
    res["dynamo_scene"] = run_child(dynamo_case)
    save()
    if not args.quick:
        res["dynamo_scene_walled"] = run_child({**dynamo_case, "overrides": ELASTIC_NO_GRAVITY})
        save()
    if not args.quick:
        res["settled_pile"] = run_child({"n": 1000, "area_fraction": 0.8, "warmup_time": 10.0,
                                         "warmup_max_events": 50_000_000, "events": 3_000_000,
                                         "overrides": [*INELASTIC_GRAVITY, "box.initial_speed=0"]})
        save()
    if args.hopper_mix is not None:
        record["hopper_event_mix"] = hopper_event_mix(args.hopper_mix)
        mix = record["hopper_event_mix"]
        print(f"hopper event mix ({args.hopper_mix}, t = {mix['recorded_time'][0]:g}..{mix['recorded_time'][1]:g}): "
              + ", ".join(f"{k} {v:.1%}" for k, v in mix["fraction"].items())
              + f"; {mix['events_per_time_unit']:.3g} events per time unit")
        save()
    if not args.quick:
        for label, base in (("elastic_no_gravity", elastic), ("inelastic_gravity", inelastic)):
            for general in (False, True):
                res[f"{label}_{'general' if general else 'specialised'}"] = run_child(
                    {**base, "n": 1000, "general": general})
                save()
        with tempfile.TemporaryDirectory(prefix="hopperhet-ti-cache-") as cache:
            case = {**inelastic, "n": 1000, "events": 0}
            res["compile_cold"] = run_child(case, cache=cache, prime=False)
            res["compile_cached"] = run_child(case, cache=cache, prime=False)
        save()

    # ---- table
    print(f"{'case':34s} {'events/s':>10s} {'coll/s':>10s} {'coll/CPU s':>10s} {'ns/event':>9s} "
          f"{'t_sim':>13s} {'peak MB':>7s} {'end MB':>7s}")
    for name, r in res.items():
        if "failed" in r:
            print(f"{name:34s} FAILED: {r['failed']} {r.get('stderr_tail', '')[-300:]}")
            continue
        if "timed" not in r:
            continue
        t = r["timed"]
        print(f"{name:34s} {t['popped_per_s']:10.3g} {t['collisions_per_s']:10.3g} "
              f"{(t['collisions_per_cpu_s'] or float('nan')):10.3g} {t['ns_per_popped_event']:9.1f} "
              f"{t['sim_time_from']:6.3g}-{t['sim_time_to']:<6.3g} {r['peak_rss_mb']:7.0f} "
              f"{(r['rss_at_end_mb'] or float('nan')):7.0f}")
    if "compile_cold" in res and "failed" not in res["compile_cold"] and "failed" not in res["compile_cached"]:
        for name in ("compile_cold", "compile_cached"):
            w = res[name]["wall_s"]
            print(f"{name:34s} to first event {w['to_first_event']:6.2f} s (start kernels {w['start_kernels']:.2f} s, "
                  f"event loop {w['event_loop_kernel']:.2f} s, import+init {w['import_and_init']:.2f} s)")

    # ---- targets
    notes = []
    r1 = _rate(res.get(f"scaling_N{sizes[0]}", {}))
    if sizes[0] == 1000:
        notes.append(("events/s at N = 1000 >= 2.5e6", r1 >= TARGET_RATE_N1000, f"{r1:.3g}"))
    if len(sizes) > 1:
        rN = _rate(res.get(f"scaling_N{sizes[-1]}", {}))
        ratio = r1 / rN if rN > 0 else float("inf")
        notes.append((f"per-event time N = {sizes[-1]:g} / N = {sizes[0]:g} <= 1.5", ratio <= TARGET_SCALING,
                      f"{ratio:.2f}"))
    rd = _rate(res.get("dynamo_scene", {}), "collisions_per_cpu_s")
    dynamo = dynamo_reference()
    record["dynamo_reference"] = dynamo
    ref = float(dynamo["collisions_per_cpu_s"])
    notes.append((f"DynamO scene collisions per CPU s >= 10 x DynamO's {ref:.3g} (DynamO {dynamo['dynamo_commit']}, "
                  f"results/dynamo_reference.json)", rd >= 10 * ref, f"{rd:.3g} ({rd / ref:.1f} x DynamO)"))
    if "settled_pile" in res:
        rp = _rate(res["settled_pile"])
        notes.append((f"settled pile events/s >= {TARGET_SETTLED_PILE:.2g}", rp >= TARGET_SETTLED_PILE, f"{rp:.3g}"))
    for label in ("elastic_no_gravity", "inelastic_gravity"):
        s, g = res.get(f"{label}_specialised"), res.get(f"{label}_general")
        if s and g and "timed" in s and "timed" in g:
            notes.append((f"specialised / general speed, {label}", None, f"{_rate(s) / _rate(g):.2f} x"))
    record["targets"] = [{"target": a, "pass": b, "value": c} for a, b, c in notes]
    print()
    for a, b, c in notes:
        print(f"{'PASS' if b else ('FAIL' if b is not None else 'note')}: {a}: {c}")
    save()
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
