"""Regime scan of issue 17, item 1: which hopper geometry gives a dense, homogeneous core?

For every configuration (channel width W, funnel angle, re-insertion rule) the opening D is
calibrated to a target flow velocity v_f with short runs (Beverloo: v_f linear in D^(3/2)),
and the run at the calibrated opening is analysed with :func:`hopperhet.analysis.run_analysis`
(region from the flow heuristic, ``region_source="auto"``).  The criteria below are fixed
before the scan and are not tuned: a region at least ``MIN_WIDTH`` wide and ``MIN_HEIGHT``
tall (d_s = 1) that passes every region check (v_y 10%, granular temperature 25%, area
fraction 3%, at least 5 d from the free surface and the funnel).  Configurations are ranked by
whether they meet them, then by the region's area.  Caging (the MSD slopes) is an outcome.

The scan is incremental: every finished run is appended to ``OUT/regime_scan.json`` at once,
and a re-run skips what is recorded (and reuses finished run files), so

    taskset -c 1 env HOPPERHET_THREADS=1 python paper_figures/regime_scan.py \
        --out paper_figures/regime --runs /work/runs/scan

continues where it stopped.  ``--stop-at HH:MM`` (UTC) launches no new simulation after that
time; ``--figure-only`` redraws the figure from the JSON record.
"""
from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import shlex
import subprocess
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hopperhet.io.jsonable import to_jsonable

#: The criteria, fixed before the scan (issue 17, item 2).
CRITERIA = {
    "min_region_width_d": 10.0,
    "min_region_height_d": 20.0,
    "tolerances": {"v_y": 0.10, "temperature": 0.25, "area_fraction": 0.03},
    "min_margin_to_surface_and_funnel_d": 5.0,
    "units": "d = d_s = 1 (the smaller diameter); the analysis' margin checks use its own d",
    "ranking": "meets all criteria first, then by region area (width x height)",
    "choice": "the default geometry is, among those run at every paper v_f (0.45, 1.13, 2.05: the criteria "
              "hold 'at every paper v_f'), the one with the largest fraction of its analysed runs (every seed, "
              "every v_f, at the calibrated openings) that meet all criteria, then the largest smallest region "
              "area over those runs (fixed before the W = 22 runs; coverage made the first key after the first "
              "draft, fraction first, put one-run variants at a single v_f on top)",
    "caging": "an outcome (MSD slopes), not a criterion",
}
WIDTHS = (12.0, 15.0, 20.0, 25.0)
ANGLES = (30.0, 45.0, 60.0)
TARGET_VF = 1.13
SLOW_VF = 0.45
#: Calibration: accept a run within GOAL of the target; after MAX_RUNS runs, accept the
#: closest one if within ACCEPT (the scan's tolerance), else record a failed calibration.
#: (The first session used GOAL = 0.06; each session records its values in the header.)
GOAL, ACCEPT, MAX_RUNS = 0.10, 0.10, 4
#: Beverloo offset k d (d_s) and default prefactor A of v_f = A (D - k)^1.5 / W: the shipped
#: W = 25 calibration (D = 5.84, 10.78 for v_f = 0.45, 1.13) gives k ~ 0, and with k = 0 the
#: W = 12, 15, 25 openings of issue 17 give A = 0.80.  Only the first guess uses A.
BEVERLOO_K, DEFAULT_PREFACTOR = 0.0, 0.80
C_R_POINTS = (0.1, 0.4, 1.0)


@dataclass(frozen=True)
class Scene:
    """One configuration of the scan (everything but the opening, which is calibrated)."""

    width: float
    angle: float
    target_vf: float = TARGET_VF
    insert_height: float = 2.0
    keep_exit_velocity: bool = False
    n: int = 1000
    wall_restitution: float = 1.0

    @property
    def key(self) -> str:
        rule = "exitv" if self.keep_exit_velocity else "rest"
        wall = "" if self.wall_restitution == 1.0 else f"_ew{self.wall_restitution:g}"
        return (f"W{self.width:g}_a{self.angle:g}_ins{self.insert_height:g}_{rule}{wall}"
                f"_N{self.n}_vf{self.target_vf:g}")

    def settings(self, opening: float) -> dict:
        """The ``--set`` overrides of the simulator for this scene at ``opening``."""
        return {"hopper.width": self.width, "hopper.funnel_angle": self.angle, "hopper.opening": round(opening, 3),
                "hopper.insert_height": self.insert_height,
                "hopper.keep_exit_velocity": "true" if self.keep_exit_velocity else "false",
                "particles.n": self.n, "collisions.wall_normal_restitution": self.wall_restitution}


@dataclass(frozen=True)
class Protocol:
    """Run protocol of the scan's short runs."""

    total_time: float = 150.0
    discard_time: float = 50.0
    dt_snap: float = 0.1
    seed: int = 1


