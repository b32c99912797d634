"""Property tests of event prediction: the predicted time is a contact, and no earlier one exists.

Each case is checked against fine sampling of the exact trajectories.
"""
import math

import numpy as np
import pytest
import taichi as ti
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hopperhet.engine.prediction import corner_contact_time, pair_contact_time, wall_contact_time

coord = st.floats(-3, 3, allow_nan=False)
vel = st.floats(-5, 5, allow_nan=False)


@pytest.fixture(scope="module")
def k(taichi_runtime):
    @ti.kernel
    def pair(a: ti.types.ndarray(dtype=ti.f64, ndim=1)) -> ti.f64:
        return pair_contact_time(ti.math.vec2(a[0], a[1]), ti.math.vec2(a[2], a[3]), a[4])

    @ti.kernel
    def wall(a: ti.types.ndarray(dtype=ti.f64, ndim=1)) -> ti.f64:
        return wall_contact_time(ti.math.vec2(a[0], a[1]), ti.math.vec2(a[2], a[3]), a[4], ti.math.vec2(a[5], a[6]),
                                 ti.math.vec2(a[7], a[8]), ti.math.vec2(a[9], a[10]), ti.cast(a[11], ti.i32), a[12])

    @ti.kernel
    def corner(a: ti.types.ndarray(dtype=ti.f64, ndim=1)) -> ti.f64:
        return corner_contact_time(ti.math.vec2(a[0], a[1]), ti.math.vec2(a[2], a[3]), a[4], ti.math.vec2(a[5], a[6]),
                                   a[7], a[8])

    return pair, wall, corner


def _first_sampled(gap, t_end, n=20001):
    """Earliest sampled time in [0, t_end] with gap < 0 (None if none)."""
    ts = np.linspace(0.0, t_end, n)
    g = gap(ts)
    bad = np.flatnonzero(g < 0)
    return ts[bad[0]] if len(bad) else None


@settings(max_examples=300, deadline=None)
@given(dr=st.tuples(coord, coord), dv=st.tuples(vel, vel), sigma=st.floats(0.5, 1.5))
def test_pair_time(k, dr, dv, sigma):
    dr, dv = np.array(dr), np.array(dv)
    assume(np.hypot(*dr) > sigma * (1 + 1e-6))
    assume(np.hypot(*dv) == 0 or np.hypot(*dv) > 1e-6)  # tau ~ 1e180 says nothing
    tau = k[0](np.array([*dr, *dv, sigma]))
    dist = lambda t: np.hypot(dr[0] + dv[0] * t, dr[1] + dv[1] * t) - sigma  # noqa: E731
    horizon = tau if math.isfinite(tau) else 10.0
    early = _first_sampled(dist, horizon * (1 - 1e-9))
    assert early is None, f"earlier contact at {early} < {tau}"
    if math.isfinite(tau):
        assert tau >= 0 and abs(dist(tau)) < 1e-9
        assert (dr + dv * tau) @ dv <= 1e-12  # approaching (or grazing) at contact


@settings(max_examples=300, deadline=None)
@given(r=st.tuples(coord, coord), v=st.tuples(vel, vel), radius=st.floats(0.3, 0.7), angle=st.floats(0, 2 * math.pi),
       G=st.sampled_from([0.0, 1.0, 3.0]))
def test_wall_time_any_angle_under_gravity(k, r, v, radius, angle, G):
    n = np.array([math.cos(angle), math.sin(angle)])
    p0 = np.array([0.0, 0.0]) - 4.0 * n  # wall 4 units "behind" the origin
    r, v = np.array(r), np.array(v)
    assume(n @ (r - p0) > radius * (1 + 1e-6))
    assume(np.hypot(*v) == 0 or np.hypot(*v) > 1e-6)
    tau = k[1](np.array([*r, *v, radius, *p0, *n, 0.0, 0.0, 0.0, G]))
    assume(not (math.isfinite(tau) and tau > 1e4))  # a near-horizontal pull: sampling overflows

    def gap(t):
        x = r[0] + v[0] * t
        y = r[1] + v[1] * t - 0.5 * G * t * t
        return (x - p0[0]) * n[0] + (y - p0[1]) * n[1] - radius

    horizon = tau if math.isfinite(tau) else 20.0
    assert _first_sampled(gap, horizon * (1 - 1e-9)) is None
    if math.isfinite(tau):
        assert tau >= 0 and abs(gap(tau)) < 1e-9 * max(1.0, tau * tau)
    else:  # no contact predicted: none within a long horizon either
        assert _first_sampled(gap, 200.0, 200001) is None


@settings(max_examples=200, deadline=None)
@given(r=st.tuples(coord, coord), v=st.tuples(vel, vel), radius=st.floats(0.3, 0.7), G=st.sampled_from([0.0, 1.0]),
       tmax=st.floats(0.5, 5.0))
def test_corner_time_under_gravity(k, r, v, radius, G, tmax):
    r, v = np.array(r), np.array(v)
    c = np.array([0.2, -0.1])
    assume(np.hypot(*(r - c)) > radius * (1 + 1e-6))
    assume(np.hypot(*v) == 0 or np.hypot(*v) > 1e-6)
    tau = k[2](np.array([*r, *v, radius, *c, G, tmax]))

    def gap(t):
        x = r[0] + v[0] * t - c[0]
        y = r[1] + v[1] * t - 0.5 * G * t * t - c[1]
        return np.hypot(x, y) - radius

    horizon = tau if math.isfinite(tau) else tmax
    early = _first_sampled(gap, horizon * (1 - 1e-9))
    assert early is None, f"earlier contact at {early} < {tau}"
    if math.isfinite(tau):
        assert 0 <= tau <= (tmax if G else math.inf) and abs(gap(tau)) < 1e-9
