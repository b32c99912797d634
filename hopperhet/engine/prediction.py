"""Event prediction: the time until each kind of event, as pure ``ti.func`` of one state.

All return tau >= 0 relative to the state's time (``inf`` if the event never happens).
Gravity points along -y with magnitude ``G``; with ``G = 0`` every gap is a quadratic.
The relative motion of two disks is linear (gravity cancels), so pair times need no ``G``.
"""
import taichi as ti

from hopperhet.engine.roots import INF, quadratic_first_root, quartic_first_root

vec2 = ti.types.vector(2, ti.f64)


@ti.func
def pair_contact_time(dr, dv, sigma):
    """Time until |dr + dv tau| = sigma while approaching (dr = r_i - r_j, dv = v_i - v_j)."""
    return quadratic_first_root(dv.dot(dv), 2.0 * dr.dot(dv), dr.dot(dr) - sigma * sigma)


@ti.func
def wall_contact_time(r, v, radius, p0, n, u, bounded, G):
    """Time until the disk touches the wall line n.(x - p0) = 0 from its inner side.

    Gap h = n.(r - p0) - radius + (n.v) tau - (G n_y / 2) tau^2.  For a bounded wall (a ray
    from p0 along u) a contact beyond p0 does not count.
    """
    tau = quadratic_first_root(-0.5 * G * n[1], n.dot(v), n.dot(r - p0) - radius)
    if bounded != 0 and tau < INF:
        rc = r + v * tau
        rc[1] -= 0.5 * G * tau * tau
        if (rc - p0).dot(u) < 0.0:
            tau = INF
    return tau


@ti.func
def corner_contact_time(r, v, radius, c, G, tmax):
    """Time until the disk touches the fixed point c (a zero-radius convex corner).

    Free flight: gap |d0 + v tau|^2 - R^2 (quadratic); under gravity
    |d0 + v tau + g tau^2/2|^2 - R^2 (quartic), searched on [0, tmax] only.
    """
    d0 = r - c
    tau = INF
    if G == 0.0:
        tau = quadratic_first_root(v.dot(v), 2.0 * d0.dot(v), d0.dot(d0) - radius * radius)
    else:
        reach = v.norm() * tmax + 0.5 * G * tmax * tmax
        if d0.norm() - radius <= reach:
            tau = quartic_first_root(0.25 * G * G, -G * v[1], v.dot(v) - G * d0[1], 2.0 * d0.dot(v),
                                     d0.dot(d0) - radius * radius, tmax)
    return tau


@ti.func
def cell_exit_time(r, v, lo, hi, G):
    """(tau, direction) of the centre's exit from the cell [lo, hi] (bounds may be +-inf).

    Directions: 0 through x = lo, 1 through x = hi, 2 through y = lo, 3 through y = hi.
    """
    # x: straight line, only the side it moves towards (same result as the quadratic rule),
    # picked with selects: the sign of v_x is a coin toss to a branch predictor.  An infinite
    # bound gives an infinite gap, so an inf time that loses.  y: the quadratic rule (selects
    # there, four divisions instead of one, measured no faster).
    left = v[0] < 0.0
    speed = ti.select(left, -v[0], v[0])
    gap = ti.select(left, ti.max(r[0] - lo[0], 0.0), ti.max(hi[0] - r[0], 0.0))
    best = ti.select(speed > 0.0, gap / speed, INF)
    direction = ti.select(left, 0, 1)
    if lo[1] > -INF:
        t = quadratic_first_root(-0.5 * G, v[1], r[1] - lo[1])
        if t < best:
            best = t
            direction = 2
    if hi[1] < INF:
        t = quadratic_first_root(0.5 * G, -v[1], hi[1] - r[1])
        if t < best:
            best = t
            direction = 3
    return ti.math.vec2(best, ti.cast(direction, ti.f64))


@ti.func
def line_crossing_time(y, vy, y_line, G):
    """Time until the centre crosses the horizontal line y = y_line downward."""
    return quadratic_first_root(-0.5 * G, vy, y - y_line)
