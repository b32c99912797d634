"""``hopperhet analyze``: the heterogeneous-dynamics analysis of one run file.

Parses the options into :class:`hopperhet.analysis.AnalysisSettings`, runs
:func:`hopperhet.analysis.run_analysis` with a progress bar on stderr, writes RESULTS.h5 and
RESULTS.summary.json, and prints the summary JSON on stdout.  Heavy modules (numpy, HDF5,
Taichi, the analysis) are imported inside the function, so ``hopperhet --help`` is instant.

Exit codes: 0 done; 1 the input cannot be read or analysed; 2 a bad option (the message
names the option and its allowed range), or an existing output without ``--overwrite``.
"""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hopperhet.cli import debug_enabled

_OPTION_NAMES = {"r_grid": "--r-grid", "l_grid": "--l-grid", "region": "--region", "stride": "--stride",
                 "follow_region": "--follow-region", "origin_end_margin": "--origin-end-margin",
                 "region_source": "--region-source", "follow": "--follow", "follow_margin": "--follow-margin",
                 "box": "--box", "c_max": "--c-max", "null_samples": "--null-samples", "null_seed": "--null-seed",
                 "null_origin_stride": "--null-origin-stride",
                 "subtract_static": "--subtract-static", "static_cell": "--static-cell",
                 "region_margin": "--region-margin", "chi4_a": "--chi4-a",
                 "collision_window": "--collision-window"}


