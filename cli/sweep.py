"""``hopperhet sweep``: a set of runs (v_f or opening x seed) in parallel, restartable.

Parses the options into a :class:`hopperhet.sweep.SweepPlan`, picks the backend (a running
dask cluster, a dask LocalCluster, or the local process pool), runs
:func:`hopperhet.sweep.run_sweep` with a line per run as it ends (and a progress bar over
the runs when stderr is a terminal).  Rerunning the same command skips the finished runs
and resumes the killed ones.  Interrupted (Ctrl-C, SIGTERM), it stops the runs in progress
at their last batch of events, their files intact, and exits 130.

Several values are given to ``--vf``, ``--openings`` and ``--seeds`` comma-separated
(``--vf 0.45,1.13,2.05``), by repeating the option (``--seeds 1 --seeds 2``) or
space-separated (``--vf 0.45 1.13 2.05``); a TOML list in ``--set`` sweeps that parameter
(``--set collisions.mu=[0.8,0.9]``).  The command line parser gives an option one value, so
the space-separated values after the first arrive as positional arguments (``VALUE``),
which the command has none of otherwise; they go to whichever of ``--vf``, ``--openings`` and
``--seeds`` is given.  When two or more of those are given, which option such a value
followed cannot be told, and the command stops (exit 2) asking for commas instead.

Exit codes: 0 every run is complete; 1 a run failed (sweep.json holds its message);
2 a bad option or configuration value (the message names it).
"""
from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import List, Optional

import typer


def _multi_hint(option: str) -> str:
    return f"give several values comma-separated ({option} 1,2) or repeat the option ({option} 1 {option} 2)"


#: The options that take several values.
MULTI = ("--vf", "--openings", "--seeds")


def _spread_extra(extra: List[str], lists: dict) -> None:
    """Append the positional ``extra`` values (``--vf 0.45 1.13``: 1.13 arrives as one) to the
    one option of :data:`MULTI` that was given; BadParameter when that option is not unique."""
    if not extra:
        return
    words = " ".join(extra)
    given = [name for name in MULTI if lists[name]]
    settings = [w for w in extra if "=" in w]
    if settings:
        raise typer.BadParameter(f"unexpected {' '.join(settings)!r}: each --set takes one KEY=VALUE "
                                 "(--set a=1 --set b=2)", param_hint="'--set'")
    if not given:
        raise typer.BadParameter(f"unexpected argument(s) {words!r}: sweep takes options only (the output "
                                 "folder is -o DIR)", param_hint="'-o' / '--output'")
    if len(given) > 1:
        raise typer.BadParameter(f"{words!r}: space-separated values are read only when just one of "
                                 f"{', '.join(MULTI)} is given (here {' and '.join(given)}, so which option "
                                 f"they follow is unknown); give several values comma-separated "
                                 f"({' '.join(f'{o} 1,2' for o in given)}) or repeat the option",
                                 param_hint=" / ".join(f"'{o}'" for o in given))
    lists[given[0]].extend(extra)


