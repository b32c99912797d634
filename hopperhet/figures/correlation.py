"""Figure 4: the decay length xi(r) = int_1^L m2(r, l) dl for each v_f with its permutation null,
the excess over it with r_c, and the censored fraction; inset r_c against v_f.

Per v_f group, xi(r) is the mean over its runs; error bars are the standard error over the
runs when there are two or more, else the run's block-jackknife error (/coarse/xi_err).
The inset's r_c per group comes from :func:`hopperhet.analysis.combine_runs`
(inverse-variance weighted when every run has a jackknife error, else the plain mean with
the standard error of the scatter); horizontal error bars are the spread of v_f over seeds.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..analysis.results import AnalysisResult
from ..analysis.uncertainty import combine_runs
from .common import SPEED_UNIT, caption, group_by_vf, group_colors, mean_sem, new_figure, on_grid, save_figure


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


def _curve(group, attr: str, err_attr: str | None) -> tuple[np.ndarray, np.ndarray]:
    """(mean, error) of a per-r result array over a v_f group, on its first run's r grid."""
    r = np.asarray(group.results[0].r, dtype=np.float64)
    curves = [on_grid(res.r, getattr(res, attr), r) for res in group.results]
    mean, sem, _ = mean_sem(curves)
    if group.n_runs >= 2 or err_attr is None:
        return mean, sem
    return mean, on_grid(group.results[0].r, getattr(group.results[0], err_attr), r)


def _has_null(res: AnalysisResult) -> bool:
    return np.asarray(res.xi_null).size == np.asarray(res.r).size


