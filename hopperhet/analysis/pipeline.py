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

from . import coarse, flow, msd as msd_mod, relaxation
from .fits import fit_power_law
from .origins import Origins, build_origins, origin_frames
from .region import in_region, region_from_profile, region_side_lengths
from .results import AnalysisResult
from .settings import AnalysisSettings
from .trajectory import Trajectory, file_sha256, load_trajectory
from .uncertainty import block_of_origin, jackknife

Progress = Callable[[str, float], None]

# share of the total run time per stage, for the progress fraction
_STAGES = (("flow", 0.04), ("relaxation", 0.16), ("coarse", 0.6), ("msd", 0.18), ("maps", 0.02))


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


def choose_region(traj: Trajectory, settings: AnalysisSettings, velocities, valid) -> tuple[tuple, str]:
    """(region, where it came from): settings, else the file, else the flow heuristic."""
    if settings.region is not None:
        return settings.region, "settings"
    if traj.region is not None:
        return traj.region, "file"
    d = 1.0 if traj.diameters is None else float(np.median(traj.diameters))
    try:
        return region_from_profile(traj.positions, velocities, valid, diameter=d), "flow heuristic"
    except ValueError as exc:
        raise AnalysisError(f"no analysis region given and none found from the flow ({exc}); pass one",
                            option="region") from None


@dataclass(frozen=True)
class Prepared:
    """What every later stage needs: region A (and where it came from), v_f [F, 2],
    flow-subtracted steps [N, F, 2] (disk-major), the sampled origins and where disks are followed."""

    region: tuple[float, float, float, float]
    region_source: str
    v_f: np.ndarray
    steps: np.ndarray
    origins: Origins
    followed: np.ndarray  #: [F, N] bool, flow.step_ok: disk followed from frame f-1 into f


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
    region, region_source = choose_region(traj, settings, vel, vel_ok)
    in_a = in_region(traj.positions, region) & present
    v_f, _ = flow.flow_velocity(vel, vel_ok, in_a)
    del vel, vel_ok
    steps = flow.flow_subtracted_steps(traj.positions, traj.times, v_f)
    follow = settings.follow_region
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
    return Prepared(region, region_source, v_f, steps, origins, ok)


def run_analysis(traj: Trajectory, settings: AnalysisSettings | None = None, *, progress: Progress | None = None,
                 threads: int | None = None, input_sha256: str = "") -> AnalysisResult:
    """Run the full analysis of ``traj`` (see the module docstring and MODEL.md).

    ``threads`` sets Taichi's CPU threads if Taichi is not initialised yet (results do not
    depend on it).  ``input_sha256`` is recorded in the result.
    """
    from .. import __version__
    from ._taichi import ensure_taichi

    settings = AnalysisSettings() if settings is None else settings
    report = _Reporter(progress)
    ensure_taichi(threads)
    report.stage("flow")
    prep = prepare(traj, settings)
    origins = prep.origins
    r = settings.r_values()
    l_values = settings.l_values(prep.region)

    report.stage("relaxation")
    tau, ncross = relaxation.first_passage_times(traj.times, prep.steps, origins, r)
    tau_bar = relaxation.mean_per_origin(tau, origins)
    censored_fraction, n_samples = relaxation.censoring(ncross, r.size)

    report.stage("coarse")
    blocks, n_blocks = block_of_origin(origins.n_t0, settings.n_blocks)
    sums = coarse.coarse_sums(tau, ncross, tau_bar, origins, l_values, blocks, n_blocks,
                              nbins=settings.hist_bins, chunk_items=settings.chunk_items,
                              progress=lambda fr: report.stage("coarse", fr))
    m2 = sums.m2()
    xi = coarse.xi_of_r(m2, l_values)
    peak = coarse.xi_peak(r, xi)
    errors = jackknife(sums, r, l_values)

    report.stage("msd")
    mob = _mobility(traj, prep, settings, peak.r_c)
    tau_c_items = mob.pop("tau_c_items")

    report.stage("maps")
    mid = origins.n_t0 // 2
    lo, hi = int(origins.offsets[mid]), int(origins.offsets[mid + 1])
    map_l = np.asarray(settings.map_l, dtype=np.float64)
    diam = np.full(hi - lo, np.nan) if traj.diameters is None else traj.diameters[origins.disk[lo:hi]]
    velocity_used = ("recorded" if traj.velocities is not None and settings.velocity_source != "finite_difference"
                     else "finite_difference")
    result = AnalysisResult(
        r=r, l=l_values, t0_frames=origins.t0_frames.astype(np.int64), region=tuple(prep.region),
        flow_time=np.array(traj.times), v_f=prep.v_f,
        tau_mean=tau_bar, censored_fraction=censored_fraction, n_samples=n_samples,
        m2=m2, xi=xi, xi_err=errors.xi, r_c=peak.r_c, r_c_err=errors.r_c, r_c_grid=peak.r_c_grid,
        xi_star=peak.xi_star, xi_star_err=errors.xi_star,
        hist_edges=sums.edges, hist_density=sums.density(),
        map_frame=int(origins.t0_frames[mid]), map_positions=origins.position[lo:hi].copy(),
        map_diameter=np.asarray(diam, dtype=np.float64), map_tau=tau[lo:hi].copy(),
        map_tau_cg=coarse.coarse_values(tau, ncross, origins, map_l, mid), map_l=map_l,
        n_t0=origins.n_t0, n_disks_in_A_mean=float(origins.counts().mean()),
        settings=_settings_dict(settings, prep.region, prep.region_source, l_values, velocity_used),
        input_path=traj.source, input_sha256=input_sha256, hopperhet_version=__version__,
        map_disk=origins.disk[lo:hi].astype(np.int64), map_tau_c=tau_c_items[lo:hi].copy(), **mob,
    )
    report.finish()
    return result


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
    longest = int((origins.end - origins.frame).max())
    max_lag = max(1, longest if settings.msd_max_lag is None else min(longest, settings.msd_max_lag))
    lags = msd_mod.lag_frames(max_lag, settings.msd_points_per_decade)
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


def _settings_dict(settings: AnalysisSettings, region, region_source: str, l_values, velocity_used: str) -> dict:
    import dataclasses
    import json

    d = json.loads(json.dumps(dataclasses.asdict(settings)))  # plain JSON types, as a file gives back
    d["resolved"] = {"region": list(region), "region_source": region_source,
                     "l_values": [float(v) for v in l_values],
                     "interpolation": "linear in time of |R| between snapshots",
                     "velocity": velocity_used}
    return d


def analyze_file(path, settings: AnalysisSettings | None = None, *, group: str | None = None,
                 progress: Progress | None = None, threads: int | None = None) -> AnalysisResult:
    """Load an H5MD run file, checksum it, and run :func:`run_analysis` (the one I/O wrapper)."""
    traj = load_trajectory(path, group=group)
    return run_analysis(traj, settings, progress=progress, threads=threads, input_sha256=file_sha256(path))
