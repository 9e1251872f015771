"""Particles -> lattice: solid flags near particles (the links are found by
:func:`lbdem.coupling.kernels.bounce_back`).

The lattice of the coupled solver stores every node of the box (the particles move, so
no node is solid for good).  ``owner[k, j, i]`` (int32, ``[z, y, x]``) is ``-1`` for a
fluid node and the particle index for a node whose centre lies inside that particle
(a centre-inside test: analytic for spheres and cylinders, trilinear level set for
library grains).  Only the nodes of each particle's bounding box (old and new
position) are visited per step, so the cost scales with the particles' volume, not
with the box.  The owner updates are serial (in particle order: the first particle to
claim a node keeps it), but the centre-inside tests of level-set grains, ~3/4 of the
mapping's time on a bed of moving sand grains, can be computed before them in parallel
(:func:`inside_pass`; the engine does when it has two threads and several such grains
to map), with a bitwise identical result.

Conventions inside this module: lattice units (dx = 1), vectors (x, y, z), node
``[k, j, i]`` centred at ``(i + 1/2, j + 1/2, k + 1/2)``; particle positions are kept
unwrapped around their bounding box (periodic axes wrap node indices, so a particle
crossing a periodic face is mapped on both sides); wall axes clip the box.

Shape kinds (``kind``): 0 sphere (``prm[0]`` radius), 1 cylinder (``prm[0]`` radius,
``prm[1]`` half length, axis = body z), 2 level set (``prm[0]`` index into the level-set
table ``ls_off/ls_shape/ls_org/ls_h`` of flattened body-frame signed distances; ``prm[1]``, when
positive, an outer radius: no point farther from the centre is inside).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..lbm import lattice
from ..lbm.kernels import _moments

SPHERE, CYLINDER, LEVELSET = 0, 1, 2
FLUID = -1
#: transient mark of a node uncovered in this step (refilled, then set FLUID)
UNCOVERED = -2
#: a node of a static wall inside the box (outside a cylinder container): never fluid,
#: never covered; the stream table bounces the fluid back at it (half-way)
STATIC = -3

CX = np.ascontiguousarray(lattice.C[:, 2])
CY = np.ascontiguousarray(lattice.C[:, 1])
CZ = np.ascontiguousarray(lattice.C[:, 0])
OPP = np.ascontiguousarray(lattice.OPP)


@njit(cache=True)
def _ls_value(sdf, off, nz, ny, nx, ox, oy, oz, hx, hy, hz, bx, by, bz):
    """Trilinear signed distance at body point (bx, by, bz); +1 outside the grid."""
    cx = (bx - ox) / hx
    cy = (by - oy) / hy
    cz = (bz - oz) / hz
    if cx < 0.0 or cy < 0.0 or cz < 0.0 or cx > nx - 1 or cy > ny - 1 or cz > nz - 1:
        return 1.0
    i0 = min(int(cx), nx - 2)
    j0 = min(int(cy), ny - 2)
    k0 = min(int(cz), nz - 2)
    tx = cx - i0
    ty = cy - j0
    tz = cz - k0
    v = 0.0
    for dk in range(2):
        wz = tz if dk else 1.0 - tz
        for dj in range(2):
            wy = ty if dj else 1.0 - ty
            for di in range(2):
                wx = tx if di else 1.0 - tx
                v += wz * wy * wx * sdf[off + ((k0 + dk) * ny + (j0 + dj)) * nx + (i0 + di)]
    return v


@njit(cache=True)
def inside(p, rx, ry, rz, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h):
    """Is the point at (rx, ry, rz) from particle p's centre (lattice units, lab frame)
    inside particle p?"""
    k = kind[p]
    if k == SPHERE:
        return rx * rx + ry * ry + rz * rz < prm[p, 0] * prm[p, 0]
    # body frame b = R^T r (R body -> lab)
    bx = R[p, 0, 0] * rx + R[p, 1, 0] * ry + R[p, 2, 0] * rz
    by = R[p, 0, 1] * rx + R[p, 1, 1] * ry + R[p, 2, 1] * rz
    bz = R[p, 0, 2] * rx + R[p, 1, 2] * ry + R[p, 2, 2] * rz
    if k == CYLINDER:
        return bx * bx + by * by < prm[p, 0] * prm[p, 0] and abs(bz) < prm[p, 1]
    s = int(prm[p, 0])
    v = _ls_value(ls_sdf, ls_off[s], ls_shape[s, 0], ls_shape[s, 1], ls_shape[s, 2],
                  ls_org[s, 0], ls_org[s, 1], ls_org[s, 2], ls_h[s, 0], ls_h[s, 1], ls_h[s, 2],
                  bx, by, bz)
    return v < 0.0


@njit(cache=True)
def bounding_boxes(X, bound, dims, periodic, out):
    """Node index ranges ``out[p] = (x0, x1, y0, y1, z0, z1)`` (half-open, unwrapped on
    periodic axes, clipped on wall axes) holding every node centre within ``bound[p]``
    (plus one node) of the centre ``X[p]`` (x, y, z)."""
    for p in range(X.shape[0]):
        for a in range(3):
            n = dims[2 - a]  # dims are (nz, ny, nx)
            lo = int(np.floor(X[p, a] - bound[p] - 0.5)) - 1
            hi = int(np.floor(X[p, a] + bound[p] - 0.5)) + 2
            if not periodic[a]:
                lo = max(lo, 0)
                hi = min(hi, n)
            out[p, 2 * a] = lo
            out[p, 2 * a + 1] = hi


@njit(cache=True)
def _wrapped(lo, hi, n):
    """Node indices lo..hi-1 wrapped into [0, n)."""
    out = np.empty(max(hi - lo, 0), np.int64)
    for t in range(hi - lo):
        out[t] = (lo + t) % n
    return out


@njit(cache=True)
def _visit_box(p, old_box, new_box, dims, periodic, lo, hi):
    """The nodes particle p's mapping visits: the union of its old and new bounding boxes
    (``lo``, ``hi``: (x, y, z) half-open, unwrapped; the old box brought within half a
    period of the new one; at most one period)."""
    for a in range(3):
        n = dims[a]
        l0, h0 = old_box[p, 2 * a], old_box[p, 2 * a + 1]
        l1, h1 = new_box[p, 2 * a], new_box[p, 2 * a + 1]
        if periodic[a] and h0 > l0:  # the old box may sit one period away (wrap)
            while l0 - l1 > n // 2:
                l0 -= n
                h0 -= n
            while l1 - l0 > n // 2:
                l0 += n
                h0 += n
        if h0 > l0:
            lo[a] = min(l0, l1)
            hi[a] = max(h0, h1)
        else:
            lo[a] = l1
            hi[a] = h1
        if periodic[a] and hi[a] - lo[a] > n:
            hi[a] = lo[a] + n


#: :func:`inside_pass` codes: the centre test's answer, or not evaluated
PRE_OUT, PRE_IN, PRE_NONE = 0, 1, 2


@njit(cache=True)
def inside_offsets(periodic, kind, old_box, new_box, dims, frozen, dirty, pre_off):
    """Slots of :func:`inside_pass`: ``pre_off[p]`` the offset of particle p's visited box in
    the code buffer (-1: not precomputed: spheres, whose test is one product, and particles
    the mapping skips now).  Returns the buffer's length."""
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    tot = 0
    for p in range(kind.shape[0]):
        pre_off[p] = -1
        if kind[p] == SPHERE or (frozen[p] and not dirty[p]):
            continue
        _visit_box(p, old_box, new_box, dims, periodic, lo, hi)
        pre_off[p] = tot
        tot += max(hi[0] - lo[0], 0) * max(hi[1] - lo[1], 0) * max(hi[2] - lo[2], 0)
    return tot


