"""Stress cases of the event engine: dense packings, resting contacts, extreme restitution and speeds,
very long runs and disks placed exactly on contacts, cell boundaries and the hopper's corner.

Every case is run by :func:`drive`: batches of events, each followed by a synchronisation
(all disks advanced to the clock, the state scanned for NaN and overlaps) and a re-prediction,
with a wall-clock budget checked between batches, so no case can run unbounded.  A settled
inelastic pile has an enormous event rate per unit time, so runs are sized by events, never
by simulated time.  A case passes when it runs its events (or runs out of events) with no
NaN and no overlap deeper than 1e-9, both at collisions (``engine.max_overlap``) and at the
synchronisations (the scan), or, where that is the expected outcome, when it stops with an
:class:`EngineError` that names the disks and the reason.

The CI form of each case is small; the full form (``-m long``) is what
``benchmarks/bench_stress.py`` runs and records.  The case functions here are that
benchmark's single source: each returns an :class:`Outcome`.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field

import numpy as np
import pytest

OVERLAP_TOL = 1e-9
SHORT, FULL = "short", "full"


# --------------------------------------------------------------------------- the driver
@dataclass
class Outcome:
    """What one stress case did."""

    case: str
    size: str
    n_disks: int
    events_target: int
    events: int = 0
    sim_time: float = 0.0
    collision_overlap: float = -math.inf  # engine.max_overlap: deepest overlap at any collision
    sync_overlap: float = -math.inf  # deepest overlap found by the synchronisation scans
    energy_error: float | None = None  # |E + dissipated - E0| / |E0| (E kinetic + potential)
    energy_conserved: bool = False  # elastic: E itself is conserved (dissipated is then ~ 0)
    finished: bool = False  # ran its events, or ran out of events before its stop time
    out_of_budget: bool = False
    error: str | None = None
    error_code: int | None = None
    error_disks: list = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    wall_s: float = 0.0
    events_per_second: float = 0.0
    notes: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def deepest(self) -> float:
        return max(self.collision_overlap, self.sync_overlap)

    def to_json(self) -> dict:
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None if v != v else (str(v))
        return d

    def assert_clean(self):
        """Ran to the end with no fault, no NaN, no overlap beyond tolerance."""
        assert self.error is None, f"{self.case}: {self.error}"
        assert not self.out_of_budget, f"{self.case}: wall-clock budget spent after {self.events} events"
        assert self.finished
        assert self.collision_overlap < OVERLAP_TOL, f"{self.case}: collision overlap {self.collision_overlap}"
        assert self.sync_overlap < OVERLAP_TOL, f"{self.case}: overlap at a synchronisation {self.sync_overlap}"


def _energy(engine, gravity: float) -> float:
    p, v, m = engine.disk_array("pos"), engine.disk_array("vel"), engine.disk_array("mass")
    live = engine.disk_array("present") != 0
    return float(np.sum((0.5 * m * np.einsum("ij,ij->i", v, v) + m * gravity * p[:, 1])[live]))


def drive(engine, out: Outcome, *, budget_s: float, batch: int = 200_000, t_stop: float = math.inf) -> Outcome:
    """Run ``out.events_target`` events in batches within ``budget_s`` of wall clock; fill ``out``.

    After each batch every disk is advanced to the clock, the state is scanned and every
    prediction rebuilt (``synchronise`` + ``prepare``).  The wall time includes the event
    loop's compilation (Taichi compiles lazily, at the first ``run``).
    """
    from hopperhet.engine.engine import EngineError

    e = engine
    gravity = float(e.spec.gravity)
    e0 = _energy(e, gravity)
    d0 = float(e.dissipated[None])
    start = time.perf_counter()
    try:
        while out.events < out.events_target:
            if time.perf_counter() - start > budget_s:
                out.out_of_budget = True
                break
            k = min(batch, out.events_target - out.events)
            n = e.run(t_stop, k)
            out.events += n
            t = float(e.clock[None])
            info = e.synchronise(t)
            out.sync_overlap = max(out.sync_overlap, info["overlap"])
            e.prepare(t)
            if n < k:  # nothing left before t_stop
                break
        out.finished = not out.out_of_budget
    except EngineError as exc:
        out.error, out.error_code = str(exc), exc.code
        out.error_disks = sorted(int(i) for i in exc.dump)
    out.wall_s = time.perf_counter() - start
    out.events_per_second = out.events / out.wall_s if out.wall_s > 0 else 0.0
    out.sim_time = float(e.clock[None])
    out.collision_overlap = float(e.max_overlap[None])
    out.counts = e.event_counts()
    if out.error is None:
        out.energy_error = abs(_energy(e, gravity) + float(e.dissipated[None]) - d0 - e0) / abs(e0)
    return out


class _Case:
    """The owner of the last engine :func:`_engine` handed out (hopperhet.engine.pool keeps an
    engine for reuse once its owner is gone)."""


_OWNER: list = [None]


def _engine(geometry, radius, mass=None, **spec):
    """An engine for the scene, from the pool: a case's engine is free for the next case once
    the next one asks (cases run one after another), so cases that fit the same capacities
    share one compile."""
    from hopperhet.engine.engine import EngineSpec
    from hopperhet.engine.pool import engine_for
    from hopperhet.runtime import ensure_taichi

    ensure_taichi()
    radius = np.asarray(radius, dtype=np.float64)
    mass = (2.0 * radius) ** 2 if mass is None else np.asarray(mass, dtype=np.float64)
    _OWNER[0] = owner = _Case()  # the previous case's owner goes, so its engine is free
    return engine_for(EngineSpec(geometry=geometry, radius=radius, mass=mass, **spec), owner)


def _box_sim(*overrides, general=False):
    from hopperhet.config import SimulationConfig
    from hopperhet.simulation import Simulation

    cfg = SimulationConfig().with_overrides(['scene="box"', "run.total_time=1e6", "run.discard_time=0", *overrides])
    sim = Simulation(cfg, general=general)
    sim.start()
    return sim


def _budget(size: str) -> float:
    return 120.0 if size == SHORT else 3600.0


# --------------------------------------------------------------------------- the cases
def jammed(size: str, area_fraction: float) -> Outcome:
    """A near-jammed inelastic packing under gravity (layered placement above 0.76), at exactly
    ``area_fraction`` (1000 disks in a 20-wide box pack up to about 0.86; 300 only to 0.83)."""
    n, events = (1000, 200_000) if size == SHORT else (1000, 10_000_000)
    sim = _box_sim(f"particles.n={n}", "box.width=20", f"box.area_fraction={area_fraction}", "box.initial_speed=1")
    out = Outcome(f"jammed_phi{area_fraction}", size, n, events)
    return drive(sim.engine, out, budget_s=_budget(size))


def _resting_stack():
    """A row of 4 touching disks on the floor and a column of 2 more resting on the first (all d = 1)."""
    pos = np.array([[1.0, 0.5], [2.0, 0.5], [3.0, 0.5], [4.0, 0.5], [1.0, 1.5], [1.0, 2.5]])
    return pos, np.full(len(pos), 0.5)


def _resting_hex_pile(cols: int = 8, rows: int = 4):
    """A triangular close packing of equal disks at rest on the floor, wall to wall (width cols + 0.5)."""
    pts = []
    for r in range(rows):
        y = 0.5 + r * math.sqrt(3.0) / 2.0
        x0 = 0.5 if r % 2 == 0 else 1.0
        pts += [[x0 + c, y] for c in range(cols)]
    return np.array(pts), np.full(len(pts), 0.5), cols + 0.5


def resting(size: str, pile: str, v_min_wall: float) -> Outcome:
    """Disks at rest on the floor and on each other under gravity: the resting-contact (Zeno) trap.

    With the guard (v_min_wall > 0) the disks hover on the floor and the run goes on; with
    v_min_wall = 0 the floor contact is an endless series of zero-time events, which must
    stop with ERR_ZENO naming a resting disk (run.zeno_events = 1000 keeps that quick).
    """
    from hopperhet.geometry import box_geometry

    if pile == "stack":
        pos, radius = _resting_stack()
        geometry = box_geometry(10.0, 10.0)
    else:
        pos, radius, width = _resting_hex_pile()
        geometry = box_geometry(width, 10.0)
    events = 200_000 if size == SHORT else 20_000_000
    e = _engine(geometry, radius, v_min_wall=v_min_wall, zeno_events=1000)
    e.load(pos, np.zeros_like(pos), 0.0)
    out = Outcome(f"resting_{pile}_vmin{v_min_wall:g}", size, len(pos), events)
    drive(e, out, budget_s=_budget(size))
    if out.error is None:
        out.extra["largest_displacement"] = float(np.max(np.abs(e.disk_array("pos") - pos)))
        out.notes = f"largest displacement {out.extra['largest_displacement']:.3g}"
    return out


def settled_pile(size: str) -> Outcome:
    """An inelastic pile settling under gravity, then driven on: a huge event rate per unit time.

    The disks start at rest on the layered lattice at area fraction 0.85 (the short form: 0.80,
    the most 200 disks in a 16-wide box take with a margin), fall the little they can, and are
    left to settle for a while (the kinetic energy per disk drops to ~0.01); the outcome is
    the stretch after that.
    """
    n, width, phi, settle, events = ((200, 16, 0.80, 600_000, 300_000) if size == SHORT
                                     else (1000, 30, 0.85, 10_000_000, 20_000_000))
    sim = _box_sim(f"particles.n={n}", f"box.width={width}", f"box.area_fraction={phi}", "box.initial_speed=0")
    e = sim.engine
    pre = drive(e, Outcome("settle", size, n, settle), budget_s=_budget(size))
    out = drive(e, Outcome("settled_pile", size, n, events), budget_s=_budget(size))
    out.error = out.error or pre.error
    m, v = e.disk_array("mass"), e.disk_array("vel")
    out.extra["kinetic_per_disk"] = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v))) / n
    out.extra["events_per_time_unit"] = out.events / max(out.sim_time - pre.sim_time, 1e-300)
    out.notes = (f"settled for {pre.events:,} events to t = {pre.sim_time:.4g}; then {out.events:,} events over "
                 f"{out.sim_time - pre.sim_time:.3g} time units ({out.extra['events_per_time_unit']:.3g} events per "
                 f"time unit); kinetic energy per disk {out.extra['kinetic_per_disk']:.3g}")
    return out


def low_restitution(size: str, mu: float, v_cut: float) -> Outcome:
    """Strongly inelastic disks (mu down to 0.05) with the cut-off speed down to 1e-8."""
    n, events = (300, 200_000) if size == SHORT else (1000, 10_000_000)
    sim = _box_sim(f"particles.n={n}", "box.width=20", "box.area_fraction=0.6", f"collisions.mu={mu}",
                   f"collisions.v_cut={v_cut}", "box.initial_speed=2")
    out = Outcome(f"mu{mu:g}_vcut{v_cut:g}", size, n, events)
    return drive(sim.engine, out, budget_s=_budget(size))


def speed_span(size: str, elastic: bool) -> Outcome:
    """Speeds log-uniform from 1e-8 to 1e3 in one box under gravity (directions random)."""
    from hopperhet.geometry import box_geometry
    from hopperhet.placement import place_disks

    n, events = (200, 200_000) if size == SHORT else (1000, 10_000_000)
    width = 30.0 if n == 200 else 60.0
    rs = np.random.default_rng(11)
    radius = np.where(np.arange(n) % 2 == 0, 0.5, 0.6)
    geometry = box_geometry(width, width)
    pos = place_disks(geometry, 2 * radius, 0.35, seed=3)
    speed = 10.0 ** np.linspace(-8.0, 3.0, n)
    rs.shuffle(speed)
    angle = rs.uniform(0, 2 * math.pi, n)
    vel = speed[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
    rules = dict(mu=1.0, mu_wall=1.0) if elastic else dict(mu=0.8, mu_wall=0.5)
    e = _engine(geometry, radius, **rules)
    e.load(pos, vel, 0.0)
    out = Outcome(f"speeds_1e-8_to_1e3_{'elastic' if elastic else 'inelastic'}", size, n, events,
                  energy_conserved=elastic)
    return drive(e, out, budget_s=_budget(size))


def long_run(size: str) -> Outcome:
    """The paper's 1000 disks in the box at 0.7 with gravity and mu = 0.8, for 1e6 (CI) or 1e8 events."""
    events = 1_000_000 if size == SHORT else 100_000_000
    sim = _box_sim("particles.n=1000", "box.width=37", "box.area_fraction=0.7")
    out = Outcome("long_run_box_N1000", size, 1000, events)
    drive(sim.engine, out, budget_s=_budget(size) if size == SHORT else 4 * 3600.0, batch=2_000_000)
    c = out.counts
    out.notes = f"pair {c['pair']:,}, wall {c['wall']:,}, cell {c['cell']:,}, stale {c['stale']:,}"
    return out


