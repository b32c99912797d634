"""Benchmark of the analysis at paper scale, and of the MSD against freud.

    python -m benchmarks.bench_analysis [--frames 10000] [--disks 1000] [--threads N] [--runs 3]
        [--collision-rate R] [--msd-repeats 3] [--msd-only]

1. A synthetic paper-scale record (default 10^4 snapshots of 1000 disks,
   :func:`hopperhet.analysis.synthetic.channel_flow`) is written as an H5MD file.
2. A fresh child process loads it and runs the whole analysis with the default settings
   (r 0.05..1.5 step 0.05, l 1..L step 0.5, stride 10) and writes the results file; it
   reports the wall time of each part and the peak resident memory (``ru_maxrss``).  One
   child first fills the kernel cache; ``--runs`` children are timed (the median reported,
   every run listed); one more runs under ``tracemalloc`` for the peak traced Python/NumPy
   allocation (Taichi's own memory is not traced), untimed, since tracing slows the NumPy
   parts by a fifth.  Targets (the analysis with its permutation null, issue 13):
   run_analysis in <= 10 s on 2 cores (the median) and <= 4 GB (every run).
   ``--collision-rate R`` times the same record with per-disk collision counts (Poisson, R per
   time unit, twice that in the slow domains) as well, so that the collisions stage (issue 15)
   runs: ``analysis_with_collisions``.
3. MSD against ``freud.msd.MSD`` (window mode) on the same data: the record's flow-subtracted
   displacements with re-insertion jumps removed, every disk followed over the whole record,
   every frame a time origin.  freud gives all lags by FFT; hopperhet evaluates its
   quasi-logarithmic lag grid.  Both run in one process with the same thread count
   (Taichi's, given to freud), interleaved ``--msd-repeats`` times; the minimum time of
   each is reported, with every run and the load average.  The largest relative
   differences at the common lags are reported against freud (float32), plain NumPy
   direct differences in float64 and the FFT formula in float64.  Skipped with a message
   when freud is missing.  ``--msd-only`` runs only this step and replaces only the
   ``msd_vs_freud`` section of the output file.

Results go to ``benchmarks/results/analysis.json`` with the machine and versions.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import tempfile
import time
import tracemalloc

from benchmarks.common import ROOT, cpu_model, module_command, package_versions

HERE = os.path.dirname(os.path.abspath(__file__))


def child(run_path: str, out_path: str, threads: int | None, trace: bool = False) -> dict:
    """Timed analysis of one file in this (fresh) process; with ``trace``, under ``tracemalloc``
    (its peak traced allocation reported; the tracing slows the NumPy parts, by about 1.8 s of
    9.4 here, so the timed runs go without it)."""
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    from hopperhet.analysis import AnalysisSettings, load_trajectory, run_analysis, save_results
    from hopperhet.analysis._taichi import ensure_taichi
    from hopperhet.analysis.trajectory import file_sha256

    ensure_taichi(threads)
    t_import = time.perf_counter()
    traj = load_trajectory(run_path)
    t_load = time.perf_counter()
    sha = file_sha256(run_path)
    stages: dict[str, float] = {}
    last = {"stage": None, "t": time.perf_counter()}

    def progress(stage, fraction):
        if stage != last["stage"]:
            now = time.perf_counter()
            if last["stage"] is not None:
                stages[last["stage"]] = stages.get(last["stage"], 0.0) + now - last["t"]
            last.update(stage=stage, t=now)

    t_a = time.perf_counter()
    result = run_analysis(traj, AnalysisSettings(), progress=progress, threads=threads, input_sha256=sha)
    t_b = time.perf_counter()
    save_results(result, out_path)
    t_end = time.perf_counter()
    traced_peak = None
    if trace:
        _, traced_peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    return {
        "wall_s": {"import_and_taichi_init": t_import - t0, "load": t_load - t_import, "sha256": t_a - t_load,
                   "analysis": t_b - t_a, "save": t_end - t_b, "total": t_end - t0,
                   "analysis_stages": stages},
        "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
        "peak_traced_gb": None if traced_peak is None else traced_peak / 1e9,
        "summary": {k: (None if isinstance(v, float) and v != v else v) for k, v in result.summary.items()},
        "n_frames": traj.n_frames, "n_disks": traj.n_disks, "region": list(result.region),
    }


def msd_comparison(run_path: str, threads: int | None, repeats: int = 3) -> dict:
    """hopperhet's MSD kernel against freud on the same flow-subtracted displacements.

    Both run with the same number of threads (Taichi's, given to freud's TBB pool), in this
    process, interleaved ``repeats`` times; the minimum of each is the reported time.
    """
    import numpy as np

    from hopperhet.analysis import AnalysisSettings, load_trajectory
    from hopperhet.analysis._taichi import ensure_taichi
    from hopperhet.analysis.msd import group_msd, lag_frames
    from hopperhet.analysis.origins import Origins
    from hopperhet.analysis.pipeline import prepare
    from hopperhet.runtime import taichi_threads

    try:
        import freud
    except ImportError:
        return {"skipped": "freud is not importable (pip install freud-analysis)"}
    ensure_taichi(threads)
    n_threads = taichi_threads()
    freud.parallel.set_num_threads(n_threads)
    traj = load_trajectory(run_path)
    prep = prepare(traj, AnalysisSettings())
    steps = prep.steps.copy()  # [N, F, 2]
    steps[traj.reinserted_mask().T] = 0.0  # the jump is never motion
    n_disks, n_frames, _ = steps.shape
    cumulative = np.cumsum(steps, axis=1)
    del steps, prep
    # every frame an origin, every disk followed to the end of the record
    t0 = np.arange(n_frames - 1, dtype=np.int32)
    n_items = t0.size * n_disks
    origins = Origins(t0_frames=t0, offsets=(np.arange(t0.size + 1) * n_disks).astype(np.int32),
                      frame=np.repeat(t0, n_disks), origin=np.repeat(np.arange(t0.size, dtype=np.int32), n_disks),
                      disk=np.tile(np.arange(n_disks, dtype=np.int32), t0.size),
                      end=np.full(n_items, n_frames - 1, np.int32),
                      position=np.broadcast_to(np.zeros(2), (n_items, 2)))
    lags = lag_frames(n_frames - 1, 20)
    groups = np.ones(n_items, np.int32)
    group_msd(cumulative, Origins(t0[:2], origins.offsets[:3], origins.frame[:2 * n_disks],
                                  origins.origin[:2 * n_disks], origins.disk[:2 * n_disks],
                                  origins.end[:2 * n_disks], origins.position[:2 * n_disks]),
              groups[:2 * n_disks], lags[:2], n_groups=1)  # compile outside the timing
    positions = np.zeros((n_frames, n_disks, 3))
    positions[:, :, :2] = cumulative.transpose(1, 0, 2)
    load_before = os.getloadavg()
    t_ours, t_freud = [], []
    for _ in range(max(1, repeats)):
        t = time.perf_counter()
        ours, count = group_msd(cumulative, origins, groups, lags, n_groups=1)
        t_ours.append(time.perf_counter() - t)
        t = time.perf_counter()
        theirs = freud.msd.MSD(mode="window").compute(positions).msd
        t_freud.append(time.perf_counter() - t)
    load_after = os.getloadavg()
    del positions
    diff = np.abs(ours[0] - theirs[lags])
    direct = _direct_msd_f64(cumulative, lags)
    fft = _window_msd_f64(cumulative.transpose(1, 0, 2))[lags]
    return {"hopperhet_s": min(t_ours), "freud_s": min(t_freud),
            "hopperhet_runs_s": t_ours, "freud_runs_s": t_freud,
            "threads": {"hopperhet_taichi": n_threads, "freud_tbb": freud.parallel.get_num_threads()},
            "load_average_before_after": [load_before, load_after],
            "freud_version": freud.__version__,
            "n_lags_hopperhet": int(lags.size), "n_lags_freud": int(theirs.size),
            "max_rel_diff_vs_numpy_direct_f64": float((np.abs(ours[0] - direct) / direct).max()),
            "max_abs_diff": float(diff.max()), "max_rel_diff": float((diff / np.abs(theirs[lags])).max()),
            "max_rel_diff_vs_float64_fft": float((np.abs(ours[0] - fft) / np.abs(fft)).max()),
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "note": "times: min over interleaved runs in one process, same thread count; "
                    "freud: all lags by FFT in float32; hopperhet: quasi-log lag grid in float64, "
                    "every frame an origin, all disks followed over the whole record; "
                    "max_rel_diff*: against freud (float32), NumPy direct differences in float64 "
                    "(per-origin mean, then mean over origins) and the FFT formula in float64"}


def _direct_msd_f64(cumulative, lags):
    """[nlag] plain NumPy MSD of every origin, cumulative [N, F, 2]: mean over origins t of the
    mean over disks of |C[:, t + m] - C[:, t]|^2."""
    import numpy as np

    out = np.empty(len(lags))
    for q, m in enumerate(lags):
        d = cumulative[:, m:] - cumulative[:, :-m]
        out[q] = np.square(d).sum(axis=2).mean(axis=0).mean()
    return out


def _window_msd_f64(x):
    """freud's window-mode algorithm (S1 - 2 S2, autocorrelation by FFT) in float64, x [F, N, 2]."""
    import numpy as np

    n = x.shape[0]
    d = np.square(x).sum(axis=2)
    d = np.append(d, np.zeros(x.shape[1:2])[None], axis=0)
    q = 2 * d.sum(axis=0)
    s1 = np.zeros(x.shape[:2])
    for m in range(n):
        q -= d[m - 1] + d[n - m]
        s1[m] = q / (n - m)
    s2 = 0.0
    for k in range(x.shape[2]):
        f = np.fft.rfft(x[:, :, k], n=2 * n, axis=0)
        s2 = s2 + np.fft.irfft(f * f.conjugate(), n=2 * n, axis=0)[:n] / (n - np.arange(n))[:, None]
    return (s1 - 2 * s2).mean(axis=1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--disks", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--output", default=os.path.join(HERE, "results", "analysis.json"))
    ap.add_argument("--runs", type=int, default=3,
                    help="timed analysis runs (each in a fresh process; median reported)")
    ap.add_argument("--collision-rate", type=float, default=None,
                    help="also time the record with per-disk collision counts at this rate per time unit "
                         "(the collisions stage of issue 15); recorded as analysis_with_collisions")
    ap.add_argument("--child", nargs=2, metavar=("RUN", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--trace", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--msd-repeats", type=int, default=3, help="interleaved MSD runs of each code (min reported)")
    ap.add_argument("--msd-only", action="store_true",
                    help="run only step 3 and replace the msd_vs_freud section of --output, keeping the rest")
    ap.add_argument("--msd-child", metavar="RUN", help=argparse.SUPPRESS)
    ap.add_argument("--note", default="", help="what else ran on the machine meanwhile (stored with the machine)")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(*args.child, args.threads, args.trace)))
        return 0
    if args.msd_child:
        print(json.dumps(msd_comparison(args.msd_child, args.threads, args.msd_repeats)))
        return 0

    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")
    from hopperhet.analysis.synthetic import channel_flow, write_h5md

    cmd = module_command("bench_analysis", "--msd-repeats", args.msd_repeats)
    cmd += ["--threads", str(args.threads)] if args.threads else []
    with tempfile.TemporaryDirectory(prefix="hopperhet-bench-") as tmp:
        run_path, out_path = os.path.join(tmp, "run.h5"), os.path.join(tmp, "results.h5")
        t = time.perf_counter()
        write_h5md(channel_flow(n_disks=args.disks, n_frames=args.frames, seed=1), run_path)
        t_gen = time.perf_counter() - t
        def analysis_child(path, *extra):
            return json.loads(subprocess.run(cmd + ["--child", path, out_path, *extra], check=True, cwd=str(ROOT),
                                             capture_output=True, text=True).stdout.strip().splitlines()[-1])

        def timed(path):
            """The median of --runs timed children (all listed), after one that fills the kernel cache."""
            analysis_child(path)
            runs = [analysis_child(path) for _ in range(max(1, args.runs))]
            walls = [r["wall_s"]["analysis"] for r in runs]
            out = runs[walls.index(sorted(walls)[len(walls) // 2])]
            out.update(analysis_s_runs=walls, peak_rss_gb_runs=[r["peak_rss_gb"] for r in runs])
            return out

        with_collisions = None
        if not args.msd_only:
            analysis = timed(run_path)
            traced = analysis_child(run_path, "--trace")
            analysis.update(peak_traced_gb=traced["peak_traced_gb"],
                            traced_run={"analysis_s": traced["wall_s"]["analysis"],
                                        "peak_rss_gb": traced["peak_rss_gb"]})
            if args.collision_rate is not None:
                coll_path = os.path.join(tmp, "run_collisions.h5")
                write_h5md(channel_flow(n_disks=args.disks, n_frames=args.frames, seed=1,
                                        collision_rate=args.collision_rate), coll_path)
                with_collisions = {"collision_rate": args.collision_rate, **timed(coll_path)}
        msd = json.loads(subprocess.run(cmd + ["--msd-child", run_path], check=True, cwd=str(ROOT),
                                        capture_output=True, text=True).stdout.strip().splitlines()[-1])
        size = os.path.getsize(run_path)
    machine = {"platform": platform.platform(), "processor": cpu_model(), "cpu_count": os.cpu_count(),
               "threads": args.threads, "load_average": os.getloadavg(), "note": args.note}
    versions = {"python": platform.python_version(), **package_versions(("hopperhet", "numpy", "h5py", "taichi"))}
    if args.msd_only:  # this section alone, with its own record, machine and versions
        report = {}
        if os.path.exists(args.output):
            with open(args.output, encoding="utf-8") as fh:
                report = json.load(fh)
        msd.update(record={"frames": args.frames, "disks": args.disks, "file_bytes": size},
                   machine=machine, versions=versions)
        report["msd_vs_freud"] = msd
        _write(report, args.output)
        print(json.dumps(msd, indent=2))
        return 0
    report = {
        "benchmark": "hopperhet analysis with the permutation null, synthetic channel_flow record, default settings "
                     "(stride 10, null K = 2 on every 8th origin)",
        "record": {"frames": args.frames, "disks": args.disks, "file_bytes": size, "generation_s": t_gen},
        "analysis": analysis,
        "targets": {"analysis_wall_s": 10, "memory_gb": 4,
                    "met": analysis["wall_s"]["analysis"] <= 10 and max(analysis["peak_rss_gb_runs"]) <= 4,
                    "judged_on": "the median of the timed runs; the largest peak RSS of any run",
                    "met_with_collisions": None if with_collisions is None else
                    with_collisions["wall_s"]["analysis"] <= 10 and max(with_collisions["peak_rss_gb_runs"]) <= 4},
        "analysis_with_collisions": with_collisions,
        "msd_vs_freud": msd,
        "machine": machine,
        "versions": versions,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    _write(report, args.output)
    print(json.dumps(report, indent=2))
    return 0


def _write(report: dict, path: str) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(report, fh, indent=2)


if __name__ == "__main__":
    raise SystemExit(main())
