"""The whole chain, sweep -> analyze -> figures, through the ``hopperhet`` command line.

    python paper_figures/run_chain.py --short [--dry-run] [--workdir DIR] [--overwrite] [--movie [--movie-frames N]] [--report PATH]
    python paper_figures/run_chain.py --paper [--dry-run] [--workdir DIR] [--overwrite] [--movie [--movie-frames N]] [--report PATH]

Steps (each a ``hopperhet`` command run with subprocess; ``--dry-run`` only prints them):

1. sweep: one ``hopperhet sweep -o DIR/runs --vf 0.45,1.13,2.05 --seeds 1,2,3 --set ...``
   (files ``DIR/runs/vf<V>_seed<S>.h5``), which runs the scenes in parallel on the local
   cores (or a dask cluster, as ``hopperhet sweep`` chooses), skips the finished runs and
   resumes the killed ones; the short mode sweeps the opening D (``--openings 6,12``, files
   ``D<D>_seed<S>.h5``) instead of ``--vf``;
2. analyze, twice per run: ``hopperhet analyze DIR/runs/X.h5 -o DIR/results/X.h5`` (the
   defaults: the corrected estimator) and, for the paper's estimator (a disk followed only
   while in A, boxes clipped to A; r_c = the argmax of xi), ``hopperhet analyze DIR/runs/X.h5
   -o DIR/results_paper/X.h5 --follow paper --box clip``;
3. figures: ``hopperhet figures DIR/results/*.h5 -o DIR/figures`` (with ``--movie``: the
   movie of the first run at the slowest v_f as well);
4. report: ``python paper_figures/report.py DIR/results/*.h5 --paper-estimator
   DIR/results_paper/*.h5 --figures DIR/figures -o DIR/REPORT.md`` (``--report PATH``
   elsewhere): hopperhet's numbers, by both estimators, beside the paper's,
   with the scale of the runs stated; in the short mode with ``--smoke-test``, so the report
   says at its top that its numbers mean nothing physically.

Modes:

* ``--short``: a smoke test of the chain in a few minutes: tiny scenes (N = 200, total
  time 30, the first 10 discarded), openings D = 6 and 12 (two flow velocities; no --vf,
  whose calibration is for N = 1000), two seeds each.  Its numbers mean nothing
  physically (200 disks do not fill the channel densely).
* ``--paper``: the paper's protocol: N = 1000, total time 1000, the first 500 discarded,
  v_f = 0.45, 1.13 and 2.05 (``--vf``: D from the shipped calibration), seeds 1, 2, 3.
  ``--paper --openings D1,D2,...`` runs the same protocol at these openings instead of
  ``--vf`` (files ``D<D>_seed<S>.h5``): for example the calibration's own paper-length
  openings, whose runs ``hopperhet calibrate`` already made (a run file of exactly the
  sweep's configuration, copied or linked into ``DIR/runs`` under the sweep's name, is
  skipped), with v_f measured rather than aimed at.

Rerunning the chain redoes only what is missing: the sweep skips finished runs, and an
analysis is skipped when its results file is newer than its run file.  ``--overwrite``
redoes every analysis (passing ``--overwrite`` on) but never deletes a run: move a run
file away to have the sweep make it again.  The figures and the report are always remade.
The chain stops at the first failing command, with its exit status.
"""
from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

#: The analyze options of the paper's estimator (hopperhet analyze --help; README "The analysis").
PAPER_ESTIMATOR = ("--follow", "paper", "--box", "clip")

#: Per mode: the sweep options that set the flows (with the file stem of each flow, as
#: ``hopperhet sweep`` names its runs), the seeds and the --set overrides of every run.
MODES = {
    "short": dict(sweep=("--openings", "6,12"), flows=("D6", "D12"), seeds=(1, 2),
                  sets=("particles.n=200", "run.total_time=30", "run.discard_time=10")),
    "paper": dict(sweep=("--vf", "0.45,1.13,2.05"), flows=("vf0.45", "vf1.13", "vf2.05"), seeds=(1, 2, 3),
                  sets=("particles.n=1000", "run.total_time=1000", "run.discard_time=500")),
}


