"""Scaling figure: <tau_R^c> v_f against v_f (the paper: roughly constant).

Usage: python paper_figures/scaling_tau_vf.py RESULTS.h5 [RESULTS2.h5 ...] -o OUTDIR [--overwrite]
Writes scaling.png, scaling.pdf, scaling.data.npz and scaling.caption.txt
(library: hopperhet.figures.FIGURES["scaling"]).
"""
from _figure_script import main

if __name__ == "__main__":
    raise SystemExit(main("scaling", __doc__))
