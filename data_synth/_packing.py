"""Dense random sphere packings by gravity-biased overlap relaxation (numba).

Two packers, both position-based (Jodrey-Tory / collective-rearrangement style),
O(N) per sweep, no O(N^2) pair loop (cell list; Verlet list with a skin for the
cylinder):

- :func:`pack_cylinder`: monodisperse (or polydisperse) spheres poured into a
  cylinder with a flat floor.  Every sweep moves each sphere down by a small
  "gravity" step, then resolves pair, wall and floor overlaps by Gauss-Seidel
  projection.  The gravity step is reduced to zero over the run (annealing), then
  pure overlap removal runs until the largest overlap is below a tolerance.  Pair
  corrections are shared with a gravity bias (the upper sphere of a pair takes
  ``(1 + bias cos(theta)) / 2`` of it), so no pressure builds up with depth.  The
  spheres are packed with radii inflated by ``inflate`` (relative) so that the
  returned spheres of the nominal radius do not overlap each other or the wall.
- :func:`pack_periodic`: polydisperse spheres in a periodic box, no gravity
  (seeds of the sand generator's Laguerre cells).

Both are deterministic for a given random generator (serial Gauss-Seidel sweeps).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from lbdem.errors import ParameterError

# ---------------------------------------------------------------------------
# cell list
# ---------------------------------------------------------------------------


@njit(cache=True)
def _build_cells(pos, lo, cell, nc):
    """Sort sphere indices by cell; return (order, start) with start of length ncell + 1."""
    n = pos.shape[0]
    ncell = nc[0] * nc[1] * nc[2]
    cid = np.empty(n, np.int64)
    for i in range(n):
        ix = int((pos[i, 0] - lo[0]) / cell)
        iy = int((pos[i, 1] - lo[1]) / cell)
        iz = int((pos[i, 2] - lo[2]) / cell)
        ix = min(max(ix, 0), nc[0] - 1)
        iy = min(max(iy, 0), nc[1] - 1)
        iz = min(max(iz, 0), nc[2] - 1)
        cid[i] = (iz * nc[1] + iy) * nc[0] + ix
    count = np.zeros(ncell + 1, np.int64)
    for i in range(n):
        count[cid[i] + 1] += 1
    for c in range(ncell):
        count[c + 1] += count[c]
    start = count.copy()
    fill = count[:-1].copy()
    order = np.empty(n, np.int64)
    for i in range(n):
        order[fill[cid[i]]] = i
        fill[cid[i]] += 1
    return order, start, cid


# ---------------------------------------------------------------------------
# cylinder with floor
# ---------------------------------------------------------------------------


@njit(cache=True)
def _neighbour_pairs(pos, rad, skin, lo, cell, nc):
    """Verlet list: pairs (i < j) closer than r_i + r_j + skin, ordered by i."""
    n = pos.shape[0]
    order, start, cid = _build_cells(pos, lo, cell, nc)
    cap = 16 * n + 16
    pi = np.empty(cap, np.int64)
    pj = np.empty(cap, np.int64)
    m = 0
    for i in range(n):
        c = cid[i]
        cx = c % nc[0]
        cy = (c // nc[0]) % nc[1]
        cz = c // (nc[0] * nc[1])
        for z in range(max(cz - 1, 0), min(cz + 2, nc[2])):
            for y in range(max(cy - 1, 0), min(cy + 2, nc[1])):
                for x in range(max(cx - 1, 0), min(cx + 2, nc[0])):
                    cc = (z * nc[1] + y) * nc[0] + x
                    for k in range(start[cc], start[cc + 1]):
                        j = order[k]
                        if j <= i:
                            continue
                        ddx = pos[j, 0] - pos[i, 0]
                        ddy = pos[j, 1] - pos[i, 1]
                        ddz = pos[j, 2] - pos[i, 2]
                        s = rad[i] + rad[j] + skin
                        if ddx * ddx + ddy * ddy + ddz * ddz < s * s:
                            if m == cap:
                                cap *= 2
                                pi2 = np.empty(cap, np.int64)
                                pj2 = np.empty(cap, np.int64)
                                pi2[:m] = pi[:m]
                                pj2[:m] = pj[:m]
                                pi, pj = pi2, pj2
                            pi[m] = i
                            pj[m] = j
                            m += 1
    return pi[:m], pj[:m]


@njit(cache=True)
def _sweep_pairs(pos, rad, R, gstep, pi, pj, bias, tolf):
    """Gauss-Seidel sweep over a Verlet list: gravity step, pair, wall, floor projections."""
    n = pos.shape[0]
    for i in range(n):
        pos[i, 2] -= gstep
    maxov = 0.0
    for p in range(pi.shape[0]):
        i = pi[p]
        j = pj[p]
        ddx = pos[j, 0] - pos[i, 0]
        ddy = pos[j, 1] - pos[i, 1]
        ddz = pos[j, 2] - pos[i, 2]
        d2 = ddx * ddx + ddy * ddy + ddz * ddz
        s = rad[i] + rad[j]
        if d2 >= s * s:
            continue
        d = np.sqrt(d2)
        if d < 1e-12:
            ddx, ddy, ddz, d = 0.0, 0.0, 1.0, 1.0
        ov = s - d
        if ov > maxov:
            maxov = ov
        # gravity bias: the upper sphere takes the larger share of the correction
        wj = 0.5 * (1.0 + bias * ddz / d)
        hi = (1.0 - wj) * ov / d
        hj = wj * ov / d
        pos[i, 0] -= hi * ddx
        pos[i, 1] -= hi * ddy
        pos[i, 2] -= hi * ddz
        pos[j, 0] += hj * ddx
        pos[j, 1] += hj * ddy
        pos[j, 2] += hj * ddz
    for i in range(n):
        if pos[i, 2] < rad[i]:
            ov = rad[i] - pos[i, 2]
            if ov > maxov:
                maxov = ov
            # soft projection (half the overlap): spheres on the floor do not end up
            # exactly coplanar, so an over-full bottom layer can resolve upwards
            pos[i, 2] += 0.5 * ov + 0.5 * tolf
        rr = np.sqrt(pos[i, 0] ** 2 + pos[i, 1] ** 2)
        lim = R - rad[i]
        if rr > lim:
            ov = rr - lim
            if ov > maxov:
                maxov = ov
            f = lim / rr
            pos[i, 0] *= f
            pos[i, 1] *= f
    return maxov


@njit(cache=True)
def _max_disp2(pos, ref):
    m = 0.0
    for i in range(pos.shape[0]):
        d = (pos[i, 0] - ref[i, 0]) ** 2 + (pos[i, 1] - ref[i, 1]) ** 2 + (pos[i, 2] - ref[i, 2]) ** 2
        if d > m:
            m = d
    return m


@njit(cache=True)
def _pack_cylinder_verlet(pos, rad, R, g0, n_grav, n_relax_max, tol, lo, cell, nc, bias, skin):
    """Gravity annealing then overlap removal, with a Verlet list rebuilt on demand."""
    pi, pj = _neighbour_pairs(pos, rad, skin, lo, cell, nc)
    ref = pos.copy()
    lim2 = (0.5 * skin) ** 2
    for it in range(n_grav + n_relax_max):
        if _max_disp2(pos, ref) > lim2:
            pi, pj = _neighbour_pairs(pos, rad, skin, lo, cell, nc)
            ref[:] = pos
        if it < n_grav:
            g = g0 * (1.0 - it / n_grav)  # gravity decreasing linearly to zero (annealing)
        else:
            g = 0.0
        maxov = _sweep_pairs(pos, rad, R, g, pi, pj, bias, 0.1 * tol)
        if it >= n_grav and maxov < tol:
            return it + 1 - n_grav, maxov
    return n_relax_max, maxov


def pack_cylinder(n, radius, inner_radius, rng, *, inflate=5e-3, g_step=0.05, bias=0.5,
                  n_grav=None, n_relax_max=20000):
    """Pour ``n`` spheres of ``radius`` into a cylinder of ``inner_radius`` on a floor at z = 0.

    Parameters
    ----------
    n : int
        Number of spheres.
    radius : float or array of n floats
        Sphere radius (any length unit; the result is in the same unit).
    inner_radius : float
        Inner radius of the container; its axis is x = y = 0.
    rng : numpy.random.Generator
        Source of the random initial positions.
    inflate : float
        Relative radius inflation used while packing; the returned spheres (nominal
        radius) keep a gap of at least about ``inflate * radius`` to each other and
        to the wall.
    g_step : float
        Initial gravity step per sweep, relative to the mean radius.
    n_grav : int, optional
        Number of gravity sweeps (default scales with the initial fall height).
    n_relax_max : int
        Cap on the overlap-removal sweeps after gravity is off.

    Returns
    -------
    centres : (n, 3) float array, (x, y, z)
    info : dict
        ``sweeps``, ``max_overlap`` (relative to the radius, nominal spheres; <= 0
        means no overlap), ``bed_height`` (top of the highest sphere).
    """
    rad0 = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).copy()
    if np.any(rad0 <= 0) or inner_radius <= rad0.max():
        raise ParameterError("pack_cylinder: radii must be positive and smaller than the container radius")
    rad = rad0 * (1.0 + inflate)
    rmean = rad.mean()
    area = np.pi * inner_radius**2
    vol = (4.0 / 3.0) * np.pi * np.sum(rad**3)
    h0 = vol / (0.35 * area) + 2 * rad.max()  # loose start: solid fraction ~0.35
    # random positions in the cylinder (overlaps allowed; resolved by the sweeps)
    rr = (inner_radius - rad) * np.sqrt(rng.random(n))
    th = 2 * np.pi * rng.random(n)
    z = rad + (h0 - 2 * rad) * rng.random(n)
    order = np.argsort(z, kind="stable")
    pos = np.column_stack([rr * np.cos(th), rr * np.sin(th), z])[order]
    rad = rad[order]
    rad0 = rad0[order]
    lo = np.array([-inner_radius, -inner_radius, 0.0])
    if n_grav is None:
        # enough sweeps for the top spheres to fall about the loose excess height
        n_grav = int(max(600, 2.0 * h0 / (g_step * rmean)))
    skin = 0.3 * rmean
    cell = 2.0 * rad.max() + skin
    nc = np.array([int(np.ceil(2 * inner_radius / cell)), int(np.ceil(2 * inner_radius / cell)),
                   int(np.ceil((h0 + cell) / cell))], dtype=np.int64)
    sweeps, maxov = _pack_cylinder_verlet(pos, rad, float(inner_radius), g_step * rmean,
                                          n_grav, n_relax_max, inflate * rad0.min(), lo, cell, nc,
                                          bias, skin)
    # nominal-radius overlap check (pairs via cKDTree, wall, floor)
    info = {"sweeps": int(n_grav + sweeps),
            "max_overlap": float(max_overlap(pos, rad0, inner_radius) / rad0.min()),
            "bed_height": float(np.max(pos[:, 2] + rad0))}
    # return in the random initial order's sorted-by-z form (deterministic)
    return pos, info


def max_overlap(pos, rad, inner_radius=None):
    """Largest overlap between spheres (and with a cylinder wall / floor at z=0).

    Returns a length: > 0 means overlap, <= 0 the smallest gap.
    """
    from scipy.spatial import cKDTree

    rad = np.broadcast_to(np.asarray(rad, dtype=float), (len(pos),))
    tree = cKDTree(pos)
    pairs = tree.query_pairs(2 * rad.max(), output_type="ndarray")
    worst = -np.inf
    if len(pairs):
        d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
        worst = float(np.max(rad[pairs[:, 0]] + rad[pairs[:, 1]] - d))
    if inner_radius is not None:
        rr = np.hypot(pos[:, 0], pos[:, 1])
        worst = max(worst, float(np.max(rr + rad - inner_radius)), float(np.max(rad - pos[:, 2])))
    return worst


# ---------------------------------------------------------------------------
# periodic box (no gravity)
# ---------------------------------------------------------------------------


@njit(cache=True)
def _sweep_periodic(pos, rad, L, cell, nc):
    n = pos.shape[0]
    for i in range(n):
        for a in range(3):
            pos[i, a] = pos[i, a] % L[a]
    lo = np.zeros(3)
    order, start, cid = _build_cells(pos, lo, cell, nc)
    maxov = 0.0
    for i in range(n):
        c = cid[i]
        cx = c % nc[0]
        cy = (c // nc[0]) % nc[1]
        cz = c // (nc[0] * nc[1])
        # with fewer than 3 cells along an axis, visit each neighbour cell once
        for dz in range(-1 if nc[2] >= 3 else 0, 2 if nc[2] >= 2 else 1):
            z = (cz + dz) % nc[2]
            for dy in range(-1 if nc[1] >= 3 else 0, 2 if nc[1] >= 2 else 1):
                y = (cy + dy) % nc[1]
                for dx in range(-1 if nc[0] >= 3 else 0, 2 if nc[0] >= 2 else 1):
                    x = (cx + dx) % nc[0]
                    cc = (z * nc[1] + y) * nc[0] + x
                    for k in range(start[cc], start[cc + 1]):
                        j = order[k]
                        if j <= i:
                            continue
                        ddx = pos[j, 0] - pos[i, 0]
                        ddy = pos[j, 1] - pos[i, 1]
                        ddz = pos[j, 2] - pos[i, 2]
                        ddx -= L[0] * np.floor(ddx / L[0] + 0.5)
                        ddy -= L[1] * np.floor(ddy / L[1] + 0.5)
                        ddz -= L[2] * np.floor(ddz / L[2] + 0.5)
                        d2 = ddx * ddx + ddy * ddy + ddz * ddz
                        s = rad[i] + rad[j]
                        if d2 >= s * s:
                            continue
                        d = np.sqrt(d2)
                        if d < 1e-12:
                            ddx, ddy, ddz, d = 0.0, 0.0, 1.0, 1.0
                        ov = s - d
                        if ov > maxov:
                            maxov = ov
                        h = 0.5 * ov / d
                        pos[i, 0] -= h * ddx
                        pos[i, 1] -= h * ddy
                        pos[i, 2] -= h * ddz
                        pos[j, 0] += h * ddx
                        pos[j, 1] += h * ddy
                        pos[j, 2] += h * ddz
    return maxov


@njit(cache=True)
def _pack_periodic_loop(pos, rad, L, cell, nc, n_max, tol):
    maxov = 0.0
    for it in range(n_max):
        maxov = _sweep_periodic(pos, rad, L, cell, nc)
        if maxov < tol:
            return it + 1, maxov
    return n_max, maxov


def pack_periodic(radii, box, rng, *, n_max=400, tol=1e-3):
    """Relax randomly placed spheres of ``radii`` in a periodic ``box`` (Lx, Ly, Lz).

    The solid fraction is set by the caller through the radii; below jamming
    (about 0.64 monodisperse, higher polydisperse) the overlaps go to ~0.

    Returns
    -------
    centres : (n, 3) float array in [0, L)
    info : dict with ``sweeps`` and ``max_overlap`` (relative to the mean radius)
    """
    rad = np.asarray(radii, dtype=float)
    L = np.asarray(box, dtype=float)
    n = len(rad)
    pos = rng.random((n, 3)) * L
    cell = 2.0 * rad.max()
    nc = np.maximum(np.floor(L / cell), 1).astype(np.int64)
    cellv = float(np.min(L / nc))
    sweeps, maxov = _pack_periodic_loop(pos, rad, L, cellv, nc, n_max, tol * rad.mean())
    return pos, {"sweeps": int(sweeps), "max_overlap": float(maxov / rad.mean())}
