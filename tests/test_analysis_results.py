"""Result files, summaries, run combination, fits and settings validation."""
import json
import math

import h5py
import numpy as np
import pytest

from hopperhet.analysis import (AnalysisSettings, SettingsError, combine_runs, load_results, parse_grid,
                                parse_region, run_analysis, save_results, summary_json)
from hopperhet.analysis.fits import fit_power_law
from hopperhet.analysis.msd import lag_frames
from hopperhet.analysis.settings import grid_values
from hopperhet.analysis.synthetic import planted_domains

SCHEMA = ["grid/r", "grid/l", "grid/t0_frames", "region", "flow/time", "flow/v_f", "tau/mean",
          "tau/censored_fraction", "tau/n_samples", "coarse/m2", "coarse/xi", "coarse/xi_err", "hist/edges",
          "hist/density", "maps/positions", "maps/diameter", "maps/tau", "maps/tau_cg", "maps/l", "maps/disk", "maps/tau_c", "tau_c/values",
          "msd/lag_time"] + [f"msd/{p}{g}" for g in ("all", "slow", "fast", "hh_slow", "hh_fast")
                             for p in ("", "count_")]


@pytest.fixture(scope="module")
def result():
    return run_analysis(planted_domains(side=12, domain=4, n_frames=100, seed=7),
                        AnalysisSettings(stride=10, r_grid=(0.05, 0.5, 0.05)), input_sha256="ab" * 32)


def test_save_and_load_round_trip(result, tmp_path):
    path = tmp_path / "r.h5"
    save_results(result, path)
    back = load_results(path)
    for name, value in vars(result).items():
        other = getattr(back, name)
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(other, value, err_msg=name)
        elif isinstance(value, dict):
            assert set(other) == set(value), name
            for k in value:
                np.testing.assert_array_equal(np.asarray(other[k]), np.asarray(value[k]), err_msg=f"{name}/{k}")
        elif isinstance(value, float) and math.isnan(value):
            assert math.isnan(other), name
        elif isinstance(value, tuple):
            np.testing.assert_array_equal(np.asarray(other), np.asarray(value), err_msg=name)
        else:
            assert other == value, name


def test_map_names_its_disks_and_their_tau_at_r_c():
    traj = planted_domains(side=12, domain=4, n_frames=100, seed=7)
    res = run_analysis(traj, AnalysisSettings(stride=10, r_grid=(0.05, 0.5, 0.05)))
    disk = res.map_disk
    assert disk.size == len(res.map_positions) > 0 and len(set(disk.tolist())) == disk.size
    np.testing.assert_array_equal(np.asarray(traj.positions)[res.map_frame, disk], res.map_positions)
    assert res.map_tau_c.shape == disk.shape
    finite = np.isfinite(res.map_tau_c)
    assert finite.any()
    # tau_R is non-decreasing in r: tau_R^c lies between the grid values around r_c
    below, above = np.searchsorted(res.r, res.r_c) - 1, np.searchsorted(res.r, res.r_c)
    ok = finite & np.isfinite(res.map_tau[:, above])
    assert np.all(res.map_tau[ok, below] <= res.map_tau_c[ok] + 1e-12)
    assert np.all(res.map_tau_c[ok] <= res.map_tau[ok, above] + 1e-12)


