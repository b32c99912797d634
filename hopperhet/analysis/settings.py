"""Analysis settings: one frozen dataclass, validated on construction, JSON round-trippable.

Every number the analysis uses is a field here (MODEL.md "Analysis"); the defaults are the
paper's or this project's documented readings.  Lengths in d_s, times in sqrt(d_s/g).
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

Grid = tuple[float, float, float]


class SettingsError(ValueError):
    """An analysis option is outside its allowed range.

    ``option`` names the setting (``r_grid``; the CLI maps it to ``--r-grid``), ``allowed``
    the range.
    """

    def __init__(self, option: str, value: Any, allowed: str):
        self.option, self.value, self.allowed = option, value, allowed
        super().__init__(f"{option} = {value!r} is not allowed: expected {allowed}")


def grid_values(grid: Grid) -> np.ndarray:
    """Values start, start + step, ..., up to and including stop (to 1e-9 of a step).

    Values are rounded to 12 decimals so 0.05 * 3 prints as 0.15.
    """
    start, stop, step = grid
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    return np.round(start + step * np.arange(n, dtype=np.float64), 12)


def parse_grid(text: str, option: str) -> Grid:
    """Parse ``"start:stop:step"`` into a float triple; SettingsError naming ``option``."""
    parts = str(text).split(":")
    if len(parts) != 3:
        raise SettingsError(option, text, "start:stop:step, three numbers")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise SettingsError(option, text, "start:stop:step, three numbers") from None
    return values  # type: ignore[return-value]


def parse_region(text: str, option: str = "region") -> tuple[float, float, float, float]:
    """Parse ``"x0,x1,y0,y1"``; SettingsError naming ``option``."""
    parts = str(text).split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise SettingsError(option, text, "x0,x1,y0,y1: four numbers with x0 < x1 and y0 < y1")
    return values  # type: ignore[return-value]


def _check_grid(option: str, grid, lo: float, lo_open: bool) -> Grid:
    try:
        start, stop, step = (float(v) for v in grid)
    except (TypeError, ValueError):
        raise SettingsError(option, grid, "(start, stop, step): three numbers") from None
    bound = f"start {'>' if lo_open else '>='} {lo:g}, stop > start, step > 0, finite"
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise SettingsError(option, grid, bound)
    if (start <= lo if lo_open else start < lo) or stop <= start or step <= 0:
        raise SettingsError(option, grid, bound)
    n = math.floor((stop - start) / step + 1e-9) + 1
    if n > 10_000:
        raise SettingsError(option, grid, f"{bound}, at most 10000 values (got {n})")
    return (start, stop, step)


def _check_pair(option: str, pair, lo: float, *, ordered: bool = True) -> tuple[float, float] | None:
    if pair is None:
        return None
    try:
        a, b = (float(v) for v in pair)
    except (TypeError, ValueError):
        raise SettingsError(option, pair, "two numbers (lo, hi)") from None
    if not (math.isfinite(a) and math.isfinite(b)) or a < lo or (ordered and not a < b):
        raise SettingsError(option, pair, f"two finite numbers {lo:g} <= lo < hi")
    return (a, b)


@dataclass(frozen=True)
class AnalysisSettings:
    """Parameters of the whole analysis chain (defaults: the paper and MODEL.md).

    * ``r_grid`` (start, stop, step): distances r for tau_R(r), default 0.05..1.5 step 0.05.
    * ``l_grid`` (start, stop, step) or None: coarse-graining box sides l; None means
      1..L step 0.5, L = the smaller side of A, with L appended when the grid misses it.
      start >= 1 (m2 is normalised at l = 1; xi integrates from the first l).
    * ``region`` (x0, x1, y0, y1) or None: A; None = ``region_source``.
    * ``region_source`` when ``region`` is None: "checked" (the default: the record's region if
      it passes the region checks, else the flow heuristic's if that passes them, else the
      record's, warned about; the heuristic when the record has none), "auto" (the flow heuristic
      :func:`hopperhet.analysis.region.region_from_profile`: uniform v_y along and across the
      flow, granular temperature and area fraction within the ``region_tol_*`` tolerances and
      ``region_margin`` d from the free surface and the funnel; if no row passes them all, the
      v_y-only region, flagged by the region checks) or "file" (the region stored in the
      record, as the simulator or a synthetic generator writes it; the heuristic when there
      is none).  The simulator's stored region checks v_y only, so it is not the default.
    * ``region_tol_v_y``, ``region_tol_temperature``, ``region_tol_area_fraction`` (relative,
      default 0.10, 0.25, 0.03) and ``region_margin`` (d, default 5): the region checks,
      applied to every region, given or found (a given one that fails them is used, with a
      warning).
    * ``follow``: where a disk that starts in A is followed.  "paper" (MODEL.md: censored when
      it leaves A) or "extended" (followed while inside A grown up and down the channel over
      the rows whose time-averaged v_y stays within ``region_tol_v_y`` of A's, at most
      ``follow_margin`` d beyond each edge: where A's v_f(t) still subtracts the flow, disks
      that flow out of A's bottom are still followed, so fewer are censored; the estimator
      measured in the README).  ``follow_region`` (x0, x1, y0, y1),
      if given, overrides both (it must contain A).
    * ``box``: the coarse-graining box, "clip" (centred on the disk, clipped to A; the paper's
      wording) or "shift" (slid inside A, so m2(r, l) = 0 once the box covers A):
      :mod:`hopperhet.analysis.coarse`.
    * ``c_max``: r_c is looked for only where the censored fraction c(r) <= c_max (0.5).
    * ``null_samples`` (K), ``null_seed`` and ``null_origin_stride`` (m): the permutation null's
      sampled shuffles, on every m-th origin, for its spread (its mean is exact):
      :mod:`hopperhet.analysis.null`.  K = 0 skips the sampling (then the significance test
      uses the jackknife error alone); the defaults (K = 2, m = 8) are benchmarks/bench_null.py's choice.
    * ``subtract_static``: also report the estimate with the static part of the mobility
      removed: each tau_R^i(r; t0) minus the time-averaged tau_R(r) map, in cells of
      ``static_cell`` d, at the disk's position at t0 (:mod:`hopperhet.analysis.static`).
    * ``stride``: time origins t0 every ``stride`` frames (frame 0, stride, ... < F - 1).
    * ``origin_end_margin``: no time origin later than t_end - margin (time units; default 0,
      the paper's rule).  Disks that have not reached r when the record ends are censored, so
      origins near the end keep only their fast disks and bias tau_R low (about 14% for 25
      recorded time units, 1.4% for 100: benchmarks/bench_error.py); a margin of a few
      tau_R removes that at the cost of fewer origins.
    * ``velocity_source``: "auto" (recorded if present, else finite differences),
      "recorded" or "finite_difference".
    * ``n_blocks``: contiguous blocks of t0 for the jackknife error bars (>= 2).
    * ``slow_band`` (lo, hi): "slow" disks have lo t_cross <= tau_R^c <= hi t_cross
      (default 0.8..1.2, *assumed* reading of "tau_R^c ~ t_cross").
    * ``fast_band`` (lo, hi): "fast" disks, default t_cross/3..t_cross/2 (MODEL.md).
    * ``hh_slow_fraction``: Hurley-Harrowell split, the slowest fraction of P(tau_R^c) (0.4).
    * ``hist_bins``: bins of the P(tau_R(r, l) - tau_bar) histograms.
    * ``map_l``: the l values of /maps/tau_cg (paper Fig. 2: 1, 2, 5, 10).
    * ``msd_points_per_decade``: lags of the MSD on a quasi-logarithmic integer frame grid.
    * ``msd_max_lag``: longest MSD lag in frames; None = the longest followed segment.
    * ``fit_short``, ``fit_long`` (t_lo, t_hi) or None: power-law fit windows in time units;
      None = (first lag, 10 x first lag) and (0.1 t_cross, 0.5 t_cross).
    * ``chunk_items``: coarse-graining work items per kernel launch (memory bound only).
    * ``collision_window``: the window (time units) of the per-disk collision rate whose
      coarse-grained cross-correlation with tau_R^c is reported when the record holds per-disk
      collision counts (:mod:`hopperhet.analysis.collisions`); None: <tau_R^c> of the run.
      It uses the null's shuffles (``null_samples``) and origin stride.
    * ``chi4_a``: probe lengths a of the self-overlap Q(t) and its four-point susceptibility
      chi_4(t) (:mod:`hopperhet.analysis.chi4`), on the MSD's lag grid; default 0.1, 0.45 (the
      paper's r_c at v_f = 0.45) and 1.0, the paper's Fig. 1 lengths; empty: none.
    """

    r_grid: Grid = (0.05, 1.5, 0.05)
    l_grid: Grid | None = None
    region: tuple[float, float, float, float] | None = None
    region_source: str = "checked"
    region_tol_v_y: float = 0.10
    region_tol_temperature: float = 0.25
    region_tol_area_fraction: float = 0.03
    region_margin: float = 5.0
    follow: str = "extended"
    follow_margin: float = 10.0
    follow_region: tuple[float, float, float, float] | None = None
    box: str = "shift"
    c_max: float = 0.5
    null_samples: int = 2
    null_seed: int = 0
    null_origin_stride: int = 8
    subtract_static: bool = False
    static_cell: float = 2.0
    stride: int = 10
    origin_end_margin: float = 0.0
    velocity_source: str = "auto"
    n_blocks: int = 5
    slow_band: tuple[float, float] = (0.8, 1.2)
    fast_band: tuple[float, float] = (1.0 / 3.0, 0.5)
    hh_slow_fraction: float = 0.4
    hist_bins: int = 100
    map_l: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0)
    msd_points_per_decade: int = 20
    msd_max_lag: int | None = None
    fit_short: tuple[float, float] | None = None
    fit_long: tuple[float, float] | None = None
    chunk_items: int = 4096
    chi4_a: tuple[float, ...] = (0.1, 0.45, 1.0)
    collision_window: float | None = None

    def __post_init__(self):
        set_ = lambda n, v: object.__setattr__(self, n, v)  # noqa: E731
        set_("r_grid", _check_grid("r_grid", self.r_grid, 0.0, True))
        if self.l_grid is not None:
            set_("l_grid", _check_grid("l_grid", self.l_grid, 1.0, False))
        if self.region is not None:
            from .region import validate_region

            try:
                set_("region", validate_region(self.region))
            except ValueError as exc:
                raise SettingsError("region", self.region, f"x0 < x1, y0 < y1, finite ({exc})") from None
        if self.follow_region is not None:
            from .region import validate_region

            try:
                set_("follow_region", validate_region(self.follow_region))
            except ValueError as exc:
                raise SettingsError("follow_region", self.follow_region, f"x0 < x1, y0 < y1, finite ({exc})") from None
        _choice("region_source", self.region_source, ("checked", "auto", "file"))
        for name in ("region_tol_v_y", "region_tol_temperature", "region_tol_area_fraction", "region_margin",
                     "follow_margin"):
            set_(name, _number(name, getattr(self, name), 0.0, math.inf))
        _choice("follow", self.follow, ("paper", "extended"))
        _choice("box", self.box, ("clip", "shift"))
        set_("c_max", _number("c_max", self.c_max, 0.0, 1.0))
        _int("null_samples", self.null_samples, 0, 10**4)
        _int("null_seed", self.null_seed, 0, 2**63 - 1)
        _int("null_origin_stride", self.null_origin_stride, 1, 10**9)
        if not isinstance(self.subtract_static, (bool, np.bool_)):
            raise SettingsError("subtract_static", self.subtract_static, "true or false")
        set_("subtract_static", bool(self.subtract_static))
        set_("static_cell", _number("static_cell", self.static_cell, 0.0, math.inf, lo_open=True))
        _int("stride", self.stride, 1, 10**9)
        m = self.origin_end_margin
        if isinstance(m, bool) or not isinstance(m, (int, float, np.integer, np.floating)) or not 0.0 <= m < math.inf:
            raise SettingsError("origin_end_margin", m, "a finite number of time units >= 0")
        set_("origin_end_margin", float(m))
        if self.velocity_source not in ("auto", "recorded", "finite_difference"):
            raise SettingsError("velocity_source", self.velocity_source, "auto, recorded or finite_difference")
        _int("n_blocks", self.n_blocks, 2, 10**6)
        set_("slow_band", _check_pair("slow_band", self.slow_band, 0.0))
        set_("fast_band", _check_pair("fast_band", self.fast_band, 0.0))
        f = self.hh_slow_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0.0 < f < 1.0:
            raise SettingsError("hh_slow_fraction", f, "a number in (0, 1)")
        _int("hist_bins", self.hist_bins, 1, 10**6)
        try:
            map_l = tuple(float(v) for v in self.map_l)
        except (TypeError, ValueError):
            raise SettingsError("map_l", self.map_l, "a list of numbers >= 1") from None
        if not map_l or any(not (math.isfinite(v) and v >= 1.0) for v in map_l):
            raise SettingsError("map_l", self.map_l, "a non-empty list of finite numbers >= 1")
        set_("map_l", map_l)
        _int("msd_points_per_decade", self.msd_points_per_decade, 1, 10**4)
        if self.msd_max_lag is not None:
            _int("msd_max_lag", self.msd_max_lag, 1, 10**12)
        set_("fit_short", _check_pair("fit_short", self.fit_short, 0.0))
        set_("fit_long", _check_pair("fit_long", self.fit_long, 0.0))
        _int("chunk_items", self.chunk_items, 1, 10**8)
        try:
            chi4_a = tuple(float(v) for v in self.chi4_a)
        except (TypeError, ValueError):
            raise SettingsError("chi4_a", self.chi4_a, "a list of positive lengths") from None
        if any(not (math.isfinite(v) and v > 0.0) for v in chi4_a) or len(set(chi4_a)) != len(chi4_a):
            raise SettingsError("chi4_a", self.chi4_a, "a list of distinct, finite lengths > 0 (or empty)")
        set_("chi4_a", chi4_a)
        if self.collision_window is not None:
            set_("collision_window", _number("collision_window", self.collision_window, 0.0, math.inf, lo_open=True))

    # -- values ----------------------------------------------------------------------------
    def r_values(self) -> np.ndarray:
        """[nr] f64 r grid."""
        return grid_values(self.r_grid)

    def l_values(self, region) -> np.ndarray:
        """[nl] f64 l grid for region A (see the class docstring for the default)."""
        if self.l_grid is not None:
            return grid_values(self.l_grid)
        x0, x1, y0, y1 = region
        big_l = min(x1 - x0, y1 - y0)
        if big_l <= 1.0:
            return np.array([1.0])
        values = grid_values((1.0, big_l, 0.5))
        if values[-1] < big_l - 1e-9:
            values = np.append(values, big_l)
        return values

    def region_tolerances(self):
        """The :class:`hopperhet.analysis.region.RegionTolerances` of these settings."""
        from .region import RegionTolerances

        return RegionTolerances(v_y=self.region_tol_v_y, temperature=self.region_tol_temperature,
                                area_fraction=self.region_tol_area_fraction, margin=self.region_margin)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "AnalysisSettings":
        data = json.loads(text)
        data.pop("resolved", None)  # what a run resolved (region, l values), written by the pipeline
        known = {f.name for f in dataclasses.fields(cls)}
        for key in data:
            if key not in known:
                raise SettingsError(key, data[key], f"a known setting: {', '.join(sorted(known))}")
        for key in ("r_grid", "l_grid", "region", "follow_region", "slow_band", "fast_band", "map_l", "fit_short", "fit_long",
                    "chi4_a"):
            if data.get(key) is not None:
                data[key] = tuple(data[key])
        return cls(**data)


def _choice(option: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise SettingsError(option, value, " or ".join(allowed))
    return value


def _number(option: str, value: Any, lo: float, hi: float, *, lo_open: bool = False) -> float:
    bad = isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating))
    if bad or not math.isfinite(float(value)) or (value <= lo if lo_open else value < lo) or value > hi:
        upper = "" if hi == math.inf else f" and <= {hi:g}"
        raise SettingsError(option, value, f"a finite number {'>' if lo_open else '>='} {lo:g}{upper}")
    return float(value)


def _int(option: str, value: Any, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
        raise SettingsError(option, value, f"an integer in [{lo}, {hi}]")
    return int(value)
