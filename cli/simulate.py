"""``hopperhet simulate``: run a scene and write its H5MD run file.

Parses the options into a :class:`hopperhet.config.SimulationConfig`, runs
:func:`hopperhet.simulation.run_simulation` (or resumes / extends a run file) with a rich
progress bar on stderr, and prints a summary.  Heavy modules are imported inside the
function so ``hopperhet --help`` is instant.

Exit codes: 0 done; 1 the engine stopped on a fault (the message names the disks);
2 a bad option or configuration value (the message names it and its allowed range);
3 the hopper clogged (the run file holds everything up to the clog).
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from hopperhet.cli import debug_enabled


def simulate(
    output: Path = typer.Option(..., "-o", "--output", help="Run file to write (H5MD).", show_default=False),
    scene: Optional[str] = typer.Option(None, "--scene", help="hopper (default) or box."),
    config: Optional[Path] = typer.Option(None, "--config", help="TOML configuration file.", exists=False),
    set_: List[str] = typer.Option([], "--set", help="Override a parameter: key=value (e.g. collisions.mu=0.9).",
                                   metavar="KEY=VALUE"),
    vf: Optional[float] = typer.Option(None, "--vf", help="Target flow velocity: the hopper opening D is taken "
                                                         "from the calibration table."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Random seed (same as --set run.seed=...)."),
    threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for the parallel kernels (>= 1)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing output file."),
    resume: bool = typer.Option(False, "--resume", help="Continue the killed run in OUTPUT from its last checkpoint."),
    extend: Optional[float] = typer.Option(None, "--extend", help="Lengthen the finished run in OUTPUT to total time T.",
                                           metavar="T"),
    quiet: bool = typer.Option(False, "--quiet", help="No progress (bar on a terminal, lines otherwise)."),
) -> None:
    """Simulate the granular hopper (or the closed box) with event-driven dynamics."""
    from hopperhet.config import ConfigError, SimulationConfig

    err = lambda msg: typer.echo(msg, err=True)  # noqa: E731
    if threads is not None and threads < 1:
        raise typer.BadParameter(f"{threads} is not allowed: expected an integer >= 1", param_hint="'--threads'")
    if resume or extend is not None:
        if resume and extend is not None:
            raise typer.BadParameter("use either --resume or --extend", param_hint="'--resume' / '--extend'")
        if config or set_ or scene or vf is not None or seed is not None or overwrite:
            raise typer.BadParameter("a resumed or extended run keeps its stored configuration: drop "
                                     "--config/--set/--scene/--vf/--seed/--overwrite", param_hint="'--resume'")
        cfg = None
    else:
        try:
            cfg = _build_config(config, scene, set_, vf, seed)
        except ConfigError as exc:
            err(f"Error: {exc}")
            raise typer.Exit(2) from None
        if output.exists() and not overwrite:
            err(f"Error: {output} already exists; pass --overwrite to replace it (nothing was written)")
            raise typer.Exit(2)

    from hopperhet.errors import SimulationError
    from hopperhet.io import FileError
    from hopperhet.simulation import resume_simulation, run_simulation, stored_state

    if cfg is None:  # a missing, unreadable or foreign file: one line, before the compile notice
        if not output.exists():
            err(f"Error: {output} does not exist: nothing to resume")
            raise typer.Exit(2)
        try:
            stored_state(output)
        except FileError as exc:
            if debug_enabled():
                raise
            err(f"Error: {exc}")
            raise typer.Exit(1) from None

    with _ProgressBar(disabled=quiet) as bar:
        try:
            if cfg is None:
                summary = resume_simulation(output, extend_to=extend, threads=threads, progress=bar.update,
                                            command_line=sys.argv)
            else:
                summary = run_simulation(cfg, output, overwrite=overwrite, threads=threads, progress=bar.update,
                                         command_line=sys.argv)
        except ConfigError as exc:
            bar.stop()
            err(f"Error: {exc}")
            raise typer.Exit(2) from None
        except (FileExistsError, FileNotFoundError) as exc:
            bar.stop()
            err(f"Error: {exc}")
            raise typer.Exit(2) from None
        except FileError as exc:
            bar.stop()
            if debug_enabled():
                raise
            err(f"Error: {exc}")
            raise typer.Exit(1) from None
        except SimulationError as exc:  # the engine's fault (1), a clogged hopper (3)
            bar.stop()
            if debug_enabled():
                raise
            err(exc.report())
            raise typer.Exit(exc.exit_code) from None
    _print_summary(summary)


def _build_config(config_path, scene, assignments, vf, seed):
    from hopperhet.config import ConfigError, SimulationConfig

    if config_path is not None:
        try:
            text = Path(config_path).read_text()
        except OSError as exc:
            raise ConfigError("--config", str(config_path), f"a readable TOML file ({exc.strerror})") from None
        cfg = SimulationConfig.from_toml(text)
    else:
        cfg = SimulationConfig()
    extra = list(assignments)
    if scene is not None:
        extra.insert(0, f'scene="{scene}"')
    if seed is not None:
        extra.append(f"run.seed={seed}")
    cfg = cfg.with_overrides(extra) if extra else cfg
    if vf is not None:  # the table of the configured geometry (after every --set)
        from hopperhet.calibration import opening_for_vf

        cfg = cfg.with_overrides([f"hopper.opening={opening_for_vf(vf, config=cfg)!r}"])
    return cfg


class _ProgressBar:
    """Progress for people and for logs, fed by the library's progress callback (owned by the CLI).

    On a terminal: a rich progress bar.  Otherwise (a pipe, a log, CI): plain lines on stderr,
    one before the run says that a first run compiles the kernels, then one every
    ``PLAIN_EVERY_S`` seconds of wall time or ``PLAIN_EVERY_FRACTION`` of the run, whichever
    comes first.  Nothing with ``--quiet``.
    """

    PLAIN_EVERY_S = 10.0
    PLAIN_EVERY_FRACTION = 0.05

    def __init__(self, disabled: bool, label: str = ""):
        self.label = label  # put before every plain line ("D = 9.033, seed 2: ...")
        self.quiet = disabled
        self.disabled = disabled or not sys.stderr.isatty()
        self.plain = not disabled and not sys.stderr.isatty()
        self._progress = None
        self._task = None
        self._last = None  # (wall clock, simulated time) of the last plain line
        self._start = None

    def __enter__(self):
        if not self.quiet:
            from hopperhet.runtime import cache_dir

            typer.echo(f"compiling the kernels: about a minute on the first run on this machine; later runs load "
                       f"them from {cache_dir()}", err=True)
        if not self.disabled:
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self._progress = Progress(TextColumn("t = {task.completed:.2f} / {task.total:g}"), BarColumn(),
                                      TextColumn("{task.fields[rate]}"), TimeRemainingColumn(), transient=True)
            self._progress.__enter__()
        return self

    def update(self, p) -> None:
        if self.plain:
            self._plain(p)
        if self._progress is None:
            return
        if self._task is None:
            self._task = self._progress.add_task("simulate", total=p.total_time, rate="")
        self._progress.update(self._task, completed=p.time, rate=f"{p.events_per_second / 1e6:.2f} M events/s")

    def _plain(self, p) -> None:
        import time

        now = time.monotonic()
        if self._start is None:
            self._start = self._last = (now, p.time)
            return
        wall, t = self._last
        if now - wall < self.PLAIN_EVERY_S and p.time - t < self.PLAIN_EVERY_FRACTION * p.total_time \
                and p.time < p.total_time:
            return
        self._last = (now, p.time)
        w0, t0 = self._start
        left = (now - w0) * (p.total_time - p.time) / (p.time - t0) if p.time > t0 else float("nan")
        typer.echo(f"{self.label + ': ' if self.label else ''}t = {p.time:.2f} / {p.total_time:g} ({100 * p.time / p.total_time:.0f}%), "
                   f"{p.events_per_second / 1e6:.2f} M events/s, {format_duration(left)} left", err=True)

    def stop(self) -> None:
        if self._progress is not None:
            self._progress.__exit__(None, None, None)
            self._progress = None

    def __exit__(self, *exc):
        self.stop()


def format_duration(seconds: float) -> str:
    """A wall-clock duration for people: 45s, 3m07s, 1h05m; "?" for NaN."""
    if seconds != seconds:  # NaN
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m" if seconds >= 3600 else \
        f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


def _print_summary(s) -> None:
    d = s.to_dict()
    ev = d["events"]
    lines = [
        f"wrote {d['output']}: t = {d['time']:g}, {d['frames']} snapshots",
        f"events: {d['events_total']:,} popped ({', '.join(f'{k} {v:,}' for k, v in ev.items() if v)})",
        f"collisions + wall hits: {d['collisions']:,}; {d['events_per_second'] / 1e6:.3f} M events/s over "
        f"{d['wall_seconds']:.1f} s (after {d['compile_seconds']:.1f} s compiling)",
        f"energy: kinetic {d['energy']['kinetic']:.6g}, potential {d['energy']['potential']:.6g}, "
        f"dissipated {d['energy']['dissipated']:.6g}",
        f"deepest overlap: {max(d['deepest_overlap'], 0.0):.3g}",
    ]
    typer.echo("\n".join(lines))
