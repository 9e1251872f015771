"""Time integration (numba): velocity Verlet translation, symplectic rigid-body rotation.

Translation: velocity Verlet (kick ``dt/2`` - drift ``dt`` - forces - kick ``dt/2``);
contact dashpots and friction see the half-step velocities.

Rotation: the state is the orientation quaternion ``q`` (w, x, y, z; body to lab) and
the angular momentum in the body (principal) frame ``L_b``; ``omega_b = L_b / I``
with the full principal inertia ``I = (I1, I2, I3)``.  Torques kick the angular
momentum by ``dt/2`` before and after the free rotation, which is split into exact
rotations about single principal axes (Dullweber, Leimkuhler & McLachlan 1997;
the NO_SQUISH scheme of Miller et al. 2002): the sub-flow of ``L_k^2 / 2 I_k`` turns
the body by ``phi = h L_k / I_k`` about its axis k and ``L_b`` by ``-phi``.  The
symmetric sequence 3,2,1,2,3 (half, half, full, half, half) is second order and
symplectic, composed three times (Yoshida 1990) into a fourth-order step for
non-spherical bodies; each sub-rotation conserves the lab angular momentum exactly
and the energy error stays bounded without drift.  Bodies with ``I1 = I2 = I3`` are
rotated exactly about ``omega`` in one go.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..rotations import quat_matrix_entries_nb
from .broadphase import min_image
from .contact import pair_forces, wall_forces_one

_Y1 = 1.0 / (2.0 - 2.0 ** (1.0 / 3.0))
_Y0 = 1.0 - 2.0 * _Y1


@njit(cache=True, inline="always")
def _qmul_axis(q, k, phi):
    """q <- q (x) (cos(phi/2), sin(phi/2) e_k)."""
    c = math.cos(0.5 * phi)
    s = math.sin(0.5 * phi)
    w, x, y, z = q[0], q[1], q[2], q[3]
    if k == 0:
        q[0] = c * w - s * x
        q[1] = c * x + s * w
        q[2] = c * y + s * z
        q[3] = c * z - s * y
    elif k == 1:
        q[0] = c * w - s * y
        q[1] = c * x - s * z
        q[2] = c * y + s * w
        q[3] = c * z + s * x
    else:
        q[0] = c * w - s * z
        q[1] = c * x + s * y
        q[2] = c * y - s * x
        q[3] = c * z + s * w


@njit(cache=True, inline="always")
def _sub_rotate(q, L, I, k, h):
    phi = h * L[k] / I[k]
    c = math.cos(phi)
    s = math.sin(phi)
    if k == 0:
        a, b = L[1], L[2]
        L[1] = c * a + s * b
        L[2] = -s * a + c * b
    elif k == 1:
        a, b = L[2], L[0]
        L[2] = c * a + s * b
        L[0] = -s * a + c * b
    else:
        a, b = L[0], L[1]
        L[0] = c * a + s * b
        L[1] = -s * a + c * b
    _qmul_axis(q, k, phi)


@njit(cache=True)
def _strang(q, L, I, h):
    _sub_rotate(q, L, I, 2, 0.5 * h)
    _sub_rotate(q, L, I, 1, 0.5 * h)
    _sub_rotate(q, L, I, 0, h)
    _sub_rotate(q, L, I, 1, 0.5 * h)
    _sub_rotate(q, L, I, 2, 0.5 * h)


@njit(cache=True)
def free_rotate(q, L, I, h, iso):
    """Advance a free rigid body (quaternion q, body angular momentum L) by h in place."""
    if iso:
        wx = L[0] / I[0]
        wy = L[1] / I[1]
        wz = L[2] / I[2]
        wm = math.sqrt(wx * wx + wy * wy + wz * wz)
        if wm > 0.0:
            th = wm * h
            c = math.cos(0.5 * th)
            s = math.sin(0.5 * th) / wm
            bx, by, bz = s * wx, s * wy, s * wz
            w0, x0, y0, z0 = q[0], q[1], q[2], q[3]
            q[0] = w0 * c - x0 * bx - y0 * by - z0 * bz
            q[1] = w0 * bx + c * x0 + (y0 * bz - z0 * by)
            q[2] = w0 * by + c * y0 + (z0 * bx - x0 * bz)
            q[3] = w0 * bz + c * z0 + (x0 * by - y0 * bx)
    else:
        _strang(q, L, I, _Y1 * h)
        _strang(q, L, I, _Y0 * h)
        _strang(q, L, I, _Y1 * h)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for c in range(4):
        q[c] /= n


@njit(cache=True, inline="always")
def _omega_lab(q, L, I, w):
    R = quat_matrix_entries_nb(q[0], q[1], q[2], q[3])
    bx = L[0] / I[0]
    by = L[1] / I[1]
    bz = L[2] / I[2]
    w[0] = R[0] * bx + R[1] * by + R[2] * bz
    w[1] = R[3] * bx + R[4] * by + R[5] * bz
    w[2] = R[6] * bx + R[7] * by + R[8] * bz


@njit(cache=True, inline="always")
def _kick_L(q, L, T, h):
    R = quat_matrix_entries_nb(q[0], q[1], q[2], q[3])
    L[0] += h * (R[0] * T[0] + R[3] * T[1] + R[6] * T[2])
    L[1] += h * (R[1] * T[0] + R[4] * T[1] + R[7] * T[2])
    L[2] += h * (R[2] * T[0] + R[5] * T[1] + R[8] * T[2])


@njit(cache=True, parallel=True)
def first_half(bodies, frame, params):
    """Kick dt/2, drift dt, free rotation dt of every body (:class:`Bodies`).

    Returns (largest squared displacement since the last pair-list build, work of
    gravity and of the external forces over dt)."""
    x = bodies.pos
    v = bodies.vel
    Lb = bodies.ang_mom_b
    q = bodies.quat
    w = bodies.omega
    F = bodies.force
    T = bodies.torque
    mass = bodies.mass
    inertia = bodies.inertia
    iso = bodies.iso
    xref = bodies.pos_ref
    Fext = bodies.f_ext
    Text = bodies.t_ext
    lo = frame.lo
    length = frame.length
    periodic = frame.periodic
    N = x.shape[0]
    dt = params.dt
    g0, g1, g2 = params.gx, params.gy, params.gz
    disp2 = np.zeros(N)
    work = 0.0
    asleep = bodies.asleep
    for i in prange(N):
        if asleep[i]:  # held fixed: not moved (its displacement since the list build still counts)
            dd = 0.0
            for a in range(3):
                e = min_image(x[i, a] - xref[i, a], length[a], periodic[a])
                dd += e * e
            disp2[i] = dd
            continue
        im = 0.5 * dt / mass[i]
        for a in range(3):
            v[i, a] += im * F[i, a]
        _kick_L(q[i], Lb[i], T[i], 0.5 * dt)
        dd = 0.0
        for a in range(3):
            x[i, a] += dt * v[i, a]
            if periodic[a]:
                x[i, a] = lo[a] + (x[i, a] - lo[a]) - length[a] * math.floor((x[i, a] - lo[a]) / length[a])
            e = min_image(x[i, a] - xref[i, a], length[a], periodic[a])
            dd += e * e
        disp2[i] = dd
        free_rotate(q[i], Lb[i], inertia[i], dt, iso[i])
        _omega_lab(q[i], Lb[i], inertia[i], w[i])
        work += dt * ((mass[i] * g0 + Fext[i, 0]) * v[i, 0] + (mass[i] * g1 + Fext[i, 1]) * v[i, 1]
                      + (mass[i] * g2 + Fext[i, 2]) * v[i, 2]
                      + Text[i, 0] * w[i, 0] + Text[i, 1] * w[i, 1] + Text[i, 2] * w[i, 2])
    m = 0.0
    for i in range(N):
        if disp2[i] > m:
            m = disp2[i]
    return m, work


@njit(cache=True, parallel=True)
def second_half(bodies, pairs, walls, params, shapes):
    """Sum the pair (:class:`Pairs`), wall (:class:`Walls`), gravity and external
    forces on every body, then kick dt/2.

    Returns the number of bodies whose state (position, velocity, angular momentum,
    orientation) is no longer finite after the kick (a sum of ten numbers per body:
    0 almost always, see :meth:`lbdem.dem.simulation.Simulation.check_finite`)."""
    x = bodies.pos
    v = bodies.vel
    Lb = bodies.ang_mom_b
    q = bodies.quat
    w = bodies.omega
    F = bodies.force
    T = bodies.torque
    mass = bodies.mass
    inertia = bodies.inertia
    nev = bodies.node_evals
    Fext = bodies.f_ext
    Text = bodies.t_ext
    start = pairs.start
    tstart = pairs.tstart
    tpair = pairs.tpair
    pF = pairs.force
    pTi = pairs.torque_i
    pTj = pairs.torque_j
    N = x.shape[0]
    dt = params.dt
    g0, g1, g2 = params.gx, params.gy, params.gz
    asleep = bodies.asleep
    scratch = np.empty((N, 6))
    nbad = 0
    for a in prange(N):
        if asleep[a]:  # held fixed: no forces summed, no kick
            for c in range(3):
                F[a, c] = 0.0
                T[a, c] = 0.0
            continue
        fx = mass[a] * g0 + Fext[a, 0]
        fy = mass[a] * g1 + Fext[a, 1]
        fz = mass[a] * g2 + Fext[a, 2]
        tx = Text[a, 0]
        ty = Text[a, 1]
        tz = Text[a, 2]
        for p in range(start[a], start[a + 1]):
            fx += pF[p, 0]
            fy += pF[p, 1]
            fz += pF[p, 2]
            tx += pTi[p, 0]
            ty += pTi[p, 1]
            tz += pTi[p, 2]
        for m in range(tstart[a], tstart[a + 1]):
            p = tpair[m]
            fx -= pF[p, 0]
            fy -= pF[p, 1]
            fz -= pF[p, 2]
            tx += pTj[p, 0]
            ty += pTj[p, 1]
            tz += pTj[p, 2]
        wl = wall_forces_one(a, bodies, walls, params, shapes, scratch[a])
        nev[a] += wl.nevals
        F[a, 0] = fx + wl.fx
        F[a, 1] = fy + wl.fy
        F[a, 2] = fz + wl.fz
        T[a, 0] = tx + wl.tx
        T[a, 1] = ty + wl.ty
        T[a, 2] = tz + wl.tz
        im = 0.5 * dt / mass[a]
        for c in range(3):
            v[a, c] += im * F[a, c]
        _kick_L(q[a], Lb[a], T[a], 0.5 * dt)
        _omega_lab(q[a], Lb[a], inertia[a], w[a])
        # NaN/Inf guard: any non-finite force, torque or state ends here
        if not math.isfinite(x[a, 0] + x[a, 1] + x[a, 2] + v[a, 0] + v[a, 1] + v[a, 2]
                             + Lb[a, 0] + Lb[a, 1] + Lb[a, 2] + q[a, 0]):
            nbad += 1
    return nbad


@njit(cache=True)
def advance(nsteps, skip_first, half_skin2, bodies, pairs, walls, frame, params, shapes):
    """Run up to ``nsteps`` steps.

    Parameters
    ----------
    nsteps : int
    skip_first : bool
        Start with the force evaluation (the drift of the step was done by the call
        that stopped for a rebuild).
    half_skin2 : float
        Squared half skin, m^2: the rebuild threshold of the displacements.
    bodies, pairs, walls, frame, params, shapes : Bodies, Pairs, Walls, Frame, Params, ShapeTable

    Returns
    -------
    ``(steps_done, need_rebuild, work, n_bad)``: when a body has moved more than half
    the skin since the last pair-list build, the step stops after its drift with
    ``need_rebuild = True``; the caller rebuilds and calls again with
    ``skip_first = True`` to finish that step.  ``work``: of gravity and the external
    forces, J.  ``n_bad > 0``: the last step done left that many bodies with a
    non-finite state (the run stops there).
    """
    done = 0
    work = 0.0
    first = skip_first
    while done < nsteps:
        if not first:
            m2, wk = first_half(bodies, frame, params)
            work += wk
            if m2 > half_skin2:
                return done, True, work, 0
        first = False
        pair_forces(bodies, pairs, frame, params, shapes)
        nbad = second_half(bodies, pairs, walls, params, shapes)
        done += 1
        if nbad > 0:
            return done, False, work, nbad
    return done, False, work, 0

