"""REPORT.md: hopperhet's numbers beside the paper's statements, from analysis results files.

    python paper_figures/report.py RESULTS.h5 [RESULTS2.h5 ... | RESULTS_DIR] [-o paper_figures/REPORT.md]
                                   [--figures FIGURES_DIR] [--smoke-test] [--invoked-by TEXT] [--no-verify]
                                   [--paper-estimator RESULTS ...] [--regime regime/regime_scan.json]
                                   [--discussion FILE.md]

Give one ``hopperhet analyze`` results file per run (a folder stands for its ``*.h5``).  Runs
are grouped into flow velocities by their measured v_f (the results' ``v_f_mean``; runs
within 10% are seeds of one v_f, :func:`hopperhet.figures.group_by_vf`), not by file name.
The run protocol of each run (scene, seed, N, total and discarded time, dt_snap, opening)
and its provenance (hopperhet version, git commit) are read from the run file the results
name (``input_path``; when it has moved, ``../runs/<same name>`` beside the results folder
is tried), whose SHA-256 is checked against the results' ``input_sha256`` unless
``--no-verify``.  Only when the run file cannot be found does the seed come from the file
name (``seed<S>``), and the report says so.

The report has, in order: the command that made it; the scale (the paper's protocol or,
plainly, what differs from it); the runs; the paper's statements, quoted with where they
are in the paper; the comparison table; and, with ``--figures``, links to the figures
(paths relative to the report); with ``--regime``, the regime study's table (from the
scan's JSON record, one row per configuration, and the seeds meeting the criteria per
geometry) and a link to its figure (``regime_scan.png`` beside the record); with
``--discussion``, a Markdown file appended as it is (the measured reasons for the
disagreements, written by people after reading the table).  ``--smoke-test`` (the chain's ``--short`` mode) puts a
warning at the top that the numbers mean nothing physically.

Uncertainties: with two or more seeds at a v_f, the standard error of the mean over seeds
(std, ddof 1, / sqrt(n)); with one seed, the block-jackknife errors the analysis stores
(r_c and xi* only; other quantities then have none).

Criteria (fixed here, never fitted to the results):

* a number or range of the paper is an interval [lo, hi] (a number quoted as "about x" or
  "~x" gets the tolerance stated in its claim below); hopperhet **agrees** when
  [value - 2 sigma, value + 2 sigma] overlaps it (sigma = 0 when none is known), else it
  **disagrees**;
* a trend the paper states in words is tested as written in the row's criterion;
* **not comparable**: the paper gives no number (the value is listed), hopperhet has no
  value, or no hopperhet v_f lies within 10% of the paper's v_f.

The output file is replaced when it exists.  Exit codes: 0 written; 1 a results file cannot
be read; 2 a bad option.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import re
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

#: The paper's run protocol (Methods) and flow velocities (figure captions).
PAPER_N = 1000
PAPER_TOTAL_TIME = 1000.0
PAPER_DISCARD_TIME = 500.0
PAPER_VF = (0.45, 1.13, 2.05)
#: Seeds per v_f of ``run_chain.py --paper`` (the paper does not say how many runs it averaged).
CHAIN_PAPER_SEEDS = 3
#: Relative tolerance for matching a hopperhet v_f group to one of the paper's v_f.
VF_MATCH = 0.10
DEFAULT_OUTPUT = Path(__file__).resolve().with_name("REPORT.md")

AGREE, DISAGREE, NOT_COMPARABLE = "agree", "disagree", "not comparable"


# ----------------------------------------------------------------------------- the paper
@dataclass(frozen=True)
class Claim:
    """One statement of the paper: a key, where it is, the quoted text, how it is read."""

    key: str
    where: str
    quote: str
    reading: str


#: The paper's statements compared here, quoted from its LaTeX source (section names as in
#: the paper; ``Fig.~\\ref{...}`` written as the figure's number, "[...]" marks a cut).
CLAIMS: tuple[Claim, ...] = (
    Claim("protocol", "Methods",
          "Typically, our simulations were done on bidisperse systems (diameter ratio 1:1.2) of 1000 disks, with "
          "$\\mu$ = 0.8, $\\mu_{wall}$ = 0.5, $v_{cut}$ = $1\\times10^{-3}$ and $p$ = 0.5. The simulation was run "
          "for a total time of $1\\times10^3$ in simulation time units [...] with the initial time interval of "
          "$5\\times10^2$ discarded before recording data",
          "N = 1000, total time 1000, first 500 discarded. The number of independent runs (seeds) and the snapshot "
          "interval are not given. The flow velocities are those of the figure captions: v_f = 0.45, 1.13, 2.05."),
    Claim("rc_045", "Relaxation times and cage-breaking fluctuations (discussion of Fig. 1); "
                    "Spatially heterogenous mobility, first paragraph",
          "compare Fig. 1b, where $r = 0.45$ [...]\" and \"Fig. 1b shows a snapshot of "
          "the $v_f = 0.45$ system at $r = r_c$",
          "r_c(v_f = 0.45) = 0.45. The caption of the same Fig. 1 lists r = {0.1, 0.4, 1.0}, so the paper itself "
          "gives 0.4 and 0.45 for panel b: read as 0.45 +- 0.05, the interval [0.40, 0.50]."),
    Claim("rc_113", "Caption of Fig. 3",
          "Relaxation time distributions $P(\\tau_R(r, l))$ for (a) $r = 0.4$ ($\\sim r_c$ for this flow velocity) "
          "[...] In all cases the distributions are for $v_f = 1.13$",
          "r_c(v_f = 1.13) ~ 0.4, read with the same +-0.05 as above: the interval [0.35, 0.45]."),
    Claim("rc_205", "Fig. 4 inset (not in the text)",
          "Inset shows peak location $r_c$ vs. $v_f$.",
          "No number for r_c at v_f = 2.05 is in the text, and the figure itself is not part of the paper's source "
          "available here; only the trend below applies."),
    Claim("rc_trend", "Relaxation times and cage-breaking fluctuations (discussion of Fig. 4); Conclusions",
          "Referring to the inset to Fig. 4, this quantity is decreasing monotonically with flow "
          "velocity, although the exact functional form is difficult to determine.\" and \"the cage size $r_c$ "
          "grows as the flow velocity decreases",
          "r_c decreases monotonically as v_f increases."),
    Claim("xi_star", "Conclusions (and the discussion of Fig. 4)",
          "While $\\xi^*$ was shown to be $\\sim 5-6 d$ independent of flow velocity, the cage size $r_c$ grows as "
          "the flow velocity decreases.\" and \"From Fig. 4, it is difficult to determine if  $\\xi^*$ "
          "is varying with $v_f$, or varying very slowly compared to the changes in $r_c$.",
          "xi* in [5, 6] at every v_f (d read as the small diameter d_s = 1), and xi* varies with v_f more slowly "
          "than r_c does."),
    Claim("msd_short", "Spatially heterogenous mobility (discussion of Fig. 5)",
          "In all cases, the MSD averaged over all particles in the system in the short-time regime is "
          "approximately ballistic ($\\langle\\Delta r^2\\rangle \\sim t^{1.8}$).",
          "Short-time exponent 1.8, quoted to one decimal as 'approximately': the interval [1.7, 1.9], at every v_f "
          "studied. The paper's fit window is not given (hopperhet: the first 10 lags)."),
    Claim("msd_long", "Spatially heterogenous mobility (discussion of Fig. 5)",
          "The long time power-law behaviour is characterized by a flow velocity dependent exponent "
          "($\\langle\\Delta r^2\\rangle \\sim t^{\\gamma(v_f)}$, where $0.9 < \\gamma(v_f) < 1.2$ in the range of "
          "flow velocities studied) which is nearly diffusive.",
          "Long-time exponent in [0.9, 1.2] at every v_f studied. The paper's fit window is not given (hopperhet: "
          "0.1 to 0.5 t_cross)."),
    Claim("plateau", "Spatially heterogenous mobility (discussion of Fig. 5b-c)",
          "As $v_f \\rightarrow 0$, these two groups of particles show increasing separation from the average MSD, "
          "with the fast particles experiencing greater displacement than the average in a given time interval, "
          "and the slow particles exhibiting a plateau (Fig. 5b-c).  For the slowest flow velocity "
          "measured, where the plateau is best defined, the plateau occurs at $\\langle\\Delta r^2\\rangle \\sim "
          "r_c^2$",
          "At v_f = 0.45: the slow disks' MSD is flat (a plateau) and its level is ~ r_c^2, read as within a factor "
          "2; at v_f = 1.13 and 0.45 the fast disks' MSD lies above that of all disks. No plateau value is given "
          "as a number."),
    Claim("tau_vf", "Conclusions",
          "One measureable connection is that $\\langle \\tau_R^c \\rangle \\sim 1/v_f$, [...] Thus $\\tau_R v_f =$ "
          "constant could be an important clue",
          "<tau_R^c> v_f is constant in v_f; no value of the constant is given, and no figure of it is in the "
          "paper (hopperhet's 'scaling' figure draws it)."),
    Claim("xi_peak", "Relaxation times and cage-breaking fluctuations (discussion of Fig. 4)",
          "As can be clearly seen in Fig. 4, there is a distinct peak in $\\xi(r)$ from which two separate and "
          "interesting length scales can be extracted",
          "xi(r) has an interior maximum at every v_f: hopperhet's xi(r) must be largest strictly inside its r grid "
          "(default 0.05 to 1.5); a maximum at the grid's end means no peak was found, and r_c, xi* are then bounds."),
)
CLAIM = {c.key: c for c in CLAIMS}
CLAIM_NUMBER = {c.key: k for k, c in enumerate(CLAIMS, 1)}


# ----------------------------------------------------------------------------- runs
@dataclass
class Run:
    """One results file and what is known of the run behind it (None: unknown)."""

    results_path: Path
    result: Any
    run_path: Path | None = None
    run_found: bool = False
    checksum: str = "not checked"  # "matches", "DIFFERS", "not checked", "run file not found"
    scene: str | None = None
    seed: int | None = None
    seed_source: str = "unknown"
    n: int | None = None
    total_time: float | None = None
    discard_time: float | None = None
    dt_snap: float | None = None
    dt_snap_source: str = "unknown"
    opening: float | None = None
    requested_vf: float | None = None
    run_version: str | None = None
    commit: str | None = None
    dirty: Any = None
    recorded_span: float = math.nan
    notes: list[str] = field(default_factory=list)


def _candidates(result, results_path: Path) -> list[Path]:
    given = str(result.input_path or "")
    if not given:
        return []
    p = Path(given)
    out = [p]
    if not p.is_absolute():
        out.append(results_path.parent / p)
    out.append(results_path.parent.parent / "runs" / p.name)
    return out


def _read_run_file(path: Path) -> tuple[dict, dict]:
    """(configuration, provenance) stored in a run file ({} for what it lacks)."""
    from hopperhet.io.runfile import RunFile

    with RunFile.open(path) as run:
        return run.config_dict, run.provenance


def _num(d: dict, key: str, kind=float):
    v = d.get(key) if isinstance(d, dict) else None
    return kind(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def _requested_vf(command_line) -> float | None:
    words = [str(w) for w in (command_line or [])]
    for k, w in enumerate(words):
        value = words[k + 1] if w == "--vf" and k + 1 < len(words) else w[5:] if w.startswith("--vf=") else None
        if value is not None:
            try:
                return float(value)
            except ValueError:
                return None
    return None


def describe_run(results_path: Path, result, *, verify: bool = True) -> Run:
    """The :class:`Run` of one loaded result: its run file's configuration and provenance."""
    run = Run(Path(results_path), result)
    t = np.asarray(result.flow_time, dtype=np.float64)
    run.recorded_span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    for cand in _candidates(result, Path(results_path)):
        if cand.is_file():
            run.run_path = cand
            break
    config: dict = {}
    prov: dict = {}
    if run.run_path is not None:
        try:
            config, prov = _read_run_file(run.run_path)
            run.run_found = True
        except Exception as exc:  # an unreadable run file only costs the report its details
            run.notes.append(f"run file {run.run_path} unreadable ({type(exc).__name__}: {exc})")
    if run.run_found:
        if run.run_path != Path(str(result.input_path)):
            run.notes.append(f"run file not at its recorded path {result.input_path}; used {run.run_path}")
        if verify and result.input_sha256:
            from hopperhet.analysis import file_sha256

            run.checksum = "matches" if file_sha256(run.run_path) == result.input_sha256 else "DIFFERS"
            if run.checksum == "DIFFERS":
                run.notes.append(f"{run.run_path} is not the file that was analysed (SHA-256 differs): its "
                                 "protocol and provenance may not be those of this result")
    else:
        run.checksum = "run file not found"
        run.notes.append(f"run file {result.input_path or '(not recorded)'} not found: protocol and provenance "
                         "unknown")
    section = lambda name: config.get(name) if isinstance(config.get(name), dict) else {}  # noqa: E731
    run.scene = config.get("scene") if isinstance(config.get("scene"), str) else None
    seed = section("run").get("seed", prov.get("seed"))
    if isinstance(seed, int) and not isinstance(seed, bool):
        run.seed, run.seed_source = int(seed), "run file"
    else:
        m = re.search(r"seed(\d+)", Path(results_path).stem)
        if m:
            run.seed, run.seed_source = int(m.group(1)), "file name"
            run.notes.append(f"seed {run.seed} read from the file name {Path(results_path).name}")
    run.n = _num(section("particles"), "n", int)
    run.total_time = _num(section("run"), "total_time")
    run.discard_time = _num(section("run"), "discard_time")
    run.dt_snap = _num(section("run"), "dt_snap")
    if run.dt_snap is not None:
        run.dt_snap_source = "run file"
    elif t.size > 1:
        run.dt_snap, run.dt_snap_source = float(np.median(np.diff(t))), "recorded frames"
    run.opening = _num(section("hopper"), "opening")
    run.requested_vf = _requested_vf(prov.get("command_line"))
    packages = prov.get("packages") if isinstance(prov.get("packages"), dict) else {}
    run.run_version = packages.get("hopperhet")
    source = prov.get("source") if isinstance(prov.get("source"), dict) else {}
    run.commit, run.dirty = source.get("commit"), source.get("dirty")
    return run


