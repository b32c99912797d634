"""Stress benchmark: run every case of tests/test_stress.py in its full form and record what happened.

    HOPPERHET_THREADS=1 python -m benchmarks.bench_stress [--size full|short] [--case NAME ...]
                                                          [--out benchmarks/results/stress.json]

The cases (and the driver that runs them in bounded batches) live in ``tests/test_stress.py``,
which this script loads by path, so the test suite and the benchmark can never drift apart.
Per case it records: events run, simulated time reached, the deepest overlap at any collision
(``engine.max_overlap``) and at any synchronisation scan, the energy-balance error
|E + dissipated - E0| / |E0| (a conservation error in the elastic cases), whether it finished,
or the EngineError it raised (code, message, disks named), the wall time and the event rate.
The full forms take a while (the 1e8-event run alone is about a minute per 1e8 / rate).
Results go to ``benchmarks/results/stress.json`` (``stress_short.json`` for ``--size short``).
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
import traceback
from pathlib import Path

from benchmarks.common import ROOT, machine_info  # the same machine/version record as the engine benchmark

HERE = Path(__file__).resolve().parent


def load_cases():
    spec = importlib.util.spec_from_file_location("hopperhet_stress_cases", ROOT / "tests" / "test_stress.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", choices=("full", "short"), default="full")
    ap.add_argument("--case", action="append", help="run only these cases (repeatable)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    os.environ.setdefault("HOPPERHET_THREADS", "1")
    stress = load_cases()
    names = args.case or list(stress.CASES)
    unknown = [n for n in names if n not in stress.CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; known: {', '.join(stress.CASES)}")
    out_path = args.out or HERE / "results" / ("stress.json" if args.size == "full" else "stress_short.json")
    record = {"benchmark": f"hopperhet stress cases ({args.size} form)", **machine_info(), "cases": {}}
    print(f"{'case':32s} {'events':>12s} {'t_sim':>10s} {'overlap':>10s} {'energy err':>10s} {'wall s':>8s}  outcome")
    for name in names:
        t0 = time.perf_counter()
        try:
            out = stress.CASES[name](args.size)
            res = out.to_json()
            expected_zeno = name in stress.ZENO_CASES
            if out.error is None:
                outcome = "finished" if out.finished else "OUT OF BUDGET"
            else:
                outcome = f"EngineError code {out.error_code} disks {out.error_disks}"
            res["expected"] = "ERR_ZENO" if expected_zeno else "finished clean"
            res["as_expected"] = (out.error_code == 4) if expected_zeno else (
                out.error is None and out.finished and out.deepest < stress.OVERLAP_TOL)
            print(f"{name:32s} {out.events:12,d} {out.sim_time:10.4g} {out.deepest:10.3g} "
                  f"{'-' if out.energy_error is None else format(out.energy_error, '.2e'):>10s} {out.wall_s:8.1f}  "
                  f"{outcome}{'' if res['as_expected'] else '  << NOT AS EXPECTED'}")
        except Exception as exc:  # noqa: BLE001 - record and go on with the next case
            res = {"case": name, "size": args.size, "crashed": f"{type(exc).__name__}: {exc}",
                   "traceback": traceback.format_exc(), "as_expected": False}
            print(f"{name:32s} crashed: {type(exc).__name__}: {exc}")
        res["total_wall_s"] = time.perf_counter() - t0
        record["cases"][name] = res
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(json.dumps(record, indent=2, default=str) + "\n")  # after every case: partial results survive
    bad = [n for n, r in record["cases"].items() if not r.get("as_expected")]
    print(f"\n{len(names) - len(bad)} of {len(names)} cases as expected" + (f"; not: {', '.join(bad)}" if bad else ""))
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
