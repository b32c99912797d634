"""Synthetic records with known answers, for tests and benchmarks (no simulator needed).

* :func:`planted_domains` -- a square lattice, no net flow, where the disks of each square
  domain of side S random-walk with that domain's step size (planted heterogeneity with
  length scale S).
* :func:`caged_hopping` -- disks rattling in cages of radius a and hopping between them at
  rates set by fast and slow domains of finite lifetime (a known cage-escape distance 2a).
* :func:`with_flow` -- a record carried by a uniform drift or a linear shear.
* :func:`channel_flow` -- a paper-scale stand-in for a hopper record: disks flowing down a
  channel at v_f with heterogeneous random-walk fluctuations in domains that move with the
  flow, re-inserted at the top when they leave the bottom.
* :func:`write_h5md` -- write a Trajectory as a minimal hopperhet-style H5MD 1.1 file.
"""
from __future__ import annotations

import numpy as np

from .trajectory import Trajectory


def planted_domains(side: int = 16, domain: float | None = 4.0, n_frames: int = 400, dt: float = 0.1,
                    step_slow: float = 0.02, step_fast: float = 0.08, jitter: float = 0.05,
                    switch_every: int | None = 50, seed: int = 0) -> Trajectory:
    """A side x side unit lattice (spacing 1, centres 0.5..side-0.5) with planted mobility.

    The box is cut into square domains of side ``domain``.  Each domain is slow or fast
    (half each, at random), and its disks take Gaussian random-walk steps with standard
    deviation ``step_slow`` or ``step_fast`` per coordinate per frame.  Every
    ``switch_every`` frames the domains' mobilities are drawn again (None: never), so the
    heterogeneity washes out for displacements that take longer than that.  On top, every
    disk rattles: an independent Gaussian offset of standard deviation ``jitter`` per frame
    (not accumulated), the same for all disks, which hides mobility at small r.
    Expected: xi(r) peaks at intermediate r, and xi* grows with ``domain``.  ``domain=None``
    is the control: each disk draws its own mobility (the same two step sizes, half each), so
    mobility varies as much but has no spatial correlation, and xi should equal its
    permutation null.
    Region = the whole box (0, side, 0, side).  Velocities are not recorded; no net flow.
    """
    rng = np.random.default_rng(seed)
    g = np.arange(side) + 0.5
    xx, yy = np.meshgrid(g, g, indexing="xy")
    start = np.stack([xx.ravel(), yy.ravel()], axis=1)
    if domain is None:  # one "domain" per disk
        n_dom, dom = None, np.arange(len(start))
        n_labels = len(start)
    else:
        n_dom = int(np.ceil(side / domain))
        dom = (np.floor(start[:, 0] / domain) * n_dom + np.floor(start[:, 1] / domain)).astype(int)
        n_labels = n_dom * n_dom
    period = n_frames if switch_every is None else max(1, int(switch_every))
    n_periods = (n_frames - 1) // period + 1
    labels = np.stack([rng.permutation(np.arange(n_labels) % 2) for _ in range(n_periods)])
    sigma = np.where(labels[:, dom] == 1, step_fast, step_slow)  # [n_periods, N]
    which = np.arange(1, n_frames) // period
    steps = rng.normal(size=(n_frames - 1, len(start), 2)) * sigma[which][:, :, None]
    walk = np.concatenate([np.zeros((1, len(start), 2)), np.cumsum(steps, axis=0)], axis=0)
    pos = start[None] + walk + jitter * rng.normal(size=walk.shape)
    times = dt * np.arange(n_frames)
    return Trajectory(positions=pos, times=times, region=(0.0, float(side), 0.0, float(side)),
                      diameters=np.ones(len(start)),
                      source=f"planted_domains(side={side}, domain={domain}, seed={seed})")


