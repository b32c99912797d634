"""Periodic boundaries of the box scene (hopperhet.engine.boundary): the seam is invisible.

A brute-force event-driven reference over every pair and every image fixes the trajectory of a
small elastic gas; a translated copy of a state runs the translated trajectory; and the
conservation laws (momentum along every periodic direction, the energy balance) hold in
random periodic scenes, elastic or not, with gravity along a wall-bounded direction or without.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hopperhet.config import ConfigError, SimulationConfig
from hopperhet.simulation import Simulation


def _config(*extra):
    return SimulationConfig().with_overrides(['scene="box"', "run.total_time=100", "run.discard_time=0", *extra])


def _run(sim, t_end, dt=0.25):
    """Run the engine to t_end through synchronisations every dt; returns the events run."""
    e, total, t = sim.engine, 0, 0.0
    while t < t_end:
        t = min(t + dt, t_end)
        while True:
            n = e.run(t, 10**7)
            total += n
            if n < 10**7:
                break
        e.synchronise(t)
        e.prepare(t)
    return total


def _minimum_image(d, period):
    return d - period * np.round(d / period)


def brute_force(pos, vel, radius, mass, period, t_end):
    """Elastic hard disks without gravity in a periodic box, every event found by trying every
    pair at every one of its nine images; returns (positions in [0, L), velocities, collisions)."""
    pos, vel = pos.copy(), vel.copy()
    n, t, collisions = len(pos), 0.0, 0
    shifts = [np.array([sx * period[0], sy * period[1]]) for sx in (-1, 0, 1) for sy in (-1, 0, 1)]
    while True:
        best, pair = math.inf, None
        for i in range(n):
            for j in range(i + 1, n):
                sigma = radius[i] + radius[j]
                for s in shifts:
                    dr, dv = pos[i] - pos[j] - s, vel[i] - vel[j]
                    b, a, c = dr @ dv, dv @ dv, dr @ dr - sigma * sigma
                    disc = b * b - a * c
                    if b < 0.0 and disc > 0.0:
                        tau = c / (-b + math.sqrt(disc))  # the smaller root, without cancellation
                        if tau < best:
                            best, pair = tau, (i, j, s)
        if t + best > t_end:
            pos += vel * (t_end - t)
            return pos % period, vel, collisions
        pos += vel * best
        t += best
        i, j, s = pair
        d = pos[i] - pos[j] - s
        nrm = d / np.linalg.norm(d)
        u = -(vel[i] - vel[j]) @ nrm
        vel[i] += 2.0 * mass[j] / (mass[i] + mass[j]) * u * nrm
        vel[j] -= 2.0 * mass[i] / (mass[i] + mass[j]) * u * nrm
        collisions += 1


ELASTIC_GAS = ("particles.n=12", "box.area_fraction=0.3", "box.gravity=0", 'box.periodic="xy"', "collisions.mu=1",
               "collisions.mu_wall=1", "box.initial_speed=1.0")


def test_small_periodic_gas_follows_the_brute_force_reference(taichi_runtime):
    sim = Simulation(_config(*ELASTIC_GAS))
    sim.start()
    g = sim.scene.geometry
    period = np.array(g.period())
    assert not g.walls and sim.engine.ncx >= 3 and sim.engine.ncy >= 3
    t_end = 6.0
    _run(sim, t_end)
    ref_pos, ref_vel, collisions = brute_force(sim.scene.pos, sim.scene.vel, 0.5 * sim.scene.diameter,
                                               sim.scene.mass, period, t_end)
    assert collisions >= 40  # enough collisions, many of them across the seam, to test the images
    assert sim.engine.event_counts()["pair"] == collisions
    gap = _minimum_image(sim.engine.disk_array("pos") - ref_pos, period)
    assert np.max(np.abs(gap)) < 1e-8
    assert np.max(np.abs(sim.engine.disk_array("vel") - ref_vel)) < 1e-8


def test_a_translated_state_runs_the_translated_trajectory(taichi_runtime):
    sim = Simulation(_config(*ELASTIC_GAS))
    sim.start()
    period = np.array(sim.scene.geometry.period())
    _run(sim, 4.0)
    plain = sim.engine.disk_array("pos")
    shift = np.array([0.37, 0.81]) * period  # every disk near the seam crosses it in the copy
    sim.engine.load((sim.scene.pos + shift) % period, sim.scene.vel, 0.0)
    _run(sim, 4.0)
    moved = sim.engine.disk_array("pos")
    assert np.max(np.abs(_minimum_image(moved - shift - plain, period))) < 1e-8


@settings(max_examples=6, deadline=None)
@given(n=st.integers(20, 200), phi=st.floats(0.1, 0.65), seed=st.integers(1, 10**6),
       periodic=st.sampled_from(["x", "xy"]))
def test_periodic_boxes_conserve_momentum_and_balance_energy(taichi_runtime, n, phi, seed, periodic):
    """Inelastic disks (mu = 0.8): along a periodic direction only the disks exchange momentum
    (the walls across it are frictionless, mu_wall = 1), so its total is kept; kinetic +
    potential + dissipated energy is the initial energy."""
    gravity = 1.0 if periodic == "x" else 0.0
    sim = Simulation(_config(f"particles.n={n}", f"box.area_fraction={phi}", f"run.seed={seed}",
                             f"box.gravity={gravity}", f'box.periodic="{periodic}"', "box.initial_speed=1.0",
                             "collisions.mu_wall=1"))
    sim.start()
    e, m = sim.engine, sim.scene.mass
    g = sim.scene.geometry

    def momentum():
        return (m[:, None] * e.disk_array("vel")).sum(axis=0)

    def energy():
        v, p = e.disk_array("vel"), e.disk_array("pos")
        return float(np.sum(0.5 * m * np.einsum("ij,ij->i", v, v)) + np.sum(m * gravity * p[:, 1]))

    p0, e0 = momentum(), energy()
    ran = _run(sim, 3.0, dt=0.5)
    assert ran > n
    scale = float(np.sum(m * np.linalg.norm(sim.scene.vel, axis=1))) + 1.0
    axes = [0] if periodic == "x" else [0, 1]
    assert np.all(np.abs(momentum()[axes] - p0[axes]) < 1e-12 * scale * math.sqrt(ran))
    assert abs(energy() + e.dissipated[None] - e0) < 1e-10 * abs(e0)
    assert e.dissipated[None] > 0.0
    assert e.max_overlap[None] < 1e-9
    pos = e.disk_array("pos")
    assert np.all(pos >= np.array(g.lo) - 1e-9) and np.all(pos <= np.array(g.hi) + 1e-9)
    # every disk is filed in the cell that holds its centre (clamped at the edges)
    cells = e.disk_array("disk_cell")
    cx = np.clip(np.floor((pos[:, 0] - g.lo[0]) / e.cell_w), 0, e.ncx - 1).astype(int)
    cy = np.clip(np.floor((pos[:, 1] - g.lo[1]) / e.cell_h), 0, e.ncy - 1).astype(int)
    assert np.array_equal(cells, cy * e.STRIDE + cx)


@pytest.mark.parametrize("overrides, key", [
    (['box.periodic="z"'], "box.periodic"),
    (['box.periodic="xy"', "box.gravity=1"], "box.periodic"),
])
def test_bad_periodic_settings_are_named(overrides, key):
    with pytest.raises(ConfigError) as info:
        _config(*overrides)
    assert info.value.parameter == key and "none" in info.value.allowed


def test_a_periodic_direction_shorter_than_three_diameters_is_refused():
    from hopperhet.scenes import build_scene

    cfg = _config("particles.n=6", "box.width=2.5", "box.height=20", 'box.periodic="x"', "box.area_fraction=0.2")
    with pytest.raises(ConfigError) as info:
        build_scene(cfg)
    assert info.value.parameter == "box.width" and "3 largest diameters" in info.value.allowed
