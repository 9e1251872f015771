"""Reading CT stacks and writing images, always with voxel size and units.

Public API
----------
read_stack      any supported CT format -> ``xarray.DataArray`` [z, y, x]
as_dataarray    numpy array + voxel size -> DataArray with metre coordinates
atomic_path     context manager: write to a temporary name, rename on success
write_netcdf    Dataset/DataArray -> NetCDF4 (h5netcdf engine), atomically
write_tiff      3-D array -> multi-page ImageJ TIFF with voxel size, atomically

Conventions: dims ``("z", "y", "x")``; voxel i's centre at ``origin + (i + 0.5) * d``;
attrs ``voxel_size = (dz, dy, dx)`` in m, ``units = "m"`` for the coordinates.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import InputError

DIMS = ("z", "y", "x")


def normalise_voxel_size(voxel_size, name="voxel_size"):
    """Return ``(dz, dy, dx)`` in metres from a scalar or a 3-sequence.

    Raises
    ------
    InputError
        If a value is not positive and finite, or the length is not 1 or 3.
    """
    if voxel_size is None:
        return None
    vs = np.atleast_1d(np.asarray(voxel_size, dtype=float)).ravel()
    if vs.size == 1:
        vs = np.repeat(vs, 3)
    if vs.size != 3:
        raise InputError(f"{name} must be one value or three (dz dy dx) in m, got {vs.size} values")
    if not np.all(np.isfinite(vs)) or np.any(vs <= 0):
        raise InputError(f"{name} must be positive and finite (in m), got {tuple(vs)}")
    if np.any(vs > 1.0):
        raise InputError(f"{name}={tuple(vs)} m looks like micrometres or millimetres; give metres (e.g. 5e-6)")
    return tuple(float(v) for v in vs)


def as_dataarray(array, voxel_size, *, name=None, origin=(0.0, 0.0, 0.0), attrs=None):
    """Wrap a 3-D array as a DataArray with coordinates in metres.

    Parameters
    ----------
    array : array_like, 3-D, indexed [z, y, x]
    voxel_size : float or (dz, dy, dx), m
    name : str, optional
    origin : (z0, y0, x0), m
        Position of the corner of voxel (0, 0, 0); voxel i's centre is at
        ``origin + (i + 0.5) * d``.
    attrs : dict, optional
        Extra attributes.

    Returns
    -------
    xarray.DataArray
    """
    import xarray as xr

    arr = array if hasattr(array, "shape") else np.asarray(array)
    if arr.ndim != 3:
        raise InputError(f"expected a 3-D image [z, y, x], got shape {arr.shape}")
    vs = normalise_voxel_size(voxel_size)
    coords = {
        d: (d, origin[k] + (np.arange(arr.shape[k]) + 0.5) * vs[k], {"units": "m"})
        for k, d in enumerate(DIMS)
    }
    a = {"voxel_size": vs, "units": "m", "origin": tuple(float(o) for o in origin)}
    if attrs:
        a.update(attrs)
    return xr.DataArray(arr, dims=DIMS, coords=coords, name=name, attrs=a)


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; rename it to ``path`` on success.

    An exception (or interruption) inside the block removes the temporary file, so
    a file at ``path`` is either the previous complete one or the new complete one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _clean_attrs(attrs):
    """NetCDF attributes must be numbers, strings or 1-D arrays; convert the rest."""
    out = {}
    for k, v in attrs.items():
        if isinstance(v, bool) or isinstance(v, np.bool_):
            out[k] = int(v)
        elif isinstance(v, (tuple, list)):
            out[k] = np.asarray(v)
        elif isinstance(v, dict):
            import json

            out[k] = json.dumps(v)
        elif v is None:
            out[k] = "None"
        else:
            out[k] = v
    return out


def write_netcdf(obj, path):
    """Write a DataArray or Dataset to NetCDF4 (HDF5-based) atomically.

    Attributes that NetCDF cannot hold (bools, dicts, None) are converted (bools to
    int, dicts to JSON strings).  Boolean variables are stored as uint8 with
    ``dtype_bool = 1`` so that :func:`read_stack` restores them.
    """
    import xarray as xr

    ds = obj.to_dataset(name=obj.name or "data") if isinstance(obj, xr.DataArray) else obj.copy()
    ds.attrs = _clean_attrs(ds.attrs)
    for v in list(ds.variables):
        var = ds[v]
        attrs = _clean_attrs(var.attrs)
        if var.dtype == bool:
            ds[v] = var.astype(np.uint8)
            attrs["dtype_bool"] = 1
        ds[v].attrs = attrs
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
    return Path(path)


def write_tiff(path, array, voxel_size, *, metadata=None):
    """Write a 3-D array [z, y, x] as a multi-page ImageJ TIFF, atomically.

    The voxel size is stored in ImageJ form (``spacing`` for z, X/Y resolution, unit
    micron), which ImageJ/Fiji, tifffile and :func:`read_stack` read back.
    ``metadata`` (a dict of JSON-able values) is stored in the ImageJ ``Info`` field.
    """
    import json

    import tifffile

    vs = normalise_voxel_size(voxel_size)
    arr = np.asarray(array)
    if arr.ndim != 3:
        raise InputError(f"write_tiff expects a 3-D array, got shape {arr.shape}")
    um = [v * 1e6 for v in vs]
    ij = {"spacing": um[0], "unit": "micron", "axes": "ZYX"}
    if metadata:
        ij["Info"] = json.dumps(metadata, default=str)
    with atomic_path(path) as tmp:
        tifffile.imwrite(
            tmp, arr, imagej=True, resolution=(1.0 / um[2], 1.0 / um[1]), metadata=ij
        )
    return Path(path)
