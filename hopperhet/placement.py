"""Overlap-free initial placement of bidisperse disks on a jittered triangular lattice.

Two placements:

* :func:`place_disks` (the hopper's fill): sites laid row by row from the bottom of a region
  at the spacing of the requested area fraction, keeping those whose disk clears every wall,
  so the region's top ends where the disks run out.
* :func:`fill_box` (the box scene): a lattice stretched to fill a given rectangle exactly,
  so the box holds its disks at exactly the requested area fraction, or a ValueError when
  no lattice of that size keeps them apart.

Mixed placement (species assigned at random) reaches area fractions up to about 0.76 for
the paper's 1 : 1.2 disks; above that the species are layered (large disks below, small
above) on lattices of their own spacing, which reaches about 0.9.  Jitter is bounded so that
no two disks can overlap: neighbours sit a lattice spacing a >= d_max apart and each moves
at most (a - d_max) / (2 sqrt 2) per axis... times 0.9.
"""
from __future__ import annotations

import math

import numpy as np

from hopperhet import rng
from hopperhet.geometry import SceneGeometry

HEX_PACKING = math.pi / (2.0 * math.sqrt(3.0))  # 0.9069: touching disks on a triangular lattice


def species_and_diameters(n: int, d_small: float, d_large: float, fraction_small: float, seed: int):
    """Species (0 small, 1 large) [n] with exactly round(n * fraction_small) small disks, shuffled."""
    n_small = int(round(n * fraction_small))
    keys = rng.uniform(seed, rng.STREAM_SPECIES, np.arange(n))
    order = np.argsort(keys, kind="stable")
    species = np.ones(n, dtype=np.int32)
    species[order[:n_small]] = 0
    diameter = np.where(species == 0, d_small, d_large).astype(np.float64)
    return species, diameter


def lattice_sites(geometry: SceneGeometry, spacing: float, clearance: float, y0: float, count: int,
                  y_max: float = math.inf) -> np.ndarray:
    """Up to ``count`` triangular-lattice sites [k, 2] inside the grid's x-range from y0 upward
    whose disks of radius ``clearance`` clear every wall; rows of height spacing*sqrt(3)/2."""
    x_lo, x_hi = geometry.lo[0], geometry.hi[0]
    row_h = spacing * math.sqrt(3.0) / 2.0
    sites: list[np.ndarray] = []
    total, row = 0, 0
    while total < count:
        y = y0 + row * row_h
        if y > y_max or y > geometry.hi[1]:
            break
        offset = 0.5 * spacing if row % 2 else 0.0
        xs = np.arange(x_lo + clearance + offset, x_hi - clearance + 1e-12, spacing)
        pts = np.column_stack([xs, np.full_like(xs, y)])
        pts = pts[geometry.inside(pts, clearance)]
        sites.append(pts)
        total += len(pts)
        row += 1
    out = np.concatenate(sites) if sites else np.zeros((0, 2))
    return out[:count]


def place_disks(geometry: SceneGeometry, diameter: np.ndarray, area_fraction: float, seed: int,
                y0: float | None = None, y_max: float = math.inf) -> np.ndarray:
    """Positions [n, 2] of disks with ``diameter`` [n] at roughly ``area_fraction``, no overlap.

    Raises ValueError when the region cannot hold them.
    """
    n = len(diameter)
    d_max = float(np.max(diameter))
    mean_area = float(np.mean(np.pi * diameter**2 / 4.0))
    spacing = math.sqrt(mean_area / (area_fraction * math.sqrt(3.0) / 2.0))
    base = geometry.lo[1] if y0 is None else y0
    pos = np.empty((n, 2))
    if spacing >= d_max * 1.001:
        jitter = 0.9 * (spacing - d_max) / (2.0 * math.sqrt(2.0))
        sites = lattice_sites(geometry, spacing, 0.5 * d_max + jitter, base + 0.5 * d_max + jitter, n, y_max)
        if len(sites) < n:
            raise ValueError(f"only {len(sites)} of {n} disks fit at area fraction {area_fraction}")
        pos[:] = sites  # row order: disks near in space are near in memory (species are already random)
        u = rng.uniform(seed, rng.STREAM_JITTER, np.arange(2 * n)).reshape(n, 2)
        pos += (2.0 * u - 1.0) * jitter
        return pos
    # layered: large disks at the bottom on their own lattice, small ones above
    k = math.sqrt(HEX_PACKING / area_fraction)
    if k < 1.0 + 1e-6:
        raise ValueError(f"area fraction {area_fraction} exceeds the layered-lattice limit {HEX_PACKING / (1 + 1e-6)**2:.4f}")
    y = base
    for d in sorted(set(diameter.tolist()), reverse=True):
        idx = np.flatnonzero(diameter == d)
        a = d * k
        jitter = 0.9 * (a - d) / (2.0 * math.sqrt(2.0))
        sites = lattice_sites(geometry, a, 0.5 * d_max + jitter, y + 0.5 * d_max + jitter, len(idx), y_max)
        if len(sites) < len(idx):
            raise ValueError(f"only {len(sites)} of {len(idx)} disks of diameter {d} fit at area fraction {area_fraction}")
        u = rng.uniform(seed, rng.STREAM_JITTER, np.arange(2 * len(idx)) + int(d * 1e6)).reshape(-1, 2)
        pos[idx] = sites + (2.0 * u - 1.0) * jitter
        y = float(np.max(sites[:, 1])) + 0.5 * (d_max + d) + 2 * jitter
    return pos


