"""Disks re-sorted in memory into cell order (hopperhet.engine.ordering): invisible outside the engine."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hopperhet.config import ConfigError, SimulationConfig
from hopperhet.engine import events as ev
from hopperhet.engine.ordering import cell_order, hilbert_index
from hopperhet.simulation import Simulation


@pytest.mark.parametrize("side", [1, 2, 8, 32])
def test_hilbert_index_walks_every_cell_once_in_unit_steps(side):
    x, y = np.meshgrid(np.arange(side), np.arange(side), indexing="ij")
    d = hilbert_index(side, x.ravel(), y.ravel())
    assert sorted(d.tolist()) == list(range(side * side))
    path = np.stack([x.ravel(), y.ravel()], axis=1)[np.argsort(d)]
    assert np.all(np.abs(np.diff(path, axis=0)).sum(axis=1) == 1)  # each step to an edge neighbour


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 60), st.integers(0, 2**31 - 1))
def test_cell_order_is_a_function_of_the_disks_not_of_their_places(n, seed):
    """Shuffling the places (identities travelling along) gives the same sequence of disks: the
    sort depends on the state only, which is what makes a resumed run sort as the uninterrupted one."""
    g = np.random.default_rng(seed)
    pos = g.uniform(-3.0, 5.0, size=(n, 2))  # some outside the 6 x 6 grid of cells 1 x 1: clipped into it
    pos[g.random(n) < 0.3] = pos[0]  # shared cells
    present = (g.random(n) < 0.8).astype(np.int32)
    ident = g.permutation(n)
    grid = dict(lo=(0.0, 0.0), cell=(1.0, 1.0), ncx=6, ncy=6)
    first = ident[cell_order(pos, present, ident, **grid)]
    shuffle = g.permutation(n)
    again = ident[shuffle][cell_order(pos[shuffle], present[shuffle], ident[shuffle], **grid)]
    assert np.array_equal(first, again)
    absent = set(ident[present == 0].tolist())
    assert set(first[n - len(absent):].tolist()) == absent  # absent disks last
    assert list(first[n - len(absent):]) == sorted(absent)  # by identity


def _box(mode, *extra):
    return SimulationConfig().with_overrides(['scene="box"', "particles.n=400", "run.total_time=2",
                                              "run.discard_time=0", "run.dt_snap=0.25", f'run.sort_disks="{mode}"',
                                              *extra])


def _frames(cfg, n_frames):
    sim = Simulation(cfg)
    sim.start()
    out = []
    for k in range(1, n_frames + 1):
        sim.advance(k)
        out.append(sim.frame())
        sim.prepare(k)
    return sim, out


def _check_cells_by_place(e):
    """Every present disk listed once, in the cell of its centre: the cell lists hold places."""
    present, place = e.present.to_numpy()[: e.n], np.empty(e.n, np.int64)
    place[e.ident] = np.arange(e.n)
    counts, lists = e.cell_count.to_numpy(), e.cell_list.to_numpy()
    members = np.concatenate([lists[c, : counts[c]] for c in range(len(counts))])
    assert sorted(members.tolist()) == np.flatnonzero(present).tolist()
    cell_of, slot = e.disk_array("disk_cell"), e.disk_array("disk_slot")  # by identity
    for d in range(e.n):
        if present[place[d]]:
            assert lists[cell_of[d], slot[d]] == place[d]


def test_a_sorted_box_runs_the_unsorted_trajectory_by_identity(taichi_runtime):
    """Without exact time ties the order in memory changes nothing: the frames, read by disk
    identity, are bitwise the unsorted run's, and the disks did move place."""
    b = _frames(_box("never"), 6)[1]  # its simulation gone, the next one re-binds its engine (one compile)
    sorted_sim, a = _frames(_box("always"), 6)
    assert not np.array_equal(sorted_sim.engine.ident, np.arange(400))
    for fa, fb in zip(a, b):
        for key in ("pos", "vel", "present", "collisions", "counts"):
            assert np.array_equal(fa[key], fb[key]), key
    _check_cells_by_place(sorted_sim.engine)
    state = sorted_sim.engine.get_state()
    assert np.array_equal(state["pos"], a[-1]["pos"])  # the restart state is by identity too


