"""Figures 1 and 2: spatial maps of the relaxation time tau_R^i(r) and tau_R^i(r, l).

Both use one snapshot (the results' /maps: the disks in A at the middle time origin t0, at
their t0 positions and diameters) of one run at the slowest v_f (paper: 0.45).  Maps of
different seeds cannot be averaged, so the first run of that group given is drawn.

* Fig. 1 (``fig1``): tau_R^i(r) for r = 0.1, r_c, 1.0 (nearest grid values; r_c is the
  results' grid argmax ``r_c_grid``).  Paper colour scale: white where tau_R^i > the mean
  over the drawn disks, dark otherwise.  ``fig1_colour`` is the continuous variant
  (log10 tau_R^i, one colour bar per panel).
* Fig. 2 (``fig2``): the coarse-grained tau_R^i(r, l) (/maps/tau_cg) for the same r (rows)
  and l = 1, 2, 5, 10 (columns, the results' /maps/l), same colour scale as Fig. 1 with the
  mean of the single-disk values (l = 1) as the threshold.

Disks whose tau_R is censored at that r (they left A, or the record ended, before moving
r) are drawn grey.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import numpy as np

from ..analysis.results import AnalysisResult
from .common import TIME_UNIT, VfGroup, caption, group_by_vf, nearest_index, new_figure, pick_group, save_figure

LIGHT, DARK, CENSORED = "#ffffff", "#262626", "#a0a0a0"
#: r values of the maps (None: r_c).
MAP_R = (0.1, None, 1.0)
#: r drawn in the r_c slot when r_c is unknown.
FALLBACK_R_C = 0.4


def map_columns(result: AnalysisResult) -> tuple[list[int], list[str], list[str]]:
    """(indices into result.r, panel labels, notes) for r = 0.1, r_c, 1.0 (nearest grid values)."""
    idx, labels, notes = [], [], []
    for target in MAP_R:
        if target is None:
            if math.isfinite(result.r_c_grid):
                k = nearest_index(result.r, result.r_c_grid)
                labels.append(f"$r = r_c = {result.r[k]:.2f}$")
            else:
                k = nearest_index(result.r, FALLBACK_R_C)
                labels.append(f"$r = {result.r[k]:.2f}$ ($r_c$ unknown)")
                notes.append(f"r_c is unknown for this run (no peak of xi(r)); the middle column shows "
                             f"r = {result.r[k]:.3g} instead")
        else:
            k = nearest_index(result.r, target)
            labels.append(f"$r = {result.r[k]:.2f}$")
            if abs(result.r[k] - target) > 1e-6:
                notes.append(f"r = {target:g} is not on the r grid; the nearest value {result.r[k]:.3g} is drawn")
        idx.append(k)
    return idx, labels, notes


def disk_classes(tau: np.ndarray, threshold: float) -> np.ndarray:
    """1 where tau > threshold (light), 0 where not (dark), -1 where tau is NaN (censored)."""
    out = np.where(tau > threshold, 1, 0).astype(np.int8)
    out[~np.isfinite(tau)] = -1
    return out


def log_norm(values: np.ndarray):
    """A LogNorm over the positive finite ``values``, widened to a factor 10 when they span less."""
    from matplotlib.colors import LogNorm

    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v) & (v > 0)]
    if not v.size:
        return LogNorm(1.0, 10.0)
    lo, hi = float(v.min()), float(v.max())
    if hi < 10 * lo:
        mid = math.sqrt(lo * hi)
        lo, hi = min(lo, mid / math.sqrt(10)), max(hi, mid * math.sqrt(10))
    return LogNorm(lo, hi)


def draw_disks(ax, positions: np.ndarray, diameter: np.ndarray, facecolors, region) -> None:
    """Disks as circles of their diameter in data units at ``positions``; A's outline dashed."""
    from matplotlib.collections import EllipseCollection
    from matplotlib.patches import Rectangle

    d = np.where(np.isfinite(diameter), diameter, 1.0) if len(diameter) else np.zeros(0)
    if len(positions):
        ax.add_collection(EllipseCollection(d, d, np.zeros(len(d)), units="xy", offsets=positions,
                                            offset_transform=ax.transData, facecolors=facecolors,
                                            edgecolors="k", linewidths=0.3))
    x0, x1, y0, y1 = region
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls="--", lw=0.6, ec="0.4"))
    pad = 0.8
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)


