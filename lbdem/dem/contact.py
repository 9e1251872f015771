"""Contact laws and the narrow phase (numba).

Geometry (narrow phase)
-----------------------
Every contact between two bodies (or a body and a wall) is reduced to ONE contact
point per pair: overlap ``delta``, unit normal ``n`` pointing from body j to body i
(force on i is ``+F_n n``), and contact point ``x_c``.

- sphere-sphere, sphere-plane, sphere-cylinder wall: analytic.
- sphere-cylinder: the exact signed distance of the finite cylinder at the sphere
  centre (``delta = r - phi_cyl(c)``, ``n`` its gradient).
- node-based pairs (a cylinder or a level-set grain against a wall, a cylinder or a
  level set; a level set against a sphere): the surface nodes of body A are
  evaluated in the signed distance ``phi_B`` of body B (analytic for walls, spheres
  and cylinders; trilinear interpolation on B's grid for level sets, nodes outside
  B's grid are outside), and - symmetrised, master/slave - the nodes of B in
  ``phi_A``.  Of all penetrating nodes (``phi < 0``) the contact takes
  ``delta = max(-phi)``, the normal as the penetration-weighted mean of
  ``+grad phi_B`` and ``-grad phi_A``, and ``x_c`` as the penetration-weighted
  centroid of the penetrating nodes.  One contact per pair makes the force
  independent of the node density (a flat face resting on a wall pushes through
  the centroid of its penetrating nodes, and tilting it moves the point towards
  the deeper side, so it rests without rocking); its limit is a non-convex pair
  touching at two separate places, whose contacts are merged.  Sphere against a
  level set uses the level set's nodes only (the sphere's distance is exact).
  The node sampling underestimates the overlap by about ``h^2 / (8 R*)`` (node
  spacing h), and trilinear interpolation of a convex distance adds about
  ``h_grid^2 / (8 R)``: with 6,000 nodes and a grid of r/20 a level-set sphere
  matches the analytic contact force within 5 % at an overlap of 2 % of r.
- The normal dashpot is spread over the penetrating nodes in proportion to their
  penetration, which adds a dissipative torque ``-c_n (M2 (n x omega)) x n``
  (:func:`patch_damping`, M2 = second moment of the contact patch): it damps the
  rocking of flat faces (cylinders on their ends, flat sides of grains), which the
  one-point force alone leaves undamped.  The restoring torque of a tilted face
  comes from the shift of ``x_c`` and is not derived from a potential; with the
  patch dashpot it is damped (and the stability guard would catch growth).
- Pre-checks: bounding spheres, then (non-spherical pairs) each centre against the
  other body's body-frame bounding box.

Contact law (one per pair, in SI)
---------------------------------
Normal: linear ``F_el = k_n delta`` (tangent stiffness ``S = k_n``) or Hertz
``F_el = 4/3 E* sqrt(R* delta) delta`` (``S = 2 E* sqrt(R* delta)``); dashpot
``F_d = -a sqrt(m* S) v_n`` with ``a`` calibrated from the restitution
(:func:`damping_for_restitution`); ``F_n = max(0, F_el + F_d)`` (no attraction).
Tangential: incremental spring ``dF_e = -k_t v_t dt`` with ``k_t = r_t k_n``
(linear) or ``8 G* sqrt(R* delta)`` (Mindlin; on unloading ``F_e`` shrinks with
``k_t``, so that the spring never creates energy); ``F_e`` is history per contact,
rotated into the current tangent plane each step; dashpot ``a sqrt(m* k_t)``;
Coulomb limit ``|F_t| <= mu F_n`` (sliding sets ``F_e`` to the limiting force).
Twisting (spinning) friction: elastic-plastic torque about n with stiffness
``k_t a^2 / 2`` and limit ``2/3 mu F_n a`` (a = contact radius: ``sqrt(R* delta)``, or
from the patch of penetrating nodes), so that a grain cannot spin for ever about a
contact normal (point contacts otherwise leave that rotation free).  Rolling resistance
(optional): elastic-plastic spring torque ``k_r = 2.25 S mu_r^2 R*^2`` on the
relative rolling rotation, limited to ``mu_r R* F_n``.

Initially overlapping bodies
----------------------------
A contact first detected with ``delta > delta_cap`` (``delta_cap`` = ``cap_frac``
(default 0.02) times the smaller body size; an impact first detected at ``v dt`` is
far below it) is an *initial overlap*: its elastic force is held at ``F_el(delta_cap)``
and its dashpot is critical (``2 sqrt(m* S)``) until the two bodies have separated
(the contact ends).  They separate at a relative normal speed of at most
``F_el(delta_cap) / (2 sqrt(m* S(delta_cap)))`` (= ``delta_cap sqrt(k_n / m*) / 2``
for the linear law; for Hertz ``delta_cap sqrt(S(delta_cap) / m*) / 3``), instead of
being launched with the stored elastic energy.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit, prange

from ..rotations import quat_matrix_entries_nb
from .broadphase import min_image
from .records import LAW_HERTZ, LAW_LINEAR, Contact, ContactForce, NodeSums, WallLoad

HIST = 8  # history: tangential elastic force (3), rolling torque (3), last overlap, twisting torque


# --------------------------------------------------------------------------- calibration
@njit(cache=True)
def _restitution_of(law, a, h):
    """Rebound/impact speed ratio of an isolated dimensionless impact (m = k = v0 = 1)."""
    d = 0.0
    v = 1.0  # d' (approach speed)
    t = 0.0
    for _ in range(10_000_000):
        # RK4 on (d, v), force clamped at zero
        k1d = v
        k1v = -_dimless_force(law, a, d, v)
        k2d = v + 0.5 * h * k1v
        k2v = -_dimless_force(law, a, d + 0.5 * h * k1d, v + 0.5 * h * k1v)
        k3d = v + 0.5 * h * k2v
        k3v = -_dimless_force(law, a, d + 0.5 * h * k2d, v + 0.5 * h * k2v)
        k4d = v + h * k3v
        k4v = -_dimless_force(law, a, d + h * k3d, v + h * k3v)
        dn = d + h / 6 * (k1d + 2 * k2d + 2 * k3d + k4d)
        vn = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        t += h
        if dn <= 0.0:
            # linear interpolation of the exit speed at d = 0
            frac = d / (d - dn)
            return -(v + frac * (vn - v))
        if vn < 0.0 and _dimless_force(law, a, dn, vn) <= 0.0:
            return -vn  # force vanished while separating: the bodies leave at this speed
        d = dn
        v = vn
    return 0.0


@njit(cache=True)
def _dimless_force(law, a, d, v):
    if d <= 0.0:
        return 0.0
    if law == LAW_LINEAR:
        f = d + a * v
    else:
        s = 1.5 * math.sqrt(d)
        f = d * math.sqrt(d) + a * math.sqrt(s) * v
    return f if f > 0.0 else 0.0


@lru_cache(maxsize=64)
def damping_for_restitution(e, law="linear"):
    """Dashpot coefficient ``a`` (``F_d = -a sqrt(m* S) v_n``) giving restitution ``e``.

    For both laws the restitution of ``F_n = max(0, F_el - a sqrt(m* S) v_n)`` depends
    on ``a`` only (not on the impact speed, masses or stiffness), so ``a`` is found
    once by bisection on an accurately integrated dimensionless impact.  Without the
    zero clamp the linear law would give ``a = 2 beta``, ``beta = -ln e /
    sqrt(ln^2 e + pi^2)`` (:func:`lbdem.references.restitution_to_damping_ratio`);
    the clamp makes a slightly larger ``a`` necessary.

    Parameters
    ----------
    e : float in (0, 1]
    law : {"linear", "hertz"}

    Returns
    -------
    float
    """
    if e >= 1.0:
        return 0.0
    code = LAW_LINEAR if law == "linear" else LAW_HERTZ
    lo, hi = 0.0, 1.0
    while _restitution_of(code, hi, 2e-4) > e:
        hi *= 2.0
        if hi > 1e4:
            break
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if _restitution_of(code, mid, 2e-4) > e:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------- small helpers
@njit(cache=True, inline="always")
def sdf_cylinder(px, py, pz, r, hl):
    """Signed distance of a solid cylinder (axis z, radius r, half length hl) and its
    unit gradient at (px, py, pz)."""
    rho = math.sqrt(px * px + py * py)
    dr = rho - r
    dz = abs(pz) - hl
    sz = 1.0 if pz >= 0 else -1.0
    if rho > 1e-300:
        ex = px / rho
        ey = py / rho
    else:
        ex = 1.0
        ey = 0.0
    if dr > 0.0 and dz > 0.0:
        d = math.sqrt(dr * dr + dz * dz)
        return d, dr * ex / d, dr * ey / d, dz * sz / d
    if dr > dz:
        return dr, ex, ey, 0.0
    return dz, 0.0, 0.0, sz


@njit(cache=True, inline="always")
def sdf_grid(data, off, nx, ny, nz, ox, oy, oz, hx, hy, hz, px, py, pz):
    """Trilinear signed distance and its gradient on a level-set grid.

    Returns ``(inside_grid, phi, gx, gy, gz)``; points outside the grid return
    ``inside_grid = False``.
    """
    u = (px - ox) / hx
    v = (py - oy) / hy
    w = (pz - oz) / hz
    if u < 0.0 or v < 0.0 or w < 0.0 or u > nx - 1 or v > ny - 1 or w > nz - 1:
        return False, 1.0, 0.0, 0.0, 0.0
    i = int(u)
    j = int(v)
    k = int(w)
    if i > nx - 2:
        i = nx - 2
    if j > ny - 2:
        j = ny - 2
    if k > nz - 2:
        k = nz - 2
    fu = u - i
    fv = v - j
    fw = w - k
    sxy = nx * ny
    b = off + k * sxy + j * nx + i
    c000 = data[b]
    c100 = data[b + 1]
    c010 = data[b + nx]
    c110 = data[b + nx + 1]
    c001 = data[b + sxy]
    c101 = data[b + sxy + 1]
    c011 = data[b + sxy + nx]
    c111 = data[b + sxy + nx + 1]
    c00 = c000 + (c100 - c000) * fu
    c10 = c010 + (c110 - c010) * fu
    c01 = c001 + (c101 - c001) * fu
    c11 = c011 + (c111 - c011) * fu
    c0 = c00 + (c10 - c00) * fv
    c1 = c01 + (c11 - c01) * fv
    phi = c0 + (c1 - c0) * fw
    # derivatives of the trilinear interpolant
    dx0 = (c100 - c000) + (c110 - c010 - c100 + c000) * fv
    dx1 = (c101 - c001) + (c111 - c011 - c101 + c001) * fv
    gx = (dx0 + (dx1 - dx0) * fw) / hx
    dy0 = c10 - c00
    dy1 = c11 - c01
    gy = (dy0 + (dy1 - dy0) * fw) / hy
    gz = (c1 - c0) / hz
    return True, phi, gx, gy, gz


@njit(cache=True)
def body_sdf(shapes, s, px, py, pz):
    """Signed distance (and gradient) of shape ``s`` of the :class:`ShapeTable`
    ``shapes`` at body-frame point p: ``(inside_grid, phi, gx, gy, gz)``."""
    t = shapes.stype[s]
    if t == 0:
        rr = math.sqrt(px * px + py * py + pz * pz)
        if rr > 1e-300:
            return True, rr - shapes.srad[s], px / rr, py / rr, pz / rr
        return True, -shapes.srad[s], 0.0, 0.0, 1.0
    if t == 1:
        d, gx, gy, gz = sdf_cylinder(px, py, pz, shapes.scyl[s, 0], shapes.scyl[s, 1])
        return True, d, gx, gy, gz
    dims = shapes.sdf_dims
    org = shapes.sdf_org
    h = shapes.sdf_h
    return sdf_grid(shapes.sdf_data, shapes.sdf_off[s], dims[s, 0], dims[s, 1], dims[s, 2],
                    org[s, 0], org[s, 1], org[s, 2], h[s, 0], h[s, 1], h[s, 2], px, py, pz)


@njit(cache=True, inline="always")
def _central_to_lab(R, sw, px, py, pz, sxx, syy, szz, sxy, sxz, syz, m2, off):
    """Central second moment of the penetrating nodes (weights w, body frame sums)
    divided by the weight, rotated to the lab: ``m2[off:off+6] = (xx, yy, zz, xy, xz, yz)``."""
    mx = px / sw
    my = py / sw
    mz = pz / sw
    cxx = sxx / sw - mx * mx
    cyy = syy / sw - my * my
    czz = szz / sw - mz * mz
    cxy = sxy / sw - mx * my
    cxz = sxz / sw - mx * mz
    cyz = syz / sw - my * mz
    # C_lab = R C R^T
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    a0 = r00 * cxx + r01 * cxy + r02 * cxz
    a1 = r00 * cxy + r01 * cyy + r02 * cyz
    a2 = r00 * cxz + r01 * cyz + r02 * czz
    b0 = r10 * cxx + r11 * cxy + r12 * cxz
    b1 = r10 * cxy + r11 * cyy + r12 * cyz
    b2 = r10 * cxz + r11 * cyz + r12 * czz
    c0 = r20 * cxx + r21 * cxy + r22 * cxz
    c1 = r20 * cxy + r21 * cyy + r22 * cyz
    c2 = r20 * cxz + r21 * cyz + r22 * czz
    m2[off + 0] = a0 * r00 + a1 * r01 + a2 * r02
    m2[off + 1] = b0 * r10 + b1 * r11 + b2 * r12
    m2[off + 2] = c0 * r20 + c1 * r21 + c2 * r22
    m2[off + 3] = a0 * r10 + a1 * r11 + a2 * r12
    m2[off + 4] = a0 * r20 + a1 * r21 + a2 * r22
    m2[off + 5] = b0 * r20 + b1 * r21 + b2 * r22


@njit(cache=True, inline="always")
def _zero6(m2, off):
    for c in range(6):
        m2[off + c] = 0.0


@njit(cache=True, inline="always")
def _obb_disjoint(alx, aly, alz, ahx, ahy, ahz, blx, bly, blz, bhx, bhy, bhz,
                  m00, m01, m02, m10, m11, m12, m20, m21, m22, tx, ty, tz):
    """Separating-axis test of box A ([al, ah] in A's frame) and box B ([bl, bh] in B's
    frame); ``p_B = M p_A + t``.  True when they are disjoint (or a box is empty)."""
    if alx > ahx or blx > bhx:
        return True
    a0 = 0.5 * (ahx - alx)
    a1 = 0.5 * (ahy - aly)
    a2 = 0.5 * (ahz - alz)
    b0 = 0.5 * (bhx - blx)
    b1 = 0.5 * (bhy - bly)
    b2 = 0.5 * (bhz - blz)
    cx = 0.5 * (ahx + alx)
    cy = 0.5 * (ahy + aly)
    cz = 0.5 * (ahz + alz)
    # centre of A's box relative to B's box centre, in B's frame
    T0 = m00 * cx + m01 * cy + m02 * cz + tx - 0.5 * (bhx + blx)
    T1 = m10 * cx + m11 * cy + m12 * cz + ty - 0.5 * (bhy + bly)
    T2 = m20 * cx + m21 * cy + m22 * cz + tz - 0.5 * (bhz + blz)
    eps = 1e-12
    A00 = abs(m00) + eps
    A01 = abs(m01) + eps
    A02 = abs(m02) + eps
    A10 = abs(m10) + eps
    A11 = abs(m11) + eps
    A12 = abs(m12) + eps
    A20 = abs(m20) + eps
    A21 = abs(m21) + eps
    A22 = abs(m22) + eps
    # B's axes
    if abs(T0) > b0 + a0 * A00 + a1 * A01 + a2 * A02:
        return True
    if abs(T1) > b1 + a0 * A10 + a1 * A11 + a2 * A12:
        return True
    if abs(T2) > b2 + a0 * A20 + a1 * A21 + a2 * A22:
        return True
    # A's axes (columns of M)
    if abs(T0 * m00 + T1 * m10 + T2 * m20) > a0 + b0 * A00 + b1 * A10 + b2 * A20:
        return True
    if abs(T0 * m01 + T1 * m11 + T2 * m21) > a1 + b0 * A01 + b1 * A11 + b2 * A21:
        return True
    if abs(T0 * m02 + T1 * m12 + T2 * m22) > a2 + b0 * A02 + b1 * A12 + b2 * A22:
        return True
    # cross products e_Bi x u_Aj
    if abs(T2 * m10 - T1 * m20) > b1 * A20 + b2 * A10 + a1 * A02 + a2 * A01:
        return True
    if abs(T2 * m11 - T1 * m21) > b1 * A21 + b2 * A11 + a0 * A02 + a2 * A00:
        return True
    if abs(T2 * m12 - T1 * m22) > b1 * A22 + b2 * A12 + a0 * A01 + a1 * A00:
        return True
    if abs(T0 * m20 - T2 * m00) > b0 * A20 + b2 * A00 + a1 * A12 + a2 * A11:
        return True
    if abs(T0 * m21 - T2 * m01) > b0 * A21 + b2 * A01 + a0 * A12 + a2 * A10:
        return True
    if abs(T0 * m22 - T2 * m02) > b0 * A22 + b2 * A02 + a0 * A11 + a1 * A10:
        return True
    if abs(T1 * m00 - T0 * m10) > b0 * A10 + b1 * A00 + a1 * A22 + a2 * A21:
        return True
    if abs(T1 * m01 - T0 * m11) > b0 * A11 + b1 * A01 + a0 * A22 + a2 * A20:
        return True
    if abs(T1 * m02 - T0 * m12) > b0 * A12 + b1 * A02 + a0 * A21 + a1 * A20:
        return True
    return False


@njit(cache=True, inline="always")
def _phi_scalar(tb, data, goff, gnx, gny, gnz, gox, goy, goz, ghx, ghy, ghz, rs, cr, chl, px, py, pz):
    """:func:`body_sdf` of one shape with its table entries passed as scalars (one
    array argument: no per-call array bookkeeping in the hot loops)."""
    if tb == 2:
        return sdf_grid(data, goff, gnx, gny, gnz, gox, goy, goz, ghx, ghy, ghz, px, py, pz)
    if tb == 1:
        d, gx, gy, gz = sdf_cylinder(px, py, pz, cr, chl)
        return True, d, gx, gy, gz
    rr = math.sqrt(px * px + py * py + pz * pz)
    if rr > 1e-300:
        return True, rr - rs, px / rr, py / rr, pz / rr
    return True, -rs, 0.0, 0.0, 1.0


#: node skin of the narrow phase's node lists (:func:`nodes_into`), as a fraction of the
#: smaller body size of a pair
NODE_SKIN = 0.02
#: capacity of one pair direction's node list (entries of ``Pairs.nc_idx``)
NODE_LIST_CAPACITY = 64


@njit(cache=True, inline="always")
def _add_node(dmax, sw, gxs, gys, gzs, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz, w, gx, gy, gz, px, py, pz):
    """One penetrating node (penetration w, gradient g, position p; B's frame) added to the
    sums of :func:`nodes_into` (the same operations, in the same order, as its full loop)."""
    g = math.sqrt(gx * gx + gy * gy + gz * gz)
    if g > 0.0:
        gx /= g
        gy /= g
        gz /= g
    if w > dmax:
        dmax = w
    sw += w
    gxs += w * gx
    gys += w * gy
    gzs += w * gz
    pxs += w * px
    pys += w * py
    pzs += w * pz
    sxx += w * px * px
    syy += w * py * py
    szz += w * pz * pz
    sxy += w * px * py
    sxz += w * px * pz
    syz += w * py * pz
    return dmax, sw, gxs, gys, gzs, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz


@njit(cache=True)
def _clearance(cx, cy, cz, r, ex, ey, ez, bndb, m00, m01, m02, m10, m11, m12, m20, m21, m22, tx, ty, tz,
               gox, goy, goz, gex, gey, gez, tb, data, goff, gnx, gny, gnz, g0x, g0y, g0z, ghx, ghy, ghz, rs, cr, chl,
               lipb, skin):
    """Lower bound of the distance any point within ``r`` of the A-frame centre ``c`` must
    move (relative to B) before it can lie inside B's bounding sphere, inside B's solid
    box and at ``phi_B < 0`` (the cluster tests of :func:`nodes_into` as a distance;
    ``phi_B`` is evaluated only while the bound is below ``skin``)."""
    fx = cx - ex
    fy = cy - ey
    fz = cz - ez
    best = math.sqrt(fx * fx + fy * fy + fz * fz) - bndb - r
    qx = m00 * cx + m01 * cy + m02 * cz + tx
    qy = m10 * cx + m11 * cy + m12 * cz + ty
    qz = m20 * cx + m21 * cy + m22 * cz + tz
    ux = gox - qx if qx < gox else (qx - gex if qx > gex else 0.0)
    uy = goy - qy if qy < goy else (qy - gey if qy > gey else 0.0)
    uz = goz - qz if qz < goz else (qz - gez if qz > gez else 0.0)
    d = math.sqrt(ux * ux + uy * uy + uz * uz) - r
    if d > best:
        best = d
    if best < skin:
        ok, phi, gx, gy, gz = _phi_scalar(tb, data, goff, gnx, gny, gnz, g0x, g0y, g0z, ghx, ghy, ghz, rs, cr, chl,
                                          qx, qy, qz)
        if ok:
            d = phi / lipb - r
            if d > best:
                best = d
    return best


@njit(cache=True)
def nodes_into(shapes, sa, xa, qa, sb, xb, qb, m2, off, cache=None, slot=-1):
    """Nodes of body A (shape ``sa``) against the signed distance of body B.

    The nodes are visited cluster by cluster (``shapes.clu_*``, ``shapes.sup_*``, see
    :func:`lbdem.dem.bodies.pack_shapes`): a cluster of bounding radius r_c whose
    centre lies farther than ``bound_B + r_c`` from B's centre, outside B's grid by
    more than r_c, or at ``phi_B(c) > L_B r_c`` (L_B: Lipschitz bound of phi_B) holds
    no penetrating node and is skipped whole; the result is the same as testing every
    node.

    Returns a :class:`~lbdem.dem.records.NodeSums` ``(dmax, sw, gx, gy, gz, px, py, pz,
    nevals)``: the deepest penetration,
    the sum of penetrations, the penetration-weighted sums of ``grad phi_B`` (lab)
    and of node positions (lab), and the number of node evaluations; ``m2[off:off+6]``
    receives the central second moment of the penetrating nodes (lab).

    Node skin (``cache``: a :class:`~lbdem.dem.records.Pairs` record, ``slot`` = 2 pair
    + direction; None: every call traverses the clusters as above).  A traversal
    also lists, in traversal order, the nodes whose *clearance* (a distance they must
    move relative to B before they can penetrate: to B's bounding sphere, to B's solid
    box, or ``phi_B / L_B``) is below the skin ``m = NODE_SKIN x min(size_A, size_B)``,
    and keeps the relative pose (``M``, ``t``) it was made at.  While every node of A
    has moved less than ``m`` relative to B since then (bound ``|M - M_ref|_F
    max|a| + |t - t_ref|``), only the listed nodes are evaluated: the others cannot
    penetrate, and the listed ones are summed in the same order, so the sums are
    bitwise those of the full traversal.  A list longer than the slot's capacity is
    not kept (full traversals until the pose has moved by ``m``, then a new try).
    """
    sbound = shapes.sbound
    node_off = shapes.node_off
    nodes = shapes.nodes
    sdf_dims = shapes.sdf_dims
    sdf_org = shapes.sdf_org
    sdf_h = shapes.sdf_h
    sdf_data = shapes.sdf_data
    clu_node = shapes.clu_node
    clu_c = shapes.clu_c
    clu_r = shapes.clu_r
    nbox = shapes.nbox
    sol = shapes.sol
    sup_off = shapes.sup_off
    sup_clu = shapes.sup_clu
    sup_c = shapes.sup_c
    sup_r = shapes.sup_r
    Ra = quat_matrix_entries_nb(qa[0], qa[1], qa[2], qa[3])
    Rb = quat_matrix_entries_nb(qb[0], qb[1], qb[2], qb[3])
    # M = Rb^T Ra ; t = Rb^T (xa - xb)
    m00 = Rb[0] * Ra[0] + Rb[3] * Ra[3] + Rb[6] * Ra[6]
    m01 = Rb[0] * Ra[1] + Rb[3] * Ra[4] + Rb[6] * Ra[7]
    m02 = Rb[0] * Ra[2] + Rb[3] * Ra[5] + Rb[6] * Ra[8]
    m10 = Rb[1] * Ra[0] + Rb[4] * Ra[3] + Rb[7] * Ra[6]
    m11 = Rb[1] * Ra[1] + Rb[4] * Ra[4] + Rb[7] * Ra[7]
    m12 = Rb[1] * Ra[2] + Rb[4] * Ra[5] + Rb[7] * Ra[8]
    m20 = Rb[2] * Ra[0] + Rb[5] * Ra[3] + Rb[8] * Ra[6]
    m21 = Rb[2] * Ra[1] + Rb[5] * Ra[4] + Rb[8] * Ra[7]
    m22 = Rb[2] * Ra[2] + Rb[5] * Ra[5] + Rb[8] * Ra[8]
    dx = xa[0] - xb[0]
    dy = xa[1] - xb[1]
    dz = xa[2] - xb[2]
    tx = Rb[0] * dx + Rb[3] * dy + Rb[6] * dz
    ty = Rb[1] * dx + Rb[4] * dy + Rb[7] * dz
    tz = Rb[2] * dx + Rb[5] * dy + Rb[8] * dz
    bb = sbound[sb] * sbound[sb]
    # offset of B's centre in A's frame: nodes farther than bound_B from it are skipped
    # before the full transform (|n - e|^2 > bound_B^2)
    ex = -(Ra[0] * dx + Ra[3] * dy + Ra[6] * dz)
    ey = -(Ra[1] * dx + Ra[4] * dy + Ra[7] * dz)
    ez = -(Ra[2] * dx + Ra[5] * dy + Ra[8] * dz)
    thr = bb - (ex * ex + ey * ey + ez * ez)
    dmax = 0.0
    sw = 0.0
    gxs = 0.0
    gys = 0.0
    gzs = 0.0
    pxs = 0.0
    pys = 0.0
    pzs = 0.0
    sxx = 0.0
    syy = 0.0
    szz = 0.0
    sxy = 0.0
    sxz = 0.0
    syz = 0.0
    n0 = node_off[sa]
    n1 = node_off[sa + 1]
    bndb = sbound[sb]
    lipb = shapes.slip[sb]
    tb = shapes.stype[sb]
    goff = shapes.sdf_off[sb]
    gnx = sdf_dims[sb, 0]
    gny = sdf_dims[sb, 1]
    gnz = sdf_dims[sb, 2]
    g0x = sdf_org[sb, 0]
    g0y = sdf_org[sb, 1]
    g0z = sdf_org[sb, 2]
    ghx = sdf_h[sb, 0]
    ghy = sdf_h[sb, 1]
    ghz = sdf_h[sb, 2]
    brs = shapes.srad[sb]
    bcr = shapes.scyl[sb, 0]
    bchl = shapes.scyl[sb, 1]
    # B's solid box (outside it phi_B >= 0), B's frame
    gox = sol[sb, 0, 0]
    goy = sol[sb, 0, 1]
    goz = sol[sb, 0, 2]
    gex = sol[sb, 1, 0]
    gey = sol[sb, 1, 1]
    gez = sol[sb, 1, 2]
    if _obb_disjoint(nbox[sa, 0, 0], nbox[sa, 0, 1], nbox[sa, 0, 2], nbox[sa, 1, 0], nbox[sa, 1, 1],
                     nbox[sa, 1, 2], gox, goy, goz, gex, gey, gez,
                     m00, m01, m02, m10, m11, m12, m20, m21, m22, tx, ty, tz):
        _zero6(m2, off)
        return NodeSums(dmax=0.0, sw=0.0, gx=0.0, gy=0.0, gz=0.0, px=0.0, py=0.0, pz=0.0, nevals=n1 - n0)
    done = False
    if cache is not None:
        if slot >= 0 and cache.nc_off[slot + 1] > cache.nc_off[slot]:
            base = cache.nc_off[slot]
            cap = cache.nc_off[slot + 1] - base
            ref = cache.nc_ref[slot]
            ncached = cache.nc_n[slot]
            mode = 2  # 2: traverse and list, 1: listed nodes only, 0: traverse (list overflowed)
            if ncached != -1:
                amax = math.sqrt(shapes.sbox[sa, 0] ** 2 + shapes.sbox[sa, 1] ** 2 + shapes.sbox[sa, 2] ** 2)
                dm = ((m00 - ref[0]) ** 2 + (m01 - ref[1]) ** 2 + (m02 - ref[2]) ** 2 + (m10 - ref[3]) ** 2
                      + (m11 - ref[4]) ** 2 + (m12 - ref[5]) ** 2 + (m20 - ref[6]) ** 2 + (m21 - ref[7]) ** 2
                      + (m22 - ref[8]) ** 2)
                dt2 = (tx - ref[9]) ** 2 + (ty - ref[10]) ** 2 + (tz - ref[11]) ** 2
                moved = math.sqrt(dm) * amax + math.sqrt(dt2)
                if moved * (1.0 + 1e-9) < ref[12]:
                    mode = 1 if ncached >= 0 else 0
            if mode == 1:
                idx = cache.nc_idx
                for u in range(base, base + ncached):
                    k = idx[u]
                    ax = nodes[k, 0]
                    ay = nodes[k, 1]
                    az = nodes[k, 2]
                    if ax * (ax - 2.0 * ex) + ay * (ay - 2.0 * ey) + az * (az - 2.0 * ez) > thr:
                        continue
                    px = m00 * ax + m01 * ay + m02 * az + tx
                    py = m10 * ax + m11 * ay + m12 * az + ty
                    pz = m20 * ax + m21 * ay + m22 * az + tz
                    if px * px + py * py + pz * pz > bb:
                        continue
                    ok, phi, gx, gy, gz = _phi_scalar(tb, sdf_data, goff, gnx, gny, gnz, g0x, g0y, g0z,
                                                      ghx, ghy, ghz, brs, bcr, bchl, px, py, pz)
                    if ok and phi < 0.0:
                        dmax, sw, gxs, gys, gzs, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz = _add_node(
                            dmax, sw, gxs, gys, gzs, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz,
                            -phi, gx, gy, gz, px, py, pz)
                done = True
            elif mode == 2:
                skin = NODE_SKIN * min(shapes.ssize[sa], shapes.ssize[sb])
                cnt = 0
                over = False
                idx = cache.nc_idx
                for sg in range(sup_off[sa], sup_off[sa + 1]):
                    rr = sup_r[sg]
                    if _clearance(sup_c[sg, 0], sup_c[sg, 1], sup_c[sg, 2], rr, ex, ey, ez, bndb,
                                  m00, m01, m02, m10, m11, m12, m20, m21, m22, tx, ty, tz,
                                  gox, goy, goz, gex, gey, gez, tb, sdf_data, goff, gnx, gny, gnz, g0x, g0y, g0z,
                                  ghx, ghy, ghz, brs, bcr, bchl, lipb, skin) >= skin:
                        continue
                    for c in range(sup_clu[sg], sup_clu[sg + 1]):
                        rr = clu_r[c]
                        if _clearance(clu_c[c, 0], clu_c[c, 1], clu_c[c, 2], rr, ex, ey, ez, bndb,
                                      m00, m01, m02, m10, m11, m12, m20, m21, m22, tx, ty, tz,
                                      gox, goy, goz, gex, gey, gez, tb, sdf_data, goff, gnx, gny, gnz, g0x, g0y,
                                      g0z, ghx, ghy, ghz, brs, bcr, bchl, lipb, skin) >= skin:
                            continue
                        for k in range(clu_node[c], clu_node[c + 1]):
                            ax = nodes[k, 0]
                            ay = nodes[k, 1]
                            az = nodes[k, 2]
                            px = m00 * ax + m01 * ay + m02 * az + tx
                            py = m10 * ax + m11 * ay + m12 * az + ty
                            pz = m20 * ax + m21 * ay + m22 * az + tz
                            r2 = px * px + py * py + pz * pz
                            if math.sqrt(r2) - bndb >= skin:
                                continue  # outside B's bounding sphere by the skin: neither now nor later
                            ux = gox - px if px < gox else (px - gex if px > gex else 0.0)
                            uy = goy - py if py < goy else (py - gey if py > gey else 0.0)
                            uz = goz - pz if pz < goz else (pz - gez if pz > gez else 0.0)
                            if ux * ux + uy * uy + uz * uz >= skin * skin:
                                continue  # outside B's solid box by the skin: phi_B >= 0 there
                            ok, phi, gx, gy, gz = _phi_scalar(tb, sdf_data, goff, gnx, gny, gnz, g0x, g0y, g0z,
                                                              ghx, ghy, ghz, brs, bcr, bchl, px, py, pz)
                            if ok and phi >= lipb * skin:
                                continue
                            if cnt < cap:
                                idx[base + cnt] = k
                                cnt += 1
                            else:
                                over = True
                            # the full traversal's node tests, in its order
                            if ax * (ax - 2.0 * ex) + ay * (ay - 2.0 * ey) + az * (az - 2.0 * ez) > thr:
                                continue
                            if r2 > bb:
                                continue
                            if ok and phi < 0.0:
                                dmax, sw, gxs, gys, gzs, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz = _add_node(
                                    dmax, sw, gxs, gys, gzs, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz,
                                    -phi, gx, gy, gz, px, py, pz)
                cache.nc_n[slot] = -2 if over else cnt
                ref[0] = m00
                ref[1] = m01
                ref[2] = m02
                ref[3] = m10
                ref[4] = m11
                ref[5] = m12
                ref[6] = m20
                ref[7] = m21
                ref[8] = m22
                ref[9] = tx
                ref[10] = ty
                ref[11] = tz
                ref[12] = skin
                done = True
    if not done:
        for sg in range(sup_off[sa], sup_off[sa + 1]):
            # super-cluster, then cluster: no node within r of a centre c can be inside B
            # when c is farther than bound_B + r from B's centre (e), farther than r from
            # B's solid box, or at phi_B(c) > L_B r
            fx = sup_c[sg, 0] - ex
            fy = sup_c[sg, 1] - ey
            fz = sup_c[sg, 2] - ez
            lim = bndb + sup_r[sg]
            if fx * fx + fy * fy + fz * fz > lim * lim:
                continue
            qx = m00 * sup_c[sg, 0] + m01 * sup_c[sg, 1] + m02 * sup_c[sg, 2] + tx
            qy = m10 * sup_c[sg, 0] + m11 * sup_c[sg, 1] + m12 * sup_c[sg, 2] + ty
            qz = m20 * sup_c[sg, 0] + m21 * sup_c[sg, 1] + m22 * sup_c[sg, 2] + tz
            ux = gox - qx if qx < gox else (qx - gex if qx > gex else 0.0)
            uy = goy - qy if qy < goy else (qy - gey if qy > gey else 0.0)
            uz = goz - qz if qz < goz else (qz - gez if qz > gez else 0.0)
            if ux * ux + uy * uy + uz * uz > sup_r[sg] * sup_r[sg]:
                continue
            ok, phi, gx, gy, gz = _phi_scalar(tb, sdf_data, goff, gnx, gny, gnz, g0x, g0y, g0z, ghx, ghy, ghz,
                                              brs, bcr, bchl, qx, qy, qz)
            if ok and phi > lipb * sup_r[sg]:
                continue
            for c in range(sup_clu[sg], sup_clu[sg + 1]):
                fx = clu_c[c, 0] - ex
                fy = clu_c[c, 1] - ey
                fz = clu_c[c, 2] - ez
                lim = bndb + clu_r[c]
                if fx * fx + fy * fy + fz * fz > lim * lim:
                    continue
                qx = m00 * clu_c[c, 0] + m01 * clu_c[c, 1] + m02 * clu_c[c, 2] + tx
                qy = m10 * clu_c[c, 0] + m11 * clu_c[c, 1] + m12 * clu_c[c, 2] + ty
                qz = m20 * clu_c[c, 0] + m21 * clu_c[c, 1] + m22 * clu_c[c, 2] + tz
                ux = gox - qx if qx < gox else (qx - gex if qx > gex else 0.0)
                uy = goy - qy if qy < goy else (qy - gey if qy > gey else 0.0)
                uz = goz - qz if qz < goz else (qz - gez if qz > gez else 0.0)
                if ux * ux + uy * uy + uz * uz > clu_r[c] * clu_r[c]:
                    continue
                ok, phi, gx, gy, gz = _phi_scalar(tb, sdf_data, goff, gnx, gny, gnz, g0x, g0y, g0z, ghx, ghy, ghz,
                                                  brs, bcr, bchl, qx, qy, qz)
                if ok and phi > lipb * clu_r[c]:
                    continue
                for k in range(clu_node[c], clu_node[c + 1]):
                    ax = nodes[k, 0]
                    ay = nodes[k, 1]
                    az = nodes[k, 2]
                    if ax * (ax - 2.0 * ex) + ay * (ay - 2.0 * ey) + az * (az - 2.0 * ez) > thr:
                        continue
                    px = m00 * ax + m01 * ay + m02 * az + tx
                    py = m10 * ax + m11 * ay + m12 * az + ty
                    pz = m20 * ax + m21 * ay + m22 * az + tz
                    if px * px + py * py + pz * pz > bb:
                        continue
                    ok, phi, gx, gy, gz = _phi_scalar(tb, sdf_data, goff, gnx, gny, gnz, g0x, g0y, g0z,
                                                      ghx, ghy, ghz, brs, bcr, bchl, px, py, pz)
                    if ok and phi < 0.0:
                        dmax, sw, gxs, gys, gzs, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz = _add_node(
                            dmax, sw, gxs, gys, gzs, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz,
                            -phi, gx, gy, gz, px, py, pz)
    nev = n1 - n0
    if sw == 0.0:
        _zero6(m2, off)
        return NodeSums(dmax=0.0, sw=0.0, gx=0.0, gy=0.0, gz=0.0, px=0.0, py=0.0, pz=0.0, nevals=nev)
    _central_to_lab(Rb, sw, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz, m2, off)
    # to lab: vectors R_b v, points x_b + R_b p
    lgx = Rb[0] * gxs + Rb[1] * gys + Rb[2] * gzs
    lgy = Rb[3] * gxs + Rb[4] * gys + Rb[5] * gzs
    lgz = Rb[6] * gxs + Rb[7] * gys + Rb[8] * gzs
    lpx = xb[0] * sw + Rb[0] * pxs + Rb[1] * pys + Rb[2] * pzs
    lpy = xb[1] * sw + Rb[3] * pxs + Rb[4] * pys + Rb[5] * pzs
    lpz = xb[2] * sw + Rb[6] * pxs + Rb[7] * pys + Rb[8] * pzs
    return NodeSums(dmax=dmax, sw=sw, gx=lgx, gy=lgy, gz=lgz, px=lpx, py=lpy, pz=lpz, nevals=nev)


@njit(cache=True)
def nodes_into_sphere(shapes, sa, xa, qa, xs, rs, m2, off):
    """Nodes of body A against a sphere (centre xs, radius rs); as :func:`nodes_into`
    but the weighted normal is ``-grad phi_sphere`` (pointing from A into the sphere
    is +grad; we return the direction from the sphere towards A)."""
    Ra = quat_matrix_entries_nb(qa[0], qa[1], qa[2], qa[3])
    dx = xs[0] - xa[0]
    dy = xs[1] - xa[1]
    dz = xs[2] - xa[2]
    cx = Ra[0] * dx + Ra[3] * dy + Ra[6] * dz
    cy = Ra[1] * dx + Ra[4] * dy + Ra[7] * dz
    cz = Ra[2] * dx + Ra[5] * dy + Ra[8] * dz
    rr = rs * rs
    dmax = 0.0
    sw = 0.0
    gxs = 0.0
    gys = 0.0
    gzs = 0.0
    pxs = 0.0
    pys = 0.0
    pzs = 0.0
    sxx = 0.0
    syy = 0.0
    szz = 0.0
    sxy = 0.0
    sxz = 0.0
    syz = 0.0
    node_off = shapes.node_off
    nodes = shapes.nodes
    clu_node = shapes.clu_node
    clu_c = shapes.clu_c
    clu_r = shapes.clu_r
    n0 = node_off[sa]
    n1 = node_off[sa + 1]
    for c in range(shapes.clu_off[sa], shapes.clu_off[sa + 1]):
        fx = clu_c[c, 0] - cx
        fy = clu_c[c, 1] - cy
        fz = clu_c[c, 2] - cz
        lim = rs + clu_r[c]
        if fx * fx + fy * fy + fz * fz >= lim * lim:
            continue
        for k in range(clu_node[c], clu_node[c + 1]):
            ax = nodes[k, 0] - cx
            ay = nodes[k, 1] - cy
            az = nodes[k, 2] - cz
            d2 = ax * ax + ay * ay + az * az
            if d2 >= rr:
                continue
            d = math.sqrt(d2)
            w = rs - d
            if d > 0.0:
                ax /= d
                ay /= d
                az /= d
            if w > dmax:
                dmax = w
            sw += w
            gxs += w * ax
            gys += w * ay
            gzs += w * az
            qx = nodes[k, 0]
            qy = nodes[k, 1]
            qz = nodes[k, 2]
            pxs += w * qx
            pys += w * qy
            pzs += w * qz
            sxx += w * qx * qx
            syy += w * qy * qy
            szz += w * qz * qz
            sxy += w * qx * qy
            sxz += w * qx * qz
            syz += w * qy * qz
    nev = n1 - n0
    if sw == 0.0:
        _zero6(m2, off)
        return NodeSums(dmax=0.0, sw=0.0, gx=0.0, gy=0.0, gz=0.0, px=0.0, py=0.0, pz=0.0, nevals=nev)
    _central_to_lab(Ra, sw, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz, m2, off)
    lgx = Ra[0] * gxs + Ra[1] * gys + Ra[2] * gzs
    lgy = Ra[3] * gxs + Ra[4] * gys + Ra[5] * gzs
    lgz = Ra[6] * gxs + Ra[7] * gys + Ra[8] * gzs
    lpx = xa[0] * sw + Ra[0] * pxs + Ra[1] * pys + Ra[2] * pzs
    lpy = xa[1] * sw + Ra[3] * pxs + Ra[4] * pys + Ra[5] * pzs
    lpz = xa[2] * sw + Ra[6] * pxs + Ra[7] * pys + Ra[8] * pzs
    return NodeSums(dmax=dmax, sw=sw, gx=lgx, gy=lgy, gz=lgz, px=lpx, py=lpy, pz=lpz, nevals=nev)


@njit(cache=True)
def pair_geometry(shapes, si, xi, qi, sj, xj, qj, m2, cache=None, slot=-1):
    """Narrow phase of bodies i and j (shapes ``si``, ``sj`` of the :class:`ShapeTable`
    ``shapes``; ``xj`` = periodic image nearest to ``xi``; quaternions ``qi``, ``qj``;
    ``cache``, ``slot``: the :class:`Pairs` record and 2 x the pair's row, for the node
    lists of :func:`nodes_into`, or None).

    Returns a :class:`~lbdem.dem.records.Contact` ``(delta, nx, ny, nz, cx, cy, cz,
    nevals)`` with n from j to i;
    ``delta <= 0``: no contact.  ``m2[0:6]`` receives the penetration-weighted
    central second moment of the contact patch (m^2, lab; zero for point contacts),
    used by the patch dashpot (``m2`` holds 12 floats: 6-11 are scratch).
    """
    stype = shapes.stype
    srad = shapes.srad
    scyl = shapes.scyl
    ti = stype[si]
    tj = stype[sj]
    _zero6(m2, 0)
    if ti == 0 and tj == 0:
        dx = xi[0] - xj[0]
        dy = xi[1] - xj[1]
        dz = xi[2] - xj[2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        delta = srad[si] + srad[sj] - d
        if delta <= 0.0 or d == 0.0:
            return Contact(delta=delta, nx=0.0, ny=0.0, nz=1.0, cx=xi[0], cy=xi[1], cz=xi[2], nevals=0)
        nx = dx / d
        ny = dy / d
        nz = dz / d
        a = srad[sj] - 0.5 * delta
        return Contact(delta=delta, nx=nx, ny=ny, nz=nz, cx=xj[0] + a * nx, cy=xj[1] + a * ny, cz=xj[2] + a * nz,
                       nevals=0)
    if (ti == 0 and tj == 1) or (ti == 1 and tj == 0):
        # sphere-cylinder, analytic
        if ti == 0:
            xs, sc, xc, qc, sign = xi, sj, xj, qj, 1.0
        else:
            xs, sc, xc, qc, sign = xj, si, xi, qi, -1.0
        ss = si if ti == 0 else sj
        R = quat_matrix_entries_nb(qc[0], qc[1], qc[2], qc[3])
        dx = xs[0] - xc[0]
        dy = xs[1] - xc[1]
        dz = xs[2] - xc[2]
        px = R[0] * dx + R[3] * dy + R[6] * dz
        py = R[1] * dx + R[4] * dy + R[7] * dz
        pz = R[2] * dx + R[5] * dy + R[8] * dz
        phi, gx, gy, gz = sdf_cylinder(px, py, pz, scyl[sc, 0], scyl[sc, 1])
        rs = srad[ss]
        delta = rs - phi
        if delta <= 0.0:
            return Contact(delta=delta, nx=0.0, ny=0.0, nz=1.0, cx=xi[0], cy=xi[1], cz=xi[2], nevals=0)
        # gradient (from cylinder to sphere) in the lab
        nx = R[0] * gx + R[1] * gy + R[2] * gz
        ny = R[3] * gx + R[4] * gy + R[5] * gz
        nz = R[6] * gx + R[7] * gy + R[8] * gz
        a = rs - 0.5 * delta
        cx = xs[0] - a * nx
        cy = xs[1] - a * ny
        cz = xs[2] - a * nz
        return Contact(delta=delta, nx=sign * nx, ny=sign * ny, nz=sign * nz, cx=cx, cy=cy, cz=cz, nevals=1)
    if ti == 0 or tj == 0:
        # sphere against a level set: nodes of the level set in the sphere
        if ti == 0:
            ns = nodes_into_sphere(shapes, sj, xj, qj, xi, srad[si], m2, 0)
            sign = -1.0  # returned normal points from the sphere (i) to j
        else:
            ns = nodes_into_sphere(shapes, si, xi, qi, xj, srad[sj], m2, 0)
            sign = 1.0
        dm = ns.dmax
        sw = ns.sw
        gx = ns.gx
        gy = ns.gy
        gz = ns.gz
        px = ns.px
        py = ns.py
        pz = ns.pz
        nev = ns.nevals
        if sw == 0.0:
            return Contact(delta=0.0, nx=0.0, ny=0.0, nz=1.0, cx=xi[0], cy=xi[1], cz=xi[2], nevals=nev)
        g = math.sqrt(gx * gx + gy * gy + gz * gz)
        if g == 0.0:
            return Contact(delta=0.0, nx=0.0, ny=0.0, nz=1.0, cx=xi[0], cy=xi[1], cz=xi[2], nevals=nev)
        return Contact(delta=dm, nx=sign * gx / g, ny=sign * gy / g, nz=sign * gz / g, cx=px / sw, cy=py / sw,
                       cz=pz / sw, nevals=nev)
    # node-based, both ways (symmetrised master/slave)
    ij = nodes_into(shapes, si, xi, qi, sj, xj, qj, m2, 0, cache, slot)  # nodes of i in j
    ji = nodes_into(shapes, sj, xj, qj, si, xi, qi, m2, 6, cache, slot + 1 if slot >= 0 else -1)  # nodes of j in i
    d1, w1, ne1 = ij.dmax, ij.sw, ij.nevals
    g1x, g1y, g1z, p1x, p1y, p1z = ij.gx, ij.gy, ij.gz, ij.px, ij.py, ij.pz
    d2, w2, ne2 = ji.dmax, ji.sw, ji.nevals
    g2x, g2y, g2z, p2x, p2y, p2z = ji.gx, ji.gy, ji.gz, ji.px, ji.py, ji.pz
    sw = w1 + w2
    if sw == 0.0:
        return Contact(delta=0.0, nx=0.0, ny=0.0, nz=1.0, cx=xi[0], cy=xi[1], cz=xi[2], nevals=ne1 + ne2)
    nx = g1x - g2x
    ny = g1y - g2y
    nz = g1z - g2z
    g = math.sqrt(nx * nx + ny * ny + nz * nz)
    if g == 0.0:
        return Contact(delta=0.0, nx=0.0, ny=0.0, nz=1.0, cx=xi[0], cy=xi[1], cz=xi[2], nevals=ne1 + ne2)
    delta = d1 if d1 > d2 else d2
    # combined central moment about the common centroid
    cx = (p1x + p2x) / sw
    cy = (p1y + p2y) / sw
    cz = (p1z + p2z) / sw
    f1 = w1 / sw
    f2 = w2 / sw
    e1x = p1x / w1 - cx if w1 > 0.0 else 0.0
    e1y = p1y / w1 - cy if w1 > 0.0 else 0.0
    e1z = p1z / w1 - cz if w1 > 0.0 else 0.0
    e2x = p2x / w2 - cx if w2 > 0.0 else 0.0
    e2y = p2y / w2 - cy if w2 > 0.0 else 0.0
    e2z = p2z / w2 - cz if w2 > 0.0 else 0.0
    m2[0] = f1 * (m2[0] + e1x * e1x) + f2 * (m2[6] + e2x * e2x)
    m2[1] = f1 * (m2[1] + e1y * e1y) + f2 * (m2[7] + e2y * e2y)
    m2[2] = f1 * (m2[2] + e1z * e1z) + f2 * (m2[8] + e2z * e2z)
    m2[3] = f1 * (m2[3] + e1x * e1y) + f2 * (m2[9] + e2x * e2y)
    m2[4] = f1 * (m2[4] + e1x * e1z) + f2 * (m2[10] + e2x * e2z)
    m2[5] = f1 * (m2[5] + e1y * e1z) + f2 * (m2[11] + e2y * e2z)
    return Contact(delta=delta, nx=nx / g, ny=ny / g, nz=nz / g, cx=(p1x + p2x) / sw, cy=(p1y + p2y) / sw,
                   cz=(p1z + p2z) / sw, nevals=ne1 + ne2)


@njit(cache=True)
def wall_geometry(shapes, s, xa, qa, ia, walls, k, m2):
    """Narrow phase of body ``ia`` (shape ``s``; positions ``xa``, quaternions ``qa``)
    against wall ``k`` of the :class:`Walls` record ``walls``; returns a :class:`Contact`
    ``(delta, n, x_c, nevals)`` with n pointing from the wall into the container (patch moment in ``m2``)."""
    wt = walls.kind[k]
    wpx = walls.point[k, 0]
    wpy = walls.point[k, 1]
    wpz = walls.point[k, 2]
    wnx = walls.normal[k, 0]
    wny = walls.normal[k, 1]
    wnz = walls.normal[k, 2]
    wr = walls.radius[k]
    stype = shapes.stype
    srad = shapes.srad
    sbound = shapes.sbound
    node_off = shapes.node_off
    nodes = shapes.nodes
    clu_off = shapes.clu_off
    clu_node = shapes.clu_node
    clu_c = shapes.clu_c
    clu_r = shapes.clu_r
    t = stype[s]
    _zero6(m2, 0)
    if wt == 0:
        dist = (xa[ia, 0] - wpx) * wnx + (xa[ia, 1] - wpy) * wny + (xa[ia, 2] - wpz) * wnz
        if dist >= sbound[s]:
            return Contact(delta=0.0, nx=wnx, ny=wny, nz=wnz, cx=xa[ia, 0], cy=xa[ia, 1], cz=xa[ia, 2], nevals=0)
        if t == 0:
            delta = srad[s] - dist
            a = srad[s] - 0.5 * delta
            return Contact(delta=delta, nx=wnx, ny=wny, nz=wnz, cx=xa[ia, 0] - a * wnx, cy=xa[ia, 1] - a * wny,
                           cz=xa[ia, 2] - a * wnz, nevals=0)
        R = quat_matrix_entries_nb(qa[ia, 0], qa[ia, 1], qa[ia, 2], qa[ia, 3])
        bx = R[0] * wnx + R[3] * wny + R[6] * wnz
        by = R[1] * wnx + R[4] * wny + R[7] * wnz
        bz = R[2] * wnx + R[5] * wny + R[8] * wnz
        dmax = 0.0
        sw = 0.0
        pxs = 0.0
        pys = 0.0
        pzs = 0.0
        sxx = 0.0
        syy = 0.0
        szz = 0.0
        sxy = 0.0
        sxz = 0.0
        syz = 0.0
        n0 = node_off[s]
        n1 = node_off[s + 1]
        for c in range(clu_off[s], clu_off[s + 1]):
            # a cluster whose centre is farther than its radius from the plane is clear
            if dist + bx * clu_c[c, 0] + by * clu_c[c, 1] + bz * clu_c[c, 2] >= clu_r[c]:
                continue
            for k in range(clu_node[c], clu_node[c + 1]):
                qx = nodes[k, 0]
                qy = nodes[k, 1]
                qz = nodes[k, 2]
                d = dist + bx * qx + by * qy + bz * qz
                if d < 0.0:
                    w = -d
                    if w > dmax:
                        dmax = w
                    sw += w
                    pxs += w * qx
                    pys += w * qy
                    pzs += w * qz
                    sxx += w * qx * qx
                    syy += w * qy * qy
                    szz += w * qz * qz
                    sxy += w * qx * qy
                    sxz += w * qx * qz
                    syz += w * qy * qz
        if sw == 0.0:
            return Contact(delta=0.0, nx=wnx, ny=wny, nz=wnz, cx=xa[ia, 0], cy=xa[ia, 1], cz=xa[ia, 2],
                           nevals=n1 - n0)
        _central_to_lab(R, sw, pxs, pys, pzs, sxx, syy, szz, sxy, sxz, syz, m2, 0)
        pxs /= sw
        pys /= sw
        pzs /= sw
        cx = xa[ia, 0] + R[0] * pxs + R[1] * pys + R[2] * pzs
        cy = xa[ia, 1] + R[3] * pxs + R[4] * pys + R[5] * pzs
        cz = xa[ia, 2] + R[6] * pxs + R[7] * pys + R[8] * pzs
        return Contact(delta=dmax, nx=wnx, ny=wny, nz=wnz, cx=cx, cy=cy, cz=cz, nevals=n1 - n0)
    # inside of a vertical cylinder
    ex = xa[ia, 0] - wpx
    ey = xa[ia, 1] - wpy
    rho = math.sqrt(ex * ex + ey * ey)
    if rho + sbound[s] <= wr:
        return Contact(delta=0.0, nx=0.0, ny=0.0, nz=1.0, cx=xa[ia, 0], cy=xa[ia, 1], cz=xa[ia, 2], nevals=0)
    if t == 0:
        if rho == 0.0:
            return Contact(delta=0.0, nx=0.0, ny=0.0, nz=1.0, cx=xa[ia, 0], cy=xa[ia, 1], cz=xa[ia, 2], nevals=0)
        ux = ex / rho
        uy = ey / rho
        delta = rho + srad[s] - wr
        a = srad[s] - 0.5 * delta
        return Contact(delta=delta, nx=-ux, ny=-uy, nz=0.0, cx=xa[ia, 0] + a * ux, cy=xa[ia, 1] + a * uy,
                       cz=xa[ia, 2], nevals=0)
    R = quat_matrix_entries_nb(qa[ia, 0], qa[ia, 1], qa[ia, 2], qa[ia, 3])
    dmax = 0.0
    sw = 0.0
    gxs = 0.0
    gys = 0.0
    pxs = 0.0
    pys = 0.0
    pzs = 0.0
    sxx = 0.0
    syy = 0.0
    szz = 0.0
    sxy = 0.0
    sxz = 0.0
    syz = 0.0
    n0 = node_off[s]
    n1 = node_off[s + 1]
    for c in range(clu_off[s], clu_off[s + 1]):
        ax = clu_c[c, 0]
        ay = clu_c[c, 1]
        az = clu_c[c, 2]
        fx = xa[ia, 0] + R[0] * ax + R[1] * ay + R[2] * az - wpx
        fy = xa[ia, 1] + R[3] * ax + R[4] * ay + R[5] * az - wpy
        # every node within r_c of the centre: radius at most rho_c + r_c
        if math.sqrt(fx * fx + fy * fy) + clu_r[c] <= wr:
            continue
        for k in range(clu_node[c], clu_node[c + 1]):
            ax = nodes[k, 0]
            ay = nodes[k, 1]
            az = nodes[k, 2]
            yx = xa[ia, 0] + R[0] * ax + R[1] * ay + R[2] * az
            yy = xa[ia, 1] + R[3] * ax + R[4] * ay + R[5] * az
            fx = yx - wpx
            fy = yy - wpy
            rk = math.sqrt(fx * fx + fy * fy)
            d = rk - wr
            if d > 0.0:
                yz = xa[ia, 2] + R[6] * ax + R[7] * ay + R[8] * az
                if d > dmax:
                    dmax = d
                sw += d
                gxs -= d * fx / rk
                gys -= d * fy / rk
                # positions relative to the body centre (round-off)
                ux = yx - xa[ia, 0]
                uy = yy - xa[ia, 1]
                uz = yz - xa[ia, 2]
                pxs += d * ux
                pys += d * uy
                pzs += d * uz
                sxx += d * ux * ux
                syy += d * uy * uy
                szz += d * uz * uz
                sxy += d * ux * uy
                sxz += d * ux * uz
                syz += d * uy * uz
    if sw == 0.0:
        return Contact(delta=0.0, nx=0.0, ny=0.0, nz=1.0, cx=xa[ia, 0], cy=xa[ia, 1], cz=xa[ia, 2], nevals=n1 - n0)
    _central_to_lab((1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), sw, pxs, pys, pzs, sxx, syy, szz, sxy, sxz,
                    syz, m2, 0)
    pxs += xa[ia, 0] * sw
    pys += xa[ia, 1] * sw
    pzs += xa[ia, 2] * sw
    g = math.sqrt(gxs * gxs + gys * gys)
    return Contact(delta=dmax, nx=gxs / g, ny=gys / g, nz=0.0, cx=pxs / sw, cy=pys / sw, cz=pzs / sw,
                   nevals=n1 - n0)


# --------------------------------------------------------------------------- contact law
@njit(cache=True)
def contact_law(delta, nx, ny, nz, vx, vy, vz, wx, wy, wz, meff, reff, dcap, mu, params, hist, row, flag, a2):
    """Force on body i (and rolling torque on i) for one contact; updates history.

    Parameters
    ----------
    delta : overlap (> 0), m; n : unit normal from j to i
    v : relative velocity of i w.r.t. j at the contact point, m/s
    w : relative angular velocity ``omega_i - omega_j``, 1/s
    meff, reff : effective mass (kg) and radius (m)
    dcap : overlap limit of an initial overlap, m
    mu : friction coefficient
    a2 : squared contact radius (m^2), for the twisting friction
    params : Params; hist (.., HIST), flag (..,): history arrays; row: their row

    Returns
    -------
    ContactForce
        ``(fx, fy, fz, mx, my, mz, energy, cn)``: force and torque on i, elastic
        energy, normal damping coefficient.
    """
    dt = params.dt
    fl = flag[row]
    if fl == 0:
        fl = 2 if delta > dcap else 1
    flag[row] = fl
    de = delta
    if fl == 2 and delta > dcap:
        de = dcap
    if params.law == LAW_LINEAR:
        kn = params.kn
        fel = kn * de
        S = kn
        energy = 0.5 * kn * de * de
        kt = params.kt_ratio * kn
    else:
        es = params.e_star
        sq = math.sqrt(reff * de)
        fel = 4.0 / 3.0 * es * sq * de
        S = 2.0 * es * sq
        energy = 8.0 / 15.0 * es * sq * de * de
        kt = 8.0 * params.g_star * math.sqrt(reff * delta)
    if fl == 2:
        if delta > dcap:
            energy += fel * (delta - dcap)
        cn = 2.0 * math.sqrt(meff * S)
    else:
        cn = params.damping * math.sqrt(meff * S)
    vn = vx * nx + vy * ny + vz * nz
    fn = fel - cn * vn
    if fn < 0.0:
        fn = 0.0
    # tangential: incremental elastic force (history), rotated into the tangent plane
    vtx = vx - vn * nx
    vty = vy - vn * ny
    vtz = vz - vn * nz
    sx = hist[row, 0]
    sy = hist[row, 1]
    sz = hist[row, 2]
    mag0 = math.sqrt(sx * sx + sy * sy + sz * sz)
    if mag0 > 0.0:
        sn = sx * nx + sy * ny + sz * nz
        sx -= sn * nx
        sy -= sn * ny
        sz -= sn * nz
        mag1 = math.sqrt(sx * sx + sy * sy + sz * sz)
        if mag1 > 0.0:
            f = mag0 / mag1
            sx *= f
            sy *= f
            sz *= f
        # Mindlin unloading: the elastic tangential force shrinks with k_t
        dprev = hist[row, 6]
        if params.law != LAW_LINEAR and delta < dprev and dprev > 0.0:
            f = math.sqrt(delta / dprev)
            sx *= f
            sy *= f
            sz *= f
    hist[row, 6] = delta
    sx -= kt * vtx * dt
    sy -= kt * vty * dt
    sz -= kt * vtz * dt
    ct = params.damping * math.sqrt(meff * kt)
    ftx = sx - ct * vtx
    fty = sy - ct * vty
    ftz = sz - ct * vtz
    ft = math.sqrt(ftx * ftx + fty * fty + ftz * ftz)
    fmax = mu * fn
    if ft > fmax:
        if ft > 0.0:
            f = fmax / ft
            ftx *= f
            fty *= f
            ftz *= f
        sx = ftx
        sy = fty
        sz = ftz
    hist[row, 0] = sx
    hist[row, 1] = sy
    hist[row, 2] = sz
    if kt > 0.0:
        energy += 0.5 * (sx * sx + sy * sy + sz * sz) / kt
    # rolling resistance
    mx = 0.0
    my = 0.0
    mz = 0.0
    mur = params.mu_roll
    if mur > 0.0:
        wn = wx * nx + wy * ny + wz * nz
        rx = wx - wn * nx
        ry = wy - wn * ny
        rz = wz - wn * nz
        mx = hist[row, 3]
        my = hist[row, 4]
        mz = hist[row, 5]
        m0 = math.sqrt(mx * mx + my * my + mz * mz)
        if m0 > 0.0:
            mn = mx * nx + my * ny + mz * nz
            mx -= mn * nx
            my -= mn * ny
            mz -= mn * nz
            m1 = math.sqrt(mx * mx + my * my + mz * mz)
            if m1 > 0.0:
                f = m0 / m1
                mx *= f
                my *= f
                mz *= f
        kr = 2.25 * S * mur * mur * reff * reff
        mx -= kr * rx * dt
        my -= kr * ry * dt
        mz -= kr * rz * dt
        mm = math.sqrt(mx * mx + my * my + mz * mz)
        mlim = mur * reff * fn
        if mm > mlim:
            f = mlim / mm if mm > 0.0 else 0.0
            mx *= f
            my *= f
            mz *= f
        hist[row, 3] = mx
        hist[row, 4] = my
        hist[row, 5] = mz
        if kr > 0.0:
            energy += 0.5 * (mx * mx + my * my + mz * mz) / kr
    # twisting (spinning) friction: elastic-plastic torque about n, stiffness
    # k_t a^2 / 2 of a circular contact of radius a, limited to 2/3 mu F_n a
    ktw = 0.5 * kt * a2
    mt = hist[row, 7] - ktw * (wx * nx + wy * ny + wz * nz) * dt
    mtl = 2.0 / 3.0 * mu * fn * math.sqrt(a2)
    if mt > mtl:
        mt = mtl
    elif mt < -mtl:
        mt = -mtl
    hist[row, 7] = mt
    if ktw > 0.0:
        energy += 0.5 * mt * mt / ktw
    mx += mt * nx
    my += mt * ny
    mz += mt * nz
    return ContactForce(fx=fn * nx + ftx, fy=fn * ny + fty, fz=fn * nz + ftz, mx=mx, my=my, mz=mz, energy=energy,
                        cn=cn)


@njit(cache=True, inline="always")
def _clear(hist, flag, row):
    for c in range(HIST):
        hist[row, c] = 0.0
    flag[row] = 0


@njit(cache=True, inline="always")
def _contact_radius2(m2, nx, ny, nz, a2_point):
    """Squared contact radius: ``R* delta`` of a curved contact, or twice the polar
    second moment of a node patch (a uniform disc of radius a gives a^2)."""
    tr = m2[0] + m2[1] + m2[2]
    nmn = (nx * (m2[0] * nx + m2[3] * ny + m2[4] * nz) + ny * (m2[3] * nx + m2[1] * ny + m2[5] * nz)
           + nz * (m2[4] * nx + m2[5] * ny + m2[2] * nz))
    a2 = 2.0 * (tr - nmn)
    return a2 if a2 > a2_point else a2_point


@njit(cache=True, inline="always")
def _box_gap(q, dx, dy, dz, sbox, s):
    """Distance from the point ``centre + d`` (lab offset d from a body's centre,
    orientation q) to that body's body-frame bounding box of shape ``s``."""
    R = quat_matrix_entries_nb(q[0], q[1], q[2], q[3])
    px = abs(R[0] * dx + R[3] * dy + R[6] * dz) - sbox[s, 0]
    py = abs(R[1] * dx + R[4] * dy + R[7] * dz) - sbox[s, 1]
    pz = abs(R[2] * dx + R[5] * dy + R[8] * dz) - sbox[s, 2]
    px = px if px > 0.0 else 0.0
    py = py if py > 0.0 else 0.0
    pz = pz if pz > 0.0 else 0.0
    return math.sqrt(px * px + py * py + pz * pz)


@njit(cache=True, inline="always")
def patch_damping(m2, nx, ny, nz, wx, wy, wz, cn):
    """Torque on i of the normal dashpot spread over a contact patch.

    With the dashpot ``cn`` shared among the penetrating nodes in proportion to their
    penetration, relative rotation ``omega`` about an axis in the tangent plane
    (rocking of a flat face) is resisted by ``T = -cn (M2 (n x omega)) x n``, with
    ``M2`` the penetration-weighted central second moment of the patch (m^2).
    Zero for point contacts; purely dissipative.
    """
    if m2[0] == 0.0 and m2[1] == 0.0 and m2[2] == 0.0:
        return 0.0, 0.0, 0.0
    ux = ny * wz - nz * wy
    uy = nz * wx - nx * wz
    uz = nx * wy - ny * wx
    vx = m2[0] * ux + m2[3] * uy + m2[4] * uz
    vy = m2[3] * ux + m2[1] * uy + m2[5] * uz
    vz = m2[4] * ux + m2[5] * uy + m2[2] * uz
    return (-cn * (vy * nz - vz * ny), -cn * (vz * nx - vx * nz), -cn * (vx * ny - vy * nx))


# --------------------------------------------------------------------------- kernels
@njit(cache=True, parallel=True)
def pair_forces(bodies, pairs, frame, params, shapes):
    """Contact forces of all candidate pairs (parallel over the first body).

    Parameters
    ----------
    bodies : Bodies
        Reads ``pos``, ``vel``, ``omega``, ``quat``, ``sid``, ``mass``, ``asleep`` (a
        pair of two asleep bodies is skipped, its state kept); adds node evaluations to
        ``node_evals[i]``.
    pairs : Pairs
        Writes per pair: ``force`` on i, ``torque_i``, ``torque_j``, ``overlap``,
        ``energy``; updates ``hist`` and ``flag``.
    frame : Frame
    params : Params
    shapes : ShapeTable
    """
    x = bodies.pos
    v = bodies.vel
    w = bodies.omega
    q = bodies.quat
    sid = bodies.sid
    mass = bodies.mass
    nev = bodies.node_evals
    asleep = bodies.asleep
    start = pairs.start
    pj = pairs.pj
    hist = pairs.hist
    flag = pairs.flag
    pF = pairs.force
    pTi = pairs.torque_i
    pTj = pairs.torque_j
    pdelta = pairs.overlap
    pE = pairs.energy
    length = frame.length
    periodic = frame.periodic
    stype = shapes.stype
    srad = shapes.srad
    sbound = shapes.sbound
    ssize = shapes.ssize
    sbox = shapes.sbox
    N = x.shape[0]
    cap = params.cap
    mu = params.mu
    scratch = np.empty((N, 16))  # per-body scratch rows (no allocation inside the loop)
    for i in prange(N):
        si = sid[i]
        xi = x[i]
        cnt = 0
        xj = scratch[i, 0:3]
        m2 = scratch[i, 3:15]
        sleep_i = asleep[i]
        for p in range(start[i], start[i + 1]):
            j = pj[p]
            if sleep_i and asleep[j]:
                continue  # both held fixed: the pair's state is kept as it was
            sj = sid[j]
            ex = min_image(x[j, 0] - xi[0], length[0], periodic[0])
            ey = min_image(x[j, 1] - xi[1], length[1], periodic[1])
            ez = min_image(x[j, 2] - xi[2], length[2], periodic[2])
            d2 = ex * ex + ey * ey + ez * ez
            rb = sbound[si] + sbound[sj]
            delta = 0.0
            if d2 < rb * rb and stype[si] + stype[sj] > 0:
                # non-spherical pair: the other body's centre must come within its
                # bounding radius of this body's bounding box, both ways
                if _box_gap(q[j], -ex, -ey, -ez, sbox, sj) > sbound[si] or \
                        _box_gap(q[i], ex, ey, ez, sbox, si) > sbound[sj]:
                    d2 = rb * rb + 1.0
            if d2 < rb * rb:
                xj[0] = xi[0] + ex
                xj[1] = xi[1] + ey
                xj[2] = xi[2] + ez
                if stype[si] == 0 and stype[sj] == 0:
                    # sphere-sphere fast path (same as pair_geometry)
                    dd = math.sqrt(d2)
                    delta = srad[si] + srad[sj] - dd
                    if delta > 0.0 and dd > 0.0:
                        nx = -ex / dd
                        ny = -ey / dd
                        nz = -ez / dd
                        aa = srad[sj] - 0.5 * delta
                        cx = xj[0] + aa * nx
                        cy = xj[1] + aa * ny
                        cz = xj[2] + aa * nz
                        for c in range(6):
                            m2[c] = 0.0
                    else:
                        delta = 0.0
                else:
                    geo = pair_geometry(shapes, si, xi, q[i], sj, xj, q[j], m2, pairs, 2 * p)
                    delta = geo.delta
                    nx, ny, nz = geo.nx, geo.ny, geo.nz
                    cx, cy, cz = geo.cx, geo.cy, geo.cz
                    cnt += geo.nevals
            if delta <= 0.0:
                _clear(hist, flag, p)
                for a in range(3):
                    pF[p, a] = 0.0
                    pTi[p, a] = 0.0
                    pTj[p, a] = 0.0
                pdelta[p] = 0.0
                pE[p] = 0.0
                continue
            rix = cx - xi[0]
            riy = cy - xi[1]
            riz = cz - xi[2]
            rjx = cx - xj[0]
            rjy = cy - xj[1]
            rjz = cz - xj[2]
            vx = v[i, 0] + w[i, 1] * riz - w[i, 2] * riy - (v[j, 0] + w[j, 1] * rjz - w[j, 2] * rjy)
            vy = v[i, 1] + w[i, 2] * rix - w[i, 0] * riz - (v[j, 1] + w[j, 2] * rjx - w[j, 0] * rjz)
            vz = v[i, 2] + w[i, 0] * riy - w[i, 1] * rix - (v[j, 2] + w[j, 0] * rjy - w[j, 1] * rjx)
            meff = mass[i] * mass[j] / (mass[i] + mass[j])
            reff = srad[si] * srad[sj] / (srad[si] + srad[sj])
            dcap = cap * min(ssize[si], ssize[sj])
            wrx = w[i, 0] - w[j, 0]
            wry = w[i, 1] - w[j, 1]
            wrz = w[i, 2] - w[j, 2]
            law = contact_law(
                delta, nx, ny, nz, vx, vy, vz, wrx, wry, wrz, meff=meff, reff=reff, dcap=dcap, mu=mu,
                params=params, hist=hist, row=p, flag=flag, a2=_contact_radius2(m2, nx, ny, nz, reff * delta))
            fx, fy, fz = law.fx, law.fy, law.fz
            mx, my, mz = law.mx, law.my, law.mz
            en = law.energy
            cn = law.cn
            dx_, dy_, dz_ = patch_damping(m2, nx, ny, nz, wrx, wry, wrz, cn)
            mx += dx_
            my += dy_
            mz += dz_
            pF[p, 0] = fx
            pF[p, 1] = fy
            pF[p, 2] = fz
            pTi[p, 0] = riy * fz - riz * fy + mx
            pTi[p, 1] = riz * fx - rix * fz + my
            pTi[p, 2] = rix * fy - riy * fx + mz
            pTj[p, 0] = -(rjy * fz - rjz * fy) - mx
            pTj[p, 1] = -(rjz * fx - rjx * fz) - my
            pTj[p, 2] = -(rjx * fy - rjy * fx) - mz
            pdelta[p] = delta
            pE[p] = en
        nev[i] += cnt


@njit(cache=True, inline="always")
def wall_forces_one(a, bodies, walls, params, shapes, m2):
    """Sum of wall forces and torques on body ``a`` (:class:`Bodies` ``bodies``,
    :class:`Walls` ``walls``, whose contact state it updates); returns a
    :class:`WallLoad` ``(fx, fy, fz, tx, ty, tz, nevals)``.  ``m2`` is a scratch array
    of 6 floats."""
    x = bodies.pos
    v = bodies.vel
    w = bodies.omega
    q = bodies.quat
    mass = bodies.mass
    srad = shapes.srad
    ssize = shapes.ssize
    sbound = shapes.sbound
    wtype = walls.kind
    wp = walls.point
    wn = walls.normal
    wr = walls.radius
    nwall = walls.n_walls
    whist = walls.hist
    wflag = walls.flag
    wdelta = walls.overlap
    wE = walls.energy
    s = bodies.sid[a]
    fx = 0.0
    fy = 0.0
    fz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    nev = 0
    mu = params.mu_wall
    xa0 = x[a, 0]
    xa1 = x[a, 1]
    xa2 = x[a, 2]
    bnd = sbound[s]
    for k in range(nwall):
        row = a * nwall + k
        # cheap distance pre-check before the narrow phase
        if wtype[k] == 0:
            far = (xa0 - wp[k, 0]) * wn[k, 0] + (xa1 - wp[k, 1]) * wn[k, 1] + (xa2 - wp[k, 2]) * wn[k, 2] >= bnd
        else:
            ex = xa0 - wp[k, 0]
            ey = xa1 - wp[k, 1]
            far = math.sqrt(ex * ex + ey * ey) + bnd <= wr[k]
        if far:
            if wflag[row] != 0 or wdelta[row] != 0.0:
                _clear(whist, wflag, row)
                wdelta[row] = 0.0
                wE[row] = 0.0
            continue
        geo = wall_geometry(shapes, s, x, q, a, walls, k, m2)
        delta = geo.delta
        nx, ny, nz = geo.nx, geo.ny, geo.nz
        cx, cy, cz = geo.cx, geo.cy, geo.cz
        nev += geo.nevals
        if delta <= 0.0:
            _clear(whist, wflag, row)
            wdelta[row] = 0.0
            wE[row] = 0.0
            continue
        rx = cx - x[a, 0]
        ry = cy - x[a, 1]
        rz = cz - x[a, 2]
        vx = v[a, 0] + w[a, 1] * rz - w[a, 2] * ry
        vy = v[a, 1] + w[a, 2] * rx - w[a, 0] * rz
        vz = v[a, 2] + w[a, 0] * ry - w[a, 1] * rx
        dcap = params.cap * ssize[s]
        law = contact_law(
            delta, nx, ny, nz, vx, vy, vz, w[a, 0], w[a, 1], w[a, 2], meff=mass[a], reff=srad[s], dcap=dcap, mu=mu,
            params=params, hist=whist, row=row, flag=wflag, a2=_contact_radius2(m2, nx, ny, nz, srad[s] * delta))
        gx, gy, gz = law.fx, law.fy, law.fz
        mx, my, mz = law.mx, law.my, law.mz
        en = law.energy
        cn = law.cn
        dx_, dy_, dz_ = patch_damping(m2, nx, ny, nz, w[a, 0], w[a, 1], w[a, 2], cn)
        mx += dx_
        my += dy_
        mz += dz_
        fx += gx
        fy += gy
        fz += gz
        tx += ry * gz - rz * gy + mx
        ty += rz * gx - rx * gz + my
        tz += rx * gy - ry * gx + mz
        wdelta[row] = delta
        wE[row] = en
    return WallLoad(fx=fx, fy=fy, fz=fz, tx=tx, ty=ty, tz=tz, nevals=nev)
