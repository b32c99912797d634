"""Sweeps: many runs of one base configuration, run in parallel, each in a process of its own.

A :class:`SweepPlan` lists the runs (a name, a configuration, an output path) that
:func:`plan_sweep` makes from a base configuration and the swept values: the flow velocity
v_f (through the calibration table), any parameter given as a list, and the seed.
:func:`run_sweep` hands every unfinished run to a :class:`Backend` (a local process pool, or
a dask cluster) and keeps ``OUTDIR/sweep.json`` up to date: the plan, every run's
configuration TOML, output path and status.

Restarting a sweep is safe: a run whose file is complete is skipped, a run whose file was
left incomplete (a killed sweep) is resumed from its last checkpoint, a file with no
checkpoint or that is not a run file is run again from t = 0, and a file of the same
configuration but a shorter ``run.total_time`` is extended.  A file of another configuration
is never touched: that run fails with a message naming the differing parameters.

Each run executes in a fresh Python interpreter (:func:`run_task`), whatever the backend:
Taichi's runtime is per process, its fields are only freed with the process, and a crash
of one run (a segfault, the out-of-memory killer) then fails that run alone.  The library
prints nothing; the caller's ``progress`` callback receives each run's :class:`RunStatus`.
"""
from __future__ import annotations

import itertools
import json
import math
import os
import re
import subprocess
import sys
import time as _time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hopperhet.config import ConfigError, SimulationConfig

#: the paper's flow velocities v_f and seeds
PAPER_VF = (0.45, 1.13, 2.05)
PAPER_SEEDS = (1, 2, 3)
#: the plan and status file written in the output folder
PLAN_FILE = "sweep.json"
#: what a run can end as ("pending": not reported yet)
STATUSES = ("pending", "done", "resumed", "extended", "rerun", "skipped", "failed")

_OPENING_KEYS = ("hopper.opening", "opening")
_SEED_KEYS = ("run.seed", "seed")
_RESULT_MARK = "@@hopperhet-sweep-result@@ "
_CONFIG_END = "@@hopperhet-sweep-config-end@@"


class PlanMismatchError(RuntimeError):
    """An existing output file holds a run of another configuration than the planned one."""


# --------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class PlannedRun:
    """One run of a sweep: ``params`` holds its swept values by label (``{"vf": 0.45, "seed": 1}``)."""

    name: str
    config: SimulationConfig
    output: Path
    params: dict = field(default_factory=dict)

    @property
    def config_toml(self) -> str:
        return self.config.to_toml()


@dataclass(frozen=True)
class SweepPlan:
    """The runs of a sweep, all written into ``outdir``."""

    outdir: Path
    runs: tuple[PlannedRun, ...]

    @property
    def plan_file(self) -> Path:
        return self.outdir / PLAN_FILE

    def __len__(self) -> int:
        return len(self.runs)


