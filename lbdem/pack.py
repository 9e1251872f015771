"""Packings: particle sources, ``packing.h5``, voxelisation to ``bed.nc``.

Public API
----------
read_source        grain library (``library.h5``) or YAML particle spec -> ParticleSource
read_particle_spec YAML spec of spheres / cylinders -> ParticleSource
Packing            particles (shape id, centroid, quaternion, velocity, omega) + shapes,
                   container, trajectory frames and every setting
write_packing      Packing -> ``packing.h5`` (atomic)
read_packing       ``packing.h5`` -> Packing
voxelise           Packing + voxel size -> ``xarray.Dataset`` with ``pore`` and ``sample``
write_bed          that Dataset -> ``bed.nc``
bed_profiles       porosity profiles of a voxelised bed (:func:`lbdem.analysis.porosity_profiles`)
levelset_dict      :class:`lbdem.dem.LevelSetShape` -> shape dict (what packing.h5 stores)
pack               run a scene (:mod:`lbdem.dem.scenes`) from a source and a config

Conventions: positions (x, y, z) in m with z up; quaternions (w, x, y, z) rotating
body-frame vectors to the lab frame; images [z, y, x], voxel i's centre at
``origin + (i + 0.5) * voxel_size``; ``pore`` True = pore inside the container.

Shapes (body frame: origin at the centroid, axes principal)
    ``{"kind": "sphere", "radius": r}``;
    ``{"kind": "cylinder", "radius": r, "length": L}`` (axis along body z);
    ``{"kind": "levelset", "sdf": (nz, ny, nx), "origin": (x0, y0, z0),
    "spacing": (dz, dy, dx), "nodes": (M, 3), "volume": V, "moments": (3,),
    "grain_id": id, "library": path}``: the signed distance (m, negative inside)
    on a grid in the BODY frame, as :class:`lbdem.dem.LevelSetShape` holds it:
    sample ``[i, j, k]`` (index [z, y, x]) sits at body point
    ``origin + (k dx, j dy, i dz)``; ``grain_id`` and ``library`` refer back to the
    grain library it was resampled from.

YAML particle spec (``config/particles/*.yaml``)::

    density: 2500            # kg/m^3, all particles
    particles:
      - shape: sphere        # sphere | cylinder
        diameter: 1.0e-3     # m
        count: 200
      - shape: cylinder
        diameter: 1.0e-3     # m
        length: 4.0e-3       # m, along the body z axis
        count: 20
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit, prange

from .errors import InputError, ParameterError
from .io import as_dataarray, atomic_path, write_netcdf

FORMAT = "lbdem-packing"
FORMAT_VERSION = 1

__all__ = [
    "Packing",
    "ParticleSource",
    "bed_profiles",
    "levelset_dict",
    "pack",
    "read_packing",
    "read_particle_spec",
    "read_source",
    "shape_volume",
    "shape_bounding_radius",
    "voxelise",
    "write_bed",
    "write_packing",
]


# ---------------------------------------------------------------------------
# shapes
# ---------------------------------------------------------------------------


def shape_volume(shape):
    """Volume of a shape dict, m^3."""
    k = shape["kind"]
    if k == "sphere":
        return 4.0 / 3.0 * math.pi * shape["radius"] ** 3
    if k == "cylinder":
        return math.pi * shape["radius"] ** 2 * shape["length"]
    if k == "levelset":
        return float(shape["volume"])
    raise InputError(f"unknown shape kind {k!r} (sphere, cylinder, levelset)")


def shape_bounding_radius(shape):
    """Radius of the smallest centroid-centred sphere holding the shape, m."""
    k = shape["kind"]
    if k == "sphere":
        return float(shape["radius"])
    if k == "cylinder":
        return float(math.hypot(shape["radius"], 0.5 * shape["length"]))
    if k == "levelset":
        if "bounding_radius" in shape:
            return float(shape["bounding_radius"])
        return float(np.max(np.linalg.norm(shape["nodes"], axis=1)) + np.max(shape["spacing"]))
    raise InputError(f"unknown shape kind {k!r} (sphere, cylinder, levelset)")


def shape_equivalent_diameter(shape):
    """Volume-equivalent sphere diameter, m."""
    return (6.0 * shape_volume(shape) / math.pi) ** (1.0 / 3.0)


# ---------------------------------------------------------------------------
# particle sources
# ---------------------------------------------------------------------------


@dataclass
class ParticleSource:
    """What to pack: shapes, how many of each, density.

    Attributes
    ----------
    shapes : list of dict
        Shape dicts (module docstring).
    counts : (S,) int array
        Number of grains of each shape.
    density : float
        Grain density, kg/m^3.
    description : str
        Where it came from (file path).
    grains : list, optional
        Library grain records (for the DEM level-set bodies), parallel to ``shapes``.
    segmented_positions, segmented_quaternions : arrays, optional
        Where each grain (in the order of :meth:`shape_ids`) sat in the image, (N, 3)
        m and (N, 4) body -> lab (for ``insertion: as_segmented``).
    """

    shapes: list
    counts: np.ndarray
    density: float
    description: str = ""
    grains: list | None = None
    segmented_positions: np.ndarray | None = None
    segmented_quaternions: np.ndarray | None = None

    @property
    def n_particles(self):
        return int(np.sum(self.counts))

    def shape_ids(self):
        """Shape id of every grain, in source order."""
        return np.repeat(np.arange(len(self.shapes)), self.counts)

    def volumes(self):
        return np.array([shape_volume(s) for s in self.shapes])

    def diameters(self):
        return np.array([shape_equivalent_diameter(s) for s in self.shapes])

    def bounding_radii(self):
        return np.array([shape_bounding_radius(s) for s in self.shapes])

    def mean_diameter(self):
        """Number-mean volume-equivalent diameter, m."""
        return float(np.average(self.diameters(), weights=self.counts))


def _positive(value, name, path):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{path}: {name} must be a number (SI units), got {value!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(f"{path}: {name} must be positive (SI units), got {value!r}")
    return v


def read_particle_spec(path):
    """Read a YAML particle spec (spheres and cylinders).

    Parameters
    ----------
    path : str or Path
        YAML file in the format of the module docstring.

    Returns
    -------
    ParticleSource

    Raises
    ------
    InputError
        On a missing or malformed field (the message names the file and field).
    """
    import yaml

    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: particle spec not found") from None
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(spec, dict) or "particles" not in spec:
        raise InputError(f"{path}: a particle spec needs a 'particles:' list (see config/particles/)")
    density = _positive(spec.get("density"), "density (kg/m^3)", path)
    if density < 10 or density > 30000:
        raise InputError(f"{path}: density {density} should be in kg/m^3 (glass is 2500)")
    shapes, counts = [], []
    for n, p in enumerate(spec["particles"]):
        if not isinstance(p, dict):
            raise InputError(f"{path}: particles[{n}] must be a mapping with shape, diameter, count")
        kind = p.get("shape", "sphere")
        d = _positive(p.get("diameter"), f"particles[{n}].diameter (m)", path)
        if d > 0.1:
            raise InputError(f"{path}: particles[{n}].diameter = {d} m looks like mm; give metres")
        c = p.get("count")
        if not isinstance(c, int) or c < 0:
            raise InputError(f"{path}: particles[{n}].count must be a non-negative integer, got {c!r}")
        if kind == "sphere":
            shapes.append({"kind": "sphere", "radius": 0.5 * d})
        elif kind == "cylinder":
            L = _positive(p.get("length"), f"particles[{n}].length (m)", path)
            shapes.append({"kind": "cylinder", "radius": 0.5 * d, "length": L})
        else:
            raise InputError(f"{path}: particles[{n}].shape must be sphere or cylinder, got {kind!r}")
        counts.append(c)
    if sum(counts) == 0:
        raise InputError(f"{path}: the spec holds no particles (all counts are 0)")
    return ParticleSource(shapes, np.array(counts, np.int64), density, description=str(path))


def read_source(path, *, density=None, count=None):
    """Read a particle source: a grain library (HDF5) or a YAML particle spec.

    Parameters
    ----------
    path : str or Path
        ``*.yaml`` / ``*.yml`` particle spec, or ``library.h5`` from ``lbdem grains``.
    density : float, optional
        Grain density, kg/m^3 (required for a library unless it stores one).
    count : int, optional
        For a library: number of grains to pack, drawn cyclically from the library
        (default: each grain once).

    Returns
    -------
    ParticleSource
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: source not found (a library.h5 or a YAML particle spec)")
    if path.suffix.lower() in (".yaml", ".yml"):
        src = read_particle_spec(path)
        if density is not None:
            src.density = float(density)
        return src
    return _read_library_source(path, density=density, count=count)