def test_file_follows_the_schema(result, tmp_path):
    path = tmp_path / "r.h5"
    save_results(result, path)
    nr, nl, n_t0 = result.r.size, result.l.size, result.n_t0
    with h5py.File(path) as f:
        for key in SCHEMA:
            assert key in f, key
        for key in ("hopperhet_version", "input_path", "input_sha256", "settings_json", "summary_json"):
            assert key in f.attrs
        assert f["coarse/m2"].shape == (nr, nl) and f["tau/mean"].shape == (n_t0, nr)
        assert f["hist/density"].shape == (nr, nl, f["hist/edges"].shape[0] - 1)
        n_a = f["maps/positions"].shape[0]
        assert f["maps/tau_cg"].shape == (n_a, nr, 4) and list(f["maps/l"]) == [1, 2, 5, 10]
        for k in ("r_c", "r_c_err", "r_c_grid", "xi_star", "xi_star_err"):
            assert k in f["coarse"].attrs
        for k in ("t_cross", "exponent_short", "exponent_long", "window_short", "window_long"):
            assert k in f["msd"].attrs
        assert {"mean", "mean_times_vf"} <= set(f["tau_c"].attrs)
        summary = json.loads(f.attrs["summary_json"])
        settings = AnalysisSettings.from_json(f.attrs["settings_json"])
    assert settings.r_grid == (0.05, 0.5, 0.05)
    assert set(summary) == {"r_c", "r_c_err", "xi_star", "xi_star_err", "tau_c_mean", "tau_c_mean_times_vf",
                            "v_f_mean", "t_cross", "exponent_short", "exponent_long", "censored_fraction_at_r_c",
                            "n_t0", "n_disks_in_A_mean", "input_sha256", "xi_peak_interior", "r_c_valid", "r_c_bound",
                            "r_c_reason", "xi_excess_star", "xi_excess_star_err", "r_valid_max", "r_c_raw",
                            "r_c_raw_err", "xi_star_raw", "xi_star_raw_err", "region_checks_passed"}
    assert isinstance(summary["r_c_valid"], bool)
    nk = result.xi_null_samples.shape[0]
    with h5py.File(path) as f:
        assert f["null/xi_null"].shape == (nr,) and f["null/m2_null"].shape == (nr, nl)
        assert f["null/xi_null_samples"].shape == (nk, nr) and nk == settings.null_samples
        assert f["region_profile/v_y"].shape == f["region_profile/temperature"].shape
        na, nlag = len(settings.chi4_a), f["msd/lag_time"].shape[0]
        assert list(f["chi4/a"]) == [0.1, 0.45, 1.0] and list(f["chi4/lag_time"]) == list(f["msd/lag_time"])
        for key in ("Q", "chi4", "chi4_err"):
            assert f[f"chi4/{key}"].shape == (na, nlag), key
        assert f["chi4/censored"].shape == (nlag,) and f["chi4/t_star"].shape == (na,)
        assert f["chi4"].attrs["c_max"] == settings.c_max


def test_chi4_of_each_probe_length(result):
    """Q(t) starts near 1 at the first lag for the largest a (no disk has moved that far yet), and falls later for a
    larger a; chi_4's peak, where one is found, lies on the lag grid where c <= c_max."""
    c = result.chi4
    q = np.asarray(c["Q"])
    assert np.all((q >= 0) & (q <= 1) | np.isnan(q))
    assert q[-1, 0] > 0.9 and np.all(q[:, 0] >= np.nanmin(q, axis=1))
    half = [np.argmax(row < 0.5) if np.any(row < 0.5) else len(row) for row in q]
    assert half == sorted(half)  # a larger probe length takes longer to decay
    for k in range(len(c["a"])):
        if np.isfinite(c["t_star"][k]):
            m = int(np.flatnonzero(c["lag_time"] == c["t_star"][k])[0])
            assert c["censored"][m] <= c["c_max"] and c["chi4_star"][k] == c["chi4"][k, m]
    peaked = np.isfinite(c["t_star"])  # the overlap field at t* has a length, and a null below it
    assert peaked.any() and np.all(np.isfinite(c["xi4"][peaked]) & (c["xi4_null"][peaked] > 0))
    np.testing.assert_allclose(c["xi4_excess"], c["xi4"] - c["xi4_null"])
    none = run_analysis(planted_domains(side=12, domain=4, n_frames=100, seed=7),
                        AnalysisSettings(stride=10, r_grid=(0.05, 0.5, 0.05), chi4_a=()))
    assert none.chi4 is None