def plan_sweep(base: SimulationConfig, outdir, *, vf: Sequence[float] | None = None,
               seeds: Sequence[int] = PAPER_SEEDS, grid: Mapping[str, Sequence] | None = None) -> SweepPlan:
    """Every combination of the swept values applied to ``base``, in the order vf, grid, seed.

    ``vf`` sets ``hopper.opening`` through :func:`hopperhet.calibration.opening_for_vf` from the
    table of ``base``'s geometry (ConfigError when none is shipped for it); ``grid`` maps a parameter key
    (as in ``--set``: ``hopper.opening``, ``collisions.mu``) to its values.  A run is named
    after its values, e.g. ``vf0.45_seed1`` or ``D8_mu0.9_seed2`` (D: the opening).
    Raises ConfigError, naming the option or parameter, for an empty or repeated list, a
    conflict (vf and an opening list; a seed list in ``grid``) or a value out of range.
    """
    axes: list[tuple[str, list, Callable]] = []  # (label, values, value -> override strings)
    grid = dict(grid or {})
    for key, values in grid.items():
        if key in _SEED_KEYS:
            raise ConfigError(key, list(values), "a single value (list the seeds with --seeds)")
        values = _distinct(key, list(values))
        label = "D" if key in _OPENING_KEYS else key.rsplit(".", 1)[-1]
        axes.append((label, values, lambda v, key=key: [f"{key}={_toml_literal(v)}"]))
    if vf is not None:
        vf = _distinct("--vf", [float(v) for v in vf])
        if base.scene != "hopper":
            raise ConfigError("--vf", vf, f"a hopper scene (scene = {base.scene!r} has no opening)")
        if any(k in grid for k in _OPENING_KEYS):
            raise ConfigError("--vf", vf, "either --vf or a list of hopper.opening values, not both")
        from hopperhet.calibration import MATCH_KEYS, opening_for_vf

        swept = [k for k in grid if k.rsplit(".", 1)[-1] in MATCH_KEYS]
        if swept:
            raise ConfigError("--vf", vf, f"either --vf or a sweep of {', '.join(swept)}, not both (the calibration "
                                          "table is per geometry and collision rule: sweep hopper.opening instead)")
        openings = {v: opening_for_vf(v, config=base) for v in vf}
        axes.insert(0, ("vf", vf, lambda v: [f"hopper.opening={openings[v]!r}"]))
    seeds = _distinct("--seeds", list(seeds))
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int):
            raise ConfigError("--seeds", s, "integer seeds")
    axes.append(("seed", seeds, lambda v: [f"run.seed={v}"]))
    labels = [a[0] for a in axes]
    for label in labels:
        if labels.count(label) > 1:
            raise ConfigError("--set", label, "one list per parameter name (two swept keys end in the same name)")

    outdir = Path(outdir).absolute()
    runs = []
    for combo in itertools.product(*(a[1] for a in axes)):
        overrides = [s for (_, _, to_sets), v in zip(axes, combo) for s in to_sets(v)]
        name = "_".join(f"{label}{_name_value(v)}" for label, v in zip(labels, combo))
        runs.append(PlannedRun(name=name, config=base.with_overrides(overrides), output=outdir / f"{name}.h5",
                               params=dict(zip(labels, combo))))
    return SweepPlan(outdir=outdir, runs=tuple(runs))


def _distinct(option: str, values: list) -> list:
    if not values:
        raise ConfigError(option, values, "at least one value")
    repeated = sorted({repr(v) for v in values if values.count(v) > 1})
    if repeated:
        raise ConfigError(option, values, f"distinct values ({', '.join(repeated)} repeated)")
    return values