def _read_library_source(path, *, density=None, count=None):
    try:
        from .grains import read_library
    except ImportError:
        raise InputError(f"{path}: reading a grain library needs lbdem.grains, which is not installed yet") from None
    lib = read_library(path)
    grains = _library_grains(lib)
    if not grains:
        raise InputError(f"{path}: the grain library holds no grains")
    shapes, segpos, segq = [], [], []
    for g in grains:
        s, c, q = _levelset_shape_from_grain(g, path)
        shapes.append(s)
        segpos.append(c)
        segq.append(q)
    n = len(shapes)
    counts = np.ones(n, np.int64)
    segpos, segq = np.array(segpos), np.array(segq)
    if count is not None:
        if count < 1:
            raise ParameterError(f"count must be >= 1, got {count}")
        counts = np.full(n, count // n, np.int64)
        counts[: count % n] += 1
        segpos = segq = None  # grains repeat: no single segmented position each
    if density is None:
        density = _library_attr(lib, "density")
    if density is None:
        raise InputError(f"{path}: the library stores no grain density; give --density (kg/m^3)")
    return ParticleSource(shapes, counts, float(density), description=str(path), grains=grains,
                          segmented_positions=segpos, segmented_quaternions=segq)


def _library_attr(lib, name):
    if isinstance(lib, dict):
        return lib.get(name) or (lib.get("attrs") or {}).get(name)
    return getattr(lib, name, None) or (getattr(lib, "attrs", None) or {}).get(name)


def _library_grains(lib):
    """List of grain records from whatever ``read_library`` returns."""
    if isinstance(lib, dict) and "grains" in lib:
        g = lib["grains"]
    elif hasattr(lib, "grains"):
        g = lib.grains
    else:
        g = lib
    if isinstance(g, dict):
        g = [g[k] for k in sorted(g, key=lambda k: int(k) if str(k).isdigit() else str(k))]
    return list(g)


def _get(g, name, default=None):
    try:
        return g[name]
    except (KeyError, TypeError, IndexError):
        return getattr(g, name, default)


def _levelset_shape_from_grain(g, path):
    """Shape dict, segmented centroid and orientation of one library grain.

    The lab-frame sdf of the library is resampled into the body frame by
    :meth:`lbdem.dem.LevelSetShape.from_library_grain`; the dict keeps that body
    grid, so a packing is self-contained.
    """
    from .dem.bodies import LevelSetShape

    ls = LevelSetShape.from_library_grain(g)
    shape = levelset_dict(ls)
    gid = _get(g, "id", None)
    if gid is None and hasattr(g, "name"):
        gid = str(g.name).rsplit("/", 1)[-1]
    try:
        shape["grain_id"] = int(gid)
    except (TypeError, ValueError):
        shape["grain_id"] = -1
    shape["library"] = str(path)
    centroid = np.asarray(_get(g, "centroid")[()], float).reshape(3)
    q = np.asarray(_get(g, "orientation")[()], float).reshape(4)
    return shape, centroid, q / np.linalg.norm(q)


def levelset_dict(ls):
    """Shape dict of a :class:`lbdem.dem.LevelSetShape` (body-frame grid)."""
    return {
        "kind": "levelset",
        "sdf": np.asarray(ls.sdf, np.float32),
        "origin": np.asarray(ls.origin, float),
        "spacing": np.asarray(ls.spacing, float),
        "nodes": np.asarray(ls.nodes, float),
        "volume": float(ls.volume),
        "moments": np.asarray(ls.moments, float),
        "bounding_radius": float(ls.bound) + float(np.max(ls.spacing)),
    }


# ---------------------------------------------------------------------------
# the packing
# ---------------------------------------------------------------------------


@dataclass
class Packing:
    """A packing of rigid grains and how it was made.

    Attributes
    ----------
    shapes : list of dict
        Shape dicts (module docstring).
    shape_id : (N,) int
    position : (N, 3) float
        Centroids (x, y, z), m.
    quaternion : (N, 4) float
        Orientation (w, x, y, z), body -> lab.
    velocity, omega : (N, 3) float
        m/s and rad/s (lab frame).
    time : float
        Simulated time of the final state, s.
    container : dict
        ``kind`` ("box", "periodic", "cylinder"), ``lo``, ``hi`` (bounding box, m),
        ``periodic`` (3 bools), ``floor`` (bool); cylinders ``centre`` (x, y) and
        ``radius``.
    density : float
        Grain density, kg/m^3.
    frames : dict
        Trajectory: ``time`` (F,), ``count`` (F,) grains present, ``position``,
        ``quaternion``, ``velocity``, ``omega`` (F, N, .) padded with NaN, and
        ``interval`` (s).
    settings : dict
        Every setting of the run (scene, config, seed, stop reason, timings).
    """

    shapes: list
    shape_id: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    container: dict
    time: float = 0.0
    density: float = 2500.0
    frames: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.shape_id)
        self.shape_id = np.asarray(self.shape_id, np.int64).reshape(n)
        self.position = np.asarray(self.position, float).reshape(n, 3)
        if self.quaternion is None:
            self.quaternion = np.tile([1.0, 0, 0, 0], (n, 1))
        self.quaternion = np.asarray(self.quaternion, float).reshape(n, 4)
        self.velocity = np.zeros((n, 3)) if self.velocity is None else np.asarray(self.velocity, float).reshape(n, 3)
        self.omega = np.zeros((n, 3)) if self.omega is None else np.asarray(self.omega, float).reshape(n, 3)
        if n and (self.shape_id.min() < 0 or self.shape_id.max() >= len(self.shapes)):
            raise InputError(f"packing: shape ids must be in 0..{len(self.shapes) - 1}")

    @property
    def n_particles(self):
        return len(self.shape_id)

    def volumes(self):
        """Volume of every grain, m^3."""
        v = np.array([shape_volume(s) for s in self.shapes])
        return v[self.shape_id]

    def diameters(self):
        """Volume-equivalent diameter of every grain, m."""
        return (6.0 * self.volumes() / math.pi) ** (1.0 / 3.0)


