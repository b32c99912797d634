"""Time origins t0 and the (t0, disk) samples the relaxation and MSD kernels walk.

A *sample* (item) is a disk present in A at an origin frame t0.  Items are stored
compactly, grouped by origin (CSR layout): items ``offsets[k]:offsets[k+1]`` belong to the
k-th origin, in increasing disk index.  ``end`` is the last frame up to which the disk is
followed from t0 (see :func:`hopperhet.analysis.flow.segment_ends`).
"""
import functools
from dataclasses import dataclass

import numpy as np

from ._taichi import ensure_taichi


@dataclass(frozen=True)
class Origins:
    """The sampled (t0, disk) pairs.

    * ``t0_frames`` [n_t0] i32 origin frame indices.
    * ``offsets``   [n_t0 + 1] i32 CSR offsets into the item arrays.
    * ``frame``     [n_items] i32 origin frame of each item;  ``origin`` [n_items] i32 its
      index in ``t0_frames``.
    * ``disk``      [n_items] i32 disk index;  ``end`` [n_items] i32 last followed frame.
    * ``position``  [n_items, 2] f64 the disk's position at t0.
    """

    t0_frames: np.ndarray
    offsets: np.ndarray
    frame: np.ndarray
    origin: np.ndarray
    disk: np.ndarray
    end: np.ndarray
    position: np.ndarray

    @property
    def n_t0(self) -> int:
        return len(self.t0_frames)

    @property
    def n_items(self) -> int:
        return len(self.disk)

    def counts(self) -> np.ndarray:
        """[n_t0] number of disks in A at each origin."""
        return np.diff(self.offsets)

    def order_within(self, keys: np.ndarray) -> np.ndarray:
        """[n_items] item indices, grouped by origin as stored, each origin's items in the stable
        order of ``keys`` [n_items]: ``np.lexsort((keys, origin))``, one short sort per origin
        instead of a sort of everything (the items are already grouped)."""
        keys = np.asarray(keys)
        if self.n_t0 * 64 > self.n_items:  # many small origins: one sort costs less than the loop
            return np.lexsort((keys, self.origin))
        order = np.empty(self.n_items, np.int64)
        for lo, hi in zip(self.offsets[:-1].tolist(), self.offsets[1:].tolist()):
            order[lo:hi] = lo + np.argsort(keys[lo:hi], kind="stable")
        return order


def origin_frames(n_frames: int, stride: int) -> np.ndarray:
    """t0 = 0, stride, 2 stride, ... < F - 1 (an origin needs at least one later frame)."""
    return np.arange(0, n_frames - 1, stride, dtype=np.int32)


@functools.cache
def _gather_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def gather(sel: nd(dtype=ti.i8, ndim=2), t0_frames: nd(dtype=ti.i32, ndim=1), offsets: nd(dtype=ti.i64, ndim=1),
               segment_end: nd(dtype=ti.i32, ndim=2), positions: nd(dtype=ti.f64, ndim=3),
               frame: nd(dtype=ti.i32, ndim=1), origin: nd(dtype=ti.i32, ndim=1), disk: nd(dtype=ti.i32, ndim=1),
               end: nd(dtype=ti.i32, ndim=1), position: nd(dtype=ti.f64, ndim=2)):
        for o in range(t0_frames.shape[0]):  # one origin per work item, writing its own CSR slots
            f = t0_frames[o]
            k = offsets[o]
            for i in range(sel.shape[1]):
                if sel[o, i] != 0:
                    frame[k] = f
                    origin[k] = o
                    disk[k] = i
                    end[k] = segment_end[f, i]
                    position[k, 0] = positions[f, i, 0]
                    position[k, 1] = positions[f, i, 1]
                    k += 1

    return gather


def build_origins(in_a: np.ndarray, segment_end: np.ndarray, positions: np.ndarray, t0_frames: np.ndarray) -> Origins:
    """Collect the items: disks with ``in_a[t0, i]`` (present in A) at each t0 of ``t0_frames``
    (a Taichi kernel, one origin per work item, copies each origin's disks into its slots)."""
    t0_frames = np.asarray(t0_frames, dtype=np.int32)
    sel = np.ascontiguousarray(in_a[t0_frames], dtype=np.int8)  # [n_t0, N]
    offsets = np.zeros(len(t0_frames) + 1, np.int64)
    np.cumsum(sel.sum(axis=1, dtype=np.int64), out=offsets[1:])
    if offsets[-1] >= 2**31:
        raise ValueError(f"{offsets[-1]} (t0, disk) samples exceed the 2^31 limit of the kernels; raise the stride")
    n = int(offsets[-1])
    frame, origin, disk, end = (np.empty(n, np.int32) for _ in range(4))
    position = np.empty((n, 2), np.float64)
    if n:
        _gather_kernel()(sel, t0_frames, offsets, np.ascontiguousarray(segment_end, dtype=np.int32),
                         np.ascontiguousarray(positions, dtype=np.float64), frame, origin, disk, end, position)
    return Origins(t0_frames=t0_frames, offsets=offsets.astype(np.int32), frame=frame, origin=origin, disk=disk,
                   end=end, position=position)
