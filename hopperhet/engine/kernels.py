"""The engine's kernels, assembled from the event families the scene names.

``build(e)`` takes an :class:`~.engine.EventEngine` (its fields and compile-time features) and
returns its kernels: the serialized event loop (``run_events``), the synchronisation
(``scan_state``, ``prepare_all``), re-prediction of listed disks and the frame export.  Each
event family lives in its own module of :mod:`.events`, registered in :data:`FAMILIES`: its
``KIND`` code and a ``build(e, core)`` that gives a ``predict(q, cand)`` and an
``apply(i, p, t)`` ``ti.func`` (and, optionally, ``at_prepare(t)``, run serially at every
synchronisation).  The engine compiles in the families its spec names
(``Features.families``, in that order, ``ti.static``), and nothing else.  Prediction asks them
in that order, each improving the candidate (time, kind, partner, partner's counter) of the
ones before; a family with ``BOUNDS_REACH`` (the cell exit, named first by the scenes) sets,
from its time, how far the disk can travel, which the families after it use to skip what
cannot come first (``q.reach``, and ``q.reach_m`` with the disk's radius and a margin).  The
event loop hands the popped event to the family of its kind (asked in the order of the
modules' ``DISPATCH_RANK``, the most frequent first); ``apply`` returns the partner to
predict again, or -1.
"""
from types import SimpleNamespace

import taichi as ti

from hopperhet.engine import boundary, calendar, cells, dynamics
from hopperhet.engine import events as ev
from hopperhet.engine.events import cell, corner, outlet, pair, wall
from hopperhet.engine.roots import INF

#: The event families by the name a scene gives them (EngineSpec.events).
FAMILIES = {"cell": cell, "wall": wall, "corner": corner, "outlet": outlet, "pair": pair}

#: What a prediction carries from family to family.
Candidate = ti.types.struct(time=ti.f64, kind=ti.i32, partner=ti.i32, pcount=ti.i64)
vec2 = ti.types.vector(2, ti.f64)
#: What a family's predict is asked about: disk i at time t, its position, velocity and radius
#: there, gravity, its cell's column and row, and how far it can travel before the bound.
Query = ti.types.struct(i=ti.i32, t=ti.f64, r=vec2, v=vec2, R=ti.f64, G=ti.f64, cx=ti.i32, cy=ti.i32,
                        reach=ti.f64, reach_m=ti.f64)


