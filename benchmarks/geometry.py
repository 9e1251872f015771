"""Pore images of sphere arrays and packs for the LBM benchmarks.

Usage (a quick look at the geometries the benchmarks use)::

    python benchmarks/geometry.py

All images are boolean ``[z, y, x]`` with True = pore; voxel i's centre is at
``i + 0.5`` (lengths here are in voxels).  A voxel is solid when its centre lies
inside (distance <= radius) a sphere.

* :func:`single_sphere`   one sphere centred in a periodic box (99.9 % fluid box).
* :func:`sc_array`        one cell of a simple cubic array at solid fraction c.
* :func:`finney_cube`     a cube cut from Finney's measured random dense packing,
  optionally mirrored along each axis into a periodic medium of twice the side.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
from numba import njit

FINNEY_PATH = Path(os.environ.get(
    "LBDEM_FINNEY", Path(__file__).resolve().parents[2] / "shared" / "reference" / "finney_pack_xyz.txt"))


@njit(cache=True)
def _carve_spheres(solid, centres, radius):
    """Mark voxels whose centre is within ``radius`` of a centre (in voxels, x y z)."""
    nz, ny, nx = solid.shape
    r2 = radius * radius
    for s in range(centres.shape[0]):
        cx, cy, cz = centres[s, 0], centres[s, 1], centres[s, 2]
        x0 = max(0, int(math.floor(cx - radius - 0.5)))
        x1 = min(nx, int(math.ceil(cx + radius + 0.5)))
        y0 = max(0, int(math.floor(cy - radius - 0.5)))
        y1 = min(ny, int(math.ceil(cy + radius + 0.5)))
        z0 = max(0, int(math.floor(cz - radius - 0.5)))
        z1 = min(nz, int(math.ceil(cz + radius + 0.5)))
        for k in range(z0, z1):
            dz = k + 0.5 - cz
            for j in range(y0, y1):
                dy = j + 0.5 - cy
                for i in range(x0, x1):
                    dx = i + 0.5 - cx
                    if dx * dx + dy * dy + dz * dz <= r2:
                        solid[k, j, i] = True


def spheres_pore(shape, centres_xyz, radius):
    """Pore image of equal spheres.

    Parameters
    ----------
    shape : (nz, ny, nx)
    centres_xyz : (N, 3) array
        Sphere centres (x, y, z) in voxel lengths (voxel i spans [i, i + 1)).
    radius : float
        Sphere radius, voxels.

    Returns
    -------
    numpy.ndarray of bool, True = pore.
    """
    solid = np.zeros(shape, dtype=np.bool_)
    c = np.ascontiguousarray(np.asarray(centres_xyz, dtype=np.float64).reshape(-1, 3))
    _carve_spheres(solid, c, float(radius))
    return ~solid


def single_sphere(n=128, solid_fraction=0.001):
    """Periodic n^3 box with one centred sphere of nominal solid fraction ``solid_fraction``.

    Returns
    -------
    pore : bool array (n, n, n)
    radius : float, voxels
    """
    a = (3.0 * solid_fraction * n**3 / (4.0 * math.pi)) ** (1.0 / 3.0)
    return spheres_pore((n, n, n), [[n / 2.0] * 3], a), a


def sc_radius(L, c):
    """Radius (voxels) of the sphere giving solid fraction c in a cubic cell of side L."""
    return (3.0 * c * L**3 / (4.0 * math.pi)) ** (1.0 / 3.0)


def sc_array(L, c):
    """One periodic cell (side L voxels) of a simple cubic sphere array.

    The sphere of nominal radius ``(3 c L^3 / 4 pi)^(1/3)`` is centred in the cell;
    at c = 0.5236 (pi/6) neighbouring spheres touch.

    Returns
    -------
    pore : bool array (L, L, L)
    radius : float, voxels
    c_vox : float, voxelised solid fraction
    """
    a = sc_radius(L, c)
    pore = spheres_pore((L, L, L), [[L / 2.0] * 3], a)
    return pore, a, 1.0 - pore.mean()


def finney_centres(path=None):
    """Finney's packing centres (x, y, z) in sphere radii (radius = 1), shape (4021, 3).

    Uses ``data_synth.finney_centres`` when that exists, else reads ``path``
    (default ``../shared/reference/finney_pack_xyz.txt``, or ``$LBDEM_FINNEY``).
    """
    if path is None:
        try:
            from data_synth import finney_centres as fc  # noqa: PLC0415

            return np.asarray(fc(), dtype=np.float64)[:, -3:]
        except (ImportError, AttributeError, TypeError):
            path = FINNEY_PATH
    return np.loadtxt(path)[:, 1:4]


def finney_cube(n_cube, d_vox, mirror=True, centre=(0.0, 0.0, 0.0)):
    """Cube cut from the middle of Finney's packing, voxelised at ``d_vox`` per diameter.

    Parameters
    ----------
    n_cube : int
        Side of the cut cube, voxels (the physical side is ``2 n_cube / d_vox`` radii).
    d_vox : float
        Sphere diameter in voxels.
    mirror : bool
        Mirror the cube along x, y and z into a periodic medium of side ``2 n_cube``.
    centre : (x, y, z)
        Centre of the cut in Finney's coordinates (radii).

    Returns
    -------
    pore : bool array, (n, n, n) with n = 2 n_cube if mirror else n_cube
    porosity : float
    """
    r_vox = d_vox / 2.0
    half = n_cube / d_vox  # half side in radii
    xyz = finney_centres() - np.asarray(centre, dtype=float)
    keep = np.all(np.abs(xyz) < half + 1.0, axis=1)  # spheres that reach into the cube
    c_vox = (xyz[keep] + half) * r_vox  # voxel lengths, cube corner at 0
    pore = spheres_pore((n_cube,) * 3, c_vox, r_vox)
    if mirror:
        pore = np.concatenate([pore, pore[::-1]], axis=0)
        pore = np.concatenate([pore, pore[:, ::-1]], axis=1)
        pore = np.concatenate([pore, pore[:, :, ::-1]], axis=2)
        pore = np.ascontiguousarray(pore)
    return pore, float(pore.mean())


if __name__ == "__main__":
    p, a = single_sphere(128)
    print(f"single sphere 128^3: radius {a:.3f} vox, fluid fraction {p.mean():.5f}")
    for c in (0.027, 0.125, 0.216, 0.5236):
        p, a, cv = sc_array(32, c)
        print(f"SC L=32 c={c}: radius {a:.3f}, voxelised c {cv:.4f}")
    for n, d, m in ((48, 16, True), (64, 16, True), (72, 24, True), (128, 16, False)):
        p, eps = finney_cube(n, d, mirror=m)
        print(f"Finney cube {n}^3 d={d} mirror={m}: shape {p.shape}, porosity {eps:.4f}")