def _container_dict(c):
    c = dict(c)
    out = {"kind": str(c["kind"]), "lo": [float(v) for v in c["lo"]], "hi": [float(v) for v in c["hi"]],
           "periodic": [bool(v) for v in c.get("periodic", (False, False, False))],
           "floor": bool(c.get("floor", c["kind"] != "periodic"))}
    if c["kind"] == "cylinder":
        out["centre"] = [float(v) for v in c["centre"]]
        out["radius"] = float(c["radius"])
    return out


def write_packing(path, packing):
    """Write a :class:`Packing` to ``packing.h5`` atomically.

    Layout: root attrs ``format``, ``version``, ``time`` (s), ``density`` (kg/m^3),
    ``settings`` (JSON), ``container`` (JSON); ``particles/{shape_id, position,
    quaternion, velocity, omega}`` at the final time; ``frames/{time, count,
    position, quaternion, velocity, omega}`` (attr ``interval``, s);
    ``shapes/<i>`` groups (attrs kind, radius, length, volume, grain_id, library;
    level sets also hold ``sdf`` and their frame).  Units in each dataset's
    ``units`` attr.
    """
    import h5py

    p = packing
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT
            f.attrs["version"] = FORMAT_VERSION
            f.attrs["time"] = float(p.time)
            f.attrs["density"] = float(p.density)
            f.attrs["settings"] = json.dumps(p.settings, default=_json_default)
            f.attrs["container"] = json.dumps(_container_dict(p.container))
            f.attrs["conventions"] = ("positions (x, y, z) m, z up; quaternions (w, x, y, z) body -> lab; "
                                      "velocities m/s; angular velocities rad/s (lab)")
            g = f.create_group("particles")
            for name, arr, unit in (("shape_id", p.shape_id, "1"), ("position", p.position, "m"),
                                    ("quaternion", p.quaternion, "1"), ("velocity", p.velocity, "m/s"),
                                    ("omega", p.omega, "rad/s")):
                ds = g.create_dataset(name, data=arr)
                ds.attrs["units"] = unit
            fr = f.create_group("frames")
            fr.attrs["interval"] = float(p.frames.get("interval", 0.0) or 0.0)
            for name, unit in (("time", "s"), ("count", "1"), ("position", "m"), ("quaternion", "1"),
                               ("velocity", "m/s"), ("omega", "rad/s")):
                if name in p.frames:
                    ds = fr.create_dataset(name, data=np.asarray(p.frames[name]),
                                           compression="gzip" if name not in ("time", "count") else None)
                    ds.attrs["units"] = unit
            sg = f.create_group("shapes")
            for i, s in enumerate(p.shapes):
                h = sg.create_group(str(i))
                for k, v in s.items():
                    if isinstance(v, np.ndarray) and v.ndim >= 1 and v.size > 16:
                        h.create_dataset(k, data=v, compression="gzip")
                    elif isinstance(v, np.ndarray):
                        h.attrs[k] = v
                    elif v is not None:
                        h.attrs[k] = v
    return Path(path)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, Path):
        return str(o)
    return str(o)


