"""Overlap-free initial placement of bidisperse disks on a jittered triangular lattice.

Sites are laid row by row from the bottom of a region, keeping those whose disk clears
every wall.  Mixed placement (species assigned at random) reaches area fractions up to
about 0.76 for the paper's 1 : 1.2 disks; above that the species are layered (large disks
below, small above) on lattices of their own spacing, which reaches about 0.9.  Jitter is
bounded so that no two disks can overlap: neighbours sit a lattice spacing a >= d_max
apart and each moves at most (a - d_max) / (2 sqrt 2) per axis... times 0.9.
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