def make_fig4(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """Fig. 4: (a) xi(r) and its permutation null (dashed) for every v_f; (b) the excess
    xi - xi_null with r_c marked (filled: valid, open: a bound) and the inset r_c(v_f) of the
    valid peaks; (c) the censored fraction c(r) with c_max."""
    groups = group_by_vf(results)
    notes: list[str] = []
    colours = group_colors(len(groups))
    fig = new_figure((7.0, 5.2))
    grid = fig.add_gridspec(2, 2, height_ratios=(3.0, 1.2), hspace=0.08, wspace=0.28)
    ax = fig.add_subplot(grid[0, 0])
    ax_ex = fig.add_subplot(grid[0, 1], sharex=ax)
    ax_c = fig.add_subplot(grid[1, :])
    data: dict = {}
    rows = []
    kinds = set()
    c_max = 0.5
    for k, (g, colour) in enumerate(zip(groups, colours)):
        r, xi, err, kind = xi_curve(g)
        kinds.add(kind)
        n_txt = f" ({g.n_runs} runs)" if g.n_runs > 1 else ""
        ax.errorbar(r, xi, yerr=np.where(np.isfinite(err), err, 0.0), color=colour, marker="o", ms=3, lw=1.2,
                    capsize=2, label=f"{g.label}{n_txt}")
        if not np.isfinite(err).any():
            notes.append(f"{g.text}: no error estimate (one run without jackknife errors)")
        data[f"g{k}_r"], data[f"g{k}_xi"], data[f"g{k}_xi_err"] = r, xi, err
        c, _ = _curve(g, "censored_fraction", None)
        data[f"g{k}_censored_fraction"] = c
        ax_c.plot(r, c, color=colour, marker="o", ms=2.5, lw=1.0)
        c_max = float(g.results[0].settings.get("c_max", c_max))
        valid = c <= c_max
        if all(_has_null(res) for res in g.results):
            null, _ = _curve(g, "xi_null", None)
            excess, excess_err = _curve(g, "xi_excess", "xi_excess_err")
            ax.plot(r, null, color=colour, ls="--", lw=1.0)
            ax_ex.errorbar(r[valid], excess[valid], yerr=np.nan_to_num(excess_err[valid]), color=colour, marker="o",
                           ms=3, lw=1.2, capsize=2)
            ax_ex.plot(r[~valid], excess[~valid], color=colour, ls=":", lw=1.0)
            data[f"g{k}_xi_null"], data[f"g{k}_xi_excess"], data[f"g{k}_xi_excess_err"] = null, excess, excess_err
        else:
            notes.append(f"{g.text}: results without the permutation null (made before it existed)")
        runs_valid = [bool(res.r_c_valid) for res in g.results]
        good = [res for res in g.results if res.r_c_valid]
        comb = combine_runs(good) if good else None
        for res in g.results:
            if math.isfinite(res.r_c) and math.isfinite(res.xi_excess_star):
                ax_ex.plot([res.r_c], [res.xi_excess_star], marker="*", ms=11, color=colour,
                           mfc=colour if res.r_c_valid else "none", mew=1.2)
            if not res.r_c_valid:
                notes.append(f"{g.text}: r_c not measured in {Path(res.input_path).name or 'a run'}: {res.r_c_reason}")
        rows.append((g.v_f, g.v_f_err, comb.r_c if comb else math.nan, comb.r_c_err if comb else math.nan,
                     comb.xi_star if comb else math.nan, comb.xi_star_err if comb else math.nan, g.n_runs,
                     sum(runs_valid)))
    ax.set_ylabel(r"$\xi(r) = \int_1^L m_2(r, l)\,dl$ / $d_s$")
    ax_ex.set_ylabel(r"$\xi(r) - \xi_{null}(r)$ / $d_s$")
    ax_c.set_xlabel(r"$r$ / $d_s$")
    ax_c.set_ylabel(r"censored $c(r)$")
    ax_c.axhline(c_max, color="0.4", lw=0.8, ls="--")
    ax_c.text(0.005, c_max, f" $c_{{max}}$ = {c_max:g}", transform=ax_c.get_yaxis_transform(), va="bottom",
              fontsize=7, color="0.3")
    ax_c.set_ylim(0.0, 1.0)
    ax_ex.axhline(0.0, color="0.6", lw=0.8)
    for a in (ax, ax_ex):
        a.tick_params(labelbottom=False)
    ax.plot([], [], color="0.3", ls="--", lw=1.0, label=r"null $\xi_{null}$")
    ax.set_title("(a)", loc="left", fontsize=9)
    ax_ex.set_title("(b)", loc="left", fontsize=9)
    ax_c.text(1.005, 0.5, "(c)", transform=ax_c.transAxes, va="center", fontsize=9)
    every_r = np.concatenate([data[f"g{k}_r"] for k in range(len(groups))]) if groups else np.zeros(0)
    every_xi = np.concatenate([data[f"g{k}_xi"] for k in range(len(groups))]) if groups else np.zeros(0)
    _, legend_corner = place_inset_and_legend(ax, every_r, every_xi)
    ax.legend(fontsize=8, frameon=False, loc=legend_corner)
    table = np.array(rows, dtype=np.float64).reshape(-1, 8)
    data.update(v_f=table[:, 0], v_f_err=table[:, 1], r_c=table[:, 2], r_c_err=table[:, 3], xi_star=table[:, 4],
                xi_star_err=table[:, 5], n_runs=table[:, 6].astype(int), n_valid=table[:, 7].astype(int))

    every_ex = np.concatenate([data.get(f"g{k}_xi_excess", np.zeros(0)) for k in range(len(groups))]) \
        if groups else np.zeros(0)
    ex_r = np.concatenate([data[f"g{k}_r"] for k in range(len(groups)) if f"g{k}_xi_excess" in data]) \
        if groups else np.zeros(0)
    inset_box, _ = place_inset_and_legend(ax_ex, ex_r, every_ex)
    inset = ax_ex.inset_axes(list(inset_box))
    finite = np.isfinite(table[:, 0]) & np.isfinite(table[:, 2])
    inset.errorbar(table[finite, 0], table[finite, 2], xerr=np.nan_to_num(table[finite, 1]),
                   yerr=np.nan_to_num(table[finite, 3]), marker="s", ms=4, color="k", lw=1, capsize=2)
    inset.set_xlabel(r"$v_f$ / " + SPEED_UNIT, fontsize=8, labelpad=1)
    inset.set_ylabel(r"$r_c$ / $d_s$", fontsize=8, labelpad=1)
    inset.tick_params(labelsize=7)
    if finite.sum() < 2:
        notes.append(f"only {int(finite.sum())} v_f with a valid r_c: the inset shows "
                     f"{'a single point' if finite.sum() == 1 else 'nothing'}, so no trend of r_c with v_f "
                     "can be read from it")
        inset.text(0.5, 0.12, "one $v_f$ only" if finite.sum() == 1 else "no valid $r_c$", transform=inset.transAxes,
                   ha="center", fontsize=7, color="0.3")
        if not finite.any():  # empty axes would only show matplotlib's default limits
            inset.set_xticks([])
            inset.set_yticks([])
            inset.text(0.5, 0.55, r"$r_c(v_f)$", transform=inset.transAxes, ha="center", fontsize=8, color="0.3")
    if len(groups) == 1 and groups[0].n_runs == 1:
        notes.append("a single run: the error bars are its block-jackknife errors")

    lines = [f"    {'v_f':>8} {'r_c':>14} {'xi*':>14}  runs (valid r_c)"]
    for v, ve, rc, rce, xs, xse, n, nv in rows:
        lines.append(f"    {v:8.3g} {rc:7.3g} +- {rce:<5.2g} {xs:7.3g} +- {xse:<5.2g} {n:4d} ({nv:d})")
    title = "Figure 4. xi(r) for varying v_f, against its permutation null."
    desc = ("(a) Decay length scale xi(r) = int_1^L m2(r, l) dl as a function of r for each flow velocity (markers: "
            "the r grid), and dashed the permutation null xi_null(r): the exact mean of xi when tau_R is shuffled "
            "among the uncensored disks of each time origin (positions and censoring kept), i.e. what censoring "
            "and the box sizes alone give. (b) The excess xi - xi_null where c(r) <= c_max (dotted beyond), with "
            "r_c (stars; filled: r_c_valid, the peak inside the valid r and above twice its combined error; open: "
            "a bound). Inset: r_c of the valid peaks against v_f (combine_runs over the runs with a valid r_c). "
            "(c) The censored fraction c(r) and c_max. Error bars: "
            f"{' / '.join(sorted(kinds))} (standard error over seeds where a v_f has two or more runs, else the "
            "run's block-jackknife error).\n  Peak per v_f (valid runs only):\n" + "\n".join(lines))
    return save_figure(fig, outdir, "fig4", data, caption(title, desc, groups, notes))
