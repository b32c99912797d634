"""The run protocol: drive the engine from synchronisation to synchronisation and write the run file.

Synchronisation k happens at t_k = k * dt_snap (k = 0 .. n_sync).  At each one:

1. the engine has processed every event before t_k (in batches; Python reports progress
   between batches through the caller's callback);
2. every disk is advanced to t_k and the state scanned (NaN, deepest overlap);
3. if t_k >= discard_time a frame is appended (positions of absent disks are NaN);
4. the exact state is checkpointed (every ``run.checkpoint_interval`` time units and at the end);
5. cells, the re-insertion queue, predictions and the calendar are rebuilt from the state.

Step 5 is a pure function of the checkpointed state, so ``resume`` continues a killed run
and ``extend`` lengthens a finished one with datasets equal, bit for bit, to an
uninterrupted run's.
"""
from __future__ import annotations

import json
import math
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from hopperhet.config import ConfigError, SimulationConfig
from hopperhet.errors import SimulationError
from hopperhet.engine import events as ev
from hopperhet.io.jsonable import to_jsonable

#: per-frame scene observables: name -> (dtype, shape)
SCENE_OBSERVABLES = {
    "energy": (np.float64, (3,)),  # kinetic, potential, dissipated (m_s g d_s)
    "events": (np.int64, (ev.N_COUNTS,)),  # cumulative counts by events.NAMES index
    "queue": (np.int32, ()),  # disks waiting for re-insertion
    "overlap": (np.float64, ()),  # deepest overlap at the snapshot (d_s; negative = none)
}
DISK_OBSERVABLES = {"collisions": np.int64, "present": np.int8, "reinsertions": np.int32}
#: H5MD units of the observables that have one (hopperhet.io.h5md: d_s, m_s, t_g = sqrt(d_s / g)).
OBSERVABLE_UNITS = {"energy": "m_s d_s+2 t_g-2", "overlap": "d_s"}
#: Names of the columns of the vector observables.
OBSERVABLE_COLUMNS = {"energy": ("kinetic", "potential", "dissipated"),
                      "events": tuple(ev.NAMES.get(k, "none") for k in range(ev.N_COUNTS))}
HISTORY = ("time", "exited", "reflected", "inserted", "queue", "kinetic", "potential", "dissipated",
           "overlap", "vy_region")


#: Counter-based stream of the re-insertion line's height (hopperhet.rng uses 1-5 of its 8).
STREAM_INSERT_LINE = 6


class ClogError(SimulationError):
    """The hopper stopped flowing: no disk left for ``hopper.clog_time``."""

    headline = "Clogged"
    exit_code = 3

    @property
    def details(self) -> str:
        return ". The run file holds every snapshot up to the clog."


@dataclass(frozen=True)
class Progress:
    """What the caller's progress callback receives after each batch of events."""

    time: float
    total_time: float
    events: int
    wall_seconds: float
    frames: int

    @property
    def events_per_second(self) -> float:
        return self.events / self.wall_seconds if self.wall_seconds > 0 else 0.0


@dataclass
class RunSummary:
    """Totals of a run: events by kind, rates, energy and the deepest overlap seen."""

    output: str
    time: float
    frames: int
    events: dict
    events_total: int
    wall_seconds: float
    energy: tuple
    deepest_overlap: float
    clogged: bool = False
    extra: dict = field(default_factory=dict)
    events_run: int = -1  #: events this call processed (a resumed run counts only its own); -1: events_total
    compile_seconds: float = 0.0  #: compiling the event loop before the timed run (not in wall_seconds)

    @property
    def collisions(self) -> int:
        """Collisions plus wall and corner hits (how DynamO counts events)."""
        return self.events["pair"] + self.events["wall"] + self.events["corner"]

    @property
    def events_this_call(self) -> int:
        """Events this call processed (``events_total`` unless ``events_run`` says otherwise)."""
        return self.events_total if self.events_run < 0 else self.events_run

    @property
    def events_per_second(self) -> float:
        """Events this call processed per second of its run (compilation excluded)."""
        return self.events_this_call / self.wall_seconds if self.wall_seconds > 0 else 0.0

    def to_dict(self) -> dict:
        return {"output": self.output, "time": self.time, "frames": self.frames, "events": self.events,
                "events_total": self.events_total, "collisions": self.collisions,
                "wall_seconds": self.wall_seconds, "events_per_second": self.events_per_second,
                "events_run": self.events_this_call,
                "compile_seconds": self.compile_seconds,
                "energy": {"kinetic": self.energy[0], "potential": self.energy[1], "dissipated": self.energy[2]},
                "deepest_overlap": self.deepest_overlap, "clogged": self.clogged, **self.extra}