@dataclass
class Record:
    """The JSON record: a header and one entry per run, saved after every change."""

    path: Path
    data: dict = field(default_factory=dict)

    @classmethod
    def open(cls, path: Path, header: dict) -> "Record":
        if not path.exists():
            return cls(path, {"header": header, "runs": []})
        data = json.loads(path.read_text())
        data["header"].setdefault("sessions", []).extend(header["sessions"])
        return cls(path, data)

    def runs_of(self, scene: Scene) -> list[dict]:
        """The calibration runs of ``scene`` (repeats with other seeds excluded)."""
        return [r for r in self.data["runs"] if r["scene_key"] == scene.key and r.get("role") != "repeat"]

    def add(self, entry: dict) -> None:
        """Record ``entry`` (replacing, in place, the entry of the same run file) and save."""
        files = [r["file"] for r in self.data["runs"]]
        if entry["file"] in files:
            self.data["runs"][files.index(entry["file"])] = entry
        else:
            self.data["runs"].append(entry)
        self.save()

    def save(self) -> None:
        self.data["configurations"] = summarise(self.data["runs"])
        self.data["robustness"] = robustness(self)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(to_jsonable(self.data), indent=1))
        tmp.replace(self.path)


# --------------------------------------------------------------------------- small helpers


def analysis_code_tag() -> dict:
    """The analysis code in use: git HEAD, whether hopperhet/analysis differs from it, a hash of its files."""
    import hashlib

    root = Path(__file__).resolve().parent.parent
    files = sorted((root / "hopperhet" / "analysis").glob("*.py"))
    digest = hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()[:16]
    git = lambda *a: subprocess.run(["git", *a], capture_output=True, text=True, cwd=root).stdout.strip()  # noqa
    return {"git_head": git("rev-parse", "--short", "HEAD"),
            "analysis_dirty": bool(git("status", "--porcelain", "--", "hopperhet/analysis")),
            "analysis_sha256_16": digest, "loaded_utc": _utc_now().isoformat(timespec="seconds")}


def _utc_now() -> dt.datetime:
    return dt.datetime.now(dt.timezone.utc)


def session_header(protocol: Protocol) -> dict:
    """Header of the record: criteria, protocol, machine and date."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).resolve().parent).stdout.strip()
    except OSError:
        commit = ""
    session = {"started_utc": _utc_now().isoformat(timespec="seconds"), "nproc": os.cpu_count(),
               "load_average": list(os.getloadavg()), "affinity": sorted(os.sched_getaffinity(0)),
               "git_commit": commit, "argv": sys.argv,
               "calibration": {"goal": GOAL, "accept": ACCEPT, "max_runs": MAX_RUNS}}
    return {"criteria": CRITERIA, "protocol": asdict(protocol),
            "calibration": {"goal": GOAL, "accept": ACCEPT, "max_runs": MAX_RUNS, "beverloo_k": BEVERLOO_K,
                            "rule": "first D from a Beverloo fit v_f = A (D - k)^1.5 / W of the runs so far; "
                                    "then one-point Beverloo step; then linear interpolation of v_f in "
                                    "D^1.5 between the two runs nearest the target"},
            "analysis": {"region_source": "auto", "null_samples": 4, "r_grid": [0.05, 1.5, 0.05]},
            "definitions": {
                "passes_per_disk_500": "Q (disks leaving per time unit, steady part of the run) * 500 / N",
                "msd_min_slope": "minimum local log-log slope of msd['all'] over lags 0.1 <= t <= t_cross/2",
                "hh_slow_slope_intermediate": "log-log least-squares slope of msd['hh_slow'] over lags "
                                              "1 <= t <= t_cross/2; also its minimum local slope there",
                "region_median_temperature/area_fraction": "median over the region's rows of region_profile",
            },
            "sessions": [session]}


# --------------------------------------------------------------------------- simulation
def run_file(runs: Path, scene: Scene, opening: float, protocol: Protocol) -> Path:
    return runs / f"{scene.key}_D{opening:.3f}_T{protocol.total_time:g}_s{protocol.seed}.h5"


def simulate_command(scene: Scene, opening: float, protocol: Protocol, path: Path, mode: str) -> list[str]:
    """The ``hopperhet simulate`` command line (one thread; ``mode``: new, resume or overwrite)."""
    sets = dict(scene.settings(opening))
    sets.update({"run.total_time": protocol.total_time, "run.discard_time": protocol.discard_time,
                 "run.dt_snap": protocol.dt_snap, "run.seed": protocol.seed})
    cmd = ["hopperhet", "simulate", "--threads", "1", "--quiet", "-o", str(path)]
    for key, value in sets.items():
        cmd += ["--set", f"{key}={value}"]
    if mode == "resume":
        cmd += ["--resume"]
    elif mode == "overwrite":
        cmd += ["--overwrite"]
    return cmd


def is_finished(path: Path) -> bool:
    """True when ``path`` is a finished run (its flow analysis is stored)."""
    from hopperhet.io import FileError, RunFile

    try:
        with RunFile.open(path) as run:
            return run.text("flow_analysis_json") is not None
    except FileError:
        return False


def simulate(scene: Scene, opening: float, protocol: Protocol, runs: Path) -> tuple[Path, dict]:
    """Run (or resume, or reuse) the simulation; returns the file and run facts."""
    path = run_file(runs, scene, opening, protocol)
    info = {"command": shlex.join(simulate_command(scene, opening, protocol, path, "new")), "reused": False}
    if is_finished(path):
        info["reused"] = True
        return path, info
    mode = "resume" if path.exists() else "new"
    t0 = time.time()
    proc = subprocess.run(simulate_command(scene, opening, protocol, path, mode), capture_output=True, text=True)
    if proc.returncode != 0 and mode == "resume":
        proc = subprocess.run(simulate_command(scene, opening, protocol, path, "overwrite"), capture_output=True,
                              text=True)
    info["wall_s"] = time.time() - t0
    info["returncode"] = proc.returncode
    info["summary"] = (proc.stdout + proc.stderr).strip().splitlines()[-3:]
    if proc.returncode != 0:
        raise RuntimeError(f"simulate failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return path, info


def flow_facts(path: Path, n: int) -> dict:
    """v_f and Q of the simulator's stored flow analysis, the exit count, passes per disk."""
    from hopperhet.calibration import measure_run
    from hopperhet.io import RunFile

    point = measure_run(path)
    finite = lambda v: float(v) if v is not None and math.isfinite(v) else None  # noqa: E731
    with RunFile.open(path) as run:
        history = run.history(("exited", "time"))
    exited, times = history["exited"], history["time"]
    return {"v_f_sim": finite(point.v_f), "v_f_sim_err": finite(point.v_f_err), "Q": finite(point.Q),
            "Q_err": finite(point.Q_err),
            "exited_total": int(exited[-1]) if exited.size else None, "t_end": float(times[-1]) if times.size else None,
            "passes_per_disk_500": finite(point.Q * 500.0 / n),
            "region_sim": point.extra.get("region"), "t_start_steady": point.extra.get("t_start")}