def sweep(
    outdir: Path = typer.Option(..., "-o", "--output", help="Folder for the run files and sweep.json.",
                                show_default=False),
    vf: List[str] = typer.Option([], "--vf", metavar="VF[,VF...]",
                                 help="Flow velocities v_f; the opening comes from the calibration table "
                                      "(hopper default: 0.45,1.13,2.05 unless an opening is given). Several "
                                      "values: 0.45,1.13 or --vf 0.45 --vf 1.13, or 0.45 1.13 when --vf is "
                                      "the only one of --vf, --openings, --seeds given."),
    openings: List[str] = typer.Option([], "--openings", metavar="D[,D...]",
                                       help="Hopper openings D, instead of --vf (several values as for --vf)."),
    seeds: List[str] = typer.Option([], "--seeds", metavar="SEED[,SEED...]",
                                    help="Seeds (default 1,2,3; several values as for --vf)."),
    config: Optional[Path] = typer.Option(None, "--config", help="Base TOML configuration file."),
    set_: List[str] = typer.Option([], "--set", metavar="KEY=VALUE",
                                   help="Override a parameter; a TOML list sweeps it (hopper.opening=[6,8])."),
    workers: Optional[int] = typer.Option(None, "--workers",
                                          help="Parallel runs (default: the CPU cores, at most one per run)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", metavar="ADDRESS",
                                            help="A running dask scheduler (tcp://host:8786)."),
    local_pool: bool = typer.Option(False, "--local-pool", help="Use the local process pool even if dask is "
                                                                 "installed."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the plan as JSON and run nothing."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress display."),
    extra: Optional[List[str]] = typer.Argument(None, metavar="VALUE", show_default=False,
                                                help="More values of the one option of --vf, --openings, "
                                                     "--seeds given, space-separated: --vf 0.45 1.13 2.05."),
) -> None:
    """Run a sweep of scenes (v_f or opening x seed) in parallel, one Taichi thread per run."""
    from hopperhet.config import ConfigError

    err = lambda msg: typer.echo(msg, err=True)  # noqa: E731
    if workers is not None and workers < 1:
        raise typer.BadParameter(f"{workers} is not allowed: expected an integer >= 1", param_hint="'--workers'")
    if scheduler is not None and (local_pool or workers is not None):
        raise typer.BadParameter("a running cluster has its own workers: drop --local-pool and --workers",
                                 param_hint="'--scheduler'")
    if outdir.exists() and not outdir.is_dir():
        raise typer.BadParameter(f"{outdir} exists and is not a folder", param_hint="'-o' / '--output'")
    lists = {"--vf": list(vf), "--openings": list(openings), "--seeds": list(seeds)}
    _spread_extra(list(extra or []), lists)
    vf, openings, seeds = lists["--vf"], lists["--openings"], lists["--seeds"]
    vfs = _numbers(vf, float, "--vf")
    opening_list = _numbers(openings, float, "--openings")
    seed_list = _numbers(seeds, int, "--seeds")
    if vfs and opening_list:
        raise typer.BadParameter("give either --vf or --openings", param_hint="'--vf' / '--openings'")
    try:
        plan = _plan(outdir, config, set_, vfs, opening_list, seed_list)
    except ConfigError as exc:
        option = {"hopper.opening": "--openings" if opening_list else None,
                  "run.seed": "--seeds" if seed_list else None}.get(exc.parameter)
        err(f"Error: {option + ': ' if option else ''}{exc}")
        raise typer.Exit(2) from None

    from hopperhet.sweep import RunStatus, is_finished, make_backend, plan_record, run_sweep

    if dry_run:
        import json

        statuses = {r.name: RunStatus(r.name, str(r.output), "skipped") for r in plan.runs if is_finished(r)}
        typer.echo(json.dumps(plan_record(plan, statuses), indent=2))
        return
    n_todo = sum(not is_finished(r) for r in plan.runs)
    n_workers = workers if workers is not None else max(1, min(n_todo, _cores()))
    try:
        if n_todo == 0:  # every run is finished: start no cluster for nothing
            backend = make_backend(workers=1, local_pool=True)
        else:
            backend = make_backend(workers=None if scheduler else n_workers, scheduler=scheduler,
                                   local_pool=local_pool)
    except ConfigError as exc:
        err(f"Error: {exc}")
        raise typer.Exit(2) from None
    except OSError as exc:  # the scheduler cannot be reached
        err(f"Error: --scheduler {scheduler}: cannot connect ({exc})")
        raise typer.Exit(2) from None
    try:
        with _stop_on_sigterm(), backend, _Display(plan.runs, disabled=quiet) as display:
            display.note(f"{len(plan)} runs, {n_todo} to run on {backend.name}; plan in {plan.plan_file}"
                         if n_todo else f"all {len(plan)} runs are finished; plan in {plan.plan_file}")
            statuses = run_sweep(plan, backend, progress=display.update)
    except KeyboardInterrupt:
        err(f"Interrupted: the runs in progress stopped at their last batch; run the same command again to "
            f"resume them (status in {plan.plan_file}).")
        raise typer.Exit(130) from None
    failed = [s for s in statuses if not s.ok]
    counts = {}
    for s in statuses:
        counts[s.status] = counts.get(s.status, 0) + 1
    typer.echo(f"{len(statuses)} runs: " + ", ".join(f"{v} {k}" for k, v in counts.items())
               + f"; see {plan.plan_file}")
    if failed:
        raise typer.Exit(1)


