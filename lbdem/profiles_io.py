"""Load a bed image (segmentation, synthetic truth or voxelised packing) for analysis.

One loader for every kind of bed file the workflow produces, so that profiles and
permeabilities of XMT, truth and DEM beds are computed from the same masks:

- a label image (``labels``: 0 pore, >0 grain, -1 wall, -2 outside) gives
  ``pore = labels == 0`` and ``sample = labels >= 0``;
- otherwise ``pore`` (True = pore inside the container) and, if present, ``sample``
  (True inside the container);
- a grain table with ``equivalent_diameter`` (or ``radius``) gives the Sauter mean
  diameter ``sum d^3 / sum d^2``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError


@dataclass
class Bed:
    """A bed image ready for :func:`lbdem.analysis.porosity_profiles`."""

    pore: np.ndarray
    sample: np.ndarray
    voxel_size: tuple
    grain_diameter: float | None = None
    cylinder: object = "auto"


def _grain_diameters(path):
    """Equivalent diameters (m) from the grain table of an HDF5/NetCDF file, or None."""
    import h5py

    names = ("equivalent_diameter", "grains/equivalent_diameter", "grain_table/equivalent_diameter",
             "table/equivalent_diameter")
    try:
        with h5py.File(path, "r") as f:
            for n in names:
                if n in f and f[n].ndim == 1:
                    return np.asarray(f[n][...], float)
            if "radius" in f and f["radius"].ndim == 1:
                return 2.0 * np.asarray(f["radius"][...], float)
            found = []

            def visit(name, obj):
                if name.endswith("equivalent_diameter") and getattr(obj, "ndim", 0) == 1:
                    found.append(np.asarray(obj[...], float))

            f.visititems(visit)
            return found[0] if found else None
    except OSError:
        return None


def _has(path, name):
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return name in f
    except OSError:
        return False


def load_bed(path, args=None):
    """Read a bed file into a :class:`Bed` (pore, sample, voxel size, grain diameter)."""
    from .io import read_stack

    kw = {}
    if args is not None:
        vs = args.voxel_size
        kw = dict(voxel_size=(vs[0] if vs and len(vs) == 1 else vs), shape=args.shape,
                  dtype=args.dtype, byte_order=args.byte_order)
        ds_name = args.dataset
    else:
        ds_name = None
    if ds_name is None and _has(path, "labels"):
        ds_name = "labels"
    elif ds_name is None and _has(path, "pore"):
        ds_name = "pore"
    img = read_stack(path, dataset=ds_name, **kw)
    a = np.asarray(img.values)
    vs = tuple(img.attrs["voxel_size"])
    if a.dtype == bool:
        pore = a
        sample = None
        if _has(path, "sample"):
            sample = np.asarray(read_stack(path, dataset="sample", **kw).values, bool)
        if sample is None:
            sample = np.ones(a.shape, bool)
    elif np.issubdtype(a.dtype, np.integer):
        pore = a == 0
        sample = a >= 0
    else:
        raise InputError(f"{path}: profiles need a boolean pore image or a label image, got {a.dtype}; "
                         "segment the stack first (lbdem segment)")
    d = _grain_diameters(path)
    dg = None
    if d is not None and d.size:
        d = d[np.isfinite(d) & (d > 0)]
        if d.size:
            dg = float((d**3).sum() / (d**2).sum())
    return Bed(pore=pore, sample=sample, voxel_size=vs, grain_diameter=dg)
