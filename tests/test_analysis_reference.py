"""The Taichi kernels against a plain NumPy reference (slow, obvious loops) on random records.

The reference re-derives everything from MODEL.md "Analysis" with explicit loops: finite
difference velocities, v_f(t), flow-subtracted steps, first-passage times with linear
interpolation, coarse-grained values, m2, xi, histograms and the grouped MSD.
"""
import math

import numpy as np
import pytest

from hopperhet.analysis import AnalysisSettings, Trajectory, run_analysis
from hopperhet.analysis import flow, relaxation
from hopperhet.analysis.origins import build_origins, origin_frames
from hopperhet.analysis.region import in_region

TOL = dict(rtol=1e-12, atol=1e-12)


def random_record(seed, n_frames=36, n_disks=14, velocities=False):
    """Drifting random walkers in a 6 x 6 box, region (1, 5, 1, 5.5): disks enter and leave
    A, some vanish for a while (NaN positions), some are re-inserted; uneven time steps."""
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.05, 0.15, n_frames))
    start = rng.uniform(0.5, 5.5, (n_disks, 2))
    steps = rng.normal(0.0, 0.12, (n_frames, n_disks, 2)) + np.array([0.02, -0.03])
    steps[0] = 0
    pos = start + np.cumsum(steps, axis=0)
    present = rng.random((n_frames, n_disks)) > 0.04
    reinserted = rng.random((n_frames, n_disks)) < 0.02
    jump = reinserted[..., None] * rng.uniform(-2, 2, (n_frames, n_disks, 2))
    pos = pos + np.cumsum(jump, axis=0)
    pos[~present] = np.nan
    vel = None
    if velocities:
        vel = rng.normal(0, 0.5, pos.shape)
        vel[~present] = np.nan
    return Trajectory(positions=pos, times=times, present=present, reinserted=reinserted, velocities=vel,
                      region=(1.0, 5.0, 1.0, 5.5), diameters=np.ones(n_disks))


# ----------------------------------------------------------------------------- reference
def ref_velocities(traj):
    F, N = traj.n_frames, traj.n_disks
    P, R, X, t = traj.present_mask(), traj.reinserted_mask(), traj.positions, traj.times
    v = np.full((F, N, 2), np.nan)
    ok = np.zeros((F, N), bool)
    for f in range(F):
        for i in range(N):
            if traj.velocities is not None:
                if P[f, i]:
                    v[f, i] = traj.velocities[f, i]
                    ok[f, i] = True
                continue
            back = f >= 1 and P[f, i] and P[f - 1, i] and not R[f, i]
            fwd = f <= F - 2 and P[f, i] and P[f + 1, i] and not R[f + 1, i]
            if back and fwd:
                v[f, i] = (X[f + 1, i] - X[f - 1, i]) / (t[f + 1] - t[f - 1])
            elif fwd:
                v[f, i] = (X[f + 1, i] - X[f, i]) / (t[f + 1] - t[f])
            elif back:
                v[f, i] = (X[f, i] - X[f - 1, i]) / (t[f] - t[f - 1])
            ok[f, i] = back or fwd
    return v, ok


def ref_in_a(traj, region):
    x0, x1, y0, y1 = region
    F, N = traj.n_frames, traj.n_disks
    out = np.zeros((F, N), bool)
    for f in range(F):
        for i in range(N):
            x, y = traj.positions[f, i]
            out[f, i] = bool(traj.present_mask()[f, i] and x0 <= x <= x1 and y0 <= y <= y1)
    return out


def ref_vf(v, ok, in_a):
    F, N = in_a.shape
    vf = np.full((F, 2), np.nan)
    for f in range(F):
        s, n = np.zeros(2), 0
        for i in range(N):
            if ok[f, i] and in_a[f, i]:
                s = s + v[f, i]
                n += 1
        if n:
            vf[f] = s / n
    return vf


def ref_followed(traj, in_a, vf, f, i):
    P, R = traj.present_mask(), traj.reinserted_mask()
    return bool(in_a[f, i] and P[f, i] and P[f - 1, i] and not R[f, i] and np.all(np.isfinite(vf[f - 1])))


def ref_walk(traj, in_a, vf, t0, i):
    """[(frame, R)] while followed, starting with (t0, 0)."""
    X, t = traj.positions, traj.times
    out = [(t0, np.zeros(2))]
    R = np.zeros(2)
    f = t0 + 1
    while f < traj.n_frames and ref_followed(traj, in_a, vf, f, i):
        R = R + (X[f, i] - X[f - 1, i] - vf[f - 1] * (t[f] - t[f - 1]))
        out.append((f, R.copy()))
        f += 1
    return out