# --------------------------------------------------------------------------- calibration
def beverloo_prefactor(runs: list[dict], angle: float) -> float:
    """A in v_f = A (D - k)^1.5 / W, from the recorded runs of this angle (else all; else the default)."""
    def fit(rows):
        vals = [r["v_f_sim"] * r["scene"]["width"] / (r["opening"] - BEVERLOO_K) ** 1.5 for r in rows
                if r.get("v_f_sim") and r["opening"] > BEVERLOO_K and r["v_f_sim"] > 0.1]
        return float(np.median(vals)) if vals else None

    same = [r for r in runs if r["scene"]["angle"] == angle and not r["scene"]["keep_exit_velocity"]]
    return fit(same) or fit(runs) or DEFAULT_PREFACTOR


def next_opening(scene: Scene, points: list[tuple[float, float]], all_runs: list[dict]) -> float:
    """The next opening to try for ``scene`` given its (D, v_f) ``points`` so far."""
    target = scene.target_vf
    if not points:
        a = beverloo_prefactor(all_runs, scene.angle)
        return BEVERLOO_K + (target * scene.width / a) ** (2.0 / 3.0)
    flowing = [(d, v) for d, v in points if v > 0.05]
    if not flowing:  # clogged: open up
        return max(d for d, _ in points) * 1.3
    if len(flowing) == 1:
        d0, v0 = flowing[0]
        return BEVERLOO_K + (d0 - BEVERLOO_K) * (target / v0) ** (2.0 / 3.0)
    below = sorted([p for p in flowing if p[1] < target], key=lambda p: target - p[1])
    above = sorted([p for p in flowing if p[1] >= target], key=lambda p: p[1] - target)
    pair = [below[0], above[0]] if below and above else sorted(flowing, key=lambda p: abs(p[1] - target))[:2]
    (d1, v1), (d2, v2) = pair
    x1, x2 = d1 ** 1.5, d2 ** 1.5
    if abs(v2 - v1) < 1e-9 or abs(x2 - x1) < 1e-12:
        return BEVERLOO_K + (d1 - BEVERLOO_K) * (target / v1) ** (2.0 / 3.0)
    x = x1 + (target - v1) * (x2 - x1) / (v2 - v1)
    return max(x, 1e-6) ** (2.0 / 3.0)


def calibration_state(scene: Scene, runs: list[dict]) -> tuple[dict | None, bool]:
    """(the accepted run or None, whether calibration is over) from the scene's runs."""
    flowing = [r for r in runs if r.get("v_f_sim") is not None]
    if not flowing:
        return None, len(runs) >= MAX_RUNS
    best = min(flowing, key=lambda r: abs(r["v_f_sim"] / scene.target_vf - 1.0))
    err = abs(best["v_f_sim"] / scene.target_vf - 1.0)
    if err <= GOAL:
        return best, True
    if len(runs) >= MAX_RUNS:
        return (best if err <= ACCEPT else None), True
    return None, False


