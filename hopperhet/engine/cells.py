"""The cell grid: which cell a point is in, the 3 x 3 block around a cell, and the cell lists.

Cells are at least the largest diameter wide, so a disk's possible partners are in the 3 x 3
block of its cell.  Cell c is column c % STRIDE, row c // STRIDE of the dims.ncx x dims.ncy grid
(STRIDE: the engine's power-of-two column capacity).  cell_list[c, :cell_count[c]] holds cell
c's disks (slot order is the order of insertion; at most dims.cap of them); disk_cell[i] and
disk_slot[i] locate disk i (-1: absent).  Invariant:
every present disk is listed exactly once, in the cell that holds its centre (kept by the
cell-crossing event, rebuilt in disk order at each synchronisation).
"""
from types import SimpleNamespace

import taichi as ti

from hopperhet.engine import events as ev


def build(e, fail, bnd) -> SimpleNamespace:
    """cell_of, block_cell, cell_insert (``fail`` with ERR_CELL_OVERFLOW when the cell is full),
    cell_remove over engine ``e``'s fields; ``bnd``: the periodic rules of :mod:`.boundary`."""
    STRIDE = e.STRIDE
    par, dims = e.par, e.dims
    cell_count, cell_list, disk_cell, disk_slot = e.cell_count, e.cell_list, e.disk_cell, e.disk_slot

    @ti.func
    def cell_of(p):
        cx = ti.cast(ti.floor((p[0] - par.lo_x[None]) / par.cell_w[None]), ti.i32)
        cy = ti.cast(ti.floor((p[1] - par.lo_y[None]) / par.cell_h[None]), ti.i32)
        cx = ti.min(ti.max(cx, 0), dims.ncx[None] - 1)
        cy = ti.min(ti.max(cy, 0), dims.ncy[None] - 1)
        return cy * STRIDE + cx

    @ti.func
    def block_cell(c, m):
        """Cell m (0..8, rows from the bottom) of the 3 x 3 block around cell c; -1 off the grid
        (the block wraps along a periodic direction: its partners' image shift is
        ``bnd.shift(c % STRIDE + m % 3 - 1, c // STRIDE + m // 3 - 1)``)."""
        return bnd.neighbour(c % STRIDE + m % 3 - 1, c // STRIDE + m // 3 - 1)

    @ti.func
    def cell_insert(i, c):
        k = cell_count[c]
        if k >= dims.cap[None]:
            fail(ev.ERR_CELL_OVERFLOW, i, c, 0)
        else:
            cell_list[c, k] = i
            disk_slot[i] = k
            disk_cell[i] = c
            cell_count[c] = k + 1

    @ti.func
    def cell_remove(i):
        c = disk_cell[i]
        s = disk_slot[i]
        last = cell_count[c] - 1
        m = cell_list[c, last]
        cell_list[c, s] = m
        disk_slot[m] = s
        cell_count[c] = last
        disk_cell[i] = -1

    return SimpleNamespace(cell_of=cell_of, block_cell=block_cell, cell_insert=cell_insert, cell_remove=cell_remove)
