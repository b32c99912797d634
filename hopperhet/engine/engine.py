"""The event engine: state in Taichi fields, its runtime parameters and the Python driver.

The kernels that advance the state are assembled in :mod:`.kernels` from the event families
of :mod:`.events` (one module each), :mod:`.dynamics`, :mod:`.cells` and :mod:`.calendar`.

State (all f64 unless noted; N disks, C = STRIDE x ROWS cells, all allocated to capacities):
    pos [N, 2], vel [N, 2], t_loc [N]   position and velocity at each disk's local time
    radius [N], mass [N], present [N] i32 (0 while waiting to be re-inserted)
    ncoll [N] i64   velocity-change counter (invalidates partners' predictions)
    ev_time [N], ev_kind [N] i32, ev_partner [N] i32, ev_pcount [N] i64   next event of each disk
    tree [2P] i32   tournament tree over ev_time (P = next power of two >= N, 1024); tree[1] is next
    cell_count [C] i32, cell_list [C, SLOTS] i32, disk_cell [N] i32, disk_slot [N] i32

Fields are allocated to capacities, not to the scene's sizes: P disks (MIN_DISK_CAPACITY at
least), a cell grid of STRIDE columns (a power of two, so cell c is column c % STRIDE and row
c // STRIDE without a division) by ROWS rows, and SLOTS list slots per cell.  The scene's own
sizes (N, the columns and rows it uses, the per-cell limit cap) are runtime values in
``EventEngine.dims``, so scenes within the same capacities share compiled kernels
(:meth:`EventEngine.compile_key`): a sweep over openings, widths or disk counts compiles once
per process.  Entries past the scene's sizes are never read.

Disks are advanced lazily: only the disks an event touches are moved to the event time.
The event loop (:meth:`EventEngine.run`) is one serialized kernel that processes events
until a stop time or a batch size; Python runs only between batches.  At each
synchronisation (:meth:`EventEngine.synchronise` then :meth:`EventEngine.prepare`) all disks
are advanced to a common time, the cell lists are rebuilt in disk order, every disk's next
event is predicted and the calendar rebuilt, in parallel loops (serialized below
SERIAL_SYNC_MAX_N disks, where a parallel launch costs more than the work): the state after
``prepare`` is a pure function of the arrays :meth:`EventEngine.get_state` returns, which
makes every synchronisation an exact restart point.

Above SORT_MIN_N disks (``EngineSpec.sort_disks``) every ``prepare`` first re-sorts the disks
in memory into cell order (:mod:`.ordering`, a pure function of the state).  The fields then
hold disk ``ident[k]`` at place k; every method of the driver takes and returns disks by
identity (the files' index), so the sort is invisible outside the engine, except in the cell
lists, which hold places.

Scene features are compile-time (``ti.static``): no gravity arithmetic without gravity, no
inelastic branch when every restitution is 1, no corner, outlet or periodic-image code where
there is none.
"""

import math
from dataclasses import dataclass
from typing import Optional

import numpy as np
import taichi as ti

from hopperhet import rng
from hopperhet.errors import SimulationError
from hopperhet.engine import boundary
from hopperhet.engine import events as ev
from hopperhet.engine.ordering import SORT_CHOICES, SORT_MIN_N, cell_order
from hopperhet.geometry import SceneGeometry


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
    "period_x", "period_y",  # lengths of the periodic directions (the grid's extent; 0 if not periodic)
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
    """Compile-time structure of a scene: ``families`` the event families compiled in, in the
    order prediction asks them (:data:`~.kernels.FAMILIES`)."""

    gravity: bool
    inelastic: bool
    n_walls: int
    n_corners: int
    outlet: bool
    periodic_x: bool = False
    periodic_y: bool = False
    families: tuple[str, ...] = ()


def default_families(geometry: SceneGeometry) -> tuple[str, ...]:
    """The event families of ``geometry``, in prediction order: the cell exit first (it bounds
    the reach that prunes the rest), wall (if it has walls), corner (if corners), outlet (if an
    outlet), then pair."""
    return ("cell",) + (("wall",) if geometry.walls else ()) + (("corner",) if geometry.corners else ()) \
        + (("outlet",) if geometry.outlet is not None else ()) + ("pair",)


