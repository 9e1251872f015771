"""D3Q19 lattice tables.

Directions are ordered rest, the 6 face neighbours, the 12 edge neighbours, with
each direction followed by its opposite (``OPP[i] = i + 1`` for odd ``i``), so that
TRT pairs are ``(1, 2), (3, 4), ..., (17, 18)``.

Vectors are given in the solver's internal array axes ``(a0, a1, a2)``, i.e. the
index order of a C-ordered ``[z, y, x]``-like array: ``C[i] = (d0, d1, d2)`` moves
from voxel ``[k, j, i]`` to ``[k + d0, j + d1, i + d2]``.

Lattice units: dx = dt = 1, speed of sound ``cs^2 = 1/3``.
"""

from __future__ import annotations

import numpy as np

Q = 19
CS2 = 1.0 / 3.0

#: Lattice velocities (d0, d1, d2), int.
C = np.array(
    [
        (0, 0, 0),
        (1, 0, 0), (-1, 0, 0),
        (0, 1, 0), (0, -1, 0),
        (0, 0, 1), (0, 0, -1),
        (1, 1, 0), (-1, -1, 0),
        (1, -1, 0), (-1, 1, 0),
        (1, 0, 1), (-1, 0, -1),
        (1, 0, -1), (-1, 0, 1),
        (0, 1, 1), (0, -1, -1),
        (0, 1, -1), (0, -1, 1),
    ],
    dtype=np.int64,
)

#: Weights: 1/3 (rest), 1/18 (faces), 1/36 (edges).
W = np.array([1.0 / 3.0] + [1.0 / 18.0] * 6 + [1.0 / 36.0] * 12)

#: Index of the opposite direction.
OPP = np.array([0] + [i + 1 if i % 2 == 1 else i - 1 for i in range(1, Q)], dtype=np.int64)

#: TRT pairs (i, OPP[i]) with i odd.
PAIRS = [(i, i + 1) for i in range(1, Q, 2)]


def check_tables():
    """Verify the isotropy conditions of the tables (used by the tests).

    Returns
    -------
    dict
        Maximum absolute deviation of each moment condition from its exact value.
    """
    c = C.astype(float)
    out = {
        "sum_w": abs(W.sum() - 1.0),
        "first": np.abs(W @ c).max(),
        "second": np.abs(np.einsum("i,ia,ib->ab", W, c, c) - CS2 * np.eye(3)).max(),
        "third": np.abs(np.einsum("i,ia,ib,ic->abc", W, c, c, c)).max(),
        "opp": np.abs(C[OPP] + C).max(),
    }
    d = np.eye(3)
    fourth = np.einsum("i,ia,ib,ic,id->abcd", W, c, c, c, c)
    iso = CS2 ** 2 * (np.einsum("ab,cd->abcd", d, d) + np.einsum("ac,bd->abcd", d, d)
                      + np.einsum("ad,bc->abcd", d, d))
    out["fourth"] = np.abs(fourth - iso).max()
    return out