def test_exact_time_ties_go_by_identity_so_a_sorted_box_keeps_the_trajectory(taichi_runtime):
    """A lattice at rest falls onto the floor: whole rows hit it, and each other, at exactly the
    same times.  The calendar and the pair scan break such ties by identity, not by place, so
    the sorted run is still bitwise the unsorted one (breaking them by place, the two parted
    in the sixth frame)."""
    frames = {}
    for mode in ("never", "always"):
        sim = Simulation(_box(mode))
        sim.start()
        state = sim.engine.get_state()
        state["pos"] = np.round(state["pos"] * 4.0) / 4.0  # on a grid of spacing 1/4: mirror-exact
        state["vel"] = np.zeros_like(state["vel"])
        sim.engine.set_state(state)
        out = []
        for k in range(1, 9):
            sim.advance(k)
            out.append(sim.frame())
            sim.prepare(k)
        frames[mode] = out
        if mode == "always":
            assert not np.array_equal(sim.engine.ident, np.arange(400))
        del sim  # the next simulation re-binds its engine
    assert frames["never"][-1]["counts"][ev.WALL] > 1_000_000  # the rows' ties, many times over
    for k, (fa, fb) in enumerate(zip(frames["always"], frames["never"])):
        for key in ("pos", "vel", "present", "collisions", "counts"):
            assert np.array_equal(fa[key], fb[key]), (k, key)


def test_the_queue_follows_its_disks_through_a_sort(taichi_runtime):
    """A state with absent, queued disks, set sorted and unsorted: the same disks re-inserted
    or still queued, at the same places by identity."""
    sim = Simulation(_box("never"))
    sim.start()
    base = sim.engine.get_state()
    del sim  # each simulation below re-binds the one engine
    out = {}
    for mode in ("never", "always"):
        s = Simulation(_box(mode))
        state = dict(base)
        queued = np.array([5, 391, 17], np.int32)
        state["present"] = base["present"].copy()
        state["present"][queued] = 0
        state["queue"] = np.zeros(400, np.int32)
        state["queue"][:3] = queued
        state["q_head"], state["q_len"] = 0, 3
        s.engine.set_state(state)
        out[mode] = s.engine.get_state()
        del s
    for key in ("pos", "present", "queue", "q_head", "q_len"):
        assert np.array_equal(out["always"][key], out["never"][key]), key


def test_sort_disks_is_checked():
    with pytest.raises(ConfigError, match="run.sort_disks.*auto, always, never"):
        SimulationConfig().with_overrides(['run.sort_disks="hilbert"'])


def test_a_sorted_hopper_resumes_bitwise_and_runs_the_unsorted_frames(taichi_runtime):
    """Exits, reflections and re-insertions under the sort: the frames by identity equal the
    unsorted run's, and a run restored from a sorted mid-run state equals the uninterrupted one."""
    hopper = ['scene="hopper"', "particles.n=80", "hopper.width=8", "hopper.opening=4", "run.total_time=3",
              "run.discard_time=0", "run.dt_snap=0.1"]
    cfg = {m: SimulationConfig().with_overrides(hopper + [f'run.sort_disks="{m}"']) for m in ("always", "never")}
    sim, sorted_frames = _frames(cfg["always"], 15)
    state = sim.engine.get_state()
    for k in range(16, 31):
        sim.advance(k)
        sorted_frames.append(sim.frame())
        sim.prepare(k)
    del sim  # each simulation below re-binds the one engine (one compile in all)
    plain = _frames(cfg["never"], 30)[1]
    assert sorted_frames[-1]["counts"][ev.EXIT] > 0
    again = Simulation(cfg["always"])
    again.restore(state, 15)
    for k in range(16, 31):
        again.advance(k)
        fr = again.frame()
        again.prepare(k)
        for key in ("pos", "vel", "present", "collisions", "reinsertions", "counts"):
            assert np.array_equal(fr[key], sorted_frames[k - 1][key], equal_nan=True), (k, key)
    for fa, fb in zip(sorted_frames, plain):
        for key in ("pos", "vel", "present", "collisions", "reinsertions", "counts"):
            assert np.array_equal(fa[key], fb[key], equal_nan=True), key
