"""The run protocol: drive the engine from synchronisation to synchronisation and write the run file.

Synchronisation k happens at t_k = k * dt_snap (k = 0 .. n_sync).  At each one:

1. the engine has processed every event before t_k (in batches; Python reports progress
   between batches through the caller's callback);
2. every disk is advanced to t_k and the state scanned (NaN, deepest overlap);
3. if t_k >= discard_time a frame is appended (positions of absent disks are NaN);
4. the exact state is checkpointed (every ``checkpoint_every`` syncs and at the end);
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
from hopperhet.engine import events as ev

#: per-frame scene observables: name -> (dtype, shape)
SCENE_OBSERVABLES = {
    "energy": (np.float64, (3,)),  # kinetic, potential, dissipated (m_s g d_s)
    "events": (np.int64, (ev.N_COUNTS,)),  # cumulative counts by events.NAMES index
    "queue": (np.int32, ()),  # disks waiting for re-insertion
    "overlap": (np.float64, ()),  # deepest overlap at the snapshot (d_s; negative = none)
}
DISK_OBSERVABLES = {"collisions": np.int64, "present": np.int8, "reinsertions": np.int32}
HISTORY = ("time", "exited", "reflected", "inserted", "queue", "kinetic", "potential", "dissipated",
           "overlap", "vy_region")


class ClogError(RuntimeError):
    """The hopper stopped flowing: no disk left for ``hopper.clog_time``."""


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

    @property
    def collisions(self) -> int:
        """Collisions plus wall and corner hits (how DynamO counts events)."""
        return self.events["pair"] + self.events["wall"] + self.events["corner"]

    @property
    def events_per_second(self) -> float:
        return self.events_total / self.wall_seconds if self.wall_seconds > 0 else 0.0

    def to_dict(self) -> dict:
        return {"output": self.output, "time": self.time, "frames": self.frames, "events": self.events,
                "events_total": self.events_total, "collisions": self.collisions,
                "wall_seconds": self.wall_seconds, "events_per_second": self.events_per_second,
                "energy": {"kinetic": self.energy[0], "potential": self.energy[1], "dissipated": self.energy[2]},
                "deepest_overlap": self.deepest_overlap, "clogged": self.clogged, **self.extra}


class Simulation:
    """One scene's engine plus the bookkeeping of the run protocol (no file I/O)."""

    def __init__(self, config: SimulationConfig, *, threads: int | None = None, general: bool = False):
        from hopperhet.engine.engine import EventEngine
        from hopperhet.runtime import ensure_taichi
        from hopperhet.scenes import build_scene

        self.config = config
        self.threads = ensure_taichi(threads)
        self.scene = build_scene(config, general=general)
        self.engine = EventEngine(self.scene.spec)
        self.k = 0
        self.deepest = -math.inf

    @property
    def n(self) -> int:
        return self.engine.n

    def start(self) -> None:
        self.engine.load(self.scene.pos, self.scene.vel, 0.0)
        self.k = 0

    def restore(self, state: dict, k: int) -> None:
        self.engine.set_state(state)
        self.k = int(k)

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
        pos, vel, present = e.pos.to_numpy(), e.vel.to_numpy(), e.present.to_numpy()
        gone = present == 0
        pos[gone] = np.nan
        vel[gone] = np.nan
        coll, reins = e.take_since_counters()
        from hopperhet.scenes import total_energy

        kin, pot = total_energy(self.scene, np.nan_to_num(pos), np.nan_to_num(vel), present, self.config.gravity)
        return {"pos": pos, "vel": vel, "present": present, "collisions": coll, "reinsertions": reins,
                "kinetic": kin, "potential": pot, "dissipated": float(e.dissipated[None]),
                "counts": e.counts.to_numpy(), "queue": int(e.q_len[None])}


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
        disk_observables=DISK_OBSERVABLES, scene_observables=SCENE_OBSERVABLES, overwrite=overwrite)
    if sim.scene.analysis_region is not None:
        f.write_parameter_array("analysis_region", np.asarray(sim.scene.analysis_region, dtype=np.float64))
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
        self.every = max(1, int(round(1.0 / cfg.run.dt_snap)))  # checkpoint about once per time unit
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
        self.file.write_checkpoint(arrays, attrs, self.file.n_frames)
        self.write_history(k)

    def write_history(self, k: int) -> None:
        n = k + 1
        for name in HISTORY:
            self.file.write_parameter_array(f"history_{name}", np.asarray(self.history[name][:n], dtype=np.float64))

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
    try:
        for k in range(k_first, n_sync + 1):
            info = sim.advance(k, runner.on_batch) if k > 0 else sim.engine.synchronise(0.0)
            runner.sync(k, info, final=(k == n_sync))
            sim.engine.prepare(cfg.run.sync_time(k))
    except ClogError:
        clogged = True
        runner.checkpoint(sim.k)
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
                      wall_seconds=_time.perf_counter() - runner.t_wall0,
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
        return _drive(sim, _Runner(sim, f, prov, progress), 0)


def read_config(path) -> SimulationConfig:
    """The configuration stored in a run file."""
    import h5py

    with h5py.File(path, "r") as h5:
        text = h5["parameters"].attrs["config_toml"]
    return SimulationConfig.from_toml(text if isinstance(text, str) else text.decode())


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
        f.set_text("config_toml", config.to_toml())
        import h5py  # noqa: F401  (history lives in /parameters)

        history = {name: list(np.asarray(f._h5["parameters"][f"history_{name}"][: k + 1])) for name in HISTORY}
        prov = json.loads(f.get_text("provenance_json"))
        prov.setdefault("resumed", []).append({"from_time": config.run.sync_time(k), "command_line": command_line})
        runner = _Runner(sim, f, prov, progress, history)
        return _drive(sim, runner, k + 1)


def is_complete(path) -> bool:
    """True if ``path`` is a run file whose last checkpoint is at its configured end."""
    try:
        from hopperhet.io.h5md import TrajectoryFile

        config = read_config(path)
        with TrajectoryFile.open_append(path) as f:
            _, attrs, _ = f.read_checkpoint()
        return int(attrs["k"]) >= config.run.n_sync
    except Exception:  # noqa: BLE001 - any unreadable file is incomplete
        return False
