"""Collision-rate maps and their cross-correlation with tau_R^c (issue 15, items 1 and 2).

The paper leaves open whether its frequently colliding chains coincide with the slow or the
fast regions of tau_R^c.  Here, for an item (origin t0, disk i in A at t0, as for tau_R) and
a window of w frames,

    rate_i(t0) = (collisions of i in the frames t0 + 1 .. t0 + w) / (t_{t0 + w} - t_{t0})

known when the disk is followed over the whole window (its segment end at or after
t0 + w), else censored (NaN): a disk that leaves A or is re-inserted meanwhile has no rate.
Both fields are coarse-grained with the analysis's own l x l boxes
(:func:`hopperhet.analysis.coarse.coarse_values`: the box mean over the known disks of the
origin, the box rule of the settings), on every m-th origin.  At each l

    C(l) = sum (X - <X>_o)(Y - <Y>_o) / sqrt(sum (X - <X>_o)^2 sum (Y - <Y>_o)^2)

over the (origin, centre) pairs where both coarse values X (rate) and Y (tau_R^c) are
finite, <.>_o the mean over those of the centre's origin: a Pearson correlation of the
fluctuations about each origin's mean.  C < 0 means fast-relaxing (small tau_R^c) boxes
collide more.  Its null: the rates permuted among the known items of each origin (positions
and censoring kept, :func:`hopperhet.analysis.null.shuffled_tau`), K samples; its error: a
jackknife over blocks of consecutive origins.  A static pattern (the hopper's mobility
gradients, with depth and across the channel) correlates the two fields with no dynamics, so the
analysis also reports C(l) after removing each field's time-averaged map
(:mod:`hopperhet.analysis.static`).

Chains (:func:`on_chains`).  The run file records how often each disk collides, not with
whom, so a chain is read from the snapshot: at each origin the disks whose rate is at or above
the ``quantile`` of the origin's known rates ("frequent"), linked where two are within contact
(centre distance below (R_i + R_j)(1 + gap)), form clusters; a cluster of at least
``min_size`` disks is a chain.  The thresholds are parameters, and the analysis reports the
results over a small grid of them, so that a conclusion can be checked not to hang on one.

Chain lifetime (:func:`persistence`).  The paper ties <tau_R^c> ~ 1/v_f to the lifetime of
the chains.  A chain's life is read from how long its disks stay on one: chains are found at
every frame from the collisions in the next frame (the finest window the record resolves;
a longer window would make the membership of origins closer than it trivially alike), and
with m_i(f) = 1 on a chain, 0 looked at and not (disks in A, followed over the frame),

    A(k) = Pearson correlation of (m_i(f), m_i(f + k)) over the start frames f and disks i
           known at both,

A(0) = 1.  The lifetime is the lag where A falls to 1/e (linear interpolation; NaN if it
stays above over the lags), with a jackknife error over blocks of consecutive starts.  A
frame's collision count is a sample: its counting noise is independent from frame to frame,
so it lowers A at every lag k >= 1 by the same factor (A(1) is about 0.5 in the hopper's runs
at frame lengths 0.005 and 0.05 alike).  The lifetime beyond that noise is the lag time from
lag 1 until A(k) / A(1) falls to 1/e (for A = rho lambda^k it is -dt / ln lambda whatever the
noise's rho).  Both depend on the frame length, which sets what counts as frequent: compare
them across flows at one frame length.  The same with the rate above its time-averaged map
tells a chain that moves on from a place that always collides more (the depth gradient),
whose membership never decays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import coarse
from .null import shuffled_tau
from .origins import Origins


def collision_rates(collisions: np.ndarray, times: np.ndarray, origins: Origins, window: int) -> np.ndarray:
    """rate [n_items] (NaN where censored) over ``window`` frames after each item's origin
    (module docstring); ``collisions`` [F, N] per-frame counts (Trajectory.collisions)."""
    if not (isinstance(window, (int, np.integer)) and window >= 1):
        raise ValueError(f"window = {window!r}: expected a number of frames >= 1")
    total = np.cumsum(np.asarray(collisions, dtype=np.int64), axis=0)
    f0, disk = origins.frame.astype(np.int64), origins.disk.astype(np.int64)
    f1 = f0 + int(window)
    known = (f1 <= origins.end) & (f1 < len(times))
    rate = np.full(origins.n_items, np.nan)
    k = np.nonzero(known)[0]
    rate[k] = (total[f1[k], disk[k]] - total[f0[k], disk[k]]) / (times[f1[k]] - times[f0[k]])
    return rate


def _coarse(values: np.ndarray, origins: Origins, l_values: np.ndarray, o: int, box: str, region) -> np.ndarray:
    """[n_A, nl] box means of ``values`` over the known items of origin ``o``."""
    known = np.isfinite(values).astype(np.int32)
    return coarse.coarse_values(values[:, None], known, origins, l_values, o, box=box, region=region)[:, 0, :]


@dataclass(frozen=True)
class CrossCorrelation:
    """C(l) [nl] with its jackknife error, the null's samples [K, nl], and the pairs used [nl]."""

    l: np.ndarray
    C: np.ndarray
    C_err: np.ndarray
    null: np.ndarray
    n_pairs: np.ndarray
    origin_stride: int

    @property
    def null_mean(self) -> np.ndarray:
        return self.null.mean(axis=0) if len(self.null) else np.full(self.C.shape, np.nan)

    @property
    def null_sd(self) -> np.ndarray:
        return self.null.std(axis=0, ddof=1) if len(self.null) > 1 else np.full(self.C.shape, np.nan)