@contextlib.contextmanager
def _stop_on_sigterm():
    """SIGTERM raises KeyboardInterrupt while the sweep runs, so its workers are shut down too."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _numbers(values: List[str], kind, option: str) -> list:
    out = []
    for item in values:
        for word in item.replace(",", " ").split():
            try:
                out.append(kind(word))
            except ValueError:
                what = "a number" if kind is float else "an integer"
                raise typer.BadParameter(f"{word!r} is not {what}; {_multi_hint(option)}",
                                         param_hint=f"'{option}'") from None
    if values and not out:
        raise typer.BadParameter(f"no value given; {_multi_hint(option)}", param_hint=f"'{option}'")
    return out


def _plan(outdir, config_path, assignments, vfs, openings, seeds):
    """The plan of the options (ConfigError names a bad option or parameter)."""
    import tomllib

    from hopperhet.config import ConfigError, SimulationConfig
    from hopperhet.sweep import PAPER_SEEDS, PAPER_VF, plan_sweep

    text = None
    if config_path is not None:
        try:
            text = Path(config_path).read_text()
        except OSError as exc:
            raise ConfigError("--config", str(config_path), f"a readable TOML file ({exc.strerror})") from None
        base = SimulationConfig.from_toml(text)
    else:
        base = SimulationConfig()
    scalars, grid = [], {}
    for item in assignments:
        key, value = _split_assignment(item)
        if isinstance(value, list):
            grid[key] = value
        else:
            scalars.append(item)
    base = base.with_overrides(scalars) if scalars else base
    if openings:
        if any(k in grid for k in ("hopper.opening", "opening")):
            raise ConfigError("--openings", openings, "either --openings or a hopper.opening list, not both")
        grid = {"hopper.opening": openings, **grid}
    if (openings or vfs) and base.scene != "hopper":
        option = "--vf" if vfs else "--openings"
        raise ConfigError(option, vfs or openings, f"a hopper scene (scene = {base.scene!r} has no opening)")
    opening_given = bool(openings) or any(_split_assignment(a)[0] in ("hopper.opening", "opening") for a in assignments)
    if text is not None:
        opening_given = opening_given or "opening" in tomllib.loads(text).get("hopper", {})
    if vfs or opening_given or base.scene != "hopper":
        return plan_sweep(base, outdir, vf=vfs or None, seeds=seeds or PAPER_SEEDS, grid=grid)
    try:  # the paper's v_f by default
        return plan_sweep(base, outdir, vf=PAPER_VF, seeds=seeds or PAPER_SEEDS, grid=grid)
    except ConfigError as exc:
        if exc.parameter != "--vf":
            raise
        raise ConfigError("--vf", exc.value, f"{exc.allowed}; the hopper sweeps --vf "
                          f"{','.join(map(str, PAPER_VF))} by default: give --openings D1,D2,... or "
                          f"--set hopper.opening=... instead") from None


def _split_assignment(item: str):
    import tomllib

    from hopperhet.config import ConfigError

    if "=" not in item:
        raise ConfigError("--set", item, "key=value")
    key, raw = (s.strip() for s in item.split("=", 1))
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def _cores() -> int:
    from hopperhet.sweep import default_workers

    return default_workers()


class _Display:
    """A line per run as it ends (stdout, failures on stderr), and how far the runs have got:
    on a terminal, a rich progress bar over the simulated time of every run on stderr, the
    lines printed above it; otherwise (a pipe, a log) a plain line on stderr every
    ``PLAIN_EVERY_S`` seconds with the share of the simulated time done, each unfinished
    run's time, the time elapsed and left.  The runs' times are read from their files
    (:func:`hopperhet.io.h5md.peek_time`) by a watcher thread.  Nothing but the run lines with
    ``--quiet``."""

    PLAIN_EVERY_S = 30.0
    TERMINAL_EVERY_S = 2.0

    def __init__(self, runs, disabled: bool):
        self.runs = list(runs)
        self.total, self.done = len(self.runs), 0
        self.quiet = disabled
        self.disabled = disabled or not sys.stderr.isatty()
        self._progress = self._task = None
        self._ended: set[str] = set()
        self._stop = None
        self._watcher = None

    def __enter__(self):
        if not self.disabled:
            from rich.console import Console
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            self._progress = Progress(TextColumn("runs {task.fields[ended]}/{task.fields[runs]}"), BarColumn(),
                                      TextColumn("{task.percentage:>3.0f}% of the simulated time"),
                                      TimeElapsedColumn(), TimeRemainingColumn(), console=Console(stderr=True),
                                      transient=True)
            self._progress.__enter__()
            self._task = self._progress.add_task("sweep", total=1.0, ended=0, runs=self.total)
        if not self.quiet:
            import threading

            self._stop = threading.Event()
            self._watcher = threading.Thread(target=self._watch, name="sweep-progress", daemon=True)
            self._watcher.start()
        return self

    def progress(self) -> tuple[float, list[str]]:
        """(share of the sweep's simulated time done, ``name t = T / TOTAL`` of each unfinished run
        that has started)."""
        from hopperhet.io import peek_time

        done = total = 0.0
        running = []
        for run in self.runs:
            span = float(run.config.run.total_time)
            total += span
            if run.name in self._ended:
                done += span
                continue
            seen = peek_time(run.output) if run.output.exists() else None
            if seen is not None:
                reached = min(seen[0], span)
                done += reached
                running.append(f"{run.name} t = {reached:.0f}/{span:g}")
        return (done / total if total > 0 else 1.0), running

    def _watch(self) -> None:
        import time

        from hopperhet.cli.simulate import format_duration

        start = time.monotonic()
        first, _ = self.progress()
        every = self.PLAIN_EVERY_S if self._progress is None else self.TERMINAL_EVERY_S
        while not self._stop.wait(every):
            share, running = self.progress()
            now = time.monotonic() - start
            if self._progress is not None:
                self._progress.update(self._task, completed=share, ended=self.done)
                continue
            left = now * (1.0 - share) / (share - first) if share > first else float("nan")
            typer.echo(f"sweep: {100 * share:.0f}% of the simulated time, {self.done} of {self.total} runs ended"
                       + (f"; {', '.join(running)}" if running else "")
                       + f"; {format_duration(now)} elapsed, {format_duration(left)} left", err=True)

    def note(self, text: str) -> None:
        typer.echo(text, err=True)

    def update(self, status) -> None:
        self.done += 1
        self._ended.add(status.name)
        line = f"[{self.done}/{self.total}] {status.name}: {status.status}"
        if status.status not in ("skipped", "failed"):
            line += f" ({status.wall_seconds:.1f} s)"
        if status.message:
            line += f": {status.message}"
        if self._progress is not None:
            self._progress.console.print(line, markup=False, highlight=False)
            self._progress.update(self._task, completed=self.done)
        else:
            typer.echo(line, err=status.status == "failed")

    def __exit__(self, *exc):
        if self._watcher is not None:
            self._stop.set()
            self._watcher.join()
            self._watcher = None
        if self._progress is not None:
            self._progress.__exit__(*exc)
            self._progress = None
