r"""First-contact roots.

Every event of one disk is the first time tau >= 0 at which a gap function h(tau) falls to
zero while decreasing: h is the distance (or squared distance) to the contact, positive
before it.  The same rule covers round-off: a disk already at or past contact (h(0) <= 0)
that is approaching (h'(0) < 0) collides at once; one that is receding does not, and if it
can never get clear again (h stays <= 0) it collides at the turning point h' = 0.

* :func:`quadratic_first_root` for h = A tau^2 + B tau + C (pairs, walls, cells, outlet),
  using the cancellation-free forms tau = 2C / (sqrt(B^2 - 4AC) - B) (B < 0) and
  tau = (B + sqrt(B^2 - 4AC)) / (-2A) (B >= 0, A < 0).
* :func:`quartic_first_root` for a disk against a fixed point under gravity, where
  h = |d0 + v tau + g tau^2 / 2|^2 - R^2 is a quartic: h is split into monotone pieces at the
  roots of h' (found by bisection inside the monotone pieces of h', whose breaks are the
  closed-form roots of h''), and the first decreasing piece that reaches zero is bisected.
"""
import taichi as ti

INF = float("inf")


@ti.func
def quadratic_first_root(A, B, C):
    """First tau >= 0 where A tau^2 + B tau + C reaches 0 while decreasing; inf if never."""
    tau = INF
    if C <= 0.0 and B < 0.0:
        tau = 0.0
    elif A == 0.0:
        if B < 0.0:
            tau = -C / B
    else:
        disc = B * B - 4.0 * A * C
        if A > 0.0:
            if B < 0.0 and disc >= 0.0:
                tau = 2.0 * C / (ti.sqrt(disc) - B)
        else:
            if disc < 0.0:
                tau = -B / (2.0 * A)  # stays in contact: collide where it turns back
            elif B < 0.0:
                tau = 2.0 * C / (ti.sqrt(disc) - B)
            else:
                tau = (B + ti.sqrt(disc)) / (-2.0 * A)
    return tau


@ti.func
def _h(c4, c3, c2, c1, c0, t):
    return (((c4 * t + c3) * t + c2) * t + c1) * t + c0


@ti.func
def _dh(c4, c3, c2, c1, t):
    return ((4.0 * c4 * t + 3.0 * c3) * t + 2.0 * c2) * t + c1


@ti.func
def _bisect_dh(c4, c3, c2, c1, a, b):
    """Root of h' in [a, b] where h' changes sign (h' monotone there)."""
    fa = _dh(c4, c3, c2, c1, a)
    for _ in range(120):
        m = 0.5 * (a + b)
        if m <= a or m >= b:
            break
        fm = _dh(c4, c3, c2, c1, m)
        if (fm < 0.0) == (fa < 0.0):
            a = m
            fa = fm
        else:
            b = m
    return 0.5 * (a + b)


@ti.func
def quartic_first_root(c4, c3, c2, c1, c0, tmax):
    """First tau in [0, tmax] where the quartic h reaches 0 while decreasing; inf if none.

    Coefficients of h(tau) = c4 tau^4 + c3 tau^3 + c2 tau^2 + c1 tau + c0; tmax finite.
    """
    # breaks of h' monotonicity: roots of h'' = 12 c4 t^2 + 6 c3 t + 2 c2 inside (0, tmax)
    qa = 12.0 * c4
    qb = 6.0 * c3
    qc = 2.0 * c2
    r1 = tmax
    r2 = tmax
    if qa != 0.0:
        disc = qb * qb - 4.0 * qa * qc
        if disc > 0.0:
            s = ti.sqrt(disc)
            q = -0.5 * (qb + (s if qb >= 0.0 else -s))
            x1 = q / qa
            x2 = qc / q if q != 0.0 else x1
            r1 = ti.min(x1, x2)
            r2 = ti.max(x1, x2)
    elif qb != 0.0:
        r1 = -qc / qb
    r1 = ti.min(ti.max(r1, 0.0), tmax)
    r2 = ti.min(ti.max(r2, 0.0), tmax)
    # breaks of h monotonicity: sign changes of h' on [0, r1], [r1, r2], [r2, tmax]
    b1 = tmax
    b2 = tmax
    b3 = tmax
    nb = 0
    for k in ti.static(range(3)):
        lo = 0.0 if k == 0 else (r1 if k == 1 else r2)
        hi = r1 if k == 0 else (r2 if k == 1 else tmax)
        if hi > lo:
            if (_dh(c4, c3, c2, c1, lo) < 0.0) != (_dh(c4, c3, c2, c1, hi) < 0.0):
                root = _bisect_dh(c4, c3, c2, c1, lo, hi)
                if nb == 0:
                    b1 = root
                elif nb == 1:
                    b2 = root
                else:
                    b3 = root
                nb += 1
    # walk the monotone pieces [0,b1], [b1,b2], [b2,b3], [b3,tmax]
    tau = INF
    for k in ti.static(range(4)):
        a = 0.0 if k == 0 else (b1 if k == 1 else (b2 if k == 2 else b3))
        b = b1 if k == 0 else (b2 if k == 1 else (b3 if k == 2 else tmax))
        if tau == INF and b > a:
            if _dh(c4, c3, c2, c1, 0.5 * (a + b)) < 0.0:
                ha = _h(c4, c3, c2, c1, c0, a)
                if ha <= 0.0:
                    tau = a
                elif _h(c4, c3, c2, c1, c0, b) <= 0.0:
                    lo = a
                    hi = b
                    for _ in range(120):
                        m = 0.5 * (lo + hi)
                        if m <= lo or m >= hi:
                            break
                        if _h(c4, c3, c2, c1, c0, m) > 0.0:
                            lo = m
                        else:
                            hi = m
                    tau = hi
    # the monotone piece at 0 decides immediate contact exactly (h'(0) = c1)
    if c0 <= 0.0 and c1 < 0.0:
        tau = 0.0
    return tau