# --------------------------------------------------------------------------- analysis
def _local_slopes(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    ok = (t > 0) & np.isfinite(y) & (y > 0)
    slopes = np.full(t.shape, np.nan)
    if ok.sum() >= 3:
        slopes[ok] = np.gradient(np.log(y[ok]), np.log(t[ok]))
    return slopes


def msd_measures(res) -> dict:
    """Minimum local slope of the all-disk MSD on [0.1, t_cross/2]; the hh_slow slope on [1, t_cross/2]."""
    t = np.asarray(res.msd_lag_time, dtype=float)
    hi = 0.5 * res.t_cross if math.isfinite(res.t_cross) else t.max()
    out = {"t_cross": res.t_cross, "msd_window": [0.1, hi]}
    win = (t >= 0.1) & (t <= hi)
    s_all = _local_slopes(t, np.asarray(res.msd["all"], dtype=float))
    out["msd_min_slope"] = float(np.nanmin(s_all[win])) if np.isfinite(s_all[win]).any() else None
    out["msd_min_slope_lag"] = float(t[win][np.nanargmin(s_all[win])]) if out["msd_min_slope"] is not None else None
    y = np.asarray(res.msd["hh_slow"], dtype=float)
    mid = (t >= 1.0) & (t <= hi) & np.isfinite(y) & (y > 0)
    if mid.sum() >= 3:
        out["hh_slow_slope_intermediate"] = float(np.polyfit(np.log(t[mid]), np.log(y[mid]), 1)[0])
        s = _local_slopes(t, y)
        out["hh_slow_min_local_slope"] = float(np.nanmin(s[mid]))
    out["hh_slow_window"] = [1.0, hi]
    return out


def region_measures(res) -> dict:
    """Region size, margins, checks, and the median area fraction and temperature in it."""
    x0, x1, y0, y1 = (float(v) for v in res.region)
    prof, checks = res.region_profile, res.region_checks
    edges = np.asarray(prof["y_edges"], dtype=float)
    mid = 0.5 * (edges[:-1] + edges[1:])
    rows = (mid >= y0) & (mid <= y1) & (np.asarray(prof["count"]) > 0)
    source = res.settings.get("resolved", {}).get("region_source", "")
    med = lambda name: float(np.nanmedian(np.asarray(prof[name], dtype=float)[rows])) if rows.any() else None  # noqa
    return {"region": [x0, x1, y0, y1], "region_width": x1 - x0, "region_height": y1 - y0,
            "region_area": (x1 - x0) * (y1 - y0), "pile_surface": prof.get("surface"),
            "funnel_top": prof.get("funnel_top"), "surface_margin": checks.get("surface_margin"),
            "funnel_margin": checks.get("funnel_margin"), "region_source": source,
            "heuristic_passed": "v_y only" not in source,
            "checks": {k: checks.get(k) for k in ("v_y_deviation", "temperature_deviation",
                                                  "area_fraction_deviation", "v_y_columns_deviation",
                                                  "failed", "passed")},
            "region_median_area_fraction": med("area_fraction"), "region_median_temperature": med("temperature")}


def xi_measures(res) -> dict:
    """c(r) at C_R_POINTS, r_c and xi* with their validity."""
    r = np.asarray(res.r, dtype=float)
    c = np.asarray(res.censored_fraction, dtype=float)
    c_at = {f"{x:g}": float(c[np.argmin(abs(r - x))]) for x in C_R_POINTS}
    return {"censored_fraction_at": c_at, "r_c": res.r_c, "r_c_valid": bool(res.r_c_valid),
            "r_c_reason": res.r_c_reason, "xi_star": res.xi_star, "xi_excess_star": res.xi_excess_star,
            "r_valid_max": res.r_valid_max, "v_f_mean": res.v_f_mean}


_CODE_TAG: dict | None = None  # the analysis code tag, taken when hopperhet.analysis is first imported


def analyse(path: Path) -> dict:
    """The full analysis of the calibrated run (retried while the analysis package is mid-edit)."""
    import dataclasses

    for attempt in range(4):
        try:
            from hopperhet.analysis import AnalysisSettings, load_trajectory, run_analysis

            global _CODE_TAG
            _CODE_TAG = _CODE_TAG or analysis_code_tag()
            t0 = time.time()
            traj = load_trajectory(path)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                res = run_analysis(traj, AnalysisSettings(region_source="auto", null_samples=4,
                                                          r_grid=(0.05, 1.5, 0.05)), threads=1)
            out = {**region_measures(res), **msd_measures(res), **xi_measures(res)}
            out["analysis_wall_s"] = time.time() - t0
            settings = AnalysisSettings(region_source="auto", null_samples=4, r_grid=(0.05, 1.5, 0.05))
            out["analysis_settings"] = {f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)}
            out["analysis_code"] = _CODE_TAG
            out["analysis_warnings"] = sorted({str(w.message)[:300] for w in caught})
            return out
        except (ImportError, TypeError, AttributeError) as exc:
            print(f"  analysis failed ({exc!r}); retry in 60 s", flush=True)
            if attempt == 3:
                return {"analysis_error": repr(exc)}
            time.sleep(60)
            for mod in [m for m in sys.modules if m.startswith("hopperhet.analysis")]:
                del sys.modules[mod]
            _CODE_TAG = None
    return {}


