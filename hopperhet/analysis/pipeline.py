"""The whole analysis chain: Trajectory + AnalysisSettings -> AnalysisResult.

Order (MODEL.md "Analysis"): region A -> disk velocities -> v_f(t) -> flow-subtracted
steps -> followed segments -> origins -> tau_R^i(r; t0) -> tau_bar, censoring ->
coarse-grained sums -> m2, xi, r_c, xi* (+ jackknife) -> tau_R^c at r_c -> groups -> MSD
-> power-law fits -> maps.  No file I/O and no printing here except in :func:`analyze_file`;
progress goes to the optional ``progress(stage, fraction)`` callback, fraction in [0, 1]
of the whole run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import chi4 as chi4_mod, coarse, collisions as collisions_mod, flow, msd as msd_mod, null, relaxation, static
from .fits import fit_power_law
from .origins import Origins, build_origins, origin_frames
from .region import (Profile, RegionTolerances, channel_profile, check_region, column_deviation, in_region,
                     region_from_profile, region_side_lengths)
from .results import AnalysisResult
from .settings import AnalysisSettings
from .significance import estimate_peak, valid_r
from .trajectory import Trajectory, file_sha256, load_trajectory
from .uncertainty import block_of_origin, jackknife

Progress = Callable[[str, float], None]

# share of the total run time per stage, for the progress fraction
_STAGES = (("flow", 0.04), ("relaxation", 0.1), ("coarse", 0.36), ("null", 0.26), ("msd", 0.1), ("chi4", 0.04),
           ("collisions", 0.08), ("maps", 0.02))


class _Reporter:
    def __init__(self, callback: Progress | None):
        self.callback = callback
        self.weights = dict(_STAGES)

    def stage(self, name: str, fraction: float = 0.0):
        if self.callback is not None:
            done = sum(w for n, w in _STAGES[: [n for n, _ in _STAGES].index(name)])
            self.callback(name, min(1.0, done + self.weights[name] * fraction))

    def finish(self):
        if self.callback is not None:
            self.callback("done", 1.0)


class AnalysisError(ValueError):
    """The record cannot be analysed with these settings (e.g. no disk in A at any origin).

    ``option`` names the setting at fault when there is one ("region", "stride"), else None.
    """

    def __init__(self, message: str, option: str | None = None):
        super().__init__(message)
        self.option = option


#: the region's profiles and checks use at most this many evenly spaced frames (time averages)
PROFILE_FRAMES = 1000


@dataclass(frozen=True)
class FlowSample:
    """Frames for the region's time-averaged profiles: every ``step``-th frame of the record's
    positions and velocities [F', N, 2], valid [F', N], the disks' diameters and the median one.
    ``checked`` caches the checks of each region already checked."""

    positions: np.ndarray
    velocities: np.ndarray
    valid: np.ndarray
    diameters: np.ndarray | None
    d: float
    step: int
    checked: dict

    @classmethod
    def of(cls, traj: Trajectory, velocities, valid) -> "FlowSample":
        step = max(1, math.ceil(traj.n_frames / PROFILE_FRAMES))
        d = 1.0 if traj.diameters is None else float(np.median(traj.diameters))
        return cls(traj.positions[::step], velocities[::step], valid[::step], traj.diameters, d, step, {})

    def heuristic(self, tol: RegionTolerances, uniform=("v_y", "temperature", "area_fraction")) -> tuple:
        return region_from_profile(self.positions, self.velocities, self.valid, diameter=self.d,
                                   diameters=self.diameters, tolerances=tol, uniform=uniform)[0]

    def checks(self, region, tol: RegionTolerances) -> dict:
        """check_region of ``region`` with its profile under "profile" (cached)."""
        key = tuple(region)
        if key not in self.checked:
            profile = channel_profile(self.positions, self.velocities, self.valid, region, diameter=self.d,
                                      diameters=self.diameters, tolerances=tol)
            out = check_region(profile, region, tol, v_y_columns=column_deviation(
                self.positions, self.velocities, self.valid, region, tol.bin_height * self.d))
            out["profile"] = profile
            self.checked[key] = out
        return dict(self.checked[key])


def choose_region(traj: Trajectory, settings: AnalysisSettings, sample: FlowSample) -> tuple[tuple, str]:
    """(region, where it came from), by ``settings.region_source`` (:class:`AnalysisSettings`):
    the settings' region; else the record's ("file"); else the flow heuristic with every
    check, or the v_y-only heuristic when no row passes them all ("auto"); "checked" takes
    the first of the record's and the heuristic's that passes the region checks, else the
    record's."""
    if settings.region is not None:
        return settings.region, "settings"
    if settings.region_source == "file" and traj.region is not None:
        return traj.region, "file"
    tol = settings.region_tolerances()
    if settings.region_source == "checked" and traj.region is not None:
        if sample.checks(traj.region, tol)["passed"]:
            return traj.region, "file (passes the region checks)"
        try:
            region = sample.heuristic(tol)
        except ValueError:
            return traj.region, "file (fails the region checks; the flow heuristic found no region that passes them)"
        if sample.checks(region, tol)["passed"]:
            return region, "flow heuristic (the file's region fails the region checks)"
        return traj.region, "file (fails the region checks; so does the flow heuristic's)"
    try:
        return sample.heuristic(tol), "flow heuristic"
    except ValueError as first:
        loose = RegionTolerances(v_y=tol.v_y, margin=0.0, bin_height=tol.bin_height)
        try:
            region = sample.heuristic(loose, uniform=("v_y",))
        except ValueError as exc:
            raise AnalysisError(f"no analysis region given and none found from the flow ({exc}); pass one",
                                option="region") from None
        return region, f"flow heuristic, v_y only ({first})"