def _toml_literal(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    raise ConfigError("--set", v, "a list of numbers, strings or booleans")


def _name_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        text = repr(v)
        return text[:-2] if text.endswith(".0") else text
    return re.sub(r"[^A-Za-z0-9.+-]", "-", str(v))


# --------------------------------------------------------------------------- statuses
@dataclass(frozen=True)
class RunStatus:
    """How one run ended: ``status`` is one of :data:`STATUSES`; ``message`` says why it failed."""

    name: str
    output: str
    status: str
    message: str | None = None
    wall_seconds: float = 0.0
    summary: dict | None = None

    @property
    def ok(self) -> bool:
        return self.status not in ("failed", "pending")

    def to_dict(self) -> dict:
        return asdict(self)


def is_finished(run: PlannedRun) -> bool:
    """True if ``run.output`` is a complete run file of exactly ``run.config`` (it will be skipped).

    Reads the file only, so a finished file keeps its modification time and may be read-only.
    """
    from hopperhet.simulation import finished_config

    stored = finished_config(run.output)  # None for a missing or unfinished file
    return stored is not None and stored.same_run(run.config)


def plan_record(plan: SweepPlan, statuses: Mapping[str, RunStatus] | None = None, backend: str | None = None) -> dict:
    """The content of ``sweep.json``: the plan, each run's configuration TOML, output and status."""
    statuses = statuses or {}
    runs = []
    for run in plan.runs:
        s = statuses.get(run.name) or RunStatus(run.name, str(run.output), "pending")
        runs.append({"name": run.name, "output": str(run.output), "params": run.params, "status": s.status,
                     "message": s.message, "wall_seconds": s.wall_seconds, "summary": s.summary,
                     "config_toml": run.config_toml})
    counts = {k: sum(r["status"] == k for r in runs) for k in STATUSES}
    return _json_safe({"format": "hopperhet-sweep", "version": 1, "outdir": str(plan.outdir), "backend": backend,
                       "updated": _time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                       "counts": {k: v for k, v in counts.items() if v}, "runs": runs})


def _write_record(plan: SweepPlan, statuses, backend: str | None) -> None:
    tmp = plan.plan_file.with_name(PLAN_FILE + ".tmp")
    tmp.write_text(json.dumps(plan_record(plan, statuses, backend), indent=2) + "\n")
    os.replace(tmp, plan.plan_file)  # a reader never sees half a file


def _json_safe(obj):
    """JSON-ready copy: numpy scalars as Python numbers, non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy arrays and scalars
        converted = obj.tolist()
        return _json_safe(converted) if isinstance(converted, list) else _json_safe_scalar(converted)
    return _json_safe_scalar(obj)


def _json_safe_scalar(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


# --------------------------------------------------------------------------- one run
def run_task(config_toml: str, output: str) -> dict:
    """The backends' task: run (or skip, resume, extend) one run in a fresh Python process.

    Returns :func:`run_in_process`'s dict.  A process that dies before reporting (a signal,
    an interpreter crash) gives a ``failed`` status with the end of its error output.  The
    child holds its standard input open as a lifeline: if this process dies (a dask worker
    killed, a pool shut down), the child stops at its next batch of events, its file intact.
    """
    import tempfile

    code = "from hopperhet.sweep import _child_main; _child_main()"
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        proc = subprocess.Popen([sys.executable, "-c", code, output], stdin=subprocess.PIPE, stdout=out,
                                stderr=err, text=True)
        try:
            proc.stdin.write(config_toml + "\n" + _CONFIG_END + "\n")
            proc.stdin.flush()
            proc.wait()
        finally:
            if proc.poll() is None:  # this process is being interrupted: stop the run too
                proc.terminate()
                proc.wait()
            proc.stdin.close()
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    for line in reversed(stdout.splitlines()):
        if line.startswith(_RESULT_MARK):
            return json.loads(line[len(_RESULT_MARK):])
    how = f"was killed by signal {-proc.returncode}" if proc.returncode < 0 else f"exited with code {proc.returncode}"
    tail = (stderr.strip() or stdout.strip())[-2000:]
    return {"status": "failed", "message": f"the run's process {how} before reporting" + (f": {tail}" if tail else ""),
            "wall_seconds": 0.0, "summary": None}


def _child_main() -> None:
    """Entry of the process that :func:`run_task` starts: the output path in argv, the TOML on
    stdin up to a marker line; the end of stdin (the parent died) interrupts the run."""
    import threading

    lines = []
    for line in sys.stdin:
        if line.rstrip("\n") == _CONFIG_END:
            break
        lines.append(line)
    threading.Thread(target=_watch_parent, daemon=True).start()
    result = run_in_process("".join(lines), sys.argv[1], threads=1)
    sys.stdout.write("\n" + _RESULT_MARK + json.dumps(result) + "\n")
    sys.stdout.flush()


def _watch_parent() -> None:
    import _thread

    sys.stdin.read()  # returns when the parent closes the pipe or dies
    _thread.interrupt_main()  # KeyboardInterrupt between two batches: the run file is closed cleanly
    _time.sleep(60)
    os._exit(3)


def run_in_process(config_toml: str, output: str, *, threads: int = 1) -> dict:
    """Bring ``output`` to a complete run of ``config_toml`` in this process; never raises.

    Returns ``{"status", "message", "wall_seconds", "summary"}``; status is ``skipped``,
    ``done`` (run from t = 0), ``resumed`` (from the last checkpoint), ``extended`` (to a
    longer total time), ``rerun`` (the file had no checkpoint or was no run file) or ``failed``.
    """
    t0 = _time.perf_counter()

    def result(status, message=None, summary=None):
        return _json_safe({"status": status, "message": message, "wall_seconds": _time.perf_counter() - t0,
                           "summary": summary})

    try:
        from hopperhet.io.h5md import CheckpointError
        from hopperhet.simulation import ClogError, resume_simulation, run_simulation

        config = SimulationConfig.from_toml(config_toml)
        path = Path(output)
        path.parent.mkdir(parents=True, exist_ok=True)
        action, extend_to = _action(config, path)
        if action == "skipped":
            return result("skipped")
        command_line = ["hopperhet.sweep.run_task", str(path)]
        try:
            if action == "done":
                summary = run_simulation(config, path, threads=threads, command_line=command_line)
            elif action == "rerun":
                summary = run_simulation(config, path, overwrite=True, threads=threads, command_line=command_line)
            else:
                try:
                    summary = resume_simulation(path, extend_to=extend_to, threads=threads, command_line=command_line)
                except CheckpointError:
                    action = "rerun"
                    summary = run_simulation(config, path, overwrite=True, threads=threads, command_line=command_line)
        except ClogError as exc:
            return result("failed", f"ClogError: {exc}; {path.name} holds every snapshot up to the clog")
        return result(action, summary=summary.to_dict())
    except Exception as exc:  # noqa: BLE001 - every failure is reported, the other runs go on
        return result("failed", f"{type(exc).__name__}: {exc}")


def _action(config: SimulationConfig, path: Path) -> tuple[str, float | None]:
    """What to do with ``path``: (skipped | done | resumed | extended | rerun, extend_to)."""
    from hopperhet.io.h5md import is_h5md
    from hopperhet.simulation import stored_state

    if not path.exists():
        return "done", None
    if not is_h5md(path):
        return "rerun", None
    try:
        stored, k = stored_state(path)
    except Exception:  # noqa: BLE001 - a run file without its configuration: start again
        return "rerun", None
    if k is None:
        return "rerun", None
    if stored.same_run(config):
        return ("skipped" if k >= stored.run.n_sync else "resumed"), None
    differ = _differences(stored, config)
    if differ == ["run.total_time"] and stored.run.total_time < config.run.total_time:
        return "extended", config.run.total_time
    shown = "; ".join(f"{key} = {_get(stored, key)!r} (planned {_get(config, key)!r})" for key in differ)
    raise PlanMismatchError(f"{path} holds a run of another configuration ({shown}); it was left untouched: "
                            f"move it away or choose another output folder")


def _differences(a: SimulationConfig, b: SimulationConfig) -> list[str]:
    fa, fb = a.run_identity(), b.run_identity()
    return [k for k in fa if fa[k] != fb.get(k)]


def _get(config: SimulationConfig, key: str):
    return config.run_identity().get(key)


# --------------------------------------------------------------------------- backends
class Backend:
    """Where the runs execute.  Use as a context manager: leaving it shuts down what it started."""

    name = "backend"

    def submit(self, fn, *args):  # pragma: no cover - interface
        raise NotImplementedError

    def as_completed(self, futures: Iterable):  # pragma: no cover - interface
        raise NotImplementedError

    def close(self, abort: bool = False) -> None:  # pragma: no cover - interface
        """Shut down what the backend started; ``abort`` stops the runs in progress too."""
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(abort=exc_type is not None)


class LocalPool(Backend):
    """A ``concurrent.futures.ProcessPoolExecutor`` ('spawn' context) of ``workers`` processes."""

    def __init__(self, workers: int):
        import concurrent.futures
        import multiprocessing

        self.workers = _check_workers(workers)
        self.name = f"local pool of {self.workers} worker{'s' * (self.workers != 1)}"
        self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=self.workers,
                                                            mp_context=multiprocessing.get_context("spawn"))

    def submit(self, fn, *args):
        return self._pool.submit(fn, *args)

    def as_completed(self, futures):
        import concurrent.futures

        return concurrent.futures.as_completed(futures)

    def close(self, abort: bool = False) -> None:
        if abort:  # a stopped worker closes its run's lifeline: the run stops, its file intact
            processes = list((getattr(self._pool, "_processes", None) or {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                process.terminate()
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend(Backend):
    """A dask.distributed cluster: the running one at ``address``, else a LocalCluster it starts.

    On a remote cluster every worker must have hopperhet installed and see the output
    folder at the same path (a shared file system).
    """

    def __init__(self, address: str | None = None, workers: int | None = None):
        import distributed

        self._distributed = distributed
        self._cluster = None
        if address is not None:
            if workers is not None:
                raise ConfigError("--workers", workers, "no worker count with a running cluster (it has its own)")
            self.client = distributed.Client(address)
            self.name = f"dask cluster at {address}"
        else:
            workers = _check_workers(workers)
            self._cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                     dashboard_address=None)
            try:
                self.client = distributed.Client(self._cluster)
            except BaseException:
                self._cluster.close()
                raise
            self.name = f"dask LocalCluster of {workers} worker{'s' * (workers != 1)}"

    def submit(self, fn, *args):
        return self.client.submit(fn, *args, pure=False)

    def as_completed(self, futures):
        return self._distributed.as_completed(list(futures))

    def close(self, abort: bool = False) -> None:
        """Close the client and the LocalCluster it started (its workers' runs stop with them);
        runs already started on a running cluster go on there."""
        try:
            self.client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()
                self._cluster = None


def dask_available() -> bool:
    """True if dask.distributed can be imported (``pip install 'hopperhet[dask]'``)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def make_backend(*, workers: int | None = None, scheduler: str | None = None, local_pool: bool = False) -> Backend:
    """The backend the options ask for: dask (a running ``scheduler`` or a LocalCluster of
    ``workers``) if dask.distributed is installed and ``local_pool`` is off, else a LocalPool.
    ``workers`` defaults to the number of CPU cores."""
    if scheduler is not None and local_pool:
        raise ConfigError("--scheduler", scheduler, "no --local-pool with it (a cluster or the local pool)")
    if scheduler is not None:
        if not dask_available():
            raise ConfigError("--scheduler", scheduler,
                              "a dask scheduler, which needs dask.distributed: pip install 'hopperhet[dask]'")
        return DaskBackend(scheduler, workers)
    workers = default_workers() if workers is None else workers
    if local_pool or not dask_available():
        return LocalPool(workers)
    return DaskBackend(None, workers)


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def _check_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ConfigError("--workers", workers, "an integer >= 1")
    return workers


# --------------------------------------------------------------------------- the sweep
def run_sweep(plan: SweepPlan, backend: Backend, *, progress: Callable[[RunStatus], None] | None = None
              ) -> list[RunStatus]:
    """Run every unfinished run of ``plan`` on ``backend``; returns the statuses in plan order.

    Finished runs (:func:`is_finished`) are reported ``skipped`` without a task.  A failed
    run is recorded with its message and the others go on.  ``OUTDIR/sweep.json`` is written
    before the first task and rewritten after every run, so a killed sweep leaves it current.
    ``progress`` is called once per run, as it ends, with its :class:`RunStatus`.
    """
    plan.outdir.mkdir(parents=True, exist_ok=True)
    statuses: dict[str, RunStatus] = {}
    todo = []
    for run in plan.runs:
        if is_finished(run):
            statuses[run.name] = RunStatus(run.name, str(run.output), "skipped")
        else:
            todo.append(run)
    _write_record(plan, statuses, backend.name)
    if progress is not None:
        for run in plan.runs:
            if run.name in statuses:
                progress(statuses[run.name])
    futures = {backend.submit(run_task, run.config_toml, str(run.output)): run for run in todo}
    for future in backend.as_completed(futures):
        run = futures[future]
        try:
            result = future.result()
        except Exception as exc:  # noqa: BLE001 - a lost worker or a broken pool fails this run only
            result = {"status": "failed", "message": f"the task was lost: {type(exc).__name__}: {exc}"}
        status = RunStatus(run.name, str(run.output), **result)
        statuses[run.name] = status
        _write_record(plan, statuses, backend.name)
        if progress is not None:
            progress(status)
    return [statuses[run.name] for run in plan.runs]