def _map_run(results: Sequence[AnalysisResult]) -> tuple[VfGroup, AnalysisResult, list[str], list[VfGroup]]:
    groups = group_by_vf(results)
    group = pick_group(groups, "slowest")
    notes = []
    if len(groups) > 1:
        notes.append(f"of the {len(groups)} v_f groups given, the slowest ({group.text}) is drawn")
    if group.n_runs > 1:
        notes.append(f"maps of different seeds cannot be averaged: run 1 of the {group.n_runs} at {group.text} "
                     "is drawn")
    res = group.results[0]
    if len(res.map_positions) == 0:
        notes.append("the map snapshot holds no disk in A: the panels are empty")
    return group, res, notes, groups


def _time_of_map(res: AnalysisResult) -> str:
    t = np.asarray(res.flow_time)
    return f"t0 = {t[res.map_frame]:.4g}" if 0 <= res.map_frame < t.size else f"frame {res.map_frame}"


def _where_tex(group: VfGroup, res: AnalysisResult) -> str:
    t = np.asarray(res.flow_time)
    when = f"$t_0 = {t[res.map_frame]:.4g}$" if 0 <= res.map_frame < t.size else f"frame {res.map_frame}"
    return f"at {group.label}, {when}"


def make_fig1(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """Fig. 1: binary (``fig1``) and continuous (``fig1_colour``) maps of tau_R^i(r)."""
    from matplotlib import colormaps

    group, res, notes, groups = _map_run(results)
    cols, labels, col_notes = map_columns(res)
    notes += col_notes
    pos, diam = res.map_positions, res.map_diameter
    tau = res.map_tau[:, cols] if len(pos) else np.zeros((0, len(cols)))
    with np.errstate(invalid="ignore"):
        thresholds = np.array([np.nanmean(tau[:, k]) if np.isfinite(tau[:, k]).any() else np.nan
                               for k in range(len(cols))])
    classes = np.stack([disk_classes(tau[:, k], thresholds[k]) for k in range(len(cols))], axis=1) \
        if len(pos) else np.zeros((0, len(cols)), np.int8)
    for k, c in enumerate(cols):
        frac = float(np.mean(classes[:, k] == -1)) if len(pos) else 0.0
        if frac > 0:
            notes.append(f"r = {res.r[c]:.3g}: {frac:.0%} of the disks are censored (grey)")
    palette = {1: LIGHT, 0: DARK, -1: CENSORED}
    where = f"at {group.text}, {_time_of_map(res)}"

    fig = new_figure((2.3 * len(cols), 3.6))
    axes = fig.subplots(1, len(cols), sharey=True)
    for k, ax in enumerate(np.atleast_1d(axes)):
        draw_disks(ax, pos, diam, [palette[int(v)] for v in classes[:, k]], res.region)
        ax.set_title(f"({'abc'[k]}) {labels[k]}", fontsize=9)
        ax.set_xlabel("$x$ / $d_s$", fontsize=8)
    np.atleast_1d(axes)[0].set_ylabel("$y$ / $d_s$", fontsize=8)
    fig.suptitle(rf"Relaxation time $\tau_R^i(r)$ {_where_tex(group, res)}; white: "
                 r"$\tau_R^i > \langle\tau_R\rangle$", fontsize=9)
    data = dict(positions=pos, diameter=diam, r=res.r[cols], tau=tau, mean_tau=thresholds, classes=classes,
                region=np.asarray(res.region), v_f=group.v_f, map_frame=res.map_frame)
    title = f"Figure 1. Relaxation time tau_R^i(r) for r = {{{', '.join(f'{res.r[c]:.3g}' for c in cols)}}} {where}."
    desc = ("Spatial map of the single-disk relaxation time tau_R^i(r) (no coarse graining) of the disks in the "
            "analysis region A at one time origin t0, drawn at their t0 positions and sizes; the middle panel is "
            "r = r_c (the grid peak of xi(r)). White disks have tau_R^i > <tau_R>, the mean over the drawn disks "
            "at that r; dark disks have tau_R^i <= <tau_R>; grey disks are censored at that r (they left A, or "
            "the record ended, before moving r). fig1_colour shows log10 tau_R^i on a continuous scale.")
    paths = save_figure(fig, outdir, "fig1", data, caption(title, desc, [group], notes))

    fig = new_figure((2.4 * len(cols), 3.5))
    axes = fig.subplots(1, len(cols), sharey=True)
    cmap = colormaps["viridis"]
    for k, ax in enumerate(np.atleast_1d(axes)):
        v = tau[:, k]
        ok = np.isfinite(v) & (v > 0)
        norm = log_norm(v[ok])
        colours = [cmap(norm(x)) if good else CENSORED for x, good in zip(v, ok)]
        draw_disks(ax, pos, diam, colours, res.region)
        ax.set_title(f"({'abc'[k]}) {labels[k]}", fontsize=9)
        ax.set_xlabel("$x$ / $d_s$", fontsize=8)
        from matplotlib.cm import ScalarMappable

        bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.8)
        bar.set_label(r"$\tau_R^i(r)$ / " + TIME_UNIT, fontsize=8)
        bar.ax.tick_params(which="both", labelsize=7)
    np.atleast_1d(axes)[0].set_ylabel("$y$ / $d_s$", fontsize=8)
    fig.suptitle(rf"Relaxation time $\tau_R^i(r)$ {_where_tex(group, res)} (continuous scale)", fontsize=9)
    title_c = title.replace("Figure 1.", "Figure 1 (continuous colour variant).")
    desc_c = desc.replace("White disks",
                          "Colour: log10 tau_R^i per panel (colour bars); in the binary figure, white disks")
    paths += save_figure(fig, outdir, "fig1_colour", data, caption(title_c, desc_c, [group], notes))
    return paths