def extended_follow_region(profile: Profile, region, tolerance: float, margin: float) -> tuple:
    """A grown up and down the channel over the rows of ``profile`` (A's x band) while their
    time-averaged v_y stays within ``tolerance`` (relative) of the median over A's rows, at most
    ``margin`` beyond each edge: flow subtraction with A's v_f(t) stays valid there, so a disk
    leaving A through its bottom or top is still followed where the flow is A's."""
    x0, x1, y0, y1 = region
    edges = profile.y_edges
    mid = 0.5 * (edges[:-1] + edges[1:])
    rows = (mid >= y0) & (mid <= y1) & (profile.count > 0)
    if not rows.any():
        return tuple(region)
    ref = float(np.median(profile.v_y[rows]))
    ok = (profile.count > 0) & (np.abs(profile.v_y - ref) <= tolerance * abs(ref))
    inside = np.flatnonzero(rows)
    lo, hi = int(inside[0]), int(inside[-1])
    while lo > 0 and ok[lo - 1] and edges[lo - 1] >= y0 - margin - 1e-9:
        lo -= 1
    while hi < len(ok) - 1 and ok[hi + 1] and edges[hi + 2] <= y1 + margin + 1e-9:
        hi += 1
    return (x0, x1, min(y0, float(edges[lo])), max(y1, float(edges[hi + 1])))


@dataclass(frozen=True)
class Prepared:
    """What every later stage needs: region A (and where it came from), v_f [F, 2],
    flow-subtracted steps [N, F, 2] (disk-major), the sampled origins, where disks are followed
    and the masks the origins came from (kept, 50 MB at paper scale, for the chains' per-frame
    items)."""

    region: tuple[float, float, float, float]
    region_source: str
    v_f: np.ndarray
    steps: np.ndarray
    origins: Origins
    followed: np.ndarray  #: [F, N] bool, flow.step_ok: disk followed from frame f-1 into f
    in_a: np.ndarray  #: [F, N] bool, disk present and in A at frame f
    ends: np.ndarray  #: [F, N] i32, flow.segment_ends of ``followed``
    follow_region: tuple[float, float, float, float]
    profile: dict  #: the region's row profile (region.Profile.to_dict)
    checks: dict  #: region.check_region of A


