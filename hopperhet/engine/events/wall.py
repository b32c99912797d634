"""Wall collisions: a disk touching a straight wall (a line, or a half-line from a point).

predict: for each wall within the distance the disk can travel before its best event so far,
the first time the disk's edge reaches it on its parabola
(:func:`~hopperhet.engine.prediction.wall_contact_time`).
apply: the disk advanced to the contact, its velocity from
:func:`~hopperhet.engine.collision.wall_velocity` (the wall's normal restitution and friction,
a resting-contact guard v_min_wall).

Invariant: a present disk's centre stays at least its radius inside every wall (up to
round-off, which the synchronisation scan reports as the deepest overlap).
"""
from types import SimpleNamespace

import taichi as ti

from hopperhet.engine import events as ev
from hopperhet.engine.collision import wall_velocity
from hopperhet.engine.prediction import wall_contact_time

KIND = ev.WALL
DISPATCH_RANK = 1  # where the event loop asks for it (kernels.dispatch: the most frequent first)


def build_reflection(e, core):
    """``reflect(i, nrm, kind)``: disk i, already at the contact, reflected off a fixed surface of
    unit normal ``nrm`` (:func:`~hopperhet.engine.collision.wall_velocity`), with the energy it
    loses, its collision counters and the count of event ``kind``.  Walls and corners share it."""
    INEL = e.features.inelastic
    vel, par = e.vel, e.par
    ncoll, coll_since, counts, dissipated = e.ncoll, e.coll_since, e.counts, e.dissipated
    kinetic = core.kinetic

    @ti.func
    def reflect(i, nrm, kind: ti.template()):
        e0 = kinetic(i)
        vel[i] = wall_velocity(vel[i], nrm, par.mu_wall[None], par.wall_restitution[None], par.v_cut[None],
                               par.v_min_wall[None], INEL)
        if ti.static(INEL):
            dissipated[None] += e0 - kinetic(i)
        ncoll[i] += 1
        coll_since[i] += 1
        counts[kind] += 1

    return reflect


def build(e, core) -> SimpleNamespace:
    NW = e.features.n_walls
    pos, radius = e.pos, e.radius
    wall_p, wall_n, wall_u, wall_b = e.wall_p, e.wall_n, e.wall_u, e.wall_b
    max_overlap = e.max_overlap
    advance, reflect = core.advance, build_reflection(e, core)
    vec2 = ti.types.vector(2, ti.f64)

    @ti.func
    def predict(q, cand):
        """``cand`` improved by the first contact with a wall no farther than ``q.reach``."""
        r, v, R, G, reach = q.r, q.v, q.R, q.G, q.reach
        for w in ti.static(range(NW)):
            n_w = wall_n[w]
            if n_w.dot(r - wall_p[w]) - R <= reach:
                tw = wall_contact_time(r, v, R, wall_p[w], n_w, wall_u[w], wall_b[w], G)
                if tw < cand.time:
                    cand.time = tw
                    cand.kind = ev.WALL
                    cand.partner = w
        return cand

    @ti.func
    def apply(i, p, t):
        """Disk i hits wall p at t; no partner to predict again (-1)."""
        advance(i, t)
        nrm = vec2(0.0, 0.0)
        for w in ti.static(range(NW)):
            if p == w:
                nrm = wall_n[w]
                max_overlap[None] = ti.max(max_overlap[None], radius[i] - nrm.dot(pos[i] - wall_p[w]))
        reflect(i, nrm, ev.WALL)
        return -1

    return SimpleNamespace(predict=predict, apply=apply)
