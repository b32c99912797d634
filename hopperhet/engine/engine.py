"""The event engine: state in Taichi fields and the kernels that advance it.

State (all f64 unless noted; N disks, C cells):
    pos [N, 2], vel [N, 2], t_loc [N]   position and velocity at each disk's local time
    radius [N], mass [N], present [N] i32 (0 while waiting to be re-inserted)
    ncoll [N] i64   velocity-change counter (invalidates partners' predictions)
    ev_time [N], ev_kind [N] i32, ev_partner [N] i32, ev_pcount [N] i64   next event of each disk
    tree [2P] i32   tournament tree over ev_time (P = next power of two >= N); tree[1] is next
    cell_count [C] i32, cell_list [C, cap] i32, disk_cell [N] i32, disk_slot [N] i32

Disks are advanced lazily: only the disks an event touches are moved to the event time.
The event loop (:meth:`EventEngine.run`) is one serialized kernel that processes events
until a stop time or a batch size; Python runs only between batches.  At each
synchronisation (:meth:`EventEngine.synchronise` then :meth:`EventEngine.prepare`) all disks
are advanced to a common time, the cell lists are rebuilt in disk order, every disk's next
event is predicted and the calendar rebuilt, in parallel loops (serialized below
SERIAL_SYNC_MAX_N disks, where a parallel launch costs more than the work): the state after
``prepare`` is a pure function of the arrays :meth:`EventEngine.get_state` returns, which
makes every synchronisation an exact restart point.

Scene features are compile-time (``ti.static``): no gravity arithmetic without gravity, no
inelastic branch when every restitution is 1, no corner or outlet code where there is none.
"""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import taichi as ti

from hopperhet import rng
from hopperhet.errors import SimulationError
from hopperhet.engine import events as ev
from hopperhet.engine.collision import pair_velocities, wall_velocity
from hopperhet.engine.prediction import (cell_exit_time, corner_contact_time, line_crossing_time,
                                         pair_contact_time, wall_contact_time)
from hopperhet.engine.roots import INF
from hopperhet.geometry import SceneGeometry

vec2 = ti.types.vector(2, ti.f64)

#: The engine's runtime parameters, members of the struct field ``EventEngine.par`` (kernels
#: read ``par.mu[None]``); set from the spec by ``_load_constants``, so a re-bound engine runs
#: new values without recompiling (``surface`` is also set at every ``prepare``).
RUNTIME_PARAMETERS = (
    "gravity",           # the gravity's magnitude along -y
    "mu",                # disk-disk friction coefficient
    "mu_wall",           # disk-wall friction coefficient
    "wall_restitution",  # normal restitution at walls and corners
    "v_cut",             # normal speed below which a contact is elastic
    "p_reflect",         # chance that a disk reaching the outlet line is reflected
    "insert_height",     # re-insertion height above the surface (d_s)
    "lo_x", "lo_y",      # lower-left corner of the cell grid
    "cell_w", "cell_h",  # cell size
    "surface",           # the re-insertion surface (the scene's, at each prepare)
    "half_opening",      # half the outlet's width
    "outlet_y",          # height of the outlet line
    "horizon",           # how far ahead a corner contact is searched (time units)
    "v_min_wall",        # a disk leaves a wall at least this fast (resting-contact guard)
    "v_min_pair",        # a colliding pair separates at least this fast (sub-ulp contact guard)
)


class EngineError(SimulationError):
    """The event loop stopped on a fault; ``code`` is an events.ERR_* and ``dump`` the disks."""

    def __init__(self, code: int, message: str, dump: dict):
        self.code, self.dump = code, dump
        super().__init__(message)

    @property
    def details(self) -> str:
        return f"\nDisks involved: {self.dump}\nThe run file holds every snapshot before the fault."


@dataclass(frozen=True)
class Features:
    """Compile-time structure of a scene."""

    gravity: bool
    inelastic: bool
    n_walls: int
    n_corners: int
    outlet: bool


@dataclass(frozen=True)
class EngineSpec:
    """Everything the engine needs: geometry, disks, collision rules, outlet rules.

    radius, mass: [N] arrays.  gravity: magnitude along -y.  ``inelastic=None`` derives the
    flag from the restitutions (any below 1); forcing True compiles the general kernel.
    """

    geometry: SceneGeometry
    radius: np.ndarray
    mass: np.ndarray
    gravity: float = 1.0
    mu: float = 0.8
    mu_wall: float = 0.5
    wall_normal_restitution: float = 1.0
    v_cut: float = 1e-3
    v_min_wall: float = 1e-6
    v_min_pair: float = 1e-6
    p_reflect: float = 0.5
    insert_height: float = 2.0
    keep_exit_velocity: bool = False
    seed: int = 1
    cell_capacity: int = 0  # disks per cell; 0: packing_capacity of the cell
    insert_tries: int = 64
    zeno_events: int = 100_000
    inelastic: Optional[bool] = None
    general: bool = False  # compile every feature in (for the specialisation benchmark)

    @property
    def features(self) -> Features:
        g = self.geometry
        inel = self.inelastic
        if inel is None:
            inel = not (self.mu == 1.0 and self.mu_wall == 1.0 and self.wall_normal_restitution == 1.0)
        if self.general:
            return Features(True, True, len(g.walls), len(g.corners), g.outlet is not None)
        return Features(self.gravity != 0.0, bool(inel), len(g.walls), len(g.corners), g.outlet is not None)