def prepare(traj: Trajectory, settings: AnalysisSettings) -> Prepared:
    """Region, velocities, v_f, flow-subtracted steps, followed segments and origins.

    Raises :class:`AnalysisError` when no disk is in A at any origin.
    """
    if settings.stride > traj.n_frames - 1:
        raise AnalysisError(f"stride = {settings.stride} is not allowed for a record of {traj.n_frames} frames: "
                            f"expected an integer in [1, {traj.n_frames - 1}]", option="stride")
    present, reinserted = traj.present_mask(), traj.reinserted_mask()
    vel, vel_ok = flow.disk_velocities(traj.positions, traj.times, present, reinserted, traj.velocities,
                                       settings.velocity_source)
    sample = FlowSample.of(traj, vel, vel_ok)
    region, region_source = choose_region(traj, settings, sample)
    d = sample.d
    checks = sample.checks(region, settings.region_tolerances())
    profile = checks.pop("profile")
    checks["profile_frame_step"] = sample.step
    in_a = in_region(traj.positions, region) & present
    v_f, _ = flow.flow_velocity(vel, vel_ok, in_a)
    del vel, vel_ok
    steps = flow.flow_subtracted_steps(traj.positions, traj.times, v_f)
    follow = settings.follow_region
    if follow is None and settings.follow == "extended":
        follow = extended_follow_region(profile, region, settings.region_tol_v_y, settings.follow_margin * d)
    if follow is not None and not (follow[0] <= region[0] and follow[1] >= region[1] and follow[2] <= region[2]
                                   and follow[3] >= region[3]):
        raise AnalysisError(f"follow_region {tuple(follow)} does not contain the analysis region {tuple(region)}",
                            option="follow_region")
    in_follow = in_a if follow is None else in_region(traj.positions, follow) & present
    ok = flow.step_ok(present, reinserted, in_follow, v_f)
    ends = flow.segment_ends(ok)
    t0_frames = origin_frames(traj.n_frames, settings.stride)
    if settings.origin_end_margin > 0.0:
        t0_frames = t0_frames[np.asarray(traj.times)[t0_frames] <= traj.times[-1] - settings.origin_end_margin]
        if t0_frames.size == 0:
            raise AnalysisError(f"origin_end_margin = {settings.origin_end_margin:g} leaves no time origin in a "
                                f"record of {traj.times[-1] - traj.times[0]:g} time units", option="origin_end_margin")
    origins = build_origins(in_a, ends, traj.positions, t0_frames)
    if origins.n_items == 0:
        raise AnalysisError(f"no disk is present in the region {region} at any time origin", option="region")
    return Prepared(region, region_source, v_f, steps, origins, ok, in_a, ends,
                    tuple(region if follow is None else follow), profile.to_dict(), checks)


def run_analysis(traj: Trajectory, settings: AnalysisSettings | None = None, *, progress: Progress | None = None,
                 threads: int | None = None, input_sha256: str = "") -> AnalysisResult:
    """Run the full analysis of ``traj`` (see the module docstring and MODEL.md).

    ``threads`` sets Taichi's CPU threads if Taichi is not initialised yet (results do not
    depend on it).  ``input_sha256`` is recorded in the result.
    """
    settings = AnalysisSettings() if settings is None else settings
    with coarse.shared_neighbour_bins():  # the passes on every m-th origin bin each pair once
        return _run_analysis(traj, settings, _Reporter(progress), threads, input_sha256)