def touching_pairs(size: str, gravity: float) -> Outcome:
    """Pairs started exactly at contact (distance sigma) with approaching, receding, sliding and zero velocity."""
    from hopperhet.geometry import box_geometry

    cases = [  # (velocity of the left disk, velocity of the right disk); the right one sits at x + 1
        ((1.0, 0.0), (-1.0, 0.0)), ((1.0, 0.0), (0.0, 0.0)), ((0.0, 0.0), (-1.0, 0.0)),  # approaching
        ((-1.0, 0.0), (1.0, 0.0)),  # receding
        ((0.0, 1.0), (0.0, -1.0)),  # sliding past each other
        ((0.0, 0.0), (0.0, 0.0)), ((0.0, 1.0), (0.0, 1.0)),  # at rest; moving together
        ((1e-12, 0.0), (0.0, 0.0)), ((0.0, 0.0), (-1e-300, 0.0)),  # tiny approach speeds
    ]
    pos, vel = [], []
    for k, (v_left, v_right) in enumerate(cases):
        x0, y0 = 2.0 + 4.0 * (k % 4), 2.0 + 4.0 * (k // 4)
        pos += [[x0, y0], [x0 + 1.0, y0]]  # |dr| = 1 = sigma exactly
        vel += [list(v_left), list(v_right)]
    # a vertical touching pair (upper one pressing down) and a 3-4-5 diagonal pair, approaching
    # (0.6 and 0.8 are not exact binary fractions: that pair is within an ulp of contact)
    pos += [[14.0, 10.0], [14.0, 11.0], [6.0, 14.0], [6.6, 14.8]]
    vel += [[0.0, 0.0], [0.0, -1.0], [0.3, 0.4], [-0.3, -0.4]]
    radius = [0.5] * len(pos)
    # mixed (sigma = 0.5 + 0.6) and large (sigma = 1.2) pairs at x and x + sigma, approaching and at rest
    for x0, y0, r_left, r_right, v in ((10.0, 14.0, 0.5, 0.6, 0.5), (14.0, 14.0, 0.6, 0.6, 0.0),
                                        (2.0, 16.5, 0.6, 0.5, 1e-9)):
        pos += [[x0, y0], [x0 + (r_left + r_right), y0]]
        vel += [[v, 0.0], [-v, 0.0]]
        radius += [r_left, r_right]
    pos, vel = np.array(pos), np.array(vel)
    e = _engine(box_geometry(18.0, 18.0), np.array(radius), gravity=gravity, mu=0.8, mu_wall=0.5)
    e.load(pos, vel, 0.0)
    out = Outcome(f"touching_pairs_g{gravity:g}", size, len(pos), 100_000 if size == SHORT else 5_000_000)
    return drive(e, out, budget_s=_budget(size))


def cell_boundaries(size: str, gravity: float) -> Outcome:
    """Disks centred exactly on cell boundaries (x = lo + k cell_w, y = lo + m cell_h), some moving along them."""
    from hopperhet.geometry import box_geometry

    geometry = box_geometry(15.0, 15.0)
    e = _engine(geometry, np.full(36, 0.5), gravity=gravity)
    cw, ch = e.cell_w, e.cell_h
    assert e.ncx >= 8 and e.ncy >= 8
    pos, vel = [], []
    rs = np.random.default_rng(5)
    for a in range(1, 7):
        for b in range(1, 7):
            pos.append([geometry.lo[0] + (a + 1) * cw, geometry.lo[1] + (b + 1) * ch])  # cell corners, exactly
            kind = (a + b) % 4
            if kind == 0:
                vel.append([0.0, 0.0])
            elif kind == 1:
                vel.append([0.0, float(rs.normal())])  # along a vertical boundary
            elif kind == 2:
                vel.append([float(rs.normal()), 0.0])  # along a horizontal boundary
            else:
                vel.append(rs.normal(size=2).tolist())
    pos, vel = np.array(pos), np.array(vel)
    spacing = np.min([np.hypot(*(p - q)) for i, p in enumerate(pos) for q in pos[i + 1:]])
    assert spacing > 1.0
    e.load(pos, vel, 0.0)
    out = Outcome(f"cell_boundaries_g{gravity:g}", size, len(pos), 100_000 if size == SHORT else 5_000_000)
    out.notes = f"cell {cw:g} x {ch:g}"
    return drive(e, out, budget_s=_budget(size))


def hopper_corner(size: str) -> Outcome:
    """Disks exactly touching the hopper's opening edges (distance to the corner = radius), under gravity.

    The corners are at (+-D/2, 0).  In each variant one disk touches the right corner at an
    angle theta (180 degrees: centre exactly on the outlet line, exact in binary; 135 degrees:
    also touching the first point of the funnel wall; 150 and 165 degrees: the corner alone)
    and its mirror image touches the left one, each with a velocity towards, along or away
    from the corner or at rest; one disk rests exactly on each funnel wall (centre at distance
    R from the line) and slides into the corner; two more fall onto the corners from above.
    The variants share one engine (same N), reloaded for each; the outcome sums them.
    """
    from hopperhet.geometry import hopper_geometry

    W, D, R = 8.0, 4.0, 0.5
    geometry = hopper_geometry(W, D, 45.0, top=30.0)
    corner = np.array([0.5 * D, 0.0])
    s2 = math.sqrt(0.5)
    u, nrm = np.array([s2, s2]), np.array([-s2, s2])  # right funnel wall: direction, inward normal
    variants = [(180.0, (0.0, 0.0), (0.0, 1.0)), (180.0, (0.5, -0.5), (-1.0, 0.0)),
                (135.0, (0.5, -0.5), (0.0, 0.0)), (150.0, (1.0, 0.0), (0.0, -1.0)),
                (165.0, (0.0, 0.0), (-0.3, 0.2))]
    per = (100_000 if size == SHORT else 5_000_000) // len(variants)
    total = Outcome("hopper_corner", size, 6, per * len(variants))
    e = None
    for theta, v_right, v_left in variants:
        a = math.radians(theta)
        touch = corner + (np.array([-R, 0.0]) if theta == 180.0 else R * np.array([math.cos(a), math.sin(a)]))
        on_wall = corner + 2.5 * u + R * nrm
        pos = np.array([touch, [-touch[0], touch[1]], on_wall, [-on_wall[0], on_wall[1]], [1.2, 3.5], [-1.9, 4.5]])
        vel = np.array([v_right, v_left, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.3, 0.0]])
        radius = np.full(len(pos), R)
        assert np.all(geometry.inside(pos, radius * (1 - 1e-12))), "a disk overlaps a wall at the start"
        if theta == 180.0:
            assert np.hypot(*(pos[0] - corner)) == R and pos[0][1] == 0.0
        if e is None:
            e = _engine(geometry, radius, gravity=1.0, mu=0.8, mu_wall=0.5, p_reflect=0.5, seed=4)
        e.load(pos, vel, 0.0)
        out = drive(e, Outcome(f"hopper_corner_{theta:g}", size, len(pos), per), budget_s=_budget(size))
        total.events += out.events
        total.sim_time += out.sim_time
        total.wall_s += out.wall_s
        total.collision_overlap = max(total.collision_overlap, out.collision_overlap)
        total.sync_overlap = max(total.sync_overlap, out.sync_overlap)
        total.out_of_budget |= out.out_of_budget
        for k, v in out.counts.items():
            total.counts[k] = total.counts.get(k, 0) + v
        if out.error is not None:
            total.error, total.error_code, total.error_disks = f"theta {theta:g}: {out.error}", out.error_code, out.error_disks
            break
    total.finished = total.error is None and not total.out_of_budget
    total.events_per_second = total.events / total.wall_s if total.wall_s > 0 else 0.0
    total.energy_error = None  # disks leave and are re-inserted at rest: no energy balance
    c = total.counts
    total.notes = f"corner hits {c['corner']}, wall hits {c['wall']}, outlet crossings {c['outlet']}, exits {c['exited']}"
    return total


