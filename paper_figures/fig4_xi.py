"""Figure 4: xi(r) for every v_f with error bars (standard error over seeds, or the jackknife error of
a single run); inset r_c against v_f.

Usage: python paper_figures/fig4_xi.py RESULTS.h5 [RESULTS2.h5 ...] -o OUTDIR [--overwrite]
Writes fig4.png, fig4.pdf, fig4.data.npz and fig4.caption.txt (library: hopperhet.figures.FIGURES["fig4"]).
"""
from _figure_script import main

if __name__ == "__main__":
    raise SystemExit(main("fig4", __doc__))
