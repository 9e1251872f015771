"""Half-way moving bounce-back with a per-particle link list (issue 10: the fluid packing).

:func:`lbdem.coupling.kernels.bounce_back` finds every particle's fluid-solid links on the
fly at every LB step: it scans the particle's bounding box for its nodes and tests their
18 neighbours.  In a packing most grains rest where they were mapped (the fluid scene's
``engine.hold``), so their links do not change from one step to the next, and the scan
costs far more than the links themselves (a level-set grain of 12 voxels: a box of ~8000
nodes and ~900 own nodes x 18 neighbour tests for ~1500 links).

:func:`bounce_back_listed` keeps, per particle, the links of its last scan in the scan's
order (solid node, fluid node, direction, offsets in the box) and applies the bounce-back
from that list while the particle's links are *clean*: ``ldirty[p]`` is False.  The flag is
set by the mapping (:func:`lbdem.coupling.mapping.map_particles_links`) for every particle
whose lattice position or rotation changed and for every particle whose box (grown by one
node) holds a node whose owner changed (covered or uncovered, by any particle), and by the
engine whenever the owners are set from outside; a link (solid node of p, fluid neighbour)
can change only then.  The arithmetic and the order of the sums are those of
:func:`~lbdem.coupling.kernels.bounce_back` (same expressions, same link order), so the
forces, torques and populations are bitwise the same.

Half-way links only (``numerics.walls: interpolated`` keeps the scanning kernels).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..lbm import lattice
from .mapping import FLUID, SPHERE, _ext_index

CX = np.ascontiguousarray(lattice.C[:, 2]).astype(np.float64)
CY = np.ascontiguousarray(lattice.C[:, 1]).astype(np.float64)
CZ = np.ascontiguousarray(lattice.C[:, 0]).astype(np.float64)
IX = np.ascontiguousarray(lattice.C[:, 2])
IY = np.ascontiguousarray(lattice.C[:, 1])
IZ = np.ascontiguousarray(lattice.C[:, 0])
WQ = np.ascontiguousarray(lattice.W)
OPP = np.ascontiguousarray(lattice.OPP)


@njit(cache=True, inline="always")
def _link(f, N, swapped, ns, nf, q, rxn, ryn, rzn, Vx, Vy, Vz, Ox, Oy, Oz, acc):
    """One half-way moving bounce-back link (solid node ns, fluid node nf = ns + c_q);
    adds its momentum exchange force and torque to ``acc`` (fx, fy, fz, tx, ty, tz)."""
    i = OPP[q]
    cx = CX[i]
    cy = CY[i]
    cz = CZ[i]
    if swapped:
        src = q * N + nf
        dst = i * N + ns
    else:
        src = i * N + ns
        dst = q * N + nf
    gs = np.float64(f[src])
    rx = rxn + 0.5 * CX[q]
    ry = ryn + 0.5 * CY[q]
    rz = rzn + 0.5 * CZ[q]
    ubx = Vx + Oy * rz - Oz * ry
    uby = Vy + Oz * rx - Ox * rz
    ubz = Vz + Ox * ry - Oy * rx
    corr = 6.0 * WQ[i] * (cx * ubx + cy * uby + cz * ubz)
    gn = gs - corr
    f[dst] = gn
    fo = gs
    fn = gn
    s = fo + fn
    d = fo - fn
    dfx = cx * s - ubx * d
    dfy = cy * s - uby * d
    dfz = cz * s - ubz * d
    acc[0] += dfx
    acc[1] += dfy
    acc[2] += dfz
    acc[3] += ry * dfz - rz * dfy
    acc[4] += rz * dfx - rx * dfz
    acc[5] += rx * dfy - ry * dfx


@njit(cache=True)
def _particle(p, owner, periodic, X, box, kind, prm, f, N, swapped, V, Om, Fout, Tout, count,
              ldirty, off, cap, nlist, lk_ns, lk_nf, lk_q, lk_t):
    """Particle p's links: from its list when clean, else scanned (as
    :func:`lbdem.coupling.kernels._boundary_particle`, half-way) and listed when they fit."""
    x0, x1, y0, y1, z0, z1 = box[p, 0], box[p, 1], box[p, 2], box[p, 3], box[p, 4], box[p, 5]
    Vx, Vy, Vz = V[p, 0], V[p, 1], V[p, 2]
    Ox, Oy, Oz = Om[p, 0], Om[p, 1], Om[p, 2]
    acc = np.zeros(6)
    o = off[p]
    if not ldirty[p] and nlist[p] >= 0:
        nl = nlist[p]
        for t in range(nl):
            s = o + t
            tt = lk_t[s]
            ti = tt & 1023
            tj = (tt >> 10) & 1023
            tk = tt >> 20
            rzn = z0 + tk + 0.5 - X[p, 2]
            ryn = y0 + tj + 0.5 - X[p, 1]
            rxn = x0 + ti + 0.5 - X[p, 0]
            _link(f, N, swapped, lk_ns[s], lk_nf[s], lk_q[s], rxn, ryn, rzn, Vx, Vy, Vz, Ox, Oy, Oz, acc)
    else:
        nz, ny, nx = owner.shape
        ow = owner.reshape(-1)
        ei = _ext_index(x0, x1, nx, periodic[0])
        ej = _ext_index(y0, y1, ny, periodic[1])
        ek = _ext_index(z0, z1, nz, periodic[2])
        sph = kind[p] == SPHERE
        rdeep = prm[p, 0] - 1.5
        rdeep2 = rdeep * rdeep if rdeep > 0 else -1.0
        c_p = cap[p]
        fits = (x1 - x0) <= 1024 and (y1 - y0) <= 1024 and (z1 - z0) <= 1024
        nl = 0
        for tk in range(z1 - z0):
            kk = ek[tk + 1]
            if kk < 0:
                continue
            rzn = z0 + tk + 0.5 - X[p, 2]
            for tj in range(y1 - y0):
                jj = ej[tj + 1]
                if jj < 0:
                    continue
                ryn = y0 + tj + 0.5 - X[p, 1]
                t0 = x1 - x0
                t1 = t0
                ryz = ryn * ryn + rzn * rzn
                if sph and ryz < rdeep2:
                    hw = np.sqrt(rdeep2 - ryz)
                    t0 = int(np.ceil(X[p, 0] - hw - 0.5 - x0)) + 1
                    t1 = int(np.floor(X[p, 0] + hw - 0.5 - x0))
                for ti in range(x1 - x0):
                    if t0 <= ti < t1:
                        continue
                    ii = ei[ti + 1]
                    if ii < 0:
                        continue
                    ns = (kk * ny + jj) * nx + ii
                    if ow[ns] != p:
                        continue
                    rxn = x0 + ti + 0.5 - X[p, 0]
                    for q in range(1, 19):
                        c = ek[tk + 1 + IZ[q]]
                        b = ej[tj + 1 + IY[q]]
                        a = ei[ti + 1 + IX[q]]
                        if a < 0 or b < 0 or c < 0:
                            continue
                        nf = (c * ny + b) * nx + a
                        if ow[nf] != FLUID:
                            continue
                        if nl < c_p:
                            s = o + nl
                            lk_ns[s] = ns
                            lk_nf[s] = nf
                            lk_q[s] = q
                            lk_t[s] = ti | (tj << 10) | (tk << 20)
                        nl += 1
                        _link(f, N, swapped, ns, nf, q, rxn, ryn, rzn, Vx, Vy, Vz, Ox, Oy, Oz, acc)
        nlist[p] = nl if (nl <= c_p and fits) else -1
        ldirty[p] = False
    Fout[p, 0] = acc[0]
    Fout[p, 1] = acc[1]
    Fout[p, 2] = acc[2]
    Tout[p, 0] = acc[3]
    Tout[p, 1] = acc[4]
    Tout[p, 2] = acc[5]
    count[p] = nl


@njit(cache=True, parallel=True)
def bounce_back_listed(owner, periodic, X, box, kind, prm, f, N, swapped, V, Om, Fout, Tout, count,
                       ldirty, off, cap, nlist, lk_ns, lk_nf, lk_q, lk_t):
    """:func:`lbdem.coupling.kernels.bounce_back` (half-way) with per-particle link lists.

    Parameters (beyond ``bounce_back``'s)
    ----------
    ldirty : (P,) bool, in/out
        The particle's links may have changed since its last scan (cleared by the scan).
    off, cap : (P,) int64
        Start and capacity of each particle's slots in the ``lk_*`` arrays.
    nlist : (P,) int64, in/out
        Links listed (-1: none valid, the particle is scanned; set when they did not fit).
    lk_ns, lk_nf, lk_q, lk_t : the lists: solid node, fluid node (int64), direction
        (int8), box offsets ``ti | tj << 10 | tk << 20`` (int32).
    """
    for p in prange(V.shape[0]):
        _particle(p, owner, periodic, X, box, kind, prm, f, N, swapped, V, Om, Fout, Tout, count,
                  ldirty, off, cap, nlist, lk_ns, lk_nf, lk_q, lk_t)


@njit(cache=True)
def bounce_back_listed_serial(owner, periodic, X, box, kind, prm, f, N, swapped, V, Om, Fout, Tout, count,
                              ldirty, off, cap, nlist, lk_ns, lk_nf, lk_q, lk_t):
    """:func:`bounce_back_listed` on one thread."""
    for p in range(V.shape[0]):
        _particle(p, owner, periodic, X, box, kind, prm, f, N, swapped, V, Om, Fout, Tout, count,
                  ldirty, off, cap, nlist, lk_ns, lk_nf, lk_q, lk_t)