# --------------------------------------------------------------------------- criteria, summary
def meets_criteria(entry: dict) -> dict:
    """Which of the fixed criteria the analysed run meets (True/False per criterion)."""
    if "region_width" not in entry:
        return {"all": False, "analysed": False}
    margin = CRITERIA["min_margin_to_surface_and_funnel_d"]
    m = {"width": entry["region_width"] >= CRITERIA["min_region_width_d"],
         "height": entry["region_height"] >= CRITERIA["min_region_height_d"],
         "checks_passed": bool(entry["checks"].get("passed")) and entry["heuristic_passed"],
         "surface_margin": (entry.get("surface_margin") or -1) >= margin,
         "funnel_margin": (entry.get("funnel_margin") or -1) >= margin}
    m["all"] = all(m.values())
    m["failed"] = [k for k, v in m.items() if k != "all" and not v]
    return m


def summarise(runs: list[dict]) -> list[dict]:
    """One row per configuration (its calibrated run), ranked by the criteria then region area."""
    rows = []
    for key in dict.fromkeys(r["scene_key"] for r in runs):
        every = [r for r in runs if r["scene_key"] == key]
        mine = [r for r in every if r.get("role") != "repeat"]
        calibrated = [r for r in mine if r.get("role") == "calibrated"]
        row = {"scene_key": key, "scene": mine[0]["scene"], "n_runs": len(mine),
               "openings_tried": [r["opening"] for r in mine], "v_f_tried": [r.get("v_f_sim") for r in mine]}
        if calibrated:
            c = calibrated[-1]
            row.update({"file": c["file"], "opening": c["opening"], "v_f_sim": c.get("v_f_sim"),
                        "criteria": c.get("criteria")})
            for k in ("v_f_mean", "region_width", "region_height", "region_area", "passes_per_disk_500",
                      "region_median_temperature", "region_median_area_fraction",
                      "msd_min_slope", "hh_slow_slope_intermediate", "r_c", "r_c_valid", "xi_star"):
                row[k] = c.get(k)
        row["repeats"] = [{k: r.get(k) for k in ("seed", "opening", "v_f_sim", "v_f_mean", "region_width",
                                                 "region_height", "region_area", "msd_min_slope", "r_c", "xi_star",
                                                 "region_median_temperature", "region_median_area_fraction")}
                          | {"meets_all": (r.get("criteria") or {}).get("all"),
                             "failed": (r.get("criteria") or {}).get("failed")}
                          for r in every if r.get("role") == "repeat"]
        rows.append(row)
    rank = lambda r: (not (r.get("criteria") or {}).get("all", False), -(r.get("region_area") or 0.0))  # noqa
    return sorted(rows, key=rank)


# --------------------------------------------------------------------------- the scan
def late(stop_at: dt.datetime | None) -> bool:
    return stop_at is not None and _utc_now() >= stop_at


def run_and_measure(scene: Scene, opening: float, protocol: Protocol, runs: Path, record: Record,
                    role: str) -> dict:
    """Simulate ``scene`` at ``opening``, analyse the run, record and print the entry."""
    path, info = simulate(scene, opening, protocol, runs)
    entry = {"scene_key": scene.key, "scene": asdict(scene), "opening": opening, "file": str(path),
             "seed": protocol.seed, "total_time": protocol.total_time, "discard_time": protocol.discard_time,
             "dt_snap": protocol.dt_snap, "role": role, **info, **flow_facts(path, scene.n)}
    entry.update(analyse(path))
    entry["criteria"] = meets_criteria(entry)
    entry["finished_utc"] = _utc_now().isoformat(timespec="seconds")
    record.add(entry)
    vf = entry["v_f_sim"] if entry["v_f_sim"] is not None else math.nan
    print(f"  D = {opening:.3f}, seed {protocol.seed}: v_f = {vf:.3f} "
          f"(region {entry.get('v_f_mean') or math.nan:.3f}), "
          f"region {entry.get('region_width') or math.nan:.1f} x {entry.get('region_height') or math.nan:.1f}, "
          f"failed {entry['criteria'].get('failed')}, sim {info.get('wall_s', 0):.0f} s, "
          f"analysis {entry.get('analysis_wall_s', 0):.0f} s", flush=True)
    return entry


def repeat_scenes(record: Record, top: int, keys: list[str]) -> list[tuple[Scene, float]]:
    """(scene, calibrated opening) of the ``top`` best configurations at the target v_f, plus ``keys``."""
    rows = [r for r in record.data.get("configurations", []) if r.get("opening") is not None]
    target = [r for r in rows if r["scene"]["target_vf"] == TARGET_VF]
    chosen = target[:top] + [r for r in rows if r["scene_key"] in keys and r not in target[:top]]
    return [(Scene(**r["scene"]), r["opening"]) for r in chosen]


