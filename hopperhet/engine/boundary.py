"""Periodic boundaries: the cell grid closed on itself along the scene's periodic directions.

Along a periodic direction of period L (the grid's extent, :meth:`SceneGeometry.period`) there
are no walls.  Three rules make the dynamics that of an infinite periodic tiling:

- the 3 x 3 block of a cell in the first or last column (row) takes in the last or first
  one, and the partners found there are seen at their image ``r_j + s`` with the shift
  s = -L (block column -1) or +L (block column ncx): ``neighbour`` and ``shift``;
- a centre crossing the grid's edge enters the cell on the other side, its position moved
  by -+L (uniform in time, so its parabola only shifts; no advance): ``wrap``;
- the separation of two disks at contact, and in the overlap scan, is the minimum image,
  d - L round(d / L), unambiguous because a periodic direction holds at least three cells,
  each no narrower than the largest diameter (|d| <= sigma <= L / 3 at contact):
  ``image``.

Centres stay in [lo, hi] up to round-off (a wrapped centre may sit an ulp outside).  Along a
direction that is not periodic every rule is the identity, compiled out (``ti.static``), so a
scene without periodic directions runs the same instructions as before they existed.
"""
from types import SimpleNamespace

import taichi as ti

#: Fewest cells along a periodic direction (so that the minimum image is unambiguous at contact).
MIN_PERIODIC_CELLS = 3


def build(e) -> SimpleNamespace:
    """neighbour, shift, wrap, image over engine ``e``'s fields and its features' periodic flags."""
    PX, PY = e.features.periodic_x, e.features.periodic_y
    STRIDE = e.STRIDE
    par, dims, pos = e.par, e.dims, e.pos
    vec2 = ti.types.vector(2, ti.f64)

    @ti.func
    def neighbour(nx0, ny0):
        """Cell of block position (nx0, ny0) (a column and row that may be one past either
        edge): the cell index, or -1 off the edge of a direction that is not periodic."""
        nx, ny = nx0, ny0
        ok = 1
        ncx, ncy = dims.ncx[None], dims.ncy[None]
        if ti.static(PX):  # one past an edge at most: a select, not a division
            nx = ti.select(nx0 < 0, nx0 + ncx, ti.select(nx0 >= ncx, nx0 - ncx, nx0))
        else:
            ok = ti.select((0 <= nx0) & (nx0 < dims.ncx[None]), 1, 0)
        if ti.static(PY):
            ny = ti.select(ny0 < 0, ny0 + ncy, ti.select(ny0 >= ncy, ny0 - ncy, ny0))
        else:
            ok = ti.select((0 <= ny0) & (ny0 < dims.ncy[None]), ok, 0)
        return ti.select(ok != 0, ny * STRIDE + nx, -1)

    @ti.func
    def shift(nx, ny):
        """The shift s that puts the disks of block position (nx, ny) at their image r_j + s
        next to the block's centre cell: -L one column (row) before the first, +L one after
        the last, 0 otherwise."""
        s = vec2(0.0, 0.0)
        if ti.static(PX):
            s[0] = ti.select(nx < 0, -par.period_x[None], ti.select(nx >= dims.ncx[None], par.period_x[None], 0.0))
        if ti.static(PY):
            s[1] = ti.select(ny < 0, -par.period_y[None], ti.select(ny >= dims.ncy[None], par.period_y[None], 0.0))
        return s

    @ti.func
    def wrap(i, cx0, cy0):
        """Column and row (cx0, cy0), one past an edge at most, brought back into the grid along
        the periodic directions (as an ivec2), disk i's position moved by the period where they
        were."""
        cx, cy = cx0, cy0
        if ti.static(PX):
            if cx < 0:
                cx += dims.ncx[None]
                pos[i][0] += par.period_x[None]
            elif cx >= dims.ncx[None]:
                cx -= dims.ncx[None]
                pos[i][0] -= par.period_x[None]
        if ti.static(PY):
            if cy < 0:
                cy += dims.ncy[None]
                pos[i][1] += par.period_y[None]
            elif cy >= dims.ncy[None]:
                cy -= dims.ncy[None]
                pos[i][1] -= par.period_y[None]
        return ti.math.ivec2(cx, cy)

    @ti.func
    def image(d):
        """The minimum image of a separation d (|d_k| < L_k along a periodic direction k)."""
        if ti.static(PX):
            L = par.period_x[None]
            if d[0] > 0.5 * L:
                d[0] -= L
            elif d[0] < -0.5 * L:
                d[0] += L
        if ti.static(PY):
            L = par.period_y[None]
            if d[1] > 0.5 * L:
                d[1] -= L
            elif d[1] < -0.5 * L:
                d[1] += L
        return d

    return SimpleNamespace(neighbour=neighbour, shift=shift, wrap=wrap, image=image)