def _run_analysis(traj: Trajectory, settings: AnalysisSettings, report: _Reporter, threads: int | None,
                  input_sha256: str) -> AnalysisResult:
    from .. import __version__
    from ._taichi import ensure_taichi

    ensure_taichi(threads)
    report.stage("flow")
    prep = prepare(traj, settings)
    origins = prep.origins
    r = settings.r_values()
    l_values = settings.l_values(prep.region)

    report.stage("relaxation")
    tau, ncross = relaxation.first_passage_times(traj.times, prep.steps, origins, r)
    censored_fraction, n_samples = relaxation.censoring(ncross, r.size)
    blocks, n_blocks = block_of_origin(origins.n_t0, settings.n_blocks)
    valid = valid_r(censored_fraction, settings.c_max)

    n_estimates = 2 if settings.subtract_static else 1
    main = _xi_estimate(tau, ncross, origins, r, l_values, valid, blocks, n_blocks, settings, prep.region, report,
                        histograms=True, share=(0.0, 1.0 / n_estimates))
    static_removed = None
    if settings.subtract_static:
        smap = static.static_map(tau, origins, prep.region, settings.static_cell)
        est = _xi_estimate(static.remove_static(tau, smap), ncross, origins, r, l_values, valid, blocks, n_blocks,
                           settings, prep.region, report, histograms=False, share=(0.5, 0.5))
        static_removed = {k: est[k] for k in _STATIC_KEYS}
        static_removed.update(explained_variance=smap.explained, map=smap.values, map_x_edges=smap.x_edges,
                              map_y_edges=smap.y_edges)
    tau_bar, sums = main.pop("tau_bar"), main.pop("sums")

    report.stage("msd")
    mob = _mobility(traj, prep, settings, main["r_c"])
    tau_c_items = mob.pop("tau_c_items")

    report.stage("chi4")
    chi4 = _chi4(traj, prep, settings, l_values) if settings.chi4_a else None
    chains = None
    if traj.collisions is not None:
        report.stage("collisions")
        chains = _collision_correlation(traj, prep, settings, tau_c_items, mob["tau_c_mean"], mob["t_cross"],
                                        l_values)

    report.stage("maps")
    mid = origins.n_t0 // 2
    lo, hi = int(origins.offsets[mid]), int(origins.offsets[mid + 1])
    map_l = np.asarray(settings.map_l, dtype=np.float64)
    diam = np.full(hi - lo, np.nan) if traj.diameters is None else traj.diameters[origins.disk[lo:hi]]
    velocity_used = ("recorded" if traj.velocities is not None and settings.velocity_source != "finite_difference"
                     else "finite_difference")
    warnings = _warnings(main, prep, settings)
    result = AnalysisResult(
        r=r, l=l_values, t0_frames=origins.t0_frames.astype(np.int64), region=tuple(prep.region),
        flow_time=np.array(traj.times), v_f=prep.v_f,
        tau_mean=tau_bar, censored_fraction=censored_fraction, n_samples=n_samples,
        hist_edges=sums.edges, hist_density=sums.density(),
        map_frame=int(origins.t0_frames[mid]), map_positions=origins.position[lo:hi].copy(),
        map_diameter=np.asarray(diam, dtype=np.float64), map_tau=tau[lo:hi].copy(),
        map_tau_cg=coarse.coarse_values(tau, ncross, origins, map_l, mid, box=settings.box, region=prep.region),
        map_l=map_l, n_t0=origins.n_t0, n_disks_in_A_mean=float(origins.counts().mean()),
        settings=_settings_dict(settings, prep, l_values, velocity_used),
        input_path=traj.source, input_sha256=input_sha256, hopperhet_version=__version__,
        map_disk=origins.disk[lo:hi].astype(np.int64), map_tau_c=tau_c_items[lo:hi].copy(),
        region_profile=prep.profile, region_checks=prep.checks, static_removed=static_removed, chi4=chi4,
        collisions=chains,
        warnings=tuple(warnings), **main, **mob,
    )
    report.finish()
    return result


#: what the static-removed estimate keeps (AnalysisResult.static_removed)
_STATIC_KEYS = ("m2", "xi", "xi_err", "xi_null", "xi_null_sd", "xi_excess", "xi_excess_err", "r_c", "r_c_err",
                "r_c_grid", "xi_star", "xi_star_err", "xi_excess_star", "xi_excess_star_err", "r_c_valid",
                "r_c_bound", "r_c_reason", "r_c_raw", "xi_star_raw")


def _xi_estimate(tau, ncross, origins: Origins, r, l_values, valid, blocks, n_blocks, settings: AnalysisSettings,
                 region, report: _Reporter, *, histograms: bool, share: tuple[float, float]) -> dict:
    """m2, xi, the permutation null, the corrected and the paper's peaks, and their jackknife
    errors for one tau [n_items, nr] (AnalysisResult fields, plus ``tau_bar`` and ``sums``).
    ``share`` (start, width) of the coarse and null stages' progress."""
    start, width = share
    tau_bar = relaxation.mean_per_origin(tau, origins)
    sums = coarse.coarse_sums(tau, ncross, tau_bar, origins, l_values, blocks, n_blocks, box=settings.box,
                              region=region, nbins=settings.hist_bins, histograms=histograms,
                              chunk_items=settings.chunk_items,
                              progress=lambda fr: report.stage("coarse", start + width * fr))
    m2, m2_null = sums.m2(), sums.m2(null=True)
    xi, xi_null = coarse.xi_of_r(m2, l_values), coarse.xi_of_r(m2_null, l_values)
    report.stage("null", start)
    samples = null.sampled_null_xi(tau, ncross, tau_bar, origins, l_values, sums.denominator.sum(axis=0),
                                   settings.null_samples, settings.null_seed,
                                   origin_stride=settings.null_origin_stride, box=settings.box, region=region,
                                   chunk_items=settings.chunk_items,
                                   progress=lambda fr: report.stage("null", start + width * fr))
    errors = jackknife(sums, r, l_values, valid)
    peak = estimate_peak(r, xi, xi_null, valid, errors.xi_excess, samples.sd if samples.k > 1 else None)
    raw = coarse.xi_peak(r, xi)
    return dict(
        tau_bar=tau_bar, sums=sums, m2=m2, m2_null=m2_null, xi=xi, xi_err=errors.xi, xi_null=xi_null,
        xi_null_sd=samples.sd, xi_null_samples=samples.xi, xi_excess=xi - xi_null, xi_excess_err=errors.xi_excess,
        r_c=peak.r_c, r_c_err=errors.r_c, r_c_grid=peak.r_c_grid, xi_star=peak.xi_star, xi_star_err=errors.xi_star,
        xi_excess_star=peak.xi_excess_star, xi_excess_star_err=errors.xi_excess_star, r_c_valid=peak.valid,
        r_c_bound=peak.bound, r_c_reason=peak.reason, r_valid_max=peak.r_valid,
        r_c_raw=raw.r_c, r_c_raw_err=errors.r_c_raw, r_c_raw_grid=raw.r_c_grid, xi_star_raw=raw.xi_star,
        xi_star_raw_err=errors.xi_star_raw)