def packing_capacity(cell_w: float, cell_h: float, d_min: float) -> int:
    """The most disk centres a cell_w x cell_h cell can hold: one more than the packing bound.

    Centres of hard disks (diameter >= d_min) lie at least d_min apart, so disks of diameter
    d_min around them are disjoint and inside the cell grown by d_min / 2 on every side:
    N pi d_min^2 / 4 <= (cell_w + d_min)(cell_h + d_min).  d_min is taken 1e-6 smaller for
    round-off overlaps.  A cell list no larger than it needs is faster for large N (fewer
    cache lines per neighbour scan); a cell that still overflows stops the run with an error.
    """
    d = d_min * (1.0 - 1e-6)
    return int(math.floor((cell_w + d) * (cell_h + d) / (0.25 * math.pi * d * d))) + 1


#: Largest disk count whose synchronisation kernels run serialized (``HOPPERHET_SYNC_LOOPS``,
#: :func:`hopperhet.runtime.sync_loops`, overrides it).  The per-disk work of a synchronisation
#: is under 0.2 us, so below some thousands of disks a parallel loop can only add its launch
#: cost: benchmarks/bench_sync.py measured 3.5 ms against 2.5 ms a synchronisation with seven
#: launches (commit 9da9346), and, with the three launches since 852da3e, 2.3 against 2.5 ms,
#: equal within its noise.  Every synchronisation kernel is per disk
#: or a min/max, so either way gives bitwise the same state.
SERIAL_SYNC_MAX_N = 8192


def serial_sync(n: int) -> bool:
    """Whether an engine of n disks serializes its synchronisation loops (see SERIAL_SYNC_MAX_N)."""
    from hopperhet.runtime import sync_loops

    mode = sync_loops()
    return mode == "serial" or (mode == "auto" and n <= SERIAL_SYNC_MAX_N)


def _next_pow2(n: int) -> int:
    p = 1
    while p < n:
        p *= 2
    return p


