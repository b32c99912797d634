"""Collision rules of MODEL.md, as pure ``ti.func`` of the velocities before contact.

Disk-disk (momentum conserving): with n the unit vector from j to i and approach speed
u = -(v_i - v_j).n > 0, e = mu if u >= v_cut else 1, and M = m_i + m_j,

    v_i' = v_i + (1 + e) m_j / M u n,   v_j' = v_j - (1 + e) m_i / M u n,

so the kinetic energy falls by m_i m_j / (2M) (1 - e^2) u^2 and tangential parts are kept.
Pair guard (*assumed*): if the pair would separate slower than v_min_pair (default 1e-6),
the normal impulse is raised, momentum conserving, until it separates at v_min_pair.  Without
it a pair at contact approaching at less than an ulp of its velocities keeps its velocities
(u n rounds away) and collides again at zero time forever.  Only collisions with u below
v_min_pair are touched, three orders of magnitude below v_cut.

Disk-wall (and disk-corner, with n from the corner to the centre): with u = -v.n > 0, if
u < v_cut the collision is elastic (v' = v + 2u n); otherwise the tangential part is scaled
by mu_wall and the normal part reversed and scaled by e_n.

Resting contact (*assumed*, not in the paper): a disk that leaves a wall slower than
v_min (default 1e-6, far below v_cut) leaves at v_min.  Without it a disk at rest on a
wall under gravity turns into an endless series of zero-time collisions (the disk cannot
rise clear of its round-off overlap); the energy this adds, m v_min^2 / 2 per such
collision, is recorded by the engine as negative dissipation.
"""
import taichi as ti

vec2 = ti.types.vector(2, ti.f64)


@ti.func
def pair_velocities(vi, vj, mi, mj, n, mu, v_cut, v_min, inelastic: ti.template()):
    """Velocities (v_i', v_j') packed as a 4-vector; ``inelastic`` is a compile-time flag."""
    u = -(vi - vj).dot(n)
    e = 1.0
    if ti.static(inelastic):
        if u >= v_cut:
            e = mu
    k = (1.0 + e) * u / (mi + mj)
    a = vi + (k * mj) * n
    b = vj - (k * mi) * n
    s = (a - b).dot(n)  # separation speed after the collision
    if s < v_min:
        kk = (v_min - s) / (mi + mj)
        a += (kk * mj) * n
        b -= (kk * mi) * n
    return ti.math.vec4(a[0], a[1], b[0], b[1])


@ti.func
def wall_velocity(v, n, mu_wall, e_n, v_cut, v_min, inelastic: ti.template()):
    """Velocity after hitting a wall (or corner) of inward unit normal n."""
    vn = v.dot(n)
    out = v - (2.0 * vn) * n
    if ti.static(inelastic):
        if -vn >= v_cut:
            vt = v - vn * n
            out = mu_wall * vt - (e_n * vn) * n
    vn_out = out.dot(n)
    if vn_out < v_min:
        out += (v_min - vn_out) * n
    return out
