"""Figure 3: P(tau_R(r, l) - tau_bar) at the middle v_f (paper 1.13); (a) r = r_c, l = 1, 2, 5, 10; (b)
l = 1, r = 0.1, 0.4, 0.7, 1.0. Runs at that v_f are averaged (bands: standard error).

Usage: python paper_figures/fig3_distributions.py RESULTS.h5 [RESULTS2.h5 ...] -o OUTDIR [--overwrite]
Writes fig3.png, fig3.pdf, fig3.data.npz and fig3.caption.txt (library: hopperhet.figures.FIGURES["fig3"]).
"""
from _figure_script import main

if __name__ == "__main__":
    raise SystemExit(main("fig3", __doc__))