class Simulation:
    """One scene's engine plus the bookkeeping of the run protocol (no file I/O)."""

    def __init__(self, config: SimulationConfig, *, threads: int | None = None, general: bool = False):
        from hopperhet.engine.pool import engine_for
        from hopperhet.runtime import ensure_taichi
        from hopperhet.scenes import build_scene

        self.config = config
        self.threads = ensure_taichi(threads)
        self.scene = build_scene(config, general=general)
        self.engine = engine_for(self.scene.spec, self)
        self.k = 0
        self.deepest = -math.inf
        self._last_frame = None  # (k, pos, present) of the last frame: the surface at sync k reads it

    @property
    def n(self) -> int:
        return self.engine.n

    def start(self) -> None:
        self._last_frame = None
        pos = np.asarray(self.scene.pos, dtype=np.float64)
        self.engine.load(pos, self.scene.vel, 0.0,
                         surface=self.insertion_surface(0, pos, np.ones(len(pos), np.int32)))
        self.k = 0

    def restore(self, state: dict, k: int) -> None:
        self._last_frame = None
        self.engine.set_state(state, surface=self.insertion_surface(int(k), state["pos"], state["present"]))
        self.k = int(k)

    def prepare(self, k: int) -> None:
        """Rebuild the engine's cells, queue, predictions and calendar at synchronisation k,
        with the re-insertion surface of :meth:`insertion_surface` computed from the state."""
        held, self._last_frame = self._last_frame, None
        surface = None
        if self.config.scene == "hopper":  # only re-insertion reads the surface
            if held is not None and held[0] == k:  # frame() read this synchronisation's state already
                pos, present = held[1], held[2]
            else:  # no frame at this synchronisation (before discard_time)
                pos, present = self.engine.disk_array("pos"), self.engine.disk_array("present")
            surface = self.insertion_surface(k, pos, present)
        self.engine.prepare(self.config.run.sync_time(k), surface=surface)

    def insertion_surface(self, k: int, pos: np.ndarray, present: np.ndarray) -> float | None:
        """The surface the engine re-inserts above (at + insert_height) from synchronisation k
        on, from the state there (``pos`` [N, 2], ``present`` [N]; absent disks are skipped);
        the engine's ``prepare`` takes it as data.  It replaces the engine's own choice (the
        highest present centre) for two reasons:

        * the engine takes the free surface to be the highest present centre, which includes
          disks re-inserted moments ago and still falling: the insertion line then climbed
          by about insert_height per synchronisation with a re-insertion, without bound;
          here it is :func:`hopperhet.flow.free_surface`, the top of the dense pile;
        * disks re-inserted at rest on one line block it for ~sqrt(2 d / g) ~ 1.5 time units,
          which caps the re-insertion rate near W / (1.5 d) ~ 15 disks per time unit for
          W = 25, below the outflow of the faster flows (v_f = 2.05 needs ~30), so the
          queue grew.  The line is therefore drawn at every synchronisation k uniformly in
          [surface + insert_height, surface + insert_height + insert_band d_max] (*assumed*,
          ``hopper.insert_band``)
          from the counter-based generator keyed by (seed, STREAM_INSERT_LINE, k).

        Both are pure functions of the synchronised state and k, so a resumed run places the
        line exactly as an uninterrupted one does.  None: leave the engine's value.
        """
        if self.config.scene != "hopper":
            return None
        from hopperhet import rng
        from hopperhet.flow import free_surface

        g = self.scene.geometry
        y = free_surface(np.asarray(pos, dtype=np.float64), np.asarray(present) != 0, self.scene.diameter, g.lo[0],
                         g.hi[0])
        if not math.isfinite(y):
            return None
        u = float(rng.uniform(self.config.run.seed, STREAM_INSERT_LINE, np.array([k]))[0])
        return y + u * self.config.hopper.insert_band * float(np.max(self.scene.diameter))

    def advance(self, k: int, on_batch: Callable[[int], None] | None = None) -> dict:
        """Run every event before t_k and synchronise there; returns the scan."""
        t = self.config.run.sync_time(k)
        batch = self.config.run.batch_events
        while True:
            n = self.engine.run(t, batch)
            if on_batch is not None:
                on_batch(n)
            if n < batch:
                break
        info = self.engine.synchronise(t)
        self.deepest = max(self.deepest, info["overlap"])
        self.k = k
        return info

    def frame(self) -> dict:
        """Arrays of the current synchronised state (absent disks' positions are NaN)."""
        e = self.engine
        fr = e.take_frame()
        pos, vel, present = fr["pos"], fr["vel"], fr["present"]
        from hopperhet.scenes import total_energy

        here = (present != 0)[:, None]
        kin, pot = total_energy(self.scene, np.where(here, pos, 0.0), np.where(here, vel, 0.0), present,
                                self.config.gravity)
        gone = present == 0
        pos[gone] = np.nan
        vel[gone] = np.nan
        self._last_frame = (self.k, pos, present)  # prepare(k) takes the surface from it
        fr.update(kinetic=kin, potential=pot, dissipated=float(e.dissipated[None]), queue=int(e.q_len[None]))
        return fr


