"""Figure 5: the mean squared displacement <dr^2>(t) of flow-subtracted displacements.

(a) All disks at the fastest and the slowest v_f, with the short- and long-time power-law
    fits (exponents in the legend, fit windows shaded, fit lines dashed) and t_cross marked.
(b), (c) All, "slow" (tau_R^c ~ t_cross) and "fast" (t_cross/3 .. t_cross/2) disks at the
    middle and the slowest v_f, P(tau_R^c) as insets (histogram of /tau_c/values pooled over
    the runs, with t_cross and the slow / fast bands marked); on the slowest, the line r_c^2.

Curves of the runs of one v_f are averaged point by point (bands: standard error over
runs).  The fits of a group are redone on its mean curve over the windows the runs used
(median of their /msd window attributes), with :func:`hopperhet.analysis.fits.fit_power_law`;
for a single run this reproduces its own exponents.  Log-log axes.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..analysis.fits import fit_power_law
from ..analysis.results import AnalysisResult
from .common import (TIME_UNIT, VfGroup, caption, group_by_vf, group_colors, mean_sem, new_figure, on_grid, pick_group,
                     save_figure, scalar_mean_sem)

SUBSETS = (("all", "all disks", "k"), ("fast", "fast", "#d62728"), ("slow", "slow", "#1f77b4"))


def group_msd(group: VfGroup, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lag time, mean MSD of subset ``name``, standard error) over the group's runs."""
    lag = np.asarray(group.results[0].msd_lag_time, dtype=np.float64)
    curves = []
    for res in group.results:
        y = np.asarray(res.msd[name], dtype=np.float64)
        count = np.asarray(res.msd_count[name])
        y = np.where(count > 0, y, np.nan)
        curves.append(on_grid(res.msd_lag_time, y, lag))
    mean, sem, _ = mean_sem(curves)
    return lag, mean, sem


def group_fits(group: VfGroup, lag: np.ndarray, mean: np.ndarray):
    """(short fit, long fit) of the mean curve over the median of the runs' windows."""
    fits = []
    for attr in ("window_short", "window_long"):
        w = np.array([getattr(r, attr) for r in group.results], dtype=np.float64)
        window = (float(np.nanmedian(w[:, 0])), float(np.nanmedian(w[:, 1]))) if np.isfinite(w).any() \
            else (math.nan, math.nan)
        fits.append(fit_power_law(lag, mean, window))
    return fits


def _t_cross(group: VfGroup) -> float:
    return scalar_mean_sem([r.t_cross for r in group.results])[0]


def _bands(group: VfGroup) -> dict[str, tuple[float, float]]:
    s = group.results[0].settings
    return {"slow": tuple(s.get("slow_band", (0.8, 1.2))), "fast": tuple(s.get("fast_band", (1 / 3, 0.5)))}


def _panel_a(ax, groups: list[VfGroup], colours, data: dict, notes: list[str]) -> None:
    for k, (g, colour) in enumerate(zip(groups, colours)):
        lag, mean, sem = group_msd(g, "all")
        short, long_ = group_fits(g, lag, mean)
        txt = []
        for fit, name in ((short, "short"), (long_, "long")):
            if math.isfinite(fit.exponent):
                t = np.geomspace(*fit.window, 20)
                ax.plot(t, fit.prefactor * t ** fit.exponent, color="k", ls="--", lw=1.4, zorder=4)
                ax.axvspan(*fit.window, color=colour, alpha=0.1, lw=0)
                txt.append(f"$t^{{{fit.exponent:.2f}}}$")
            else:
                notes.append(f"(a) {g.text}: no {name}-time fit (too few points in its window)")
        _curve(ax, lag, mean, sem, colour, f"{g.label}: {', '.join(txt) or 'no fit'}")
        tc = _t_cross(g)
        if math.isfinite(tc):
            ax.axvline(tc, color=colour, ls=":", lw=1)
        data.update({f"a{k}_lag": lag, f"a{k}_msd": mean, f"a{k}_sem": sem, f"a{k}_v_f": g.v_f, f"a{k}_t_cross": tc,
                     f"a{k}_exponents": [short.exponent, long_.exponent],
                     f"a{k}_windows": [short.window, long_.window],
                     f"a{k}_prefactors": [short.prefactor, long_.prefactor]})
    ax.legend(fontsize=8, frameon=False, loc="lower right")


def _curve(ax, lag, mean, sem, colour, label) -> None:
    ok = np.isfinite(mean) & (mean > 0)
    if not ok.any():
        return
    ax.plot(lag[ok], mean[ok], color=colour, lw=1.4, label=label)
    band = ok & np.isfinite(sem)
    if band.any():
        ax.fill_between(lag[band], np.clip(mean[band] - sem[band], mean[band] * 1e-3, None), mean[band] + sem[band],
                        color=colour, alpha=0.2, lw=0)