def _warnings(main: dict, prep: Prepared, settings: AnalysisSettings) -> list[str]:
    """One line per thing the reader of the summary must know (the CLI prints them)."""
    out = []
    if not main["r_c_valid"]:
        out.append(f"r_c is not measured: {main['r_c_reason']}; r_c and xi* are bounds (r_c_bound = "
                   f"{main['r_c_bound']!r}), not a peak")
    if not prep.checks["passed"]:
        tol = prep.checks["tolerances"]
        parts = []
        for name in prep.checks["failed"]:
            if name == "v_y_columns":
                parts.append(f"v_y varies across the flow by {prep.checks['v_y_columns_deviation']:.0%} "
                             f"(tolerance {tol['v_y']:.0%})")
            elif name.endswith("margin"):
                parts.append(f"{name.replace('_', ' ')} {prep.checks[name]:.3g} d < {tol['margin']:g} d")
            else:
                parts.append(f"{name.replace('_', ' ')} varies by {prep.checks[name + '_deviation']:.0%} "
                             f"(tolerance {tol[name]:.0%})")
        out.append(f"the analysis region {tuple(round(v, 6) for v in prep.region)} ({prep.region_source}) fails the "
                   f"region checks: {'; '.join(parts)}")
    return out


def _mobility(traj: Trajectory, prep: Prepared, settings: AnalysisSettings, r_c: float) -> dict:
    """tau_R^c at r_c (one more first-passage pass, exact at the refined r_c), t_cross, the
    groups, the grouped MSD and its power-law fits, as AnalysisResult fields."""
    origins = prep.origins
    if math.isfinite(r_c):
        tau_c, ncross_c = relaxation.first_passage_times(traj.times, prep.steps, origins, np.array([r_c]))
        tau_c = tau_c[:, 0]
        censored_at_rc = float(np.mean(ncross_c == 0))
    else:
        tau_c = np.full(origins.n_items, np.nan)
        censored_at_rc = math.nan
    speed = np.linalg.norm(prep.v_f, axis=1)
    v_f_mean = float(np.nanmean(speed)) if np.isfinite(speed).any() else math.nan
    _, l_y = region_side_lengths(prep.region)
    t_cross = l_y / v_f_mean if v_f_mean > 0 else math.inf
    groups = _group_bits(tau_c, t_cross, settings)
    lags = _lag_grid(origins, settings)
    cumulative = flow.segment_cumsum(prep.steps, prep.followed)
    msd_values, msd_counts = msd_mod.group_msd(cumulative, origins, groups, lags)
    del cumulative
    lag_time = msd_mod.lag_times(traj.times, origins.t0_frames, lags)
    win_short = settings.fit_short or (float(lag_time[0]), 10.0 * float(lag_time[0]))
    win_long = settings.fit_long or ((0.1 * t_cross, 0.5 * t_cross) if math.isfinite(t_cross) else (math.nan,) * 2)
    fit_s = fit_power_law(lag_time, msd_values[0], win_short)
    fit_l = fit_power_law(lag_time, msd_values[0], win_long)
    tau_c_values = tau_c[np.isfinite(tau_c)]
    tau_c_mean = float(tau_c_values.mean()) if tau_c_values.size else math.nan
    return dict(
        tau_c_items=tau_c,
        tau_c_values=tau_c_values, tau_c_mean=tau_c_mean, tau_c_mean_times_vf=tau_c_mean * v_f_mean,
        msd_lag_time=lag_time, msd={g: msd_values[k] for k, g in enumerate(msd_mod.GROUPS)},
        msd_count={g: msd_counts[k] for k, g in enumerate(msd_mod.GROUPS)},
        t_cross=t_cross, exponent_short=fit_s.exponent, exponent_long=fit_l.exponent,
        window_short=fit_s.window, window_long=fit_l.window, v_f_mean=v_f_mean,
        censored_fraction_at_r_c=censored_at_rc)


