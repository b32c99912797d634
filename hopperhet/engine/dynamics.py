"""Free flight: where a disk is at time t, on its parabola from its local time.

    r(t) = r_i + v_i (t - t_i) - (1/2) g (t - t_i)^2 e_y,    v(t) = v_i - g (t - t_i) e_y

Disks are advanced lazily: only the disks an event touches are moved to the event time
(``advance``); every other disk keeps its (r_i, v_i, t_i) until then.
"""
from types import SimpleNamespace

import taichi as ti


def build(e) -> SimpleNamespace:
    """The free-flight ``ti.func``s over engine ``e``'s fields: grav, position_at, velocity_at,
    advance, kinetic (gravity compiled in only when the scene has it)."""
    GRAV = e.features.gravity
    pos, vel, t_loc, mass, par = e.pos, e.vel, e.t_loc, e.mass, e.par

    @ti.func
    def grav():
        G = 0.0
        if ti.static(GRAV):
            G = par.gravity[None]
        return G

    @ti.func
    def position_at(i, t):
        dt = t - t_loc[i]
        p = pos[i] + vel[i] * dt
        if ti.static(GRAV):
            p[1] -= 0.5 * par.gravity[None] * dt * dt
        return p

    @ti.func
    def velocity_at(i, t):
        v = vel[i]
        if ti.static(GRAV):
            v[1] -= par.gravity[None] * (t - t_loc[i])
        return v

    @ti.func
    def advance(i, t):
        p = position_at(i, t)
        v = velocity_at(i, t)
        pos[i] = p
        vel[i] = v
        t_loc[i] = t

    @ti.func
    def kinetic(i):
        return 0.5 * mass[i] * vel[i].dot(vel[i])

    return SimpleNamespace(grav=grav, position_at=position_at, velocity_at=velocity_at, advance=advance,
                           kinetic=kinetic)
