"""Grain tables from label images: volume, centroid, principal axes, quaternion."""

from __future__ import annotations

import numpy as np


def rotation_to_quaternion(R):
    """Quaternions (w, x, y, z) of rotation matrices ``R`` (..., 3, 3), w >= 0.

    ``R`` maps body to lab coordinates (its columns are the body axes in the lab).
    """
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    w = 0.5 * np.sqrt(np.maximum(0.0, 1 + m00 + m11 + m22))
    x = 0.5 * np.sqrt(np.maximum(0.0, 1 + m00 - m11 - m22))
    y = 0.5 * np.sqrt(np.maximum(0.0, 1 - m00 + m11 - m22))
    z = 0.5 * np.sqrt(np.maximum(0.0, 1 - m00 - m11 + m22))
    x = np.copysign(x, R[..., 2, 1] - R[..., 1, 2])
    y = np.copysign(y, R[..., 0, 2] - R[..., 2, 0])
    z = np.copysign(z, R[..., 1, 0] - R[..., 0, 1])
    q = np.stack([w, x, y, z], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quaternion_to_rotation(q):
    """Rotation matrices (..., 3, 3) of unit quaternions (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def grain_table(labels, voxel_size, n, origin=(0.0, 0.0, 0.0)):
    """Mass properties of grains 1..n of a label image [z, y, x].

    Parameters
    ----------
    labels : int array [z, y, x]; grains are 1..n, other values ignored
    voxel_size : (dz, dy, dx), m
    n : int, number of grains
    origin : (z0, y0, x0), m, corner of voxel (0, 0, 0)

    Returns
    -------
    dict with ``volume`` (n,) m^3, ``centre`` (n, 3) (x, y, z) m, ``moments`` (n, 3)
    principal second moments of inertia per unit density (kg m^2 / (kg/m^3)),
    ascending, ``axes`` (n, 3, 3) body axes as columns (right-handed),
    ``orientation`` (n, 4) quaternion (w, x, y, z) body to lab.
    """
    dz, dy, dx = voxel_size
    flat = labels.ravel()
    sel = np.flatnonzero((flat > 0) & (flat <= n))
    lab = flat[sel].astype(np.int64)
    iz, iy, ix = np.unravel_index(sel, labels.shape)
    del sel
    x = origin[2] + (ix + 0.5) * dx
    y = origin[1] + (iy + 0.5) * dy
    z = origin[0] + (iz + 0.5) * dz
    del ix, iy, iz
    cnt = np.bincount(lab, minlength=n + 1)[1:].astype(float)
    vvox = dx * dy * dz
    safe = np.maximum(cnt, 1)
    c = np.stack([np.bincount(lab, w, minlength=n + 1)[1:] / safe for w in (x, y, z)], -1)
    # second central moments (covariance) per grain, with the voxel's own extent
    xs = (x - c[lab - 1, 0], y - c[lab - 1, 1], z - c[lab - 1, 2])
    cov = np.zeros((n, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            v = np.bincount(lab, xs[a] * xs[b], minlength=n + 1)[1:] / safe
            cov[:, a, b] = v
            cov[:, b, a] = v
    cov[:, 0, 0] += dx * dx / 12
    cov[:, 1, 1] += dy * dy / 12
    cov[:, 2, 2] += dz * dz / 12
    vol = cnt * vvox
    # inertia per unit density: I = V (tr(C) 1 - C)
    inertia = vol[:, None, None] * (np.trace(cov, axis1=1, axis2=2)[:, None, None] * np.eye(3) - cov)
    mom, axes = np.linalg.eigh(inertia)  # ascending
    det = np.linalg.det(axes)
    axes[:, :, 2] *= np.where(det < 0, -1.0, 1.0)[:, None]
    return {"volume": vol, "centre": c, "moments": mom, "axes": axes,
            "orientation": rotation_to_quaternion(axes), "count": cnt}