def analyze(
    run: Path = typer.Argument(..., help="The run file (H5MD) to analyse.", show_default=False),
    output: Path = typer.Option(..., "-o", "--output", help="Results file to write (HDF5).", show_default=False),
    r_grid: Optional[str] = typer.Option(None, "--r-grid", metavar="START:STOP:STEP",
                                         help="Distances r for tau_R(r) (default 0.05:1.5:0.05)."),
    l_grid: Optional[str] = typer.Option(None, "--l-grid", metavar="START:STOP:STEP",
                                         help="Coarse-graining sides l, START >= 1 (default 1:L:0.5, L the "
                                              "smaller side of the region)."),
    region: Optional[str] = typer.Option(None, "--region", metavar="X0,X1,Y0,Y1",
                                         help="Analysis region A (default: see --region-source)."),
    region_source: str = typer.Option("checked", "--region-source", metavar="checked|auto|file",
                                      help="Without --region: the file's region if it passes the region checks, else "
                                           "the flow heuristic's (checked); always the heuristic (auto); the file's (file)."),
    region_margin: float = typer.Option(5.0, "--region-margin", metavar="D",
                                        help="Least distance (d) of A from the free surface and the funnel."),
    follow: str = typer.Option("extended", "--follow", metavar="paper|extended",
                               help="Censor a disk when it leaves A (paper), or follow it on up and down the channel "
                                    "where v_y stays A's (extended)."),
    follow_margin: float = typer.Option(10.0, "--follow-margin", metavar="D",
                                        help="With --follow extended: at most this far (d) beyond A."),
    follow_region: Optional[str] = typer.Option(None, "--follow-region", metavar="X0,X1,Y0,Y1",
                                                help="Follow disks that start in A inside this larger rectangle "
                                                     "(overrides --follow)."),
    box: str = typer.Option("shift", "--box", metavar="clip|shift",
                            help="Coarse-graining box centred on the disk and clipped to A (clip), or slid inside A "
                                 "(shift: m2 = 0 once a box covers A)."),
    c_max: float = typer.Option(0.5, "--c-max", metavar="C",
                                help="Look for r_c only where the censored fraction c(r) <= C (0..1)."),
    null_samples: int = typer.Option(2, "--null-samples", metavar="K",
                                     help="Sampled shuffles for the permutation null's spread (its mean is exact; 0: none)."),
    null_seed: int = typer.Option(0, "--null-seed", help="Seed of the null's shuffles."),
    null_origin_stride: int = typer.Option(8, "--null-origin-stride", metavar="M",
                                           help="Evaluate the shuffles on every M-th time origin (>= 1)."),
    subtract_static: bool = typer.Option(False, "--subtract-static/--keep-static",
                                         help="Also report the estimate with the time-averaged tau_R map removed."),
    static_cell: float = typer.Option(2.0, "--static-cell", metavar="D", help="Cell side (d) of that map."),
    stride: int = typer.Option(10, "--stride", help="Time origins every STRIDE frames (>= 1)."),
    chi4_a: str = typer.Option("0.1,0.45,1", "--chi4-a", metavar="A[,A...]",
                               help="Probe lengths of the self-overlap and chi_4(t) ('' for none)."),
    collision_window: Optional[float] = typer.Option(None, "--collision-window", metavar="T",
                                                     help="Window (time units) of the per-disk collision rate "
                                                          "(default: <tau_R^c> of the run)."),
    origin_end_margin: float = typer.Option(0.0, "--origin-end-margin", metavar="T",
                                            help="No time origin in the last T time units (default 0, the paper's "
                                                 "rule; end-of-record censoring biases tau_R low there)."),
    threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for the kernels (>= 1)."),
    group: Optional[str] = typer.Option(None, "--group", help="Particles group, if the file has several."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing output files."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress (bar on a terminal, lines otherwise)."),
    finished_only: bool = typer.Option(False, "--finished-only",
                                       help="Refuse (exit 1) a hopperhet run that has not reached its total time, "
                                            "instead of warning and analysing what it holds."),
) -> None:
    """Relaxation times, coarse graining, xi(r), r_c, xi* and the MSD of one run (MODEL.md)."""
    import os
    import tempfile

    from hopperhet.analysis.results import summary_path

    summary_file = Path(summary_path(output))
    if not overwrite:
        for p in (output, summary_file):
            if p.exists():
                raise typer.BadParameter(f"{p} exists; pass --overwrite to replace it", param_hint="'-o' / '--output'")
    if threads is not None and threads < 1:
        raise typer.BadParameter(f"{threads} is not allowed: expected an integer >= 1", param_hint="'--threads'")
    settings = _settings(r_grid, l_grid, region, stride, follow_region, origin_end_margin,
                         extra=dict(region_source=region_source, region_margin=region_margin, follow=follow,
                                    follow_margin=follow_margin, box=box, c_max=c_max, null_samples=null_samples,
                                    null_seed=null_seed, null_origin_stride=null_origin_stride,
                                    subtract_static=subtract_static, static_cell=static_cell,
                                    chi4_a=_lengths(chi4_a, "--chi4-a"), collision_window=collision_window))

    from hopperhet.analysis import AnalysisError, TrajectoryError, load_trajectory, run_analysis
    from hopperhet.analysis.results import save_results, summary_json, write_summary
    from hopperhet.analysis.trajectory import file_sha256

    err = typer.echo
    try:
        traj = load_trajectory(run, group=group)
    except TrajectoryError as exc:
        if debug_enabled():
            raise
        err(f"Error: {exc}", err=True)
        raise typer.Exit(1) from None
    unfinished = _unfinished(run, traj)
    if unfinished:
        if finished_only:
            err(f"Error: {unfinished} (--finished-only)", err=True)
            raise typer.Exit(1)
        err(f"Warning: {unfinished}; analysing the {traj.n_frames} frames it holds", err=True)
    try:
        result = _run_with_progress(lambda cb: run_analysis(traj, settings, progress=cb, threads=threads,
                                                            input_sha256=file_sha256(run)), quiet=quiet)
    except AnalysisError as exc:
        if exc.option in _OPTION_NAMES and (exc.option != "region" or region is not None) \
                and (exc.option != "follow_region" or follow_region is not None):
            raise typer.BadParameter(str(exc), param_hint=f"'{_OPTION_NAMES[exc.option]}'") from None
        err(f"Error: {exc}", err=True)
        raise typer.Exit(1) from None
    # write next to the target, then move into place: an existing file is replaced only whole
    out_dir = output.parent if str(output.parent) else Path(".")
    with tempfile.TemporaryDirectory(dir=out_dir, prefix=".hopperhet-analyze-") as tmp:
        tmp_h5, tmp_json = Path(tmp) / "results.h5", Path(tmp) / "summary.json"
        save_results(result, tmp_h5)
        write_summary(result, tmp_json)
        os.replace(tmp_h5, output)
        os.replace(tmp_json, summary_file)
    typer.echo(summary_json(result))
    for line in result.warnings:
        err(f"Warning: {line}", err=True)