#: every case, by name, as f(size) -> Outcome (what benchmarks/bench_stress.py runs)
CASES = {
    "jammed_0.80": lambda s: jammed(s, 0.80),
    "jammed_0.85": lambda s: jammed(s, 0.85),
    "resting_stack_guard": lambda s: resting(s, "stack", 1e-6),
    "resting_stack_no_guard": lambda s: resting(s, "stack", 0.0),
    "resting_hex_guard": lambda s: resting(s, "hex", 1e-6),
    "resting_hex_no_guard": lambda s: resting(s, "hex", 0.0),
    "settled_pile": settled_pile,
    "mu0.05_vcut1e-3": lambda s: low_restitution(s, 0.05, 1e-3),
    "mu0.8_vcut1e-8": lambda s: low_restitution(s, 0.8, 1e-8),
    "mu0.05_vcut1e-8": lambda s: low_restitution(s, 0.05, 1e-8),
    "speeds_elastic": lambda s: speed_span(s, True),
    "speeds_inelastic": lambda s: speed_span(s, False),
    "long_run": long_run,
    "touching_pairs_gravity": lambda s: touching_pairs(s, 1.0),
    "touching_pairs_no_gravity": lambda s: touching_pairs(s, 0.0),
    "cell_boundaries_gravity": lambda s: cell_boundaries(s, 1.0),
    "cell_boundaries_no_gravity": lambda s: cell_boundaries(s, 0.0),
    "hopper_corner": hopper_corner,
}
#: cases whose expected outcome is a clean ERR_ZENO stop
ZENO_CASES = {"resting_stack_no_guard", "resting_hex_no_guard"}


