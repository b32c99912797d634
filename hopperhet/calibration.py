"""The hopper calibration: opening width D against the measured flow velocity v_f and discharge Q.

MODEL.md: D sets the flow velocity; the project calibrates D for each target v_f by running
the model and ships the table in ``hopperhet/data/calibration.json``.  This module

* measures a finished run (:func:`measure_run`: v_f = |mean v_y| in the analysis region over
  the steady recorded frames and Q = disks leaving per time unit, both with block-average
  errors, as stored by :func:`hopperhet.simulation.write_flow_analysis`);
* fits the Beverloo form Q = C (D - k d)^(3/2) by least squares (:func:`beverloo_fit`,
  NumPy only) and uses the same form for v_f(D) to predict the opening for a target v_f
  (:func:`predict_opening`);
* drives a calibration (:func:`calibrate`: runs at the given openings, then at the
  predicted opening of each target, refined ``refine`` times), writes the table and plot,
  optionally on top of an earlier table's runs (:func:`points_of_table`), so that a
  calibration can be made in pieces;
* reads the shipped table of a geometry (:func:`load_table`: one file per geometry,
  ``hopperhet/data/calibration*.json``, matched on :data:`MATCH_KEYS`) and interpolates
  it (:func:`opening_for_vf`).
"""
from __future__ import annotations

import json
import math
import warnings
from dataclasses import asdict, dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from hopperhet.config import ConfigError, SimulationConfig

#: Beverloo's exponent in 2D: Q ~ (D - k d)^(3/2).
BEVERLOO_EXPONENT = 1.5
TABLE_FIELDS = ("opening", "v_f", "v_f_err", "seed", "total_time", "discard_time", "n", "Q", "Q_err")


# --------------------------------------------------------------------------- the table
#: What a table's ``made_with`` must share with a configuration to give its openings: every
#: hopper parameter that sets the flow for a given opening.  The number of disks is not one
#: (Beverloo: the discharge does not depend on the fill height once the pile is a few widths
#: tall), but a table used at another N says so in a warning.
GEOMETRY_KEYS = ("width", "funnel_angle", "p_reflect", "insert_height", "keep_exit_velocity")
#: The collision rule's parameters, which set the flow as much as the geometry does.
COLLISION_KEYS = ("mu", "mu_wall", "wall_normal_restitution", "v_cut")
#: What a shipped table is matched on: a scene with other values has no table (refused, not guessed).
MATCH_KEYS = GEOMETRY_KEYS + COLLISION_KEYS


def geometry_of(config: SimulationConfig) -> dict:
    """The :data:`GEOMETRY_KEYS` values of ``config``."""
    h = config.hopper
    return {"width": h.width, "funnel_angle": h.funnel_angle, "p_reflect": h.p_reflect,
            "insert_height": h.insert_height, "keep_exit_velocity": h.keep_exit_velocity}


def flow_parameters_of(config: SimulationConfig) -> dict:
    """The :data:`MATCH_KEYS` values of ``config``: its geometry and collision rule."""
    c = config.collisions
    return {**geometry_of(config), "mu": c.mu, "mu_wall": c.mu_wall,
            "wall_normal_restitution": c.wall_normal_restitution, "v_cut": c.v_cut}


def shipped_tables() -> list[dict]:
    """Every shipped table (``hopperhet/data/calibration*.json``), the default geometry's first."""
    data = resources.files("hopperhet").joinpath("data")
    names = sorted((f.name for f in data.iterdir() if f.name.startswith("calibration") and f.name.endswith(".json")),
                   key=lambda n: (n != "calibration.json", n))
    return [json.loads(data.joinpath(n).read_text()) for n in names]


def load_table(path=None, config: SimulationConfig | None = None) -> dict:
    """The calibration table: the JSON file ``path``, else the shipped one made for the
    geometry and collision rule of ``config`` (:data:`MATCH_KEYS`; the default configuration
    when None), else an empty table."""
    if path is not None:
        return json.loads(Path(path).read_text())
    want = flow_parameters_of(config or SimulationConfig())
    for table in shipped_tables():
        made = table.get("made_with", {})
        if all(k in made and made[k] == v for k, v in want.items()):
            return table
    return {"entries": [], "geometry": want}


