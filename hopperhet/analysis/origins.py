"""Time origins t0 and the (t0, disk) samples the relaxation and MSD kernels walk.

A *sample* (item) is a disk present in A at an origin frame t0.  Items are stored
compactly, grouped by origin (CSR layout): items ``offsets[k]:offsets[k+1]`` belong to the
k-th origin, in increasing disk index.  ``end`` is the last frame up to which the disk is
followed from t0 (see :func:`hopperhet.analysis.flow.segment_ends`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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


def origin_frames(n_frames: int, stride: int) -> np.ndarray:
    """t0 = 0, stride, 2 stride, ... < F - 1 (an origin needs at least one later frame)."""
    return np.arange(0, n_frames - 1, stride, dtype=np.int32)


def build_origins(in_a: np.ndarray, segment_end: np.ndarray, positions: np.ndarray, t0_frames: np.ndarray) -> Origins:
    """Collect the items: disks with ``in_a[t0, i]`` (present in A) at each t0 of ``t0_frames``."""
    t0_frames = np.asarray(t0_frames, dtype=np.int32)
    sel = in_a[t0_frames]  # [n_t0, N]
    k_idx, disk = np.nonzero(sel)  # row-major: grouped by origin, disks ascending
    counts = sel.sum(axis=1)
    offsets = np.zeros(len(t0_frames) + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    if offsets[-1] >= 2**31:
        raise ValueError(f"{offsets[-1]} (t0, disk) samples exceed the 2^31 limit of the kernels; raise the stride")
    frame = t0_frames[k_idx]
    return Origins(
        t0_frames=t0_frames,
        offsets=offsets.astype(np.int32),
        frame=np.ascontiguousarray(frame, dtype=np.int32),
        origin=np.ascontiguousarray(k_idx, dtype=np.int32),
        disk=np.ascontiguousarray(disk, dtype=np.int32),
        end=np.ascontiguousarray(segment_end[frame, disk], dtype=np.int32),
        position=np.ascontiguousarray(positions[frame, disk], dtype=np.float64),
    )
