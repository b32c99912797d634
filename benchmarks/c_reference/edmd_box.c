/* edmd_box.c -- plain-C reference of hopperhet's event-driven engine, box scene only.
 *
 * A benchmark reference, not part of hopperhet: it runs EXACTLY the algorithm of
 * hopperhet/engine/ (``run_events``, ``predict``, ``prepare_all`` of kernels.py, assembled from
 * events/pair.py, wall.py and cell.py since the split into event families, which changed no
 * operation; as of commit cbb5e0c, or dd79a96 with SELECTS=0, below) on the same data
 * layout as the Taichi fields, in the same floating-point operation order, so that its
 * event rate says what the algorithm itself costs on this machine without Taichi.
 * benchmarks/bench_c_reference.py builds it and writes its input from hopperhet.
 *
 * Build (the flags the benchmark uses):
 *   gcc -std=c99 -O3 -march=native -fno-fast-math -ffp-contract=off -DGRAVITY=1 -DINELASTIC=1 \
 *       [-DK_N=.. -DK_P=.. -DK_NCX=.. -DK_NCY=.. -DK_CAP=..] [-DSELECTS=0] [-DVALIDATE=1] \
 *       edmd_box.c -lm
 * GRAVITY / INELASTIC are the compile-time features of engine.py's ``Features`` (no gravity
 * arithmetic without gravity, no inelastic branch when every restitution is 1).  The K_*
 * macros bake the sizes in as Taichi does (N, P, NCX, NCY, CAP are Python constants in
 * ``kernels.build``); without them they are read from the file.  VALIDATE=1 adds a
 * momentum check to every pair collision (slower; never used for timing).
 *
 * Taichi's ``and`` / ``or`` do not short-circuit (ti.init's short_circuit_operators is False by
 * default: both sides are evaluated and combined bitwise), so they are written ``&`` / ``|`` here
 * (with SELECTS=0 both gcc 12 and LLVM keep the branches of ``settle``).  coll_since
 * and, when inelastic, dissipated are kept as ``run_events`` keeps them (a store, a few flops).
 *
 * Usage: edmd_box INPUT EVENTS [--check] [--final FILE]
 *   --check        after the run: overlap scan of the state at the clock, cell-list and
 *                  calendar consistency (JSON field "check")
 *   --final FILE   write pos [N][2], vel [N][2] (f64, advanced to the final clock) and
 *                  ncoll [N] (i64), raw, for a bitwise comparison with hopperhet
 * Output: one JSON line on stdout.
 *
 * INPUT format (little-endian, written by bench_c_reference.py:write_c_input):
 *   char[8]    magic "EDMDBOX1"
 *   int64[16]  N, P, ncx, ncy, cap, n_walls, gravity_on, inelastic_on, zeno_events, zero_run,
 *              0 x 6 (reserved)
 *   f64[16]    lo_x, lo_y, hi_x, hi_y, cell_w, cell_h, gravity, mu, mu_wall, e_wall, v_cut,
 *              v_min_wall, v_min_pair, t (start time), max_overlap (start value), 0 (reserved)
 *   f64[n_walls][7]  point x, y, normal x, y, direction x, y, bounded (0 or 1)
 *   f64 pos[N][2], f64 vel[N][2], f64 radius[N], f64 mass[N], i64 ncoll[N], i32 present[N]
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#ifndef GRAVITY
#define GRAVITY 1
#endif
#ifndef INELASTIC
#define INELASTIC 1
#endif
#ifndef VALIDATE
#define VALIDATE 0
#endif
/* SELECTS=1 (default): engine.py as of commit cbb5e0c, which took the coin-toss branches out of
 * the hot path: ``settle`` with selects, the pair scan with one rarely passed test
 * ``(j != i) & (C <= -2 b best)`` (for b >= 0 it passes only on a receding round-off overlap,
 * whose contact time is inf), the x cell exit with selects; and the pair scan's exact ties to the
 * partner of lower identity, as the engine breaks them since the disks can be sorted.  SELECTS=0: engine.py as of dd79a96,
 * the same events bit for bit through nested branches (j != i, then b < 0, then the pruning
 * test; settle and the x exit branch).  Both are timed by the benchmark. */
#ifndef SELECTS
#define SELECTS 1
#endif
#define NW 4 /* the box: four unbounded walls (Features.n_walls, a static loop in Taichi) */