# --------------------------------------------------------------------------- run files
def _create_file(path, sim: Simulation, overwrite: bool, command_line):
    from hopperhet.io.h5md import TrajectoryFile
    from hopperhet.io.provenance import collect_provenance

    cfg = sim.config
    prov = collect_provenance(seed=cfg.run.seed, threads=sim.threads, command_line=command_line,
                              config_toml=cfg.to_toml())
    g = sim.scene.geometry
    f = TrajectoryFile.create(
        path, species=sim.scene.species, diameter=sim.scene.diameter, mass=sim.scene.mass,
        box_lo=g.lo, box_hi=g.hi, config_toml=cfg.to_toml(), provenance=prov,
        disk_observables=DISK_OBSERVABLES, scene_observables=SCENE_OBSERVABLES, units=OBSERVABLE_UNITS,
        columns=OBSERVABLE_COLUMNS, overwrite=overwrite)
    if sim.scene.analysis_region is not None:
        region = np.asarray(sim.scene.analysis_region, dtype=np.float64)
        f.write_parameter_array("analysis_region", region)
        f.write_parameter_array("analysis_region_geometry", region)
    return f, prov


def _checkpoint_arrays(state: dict) -> tuple[dict, dict]:
    arrays = {k: np.asarray(v) for k, v in state.items() if isinstance(v, np.ndarray)}
    attrs = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
    return arrays, attrs


def _state_from_checkpoint(arrays: dict, attrs: dict) -> dict:
    state = dict(arrays)
    for k, v in attrs.items():
        if k not in ("k", "deepest"):
            state[k] = v
    return state


class _Runner:
    """Writes one run file while a Simulation advances (the observer of the run)."""

    def __init__(self, sim: Simulation, file, prov: dict, progress, history: dict | None = None):
        self.sim, self.file, self.prov, self.progress = sim, file, prov, progress
        self.history = history or {name: [] for name in HISTORY}
        self.t_wall0 = _time.perf_counter()
        self.events = 0
        self.last_exit_change_t = None
        self.last_exited = None
        cfg = sim.config
        self.record_from = cfg.run.first_recorded
        self.every = cfg.run.checkpoint_every
        region = sim.scene.analysis_region
        self.region = region

    def on_batch(self, n: int) -> None:
        self.events += n
        if self.progress is not None:
            cfg = self.sim.config
            self.progress(Progress(time=float(self.sim.engine.clock[None]), total_time=cfg.run.total_time,
                                   events=self.events, wall_seconds=_time.perf_counter() - self.t_wall0,
                                   frames=self.file.n_frames))

    def sync(self, k: int, info: dict, final: bool) -> None:
        sim, cfg = self.sim, self.sim.config
        fr = sim.frame()
        t = cfg.run.sync_time(k)
        if k >= self.record_from:
            energy = np.array([fr["kinetic"], fr["potential"], fr["dissipated"]])
            self.file.append_frame(
                k, t, fr["pos"], fr["vel"],
                {"collisions": fr["collisions"], "present": fr["present"].astype(np.int8),
                 "reinsertions": fr["reinsertions"]},
                {"energy": energy, "events": fr["counts"], "queue": np.int32(fr["queue"]),
                 "overlap": np.float64(info["overlap"])})
        c = fr["counts"]
        vy = math.nan
        if self.region is not None:
            x0, x1, y0, y1 = self.region
            p = fr["pos"]
            inside = (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)
            if inside.any():
                vy = float(np.mean(fr["vel"][inside, 1]))
        row = (t, c[ev.EXIT], c[ev.REFLECT], c[ev.INSERT], fr["queue"], fr["kinetic"], fr["potential"],
               fr["dissipated"], info["overlap"], vy)
        for name, value in zip(HISTORY, row):
            self.history[name].append(value)
        if final or k % self.every == 0:
            self.checkpoint(k)
        if cfg.scene == "hopper":
            self._watch_clog(t, int(c[ev.EXIT]))

    def checkpoint(self, k: int) -> None:
        arrays, attrs = _checkpoint_arrays(self.sim.engine.get_state())
        attrs["k"] = int(k)
        attrs["deepest"] = float(self.sim.deepest)
        self.write_history(k)  # first: the checkpoint's flushes make it durable with the checkpoint
        self.file.write_checkpoint(arrays, attrs, self.file.n_frames)

    def write_history(self, k: int) -> None:
        n = k + 1
        for name in HISTORY:
            self.file.write_parameter_series(f"history_{name}", self.history[name], n)

    def _watch_clog(self, t: float, exited: int) -> None:
        if self.last_exited != exited:
            self.last_exited, self.last_exit_change_t = exited, t
        elif t - self.last_exit_change_t >= self.sim.config.hopper.clog_time:
            raise ClogError(f"the hopper clogged: no disk left through the opening between "
                            f"t = {self.last_exit_change_t:g} and t = {t:g} (hopper.clog_time = "
                            f"{self.sim.config.hopper.clog_time:g}); opening D = {self.sim.config.hopper.opening:g}")


