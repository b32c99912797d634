"""Simulation configuration: frozen dataclasses validated on construction, read from TOML.

Units (MODEL.md): smaller diameter d_s = 1, smaller mass m_s = 1, gravity g = 1, time
sqrt(d_s / g).  Every number a scene uses lives here, never as a literal in a kernel.
Parameters marked *assumed* are not given by the paper; they are recorded as such in every
output file (see :data:`ASSUMED`).
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields
from typing import Any

SCENES = ("hopper", "box")
#: The box scene's choices of periodic directions (Box.periodic).
BOX_PERIODIC = ("none", "x", "xy")

#: Parameters that the paper leaves open; their defaults are this project's assumptions.
ASSUMED = {
    "particles.fraction_small": "50:50 number fraction (MODEL.md, assumed)",
    "particles.mass_exponent": "mass proportional to area, m = d^2 (MODEL.md, assumed)",
    "collisions.wall_normal_restitution": "wall normal restitution 1 (MODEL.md, assumed)",
    "collisions.v_min_wall": "a disk leaves a wall at least at v_min = 1e-6 (resting-contact guard, assumed)",
    "collisions.v_min_pair": "a colliding pair separates at least at v_min = 1e-6 (sub-ulp contact guard, assumed)",
    "hopper.width": "channel width W = 20, chosen by the regime study (README 'Choosing the hopper'; MODEL.md's "
                    "first assumption, W = 25, stays reachable: --set hopper.width=25; assumed)",
    "hopper.funnel_angle": "funnel walls at 30 degrees, chosen by the regime study (MODEL.md's first assumption: 45 "
                           "degrees, --set hopper.funnel_angle=45; assumed)",
    "hopper.opening": "opening width D, calibrated against v_f (MODEL.md, assumed)",
    "hopper.insert_height": "re-insertion height above the free surface (assumed)",
    "hopper.insert_band": "re-insertion line drawn per snapshot in a band 4 d_max high (assumed: one fixed "
                          "line blocks itself and caps the re-insertion rate below the fast flows' outflow)",
    "hopper.keep_exit_velocity": "re-inserted disks start at rest (MODEL.md, assumed)",
    "hopper.outlet_rule": "reflection v_y -> |v_y| with probability p at the opening line (assumed)",
    "corner.rule": "opening edges collide as zero-radius corners with the wall rule (assumed)",
    "hopper.regime_criteria": "W, the funnel angle and the re-insertion rule are to be chosen by a regime study "
                              "against criteria fixed before it, never by r_c: a region A at least 10 d wide and "
                              "20 d tall, uniform in v_y along and across the flow (10%), granular temperature (25%) "
                              "and area fraction (3%), at least 5 d from the free surface and the funnel, at every "
                              "paper v_f; chosen by them: W = 20, 30 degrees, whose runs meet them on 7 of 10 "
                              "(seeds x v_f); no geometry meets them on every seed at N = 1000 (README 'Choosing "
                              "the hopper'; assumed)",
}


#: Keys whose default is the paper's (MODEL.md marks them "paper"); the others are in
#: :data:`ASSUMED` (this project's reading of what the paper leaves open) or are choices of
#: the method that leave the physics unchanged ("method": numerics, protocol, test scenes).
PAPER = frozenset({"particles.n", "particles.d_small", "particles.d_large", "collisions.mu", "collisions.mu_wall",
                   "collisions.v_cut", "hopper.p_reflect", "run.total_time", "run.discard_time"})

#: The unit of every key (MODEL.md: d_s = m_s = g = 1; time in sqrt(d_s/g)); "1": a pure number.
UNITS = {
    "scene": "-", "particles.n": "disks", "particles.d_small": "d_s", "particles.d_large": "d_s",
    "particles.fraction_small": "1", "particles.mass_exponent": "1",
    "collisions.mu": "1", "collisions.mu_wall": "1", "collisions.wall_normal_restitution": "1",
    "collisions.v_cut": "sqrt(g d_s)", "collisions.v_min_wall": "sqrt(g d_s)", "collisions.v_min_pair": "sqrt(g d_s)",
    "box.width": "d_s", "box.height": "d_s", "box.area_fraction": "1", "box.gravity": "g",
    "box.initial_speed": "sqrt(g d_s)", "box.periodic": "-",
    "hopper.width": "d_s", "hopper.opening": "d_s", "hopper.funnel_angle": "degrees", "hopper.p_reflect": "1",
    "hopper.gravity": "g", "hopper.insert_height": "d_s", "hopper.insert_band": "d_max",
    "hopper.keep_exit_velocity": "-", "hopper.initial_packing": "1", "hopper.clog_time": "sqrt(d_s/g)",
    "run.total_time": "sqrt(d_s/g)", "run.discard_time": "sqrt(d_s/g)", "run.dt_snap": "sqrt(d_s/g)",
    "run.seed": "-", "run.batch_events": "events", "run.zeno_events": "events",
    "run.checkpoint_interval": "sqrt(d_s/g)", "run.cell_capacity": "disks", "run.sort_disks": "-",
}


class ConfigError(ValueError):
    """A configuration value is missing, unknown or outside its allowed range.

    ``parameter`` names the dotted key (``collisions.mu``), ``allowed`` the range.
    """

    def __init__(self, parameter: str, value: Any, allowed: str):
        self.parameter, self.value, self.allowed = parameter, value, allowed
        super().__init__(f"{parameter} = {value!r} is not allowed: expected {allowed}")


def _coerce_floats(obj) -> None:
    """Store ints given for float fields as floats (frozen dataclass, so via object.__setattr__)."""
    for f in fields(obj):
        v = getattr(obj, f.name)
        if f.type in ("float", float) and isinstance(v, int) and not isinstance(v, bool):
            object.__setattr__(obj, f.name, float(v))


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(name, value, "a number")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(name, value, "a finite number")
    return value


#: The allowed range of every checked key, as the checks word it (filled by the checks
#: themselves, so the listing cannot drift from them; :func:`parameters` makes sure every
#: section has run its checks once).  A bound set by another key names that key.
ALLOWED: dict[str, str] = {}


def _check_range(name: str, value: Any, lo: float, hi: float, *, lo_open=False, hi_open=False,
                 hi_key: str | None = None) -> float:
    lb = "(" if lo_open else "["
    rb = ")" if hi_open else "]"
    ALLOWED.setdefault(name, f"a number in {lb}{lo:g}, {hi_key or format(hi, 'g')}{rb}")
    v = _finite(name, value)
    bad_lo = v <= lo if lo_open else v < lo
    bad_hi = v >= hi if hi_open else v > hi
    if bad_lo or bad_hi:
        raise ConfigError(name, value, f"a number in {lb}{lo:g}, {hi:g}{rb}"
                          + (f" ({hi_key} = {hi:g})" if hi_key else ""))
    return v


def _check_int(name: str, value: Any, lo: int, hi: int) -> int:
    ALLOWED.setdefault(name, f"an integer in [{lo}, {hi}]")
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(name, value, f"an integer in [{lo}, {hi}]")
    if not lo <= value <= hi:
        raise ConfigError(name, value, f"an integer in [{lo}, {hi}]")
    return value


@dataclass(frozen=True)
class Particles:
    """Bidisperse disks: ``n`` disks, diameters ``d_small`` and ``d_large`` (d_s units).

    Mass m = d**mass_exponent (mass_exponent = 2: mass proportional to area, 2D density 1/d_s^2).
    """

    n: int = 1000
    d_small: float = 1.0
    d_large: float = 1.2
    fraction_small: float = 0.5
    mass_exponent: float = 2.0

    def __post_init__(self):
        _coerce_floats(self)
        _check_int("particles.n", self.n, 1, 10_000_000)
        _check_range("particles.d_small", self.d_small, 0.0, 1e3, lo_open=True)
        _check_range("particles.d_large", self.d_large, 0.0, 1e3, lo_open=True)
        if self.d_large < self.d_small:
            raise ConfigError("particles.d_large", self.d_large, f"a diameter >= d_small = {self.d_small}")
        _check_range("particles.fraction_small", self.fraction_small, 0.0, 1.0)
        _check_range("particles.mass_exponent", self.mass_exponent, 0.0, 3.0)

    @property
    def d_max(self) -> float:
        return self.d_large


@dataclass(frozen=True)
class Collisions:
    """Collision rules of MODEL.md.

    Disk-disk: relative normal velocity reversed and scaled by ``mu`` unless the approach
    speed is below ``v_cut`` (then elastic).  Disk-wall: tangential velocity scaled by
    ``mu_wall``, normal velocity by ``wall_normal_restitution``; elastic below ``v_cut``.
    """

    mu: float = 0.8
    mu_wall: float = 0.5
    wall_normal_restitution: float = 1.0
    v_cut: float = 1e-3
    v_min_wall: float = 1e-6
    v_min_pair: float = 1e-6

    def __post_init__(self):
        _coerce_floats(self)
        _check_range("collisions.mu", self.mu, 0.0, 1.0)
        _check_range("collisions.mu_wall", self.mu_wall, 0.0, 1.0)
        _check_range("collisions.wall_normal_restitution", self.wall_normal_restitution, 0.0, 1.0)
        _check_range("collisions.v_cut", self.v_cut, 0.0, 1e6)
        _check_range("collisions.v_min_wall", self.v_min_wall, 0.0, 1e-2)
        _check_range("collisions.v_min_pair", self.v_min_pair, 0.0, 1e-2)

    @property
    def elastic(self) -> bool:
        return self.mu == 1.0 and self.mu_wall == 1.0 and self.wall_normal_restitution == 1.0


@dataclass(frozen=True)
class Box:
    """Closed rectangle [0, width] x [0, height]; disks placed at ``area_fraction``.

    ``width = 0`` (the default) makes the box square, sqrt(disk area / area_fraction) wide, so
    that any number of disks has a box they fit in.  ``height = 0`` (the default) makes the box
    just tall enough to hold the disks at ``area_fraction``, exactly; a taller box holds them
    at exactly that fraction in its lower part.  A fraction no lattice can place the disks at
    in that width is refused (mixed species reach about 0.76, layered ones about 0.85 in a box
    of a thousand disks).
    Initial velocities are Gaussian with standard deviation ``initial_speed`` per component.
    ``periodic``: the directions without walls, where a disk leaving one side enters the other
    ("none", "x" or "xy"; "xy" only without gravity, which has no floor to stand on then).  A
    periodic direction must be at least three largest diameters long.
    """

    width: float = 0.0
    height: float = 0.0
    area_fraction: float = 0.7
    gravity: float = 1.0
    initial_speed: float = 1.0
    periodic: str = "none"

    def __post_init__(self):
        _coerce_floats(self)
        ALLOWED.setdefault("box.width", "0 (square) or a number in [2 d_max, 1e+07]")
        _check_range("box.width", self.width, 0.0, 1e7)
        _check_range("box.height", self.height, 0.0, 1e7)
        _check_range("box.area_fraction", self.area_fraction, 0.0, 0.9, lo_open=True)
        _check_range("box.gravity", self.gravity, 0.0, 1e3)
        _check_range("box.initial_speed", self.initial_speed, 0.0, 1e6)
        ALLOWED.setdefault("box.periodic", f"one of {', '.join(BOX_PERIODIC)} (xy only with box.gravity = 0)")
        if self.periodic not in BOX_PERIODIC:
            raise ConfigError("box.periodic", self.periodic, f"one of {', '.join(BOX_PERIODIC)}")
        if self.periodic == "xy" and self.gravity != 0.0:
            raise ConfigError("box.periodic", self.periodic, f"none or x while box.gravity = {self.gravity:g} "
                              "(a box periodic along gravity has no floor); set box.gravity=0 for xy")

    @property
    def periodic_axes(self) -> tuple[bool, bool]:
        """(x, y): whether each direction is periodic."""
        return ("x" in self.periodic, "y" in self.periodic)


@dataclass(frozen=True)
class Hopper:
    """The 2D hopper of MODEL.md (every number *assumed*).

    A vertical channel of ``width`` W above a symmetric funnel whose walls make
    ``funnel_angle`` degrees with the horizontal and end at a centred opening of width
    ``opening`` D on the line y = 0.  A disk whose centre crosses the opening downward is
    reflected with probability ``p_reflect``, else re-inserted at rest ``insert_height``
    above the free surface (the top of the dense pile), on a line drawn at each
    synchronisation uniformly in a band ``insert_band`` largest diameters high.  The channel
    is filled to ``fill_height`` above the funnel top at the start.  No outflow for
    ``clog_time`` time units is reported as a clog.
    """

    width: float = 20.0
    opening: float = 8.0
    funnel_angle: float = 30.0
    p_reflect: float = 0.5
    gravity: float = 1.0
    insert_height: float = 2.0
    insert_band: float = 4.0
    keep_exit_velocity: bool = False
    initial_packing: float = 0.6
    clog_time: float = 20.0

    def __post_init__(self):
        _coerce_floats(self)
        _check_range("hopper.width", self.width, 0.0, 1e6, lo_open=True)
        _check_range("hopper.opening", self.opening, 0.0, self.width, lo_open=True, hi_open=True, hi_key="hopper.width")
        _check_range("hopper.funnel_angle", self.funnel_angle, 0.0, 90.0, lo_open=True, hi_open=True)
        _check_range("hopper.p_reflect", self.p_reflect, 0.0, 1.0)
        _check_range("hopper.gravity", self.gravity, 0.0, 1e3, lo_open=True)
        _check_range("hopper.insert_height", self.insert_height, 0.0, 1e3, lo_open=True)
        _check_range("hopper.insert_band", self.insert_band, 0.0, 1e3)
        ALLOWED.setdefault("hopper.keep_exit_velocity", "true or false")
        if not isinstance(self.keep_exit_velocity, bool):
            raise ConfigError("hopper.keep_exit_velocity", self.keep_exit_velocity, "true or false")
        _check_range("hopper.initial_packing", self.initial_packing, 0.0, 0.8, lo_open=True)
        _check_range("hopper.clog_time", self.clog_time, 0.0, 1e9, lo_open=True)


@dataclass(frozen=True)
class Run:
    """Run protocol: total time, the discarded transient, the snapshot interval, the seed.

    Snapshots are written at t_k = k * dt_snap for t_k >= discard_time (MODEL.md).  Every
    snapshot time, recorded or not, is a synchronisation point, and the exact restart state is
    checkpointed every ``checkpoint_interval`` time units (rounded to whole snapshots; any value
    up to dt_snap checkpoints every synchronisation) and at the end.  ``cell_capacity`` is the
    number of disks one cell of the engine's cell list holds (0: the most that hard disks can
    pack into it, :func:`hopperhet.engine.engine.packing_capacity`); results do not depend on it.
    ``sort_disks``: whether the engine re-sorts the disks in memory into cell order at every
    synchronisation (:mod:`hopperhet.engine.ordering`; ``auto``: above SORT_MIN_N disks, where
    it pays); a disk keeps its index in the files either way, and the trajectory is the same:
    exact ties between two events' times are broken by that index, not by the place in memory,
    so the sorted run's frames are bitwise the unsorted run's (tests/test_ordering.py).
    """

    total_time: float = 1000.0
    discard_time: float = 500.0
    dt_snap: float = 0.05
    seed: int = 1
    batch_events: int = 200_000
    zeno_events: int = 100_000
    checkpoint_interval: float = 1.0
    cell_capacity: int = 0
    sort_disks: str = "auto"

    def __post_init__(self):
        _coerce_floats(self)
        _check_range("run.total_time", self.total_time, 0.0, 1e9, lo_open=True)
        _check_range("run.discard_time", self.discard_time, 0.0, self.total_time, hi_open=True, hi_key="run.total_time")
        _check_range("run.dt_snap", self.dt_snap, 0.0, self.total_time, lo_open=True, hi_key="run.total_time")
        _check_int("run.seed", self.seed, 0, 2**63 - 1)
        _check_int("run.batch_events", self.batch_events, 1, 2**40)
        _check_int("run.zeno_events", self.zeno_events, 10, 2**40)
        _check_range("run.checkpoint_interval", self.checkpoint_interval, 0.0, 1e9)
        _check_int("run.cell_capacity", self.cell_capacity, 0, 4096)
        from hopperhet.engine.ordering import SORT_CHOICES, SORT_MIN_N

        ALLOWED.setdefault("run.sort_disks", f"one of {', '.join(SORT_CHOICES)} (auto: above {SORT_MIN_N} disks)")
        if self.sort_disks not in SORT_CHOICES:
            raise ConfigError("run.sort_disks", self.sort_disks, f"one of {', '.join(SORT_CHOICES)}")

    @property
    def checkpoint_every(self) -> int:
        """Synchronisations between checkpoints (>= 1)."""
        return max(1, int(round(self.checkpoint_interval / self.dt_snap)))

    @property
    def n_sync(self) -> int:
        """Number of synchronisation intervals: t runs over k * dt_snap, k = 0..n_sync."""
        return int(math.floor(self.total_time / self.dt_snap + 1e-9))

    def sync_time(self, k: int) -> float:
        return k * self.dt_snap

    @property
    def first_recorded(self) -> int:
        return int(math.ceil(self.discard_time / self.dt_snap - 1e-9))


@dataclass(frozen=True)
class SimulationConfig:
    """Everything that defines a run: the scene, its particles, collision rules and protocol."""

    scene: str = "hopper"
    particles: Particles = field(default_factory=Particles)
    collisions: Collisions = field(default_factory=Collisions)
    box: Box = field(default_factory=Box)
    hopper: Hopper = field(default_factory=Hopper)
    run: Run = field(default_factory=Run)

    def __post_init__(self):
        ALLOWED.setdefault("scene", f"one of {', '.join(SCENES)}")
        if self.scene not in SCENES:
            raise ConfigError("scene", self.scene, f"one of {', '.join(SCENES)}")
        if self.scene == "hopper":
            if self.hopper.width < 2 * self.particles.d_large:
                raise ConfigError("hopper.width", self.hopper.width,
                                  f"at least twice the largest diameter ({2 * self.particles.d_large:g})")
        if self.scene == "box" and self.box.width != 0.0 and self.box.width < 2 * self.particles.d_large:
            raise ConfigError("box.width", self.box.width,
                              f"0 (a square box) or at least twice the largest diameter "
                              f"({2 * self.particles.d_large:g})")

    @property
    def gravity(self) -> float:
        return self.box.gravity if self.scene == "box" else self.hopper.gravity

    # -- dictionaries and TOML ------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def run_identity(self) -> dict[str, Any]:
        """Every parameter the run reads, as flat ``section.key`` entries: the section of the
        scene not run (``box`` for a hopper, ``hopper`` for a box) left out, so that a changed
        default there does not make a finished run another run."""
        unused = {"hopper": "box", "box": "hopper"}.get(self.scene)
        out: dict[str, Any] = {}
        for section, values in self.to_dict().items():
            if isinstance(values, dict):
                if section != unused:
                    out.update({f"{section}.{k}": v for k, v in values.items()})
            else:
                out[section] = values
        return out

    def same_run(self, other: "SimulationConfig") -> bool:
        """True when ``other`` runs exactly what this configuration runs (:meth:`run_identity`)."""
        return isinstance(other, SimulationConfig) and self.run_identity() == other.run_identity()

    def to_toml(self) -> str:
        """The configuration as TOML text (all sections, so a file is self-contained)."""
        out = [f'scene = "{self.scene}"']
        for section in ("particles", "collisions", "box", "hopper", "run"):
            out.append(f"\n[{section}]")
            for f in fields(getattr(self, section)):
                out.append(f"{f.name} = {_toml_value(getattr(getattr(self, section), f.name))}")
        return "\n".join(out) + "\n"

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SimulationConfig":
        sections = {f.name: f for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key not in sections:
                raise ConfigError(key, value, f"a known key: {', '.join(sections)}")
            if key == "scene":
                kwargs[key] = value
                continue
            if not isinstance(value, dict):
                raise ConfigError(key, value, "a table of parameters")
            section_cls = _SECTION_TYPES[key]
            known = {f.name for f in fields(section_cls)}
            for sub in value:
                if sub not in known:
                    raise ConfigError(f"{key}.{sub}", value[sub], f"a known key of [{key}]: {', '.join(sorted(known))}")
            kwargs[key] = section_cls(**value)
        return cls(**kwargs)

    @classmethod
    def from_toml(cls, text: str) -> "SimulationConfig":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("config", "<toml>", f"valid TOML ({exc})") from None
        return cls.from_dict(data)

    def with_overrides(self, assignments: list[str]) -> "SimulationConfig":
        """Apply ``key=value`` strings (``collisions.mu=0.9``; a bare key if unique)."""
        data = self.to_dict()
        for item in assignments:
            if "=" not in item:
                raise ConfigError("--set", item, "key=value")
            key, raw = (s.strip() for s in item.split("=", 1))
            value = _parse_value(raw)
            section, name = _resolve_key(key, value)
            if section is None:
                data[name] = value
            else:
                data[section][name] = value
        return SimulationConfig.from_dict(data)


_SECTION_TYPES = {"particles": Particles, "collisions": Collisions, "box": Box, "hopper": Hopper, "run": Run}


def _resolve_key(key: str, value: Any = None) -> tuple[str | None, str]:
    if key == "scene":
        return None, "scene"
    if "." in key:
        section, name = key.split(".", 1)
        if section not in _SECTION_TYPES or name not in {f.name for f in fields(_SECTION_TYPES[section])}:
            raise ConfigError(key, value, "a known parameter such as collisions.mu or run.seed")
        return section, name
    owners = [s for s, c in _SECTION_TYPES.items() if key in {f.name for f in fields(c)}]
    if len(owners) != 1:
        allowed = ("a known parameter such as collisions.mu or run.seed" if not owners
                   else f"a full key: one of {', '.join(o + '.' + key for o in owners)}")
        raise ConfigError(key, value, allowed)
    return owners[0], key


def _parse_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw  # a bare word: a string


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    raise TypeError(f"cannot write {v!r} as TOML")


@dataclass(frozen=True)
class Parameter:
    """One configuration key as ``hopperhet config`` lists it."""

    key: str
    default: Any
    unit: str
    allowed: str
    source: str  # "paper", "assumed" or "method"
    note: str


def parameters() -> list[Parameter]:
    """Every key of :class:`SimulationConfig`, in TOML order, with its default, unit, allowed
    range (as the checks word it), and whether its default is the paper's, assumed or a
    choice of the method."""
    SimulationConfig()
    SimulationConfig(scene="box")  # both scenes' checks have run: ALLOWED is complete
    cfg = SimulationConfig()
    out = [Parameter("scene", cfg.scene, UNITS["scene"], ALLOWED["scene"], "method", "")]
    for section in ("particles", "collisions", "box", "hopper", "run"):
        for f in fields(getattr(cfg, section)):
            key = f"{section}.{f.name}"
            source = "paper" if key in PAPER else "assumed" if key in ASSUMED else "method"
            out.append(Parameter(key, getattr(getattr(cfg, section), f.name), UNITS[key], ALLOWED[key], source,
                                 ASSUMED.get(key, "")))
    return out
