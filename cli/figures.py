"""``hopperhet figures``: the paper's figures from analysis results files.

Loads every RESULTS.h5 (one per run; runs at the same v_f within 10% are combined as
seeds), makes the figures of :data:`hopperhet.figures.FIGURES` (or those of ``--only``)
into OUTDIR, and, with ``--movie RUN.h5``, the movie of that run.  Progress goes to stderr,
the list of written files to stdout.  matplotlib and HDF5 are imported inside the function,
so ``hopperhet --help`` stays instant.

Exit codes: 0 done; 1 an input cannot be read (not a results file, not the run of
``--movie-results``); 2 a bad option, or files in OUTDIR that would be replaced without
``--overwrite`` (nothing is written then; other files in OUTDIR are never touched).
"""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hopperhet.cli import debug_enabled


def figures(
    results: List[Path] = typer.Argument(..., metavar="RESULTS.h5...",
                                         help="Analysis results files (hopperhet analyze -o), one per run.",
                                         show_default=False),
    outdir: Path = typer.Option(..., "-o", "--outdir", help="Folder for the figures (created if missing).",
                                show_default=False),
    only: Optional[str] = typer.Option(None, "--only", metavar="NAMES",
                                       help="Comma-separated figures to make: fig1, fig2, fig3, fig4, fig5, scaling "
                                            "(and movie). Default: all of them (the movie only with --movie)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace figure files already in OUTDIR."),
    movie: Optional[Path] = typer.Option(None, "--movie", metavar="RUN.h5",
                                         help="Also make movie.gif of this run file (disks coloured by tau_R^c)."),
    movie_results: Optional[Path] = typer.Option(None, "--movie-results", metavar="RESULTS.h5",
                                                 help="The results of the --movie run (default: the one RESULTS "
                                                      "given, when there is only one)."),
    movie_frames: int = typer.Option(100, "--movie-frames", help="Frames of the movie (>= 1)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress lines (the written files are still listed)."),
) -> None:
    """Regenerate the paper's figures (PNG, PDF, plotted data, caption) from analysis results."""
    names, want_movie = _selection(only, movie)
    if movie_frames < 1:
        raise typer.BadParameter(f"{movie_frames} is not allowed: expected an integer >= 1",
                                 param_hint="'--movie-frames'")
    if want_movie and movie_results is None and len(results) != 1:
        raise typer.BadParameter("several RESULTS given: name the results of the movie's run with --movie-results",
                                 param_hint="'--movie-results'")
    from hopperhet.figures import make_figures, planned_outputs

    if outdir.exists() and not outdir.is_dir():
        raise typer.BadParameter(f"{outdir} exists and is not a folder", param_hint="'-o' / '--outdir'")
    if not overwrite:
        existing = [p for p in planned_outputs(names, outdir, movie=want_movie) if p.exists()]
        if existing:
            shown = ", ".join(str(p) for p in existing[:3]) + (" ..." if len(existing) > 3 else "")
            raise typer.BadParameter(f"{len(existing)} figure file(s) exist in {outdir} ({shown}); pass --overwrite "
                                     "to replace them", param_hint="'-o' / '--outdir'")

    import time

    start = time.monotonic()
    err = lambda msg: typer.echo(msg, err=True)  # noqa: E731
    say = (lambda msg: None) if quiet else err
    loaded = [_load(p) for p in results]
    say(f"loaded {len(loaded)} results file(s) in {time.monotonic() - start:.1f} s")
    written = []

    def progress(name: str, fraction: float) -> None:
        say(f"[{fraction:4.0%}] {name} done ({time.monotonic() - start:.1f} s)")

    if names:
        for paths in make_figures(loaded, outdir, only=names, overwrite=True, progress=progress).values():
            written += paths
    if want_movie:
        from hopperhet.figures import MovieError, make_movie

        res = loaded[0] if movie_results is None else _load(movie_results)
        try:
            written += make_movie(movie, res, outdir, n_frames=movie_frames)
        except MovieError as exc:
            err(f"Error: {exc}")
            raise typer.Exit(1) from None
        say(f"[100%] movie done ({time.monotonic() - start:.1f} s)")
    for p in written:
        typer.echo(str(p))


def _selection(only: Optional[str], movie: Optional[Path]) -> tuple[list[str], bool]:
    """(figure names in registry order, whether to make the movie) from --only and --movie."""
    from hopperhet.figures import FIGURES

    if only is None:
        return list(FIGURES), movie is not None
    asked = [s.strip() for s in only.split(",") if s.strip()]
    allowed = list(FIGURES) + ["movie"]
    bad = [s for s in asked if s not in allowed]
    if bad or not asked:
        raise typer.BadParameter(f"{only!r} is not allowed: expected a comma-separated list of "
                                 f"{', '.join(allowed)}", param_hint="'--only'")
    if "movie" in asked and movie is None:
        raise typer.BadParameter("the movie needs a run file: pass --movie RUN.h5", param_hint="'--only'")
    return [n for n in FIGURES if n in asked], movie is not None


def _load(path: Path):
    """load_results, or exit 1 with a message naming the file."""
    from hopperhet.analysis import load_results

    from hopperhet.io.h5md import FileError

    try:
        return load_results(path)
    except FileError as exc:
        if debug_enabled():
            raise
        typer.echo(f"Error: {exc}", err=True)
    except (OSError, KeyError, ValueError) as exc:
        typer.echo(f"Error: {path} is not a hopperhet results file (made by `hopperhet analyze`): {exc}", err=True)
    raise typer.Exit(1)
