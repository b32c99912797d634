"""Scene geometry: straight walls, convex corners, the outlet line and the cell-grid extent.

Geometry is kept apart from physics: this module only says where the boundaries are.
Coordinates are in units of the small diameter d_s.

A :class:`Wall` is a line through ``point`` with unit ``normal`` pointing into the domain.
A bounded wall is a ray starting at ``point`` and running along ``direction``: a contact
counts only where the contact point lies on the ray; beyond its start the corner (a
zero-radius obstacle at ``point``) takes over.  An unbounded wall is the whole line.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Wall:
    point: tuple[float, float]
    normal: tuple[float, float]
    direction: tuple[float, float] = (0.0, 0.0)
    bounded: bool = False

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Signed distance of points ``xy`` [..., 2] from the wall line (positive inside)."""
        return (np.asarray(xy)[..., 0] - self.point[0]) * self.normal[0] + (
            np.asarray(xy)[..., 1] - self.point[1]
        ) * self.normal[1]


@dataclass(frozen=True)
class Outlet:
    """The opening: centres crossing ``y`` downward with x in [x0, x1] leave or are reflected."""

    x0: float
    x1: float
    y: float


@dataclass(frozen=True)
class SceneGeometry:
    """Boundaries of a scene and the rectangle [lo, hi] covered by the cell grid.

    Cells in the outermost rows and columns extend to infinity, so a disk that strays
    beyond [lo, hi] by round-off (or flies above the grid) stays in the grid.

    ``periodic`` (x, y): a periodic direction has no walls; [lo, hi] along it is one period,
    and a centre leaving it through one side enters through the other
    (:meth:`period` gives the lengths).
    """

    walls: tuple[Wall, ...]
    corners: tuple[tuple[float, float], ...]
    lo: tuple[float, float]
    hi: tuple[float, float]
    outlet: Outlet | None = None
    periodic: tuple[bool, bool] = (False, False)

    def period(self) -> tuple[float, float]:
        """Length of each periodic direction (0 for a direction that is not periodic)."""
        return tuple(float(self.hi[k] - self.lo[k]) if self.periodic[k] else 0.0 for k in range(2))

    def inside(self, xy: np.ndarray, radius: np.ndarray | float = 0.0) -> np.ndarray:
        """True where a disk of ``radius`` at ``xy`` [n, 2] is clear of every wall and corner."""
        xy = np.asarray(xy, dtype=float)
        radius = np.broadcast_to(np.asarray(radius, dtype=float), xy.shape[:1])
        ok = np.ones(xy.shape[0], dtype=bool)
        for w in self.walls:
            d = w.distance(xy)
            if w.bounded:
                s = (xy[:, 0] - w.point[0]) * w.direction[0] + (xy[:, 1] - w.point[1]) * w.direction[1]
                ok &= (d >= radius) | (s < 0)
            else:
                ok &= d >= radius
        for c in self.corners:
            ok &= np.hypot(xy[:, 0] - c[0], xy[:, 1] - c[1]) >= radius
        return ok


def box_geometry(width: float, height: float, periodic: tuple[bool, bool] = (False, False)) -> SceneGeometry:
    """Rectangle [0, width] x [0, height]: walls on every side but the ``periodic`` (x, y) ones."""
    walls = ()
    if not periodic[1]:
        walls += (Wall((0.0, 0.0), (0.0, 1.0)), Wall((0.0, height), (0.0, -1.0)))
    if not periodic[0]:
        walls += (Wall((0.0, 0.0), (1.0, 0.0)), Wall((width, 0.0), (-1.0, 0.0)))
    return SceneGeometry(walls=walls, corners=(), lo=(0.0, 0.0), hi=(width, height), periodic=tuple(periodic))


def funnel_height(width: float, opening: float, angle_deg: float) -> float:
    """Height of the funnel top above the opening: (W - D)/2 tan(angle)."""
    return 0.5 * (width - opening) * math.tan(math.radians(angle_deg))


def hopper_geometry(width: float, opening: float, angle_deg: float, top: float) -> SceneGeometry:
    """Vertical channel |x| <= W/2 above a symmetric funnel ending at the opening |x| < D/2, y = 0.

    The funnel walls are rays from the opening edges (the two convex corners) outward and
    up at ``angle_deg`` to the horizontal; past the channel walls they lie outside the
    domain, so they need no far end.  The channel walls are whole vertical lines (below
    the funnel top they lie outside the domain too).  ``top`` is the grid's upper edge.
    """
    a = math.radians(angle_deg)
    c, s = math.cos(a), math.sin(a)
    half_w, half_d = 0.5 * width, 0.5 * opening
    walls = (
        Wall((half_d, 0.0), (-s, c), (c, s), bounded=True),  # right funnel wall
        Wall((-half_d, 0.0), (s, c), (-c, s), bounded=True),  # left funnel wall
        Wall((-half_w, 0.0), (1.0, 0.0)),  # left channel wall
        Wall((half_w, 0.0), (-1.0, 0.0)),  # right channel wall
    )
    return SceneGeometry(
        walls=walls,
        corners=((half_d, 0.0), (-half_d, 0.0)),
        lo=(-half_w, 0.0),
        hi=(half_w, top),
        outlet=Outlet(-half_d, half_d, 0.0),
    )