def caged_hopping(side: int = 24, cage: float = 0.2, hop: float | None = None, domain: float = 6.0,
                  rate_slow: float = 0.02, rate_fast: float = 0.2, lifetime: float = 50.0, n_frames: int = 1000,
                  dt: float = 0.1, seed: int = 0) -> Trajectory:
    """Disks rattling in cages of radius ``cage`` (a) and hopping between cages, on a side x
    side unit lattice, no net flow.

    Each frame a disk sits at its cage centre plus a rattle drawn uniformly in the disk of
    radius a (fresh each frame), so within one cage |r(t) - r(t0)| <= 2a: the escape distance
    is 2a.  The cage centre hops by ``hop`` (default 3a) in a uniformly random direction at
    Poisson rate ``rate_slow`` or ``rate_fast`` per time unit, set by the square domain of side
    ``domain`` the centre is in; the domains' mobilities (half slow, half fast) are drawn anew
    every ``lifetime`` time units, so heterogeneity lasts about that long.
    Expected: tau_R(r) below 2a is set by the rattle (random in space); just past 2a it is the
    first hop's time, set by the domain (correlated); at larger r it needs several hops, over
    which the domains change, so the correlation fades: xi_excess peaks just past 2a.
    Region = the whole box (0, side, 0, side).
    """
    a = float(cage)
    hop = 3.0 * a if hop is None else float(hop)
    rng = np.random.default_rng(seed)
    g = np.arange(side) + 0.5
    xx, yy = np.meshgrid(g, g, indexing="xy")
    centre = np.stack([xx.ravel(), yy.ravel()], axis=1)
    n = len(centre)
    n_dom = int(np.ceil(side / domain))
    period = max(1, int(round(lifetime / dt)))
    pos = np.empty((n_frames, n, 2))
    labels = None
    for f in range(n_frames):
        if f % period == 0:
            labels = rng.permutation(np.arange(n_dom * n_dom) % 2)
        if f:
            ix = np.clip((centre[:, 0] // domain).astype(int), 0, n_dom - 1)
            iy = np.clip((centre[:, 1] // domain).astype(int), 0, n_dom - 1)
            rate = np.where(labels[ix * n_dom + iy] == 1, rate_fast, rate_slow)
            hops = rng.random(n) < 1.0 - np.exp(-rate * dt)
            phi = rng.uniform(0.0, 2.0 * np.pi, n)
            centre = centre + hops[:, None] * hop * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        rho = a * np.sqrt(rng.random(n))
        theta = rng.uniform(0.0, 2.0 * np.pi, n)
        pos[f] = centre + np.stack([rho * np.cos(theta), rho * np.sin(theta)], axis=1)
    times = dt * np.arange(n_frames)
    return Trajectory(positions=pos, times=times, region=(0.0, float(side), 0.0, float(side)),
                      diameters=np.ones(n), source=f"caged_hopping(side={side}, cage={a}, hop={hop}, seed={seed})")


def with_flow(traj: Trajectory, speed: float, shear: float = 0.0) -> Trajectory:
    """``traj`` carried down y by a flow v_y = -(speed + shear (x - x_c)), x_c the mean x of
    the first frame: a uniform drift for ``shear`` = 0, else a linear shear across the flow.
    Each frame's displacement uses the disk's x at that frame (positions only; the region is
    kept)."""
    x = traj.positions[..., 0]
    xc = float(np.nanmean(x[0]))
    dt = np.diff(traj.times)
    v = speed + shear * (x[:-1] - xc)  # [F - 1, N]
    shift = np.concatenate([np.zeros((1, traj.n_disks)), np.cumsum(v * dt[:, None], axis=0)], axis=0)
    pos = traj.positions.copy()
    pos[..., 1] -= shift
    return Trajectory(positions=pos, times=traj.times, present=traj.present, reinserted=traj.reinserted,
                      diameters=traj.diameters, region=traj.region,
                      source=f"with_flow({traj.source}, speed={speed}, shear={shear})")


def channel_flow(n_disks: int = 1000, n_frames: int = 10_000, width: float = 25.0, height: float = 50.0,
                 v_f: float = 1.0, dt: float = 0.05, domain: float = 5.0, step_slow: float = 0.01,
                 step_fast: float = 0.05, seed: int = 0, dtype=np.float64,
                 collision_rate: float | None = None) -> Trajectory:
    """Disks flowing down x in [0, width], y in [0, height] at speed ``v_f``, with fluctuations.

    Each disk adds a Gaussian random step per frame whose size is set by a mobility field
    of square domains of side ``domain`` that moves down with the flow (so heterogeneity
    persists while a disk crosses the channel).  x reflects at the walls (0.5, width - 0.5).
    A disk whose y falls below 0 is re-inserted (y += height, ``reinserted`` True).
    Positions only: velocities are left to finite differences.  Region (2, width - 2, 10,
    height - 10).  ``collision_rate`` (per time unit) adds per-disk collision counts per frame,
    Poisson with that mean in fast domains and twice it in slow ones (a drawn afterwards, from
    its own generator: the positions do not change).
    """
    rng = np.random.default_rng(seed)
    pos = np.empty((n_frames, n_disks, 2), dtype=np.float64)
    x = rng.uniform(0.5, width - 0.5, n_disks)
    y = rng.uniform(0.0, height, n_disks)
    n_dx = int(np.ceil(width / domain))
    n_dy = int(np.ceil(height / domain))
    field = rng.choice([step_slow, step_fast], size=(n_dx, n_dy))
    reinserted = np.zeros((n_frames, n_disks), bool)
    slow_here = np.zeros((n_frames, n_disks), bool)
    lo, hi = 0.5, width - 0.5
    for f in range(n_frames):
        if f:
            shift = (v_f * dt * f) % height
            ix = np.clip((x / domain).astype(int), 0, n_dx - 1)
            iy = (((y + shift) % height) / domain).astype(int) % n_dy
            s = field[ix, iy]
            slow_here[f] = s == step_slow
            x = x + rng.normal(size=n_disks) * s
            y = y - v_f * dt + rng.normal(size=n_disks) * s
            x = np.where(x < lo, 2 * lo - x, x)
            x = np.where(x > hi, 2 * hi - x, x)
            out = y < 0.0
            y = np.where(out, y + height, y)
            reinserted[f] = out
        pos[f, :, 0] = x
        pos[f, :, 1] = y
    times = dt * np.arange(n_frames)
    diam = np.where(np.arange(n_disks) % 2 == 0, 1.0, 1.2)
    collisions = None
    if collision_rate is not None:
        mean = collision_rate * dt * np.where(slow_here, 2.0, 1.0)
        collisions = np.random.default_rng([seed, 1]).poisson(mean).astype(np.int64)
    return Trajectory(positions=pos, times=times, reinserted=reinserted, diameters=diam,
                      region=(2.0, width - 2.0, 10.0, height - 10.0), source="channel_flow", collisions=collisions)


def write_h5md(traj: Trajectory, path, *, step_interval: int = 1) -> None:
    """Write ``traj`` as a minimal hopperhet H5MD 1.1 file (see the issue's layout).

    position/velocity as time-dependent elements, present (i8), reinsertions (i32, 0/1) and,
    when the trajectory has them, collisions (i64) as observables, diameter, and
    ``/parameters/analysis_region`` when ``traj.region`` is set.
    """
    from hopperhet.io.hdf5 import write_tree

    step = np.arange(traj.n_frames, dtype=np.int64) * step_interval
    datasets = {}

    def element(where, value):
        datasets.update({f"{where}/step": step, f"{where}/time": traj.times, f"{where}/value": value})

    element("particles/disks/position", traj.positions)
    if traj.velocities is not None:
        element("particles/disks/velocity", traj.velocities)
    if traj.diameters is not None:
        datasets["particles/disks/diameter"] = traj.diameters
    element("observables/disks/present", traj.present_mask().astype(np.int8))
    element("observables/disks/reinsertions", traj.reinserted_mask().astype(np.int32))
    if traj.collisions is not None:
        element("observables/disks/collisions", traj.collisions)
    if traj.region is not None:
        datasets["parameters/analysis_region"] = np.asarray(traj.region, dtype=np.float64)
    attrs = {"h5md": {"version": np.array([1, 1], dtype=np.int32)},
             "h5md/author": {"name": "hopperhet.analysis.synthetic"},
             "h5md/creator": {"name": "hopperhet", "version": "0"},
             "particles/disks": {}, "observables/disks": {}, "parameters": {}}
    write_tree(path, datasets, attrs)
