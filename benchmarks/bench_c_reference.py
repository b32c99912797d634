"""hopperhet's event engine against a plain-C reference of the same algorithm, from the same state.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_c_reference        # N = 1e3, 1e4, 1e5 + DynamO, 2e6 events, 3 repeats
    HOPPERHET_THREADS=1 python -m benchmarks.bench_c_reference --quick   # 2e5 events, N = 1e3, 1e4 + DynamO
    options: --events 2e6  --sizes 1000,10000,100000  --repeats 3  --cpu 1 (the core every timed child is
             pinned to with taskset)  --out benchmarks/results/c_reference.json
             --hopperhet-rev REV (the hopperhet children import REV's hopperhet/, exported with git archive;
             default: the installed, editable one)  --hopperhet-src DIR (they import DIR/hopperhet)

What is compared.  ``benchmarks/c_reference/edmd_box.c`` is a single-file C99 program that runs
exactly the algorithm of ``hopperhet/engine/`` (``kernels.py`` and the event families) for the box scene: the same struct-of-arrays
state as the Taichi fields, the same cell list (``cell_of``, ``cell_insert``, ``cell_remove``), the same
``predict`` (cell exit, walls pruned by reach, the 3 x 3 pair scan with the receding and C / (-2b)
pruning tests, in the same loop order), the same roots and collision rules, the same tournament tree
(``settle``, ``tree_update`` with its early stop) and the same event loop (stale test through
ncoll / ev_pcount, counts, deepest overlap, zero-time-run check).  Gravity and inelasticity are
compile-time switches, as hopperhet's ``Features``; N, P, the grid and the cell capacity are baked
in per case (Taichi reads N, the grid and the cell capacity at run time and bakes only the powers
of two that hold them, which can only favour C here).  It is compiled with gcc ``-O3 -march=native -fno-fast-math
-ffp-contract=off`` and keeps the Taichi code's floating-point operation order, so both programs
can follow the same trajectory bit for bit (Taichi's LLVM code, fast_math=False, has no FMA).

Two builds of the C program are timed.  ``c`` (SELECTS=1) follows engine.py as of commit
cbb5e0c, which took the coin-toss branches out of the hot path (``settle`` with selects, one
rarely passed test in the pair scan, the x cell exit with selects); ``c_branchy`` (SELECTS=0)
follows it as of dd79a96 (nested branches: j != i, then b < 0, then the pruning test; branchy
``settle`` and x exit).  Both give the same bits.  Taichi's ``and`` / ``or`` do not
short-circuit, so the C code writes them ``&`` / ``|``.  The hopperhet side is whatever
hopperhet the children import (``--hopperhet-rev`` / ``--hopperhet-src``; pin a revision when
someone may edit the working tree during the run); the record names it and a hash of its kernel
sources, per child.

The cases are those of ``bench_engine.py``: the box at area fraction 0.7, gravity 1, mu 0.8,
mu_wall 0.5 for each N in --sizes, warmed up to t = 0.5, and DynamO's scene (1000 disks, area
fraction 0.584, elastic, no gravity, warmed up to t = 1; timed over --events like the others,
where bench_engine.py times at least 5e6).  For each case:

1. a child builds ``Simulation(cfg)``, runs ``bench_engine.child``'s warm-up with ``e.run``, then
   ``e.synchronise(t); e.prepare(t)`` and dumps ``e.get_state()`` (an .npz for hopperhet) and the
   C input (state, radii, masses, walls, grid, parameters; format in the C file's header);
2. a validation build of the C program (momentum check in every pair collision) runs the
   events untimed with ``--check`` (overlap scan at the final clock, cell-list and calendar
   consistency);
3. --repeats rounds, alternating, of (a) the C programs and (b) a fresh hopperhet child that
   ``set_state``s the dump (which runs ``prepare`` as at a synchronisation: the same state
   the producer had) and times one ``e.run(math.inf, events)``.  Both are pinned with ``taskset -c
   --cpu`` with one thread (``HOPPERHET_THREADS=1``); both time only the event loop (wall clock
   and process CPU time);
4. the event counts by kind, the final clock and the final state (pos, vel at the clock, ncoll)
   of the two are compared bitwise; if they differ, the first divergence is searched for by
   running both for 10, 100, 1000, ... events and then bisecting (final clock and counts).

The record (``--out``) holds ``bench_engine.machine_info()``, the gcc version and flags, every
repeat, the medians, the ratios Taichi / C per case and ns/event at the largest N over the
smallest for both implementations.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.common import (ELASTIC_NO_GRAVITY, INELASTIC_GRAVITY, ROOT, box_simulation, machine_info,
                               module_command, warm_up)

HERE = Path(__file__).resolve().parent

C_SOURCE = HERE / "c_reference" / "edmd_box.c"
CC = "/usr/bin/gcc"
CFLAGS = ["-std=c99", "-O3", "-march=native", "-fno-fast-math", "-ffp-contract=off"]
KINDS = ("pair", "wall", "cell", "stale")
IMPLS = ("c", "c_branchy", "taichi")  # c: SELECTS=1 (engine.py at cbb5e0c), c_branchy: SELECTS=0 (at dd79a96)


def cases(sizes: list[int]) -> list[dict]:
    """bench_engine.py's scaling cases and its DynamO scene (the same warm-ups)."""
    out = [{"name": f"box_N{n}", "n": n, "area_fraction": 0.7, "overrides": INELASTIC_GRAVITY,
            "warmup_time": 0.5, "warmup_max_events": 5_000_000} for n in sizes]
    out.append({"name": "dynamo_scene", "n": 1000, "area_fraction": 0.584, "overrides": ELASTIC_NO_GRAVITY,
                "warmup_time": 1.0, "warmup_max_events": 1_000_000})
    return out