def check_families(events: tuple[str, ...], geometry: SceneGeometry) -> None:
    """ValueError unless ``events`` are known families, each once, naming the geometry's
    boundaries and nothing it lacks (a wall, corner or outlet left out would let disks through)."""
    from hopperhet.engine.kernels import FAMILIES

    unknown = [name for name in events if name not in FAMILIES]
    if unknown or len(set(events)) != len(events):
        raise ValueError(f"events = {events!r}: expected distinct names among {', '.join(FAMILIES)}")
    has = {"wall": bool(geometry.walls), "corner": bool(geometry.corners), "outlet": geometry.outlet is not None}
    for name, present in has.items():
        if present != (name in events):
            raise ValueError(f"events = {events!r}: the geometry {'has' if present else 'has no'} {name}s, so "
                             f"'{name}' must {'' if present else 'not '}be named")
    if "pair" not in events or "cell" not in events:
        raise ValueError(f"events = {events!r}: 'cell' (the cell lists) and 'pair' are needed in every scene")


@dataclass(frozen=True)
class EngineSpec:
    """Everything the engine needs: geometry, disks, collision rules, outlet rules.

    radius, mass: [N] arrays.  gravity: magnitude along -y.  ``inelastic=None`` derives the
    flag from the restitutions (any below 1); forcing True compiles the general kernel.
    ``events``: the event families the scene names (:data:`~.kernels.FAMILIES`), in the order
    prediction asks them; None takes :func:`default_families` of the geometry.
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
    sort_disks: str = "auto"  # re-sort into cell order at each prepare: auto (above SORT_MIN_N disks), always, never
    events: Optional[tuple[str, ...]] = None  # the event families, in prediction order; None: default_families

    @property
    def features(self) -> Features:
        g = self.geometry
        inel = self.inelastic
        if inel is None:
            inel = not (self.mu == 1.0 and self.mu_wall == 1.0 and self.wall_normal_restitution == 1.0)
        px, py = (bool(p) for p in g.periodic)
        families = default_families(g) if self.events is None else tuple(self.events)
        check_families(families, g)
        if self.general:  # every feature compiled in; periodicity is the scene's physics, not a feature to add
            return Features(True, True, len(g.walls), len(g.corners), g.outlet is not None, px, py, families)
        return Features(self.gravity != 0.0, bool(inel), len(g.walls), len(g.corners), g.outlet is not None, px, py,
                        families)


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


#: Smallest capacities of an engine (disks, cell columns, cell rows, slots per cell): the
#: scenes of a sweep, a calibration or a test session share one compiled engine as long as
#: they fit, at the cost of a few unused entries (a 1024-disk capacity for a 6-disk test).
MIN_DISK_CAPACITY = 1024
MIN_COLUMNS = 32
MIN_ROWS = 64
MIN_SLOTS = 8

#: The engine's runtime sizes, members of the struct field ``EventEngine.dims`` (kernels read
#: ``dims.n[None]``): the disk count, the cell grid's columns and rows, the most disks a cell
#: may hold (more stops the run with ERR_CELL_OVERFLOW) and the zero-time event limit.
RUNTIME_SIZES = ("n", "ncx", "ncy", "cap", "zeno")

#: Largest disk count whose synchronisation kernels run serialized (``HOPPERHET_SYNC_LOOPS``,
#: :func:`hopperhet.runtime.sync_loops`, overrides it).  The per-disk work of a synchronisation
#: is under 0.2 us, so below some thousands of disks a parallel loop can only add its launch
#: cost: benchmarks/bench_sync.py measured 3.5 ms against 2.5 ms a synchronisation with seven
#: launches (commit 9da9346), and, with the three launches since 852da3e, 2.3 against 2.5 ms,
#: equal within its noise.  Every synchronisation kernel is per disk
#: or a min/max, so either way gives bitwise the same state.
SERIAL_SYNC_MAX_N = 8192

#: The per-disk fields a disk takes along when it moves place in a sort; the predictions, cell
#: lists and calendar are rebuilt from them by the prepare that follows.
SORTED_FIELDS = ("pos", "vel", "t_loc", "radius", "mass", "present", "ncoll", "coll_since", "reins_total",
                 "reins_since")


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
    #: field, the features, the capacities and the synchronisation loop mode are baked into the
    #: compiled kernels (:meth:`compile_key`).
    RUNTIME_FIELDS = frozenset({"geometry", "radius", "mass", "seed", "gravity", "mu", "mu_wall",
                                "wall_normal_restitution", "v_cut", "v_min_wall", "v_min_pair", "p_reflect",
                                "insert_height", "cell_capacity", "zeno_events", "sort_disks"})

    @staticmethod
    def sizes(spec: EngineSpec) -> dict:
        """The scene's sizes: n disks, an ncx x ncy grid of cells cell_w x cell_h no smaller than
        the largest diameter (with a hair of margin for round-off), at most cap disks a cell."""
        n = int(len(spec.radius))
        g = spec.geometry
        d_max = 2.0 * float(np.max(spec.radius))
        width, height = g.hi[0] - g.lo[0], g.hi[1] - g.lo[1]
        ncx = max(1, int(math.floor(width / (d_max * (1.0 + 1e-9)))))
        ncy = max(1, int(math.floor(height / (d_max * (1.0 + 1e-9)))))
        for axis, cells, extent in (("x", ncx, width), ("y", ncy, height)):
            if g.periodic["xy".index(axis)] and cells < boundary.MIN_PERIODIC_CELLS:
                raise ValueError(f"a periodic direction must hold at least {boundary.MIN_PERIODIC_CELLS} cells "
                                 f"of the largest diameter {d_max:g}: {axis} is {extent:g} long")
        cell_w, cell_h = width / ncx, height / ncy
        cap = int(spec.cell_capacity) or packing_capacity(cell_w, cell_h, 2.0 * float(np.min(spec.radius)))
        return dict(n=n, ncx=ncx, ncy=ncy, cell_w=cell_w, cell_h=cell_h, cap=cap)

    @classmethod
    def capacities(cls, spec: EngineSpec) -> tuple:
        """(P, STRIDE, ROWS, SLOTS): the powers of two, no smaller than the MIN_ values, that hold
        the scene's disks, cell columns, cell rows and slots per cell."""
        z = cls.sizes(spec)
        return (_next_pow2(max(z["n"], MIN_DISK_CAPACITY)), _next_pow2(max(z["ncx"], MIN_COLUMNS)),
                _next_pow2(max(z["ncy"], MIN_ROWS)), _next_pow2(max(z["cap"], MIN_SLOTS)))

    @classmethod
    def compile_key(cls, spec: EngineSpec) -> tuple:
        """What the compiled kernels depend on: two specs with equal keys can share them."""
        import dataclasses

        caps = cls.capacities(spec)
        parts = [spec.features, caps, serial_sync(caps[0])]
        parts += [(f.name, getattr(spec, f.name)) for f in dataclasses.fields(spec) if f.name not in cls.RUNTIME_FIELDS]
        return tuple(parts)

    def rebind(self, spec: EngineSpec) -> None:
        """Run ``spec`` on these compiled kernels (Taichi compiles every new engine anew, tens of
        seconds): loads its constants; the state then comes from :meth:`load` or :meth:`set_state`
        as for a new engine.  ValueError if ``spec`` needs other kernels."""
        if self.compile_key(spec) != self._compile_key:
            raise ValueError("rebind: the spec differs from the compiled one outside EventEngine.RUNTIME_FIELDS "
                             "or needs other capacities")
        self._set_spec(spec)
        self._load_constants()

    def __init__(self, spec: EngineSpec):
        self.features = spec.features
        self.P, self.STRIDE, self.ROWS, self.SLOTS = self.capacities(spec)
        self.serial_sync = serial_sync(self.P)  # P <= SERIAL_SYNC_MAX_N (a power of two) iff n is
        self._set_spec(spec)
        self._compile_key = self.compile_key(spec)
        self._allocate()
        self._put_rank()
        self._load_constants()
        self._build_kernels()

    def _set_spec(self, spec: EngineSpec) -> None:
        if spec.sort_disks not in SORT_CHOICES:
            raise ValueError(f"sort_disks = {spec.sort_disks!r}: expected one of {', '.join(SORT_CHOICES)}")
        self.spec = spec
        z = self.sizes(spec)
        self.n, self.ncx, self.ncy, self.cap = z["n"], z["ncx"], z["ncy"], z["cap"]
        self.sorting = spec.sort_disks == "always" or (spec.sort_disks == "auto" and self.n > SORT_MIN_N)
        self.ident = np.arange(self.n)  # the disk at each place (the identity until a sort)
        self.cell_w, self.cell_h = z["cell_w"], z["cell_h"]
        self.n_cells = self.ncx * self.ncy

    def disk_array(self, name: str) -> np.ndarray:
        """A per-disk field's values for the scene's n disks, by identity (the field holds P
        entries, in place order)."""
        return self._by_identity(getattr(self, name).to_numpy()[: self.n])

    def _by_identity(self, a: np.ndarray) -> np.ndarray:
        """Per-place values [n, ...] reordered by identity."""
        if not self.sorting:
            return a
        out = np.empty_like(a)
        out[self.ident] = a
        return out

    def _put(self, name: str, values, dtype) -> None:
        """Fill a per-disk field from n values in place order (the entries past n zeroed)."""
        a = np.zeros((self.P, 2) if name in ("pos", "vel") else (self.P,), dtype=dtype)
        a[: self.n] = np.asarray(values, dtype=dtype).reshape((self.n,) + a.shape[1:])
        getattr(self, name).from_numpy(a)

    # ------------------------------------------------------------------ fields
    def _allocate(self):
        n, f64, i32, i64 = self.P, ti.f64, ti.i32, ti.i64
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
        self.cell_count = ti.field(i32, self.STRIDE * self.ROWS)
        self.cell_list = ti.field(i32, (self.STRIDE * self.ROWS, self.SLOTS))
        self.disk_cell = ti.field(i32, n)
        self.disk_slot = ti.field(i32, n)
        # the identity of the disk at each place (places past n: their own number), the key that
        # breaks exact time ties in the calendar and the pair scan, so that the order in memory
        # cannot change which of two simultaneous events comes first
        self.rank = ti.field(i32, n)
        nw, nc = max(1, self.features.n_walls), max(1, self.features.n_corners)
        self.wall_p = ti.Vector.field(2, f64, nw)
        self.wall_n = ti.Vector.field(2, f64, nw)
        self.wall_u = ti.Vector.field(2, f64, nw)
        self.wall_b = ti.field(i32, nw)
        self.corner_p = ti.Vector.field(2, f64, nc)
        # runtime scalars (kernel-visible numbers are fields, never frozen Python values)
        self.par = ti.Struct.field({name: f64 for name in RUNTIME_PARAMETERS}, shape=())
        self.dims = ti.Struct.field({"n": i32, "ncx": i32, "ncy": i32, "cap": i32, "zeno": i64}, shape=())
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
                      outlet_y=0.0, horizon=1e3, v_min_wall=s.v_min_wall, v_min_pair=s.v_min_pair,
                      period_x=g.period()[0], period_y=g.period()[1])
        if g.outlet is not None:
            values.update(half_opening=0.5 * (g.outlet.x1 - g.outlet.x0), outlet_y=g.outlet.y)
        for name in RUNTIME_PARAMETERS:
            getattr(self.par, name)[None] = float(values[name])
        sizes = dict(n=self.n, ncx=self.ncx, ncy=self.ncy, cap=self.cap, zeno=int(s.zeno_events))
        for name in RUNTIME_SIZES:
            getattr(self.dims, name)[None] = sizes[name]
        self.seed[None] = int(s.seed)
        self._put("radius", s.radius, np.float64)
        self._put("mass", s.mass, np.float64)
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
    def _build_kernels(self):
        """The kernels over these fields, assembled from the scene's event families (:mod:`.kernels`)."""
        from hopperhet.engine import kernels

        k = kernels.build(self)
        self._run_events = k.run_events
        self._export_frame = k.export_frame
        self._prepare_all = k.prepare_all
        self._predict_listed = k.predict_listed
        self._calendar_listed = k.calendar_listed
        self._scan_state = k.scan_state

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
        if self.sorting:  # the state comes by identity: place k holds disk k until prepare sorts
            self.ident = np.arange(self.n)
            self._put("radius", self.spec.radius, np.float64)
            self._put("mass", self.spec.mass, np.float64)
        self._put("pos", s["pos"], np.float64)
        self._put("vel", s["vel"], np.float64)
        self.t_loc.fill(float(s["t"]))
        self.clock[None] = float(s["t"])
        self._put("present", s["present"], np.int32)
        self._put("ncoll", s["ncoll"], np.int64)
        self._put("reins_total", s["reins_total"], np.int64)
        self._put("queue", s["queue"], np.int32)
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
        self._put_rank()
        self.prepare(float(s["t"]), surface=surface)

    def get_state(self) -> dict:
        """The exact restart state at a synchronisation (call after :meth:`synchronise`)."""
        return {
            "pos": self.disk_array("pos"), "vel": self.disk_array("vel"), "t": float(self.clock[None]),
            "present": self.disk_array("present"), "ncoll": self.disk_array("ncoll"),
            "reins_total": self.disk_array("reins_total"), "queue": self.ident[self.queue.to_numpy()[: self.n]],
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
        if self.sorting:
            self._sort()
        self._prepare_all(t)
        self._check_status()

    def _sort(self) -> None:
        """Move the disks into cell order (:func:`.ordering.cell_order`), each with its per-disk
        fields (SORTED_FIELDS), and the queue's entries with them; ``prepare`` goes on from there."""
        n = self.n
        g = self.spec.geometry
        fields = {name: getattr(self, name).to_numpy() for name in SORTED_FIELDS}  # each read once
        order = cell_order(fields["pos"][:n], fields["present"][:n], self.ident, g.lo, (self.cell_w, self.cell_h),
                           self.ncx, self.ncy)
        if np.array_equal(order, np.arange(n)):
            return
        for name, a in fields.items():
            a[:n] = a[:n][order]
            getattr(self, name).from_numpy(a)
        place = np.empty(n, np.int32)
        place[order] = np.arange(n, dtype=np.int32)  # where each place's disk went
        q = self.queue.to_numpy()
        q[:n] = place[q[:n]]
        self.queue.from_numpy(q)
        self.ident = self.ident[order]
        self._put_rank()

    def _put_rank(self) -> None:
        """Upload ``rank``: the identity at each of the n places, the place itself beyond."""
        rank = np.arange(self.P, dtype=np.int32)
        rank[: self.n] = self.ident
        self.rank.from_numpy(rank)

    def _place(self, disks) -> np.ndarray:
        """The places of the disks named by identity."""
        if not self.sorting:
            return np.asarray(disks)
        place = np.empty(self.n, np.int64)
        place[self.ident] = np.arange(self.n)
        return place[np.asarray(disks)]

    def repredict(self, disks) -> None:
        """Predict the next event of each listed disk again, at the engine's clock, and update
        the calendar, walking the data in the order given (benchmarks/bench_predict.py times
        its two kernels).  Right after :meth:`prepare` every event stays as it was, bit for bit
        (the same inputs); at other times it moves the listed disks' predictions to the clock,
        which is valid but changes the trajectory in the last bits."""
        order = np.asarray(disks)
        if order.size and (order.min() < 0 or order.max() >= self.n):
            raise ValueError(f"repredict: disk indices must lie in [0, {self.n - 1}]")
        order = np.ascontiguousarray(self._place(order), dtype=np.int32)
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
        for key in ("pos", "vel", "present", "collisions", "reinsertions"):
            out[key] = self._by_identity(out[key])
        return out

    def _check_status(self) -> None:
        if int(self.status[0]) == 0:  # one element read (to_numpy is a parallel launch, ~0.15 ms)
            return
        st = self.status.to_numpy()
        code, i, j, kind = (int(x) for x in st)  # i, and j for a pair, are places
        i = self._identity_of(i)
        if kind == ev.PAIR:
            j = self._identity_of(j)
        disks = [i] + ([j] if kind == ev.PAIR and j >= 0 else [])
        if code == ev.ERR_CELL_OVERFLOW:  # j is the full cell (fail(ERR_CELL_OVERFLOW, disk, cell, 0))
            where = (f"disk {i} entering cell {j} (column {j % self.STRIDE}, row {j // self.STRIDE}), already holding "
                     f"{self.cap} disks: raise run.cell_capacity")
        else:
            where = f"disk {i}, event kind {ev.NAMES.get(kind, kind)}, partner {j}"
        msg = f"engine stopped at t = {self.clock[None]!r}: {ev.STATUS_TEXT.get(code, 'unknown fault')} ({where})"
        raise EngineError(code, msg, self.dump(disks))

    def dump(self, disks: list[int]) -> dict:
        """State of the disks named by identity, for error reports."""
        out = {}
        for d in disks:
            if 0 <= d < self.n:
                i = int(self._place([d])[0])
                out[int(d)] = {
                    "pos": self.pos[i].to_numpy().tolist(), "vel": self.vel[i].to_numpy().tolist(),
                    "t_local": float(self.t_loc[i]), "radius": float(self.radius[i]),
                    "present": int(self.present[i]), "cell": int(self.disk_cell[i]),
                    "next_event": (float(self.ev_time[i]), ev.NAMES.get(int(self.ev_kind[i]), "none"),
                                   self._identity_of(int(self.ev_partner[i]))
                                   if int(self.ev_kind[i]) == ev.PAIR else int(self.ev_partner[i])),
                }
        return out

    def _identity_of(self, place: int) -> int:
        """The disk at a place (a value outside [0, n), such as -1, unchanged)."""
        return int(self.ident[place]) if 0 <= place < self.n else place

    def event_counts(self) -> dict[str, int]:
        c = self.counts.to_numpy()
        return {name: int(c[k]) for k, name in ev.NAMES.items()}
