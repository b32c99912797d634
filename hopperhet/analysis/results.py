"""The analysis result (:class:`AnalysisResult`) and its HDF5 / JSON files.

The result maps to the plain tree of its file here; :mod:`hopperhet.io.results` writes and
reads that tree.  HDF5 layout (fixed schema, read by the figures):

    attrs: hopperhet_version, input_path, input_sha256, settings_json, summary_json
    /grid/r [nr]  /grid/l [nl]  /grid/t0_frames [n_t0]  /region [4]
    /flow/time [F]  /flow/v_f [F, 2]
    /tau/mean [n_t0, nr]  /tau/censored_fraction [nr]  /tau/n_samples [nr]
    /coarse/m2 [nr, nl]  /coarse/xi [nr]  /coarse/xi_err [nr]
        attrs r_c, r_c_err, r_c_grid, xi_star, xi_star_err (the corrected peak of xi_excess over
        the valid r), xi_excess_star(_err), r_valid_max, r_c_valid, r_c_bound, r_c_reason, and the
        paper's raw argmax of xi: r_c_raw(_err), r_c_raw_grid, xi_star_raw(_err)
    /null/m2_null [nr, nl], xi_null [nr] (exact permutation mean), xi_null_sd [nr],
        xi_null_samples [K, nr], xi_excess [nr], xi_excess_err [nr]
    /region_profile: x_band, y_edges, count, v_y, temperature, area_fraction, full_width
        (rows over A's x band; attrs surface, funnel_top); attrs region_checks_json, warnings_json
    /static_removed (only with subtract_static): the same estimate on tau minus the static map
        (m2, xi, xi_null, xi_excess, ... and attrs r_c, xi_star, ...), explained_variance [nr],
        map [ny, nx, nr], map_x_edges, map_y_edges
    /hist/edges [nbins + 1]  /hist/density [nr, nl, nbins]     P(tau_R(r, l) - tau_bar)
    /maps (attr frame) positions [N_A, 2], diameter [N_A], tau [N_A, nr],
          tau_cg [N_A, nr, n_map_l], l [n_map_l], disk [N_A] (index in the input),
          tau_c [N_A] (tau_R^c at the refined r_c)
    /tau_c/values [M] (attrs mean, mean_times_vf)
    /msd/lag_time [nlag], /msd/<g> and /msd/count_<g> [nlag] for g in all, slow, fast,
        hh_slow, hh_fast; attrs t_cross, exponent_short, exponent_long, window_short [2],
        window_long [2]
    /chi4 (unless no probe length was asked): a [na], lag [nlag] (frames), lag_time [nlag],
        censored [nlag], Q, chi4, chi4_err [na, nlag], t_star, chi4_star [na], and the overlap
        field at t* coarse-graining like tau_R: xi4, xi4_err, xi4_null, xi4_excess, xi4_excess_err
        [na] (NaN without a peak); attr c_max
    /collisions (records with per-disk collision counts): l [nl], C, C_err, null_mean, null_sd,
        n_pairs [nl], null_samples [K, nl], C_static_removed, C_static_removed_err,
        null_mean_static_removed [nl] (both maps removed), chain_quantile, chain_gap [nc] (the
        chain criteria), on_chain_share, on_chain_share_static_removed [nc, n_groups] (the share
        of each group of attr groups on chains of frequent colliders by their rate, or by their
        rate above its time-averaged map), map_rate, map_on_chain [N_A] (the /maps origin's disks:
        their rate and chain membership by the first criterion), chain_lag_time, chain_n_pairs,
        chain_A, chain_A_err, chain_A_static_removed, chain_A_err_static_removed [K + 1] (the
        chain-membership autocorrelation of one-frame chains, collisions.persistence); attrs
        window, window_frames, origin_stride, rate_mean, censored_fraction, groups,
        chain_lifetime, chain_lifetime_err, chain_lifetime_beyond_noise,
        chain_lifetime_beyond_noise_err, and each with the suffix _static_removed
        (hopperhet.analysis.collisions)

The summary is also written as JSON (non-finite numbers as null).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hopperhet.io.jsonable import to_jsonable

from .msd import GROUPS

SUMMARY_KEYS = ("r_c", "r_c_err", "xi_star", "xi_star_err", "r_c_valid", "r_c_bound", "r_c_reason", "xi_excess_star",
                "xi_excess_star_err", "r_valid_max", "r_c_raw", "r_c_raw_err", "xi_star_raw", "xi_star_raw_err",
                "xi_peak_interior", "tau_c_mean", "tau_c_mean_times_vf", "v_f_mean",
                "t_cross", "exponent_short", "exponent_long", "censored_fraction_at_r_c", "n_t0",
                "n_disks_in_A_mean", "region_checks_passed", "input_sha256")
#: the static-removed estimate's numbers in the summary (under "static_removed")
STATIC_SUMMARY_KEYS = ("r_c", "r_c_err", "xi_star", "xi_star_err", "xi_excess_star", "xi_excess_star_err", "r_c_valid",
                       "r_c_bound", "r_c_reason")


@dataclass(frozen=True)
class AnalysisResult:
    """Everything the analysis reports; fields mirror the HDF5 schema (module docstring).

    Lengths in d_s, times in sqrt(d_s/g).  ``msd`` and ``msd_count`` map each group name of
    :data:`hopperhet.analysis.msd.GROUPS` to an [nlag] array.
    """

    r: np.ndarray
    l: np.ndarray
    t0_frames: np.ndarray
    region: tuple[float, float, float, float]
    flow_time: np.ndarray
    v_f: np.ndarray
    tau_mean: np.ndarray
    censored_fraction: np.ndarray
    n_samples: np.ndarray
    m2: np.ndarray
    xi: np.ndarray
    xi_err: np.ndarray
    r_c: float
    r_c_err: float
    r_c_grid: float
    xi_star: float
    xi_star_err: float
    hist_edges: np.ndarray
    hist_density: np.ndarray
    map_frame: int
    map_positions: np.ndarray
    map_diameter: np.ndarray
    map_tau: np.ndarray
    map_tau_cg: np.ndarray
    map_l: np.ndarray
    tau_c_values: np.ndarray
    tau_c_mean: float
    tau_c_mean_times_vf: float
    msd_lag_time: np.ndarray
    msd: dict[str, np.ndarray]
    msd_count: dict[str, np.ndarray]
    t_cross: float
    exponent_short: float
    exponent_long: float
    window_short: tuple[float, float]
    window_long: tuple[float, float]
    v_f_mean: float
    censored_fraction_at_r_c: float
    n_t0: int
    n_disks_in_A_mean: float
    settings: dict[str, Any] = field(default_factory=dict)
    input_path: str = ""
    input_sha256: str = ""
    hopperhet_version: str = ""
    map_disk: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    map_tau_c: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # the permutation null and the corrected peak (hopperhet.analysis.null, .significance)
    m2_null: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    xi_null: np.ndarray = field(default_factory=lambda: np.zeros(0))
    xi_null_sd: np.ndarray = field(default_factory=lambda: np.zeros(0))
    xi_null_samples: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    xi_excess: np.ndarray = field(default_factory=lambda: np.zeros(0))
    xi_excess_err: np.ndarray = field(default_factory=lambda: np.zeros(0))
    xi_excess_star: float = math.nan
    xi_excess_star_err: float = math.nan
    r_c_valid: bool = False
    r_c_bound: str = "none"
    r_c_reason: str = ""
    r_valid_max: float = math.nan
    # the paper's rule: the argmax of xi(r) over the whole grid
    r_c_raw: float = math.nan
    r_c_raw_err: float = math.nan
    r_c_raw_grid: float = math.nan
    xi_star_raw: float = math.nan
    xi_star_raw_err: float = math.nan
    region_profile: dict[str, Any] = field(default_factory=dict)
    region_checks: dict[str, Any] = field(default_factory=dict)
    static_removed: dict[str, Any] | None = None
    chi4: dict[str, Any] | None = None
    collisions: dict[str, Any] | None = None
    warnings: tuple[str, ...] = ()

    @property
    def xi_peak_interior(self) -> bool:
        """True if the grid maximum of the paper's xi(r) lies strictly inside the r grid (the
        raw peak, ``r_c_raw_grid``).  False when xi(r) is largest at an end of the grid."""
        r = np.asarray(self.r, dtype=np.float64)
        return bool(r.size >= 3 and math.isfinite(self.r_c_raw_grid) and r[0] < self.r_c_raw_grid < r[-1])

    @property
    def region_checks_passed(self) -> bool | None:
        """Whether region A passed its checks (None when not checked)."""
        return self.region_checks.get("passed") if self.region_checks else None

    @property
    def summary(self) -> dict[str, Any]:
        """The headline numbers (keys :data:`SUMMARY_KEYS`, then ``static_removed`` when that
        estimate was made); NaN/inf kept as floats."""
        out = {k: getattr(self, k) for k in SUMMARY_KEYS}
        out["n_t0"] = int(out["n_t0"])
        out["r_c_valid"] = bool(out["r_c_valid"])
        if self.static_removed is not None:
            out["static_removed"] = {k: self.static_removed[k] for k in STATIC_SUMMARY_KEYS if k in self.static_removed}
        return out


def summary_json(result: AnalysisResult) -> str:
    """The summary as JSON text (non-finite numbers as null), keys in :data:`SUMMARY_KEYS` order."""
    return json.dumps(to_jsonable(result.summary), indent=2)


def summary_path(path: str | os.PathLike) -> str:
    """RESULTS.h5 -> RESULTS.summary.json (any suffix replaced; none: appended)."""
    root, _ = os.path.splitext(os.fspath(path))
    return root + ".summary.json"


def save_results(result: AnalysisResult, path: str | os.PathLike) -> None:
    """Write ``result`` to an HDF5 file at ``path`` (schema in the module docstring); overwrites."""
    from hopperhet.io.results import write_results_file

    datasets, attrs = _results_tree(result)
    write_results_file(path, datasets, attrs)


def _results_tree(result: AnalysisResult) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """``result`` as the plain tree of its file (:mod:`hopperhet.io.hdf5`): datasets by path,
    attributes by group path."""
    attrs: dict[str, dict[str, Any]] = {"": {
        "hopperhet_version": result.hopperhet_version, "input_path": result.input_path,
        "input_sha256": result.input_sha256, "settings_json": json.dumps(result.settings, sort_keys=True),
        "summary_json": summary_json(result),
        "region_checks_json": json.dumps(to_jsonable(result.region_checks), sort_keys=True),
        "warnings_json": json.dumps(list(result.warnings))}}
    datasets: dict[str, Any] = {
        "grid/r": result.r, "grid/l": result.l, "grid/t0_frames": np.asarray(result.t0_frames, dtype=np.int64),
        "region": np.asarray(result.region, dtype=np.float64),
        "flow/time": result.flow_time, "flow/v_f": result.v_f,
        "tau/mean": result.tau_mean, "tau/censored_fraction": result.censored_fraction,
        "tau/n_samples": np.asarray(result.n_samples, dtype=np.int64),
        "coarse/m2": result.m2, "coarse/xi": result.xi, "coarse/xi_err": result.xi_err}
    attrs["coarse"] = {**{k: float(getattr(result, k)) for k in _PEAK_FLOATS}, "r_c_valid": bool(result.r_c_valid),
                       "r_c_bound": result.r_c_bound, "r_c_reason": result.r_c_reason}
    attrs["null"] = {}
    datasets.update({f"null/{k}": getattr(result, k) for k in _NULL_ARRAYS})
    _dict_to_tree("region_profile", result.region_profile, datasets, attrs)
    if result.static_removed is not None:
        _dict_to_tree("static_removed", result.static_removed, datasets, attrs)
    if result.chi4 is not None:
        _dict_to_tree("chi4", result.chi4, datasets, attrs)
    if result.collisions is not None:
        _dict_to_tree("collisions", result.collisions, datasets, attrs)
    datasets.update({"hist/edges": result.hist_edges, "hist/density": result.hist_density,
                     "maps/positions": result.map_positions, "maps/diameter": result.map_diameter,
                     "maps/tau": result.map_tau, "maps/tau_cg": result.map_tau_cg, "maps/l": result.map_l,
                     "maps/disk": np.asarray(result.map_disk, dtype=np.int64),
                     "maps/tau_c": np.asarray(result.map_tau_c, dtype=np.float64),
                     "tau_c/values": result.tau_c_values, "msd/lag_time": result.msd_lag_time})
    attrs["maps"] = {"frame": int(result.map_frame)}
    attrs["tau_c"] = {"mean": float(result.tau_c_mean), "mean_times_vf": float(result.tau_c_mean_times_vf)}
    for name in GROUPS:
        datasets[f"msd/{name}"] = result.msd[name]
        datasets[f"msd/count_{name}"] = np.asarray(result.msd_count[name], dtype=np.int64)
    attrs["msd"] = {"t_cross": float(result.t_cross), "exponent_short": float(result.exponent_short),
                    "exponent_long": float(result.exponent_long),
                    "window_short": np.asarray(result.window_short, dtype=np.float64),
                    "window_long": np.asarray(result.window_long, dtype=np.float64)}
    return datasets, attrs


_PEAK_FLOATS = ("r_c", "r_c_err", "r_c_grid", "xi_star", "xi_star_err", "xi_excess_star", "xi_excess_star_err",
                "r_valid_max", "r_c_raw", "r_c_raw_err", "r_c_raw_grid", "xi_star_raw", "xi_star_raw_err")
_NULL_ARRAYS = ("m2_null", "xi_null", "xi_null_sd", "xi_null_samples", "xi_excess", "xi_excess_err")


def _dict_to_tree(group: str, values: dict, datasets: dict, attrs: dict) -> None:
    """``values`` as the group ``group``: arrays as datasets, lists and tuples as f64 datasets,
    everything else (strings, numbers, booleans) as its attributes."""
    attrs[group] = {}
    for k, v in values.items():
        if isinstance(v, np.ndarray) and v.ndim > 0:
            datasets[f"{group}/{k}"] = v
        elif isinstance(v, (list, tuple)):
            datasets[f"{group}/{k}"] = np.asarray(v, dtype=np.float64)
        else:
            attrs[group][k] = v


def _dict_from_tree(group: str, datasets: dict, attrs: dict) -> dict:
    """The dict :func:`_dict_to_tree` stored as ``group``."""
    prefix = group + "/"
    out = {k[len(prefix):]: v for k, v in datasets.items() if k.startswith(prefix) and "/" not in k[len(prefix):]}
    for k, v in attrs[group].items():
        out[k] = _str(v) if isinstance(v, (bytes, str)) else (bool(v) if isinstance(v, np.bool_) else
                                                                float(v) if isinstance(v, np.floating) else v)
    return out


def write_summary(result: AnalysisResult, path: str | os.PathLike) -> None:
    """Write the summary JSON text to ``path``."""
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(summary_json(result) + "\n")


def _str(v) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def load_results(path: str | os.PathLike) -> AnalysisResult:
    """Read an :class:`AnalysisResult` written by :func:`save_results`
    (:class:`hopperhet.io.FileError`, one line, for a file that is not one)."""
    from hopperhet.io.results import read_results_file

    datasets, attrs = read_results_file(path)
    a = datasets.__getitem__
    root, c, t, g = attrs[""], attrs["coarse"], attrs["tau_c"], attrs["msd"]
    summary = json.loads(_str(root["summary_json"]))
    nan = float("nan")

    def from_summary(key, default=nan):
        v = summary.get(key)
        return default if v is None else v

    return AnalysisResult(
        r=a("grid/r"), l=a("grid/l"), t0_frames=a("grid/t0_frames"),
        region=tuple(float(x) for x in a("region")),
        flow_time=a("flow/time"), v_f=a("flow/v_f"),
        tau_mean=a("tau/mean"), censored_fraction=a("tau/censored_fraction"), n_samples=a("tau/n_samples"),
        m2=a("coarse/m2"), xi=a("coarse/xi"), xi_err=a("coarse/xi_err"),
        r_c=float(c["r_c"]), r_c_err=float(c["r_c_err"]), r_c_grid=float(c["r_c_grid"]),
        xi_star=float(c["xi_star"]), xi_star_err=float(c["xi_star_err"]),
        hist_edges=a("hist/edges"), hist_density=a("hist/density"),
        map_frame=int(attrs["maps"]["frame"]), map_positions=a("maps/positions"), map_diameter=a("maps/diameter"),
        map_tau=a("maps/tau"), map_tau_cg=a("maps/tau_cg"), map_l=a("maps/l"),
        tau_c_values=a("tau_c/values"), tau_c_mean=float(t["mean"]), tau_c_mean_times_vf=float(t["mean_times_vf"]),
        msd_lag_time=a("msd/lag_time"),
        msd={n: a(f"msd/{n}") for n in GROUPS}, msd_count={n: a(f"msd/count_{n}") for n in GROUPS},
        t_cross=float(g["t_cross"]), exponent_short=float(g["exponent_short"]),
        exponent_long=float(g["exponent_long"]),
        window_short=tuple(float(x) for x in g["window_short"]),
        window_long=tuple(float(x) for x in g["window_long"]),
        v_f_mean=float(from_summary("v_f_mean")),
        censored_fraction_at_r_c=float(from_summary("censored_fraction_at_r_c")),
        n_t0=int(from_summary("n_t0", 0)), n_disks_in_A_mean=float(from_summary("n_disks_in_A_mean")),
        settings=json.loads(_str(root["settings_json"])),
        input_path=_str(root["input_path"]), input_sha256=_str(root["input_sha256"]),
        hopperhet_version=_str(root["hopperhet_version"]),
        **({"map_disk": a("maps/disk"), "map_tau_c": a("maps/tau_c")} if "maps/disk" in datasets else {}),
        **({k: float(c[k]) for k in _PEAK_FLOATS[5:] if k in c}),
        **({"r_c_valid": bool(c["r_c_valid"]), "r_c_bound": _str(c["r_c_bound"]),
            "r_c_reason": _str(c["r_c_reason"])} if "r_c_valid" in c else {}),
        **({k: a(f"null/{k}") for k in _NULL_ARRAYS} if "null" in attrs else {}),
        **({"region_profile": _dict_from_tree("region_profile", datasets, attrs)} if "region_profile" in attrs
           else {}),
        region_checks=json.loads(_str(root.get("region_checks_json", "{}"))),
        warnings=tuple(json.loads(_str(root.get("warnings_json", "[]")))),
        static_removed=_dict_from_tree("static_removed", datasets, attrs) if "static_removed" in attrs else None,
        chi4=_dict_from_tree("chi4", datasets, attrs) if "chi4" in attrs else None,
        collisions=_dict_from_tree("collisions", datasets, attrs) if "collisions" in attrs else None,
    )
