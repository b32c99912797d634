"""The scaling figure: <tau_R^c> v_f against v_f (paper: roughly constant, <tau_R^c> ~ 1/v_f).

One point per v_f group: the mean over its runs of the summary's ``tau_c_mean_times_vf``
(error bars: standard error over runs; horizontal: of v_f), every run as a small grey
point, and the mean over the groups as a dashed line for reference.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..analysis.results import AnalysisResult
from .common import SPEED_UNIT, caption, group_by_vf, new_figure, save_figure, scalar_mean_sem


def make_scaling(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """<tau_R^c> v_f against v_f, per v_f group with the runs behind it."""
    groups = group_by_vf(results)
    notes: list[str] = []
    rows = []
    for g in groups:
        y, y_err = scalar_mean_sem([r.tau_c_mean_times_vf for r in g.results])
        tau, tau_err = scalar_mean_sem([r.tau_c_mean for r in g.results])
        rows.append((g.v_f, g.v_f_err, y, y_err, tau, tau_err, g.n_runs))
    table = np.array(rows, dtype=np.float64).reshape(-1, 7)
    run_vf = np.array([r.v_f_mean for g in groups for r in g.results], dtype=np.float64)
    run_y = np.array([r.tau_c_mean_times_vf for g in groups for r in g.results], dtype=np.float64)
    ok = np.isfinite(table[:, 0]) & np.isfinite(table[:, 2])

    fig = new_figure((5.2, 4.0))
    ax = fig.add_subplot()
    ax.plot(run_vf, run_y, "o", color="0.6", ms=3, label="runs")
    ax.errorbar(table[ok, 0], table[ok, 2], xerr=np.nan_to_num(table[ok, 1]), yerr=np.nan_to_num(table[ok, 3]),
                fmt="s", color="k", ms=6, capsize=3, label="mean over seeds")
    level = float(np.mean(table[ok, 2])) if ok.any() else math.nan
    if ok.sum() >= 2:
        ax.axhline(level, color="0.3", ls="--", lw=0.8, label=f"mean {level:.3g}")
    else:
        notes.append(f"only {int(ok.sum())} v_f with a finite <tau_R^c> v_f: whether it is constant in v_f cannot "
                     "be read from this figure")
    if ok.any():
        top = np.nanmax(table[ok, 2] + np.nan_to_num(table[ok, 3]))
        ax.set_ylim(0, 1.3 * max(top, np.nanmax(run_y[np.isfinite(run_y)], initial=0.0)))
    ax.set_xlabel(r"$v_f$ / " + SPEED_UNIT)
    ax.set_ylabel(r"$\langle \tau_R^c \rangle\, v_f$ / $d_s$")
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(r"$\langle \tau_R^c \rangle v_f$ against $v_f$", fontsize=9)
    data = dict(v_f=table[:, 0], v_f_err=table[:, 1], tau_c_mean_times_vf=table[:, 2],
                tau_c_mean_times_vf_err=table[:, 3], tau_c_mean=table[:, 4], tau_c_mean_err=table[:, 5],
                n_runs=table[:, 6].astype(int), run_v_f=run_vf, run_tau_c_mean_times_vf=run_y, level=level)
    lines = [f"    {'v_f':>8} {'<tau_R^c>':>16} {'<tau_R^c> v_f':>16}  runs"]
    for v, _, y, ye, t, te, n in rows:
        lines.append(f"    {v:8.3g} {t:8.3g} +- {te:<5.2g} {y:8.3g} +- {ye:<5.2g} {int(n):4d}")
    title = "Scaling figure. <tau_R^c> v_f against v_f."
    desc = ("The mean critical relaxation time <tau_R^c> (tau_R at r_c, over the uncensored disks and origins of a "
            "run) times the run's mean flow velocity v_f, against v_f. Squares: mean over the runs of one v_f "
            "(error bars: standard error over runs); grey dots: single runs; dashed: the mean over v_f. The paper "
            "reports <tau_R^c> ~ 1/v_f, i.e. a constant here.\n" + "\n".join(lines))
    return save_figure(fig, outdir, "scaling", data, caption(title, desc, groups, notes))
