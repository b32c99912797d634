"""Corner collisions: a disk touching a wall's end point (the hopper's opening edges).

predict: for each corner within reach (squared, with a margin), the first time the disk's edge
reaches the point (:func:`~hopperhet.engine.prediction.corner_contact_time`, searched up to
the earlier of the best time so far and the ``horizon`` parameter).
apply: the disk advanced to the contact and reflected off the point as off a wall whose normal
is the line from the corner to its centre.
"""
from types import SimpleNamespace

import taichi as ti

from hopperhet.engine import events as ev
from hopperhet.engine.events.wall import build_reflection
from hopperhet.engine.prediction import corner_contact_time

KIND = ev.CORNER
DISPATCH_RANK = 3  # where the event loop asks for it (kernels.dispatch: the most frequent first)


def build(e, core) -> SimpleNamespace:
    NC = e.features.n_corners
    pos, radius, par, corner_p, max_overlap = e.pos, e.radius, e.par, e.corner_p, e.max_overlap
    advance, reflect = core.advance, build_reflection(e, core)
    vec2 = ti.types.vector(2, ti.f64)

    @ti.func
    def predict(q, cand):
        """``cand`` improved by the first contact with a corner within ``q.reach_m`` of the centre."""
        r, v, R, G, reach_m = q.r, q.v, q.R, q.G, q.reach_m
        for k in ti.static(range(NC)):
            d0 = r - corner_p[k]
            if d0.dot(d0) <= reach_m * reach_m:
                tmax = ti.min(cand.time, par.horizon[None])
                tc = corner_contact_time(r, v, R, corner_p[k], G, tmax)
                if tc < cand.time:
                    cand.time = tc
                    cand.kind = ev.CORNER
                    cand.partner = k
        return cand

    @ti.func
    def apply(i, p, t):
        """Disk i hits corner p at t; no partner to predict again (-1)."""
        advance(i, t)
        d = vec2(0.0, 0.0)
        for k in ti.static(range(NC)):
            if p == k:
                d = pos[i] - corner_p[k]
        dist = d.norm()
        max_overlap[None] = ti.max(max_overlap[None], radius[i] - dist)
        reflect(i, d / dist, ev.CORNER)
        return -1

    return SimpleNamespace(predict=predict, apply=apply)