# --------------------------------------------------------------------------- children (hopperhet)
def _simulation(case: dict):
    return box_simulation(case["n"], case["area_fraction"], case["overrides"])


def engine_source() -> dict:
    """Where the imported hopperhet engine lives and a hash of its kernel sources (the Taichi side's
    provenance: the working tree may differ from the commit machine_info records)."""
    import hashlib

    import hopperhet.engine.engine as eng

    d = Path(eng.__file__).parent
    h = hashlib.sha256()
    for path in sorted(d.rglob("*.py")):  # every engine source, the event families included
        h.update(str(path.relative_to(d)).encode())
        h.update(path.read_bytes())
    return {"engine_dir": str(d), "kernel_sources_sha256": h.hexdigest()[:16]}


def write_c_input(path: Path, e, st: dict) -> None:
    """The C program's input (format: the header comment of edmd_box.c)."""
    s, g, f = e.spec, e.spec.geometry, e.features
    h = np.zeros(16, np.int64)
    h[:10] = [e.n, e.P, e.ncx, e.ncy, e.cap, len(g.walls), int(f.gravity), int(f.inelastic),
              int(s.zeno_events), int(st["zero_run"])]
    par = np.zeros(16)
    par[:15] = [g.lo[0], g.lo[1], g.hi[0], g.hi[1], e.cell_w, e.cell_h, s.gravity if f.gravity else 0.0, s.mu,
                s.mu_wall, s.wall_normal_restitution, s.v_cut, s.v_min_wall, s.v_min_pair, st["t"], -math.inf]
    walls = np.array([[*w.point, *w.normal, *w.direction, float(w.bounded)] for w in g.walls], np.float64)
    with open(path, "wb") as fh:
        fh.write(b"EDMDBOX1")
        for a in (h, par, walls, np.asarray(st["pos"], np.float64), np.asarray(st["vel"], np.float64),
                  e.disk_array("radius").astype(np.float64), e.disk_array("mass").astype(np.float64),
                  np.asarray(st["ncoll"], np.int64), np.asarray(st["present"], np.int32)):
            fh.write(np.ascontiguousarray(a).astype(a.dtype.newbyteorder("<")).tobytes())