# --------------------------------------------------------------------------- the tests
SIZES = [SHORT, pytest.param(FULL, marks=pytest.mark.long)]


#: cases the engine does not pass yet, with the reason (strict: a fix makes the test fail until this is removed)
KNOWN_FAILURES: dict = {}


def _case_params():
    return [pytest.param(n, marks=pytest.mark.xfail(reason=KNOWN_FAILURES[n], strict=True))
            if n in KNOWN_FAILURES else n for n in sorted(set(CASES) - ZENO_CASES)]


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("name", _case_params())
def test_case_runs_clean(taichi_runtime, name, size):
    out = CASES[name](size)
    out.assert_clean()
    if out.energy_error is not None:
        assert out.energy_error < (1e-9 if size == SHORT else 1e-7), f"{name}: energy error {out.energy_error}"


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("name", sorted(ZENO_CASES))
def test_resting_contact_without_guard_stops_with_zeno(taichi_runtime, name, size):
    from hopperhet.engine import events as ev

    out = CASES[name](size)
    assert out.error_code == ev.ERR_ZENO, out.error
    assert "zero-time" in out.error and "disk" in out.error
    assert out.error_disks, "the error must name the disks involved"
    assert sum(out.counts.values()) < 10 * 1000  # stopped within a few zeno_events (1000) of the trap, not hung
    assert out.collision_overlap < OVERLAP_TOL


