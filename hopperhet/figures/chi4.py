"""The chi_4 figure: the four-point susceptibility chi_4(t) of the self-overlap, one panel per
probe length a, one curve per v_f group (not in the paper; issue 15).

Each curve is the mean over the group's runs (band: standard error over runs) on the first
run's lag grid, drawn solid where the censored share is at most c_max and dotted beyond,
where the overlap is biased towards the disks that stay in A.  Each run's peak (t*, chi_4*)
among the lags with c <= c_max is a marker.  Runs analysed without /chi4 are named in the
caption and left out.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..analysis.results import AnalysisResult
from .common import TIME_UNIT, caption, group_by_vf, group_colors, mean_sem, new_figure, on_grid, save_figure


def make_chi4(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """chi_4(t) per probe length and v_f group."""
    notes: list[str] = []
    missing = [r for r in results if r.chi4 is None]
    if missing:
        notes.append(f"{len(missing)} run(s) have no chi_4 (analysed with --chi4-a '' or before it existed): "
                     + ", ".join(str(r.input_path) for r in missing))
    groups = group_by_vf([r for r in results if r.chi4 is not None])
    a_values = sorted({float(a) for r in results if r.chi4 is not None for a in r.chi4["a"]})
    fig = new_figure((min(7.0, 2.2 * max(len(a_values), 1) + 0.5), 3.0))
    axes = fig.subplots(1, max(len(a_values), 1), squeeze=False)[0]
    colors = group_colors(len(groups))
    data: dict = {"a": np.asarray(a_values)}
    lines = [f"    {'v_f':>8} {'a':>6} {'t* (runs)':>24} {'chi_4* (runs)':>24}"]
    for k, a in enumerate(a_values):
        ax = axes[k]
        for gi, (g, color) in enumerate(zip(groups, colors)):
            rows = [(r, list(np.asarray(r.chi4["a"], dtype=float)).index(a)) for r in g.results
                    if a in np.asarray(r.chi4["a"], dtype=float)]
            if not rows:
                continue
            t = np.asarray(rows[0][0].chi4["lag_time"], dtype=np.float64)
            curves = [on_grid(r.chi4["lag_time"], np.asarray(r.chi4["chi4"])[m], t) for r, m in rows]
            cens = [on_grid(r.chi4["lag_time"], r.chi4["censored"], t) for r, _ in rows]
            mean, sem, _ = mean_sem(curves)
            c_mean = mean_sem(cens)[0]
            c_max = float(rows[0][0].chi4["c_max"])
            ok = c_mean <= c_max
            ax.plot(t, np.where(ok, mean, np.nan), "-", color=color, lw=1.2, label=g.label)
            ax.plot(t, np.where(ok, np.nan, mean), ":", color=color, lw=1.0)
            ax.fill_between(t, mean - np.nan_to_num(sem), mean + np.nan_to_num(sem), color=color, alpha=0.2, lw=0)
            t_star = np.array([float(np.asarray(r.chi4["t_star"])[m]) for r, m in rows])
            h_star = np.array([float(np.asarray(r.chi4["chi4_star"])[m]) for r, m in rows])
            ax.plot(t_star, h_star, "o", color=color, ms=3.5, mfc="white")
            data[f"a{k}_group{gi}_v_f"] = g.v_f
            data[f"a{k}_group{gi}_lag_time"] = t
            data[f"a{k}_group{gi}_chi4"] = mean
            data[f"a{k}_group{gi}_chi4_sem"] = sem
            data[f"a{k}_group{gi}_censored"] = c_mean
            data[f"a{k}_group{gi}_t_star"] = t_star
            data[f"a{k}_group{gi}_chi4_star"] = h_star
            lines.append(f"    {g.v_f:8.3g} {a:6.3g} {', '.join(f'{x:.3g}' for x in t_star):>24} "
                         f"{', '.join(f'{x:.3g}' for x in h_star):>24}")
        ax.set_xscale("log")
        ax.set_xlabel(f"t / {TIME_UNIT}")
        ax.set_title(f"a = {a:g}", fontsize=9)
    axes[0].set_ylabel(r"$\chi_4(t)$")
    if groups:
        axes[-1].legend(fontsize=7, frameon=False)
    title = "chi_4 figure. The four-point susceptibility of the self-overlap at probe lengths a."
    desc = ("chi_4(t) = sum over origins of n_o (Q_o(t) - Q(t))^2 / (origins with a followed disk), Q_o the share "
            "of the disks in A at t0 (still followed at t) within a of their t0 position (flow-subtracted), per "
            "probe length a and v_f group: mean over runs, band the standard error over runs; solid where the "
            "censored share c(t) <= c_max, dotted beyond; open circles: each run's peak (t*, chi_4*) among the "
            "lags with c <= c_max. For independent disks chi_4 = Q (1 - Q) <= 1/4; larger values count disks "
            "relaxing together.\n" + "\n".join(lines))
    return save_figure(fig, outdir, "chi4", data, caption(title, desc, groups, notes))