# ----------------------------------------------------------------------------- numbers
@dataclass(frozen=True)
class Value:
    """A hopperhet number with its standard error and how that error was obtained."""

    value: float
    err: float
    kind: str

    def text(self, digits: int = 3) -> str:
        if not math.isfinite(self.value):
            return "no value"
        out = _g(self.value, digits)
        if math.isfinite(self.err):
            out += f" ± {_g(self.err, 2, scale=self.value)}"
        return f"{out} ({self.kind})" if self.kind else out


def _g(x: float, digits: int, scale: float = 0.0) -> str:
    """``x`` to ``digits`` significant digits; 0 when it is round-off against ``scale`` (or 1)."""
    if abs(x) <= 1e-12 * max(1.0, abs(scale)):
        return "0"
    return f"{x:.{digits}g}"


def over_seeds(values: Sequence[float], single_err: float = math.nan, single_kind: str = "") -> Value:
    """Mean +- standard error over seeds; one seed: the stored error ``single_err`` if any."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(float(x))], dtype=np.float64)
    if v.size == 0:
        return Value(math.nan, math.nan, "")
    if v.size == 1:
        if len(values) == 1 and math.isfinite(single_err):
            return Value(float(v[0]), float(single_err), single_kind)
        return Value(float(v[0]), math.nan, "1 seed, no error stored")
    return Value(float(v.mean()), float(v.std(ddof=1) / math.sqrt(v.size)), f"SE over {v.size} seeds")


def interval_verdict(value: Value, lo: float, hi: float) -> str:
    """agree when [value - 2 sigma, value + 2 sigma] overlaps [lo, hi] (sigma 0 when unknown)."""
    if not math.isfinite(value.value):
        return NOT_COMPARABLE
    s = value.err if math.isfinite(value.err) else 0.0
    return AGREE if value.value - 2 * s <= hi and value.value + 2 * s >= lo else DISAGREE


def msd_window(result) -> tuple[float, float]:
    """The long-time window of the result's own fit, else (0.1, 0.5) t_cross."""
    lo, hi = (float(x) for x in result.window_long)
    if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
        return lo, hi
    tc = float(result.t_cross)
    return (0.1 * tc, 0.5 * tc) if math.isfinite(tc) else (math.nan, math.nan)