@njit(cache=True, parallel=True)
def inside_pass(owner, periodic, X, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h,
                old_box, new_box, pre_off, pre):
    """The centre-inside tests of :func:`map_particles_links`, in parallel over particles,
    before its (serial, ordered) owner updates: ``pre[pre_off[p] + (tk * hy + tj) * hx + ti]``
    is :data:`PRE_IN` / :data:`PRE_OUT` for node (ti, tj, tk) of p's visited box, or
    :data:`PRE_NONE` where the mapping would not test it (a static node, one outside the
    outer radius, one another particle owns now: that owner may release it first, and the
    mapping then tests the node itself).  The offsets, products and the test are the
    mapping's, so its result is bitwise the same with and without this pass."""
    nz, ny, nx = owner.shape
    dims = np.array([nx, ny, nz])
    P = kind.shape[0]
    for p in prange(P):
        if pre_off[p] < 0:
            continue
        lo = np.empty(3, np.int64)
        hi = np.empty(3, np.int64)
        _visit_box(p, old_box, new_box, dims, periodic, lo, hi)
        hx = hi[0] - lo[0]
        hy = hi[1] - lo[1]
        lsr = prm[p, 1] if kind[p] == LEVELSET else 0.0
        lsr2 = lsr * lsr
        o0 = pre_off[p]
        for tk in range(hi[2] - lo[2]):
            kk = (lo[2] + tk) % nz
            rz = lo[2] + tk + 0.5 - X[p, 2]
            for tj in range(hy):
                jj = (lo[1] + tj) % ny
                ry = lo[1] + tj + 0.5 - X[p, 1]
                ryz = ry * ry + rz * rz
                b = o0 + (tk * hy + tj) * hx
                if lsr > 0.0 and ryz > lsr2:
                    for ti in range(hx):
                        pre[b + ti] = PRE_NONE
                    continue
                for ti in range(hx):
                    ii = (lo[0] + ti) % nx
                    o = owner[kk, jj, ii]
                    rx = lo[0] + ti + 0.5 - X[p, 0]
                    if (o >= 0 and o != p) or o == STATIC or (lsr > 0.0 and rx * rx + ryz > lsr2):
                        pre[b + ti] = PRE_NONE
                    elif inside(p, rx, ry, rz, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h):
                        pre[b + ti] = PRE_IN
                    else:
                        pre[b + ti] = PRE_OUT