def produce(case: dict, out_dir: Path) -> dict:
    """Warm the case up as bench_engine.child does, synchronise, prepare, dump the state."""
    t0 = time.perf_counter()
    sim = _simulation(case)
    sim.start()
    e = sim.engine
    e.run(0.0, 0)
    first = e.run(math.inf, 1)
    warm, t = warm_up(e, case["warmup_time"], case["warmup_max_events"])
    st = e.get_state()
    np.savez(out_dir / "state.npz", **st)
    write_c_input(out_dir / "state.bin", e, st)
    g = e.spec.geometry
    return {"n": e.n, "P": e.P, "ncx": e.ncx, "ncy": e.ncy, "cap": e.cap, "cell_w": e.cell_w, "cell_h": e.cell_h,
            "box": [list(g.lo), list(g.hi)], "features": e.features.__dict__, "engine_source": engine_source(),
            "warmup": {"events": warm + first, "time": t, "wall_s": time.perf_counter() - t0}}


def _taichi_engine(case: dict, out_dir: Path):
    sim = _simulation(case)
    e = sim.engine
    st = dict(np.load(out_dir / "state.npz"))
    st["counts"] = np.zeros_like(st["counts"])  # count the timed events only
    st["max_overlap"] = -math.inf  # the deepest overlap of the timed events only (as the C program)
    e.set_state(st)  # prepare(t): the producer's prepared state
    e.run(0.0, 0)  # loads the event-loop kernel; runs nothing
    return e


def _by_kind(e) -> dict:
    c = e.event_counts()
    return {k: c[k] for k in KINDS}


def time_taichi(case: dict, out_dir: Path, events: int, final: str | None) -> dict:
    e = _taichi_engine(case, out_dir)
    t_start = float(e.clock[None])
    w0, u0 = time.perf_counter(), time.process_time()
    ran = e.run(math.inf, events)
    w1, u1 = time.perf_counter(), time.process_time()
    d = _by_kind(e)
    t_end = float(e.clock[None])
    out = {"events_run": ran, "by_kind": d, "wall_s": w1 - w0, "cpu_s": u1 - u0,
           "ns_per_event": 1e9 * (w1 - w0) / ran, "events_per_s": ran / (w1 - w0),
           "collisions_per_cpu_s": (d["pair"] + d["wall"]) / (u1 - u0), "clock_start": t_start, "clock": t_end,
           "max_overlap": float(e.max_overlap[None]), "engine_source": engine_source()}
    if final:
        info = e.synchronise(t_end)
        out["overlap_at_clock"] = info["overlap"]
        with open(final, "wb") as fh:
            for a in (e.disk_array("pos"), e.disk_array("vel"), e.disk_array("ncoll")):
                fh.write(np.ascontiguousarray(a).tobytes())
    return out


def taichi_checkpoints(case: dict, out_dir: Path, marks: list[int]) -> list[dict]:
    """Clock and counts after each cumulative event count in ``marks`` (sorted), one start."""
    e = _taichi_engine(case, out_dir)
    res, done = [], 0
    for m in marks:
        done += e.run(math.inf, m - done)
        res.append({"events": done, "clock": float(e.clock[None]), "by_kind": _by_kind(e)})
    return res


# --------------------------------------------------------------------------- parent
def pinned(cpu: int | None) -> list[str]:
    return ["taskset", "-c", str(cpu)] if cpu is not None else []


HOPPERHET_SRC: str | None = None  # --hopperhet-src: a source tree the hopperhet children import instead