def repeat_runs(record: Record, protocol: Protocol, runs: Path, stop_at, seed: int, top: int, keys: list[str]) -> None:
    """Re-run chosen configurations at their calibrated opening with another ``seed``."""
    other = Protocol(protocol.total_time, protocol.discard_time, protocol.dt_snap, seed)
    for scene, opening in repeat_scenes(record, top, keys):
        if any(r["scene_key"] == scene.key and r["seed"] == seed for r in record.data["runs"]):
            continue
        if late(stop_at):
            print("  stop time reached", flush=True)
            return
        print(f"[{_utc_now():%H:%M:%S}] repeat {scene.key} seed {seed}", flush=True)
        run_and_measure(scene, opening, other, runs, record, "repeat")


#: Keys an earlier analysis keeps in ``earlier_analyses`` when a run is re-analysed.
EARLIER_KEYS = ("region", "region_width", "region_height", "region_source", "checks", "surface_margin",
                "funnel_margin", "region_median_area_fraction", "region_median_temperature", "msd_min_slope",
                "hh_slow_slope_intermediate", "censored_fraction_at", "r_c", "r_c_valid", "xi_star",
                "xi_excess_star", "v_f_mean", "criteria", "analysis_code")
#: What the first two sessions (before analysis_code was recorded) loaded: (session start, code).
UNTAGGED_SESSIONS = (("2026-12-16T22:34", {"git_head": "60c6015 (HEAD when hopperhet.analysis was imported at "
                                                        "~22:36 UTC; uncommitted edits unknown)"}),
                     ("2026-12-16T23:41:45", {"git_head": "ee1b75b (HEAD when hopperhet.analysis was imported at "
                                                        "~23:45 UTC)"}))


def _untagged_code(entry: dict) -> dict:
    """The analysis code of an entry analysed before the code tag was recorded."""
    code = {"git_head": "unknown"}
    for start, tag in UNTAGGED_SESSIONS:
        if entry.get("finished_utc", "") >= start:
            code = tag
    return code


def reanalyse(record: Record) -> None:
    """Re-analyse every recorded run with the analysis code now in the tree (keeping the earlier
    results in ``earlier_analyses``); runs analysed with that same code are skipped."""
    tag = analysis_code_tag()["analysis_sha256_16"]
    for entry in list(record.data["runs"]):
        if (entry.get("analysis_code") or {}).get("analysis_sha256_16") == tag:
            continue
        print(f"[{_utc_now():%H:%M:%S}] re-analyse {Path(entry['file']).name}", flush=True)
        earlier = {k: entry.get(k) for k in EARLIER_KEYS}
        earlier["analysis_code"] = entry.get("analysis_code") or _untagged_code(entry)
        new = {**entry, **analyse(Path(entry["file"]))}
        new["earlier_analyses"] = entry.get("earlier_analyses", []) + [earlier]
        new["criteria"] = meets_criteria(new)
        record.add(new)


def scan_scene(scene: Scene, record: Record, protocol: Protocol, runs: Path, stop_at) -> dict | None:
    """Calibrate ``scene`` and analyse its calibrated run; returns that run's entry (or None)."""
    print(f"[{_utc_now():%H:%M:%S}] {scene.key}", flush=True)
    while True:
        mine = record.runs_of(scene)
        best, done = calibration_state(scene, mine)
        if done:
            break
        if late(stop_at):
            print("  stop time reached", flush=True)
            return None
        opening = next_opening(scene, [(r["opening"], r.get("v_f_sim") or 0.0) for r in mine], record.data["runs"])
        opening = round(min(max(opening, 2.5), scene.width - 2.0), 3)
        if any(abs(r["opening"] - opening) < 1e-3 for r in mine):
            opening = round(opening * 1.02, 3)
        run_and_measure(scene, opening, protocol, runs, record, "calibration")
    if best is None:
        print("  calibration failed", flush=True)
        return None
    if best.get("role") != "calibrated":
        record.add({**best, "role": "calibrated"})
        print(f"  calibrated: D = {best['opening']:.3f}, v_f = {best['v_f_sim']:.3f}", flush=True)
    return best


def robustness(record: Record) -> list[dict]:
    """One row per geometry (W, angle, re-insertion rule, wall restitution): its analysed runs at
    calibrated openings (every seed, every v_f), the fraction meeting all criteria and the smallest
    region area, ranked by ``CRITERIA["choice"]`` (the v_f covered, then the fraction, then the area)."""
    calibrated = {(r["scene_key"], r["opening"]) for r in record.data["runs"] if r.get("role") == "calibrated"}
    rows: dict[str, dict] = {}
    for r in record.data["runs"]:
        if (r["scene_key"], r["opening"]) not in calibrated or "region_width" not in r:
            continue
        s = r["scene"]
        geo = Scene(**{**s, "target_vf": TARGET_VF}).key
        geo = geo.rsplit("_vf", 1)[0]
        row = rows.setdefault(geo, {"geometry": geo, "runs": []})
        row["runs"].append({"target_vf": s["target_vf"], "seed": r["seed"], "opening": r["opening"],
                            "v_f_sim": r.get("v_f_sim"), "region_width": r["region_width"],
                            "region_height": r["region_height"], "meets_all": bool(r["criteria"].get("all")),
                            "failed": r["criteria"].get("failed")})
    for row in rows.values():
        runs = row["runs"]
        row["n_runs"] = len(runs)
        row["n_meeting"] = sum(x["meets_all"] for x in runs)
        row["fraction_meeting"] = row["n_meeting"] / len(runs)
        row["v_f_covered"] = sorted({x["target_vf"] for x in runs})
        row["min_region_area"] = min(x["region_width"] * x["region_height"] for x in runs)
    rank = lambda r: (-len(r["v_f_covered"]), -r["fraction_meeting"], -r["min_region_area"])  # noqa: E731
    return sorted(rows.values(), key=rank)