def make_fig2(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """Fig. 2: coarse-grained maps tau_R^i(r, l), rows r = 0.1, r_c, 1.0, columns l = /maps/l."""
    group, res, notes, groups = _map_run(results)
    rows, labels, row_notes = map_columns(res)
    notes += row_notes
    pos, diam = res.map_positions, res.map_diameter
    map_l = np.asarray(res.map_l, dtype=np.float64)
    n_l = map_l.size
    tau_cg = res.map_tau_cg[:, rows, :] if len(pos) else np.zeros((0, len(rows), n_l))
    single = res.map_tau[:, rows] if len(pos) else np.zeros((0, len(rows)))
    with np.errstate(invalid="ignore"):
        thresholds = np.array([np.nanmean(single[:, k]) if np.isfinite(single[:, k]).any() else np.nan
                               for k in range(len(rows))])
    classes = np.zeros(tau_cg.shape, np.int8)
    for i in range(len(rows)):
        for j in range(n_l):
            classes[:, i, j] = disk_classes(tau_cg[:, i, j], thresholds[i])
    palette = {1: LIGHT, 0: DARK, -1: CENSORED}
    where = f"at {group.text}, {_time_of_map(res)}"
    if not np.allclose(sorted(map_l), [1, 2, 5, 10]):
        notes.append(f"the results hold maps for l = {', '.join(f'{v:g}' for v in map_l)} (paper: 1, 2, 5, 10)")

    fig = new_figure((1.7 * n_l + 0.3, 2.3 * len(rows) + 0.4))
    axes = np.asarray(fig.subplots(len(rows), n_l, sharex=True, sharey=True)).reshape(len(rows), n_l)
    for i in range(len(rows)):
        for j in range(n_l):
            ax = axes[i, j]
            draw_disks(ax, pos, diam, [palette[int(v)] for v in classes[:, i, j]], res.region)
            if i == 0:
                ax.set_title(f"({'abcdefgh'[j] if j < 8 else j}) $l = {map_l[j]:g}$", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{labels[i]}\n$y$ / $d_s$", fontsize=8)
            if i == len(rows) - 1:
                ax.set_xlabel("$x$ / $d_s$", fontsize=8)
    fig.suptitle(rf"Coarse-grained relaxation time $\tau_R^i(r, l)$ {_where_tex(group, res)}; white: above "
                 r"$\overline{\tau_R}$", fontsize=9)
    data = dict(positions=pos, diameter=diam, r=res.r[rows], l=map_l, tau_cg=tau_cg, mean_tau=thresholds,
                classes=classes, region=np.asarray(res.region), v_f=group.v_f, map_frame=res.map_frame)
    title = (f"Figure 2. Effect of coarse graining on the relaxation-time map for r = "
             f"{{{', '.join(f'{res.r[c]:.3g}' for c in rows)}}} {where}.")
    desc = ("Spatial map of the coarse-grained relaxation time tau_R^i(r, l) (the mean of tau_R^j(r) over the "
            "uncensored disks j of A in the l x l box centred on disk i) for l = "
            f"{', '.join(f'{v:g}' for v in map_l)} (columns) and r = 0.1, r_c, 1.0 (rows), for one snapshot. "
            "Colour scale as for Fig. 1: white where tau_R^i(r, l) > tau_bar(r), the mean single-disk value over "
            "the drawn disks, dark otherwise, grey where the value is censored (l = 1: the disk itself is "
            "censored).")
    return save_figure(fig, outdir, "fig2", data, caption(title, desc, [group], notes))
