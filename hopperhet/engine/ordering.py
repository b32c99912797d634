"""The order of the disks in memory: along a Hilbert curve through the cells, as HOOMD-blue sorts.

Disks that are neighbours in space are then neighbours in memory, so the cells of a
prediction's 3 x 3 block and the calendar leaves an event touches share cache lines.  A long
flow loses that order as disks mix (a hopper re-inserts every leaving disk at a random place on
top), so the engine re-sorts at synchronisations (:meth:`~.engine.EventEngine.prepare`).

The order is a pure function of the state: disks sorted by the Hilbert index of their cell,
then by their identity (the index the files use), absent disks last.  A run resumed from a
restart file therefore sorts exactly as the uninterrupted run did.  Pure NumPy: it runs
between batches, once per synchronisation.
"""
import numpy as np

#: The choices of ``EngineSpec.sort_disks`` (``run.sort_disks``), and the disk count above
#: which ``auto`` sorts: a disk's state is about 100 bytes, so from some thousands of disks it
#: outgrows a core's L2 cache and the order in memory shows in the cost per event
#: (benchmarks/bench_order.py).  Below it a sort buys a few per cent at most.  It changes no
#: trajectory: exact time ties are broken by identity (``EventEngine.rank``), not by place.
SORT_CHOICES = ("auto", "always", "never")
SORT_MIN_N = 8192


def hilbert_index(order: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Distance along the Hilbert curve of the order x order grid (order = 2^k) of integer
    cells (x, y), each in [0, order)."""
    x, y = x.astype(np.int64).copy(), y.astype(np.int64).copy()
    d = np.zeros_like(x)
    s = order // 2
    while s > 0:
        rx = (x & s) > 0
        ry = (y & s) > 0
        d += s * s * ((3 * rx.astype(np.int64)) ^ ry.astype(np.int64))
        flip = ~ry & rx  # rotate the quadrant so that the curve's pieces join
        x = np.where(flip, s - 1 - x, x)
        y = np.where(flip, s - 1 - y, y)
        x, y = np.where(~ry, y, x), np.where(~ry, x, y)
        s //= 2
    return d


def cell_order(pos: np.ndarray, present: np.ndarray, identity: np.ndarray, lo, cell, ncx: int, ncy: int) -> np.ndarray:
    """The permutation that sorts disks into cell order: entry k is the disk that goes to place k.

    ``pos`` [N, 2] centres, ``present`` [N] (0: absent, sorted last), ``identity`` [N] the
    disks' file indices (the tie-break within a cell), ``lo`` the grid's lower-left corner,
    ``cell`` its (width, height), ``ncx`` x ``ncy`` cells.  The column and row are clipped
    into the grid as the engine's ``cell_of`` clips them.
    """
    side = 1
    while side < max(ncx, ncy):
        side *= 2
    here = np.asarray(present) != 0
    p = np.where(here[:, None], np.asarray(pos, dtype=np.float64), lo)  # absent disks: any finite place
    cx = np.clip(np.floor((p[:, 0] - lo[0]) / cell[0]), 0, ncx - 1).astype(np.int64)
    cy = np.clip(np.floor((p[:, 1] - lo[1]) / cell[1]), 0, ncy - 1).astype(np.int64)
    key = np.where(here, hilbert_index(side, cx, cy), side * side)
    return np.lexsort((np.asarray(identity), key))
