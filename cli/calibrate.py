"""``hopperhet calibrate``: find the hopper opening D that gives each target flow velocity v_f.

Runs the model at the starting openings, then (``--refine`` rounds) once per target at the
opening predicted by a Beverloo-form fit v_f = A (D - k d)^(3/2) of every run so far; writes
OUTDIR/calibration.json (the table, in the form of the shipped ``hopperhet/data/calibration.json``),
OUTDIR/calibration.png (v_f and the discharge Q against D, with the fit Q = C (D - k d)^(3/2))
and one run file per run.  ``--extend TABLE`` starts from an earlier table's runs (of the same
scene), so a calibration can be made in pieces, in several processes or sessions: the new
table holds them and the new runs.  Heavy modules are imported inside the function.

Lists of numbers are given as one option holding several values separated by commas or
spaces, or by repeating the option: ``--vf 0.45,1.13,2.05`` = ``--vf "0.45 1.13 2.05"`` =
``--vf 0.45 --vf 1.13 --vf 2.05``.

Exit codes: 0 done; 1 the engine stopped on a fault; 2 a bad option or configuration value.
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def calibrate(
    output: Path = typer.Option(..., "-o", "--output", help="Folder for the table, the plot and the run files.",
                                show_default=False),
    vf: List[str] = typer.Option(["0.45,1.13,2.05"], "--vf", metavar="V[,V...]",
                                 help="Target flow velocities (comma-separated or repeated)."),
    openings: List[str] = typer.Option(["5.8,9,13,17.5"], "--openings", metavar="D[,D...]",
                                       help="Openings D to run first (d_s; at least two with --refine > 0)."),
    time: float = typer.Option(150.0, "--time", help="Total time of each run."),
    discard: Optional[float] = typer.Option(None, "--discard", help="Time discarded at the start of each run "
                                                                    "(default: a third of --time)."),
    seeds: List[str] = typer.Option(["1"], "--seeds", metavar="S[,S...]", help="Seeds: every opening is run with each."),
    refine: int = typer.Option(1, "--refine", help="Rounds of one run per target at the predicted opening."),
    config: Optional[Path] = typer.Option(None, "--config", help="TOML configuration file for the base scene."),
    set_: List[str] = typer.Option([], "--set", help="Override a parameter of the base scene: key=value.",
                                   metavar="KEY=VALUE"),
    threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for the parallel kernels (>= 1)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Where to save the plot (default: OUTDIR/calibration.png)."),
    note: Optional[str] = typer.Option(None, "--note", help="A note stored in the table."),
    extend: Optional[Path] = typer.Option(None, "--extend", metavar="TABLE",
                                          help="Start from the runs of this calibration table (made with the same "
                                               "scene): they join the fits and the new table, and are not run again."),
    quiet: bool = typer.Option(False, "--quiet", help="No line per run."),
) -> None:
    """Calibrate the hopper opening D against the flow velocity v_f (and the discharge rate Q)."""
    from hopperhet.config import ConfigError, SimulationConfig

    err = lambda msg: typer.echo(msg, err=True)  # noqa: E731
    try:
        targets = _numbers(vf, "--vf", float)
        starts = _numbers(openings, "--openings", float)
        seed_list = _numbers(seeds, "--seeds", int)
        if threads is not None and threads < 1:
            raise ConfigError("--threads", threads, "an integer >= 1")
        if refine < 0:
            raise ConfigError("--refine", refine, "an integer >= 0")
        if not time > 0:
            raise ConfigError("--time", time, "a positive total time")
        discard_time = time / 3.0 if discard is None else discard
        base = SimulationConfig.from_toml(Path(config).read_text()) if config is not None else SimulationConfig()
        if set_:
            base = base.with_overrides(list(set_))
        if base.scene != "hopper":
            raise ConfigError("scene", base.scene, "hopper")
        prior = []
        if extend is not None:
            import json

            from hopperhet.calibration import points_of_table
            try:
                table = json.loads(Path(extend).read_text())
            except OSError as exc:
                raise ConfigError("--extend", str(extend), f"a readable calibration table ({exc.strerror})") from None
            except ValueError as exc:
                raise ConfigError("--extend", str(extend), f"a JSON calibration table ({exc})") from None
            prior = points_of_table(table, base)
    except ConfigError as exc:
        err(f"Error: {exc}")
        raise typer.Exit(2) from None
    except OSError as exc:
        err(f"Error: cannot read --config {config}: {exc.strerror}")
        raise typer.Exit(2) from None

    from hopperhet.calibration import calibrate as run_calibration
    from hopperhet.errors import SimulationError

    try:
        result = run_calibration(targets, starts, output, base=base, total_time=time, discard_time=discard_time,
                                 seeds=seed_list, refine=refine, threads=threads, plot_path=plot, note=note,
                                 progress=None if quiet else typer.echo,
                                 run_progress=None if quiet else _RunLines(), prior=prior)
    except ConfigError as exc:
        err(f"Error: {exc}")
        raise typer.Exit(2) from None
    except SimulationError as exc:
        err(exc.report())
        raise typer.Exit(exc.exit_code) from None
    import json

    table = json.loads(Path(result.table_path).read_text())
    lines = [f"wrote {result.table_path}" + (f" and {result.plot_path}" if result.plot_path else "")]
    fmt = lambda D: "n/a" if D is None else f"{D:.3f}"  # noqa: E731
    for t in table["targets"]:
        lines.append(f"  v_f = {t['v_f']:g}: D = {fmt(t['opening'])} (interpolated in the runs; Beverloo-form fit "
                     f"{fmt(t['opening_fit'])})")
    if result.fit_Q is not None:
        f = result.fit_Q
        lines.append(f"  Beverloo Q = C (D - k d)^(3/2): C = {f.C:.4g} +- {f.C_err:.2g}, k = {f.k:.3g} +- {f.k_err:.2g} "
                     f"(d = {f.d:g})")
    typer.echo("\n".join(lines))


def _numbers(values: List[str], option: str, kind) -> list:
    """Numbers from options holding comma- or space-separated values."""
    from hopperhet.config import ConfigError

    out = []
    for v in values:
        for item in str(v).replace(",", " ").split():
            try:
                out.append(kind(item))
            except ValueError:
                raise ConfigError(option, item, f"{'an integer' if kind is int else 'a number'} "
                                                f"(several: comma-separated or the option repeated)") from None
    if not out:
        raise ConfigError(option, values, "at least one value")
    return out


class _RunLines:
    """Each calibration run's progress as plain lines on stderr, labelled with its opening and
    seed (the simulate command's plain lines: every 10 s or 5% of the run)."""

    def __init__(self):
        self._bars: dict[str, object] = {}

    def __call__(self, label: str, p) -> None:
        from hopperhet.cli.simulate import _ProgressBar

        bar = self._bars.get(label)
        if bar is None:
            bar = self._bars[label] = _ProgressBar(disabled=False, label=label)
            bar.plain = True  # lines even on a terminal: the calibration's own lines sit between them
        bar.update(p)
