"""Flow velocity v_f(t), flow-subtracted steps, and where a disk can be followed.

Equations (MODEL.md, paper Sec. III):

    v_f(t)  = mean of v_i(t) over the disks present in A at snapshot t          [F, 2]
    dr_i(t) = r_i(t) - r_i(t - dt) - v_f(t - dt) dt,   dt = t_f - t_{f-1}       [N, F, 2]
    R_i(t0, t) = sum of dr_i over the snapshots in (t0, t]

Disk velocities are the recorded ones when the file has them; otherwise centred finite
differences v_i(t_f) = (r_i(t_{f+1}) - r_i(t_{f-1})) / (t_{f+1} - t_{f-1}), one-sided where
only one neighbouring frame is usable (record end, the disk absent, or a re-insertion jump
on that side), and no velocity where neither is.
"""
import functools

import numpy as np

from hopperhet.flow import flow_velocity  # noqa: F401  (v_f(t), shared with the simulator's flow measurement)

from ._taichi import ensure_taichi


def disk_velocities(positions: np.ndarray, times: np.ndarray, present: np.ndarray, reinserted: np.ndarray,
                    recorded: np.ndarray | None = None, source: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """Per-disk velocities [F, N, 2] and validity [F, N] bool.

    ``source``: "auto" (``recorded`` if given, else finite differences), "recorded" or
    "finite_difference".  Recorded velocities are valid where the disk is present.
    """
    if source not in ("auto", "recorded", "finite_difference"):
        raise ValueError(f"velocity source {source!r}: expected auto, recorded or finite_difference")
    if source == "recorded" and recorded is None:
        raise ValueError("velocity_source = 'recorded' but the trajectory has no velocities")
    if recorded is not None and source != "finite_difference":
        vel = np.where(present[..., None], recorded, np.nan)
        return vel, present.copy()
    n_frames = positions.shape[0]
    link = np.zeros(present.shape, bool)  # link[f]: frames f-1 and f joined by real motion
    link[1:] = present[1:] & present[:-1] & ~reinserted[1:]
    fwd = np.zeros_like(link)
    fwd[:-1] = link[1:]
    t = times
    vel = np.empty(positions.shape)
    if n_frames >= 3:  # centred everywhere in the interior, then the exceptions fixed below
        np.subtract(positions[2:], positions[:-2], out=vel[1:-1])
        vel[1:-1] /= (t[2:] - t[:-2])[:, None, None]
    f_idx, i_idx = np.nonzero(~(link & fwd))
    has_f, has_b = fwd[f_idx, i_idx], link[f_idx, i_idx]
    fix = np.full((len(f_idx), 2), np.nan)
    with np.errstate(invalid="ignore"):
        ff, fi = f_idx[has_f], i_idx[has_f]
        fix[has_f] = (positions[ff + 1, fi] - positions[ff, fi]) / (t[ff + 1] - t[ff])[:, None]
        ob = has_b & ~has_f
        bf, bi = f_idx[ob], i_idx[ob]
        fix[ob] = (positions[bf, bi] - positions[bf - 1, bi]) / (t[bf] - t[bf - 1])[:, None]
    vel[f_idx, i_idx] = fix
    return vel, link | fwd


@functools.cache
def _steps_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def subtract(positions: nd(dtype=ti.f64, ndim=3), times: nd(dtype=ti.f64, ndim=1), v_f: nd(dtype=ti.f64, ndim=2),
                 out: nd(dtype=ti.f64, ndim=3)):
        n_frames, n_disks = positions.shape[0], positions.shape[1]
        for i, f in ti.ndrange(n_disks, n_frames):  # out row by row: disk-major, contiguous
            for d in ti.static(range(2)):
                if f == 0:
                    out[i, f, d] = 0.0
                else:
                    dt = times[f] - times[f - 1]
                    out[i, f, d] = (positions[f, i, d] - positions[f - 1, i, d]) - v_f[f - 1, d] * dt

    return subtract


def flow_subtracted_steps(positions: np.ndarray, times: np.ndarray, v_f: np.ndarray) -> np.ndarray:
    """Disk-major flow-subtracted steps [N, F, 2]: steps[i, f] = dr_i(t_f), steps[:, 0] = 0.

    dr_i(t_f) = r_i(t_f) - r_i(t_{f-1}) - v_f(t_{f-1}) (t_f - t_{f-1}).  Disk-major so that a
    kernel walking one disk forward in time reads contiguous memory.  NaN where a position
    or v_f is NaN; :func:`step_ok` marks those steps unusable.  A Taichi kernel (each element
    written once, as NumPy would compute it).
    """
    n_frames, n_disks, _ = positions.shape
    out = np.empty((n_disks, n_frames, 2))
    if out.size:
        if positions.size >= 2**31:
            raise ValueError("arrays beyond 2^31 elements are not supported by the kernels; use fewer frames")
        _steps_kernel()(np.ascontiguousarray(positions, dtype=np.float64),
                        np.ascontiguousarray(times, dtype=np.float64), np.ascontiguousarray(v_f, dtype=np.float64), out)
    return out


def step_ok(present: np.ndarray, reinserted: np.ndarray, in_a: np.ndarray, v_f: np.ndarray) -> np.ndarray:
    """[F, N] bool: disk i can be followed from frame f-1 into frame f.

    True when the disk is present at f-1 and f, in A at f, not re-inserted at f, and v_f at
    f-1 is known.  Always False at f = 0.
    """
    ok = np.zeros(present.shape, bool)
    vf_known = np.all(np.isfinite(v_f), axis=1)
    ok[1:] = in_a[1:] & present[1:] & present[:-1] & ~reinserted[1:] & vf_known[:-1, None]
    return ok


def segment_ends(ok: np.ndarray) -> np.ndarray:
    """[F, N] i32: the last frame e >= f with ok[f+1..e] all True (the end of the followed segment)."""
    n_frames = ok.shape[0]
    end = np.empty(ok.shape, np.int32)
    end[-1] = n_frames - 1
    for f in range(n_frames - 2, -1, -1):
        end[f] = np.where(ok[f + 1], end[f + 1], f)
    return end


@functools.cache
def _cumsum_kernel():
    ti = ensure_taichi()
    nd = ti.types.ndarray

    @ti.kernel
    def cumsum(steps: nd(dtype=ti.f64, ndim=3), ok: nd(dtype=ti.u8, ndim=2), out: nd(dtype=ti.f64, ndim=3)):
        for i in range(steps.shape[0]):  # one disk per work item, forward in time
            cx = ti.cast(0.0, ti.f64)
            cy = ti.cast(0.0, ti.f64)
            out[i, 0, 0] = 0.0
            out[i, 0, 1] = 0.0
            for f in range(1, steps.shape[1]):
                if ok[i, f] != 0:
                    cx += steps[i, f, 0]
                    cy += steps[i, f, 1]
                else:
                    cx = 0.0
                    cy = 0.0
                out[i, f, 0] = cx
                out[i, f, 1] = cy

    return cumsum


def segment_cumsum(steps: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Segment-wise running sums C [N, F, 2] of the steps [N, F, 2]: C[i, f] = C[i, f-1] + dr_i(t_f)
    where ``ok[f, i]`` (the disk is followed into frame f), else 0 (a new segment starts).

    Inside a followed segment R_i(t0, t) = C[i, t] - C[i, t0].  A Taichi kernel, one disk per
    work item (the same additions in the same order whatever the thread count).
    """
    steps = np.ascontiguousarray(steps, dtype=np.float64)
    out = np.empty_like(steps)  # every element written by the kernel
    if steps.size:
        if steps.size >= 2**31:
            raise ValueError("arrays beyond 2^31 elements are not supported by the kernels; use fewer frames")
        _cumsum_kernel()(steps, np.ascontiguousarray(np.asarray(ok, dtype=bool).T).view(np.uint8), out)
    return out