def _curve(result, name: str) -> tuple[np.ndarray, np.ndarray]:
    lag = np.asarray(result.msd_lag_time, dtype=np.float64)
    y = np.asarray(result.msd[name], dtype=np.float64)
    y = np.where(np.asarray(result.msd_count[name]) > 0, y, np.nan)
    return lag, y


def _in_window(lag, y, window) -> np.ndarray:
    lo, hi = window
    with np.errstate(invalid="ignore"):
        use = np.isfinite(lag) & np.isfinite(y) & (y > 0) & (lag >= lo) & (lag <= hi)
    return use


def slow_plateau(result) -> tuple[float, float]:
    """(median slow-disk MSD over the long window, log-log slope of the slow MSD there)."""
    from hopperhet.analysis.fits import fit_power_law

    window = msd_window(result)
    lag, slow = _curve(result, "slow")
    use = _in_window(lag, slow, window)
    if use.sum() < 2:
        return math.nan, math.nan
    return float(np.median(slow[use])), float(fit_power_law(lag, slow, window, min_points=2).exponent)


def fast_over_all(result) -> float:
    """Median over the long window of MSD(fast) / MSD(all)."""
    window = msd_window(result)
    lag, fast = _curve(result, "fast")
    _, every = _curve(result, "all")
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = fast / every
    use = _in_window(lag, ratio, window)
    return float(np.median(ratio[use])) if use.any() else math.nan


def log_slope(x: Sequence[float], y: Sequence[Value]) -> tuple[float, float]:
    """d ln y / d ln x by least squares over the finite, positive points, and its standard
    error: weighted by the errors of ln y when every point has one, else unweighted with
    the error NaN."""
    pts = [(xi, yi) for xi, yi in zip(x, y) if math.isfinite(xi) and xi > 0 and math.isfinite(yi.value)
           and yi.value > 0]
    if len(pts) < 2:
        return math.nan, math.nan
    lx = np.log([p[0] for p in pts])
    ly = np.log([p[1].value for p in pts])
    errs = np.array([p[1].err / p[1].value for p in pts])
    if np.all(np.isfinite(errs)) and np.all(errs > 0):
        w = 1.0 / errs ** 2
        xm = (w * lx).sum() / w.sum()
        sxx = (w * (lx - xm) ** 2).sum()
        if sxx <= 0:
            return math.nan, math.nan
        b = float((w * (lx - xm) * (ly - (w * ly).sum() / w.sum())).sum() / sxx)
        return b, float(1.0 / math.sqrt(sxx))
    xm = lx.mean()
    sxx = ((lx - xm) ** 2).sum()
    if sxx <= 0:
        return math.nan, math.nan
    return float(((lx - xm) * (ly - ly.mean())).sum() / sxx), math.nan


