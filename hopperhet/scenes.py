"""Scenes: from a :class:`~hopperhet.config.SimulationConfig` to geometry, disks and a start state.

A :class:`Scene` holds what the engine and the output need: the engine specification, the
species, diameters and masses, the initial positions and velocities, and (for the hopper)
the default analysis region.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from hopperhet import rng
from hopperhet.config import ConfigError, SimulationConfig
from hopperhet.engine.boundary import MIN_PERIODIC_CELLS
from hopperhet.engine.engine import EngineSpec
from hopperhet.geometry import SceneGeometry, box_geometry, funnel_height, hopper_geometry
from hopperhet.placement import fill_box, place_disks, species_and_diameters


@dataclass(frozen=True)
class Scene:
    """Engine spec, per-disk constants [N] and the state at t = 0 (pos, vel [N, 2])."""

    spec: EngineSpec
    species: np.ndarray
    diameter: np.ndarray
    mass: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    analysis_region: tuple[float, float, float, float] | None = None

    @property
    def geometry(self) -> SceneGeometry:
        return self.spec.geometry


#: The event families of each scene (hopperhet.engine.kernels.FAMILIES), in the order prediction
#: asks them: the cell exit first (its time bounds the reach that prunes walls, corners and the
#: outlet), pairs last.  A new event type is a module in hopperhet/engine/events/ named here.
HOPPER_EVENTS = ("cell", "wall", "corner", "outlet", "pair")
BOX_EVENTS = ("cell", "wall", "pair")
PERIODIC_BOX_EVENTS = ("cell", "pair")  # box.periodic = "xy": no walls


def build_scene(config: SimulationConfig, *, general: bool = False) -> Scene:
    """Build the scene named by ``config.scene``; ``general`` compiles every feature in."""
    p = config.particles
    species, diameter = species_and_diameters(p.n, p.d_small, p.d_large, p.fraction_small, config.run.seed)
    mass = (diameter / p.d_small) ** p.mass_exponent
    if config.scene == "box":
        geometry, pos, vel = _box(config, diameter)
        region = None
        events = BOX_EVENTS if geometry.walls else PERIODIC_BOX_EVENTS
    else:
        geometry, pos, vel, region = _hopper(config, diameter)
        events = HOPPER_EVENTS
    c = config.collisions
    h = config.hopper
    spec = EngineSpec(
        geometry=geometry, radius=0.5 * diameter, mass=mass, gravity=config.gravity,
        mu=c.mu, mu_wall=c.mu_wall, wall_normal_restitution=c.wall_normal_restitution, v_cut=c.v_cut,
        v_min_wall=c.v_min_wall, v_min_pair=c.v_min_pair, p_reflect=h.p_reflect, insert_height=h.insert_height,
        keep_exit_velocity=h.keep_exit_velocity, seed=config.run.seed, zeno_events=config.run.zeno_events,
        cell_capacity=config.run.cell_capacity, sort_disks=config.run.sort_disks,
        general=general, events=events,
    )
    return Scene(spec, species, diameter, mass, pos, vel, region)


def _initial_velocities(n: int, speed: float, seed: int) -> np.ndarray:
    return speed * rng.normal(seed, rng.STREAM_VELOCITY, np.arange(2 * n)).reshape(n, 2)


def _box(config: SimulationConfig, diameter: np.ndarray):
    """The box and its disks at exactly ``box.area_fraction``: the disks fill the box (``height``
    0) or its lower part of height area / (area_fraction width), on :func:`fill_box`'s lattice
    (``width`` 0: the square box's width).
    A lower part thinner than the largest disk (a few disks in a tall box) is one disk tall, so
    those disks sit in one row at a lower fraction."""
    b = config.box
    area = float(np.sum(np.pi * diameter**2 / 4.0))
    if b.width == 0.0:  # square: the width at which the disks fill a box as tall as it is wide
        b = replace(b, width=math.sqrt(area / b.area_fraction))
    fill = area / (b.area_fraction * b.width)
    height = fill if b.height == 0.0 else b.height
    if fill > height * (1.0 + 1e-12):
        raise ConfigError("box.height", b.height, f"at least {fill:.6g} (the height that holds {len(diameter)} disks "
                                                  f"at area fraction {b.area_fraction:g} in a {b.width:g}-wide box), "
                                                  "or 0 for that height")
    periodic = b.periodic_axes
    d_max = float(np.max(diameter, initial=0.0))
    for axis, key, extent in ((0, "box.width", b.width), (1, "box.height", height)):
        if periodic[axis] and extent < MIN_PERIODIC_CELLS * d_max * (1.0 + 1e-9):
            raise ConfigError(key, getattr(config.box, key[4:]),
                              f"a length of at least {MIN_PERIODIC_CELLS} largest diameters "
                              f"({MIN_PERIODIC_CELLS * d_max * (1.0 + 1e-9):.6g} d_s) along a periodic direction "
                              f"(this box is {extent:g} long there)")
    if b.height > 0.0:
        fill = min(max(fill, float(np.max(diameter, initial=0.0))), height)
    try:
        pos = fill_box(b.width, min(fill, height), diameter, config.run.seed)
    except ValueError as exc:
        raise ConfigError("box.area_fraction", b.area_fraction,
                          f"an area fraction these disks can be placed at in a {b.width:g}-wide box ({exc}); "
                          "lower it, or change box.width or particles.n") from None
    geometry = box_geometry(b.width, height, periodic)
    return geometry, pos, _initial_velocities(len(diameter), b.initial_speed, config.run.seed)


#: Narrowest channel, in largest diameters: 2 d_max margins on each side leave 2 d_max for region A.
MIN_WIDTH_DIAMETERS = 6.0


def _hopper(config: SimulationConfig, diameter: np.ndarray):
    h = config.hopper
    d_max = float(np.max(diameter))
    if h.opening <= 0 or h.opening >= h.width:
        raise ConfigError("hopper.opening", h.opening, f"a width in (0, {h.width:g}) (below the channel width)")
    if h.width < MIN_WIDTH_DIAMETERS * d_max:
        raise ConfigError("hopper.width", h.width, f"at least {MIN_WIDTH_DIAMETERS:g} largest diameters "
                          f"({MIN_WIDTH_DIAMETERS * d_max:g}), so that an analysis region fits 2 d from each wall")
    hf = funnel_height(h.width, h.opening, h.funnel_angle)
    provisional = hopper_geometry(h.width, h.opening, h.funnel_angle, top=1e9)
    try:
        pos = place_disks(provisional, diameter, h.initial_packing, config.run.seed, y0=0.0)
    except ValueError as exc:
        raise ConfigError("hopper.initial_packing", h.initial_packing, f"a packing the hopper can hold ({exc})") from None
    fill_top = float(np.max(pos[:, 1]))
    # grid top: room for the insertion line above the fill, rounded up to a multiple of 4 d_max so
    # that nearby openings give the same grid (and reuse compiled kernels, hopperhet.engine.pool);
    # cells of the top row extend upward without bound, and the channel walls are whole lines
    step = 4.0 * d_max
    top = step * math.ceil((fill_top + h.insert_height + 4.0 * d_max) / step)
    geometry = hopper_geometry(h.width, h.opening, h.funnel_angle, top=top)
    vel = np.zeros_like(pos)
    # default analysis region (MODEL.md): ~2 d from the walls, above the funnel, below the surface
    # of the settled pile (denser than the loose initial fill), see settled_surface
    x_margin = 2.0 * d_max
    y0 = hf + 2.0 * d_max
    surface = min(fill_top, settled_surface(config, diameter))
    y1 = max(y0 + 2.0 * d_max, surface - 4.0 * d_max)
    region = (-0.5 * h.width + x_margin, 0.5 * h.width - x_margin, y0, y1)
    return geometry, pos, vel, region


def total_energy(scene: Scene, pos: np.ndarray, vel: np.ndarray, present: np.ndarray, gravity: float):
    """(kinetic, potential) energy of the present disks (m_s d_s g units)."""
    m = scene.mass * (present != 0)
    kinetic = float(np.sum(0.5 * m * np.einsum("ij,ij->i", vel, vel)))
    potential = float(np.sum(m * gravity * np.where(present != 0, pos[:, 1], 0.0)))
    return kinetic, potential


#: Packing fraction of the flowing pile used to place the default analysis region (*assumed*;
#: the run's flow-based region replaces it, see hopperhet.simulation.write_flow_analysis).
SETTLED_PACKING = 0.8


def settled_surface(config: SimulationConfig, diameter: np.ndarray, packing: float = SETTLED_PACKING) -> float:
    """Height of the free surface when the disks fill the funnel and channel at ``packing``."""
    h = config.hopper
    hf = funnel_height(h.width, h.opening, h.funnel_angle)
    need = float(np.sum(np.pi * np.asarray(diameter) ** 2 / 4.0)) / packing
    funnel_area = 0.5 * (h.width + h.opening) * hf
    if need <= funnel_area:  # the pile ends inside the funnel: width grows linearly with height
        slope = 2.0 / math.tan(math.radians(h.funnel_angle))
        return (-h.opening + math.sqrt(h.opening ** 2 + 2.0 * slope * need)) / slope
    return hf + (need - funnel_area) / h.width


def funnel_top(config: SimulationConfig) -> float:
    h = config.hopper
    return funnel_height(h.width, h.opening, h.funnel_angle)


def hopper_capacity_ok(config: SimulationConfig) -> bool:
    return math.isfinite(funnel_top(config))