def _lag_grid(origins: Origins, settings: AnalysisSettings) -> np.ndarray:
    """The MSD's (and chi_4's) quasi-logarithmic lags in frames, up to the longest followed segment."""
    longest = int((origins.end - origins.frame).max())
    max_lag = max(1, longest if settings.msd_max_lag is None else min(longest, settings.msd_max_lag))
    return msd_mod.lag_frames(max_lag, settings.msd_points_per_decade)


def _chi4(traj: Trajectory, prep: Prepared, settings: AnalysisSettings, l_values: np.ndarray) -> dict:
    """Q(t) and chi_4(t) at each probe length of ``settings.chi4_a``, and the length of the
    overlap field at chi_4's peak (AnalysisResult.chi4)."""
    origins = prep.origins
    lags = _lag_grid(origins, settings)
    q = chi4_mod.self_overlap(prep.steps, origins, settings.chi4_a, lags)
    rows = [chi4_mod.chi4(q[:, b], origins, traj.times, lags, a, c_max=settings.c_max, n_blocks=settings.n_blocks)
            for b, a in enumerate(settings.chi4_a)]
    stack = lambda name: np.array([getattr(c, name) for c in rows], dtype=np.float64)  # noqa: E731
    xi4 = np.full((4, len(rows)), np.nan)  # xi4, its error, xi4_null, the excess's error
    sub, _, items = null.subset_origins(origins, settings.null_origin_stride)
    blocks, n_blocks = block_of_origin(sub.n_t0, settings.n_blocks)
    # the overlap field at t* coarse-grained like tau_R (every m-th origin, as the null's samples):
    # xi_4 = integral of its m2(l) over l, beside its permutation null.  An item known at a lag is
    # known at every shorter one, so the fields ordered by their peak lag are censored as a prefix,
    # as tau_R over r: one coarse-graining serves every probe length, column by column as alone
    order = sorted((b for b, row in enumerate(rows) if row.peak >= 0), key=lambda b: rows[b].peak)
    if order and sub.n_items:
        fields = np.stack([q[items, b, rows[b].peak] for b in order], axis=1).astype(np.float64)
        fields[fields < 0] = np.nan
        known = np.isfinite(fields)
        ncross = known.sum(axis=1).astype(np.int32)
        assert np.array_equal(known, np.arange(len(order))[None, :] < ncross[:, None])  # nested, as argued
        sums = coarse.coarse_sums(fields, ncross, relaxation.mean_per_origin(fields, sub), sub, l_values, blocks,
                                  n_blocks, box=settings.box, region=prep.region, histograms=False,
                                  chunk_items=settings.chunk_items)
        xi, xi_null = coarse.xi_of_r(sums.m2(), l_values), coarse.xi_of_r(sums.m2(null=True), l_values)
        for c, b in enumerate(order):
            one = coarse.CoarseSums(numerator=sums.numerator[:, c:c + 1], denominator=sums.denominator[:, c:c + 1],
                                    null_numerator=sums.null_numerator[:, c:c + 1], hist=sums.hist[c:c + 1],
                                    edges=sums.edges)
            errors = jackknife(one, np.array([rows[b].a]), l_values, np.array([True]))
            xi4[:, b] = (xi[c], errors.xi[0], xi_null[c], errors.xi_excess[0])
    return {"a": np.asarray(settings.chi4_a, dtype=np.float64), "lag": lags.astype(np.int64),
            "lag_time": rows[0].lag_time, "censored": rows[0].censored, "Q": stack("Q"), "chi4": stack("chi4"),
            "chi4_err": stack("chi4_err"), "t_star": stack("t_star"), "chi4_star": stack("chi4_star"),
            "xi4": xi4[0], "xi4_err": xi4[1], "xi4_null": xi4[2], "xi4_excess": xi4[0] - xi4[2],
            "xi4_excess_err": xi4[3], "c_max": float(settings.c_max)}


#: (quantile, contact gap) of the chain criteria reported, the first the reference
CHAIN_GRID = ((0.8, 0.05), (0.7, 0.05), (0.9, 0.05), (0.8, 0.02), (0.8, 0.10))