def run_json(cmd: list[str], timeout: float = 3600.0) -> dict:
    env = dict(os.environ, HOPPERHET_THREADS="1")
    cwd = str(ROOT)
    if HOPPERHET_SRC:
        # ``python -m`` imports from its working directory first: the child runs in HOPPERHET_SRC, so that
        # its hopperhet/ comes before ROOT's, and finds this package through ROOT on PYTHONPATH
        env["PYTHONPATH"] = os.pathsep.join([HOPPERHET_SRC, str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
        cwd = HOPPERHET_SRC
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd=cwd)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{") or ln.startswith("[")]
    if not lines or (p.returncode != 0 and p.returncode != 2):
        raise RuntimeError(f"{' '.join(cmd)}: exit {p.returncode}\n{p.stderr[-3000:]}")
    return json.loads(lines[-1])


def child_cmd(cpu, mode: str, *args) -> list[str]:
    return [*pinned(cpu), *module_command("bench_c_reference", mode, *args)]


def build_c(meta: dict, build_dir: Path, validate: bool = False, selects: bool = True) -> Path:
    f = meta["features"]
    name = (f"edmd_N{meta['n']}_g{int(f['gravity'])}_i{int(f['inelastic'])}{'_validate' if validate else ''}"
            f"{'' if selects else '_branchy'}")
    exe = build_dir / name
    defs = [f"-DGRAVITY={int(f['gravity'])}", f"-DINELASTIC={int(f['inelastic'])}", f"-DVALIDATE={int(validate)}",
            f"-DSELECTS={int(selects)}", f"-DK_N={meta['n']}", f"-DK_P={meta['P']}", f"-DK_NCX={meta['ncx']}",
            f"-DK_NCY={meta['ncy']}", f"-DK_CAP={meta['cap']}"]
    subprocess.run([CC, *CFLAGS, *defs, "-o", str(exe), str(C_SOURCE), "-lm"], check=True)
    return exe


def same_final(a: str, b: str) -> dict:
    x, y = Path(a).read_bytes(), Path(b).read_bytes()
    if x == y:
        return {"bitwise_equal": True}
    n = len(x) // 40  # pos (16 B) + vel (16 B) + ncoll (8 B) per disk
    pa, pb = (np.frombuffer(z[:16 * n], np.float64).reshape(n, 2) for z in (x, y))
    return {"bitwise_equal": False, "disks_differing": int(np.sum(np.any(pa != pb, axis=1))),
            "max_abs_pos_diff": float(np.max(np.abs(pa - pb)))}


def first_divergence(case: dict, work: Path, exe: Path, events: int, cpu) -> dict:
    """Smallest event count (found by decades, then 16-way sections) after which the final clock or
    the counts differ between the two programs."""
    def c_at(m: int) -> tuple:
        r = run_json([*pinned(cpu), str(exe), str(work / "state.bin"), str(m)])
        return r["clock"], r["by_kind"]

    def ti_at(marks: list[int]) -> list[tuple]:
        rs = run_json(child_cmd(cpu, "--checkpoints", json.dumps(case), work, json.dumps(marks)))
        return [(r["clock"], r["by_kind"]) for r in rs]

    marks = sorted({min(events, 10**k) for k in range(0, 1 + int(math.ceil(math.log10(max(events, 1)))))})
    ti = ti_at(marks)
    lo, hi = 0, None
    for m, t in zip(marks, ti):
        if c_at(m) != t:
            hi = m
            break
        lo = m
    if hi is None:
        return {"diverges": False, "checked": marks}
    while hi - lo > 1:
        step = max(1, (hi - lo) // 16)
        probe = list(range(lo + step, hi, step))[:15]
        ti = ti_at(probe)
        new_hi = hi
        for m, t in zip(probe, ti):
            if c_at(m) != t:
                new_hi = m
                break
            lo = m
        hi = new_hi
    return {"diverges": True, "first_differing_event_count": hi, "last_equal_event_count": lo}


def median(xs):
    return statistics.median(xs) if xs else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", type=float, default=2e6)
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cpu", type=int, default=1, help="core for taskset -c (-1: no pinning)")
    ap.add_argument("--quick", action="store_true", help="2e5 events, sizes 1000,10000")
    ap.add_argument("--out", type=Path, default=HERE / "results" / "c_reference.json")
    ap.add_argument("--hopperhet-src", help="directory holding a hopperhet/ package for the hopperhet children "
                    "(default: the installed one)")
    ap.add_argument("--hopperhet-rev", help="a git revision of this repository: its hopperhet/ (git archive) is "
                    "exported to the temporary directory and imported by the hopperhet children (a fixed "
                    "version, immune to edits of the working tree during the run)")
    ap.add_argument("--produce", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--taichi", nargs=4, help=argparse.SUPPRESS)
    ap.add_argument("--checkpoints", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.produce:
        print(json.dumps(produce(json.loads(args.produce[0]), Path(args.produce[1]))))
        return 0
    if args.taichi:
        case, d, ev, final = args.taichi
        print(json.dumps(time_taichi(json.loads(case), Path(d), int(ev), final if final != "-" else None)))
        return 0
    if args.checkpoints:
        case, d, marks = args.checkpoints
        print(json.dumps(taichi_checkpoints(json.loads(case), Path(d), json.loads(marks))))
        return 0

    global HOPPERHET_SRC
    HOPPERHET_SRC = str(Path(args.hopperhet_src).resolve()) if args.hopperhet_src else None
    if HOPPERHET_SRC and (Path(HOPPERHET_SRC) / "benchmarks" / "__init__.py").exists():
        ap.error(f"--hopperhet-src {HOPPERHET_SRC} holds a benchmarks package of its own, which the children "
                 "would import instead of this one: give a directory holding only hopperhet/, or --hopperhet-rev")
    rev = None
    if args.hopperhet_rev:
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", args.hopperhet_rev], capture_output=True,
                             text=True, check=True).stdout.strip()
    events = int(2e5 if args.quick else args.events)
    sizes = [1000, 10000] if args.quick else [int(s) for s in args.sizes.split(",")]
    cpu = None if args.cpu < 0 else args.cpu
    gcc = subprocess.run([CC, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    record = {"benchmark": "hopperhet event engine vs a plain-C reference of the same algorithm", **machine_info(),
              "pinned_cpu": cpu, "events_timed": events, "repeats": args.repeats, "hopperhet_src": HOPPERHET_SRC,
              "c_reference": {"source": str(C_SOURCE.relative_to(ROOT)), "compiler": gcc, "cc": CC, "flags": CFLAGS,
                              "baked": "GRAVITY, INELASTIC, K_N, K_P, K_NCX, K_NCY, K_CAP per case"},
              "results": {}}
    save = lambda: (args.out.parent.mkdir(parents=True, exist_ok=True),  # noqa: E731
                    args.out.write_text(json.dumps(record, indent=2) + "\n"))
    print(f"machine: {record['machine']['cpu_model']}, load {record['machine']['load_average_at_start'][0]:.2f}; "
          f"{gcc}; pinned to core {cpu}; {events:,} events, {args.repeats} repeats\n", flush=True)
    with tempfile.TemporaryDirectory(prefix="hopperhet-c-ref-") as tmp:
        tmp = Path(tmp)
        if rev:
            (tmp / "src").mkdir()
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "hopperhet"], capture_output=True,
                                     check=True).stdout
            subprocess.run(["tar", "-x", "-C", str(tmp / "src")], input=archive, check=True)
            HOPPERHET_SRC = str(tmp / "src")
            record["hopperhet_src"] = f"git archive {rev} hopperhet"
        for case in cases(sizes):
            name = case["name"]
            work = tmp / name
            work.mkdir()
            meta = run_json(child_cmd(cpu, "--produce", json.dumps(case), work))
            exe, exe_v, exe_l = build_c(meta, tmp), build_c(meta, tmp, validate=True), build_c(meta, tmp, selects=False)
            r = {"case": case, "state": meta, "c": [], "c_branchy": [], "taichi": []}
            r["c_validation"] = run_json([*pinned(cpu), str(exe_v), str(work / "state.bin"), str(events), "--check"])
            for k in range(args.repeats):  # alternate C and Taichi
                fc, ft = work / f"final_c{k}.bin", work / f"final_ti{k}.bin"
                r["c"].append(run_json([*pinned(cpu), str(exe), str(work / "state.bin"), str(events), "--final", str(fc)]))
                r["c_branchy"].append(run_json([*pinned(cpu), str(exe_l), str(work / "state.bin"), str(events)]))
                r["taichi"].append(run_json(child_cmd(cpu, "--taichi", json.dumps(case), work, events, ft)))
                r.setdefault("final_state_compare", []).append(same_final(str(fc), str(ft)))
                print(f"  {name} repeat {k}: ns/event C {r['c'][-1]['ns_per_event']:.1f}, C branchy "
                      f"{r['c_branchy'][-1]['ns_per_event']:.1f}, Taichi {r['taichi'][-1]['ns_per_event']:.1f}",
                      flush=True)
            c0, t0 = r["c"][0], r["taichi"][0]
            r["identical"] = {
                "counts": all(x["by_kind"] == t0["by_kind"] for x in r["c"] + r["c_branchy"] + r["taichi"]),
                "events_run": all(x["events_run"] == t0["events_run"] for x in r["c"] + r["c_branchy"] + r["taichi"]),
                "final_clock": all(x["clock"] == t0["clock"] for x in r["c"] + r["c_branchy"] + r["taichi"]),
                "max_overlap": c0["max_overlap"] == t0["max_overlap"],
                "final_state": all(x["bitwise_equal"] for x in r["final_state_compare"]),
                "validation_build_counts": r["c_validation"]["by_kind"] == c0["by_kind"],
            }
            srcs = {x["engine_source"]["kernel_sources_sha256"] for x in r["taichi"]}
            r["taichi_engine_source"] = {**meta["engine_source"], "same_in_every_child":
                                         srcs == {meta["engine_source"]["kernel_sources_sha256"]}}
            if not all(r["identical"].values()):
                r["first_divergence"] = first_divergence(case, work, exe, events, cpu)
            for impl in IMPLS:
                xs = r[impl]
                r[f"{impl}_median"] = {k: median([x[k] for x in xs]) for k in
                                       ("ns_per_event", "events_per_s", "collisions_per_cpu_s", "wall_s", "cpu_s")}
            r["taichi_over_c_ns_per_event"] = r["taichi_median"]["ns_per_event"] / r["c_median"]["ns_per_event"]
            r["taichi_over_c_branchy_ns_per_event"] = (r["taichi_median"]["ns_per_event"]
                                                       / r["c_branchy_median"]["ns_per_event"])
            record["results"][name] = r
            save()

    # ---- table
    res = record["results"]
    print(f"\n{'case':14s} {'impl':9s} {'ns/event (repeats)':>30s} {'median':>8s} {'events/s':>10s} "
          f"{'coll/CPU s':>10s}  counts pair/wall/cell/stale")
    for name, r in res.items():
        for impl in IMPLS:
            reps = " ".join(f"{x['ns_per_event']:.1f}" for x in r[impl])
            m, k = r[f"{impl}_median"], r[impl][0]["by_kind"]
            print(f"{name:14s} {impl:9s} {reps:>30s} {m['ns_per_event']:8.1f} {m['events_per_s']:10.3g} "
                  f"{m['collisions_per_cpu_s']:10.3g}  {k['pair']}/{k['wall']}/{k['cell']}/{k['stale']}")
        ident = r["identical"]
        v = r["c_validation"]
        print(f"{'':14s} Taichi/C {r['taichi_over_c_ns_per_event']:.2f}, Taichi/C branchy "
              f"{r['taichi_over_c_branchy_ns_per_event']:.2f}; identical: "
              + ", ".join(f"{k}={'yes' if b else 'NO'}" for k, b in ident.items())
              + (f"; first divergence {r['first_divergence']}" if "first_divergence" in r else "")
              + f"; C check: overlap max {v['max_overlap']:.3g}, at clock {v['check']['overlap_at_clock']:.3g}, "
                f"momentum rel err {v['check']['max_pair_momentum_rel_err']:.2g}, cell errors "
                f"{v['check']['cell_errors']}, tree errors {v['check']['tree_errors']}")
    ratios = {}
    box = [f"box_N{n}" for n in sizes if f"box_N{n}" in res]
    if len(box) > 1:
        for impl in IMPLS:
            ratios[f"{impl}_ns_per_event_{box[-1]}_over_{box[0]}"] = (
                res[box[-1]][f"{impl}_median"]["ns_per_event"] / res[box[0]][f"{impl}_median"]["ns_per_event"])
    ratios.update({f"taichi_over_c_{name}": r["taichi_over_c_ns_per_event"] for name, r in res.items()})
    ratios.update({f"taichi_over_c_branchy_{name}": r["taichi_over_c_branchy_ns_per_event"] for name, r in res.items()})
    record["ratios"] = ratios
    print()
    for k, v in ratios.items():
        print(f"{k}: {v:.3f}")
    save()
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
