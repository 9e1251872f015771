"""Sphere beds in a cylindrical container: packing + voxel truth (labels)."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._packing import max_overlap, pack_cylinder


@njit(cache=True)
def _container_labels(ny, nx, dxy, cx, cy, r_in, r_out):
    """2-D map: 0 inside the container, -1 wall, -2 outside (voxel centres)."""
    out = np.empty((ny, nx), np.int32)
    for j in range(ny):
        y = (j + 0.5) * dxy[0] - cy
        for i in range(nx):
            x = (i + 0.5) * dxy[1] - cx
            r = np.sqrt(x * x + y * y)
            if r < r_in:
                out[j, i] = 0
            elif r < r_out:
                out[j, i] = -1
            else:
                out[j, i] = -2
    return out


@njit(cache=True, inline="always")
def _index_range(c, r, d, n):
    """First and last voxel index (clipped to 0..n-1) whose centre can lie in [c - r, c + r]."""
    return max(int(np.floor((c - r) / d - 0.5)), 0), min(int(np.ceil((c + r) / d - 0.5)), n - 1)


@njit(cache=True, parallel=True)
def _rasterise_spheres(labels, centres, radii, vs):
    """Write label k+1 into voxels whose centre lies inside sphere k (non-overlapping)."""
    nz, ny, nx = labels.shape
    dz, dy, dx = vs[0], vs[1], vs[2]
    for k in prange(centres.shape[0]):
        cx, cy, cz = centres[k, 0], centres[k, 1], centres[k, 2]
        r = radii[k]
        r2 = r * r
        z0, z1 = _index_range(cz, r, dz, nz)
        y0, y1 = _index_range(cy, r, dy, ny)
        x0, x1 = _index_range(cx, r, dx, nx)
        for iz in range(z0, z1 + 1):
            pz = (iz + 0.5) * dz - cz
            for iy in range(y0, y1 + 1):
                py = (iy + 0.5) * dy - cy
                for ix in range(x0, x1 + 1):
                    px = (ix + 0.5) * dx - cx
                    if px * px + py * py + pz * pz < r2 and labels[iz, iy, ix] == 0:
                        labels[iz, iy, ix] = k + 1


@njit(cache=True)
def _rasterise_spheres_nearest(labels, centres, radii, vs):
    """Serial rasterisation for spheres that may overlap slightly (measured packings).

    A voxel inside several spheres goes to the one of smallest power distance
    ``|x - c|^2 - r^2`` (nearest centre for equal radii): deterministic.
    """
    nz, ny, nx = labels.shape
    dz, dy, dx = vs[0], vs[1], vs[2]
    for k in range(centres.shape[0]):
        cx, cy, cz = centres[k, 0], centres[k, 1], centres[k, 2]
        r = radii[k]
        r2 = r * r
        z0, z1 = _index_range(cz, r, dz, nz)
        y0, y1 = _index_range(cy, r, dy, ny)
        x0, x1 = _index_range(cx, r, dx, nx)
        for iz in range(z0, z1 + 1):
            pz = (iz + 0.5) * dz
            for iy in range(y0, y1 + 1):
                py = (iy + 0.5) * dy
                for ix in range(x0, x1 + 1):
                    px = (ix + 0.5) * dx
                    p = (px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2 - r2
                    if p >= 0:
                        continue
                    j = labels[iz, iy, ix] - 1
                    if j < 0:
                        labels[iz, iy, ix] = k + 1
                    else:
                        q = ((px - centres[j, 0]) ** 2 + (py - centres[j, 1]) ** 2
                             + (pz - centres[j, 2]) ** 2 - radii[j] ** 2)
                        if p < q:
                            labels[iz, iy, ix] = k + 1


def finney_cube(*, d, voxel_size, side):
    """Voxelise a cube of Finney's packing centred on the packing's centre.

    Returns labels (side^3 int32; 0 pore, 1..N spheres), spheres dict (centre in
    the image frame, radius, volume_in_image) and info.
    """
    from lbdem.errors import ParameterError

    from ._finney import finney_centres

    r = d / 2
    c = finney_centres()
    c = c - 0.5 * (c.max(0) + c.min(0))
    half = side * voxel_size / 2
    ball = 0.5 * float(np.min(c.max(0) - c.min(0))) * r  # radius of the measured ball
    if np.sqrt(3) * half > ball - r:
        smax = int(2 * (ball - r) / np.sqrt(3) / voxel_size)
        raise ParameterError(f"size = {side}: a cube of Finney's packing fits in its measured ball "
                             f"only up to {smax} voxels per side at {d / voxel_size:g} voxels per d")
    centres = c * r + half
    inside = np.all((centres + r > 0) & (centres - r < 2 * half), axis=1)
    centres = centres[inside]
    order = np.lexsort((centres[:, 0], centres[:, 1], centres[:, 2]))
    centres = np.ascontiguousarray(centres[order])
    labels = np.zeros((side,) * 3, np.int32)
    radii = np.full(len(centres), r)
    _rasterise_spheres_nearest(labels, centres, radii, np.array([voxel_size] * 3))
    cnt = np.bincount(labels.ravel(), minlength=len(centres) + 1)[1:]
    keep = cnt > 0
    if not np.all(keep):
        remap = np.zeros(len(centres) + 1, np.int32)
        remap[1:][keep] = np.arange(1, keep.sum() + 1)
        labels = remap[labels]
        centres, radii, cnt = centres[keep], radii[keep], cnt[keep]
    from scipy.spatial import cKDTree

    dmin = cKDTree(centres).query(centres, k=2)[0][:, 1].min() if len(centres) > 1 else np.inf
    info = {"packing_method": "Finney (1970) measured random dense packing of ball bearings",
            "finney_min_centre_distance_over_d": float(dmin / d),
            "overlap_rule": "voxels in two spheres (measurement error, < 2 % of d) go to the nearer centre"}
    return labels, {"centre": centres, "radius": radii, "volume_in_image": cnt * voxel_size**3}, info


def sphere_bed(*, d, D, wall, voxel_size, side, window, below, above, rng):
    """Pack a sphere bed and voxelise a z-window of it.

    Parameters
    ----------
    d : float, sphere diameter (m)
    D : float, container inner diameter (m)
    wall : float, container wall thickness (m)
    voxel_size : float, isotropic voxel size (m)
    side : int, image voxels along x and y
    window : int, image voxels along z
    below, above : float
        Bed height (m) packed below and above the imaged window (floor and free
        surface effects are kept out of the image).
    rng : numpy.random.Generator

    Returns
    -------
    labels : (window, side, side) int32
    spheres : dict with ``centre`` (N, 3) m in image coordinates, ``radius`` (N,),
        ``volume_in_image`` (N,) m^3 for the N spheres in the image (label k = row k-1)
    info : dict (packing details)
    """
    from lbdem.references import benyahia_oneill

    r = d / 2
    R = D / 2
    h_window = window * voxel_size
    h_pack = below + h_window + above
    eps_guess = benyahia_oneill(D / d)
    n = int(round((1 - eps_guess) * np.pi * R**2 * h_pack / (np.pi / 6 * d**3)))
    # pack in units of the sphere radius (well-conditioned numbers)
    pos, pinfo = pack_cylinder(n, 1.0, R / r, rng)
    pos = pos * r
    if pinfo["max_overlap"] > 0:
        raise RuntimeError(f"sphere packing left an overlap of {pinfo['max_overlap']:.3g} r")
    # image frame: container axis at the image centre, z = 0 at the window bottom
    cxy = side * voxel_size / 2
    centres = pos + np.array([cxy, cxy, -below])
    inside = (centres[:, 2] + r > 0) & (centres[:, 2] - r < h_window)
    centres = centres[inside]
    order = np.lexsort((centres[:, 0], centres[:, 1], centres[:, 2]))
    centres = centres[order]
    cont = _container_labels(side, side, np.array([voxel_size, voxel_size]), cxy, cxy, R, R + wall)
    labels = np.broadcast_to(cont, (window, side, side)).copy()
    radii = np.full(len(centres), r)
    vs = np.array([voxel_size] * 3)
    _rasterise_spheres(labels, centres, radii, vs)
    cnt = np.bincount(labels[labels > 0].ravel(), minlength=len(centres) + 1)[1:]
    keep = cnt > 0
    if not np.all(keep):  # spheres whose cap holds no voxel centre: drop and relabel
        remap = np.zeros(len(centres) + 1, np.int32)
        remap[1:][keep] = np.arange(1, keep.sum() + 1)
        pos_l = labels > 0
        labels[pos_l] = remap[labels[pos_l]]
        centres, radii, cnt = centres[keep], radii[keep], cnt[keep]
    bed_top = pinfo["bed_height"] * r
    if bed_top - below < h_window + 0.5 * d:
        raise RuntimeError("sphere bed came out lower than the imaged window; increase `above`")
    info = {
        "n_spheres_packed": n,
        "packing_sweeps": pinfo["sweeps"],
        "packing_min_gap_over_r": float(-max_overlap(pos, r, R) / r),
        "bed_height_packed": bed_top,
        "floor_z": -below,
        "bed_top_z": bed_top - below,
        "packing_method": "gravity-biased overlap relaxation (Gauss-Seidel, cell list), "
                          "radius inflated 0.5 % while packing, frictionless",
    }
    return labels, {"centre": centres, "radius": radii,
                    "volume_in_image": cnt * voxel_size**3}, info
