"""The chains figure: collision rates, chains and tau_R^c (not in the paper; issue 15).

(a), (b): the map snapshot (/maps: the disks in A at the middle origin) of the first run at
the slowest v_f, coloured by log10 tau_R^c and by the collision rate (log10), grey where
censored; the disks on chains of frequent colliders (the analysis's first criterion) are
outlined in red on both.  (c): the cross-correlation C(l) of the coarse-grained collision rate
and tau_R^c per v_f group (mean over runs, error bars the standard error over runs or the
jackknife error of a single run), dashed the same with both time-averaged maps removed, and
the permuted null dotted.  (d): how long a disk stays on a chain: the chain-membership
autocorrelation A of one-frame chains (collisions.persistence) per v_f group against the
distance flowed in the lag, v_f x lag (curves that fall together mean a lifetime ~ 1/v_f),
solid by the rate, dashed by the rate above its map; the lifetimes (A = 1/e) and
<tau_R^c> v_f in the caption.  Runs analysed without /collisions, or before the chain
lifetime was measured, are named in the caption.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..analysis.results import AnalysisResult
from .common import caption, group_by_vf, group_colors, mean_sem, new_figure, on_grid, save_figure
from .maps import draw_disks


def _colours(values: np.ndarray):
    """Facecolours for log10 of ``values`` (grey where not finite) and the value range."""
    from matplotlib import colormaps

    logv = np.log10(np.where(np.asarray(values) > 0, values, np.nan))
    ok = np.isfinite(logv)
    lo, hi = (float(np.min(logv[ok])), float(np.max(logv[ok]))) if ok.any() else (0.0, 1.0)
    scaled = (logv - lo) / (hi - lo if hi > lo else 1.0)
    rgba = colormaps["viridis"](np.nan_to_num(scaled))
    rgba[~ok] = (0.63, 0.63, 0.63, 1.0)
    return rgba, (lo, hi)


def make_chains(results: Sequence[AnalysisResult], outdir) -> list[Path]:
    """Maps of tau_R^c and the collision rate with the chains, and C(l) per v_f group."""
    notes: list[str] = []
    missing = [r for r in results if r.collisions is None]
    if missing:
        notes.append(f"{len(missing)} run(s) have no collision data (a record without per-disk collision counts, "
                     "or results older than the analysis of them): " + ", ".join(str(r.input_path) for r in missing))
    groups = group_by_vf([r for r in results if r.collisions is not None])
    fig = new_figure((7.0, 6.4))
    (ax_a, ax_b), (ax_c, ax_d) = fig.subplots(2, 2)
    data: dict = {}
    if groups:
        run = groups[0].results[0]
        c = run.collisions
        on = np.asarray(c["map_on_chain"], dtype=bool)
        for ax, values, name in ((ax_a, run.map_tau_c, r"$\log_{10}\tau_R^c$"),
                                 (ax_b, c["map_rate"], r"$\log_{10}$ collision rate")):
            rgba, (lo, hi) = _colours(values)
            draw_disks(ax, run.map_positions, run.map_diameter, rgba, run.region)
            if on.any():
                from matplotlib.collections import EllipseCollection

                d = np.asarray(run.map_diameter)[on]
                ax.add_collection(EllipseCollection(d, d, np.zeros(len(d)), units="xy",
                                                    offsets=np.asarray(run.map_positions)[on],
                                                    offset_transform=ax.transData, facecolors="none",
                                                    edgecolors="red", linewidths=0.8))
            ax.set_title(f"{name}: {lo:.2f}..{hi:.2f}", fontsize=7)
        data.update(map_positions=run.map_positions, map_tau_c=run.map_tau_c, map_rate=c["map_rate"],
                    map_on_chain=on, map_v_f=run.v_f_mean)
    for gi, (g, color) in enumerate(zip(groups, group_colors(len(groups)))):
        l_grid = np.asarray(g.results[0].collisions["l"], dtype=np.float64)
        rows = {}
        for key in ("C", "C_static_removed", "null_mean"):
            curves = [on_grid(r.collisions["l"], r.collisions[key], l_grid) for r in g.results]
            rows[key] = mean_sem(curves)[:2]
        err = rows["C"][1] if g.n_runs > 1 else np.asarray(g.results[0].collisions["C_err"], dtype=np.float64)
        ax_c.errorbar(l_grid, rows["C"][0], yerr=np.nan_to_num(err), fmt="o-", ms=2.5, lw=1.0, color=color,
                      capsize=1.5, label=g.label)
        ax_c.plot(l_grid, rows["C_static_removed"][0], "--", color=color, lw=1.0)
        ax_c.plot(l_grid, rows["null_mean"][0], ":", color=color, lw=0.8)
        data[f"group{gi}_v_f"] = g.v_f
        data[f"group{gi}_l"] = l_grid
        for key, (mean, sem) in rows.items():
            data[f"group{gi}_{key}"] = mean
            data[f"group{gi}_{key}_sem"] = sem
    ax_c.axhline(0.0, color="0.5", lw=0.5)
    ax_c.set_xlabel("$l$ / $d_s$")
    ax_c.set_ylabel("$C(l)$")
    ax_c.set_title("solid: C; dashed: maps removed; dotted: null", fontsize=7)
    if groups:
        ax_c.legend(fontsize=7, frameon=False)
    no_life = [r for g in groups for r in g.results if "chain_A" not in r.collisions]
    if no_life:
        notes.append(f"{len(no_life)} run(s) were analysed before the chain lifetime was measured: "
                     + ", ".join(str(r.input_path) for r in no_life))
    for gi, (g, color) in enumerate(zip(groups, group_colors(len(groups)))):
        runs = [r for r in g.results if "chain_A" in r.collisions]
        if not runs:
            continue
        lag = np.asarray(runs[0].collisions["chain_lag_time"], dtype=np.float64)
        for key, style in (("chain_A", "-"), ("chain_A_static_removed", "--")):
            curves = [on_grid(r.collisions["chain_lag_time"], r.collisions[key], lag) for r in runs]
            mean = mean_sem(curves)[0]
            ax_d.plot(g.v_f * lag, mean, style, color=color, lw=1.0, label=g.label if key == "chain_A" else None)
            data[f"group{gi}_{key}"] = mean
        data[f"group{gi}_chain_lag_time"] = lag
    ax_d.axhline(np.exp(-1.0), color="0.5", lw=0.5)
    ax_d.set_xlabel(r"$v_f \times$ lag / $d_s$")
    ax_d.set_ylabel("chain membership autocorrelation")
    ax_d.set_title("solid: by rate; dashed: rate above its map; grey: 1/e", fontsize=7)
    lines = []
    for g in groups:
        for r in g.results:
            c = r.collisions
            share = np.asarray(c["on_chain_share"], dtype=np.float64)
            bare = np.asarray(c["on_chain_share_static_removed"], dtype=np.float64)
            names = str(c["groups"]).split(",")
            slow, fast = names.index("slow"), names.index("fast")
            lines.append(f"    v_f = {r.v_f_mean:.3g}: C(l = {c['l'][0]:g}) = {c['C'][0]:.3f}, maps removed "
                         f"{c['C_static_removed'][0]:.3f}; on chains (quantile {c['chain_quantile'][0]:g}, gap "
                         f"{c['chain_gap'][0]:g}): slow {share[0, slow]:.3f}, fast {share[0, fast]:.3f}; by the "
                         f"rate above its map: slow {bare[0, slow]:.3f}, fast {bare[0, fast]:.3f}")
            if "chain_A" in c:
                v, tc = r.v_f_mean, r.tau_c_mean
                beyond = c.get("chain_lifetime_beyond_noise", np.nan)
                lines.append(f"      chain lifetime {c['chain_lifetime']:.3g} +- {c['chain_lifetime_err']:.2g}, beyond the "
                             f"counting noise {beyond:.3g} +- {c.get('chain_lifetime_beyond_noise_err', np.nan):.2g} "
                             f"(x v_f: {beyond * v:.3g}), by the rate above its map "
                             f"{c['chain_lifetime_static_removed']:.3g} +- {c['chain_lifetime_err_static_removed']:.2g}; "
                             f"frame {r.flow_time[1] - r.flow_time[0]:.3g}; <tau_R^c> = {tc:.3g} (x v_f: {tc * v:.3g})")
    title = "Chains figure. Collision rates, chains of frequent colliders and tau_R^c."
    desc = ("(a), (b) the map snapshot (disks in A at the middle origin, at their t0 positions) of the first run at "
            "the slowest v_f, coloured by log10 tau_R^c and by log10 of the collision rate over the window "
            "<tau_R^c> (grey: censored); red outlines: disks on chains (frequent colliders at or above the "
            "0.8 quantile of the origin's rates, in contact within 5% of their radii, clusters of 3 or more; "
            "no contact list is recorded, so contact is read from the snapshot). (c) C(l), the correlation of the "
            "coarse-grained collision rate and tau_R^c about each origin's mean, per v_f group; dashed: with both "
            "time-averaged maps removed (a static gradient correlates the two without dynamics); dotted: the "
            "rates permuted among each origin's disks. (d) the autocorrelation of chain membership, chains found "
            "at every frame from the collisions in the next frame (the same criterion), against v_f times the lag; "
            "the lifetime is the lag where it falls to 1/e, and beyond the counting noise of one frame, the lag "
            "from lag 1 until it falls to 1/e of its value there.\n" + "\n".join(lines))
    return save_figure(fig, outdir, "chains", data, caption(title, desc, groups, notes))
