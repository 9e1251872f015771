"""Rotation helpers for grain tables: rotation matrix <-> quaternion (w, x, y, z)."""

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