def _collision_correlation(traj: Trajectory, prep: Prepared, settings: AnalysisSettings, tau_c: np.ndarray,
                           tau_c_mean: float, t_cross: float, l_values: np.ndarray) -> dict | None:
    """The collision rate over a window (``collision_window``, else <tau_R^c>), its
    coarse-grained cross-correlation with tau_R^c and the share of each mobility group on
    chains (AnalysisResult.collisions); None when the window is unknown (no tau_R^c) or
    shorter than a frame."""
    window_t = settings.collision_window if settings.collision_window is not None else tau_c_mean
    dt = float(np.median(np.diff(traj.times)))
    if not (math.isfinite(window_t) and window_t >= dt):
        return None
    window = int(round(window_t / dt))
    rate = collisions_mod.collision_rates(traj.collisions, traj.times, prep.origins, window)

    # the correlation, and the same with each field's time-averaged map (static.py, static_cell)
    # removed: a static gradient across the channel correlates the two fields without any dynamics
    fields = np.column_stack([rate, tau_c])
    smap = static.static_map(fields, prep.origins, prep.region, settings.static_cell, explained=False)
    bare = fields - smap.per_item
    cc, cs = collisions_mod.cross_correlations([(rate, tau_c), (bare[:, 0], bare[:, 1])], prep.origins, l_values,
                                               box=settings.box, region=prep.region,
                                               origin_stride=settings.null_origin_stride,
                                               null_samples=settings.null_samples, seed=settings.null_seed,
                                               n_blocks=settings.n_blocks)
    # chains (of frequent colliders by the rate itself, and by the rate above its local mean)
    # and the share of each mobility group (msd.GROUPS, as for the MSD) that sits on one
    radius = 0.5 * (np.ones(prep.origins.n_items) if traj.diameters is None else traj.diameters[prep.origins.disk])
    bits = _group_bits(tau_c, t_cross, settings)
    share = np.full((2, len(CHAIN_GRID), len(msd_mod.GROUPS)), np.nan)
    for v, values in enumerate((rate, bare[:, 0])):
        for k, (quantile, gap) in enumerate(CHAIN_GRID):
            on, looked = collisions_mod.on_chains(values, prep.origins, radius, quantile=quantile, gap=gap,
                                                  origin_stride=settings.null_origin_stride)
            for g in range(len(msd_mod.GROUPS)):
                member = looked & ((bits >> g) & 1).astype(bool)
                share[v, k, g] = on[member].mean() if member.any() else np.nan
    lifetime = _chain_persistence(traj, prep, settings, window)
    # the map origin's disks (as /maps): their rate and whether they sit on a chain (the first criterion)
    mid = prep.origins.n_t0 // 2
    lo, hi = int(prep.origins.offsets[mid]), int(prep.origins.offsets[mid + 1])
    on_map, _ = collisions_mod.on_chains(rate, prep.origins, radius, quantile=CHAIN_GRID[0][0], gap=CHAIN_GRID[0][1],
                                         only=[mid])
    known = np.isfinite(rate)
    return {"window": window * dt, "window_frames": window, "l": cc.l, "C": cc.C, "C_err": cc.C_err,
            "map_rate": rate[lo:hi].copy(), "map_on_chain": on_map[lo:hi].astype(np.int8),
            "null_samples": cc.null, "null_mean": cc.null_mean, "null_sd": cc.null_sd,
            "n_pairs": cc.n_pairs, "origin_stride": cc.origin_stride,
            "C_static_removed": cs.C, "C_static_removed_err": cs.C_err, "null_mean_static_removed": cs.null_mean,
            "chain_quantile": np.array([q for q, _ in CHAIN_GRID]), "chain_gap": np.array([g for _, g in CHAIN_GRID]),
            "on_chain_share": share[0], "on_chain_share_static_removed": share[1],
            "groups": ",".join(msd_mod.GROUPS),
            "rate_mean": float(rate[known].mean()) if known.any() else math.nan,
            "censored_fraction": float(1.0 - known.mean()) if known.size else math.nan, **lifetime}


