"""The analysis region A: a rectangle (x0, x1, y0, y1) and the heuristic that finds one.

MODEL.md: A lies in the vertical channel, away from the funnel, the free surface and the
walls (about 2 d from each wall), where the time-averaged v_y, granular temperature and area
fraction are uniform within stated tolerances (:class:`RegionTolerances`).  The
simulator may store one in the run file (``/parameters/analysis_region``); otherwise
:func:`region_from_flow` estimates it from the record, and the user can always override it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Region = tuple[float, float, float, float]


def validate_region(region) -> Region:
    """Return ``region`` as a float 4-tuple (x0, x1, y0, y1); ValueError unless x0 < x1, y0 < y1, finite."""
    try:
        values = tuple(float(v) for v in region)
    except (TypeError, ValueError):
        raise ValueError(f"region {region!r} must be four numbers x0, x1, y0, y1") from None
    if len(values) != 4:
        raise ValueError(f"region {region!r} must be four numbers x0, x1, y0, y1; got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"region {values} must be finite")
    x0, x1, y0, y1 = values
    if not (x0 < x1 and y0 < y1):
        raise ValueError(f"region {values} must have x0 < x1 and y0 < y1")
    return values


def in_region(positions: np.ndarray, region: Region) -> np.ndarray:
    """Closed-rectangle membership: [..., 2] positions -> [...] bool (NaN -> False)."""
    x0, x1, y0, y1 = region
    x, y = positions[..., 0], positions[..., 1]
    with np.errstate(invalid="ignore"):
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def region_side_lengths(region: Region) -> tuple[float, float]:
    """(L_x, L_y) = (x1 - x0, y1 - y0)."""
    x0, x1, y0, y1 = region
    return x1 - x0, y1 - y0


def region_from_flow(traj, *, velocity_source: str = "auto", **options) -> Region:
    """Estimate region A from a :class:`~hopperhet.analysis.trajectory.Trajectory`.

    Disk velocities as in the analysis (recorded, else finite differences); d = the median
    diameter (1 if unknown); ``options`` go to :func:`region_from_profile`.
    """
    from .flow import disk_velocities

    vel, valid = disk_velocities(traj.positions, traj.times, traj.present_mask(), traj.reinserted_mask(),
                                 traj.velocities, velocity_source)
    d = 1.0 if traj.diameters is None else float(np.median(traj.diameters))
    return region_from_profile(traj.positions, vel, valid, diameter=d, diameters=traj.diameters, **options)[0]


@dataclass(frozen=True)
class RegionTolerances:
    """What a region A must satisfy (MODEL.md "Analysis"; the regime criteria of the README).

    Each row of A (bins of ``bin_height`` d over A's x band) must have its time-averaged v_y,
    granular temperature and area fraction within ``v_y``, ``temperature`` and
    ``area_fraction`` (relative) of the median over A's rows, and A must lie at least
    ``margin`` d below the free surface and above the funnel.
    """

    v_y: float = 0.10
    temperature: float = 0.25
    area_fraction: float = 0.03
    margin: float = 5.0
    bin_height: float = 2.0

    def __post_init__(self):
        for name in ("v_y", "temperature", "area_fraction", "margin", "bin_height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0) or (name == "bin_height" and v <= 0):
                raise ValueError(f"region tolerance {name} = {v!r}: expected a finite number >= 0 (bin_height > 0)")


@dataclass(frozen=True)
class Profile:
    """Time-averaged rows of the channel over an x band [x0, x1] (one row per ``y_edges`` bin).

    ``count`` samples (disk-frames) per row; ``v_y`` their mean v_y; ``temperature`` the
    granular temperature <|v - <v>_row|^2> / 2 (fluctuations about the row's time-averaged
    velocity); ``area_fraction`` the disks' area with centres in the row over the row's area,
    per frame; ``full`` rows whose disks reach within d of both walls (not the funnel);
    ``surface`` the top of the highest row at >= half the densest row's area fraction;
    ``funnel_top`` the bottom of the lowest full-width row (NaN when not found).
    """

    x0: float
    x1: float
    y_edges: np.ndarray
    count: np.ndarray
    v_y: np.ndarray
    temperature: np.ndarray
    area_fraction: np.ndarray
    full: np.ndarray
    surface: float
    funnel_top: float

    def to_dict(self) -> dict:
        return {"x_band": [self.x0, self.x1], "y_edges": self.y_edges, "count": self.count, "v_y": self.v_y,
                "temperature": self.temperature, "area_fraction": self.area_fraction,
                "full_width": self.full.astype(np.int8), "surface": self.surface, "funnel_top": self.funnel_top}


def flow_profile(positions: np.ndarray, velocities: np.ndarray, valid: np.ndarray, diameters: np.ndarray | None,
                 *, x0: float, x1: float, y_edges: np.ndarray, diameter: float = 1.0) -> Profile:
    """The :class:`Profile` of the samples ``valid`` [F, N] (positions, velocities [F, N, 2])."""
    n_frames = positions.shape[0]
    pos = positions[valid]
    vel = velocities[valid]
    diam = np.broadcast_to(np.ones(positions.shape[1]) if diameters is None else diameters, valid.shape)[valid]
    x_min, x_max = float(pos[:, 0].min()), float(pos[:, 0].max())
    nb = len(y_edges) - 1
    b = np.searchsorted(y_edges, pos[:, 1], side="right") - 1
    inside = (b >= 0) & (b < nb)
    band = inside & (pos[:, 0] >= x0) & (pos[:, 0] <= x1)
    bb = b[band]
    count = np.bincount(bb, minlength=nb).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        vx = np.bincount(bb, weights=vel[band, 0], minlength=nb) / count
        vy = np.bincount(bb, weights=vel[band, 1], minlength=nb) / count
        fluct = (vel[band, 0] - vx[bb]) ** 2 + (vel[band, 1] - vy[bb]) ** 2
        temp = 0.5 * np.bincount(bb, weights=fluct, minlength=nb) / count
    area = np.bincount(bb, weights=0.25 * math.pi * diam[band] ** 2, minlength=nb)
    phi = area / (n_frames * (x1 - x0) * np.diff(y_edges))
    xlo = np.full(nb, np.inf)
    xhi = np.full(nb, -np.inf)
    np.minimum.at(xlo, b[inside], pos[inside, 0])
    np.maximum.at(xhi, b[inside], pos[inside, 0])
    full = (xlo <= x_min + diameter) & (xhi >= x_max - diameter)
    dense = np.flatnonzero(phi >= 0.5 * phi.max()) if np.any(phi > 0) else np.zeros(0, int)
    surface = float(y_edges[dense[-1] + 1]) if dense.size else math.nan
    full_idx = np.flatnonzero(full & (count > 0))
    funnel = float(y_edges[full_idx[0]]) if full_idx.size else math.nan
    return Profile(float(x0), float(x1), np.asarray(y_edges, dtype=np.float64), count.astype(np.int64), vy, temp,
                   phi, full, surface, funnel)


def column_deviation(positions: np.ndarray, velocities: np.ndarray, valid: np.ndarray, region: Region,
                     column: float) -> float:
    """The largest relative deviation of the time-averaged v_y of ``region``'s columns (width
    ``column``, from x0; the last one may be narrower) from their median: residual shear."""
    x0, x1, y0, y1 = region
    pos, vel = positions[valid], velocities[valid]
    inside = (pos[:, 0] >= x0) & (pos[:, 0] <= x1) & (pos[:, 1] >= y0) & (pos[:, 1] <= y1)
    n_col = max(1, int(math.ceil((x1 - x0) / column - 1e-9)))
    k = np.clip(((pos[inside, 0] - x0) // column).astype(np.int64), 0, n_col - 1)
    counts = np.bincount(k, minlength=n_col)
    if not (counts > 0).any():
        return math.nan
    vy = np.bincount(k, weights=vel[inside, 1], minlength=n_col)[counts > 0] / counts[counts > 0]
    return _deviation(vy)


def _deviation(values: np.ndarray) -> float:
    ref = float(np.median(values))
    return float(np.max(np.abs(values - ref)) / abs(ref)) if ref != 0 else math.inf


def check_region(profile: Profile, region: Region, tol: RegionTolerances, *, v_y_columns: float | None = None) -> dict:
    """The checks of ``region`` (its rows in ``profile``): each quantity's largest relative
    deviation from its median over the rows, the margins (d) to the free surface and the
    funnel, and which checks passed (``failed`` lists the names of those that did not).
    ``v_y_columns``: the :func:`column_deviation` of the region, checked against the v_y
    tolerance (residual shear across the flow)."""
    x0, x1, y0, y1 = region
    mid = 0.5 * (profile.y_edges[:-1] + profile.y_edges[1:])
    rows = (mid >= y0) & (mid <= y1) & (profile.count > 0)
    out: dict = {"tolerances": {"v_y": tol.v_y, "temperature": tol.temperature, "area_fraction": tol.area_fraction,
                                "margin": tol.margin}}
    failed = []
    for name, values in (("v_y", profile.v_y), ("temperature", profile.temperature),
                         ("area_fraction", profile.area_fraction)):
        dev = _deviation(values[rows]) if rows.any() else math.nan
        out[f"{name}_deviation"] = dev
        if not dev <= getattr(tol, name):
            failed.append(name)
    if v_y_columns is not None:
        out["v_y_columns_deviation"] = v_y_columns
        if not v_y_columns <= tol.v_y:
            failed.append("v_y_columns")
    out["surface_margin"] = profile.surface - y1
    out["funnel_margin"] = y0 - profile.funnel_top
    for name in ("surface_margin", "funnel_margin"):
        if not out[name] >= tol.margin:
            failed.append(name)
    out["failed"] = failed
    out["passed"] = not failed
    return out


def region_from_profile(positions: np.ndarray, velocities: np.ndarray, valid: np.ndarray, *,
                        diameter: float = 1.0, diameters: np.ndarray | None = None, wall_margin: float = 2.0,
                        tolerances: RegionTolerances | None = None, dense_fraction: float = 0.5,
                        uniform: tuple[str, ...] = ("v_y", "temperature", "area_fraction")) -> tuple[Region, Profile]:
    """Estimate the analysis region from a record (documented heuristic, *assumed*): (A, profile).

    Inputs: ``positions`` and ``velocities`` [F, N, 2], ``valid`` [F, N] bool (disk present
    with a known velocity); ``diameter`` d sets the length scale (margins in units of d),
    ``diameters`` [N] the disks' (for the area fraction; 1 if None).

    1. Walls: the channel's side walls are taken at x_min - d/2 and x_max + d/2, from the
       extreme x of all valid disk centres; A spans x0 = wall_lo + wall_margin d to
       x1 = wall_hi - wall_margin d.
    2. The band [x0, x1] is cut into rows of ``tolerances.bin_height`` d (:func:`flow_profile`).
       A row is a candidate when it is *full width* (disks reach within d of both walls:
       not the funnel), *dense* (area fraction >= ``dense_fraction`` of the densest row's:
       not the free surface nor the outlet jet) and at least ``tolerances.margin`` d above
       the funnel's top and below the free surface.
    3. A is the longest contiguous run of candidate rows in which every quantity of
       ``uniform`` (v_y, granular temperature, area fraction) stays within its tolerance of its
       median over the run (:func:`uniform_run`; v_y is not tested where there is no net
       flow, |median| below 1e-12 (x1 - x0)): the same test :func:`check_region` applies.
    4. Across the flow: while the time-averaged v_y of A's columns (``bin_height`` d wide)
       varies by more than the v_y tolerance (:func:`column_deviation`), A sheds a column at
       each side, keeping at least 4 d of width; the rows are then chosen again on the
       narrower band (its temperature and area fraction differ), until the band stays put.

    Raises ValueError when no row qualifies; the message says which condition removed them.
    """
    tol = RegionTolerances() if tolerances is None else tolerances
    pos = positions[valid]
    if pos.shape[0] == 0:
        raise ValueError("no valid disk positions to estimate a region from")
    d = float(diameter)
    x_min, x_max = float(pos[:, 0].min()), float(pos[:, 0].max())
    wall_lo, wall_hi = x_min - d / 2, x_max + d / 2
    x0, x1 = wall_lo + wall_margin * d, wall_hi - wall_margin * d
    if not x0 < x1:
        raise ValueError(f"channel {wall_lo:g}..{wall_hi:g} is too narrow for {wall_margin:g} d wall margins")
    y_min, y_max = float(pos[:, 1].min()), float(pos[:, 1].max())
    h = tol.bin_height * d
    n_bins = max(1, int(math.ceil((y_max - y_min) / h)))
    edges = y_min + h * np.arange(n_bins + 1)
    edges[-1] = max(edges[-1], y_max)
    # rows are chosen on the band, the band narrowed where v_y varies across it, and the rows
    # chosen again on the narrower band, until the band stays put
    for _ in range(int((x1 - x0) / (2 * h)) + 2):
        prof, (y0, y1) = _uniform_rows(positions, velocities, valid, diameters, x0, x1, edges, d, tol, uniform,
                                       dense_fraction)
        if "v_y" not in uniform:
            break
        nx0, nx1 = x0, x1  # shed edge columns, symmetrically, while v_y varies across the band
        while column_deviation(positions, velocities, valid, (nx0, nx1, y0, y1), h) > tol.v_y and \
                nx1 - nx0 - 2 * h >= 4 * d:
            nx0, nx1 = nx0 + h, nx1 - h
        if (nx0, nx1) == (x0, x1):
            break
        x0, x1 = nx0, nx1
    return validate_region((x0, x1, y0, y1)), prof


def _uniform_rows(positions, velocities, valid, diameters, x0, x1, edges, d, tol: RegionTolerances, uniform,
                  dense_fraction) -> tuple[Profile, tuple[float, float]]:
    """(the band's profile, (y0, y1) of its longest uniform run of candidate rows)."""
    prof = flow_profile(positions, velocities, valid, diameters, x0=x0, x1=x1, y_edges=edges, diameter=d)
    phi = prof.area_fraction
    ok = prof.full & (prof.count > 0) & (phi >= dense_fraction * phi.max())
    if not ok.any():
        raise ValueError("no full-width dense part of the channel found")
    if math.isfinite(prof.funnel_top):
        ok &= edges[:-1] >= prof.funnel_top + tol.margin * d - 1e-9
    if math.isfinite(prof.surface):
        ok &= edges[1:] <= prof.surface - tol.margin * d + 1e-9
    if not ok.any():
        raise ValueError(f"no row of the channel lies {tol.margin:g} d from both the funnel (top at "
                         f"{prof.funnel_top:g}) and the free surface (at {prof.surface:g})")
    lo, hi = uniform_run(ok, [getattr(prof, n) for n in uniform], [getattr(tol, n) for n in uniform],
                         skip_zero=[n == "v_y" for n in uniform], scale=1e-12 * (x1 - x0))
    if hi - lo == 0:
        raise ValueError(f"no row is uniform in {', '.join(uniform)} within the tolerances "
                         f"({', '.join(f'{n} {getattr(tol, n):g}' for n in uniform)})")
    return prof, (float(edges[lo]), float(edges[hi]))


def uniform_run(ok: np.ndarray, values: list[np.ndarray], tolerances: list[float], *, skip_zero: list[bool],
                scale: float = 0.0) -> tuple[int, int]:
    """(lo, hi): the first longest run ok[lo:hi] of rows in which each ``values[k]`` lies within
    ``tolerances[k]`` (relative) of its median over the run; ``skip_zero[k]``: a quantity
    whose run median is below ``scale`` in magnitude passes.  (0, 0) if none."""
    n = len(ok)
    best = (0, 0)
    for lo in range(n):
        if not ok[lo]:
            continue
        for hi in range(lo + 1, n + 1):
            if not ok[hi - 1]:
                break
            fine = True
            for v, t, skip in zip(values, tolerances, skip_zero):
                seg = v[lo:hi]
                ref = float(np.median(seg))
                if skip and not abs(ref) > scale:
                    continue
                if not np.max(np.abs(seg - ref)) <= t * abs(ref):
                    fine = False
                    break
            if fine and hi - lo > best[1] - best[0]:
                best = (lo, hi)
    return best


def channel_profile(positions: np.ndarray, velocities: np.ndarray, valid: np.ndarray, region: Region, *,
                    diameter: float = 1.0, diameters: np.ndarray | None = None,
                    tolerances: RegionTolerances | None = None) -> Profile:
    """The :class:`Profile` over ``region``'s x band and the whole height of the record, in rows
    of ``tolerances.bin_height`` d aligned on the region's bottom edge (for :func:`check_region`)."""
    tol = RegionTolerances() if tolerances is None else tolerances
    pos = positions[valid]
    h = tol.bin_height * diameter
    y_min, y_max = float(pos[:, 1].min()), float(pos[:, 1].max())
    y0 = region[2]
    k_lo = int(math.floor((y_min - y0) / h))
    k_hi = int(math.ceil((y_max - y0) / h))
    edges = y0 + h * np.arange(k_lo, max(k_hi, k_lo + 1) + 1)
    return flow_profile(positions, velocities, valid, diameters, x0=region[0], x1=region[1], y_edges=edges,
                        diameter=diameter)