#ifdef K_NCX /* sizes baked in, as in the Taichi kernels */
#define NN K_N
#define NP K_P
#define NCX K_NCX
#define NCY K_NCY
#define CAP K_CAP
#else
static int NN, NP, NCX, NCY, CAP;
#endif

/* events.py */
enum { EV_NONE = 0, EV_PAIR = 1, EV_WALL = 2, EV_CORNER = 3, EV_CELL = 4, EV_OUTLET = 5, EV_STALE = 6, N_COUNTS = 10 };
enum { OK = 0, ERR_CELL_OVERFLOW = 1, ERR_NAN = 2, ERR_NEGATIVE_TIME = 3, ERR_ZENO = 4 };
#define INF (1.0 / 0.0)

/* ------------------------------------------------------------------ state (EventEngine._allocate) */
#ifdef K_NCX /* static arrays: fixed addresses, as Taichi's fields in its one root buffer */
#define FIELD(type, name, count) static type name[count]
#define ALLOC(name, count) ((void)(count))
#else
#define FIELD(type, name, count) static type *name
#define ALLOC(name, count) (name = xalloc((size_t)(count), sizeof *name))
#endif
typedef double vec2[2];
FIELD(vec2, pos, NN); FIELD(vec2, vel, NN); FIELD(double, t_loc, NN); FIELD(double, radius, NN);
FIELD(double, mass, NN); FIELD(int32_t, present, NN); FIELD(int64_t, ncoll, NN); FIELD(int64_t, coll_since, NN);
FIELD(double, ev_time, NN); FIELD(int32_t, ev_kind, NN); FIELD(int32_t, ev_partner, NN);
FIELD(int64_t, ev_pcount, NN); FIELD(int32_t, tree, 2 * NP); FIELD(double, tree_t, 2 * NP);
FIELD(int32_t, cell_count, NCX * NCY); FIELD(int32_t, cell_list, NCX * NCY * CAP);
FIELD(int32_t, disk_cell, NN); FIELD(int32_t, disk_slot, NN);
static double wall_p[NW][2], wall_n[NW][2], wall_u[NW][2];
static int32_t wall_b[NW];
/* the runtime parameters of engine.py (engine.RUNTIME_PARAMETERS) */
static double LOX, LOY, HIX, HIY, CW, CH, MU, MUW, EW, VC, VMIN, VMINP;
#if GRAVITY
static double G;
#else
#define G 0.0 /* grav() of engine.py: a compile-time zero */
#endif
static double clock_t0, sim_clock, max_overlap, dissipated;
static int64_t zero_run, ZENO, counts[N_COUNTS];
static int status[4]; /* code, disk, partner, kind */
#if VALIDATE
static double max_momentum_err; /* largest |dp| / (|m_i v_i| + |m_j v_j|) over pair collisions */
#endif

static inline double dmax(double a, double b) { return a > b ? a : b; }

/* engine.py: fail */
static void fail(int code, int i, int j, int kind) {
    if (status[0] == 0) { status[0] = code; status[1] = i; status[2] = j; status[3] = kind; }
}

/* roots.py: quadratic_first_root -- first tau >= 0 where A tau^2 + B tau + C reaches 0 while decreasing */
static inline double quadratic_first_root(double A, double B, double C) {
    double tau = INF;
    if ((C <= 0.0) & (B < 0.0)) {
        tau = 0.0;
    } else if (A == 0.0) {
        if (B < 0.0) tau = -C / B;
    } else {
        double disc = B * B - 4.0 * A * C;
        if (A > 0.0) {
            if ((B < 0.0) & (disc >= 0.0)) tau = 2.0 * C / (sqrt(disc) - B);
        } else {
            if (disc < 0.0) tau = -B / (2.0 * A); /* stays in contact: collide where it turns back */
            else if (B < 0.0) tau = 2.0 * C / (sqrt(disc) - B);
            else tau = (B + sqrt(disc)) / (-2.0 * A);
        }
    }
    return tau;
}