def build(e) -> SimpleNamespace:  # noqa: C901 - the kernels share the families' funcs
    F = e.features
    NW, NC = F.n_walls, F.n_corners
    P, STRIDE, CELLS = e.P, e.STRIDE, e.STRIDE * e.ROWS
    SER = e.serial_sync  # synchronisation loops serialized for small N (SERIAL_SYNC_MAX_N)
    dims = e.dims  # the scene's sizes (runtime): dims.n[None] disks, ...
    pos, vel, radius, present = e.pos, e.vel, e.radius, e.present
    coll_since, reins_since = e.coll_since, e.reins_since
    ev_time, ev_kind, ev_partner, ev_pcount, tree, tree_t = e.ev_time, e.ev_kind, e.ev_partner, e.ev_pcount, e.tree, e.tree_t
    cell_count, cell_list, disk_cell = e.cell_count, e.cell_list, e.disk_cell
    wall_p, wall_n, wall_u, wall_b, corner_p = e.wall_p, e.wall_n, e.wall_u, e.wall_b, e.corner_p
    clock, status, zero_run, counts, scan = e.clock, e.status, e.zero_run, e.counts, e.scan

    @ti.func
    def fail(code, i, j, kind):
        """Record the first fault (status: code, disk, partner, kind); the loop stops on it."""
        if status[0] == 0:
            status[0] = code
            status[1] = i
            status[2] = j
            status[3] = kind

    core = SimpleNamespace(fail=fail, **vars(dynamics.build(e)))
    core.bnd = boundary.build(e)
    core.__dict__.update(vars(cells.build(e, fail, core.bnd)))
    cal = calendar.build(e)
    families = []
    for name in F.families:
        module = FAMILIES[name]
        built = module.build(e, core)
        families.append(SimpleNamespace(name=name, KIND=module.KIND, bounds_reach=getattr(module, "BOUNDS_REACH", False),
                                        rank=getattr(module, "DISPATCH_RANK", 100), predict=built.predict,
                                        apply=built.apply, at_prepare=getattr(built, "at_prepare", None)))
    at_prepare = [f for f in families if f.at_prepare is not None]
    position_at, velocity_at, advance, grav = core.position_at, core.velocity_at, core.advance, core.grav
    cell_of, block_cell, cell_insert = core.cell_of, core.block_cell, core.cell_insert
    settle, tree_update, tree_update_winner = cal.settle, cal.tree_update, cal.tree_update_winner
    image = core.bnd.image

    @ti.func
    def predict(i, t):
        """Earliest event of disk i from time t, over the scene's families in their order."""
        cand = Candidate(time=INF, kind=ev.NONE, partner=-1, pcount=ti.i64(0))
        if present[i] != 0:
            c = disk_cell[i]
            q = Query(i=i, t=t, r=position_at(i, t), v=velocity_at(i, t), R=radius[i], G=grav(), cx=c % STRIDE,
                      cy=c // STRIDE, reach=INF, reach_m=INF)
            for f in ti.static(families):
                cand = f.predict(q, cand)
                if ti.static(f.bounds_reach):
                    # a wall farther than the disk can travel before this event cannot come first
                    best = cand.time
                    reach = INF
                    if best < INF:
                        reach = q.v.norm() * best + 0.5 * q.G * best * best
                    q.reach = reach
                    # the same bound for points and lines, with the radius and a margin, so it
                    # only skips what the exact tests would reject too (no sqrt for the far ones)
                    q.reach_m = reach + q.R + 1e-9 * (1.0 + reach + q.R)
        ev_time[i] = t + cand.time
        ev_kind[i] = cand.kind
        ev_partner[i] = cand.partner
        ev_pcount[i] = cand.pcount

    # the popped event goes to the family of its kind, asked in DISPATCH_RANK order (the most
    # frequent kinds first) as one if / elif chain, unrolled at compile time
    order = sorted(families, key=lambda f: f.rank)

    @ti.func
    def dispatch(i, p, t, kind, k: ti.template()):
        """Apply the popped event (i, p, kind) at t; the partner to predict again, or -1."""
        j = -1
        if ti.static(k < len(order)):
            if kind == order[k].KIND:
                j = order[k].apply(i, p, t)
            else:
                j = dispatch(i, p, t, kind, k + 1)
        return j

    @ti.kernel
    def run_events(t_stop: ti.f64, max_events: ti.i64) -> ti.i64:
        n = ti.i64(0)
        ti.loop_config(serialize=True)
        for _ in range(1):
            while n < max_events and status[0] == 0:
                i = tree[1]
                t = ev_time[i]
                if t != t:
                    fail(ev.ERR_NAN, i, ev_partner[i], ev_kind[i])
                    break
                if not (t < t_stop):
                    break
                if t < clock[None]:
                    fail(ev.ERR_NEGATIVE_TIME, i, ev_partner[i], ev_kind[i])
                    break
                if t == clock[None]:
                    zero_run[None] += 1
                    if zero_run[None] > dims.zeno[None]:
                        fail(ev.ERR_ZENO, i, ev_partner[i], ev_kind[i])
                        break
                else:
                    zero_run[None] = 0
                clock[None] = t
                kind = ev_kind[i]
                p = ev_partner[i]
                j = dispatch(i, p, t, kind, 0)
                n += 1
                for k in range(2):
                    d = i if k == 0 else j
                    if d >= 0:
                        predict(d, t)
                        if k == 0:  # the disk popped: it won at every node of its path
                            tree_update_winner(d)
                        else:
                            tree_update(d)
        return n

    @ti.kernel
    def prepare_all(t: ti.f64):
        """One launch: cells rebuilt in disk order and the re-insertion queue retried (serial),
        then, unless that failed, every disk predicted and the calendar rebuilt."""
        ti.loop_config(serialize=True)
        for c in range(CELLS):
            cell_count[c] = 0
        ti.loop_config(serialize=True)
        for i in range(dims.n[None]):
            if present[i] != 0:
                cell_insert(i, cell_of(pos[i]))
            else:
                disk_cell[i] = -1
        for f in ti.static(at_prepare):
            ti.loop_config(serialize=True)
            for _ in range(1):
                f.at_prepare(t)
        ti.loop_config(serialize=SER)
        for i in range(dims.n[None]):
            if status[0] == 0:  # a full cell stops here: _check_status reports it
                predict(i, t)
        ti.loop_config(serialize=SER)
        for k in range(P):
            tree[P + k] = k if k < dims.n[None] else -1
            if k < dims.n[None]:
                tree_t[P + k] = ev_time[k]
            else:
                tree_t[P + k] = INF
        ti.loop_config(serialize=True)
        for m in range(P - 1):
            settle(P - 1 - m)

    @ti.kernel
    def predict_listed(t: ti.f64, disks: ti.types.ndarray()):
        """Serial: re-predict the listed disks (repeats allowed) at time t, in list order."""
        ti.loop_config(serialize=True)
        for m in range(disks.shape[0]):
            predict(disks[m], t)

    @ti.kernel
    def calendar_listed(disks: ti.types.ndarray()):
        """Serial: replay the listed disks' calendar paths, in list order."""
        ti.loop_config(serialize=True)
        for m in range(disks.shape[0]):
            tree_update(disks[m])

    @ti.kernel
    def scan_state(t: ti.f64, advance_first: ti.template()):
        """Parallel min/max scans (thread-count independent): overlap, NaN, surface; with
        ``advance_first`` every present disk is first advanced to t and the clock set to t
        (the synchronisation, in one launch)."""
        if ti.static(advance_first):
            ti.loop_config(serialize=SER)
            for i in range(dims.n[None]):
                if present[i] != 0:
                    advance(i, t)
            clock[None] = t
        scan[0] = -INF
        scan[1] = 0.0
        scan[2] = -INF
        ti.loop_config(serialize=SER)
        for i in range(dims.n[None]):
            if present[i] != 0:
                p = pos[i]
                v = vel[i]
                if p[0] != p[0] or p[1] != p[1] or v[0] != v[0] or v[1] != v[1]:
                    ti.atomic_max(scan[1], 1.0)
                ti.atomic_max(scan[2], p[1])
                c = cell_of(p)
                for m in range(9):
                    cc = block_cell(c, m)
                    if cc >= 0:
                        for s in range(cell_count[cc]):
                            j = cell_list[cc, s]
                            if j > i:
                                ti.atomic_max(scan[0], radius[i] + radius[j] - image(p - pos[j]).norm())
                for w in ti.static(range(NW)):
                    dw = wall_n[w].dot(p - wall_p[w])
                    if wall_b[w] == 0 or (p - wall_p[w]).dot(wall_u[w]) >= 0.0:
                        ti.atomic_max(scan[0], radius[i] - dw)
                for k in ti.static(range(NC)):
                    ti.atomic_max(scan[0], radius[i] - (p - corner_p[k]).norm())

    @ti.kernel
    def export_frame(p_out: ti.types.ndarray(), v_out: ti.types.ndarray(), present_out: ti.types.ndarray(),
                     coll_out: ti.types.ndarray(), reins_out: ti.types.ndarray(), counts_out: ti.types.ndarray()):
        """Copy the synchronised per-disk state and the event counts out and reset the
        since-counters (one launch)."""
        for k in ti.static(range(ev.N_COUNTS)):
            counts_out[k] = counts[k]
        ti.loop_config(serialize=SER)
        for i in range(dims.n[None]):
            for d in ti.static(range(2)):
                p_out[i, d] = pos[i][d]
                v_out[i, d] = vel[i][d]
            present_out[i] = present[i]
            coll_out[i] = coll_since[i]
            reins_out[i] = reins_since[i]
            coll_since[i] = 0
            reins_since[i] = 0

    return SimpleNamespace(run_events=run_events, prepare_all=prepare_all, predict_listed=predict_listed,
                           calendar_listed=calendar_listed, scan_state=scan_state, export_frame=export_frame)
