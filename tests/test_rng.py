import numpy as np
import taichi as ti

from hopperhet import rng


def test_numpy_and_taichi_generators_agree_bitwise(taichi_runtime):
    counters = np.arange(1000, dtype=np.uint64) * np.uint64(7919) + np.uint64(2**40)

    @ti.kernel
    def draw(seed: ti.u64, stream: ti.u64, c: ti.types.ndarray(dtype=ti.u64, ndim=1),
             out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        for i in range(c.shape[0]):
            out[i] = rng.ti_uniform(seed, stream, c[i])

    out = np.zeros(len(counters))
    draw(12345, rng.STREAM_INSERT, counters, out)
    assert np.array_equal(out, rng.uniform(12345, rng.STREAM_INSERT, counters))


def test_uniform_statistics():
    u = rng.uniform(3, 1, np.arange(200_000))
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 0.005
    assert not np.array_equal(u[:100], rng.uniform(4, 1, np.arange(100)))
