"""Property tests of the collision rules (hopperhet.engine.collision) on random inputs."""
import math

import numpy as np
import pytest
import taichi as ti
from hypothesis import given, settings
from hypothesis import strategies as st

from hopperhet.engine.collision import pair_velocities, wall_velocity

finite = st.floats(-50, 50, allow_nan=False)
speed = st.floats(-1e3, 1e3, allow_nan=False)
V_MIN_PAIR = 1e-6  # the pair guard's default (collisions.v_min_pair)


@pytest.fixture(scope="module")
def kernels(taichi_runtime):
    @ti.kernel
    def pair(v: ti.types.ndarray(dtype=ti.f64, ndim=1), out: ti.types.ndarray(dtype=ti.f64, ndim=1), inel: ti.template()):
        n = ti.math.vec2(v[4], v[5])
        r = pair_velocities(ti.math.vec2(v[0], v[1]), ti.math.vec2(v[2], v[3]), v[6], v[7], n, v[8], v[9], v[10], inel)
        for k in ti.static(range(4)):
            out[k] = r[k]

    @ti.kernel
    def wall(v: ti.types.ndarray(dtype=ti.f64, ndim=1), out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        r = wall_velocity(ti.math.vec2(v[0], v[1]), ti.math.vec2(v[2], v[3]), v[4], v[5], v[6], v[7], True)
        out[0] = r[0]
        out[1] = r[1]

    return pair, wall


def _pair(kernels, vi, vj, mi, mj, angle, mu, v_cut):
    n = (math.cos(angle), math.sin(angle))
    out = np.zeros(4)
    kernels[0](np.array([*vi, *vj, *n, mi, mj, mu, v_cut, V_MIN_PAIR]), out, True)
    return np.array(n), out[:2], out[2:]


@settings(max_examples=200, deadline=None)
@given(vi=st.tuples(speed, speed), vj=st.tuples(speed, speed), mi=st.floats(0.1, 10), mj=st.floats(0.1, 10),
       angle=st.floats(0, 2 * math.pi), mu=st.floats(0, 1), v_cut=st.floats(0, 10))
def test_pair_rule(kernels, vi, vj, mi, mj, angle, mu, v_cut):
    vi, vj = np.array(vi), np.array(vj)
    n = np.array([math.cos(angle), math.sin(angle)])
    if (vi - vj) @ n > 0:  # only approaching pairs collide: mirror the relative normal velocity
        vi = vi - 2.0 * ((vi - vj) @ n) * n
    n, a, b = _pair(kernels, vi, vj, mi, mj, angle, mu, v_cut)
    scale = max(1.0, np.abs(vi).max(), np.abs(vj).max()) * max(mi, mj)
    # momentum conserved to round-off
    assert np.allclose(mi * a + mj * b, mi * vi + mj * vj, rtol=0, atol=1e-12 * scale * 4)
    # tangential components unchanged
    t = np.array([-n[1], n[0]])
    assert math.isclose(a @ t, vi @ t, abs_tol=1e-12 * scale) and math.isclose(b @ t, vj @ t, abs_tol=1e-12 * scale)
    u = -(vi - vj) @ n  # approach speed
    e = mu if u >= v_cut else 1.0
    # relative normal velocity reversed and scaled by e; the pair guard lifts it to v_min_pair
    sep = max(e * u, V_MIN_PAIR)
    assert math.isclose((a - b) @ n, sep, rel_tol=1e-9, abs_tol=1e-11 * scale)
    # kinetic energy change: m_i m_j / (2M) (u^2 - sep^2), i.e. (1 - e^2) u^2 when the guard is idle
    loss = 0.5 * mi * (vi @ vi) + 0.5 * mj * (vj @ vj) - 0.5 * mi * (a @ a) - 0.5 * mj * (b @ b)
    exact = 0.5 * mi * mj / (mi + mj) * (u * u - sep * sep)
    assert math.isclose(loss, exact, rel_tol=1e-7, abs_tol=1e-9 * scale * scale)


@settings(max_examples=200, deadline=None)
@given(v=st.tuples(speed, speed), angle=st.floats(0, 2 * math.pi), mu_wall=st.floats(0, 1), e_n=st.floats(0, 1),
       v_cut=st.floats(0, 5))
def test_wall_rule(kernels, v, angle, mu_wall, e_n, v_cut):
    n = np.array([math.cos(angle), math.sin(angle)])
    v = np.array(v)
    vn = v @ n
    if vn >= 0:  # only approaching disks collide
        v = v - 2 * vn * n
        vn = -vn
    out = np.zeros(2)
    v_min = 1e-6
    kernels[1](np.array([*v, *n, mu_wall, e_n, v_cut, v_min]), out)
    t = np.array([-n[1], n[0]])
    scale = max(1.0, np.abs(v).max())
    if -vn < v_cut:  # elastic: normal reversed, tangential kept
        expect_n, expect_t = max(-vn, v_min), v @ t
    else:
        expect_n, expect_t = max(-e_n * vn, v_min), mu_wall * (v @ t)
    assert math.isclose(out @ n, expect_n, rel_tol=1e-12, abs_tol=1e-12 * scale)
    assert math.isclose(out @ t, expect_t, rel_tol=1e-12, abs_tol=1e-12 * scale)