@njit(cache=True)
def map_particles(owner, periodic, X, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h,
                  old_box, new_box, f, N, uncov, uncov_p, swapped, F0, F1, F2, pcov, full):
    """:func:`map_particles_skip` mapping every particle (no particle skipped)."""
    P = X.shape[0]
    frozen = np.zeros(P, np.bool_)
    dirty = np.ones(P, np.bool_)
    return map_particles_skip(owner, periodic, X, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h,
                              old_box, new_box, f, N, uncov, uncov_p, swapped, F0, F1, F2, pcov, full,
                              frozen, dirty)


@njit(cache=True)
def _mark_dirty(ii, jj, kk, p, box, dims, periodic, dirty, X, kind, prm, R, ls_sdf, ls_off, ls_shape,
                ls_org, ls_h):
    """Mark every particle r != p whose bounding box ``box[r]`` holds node (ii, jj, kk) and
    whose shape (at ``X[r]``, ``R[r]``) holds its centre (always, when the box spans a whole
    period: the node's offset from the centre is then ambiguous)."""
    cu = np.empty(3)
    for r in range(box.shape[0]):
        if r == p or dirty[r]:
            continue
        hit = True
        whole = False
        for a in range(3):
            c = ii if a == 0 else (jj if a == 1 else kk)
            lo, hi, n = box[r, 2 * a], box[r, 2 * a + 1], dims[a]
            if periodic[a]:
                if hi - lo >= n:
                    whole = True
                    cu[a] = c
                elif (c - lo) % n >= hi - lo:
                    hit = False
                    break
                else:
                    cu[a] = lo + (c - lo) % n  # unwrapped, as the box's nodes
            elif c < lo or c >= hi:
                hit = False
                break
            else:
                cu[a] = c
        if not hit:
            continue
        if whole:
            dirty[r] = True
            continue
        # the offsets and the test as map_particles evaluates them (the same rounding)
        rx = cu[0] + 0.5 - X[r, 0]
        ry = cu[1] + 0.5 - X[r, 1]
        rz = cu[2] + 0.5 - X[r, 2]
        if kind[r] == SPHERE:
            ins = rx * rx + (ry * ry + rz * rz) < prm[r, 0] * prm[r, 0]
        else:
            ins = inside(r, rx, ry, rz, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h)
        if ins:
            dirty[r] = True


@njit(cache=True)
def _mark_links(ii, jj, kk, box, dims, periodic, ldirty):
    """Mark ``ldirty[r]`` for every particle r whose box ``box[r]`` grown by one node holds node
    (ii, jj, kk) (its owner changed: r's fluid-solid links may have changed)."""
    for r in range(box.shape[0]):
        if ldirty[r]:
            continue
        hit = True
        for a in range(3):
            c = ii if a == 0 else (jj if a == 1 else kk)
            lo, hi, n = box[r, 2 * a] - 1, box[r, 2 * a + 1] + 1, dims[a]
            if periodic[a]:
                if hi - lo < n and (c - lo) % n >= hi - lo:
                    hit = False
                    break
            elif c < lo or c >= hi:
                hit = False
                break
        if hit:
            ldirty[r] = True