def _moments(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """[4, nl]: (n, sum dx dy, sum dx^2, sum dy^2) of one origin's centres about its means."""
    ok = np.isfinite(x) & np.isfinite(y)
    n = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = np.where(ok, x, 0.0).sum(axis=0) / n
        my = np.where(ok, y, 0.0).sum(axis=0) / n
    dx = np.where(ok, x - mx, 0.0)
    dy = np.where(ok, y - my, 0.0)
    return np.stack([n, (dx * dy).sum(axis=0), (dx * dx).sum(axis=0), (dy * dy).sum(axis=0)])


def _corr(m: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return m[1] / np.sqrt(m[2] * m[3])


def cross_correlation(rate: np.ndarray, tau_c: np.ndarray, origins: Origins, l_values: np.ndarray, *,
                      box: str = "shift", region=None, origin_stride: int = 8, null_samples: int = 2,
                      seed: int = 0, n_blocks: int = 5) -> CrossCorrelation:
    """C(l) between the coarse-grained collision rate and tau_R^c (module docstring)."""
    l_values = np.asarray(l_values, dtype=np.float64)
    picked = np.arange(0, origins.n_t0, max(int(origin_stride), 1))
    rates = [np.asarray(rate, dtype=np.float64)]
    known = np.isfinite(rates[0]).astype(np.int32)
    rates += [shuffled_tau(rates[0][:, None], known, origins, seed, s)[:, 0] for s in range(int(null_samples))]
    per = np.zeros((len(rates), len(picked), 4, l_values.size))
    for j, o in enumerate(picked):
        y = _coarse(np.asarray(tau_c, dtype=np.float64), origins, l_values, int(o), box, region)
        for k, r in enumerate(rates):
            per[k, j] = _moments(_coarse(r, origins, l_values, int(o), box, region), y)
    total = per.sum(axis=1)
    C = _corr(total[0])
    blocks = np.array_split(np.arange(len(picked)), max(min(n_blocks, len(picked)), 1))
    err = np.full(l_values.size, np.nan)
    if len(blocks) > 1:
        jack = np.array([_corr(total[0] - per[0, b].sum(axis=0)) for b in blocks])
        g = len(blocks)
        err = np.sqrt((g - 1) / g * ((jack - jack.mean(axis=0)) ** 2).sum(axis=0))
    null = np.array([_corr(t) for t in total[1:]]).reshape(-1, l_values.size)
    return CrossCorrelation(l=l_values, C=C, C_err=err, null=null, n_pairs=total[0, 0].astype(np.int64),
                            origin_stride=int(origin_stride))


def _clusters(pos: np.ndarray, radius: np.ndarray, gap: float) -> np.ndarray:
    """Connected-component labels [n] of disks linked where within (R_i + R_j)(1 + gap)."""
    n = len(pos)
    labels = np.arange(n)
    if n < 2:
        return labels
    d = np.sqrt(((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1))
    i, j = np.nonzero(np.triu(d < (radius[:, None] + radius[None, :]) * (1.0 + gap), 1))
    while True:  # each pass hands every link the smaller label of its two ends
        low = np.minimum(labels[i], labels[j])
        new = labels.copy()
        np.minimum.at(new, i, low)
        np.minimum.at(new, j, low)
        new = new[new]  # and follows labels to their own label
        if np.array_equal(new, labels):
            return labels
        labels = new


def on_chains(rate: np.ndarray, origins: Origins, radius: np.ndarray, *, quantile: float = 0.8, gap: float = 0.05,
              min_size: int = 3, origin_stride: int = 8, only=None) -> tuple[np.ndarray, np.ndarray]:
    """(on [n_items] bool: the item sits on a chain; looked [n_items] bool: the item was looked
    at, its origin one of every ``origin_stride``-th (or of the origin indices ``only``) and its
    rate known); module docstring."""
    on = np.zeros(origins.n_items, bool)
    looked = np.zeros(origins.n_items, bool)
    picked = range(0, origins.n_t0, max(int(origin_stride), 1)) if only is None else only
    for o in picked:
        a, b = int(origins.offsets[o]), int(origins.offsets[o + 1])
        idx = a + np.nonzero(np.isfinite(rate[a:b]))[0]
        if idx.size == 0:
            continue
        looked[idx] = True
        freq = idx[rate[idx] >= np.quantile(rate[idx], quantile)]
        labels = _clusters(origins.position[freq], radius[freq], gap)
        _, inverse, counts = np.unique(labels, return_inverse=True, return_counts=True)
        on[freq[counts[inverse] >= min_size]] = True
    return on, looked


@dataclass(frozen=True)
class ChainPersistence:
    """How long a disk stays on a chain: the membership autocorrelation A [K + 1] at lags
    ``lag`` [K + 1] frames (``lag_time``), its jackknife error, the pairs used [K + 1], and the
    lifetime (the first lag time where A <= 1/e, linearly interpolated; NaN when A stays above
    1/e over the lags) with its jackknife error."""

    lag: np.ndarray
    lag_time: np.ndarray
    A: np.ndarray
    A_err: np.ndarray
    n_pairs: np.ndarray
    lifetime: float
    lifetime_err: float
    #: the same beyond the frame's counting noise: from lag 1, the lag time until A <= A(1) / e
    lifetime_beyond_noise: float = math.nan
    lifetime_beyond_noise_err: float = math.nan


def membership(on: np.ndarray, looked: np.ndarray, origins: Origins, n_disks: int) -> np.ndarray:
    """[n_t0, n_disks] int8 from :func:`on_chains`'s items: 1 on a chain, 0 looked at and not
    on one, -1 not looked at (not in A, censored, or its origin skipped)."""
    out = np.full((origins.n_t0, int(n_disks)), -1, np.int8)
    k = np.nonzero(looked)[0]
    out[origins.origin[k], origins.disk[k]] = on[k].astype(np.int8)
    return out


def _pearson(s: np.ndarray) -> np.ndarray:
    """Pearson correlation from [..., 4] sums (n, sum x, sum y, sum xy) of 0/1 values."""
    n, sx, sy, sxy = s[..., 0], s[..., 1], s[..., 2], s[..., 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        return (n * sxy - sx * sy) / np.sqrt((n * sx - sx * sx) * (n * sy - sy * sy))


def _first_below(lag_time: np.ndarray, a: np.ndarray, level: float) -> float:
    """The first lag time where ``a`` falls to ``level`` (linear interpolation), NaN if never."""
    below = np.nonzero(a <= level)[0]
    if below.size == 0 or below[0] == 0:
        return math.nan if below.size == 0 else float(lag_time[0])
    k = int(below[0])
    t0, t1, a0, a1 = lag_time[k - 1], lag_time[k], a[k - 1], a[k]
    return float(t0 + (a0 - level) / (a0 - a1) * (t1 - t0))


def persistence(member: np.ndarray, lag_time: np.ndarray, starts: np.ndarray, max_lag: int, *,
                n_blocks: int = 5) -> ChainPersistence:
    """Membership autocorrelation over rows of ``member`` [R, N] (consecutive frames, row
    lag k at ``lag_time[k]``): for each lag k <= max_lag the Pearson correlation of
    (member[s, i], member[s + k, i]) over the start rows ``starts`` and the disks known at
    both; jackknife over blocks of consecutive starts."""
    max_lag = int(min(max_lag, member.shape[0] - 1 - int(np.min(starts, initial=0))))
    starts = np.asarray(starts, dtype=np.int64)
    starts = starts[starts + max_lag < member.shape[0]]
    sums = np.zeros((len(starts), max_lag + 1, 4))
    for j, s in enumerate(starts):
        x = member[s][None, :]
        y = member[s: s + max_lag + 1]  # [K + 1, N]
        ok = (x >= 0) & (y >= 0)
        xo, yo = np.where(ok, x, 0).astype(np.int64), np.where(ok, y, 0).astype(np.int64)
        sums[j] = np.stack([ok.sum(axis=1), xo.sum(axis=1), yo.sum(axis=1), (xo * yo).sum(axis=1)], axis=1)
    total = sums.sum(axis=0)
    a = _pearson(total)
    lags = np.arange(max_lag + 1)
    lt = np.asarray(lag_time[: max_lag + 1], dtype=np.float64)

    def lives(row):
        """(1/e lag of A, 1/e lag of A / A(1) from lag 1 on)."""
        later = _first_below(lt[1:], row[1:] / row[1], math.exp(-1.0)) - lt[1] if len(row) > 2 else math.nan
        return _first_below(lt, row, math.exp(-1.0)), later

    life, life_n = lives(a)
    a_err, life_err, life_n_err = np.full(a.shape, np.nan), math.nan, math.nan
    blocks = np.array_split(np.arange(len(starts)), max(min(int(n_blocks), len(starts)), 1))
    if len(blocks) > 1:
        g = len(blocks)
        jack = np.array([_pearson(total - sums[b].sum(axis=0)) for b in blocks])
        a_err = np.sqrt((g - 1) / g * ((jack - jack.mean(axis=0)) ** 2).sum(axis=0))
        jl = np.array([lives(row) for row in jack])
        for col in range(2):
            if np.all(np.isfinite(jl[:, col])):
                e = float(np.sqrt((g - 1) / g * ((jl[:, col] - jl[:, col].mean()) ** 2).sum()))
                life_err, life_n_err = (e, life_n_err) if col == 0 else (life_err, e)
    return ChainPersistence(lag=lags, lag_time=lt, A=a, A_err=a_err, n_pairs=total[:, 0].astype(np.int64),
                            lifetime=life, lifetime_err=life_err, lifetime_beyond_noise=life_n,
                            lifetime_beyond_noise_err=life_n_err)