def parse_scene(text: str) -> list[Scene]:
    """``W:angle`` (both v_f of the scan), ``W:angle:v_f``, ``W:angle:v_f:e_wall`` or
    ``W:angle:v_f:e_wall:N``."""
    parts = [float(v) for v in text.split(":")]
    if len(parts) not in (2, 3, 4, 5):
        raise argparse.ArgumentTypeError(f"--scene {text!r}: expected W:angle[:v_f[:e_wall[:N]]]")
    vfs = parts[2:3] or [TARGET_VF, SLOW_VF]
    wall = parts[3] if len(parts) >= 4 else 1.0
    n = int(parts[4]) if len(parts) == 5 else 1000
    return [Scene(parts[0], parts[1], target_vf=v, wall_restitution=wall, n=n) for v in vfs]


def grid() -> list[Scene]:
    """The grid at the target v_f, re-insertion at rest: the 45-degree row first."""
    return [Scene(w, a) for a in (45.0, 60.0, 30.0) for w in WIDTHS]


def ranked_grid_scenes(record: Record) -> list[Scene]:
    """The analysed grid geometries, best first (the ranking of :func:`summarise`)."""
    out = []
    for row in record.data.get("configurations", []):
        s = row["scene"]
        if (s["width"] in WIDTHS and s["angle"] in ANGLES and not s["keep_exit_velocity"]
                and s["insert_height"] == 2.0 and s["target_vf"] == TARGET_VF and row.get("region_area")):
            out.append(Scene(**s))
    return out


def variants(ranked: list[Scene]) -> list[Scene]:
    """After the grid: the re-insertion variants of the best geometry, v_f = 0.45 there, and
    the small 10-degree angle (0 is rejected by the config)."""
    best = ranked[0]
    return [Scene(best.width, best.angle, keep_exit_velocity=True),
            Scene(best.width, best.angle, insert_height=6.0),
            Scene(best.width, best.angle, target_vf=SLOW_VF),
            Scene(best.width, 10.0)]


def slow_variants(ranked: list[Scene]) -> list[Scene]:
    """v_f = 0.45 for the second-best grid geometry (the best one is in :func:`variants`)."""
    return [Scene(s.width, s.angle, target_vf=SLOW_VF) for s in ranked[1:2]]


# --------------------------------------------------------------------------- figure
FIGURE_KEYS = ("region_height", "region_width", "v_f_sim", "msd_min_slope", "region_median_temperature",
               "region_median_area_fraction")


