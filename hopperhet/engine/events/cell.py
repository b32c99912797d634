"""Cell crossings: a disk's centre leaving its cell (not a collision: no velocity changes).

predict: the first time the centre reaches an edge of its cell that has a neighbour
(:func:`~hopperhet.engine.prediction.cell_exit_time`; partner = the direction, 0 -x, 1 +x,
2 -y, 3 +y).  It is predicted first: its time bounds how far the disk can travel, which
prunes the walls, corners and the outlet.
apply: the disk moved to the neighbouring cell's list (no advance: its parabola is unchanged).
Along a periodic direction the first and last cells are neighbours: a centre crossing the
grid's edge enters the cell on the other side and its position moves by the period
(:mod:`..boundary`).

Invariant: every present disk is listed in the cell that holds its centre (:mod:`..cells`).
"""
from types import SimpleNamespace

import taichi as ti

from hopperhet.engine import events as ev
from hopperhet.engine.prediction import cell_exit_time
from hopperhet.engine.roots import INF

KIND = ev.CELL
DISPATCH_RANK = 2  # where the event loop asks for it (kernels.dispatch: the most frequent first)
#: The cell exit bounds how far the disk can travel before it: the families after it are
#: pruned by that reach (kernels.predict).
BOUNDS_REACH = True


def build(e, core) -> SimpleNamespace:
    STRIDE = e.STRIDE
    PX, PY = e.features.periodic_x, e.features.periodic_y
    bnd = core.bnd
    par, dims, disk_cell, counts = e.par, e.dims, e.disk_cell, e.counts
    cell_insert, cell_remove = core.cell_insert, core.cell_remove
    vec2 = ti.types.vector(2, ti.f64)

    @ti.func
    def predict(q, cand):
        """``cand`` improved by the exit of q's disk from its cell (q.cx, q.cy) through an edge
        with a neighbour."""
        r, v, G, cx, cy = q.r, q.v, q.G, q.cx, q.cy
        lo = vec2(-INF, -INF)
        hi = vec2(INF, INF)
        # an edge has a neighbour unless it is the grid's own, which along a periodic
        # direction has one too (the first and last cells): edge = 0 there, else 1
        ex, ey = ti.static(0 if PX else 1, 0 if PY else 1)
        if cx >= ex:
            lo[0] = par.lo_x[None] + cx * par.cell_w[None]
        if cx < dims.ncx[None] - ex:
            hi[0] = par.lo_x[None] + (cx + 1) * par.cell_w[None]
        if cy >= ey:
            lo[1] = par.lo_y[None] + cy * par.cell_h[None]
        if cy < dims.ncy[None] - ey:
            hi[1] = par.lo_y[None] + (cy + 1) * par.cell_h[None]
        ce = cell_exit_time(r, v, lo, hi, G)
        if ce[0] < cand.time:
            cand.time = ce[0]
            cand.kind = ev.CELL
            cand.partner = ti.cast(ce[1], ti.i32)
        return cand

    @ti.func
    def apply(i, p, t):
        """Disk i crosses into the neighbouring cell in direction p (at t: its parabola is
        unchanged, so it is not advanced); no partner to predict again (-1)."""
        c = disk_cell[i]
        cx = c % STRIDE
        cy = c // STRIDE
        if p == 0:
            cx -= 1
        elif p == 1:
            cx += 1
        elif p == 2:
            cy -= 1
        else:
            cy += 1
        if ti.static(PX or PY):  # across a periodic edge: into the first or last cell, moved by the period
            w = bnd.wrap(i, cx, cy)
            cx, cy = w[0], w[1]
        cell_remove(i)
        cell_insert(i, cy * STRIDE + cx)
        counts[ev.CELL] += 1
        return -1

    return SimpleNamespace(predict=predict, apply=apply)