/* engine.py: position_at, velocity_at, advance, kinetic */
static inline void position_at(int i, double t, double p[2]) {
    double dt = t - t_loc[i];
    p[0] = pos[i][0] + vel[i][0] * dt;
    p[1] = pos[i][1] + vel[i][1] * dt;
#if GRAVITY
    p[1] -= 0.5 * G * dt * dt;
#endif
}
static inline void velocity_at(int i, double t, double v[2]) {
    v[0] = vel[i][0];
    v[1] = vel[i][1];
#if GRAVITY
    v[1] -= G * (t - t_loc[i]);
#else
    (void)t;
#endif
}
static inline void advance(int i, double t) {
    double p[2], v[2];
    position_at(i, t, p);
    velocity_at(i, t, v);
    pos[i][0] = p[0]; pos[i][1] = p[1];
    vel[i][0] = v[0]; vel[i][1] = v[1];
    t_loc[i] = t;
}
#if INELASTIC
static inline double kinetic(int i) { return 0.5 * mass[i] * (vel[i][0] * vel[i][0] + vel[i][1] * vel[i][1]); }
#endif

/* engine.py: cell_of, cell_insert, cell_remove */
static inline int cell_of(const double p[2]) {
    int cx = (int)floor((p[0] - LOX) / CW);
    int cy = (int)floor((p[1] - LOY) / CH);
    cx = cx < 0 ? 0 : cx; cx = cx < NCX - 1 ? cx : NCX - 1;
    cy = cy < 0 ? 0 : cy; cy = cy < NCY - 1 ? cy : NCY - 1;
    return cy * NCX + cx;
}
static inline void cell_insert(int i, int c) {
    int k = cell_count[c];
    if (k >= CAP) {
        fail(ERR_CELL_OVERFLOW, i, c, 0);
    } else {
        cell_list[(int64_t)c * CAP + k] = i;
        disk_slot[i] = k;
        disk_cell[i] = c;
        cell_count[c] = k + 1;
    }
}
static inline void cell_remove(int i) {
    int c = disk_cell[i], s = disk_slot[i];
    int last = cell_count[c] - 1;
    int m = cell_list[(int64_t)c * CAP + last];
    cell_list[(int64_t)c * CAP + s] = m;
    disk_slot[m] = s;
    cell_count[c] = last;
    disk_cell[i] = -1;
}

/* engine.py: settle -- node k takes the earlier of its children (ties to the lower disk index) */
static inline void settle(int k) {
    int a = tree[2 * k], b = tree[2 * k + 1];
    double ta = tree_t[2 * k], tb = tree_t[2 * k + 1];
#if SELECTS
    int take_b = (b >= 0) & ((a < 0) | (tb < ta) | ((tb == ta) & (b < a)));
    tree[k] = take_b ? b : a;
    tree_t[k] = take_b ? tb : ta;
#else
    if ((b >= 0) & ((a < 0) | (tb < ta) | ((tb == ta) & (b < a)))) { tree[k] = b; tree_t[k] = tb; }
    else { tree[k] = a; tree_t[k] = ta; }
#endif
}
/* engine.py: tree_update -- replay disk i's path to the root; stop where the winner no longer changes */
static inline void tree_update(int i) {
    int leaf = NP + i;
    tree_t[leaf] = ev_time[i];
    for (int k = leaf >> 1; k >= 1; k >>= 1) {
        int w0 = tree[k];
        double t0 = tree_t[k];
        settle(k);
        if ((tree[k] == w0) & (tree_t[k] == t0) & (w0 != i)) break;
    }
}

/* prediction.py: cell_exit_time -- (tau, direction 0 -x, 1 +x, 2 -y, 3 +y) */
static inline double cell_exit_time(const double r[2], const double v[2], const double lo[2], const double hi[2],
                                    int *direction) {
#if SELECTS /* x: ti.select evaluates both operands; an infinite bound gives an inf time */
    int left = v[0] < 0.0;
    double speed = left ? -v[0] : v[0];
    double gap = left ? dmax(r[0] - lo[0], 0.0) : dmax(hi[0] - r[0], 0.0);
    double q = gap / speed;
    double best = speed > 0.0 ? q : INF;
    *direction = left ? 0 : 1;
#else
    double best = INF;
    *direction = -1;
    if ((v[0] < 0.0) & (lo[0] > -INF)) { best = dmax(r[0] - lo[0], 0.0) / -v[0]; *direction = 0; }
    else if ((v[0] > 0.0) & (hi[0] < INF)) { best = dmax(hi[0] - r[0], 0.0) / v[0]; *direction = 1; }
#endif
    if (lo[1] > -INF) {
        double t = quadratic_first_root(-0.5 * G, v[1], r[1] - lo[1]);
        if (t < best) { best = t; *direction = 2; }
    }
    if (hi[1] < INF) {
        double t = quadratic_first_root(0.5 * G, -v[1], hi[1] - r[1]);
        if (t < best) { best = t; *direction = 3; }
    }
    return best;
}