def opening_for_vf(vf: float, table: dict | None = None, *, config: SimulationConfig | None = None) -> float:
    """Opening D giving flow velocity ``vf``, by linear interpolation in v_f between the
    table's entries (the shipped table of ``config``'s geometry unless ``table`` is given).

    Entries at the same opening (several seeds) are averaged first.  Raises ConfigError
    (parameter ``--vf``) outside the calibrated range or without a table for the geometry.
    """
    if table is None:
        table = load_table(config=config)
        made_n = table.get("made_with", {}).get("n")
        n = (config or SimulationConfig()).particles.n
        if made_n is not None and made_n != n:
            warnings.warn(f"--vf: the calibration table of this geometry was made with N = {made_n}, this run has "
                          f"N = {n}; measure v_f in the run", RuntimeWarning, stacklevel=2)
    entries = table.get("entries", [])
    points = _mean_by_opening(entries)
    if len(points) < 2:
        if "geometry" in table:
            shipped = "; ".join(", ".join(f"{k} = {t['made_with'].get(k)}" for k in MATCH_KEYS)
                                for t in shipped_tables())
            raise ConfigError("--vf", vf, "a geometry with a shipped calibration table (" + shipped + "); this one ("
                              + ", ".join(f"{k} = {v}" for k, v in table["geometry"].items())
                              + ") has no table: set hopper.opening instead, or make one with hopperhet calibrate")
        raise ConfigError("--vf", vf, "a value covered by the calibration table (no table is shipped yet: "
                                      "set hopper.opening instead)")
    if isinstance(vf, bool) or not isinstance(vf, (int, float)) or not math.isfinite(vf):
        raise ConfigError("--vf", vf, "a finite flow velocity")
    d = np.array([p[0] for p in points])
    v = np.array([p[1] for p in points])
    order = np.argsort(v, kind="stable")
    d, v = d[order], v[order]
    lo, hi = float(v[0]), float(v[-1])
    if not lo <= vf <= hi:
        raise ConfigError("--vf", vf, f"a flow velocity in [{lo:g}, {hi:g}] (the calibrated range)")
    return float(np.interp(vf, v, d))


def _mean_by_opening(entries: Sequence[dict]) -> list[tuple[float, float]]:
    by: dict[float, list[float]] = {}
    for e in entries:
        by.setdefault(float(e["opening"]), []).append(float(e["v_f"]))
    return sorted((k, float(np.mean(v))) for k, v in by.items())


# --------------------------------------------------------------------------- measurement
@dataclass(frozen=True)
class CalibrationPoint:
    """One calibration run: opening D, v_f +- err, Q +- err (disks per time), and the run's
    seed, total and discarded time and disk count; ``extra`` holds diagnostics."""

    opening: float
    v_f: float
    v_f_err: float
    seed: int
    total_time: float
    discard_time: float
    n: int
    Q: float
    Q_err: float
    extra: dict = field(default_factory=dict, compare=False)

    def entry(self) -> dict:
        """The table entry (the fields of :data:`TABLE_FIELDS`)."""
        return {k: getattr(self, k) for k in TABLE_FIELDS}


def measure_run(path) -> CalibrationPoint:
    """The calibration point of a finished hopper run file (its stored flow analysis)."""
    from hopperhet.io.runfile import RunFile

    with RunFile.open(path) as run:
        config = SimulationConfig.from_toml(run.config_toml)
        text = run.text("flow_analysis_json")
    if text is None:
        from hopperhet.simulation import analyze_flow

        flow = analyze_flow(path)
    else:
        flow = json.loads(text)
    nan = math.nan
    num = lambda key: nan if flow.get(key) is None else float(flow[key])  # noqa: E731
    extra = {"region": flow.get("region"), "region_source": flow.get("region_source"),
             "t_start": flow.get("t_start"), "steady_onset": (flow.get("steady_onset") or {}).get("onset")}
    return CalibrationPoint(opening=config.hopper.opening, v_f=num("v_f"), v_f_err=num("v_f_err"),
                            seed=config.run.seed, total_time=config.run.total_time,
                            discard_time=config.run.discard_time, n=config.particles.n, Q=num("Q"),
                            Q_err=num("Q_err"), extra=extra)