def ref_tau(traj, walk, r):
    t = traj.times
    t0 = walk[0][0]
    for (fa, Ra), (fb, Rb) in zip(walk[:-1], walk[1:]):
        a, b = math.hypot(*Ra), math.hypot(*Rb)
        if b >= r:
            return (t[fa] - t[t0]) + (r - a) / (b - a) * (t[fb] - t[fa])
    return np.nan


def in_box(p, c, l, region, box):
    """p inside the l x l box of centre c: centred (clip; A clips it), or slid inside A (shift)."""
    h = l / 2
    if box == "clip":
        return max(abs(p[0] - c[0]), abs(p[1] - c[1])) <= h
    for ax, (a0, a1) in enumerate(((region[0], region[1]), (region[2], region[3]))):
        if 2 * h >= a1 - a0:
            continue
        s = min(max(c[ax] - h, a0), a1 - 2 * h)
        if not s <= p[ax] <= s + 2 * h:
            return False
    return True


def reference(traj, region, r, l_values, stride, map_l, lags, settings):
    v, ok = ref_velocities(traj)
    in_a = ref_in_a(traj, region)
    vf = ref_vf(v, ok, in_a)
    t0s = list(range(0, traj.n_frames - 1, stride))
    tau, walks, members = {}, {}, {}
    for t0 in t0s:
        members[t0] = [i for i in range(traj.n_disks) if in_a[t0, i]]
        for i in members[t0]:
            walks[t0, i] = ref_walk(traj, in_a, vf, t0, i)
            tau[t0, i] = np.array([ref_tau(traj, walks[t0, i], rr) for rr in r])
    nr, nl = len(r), len(l_values)
    tau_bar = np.full((len(t0s), nr), np.nan)
    for k, t0 in enumerate(t0s):
        for q in range(nr):
            vals = [tau[t0, i][q] for i in members[t0] if np.isfinite(tau[t0, i][q])]
            if vals:
                tau_bar[k, q] = sum(vals) / len(vals)

    def cg(t0, i, q, l):
        if l == 1.0:
            return tau[t0, i][q]
        xi, yi = traj.positions[t0, i]
        vals = [tau[t0, j][q] for j in members[t0] if np.isfinite(tau[t0, j][q])
                and (j == i or in_box(traj.positions[t0, j], (xi, yi), l, region, settings.box))]
        return sum(vals) / len(vals) if vals else np.nan

    num = np.zeros((nr, nl))
    den = np.zeros(nr)
    devs = [[[] for _ in range(nl)] for _ in range(nr)]
    for k, t0 in enumerate(t0s):
        for i in members[t0]:
            for q in range(nr):
                if not np.isfinite(tau[t0, i][q]):
                    continue
                den[q] += (tau[t0, i][q] - tau_bar[k, q]) ** 2
                for b, l in enumerate(l_values):
                    dev = cg(t0, i, q, l) - tau_bar[k, q]
                    num[q, b] += dev ** 2
                    devs[q][b].append(dev)
    with np.errstate(invalid="ignore", divide="ignore"):
        m2 = num / den[:, None]
    xi = np.array([sum((m2[q, b] + m2[q, b + 1]) / 2 * (l_values[b + 1] - l_values[b]) for b in range(nl - 1))
                   for q in range(nr)])
    mid = t0s[len(t0s) // 2]
    maps = np.array([[[cg(mid, i, q, l) for l in map_l] for q in range(nr)] for i in members[mid]])
    return dict(vf=vf, tau=tau, tau_bar=tau_bar, m2=m2, xi=xi, maps=maps, devs=devs, walks=walks,
                members=members, t0s=t0s, in_a=in_a)


def ref_msd(traj, ref, lags, r_c, settings, region):
    tau_c = {key: ref_tau(traj, w, r_c) for key, w in ref["walks"].items()}
    speeds = [math.hypot(*v) for v in ref["vf"] if np.all(np.isfinite(v))]
    v_mean = sum(speeds) / len(speeds)
    t_cross = (region[3] - region[2]) / v_mean
    finite = np.array([x for x in tau_c.values() if np.isfinite(x)])
    q60 = np.quantile(finite, 1 - settings.hh_slow_fraction)

    def member(name, x):
        if name == "all":
            return True
        if not np.isfinite(x):
            return False
        if name == "slow":
            return settings.slow_band[0] * t_cross <= x <= settings.slow_band[1] * t_cross
        if name == "fast":
            return settings.fast_band[0] * t_cross <= x <= settings.fast_band[1] * t_cross
        return (x >= q60) == (name == "hh_slow")

    out = {}
    for name in ("all", "slow", "fast", "hh_slow", "hh_fast"):
        msd, cnt = [], []
        for m in lags:
            per_t0, n_tot = [], 0
            for t0 in ref["t0s"]:
                vals = []
                for i in ref["members"][t0]:
                    w = ref["walks"][t0, i]
                    if len(w) > m and member(name, tau_c[t0, i]):
                        vals.append(float(w[m][1] @ w[m][1]))
                if vals:
                    per_t0.append(sum(vals) / len(vals))
                    n_tot += len(vals)
            msd.append(sum(per_t0) / len(per_t0) if per_t0 else np.nan)
            cnt.append(n_tot)
        out[name] = (np.array(msd), np.array(cnt))
    return out, tau_c, t_cross


# ----------------------------------------------------------------------------- tests
@pytest.mark.parametrize("seed,velocities,box", [(1, False, "clip"), (2, True, "shift"), (3, False, "clip"),
                                               (4, False, "shift")])
def test_kernels_match_reference(seed, velocities, box):
    """The paper's follow rule (the reference follows a disk only inside A), both box rules."""
    traj = random_record(seed, velocities=velocities)
    region = traj.region
    base = dict(r_grid=(0.1, 0.9, 0.1), l_grid=(1.0, 4.0, 0.5), stride=3, hist_bins=12,
                msd_points_per_decade=30, chunk_items=7, n_blocks=3, follow="paper", box=box,
                region_source="file")
    # slow/fast bands (in units of t_cross) chosen from a first run so both groups have disks
    first = run_analysis(traj, AnalysisSettings(**base))
    # (nudged off the data: a band edge equal to a tau_R^c would test round-off, not the MSD)
    lo, mid, hi = np.percentile(first.tau_c_values, [10, 50, 90]) * (1 + 1e-9) / first.t_cross
    settings = AnalysisSettings(**base, slow_band=(mid, hi), fast_band=(lo, mid))
    r, l_values = settings.r_values(), settings.l_values(region)
    res = run_analysis(traj, settings)

    # lags as the pipeline chose them: the longest followed segment
    from hopperhet.analysis.msd import lag_frames
    ref = reference(traj, region, r, l_values, settings.stride, settings.map_l, None, settings)
    longest = max(len(w) - 1 for w in ref["walks"].values())
    lags = lag_frames(longest, settings.msd_points_per_decade)

    np.testing.assert_allclose(res.v_f, ref["vf"], **TOL)
    np.testing.assert_allclose(res.tau_mean, ref["tau_bar"], **TOL)
    np.testing.assert_allclose(res.m2, ref["m2"], **TOL)
    np.testing.assert_allclose(res.xi, ref["xi"], **TOL)
    np.testing.assert_allclose(res.map_tau_cg, ref["maps"], **TOL)
    assert np.isfinite(res.m2).any()

    # per-item first-passage times from the library's own steps
    present, reins = traj.present_mask(), traj.reinserted_mask()
    v, ok = flow.disk_velocities(traj.positions, traj.times, present, reins, traj.velocities)
    in_a = in_region(traj.positions, region) & present
    np.testing.assert_array_equal(in_a, ref["in_a"])
    vf, _ = flow.flow_velocity(v, ok, in_a)
    steps = flow.flow_subtracted_steps(traj.positions, traj.times, vf)
    ends = flow.segment_ends(flow.step_ok(present, reins, in_a, vf))
    org = build_origins(in_a, ends, traj.positions, origin_frames(traj.n_frames, settings.stride))
    tau, ncross = relaxation.first_passage_times(traj.times, steps, org, r)
    assert org.n_items == len(ref["tau"])
    for k in range(org.n_items):
        expected = ref["tau"][int(org.frame[k]), int(org.disk[k])]
        np.testing.assert_allclose(tau[k], expected, **TOL)
        assert ncross[k] == np.isfinite(expected).sum()
        assert org.end[k] - org.frame[k] == len(ref["walks"][int(org.frame[k]), int(org.disk[k])]) - 1

    # histograms: the same clamped binning on the result's edges
    edges = res.hist_edges
    nb = len(edges) - 1
    width = (edges[-1] - edges[0]) / nb
    for q in range(len(r)):
        for b in range(len(l_values)):
            d = np.array(ref["devs"][q][b])
            if d.size == 0:
                assert np.all(np.isnan(res.hist_density[q, b]))
                continue
            ib = np.clip(np.floor((d - edges[0]) / width).astype(int), 0, nb - 1)
            counts = np.bincount(ib, minlength=nb)
            np.testing.assert_allclose(res.hist_density[q, b], counts / (d.size * np.diff(edges)), **TOL)

    # MSD, every group
    msd, tau_c, t_cross = ref_msd(traj, ref, lags, res.r_c, settings, region)
    assert res.t_cross == pytest.approx(t_cross, rel=1e-12)
    for name, (values, counts) in msd.items():
        assert counts.sum() > 0, name
        np.testing.assert_allclose(res.msd[name], values, **TOL, err_msg=name)
        np.testing.assert_array_equal(res.msd_count[name], counts, err_msg=name)
    finite = np.array(sorted(x for x in tau_c.values() if np.isfinite(x)))
    np.testing.assert_allclose(np.sort(res.tau_c_values), finite, **TOL)
