"""Counter-based random numbers keyed by (seed, stream, counter).

A draw is a pure function of its key, so a run is bitwise reproducible whatever the thread
count and wherever it is resumed: the event loop keeps one counter per stream and the
checkpoint stores the counters.  The hash is SplitMix64's finaliser applied three times
(Steele, Lea & Flood, OOPSLA 2014), giving 53-bit uniforms in [0, 1).

The same function exists twice, for NumPy (:func:`uniform`) and for Taichi kernels
(:func:`ti_uniform`); ``tests/test_rng.py`` checks that they agree bit for bit.
"""
from __future__ import annotations

import numpy as np
import taichi as ti

#: Streams: one per purpose, so adding draws for one purpose never shifts another.
STREAM_VELOCITY = 1
STREAM_SPECIES = 2
STREAM_JITTER = 3
STREAM_REFLECT = 4
STREAM_INSERT = 5
#: 6 is the simulation's insertion line (hopperhet.simulation.STREAM_INSERT_LINE)
STREAM_NULL = 7  #: the analysis' permutation null (hopperhet.analysis.null)
N_STREAMS = 8

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)


def _mix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def hash64(seed: int, stream: int, counter) -> np.ndarray:
    """64-bit hash of (seed, stream, counter); ``counter`` may be an array. Returns uint64."""
    with np.errstate(over="ignore"):
        c = np.asarray(counter, dtype=np.uint64)
        h = _mix(np.uint64(seed) + _GOLDEN)
        h = _mix(h ^ (np.uint64(stream) * _GOLDEN))
        return _mix(h ^ c)


def uniform(seed: int, stream: int, counter) -> np.ndarray:
    """Uniform f64 in [0, 1) from the top 53 bits of :func:`hash64`."""
    return (hash64(seed, stream, counter) >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def normal(seed: int, stream: int, counter) -> np.ndarray:
    """Standard normal deviates by Box-Muller from counters 2k and 2k+1 (one per k)."""
    k = np.asarray(counter, dtype=np.uint64)
    u1 = uniform(seed, stream, 2 * k)
    u2 = uniform(seed, stream, 2 * k + np.uint64(1))
    return np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)


@ti.func
def _ti_mix(z):
    z = (z ^ (z >> ti.u64(30))) * ti.u64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> ti.u64(27))) * ti.u64(0x94D049BB133111EB)
    return z ^ (z >> ti.u64(31))


@ti.func
def ti_uniform(seed, stream, counter):
    """Taichi twin of :func:`uniform` (bitwise identical)."""
    h = _ti_mix(seed + ti.u64(0x9E3779B97F4A7C15))
    h = _ti_mix(h ^ (stream * ti.u64(0x9E3779B97F4A7C15)))
    h = _ti_mix(h ^ counter)
    return ti.cast(h >> ti.u64(11), ti.f64) * (1.0 / 9007199254740992.0)