class EventEngine:
    """Owns the Taichi state of one scene and its compiled kernels (see module docstring)."""

    #: EngineSpec fields that are only loaded into fields (:meth:`_load_constants`); every other
    #: field, the features, the disk count, the largest radius, the box extent and the
    #: synchronisation loop mode are baked into the compiled kernels (:meth:`compile_key`).
    RUNTIME_FIELDS = frozenset({"geometry", "radius", "mass", "seed", "gravity", "mu", "mu_wall",
                                "wall_normal_restitution", "v_cut", "v_min_wall", "v_min_pair", "p_reflect",
                                "insert_height"})

    @classmethod
    def compile_key(cls, spec: EngineSpec) -> tuple:
        """What the compiled kernels depend on: two specs with equal keys can share them."""
        import dataclasses

        g = spec.geometry
        parts = [spec.features, len(spec.radius), serial_sync(len(spec.radius)), float(np.max(spec.radius)),
                 float(np.min(spec.radius)), tuple(g.lo), tuple(g.hi)]
        parts += [(f.name, getattr(spec, f.name)) for f in dataclasses.fields(spec) if f.name not in cls.RUNTIME_FIELDS]
        return tuple(parts)

    def rebind(self, spec: EngineSpec) -> None:
        """Run ``spec`` on these compiled kernels (Taichi compiles every new engine anew, tens of
        seconds): loads its constants; the state then comes from :meth:`load` or :meth:`set_state`
        as for a new engine.  ValueError if ``spec`` needs other kernels."""
        if self.compile_key(spec) != self._compile_key:
            raise ValueError("rebind: the spec differs from the compiled one outside EventEngine.RUNTIME_FIELDS")
        self.spec = spec
        self._load_constants()

    def __init__(self, spec: EngineSpec):
        self.spec = spec
        self.features = spec.features
        n = int(len(spec.radius))
        self.n = n
        g = spec.geometry
        d_max = 2.0 * float(np.max(spec.radius))
        width, height = g.hi[0] - g.lo[0], g.hi[1] - g.lo[1]
        # cells no smaller than the largest diameter (with a hair of margin for round-off)
        self.ncx = max(1, int(math.floor(width / (d_max * (1.0 + 1e-9)))))
        self.ncy = max(1, int(math.floor(height / (d_max * (1.0 + 1e-9)))))
        self.cell_w = width / self.ncx
        self.cell_h = height / self.ncy
        self.n_cells = self.ncx * self.ncy
        d_min = 2.0 * float(np.min(spec.radius))
        self.cap = int(spec.cell_capacity) or packing_capacity(self.cell_w, self.cell_h, d_min)
        self.P = _next_pow2(max(n, 2))
        self.serial_sync = serial_sync(n)
        self._compile_key = self.compile_key(spec)
        self._allocate()
        self._load_constants()
        self._build_kernels()

    # ------------------------------------------------------------------ fields
    def _allocate(self):
        n, f64, i32, i64 = self.n, ti.f64, ti.i32, ti.i64
        self.pos = ti.Vector.field(2, f64, n)
        self.vel = ti.Vector.field(2, f64, n)
        self.t_loc = ti.field(f64, n)
        self.radius = ti.field(f64, n)
        self.mass = ti.field(f64, n)
        self.present = ti.field(i32, n)
        self.ncoll = ti.field(i64, n)
        self.coll_since = ti.field(i64, n)
        self.reins_total = ti.field(i64, n)
        self.reins_since = ti.field(i32, n)
        self.ev_time = ti.field(f64, n)
        self.ev_kind = ti.field(i32, n)
        self.ev_partner = ti.field(i32, n)
        self.ev_pcount = ti.field(i64, n)
        self.tree = ti.field(i32, 2 * self.P)
        self.tree_t = ti.field(f64, 2 * self.P)  # event time of the node's winner (no indirection)
        self.cell_count = ti.field(i32, self.n_cells)
        self.cell_list = ti.field(i32, (self.n_cells, self.cap))
        self.disk_cell = ti.field(i32, n)
        self.disk_slot = ti.field(i32, n)
        nw, nc = max(1, self.features.n_walls), max(1, self.features.n_corners)
        self.wall_p = ti.Vector.field(2, f64, nw)
        self.wall_n = ti.Vector.field(2, f64, nw)
        self.wall_u = ti.Vector.field(2, f64, nw)
        self.wall_b = ti.field(i32, nw)
        self.corner_p = ti.Vector.field(2, f64, nc)
        # runtime scalars (kernel-visible numbers are fields, never frozen Python values)
        self.par = ti.Struct.field({name: f64 for name in RUNTIME_PARAMETERS}, shape=())
        self.seed = ti.field(ti.u64, ())
        self.clock = ti.field(f64, ())
        self.status = ti.field(i32, 4)  # code, disk i, partner, kind
        self.zero_run = ti.field(i64, ())
        self.counts = ti.field(i64, ev.N_COUNTS)
        self.dissipated = ti.field(f64, ())
        self.max_overlap = ti.field(f64, ())
        self.scan = ti.field(f64, 4)  # synchronisation scan: overlap, nan flag, surface
        self.rng_counter = ti.field(i64, rng.N_STREAMS)
        self.queue = ti.field(i32, n)
        self.q_head = ti.field(i64, ())
        self.q_len = ti.field(i32, ())

    def _load_constants(self):
        s, g = self.spec, self.spec.geometry
        values = dict(gravity=s.gravity, mu=s.mu, mu_wall=s.mu_wall, wall_restitution=s.wall_normal_restitution,
                      v_cut=s.v_cut, p_reflect=s.p_reflect, insert_height=s.insert_height, lo_x=g.lo[0],
                      lo_y=g.lo[1], cell_w=self.cell_w, cell_h=self.cell_h, surface=g.hi[1], half_opening=0.0,
                      outlet_y=0.0, horizon=1e3, v_min_wall=s.v_min_wall, v_min_pair=s.v_min_pair)
        if g.outlet is not None:
            values.update(half_opening=0.5 * (g.outlet.x1 - g.outlet.x0), outlet_y=g.outlet.y)
        for name in RUNTIME_PARAMETERS:
            getattr(self.par, name)[None] = float(values[name])
        self.seed[None] = int(s.seed)
        self.radius.from_numpy(np.asarray(s.radius, dtype=np.float64))
        self.mass.from_numpy(np.asarray(s.mass, dtype=np.float64))
        nw = max(1, len(g.walls))
        wp, wn, wu, wb = np.zeros((nw, 2)), np.zeros((nw, 2)), np.zeros((nw, 2)), np.zeros(nw, np.int32)
        for k, w in enumerate(g.walls):
            wp[k], wn[k], wu[k], wb[k] = w.point, w.normal, w.direction, int(w.bounded)
        self.wall_p.from_numpy(wp)
        self.wall_n.from_numpy(wn)
        self.wall_u.from_numpy(wu)
        self.wall_b.from_numpy(wb)
        cp = np.zeros((max(1, len(g.corners)), 2))
        for k, c in enumerate(g.corners):
            cp[k] = c
        self.corner_p.from_numpy(cp)

    # ------------------------------------------------------------------ kernels
    def _build_kernels(self):  # noqa: C901 - one closure per kernel family, by design
        F = self.features
        GRAV, INEL, NW, NC, OUTLET = F.gravity, F.inelastic, F.n_walls, F.n_corners, F.outlet
        N, P, NCX, NCY, CAP = self.n, self.P, self.ncx, self.ncy, self.cap
        SER = self.serial_sync  # synchronisation loops serialized for small N (SERIAL_SYNC_MAX_N)
        ZENO = int(self.spec.zeno_events)
        TRIES = int(self.spec.insert_tries)
        KEEP = bool(self.spec.keep_exit_velocity)
        pos, vel, t_loc, radius, mass, present = self.pos, self.vel, self.t_loc, self.radius, self.mass, self.present
        ncoll, coll_since, reins_total, reins_since = self.ncoll, self.coll_since, self.reins_total, self.reins_since
        ev_time, ev_kind, ev_partner, ev_pcount, tree = self.ev_time, self.ev_kind, self.ev_partner, self.ev_pcount, self.tree
        tree_t = self.tree_t
        cell_count, cell_list, disk_cell, disk_slot = self.cell_count, self.cell_list, self.disk_cell, self.disk_slot
        wall_p, wall_n, wall_u, wall_b, corner_p = self.wall_p, self.wall_n, self.wall_u, self.wall_b, self.corner_p
        par, seed, clock, status, zero_run = self.par, self.seed, self.clock, self.status, self.zero_run
        counts, dissipated, max_overlap, scan, rng_counter = self.counts, self.dissipated, self.max_overlap, self.scan, self.rng_counter
        queue, q_head, q_len = self.queue, self.q_head, self.q_len

        @ti.func
        def grav():
            G = 0.0
            if ti.static(GRAV):
                G = par.gravity[None]
            return G

        @ti.func
        def position_at(i, t):
            dt = t - t_loc[i]
            p = pos[i] + vel[i] * dt
            if ti.static(GRAV):
                p[1] -= 0.5 * par.gravity[None] * dt * dt
            return p

        @ti.func
        def velocity_at(i, t):
            v = vel[i]
            if ti.static(GRAV):
                v[1] -= par.gravity[None] * (t - t_loc[i])
            return v

        @ti.func
        def advance(i, t):
            p = position_at(i, t)
            v = velocity_at(i, t)
            pos[i] = p
            vel[i] = v
            t_loc[i] = t

        @ti.func
        def kinetic(i):
            return 0.5 * mass[i] * vel[i].dot(vel[i])

        @ti.func
        def cell_of(p):
            cx = ti.cast(ti.floor((p[0] - par.lo_x[None]) / par.cell_w[None]), ti.i32)
            cy = ti.cast(ti.floor((p[1] - par.lo_y[None]) / par.cell_h[None]), ti.i32)
            cx = ti.min(ti.max(cx, 0), NCX - 1)
            cy = ti.min(ti.max(cy, 0), NCY - 1)
            return cy * NCX + cx

        @ti.func
        def block_cell(c, m):
            """Cell m (0..8, rows from the bottom) of the 3 x 3 block around cell c; -1 off the grid."""
            nx = c % NCX + m % 3 - 1
            ny = c // NCX + m // 3 - 1
            cc = -1
            if 0 <= nx < NCX and 0 <= ny < NCY:
                cc = ny * NCX + nx
            return cc

        @ti.func
        def fail(code, i, j, kind):
            if status[0] == 0:
                status[0] = code
                status[1] = i
                status[2] = j
                status[3] = kind

        @ti.func
        def cell_insert(i, c):
            k = cell_count[c]
            if k >= CAP:
                fail(ev.ERR_CELL_OVERFLOW, i, c, 0)
            else:
                cell_list[c, k] = i
                disk_slot[i] = k
                disk_cell[i] = c
                cell_count[c] = k + 1

        @ti.func
        def cell_remove(i):
            c = disk_cell[i]
            s = disk_slot[i]
            last = cell_count[c] - 1
            m = cell_list[c, last]
            cell_list[c, s] = m
            disk_slot[m] = s
            cell_count[c] = last
            disk_cell[i] = -1

        @ti.func
        def settle(k):
            """Node k takes the earlier of its children (ties to the lower disk index)."""
            a = tree[2 * k]
            b = tree[2 * k + 1]
            ta = tree_t[2 * k]
            tb = tree_t[2 * k + 1]
            # selects, not a branch: which child wins is a coin toss the branch predictor loses
            take_b = (b >= 0) & ((a < 0) | (tb < ta) | ((tb == ta) & (b < a)))
            tree[k] = ti.select(take_b, b, a)
            tree_t[k] = ti.select(take_b, tb, ta)

        @ti.func
        def tree_update(i):
            """Replay disk i's path to the root; stop where a node's winner no longer changes."""
            leaf = P + i
            tree_t[leaf] = ev_time[i]
            k = leaf >> 1
            while k >= 1:
                w0 = tree[k]
                t0 = tree_t[k]
                settle(k)
                if tree[k] == w0 and tree_t[k] == t0 and w0 != i:
                    break
                k >>= 1

        @ti.func
        def predict(i, t):
            """Earliest event of disk i from time t (the one big helper: one call site per kernel)."""
            best = INF
            kind = ev.NONE
            partner = -1
            pcount = ti.i64(0)
            if present[i] != 0:
                G = grav()
                r = position_at(i, t)
                v = velocity_at(i, t)
                R = radius[i]
                c = disk_cell[i]
                cx = c % NCX
                cy = c // NCX
                lo = vec2(-INF, -INF)
                hi = vec2(INF, INF)
                if cx > 0:
                    lo[0] = par.lo_x[None] + cx * par.cell_w[None]
                if cx < NCX - 1:
                    hi[0] = par.lo_x[None] + (cx + 1) * par.cell_w[None]
                if cy > 0:
                    lo[1] = par.lo_y[None] + cy * par.cell_h[None]
                if cy < NCY - 1:
                    hi[1] = par.lo_y[None] + (cy + 1) * par.cell_h[None]
                ce = cell_exit_time(r, v, lo, hi, G)
                if ce[0] < best:
                    best = ce[0]
                    kind = ev.CELL
                    partner = ti.cast(ce[1], ti.i32)
                # a wall farther than the disk can travel before its cell exit cannot come first
                reach = INF
                if best < INF:
                    reach = v.norm() * best + 0.5 * G * best * best
                for w in ti.static(range(NW)):
                    n_w = wall_n[w]
                    if n_w.dot(r - wall_p[w]) - R <= reach:
                        tw = wall_contact_time(r, v, R, wall_p[w], n_w, wall_u[w], wall_b[w], G)
                        if tw < best:
                            best = tw
                            kind = ev.WALL
                            partner = w
                # the same bound for corners and the outlet line, squared and with a margin, so it
                # only skips what the exact tests would reject too (no sqrt for the far ones)
                reach_m = reach + R + 1e-9 * (1.0 + reach + R)
                for k in ti.static(range(NC)):
                    d0 = r - corner_p[k]
                    if d0.dot(d0) <= reach_m * reach_m:
                        tmax = ti.min(best, par.horizon[None])
                        tc = corner_contact_time(r, v, R, corner_p[k], G, tmax)
                        if tc < best:
                            best = tc
                            kind = ev.CORNER
                            partner = k
                if ti.static(OUTLET):
                    if r[1] - par.outlet_y[None] <= reach_m:
                        to = line_crossing_time(r[1], v[1], par.outlet_y[None], G)
                        if to < best:
                            best = to
                            kind = ev.OUTLET
                            partner = 0
                for dy in ti.static(range(-1, 2)):
                    ny = cy + dy
                    if 0 <= ny < NCY:
                        for dx in ti.static(range(-1, 2)):
                            nx = cx + dx
                            if 0 <= nx < NCX:
                                cc = ny * NCX + nx
                                for s in range(cell_count[cc]):
                                    j = cell_list[cc, s]
                                    dr = r - position_at(j, t)
                                    dv = v - velocity_at(j, t)
                                    b = dr.dot(dv)
                                    sigma = R + radius[j]
                                    # an approaching pair (b < 0) collides no sooner than C / (-2b)
                                    # (C = |dr|^2 - sigma^2): skip those that cannot win.  One branch,
                                    # rarely taken, instead of a 50:50 one on b < 0: for b >= 0 the test
                                    # fails unless C <= 0 (a receding round-off overlap), and then
                                    # pair_contact_time is inf, so the same events win
                                    if (j != i) & (dr.dot(dr) - sigma * sigma < -2.0 * b * best):
                                        tp = pair_contact_time(dr, dv, sigma)
                                        if tp < best:
                                            best = tp
                                            kind = ev.PAIR
                                            partner = j
                                            pcount = ncoll[j]
            ev_time[i] = t + best
            ev_kind[i] = kind
            ev_partner[i] = partner
            ev_pcount[i] = pcount

        @ti.func
        def try_insert(i, t):
            """Place absent disk i at a random free spot above the surface (True on success)."""
            ok = 0
            R = radius[i]
            x_lo = par.lo_x[None] + R
            x_span = NCX * par.cell_w[None] - 2.0 * R
            y = par.surface[None] + par.insert_height[None]
            for _ in range(TRIES):
                if ok == 0:
                    u = rng.ti_uniform(seed[None], ti.u64(rng.STREAM_INSERT), ti.cast(rng_counter[rng.STREAM_INSERT], ti.u64))
                    rng_counter[rng.STREAM_INSERT] += 1
                    p = vec2(x_lo + u * x_span, y)
                    c = cell_of(p)
                    clear = 1
                    for m in range(9):
                        cc = block_cell(c, m)
                        if cc >= 0:
                            for s in range(cell_count[cc]):
                                j = cell_list[cc, s]
                                if (p - position_at(j, t)).norm() < R + radius[j]:
                                    clear = 0
                    if clear != 0:
                        ok = 1
                        pos[i] = p
                        if ti.static(not KEEP):
                            vel[i] = vec2(0.0, 0.0)
                        t_loc[i] = t
                        present[i] = 1
                        cell_insert(i, c)
                        reins_total[i] += 1
                        reins_since[i] += 1
                        counts[ev.INSERT] += 1
            return ok

        @ti.kernel
        def run_events(t_stop: ti.f64, max_events: ti.i64) -> ti.i64:
            n = ti.i64(0)
            ti.loop_config(serialize=True)
            for _ in range(1):
                while n < max_events and status[0] == 0:
                    i = tree[1]
                    t = ev_time[i]
                    if t != t:
                        fail(ev.ERR_NAN, i, ev_partner[i], ev_kind[i])
                        break
                    if not (t < t_stop):
                        break
                    if t < clock[None]:
                        fail(ev.ERR_NEGATIVE_TIME, i, ev_partner[i], ev_kind[i])
                        break
                    if t == clock[None]:
                        zero_run[None] += 1
                        if zero_run[None] > ZENO:
                            fail(ev.ERR_ZENO, i, ev_partner[i], ev_kind[i])
                            break
                    else:
                        zero_run[None] = 0
                    clock[None] = t
                    kind = ev_kind[i]
                    p = ev_partner[i]
                    j = -1
                    if kind == ev.PAIR:
                        if ncoll[p] != ev_pcount[i]:
                            counts[ev.STALE] += 1
                        else:
                            advance(i, t)
                            advance(p, t)
                            d = pos[i] - pos[p]
                            dist = d.norm()
                            sigma = radius[i] + radius[p]
                            max_overlap[None] = ti.max(max_overlap[None], sigma - dist)
                            nrm = d / dist
                            e0 = 0.0
                            if ti.static(INEL):
                                e0 = kinetic(i) + kinetic(p)
                            vv = pair_velocities(vel[i], vel[p], mass[i], mass[p], nrm, par.mu[None], par.v_cut[None], par.v_min_pair[None], INEL)
                            vel[i] = vec2(vv[0], vv[1])
                            vel[p] = vec2(vv[2], vv[3])
                            if ti.static(INEL):
                                dissipated[None] += e0 - kinetic(i) - kinetic(p)
                            ncoll[i] += 1
                            ncoll[p] += 1
                            coll_since[i] += 1
                            coll_since[p] += 1
                            counts[ev.PAIR] += 1
                            j = p
                    elif kind == ev.WALL:
                        advance(i, t)
                        nrm = vec2(0.0, 0.0)
                        for w in ti.static(range(NW)):
                            if p == w:
                                nrm = wall_n[w]
                                max_overlap[None] = ti.max(max_overlap[None], radius[i] - nrm.dot(pos[i] - wall_p[w]))
                        e0 = kinetic(i)
                        vel[i] = wall_velocity(vel[i], nrm, par.mu_wall[None], par.wall_restitution[None], par.v_cut[None], par.v_min_wall[None], INEL)
                        if ti.static(INEL):
                            dissipated[None] += e0 - kinetic(i)
                        ncoll[i] += 1
                        coll_since[i] += 1
                        counts[ev.WALL] += 1
                    elif kind == ev.CELL:
                        c = disk_cell[i]
                        cx = c % NCX
                        cy = c // NCX
                        if p == 0:
                            cx -= 1
                        elif p == 1:
                            cx += 1
                        elif p == 2:
                            cy -= 1
                        else:
                            cy += 1
                        cell_remove(i)
                        cell_insert(i, cy * NCX + cx)
                        counts[ev.CELL] += 1
                    else:
                        if ti.static(NC > 0):
                            if kind == ev.CORNER:
                                advance(i, t)
                                d = vec2(0.0, 0.0)
                                for k in ti.static(range(NC)):
                                    if p == k:
                                        d = pos[i] - corner_p[k]
                                dist = d.norm()
                                max_overlap[None] = ti.max(max_overlap[None], radius[i] - dist)
                                e0 = kinetic(i)
                                vel[i] = wall_velocity(vel[i], d / dist, par.mu_wall[None], par.wall_restitution[None], par.v_cut[None], par.v_min_wall[None], INEL)
                                if ti.static(INEL):
                                    dissipated[None] += e0 - kinetic(i)
                                ncoll[i] += 1
                                coll_since[i] += 1
                                counts[ev.CORNER] += 1
                        if ti.static(OUTLET):
                            if kind == ev.OUTLET:
                                advance(i, t)
                                counts[ev.OUTLET] += 1
                                ncoll[i] += 1
                                if ti.abs(pos[i][0]) > par.half_opening[None] + 1e-9:
                                    fail(ev.ERR_ESCAPED, i, -1, kind)
                                u = rng.ti_uniform(seed[None], ti.u64(rng.STREAM_REFLECT),
                                                   ti.cast(rng_counter[rng.STREAM_REFLECT], ti.u64))
                                rng_counter[rng.STREAM_REFLECT] += 1
                                if u < par.p_reflect[None]:
                                    vel[i][1] = ti.abs(vel[i][1])
                                    counts[ev.REFLECT] += 1
                                else:
                                    counts[ev.EXIT] += 1
                                    cell_remove(i)
                                    present[i] = 0
                                    if try_insert(i, t) == 0:
                                        queue[ti.cast((q_head[None] + q_len[None]) % N, ti.i32)] = i
                                        q_len[None] += 1
                    n += 1
                    for k in range(2):
                        d = i if k == 0 else j
                        if d >= 0:
                            predict(d, t)
                            tree_update(d)
            return n

        @ti.kernel
        def prepare_all(t: ti.f64):
            """One launch: cells rebuilt in disk order and the re-insertion queue retried (serial),
            then, unless that failed, every disk predicted and the calendar rebuilt."""
            ti.loop_config(serialize=True)
            for c in range(NCX * NCY):
                cell_count[c] = 0
            ti.loop_config(serialize=True)
            for i in range(N):
                if present[i] != 0:
                    cell_insert(i, cell_of(pos[i]))
                else:
                    disk_cell[i] = -1
            if ti.static(OUTLET):
                ti.loop_config(serialize=True)
                for _ in range(1):
                    m = q_len[None]
                    for _k in range(m):
                        i = queue[ti.cast(q_head[None] % N, ti.i32)]
                        q_head[None] += 1
                        q_len[None] -= 1
                        if try_insert(i, t) == 0:
                            queue[ti.cast((q_head[None] + q_len[None]) % N, ti.i32)] = i
                            q_len[None] += 1
            ti.loop_config(serialize=SER)
            for i in range(N):
                if status[0] == 0:  # a full cell stops here: _check_status reports it
                    predict(i, t)
            ti.loop_config(serialize=SER)
            for k in range(P):
                tree[P + k] = k if k < N else -1
                if k < N:
                    tree_t[P + k] = ev_time[k]
                else:
                    tree_t[P + k] = INF
            ti.loop_config(serialize=True)
            for m in range(P - 1):
                settle(P - 1 - m)

        @ti.kernel
        def predict_listed(t: ti.f64, disks: ti.types.ndarray()):
            """Serial: re-predict the listed disks (repeats allowed) at time t, in list order."""
            ti.loop_config(serialize=True)
            for m in range(disks.shape[0]):
                predict(disks[m], t)

        @ti.kernel
        def calendar_listed(disks: ti.types.ndarray()):
            """Serial: replay the listed disks' calendar paths, in list order."""
            ti.loop_config(serialize=True)
            for m in range(disks.shape[0]):
                tree_update(disks[m])

        @ti.kernel
        def scan_state(t: ti.f64, advance_first: ti.template()):
            """Parallel min/max scans (thread-count independent): overlap, NaN, surface; with
            ``advance_first`` every present disk is first advanced to t and the clock set to t
            (the synchronisation, in one launch)."""
            if ti.static(advance_first):
                ti.loop_config(serialize=SER)
                for i in range(N):
                    if present[i] != 0:
                        advance(i, t)
                clock[None] = t
            scan[0] = -INF
            scan[1] = 0.0
            scan[2] = -INF
            ti.loop_config(serialize=SER)
            for i in range(N):
                if present[i] != 0:
                    p = pos[i]
                    v = vel[i]
                    if p[0] != p[0] or p[1] != p[1] or v[0] != v[0] or v[1] != v[1]:
                        ti.atomic_max(scan[1], 1.0)
                    ti.atomic_max(scan[2], p[1])
                    c = cell_of(p)
                    for m in range(9):
                        cc = block_cell(c, m)
                        if cc >= 0:
                            for s in range(cell_count[cc]):
                                j = cell_list[cc, s]
                                if j > i:
                                    ti.atomic_max(scan[0], radius[i] + radius[j] - (p - pos[j]).norm())
                    for w in ti.static(range(NW)):
                        dw = wall_n[w].dot(p - wall_p[w])
                        if wall_b[w] == 0 or (p - wall_p[w]).dot(wall_u[w]) >= 0.0:
                            ti.atomic_max(scan[0], radius[i] - dw)
                    for k in ti.static(range(NC)):
                        ti.atomic_max(scan[0], radius[i] - (p - corner_p[k]).norm())

        @ti.kernel
        def export_frame(p_out: ti.types.ndarray(), v_out: ti.types.ndarray(), present_out: ti.types.ndarray(),
                         coll_out: ti.types.ndarray(), reins_out: ti.types.ndarray(), counts_out: ti.types.ndarray()):
            """Copy the synchronised per-disk state and the event counts out and reset the
            since-counters (one launch)."""
            for k in ti.static(range(ev.N_COUNTS)):
                counts_out[k] = counts[k]
            ti.loop_config(serialize=SER)
            for i in range(N):
                for d in ti.static(range(2)):
                    p_out[i, d] = pos[i][d]
                    v_out[i, d] = vel[i][d]
                present_out[i] = present[i]
                coll_out[i] = coll_since[i]
                reins_out[i] = reins_since[i]
                coll_since[i] = 0
                reins_since[i] = 0

        self._run_events = run_events
        self._export_frame = export_frame
        self._prepare_all = prepare_all
        self._predict_listed = predict_listed
        self._calendar_listed = calendar_listed
        self._scan_state = scan_state

    # ------------------------------------------------------------------ driving
    def load(self, pos: np.ndarray, vel: np.ndarray, t: float, present: Optional[np.ndarray] = None, *,
             surface: Optional[float] = None) -> None:
        """Set a fresh state at time t (all counters zero) and prepare it (``surface``: as for
        :meth:`prepare`)."""
        n = self.n
        self.set_state({
            "pos": pos, "vel": vel, "t": t,
            "present": np.ones(n, np.int32) if present is None else present,
            "ncoll": np.zeros(n, np.int64), "reins_total": np.zeros(n, np.int64),
            "queue": np.zeros(n, np.int32), "q_head": 0, "q_len": 0,
            "rng_counter": np.zeros(rng.N_STREAMS, np.int64), "counts": np.zeros(ev.N_COUNTS, np.int64),
            "dissipated": 0.0, "max_overlap": -np.inf, "zero_run": 0,
        }, surface=surface)

    def set_state(self, s: dict, *, surface: Optional[float] = None) -> None:
        """Restore a state from :meth:`get_state` (or :meth:`load`) and prepare it (``surface``:
        as for :meth:`prepare`)."""
        n = self.n
        self.pos.from_numpy(np.ascontiguousarray(s["pos"], dtype=np.float64).reshape(n, 2))
        self.vel.from_numpy(np.ascontiguousarray(s["vel"], dtype=np.float64).reshape(n, 2))
        self.t_loc.fill(float(s["t"]))
        self.clock[None] = float(s["t"])
        self.present.from_numpy(np.asarray(s["present"], dtype=np.int32))
        self.ncoll.from_numpy(np.asarray(s["ncoll"], dtype=np.int64))
        self.reins_total.from_numpy(np.asarray(s["reins_total"], dtype=np.int64))
        self.queue.from_numpy(np.asarray(s["queue"], dtype=np.int32))
        self.q_head[None] = int(s["q_head"])
        self.q_len[None] = int(s["q_len"])
        self.rng_counter.from_numpy(np.asarray(s["rng_counter"], dtype=np.int64))
        self.counts.from_numpy(np.asarray(s["counts"], dtype=np.int64))
        self.dissipated[None] = float(s["dissipated"])
        self.max_overlap[None] = float(s["max_overlap"])
        self.zero_run[None] = int(s["zero_run"])
        self.coll_since.fill(0)
        self.reins_since.fill(0)
        self.status.fill(0)
        self.prepare(float(s["t"]), surface=surface)

    def get_state(self) -> dict:
        """The exact restart state at a synchronisation (call after :meth:`synchronise`)."""
        return {
            "pos": self.pos.to_numpy(), "vel": self.vel.to_numpy(), "t": float(self.clock[None]),
            "present": self.present.to_numpy(), "ncoll": self.ncoll.to_numpy(),
            "reins_total": self.reins_total.to_numpy(), "queue": self.queue.to_numpy(),
            "q_head": int(self.q_head[None]), "q_len": int(self.q_len[None]),
            "rng_counter": self.rng_counter.to_numpy(), "counts": self.counts.to_numpy(),
            "dissipated": float(self.dissipated[None]), "max_overlap": float(self.max_overlap[None]),
            "zero_run": int(self.zero_run[None]),
        }

    def prepare(self, t: float, *, surface: Optional[float] = None) -> None:
        """Rebuild cells (and retry the queue), predict every disk, rebuild the calendar.

        ``surface``: the height the queue is re-inserted above (at + insert_height) from t on,
        which the scene computes from the synchronised state; None: the highest present centre
        (a scan of the state).  Only a scene with an outlet reads it.
        """
        if self.features.outlet:  # only re-insertion reads the surface
            y = surface
            if y is None:  # the highest present centre, from a scan of the state
                self._scan_state(0.0, False)
                y = float(self.scan[2])
            if math.isfinite(y):
                self.par.surface[None] = y
        self._prepare_all(t)
        self._check_status()

    def repredict(self, disks) -> None:
        """Predict the next event of each listed disk again, at the engine's clock, and update
        the calendar, walking the data in the order given (benchmarks/bench_predict.py times
        its two kernels).  Right after :meth:`prepare` every event stays as it was, bit for bit
        (the same inputs); at other times it moves the listed disks' predictions to the clock,
        which is valid but changes the trajectory in the last bits."""
        order = np.ascontiguousarray(disks, dtype=np.int32)
        if order.size and (order.min() < 0 or order.max() >= self.n):
            raise ValueError(f"repredict: disk indices must lie in [0, {self.n - 1}]")
        self._predict_listed(float(self.clock[None]), order)
        self._calendar_listed(order)
        self._check_status()

    def run(self, t_stop: float, max_events: int) -> int:
        """Process events with time < t_stop, at most ``max_events``; returns the number run."""
        n = int(self._run_events(float(t_stop), int(max_events)))
        self._check_status()
        return n

    def next_event_time(self) -> float:
        return float(self.ev_time[int(self.tree[1])])

    def synchronise(self, t: float) -> dict:
        """Advance every disk to t (all events before t must have run) and scan the state.

        Returns {"overlap": deepest overlap now, "surface": highest centre}.
        """
        self._scan_state(float(t), True)  # advances every disk to t and sets the clock
        scan = [float(self.scan[k]) for k in range(3)]  # element reads: no parallel launch
        if scan[1] != 0.0:
            raise EngineError(ev.ERR_NAN, "NaN in positions or velocities at synchronisation", self.dump([]))
        return {"overlap": scan[0], "surface": scan[2]}

    def take_frame(self) -> dict:
        """The synchronised state for a snapshot, read in one launch: pos, vel [N, 2], present [N]
        i32, the per-disk collisions and re-insertions since the previous call (then reset), and
        the cumulative event counts [events.N_COUNTS] i64."""
        n = self.n
        out = {"pos": np.empty((n, 2)), "vel": np.empty((n, 2)), "present": np.empty(n, np.int32),
               "collisions": np.empty(n, np.int64), "reinsertions": np.empty(n, np.int32),
               "counts": np.empty(ev.N_COUNTS, np.int64)}
        self._export_frame(out["pos"], out["vel"], out["present"], out["collisions"], out["reinsertions"],
                           out["counts"])
        return out

    def _check_status(self) -> None:
        if int(self.status[0]) == 0:  # one element read (to_numpy is a parallel launch, ~0.15 ms)
            return
        st = self.status.to_numpy()
        code, i, j, kind = (int(x) for x in st)
        disks = [i] + ([j] if kind == ev.PAIR and j >= 0 else [])
        if code == ev.ERR_CELL_OVERFLOW:  # j is the full cell (fail(ERR_CELL_OVERFLOW, disk, cell, 0))
            where = (f"disk {i} entering cell {j} (column {j % self.ncx}, row {j // self.ncx}), already holding "
                     f"{self.cap} disks: raise run.cell_capacity")
        else:
            where = f"disk {i}, event kind {ev.NAMES.get(kind, kind)}, partner {j}"
        msg = f"engine stopped at t = {self.clock[None]!r}: {ev.STATUS_TEXT.get(code, 'unknown fault')} ({where})"
        raise EngineError(code, msg, self.dump(disks))

    def dump(self, disks: list[int]) -> dict:
        """State of the named disks, for error reports."""
        out = {}
        for i in disks:
            if 0 <= i < self.n:
                out[int(i)] = {
                    "pos": self.pos[i].to_numpy().tolist(), "vel": self.vel[i].to_numpy().tolist(),
                    "t_local": float(self.t_loc[i]), "radius": float(self.radius[i]),
                    "present": int(self.present[i]), "cell": int(self.disk_cell[i]),
                    "next_event": (float(self.ev_time[i]), ev.NAMES.get(int(self.ev_kind[i]), "none"),
                                   int(self.ev_partner[i])),
                }
        return out

    def event_counts(self) -> dict[str, int]:
        c = self.counts.to_numpy()
        return {name: int(c[k]) for k, name in ev.NAMES.items()}