def stretched_lattice(n: int, x0: float, x1: float, y0: float, y1: float) -> tuple[np.ndarray, float]:
    """The n sites [n, 2] of the triangular-type lattice that spans [x0, x1] x [y0, y1] (its
    outer sites on the edges) with the largest nearest-site distance, and that distance.

    ny rows, row spacing ay = (y1 - y0) / (ny - 1), odd rows shifted by half a column, in one
    of two forms: every row of nx sites, column spacing ax = (x1 - x0) / (nx - 1/2) ("equal
    rows"); or rows of nx and nx - 1 sites alternating, ax = (x1 - x0) / (nx - 1), so that the
    shifted rows also end half a column inside ("alternate rows", denser in narrow boxes).
    One row of nx sites has ax = (x1 - x0) / (nx - 1).  The nearest-site distance is
    min(ax, sqrt(ax^2 / 4 + ay^2), 2 ay) (along a row, to the next row, to the same column two
    rows on, where there are such); of every ny and both forms, each with the fewest columns
    that hold n, the largest distance is chosen (fewer rows, then equal rows, on a tie).  The n
    sites are spread evenly over the lattice's sites in row order, so the vacancies are too.
    An axis of zero length holds one site across it.
    """
    if n < 1:
        return np.zeros((0, 2)), math.inf
    w, h = max(x1 - x0, 0.0), max(y1 - y0, 0.0)
    ny = np.arange(1, n + 1, dtype=np.float64)
    half = np.floor(ny / 2)
    nx_eq = np.ceil(n / ny)
    nx_alt = np.ceil((n + half) / ny)
    with np.errstate(divide="ignore", invalid="ignore"):
        ay = np.where(ny > 1, h / (ny - 1), math.inf)
        two_ay = np.where(ny > 2, 2.0 * ay, math.inf)
        one_row = np.where(nx_eq > 1, w / (nx_eq - 1), math.inf)
        ax_eq = np.where(ny > 1, w / (nx_eq - 0.5), one_row)
        ax_alt = np.where((ny > 1) & (nx_alt > 1), w / (nx_alt - 1), 0.0)

        def gap(ax):
            return np.where(ny > 1, np.minimum(np.minimum(ax, np.sqrt(0.25 * ax * ax + ay * ay)), two_ay), ax)

        gaps = np.stack([gap(ax_eq), gap(ax_alt)])
    form, best = np.unravel_index(int(np.argmax(gaps.T.ravel())), (n, 2))[::-1]
    a = float(gaps[form, best])
    rows = int(ny[best])
    cols = int((nx_eq, nx_alt)[form][best])
    ax = float((ax_eq, ax_alt)[form][best])
    r = np.repeat(np.arange(rows), [cols - (form == 1 and k % 2 == 1) for k in range(rows)])
    c = np.concatenate([np.arange(cols - (form == 1 and k % 2 == 1)) for k in range(rows)])
    if rows > 1:
        x = x0 + (c + 0.5 * (r % 2)) * ax
        y = y0 + r * float(ay[best])
    else:
        x = x0 + c * ax if cols > 1 else np.full(c.shape, 0.5 * (x0 + x1))
        y = np.full(c.shape, 0.5 * (y0 + y1))
    keep = (np.arange(n) * len(r)) // n
    return np.column_stack([x, y])[keep], a