def read_packing(path):
    """Read ``packing.h5`` written by :func:`write_packing`.

    Returns
    -------
    Packing
    """
    import h5py

    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: packing file not found (make one with `lbdem pack`)")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise InputError(f"{path}: not an HDF5 file (expected packing.h5 from `lbdem pack`)") from None
    with f:
        if f.attrs.get("format") != FORMAT:
            raise InputError(f"{path}: not an lbdem packing (format attr {f.attrs.get('format')!r})")
        g = f["particles"]
        shapes = []
        for i in range(len(f["shapes"])):
            h = f["shapes"][str(i)]
            s = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in h.attrs.items()}
            for k in h:
                s[k] = h[k][()]
            for k in ("kind", "library"):
                if k in s and isinstance(s[k], bytes):
                    s[k] = s[k].decode()
            shapes.append(s)
        frames = {k: f["frames"][k][()] for k in f["frames"]}
        frames["interval"] = float(f["frames"].attrs.get("interval", 0.0))
        return Packing(
            shapes=shapes,
            shape_id=g["shape_id"][()],
            position=g["position"][()],
            quaternion=g["quaternion"][()],
            velocity=g["velocity"][()],
            omega=g["omega"][()],
            container=json.loads(f.attrs["container"]),
            time=float(f.attrs["time"]),
            density=float(f.attrs["density"]),
            frames=frames,
            settings=json.loads(f.attrs["settings"]),
        )


