"""Figure 3: relaxation-time distributions P(tau_R(r, l) - tau_bar) at the middle v_f (paper 1.13).

(a) r = r_c (nearest grid value) and l = 1, 2, 5, 10; (b) l = 1 and r = 0.1, 0.4, 0.7, 1.0
(nearest grid values), from /hist/density and /hist/edges.  Each run's histogram has its
own bins (they span that run's l = 1 range), so the runs of the group are re-binned onto
common bins (:func:`rebin_density`: exact for densities constant within each bin) before
their mean and standard error are taken.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..analysis.results import AnalysisResult
from .common import TIME_UNIT, caption, group_by_vf, mean_sem, nearest_index, new_figure, pick_group, save_figure

L_TARGETS = (1.0, 2.0, 5.0, 10.0)
R_TARGETS = (0.1, 0.4, 0.7, 1.0)


def rebin_density(edges: np.ndarray, density: np.ndarray, new_edges: np.ndarray) -> np.ndarray:
    """A density histogram on ``edges`` (last axis) re-binned onto ``new_edges``.

    The cumulative distribution is piecewise linear between the old edges; it is
    interpolated at the new edges and differenced.  Mass outside the new range is lost; a
    histogram that is NaN (empty) stays NaN.
    """
    edges = np.asarray(edges, dtype=np.float64)
    new_edges = np.asarray(new_edges, dtype=np.float64)
    density = np.asarray(density, dtype=np.float64)
    empty = ~np.isfinite(density).all(axis=-1)
    mass = np.nan_to_num(density) * np.diff(edges)
    cdf = np.concatenate([np.zeros(mass.shape[:-1] + (1,)), np.cumsum(mass, axis=-1)], axis=-1)
    flat = cdf.reshape(-1, cdf.shape[-1])
    new_cdf = np.stack([np.interp(new_edges, edges, row) for row in flat]).reshape(cdf.shape[:-1] + (-1,))
    out = np.diff(new_cdf, axis=-1) / np.diff(new_edges)
    out[empty] = np.nan
    return out


def _common_edges(results: Sequence[AnalysisResult]) -> np.ndarray:
    lo = min(float(r.hist_edges[0]) for r in results)
    hi = max(float(r.hist_edges[-1]) for r in results)
    n = len(results[0].hist_edges) - 1
    if len(results) == 1:
        return np.asarray(results[0].hist_edges, dtype=np.float64)
    return np.linspace(lo, hi, n + 1)


def _picked(values: np.ndarray, targets: Sequence[float], what: str, notes: list[str]) -> list[int]:
    """Indices of the grid values nearest ``targets``, once each, with a note for misses."""
    out = []
    for t in targets:
        k = nearest_index(values, t)
        if abs(values[k] - t) > 1e-6:
            notes.append(f"{what} = {t:g} is not on the grid: the nearest value {values[k]:.3g} is drawn")
        if k not in out:
            out.append(k)
    return out


def make_fig3(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """Fig. 3: P(tau_R(r, l) - tau_bar) at the middle v_f, (a) r = r_c for l = 1, 2, 5, 10,
    (b) l = 1 for r = 0.1, 0.4, 0.7, 1.0."""
    groups = group_by_vf(results)
    group = pick_group(groups, "middle")
    notes: list[str] = []
    if len(groups) > 1:
        notes.append(f"of the {len(groups)} v_f groups given, the middle one ({group.text}) is drawn")
    runs = group.results
    ref = runs[0]
    r_grid, l_grid = np.asarray(ref.r), np.asarray(ref.l)
    rc_values = [r.r_c_grid for r in runs if math.isfinite(r.r_c_grid)]
    if rc_values:
        i_rc = nearest_index(r_grid, float(np.mean(rc_values)))
    else:
        i_rc = nearest_index(r_grid, 0.4)
        notes.append(f"r_c is unknown (no peak of xi(r)); panel (a) shows r = {r_grid[i_rc]:.3g}")
    l_idx = _picked(l_grid, L_TARGETS, "l", notes)
    r_idx = _picked(r_grid, R_TARGETS, "r", notes)
    i_l1 = nearest_index(l_grid, 1.0)
    edges = _common_edges(runs)
    centres = 0.5 * (edges[1:] + edges[:-1])

    def curve(i_r: int, i_l: int):
        rebinned = []
        for res in runs:
            ir = nearest_index(res.r, r_grid[i_r])
            il = nearest_index(res.l, l_grid[i_l])
            rebinned.append(rebin_density(res.hist_edges, res.hist_density[ir, il], edges))
        return mean_sem(rebinned)[:2]

    panel_a = [curve(i_rc, il) for il in l_idx]
    panel_b = [curve(ir, i_l1) for ir in r_idx]
    if group.n_runs == 1:
        notes.append("one run at this v_f: no error bands")

    fig = new_figure((7.0, 3.2))
    ax_a, ax_b = fig.subplots(1, 2, sharey=True)
    from matplotlib import colormaps

    for ax, curves, labels, cmap in (
            (ax_a, panel_a, [f"$l = {l_grid[i]:g}$" for i in l_idx], colormaps["plasma"]),
            (ax_b, panel_b, [f"$r = {r_grid[i]:.2f}$" for i in r_idx], colormaps["viridis"])):
        positive = []
        for k, ((mean, sem), label) in enumerate(zip(curves, labels)):
            colour = cmap(0.1 + 0.75 * k / max(1, len(curves) - 1))
            with np.errstate(invalid="ignore"):
                shown = np.where(mean > 0, mean, np.nan)
            ax.plot(centres, shown, color=colour, lw=1.3, label=label, drawstyle="steps-mid")
            band = np.isfinite(shown) & np.isfinite(sem)
            if band.any():
                lower = np.where(band, np.maximum(mean - sem, 0.1 * mean), np.nan)
                ax.fill_between(centres, lower, np.where(band, mean + sem, np.nan), color=colour, alpha=0.25,
                                lw=0, step="mid")
            positive.append(shown[np.isfinite(shown)])
        ax.axvline(0.0, color="0.5", lw=0.6, ls=":")
        ax.set_yscale("log")
        low = np.concatenate(positive) if positive else np.zeros(0)
        if low.size:
            ax.set_ylim(0.5 * low.min(), 2.0 * low.max())
        ax.set_xlabel(r"$\tau_R(r, l) - \overline{\tau_R}$ / " + TIME_UNIT)
        ax.legend(fontsize=8, frameon=False)
    ax_a.set_ylabel(r"$P(\tau_R(r, l) - \overline{\tau_R})$")
    ax_a.set_title(f"(a) $r = {r_grid[i_rc]:.2f}$ ($\\approx r_c$), {group.label}", fontsize=9)
    ax_b.set_title(f"(b) $l = {l_grid[i_l1]:g}$, {group.label}", fontsize=9)

    data = dict(edges=edges, centres=centres, v_f=group.v_f,
                a_r=r_grid[i_rc], a_l=l_grid[l_idx], a_density=np.array([c[0] for c in panel_a]),
                a_sem=np.array([c[1] for c in panel_a]),
                b_l=l_grid[i_l1], b_r=r_grid[r_idx], b_density=np.array([c[0] for c in panel_b]),
                b_sem=np.array([c[1] for c in panel_b]))
    title = f"Figure 3. Relaxation time distributions P(tau_R(r, l)) for {group.text}."
    desc = (f"Relaxation time distributions P(tau_R(r, l) - tau_bar) for (a) r = {r_grid[i_rc]:.3g} (the grid value "
            f"nearest r_c at this flow velocity) and l = {', '.join(f'{l_grid[i]:g}' for i in l_idx)}, and (b) l = "
            f"{l_grid[i_l1]:g} (single disk) for r = {', '.join(f'{r_grid[i]:.3g}' for i in r_idx)}. The mean "
            "relaxation time tau_bar(r; t0) of each time origin has been subtracted; histograms are pooled over "
            "origins and disks, normalised as densities, re-binned onto common bins and averaged over the runs "
            "(bands: standard error over runs). Log vertical axis.")
    return save_figure(fig, outdir, "fig3", data, caption(title, desc, [group], notes))
