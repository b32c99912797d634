"""Shared command line of the per-figure scripts in this folder (not part of the package).

    python paper_figures/figN_....py RESULTS.h5 [RESULTS2.h5 ...] -o OUTDIR [--overwrite]

loads the results files, refuses to replace existing figure files unless --overwrite, calls
the library function of the figure (:data:`hopperhet.figures.FIGURES`) and prints the
files written.
"""
from __future__ import annotations

import argparse
import sys


def main(name: str, doc: str, argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+", help="analysis results files (hopperhet analyze -o), one per run")
    parser.add_argument("-o", "--outdir", default="figures", help="output folder (default: figures)")
    parser.add_argument("--overwrite", action="store_true", help="replace this figure's files if they exist")
    args = parser.parse_args(argv)

    from hopperhet.analysis import load_results
    from hopperhet.figures import make_figures

    results = [load_results(p) for p in args.results]
    try:
        written = make_figures(results, args.outdir, only=[name], overwrite=args.overwrite)
    except FileExistsError as exc:
        print(f"error: {exc}; pass --overwrite to replace", file=sys.stderr)
        return 2
    for path in written[name]:
        print(path)
    return 0
