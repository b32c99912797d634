"""Figure 2: the maps of Fig. 1 coarse-grained, tau_R^i(r, l) for l = 1, 2, 5, 10 (columns) and r =
0.1, r_c, 1.0 (rows), at the slowest v_f.

Usage: python paper_figures/fig2_coarse_maps.py RESULTS.h5 [RESULTS2.h5 ...] -o OUTDIR [--overwrite]
Writes fig2.png, fig2.pdf, fig2.data.npz and fig2.caption.txt (library: hopperhet.figures.FIGURES["fig2"]).
"""
from _figure_script import main

if __name__ == "__main__":
    raise SystemExit(main("fig2", __doc__))