@njit(cache=True)
def map_particles_skip(owner, periodic, X, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h,
                       old_box, new_box, f, N, uncov, uncov_p, swapped, F0, F1, F2, pcov, full,
                       frozen, dirty):
    """:func:`map_particles_links` without the link flags (``ldirty`` empty)."""
    return map_particles_links(owner, periodic, X, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h,
                               old_box, new_box, f, N, uncov, uncov_p, swapped, F0, F1, F2, pcov, full,
                               frozen, dirty, np.zeros(0, np.bool_), np.zeros(0, np.int64),
                               np.zeros(0, np.int8))


@njit(cache=True)
def map_particles_links(owner, periodic, X, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h,
                        old_box, new_box, f, N, uncov, uncov_p, swapped, F0, F1, F2, pcov, full,
                        frozen, dirty, ldirty, pre_off, pre):
    """Update ``owner`` for the particles' new positions.

    Visits, per particle, the union of its old and new bounding boxes.  A fluid node
    whose centre is now inside particle p becomes p's (covered; its density is summed
    into the returned covered mass); a node of p whose centre is no longer inside is
    marked :data:`UNCOVERED` and listed in ``uncov`` / ``uncov_p`` for the refill.
    ``pcov[p]`` receives the momentum (x, y, z) of the fluid nodes p covered.
    Spheres skip the rows (and, unless ``full``, the middle of rows) that lie wholly
    outside (inside) both the old and the new sphere (the particle moves less than a
    node per step: the speed guard).

    Exact skip: a particle with ``frozen[p]`` (its ``X[p]`` and ``R[p]`` bitwise those of
    its last mapping, its box ``old_box[p] == new_box[p]``) and not ``dirty[p]`` is not
    visited.  After its last mapping every node of its box it visits holds the owner the
    visit would give it again, and only another particle's uncovering can change that (a
    node inside it left to the fluid: covering takes fluid nodes only, nodes of p are
    written by p alone, and a freed node outside p is p's already); so every node a
    particle uncovers marks ``dirty[r]`` for each other particle r whose ``new_box[r]``
    and shape hold it (:func:`_mark_dirty`), and a visited particle's flag is cleared at
    its visit.  The owners, lists and sums are bitwise those
    of visiting every particle (``frozen`` all False, :func:`map_particles`).  ``dirty``
    carries over between calls (all True at the start and whenever ``owner`` is set from
    outside).

    Link flags (``ldirty``, (P,) bool, or empty for none; :mod:`lbdem.coupling.links`): set for
    every visited particle that is not ``frozen`` and, at every node whose owner changes, for
    every particle whose ``new_box`` grown by one node holds it.

    Precomputed tests (``pre_off``, ``pre``; both empty for none): the centre-inside answers
    of :func:`inside_pass` for the particles with ``pre_off[p] >= 0`` (computed in parallel
    before this serial pass; a node it did not test is tested here).

    Returns
    -------
    (n_uncovered, n_covered, covered_mass) ; ``n_uncovered = -1`` when ``uncov`` is too
    small (the caller collects the :data:`UNCOVERED` nodes itself).
    """
    nz, ny, nx = owner.shape
    has_pre = pre_off.shape[0] > 0
    nu = 0
    ncov = 0
    mcov = 0.0
    cap = uncov.shape[0]
    overflow = False
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    dims = np.array([nx, ny, nz])
    links = ldirty.shape[0] > 0
    for p in range(X.shape[0]):
        if frozen[p] and not dirty[p]:
            continue
        dirty[p] = False
        if links and not frozen[p]:
            ldirty[p] = True
        _visit_box(p, old_box, new_box, dims, periodic, lo, hi)
        wi = _wrapped(lo[0], hi[0], nx)
        wj = _wrapped(lo[1], hi[1], ny)
        wk = _wrapped(lo[2], hi[2], nz)
        sph = kind[p] == SPHERE
        r = prm[p, 0]
        # a node deeper than r - 2 (or farther than r + 2) from the centre is inside (outside) both
        # the old and the new sphere when the particle moved less than one node
        rin2 = (r - 2.0) * (r - 2.0) if r > 2.0 else -1.0
        rout2 = (r + 2.0) * (r + 2.0)
        # a level set's outer radius prm[p, 1] (> 0 when known, lbdem.coupling.engine): no node
        # farther from the centre is inside it at the new pose (exact: the trilinear value there
        # is a convex combination of positive grid values)
        lsr = prm[p, 1] if kind[p] == LEVELSET else 0.0
        lsr2 = lsr * lsr
        o0 = pre_off[p] if has_pre else -1
        for tk in range(hi[2] - lo[2]):
            kk = wk[tk]
            rz = lo[2] + tk + 0.5 - X[p, 2]
            for tj in range(hi[1] - lo[1]):
                jj = wj[tj]
                ry = lo[1] + tj + 0.5 - X[p, 1]
                base = (kk * ny + jj) * nx
                ryz = ry * ry + rz * rz
                if (sph and ryz > rout2) or (lsr > 0.0 and ryz > lsr2):
                    # the row misses the sphere (the level set): only release what p still owns
                    for ti in range(hi[0] - lo[0]):
                        ii = wi[ti]
                        if owner[kk, jj, ii] == p:
                            owner[kk, jj, ii] = UNCOVERED
                            if links:
                                _mark_links(ii, jj, kk, new_box, dims, periodic, ldirty)
                            _mark_dirty(ii, jj, kk, p, new_box, dims, periodic, dirty, X, kind, prm, R, ls_sdf,
                                        ls_off, ls_shape, ls_org, ls_h)
                            if nu < cap:
                                uncov[nu] = base + ii
                                uncov_p[nu] = p
                            else:
                                overflow = True
                            nu += 1
                    continue
                t0 = hi[0] - lo[0]
                t1 = t0
                if sph and not full and ryz < rin2:
                    hw = np.sqrt(rin2 - ryz)
                    t0 = int(np.ceil(X[p, 0] - hw - 0.5 - lo[0])) + 1
                    t1 = int(np.floor(X[p, 0] + hw - 0.5 - lo[0]))
                    if t1 < t0:
                        t0 = hi[0] - lo[0]
                        t1 = t0
                for ti in range(hi[0] - lo[0]):
                    if t0 <= ti < t1:
                        continue  # deep inside the old and the new sphere: stays p's
                    ii = wi[ti]
                    o = owner[kk, jj, ii]
                    if (o >= 0 and o != p) or o == STATIC:
                        continue
                    rx = lo[0] + ti + 0.5 - X[p, 0]
                    if sph:
                        d2 = rx * rx + ryz
                        if o == p and d2 < rin2:
                            continue
                        ins = d2 < r * r
                    elif lsr > 0.0 and rx * rx + ryz > lsr2:
                        ins = False
                    else:
                        code = pre[o0 + (tk * (hi[1] - lo[1]) + tj) * (hi[0] - lo[0]) + ti] if o0 >= 0 else PRE_NONE
                        if code == PRE_NONE:
                            ins = inside(p, rx, ry, rz, kind, prm, R, ls_sdf, ls_off, ls_shape, ls_org, ls_h)
                        else:
                            ins = code == PRE_IN
                    if ins:
                        if o < 0:
                            if o == FLUID:
                                drho, u0, u1, u2 = _moments(f, N, base + ii, swapped, F0, F1, F2)
                                mcov += 1.0 + drho
                                pcov[p, 0] += (1.0 + drho) * u2
                                pcov[p, 1] += (1.0 + drho) * u1
                                pcov[p, 2] += (1.0 + drho) * u0
                                ncov += 1
                            owner[kk, jj, ii] = p
                            if links:
                                _mark_links(ii, jj, kk, new_box, dims, periodic, ldirty)
                    elif o == p:
                        owner[kk, jj, ii] = UNCOVERED
                        if links:
                            _mark_links(ii, jj, kk, new_box, dims, periodic, ldirty)
                        _mark_dirty(ii, jj, kk, p, new_box, dims, periodic, dirty, X, kind, prm, R, ls_sdf,
                                        ls_off, ls_shape, ls_org, ls_h)
                        if nu < cap:
                            uncov[nu] = base + ii
                            uncov_p[nu] = p
                        else:
                            overflow = True
                        nu += 1
    if overflow:
        return -1, ncov, mcov
    return nu, ncov, mcov


@njit(cache=True)
def _ext_index(lo, hi, n, per):
    """Indices lo-1..hi wrapped into [0, n) (periodic) or -1 outside (wall axis)."""
    out = np.empty(hi - lo + 2, np.int64)
    for t in range(hi - lo + 2):
        v = lo - 1 + t
        if per:
            out[t] = v % n
        else:
            out[t] = v if 0 <= v < n else -1
    return out