def _lengths(text: str, option: str) -> tuple[float, ...]:
    """``A,B,...`` as floats (empty text: none); a bad entry is a BadParameter naming ``option``."""
    try:
        return tuple(float(v) for v in text.replace(" ", ",").split(",") if v)
    except ValueError:
        raise typer.BadParameter(f"{text!r} is not allowed: expected comma-separated lengths",
                                 param_hint=f"'{option}'") from None


def _unfinished(run: Path, traj) -> str | None:
    """Why ``run`` is an unfinished hopperhet run (killed or stopped before its total time), or
    None: finished, or a trajectory from elsewhere (no hopperhet configuration to compare with)."""
    from hopperhet.io.h5md import FileError
    from hopperhet.simulation import stored_state

    try:
        config, k = stored_state(run)
    except (FileError, KeyError, ValueError):
        return None
    if k is not None and k >= config.run.n_sync:
        return None
    last = f"t = {float(traj.times[-1]):g}" if traj.n_frames else "no frame"
    done = "no checkpoint" if k is None else f"its last checkpoint at t = {config.run.sync_time(k):g}"
    return (f"{run} is an unfinished run: recorded up to {last} of run.total_time = {config.run.total_time:g} "
            f"({done}); finish it with `hopperhet simulate --resume -o {run}`")


def _settings(r_grid, l_grid, region, stride, follow_region=None, origin_end_margin=0.0, extra=None):
    from hopperhet.analysis import AnalysisSettings, SettingsError, parse_grid, parse_region

    extra = {} if extra is None else extra
    try:
        kwargs = {"stride": stride, "origin_end_margin": origin_end_margin, **extra}
        if r_grid is not None:
            kwargs["r_grid"] = parse_grid(r_grid, "r_grid")
        if l_grid is not None:
            kwargs["l_grid"] = parse_grid(l_grid, "l_grid")
        if region is not None:
            kwargs["region"] = parse_region(region, "region")
        if follow_region is not None:
            kwargs["follow_region"] = parse_region(follow_region, "follow_region")
        return AnalysisSettings(**kwargs)
    except SettingsError as exc:
        option = _OPTION_NAMES.get(exc.option, exc.option)
        given = {"r_grid": r_grid, "l_grid": l_grid, "region": region, "stride": stride,
                 "follow_region": follow_region, "origin_end_margin": origin_end_margin, **extra}.get(exc.option, exc.value)
        raise typer.BadParameter(f"{given!r} is not allowed: expected {exc.allowed}",
                                 param_hint=f"'{option}'") from None


def _run_with_progress(work, quiet: bool = False):
    """Call ``work(callback)`` with progress on stderr fed by the callback: a rich bar on a
    terminal, else a plain line at each new stage and every 10 s; nothing when ``quiet``."""
    import time

    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    if quiet:
        return work(lambda stage, fraction: None)
    console = Console(stderr=True)
    if not console.is_terminal:
        start = time.monotonic()
        last = {"stage": None, "t": start}

        def plain(stage: str, fraction: float) -> None:
            now = time.monotonic()
            if stage != last["stage"] or now - last["t"] >= 10.0:
                last.update(stage=stage, t=now)
                typer.echo(f"analysis: {stage} ({100 * fraction:.0f}% done, {now - start:.0f} s)", err=True)

        return work(plain)
    with Progress(TextColumn("{task.description:<12}"), BarColumn(), TextColumn("{task.percentage:>5.1f}%"),
                  TimeElapsedColumn(), console=console, transient=False) as bar:
        task = bar.add_task("analysis", total=1.0)

        def callback(stage: str, fraction: float) -> None:
            bar.update(task, completed=fraction, description=stage)

        return work(callback)
