"""Finney's measured random dense packing of equal spheres (4021 centres, radius 1)."""

from __future__ import annotations

from importlib import resources

import numpy as np


def finney_centres():
    """Return Finney's random dense packing: (4021, 3) sphere centres (x, y, z), radius 1.

    The coordinates are in units of the sphere radius (spheres touch at a centre
    distance of 2).  Data file ``data_synth/data/finney_pack_xyz.txt`` (columns:
    index x y z), shipped as package data.

    Examples
    --------
    >>> c = finney_centres()
    >>> c.shape
    (4021, 3)
    """
    ref = resources.files("data_synth").joinpath("data/finney_pack_xyz.txt")
    with resources.as_file(ref) as p:
        arr = np.loadtxt(p)
    return np.ascontiguousarray(arr[:, 1:4], dtype=float)