def _fill_band(n: int, d: float, width: float, y_lo: float, y_hi: float) -> tuple[np.ndarray, float] | None:
    """n sites for disks of diameter up to d in [0, width] x [y_lo, y_hi] and their jitter, or
    None when the stretched lattice puts two closer than d."""
    def lattice(j):
        m = 0.5 * d + j
        return stretched_lattice(n, m, width - m, y_lo + m, y_hi - m)

    if width < d or y_hi - y_lo < d:
        return None
    sites, a = lattice(0.0)
    if not a >= d * 1.001:
        return None
    # the margins d/2 + jitter must leave a span on both axes (a loose lattice of few disks
    # would otherwise jitter them past the walls)
    jitter = min(0.9 * (a - d) / (2.0 * math.sqrt(2.0)), 0.5 * (min(width, y_hi - y_lo) - d))
    for _ in range(60):  # the margins take the jitter from the span: shrink it until the lattice keeps it
        sites_j, a_j = lattice(jitter)
        if a_j - 2.0 * math.sqrt(2.0) * jitter >= d * (1.0 + 1e-9):
            return sites_j, jitter
        jitter *= 0.5
    return sites, 0.0


def fill_box(width: float, height: float, diameter: np.ndarray, seed: int) -> np.ndarray:
    """Positions [n, 2] of disks with ``diameter`` [n] filling the box [0, width] x [0, height]
    (walls on its four sides), no overlap, on :func:`stretched_lattice` sites with bounded
    jitter: the disks' area over the box's is exactly the area fraction the box was sized for.

    Mixed species (in index order, already random) where a lattice keeps every pair d_max
    apart; else layered, the largest disks at the bottom, each species in a band of its own
    whose height is chosen so that both lattices are equally loose relative to their diameter.
    Raises ValueError, saying how close the best lattice came, when neither fits.
    """
    diameter = np.asarray(diameter, dtype=np.float64)
    n = len(diameter)
    if n == 0:
        return np.zeros((0, 2))
    d_max = float(diameter.max())
    if min(width, height) < d_max:
        raise ValueError(f"a {width:g} x {height:g} box is narrower than its largest disk ({d_max:g})")
    u = rng.uniform(seed, rng.STREAM_JITTER, np.arange(2 * n)).reshape(n, 2)
    mixed = _fill_band(n, d_max, width, 0.0, height)
    if mixed is not None:
        sites, jitter = mixed
        return sites + (2.0 * u - 1.0) * jitter
    sizes = sorted(set(diameter.tolist()), reverse=True)
    mixed_looseness = stretched_lattice(n, 0.5 * d_max, width - 0.5 * d_max, 0.5 * d_max,
                                        height - 0.5 * d_max)[1] / d_max

    def refuse(looseness):
        raise ValueError(f"{n} disks do not fit apart in a {width:g} x {height:g} box: the loosest lattice "
                         f"that fills it puts neighbours {looseness:.4f} diameters apart (1.001 needed)")

    if len(sizes) != 2:  # one size: nothing to layer (more than two: not this placement's)
        refuse(mixed_looseness)
    groups = [np.flatnonzero(diameter == d) for d in sizes]
    area = [len(g) * math.pi * d * d / 4.0 for g, d in zip(groups, sizes)]

    def looseness(split):  # each band's nearest-site distance over its diameter (0: thinner than a disk)
        lo = hi = 0.0
        if split >= sizes[0]:
            lo = stretched_lattice(len(groups[0]), 0.5 * sizes[0], width - 0.5 * sizes[0], 0.5 * sizes[0],
                                   split - 0.5 * sizes[0])[1] / sizes[0]
        if height - split >= sizes[1]:
            hi = stretched_lattice(len(groups[1]), 0.5 * sizes[1], width - 0.5 * sizes[1], split + 0.5 * sizes[1],
                                   height - 0.5 * sizes[1])[1] / sizes[1]
        return lo, hi

    a, b = 0.0, height
    split = height * area[0] / (area[0] + area[1])
    for _ in range(60):  # bisection on the band boundary: the lower band's looseness grows with it
        lo, hi = looseness(split)
        if lo < hi:
            a = split
        else:
            b = split
        split = 0.5 * (a + b)
    pos = np.empty((n, 2))
    for g, d, (y_lo, y_hi) in zip(groups, sizes, ((0.0, split), (split, height))):
        band = _fill_band(len(g), d, width, y_lo, y_hi)
        if band is None:
            refuse(max(mixed_looseness, min(looseness(split))))
        sites, jitter = band
        pos[g] = sites + (2.0 * u[g] - 1.0) * jitter
    return pos