@dataclass(frozen=True)
class Step:
    """One command of the chain, the file it makes and the file that file is made from.

    ``output`` None: always run (the sweep, which skips finished runs itself; figures;
    report).  Otherwise the step is skipped while ``output`` exists and is newer than
    ``source``."""

    stage: str
    argv: tuple[str, ...]
    output: Path | None
    source: Path | None = None

    def up_to_date(self) -> bool:
        if self.output is None or not self.output.exists():
            return False
        return self.source is None or (self.source.exists()
                                       and self.output.stat().st_mtime >= self.source.stat().st_mtime)


#: The report script beside this one.
REPORT_SCRIPT = Path(__file__).resolve().with_name("report.py")


def hopperhet_command() -> list[str]:
    """The ``hopperhet`` console script of this Python (its venv), else the one on PATH."""
    import shutil

    here = Path(sys.executable).parent / "hopperhet"
    if here.exists():
        return [str(here)]
    found = shutil.which("hopperhet")
    return [found] if found else [sys.executable, "-c", "from hopperhet.cli.app import main; main()"]


def at_openings(mode: dict, openings: list[float]) -> dict:
    """``mode`` with its flows set by the hopper openings ``openings`` (``--openings``) instead
    of its own sweep option; the file stems are the sweep's names, ``D<D>``."""
    from hopperhet.sweep import _name_value

    if not openings or any(not (d > 0) for d in openings):
        raise ValueError(f"--openings: positive hopper openings, got {openings}")
    return dict(mode, sweep=("--openings", ",".join(f"{d:g}" for d in openings)),
                flows=tuple(f"D{_name_value(float(f'{d:g}'))}" for d in openings))


def plan(mode: str, workdir: Path, *, overwrite: bool = False, movie: bool = False, movie_frames: int | None = None,
         hopperhet: list[str] | None = None, report: Path | None = None,
         invoked_by: str | None = None, openings: list[float] | None = None,
         report_extra: tuple[str, ...] = ()) -> list[Step]:
    """Every command of the chain in order (see the module docstring).  ``report`` is the
    report file (default ``workdir/REPORT.md``); ``invoked_by`` the chain's own command line,
    written into the report; ``openings`` replaces the mode's flows (:func:`at_openings`);
    ``report_extra``: more options of the report script (``--regime``, ``--discussion``)."""
    cfg = MODES[mode] if openings is None else at_openings(MODES[mode], openings)
    exe = list(hopperhet or hopperhet_command())
    again = ["--overwrite"] if overwrite else []
    runs, results, figures = workdir / "runs", workdir / "results", workdir / "figures"
    results_paper = workdir / "results_paper"
    sets = [a for s in cfg["sets"] for a in ("--set", s)]
    steps = [Step("sweep", tuple(exe + ["sweep", "-o", str(runs), *cfg["sweep"],
                                        "--seeds", ",".join(map(str, cfg["seeds"])), *sets, "--quiet"]), None)]
    run_files, result_files, paper_files = [], [], []
    for flow in cfg["flows"]:
        for seed in cfg["seeds"]:
            stem = f"{flow}_seed{seed}"
            run, res, res_paper = runs / f"{stem}.h5", results / f"{stem}.h5", results_paper / f"{stem}.h5"
            steps.append(Step("analyze", tuple(exe + ["analyze", str(run), "-o", str(res), *again]), res, run))
            steps.append(Step("analyze", tuple(exe + ["analyze", str(run), "-o", str(res_paper), *PAPER_ESTIMATOR,
                                                      *again]), res_paper, run))
            run_files.append(run)
            result_files.append(res)
            paper_files.append(res_paper)
    extra = ["--movie", str(run_files[0]), "--movie-results", str(result_files[0])] if movie else []
    if movie and movie_frames is not None:
        extra += ["--movie-frames", str(movie_frames)]
    steps.append(Step("figures", tuple(exe + ["figures", *map(str, result_files), "-o", str(figures),
                                              "--overwrite", *extra]), None))
    report_args = [sys.executable, str(REPORT_SCRIPT), *map(str, result_files),
                   "--paper-estimator", *map(str, paper_files), "--figures", str(figures),
                   "-o", str(report if report is not None else workdir / "REPORT.md")]
    report_args += list(report_extra)
    if mode == "short":
        report_args.append("--smoke-test")
    if invoked_by:
        report_args += ["--invoked-by", invoked_by]
    steps.append(Step("report", tuple(report_args), None))
    return steps