def figure(record: Record, path: Path) -> None:
    """Region height and width against W for each angle (criterion lines), and the v_f reached."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in record.data.get("configurations", []) if r.get("region_width") is not None]
    fig, axes = plt.subplots(2, 3, figsize=(14, 8))
    axes = axes.ravel()
    markers = {30.0: "o", 45.0: "s", 60.0: "^", 10.0: "v"}
    for angle in sorted({r["scene"]["angle"] for r in rows}):
        line_rows = sorted([r for r in rows if r["scene"]["angle"] == angle and not r["scene"]["keep_exit_velocity"]
                            and r["scene"]["insert_height"] == 2.0 and r["scene"]["target_vf"] == TARGET_VF],
                           key=lambda r: r["scene"]["width"])
        if not line_rows:
            continue
        w = [r["scene"]["width"] for r in line_rows]
        for ax, key in zip(axes, FIGURE_KEYS):
            line, = ax.plot(w, [r.get(key) if r.get(key) is not None else np.nan for r in line_rows], "-",
                            marker=markers.get(angle, "x"), mfc="none", label=f"{angle:g} deg")
            for r in line_rows:  # other seeds at the same opening: small crosses
                reps = [x.get(key) for x in r.get("repeats", []) if x.get(key) is not None]
                ax.plot([r["scene"]["width"]] * len(reps), reps, "x", ms=4, color=line.get_color())
            ok = [i for i, r in enumerate(line_rows) if (r.get("criteria") or {}).get("all")]
            ax.plot([w[i] for i in ok], [line_rows[i].get(key) for i in ok], ls="none",
                    marker=markers.get(angle, "x"), color=line.get_color())
    others = [r for r in rows if r["scene"]["keep_exit_velocity"] or r["scene"]["insert_height"] != 2.0
              or r["scene"]["target_vf"] != TARGET_VF]
    for r in others:
        s = r["scene"]
        lab = ("exit v" if s["keep_exit_velocity"] else f"ins {s['insert_height']:g}") + \
              (f", v_f {s['target_vf']:g}" if s["target_vf"] != TARGET_VF else "")
        for ax, key in zip(axes, FIGURE_KEYS):
            if r.get(key) is not None:
                ax.plot([s["width"]], [r[key]], "k*", ms=8)
                ax.annotate(lab, (s["width"], r[key]), fontsize=7, xytext=(3, 3), textcoords="offset points")
    axes[0].axhline(CRITERIA["min_region_height_d"], color="k", ls=":", lw=1)
    axes[1].axhline(CRITERIA["min_region_width_d"], color="k", ls=":", lw=1)
    axes[2].axhspan(TARGET_VF * (1 - ACCEPT), TARGET_VF * (1 + ACCEPT), color="0.9")
    axes[3].axhline(1.0, color="k", ls=":", lw=1)
    titles = ("region height (d)", "region width (d)", "v_f reached (simulator's region)",
              "min local MSD slope, all disks", "median granular temperature in region",
              "median area fraction in region")
    for ax, title in zip(axes, titles):
        ax.set_xlabel("channel width W (d)")
        ax.set_title(title, fontsize=10)
    axes[0].legend(fontsize=8, title="funnel angle", title_fontsize=8)
    fig.suptitle(f"Regime scan (N = 1000, T = {record.data['header']['protocol']['total_time']:g}); filled: "
                 "meets all criteria (>= 10 x 20 d, all checks, >= 5 d margins); x: other seeds, same D; "
                 "*: variants (seed 1)",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# --------------------------------------------------------------------------- main
def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("paper_figures/regime"), help="folder of the JSON and figure")
    p.add_argument("--runs", type=Path, default=Path("/work/runs/scan"), help="folder of the run files")
    p.add_argument("--stop-at", default=None, help="UTC HH:MM after which no new simulation is started")
    p.add_argument("--total-time", type=float, default=150.0)
    p.add_argument("--discard", type=float, default=50.0)
    p.add_argument("--dt-snap", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--no-variants", action="store_true", help="the grid only")
    p.add_argument("--figure-only", action="store_true", help="redraw the figure from the record")
    p.add_argument("--reanalyse", action="store_true",
                   help="only re-analyse the recorded runs whose analysis code differs from the tree's")
    p.add_argument("--scene", action="append", default=[], type=parse_scene,
                   help="a further geometry to calibrate and analyse after the grid: W:angle (v_f 1.13 and 0.45), "
                        "W:angle:v_f, W:angle:v_f:e_wall or W:angle:v_f:e_wall:N (repeatable)")
    p.add_argument("--repeat-seed", type=int, default=None,
                   help="after the scan, re-run the best configurations with this seed at their opening")
    p.add_argument("--repeat-top", type=int, default=2,
                   help="how many of the best configurations (at the target v_f) --repeat-seed re-runs")
    p.add_argument("--repeat-key", action="append", default=[],
                   help="a further configuration (its scene key) for --repeat-seed (repeatable)")
    return p.parse_args(argv)


def stop_time(text: str | None) -> dt.datetime | None:
    """Today's (or tomorrow's, if already past by > 12 h) UTC time HH:MM."""
    if not text:
        return None
    hh, mm = (int(v) for v in text.split(":"))
    now = _utc_now()
    at = now.replace(hour=hh, minute=mm, second=0, microsecond=0)
    return at + dt.timedelta(days=1) if (now - at).total_seconds() > 12 * 3600 else at


def main(argv=None) -> int:
    args = parse_args(argv)
    protocol = Protocol(args.total_time, args.discard, args.dt_snap, args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    args.runs.mkdir(parents=True, exist_ok=True)
    record = Record.open(args.out / "regime_scan.json", session_header(protocol))
    record.save()
    if args.reanalyse:
        reanalyse(record)
    elif not args.figure_only:
        stop_at = stop_time(args.stop_at)
        for scene in grid():
            scan_scene(scene, record, protocol, args.runs, stop_at)
            figure(record, args.out / "regime_scan.png")
        for scene in [s for group in args.scene for s in group]:
            scan_scene(scene, record, protocol, args.runs, stop_at)
            figure(record, args.out / "regime_scan.png")
        ranked = ranked_grid_scenes(record)
        if ranked and not args.no_variants:
            for scene in variants(ranked):
                scan_scene(scene, record, protocol, args.runs, stop_at)
                figure(record, args.out / "regime_scan.png")
        if args.repeat_seed is not None:
            repeat_runs(record, protocol, args.runs, stop_at, args.repeat_seed, args.repeat_top, args.repeat_key)
            figure(record, args.out / "regime_scan.png")
        if ranked and not args.no_variants:
            for scene in slow_variants(ranked):
                scan_scene(scene, record, protocol, args.runs, stop_at)
                figure(record, args.out / "regime_scan.png")
    figure(record, args.out / "regime_scan.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
