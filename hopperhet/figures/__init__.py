"""The paper's figures, regenerated from analysis results files (Ferguson & Chakraborty).

Every figure function takes loaded results (:class:`hopperhet.analysis.AnalysisResult`,
one per run; runs whose v_f agree within 10% are seeds of one flow velocity and are
averaged, with standard errors across runs) and an output folder, and returns the files it
wrote: NAME.png, NAME.pdf, NAME.data.npz (the arrays plotted) and NAME.caption.txt (what is
drawn, what is missing, the runs' scene, seeds, run length and v_f, the versions).

=========  ==========================================================================
``fig1``   maps of tau_R^i(r), r = 0.1, r_c, 1.0, slowest v_f (+ ``fig1_colour``)
``fig2``   the same maps coarse-grained, l = 1, 2, 5, 10 (3 x 4 grid)
``fig3``   P(tau_R(r, l) - tau_bar) at the middle v_f
``fig4``   xi(r) for each v_f, inset r_c against v_f
``fig5``   MSD: fits at the fastest / slowest v_f; all, fast, slow disks with P(tau_R^c)
``scaling`` <tau_R^c> v_f against v_f
``chi4``   chi_4(t) of the self-overlap per probe length a (not in the paper)
``chains`` collision-rate and tau_R^c maps with chains, and C(l) per v_f (not in the paper)
=========  ==========================================================================

The movie (:func:`hopperhet.figures.movie.make_movie`) needs a run file as well and is not
in :data:`FIGURES`.  matplotlib is imported only when a figure is drawn (Agg backend, no
pyplot); nothing here prints: :func:`make_figures` reports progress through a callback.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterable, Sequence

from ..analysis.results import AnalysisResult
from .chains import make_chains
from .chi4 import make_chi4
from .common import FIGURE_SUFFIXES, VF_TOLERANCE, VfGroup, figure_paths, group_by_vf
from .correlation import make_fig4
from .distributions import make_fig3
from .maps import make_fig1, make_fig2
from .movie import MOVIE_SUFFIXES, MovieError, make_movie
from .msd import make_fig5
from .scaling import make_scaling

FigureFunction = Callable[[Sequence[AnalysisResult], "str | Path"], list[Path]]

#: Figure name -> function(results, outdir) -> written paths.
FIGURES: dict[str, FigureFunction] = {
    "fig1": make_fig1,
    "fig2": make_fig2,
    "fig3": make_fig3,
    "fig4": make_fig4,
    "fig5": make_fig5,
    "scaling": make_scaling,
    "chi4": make_chi4,
    "chains": make_chains,
}

#: Figure name -> the stems of the files it writes (each with :data:`FIGURE_SUFFIXES`).
OUTPUT_STEMS: dict[str, tuple[str, ...]] = {
    "fig1": ("fig1", "fig1_colour"), "fig2": ("fig2",), "fig3": ("fig3",), "fig4": ("fig4",), "fig5": ("fig5",),
    "scaling": ("scaling",), "chi4": ("chi4",), "chains": ("chains",),
}


def planned_outputs(names: Iterable[str], outdir, *, movie: bool = False) -> list[Path]:
    """Every file that making the figures ``names`` (and the movie) writes into ``outdir``."""
    out = [p for n in names for stem in OUTPUT_STEMS[n] for p in figure_paths(outdir, stem)]
    if movie:
        out += figure_paths(outdir, "movie", MOVIE_SUFFIXES)
    return out


def make_figures(results: Sequence[AnalysisResult], outdir, *, only: Iterable[str] | None = None,
                 overwrite: bool = False,
                 progress: Callable[[str, float], None] | None = None) -> dict[str, list[Path]]:
    """Make the figures ``only`` (default: all of :data:`FIGURES`) into ``outdir``.

    Raises ``FileExistsError`` naming the files that would be replaced unless ``overwrite``
    (checked before anything is written; other files in ``outdir`` are never touched), and
    ``KeyError`` for an unknown figure name.  ``progress(name, fraction)`` is called after
    each figure.
    """
    names = list(FIGURES) if only is None else list(only)
    for n in names:
        if n not in FIGURES:
            raise KeyError(f"unknown figure {n!r}: expected one of {', '.join(FIGURES)}")
    if not results:
        raise ValueError("no results given")
    if not overwrite:
        existing = [p for p in planned_outputs(names, outdir) if p.exists()]
        if existing:
            raise FileExistsError(f"{len(existing)} output file(s) exist, e.g. {existing[0]}")
    Path(outdir).mkdir(parents=True, exist_ok=True)
    written: dict[str, list[Path]] = {}
    for k, name in enumerate(names):
        written[name] = FIGURES[name](results, outdir)
        if progress is not None:
            progress(name, (k + 1) / len(names))
    return written


__all__ = ["FIGURES", "FIGURE_SUFFIXES", "MOVIE_SUFFIXES", "MovieError", "OUTPUT_STEMS", "VF_TOLERANCE", "VfGroup",
           "group_by_vf", "make_fig1", "make_fig2", "make_fig3", "make_fig4", "make_fig5", "make_figures",
           "make_movie", "make_scaling", "planned_outputs"]