def _panel_subsets(ax, g: VfGroup, tag: str, data: dict, notes: list[str], *, show_rc2: bool) -> None:
    for name, label, colour in SUBSETS:
        lag, mean, sem = group_msd(g, name)
        if not np.isfinite(mean).any():
            notes.append(f"({tag}) {g.text}: no {label} disks (no tau_R^c in the band), so no curve")
        _curve(ax, lag, mean, sem, colour, label)
        data.update({f"{tag}_lag": lag, f"{tag}_{name}": mean, f"{tag}_{name}_sem": sem})
    tc = _t_cross(g)
    if math.isfinite(tc):
        ax.axvline(tc, color="0.4", ls=":", lw=1)
        ax.text(tc, 0.02, r" $t_{cross}$", transform=ax.get_xaxis_transform(), fontsize=7, color="0.3")
    rc = scalar_mean_sem([r.r_c for r in g.results])[0]
    if show_rc2 and math.isfinite(rc):
        ax.axhline(rc ** 2, color="0.3", ls="--", lw=0.9)
        ax.text(0.72, rc ** 2, f"$r_c^2 = {rc ** 2:.3g}$", transform=ax.get_yaxis_transform(), fontsize=7,
                va="bottom", color="0.3")
    data.update({f"{tag}_v_f": g.v_f, f"{tag}_t_cross": tc, f"{tag}_r_c": rc})
    ax.legend(fontsize=8, frameon=False, loc="lower right")
    ax.set_title(f"({tag}) {g.label}", fontsize=9)

    values = np.concatenate([np.asarray(r.tau_c_values, dtype=np.float64) for r in g.results])
    values = values[np.isfinite(values)]
    inset = ax.inset_axes([0.3, 0.6, 0.4, 0.34])
    if values.size:
        density, edges = np.histogram(values, bins=30, density=True)
        inset.stairs(density, edges, color="k", lw=1)
        data.update({f"{tag}_tau_c_density": density, f"{tag}_tau_c_edges": edges})
        if math.isfinite(tc):
            for band, (_, _, colour) in zip(("fast", "slow"), SUBSETS[1:]):
                lo, hi = _bands(g)[band]
                inset.axvspan(lo * tc, hi * tc, color=colour, alpha=0.2, lw=0)
            inset.axvline(tc, color="0.4", ls=":", lw=1)
    else:
        notes.append(f"({tag}) {g.text}: no uncensored tau_R^c, so the P(tau_R^c) inset is empty")
    inset.set_xlabel(r"$\tau_R^c$ / " + TIME_UNIT, fontsize=7, labelpad=1)
    inset.set_ylabel(r"$P(\tau_R^c)$", fontsize=7, labelpad=1)
    inset.tick_params(labelsize=6)


def make_fig5(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """Fig. 5: (a) MSD with power-law fits at the fastest and slowest v_f; (b), (c) all, fast
    and slow disks at the middle and slowest v_f with P(tau_R^c) insets."""
    groups = group_by_vf(results)
    slowest, middle, fastest = (pick_group(groups, w) for w in ("slowest", "middle", "fastest"))
    notes: list[str] = []
    pair = [fastest] if fastest is slowest else [fastest, slowest]
    subsets = [("b", middle, False), ("c", slowest, True)]
    if middle is slowest:  # one v_f: (b) would repeat (c)
        subsets = [("b", slowest, True)]
        notes.append(f"one v_f only ({slowest.text}): panel (a) shows one curve, and (b) its fast and slow disks")
    elif middle is fastest or middle is slowest:
        notes.append(f"only {len(groups)} v_f groups: panel (b) shows {middle.text}, which is also in (a)")
    colours = group_colors(len(groups))
    colour_of = {id(g): c for g, c in zip(groups, colours)}
    fig = new_figure((2.3 * (1 + len(subsets)), 3.0))
    axes = fig.subplots(1, 1 + len(subsets))
    data: dict = {}
    _panel_a(axes[0], pair, [colour_of[id(g)] for g in pair], data, notes)
    axes[0].set_title("(a) all disks, " + " and ".join(g.label for g in pair), fontsize=9)
    for ax, (tag, group, show_rc2) in zip(axes[1:], subsets):
        _panel_subsets(ax, group, tag, data, notes, show_rc2=show_rc2)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(r"$t$ / " + TIME_UNIT)
    axes[0].set_ylabel(r"$\langle \Delta r^2 \rangle$ / $d_s^2$")
    bands = _bands(slowest)
    panels = "-".join(f"({tag})" for tag, _, _ in subsets)
    which = " and ".join(f"({tag}) {group.text}" for tag, group, _ in subsets)
    title = "Figure 5. Mean squared displacement <dr^2> for varying v_f."
    desc = (f"(a) Mean squared displacement of the flow-subtracted displacements (average over the disks in A at "
            f"t0, then over t0; mean over runs, bands: standard error over runs) for "
            f"{' and '.join(g.text for g in pair)}, with power-law fits <dr^2> ~ t^alpha over the shaded windows "
            f"(dashed lines; exponents in the legend) and t_cross = L_y / v_f (dotted). {panels} \"Slow\" disks "
            f"({bands['slow'][0]:.3g} t_cross <= tau_R^c <= {bands['slow'][1]:.3g} t_cross) and \"fast\" disks "
            f"({bands['fast'][0]:.3g} - {bands['fast'][1]:.3g} t_cross) compared with all disks for {which}; "
            "insets: P(tau_R^c) with t_cross (dotted) and the fast (red) and slow (blue) bands; the dashed line in "
            f"({subsets[-1][0]}) is r_c^2. Log-log axes.")
    return save_figure(fig, outdir, "fig5", data, caption(title, desc, groups, notes))
