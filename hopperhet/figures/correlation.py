"""Figure 4: the decay length xi(r) = int_1^L m2(r, l) dl for each v_f; inset r_c against v_f.

Per v_f group, xi(r) is the mean over its runs; error bars are the standard error over the
runs when there are two or more, else the run's block-jackknife error (/coarse/xi_err).
The inset's r_c per group comes from :func:`hopperhet.analysis.combine_runs`
(inverse-variance weighted when every run has a jackknife error, else the plain mean with
the standard error of the scatter); horizontal error bars are the spread of v_f over seeds.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..analysis.results import AnalysisResult
from ..analysis.uncertainty import combine_runs
from .common import caption, group_by_vf, group_colors, mean_sem, new_figure, on_grid, save_figure


def xi_curve(group) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """(r, mean xi, error, error kind) of a v_f group on its first run's r grid."""
    r = np.asarray(group.results[0].r, dtype=np.float64)
    curves = [on_grid(res.r, res.xi, r) for res in group.results]
    mean, sem, _ = mean_sem(curves)
    if group.n_runs >= 2:
        return r, mean, sem, "standard error over seeds"
    return r, mean, on_grid(group.results[0].r, group.results[0].xi_err, r), "block jackknife"


#: Where fig. 4's inset may go and the corners the legend may take (axes fraction: x0, y0,
#: width, height), in order of preference.
_INSET_SPOTS = (("upper right", (0.64, 0.6, 0.33, 0.36)), ("upper left", (0.1, 0.6, 0.33, 0.36)),
                ("lower right", (0.64, 0.1, 0.33, 0.36)))
_LEGEND_SPOTS = {"upper right": (0.6, 0.7, 0.4, 0.3), "upper left": (0.0, 0.7, 0.4, 0.3),
                 "lower right": (0.6, 0.0, 0.4, 0.3), "lower left": (0.0, 0.0, 0.4, 0.3)}


def _points_in(ax, x: np.ndarray, y: np.ndarray, box) -> int:
    """How many of the data points (x, y) fall inside ``box`` (axes fraction x0, y0, w, h)."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    fx, fy = (x - x0) / (x1 - x0), (y - y0) / (y1 - y0)
    bx, by, bw, bh = box
    return int(np.sum((fx >= bx) & (fx <= bx + bw) & (fy >= by) & (fy <= by + bh)))


def place_inset_and_legend(ax, x: np.ndarray, y: np.ndarray) -> tuple[tuple, str]:
    """The inset box and the legend corner that hide the fewest data points (ties: the order of
    :data:`_INSET_SPOTS`, the paper's layout first)."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    ax.autoscale_view()
    corner, box = min(_INSET_SPOTS, key=lambda s: _points_in(ax, x, y, s[1]))
    legend = min((c for c in _LEGEND_SPOTS if c != corner), key=lambda c: _points_in(ax, x, y, _LEGEND_SPOTS[c]))
    return box, legend


def make_fig4(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """Fig. 4: xi(r) for every v_f with error bars; inset r_c(v_f)."""
    groups = group_by_vf(results)
    notes: list[str] = []
    colours = group_colors(len(groups))
    fig = new_figure((6.4, 4.6))
    ax = fig.add_subplot()
    data: dict = {}
    rows = []
    kinds = set()
    for k, (g, colour) in enumerate(zip(groups, colours)):
        r, xi, err, kind = xi_curve(g)
        kinds.add(kind)
        comb = combine_runs(g.results)
        n_txt = f" ({g.n_runs} runs)" if g.n_runs > 1 else ""
        ax.errorbar(r, xi, yerr=np.where(np.isfinite(err), err, 0.0), color=colour, marker="o", ms=3, lw=1.2,
                    capsize=2, label=f"{g.label}{n_txt}")
        if not np.isfinite(err).any():
            notes.append(f"{g.text}: no error estimate (one run without jackknife errors)")
        data[f"g{k}_r"], data[f"g{k}_xi"], data[f"g{k}_xi_err"] = r, xi, err
        rows.append((g.v_f, g.v_f_err, comb.r_c, comb.r_c_err, comb.xi_star, comb.xi_star_err, g.n_runs))
    ax.set_xlabel(r"$r$ / $d_s$")
    ax.set_ylabel(r"$\xi(r) = \int_1^L m_2(r, l)\,dl$ / $d_s$")
    every_r = np.concatenate([data[f"g{k}_r"] for k in range(len(groups))]) if groups else np.zeros(0)
    every_xi = np.concatenate([data[f"g{k}_xi"] for k in range(len(groups))]) if groups else np.zeros(0)
    inset_box, legend_corner = place_inset_and_legend(ax, every_r, every_xi)
    ax.legend(fontsize=8, frameon=False, loc=legend_corner)
    table = np.array(rows, dtype=np.float64).reshape(-1, 7)
    data.update(v_f=table[:, 0], v_f_err=table[:, 1], r_c=table[:, 2], r_c_err=table[:, 3], xi_star=table[:, 4],
                xi_star_err=table[:, 5], n_runs=table[:, 6].astype(int))

    inset = ax.inset_axes(list(inset_box))
    finite = np.isfinite(table[:, 0]) & np.isfinite(table[:, 2])
    inset.errorbar(table[finite, 0], table[finite, 2], xerr=np.nan_to_num(table[finite, 1]),
                   yerr=np.nan_to_num(table[finite, 3]), marker="s", ms=4, color="k", lw=1, capsize=2)
    inset.set_xlabel(r"$v_f$", fontsize=8, labelpad=1)
    inset.set_ylabel(r"$r_c$", fontsize=8, labelpad=1)
    inset.tick_params(labelsize=7)
    if finite.sum() < 2:
        notes.append(f"only {int(finite.sum())} v_f with a known r_c: the inset shows "
                     f"{'a single point' if finite.sum() == 1 else 'nothing'}, so no trend of r_c with v_f "
                     "can be read from it")
        inset.text(0.5, 0.12, "one $v_f$ only" if finite.sum() == 1 else "no $r_c$", transform=inset.transAxes,
                   ha="center", fontsize=7, color="0.3")
    if len(groups) == 1 and groups[0].n_runs == 1:
        notes.append("a single run: the xi(r) error bars are its block-jackknife errors")

    lines = [f"    {'v_f':>8} {'r_c':>14} {'xi*':>14}  runs"]
    for v, ve, rc, rce, xs, xse, n in rows:
        lines.append(f"    {v:8.3g} {rc:7.3g} +- {rce:<5.2g} {xs:7.3g} +- {xse:<5.2g} {n:4d}")
    title = "Figure 4. xi(r) for varying v_f."
    desc = ("Decay length scale xi(r) = int_1^L m2(r, l) dl as a function of r for each flow velocity (markers: "
            "the r grid). Error bars: "
            f"{' / '.join(sorted(kinds))} (standard error over seeds where a v_f has two or more runs, else the "
            "run's block-jackknife error). Inset: the peak location r_c against v_f (vertical errors from "
            "combine_runs: inverse-variance weighted jackknife errors, or the standard error of the scatter; "
            "horizontal: standard error of v_f over seeds).\n  Peak per v_f:\n" + "\n".join(lines))
    return save_figure(fig, outdir, "fig4", data, caption(title, desc, groups, notes))
