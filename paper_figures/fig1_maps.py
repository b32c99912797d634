"""Figure 1: maps of the relaxation time tau_R^i(r) for r = 0.1, r_c, 1.0 at the slowest v_f (paper
0.45), binary (white: tau_R^i > mean) and a continuous-colour variant (fig1_colour). Uses the first
run given at that v_f (maps of seeds cannot be averaged).

Usage: python paper_figures/fig1_maps.py RESULTS.h5 [RESULTS2.h5 ...] -o OUTDIR [--overwrite]
Writes fig1.png, fig1.pdf, fig1.data.npz and fig1.caption.txt (library: hopperhet.figures.FIGURES["fig1"]).
"""
from _figure_script import main

if __name__ == "__main__":
    raise SystemExit(main("fig1", __doc__))