# ----------------------------------------------------------------------------- groups
@dataclass
class Group:
    """The runs (seeds) of one measured v_f, and the paper's v_f it matches (None: none)."""

    v_f: Value
    runs: list[Run]
    paper_vf: float | None

    @property
    def label(self) -> str:
        return f"{self.v_f.value:.3g}" if math.isfinite(self.v_f.value) else "unknown"

    def values(self, attr: str) -> list[float]:
        return [float(getattr(r.result, attr)) for r in self.runs]

    def quantity(self, attr: str, err_attr: str | None = None) -> Value:
        single = float(getattr(self.runs[0].result, err_attr)) if err_attr and len(self.runs) == 1 else math.nan
        return over_seeds(self.values(attr), single, "block jackknife, 1 seed")

    @property
    def measured(self) -> bool:
        """Every seed's r_c is valid: a peak of xi - xi_null inside the r where c(r) <= c_max,
        above twice its error (hopperhet.analysis.significance)."""
        return all(bool(r.result.r_c_valid) for r in self.runs)

    def unmeasured(self) -> str:
        """Why r_c and xi* are bounds here, seed by seed."""
        return "; ".join(f"seed {r.seed}: {r.result.r_c_reason}" for r in self.runs if not r.result.r_c_valid)

    def peak_quantity(self, attr: str, err_attr: str) -> Value:
        """The corrected peak's ``attr`` over seeds; no value unless every seed's r_c is valid."""
        return self.quantity(attr, err_attr) if self.measured else Value(math.nan, math.nan, "")


def make_groups(runs: Sequence[Run]) -> list[Group]:
    from hopperhet.figures import group_by_vf

    by_id = {id(r.result): r for r in runs}
    out = []
    for g in group_by_vf([r.result for r in runs]):
        members = [by_id[id(res)] for res in g.results]
        v = over_seeds([float(r.result.v_f_mean) for r in members])
        match = None
        if math.isfinite(v.value):
            close = [p for p in PAPER_VF if abs(v.value - p) <= VF_MATCH * max(abs(v.value), p)]
            match = min(close, key=lambda p: abs(v.value - p)) if close else None
        out.append(Group(v, members, match))
    return out


def group_at(groups: Sequence[Group], paper_vf: float) -> Group | None:
    for g in groups:
        if g.paper_vf == paper_vf:
            return g
    return None


# ----------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class Row:
    quantity: str
    v_f: str
    claim: str
    paper: str
    hopperhet: str
    criterion: str
    verdict: str


def _no_match(paper_vf: float) -> str:
    return f"no hopperhet v_f within {VF_MATCH:.0%} of {paper_vf:g}"


#: The label of the paper's estimator in the table: from its own analysis (run_chain's
#: results_paper/: followed only in A, clipped boxes) or, without one, the default analysis.
PAPER_ESTIMATOR_LABELS = {True: "paper's estimator (followed only in A, clipped boxes, argmax ξ)",
                          False: "paper's rule (argmax ξ)"}