# ---------------------------------------------------------------------------
# voxelisation
# ---------------------------------------------------------------------------


@njit(cache=True)
def _qmat(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


@njit(cache=True)
def _trilinear(sdf, off, nz, ny, nx, u, v, w):
    """Trilinear sample of a flat [z, y, x] array at continuous index (u=z, v=y, w=x); +1 outside."""
    if u < 0.0 or v < 0.0 or w < 0.0 or u > nz - 1 or v > ny - 1 or w > nx - 1:
        return 1.0
    i0 = min(int(u), nz - 2) if nz > 1 else 0
    j0 = min(int(v), ny - 2) if ny > 1 else 0
    k0 = min(int(w), nx - 2) if nx > 1 else 0
    fu, fv, fw = u - i0, v - j0, w - k0
    acc = 0.0
    for a in range(2):
        ia = min(i0 + a, nz - 1)
        wa = fu if a else 1.0 - fu
        for b in range(2):
            jb = min(j0 + b, ny - 1)
            wb = fv if b else 1.0 - fv
            for c in range(2):
                kc = min(k0 + c, nx - 1)
                wc = fw if c else 1.0 - fw
                acc += wa * wb * wc * sdf[off + (ia * ny + jb) * nx + kc]
    return acc


@njit(cache=True, parallel=True)
def _voxelise_kernel(pore, origin, h, periodic, pos, quat, sid, kind, rad, length, brad,
                     sdf_flat, sdf_off, sdf_dims, A, b):
    nz, ny, nx = pore.shape
    n = (nz, ny, nx)
    N = pos.shape[0]
    for p in prange(N):
        s = sid[p]
        R = _qmat(quat[p])
        c = pos[p]  # (x, y, z)
        br = brad[s]
        lo_i = np.empty(3, np.int64)
        hi_i = np.empty(3, np.int64)
        for a in range(3):  # a over image axes z, y, x -> lab component 2 - a
            ca = c[2 - a]
            lo_i[a] = int(math.floor((ca - br - origin[a]) / h[a] - 0.5))
            hi_i[a] = int(math.ceil((ca + br - origin[a]) / h[a] - 0.5))
            if not periodic[a]:
                lo_i[a] = max(lo_i[a], 0)
                hi_i[a] = min(hi_i[a], n[a] - 1)
        for kz in range(lo_i[0], hi_i[0] + 1):
            zc = origin[0] + (kz + 0.5) * h[0] - c[2]
            iz = kz % nz if periodic[0] else kz
            for jy in range(lo_i[1], hi_i[1] + 1):
                yc = origin[1] + (jy + 0.5) * h[1] - c[1]
                iy = jy % ny if periodic[1] else jy
                for kx in range(lo_i[2], hi_i[2] + 1):
                    xc = origin[2] + (kx + 0.5) * h[2] - c[0]
                    ix = kx % nx if periodic[2] else kx
                    if xc * xc + yc * yc + zc * zc > br * br:
                        continue
                    # body frame p = R^T d
                    px = R[0, 0] * xc + R[1, 0] * yc + R[2, 0] * zc
                    py = R[0, 1] * xc + R[1, 1] * yc + R[2, 1] * zc
                    pz = R[0, 2] * xc + R[1, 2] * yc + R[2, 2] * zc
                    k = kind[s]
                    inside = False
                    if k == 0:
                        inside = px * px + py * py + pz * pz <= rad[s] * rad[s]
                    elif k == 1:
                        inside = (abs(pz) <= 0.5 * length[s]) and (px * px + py * py <= rad[s] * rad[s])
                    else:
                        u = A[s, 0, 0] * px + A[s, 0, 1] * py + A[s, 0, 2] * pz + b[s, 0]
                        v = A[s, 1, 0] * px + A[s, 1, 1] * py + A[s, 1, 2] * pz + b[s, 1]
                        w = A[s, 2, 0] * px + A[s, 2, 1] * py + A[s, 2, 2] * pz + b[s, 2]
                        val = _trilinear(sdf_flat, sdf_off[s], sdf_dims[s, 0], sdf_dims[s, 1],
                                         sdf_dims[s, 2], u, v, w)
                        inside = val <= 0.0
                    if inside:
                        pore[iz, iy, ix] = False


def _shape_tables(shapes):
    S = len(shapes)
    kind = np.zeros(S, np.int64)
    rad = np.zeros(S)
    length = np.zeros(S)
    brad = np.zeros(S)
    A = np.zeros((S, 3, 3))
    b = np.zeros((S, 3))
    dims = np.ones((S, 3), np.int64)
    offs = np.zeros(S, np.int64)
    flats = []
    off = 0
    for i, s in enumerate(shapes):
        brad[i] = shape_bounding_radius(s)
        if s["kind"] == "sphere":
            rad[i] = s["radius"]
        elif s["kind"] == "cylinder":
            kind[i] = 1
            rad[i] = s["radius"]
            length[i] = s["length"]
        elif s["kind"] == "levelset":
            kind[i] = 2
            sdf = np.ascontiguousarray(s["sdf"], np.float64)
            dims[i] = sdf.shape
            offs[i] = off
            flats.append(sdf.ravel())
            off += sdf.size
            # continuous index (z, y, x) of body point p: (p_axis - origin_axis) / h_axis
            o = np.asarray(s["origin"], float)  # body (x, y, z) of voxel [0, 0, 0]'s centre
            dz, dy, dx = np.asarray(s["spacing"], float)
            A[i, 0, 2] = 1.0 / dz
            A[i, 1, 1] = 1.0 / dy
            A[i, 2, 0] = 1.0 / dx
            b[i] = (-o[2] / dz, -o[1] / dy, -o[0] / dx)
        else:
            raise InputError(f"unknown shape kind {s['kind']!r}")
    flat = np.concatenate(flats) if flats else np.zeros(1)
    return kind, rad, length, brad, flat, offs, dims, A, b


def voxelise(packing, voxel_size, *, z_top=None):
    """Voxelise a packing into a pore image.

    A voxel is solid when its centre lies inside a grain (spheres and cylinders
    tested exactly; level-set grains by trilinear interpolation of their signed
    distance, solid where it is <= 0), and outside the sample when its centre is
    outside the container.

    Parameters
    ----------
    packing : Packing or str or Path
    voxel_size : float
        Cubic voxel size, m.  A periodic side must be a whole number of voxels.
    z_top : float, optional
        Top of the image, m.  Default: the top of the container, or for an open
        box/cylinder the highest grain top plus one voxel.

    Returns
    -------
    xarray.Dataset
        ``pore`` (bool [z, y, x], True = pore inside the container) and ``sample``
        (bool, True inside the container); attrs ``voxel_size`` (dz, dy, dx) m,
        ``origin`` (z0, y0, x0) m of the image corner, ``porosity`` (pore / sample),
        ``container`` (JSON).
    """
    import xarray as xr

    if not isinstance(packing, Packing):
        packing = read_packing(packing)
    vs = float(voxel_size)
    if not (np.isfinite(vs) and vs > 0):
        raise ParameterError(f"voxel_size must be positive (m), got {voxel_size}")
    c = _container_dict(packing.container)
    lo = np.array(c["lo"], float)
    hi = np.array(c["hi"], float)
    per = np.array(c["periodic"], bool)
    dmax = float(packing.diameters().max()) if packing.n_particles else vs
    if vs > 0.5 * dmax:
        raise ParameterError(f"voxel_size {vs:g} m is more than half the grain diameter {dmax:g} m: use a finer voxel")
    if z_top is None:
        if packing.n_particles and not per[2]:
            brads = np.array([shape_bounding_radius(s) for s in packing.shapes])[packing.shape_id]
            z_top = min(hi[2], float(np.max(packing.position[:, 2] + brads)) + vs) if np.isfinite(hi[2]) \
                else float(np.max(packing.position[:, 2] + brads)) + vs
        else:
            z_top = hi[2]
    top = np.array([hi[0], hi[1], float(z_top)])
    if not np.all(np.isfinite(top)):
        raise ParameterError("voxelise: the container has no finite top; give z_top (m)")
    L = top - lo
    n_xyz = np.empty(3, np.int64)
    for a in range(3):
        nf = L[a] / vs
        if per[a] and a < 2 or (per[a] and z_top == hi[2]):
            n_xyz[a] = int(round(nf))
            if abs(n_xyz[a] * vs - L[a]) > 1e-6 * L[a]:
                raise ParameterError(
                    f"periodic side {L[a]:g} m is not a whole number of voxels of {vs:g} m; "
                    f"use voxel_size = {L[a] / max(1, round(nf)):.6g}")
        else:
            n_xyz[a] = int(math.ceil(nf - 1e-9))
    nz, ny, nx = int(n_xyz[2]), int(n_xyz[1]), int(n_xyz[0])
    if nz * ny * nx > 2_000_000_000:
        raise ParameterError(f"voxelise: {nz}x{ny}x{nx} voxels is too large; use a coarser voxel_size")
    origin_zyx = np.array([lo[2], lo[1], lo[0]])
    h = np.array([vs, vs, vs])
    pore = np.ones((nz, ny, nx), np.bool_)
    if packing.n_particles:
        kind, rad, length, brad, flat, offs, dims, A, b = _shape_tables(packing.shapes)
        per_zyx = np.array([per[2], per[1], per[0]], np.bool_)
        _voxelise_kernel(pore, origin_zyx, h, per_zyx, np.ascontiguousarray(packing.position),
                         np.ascontiguousarray(packing.quaternion), packing.shape_id, kind, rad, length,
                         brad, flat, offs, dims, A, b)
    # container mask
    zc = lo[2] + (np.arange(nz) + 0.5) * vs
    yc = lo[1] + (np.arange(ny) + 0.5) * vs
    xc = lo[0] + (np.arange(nx) + 0.5) * vs
    inz = (zc >= lo[2]) & (zc <= top[2])
    if c["kind"] == "cylinder":
        cx, cy = c["centre"]
        col = (xc[None, :] - cx) ** 2 + (yc[:, None] - cy) ** 2 <= c["radius"] ** 2
    else:
        col = ((yc >= lo[1]) & (yc <= hi[1]))[:, None] & ((xc >= lo[0]) & (xc <= hi[0]))[None, :]
    sample = inz[:, None, None] & col[None, :, :]
    pore &= sample
    n_s = int(sample.sum())
    porosity = float(pore.sum() / n_s) if n_s else float("nan")
    attrs = {"container": json.dumps(c), "porosity": porosity, "source": "lbdem voxelise",
             "packing_time": float(packing.time)}
    pa = as_dataarray(pore, vs, name="pore", origin=tuple(origin_zyx),
                      attrs={"long_name": "pore (True) inside the container", **attrs})
    sa = as_dataarray(sample, vs, name="sample", origin=tuple(origin_zyx),
                      attrs={"long_name": "inside the container"})
    ds = xr.Dataset({"pore": pa, "sample": sa})
    ds.attrs.update({"voxel_size": (vs, vs, vs), "origin": tuple(float(o) for o in origin_zyx),
                     "units": "m", **attrs})
    return ds


def write_bed(ds, path):
    """Write the Dataset of :func:`voxelise` to ``bed.nc`` (NetCDF4, atomic)."""
    return write_netcdf(ds, path)


def bed_profiles(ds, packing=None, grain_diameter=None):
    """Porosity profiles of a voxelised bed through :func:`lbdem.analysis.porosity_profiles`.

    Parameters
    ----------
    ds : xarray.Dataset
        From :func:`voxelise` (``pore``, ``sample``, attrs ``container``, ``origin``).
    packing : Packing, optional
        Gives the default grain diameter (number mean).
    grain_diameter : float, optional
        m.

    Returns
    -------
    xarray.Dataset
        The profiles (see :func:`lbdem.analysis.porosity_profiles`).
    """
    from .analysis import porosity_profiles

    c = json.loads(ds.attrs["container"])
    origin = tuple(ds.attrs["origin"])
    if grain_diameter is None and packing is not None and packing.n_particles:
        grain_diameter = float(packing.diameters().mean())
    cyl = None
    if c["kind"] == "cylinder":
        cyl = {"centre_x": c["centre"][0] - origin[2], "centre_y": c["centre"][1] - origin[1],
               "radius": c["radius"]}
    return porosity_profiles(ds["pore"].values.astype(bool), ds.attrs["voxel_size"],
                             sample=ds["sample"].values.astype(bool), cylinder=cyl,
                             grain_diameter=grain_diameter, origin=origin)


def pack(source, scene="vacuum", config=None, *, seed=None, progress=True):
    """Run a packing scene and return the :class:`Packing` (see :mod:`lbdem.dem.scenes`)."""
    from .dem.scenes import run_scene

    from .dem.scenes import merge_config

    t0 = time.perf_counter()
    if not isinstance(source, ParticleSource):
        source = read_source(source, density=None if str(source).lower().endswith((".yaml", ".yml"))
                             else merge_config(config)["density"])
    packing = run_scene(source, scene, config or {}, seed=seed, progress=progress)
    packing.settings.setdefault("wall_time_s", time.perf_counter() - t0)
    return packing