def _chain_persistence(traj: Trajectory, prep: Prepared, settings: AnalysisSettings, window: int) -> dict:
    """How long chains last (issue 15, item 4): at every frame, the chains of the disks that
    collide most in the next frame (the finest window the record resolves; the reference
    criterion CHAIN_GRID[0]), by the rate itself and by the rate above its time-averaged map;
    then the membership autocorrelation over lags up to max(20, 4 x the collision window)
    frames (at most a quarter of the record) from starts every ``stride`` frames, the lifetime
    where it falls to 1/e and the lifetime beyond the counting noise (collisions.persistence)."""
    frames = np.arange(traj.n_frames - 1)
    items = build_origins(prep.in_a, prep.ends, traj.positions, frames)
    rate = collisions_mod.collision_rates(traj.collisions, traj.times, items, 1)
    smap = static.static_map(rate[:, None], items, prep.region, settings.static_cell, explained=False)
    bare = rate - smap.per_item[:, 0]
    radius = 0.5 * (np.ones(items.n_items) if traj.diameters is None else traj.diameters[items.disk])
    max_lag = int(min(max(20, 4 * window), (traj.n_frames - 1) // 4))
    starts = np.arange(0, max(len(frames) - max_lag, 1), settings.stride)
    lag_time = np.asarray(traj.times[: max_lag + 1]) - traj.times[0]
    quantile, gap = CHAIN_GRID[0]
    out = {}
    for suffix, values in (("", rate), ("_static_removed", bare)):
        on, looked = collisions_mod.on_chains(values, items, radius, quantile=quantile, gap=gap, only=range(len(frames)))
        p = collisions_mod.persistence(collisions_mod.membership(on, looked, items, traj.n_disks), lag_time, starts,
                                       max_lag, n_blocks=settings.n_blocks)
        out.update({f"chain_A{suffix}": p.A, f"chain_A_err{suffix}": p.A_err, f"chain_lifetime{suffix}": p.lifetime,
                    f"chain_lifetime_err{suffix}": p.lifetime_err,
                    f"chain_lifetime_beyond_noise{suffix}": p.lifetime_beyond_noise,
                    f"chain_lifetime_beyond_noise_err{suffix}": p.lifetime_beyond_noise_err})
    out.update(chain_lag_time=p.lag_time, chain_n_pairs=p.n_pairs)
    return out


def _group_bits(tau_c: np.ndarray, t_cross: float, settings: AnalysisSettings) -> np.ndarray:
    """Bit flags per item for msd.GROUPS: all, slow, fast, hh_slow, hh_fast.

    slow: slow_band[0] t_cross <= tau_R^c <= slow_band[1] t_cross; fast: likewise with
    fast_band; hh_slow: tau_R^c >= the (1 - hh_slow_fraction) quantile of all uncensored
    tau_R^c (the slowest 40% by default), hh_fast: the other uncensored disks.  Disks
    censored at r_c belong to "all" only.
    """
    bits = np.ones(tau_c.shape, np.int32)
    finite = np.isfinite(tau_c)
    with np.errstate(invalid="ignore"):
        if math.isfinite(t_cross):
            lo, hi = settings.slow_band
            bits |= ((tau_c >= lo * t_cross) & (tau_c <= hi * t_cross)).astype(np.int32) << 1
            lo, hi = settings.fast_band
            bits |= ((tau_c >= lo * t_cross) & (tau_c <= hi * t_cross)).astype(np.int32) << 2
        if finite.any():
            q = float(np.quantile(tau_c[finite], 1.0 - settings.hh_slow_fraction))
            slow = finite & (tau_c >= q)
            bits |= slow.astype(np.int32) << 3
            bits |= (finite & ~slow).astype(np.int32) << 4
    return bits


def _settings_dict(settings: AnalysisSettings, prep: Prepared, l_values, velocity_used: str) -> dict:
    import dataclasses
    import json

    d = json.loads(json.dumps(dataclasses.asdict(settings)))  # plain JSON types, as a file gives back
    d["resolved"] = {"region": list(prep.region), "region_source": prep.region_source,
                     "follow_region": list(prep.follow_region),
                     "follow": "follow_region" if settings.follow_region is not None else settings.follow,
                     "l_values": [float(v) for v in l_values],
                     "interpolation": "linear in time of |R| between snapshots",
                     "velocity": velocity_used}
    return d


def analyze_file(path, settings: AnalysisSettings | None = None, *, group: str | None = None,
                 progress: Progress | None = None, threads: int | None = None) -> AnalysisResult:
    """Load an H5MD run file, checksum it, and run :func:`run_analysis` (the one I/O wrapper)."""
    traj = load_trajectory(path, group=group)
    return run_analysis(traj, settings, progress=progress, threads=threads, input_sha256=file_sha256(path))