def comparison_rows(groups: Sequence[Group], paper_groups: Sequence[Group] | None = None) -> list[Row]:
    """The table: every statement of :data:`CLAIMS` beside hopperhet's value and a verdict.

    ``paper_groups``: the same runs analysed with the paper's estimator (``--follow paper
    --box clip``); its argmax-of-xi r_c and xi* then fill the paper's-rule rows, else those
    rows take the argmax of the default analysis' xi."""
    rows: list[Row] = []
    own = paper_groups is not None
    rule = PAPER_ESTIMATOR_LABELS[own]

    def paper_of(g: Group) -> Group | None:
        return g if not own else (group_at(paper_groups, g.paper_vf) if g.paper_vf is not None else None)
    both = "[value - 2σ, value + 2σ] overlaps the paper's interval"
    known = [g for g in groups if math.isfinite(g.v_f.value)]

    # r_c at each paper v_f: the corrected peak (valid seeds only), then the paper's raw rule
    for paper_vf, key, lo, hi in ((0.45, "rc_045", 0.40, 0.50), (1.13, "rc_113", 0.35, 0.45)):
        g = group_at(groups, paper_vf)
        paper = f"{(lo + hi) / 2:g} ± 0.05, i.e. [{lo:.2f}, {hi:.2f}]"
        if g is None:
            rows.append(Row("r_c", f"{paper_vf:g}", key, paper, _no_match(paper_vf), both, NOT_COMPARABLE))
            continue
        if g.measured:
            value = g.peak_quantity("r_c", "r_c_err")
            rows.append(Row("r_c", _where(g), key, paper, value.text(), both, interval_verdict(value, lo, hi)))
        else:
            rows.append(Row("r_c", _where(g), key, paper, f"not measured ({g.unmeasured()})",
                            "r_c counts only where r_c_valid", NOT_COMPARABLE))
        pg = paper_of(g)
        if pg is None:
            rows.append(Row(f"r_c, {rule}", _where(g), key, paper, "no run analysed with it at this v_f", both,
                            NOT_COMPARABLE))
        else:
            raw = pg.quantity("r_c_raw", "r_c_raw_err")
            rows.append(Row(f"r_c, {rule}", _where(pg), key, paper, raw.text(), both, interval_verdict(raw, lo, hi)))
    g = group_at(groups, 2.05)
    rows.append(Row("r_c", _where(g) if g else "2.05", "rc_205",
                    "no number (Fig. 4 inset only)",
                    (g.peak_quantity("r_c", "r_c_err").text() if g.measured else f"not measured ({g.unmeasured()})")
                    if g else _no_match(2.05), "the paper gives no number", NOT_COMPARABLE))

    # "xi(r) has one clear peak": the paper's raw xi, then the excess over the null
    for g in groups:
        pg = paper_of(g) or g
        inside = [bool(r.result.xi_peak_interior) for r in pg.runs]
        where = ", ".join(f"{r.result.r_c_raw_grid:g}" for r in pg.runs)
        rows.append(Row("ξ(r) has a peak" + (f", {rule}" if own and pg is not g else ""), _where(pg), "xi_peak",
                        "one clear peak",
                        f"{sum(inside)} of {len(inside)} seeds with the maximum of ξ inside the r grid "
                        f"(grid argmax r = {where})",
                        "every seed's maximum of ξ(r) lies strictly inside the r grid",
                        AGREE if all(inside) else DISAGREE))
        valid = [bool(r.result.r_c_valid) for r in g.runs]
        rows.append(Row("ξ - ξ_null has a peak", _where(g), "xi_peak", "one clear peak",
                        f"{sum(valid)} of {len(valid)} seeds with r_c_valid"
                        + ("" if all(valid) else f" ({g.unmeasured()})"),
                        "every seed's peak of ξ - ξ_null is inside the r with c(r) <= c_max and above twice "
                        "its error", AGREE if all(valid) else DISAGREE))

    # r_c trend, over the v_f whose r_c is measured
    measured = [g for g in known if g.measured]
    rc = [(g.v_f.value, g.peak_quantity("r_c", "r_c_err")) for g in measured]
    if len(rc) >= 2:
        steps = []
        for (v0, a), (v1, b) in zip(rc, rc[1:]):
            s = math.hypot(a.err if math.isfinite(a.err) else 0.0, b.err if math.isfinite(b.err) else 0.0)
            steps.append((b.value - a.value, s, f"{v0:.3g}→{v1:.3g}: {b.value - a.value:+.3g}"
                          + (f" ± {s:.2g}" if s > 0 else "")))
        ok = all(math.isfinite(d) for d, _, _ in steps)
        verdict = (AGREE if all(d < 0 for d, _, _ in steps) else DISAGREE) if ok else NOT_COMPARABLE
        text = "; ".join(t for _, _, t in steps)
        rows.append(Row("r_c against v_f", "all", "rc_trend", "decreases monotonically as v_f increases",
                        f"change of r_c: {text}",
                        "every step of r_c between neighbouring v_f is negative (central values)", verdict))
    else:
        rows.append(Row("r_c against v_f", "all", "rc_trend", "decreases monotonically as v_f increases",
                        f"{len(rc)} v_f with a measured r_c", "needs two or more v_f with r_c_valid", NOT_COMPARABLE))

    # xi* at each v_f (the corrected peak's), then its dependence on v_f against that of r_c
    for g in groups:
        inside = _in_paper_range(g)
        if not g.measured:
            rows.append(Row("ξ*", _where(g), "xi_star", "~5-6 d at every v_f: [5, 6]",
                            f"not measured; the {rule} gives "
                            f"{(paper_of(g) or g).quantity('xi_star_raw', 'xi_star_raw_err').text()}",
                            "ξ* counts only where r_c_valid", NOT_COMPARABLE))
            continue
        value = g.peak_quantity("xi_star", "xi_star_err")
        rows.append(Row("ξ*", _where(g), "xi_star", "~5-6 d at every v_f: [5, 6]", value.text(),
                        both if inside else _outside(g), interval_verdict(value, 5.0, 6.0) if inside
                        else NOT_COMPARABLE))
    xs = [g.peak_quantity("xi_star", "xi_star_err") for g in measured]
    s_xi, s_xi_err = log_slope([g.v_f.value for g in measured], xs)
    s_rc, s_rc_err = log_slope([g.v_f.value for g in measured], [v for _, v in rc])
    if math.isfinite(s_xi) and math.isfinite(s_rc):
        verdict = AGREE if abs(s_xi) < abs(s_rc) else DISAGREE
        hv = (f"d ln ξ*/d ln v_f = {_pm(s_xi, s_xi_err)}; d ln r_c/d ln v_f = {_pm(s_rc, s_rc_err)}")
    else:
        verdict, hv = NOT_COMPARABLE, "needs two or more v_f with a measured ξ* and r_c"
    rows.append(Row("ξ* against v_f", "all", "xi_star", "nearly independent of v_f; varies more slowly than r_c",
                    hv, "|d ln ξ*/d ln v_f| < |d ln r_c/d ln v_f| (least-squares slopes over the v_f)", verdict))

    # MSD exponents
    for attr, key, lo, hi, name in (("exponent_short", "msd_short", 1.7, 1.9, "short-time MSD exponent"),
                                    ("exponent_long", "msd_long", 0.9, 1.2, "long-time MSD exponent")):
        paper = "1.8 (approximately): [1.7, 1.9]" if key == "msd_short" else "0.9 < γ(v_f) < 1.2"
        for g in groups:
            value = g.quantity(attr)
            inside = _in_paper_range(g)
            rows.append(Row(name, _where(g), key, paper, value.text(), both if inside else _outside(g),
                            interval_verdict(value, lo, hi) if inside else NOT_COMPARABLE))

    # the slow disks' plateau and the fast disks at the slowest flows
    g = group_at(groups, 0.45)
    window = "the long-time window of the analysis' own fit (0.1 to 0.5 t_cross by default)"
    flat = f"slope of the slow disks' MSD over {window} below 0.5 (nearer flat, 0, than diffusive, 1)"
    level_rule = f"plateau = median slow-disk MSD over {window}; " + both
    fast_rule = "median of MSD(fast) / MSD(all) over the same window; [value - 2σ, value + 2σ] reaches above 1"
    if g is None:
        rows.append(Row("slow-disk MSD flat (plateau)", "0.45", "plateau", "plateau (no number)", _no_match(0.45),
                        flat, NOT_COMPARABLE))
        rows.append(Row("slow-disk plateau / r_c^2", "0.45", "plateau", "~1: [0.5, 2]", _no_match(0.45),
                        level_rule, NOT_COMPARABLE))
    else:
        plateaus = [slow_plateau(r.result) for r in g.runs]
        slope = over_seeds([p[1] for p in plateaus])
        ratio = over_seeds([p[0] / float(r.result.r_c) ** 2 if math.isfinite(p[0]) and float(r.result.r_c) > 0
                            else math.nan for p, r in zip(plateaus, g.runs)])
        level = over_seeds([p[0] for p in plateaus])
        rc2 = g.quantity("r_c", "r_c_err")
        where = _where(g)
        rows.append(Row("slow-disk MSD flat (plateau)", where, "plateau", "plateau (no number)",
                        f"log-log slope {slope.text()}", flat,
                        (AGREE if slope.value < 0.5 else DISAGREE) if math.isfinite(slope.value) else NOT_COMPARABLE))
        rows.append(Row("slow-disk plateau / r_c^2", where, "plateau", "~1: [0.5, 2]",
                        f"{ratio.text()}; plateau {level.text(digits=3)}, r_c^2 = "
                        f"{rc2.value ** 2:.3g}" if math.isfinite(rc2.value) else ratio.text(),
                        level_rule, interval_verdict(ratio, 0.5, 2.0)))
    for paper_vf in (1.13, 0.45):
        g = group_at(groups, paper_vf)
        if g is None:
            rows.append(Row("fast-disk MSD / all-disk MSD", f"{paper_vf:g}", "plateau", "> 1 (no number)",
                            _no_match(paper_vf), fast_rule, NOT_COMPARABLE))
            continue
        value = over_seeds([fast_over_all(r.result) for r in g.runs])
        rows.append(Row("fast-disk MSD / all-disk MSD", _where(g), "plateau", "> 1 (no number)", value.text(),
                        fast_rule, interval_verdict(value, 1.0, math.inf)))

    # <tau_R^c> v_f
    tv = []
    for g in groups:
        value = g.quantity("tau_c_mean_times_vf")
        tv.append(value)
        rows.append(Row("<τ_R^c> v_f", _where(g), "tau_vf", "constant; no value given", value.text(),
                        "the paper gives no number", NOT_COMPARABLE))
    b, b_err = log_slope([g.v_f.value for g in groups], tv)
    rows.append(Row("<τ_R^c> v_f against v_f", "all", "tau_vf", "constant (<τ_R^c> ~ 1/v_f)",
                    f"<τ_R^c> v_f ~ v_f^b, b = {_pm(b, b_err)}" if math.isfinite(b) else "needs two or more v_f",
                    "|b| < 0.5: nearer <τ_R^c> ~ 1/v_f (b = 0) than <τ_R^c> independent of v_f (b = 1)",
                    (AGREE if abs(b) < 0.5 else DISAGREE) if math.isfinite(b) else NOT_COMPARABLE))
    return rows