def test_resting_stack_with_guard_stays_put(taichi_runtime):
    out = resting(SHORT, "stack", 1e-6)
    out.assert_clean()
    assert out.counts["wall"] > 0 and out.events == out.events_target
    assert out.extra["largest_displacement"] < 1e-9  # hovering at most 5e-13 above the floor


def test_sub_ulp_approach_at_contact(taichi_runtime):
    """The minimal form of the hex pile's trap: two disks overlapping by 2.2e-16 and approaching at
    u = 1.0e-22 (state taken from the pile at t = 2.12e-9).  The elastic update u n is below
    half an ulp of the velocities (ulp(1e-6) = 2.1e-22), the velocities do not change and the
    pair was predicted to collide again at tau = 0, forever.  The pair guard (v_min_pair) makes
    it separate at 1e-6; with the guard off the trap comes back as a clean ERR_ZENO."""
    from hopperhet.engine import events as ev
    from hopperhet.geometry import box_geometry

    pos = np.array([[0.5, 0.5000000000000008], [1.4999999999999998, 0.5000000000000011]])
    vel = np.array([[1e-06, 3.0150894593137397e-07], [9.999999999999997e-07, 6.352706512750246e-07]])
    e = _engine(box_geometry(10.0, 10.0), np.full(2, 0.5), np.ones(2), gravity=0.0, zeno_events=1000)
    e.load(pos, vel, 0.0)
    out = drive(e, Outcome("sub_ulp_pair", SHORT, 2, 10_000), budget_s=30.0, t_stop=1.0)
    out.assert_clean()
    assert out.counts["pair"] >= 1
    v = e.disk_array("vel")
    p = e.disk_array("pos")
    n = (p[0] - p[1]) / np.linalg.norm(p[0] - p[1])
    assert (v[0] - v[1]) @ n >= 1e-6 * (1 - 1e-9)  # the pair separates at v_min_pair

    e = _engine(box_geometry(10.0, 10.0), np.full(2, 0.5), np.ones(2), gravity=0.0, zeno_events=1000,
                v_min_pair=0.0)
    e.load(pos, vel, 0.0)
    off = drive(e, Outcome("sub_ulp_pair_no_guard", SHORT, 2, 10_000), budget_s=30.0, t_stop=1.0)
    assert off.error_code == ev.ERR_ZENO, off.error


def test_cell_overflow_stops_with_a_clear_error_naming_the_cell(taichi_runtime):
    """Two disks in one cell of capacity 1: a clear stop that names the disk, the cell and the
    remedy, never a lost disk."""
    from hopperhet.engine import events as ev
    from hopperhet.engine.engine import EngineError
    from hopperhet.geometry import box_geometry

    e = _engine(box_geometry(10.0, 10.0), np.array([0.5, 0.1]), gravity=0.0, cell_capacity=1)
    with pytest.raises(EngineError) as info:
        e.load(np.array([[0.5, 0.5], [1.0, 1.0]]), np.zeros((2, 2)), 0.0)
    assert info.value.code == ev.ERR_CELL_OVERFLOW
    text = str(info.value)
    assert "cell 0 (column 0, row 0)" in text and "cell_capacity" in text and "partner" not in text