/* prediction.py: wall_contact_time -- disk touches the wall line n.(x - p0) = 0 from its inner side */
static inline double wall_contact_time(const double r[2], const double v[2], double R, int w) {
    const double *p0 = wall_p[w], *n = wall_n[w], *u = wall_u[w];
    double tau = quadratic_first_root(-0.5 * G * n[1], n[0] * v[0] + n[1] * v[1],
                                      (n[0] * (r[0] - p0[0]) + n[1] * (r[1] - p0[1])) - R);
    if ((wall_b[w] != 0) & (tau < INF)) {
        double rc[2] = {r[0] + v[0] * tau, r[1] + v[1] * tau};
        rc[1] -= 0.5 * G * tau * tau;
        if ((rc[0] - p0[0]) * u[0] + (rc[1] - p0[1]) * u[1] < 0.0) tau = INF;
    }
    return tau;
}

/* engine.py: predict -- earliest event of disk i from time t (cell exit, walls, then the 3x3 pair scan) */
static void predict(int i, double t) {
    double best = INF;
    int kind = EV_NONE, partner = -1;
    int64_t pcount = 0;
    if (present[i] != 0) {
        double r[2], v[2];
        position_at(i, t, r);
        velocity_at(i, t, v);
        double R = radius[i];
        int c = disk_cell[i], cx = c % NCX, cy = c / NCX;
        double lo[2] = {-INF, -INF}, hi[2] = {INF, INF};
        if (cx > 0) lo[0] = LOX + cx * CW;
        if (cx < NCX - 1) hi[0] = LOX + (cx + 1) * CW;
        if (cy > 0) lo[1] = LOY + cy * CH;
        if (cy < NCY - 1) hi[1] = LOY + (cy + 1) * CH;
        int dir;
        double ce = cell_exit_time(r, v, lo, hi, &dir);
        if (ce < best) { best = ce; kind = EV_CELL; partner = dir; }
        /* a wall farther than the disk can travel before its cell exit cannot come first */
        double reach = INF;
        if (best < INF) {
#if GRAVITY
            reach = sqrt(v[0] * v[0] + v[1] * v[1]) * best + 0.5 * G * best * best;
#else
            reach = sqrt(v[0] * v[0] + v[1] * v[1]) * best;
#endif
        }
        for (int w = 0; w < NW; w++) {
            if (wall_n[w][0] * (r[0] - wall_p[w][0]) + wall_n[w][1] * (r[1] - wall_p[w][1]) - R <= reach) {
                double tw = wall_contact_time(r, v, R, w);
                if (tw < best) { best = tw; kind = EV_WALL; partner = w; }
            }
        }
        /* no corners, no outlet in the box */
        for (int dy = -1; dy <= 1; dy++) { /* ti.static loops: unrolled, rows from the bottom */
            int ny = cy + dy;
            if ((0 <= ny) & (ny < NCY)) {
                for (int dx = -1; dx <= 1; dx++) {
                    int nx = cx + dx;
                    if ((0 <= nx) & (nx < NCX)) {
                        int cc = ny * NCX + nx;
                        const int32_t *list = cell_list + (int64_t)cc * CAP;
                        for (int s = 0, m = cell_count[cc]; s < m; s++) {
                            int j = list[s];
#if !SELECTS
                            if (j == i) continue;
#endif
                            double pj[2], vj[2];
                            position_at(j, t, pj);
                            velocity_at(j, t, vj);
                            double dr[2] = {r[0] - pj[0], r[1] - pj[1]}, dv[2] = {v[0] - vj[0], v[1] - vj[1]};
                            double b = dr[0] * dv[0] + dr[1] * dv[1];
                            double sigma = R + radius[j];
                            double drr = dr[0] * dr[0] + dr[1] * dr[1];
                            /* an approaching pair (b < 0) collides no sooner than C / (-2b)
                             * (C = |dr|^2 - sigma^2): skip those that cannot win */
#if SELECTS
                            /* <=: a partner that can only tie the best is still looked at, for the tie rule */
                            if ((j != i) & (drr - sigma * sigma <= -2.0 * b * best)) {
#else
                            if (b < 0.0 && drr - sigma * sigma < -2.0 * b * best) { /* nested ifs */
#endif
                                /* prediction.py: pair_contact_time */
                                double tp = quadratic_first_root(dv[0] * dv[0] + dv[1] * dv[1], 2.0 * b,
                                                                 drr - sigma * sigma);
                                /* an exact tie between partners: the lower identity (the place: no sort here) */
                                int better = (tp < best) | ((tp == best) & (kind == EV_PAIR) & (j < partner));
                                if (better) { best = tp; kind = EV_PAIR; partner = j; pcount = ncoll[j]; }
                            }
                        }
                    }
                }
            }
        }
    }
    ev_time[i] = t + best;
    ev_kind[i] = kind;
    ev_partner[i] = partner;
    ev_pcount[i] = pcount;
}

/* collision.py: pair_velocities (momentum conserving, with the v_min_pair separation guard) */
static inline void pair_velocities(double vi[2], double vj[2], double mi, double mj, const double n[2]) {
    double u = -((vi[0] - vj[0]) * n[0] + (vi[1] - vj[1]) * n[1]);
    double e = 1.0;
#if INELASTIC
    if (u >= VC) e = MU;
#endif
    double k = (1.0 + e) * u / (mi + mj);
    double a[2] = {vi[0] + (k * mj) * n[0], vi[1] + (k * mj) * n[1]};
    double b[2] = {vj[0] - (k * mi) * n[0], vj[1] - (k * mi) * n[1]};
    double s = (a[0] - b[0]) * n[0] + (a[1] - b[1]) * n[1]; /* separation speed after the collision */
    if (s < VMINP) {
        double kk = (VMINP - s) / (mi + mj);
        a[0] += (kk * mj) * n[0]; a[1] += (kk * mj) * n[1];
        b[0] -= (kk * mi) * n[0]; b[1] -= (kk * mi) * n[1];
    }
    vi[0] = a[0]; vi[1] = a[1]; vj[0] = b[0]; vj[1] = b[1];
}

/* collision.py: wall_velocity (inward unit normal n) */
static inline void wall_velocity(double v[2], const double n[2]) {
    double vn = v[0] * n[0] + v[1] * n[1];
    double out[2] = {v[0] - (2.0 * vn) * n[0], v[1] - (2.0 * vn) * n[1]};
#if INELASTIC
    if (-vn >= VC) {
        double vt[2] = {v[0] - vn * n[0], v[1] - vn * n[1]};
        out[0] = MUW * vt[0] - (EW * vn) * n[0];
        out[1] = MUW * vt[1] - (EW * vn) * n[1];
    }
#endif
    double vn_out = out[0] * n[0] + out[1] * n[1];
    if (vn_out < VMIN) { out[0] += (VMIN - vn_out) * n[0]; out[1] += (VMIN - vn_out) * n[1]; }
    v[0] = out[0]; v[1] = out[1];
}

/* engine.py: run_events -- the serialized event loop, box events only (pair, wall, cell) */
static int64_t run_events(double t_stop, int64_t max_events) {
    int64_t n = 0;
    while ((n < max_events) & (status[0] == 0)) {
        int i = tree[1];
        double t = ev_time[i];
        if (t != t) { fail(ERR_NAN, i, ev_partner[i], ev_kind[i]); break; }
        if (!(t < t_stop)) break;
        if (t < sim_clock) { fail(ERR_NEGATIVE_TIME, i, ev_partner[i], ev_kind[i]); break; }
        if (t == sim_clock) {
            zero_run += 1;
            if (zero_run > ZENO) { fail(ERR_ZENO, i, ev_partner[i], ev_kind[i]); break; }
        } else {
            zero_run = 0;
        }
        sim_clock = t;
        int kind = ev_kind[i], p = ev_partner[i], j = -1;
        if (kind == EV_PAIR) {
            if (ncoll[p] != ev_pcount[i]) {
                counts[EV_STALE] += 1;
            } else {
                advance(i, t);
                advance(p, t);
                double d[2] = {pos[i][0] - pos[p][0], pos[i][1] - pos[p][1]};
                double dist = sqrt(d[0] * d[0] + d[1] * d[1]);
                double sigma = radius[i] + radius[p];
                max_overlap = dmax(max_overlap, sigma - dist);
                double nrm[2] = {d[0] / dist, d[1] / dist};
#if INELASTIC
                double e0 = kinetic(i) + kinetic(p);
#endif
#if VALIDATE
                double mom0[2] = {mass[i] * vel[i][0] + mass[p] * vel[p][0], mass[i] * vel[i][1] + mass[p] * vel[p][1]};
#endif
                pair_velocities(vel[i], vel[p], mass[i], mass[p], nrm);
#if VALIDATE
                double scale = mass[i] * hypot(vel[i][0], vel[i][1]) + mass[p] * hypot(vel[p][0], vel[p][1]);
                double dpx = mass[i] * vel[i][0] + mass[p] * vel[p][0] - mom0[0];
                double dpy = mass[i] * vel[i][1] + mass[p] * vel[p][1] - mom0[1];
                if (scale > 0.0) max_momentum_err = dmax(max_momentum_err, hypot(dpx, dpy) / scale);
#endif
#if INELASTIC
                dissipated += e0 - kinetic(i) - kinetic(p);
#endif
                ncoll[i] += 1; ncoll[p] += 1;
                coll_since[i] += 1; coll_since[p] += 1;
                counts[EV_PAIR] += 1;
                j = p;
            }
        } else if (kind == EV_WALL) {
            advance(i, t);
            const double *nrm = wall_n[p];
            max_overlap = dmax(max_overlap, radius[i] - (nrm[0] * (pos[i][0] - wall_p[p][0]) + nrm[1] * (pos[i][1] - wall_p[p][1])));
#if INELASTIC
            double e0 = kinetic(i);
#endif
            wall_velocity(vel[i], nrm);
#if INELASTIC
            dissipated += e0 - kinetic(i);
#endif
            ncoll[i] += 1;
            coll_since[i] += 1;
            counts[EV_WALL] += 1;
        } else if (kind == EV_CELL) {
            int c = disk_cell[i], cx = c % NCX, cy = c / NCX;
            if (p == 0) cx -= 1;
            else if (p == 1) cx += 1;
            else if (p == 2) cy -= 1;
            else cy += 1;
            cell_remove(i);
            cell_insert(i, cy * NCX + cx);
            counts[EV_CELL] += 1;
        }
        n += 1;
        predict(i, t);
        tree_update(i);
        if (j >= 0) { predict(j, t); tree_update(j); }
    }
    return n;
}

/* engine.py: set_state + prepare_all -- cells rebuilt in disk order, every disk predicted, tree rebuilt */
static void prepare_all(double t) {
    for (int i = 0; i < NN; i++) t_loc[i] = t;
    sim_clock = t;
    for (int c = 0; c < NCX * NCY; c++) cell_count[c] = 0;
    for (int i = 0; i < NN; i++) {
        if (present[i] != 0) cell_insert(i, cell_of(pos[i]));
        else disk_cell[i] = -1;
    }
    for (int i = 0; i < NN; i++)
        if (status[0] == 0) predict(i, t);
    for (int k = 0; k < NP; k++) {
        tree[NP + k] = k < NN ? k : -1;
        tree_t[NP + k] = k < NN ? ev_time[k] : INF;
    }
    for (int m = 0; m < NP - 1; m++) settle(NP - 1 - m);
}

/* ------------------------------------------------------------------ input, checks, output */
static void *xalloc(size_t n, size_t size) {
    void *p = calloc(n ? n : 1, size);
    if (!p) { fprintf(stderr, "out of memory\n"); exit(3); }
    return p;
}
static void xread(void *p, size_t size, size_t n, FILE *f) {
    if (fread(p, size, n, f) != n) { fprintf(stderr, "short input file\n"); exit(3); }
}
#define REQUIRE(cond, msg) do { if (!(cond)) { fprintf(stderr, "input: %s\n", msg); exit(3); } } while (0)

static void load(const char *path) {
    FILE *f = fopen(path, "rb");
    REQUIRE(f, "cannot open the input file");
    char magic[8];
    int64_t h[16];
    double par[16];
    xread(magic, 1, 8, f);
    REQUIRE(memcmp(magic, "EDMDBOX1", 8) == 0, "bad magic");
    xread(h, 8, 16, f);
    xread(par, 8, 16, f);
#ifdef K_NCX
    REQUIRE(h[0] == NN && h[1] == NP && h[2] == NCX && h[3] == NCY && h[4] == CAP, "sizes differ from the compiled K_*");
#else
    NN = (int)h[0]; NP = (int)h[1]; NCX = (int)h[2]; NCY = (int)h[3]; CAP = (int)h[4];
#endif
    REQUIRE(h[5] == NW, "the box has four walls");
    REQUIRE(h[6] == GRAVITY && h[7] == INELASTIC, "features differ from the compiled GRAVITY / INELASTIC");
    ZENO = h[8]; zero_run = h[9];
    LOX = par[0]; LOY = par[1]; HIX = par[2]; HIY = par[3]; CW = par[4]; CH = par[5];
#if GRAVITY
    G = par[6];
#else
    REQUIRE(par[6] == 0.0, "gravity in a GRAVITY=0 build");
#endif
    MU = par[7]; MUW = par[8]; EW = par[9]; VC = par[10]; VMIN = par[11]; VMINP = par[12];
    clock_t0 = par[13]; max_overlap = par[14];
    for (int w = 0; w < NW; w++) {
        double x[7];
        xread(x, 8, 7, f);
        wall_p[w][0] = x[0]; wall_p[w][1] = x[1]; wall_n[w][0] = x[2]; wall_n[w][1] = x[3];
        wall_u[w][0] = x[4]; wall_u[w][1] = x[5]; wall_b[w] = x[6] != 0.0;
    }
    size_t n = (size_t)NN, C = (size_t)NCX * NCY;
    ALLOC(pos, n); ALLOC(vel, n); ALLOC(t_loc, n); ALLOC(radius, n); ALLOC(mass, n); ALLOC(present, n);
    ALLOC(ncoll, n); ALLOC(coll_since, n); ALLOC(ev_time, n); ALLOC(ev_kind, n); ALLOC(ev_partner, n);
    ALLOC(ev_pcount, n); ALLOC(tree, 2 * (size_t)NP); ALLOC(tree_t, 2 * (size_t)NP); ALLOC(cell_count, C);
    ALLOC(cell_list, C * CAP); ALLOC(disk_cell, n); ALLOC(disk_slot, n);
    xread(pos, 16, n, f); xread(vel, 16, n, f); xread(radius, 8, n, f); xread(mass, 8, n, f);
    xread(ncoll, 8, n, f); xread(present, 4, n, f);
    fclose(f);
}

/* --check: deepest overlap at the clock (3x3 scan, as scan_state), cell lists, calendar */
static void check(FILE *out) {
    double ov = -INF;
    int bad_cells = 0, bad_tree = 0, total = 0;
    double p[2], q[2];
    for (int c = 0; c < NCX * NCY; c++) {
        total += cell_count[c];
        for (int s = 0; s < cell_count[c]; s++) {
            int j = cell_list[(int64_t)c * CAP + s];
            bad_cells += disk_cell[j] != c || disk_slot[j] != s;
        }
    }
    for (int i = 0; i < NN; i++) {
        if (!present[i]) continue;
        position_at(i, sim_clock, p);
        int c = disk_cell[i], cx = c % NCX, cy = c / NCX; /* the centre lies in its cell (1e-9 slack) */
        double x0 = cx > 0 ? LOX + cx * CW : -INF, x1 = cx < NCX - 1 ? LOX + (cx + 1) * CW : INF;
        double y0 = cy > 0 ? LOY + cy * CH : -INF, y1 = cy < NCY - 1 ? LOY + (cy + 1) * CH : INF;
        bad_cells += p[0] < x0 - 1e-9 || p[0] > x1 + 1e-9 || p[1] < y0 - 1e-9 || p[1] > y1 + 1e-9;
        for (int dy = -1; dy <= 1; dy++)
            for (int dx = -1; dx <= 1; dx++) {
                int nx = cx + dx, ny = cy + dy;
                if (nx < 0 || nx >= NCX || ny < 0 || ny >= NCY) continue;
                for (int s = 0; s < cell_count[ny * NCX + nx]; s++) {
                    int j = cell_list[(int64_t)(ny * NCX + nx) * CAP + s];
                    if (j <= i) continue;
                    position_at(j, sim_clock, q);
                    ov = dmax(ov, radius[i] + radius[j] - hypot(p[0] - q[0], p[1] - q[1]));
                }
            }
        for (int w = 0; w < NW; w++)
            ov = dmax(ov, radius[i] - (wall_n[w][0] * (p[0] - wall_p[w][0]) + wall_n[w][1] * (p[1] - wall_p[w][1])));
    }
    int best = 0; /* the root must be the earliest event, ties to the lower index */
    for (int i = 1; i < NN; i++)
        if (ev_time[i] < ev_time[best]) best = i;
    bad_tree = tree[1] != best || ev_time[best] < sim_clock;
    fprintf(out, "\"check\": {\"overlap_at_clock\": %.17g, \"cell_errors\": %d, \"disks_in_cells\": %d, "
            "\"tree_errors\": %d", ov, bad_cells, total, bad_tree);
#if VALIDATE
    fprintf(out, ", \"max_pair_momentum_rel_err\": %.17g", max_momentum_err);
#endif
    fprintf(out, "}, ");
}

static double seconds(clockid_t id) {
    struct timespec ts;
    clock_gettime(id, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc < 3) { fprintf(stderr, "usage: %s INPUT EVENTS [--check] [--final FILE]\n", argv[0]); return 1; }
    int do_check = 0;
    const char *final_path = NULL;
    for (int a = 3; a < argc; a++) {
        if (strcmp(argv[a], "--check") == 0) do_check = 1;
        else if (strcmp(argv[a], "--final") == 0 && a + 1 < argc) final_path = argv[++a];
        else { fprintf(stderr, "unknown argument %s\n", argv[a]); return 1; }
    }
    int64_t events = (int64_t)atof(argv[2]);
    load(argv[1]);
    double p0 = seconds(CLOCK_MONOTONIC);
    prepare_all(clock_t0);
    double prep_s = seconds(CLOCK_MONOTONIC) - p0;
    int64_t c0[N_COUNTS];
    memcpy(c0, counts, sizeof counts);
    double w0 = seconds(CLOCK_MONOTONIC), u0 = seconds(CLOCK_PROCESS_CPUTIME_ID);
    int64_t ran = run_events(INF, events);
    double u1 = seconds(CLOCK_PROCESS_CPUTIME_ID), w1 = seconds(CLOCK_MONOTONIC);
    double wall = w1 - w0, cpu = u1 - u0;
    int64_t pair = counts[EV_PAIR] - c0[EV_PAIR], wallh = counts[EV_WALL] - c0[EV_WALL];
    int64_t cell = counts[EV_CELL] - c0[EV_CELL], stale = counts[EV_STALE] - c0[EV_STALE];
    printf("{\"events_run\": %lld, \"by_kind\": {\"pair\": %lld, \"wall\": %lld, \"cell\": %lld, \"stale\": %lld}, ",
           (long long)ran, (long long)pair, (long long)wallh, (long long)cell, (long long)stale);
    printf("\"status\": [%d, %d, %d, %d], \"prepare_s\": %.6g, \"wall_s\": %.9g, \"cpu_s\": %.9g, "
           "\"ns_per_event\": %.6g, \"events_per_s\": %.6g, \"collisions_per_cpu_s\": %.6g, ",
           status[0], status[1], status[2], status[3], prep_s, wall, cpu, ran ? 1e9 * wall / ran : 0.0,
           wall > 0 ? ran / wall : 0.0, cpu > 0 ? (pair + wallh) / cpu : 0.0);
    if (do_check) check(stdout);
    printf("\"clock_start\": %.17g, \"clock\": %.17g, \"max_overlap\": %.17g, \"dissipated\": %.17g, "
           "\"zero_run\": %lld, \"gravity\": %d, \"inelastic\": %d, \"selects\": %d, \"baked_sizes\": %d}\n",
           clock_t0, sim_clock, max_overlap, dissipated, (long long)zero_run, GRAVITY, INELASTIC, SELECTS,
#ifdef K_NCX
           1
#else
           0
#endif
    );
    if (final_path) {
        FILE *f = fopen(final_path, "wb");
        REQUIRE(f, "cannot write the --final file");
        vec2 *pv = xalloc((size_t)NN, sizeof *pv);
        for (int i = 0; i < NN; i++) position_at(i, sim_clock, pv[i]);
        fwrite(pv, 16, (size_t)NN, f);
        for (int i = 0; i < NN; i++) velocity_at(i, sim_clock, pv[i]);
        fwrite(pv, 16, (size_t)NN, f);
        fwrite(ncoll, 8, (size_t)NN, f);
        fclose(f);
        free(pv);
    }
    return status[0] != 0 ? 2 : 0;
}
