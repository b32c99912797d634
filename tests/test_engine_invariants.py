"""Long-run invariants of the event loop (short forms here; long forms behind -m long)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hopperhet.config import SimulationConfig
from hopperhet.engine import events as ev
from hopperhet.simulation import Simulation


def _box(*extra):
    return SimulationConfig().with_overrides(['scene="box"', "run.total_time=1000", "run.discard_time=0", *extra])


def _energy(sim):
    e = sim.engine
    v, p, m = e.disk_array("vel"), e.disk_array("pos"), sim.scene.mass
    return float(np.sum(0.5 * m * np.einsum("ij,ij->i", v, v)) + np.sum(m * sim.config.gravity * p[:, 1]))




def _advance(sim, n_events, dt=0.25):
    total, t = 0, 0.0
    while total < n_events:
        t += dt
        while True:
            n = sim.engine.run(t, 10**7)
            total += n
            if n < 10**7:
                break
        sim.engine.synchronise(t)
        _check_cells(sim)
        sim.engine.prepare(t)
    return total, t


def _check_cells(sim):
    """Population and cell membership: every present disk in exactly the cell it is filed in."""
    e = sim.engine
    present = e.disk_array("present")
    counts, lists = e.cell_count.to_numpy(), e.cell_list.to_numpy()
    cell_of, slot = e.disk_array("disk_cell"), e.disk_array("disk_slot")
    members = np.concatenate([lists[c, : counts[c]] for c in range(len(counts))])
    assert sorted(members.tolist()) == np.flatnonzero(present).tolist()
    for i in np.flatnonzero(present):
        assert lists[cell_of[i], slot[i]] == i


@pytest.mark.parametrize("n_events", [200_000, pytest.param(1_000_000, marks=pytest.mark.long)])
def test_elastic_box_with_gravity_conserves_energy(taichi_runtime, n_events):
    cfg = _box("particles.n=400", "collisions.mu=1", "collisions.mu_wall=1", "box.area_fraction=0.5",
               "box.initial_speed=2.0")
    sim = Simulation(cfg)
    sim.start()
    assert not sim.engine.features.inelastic and sim.engine.features.gravity
    e0 = _energy(sim)
    done, _ = _advance(sim, n_events)
    assert done >= n_events
    assert abs(_energy(sim) - e0) / abs(e0) < 1e-10
    assert sim.engine.max_overlap[None] < 1e-9


@pytest.mark.parametrize("n_events", [200_000, pytest.param(1_000_000, marks=pytest.mark.long)])
def test_dense_inelastic_box_has_no_deep_overlap(taichi_runtime, n_events):
    cfg = _box("particles.n=400", "box.area_fraction=0.75", "box.initial_speed=1.0")
    sim = Simulation(cfg)
    sim.start()
    e0 = _energy(sim)
    _advance(sim, n_events, dt=0.05)
    counts = sim.engine.event_counts()
    assert counts["pair"] > 0.5 * n_events
    assert sim.engine.max_overlap[None] < 1e-9
    assert sim.deepest < 1e-9 or sim.deepest == -np.inf
    # energy balance: kinetic + potential now + dissipated = energy at start
    assert abs(_energy(sim) + sim.engine.dissipated[None] - e0) / e0 < 1e-10


def test_zero_time_loop_is_reported_not_hung(taichi_runtime):
    """A disk resting exactly on the floor with the resting-contact guard off is a Zeno trap."""
    from hopperhet.engine.engine import EngineError

    cfg = _box("particles.n=2", "particles.fraction_small=1", "box.width=10", "box.height=10",
               "collisions.v_min_wall=0", "run.zeno_events=1000")
    sim = Simulation(cfg)
    pos = np.array([[2.0, 0.5], [7.0, 3.0]])
    sim.engine.load(pos, np.zeros((2, 2)), 0.0)
    with pytest.raises(EngineError, match="zero-time") as info:
        sim.engine.run(1.0, 10**6)
    assert 0 in info.value.dump
    assert info.value.code == ev.ERR_ZENO


def test_resting_disk_with_guard_keeps_bouncing(taichi_runtime):
    cfg = _box("particles.n=1", "particles.fraction_small=1", "box.width=10", "box.height=10")
    sim = Simulation(cfg)
    sim.engine.load(np.array([[5.0, 0.5]]), np.zeros((1, 2)), 0.0)
    n = sim.engine.run(0.01, 10**8)
    assert n > 0 and sim.engine.event_counts()["wall"] == n
    sim.engine.synchronise(0.01)
    y = sim.engine.disk_array("pos")[0, 1]
    assert 0.5 - 1e-12 <= y <= 0.5 + 1e-12  # bounce height v_min^2 / 2g = 5e-13


def test_rebind_takes_runtime_constants_and_refuses_other_kernels(taichi_runtime):
    """A compiled engine re-bound to a spec that differs only in runtime constants and sizes
    within its capacities runs it (the pool of compiled engines relies on this); any
    compiled-in difference, or a size past the capacities, is refused."""
    import dataclasses

    from hopperhet.engine.engine import MIN_DISK_CAPACITY
    from hopperhet.geometry import box_geometry

    cfg = _box("particles.n=2", "particles.fraction_small=1", "box.width=10", "box.height=10")
    sim = Simulation(cfg)
    e = sim.engine
    spec = e.spec
    e.rebind(dataclasses.replace(spec, mu=0.5, seed=7, cell_capacity=3))
    assert e.par.mu[None] == 0.5 and e.seed[None] == 7 and e.dims.cap[None] == 3
    n = 50
    e.rebind(dataclasses.replace(spec, geometry=box_geometry(20.5, 30.5), radius=np.full(n, 0.5), mass=np.ones(n)))
    assert (e.n, e.dims.n[None], e.dims.ncx[None], e.dims.ncy[None]) == (n, n, 20, 30)
    with pytest.raises(ValueError, match="RUNTIME_FIELDS"):
        e.rebind(dataclasses.replace(spec, mu=1.0, mu_wall=1.0))  # the elastic kernel has no inelastic branch
    big = MIN_DISK_CAPACITY + 1
    with pytest.raises(ValueError, match="other capacities"):
        e.rebind(dataclasses.replace(spec, radius=np.full(big, 0.5), mass=np.ones(big)))
    with pytest.raises(ValueError, match="other capacities"):
        e.rebind(dataclasses.replace(spec, cell_capacity=e.SLOTS + 1))
    assert e.n == n and e.spec.mu == 0.8  # a refused spec leaves the engine as it was


def test_scenes_of_other_sizes_share_one_engine_and_leave_nothing_behind(taichi_runtime):
    """Boxes of 300 disks, then 700 in a wider box, then the 300 again run on one compiled
    engine (the pool's), and the second 300-disk run is bitwise the first: what the larger scene
    left in the entries past 300 disks and the cells past its grid is never read."""
    from hopperhet.engine.engine import EventEngine
    from hopperhet.scenes import build_scene

    def run(n, width):
        sim = Simulation(_box(f"particles.n={n}", f"box.width={width}", "box.area_fraction=0.6",
                              "box.initial_speed=1"))
        sim.start()
        _advance(sim, 30_000)
        return sim.engine, sim.engine.get_state(), sim

    keys = [EventEngine.compile_key(build_scene(_box(f"particles.n={n}", f"box.width={w}")).spec)
            for n, w in ((300, 20), (700, 36))]
    assert keys[0] == keys[1]
    e1, first, s1 = run(300, 20)
    del s1
    e2, other, s2 = run(700, 36)
    assert e2 is e1 and len(other["pos"]) == 700
    del s2
    e3, again, _ = run(300, 20)
    assert e3 is e1
    for name, value in first.items():
        assert np.asarray(value).tobytes() == np.asarray(again[name]).tobytes(), name


@settings(max_examples=60, deadline=None)
@given(w=st.floats(1.0, 2.4), h=st.floats(1.0, 2.4), d=st.floats(0.5, 1.2), ox=st.floats(0.0, 1.0),
       oy=st.floats(0.0, 1.0), angle=st.floats(0.0, math.pi / 3))
def test_packing_capacity_holds_the_densest_packing(w, h, d, ox, oy, angle):
    """A hexagonal packing of centres d apart (the densest), shifted and turned at random, never
    puts more centres into one w x h cell than packing_capacity allows."""
    from hopperhet.engine.engine import packing_capacity

    cap = packing_capacity(w, h, d)
    i, j = np.meshgrid(np.arange(-12, 13), np.arange(-12, 13))
    p = np.stack([i + 0.5 * j, j * math.sqrt(3) / 2], axis=-1).reshape(-1, 2) * d
    c, s = math.cos(angle), math.sin(angle)
    p = p @ np.array([[c, -s], [s, c]]) + np.array([ox * w, oy * h])
    cells = np.floor(p / np.array([w, h])).astype(int)
    _, counts = np.unique(cells, axis=0, return_counts=True)
    assert counts.max() <= cap


def test_packing_capacity_of_the_paper_hopper_cell():
    from hopperhet.engine.engine import packing_capacity

    # W = 25 -> 20 columns of 1.25; small disks d = 1: (2.25^2) / (pi / 4) = 6.4 -> 6, plus one
    assert packing_capacity(1.25, 1.25, 1.0) == 7


def test_repredict_after_prepare_changes_no_event(taichi_runtime):
    """Re-predicting disks right after a synchronisation gives the same events bit for bit, in any
    order (the prediction reads only the synchronised state), and bad indices are refused."""
    cfg = _box("particles.n=300", "box.area_fraction=0.6")
    sim = Simulation(cfg)
    sim.start()
    _advance(sim, 20_000)
    e = sim.engine
    before = [f.to_numpy() for f in (e.ev_time, e.ev_kind, e.ev_partner, e.ev_pcount, e.tree, e.tree_t)]
    order = np.random.default_rng(3).integers(0, e.n, 2 * e.n)
    e.repredict(order)
    after = [f.to_numpy() for f in (e.ev_time, e.ev_kind, e.ev_partner, e.ev_pcount, e.tree, e.tree_t)]
    assert all(a.tobytes() == b.tobytes() for a, b in zip(before, after))
    with pytest.raises(ValueError, match=r"\[0, 299\]"):
        e.repredict([0, 300])
