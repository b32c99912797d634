"""Pair collisions: two disks in contact, approaching.

predict: the earliest contact with any disk of the 3 x 3 cell block (gravity cancels in the
relative motion, so the contact is the smaller root of |dr + dv t|^2 = (R_i + R_j)^2:
:func:`~hopperhet.engine.prediction.pair_contact_time`), pruned by the best time so far;
along a periodic direction the block wraps and dr is taken to the partner's image
(:mod:`..boundary`).  Two partners at exactly the same time: the one of lower identity (``rank``),
so that the order of the cell lists (the disks' places) never decides.
apply: both disks advanced to the contact, their velocities from
:func:`~hopperhet.engine.collision.pair_velocities` (normal restitution, Coulomb friction).

Invariant (lazy invalidation): each disk's collision counter ``ncoll`` moves on at every
velocity change, and a pair event remembers its partner's counter; a popped event whose
partner has changed since is stale, counted and not executed.
"""
from types import SimpleNamespace

import taichi as ti

from hopperhet.engine import events as ev
from hopperhet.engine.collision import pair_velocities
from hopperhet.engine.prediction import pair_contact_time

KIND = ev.PAIR
DISPATCH_RANK = 0  # where the event loop asks for it (kernels.dispatch: the most frequent first)


def build(e, core) -> SimpleNamespace:
    INEL = e.features.inelastic
    STRIDE = e.STRIDE
    PERIODIC = e.features.periodic_x or e.features.periodic_y
    bnd = core.bnd
    pos, vel, radius, mass, par, dims = e.pos, e.vel, e.radius, e.mass, e.par, e.dims
    ncoll, coll_since, ev_pcount = e.ncoll, e.coll_since, e.ev_pcount
    cell_count, cell_list, rank = e.cell_count, e.cell_list, e.rank
    counts, dissipated, max_overlap = e.counts, e.dissipated, e.max_overlap
    position_at, velocity_at, advance, kinetic = core.position_at, core.velocity_at, core.advance, core.kinetic
    vec2 = ti.types.vector(2, ti.f64)

    @ti.func
    def scan_cell(i, t, r, v, R, cc, cand):
        """``cand`` improved by disk i's (at r, v) earliest contact with a disk of cell cc."""
        for s in range(cell_count[cc]):
            j = cell_list[cc, s]
            dr = r - position_at(j, t)
            dv = v - velocity_at(j, t)
            b = dr.dot(dv)
            sigma = R + radius[j]
            # an approaching pair (b < 0) collides no sooner than C / (-2b)
            # (C = |dr|^2 - sigma^2): skip those that cannot win.  One branch,
            # rarely taken, instead of a 50:50 one on b < 0: for b >= 0 the test
            # fails unless C <= 0 (a receding round-off overlap), and then
            # pair_contact_time is inf, so the same events win
            # (<=: a pair that can only tie the best so far is still looked at, for the tie rule)
            if (j != i) & (dr.dot(dr) - sigma * sigma <= -2.0 * b * cand.time):
                tp = pair_contact_time(dr, dv, sigma)
                better = tp < cand.time
                if tp == cand.time and cand.kind == ev.PAIR:
                    # an exact tie between partners: the lower identity, whatever the scan order
                    better = rank[j] < rank[cand.partner]
                if better:
                    cand.time = tp
                    cand.kind = ev.PAIR
                    cand.partner = j
                    cand.pcount = ncoll[j]
        return cand

    @ti.func
    def predict(q, cand):
        """``cand`` improved by q's disk's earliest contact with a disk of the block around its
        cell (q.cx, q.cy)."""
        i, t, r, v, R, cx, cy = q.i, q.t, q.r, q.v, q.R, q.cx, q.cy
        ncx, ncy = dims.ncx[None], dims.ncy[None]
        if ti.static(PERIODIC):  # the block wraps; a partner across the edge is seen at its image
            for m in ti.static(range(9)):
                nx, ny = cx + m % 3 - 1, cy + m // 3 - 1
                cc = bnd.neighbour(nx, ny)
                if cc >= 0:
                    cand = scan_cell(i, t, r - bnd.shift(nx, ny), v, R, cc, cand)
        else:
            for dy in ti.static(range(-1, 2)):
                ny = cy + dy
                if 0 <= ny < ncy:
                    for dx in ti.static(range(-1, 2)):
                        nx = cx + dx
                        if 0 <= nx < ncx:
                            cand = scan_cell(i, t, r, v, R, ny * STRIDE + nx, cand)
        return cand

    @ti.func
    def apply(i, p, t):
        """Collide disks i and p at t; returns p, or -1 when the event was stale."""
        j = -1
        if ncoll[p] != ev_pcount[i]:
            counts[ev.STALE] += 1
        else:
            advance(i, t)
            advance(p, t)
            d = bnd.image(pos[i] - pos[p])
            dist = d.norm()
            sigma = radius[i] + radius[p]
            max_overlap[None] = ti.max(max_overlap[None], sigma - dist)
            nrm = d / dist
            e0 = 0.0
            if ti.static(INEL):
                e0 = kinetic(i) + kinetic(p)
            vv = pair_velocities(vel[i], vel[p], mass[i], mass[p], nrm, par.mu[None], par.v_cut[None],
                                 par.v_min_pair[None], INEL)
            vel[i] = vec2(vv[0], vv[1])
            vel[p] = vec2(vv[2], vv[3])
            if ti.static(INEL):
                dissipated[None] += e0 - kinetic(i) - kinetic(p)
            ncoll[i] += 1
            ncoll[p] += 1
            coll_since[i] += 1
            coll_since[p] += 1
            counts[ev.PAIR] += 1
            j = p
        return j

    return SimpleNamespace(predict=predict, apply=apply)
