"""Analysis of hopper-flow records: relaxation times, coarse graining, xi(r), r_c, xi*, MSD.

Implements MODEL.md "Analysis" (Ferguson & Chakraborty; Hurley & Harrowell 1995).  Lengths
in d_s, times in sqrt(d_s/g), f64 throughout.  Importing this package does not import
Taichi; the kernels start it (CPU, f64) on first use, see :mod:`._taichi`.

Public entry points:

* :class:`Trajectory`, :func:`load_trajectory` -- the input record and the H5MD loader.
* :class:`AnalysisSettings` -- every parameter, validated (:class:`SettingsError`).
* :func:`run_analysis` (a Trajectory in, an :class:`AnalysisResult` out; progress through a
  callback), :func:`analyze_file` (load + checksum + run).
* :func:`save_results`, :func:`load_results`, :func:`summary_json`, :func:`write_summary`.
* :func:`combine_runs` -- r_c and xi* over independent runs.
* :func:`region_from_flow` -- the analysis-region heuristic.

Readings of MODEL.md made here (each documented in its module):

1. Region A: ``--region`` / ``settings.region``, else (``region_source = "checked"``) the
   file's ``/parameters/analysis_region`` if it passes the region checks, else the flow
   heuristic's (:func:`region_from_flow`: walls from the extreme disk x, 2 d margins; the
   longest run of full-width, dense 2 d rows uniform in v_y (10%), granular temperature (25%)
   and area fraction (3%), 5 d from the free surface and the funnel, edge columns shed while
   v_y varies across the flow).  Every region is checked and the checks are in the results.
2. Disk velocities: recorded ones, else centred finite differences (one-sided next to a
   re-insertion, an absence or the record's ends).  v_f(t): mean over disks present in A.
3. A disk is followed from t0 while present, not re-inserted, v_f known, and inside the
   follow region: A itself (``follow = "paper"``) or, by default (``"extended"``), A grown up
   and down the channel over the rows whose v_y stays within 10% of A's (at most 10 d); the
   record end also ends a segment.  Time origins t0 = 0, stride, 2 stride, ... < F - 1.
4. tau_R: first time |R| >= r with |R| interpolated linearly in time between snapshots; an
   r not reached within the followed segment is censored (NaN).  The censored fraction per
   r is the share of (t0, disk in A at t0) samples that never reach r.
5. Coarse graining: the l x l box around the centre (centre included), by default slid
   inside A (``box = "shift"``; ``"clip"``: max(|dx|, |dy|) <= l/2, clipped), over
   uncensored disks in A at t0; l = 1 is the centre's own value by definition.  m2 sums run
   over centres uncensored at r, pooled over all t0.  The permutation null's m2 is summed
   exactly beside it (:mod:`.null`).
6. xi: trapezoid rule on the l grid, which runs from 1 to L (L appended when the step
   misses it).  r_c: the peak of xi - xi_null over the r with c(r) <= c_max, parabola-refined
   (:mod:`.significance`), valid only when inside them and above twice its error; the
   paper's raw argmax of xi is kept as r_c_raw.  tau_R^c comes from one more first-passage
   pass exactly at r_c.
7. Error bars: jackknife over ``n_blocks`` (5) contiguous blocks of t0.
8. Histograms of tau_R(r, l) - tau_bar share 100 bins spanning the l = 1 range (which covers
   every l), normalised as densities.
9. MSD: flow-subtracted, only while followed, on a quasi-logarithmic lag grid; mean over
   disks per t0, then over t0; sample counts kept.  Groups by tau_R^c: slow 0.8..1.2
   t_cross (*assumed* band), fast t_cross/3..t_cross/2, Hurley-Harrowell slowest 40% and
   the rest (disks censored at r_c belong to "all" only).  t_cross = L_y / mean |v_f|.
   Power-law fits: (first lag, 10 first lags) and (0.1, 0.5) t_cross by default.
10. Maps: the middle t0, disks in A at it, l = 1, 2, 5, 10.
"""
from .pipeline import AnalysisError, analyze_file, run_analysis
from .region import region_from_flow
from .results import AnalysisResult, load_results, save_results, summary_json, write_summary
from .settings import AnalysisSettings, SettingsError, parse_grid, parse_region
from .trajectory import Trajectory, TrajectoryError, file_sha256, load_trajectory
from .uncertainty import RunCombination, combine_runs

__all__ = [
    "AnalysisError", "AnalysisResult", "AnalysisSettings", "RunCombination", "SettingsError", "Trajectory",
    "TrajectoryError", "analyze_file", "combine_runs", "file_sha256", "load_results", "load_trajectory",
    "parse_grid", "parse_region", "region_from_flow", "run_analysis", "save_results", "summary_json",
    "write_summary",
]