def _drive(sim: Simulation, runner: _Runner, k_first: int) -> RunSummary:
    cfg = sim.config
    n_sync = cfg.run.n_sync
    clogged = False
    t0 = _time.perf_counter()
    sim.engine.run(0.0, 0)  # compiles (or loads) the event loop; runs nothing
    compile_seconds = _time.perf_counter() - t0
    runner.t_wall0 = _time.perf_counter()
    try:
        for k in range(k_first, n_sync + 1):
            info = sim.advance(k, runner.on_batch) if k > 0 else sim.engine.synchronise(0.0)
            runner.sync(k, info, final=(k == n_sync))
            sim.prepare(k)
    except ClogError as exc:
        clogged = True
        runner.checkpoint(sim.k)
        runner.file.set_text("clogged", str(exc))
        raise
    finally:
        from hopperhet.io.provenance import finish_provenance

        runner.file.set_text("provenance_json", json.dumps(finish_provenance(runner.prov)))
        runner.file.flush()
    fr_counts = sim.engine.event_counts()
    e = sim.engine
    kin = runner.history["kinetic"][-1]
    pot = runner.history["potential"][-1]
    return RunSummary(output=str(runner.file.path), time=cfg.run.sync_time(sim.k), frames=runner.file.n_frames,
                      events=fr_counts, events_total=sum(fr_counts[k] for k in ("pair", "wall", "corner", "cell",
                                                                                  "outlet", "stale")),
                      wall_seconds=_time.perf_counter() - runner.t_wall0, events_run=runner.events,
                      compile_seconds=compile_seconds,
                      energy=(kin, pot, float(e.dissipated[None])), deepest_overlap=sim.deepest, clogged=clogged)


def run_simulation(config: SimulationConfig, output, *, overwrite: bool = False, threads: int | None = None,
                   progress: Callable[[Progress], None] | None = None, command_line=None) -> RunSummary:
    """Run ``config`` from t = 0 and write the run file ``output`` (refused if it exists)."""
    output = Path(output)
    if output.exists() and not overwrite:
        raise FileExistsError(f"{output} already exists; pass --overwrite to replace it")
    sim = Simulation(config, threads=threads)
    sim.start()
    f, prov = _create_file(output, sim, overwrite, command_line)
    with f:
        summary = _drive(sim, _Runner(sim, f, prov, progress), 0)
        _finish_flow(f, config, sim.scene.diameter, summary)
        return summary


def read_config(path) -> SimulationConfig:
    """The configuration stored in a run file (:class:`hopperhet.io.FileError`, one line,
    when the file cannot be read or holds none)."""
    from hopperhet.io.runfile import RunFile

    with RunFile.open(path) as run:
        text = run.config_toml
    return SimulationConfig.from_toml(text)