def run(steps: list[Step], *, dry_run: bool, overwrite: bool) -> int:
    """Run the steps in order; skip one that is up to date unless ``overwrite``."""
    for step in steps:
        line = shlex.join(step.argv)
        if not overwrite and step.up_to_date():
            print(f"# {step.stage}: {step.output} is up to date, skipped\n# {line}", flush=True)
            continue
        print(line, flush=True)
        if dry_run:
            continue
        if step.output is not None:
            step.output.parent.mkdir(parents=True, exist_ok=True)
        rc = subprocess.call(list(step.argv))
        if rc != 0:
            print(f"# {step.stage} failed with exit status {rc}; stopping", file=sys.stderr)
            return rc
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--short", action="store_const", const="short", dest="mode", help="tiny smoke-test scenes")
    mode.add_argument("--paper", action="store_const", const="paper", dest="mode", help="the paper's protocol")
    parser.add_argument("--workdir", type=Path, default=None, help="folder for runs/, results/, figures/ "
                        "(default: out/chain-<mode>)")
    parser.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    parser.add_argument("--overwrite", action="store_true", help="redo every analysis (runs are never deleted)")
    parser.add_argument("--movie", action="store_true", help="also make the movie of the first run")
    parser.add_argument("--movie-frames", type=int, default=None, metavar="N",
                        help="frames of the movie (hopperhet figures' default when not given)")
    parser.add_argument("--report", type=Path, default=None, help="the report file (default: DIR/REPORT.md)")
    parser.add_argument("--openings", default=None, metavar="D1,D2,...",
                        help="with --paper: these hopper openings instead of --vf (e.g. the calibration's own)")
    parser.add_argument("--regime", type=Path, default=None, metavar="JSON",
                        help="passed to the report: the regime scan's record, for its table and figure")
    parser.add_argument("--discussion", type=Path, default=None, metavar="FILE.md",
                        help="passed to the report: a Markdown file appended to it")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    report_extra = tuple(a for option, path in (("--regime", args.regime), ("--discussion", args.discussion))
                         if path is not None for a in (option, str(path)))
    openings = None
    if args.openings is not None:
        if args.mode != "paper":
            parser.error("--openings: only with --paper (the short mode sweeps its own openings)")
        try:
            openings = [float(x) for x in args.openings.split(",")]
            at_openings(MODES["paper"], openings)
        except ValueError as err:
            parser.error(f"--openings: a comma-separated list of positive openings, got {args.openings!r} ({err})")
    workdir = args.workdir or Path("out") / f"chain-{args.mode}"
    command = shlex.join(["python", "paper_figures/run_chain.py", *(sys.argv[1:] if argv is None else argv)])
    steps = plan(args.mode, workdir, overwrite=args.overwrite, movie=args.movie, movie_frames=args.movie_frames,
                 report=args.report, invoked_by=command, openings=openings, report_extra=report_extra)
    return run(steps, dry_run=args.dry_run, overwrite=args.overwrite)


if __name__ == "__main__":
    raise SystemExit(main())