def _pm(v: float, e: float) -> str:
    if not math.isfinite(v):
        return "no value"
    return f"{_g(v, 3)} ± {_g(e, 2, scale=v)}" if math.isfinite(e) else _g(v, 3)


def _where(g: Group) -> str:
    """The v_f cell of a row: the paper's v_f the group matches (and the measured one), else the measured one."""
    return g.label if g.paper_vf is None else f"{g.paper_vf:g} (hopperhet {g.label})"


def _outside(g: Group) -> str:
    return f"v_f {g.label} is outside the paper's range {PAPER_VF[0]:g}-{PAPER_VF[-1]:g} (±{VF_MATCH:.0%})"


def _vf_list() -> str:
    return ", ".join(f"{v:g}" for v in PAPER_VF)


def _in_paper_range(g: Group) -> bool:
    v = g.v_f.value
    return math.isfinite(v) and PAPER_VF[0] * (1 - VF_MATCH) <= v <= PAPER_VF[-1] * (1 + VF_MATCH)


# ----------------------------------------------------------------------------- scale
def scale_lines(runs: Sequence[Run], groups: Sequence[Group]) -> tuple[bool, list[str]]:
    """(is the paper's scale, the lines saying what differs from the paper's protocol)."""
    diffs: list[str] = []

    def check(label, values, target, fmt="{:g}"):
        known = sorted({v for v in values if v is not None})
        unknown = sum(v is None for v in values)
        if unknown:
            diffs.append(f"{label}: unknown for {unknown} of {len(values)} runs (run file not found), so the "
                         f"paper's {fmt.format(target)} cannot be confirmed")
        wrong = [v for v in known if v != target]
        if wrong:
            diffs.append(f"{label} = {', '.join(fmt.format(v) for v in known)} (paper: {fmt.format(target)})")

    check("N", [r.n for r in runs], PAPER_N, "{:d}")
    check("total time", [r.total_time for r in runs], PAPER_TOTAL_TIME)
    check("discarded time", [r.discard_time for r in runs], PAPER_DISCARD_TIME)
    span = min((r.recorded_span for r in runs), default=math.nan)
    want = PAPER_TOTAL_TIME - PAPER_DISCARD_TIME
    dt = [r.dt_snap for r in runs if r.dt_snap is not None]
    if math.isfinite(span) and span + (max(dt) if dt else 0.0) * 1.5 < want:
        diffs.append(f"recorded span {span:.4g} time units (paper: {want:g})")
    scenes = sorted({r.scene for r in runs if r.scene})
    if scenes and scenes != ["hopper"]:
        diffs.append(f"scene {', '.join(scenes)} (paper: hopper)")
    missing = [v for v in PAPER_VF if group_at(groups, v) is None]
    if missing:
        diffs.append(f"no runs within {VF_MATCH:.0%} of the paper's v_f = {', '.join(f'{v:g}' for v in missing)} "
                     f"(measured v_f: {', '.join(g.label for g in groups)})")
    extra = [g.label for g in groups if g.paper_vf is None]
    if extra and not missing:
        diffs.append(f"extra v_f not in the paper: {', '.join(extra)}")
    few = [f"{g.label} ({len(g.runs)})" for g in groups if len(g.runs) < CHAIN_PAPER_SEEDS]
    if few:
        diffs.append(f"fewer than {CHAIN_PAPER_SEEDS} seeds at v_f = {', '.join(few)} (run_chain.py --paper uses "
                     f"{CHAIN_PAPER_SEEDS}; the paper does not say how many runs it averaged)")
    return not diffs, diffs


# ----------------------------------------------------------------------------- markdown
def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _uniform(values, fmt=str) -> str:
    known = [v for v in values if v is not None]
    unknown = len(values) - len(known)
    shown = ", ".join(fmt(v) for v in sorted(set(known), key=str)) or "unknown"
    return shown + (f" ({unknown} unknown)" if known and unknown else "")


def _figure_links(figures: Path, report_path: Path) -> list[str]:
    from hopperhet.figures import OUTPUT_STEMS

    lines = []
    base = report_path.resolve().parent
    for name, stems in OUTPUT_STEMS.items():
        for stem in stems:
            parts = []
            for suffix in (".png", ".pdf", ".caption.txt"):
                p = figures / f"{stem}{suffix}"
                if p.exists():
                    parts.append(f"[{suffix.lstrip('.')}]({Path(os.path.relpath(p.resolve(), base)).as_posix()})")
            lines.append(f"- `{stem}`: " + (" ".join(parts) if parts else "missing"))
    movie = figures / "movie.gif"
    if movie.exists():
        lines.append(f"- `movie`: [gif]({Path(os.path.relpath(movie.resolve(), base)).as_posix()})")
    return lines


def _f(x, fmt: str = ".3g") -> str:
    return format(float(x), fmt) if isinstance(x, (int, float)) and math.isfinite(float(x)) else "-"


