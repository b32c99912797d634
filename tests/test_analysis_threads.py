"""Results do not depend on the thread count or on an existing f32 Taichi runtime (bitwise),
checked in fresh processes."""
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
                   AnalysisSettings(stride=5, r_grid=(0.05, 0.6, 0.05), chunk_items=50),
                   threads=None if sys.argv[1] == "f32" else int(sys.argv[1]))
h = hashlib.sha256()
for name in ("v_f", "tau_mean", "m2", "xi", "xi_err", "hist_density", "map_tau_cg", "tau_c_values", "msd_lag_time"):
    h.update(np.ascontiguousarray(getattr(res, name)).tobytes())
for g in sorted(res.msd):
    h.update(res.msd[g].tobytes()); h.update(res.msd_count[g].tobytes())
h.update(np.array([res.r_c, res.xi_star, res.r_c_err, res.xi_star_err]).tobytes())
print("HASH", h.hexdigest())
"""


def digest(threads):
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(threads)], capture_output=True, text=True, check=True)
    return [line for line in out.stdout.splitlines() if line.startswith("HASH")][-1]


def test_one_and_two_threads_agree_bitwise():
    assert digest(1) == digest(2)


def test_an_existing_f32_taichi_runtime_changes_nothing():
    assert digest("f32") == digest(2)
