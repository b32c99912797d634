"""The outlet: a disk's centre crossing the opening line downward, and re-insertion.

predict: the time the centre reaches the outlet line (:func:`~hopperhet.engine.prediction.
line_crossing_time`) when the line is within reach.
apply: with probability ``p_reflect`` (the counter-based stream STREAM_REFLECT) the disk is
reflected (v_y -> |v_y|); otherwise it leaves: it is taken off its cell, marked absent, and
re-inserted at once above the surface (``try_insert``: ``insert_tries`` random x on the line
at surface + insert_height, stream STREAM_INSERT, at rest unless ``keep_exit_velocity``), or
queued when no spot is free; the queue is retried at every synchronisation (``at_prepare``).

Invariant: the present disks plus the queue are always all N disks; a disk crossing the line
outside the opening has escaped through a wall (ERR_ESCAPED).
"""
from types import SimpleNamespace

import taichi as ti

from hopperhet import rng
from hopperhet.engine import events as ev
from hopperhet.engine.prediction import line_crossing_time

KIND = ev.OUTLET
DISPATCH_RANK = 4  # where the event loop asks for it (kernels.dispatch: the most frequent first)


def build(e, core) -> SimpleNamespace:
    TRIES = int(e.spec.insert_tries)
    KEEP = bool(e.spec.keep_exit_velocity)
    pos, vel, t_loc, radius, present, seed = e.pos, e.vel, e.t_loc, e.radius, e.present, e.seed
    par, dims = e.par, e.dims
    ncoll, reins_total, reins_since, counts, rng_counter = e.ncoll, e.reins_total, e.reins_since, e.counts, e.rng_counter
    cell_count, cell_list = e.cell_count, e.cell_list
    queue, q_head, q_len = e.queue, e.q_head, e.q_len
    position_at, advance, fail = core.position_at, core.advance, core.fail
    cell_of, block_cell, cell_insert, cell_remove = core.cell_of, core.block_cell, core.cell_insert, core.cell_remove
    vec2 = ti.types.vector(2, ti.f64)

    @ti.func
    def predict(q, cand):
        """``cand`` improved by the crossing of the outlet line when it is within ``q.reach_m``."""
        r, v, G, reach_m = q.r, q.v, q.G, q.reach_m
        if r[1] - par.outlet_y[None] <= reach_m:
            to = line_crossing_time(r[1], v[1], par.outlet_y[None], G)
            if to < cand.time:
                cand.time = to
                cand.kind = ev.OUTLET
                cand.partner = 0
        return cand

    @ti.func
    def try_insert(i, t):
        """Place absent disk i at a random free spot above the surface (True on success)."""
        ok = 0
        R = radius[i]
        x_lo = par.lo_x[None] + R
        x_span = dims.ncx[None] * par.cell_w[None] - 2.0 * R
        y = par.surface[None] + par.insert_height[None]
        for _ in range(TRIES):
            if ok == 0:
                u = rng.ti_uniform(seed[None], ti.u64(rng.STREAM_INSERT), ti.cast(rng_counter[rng.STREAM_INSERT], ti.u64))
                rng_counter[rng.STREAM_INSERT] += 1
                p = vec2(x_lo + u * x_span, y)
                c = cell_of(p)
                clear = 1
                for m in range(9):
                    cc = block_cell(c, m)
                    if cc >= 0:
                        for s in range(cell_count[cc]):
                            j = cell_list[cc, s]
                            if (p - position_at(j, t)).norm() < R + radius[j]:
                                clear = 0
                if clear != 0:
                    ok = 1
                    pos[i] = p
                    if ti.static(not KEEP):
                        vel[i] = vec2(0.0, 0.0)
                    t_loc[i] = t
                    present[i] = 1
                    cell_insert(i, c)
                    reins_total[i] += 1
                    reins_since[i] += 1
                    counts[ev.INSERT] += 1
        return ok

    @ti.func
    def enqueue(i):
        queue[ti.cast((q_head[None] + q_len[None]) % dims.n[None], ti.i32)] = i
        q_len[None] += 1

    @ti.func
    def apply(i, p, t):
        """Disk i crosses the outlet line at t (p unused): reflected, or gone and re-inserted (or
        queued); no partner to predict again (-1)."""
        advance(i, t)
        counts[ev.OUTLET] += 1
        ncoll[i] += 1
        if ti.abs(pos[i][0]) > par.half_opening[None] + 1e-9:
            fail(ev.ERR_ESCAPED, i, -1, ev.OUTLET)
        u = rng.ti_uniform(seed[None], ti.u64(rng.STREAM_REFLECT), ti.cast(rng_counter[rng.STREAM_REFLECT], ti.u64))
        rng_counter[rng.STREAM_REFLECT] += 1
        if u < par.p_reflect[None]:
            vel[i][1] = ti.abs(vel[i][1])
            counts[ev.REFLECT] += 1
        else:
            counts[ev.EXIT] += 1
            cell_remove(i)
            present[i] = 0
            if try_insert(i, t) == 0:
                enqueue(i)
        return -1

    @ti.func
    def retry_queue(t):
        """Serial: every queued disk tried once more, in queue order (the unplaced re-queued)."""
        m = q_len[None]
        for _k in range(m):
            i = queue[ti.cast(q_head[None] % dims.n[None], ti.i32)]
            q_head[None] += 1
            q_len[None] -= 1
            if try_insert(i, t) == 0:
                enqueue(i)

    return SimpleNamespace(predict=predict, apply=apply, at_prepare=retry_queue, try_insert=try_insert)