def test_xi_peak_interior_flags_a_maximum_at_the_grid_end(result):
    import dataclasses

    inside = dataclasses.replace(result, r_c_raw_grid=float(result.r[3]))
    assert inside.xi_peak_interior and inside.summary["xi_peak_interior"] is True
    at_end = dataclasses.replace(result, r_c_raw_grid=float(result.r[-1]))
    assert not at_end.xi_peak_interior and at_end.summary["xi_peak_interior"] is False


def test_histograms_are_densities(result):
    widths = np.diff(result.hist_edges)
    totals = (result.hist_density * widths).sum(axis=-1)
    finite = np.isfinite(totals)
    assert finite.any()
    np.testing.assert_allclose(totals[finite], 1.0, rtol=1e-12)


def test_summary_json_writes_nan_as_null(result):
    text = summary_json(result)
    assert "NaN" not in text and "Infinity" not in text
    json.loads(text)


def test_combine_runs():
    class R:
        def __init__(self, r_c, e, xs, xe):
            self.r_c, self.r_c_err, self.xi_star, self.xi_star_err = r_c, e, xs, xe
    c = combine_runs([R(0.4, 0.1, 5.0, 1.0), R(0.5, 0.1, 6.0, 1.0)])
    assert c.method == "inverse_variance" and c.r_c == pytest.approx(0.45) and c.r_c_err == pytest.approx(0.1 / 2 ** 0.5)
    assert c.xi_star == pytest.approx(5.5) and c.r_c_scatter_err == pytest.approx(0.05)
    m = combine_runs([R(0.4, math.nan, 5.0, 1.0), R(0.6, 0.1, 7.0, 1.0)])
    assert m.r_c == pytest.approx(0.5) and m.r_c_err == pytest.approx(0.1)
    with pytest.raises(ValueError):
        combine_runs([])


def test_power_law_fit_recovers_the_exponent():
    t = np.logspace(-2, 2, 40)
    fit = fit_power_law(t, 3.0 * t ** 1.8, (0.01, 1.0))
    assert fit.exponent == pytest.approx(1.8, abs=1e-12) and fit.prefactor == pytest.approx(3.0, rel=1e-12)
    assert fit.window[0] == pytest.approx(0.01) and fit.window[1] <= 1.0 and fit.n_points > 3
    assert math.isnan(fit_power_law(t, t, (1e3, 1e4)).exponent)


def test_lag_grid():
    lags = lag_frames(1000, 10)
    assert lags[0] == 1 and lags[-1] == 1000 and np.all(np.diff(lags) > 0)
    assert list(lag_frames(1)) == [1]


def test_grids_and_settings_validation():
    np.testing.assert_allclose(grid_values((0.05, 1.5, 0.05)), np.arange(1, 31) * 0.05, atol=1e-12)
    assert grid_values((0.05, 1.5, 0.05))[2] == 0.15
    assert parse_grid("1:10:0.5", "l_grid") == (1.0, 10.0, 0.5)
    assert parse_region("0,1,2,3") == (0.0, 1.0, 2.0, 3.0)
    s = AnalysisSettings()
    np.testing.assert_allclose(s.l_values((0.0, 20.7, 0.0, 30.0))[-3:], [20.0, 20.5, 20.7])
    for kwargs, option in [(dict(r_grid=(0.0, 1.0, 0.1)), "r_grid"), (dict(l_grid=(0.5, 4.0, 0.5)), "l_grid"),
                           (dict(stride=0), "stride"), (dict(region=(0, 0, 0, 1)), "region"),
                           (dict(n_blocks=1), "n_blocks"), (dict(hh_slow_fraction=1.0), "hh_slow_fraction"),
                           (dict(velocity_source="guess"), "velocity_source"), (dict(slow_band=(1.2, 0.8)), "slow_band")]:
        with pytest.raises(SettingsError) as info:
            AnalysisSettings(**kwargs)
        assert info.value.option == option
    with pytest.raises(SettingsError, match="start:stop:step"):
        parse_grid("1:2", "r_grid")
