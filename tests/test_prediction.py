"""Property tests of event prediction: the predicted time is a contact, and no earlier one exists.

Each case is checked against fine sampling of the exact trajectories.
"""
import math

import numpy as np
import pytest
import taichi as ti
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hopperhet.engine.prediction import cell_exit_time, corner_contact_time, pair_contact_time, wall_contact_time

# No subnormals: ti.init sets flush-to-zero and denormals-are-zero on the calling thread, so
# numpy reads them as 0 in the assumptions below while the state keeps them (a relative speed
# of 1e-308 then squares to 0 and the pair time is the straight line's, wrong but beyond 1e307)
coord = st.floats(-3, 3, allow_nan=False, allow_subnormal=False)
vel = st.floats(-5, 5, allow_nan=False, allow_subnormal=False)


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

    @ti.kernel
    def cell_exit(a: ti.types.ndarray(dtype=ti.f64, ndim=1)) -> ti.math.vec2:
        return cell_exit_time(ti.math.vec2(a[0], a[1]), ti.math.vec2(a[2], a[3]), ti.math.vec2(a[4], a[5]),
                              ti.math.vec2(a[6], a[7]), a[8])

    return pair, wall, corner, cell_exit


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


def _differ(a, b):
    """Where a and b differ as floats, NaN matching NaN: bit for bit except the sign of a zero,
    which ti.max(-0.0, 0.0) leaves unspecified (Python's max keeps the first)."""
    a, b = np.atleast_1d(np.asarray(a, np.float64)), np.atleast_1d(np.asarray(b, np.float64))
    nan_a, nan_b = np.isnan(a), np.isnan(b)
    return (nan_a != nan_b) | (~nan_a & (a != b))


def _cell_exit_rule(r, v, lo, hi, G):
    """The cell-exit rule written with branches, in plain Python floats (IEEE binary64 here too)."""
    def root(A, B, C):
        if C <= 0.0 and B < 0.0:
            return 0.0
        if A == 0.0:
            return -C / B if B < 0.0 else math.inf
        disc = B * B - 4.0 * A * C
        if A > 0.0:
            return 2.0 * C / (math.sqrt(disc) - B) if B < 0.0 and disc >= 0.0 else math.inf
        if disc < 0.0:
            return -B / (2.0 * A)
        return 2.0 * C / (math.sqrt(disc) - B) if B < 0.0 else (B + math.sqrt(disc)) / (-2.0 * A)

    best, direction = math.inf, -1
    if v[0] < 0.0 and lo[0] > -math.inf:
        best, direction = max(r[0] - lo[0], 0.0) / -v[0], 0
    elif v[0] > 0.0 and hi[0] < math.inf:
        best, direction = max(hi[0] - r[0], 0.0) / v[0], 1
    if lo[1] > -math.inf:
        t = root(-0.5 * G, v[1], r[1] - lo[1])
        if t < best:
            best, direction = t, 2
    if hi[1] < math.inf:
        t = root(0.5 * G, -v[1], hi[1] - r[1])
        if t < best:
            best, direction = t, 3
    return best, direction


@settings(max_examples=400, deadline=None)
@given(r=st.tuples(st.floats(-0.1, 1.1), st.floats(-0.1, 1.1)),
       v=st.tuples(st.sampled_from([0.0, -0.0, 1e-9, -1e-9]) | vel, st.sampled_from([0.0, -0.0, 1e-9, -1e-9]) | vel),
       open_sides=st.tuples(st.booleans(), st.booleans(), st.booleans(), st.booleans()),
       G=st.sampled_from([0.0, 1.0, 3.0]))
def test_cell_exit_time_follows_the_rule_bit_for_bit(k, r, v, open_sides, G):
    """The cell exit (selects for x) gives the branchy rule's time, and its side wherever the
    time is finite; sides at +-inf (the grid's edge) are never crossed."""
    lo = [-math.inf if open_sides[0] else 0.0, -math.inf if open_sides[2] else 0.0]
    hi = [math.inf if open_sides[1] else 1.0, math.inf if open_sides[3] else 1.0]
    tau, direction = k[3](np.array([*r, *v, *lo, *hi, G]))
    want, want_dir = _cell_exit_rule(r, v, lo, hi, G)
    assert not _differ(tau, want).any(), (tau, want)
    if math.isfinite(want):
        assert int(direction) == want_dir
