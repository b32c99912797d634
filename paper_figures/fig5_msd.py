"""Figure 5: the MSD; (a) fastest and slowest v_f with power-law fits; (b), (c) all, fast and slow
disks at the middle and slowest v_f with P(tau_R^c) insets and the r_c^2 line.

Usage: python paper_figures/fig5_msd.py RESULTS.h5 [RESULTS2.h5 ...] -o OUTDIR [--overwrite]
Writes fig5.png, fig5.pdf, fig5.data.npz and fig5.caption.txt (library: hopperhet.figures.FIGURES["fig5"]).
"""
from _figure_script import main

if __name__ == "__main__":
    raise SystemExit(main("fig5", __doc__))