def resume_simulation(output, *, extend_to: float | None = None, threads: int | None = None,
                      progress: Callable[[Progress], None] | None = None, command_line=None) -> RunSummary:
    """Continue a killed run from its last checkpoint, or lengthen a finished one to ``extend_to``."""
    from hopperhet.io.h5md import TrajectoryFile

    output = Path(output)
    if not output.exists():
        raise FileNotFoundError(f"{output} does not exist: nothing to resume")
    config = read_config(output)
    if extend_to is not None:
        if not extend_to > config.run.total_time:
            raise ConfigError("--extend", extend_to, f"a total time above the run's {config.run.total_time:g}")
        config = replace(config, run=replace(config.run, total_time=float(extend_to)))
    f = TrajectoryFile.open_append(output)
    with f:
        arrays, attrs, n_frames = f.read_checkpoint()
        k = int(attrs["k"])
        if k >= config.run.n_sync:
            raise ConfigError("--resume", str(output), "a run that has not finished (use --extend T to lengthen it)")
        f.truncate_frames(n_frames)
        sim = Simulation(config, threads=threads)
        sim.restore(_state_from_checkpoint(arrays, attrs), k)
        sim.deepest = float(attrs.get("deepest", -math.inf))
        f.set_config(config.to_toml())
        history = {name: list(values) for name, values in f.history(HISTORY, k + 1).items()}
        for name in HISTORY:  # drop what the killed run wrote past its checkpoint
            f.write_parameter_series(f"history_{name}", history[name], k + 1)
        prov = f.provenance
        prov.setdefault("resumed", []).append({"from_time": config.run.sync_time(k), "command_line": command_line})
        runner = _Runner(sim, f, prov, progress, history)
        summary = _drive(sim, runner, k + 1)
        _finish_flow(f, config, sim.scene.diameter, summary)
        return summary


def stored_state(path) -> tuple[SimulationConfig, int | None]:
    """A run file's configuration and the synchronisation index k of its current checkpoint
    (None: no checkpoint).  Reads the file only, so its modification time stays and it may be
    read-only."""
    from hopperhet.io.runfile import CheckpointError, RunFile

    with RunFile.open(path) as run:
        config = SimulationConfig.from_toml(run.config_toml)
        try:
            _, attrs, _ = run.read_checkpoint()
        except CheckpointError:
            return config, None
    return config, int(attrs["k"])


def finished_config(path) -> SimulationConfig | None:
    """The configuration of ``path`` if it is a run file whose last checkpoint is at its
    configured end, else None (also for a missing or unreadable file).  Reads the file only."""
    try:
        config, k = stored_state(path)
    except Exception:  # noqa: BLE001 - any unreadable file is unfinished
        return None
    return config if k is not None and k >= config.run.n_sync else None


def is_complete(path) -> bool:
    """True if ``path`` is a run file whose last checkpoint is at its configured end (read only)."""
    return finished_config(path) is not None


# --------------------------------------------------------------------------- flow analysis
#: Fewest recorded frames for which the flow-based analysis region replaces the geometric one.
FLOW_MIN_FRAMES = 20
#: Cell side of the time-averaged flow fields (d_s).
FLOW_CELL = 1.0
#: Frames read at a time when summing the fields.
FLOW_CHUNK = 256


def _finish_flow(f, config: SimulationConfig, diameter: np.ndarray, summary: RunSummary) -> None:
    if config.scene != "hopper":
        return
    summary.extra["flow"] = to_jsonable(write_flow_analysis(f, config, diameter))


