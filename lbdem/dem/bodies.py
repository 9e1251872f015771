"""Rigid-body shapes, their mass properties, and the contact material.

Frames
------
Every shape is described in its **body frame**: origin at the centroid, axes along
the principal axes of inertia in ascending moment order (right-handed).  A body's
orientation is the unit quaternion ``q = (w, x, y, z)`` that rotates body vectors
into the lab frame: ``v_lab = R(q) v_body``.

Shapes
------
SphereShape(radius)                analytic
CylinderShape(radius, length)      analytic signed distance, axis = body z, plus
                                   surface nodes (rims, faces, side) for contacts
                                   against walls, cylinders and level sets
LevelSetShape(sdf, spacing, origin, nodes, volume, moments)
                                   signed distance on a grid in the body frame,
                                   trilinear interpolation, surface nodes

Mass properties are stored **per unit density** (volume in m^3, principal moments
in m^5); the material's density turns them into kg and kg m^2.

These classes are the project's one shape model.  ``shape.to_dict()`` /
:func:`shape_from_dict` give the plain form that ``packing.h5`` stores
(:mod:`lbdem.packing`)::

    {"kind": "sphere", "radius": r}
    {"kind": "cylinder", "radius": r, "length": L}          (axis along body z)
    {"kind": "levelset", "sdf": (nz, ny, nx) float32, "origin": (x0, y0, z0),
     "spacing": (dz, dy, dx), "nodes": (M, 3), "volume": V, "moments": (3,),
     "bounding_radius": b, ["grain_id": id, "library": path]}

(level set: sample ``[i, j, k]`` sits at body point ``origin + (k dx, j dy, i dz)``;
``grain_id`` and ``library`` refer back to the grain library it came from).  A shape
also reads like that dict (``shape["radius"]``, ``shape == {...}``).

:func:`pack_shapes` flattens a list of shapes into the plain arrays that the numba
kernels of :mod:`lbdem.dem.contact` read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError, ParameterError
from ..grains import BODY_GRID_PAD, trilinear_level_shift  # noqa: F401  (BODY_GRID_PAD re-exported)
from ..rotations import quat_to_matrix, random_quaternions  # noqa: F401  (re-exported by lbdem.dem)
from .records import DictView, ShapeTable

SPHERE, CYLINDER, LEVELSET = 0, 1, 2


def _positive(name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a positive number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ParameterError(f"{name} must be positive and finite, got {value!r}")
    return v


# --------------------------------------------------------------------------- material
@dataclass
class Material:
    """Grain material and contact law (SI units).

    Parameters
    ----------
    density : float
        Solid density, kg/m^3.
    law : {"hertz", "linear"}
        Normal contact law. ``"linear"``: spring-dashpot ``F = k_n delta - c_n v_n``;
        ``"hertz"``: Hertz-Mindlin ``F = 4/3 E* sqrt(R* delta) delta - c_n v_n`` with a
        Mindlin tangential stiffness ``k_t = 8 G* sqrt(R* delta)``.
    youngs_modulus : float, optional
        Young's modulus E, Pa (Hertz). None: chosen by the simulation so that the
        largest overlap in a settled bed stays below 0.5 % of the grain size (see
        :func:`default_normal_load`); far softer than real glass or quartz, which only
        changes the (already negligible) contact duration.
    poisson : float
        Poisson's ratio (Hertz-Mindlin shear modulus, Rayleigh time).
    stiffness : float, optional
        Linear normal stiffness k_n, N/m. None: chosen like ``youngs_modulus``.
    restitution : float
        Normal coefficient of restitution e in (0, 1]. The dashpot is calibrated
        (:func:`lbdem.dem.contact.damping_for_restitution`) so that an isolated
        normal impact rebounds with exactly e, with the contact force clamped at zero
        (no attraction).
    friction : float
        Coulomb friction coefficient mu between grains (``|F_t| <= mu F_n``).
    rolling_friction : float
        Rolling-resistance coefficient mu_r (elastic-plastic spring model, torque
        limited to ``mu_r R* F_n``); 0 disables it.
    wall_friction : float, optional
        Friction against container walls; None: same as ``friction``.
    tangential_ratio : float
        Linear law only: ``k_t / k_n`` (default 2/7, tangential and normal
        oscillation periods equal for a sphere).
    """

    density: float
    law: str = "hertz"
    youngs_modulus: float | None = None
    poisson: float = 0.25
    stiffness: float | None = None
    restitution: float = 0.5
    friction: float = 0.3
    rolling_friction: float = 0.0
    wall_friction: float | None = None
    tangential_ratio: float = 2.0 / 7.0

    def __init__(self, density, *, law="hertz", youngs_modulus=None, poisson=0.25,
                 stiffness=None, restitution=0.5, friction=0.3, rolling_friction=0.0,
                 wall_friction=None, tangential_ratio=2.0 / 7.0):
        self.density = _positive("density (kg/m^3)", density)
        if law not in ("hertz", "linear"):
            raise ParameterError(f"law must be 'hertz' or 'linear', got {law!r}")
        self.law = law
        self.youngs_modulus = None if youngs_modulus is None else _positive("youngs_modulus (Pa)", youngs_modulus)
        p = float(poisson)
        if not -1.0 < p < 0.5:
            raise ParameterError(f"poisson must be in (-1, 0.5), got {poisson}")
        self.poisson = p
        self.stiffness = None if stiffness is None else _positive("stiffness (N/m)", stiffness)
        e = float(restitution)
        if not 0.0 < e <= 1.0:
            raise ParameterError(f"restitution must be in (0, 1], got {restitution}")
        self.restitution = e
        for name, v in (("friction", friction), ("rolling_friction", rolling_friction)):
            if not (float(v) >= 0 and math.isfinite(float(v))):
                raise ParameterError(f"{name} must be >= 0, got {v}")
        self.friction = float(friction)
        self.rolling_friction = float(rolling_friction)
        if wall_friction is not None and not float(wall_friction) >= 0:
            raise ParameterError(f"wall_friction must be >= 0, got {wall_friction}")
        self.wall_friction = None if wall_friction is None else float(wall_friction)
        self.tangential_ratio = _positive("tangential_ratio", tangential_ratio)

    @property
    def shear_modulus(self):
        """Shear modulus G = E / (2 (1 + nu)), Pa (None while E is unset)."""
        if self.youngs_modulus is None:
            return None
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson))

    def effective_moduli(self, youngs_modulus=None):
        """Return ``(E*, G*)`` of two bodies of this material (walls too), Pa.

        ``1/E* = 2 (1 - nu^2) / E`` and ``1/G* = 2 (2 - nu) / G``.
        """
        E = self.youngs_modulus if youngs_modulus is None else youngs_modulus
        G = E / (2.0 * (1.0 + self.poisson))
        return E / (2.0 * (1.0 - self.poisson**2)), G / (2.0 * (2.0 - self.poisson))


def default_normal_load(density, size, bed_height, gravity):
    """Largest contact force expected in a settled bed, N.

    The vertical stress at the bottom of a bed of height H and solid fraction 0.6 is
    ``sigma = 0.6 rho g H``, carried over ``d^2`` per grain: a mean load of order
    ``0.6 rho g H d^2``.  Force chains concentrate it: in a pour of 1,000 spheres
    (d = 1 mm, 10 d x 10 d box, H from solid fraction 0.6) the largest settled contact
    force (at the floor) was ``3.2 rho g H d^2``; the default takes
    ``F_max = 3.6 rho g H d^2``.  Wall friction (Janssen) only lowers the load.

    Parameters
    ----------
    density : float, kg/m^3
    size : float, m
        Grain size d (volume-equivalent diameter).
    bed_height : float, m
    gravity : float, m/s^2 (magnitude)
    """
    g = max(abs(gravity), 1e-12)
    return 3.6 * density * g * max(bed_height, size) * size * size


#: target largest overlap of the default stiffness, as a fraction of the grain size
#: (0.4 %, i.e. a 20 % margin below the 0.5 % requirement).
DEFAULT_OVERLAP_FRACTION = 0.004


def default_linear_stiffness(density, size, bed_height, gravity):
    """Linear k_n (N/m) that keeps the settled-bed overlap at 0.4 % of ``size``.

    ``k_n = F_max / (0.004 d)`` with ``F_max`` from :func:`default_normal_load`.
    """
    return default_normal_load(density, size, bed_height, gravity) / (DEFAULT_OVERLAP_FRACTION * size)


def default_youngs_modulus(density, size, bed_height, gravity, poisson):
    """Young's modulus (Pa) giving a Hertz overlap of 0.4 % of ``size`` under ``F_max``.

    Two equal spheres, ``R* = d/4``: ``F = 4/3 E* sqrt(R*) delta^1.5`` solved for E*
    at ``delta = 0.004 d``, then ``E = 2 (1 - nu^2) E*``.
    """
    F = default_normal_load(density, size, bed_height, gravity)
    delta = DEFAULT_OVERLAP_FRACTION * size
    Es = 3.0 * F / (4.0 * math.sqrt(size / 4.0) * delta**1.5)
    return 2.0 * (1.0 - poisson**2) * Es


# --------------------------------------------------------------------------- shapes
class _Shape(DictView):
    kind = -1
    #: kind name of the dict form (``packing.h5``, particle specs)
    name = ""
    #: characteristic size d (volume-equivalent diameter), m
    size: float
    #: radius used in the Hertz law and in rolling resistance, m
    contact_radius: float
    #: bounding radius about the centroid, m
    bound: float
    volume: float
    moments: np.ndarray
    nodes: np.ndarray

    @property
    def equivalent_radius(self):
        """Volume-equivalent sphere radius, m."""
        return (3.0 * self.volume / (4.0 * math.pi)) ** (1.0 / 3.0)

    @property
    def bounding_radius(self):
        """Radius of the centroid-centred sphere that holds the solid, m (voxelising,
        insertion sites)."""
        return float(self.bound)

    def to_dict(self):
        """The shape as ``packing.h5`` stores it (module docstring)."""
        raise NotImplementedError

    @staticmethod
    def from_dict(d):
        """Shape of a dict written by :meth:`to_dict` (see :func:`shape_from_dict`)."""
        return shape_from_dict(d)

    def __eq__(self, other):
        if isinstance(other, _Shape):
            other = other.to_dict()
        elif not isinstance(other, dict):
            return NotImplemented
        mine = self.to_dict()
        if mine.keys() != other.keys():
            return False
        for k, v in mine.items():
            w = other[k]
            if isinstance(v, np.ndarray) or isinstance(w, np.ndarray):
                if not np.array_equal(np.asarray(v), np.asarray(w)):
                    return False
            elif v != w:
                return False
        return True

    __hash__ = object.__hash__  # shapes are identified by object (kernel tables, caches)

    def rotational_mass(self):
        """``min_k I_k / l_k^2`` per unit density (m^3): the smallest effective mass a
        contact force sees through rotation, l_k = largest lever about axis k."""
        if self.nodes.shape[0] == 0:
            return self.volume
        out = np.inf
        for k in range(3):
            other = [a for a in range(3) if a != k]
            lever2 = np.max(np.sum(self.nodes[:, other] ** 2, axis=1))
            if lever2 > 0:
                out = min(out, self.moments[k] / lever2)
        return float(min(out, self.volume))


class SphereShape(_Shape):
    """A sphere (analytic contacts).

    Parameters
    ----------
    radius : float, m

    Examples
    --------
    >>> s = SphereShape(0.5e-3)
    >>> round(s.volume * 1e9, 4)
    0.5236
    """

    kind = SPHERE
    name = "sphere"

    def __init__(self, radius):
        self.radius = _positive("SphereShape radius (m)", radius)
        r = self.radius
        self.size = 2 * r
        self.contact_radius = r
        self.bound = r
        self.volume = 4.0 / 3.0 * math.pi * r**3
        self.moments = np.full(3, 0.4 * self.volume * r * r)
        self.nodes = np.zeros((0, 3))

    def to_dict(self):
        return {"kind": "sphere", "radius": self.radius}

    def __repr__(self):
        return f"SphereShape(radius={self.radius:g})"


def cylinder_nodes(radius, length, spacing=None):
    """Surface nodes of a cylinder (axis z, centred), body frame, m.

    Rings on both rims and along the side at ``spacing`` (default
    ``2 pi r / 36``: 36 nodes per rim), and concentric rings on both flat faces.
    """
    r, hl = radius, 0.5 * length
    h = spacing if spacing is not None else 2 * math.pi * r / 36
    n_rim = max(8, int(round(2 * math.pi * r / h)))
    pts = []
    # side rings (including both rims)
    nz = max(1, int(math.ceil(length / h)))
    for z in np.linspace(-hl, hl, nz + 1):
        a = np.linspace(0, 2 * math.pi, n_rim, endpoint=False) + (0.5 * (len(pts) % 2)) * 2 * math.pi / n_rim
        pts.append(np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n_rim, z)]))
    # faces: concentric rings, centre point
    n_rad = int(round(r / h))
    for z in (-hl, hl):
        pts.append(np.array([[0.0, 0.0, z]]))
        for k in range(1, n_rad):
            rk = r * k / n_rad
            m = max(6, int(round(2 * math.pi * rk / h)))
            a = np.linspace(0, 2 * math.pi, m, endpoint=False)
            pts.append(np.column_stack([rk * np.cos(a), rk * np.sin(a), np.full(m, z)]))
    return np.ascontiguousarray(np.vstack(pts), dtype=np.float64)


class CylinderShape(_Shape):
    """A solid circular cylinder, axis along body z, centred on its centroid.

    Contacts: cylinder-sphere analytic (exact signed distance of a finite cylinder
    at the sphere centre); cylinder-wall, cylinder-cylinder and cylinder-level-set
    through the surface nodes against the other body's signed distance (analytic for
    walls and cylinders), both ways.

    Parameters
    ----------
    radius, length : float, m
    node_spacing : float, optional
        Spacing of the surface nodes, m (default: 36 nodes per rim).
    """

    kind = CYLINDER
    name = "cylinder"

    def __init__(self, radius, length, *, node_spacing=None):
        self.radius = _positive("CylinderShape radius (m)", radius)
        self.length = _positive("CylinderShape length (m)", length)
        r, L = self.radius, self.length
        self.volume = math.pi * r * r * L
        m = self.volume
        ixx = m * (3 * r * r + L * L) / 12.0
        izz = 0.5 * m * r * r
        self.moments = np.array([ixx, ixx, izz])
        # keep the convention "ascending moments" where it holds; the axis stays body z
        self.size = 2 * self.equivalent_radius
        self.contact_radius = r
        self.bound = math.sqrt(r * r + 0.25 * L * L)
        self.nodes = cylinder_nodes(r, L, node_spacing)

    def to_dict(self):
        return {"kind": "cylinder", "radius": self.radius, "length": self.length}

    def __repr__(self):
        return f"CylinderShape(radius={self.radius:g}, length={self.length:g})"


def fibonacci_sphere(n):
    """``n`` nearly uniform unit vectors (Fibonacci lattice), shape (n, 3)."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(np.maximum(0.0, 1 - z * z))
    phi = math.pi * (3 - math.sqrt(5)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


class LevelSetShape(_Shape):
    """A grain given by its signed distance on a grid in the body frame.

    Parameters
    ----------
    sdf : ndarray, float32, [z, y, x]
        Signed distance in m, negative inside, on the grain grid in the BODY frame.
    spacing : (dz, dy, dx), m
    origin : (x, y, z), m
        Body-frame position of the centre of voxel ``[0, 0, 0]``.
    nodes : ndarray (N, 3)
        Surface points in the body frame, m.
    volume : float
        m^3.
    moments : (3,)
        Principal moments of inertia per unit density (m^5), ascending, about the
        body axes x, y, z.

    Notes
    -----
    Contacts: the nodes of one grain are tested against the other's signed distance
    (trilinear interpolation; nodes outside the other's grid are outside it), both
    ways; see :mod:`lbdem.dem.contact`. The grid should extend at least two voxels
    beyond the surface.
    """

    kind = LEVELSET
    name = "levelset"

    def __init__(self, sdf, spacing, origin, nodes, volume, moments, *, contact_radius=None):
        sdf = np.ascontiguousarray(sdf, dtype=np.float32)
        if sdf.ndim != 3 or min(sdf.shape) < 2:
            raise InputError("LevelSetShape sdf must be a 3-D [z, y, x] array of at least 2 voxels a side, "
                             f"got shape {sdf.shape}")
        if not np.all(np.isfinite(sdf)):
            raise InputError("LevelSetShape sdf contains NaN or Inf values")
        sp = np.asarray(spacing, dtype=float).ravel()
        if sp.size == 1:
            sp = np.repeat(sp, 3)
        if sp.size != 3 or np.any(sp <= 0):
            raise InputError(f"LevelSetShape spacing must be (dz, dy, dx) > 0 in m, got {spacing}")
        self.sdf = sdf
        self.spacing = tuple(float(v) for v in sp)
        self.origin = np.asarray(origin, dtype=float).reshape(3)
        nodes = np.ascontiguousarray(nodes, dtype=np.float64)
        if nodes.ndim != 2 or nodes.shape[1] != 3 or nodes.shape[0] < 4:
            raise InputError(f"LevelSetShape nodes must be an (N >= 4, 3) array, got shape {nodes.shape}")
        self.nodes = nodes
        self.volume = _positive("LevelSetShape volume (m^3)", volume)
        mom = np.asarray(moments, dtype=float).reshape(3)
        if np.any(mom <= 0):
            raise InputError(f"LevelSetShape moments must be positive (m^5, per unit density), got {mom}")
        self.moments = mom
        self.size = 2 * self.equivalent_radius
        self.contact_radius = self.equivalent_radius if contact_radius is None else float(contact_radius)
        self.bound = float(np.max(np.linalg.norm(nodes, axis=1)))
        # the bounding radius must cover the grid region where sdf < 0 (nodes do).
        #: library grain id and library path this shape was resampled from (None: not from a library)
        self.grain_id = None
        self.library = None
        self._bounding_radius = None  # as stored in a packing.h5 (None: nodes + one grid spacing)

    @property
    def bounding_radius(self):
        """Farthest surface node plus one grid spacing, m (the solid between nodes included)."""
        if self._bounding_radius is not None:
            return self._bounding_radius
        return float(self.bound) + float(np.max(self.spacing))

    def to_dict(self):
        d = {"kind": "levelset", "sdf": self.sdf, "origin": np.asarray(self.origin, float),
             "spacing": np.asarray(self.spacing, float), "nodes": self.nodes, "volume": float(self.volume),
             "moments": np.asarray(self.moments, float), "bounding_radius": self.bounding_radius}
        if self.grain_id is not None:
            d["grain_id"] = int(self.grain_id)
        if self.library is not None:
            d["library"] = str(self.library)
        return d

    def __repr__(self):
        return f"LevelSetShape(size={self.size:g} m, nodes={len(self.nodes)}, grid={self.sdf.shape})"

    # ------------------------------------------------------------------ builders
    @classmethod
    def from_function(cls, fn, half_extent, spacing, nodes, volume, moments, pad=3):
        """Sample a body-frame signed-distance function ``fn(x, y, z)`` (vectorised) on a grid.

        The grid covers ``[-half_extent - pad h, half_extent + pad h]`` per axis.
        """
        h = float(spacing)
        he = np.asarray(half_extent, dtype=float).reshape(3) + pad * h
        n = np.maximum(2, np.ceil(2 * he / h).astype(int) + 1)
        org = -0.5 * (n - 1) * h  # (x, y, z)
        x = org[0] + h * np.arange(n[0])
        y = org[1] + h * np.arange(n[1])
        z = org[2] + h * np.arange(n[2])
        Z, Y, X = np.meshgrid(z, y, x, indexing="ij")
        sdf = fn(X, Y, Z).astype(np.float32)
        return cls(sdf, (h, h, h), org, nodes, volume, moments)

    @classmethod
    def sphere(cls, radius, *, spacing=None, n_nodes=500):
        """A sphere as a level set (for tests against the analytic sphere)."""
        r = _positive("radius (m)", radius)
        h = spacing if spacing is not None else r / 8
        nodes = r * fibonacci_sphere(n_nodes)
        V = 4 / 3 * math.pi * r**3
        return cls.from_function(lambda X, Y, Z: np.sqrt(X * X + Y * Y + Z * Z) - r,
                                 (r, r, r), h, nodes, V, np.full(3, 0.4 * V * r * r))

    @classmethod
    def ellipsoid(cls, semi_axes, *, spacing=None, n_nodes=500):
        """A solid ellipsoid with semi-axes (a, b, c) along body x, y, z (ascending
        moments need a >= b >= c).  The signed distance is the first-order
        approximation ``k0 (k0 - 1) / k1`` (k0 = |p/a|, k1 = |p/a^2|), exact on the
        surface and accurate to a few % of the local distance nearby."""
        a = np.asarray(semi_axes, dtype=float).reshape(3)
        if np.any(a <= 0):
            raise ParameterError(f"semi_axes must be positive (m), got {semi_axes}")
        h = spacing if spacing is not None else a.min() / 8

        def fn(X, Y, Z):
            k0 = np.sqrt((X / a[0]) ** 2 + (Y / a[1]) ** 2 + (Z / a[2]) ** 2)
            k1 = np.sqrt((X / a[0] ** 2) ** 2 + (Y / a[1] ** 2) ** 2 + (Z / a[2] ** 2) ** 2)
            return k0 * (k0 - 1.0) / np.maximum(k1, 1e-30)

        nodes = fibonacci_sphere(n_nodes) * a
        V = 4 / 3 * math.pi * a.prod()
        mom = V / 5 * np.array([a[1] ** 2 + a[2] ** 2, a[0] ** 2 + a[2] ** 2, a[0] ** 2 + a[1] ** 2])
        return cls.from_function(fn, a, h, nodes, V, mom)

    @classmethod
    def from_library_grain(cls, grain):
        """Build a shape from one ``library.h5`` grain record.

        Parameters
        ----------
        grain : mapping (dict or ``h5py.Group`` ``grains/<id>``) or an object
            with these attributes (``lbdem.grains.Grain``), with ``sdf`` (float32 [z, y, x], m,
            negative inside, LAB frame),
            ``origin`` (lab (x, y, z) of voxel [0, 0, 0]'s centre, m), ``spacing``
            (dz, dy, dx), ``nodes`` (N x 3, body frame), ``volume`` (m^3),
            ``centroid`` (lab, m), ``moments`` (ascending, per unit density, m^5) and
            ``orientation`` (w, x, y, z; body to lab).

        Notes
        -----
        The lab-frame sdf is **resampled** into the body frame: a body grid of
        isotropic spacing ``h = min(spacing)`` covers the nodes' extent plus three
        voxels; each body grid point ``p`` maps to the lab point
        ``centroid + R(orientation) p``, where the lab sdf is interpolated
        trilinearly.  Points outside the lab grid take the nearest lab grid value
        plus their distance to the grid (an upper bound of the distance, positive).
        Trilinear interpolation cuts a convex surface inwards by ``h^2 / 12 lap(phi)``
        on average (a sphere: ``h^2 / (6 R)``), here twice (the resampling, then the
        contact search and ``lbdem.voxelise`` reading the body grid: a sphere of radius
        4 voxels keeps 94 % of its volume, 8.3 voxels 98.5 %), so the body grid is
        shifted by the constant (at most 0.1 h) that gives its trilinear solid the
        grain's ``volume``, the volume its mass is computed with
        (:func:`lbdem.grains.trilinear_level_shift`).
        Moments are checked against the resampled solid (a factor of more than 1.5
        off means they are not per unit density, and raises InputError).
        """
        from scipy.ndimage import map_coordinates

        def get(key):
            try:
                v = grain[key]
            except (KeyError, TypeError, IndexError):
                if not hasattr(grain, key):
                    raise InputError(f"library grain record lacks '{key}'") from None
                v = getattr(grain, key)
            return np.asarray(v[()] if hasattr(v, "shape") and not isinstance(v, np.ndarray) else v)

        sdf_lab = get("sdf").astype(np.float64)
        origin = get("origin").astype(float).reshape(3)
        spacing = get("spacing").astype(float).ravel()
        if spacing.size == 1:
            spacing = np.repeat(spacing, 3)
        nodes = get("nodes").astype(float)
        volume = float(get("volume"))
        centroid = get("centroid").astype(float).reshape(3)
        moments = get("moments").astype(float).reshape(3)
        q = get("orientation").astype(float).reshape(4)
        q = q / np.linalg.norm(q)
        R = quat_to_matrix(q, normalise=False)
        dz, dy, dx = spacing
        h = float(spacing.min())
        lo = nodes.min(axis=0) - BODY_GRID_PAD * h
        hi = nodes.max(axis=0) + BODY_GRID_PAD * h
        n = np.maximum(2, np.ceil((hi - lo) / h).astype(int) + 1)
        xs = lo[0] + h * np.arange(n[0])
        ys = lo[1] + h * np.arange(n[1])
        zs = lo[2] + h * np.arange(n[2])
        Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
        P = np.stack([X.ravel(), Y.ravel(), Z.ravel()])  # body (x, y, z)
        L = centroid[:, None] + R @ P  # lab (x, y, z)
        # lab voxel coordinates [z, y, x]
        cz = (L[2] - origin[2]) / dz
        cy = (L[1] - origin[1]) / dy
        cx = (L[0] - origin[0]) / dx
        shp = sdf_lab.shape
        vals = map_coordinates(sdf_lab, np.stack([cz, cy, cx]), order=1, mode="nearest")
        ez = np.maximum(0, np.maximum(-cz, cz - (shp[0] - 1))) * dz
        ey = np.maximum(0, np.maximum(-cy, cy - (shp[1] - 1))) * dy
        ex = np.maximum(0, np.maximum(-cx, cx - (shp[2] - 1))) * dx
        outside = np.sqrt(ex * ex + ey * ey + ez * ez)
        vals = np.where(outside > 0, np.maximum(vals, 0) + outside, vals)
        sdf_body = vals.reshape(Z.shape)
        # check moments against the resampled solid (before the volume shift below)
        inside = sdf_body < 0
        if inside.sum() >= 8:
            cell = h**3
            r2 = np.stack([Y**2 + Z**2, X**2 + Z**2, X**2 + Y**2])
            mom_grid = np.array([(r2[k] * inside).sum() * cell for k in range(3)])
            ratio = moments / np.maximum(mom_grid, 1e-300)
            # a solid under 4 h thick is undersampled by the body grid (linear sdf, threshold 0):
            # its resampled moments come out 1.1-2.5x low (21 border-cut slivers, 2-3.8 h thick,
            # of a sand-300 library); a unit or order mistake is a larger factor
            ext = nodes.max(axis=0) - nodes.min(axis=0)
            lim = 1.5 if float(ext.min()) >= 4.0 * h else 3.0
            if np.any(ratio > lim) or np.any(ratio < 1 / lim):
                raise InputError(
                    f"library grain moments {moments} disagree with the grain's sdf ({mom_grid}); "
                    "they must be per unit density (m^5), ascending, about the principal axes")
        sdf_body = (sdf_body - trilinear_level_shift(sdf_body, volume / h**3, 0.1 * h)).astype(np.float32)
        return cls(sdf_body, (h, h, h), lo, nodes, volume, moments)


def shape_from_dict(d):
    """Shape of its dict form (:meth:`_Shape.to_dict`; a shape is returned as it is).

    Raises
    ------
    InputError
        For an unknown ``kind`` or a missing field (the message names it).

    Examples
    --------
    >>> shape_from_dict({"kind": "cylinder", "radius": 1e-3, "length": 4e-3})
    CylinderShape(radius=0.001, length=0.004)
    >>> shape_from_dict({"kind": "sphere", "radius": 5e-4}) == {"kind": "sphere", "radius": 5e-4}
    True
    """
    if isinstance(d, _Shape):
        return d
    if not hasattr(d, "keys"):
        raise InputError(f"a shape must be a mapping with a 'kind' (sphere, cylinder, levelset), got {d!r}")
    kind = d.get("kind")
    if isinstance(kind, bytes):
        kind = kind.decode()
    try:
        if kind == "sphere":
            return SphereShape(d["radius"])
        if kind == "cylinder":
            return CylinderShape(d["radius"], d["length"])
        if kind == "levelset":
            s = LevelSetShape(d["sdf"], d["spacing"], d["origin"], d["nodes"], d["volume"], d["moments"])
            gid, lib = d.get("grain_id"), d.get("library")
            s.grain_id = None if gid is None else int(gid)
            s.library = None if lib is None else (lib.decode() if isinstance(lib, bytes) else str(lib))
            if d.get("bounding_radius") is not None:
                s._bounding_radius = float(d["bounding_radius"])
            return s
    except KeyError as exc:
        raise InputError(f"{kind} shape lacks the field {exc.args[0]!r}") from None
    raise InputError(f"unknown shape kind {kind!r} (sphere, cylinder, levelset)")


# --------------------------------------------------------------------------- packing
def pack_shapes(shapes):
    """Flatten shapes into the arrays read by the numba kernels.

    Returns
    -------
    lbdem.dem.records.ShapeTable
        Named tuple ``(stype int32[S], srad[S] (contact radius), sbound[S], ssize[S], svol[S],
        smom[S,3], scyl[S,2] (r, half length), node_off int64[S+1], nodes[M,3],
        sdf_off int64[S], sdf_dims int64[S,3] (nx, ny, nz), sdf_org[S,3] (x, y, z),
        sdf_h[S,3] (hx, hy, hz), sdf_data float32[K], sbox[S,3] (body-frame half
        extents of the surface), clu_off, clu_node, clu_c, clu_r, slip, nbox, sol, sup_off,
        sup_clu, sup_c, sup_r)``: clu_off int64[S+1]
        (cluster range per shape), clu_node int64[C+1] (node range per cluster, into
        ``nodes``), clu_c[C,3] (body-frame centres), clu_r[C] (bounding radii),
        slip[S] (Lipschitz bound of the shape's signed distance), nbox[S,2,3] (body-frame
        box [lo, hi] of the nodes), sol[S,2,3] (box of the solid: outside it phi >= 0),
        sup_off int64[S+1], sup_clu int64[G+1], sup_c[G,3], sup_r[G]: super-clusters of
        consecutive clusters, tested first.  The nodes of
        each shape are stored cluster by cluster (reordered; same set).
    """
    if len(shapes) == 0:
        raise ParameterError("shapes must hold at least one shape")
    S = len(shapes)
    stype = np.zeros(S, np.int32)
    srad = np.zeros(S)
    sbound = np.zeros(S)
    ssize = np.zeros(S)
    svol = np.zeros(S)
    smom = np.zeros((S, 3))
    scyl = np.zeros((S, 2))
    node_off = np.zeros(S + 1, np.int64)
    sdf_off = np.zeros(S, np.int64)
    sdf_dims = np.ones((S, 3), np.int64)
    sdf_org = np.zeros((S, 3))
    sdf_h = np.ones((S, 3))
    nodes, sdfs = [], []
    koff = 0
    for k, s in enumerate(shapes):
        if not isinstance(s, _Shape):
            raise ParameterError(f"shapes[{k}] is {type(s).__name__}, "
                                 "not a SphereShape, CylinderShape or LevelSetShape")
        stype[k] = s.kind
        srad[k] = s.contact_radius
        sbound[k] = s.bound
        ssize[k] = s.size
        svol[k] = s.volume
        smom[k] = s.moments
        node_off[k + 1] = node_off[k] + len(s.nodes)
        nodes.append(s.nodes)
        if s.kind == CYLINDER:
            scyl[k] = (s.radius, 0.5 * s.length)
        if s.kind == LEVELSET:
            nz, ny, nx = s.sdf.shape
            sdf_off[k] = koff
            sdf_dims[k] = (nx, ny, nz)
            sdf_org[k] = s.origin
            dzs, dys, dxs = s.spacing
            sdf_h[k] = (dxs, dys, dzs)
            sdfs.append(s.sdf.ravel())
            koff += s.sdf.size
    # body-frame bounding boxes (half extents about the centroid) for the pair pre-check
    sbox = np.zeros((S, 3))
    for k, s in enumerate(shapes):
        if s.kind == SPHERE:
            sbox[k] = s.radius
        elif s.kind == CYLINDER:
            sbox[k] = (s.radius, s.radius, 0.5 * s.length)
        else:
            sbox[k] = np.max(np.abs(s.nodes), axis=0)
    # node clusters: each shape's nodes reordered into compact groups of at most
    # CLUSTER_NODES nodes (contiguous in ``nodes``), each with a bounding sphere, so
    # that the narrow phase rejects a whole group with one distance bound
    clu_off = np.zeros(S + 1, np.int64)
    clu_node = [0]
    clu_c, clu_r = [], []
    for k in range(S):
        nk = nodes[k]
        if len(nk) == 0:
            clu_off[k + 1] = clu_off[k]
            continue
        order, groups = _cluster_nodes(nk, CLUSTER_NODES)
        nodes[k] = nk[order]
        base = node_off[k]
        for a, b in groups:
            pts = nodes[k][a:b]
            c = pts.mean(axis=0)
            clu_c.append(c)
            clu_r.append(float(np.sqrt(np.max(np.sum((pts - c) ** 2, axis=1)))))
            clu_node.append(base + b)
        clu_off[k + 1] = clu_off[k] + len(groups)
    clu_node = np.asarray(clu_node, np.int64)
    clu_c = np.ascontiguousarray(np.asarray(clu_c, float).reshape(-1, 3)) if clu_c else np.zeros((1, 3))
    clu_r = np.asarray(clu_r, float) if clu_r else np.zeros(1)
    # Lipschitz bound of each shape's distance function (analytic: 1; level set: the
    # largest gradient norm of the trilinear interpolant over the cells with a corner
    # >= 0, bounded per cell by the largest difference per spacing of its four edges
    # along each axis)
    slip = np.ones(S)
    for k, s in enumerate(shapes):
        if s.kind == LEVELSET:
            slip[k] = _trilinear_lipschitz(np.asarray(s.sdf, np.float32).astype(float), s.spacing)
    # body-frame boxes [lo, hi] (S, 2, 3): of the nodes, and of the solid (the region
    # where phi can be negative: for a level set every grid cell with a negative corner)
    nbox = np.zeros((S, 2, 3))
    sol = np.zeros((S, 2, 3))
    for k, s in enumerate(shapes):
        if s.kind == SPHERE:
            sol[k] = nbox[k] = [[-s.radius] * 3, [s.radius] * 3]
        elif s.kind == CYLINDER:
            e = np.array([s.radius, s.radius, 0.5 * s.length])
            sol[k] = [-e, e]
            nbox[k] = [nodes[k].min(axis=0), nodes[k].max(axis=0)] if len(nodes[k]) else [-e, e]
        else:
            nbox[k] = [nodes[k].min(axis=0), nodes[k].max(axis=0)] if len(nodes[k]) else [[1.0] * 3, [0.0] * 3]
            f = np.asarray(s.sdf, np.float32)
            idx = np.argwhere(f < 0)  # (z, y, x)
            if len(idx) == 0:
                sol[k] = [[1.0] * 3, [0.0] * 3]  # empty (lo > hi): never penetrated
                continue
            dims = np.array(f.shape)[::-1]
            lo_i = np.maximum(idx.min(axis=0)[::-1] - 1, 0)
            hi_i = np.minimum(idx.max(axis=0)[::-1] + 1, dims - 1)
            h = sdf_h[k]
            sol[k] = [sdf_org[k] + lo_i * h, sdf_org[k] + hi_i * h]
    # super-clusters: SUPER_CLUSTERS consecutive clusters (neighbours in the bisection tree)
    sup_off = np.zeros(S + 1, np.int64)
    sup_clu = [0]
    sup_c, sup_r = [], []
    for k in range(S):
        c0, c1 = int(clu_off[k]), int(clu_off[k + 1])
        for a in range(c0, c1, SUPER_CLUSTERS):
            b = min(a + SUPER_CLUSTERS, c1)
            pts = nodes[k][clu_node[a] - node_off[k]:clu_node[b] - node_off[k]]
            c = pts.mean(axis=0)
            sup_c.append(c)
            sup_r.append(float(np.sqrt(np.max(np.sum((pts - c) ** 2, axis=1)))))
            sup_clu.append(b)
        sup_off[k + 1] = len(sup_r)
    sup_clu = np.asarray(sup_clu, np.int64)
    sup_c = np.ascontiguousarray(np.asarray(sup_c, float).reshape(-1, 3)) if sup_c else np.zeros((1, 3))
    sup_r = np.asarray(sup_r, float) if sup_r else np.zeros(1)
    nodes = np.ascontiguousarray(np.vstack(nodes) if node_off[-1] else np.zeros((1, 3)))
    sdf_data = np.concatenate(sdfs).astype(np.float32) if sdfs else np.zeros(1, np.float32)
    return ShapeTable(stype=stype, srad=srad, sbound=sbound, ssize=ssize, svol=svol, smom=smom, scyl=scyl,
                      node_off=node_off, nodes=nodes, sdf_off=sdf_off, sdf_dims=sdf_dims, sdf_org=sdf_org,
                      sdf_h=sdf_h, sdf_data=sdf_data, sbox=sbox, clu_off=clu_off, clu_node=clu_node, clu_c=clu_c,
                      clu_r=clu_r, slip=slip, nbox=nbox, sol=sol, sup_off=sup_off, sup_clu=sup_clu, sup_c=sup_c,
                      sup_r=sup_r)


def _trilinear_lipschitz(f, spacing):
    """Upper bound of |grad| of the trilinear interpolant of grid values f [z, y, x]
    (spacing (dz, dy, dx)) over the cells where it can be >= 0 (a corner >= 0): the
    largest over those cells of the norm of the per-axis largest edge slopes (the
    interpolant's derivative along an axis is a convex combination of its four edge
    slopes).

    The contact search (:func:`lbdem.dem.contact.nodes_into`) skips a cluster of
    radius r whose centre c has ``phi(c) > L r``; a node p within r of c with
    ``phi(p) < 0`` would need the segment from c to its first zero of phi, on which
    ``phi >= 0``, to fall by more than L r: that part of the segment lies in cells
    with a corner >= 0 (the interpolant lies between its corner values) and in the
    grid (a box: the segment cannot leave and re-enter it), so the bound over those
    cells suffices; cells wholly inside the grain (the medial axis, where a distance
    has a kink) are left out.  A grid without such a cell returns 1.
    """
    if min(f.shape) < 2:
        return 1.0
    cmax = f
    for ax in range(3):  # largest of each cell's 8 corners
        cmax = np.maximum(np.delete(cmax, -1, axis=ax), np.delete(cmax, 0, axis=ax))
    ext = cmax >= 0
    if not ext.any():
        return 1.0
    tot = 0.0
    for ax in range(3):
        e = np.abs(np.diff(f, axis=ax)) / float(spacing[ax])
        # max over the 4 edges of each cell: along the two other axes, pairs of neighbours
        for other in range(3):
            if other != ax:
                sl0 = [slice(None)] * 3
                sl1 = [slice(None)] * 3
                sl0[other] = slice(0, -1)
                sl1[other] = slice(1, None)
                e = np.maximum(e[tuple(sl0)], e[tuple(sl1)])
        tot = tot + e * e
    return float(np.sqrt(np.max(tot[ext]))) * 1.0001 + 1e-9


#: largest number of surface nodes in one narrow-phase cluster
CLUSTER_NODES = 8
#: clusters per super-cluster (the first level of the narrow-phase rejection)
SUPER_CLUSTERS = 8


def _cluster_nodes(pts, m):
    """Recursive median bisection of points along their widest axis into groups of
    at most ``m``; returns (order, [(start, stop), ...]) into the reordered points."""
    order = []
    groups = []
    stack = [np.arange(len(pts))]
    while stack:
        idx = stack.pop()
        if len(idx) <= m:
            a = len(order)
            order.extend(idx.tolist())
            groups.append((a, len(order)))
            continue
        p = pts[idx]
        ax = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
        srt = idx[np.argsort(p[:, ax], kind="stable")]
        h = len(srt) // 2
        stack.append(srt[h:])
        stack.append(srt[:h])
    return np.asarray(order, np.int64), groups
