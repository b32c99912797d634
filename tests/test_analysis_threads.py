"""Results do not depend on the thread count, on ``chunk_items`` or on an existing f32 Taichi
runtime (bitwise), checked in fresh processes.

Taichi's CPU range-for hands out iterations in blocks of hundreds, so a loop of a few hundred
iterations runs on one thread whatever the thread count: the record is large enough (about
3400 centres in one chunk at the default ``chunk_items``) that the coarse-graining kernels do
run on both threads."""
import subprocess
import sys

SCRIPT = r"""
import hashlib, numpy as np, sys
if sys.argv[1] == "f32":  # someone else initialised Taichi with f32 defaults: kernels stay f64
    import taichi as ti
    ti.init(arch=ti.cpu, default_fp=ti.f32, fast_math=False, log_level="warn")
from hopperhet.analysis import AnalysisSettings, run_analysis
from hopperhet.analysis.synthetic import planted_domains
res = run_analysis(planted_domains(side=12, domain=4, n_frames=120, seed=11),
                   AnalysisSettings(stride=5, r_grid=(0.05, 0.6, 0.05), chunk_items=int(sys.argv[2])),
                   threads=None if sys.argv[1] == "f32" else int(sys.argv[1]))
h = hashlib.sha256()
for name in ("v_f", "tau_mean", "m2", "xi", "xi_err", "hist_density", "map_tau_cg", "tau_c_values", "msd_lag_time",
             "m2_null", "xi_null", "xi_null_samples", "xi_excess", "xi_excess_err"):
    h.update(np.ascontiguousarray(getattr(res, name)).tobytes())
for g in sorted(res.msd):
    h.update(res.msd[g].tobytes()); h.update(res.msd_count[g].tobytes())
h.update(np.array([res.r_c, res.xi_star, res.r_c_err, res.xi_star_err]).tobytes())
print("HASH", h.hexdigest())
"""


def digest(threads, chunk_items=4096):
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(threads), str(chunk_items)], capture_output=True, text=True,
                         check=True)
    return [line for line in out.stdout.splitlines() if line.startswith("HASH")][-1]


def test_one_and_two_threads_agree_bitwise():
    assert digest(1) == digest(2)


def test_chunk_items_changes_nothing():
    assert digest(2, 50) == digest(2)


def test_an_existing_f32_taichi_runtime_changes_nothing():
    assert digest("f32") == digest(2)