def write_flow_analysis(f, config: SimulationConfig, diameter: np.ndarray) -> dict:
    """Measure the flow of a finished hopper run and store it in its run file ``f`` (a TrajectoryFile).

    Writes to /parameters: ``flow_x_edges`` [nx+1], ``flow_y_edges`` [ny+1], ``flow_vx``,
    ``flow_vy``, ``flow_v_rms``, ``flow_phi``, ``flow_samples`` [ny, nx] (time averages over
    the steady recorded frames, :mod:`hopperhet.flow`), ``flow_vf`` [F, 2] (v_f(t) in the
    analysis region at every recorded frame, NaN where empty) and the JSON attribute
    ``flow_analysis_json`` (the steady-state onset, region estimate, v_f and Q with their
    block errors).  ``analysis_region`` is replaced by the flow-based region when at least
    :data:`FLOW_MIN_FRAMES` steady frames exist and the region search succeeds; the
    geometric one stays in ``analysis_region_geometry``.  Returns the JSON dict.
    """
    from hopperhet import flow
    from hopperhet.geometry import hopper_geometry
    from hopperhet.scenes import funnel_top

    h = config.hopper
    hist = f.history(("time", "exited", "vy_region"))
    out: dict = {"cell": FLOW_CELL, "discard_time": config.run.discard_time}
    try:
        onset = flow.steady_onset(hist["time"], hist["exited"], hist["vy_region"])
        out["steady_onset"] = onset.to_dict()
        t_onset = onset.onset
    except ValueError as exc:
        out["steady_onset"] = {"error": str(exc)}
        t_onset = 0.0
    times = f.times()
    t_start = max(config.run.discard_time, t_onset)
    if len(times) and t_start > times[-1] - 0.5 * (times[-1] - times[0]):
        out["warning"] = (f"the filling transient (onset t = {t_onset:g}) covers more than half of the record; "
                          "the recorded frames are used from the start")
        t_start = float(times[0]) if len(times) else t_start
    first = int(np.searchsorted(times, t_start - 1e-9))
    out["t_start"] = float(times[first]) if first < len(times) else math.nan
    out["frames_used"] = int(len(times) - first)
    geometric = tuple(float(v) for v in f.parameter("analysis_region_geometry" if f.has_parameter(
        "analysis_region_geometry") else "analysis_region"))
    hi = f.box[1]
    grid = flow.Grid.uniform(-0.5 * h.width, 0.5 * h.width, 0.0, float(hi[1]), FLOW_CELL)
    geo = hopper_geometry(h.width, h.opening, h.funnel_angle, top=float(hi[1]))
    sums = None
    for a in range(first, len(times), FLOW_CHUNK):
        pos, vel, present = _frames(f, a, min(a + FLOW_CHUNK, len(times)))
        part = flow.accumulate_fields(grid, pos, vel, diameter, present)
        sums = part if sums is None else sums + part
    region, source = geometric, "geometry"
    if sums is not None:
        fields = sums.fields(flow.open_fraction(grid, geo.inside))
        for name in ("vx", "vy", "v_rms", "phi", "samples"):
            f.write_parameter_array(f"flow_{name}", getattr(fields, name))
        f.write_parameter_array("flow_x_edges", grid.x_edges)
        f.write_parameter_array("flow_y_edges", grid.y_edges)
        if out["frames_used"] >= FLOW_MIN_FRAMES:
            try:
                est = flow.find_analysis_region(fields, width=h.width, funnel_top=funnel_top(config),
                                                diameter=float(np.mean(diameter)))
                region, source = est.region, "flow"
                out["region_estimate"] = est.to_dict()
            except ValueError as exc:
                out["region_error"] = str(exc)
        else:
            out["region_error"] = f"{out['frames_used']} steady frames (fewer than {FLOW_MIN_FRAMES})"
    out["region"], out["region_source"] = list(region), source
    out["region_geometry"] = list(geometric)
    f.write_parameter_array("analysis_region", np.asarray(region, dtype=np.float64))
    vf = np.full((len(times), 2), np.nan)
    for a in range(0, len(times), FLOW_CHUNK):
        b = min(a + FLOW_CHUNK, len(times))
        pos, vel, present = _frames(f, a, b)
        vf[a:b] = flow.region_velocity(pos, vel, present, region)[0]
    f.write_parameter_array("flow_vf", vf)
    steady_vy = vf[first:, 1]
    steady_vy = steady_vy[np.isfinite(steady_vy)]
    mean_vy, err_vy = flow.block_mean(steady_vy)
    out["v_f"], out["v_f_err"], out["v_y"] = abs(mean_vy), err_vy, mean_vy
    try:
        q, q_err = flow.discharge_rate(hist["time"], hist["exited"], t_start, float(hist["time"][-1]))
    except ValueError:
        q, q_err = math.nan, math.nan
    out["Q"], out["Q_err"] = q, q_err
    f.set_text("flow_analysis_json", json.dumps(to_jsonable(out)))
    return out


def _frames(f, a: int, b: int):
    """Positions, velocities and presence of frames a .. b-1 of the run file ``f``."""
    frames = slice(a, b)
    return f.positions(frames), f.velocities(frames), f.present(frames)


def analyze_flow(path) -> dict:
    """(Re)compute the flow analysis of the hopper run file ``path`` in place (see
    :func:`write_flow_analysis`), e.g. for a file whose run was killed after its last frame."""
    from hopperhet.io.h5md import TrajectoryFile

    config = read_config(path)
    if config.scene != "hopper":
        raise ConfigError("scene", config.scene, "a hopper run file (the flow analysis is for the hopper)")
    with TrajectoryFile.open_append(path) as f:
        return write_flow_analysis(f, config, f.diameter)