# --------------------------------------------------------------------------- Beverloo fit
@dataclass(frozen=True)
class BeverlooFit:
    """Q = C (D - k d)^(3/2): C, k (in units of d) and their standard errors, d, the number of
    points, the reduced chi^2 (weighted fits) or the residual variance (unweighted)."""

    C: float
    k: float
    C_err: float
    k_err: float
    d: float
    n_points: int
    chi2_reduced: float

    def __call__(self, opening) -> np.ndarray:
        return beverloo(opening, self.C, self.k, self.d)

    def opening(self, q: float) -> float:
        """The opening D at which the fit gives ``q``: k d + (q / C)^(2/3)."""
        return self.k * self.d + (q / self.C) ** (1.0 / BEVERLOO_EXPONENT)

    def to_dict(self) -> dict:
        return asdict(self)


def beverloo(opening, C: float, k: float, d: float) -> np.ndarray:
    """C (D - k d)^(3/2), zero for D <= k d."""
    x = np.maximum(np.asarray(opening, dtype=np.float64) - k * d, 0.0)
    return C * x ** BEVERLOO_EXPONENT


def beverloo_fit(opening, rate, rate_err=None, *, d: float = 1.1) -> BeverlooFit:
    """Least-squares fit of rate = C (D - k d)^(3/2) (NumPy only).

    opening [n], rate [n] (> 0), rate_err [n] or None (unweighted).  For a given k the best C
    is linear, C(k) = sum w f y / sum w f^2 with f = (D - k d)^(3/2), so the fit is a 1D
    minimisation of chi^2(k) over k < min(D) / d: a scan, then golden-section refinement,
    started from the linearised fit rate^(2/3) = C^(2/3) (D - k d).  Errors come from the
    Gauss-Newton covariance (scaled by the residual variance when unweighted, or when
    chi^2/dof > 1).  Needs at least 3 points (2 fit exactly with zero errors unknown: NaN).
    """
    D = np.asarray(opening, dtype=np.float64)
    y = np.asarray(rate, dtype=np.float64)
    if D.shape != y.shape or D.ndim != 1 or len(D) < 2:
        raise ValueError("beverloo_fit needs matching 1D arrays of at least 2 openings and rates")
    if np.any(~np.isfinite(D)) or np.any(~np.isfinite(y)) or np.any(y <= 0):
        raise ValueError("beverloo_fit needs finite openings and positive finite rates")
    if rate_err is None:
        w = np.ones_like(y)
        weighted = False
    else:
        s = np.asarray(rate_err, dtype=np.float64)
        weighted = bool(np.all(np.isfinite(s)) and np.all(s > 0))
        w = 1.0 / s ** 2 if weighted else np.ones_like(y)
    k_max = float(D.min()) / d

    def best_c(k):
        f = (D - k * d) ** BEVERLOO_EXPONENT
        c = float((w * f * y).sum() / (w * f * f).sum())
        return c, float((w * (y - c * f) ** 2).sum())

    # linearised start: y^(2/3) = a D + b, k = -b / (a d)
    a, b = np.polyfit(D, y ** (1.0 / BEVERLOO_EXPONENT), 1)
    k0 = float(-b / (a * d)) if a > 0 else 0.0
    span = max(k_max, 1.0)
    grid = np.unique(np.concatenate([np.linspace(-2.0 * span, k_max * (1 - 1e-9), 400),
                                     [min(k0, k_max * (1 - 1e-9))]]))
    chi = np.array([best_c(k)[1] for k in grid])
    i = int(np.argmin(chi))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    g = (math.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = best_c(x1)[1], best_c(x2)[1]
    for _ in range(200):
        if hi - lo < 1e-13 * max(1.0, abs(lo)):
            break
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = best_c(x1)[1]
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = best_c(x2)[1]
    k = 0.5 * (lo + hi)
    C, chi2 = best_c(k)
    n = len(D)
    dof = n - 2
    # Gauss-Newton covariance of (C, k)
    x = D - k * d
    J = np.column_stack([x ** BEVERLOO_EXPONENT, -C * BEVERLOO_EXPONENT * d * x ** (BEVERLOO_EXPONENT - 1.0)])
    red = chi2 / dof if dof > 0 else math.nan
    try:
        cov = np.linalg.inv(J.T @ (w[:, None] * J))
        scale = (red if not weighted else max(red, 1.0)) if dof > 0 else math.nan
        C_err, k_err = (math.sqrt(max(cov[0, 0] * scale, 0.0)), math.sqrt(max(cov[1, 1] * scale, 0.0)))
    except np.linalg.LinAlgError:
        C_err = k_err = math.nan
    return BeverlooFit(float(C), float(k), float(C_err), float(k_err), float(d), n, float(red))


# --------------------------------------------------------------------------- targets
def predict_opening(points: Sequence[CalibrationPoint], target: float, *, d: float = 1.1) -> float:
    """The opening expected to give flow velocity ``target`` from the points measured so far.

    Two or more points with distinct openings: the Beverloo form v_f = A (D - k d)^(3/2)
    fitted to them is inverted (v_f is proportional to Q at a fixed packing); with exactly
    2 points, or when the fit is not increasing, linear interpolation/extrapolation in v_f.
    """
    pts = sorted(((p.opening, p.v_f, p.v_f_err) for p in points if math.isfinite(p.v_f) and p.v_f > 0))
    if len({p[0] for p in pts}) < 2:
        raise ValueError("at least two runs at different openings are needed to predict an opening")
    D = np.array([p[0] for p in pts])
    v = np.array([p[1] for p in pts])
    err = np.array([p[2] for p in pts])
    if len(pts) >= 3:
        fit = beverloo_fit(D, v, err if np.all(np.isfinite(err) & (err > 0)) else None, d=d)
        if fit.C > 0 and math.isfinite(fit.k):
            return float(fit.opening(target))
    order = np.argsort(v)
    D, v = D[order], v[order]
    if target <= v[0]:
        i = 0
    elif target >= v[-1]:
        i = len(v) - 2
    else:
        i = int(np.searchsorted(v, target)) - 1
    slope = (D[i + 1] - D[i]) / (v[i + 1] - v[i])
    return float(D[i] + slope * (target - v[i]))


@dataclass
class CalibrationResult:
    """All runs, the fits, the openings for the targets and the files written."""

    points: list[CalibrationPoint]
    targets: list[float]
    openings: dict
    fit_Q: BeverlooFit | None
    fit_vf: BeverlooFit | None
    table_path: Path | None = None
    plot_path: Path | None = None


def calibrate(targets: Sequence[float], openings: Sequence[float], outdir, *, base: SimulationConfig | None = None,
              total_time: float = 150.0, discard_time: float = 50.0, seeds: Sequence[int] = (1,), refine: int = 1,
              threads: int | None = None, runner: Callable | None = None, progress: Callable[[str], None] | None = None,
              plot_path=None, note: str | None = None,
              run_progress: Callable[[str, object], None] | None = None,
              prior: Sequence[CalibrationPoint] = ()) -> CalibrationResult:
    """Run the model at each of ``openings`` (each seed), then ``refine`` rounds of one run
    per target at the opening predicted from every run so far; write ``calibration.json``
    and ``calibration.png`` in ``outdir`` (the plot at ``plot_path`` if given).

    ``runner(config, path)`` runs one configuration and writes its run file (default:
    :func:`hopperhet.simulation.run_simulation`); tests pass a fake one.  ``progress``
    receives one line per run; ``run_progress(label, p)`` the simulation's progress reports
    (:class:`hopperhet.simulation.Progress`) while each run runs, ``label`` naming the run
    ("D = 9.033, seed 2").  A run that clogs is recorded with v_f = Q = 0 and left out
    of the fits.  ``prior`` are points measured before (:func:`points_of_table`): they join
    the fits, the predictions and the table as if run here, and none is run again.
    """
    from hopperhet.simulation import ClogError

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    base = base or SimulationConfig()
    if base.scene != "hopper":
        raise ConfigError("scene", base.scene, "hopper (the calibration is of the hopper opening)")
    if not targets:
        raise ConfigError("--vf", list(targets), "at least one target flow velocity")
    for t in targets:
        if not (isinstance(t, (int, float)) and math.isfinite(t) and t > 0):
            raise ConfigError("--vf", t, "a positive flow velocity")
    if refine > 0 and len(set(openings) | {p.opening for p in prior}) < 2:
        raise ConfigError("--openings", list(openings), "at least two different openings to start from")
    if not 0 <= discard_time < total_time:
        raise ConfigError("--discard", discard_time, f"a time in [0, {total_time:g})")
    d = mean_diameter(base)
    def run(cfg, path):
        if runner is not None:
            return runner(cfg, path)
        label = f"D = {cfg.hopper.opening:.4g}, seed {cfg.run.seed}"
        report = None if run_progress is None else (lambda p: run_progress(label, p))
        return run_or_reuse(cfg, path, threads=threads, progress=report)
    say = progress or (lambda msg: None)
    points: list[CalibrationPoint] = list(prior)

    def one(opening: float, seed: int) -> CalibrationPoint:
        for p in prior:  # a run the earlier table already holds is not made again
            if (p.opening, p.seed, p.total_time, p.discard_time) == (float(opening), int(seed), float(total_time),
                                                                     float(discard_time)):
                say(f"D = {p.opening:.4g}, seed {seed}: in the extended table (v_f = {p.v_f:.4g})")
                return p
        cfg = base.with_overrides([f"hopper.opening={float(opening)!r}", f"run.seed={int(seed)}",
                                   f"run.total_time={float(total_time)!r}",
                                   f"run.discard_time={float(discard_time)!r}"])
        path = outdir / f"run_D{opening:.4f}_s{seed}.h5"
        try:
            run(cfg, path)
            p = measure_run(path)
        except ClogError as exc:
            p = CalibrationPoint(float(opening), 0.0, math.nan, int(seed), float(total_time), float(discard_time),
                                 cfg.particles.n, 0.0, math.nan, {"clogged": str(exc)})
        p = replace(p, extra={**p.extra, "file": path.name})
        say(f"D = {p.opening:.4g}, seed {seed}: v_f = {p.v_f:.4g} +- {p.v_f_err:.2g}, Q = {p.Q:.4g} +- {p.Q_err:.2g}")
        points.append(p)
        return p

    for D in openings:
        for s in seeds:
            one(float(D), int(s))
    chosen: dict = {}
    for _ in range(refine):
        for t in targets:
            flowing = [p for p in points if p.v_f > 0]
            try:
                D = predict_opening(flowing, t, d=d)
            except ValueError:
                continue
            if not 0 < D < base.hopper.width:
                say(f"target v_f = {t:g}: predicted opening {D:.4g} is outside (0, {base.hopper.width:g}); skipped")
                continue
            D = round(D, 3)
            chosen[t] = D
            for s in seeds:
                one(D, int(s))
    flowing = [p for p in points if p.v_f > 0 and math.isfinite(p.v_f)]
    fit_q = fit_v = None
    if len({p.opening for p in flowing}) >= 3:
        fit_q = beverloo_fit([p.opening for p in flowing], [p.Q for p in flowing], _errs(flowing, "Q_err"), d=d)
        fit_v = beverloo_fit([p.opening for p in flowing], [p.v_f for p in flowing], _errs(flowing, "v_f_err"), d=d)
    final = {}
    for t in targets:
        try:
            final[t] = predict_opening(flowing, t, d=d)
        except ValueError:
            final[t] = None
    result = CalibrationResult(points, list(targets), final, fit_q, fit_v)
    all_seeds = sorted({int(s) for s in seeds} | {p.seed for p in prior})
    result.table_path = write_table(outdir / "calibration.json", result, base=base, seeds=all_seeds, note=note)
    if flowing:
        result.plot_path = plot_calibration(result, plot_path or outdir / "calibration.png")
    return result


#: What a table's ``made_with`` must share with a scene for its runs to join that scene's
#: calibration (:func:`points_of_table`): the geometry and every other parameter recorded.
SCENE_KEYS = ("n", *MATCH_KEYS, "dt_snap")


def _made_with(config: SimulationConfig) -> dict:
    return {"n": config.particles.n, **flow_parameters_of(config), "dt_snap": config.run.dt_snap}


def points_of_table(table: dict, base: SimulationConfig, *, name: str = "--extend") -> list[CalibrationPoint]:
    """The runs recorded in a calibration ``table`` (:func:`write_table`), entries and clogged
    runs, as points of a calibration of the scene ``base``.

    Raises ConfigError (parameter ``name``) when the table was made with another scene: every
    :data:`SCENE_KEYS` value of its ``made_with`` must equal ``base``'s, since runs of another
    N, geometry or collision rule do not measure the same opening law.
    """
    made = table.get("made_with")
    if not isinstance(made, dict) or "entries" not in table:
        raise ConfigError(name, "the table", "a calibration table written by hopperhet calibrate (entries, made_with)")
    want = _made_with(base)
    differ = [f"{k} = {made.get(k)!r} there, {v!r} here" for k, v in want.items() if made.get(k) != v]
    if differ:
        raise ConfigError(name, "the table", "a table made with this scene (" + "; ".join(differ) + ")")
    points = []
    for e in [*table["entries"], *table.get("clogged", [])]:
        num = lambda key: math.nan if e.get(key) is None else float(e[key])  # noqa: E731
        extra = {k: e[k] for k in ("region", "region_source", "steady_onset", "clogged") if k in e}
        points.append(CalibrationPoint(opening=float(e["opening"]), v_f=num("v_f"), v_f_err=num("v_f_err"),
                                       seed=int(e["seed"]), total_time=float(e["total_time"]),
                                       discard_time=float(e["discard_time"]), n=int(e["n"]), Q=num("Q"),
                                       Q_err=num("Q_err"), extra=extra))
    return points


def run_or_reuse(config: SimulationConfig, path, *, threads: int | None = None, progress=None) -> str:
    """Run ``config`` into ``path``; a file already there from the same configuration is kept
    when complete ("reused") or resumed from its last checkpoint ("resumed"), so an
    interrupted calibration picks up where it stopped.  ``progress`` is the simulation's
    progress callback.  Returns what was done."""
    from hopperhet.simulation import ClogError, is_complete, read_config, resume_simulation, run_simulation

    path = Path(path)
    if path.exists():
        try:
            same = read_config(path).same_run(config)
        except Exception:  # noqa: BLE001 - an unreadable file is replaced
            same = False
        if same:
            from hopperhet.io.runfile import RunFile

            with RunFile.open(path) as run:
                clog = run.text("clogged")
            if clog is not None:
                raise ClogError(clog)
            if is_complete(path):
                return "reused"
        if same:
            try:
                resume_simulation(path, threads=threads, progress=progress)
                return "resumed"
            except ClogError:
                raise
            except Exception:  # noqa: BLE001 - no usable checkpoint: start again
                pass
    run_simulation(config, path, overwrite=True, threads=threads, progress=progress)
    return "ran"


def mean_diameter(config: SimulationConfig) -> float:
    """Number-weighted mean diameter d of the disks (1.1 for the paper's 50:50 mix of 1 and 1.2)."""
    p = config.particles
    return float(p.fraction_small * p.d_small + (1.0 - p.fraction_small) * p.d_large)


def _errs(points, key):
    e = np.array([getattr(p, key) for p in points], dtype=np.float64)
    return e if np.all(np.isfinite(e) & (e > 0)) else None


def write_table(path, result: CalibrationResult, *, base: SimulationConfig, seeds, note: str | None = None) -> Path:
    """The calibration table as JSON: entries sorted by v_f (clogged runs apart), the fits,
    the predicted opening for each target, and how the runs were made."""
    flowing = sorted((p for p in result.points if p.v_f > 0), key=lambda p: (p.v_f, p.opening))
    clogged = [p.entry() | {"clogged": p.extra.get("clogged")} for p in result.points if not p.v_f > 0]
    table = {
        "description": "hopper opening D against the measured flow velocity v_f = |mean v_y| in the analysis "
                       "region and the discharge rate Q (disks leaving per time unit), each over the steady "
                       "part of one run, errors from 10 block averages",
        "note": note or "",
        "made_with": {"total_time": sorted({p.total_time for p in result.points}),
                      "discard_time": sorted({p.discard_time for p in result.points}), "seeds": [int(s) for s in seeds],
                      **_made_with(base)},
        "entries": [_clean(p.entry() | {"region": p.extra.get("region"), "region_source": p.extra.get("region_source"),
                                        "steady_onset": p.extra.get("steady_onset")}) for p in flowing],
        "clogged": [_clean(c) for c in clogged],
        "targets": [_target(t, result.openings.get(t), flowing) for t in result.targets],
        "beverloo_Q": None if result.fit_Q is None else _clean(result.fit_Q.to_dict()),
        "beverloo_vf": None if result.fit_vf is None else _clean(result.fit_vf.to_dict()),
    }
    path = Path(path)
    path.write_text(json.dumps(table, indent=2) + "\n")
    return path


def _target(vf: float, fitted, flowing) -> dict:
    """A target's opening: interpolated in the entries (what :func:`opening_for_vf` returns) and
    from the Beverloo-form fit of v_f(D) over every run (None where unavailable)."""
    try:
        interpolated = opening_for_vf(vf, {"entries": [p.entry() for p in flowing]})
    except ConfigError:
        interpolated = None
    return {"v_f": vf, "opening": interpolated, "opening_fit": None if fitted is None else float(fitted)}


def _clean(d: dict) -> dict:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def plot_calibration(result: CalibrationResult, path) -> Path:
    """v_f and Q against D with error bars, the Beverloo fits and the targets; PNG at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = sorted((p for p in result.points if p.v_f > 0), key=lambda p: p.opening)
    D = np.array([p.opening for p in pts])
    fig, (ax_v, ax_q) = plt.subplots(1, 2, figsize=(9, 3.8), constrained_layout=True)
    ax_v.errorbar(D, [p.v_f for p in pts], yerr=[np.nan_to_num(p.v_f_err) for p in pts], fmt="o", ms=4,
                  capsize=2, label="runs")
    ax_q.errorbar(D, [p.Q for p in pts], yerr=[np.nan_to_num(p.Q_err) for p in pts], fmt="o", ms=4, capsize=2,
                  label="runs")
    span = list(D) + [v for v in result.openings.values() if v is not None]
    grid = np.linspace(0.9 * min(span), 1.05 * max(span), 200) if span else np.linspace(0.0, 1.0, 2)
    for ax, fit, name in ((ax_v, result.fit_vf, "v_f"), (ax_q, result.fit_Q, "Q")):
        if fit is not None:
            ax.plot(grid, fit(grid), "-", lw=1,
                    label=f"${name if name == 'Q' else 'v_f'} = C\\,(D - k\\,d)^{{3/2}}$, k = {fit.k:.2f} ± {fit.k_err:.2f}")
        ax.set_xlabel("opening D (d_s)")
        ax.legend(fontsize=8, loc="upper left")
    for t, Dt in result.openings.items():
        if Dt is not None:
            ax_v.plot([Dt], [t], "x", color="C3", ms=7)
            ax_v.annotate(f"{t:g}", (Dt, t), textcoords="offset points", xytext=(5, -10), fontsize=7, color="C3")
    ax_v.set_ylabel("flow velocity v_f (sqrt(g d_s))")
    ax_q.set_ylabel("discharge Q (disks per sqrt(d_s/g))")
    t_tot = sorted({p.total_time for p in pts})
    fig.suptitle(f"hopper calibration: N = {pts[0].n if pts else '?'}, runs of T = "
                 f"{', '.join(f'{t:g}' for t in t_tot)} (x: target v_f)", fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