def regime_lines(record_path: Path, output: Path) -> list[str]:
    """The regime study's section: every configuration of the scan's record, then the seeds
    meeting the criteria per geometry (the choice's inputs), and a link to the figure."""
    import json

    record = json.loads(Path(record_path).read_text(encoding="utf-8"))
    crit = record["header"]["criteria"]
    tol = crit["tolerances"]
    out = ["## The hopper: the regime study", "",
           f"From `{record_path}` (made by `paper_figures/regime_scan.py`; short runs: total time "
           f"{record['header']['protocol']['total_time']:g}, {record['header']['protocol']['discard_time']:g} "
           "discarded). The criteria, fixed before the scan: a region A at least "
           f"{crit['min_region_width_d']:g} d wide and {crit['min_region_height_d']:g} d tall, uniform in v_y "
           f"({tol['v_y']:.0%}), granular temperature ({tol['temperature']:.0%}) and area fraction "
           f"({tol['area_fraction']:.0%}), at least {crit['min_margin_to_surface_and_funnel_d']:g} d from the free "
           "surface and the funnel, at every paper v_f. Caging is an outcome, not a criterion. The choice: "
           f"{crit.get('choice', crit['ranking'])}.", "",
           "Configuration key: W<width>_a<funnel angle>_ins<insertion height>_<rest: re-inserted at rest; exitv: "
           "with the exit velocity>[_ew<wall normal restitution>]_N<disks>_vf<target v_f>. Seed 1; the last "
           "column has every seed of that configuration.", "",
           "| configuration | D | v_f | region w × h (d) | fails | T (core) | φ (core) | passes / disk / 500 | "
           "min MSD slope | slow-disk slope | r_c (valid) | seeds meeting all |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in record["configurations"]:
        repeats = c.get("repeats", [])
        meeting = int(bool(c["criteria"]["all"])) + sum(bool(r.get("meets_all")) for r in repeats)
        out.append("| " + " | ".join(_cell(x) for x in (
            c["scene_key"], _f(c.get("opening"), ".4g"), _f(c.get("v_f_mean", c.get("v_f_sim"))),
            f"{_f(c.get('region_width'))} × {_f(c.get('region_height'))}",
            ", ".join(c["criteria"]["failed"]) or "none", _f(c.get("region_median_temperature")),
            _f(c.get("region_median_area_fraction")), _f(c.get("passes_per_disk_500")), _f(c.get("msd_min_slope")),
            _f(c.get("hh_slow_slope_intermediate")),
            f"{_f(c.get('r_c'))} ({'yes' if c.get('r_c_valid') else 'no'})",
            f"{meeting} of {1 + len(repeats)}")) + " |")
    out += ["", "Per geometry, every analysed run at its calibrated openings (the choice's inputs, best first):", "",
            "| geometry | runs | meeting all criteria | v_f covered | smallest region area (d²) |",
            "|---|---|---|---|---|"]
    for g in record["robustness"]:
        out.append("| " + " | ".join(_cell(x) for x in (
            g["geometry"], g["n_runs"], f"{g['n_meeting']} ({g['fraction_meeting']:.0%})",
            ", ".join(f"{v:g}" for v in g["v_f_covered"]), _f(g.get("min_region_area"), ".4g"))) + " |")
    png = Path(record_path).with_name("regime_scan.png")
    if png.exists():
        out += ["", f"Figure: [regime_scan.png]({os.path.relpath(png, Path(output).parent)})"]
    return out + [""]


def render(runs: Sequence[Run], *, command: str, output: Path, figures: Path | None = None,
           smoke_test: bool = False, invoked_by: str | None = None, paper_runs: Sequence[Run] | None = None,
           regime: Path | None = None, discussion: Path | None = None) -> str:
    """The report's Markdown text (``paper_runs``: the same runs analysed with the paper's estimator;
    ``regime``: the regime scan's record; ``discussion``: a Markdown file appended as it is)."""
    import hopperhet

    groups = make_groups(runs)
    rows = comparison_rows(groups, make_groups(paper_runs) if paper_runs else None)
    paper_scale, diffs = scale_lines(runs, groups)
    out = ["# hopperhet against Ferguson & Chakraborty: the report", ""]
    out += [f"Made by `{command}`" + (f", called by `{invoked_by}`" if invoked_by else "")
            + f" with hopperhet {hopperhet.__version__} on {_dt.date.today().isoformat()}.", ""]
    if smoke_test:
        out += ["> **SMOKE TEST.** These results come from the chain's `--short` mode: tiny scenes that only "
                "check that every step runs. Their numbers mean nothing physically, and the agree / disagree "
                "column below says nothing about the paper.", ""]
    if paper_scale:
        out += ["**Scale: the paper's** (N = 1000, total time 1000, the first 500 discarded, v_f = "
                f"{_vf_list()}; {min(len(g.runs) for g in groups)}+ seeds per v_f).", ""]
    else:
        out += ["**Scale: NOT the paper's.** What differs from the paper's protocol (Methods: N = 1000, total time "
                "1000, the first 500 discarded; v_f = 0.45, 1.13, 2.05):", ""] + [f"- {d}" for d in diffs] + [""]
    seeds = sorted({r.seed for r in runs if r.seed is not None})
    commits = [f"{r.commit}{' (dirty)' if r.dirty is True else ''}" if r.commit else None for r in runs]
    out += [
        f"- results files: {len(runs)}, in {len(groups)} v_f group(s) (runs whose measured v_f agree within 10% are "
        "seeds of one v_f)",
        f"- seeds: {', '.join(map(str, seeds)) or 'unknown'}"
        + (" (some from file names)" if any(r.seed_source == "file name" for r in runs) else ""),
        f"- N: {_uniform([r.n for r in runs])}",
        f"- run length (total time): {_uniform([r.total_time for r in runs], lambda v: f'{v:g}')}; discarded: "
        f"{_uniform([r.discard_time for r in runs], lambda v: f'{v:g}')}; recorded span: "
        f"{_uniform([round(r.recorded_span, 6) for r in runs], lambda v: f'{v:.4g}')}",
        f"- dt_snap: {_uniform([r.dt_snap for r in runs], lambda v: f'{v:g}')}"
        + (" (from the recorded frames)" if any(r.dt_snap_source == "recorded frames" for r in runs) else ""),
        f"- simulated with hopperhet {_uniform([r.run_version for r in runs])}, git commit "
        f"{_uniform(commits)}; analysed with hopperhet {_uniform([r.result.hopperhet_version or None for r in runs])}",
        f"- run files checked against the results' SHA-256: {_uniform([r.checksum for r in runs])}",
        "",
    ]
    if paper_runs:
        out += [f"- the paper's estimator: {len(paper_runs)} results file(s) of the same runs analysed with "
                "`--follow paper --box clip` (a disk followed only while in A, boxes clipped to A), whose argmax of "
                "ξ gives the rows marked \"paper's estimator\"; every other row is the default (corrected) analysis", ""]
    notes = [f"{r.results_path.name}: {n}" for r in runs for n in r.notes]
    if notes:
        out += ["Notes:", ""] + [f"- {n}" for n in notes] + [""]

    out += ["## Runs", "", "| v_f group | paper v_f | results file | measured v_f | seed | N | opening D | "
            "requested v_f | total / discarded | dt_snap | commit |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in groups:
        for r in g.runs:
            res = r.result
            out.append("| " + " | ".join(_cell(x) for x in (
                g.label, f"{g.paper_vf:g}" if g.paper_vf else "-", r.results_path.name, f"{res.v_f_mean:.4g}",
                r.seed if r.seed is not None else "?", r.n if r.n is not None else "?",
                f"{r.opening:.4g}" if r.opening is not None else "?",
                f"{r.requested_vf:g}" if r.requested_vf is not None else "-",
                f"{r.total_time:g} / {r.discard_time:g}" if r.total_time is not None and r.discard_time is not None
                else "?", f"{r.dt_snap:g}" if r.dt_snap is not None else "?",
                (r.commit or "?")[:12] + (" (dirty)" if r.dirty is True else ""))) + " |")
    out += [""]

    out += ["## The paper's statements", "",
            "Quoted from the paper's LaTeX source (Ferguson & Chakraborty, \"Spatially heterogenous dynamics in dense, "
            "driven granular flows\"), with how each is read here. The paper's figures are not in that source, so "
            "nothing is read off a plot.", ""]
    for c in CLAIMS:
        out += [f"**[P{CLAIM_NUMBER[c.key]}]** {c.where}: \"{c.quote}\"", "", f"  Read as: {c.reading}", ""]

    out += ["## Comparison", "",
            "Uncertainties: SE over seeds = standard error of the mean over the seeds of one v_f; block jackknife = "
            "the analysis' error over blocks of time origins (one seed). 2σ uses these. "
            "Verdicts: agree / disagree by the row's criterion; not comparable where the paper gives no number, "
            "hopperhet has no value, or hopperhet has no run at that v_f.", "",
            "| # | quantity | v_f | paper [ref] | hopperhet | criterion | verdict |",
            "|---|---|---|---|---|---|---|"]
    for k, row in enumerate(rows, 1):
        verdict = f"**{row.verdict}**" if row.verdict == DISAGREE else row.verdict
        out.append("| " + " | ".join(_cell(x) for x in (
            k, row.quantity, row.v_f, f"{row.paper} [P{CLAIM_NUMBER[row.claim]}]", row.hopperhet,
            row.criterion or "-", verdict)) + " |")
    counts = {v: sum(r.verdict == v for r in rows) for v in (AGREE, DISAGREE, NOT_COMPARABLE)}
    out += ["", f"Summary: {counts[AGREE]} agree, {counts[DISAGREE]} disagree, {counts[NOT_COMPARABLE]} not "
            "comparable."]
    bad = [f"{k}. {r.quantity}" + (" (over all v_f)" if r.v_f == "all" else f" at v_f = {r.v_f}")
           for k, r in enumerate(rows, 1) if r.verdict == DISAGREE]
    if bad:
        out += ["", "hopperhet DISAGREES with the paper on: " + "; ".join(bad) + "."]
    if smoke_test:
        out += ["", "(Smoke test: these verdicts carry no physical meaning.)"]
    out += [""]

    if figures is not None:
        out += ["## Figures", "", f"From `{figures}` (links relative to this report):", ""]
        out += _figure_links(Path(figures), output) + [""]
    if regime is not None:
        out += regime_lines(regime, output)
    if discussion is not None:
        out += [Path(discussion).read_text(encoding="utf-8").rstrip(), ""]
    return "\n".join(out)


# ----------------------------------------------------------------------------- command line
def result_paths(items: Sequence[str]) -> list[Path]:
    """The results files named, a folder standing for its ``*.h5`` (sorted)."""
    out: list[Path] = []
    for item in items:
        p = Path(item)
        out.extend(sorted(p.glob("*.h5")) if p.is_dir() else [p])
    return out


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+", help="analysis results files (hopperhet analyze -o), one per run, or "
                                                   "folders of them")
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_OUTPUT,
                        help="the report file (default: paper_figures/REPORT.md); replaced if it exists")
    parser.add_argument("--figures", type=Path, default=None, help="folder of the figures to link")
    parser.add_argument("--smoke-test", action="store_true",
                        help="say at the top that these are smoke-test numbers with no physical meaning")
    parser.add_argument("--invoked-by", default=None, metavar="TEXT", help="the command that called this one "
                                                                           "(written beside it)")
    parser.add_argument("--no-verify", action="store_true", help="do not check the run files' SHA-256")
    parser.add_argument("--paper-estimator", nargs="+", default=None, metavar="RESULTS",
                        help="the same runs analysed with the paper's estimator (hopperhet analyze --follow paper "
                             "--box clip), files or folders: their argmax-of-xi r_c and xi* fill the paper's-rule rows")
    parser.add_argument("--regime", type=Path, default=None, metavar="JSON",
                        help="the regime scan's record (paper_figures/regime/regime_scan.json): its table and figure")
    parser.add_argument("--discussion", type=Path, default=None, metavar="FILE.md",
                        help="a Markdown file appended to the report as it is (the reasons for the disagreements)")
    args = parser.parse_args(argv)
    for option, path in (("--regime", args.regime), ("--discussion", args.discussion)):
        if path is not None and not path.is_file():
            parser.error(f"{option}: {path} is not a file")

    paths = result_paths(args.results)
    if not paths:
        print("error: no results files found in " + ", ".join(args.results), file=sys.stderr)
        return 2
    from hopperhet.analysis import load_results

    def read(files):
        out = []
        for p in files:
            try:
                result = load_results(p)
            except Exception as exc:
                print(f"error: {p}: not a readable results file ({type(exc).__name__}: {exc})", file=sys.stderr)
                return None
            out.append(describe_run(p, result, verify=not args.no_verify))
        return out

    runs = read(paths)
    paper_paths = result_paths(args.paper_estimator) if args.paper_estimator else []
    paper_runs = read(paper_paths) if paper_paths else []
    if runs is None or paper_runs is None:
        return 1
    script = os.path.relpath(__file__)
    command = shlex.join(["python", script if not script.startswith("..") else os.path.abspath(__file__), *argv])
    text = render(runs, command=command, output=args.output, figures=args.figures, smoke_test=args.smoke_test,
                  invoked_by=args.invoked_by, paper_runs=paper_runs or None, regime=args.regime,
                  discussion=args.discussion)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.output.with_name(f".{args.output.name}.{os.getpid()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, args.output)
    print(args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
