"""Grain-shape library: per-grain level sets, surface nodes and mass properties.

The DEM reads the library through :func:`read_library`; the layout of ``library.h5``
is the contract.

Public API
----------
build_library   segmentation (Dataset or ``seg.h5``) -> :class:`Library`
write_library   Library -> ``library.h5``, atomically
read_library    ``library.h5`` -> :class:`Library` (a list-like of :class:`Grain`)
Grain           one grain: mask, sdf, origin, spacing, nodes, volume, centroid, ...
Library         the grains plus voxel size, source and distributions

Frames
------
Lab frame: (x, y, z) in m, image voxel [i, j, k] (z, y, x) centred at
``image_origin + ((k + 0.5) dx, (j + 0.5) dy, (i + 0.5) dz)``.  Body frame: origin at
the grain's centroid, axes along the principal axes of inertia in ascending moment
order, right-handed.  ``orientation`` (w, x, y, z) rotates body to lab:
``p_lab = centroid + R(orientation) @ p_body``; ``axes`` = R (columns = principal
axes in lab coordinates).

``library.h5`` layout (HDF5)
----------------------------
=================================  ====================================================
``/`` attrs                        ``format`` = "lbdem-library-1", ``voxel_size``
                                   (dz, dy, dx) m, ``source`` (the seg.h5 or stack),
                                   ``n_grains``, ``nodes_per_grain``,
                                   ``exclude_border`` (0/1), ``pad`` (voxels),
                                   ``units`` = "m", ``sdf_method``, ``sdf_definition``,
                                   ``sdf_fit_tol`` (voxels), ``sdf_fits`` (how many
                                   grains got a fitted sphere / ellipsoid / the
                                   smoothed mask),
                                   ``d10``, ``d50``, ``d90`` (volume-weighted
                                   equivalent-diameter percentiles, m),
                                   ``sphericity_median``
``/grains/<id>/mask``              bool [z, y, x], the grain's voxels on a grid cropped
                                   to its bounding box plus at least ``pad`` voxels
                                   (grown where the DEM's rotated body grid needs it)
``/grains/<id>/sdf``               float32 [z, y, x], m, same grid: signed distance,
                                   negative inside, to a smooth sub-voxel surface
                                   (``sdf_method`` = "smooth", the default) or to the
                                   voxel faces ("voxel"); see :func:`signed_distance`
                                   and the ``sdf_definition`` attribute
``/grains/<id>/origin``            (3,) lab (x, y, z) of the grid's first voxel centre, m
``/grains/<id>/spacing``           (3,) (dz, dy, dx), m
``/grains/<id>/nodes``             (N, 3) surface points in the body frame, m: the
                                   marching-cubes zero level of ``sdf``, thinned to N
                                   evenly spread points (farthest-point sampling)
``/grains/<id>/volume``            m^3
``/grains/<id>/centroid``          (3,) lab (x, y, z), m
``/grains/<id>/moments``           (3,) principal moments of inertia per unit density,
                                   ascending, m^5
``/grains/<id>/orientation``       (4,) quaternion (w, x, y, z), body -> lab
``/grains/<id>/axes``              (3, 3) the same rotation as a matrix
``/grains/<id>`` attrs             ``id``, ``equivalent_diameter`` (m),
                                   ``surface_area`` (m^2), ``sphericity``,
                                   ``touches_border`` (0/1)
``/distributions/grain_id``        (N,) ids in the order of the arrays below
``/distributions/equivalent_diameter``  (N,) m
``/distributions/volume``          (N,) m^3
``/distributions/sphericity``      (N,)
``/distributions/elongation``      (N,) b / a of the ellipsoid of equal moments
                                   (a >= b >= c)
``/distributions/flatness``        (N,) c / b
``/distributions/size_d``          sorted diameters, m, and
``/distributions/size_cdf``        cumulative volume fraction passing (sieve curve)
=================================  ====================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit

from .errors import InputError, ParameterError
from .io import declare_missing, reader

FORMAT = "lbdem-library-1"
SDF_DEFINITIONS = {
    "voxel": ("signed distance to the voxel surface, m, negative inside: -(d_in - h/2) inside, "
              "d_out - h/2 outside, h = min spacing; zero level at the voxel faces"),
    "smooth": ("signed distance to a smooth sub-voxel surface, m, negative inside: a sphere or ellipsoid "
               "fitted to the mask where it is consistent with it (sdf_fit_tol), else the volume-preserving "
               "level of the Gaussian-smoothed mask (sigma 1 voxel), re-distanced at h/4; the volume enclosed "
               "by the zero level of the samples' cubic spline is the voxel count (a fit: its own volume within "
               "0.9 % of the count); a trilinear interpolant of it holds h^2/12 x the surface integral of "
               "lap(sdf) less (a sphere: h^2/(6R) of its radius)"),
}
#: the definition of libraries written without ``sdf_method`` (the voxel faces)
SDF_DEFINITION = SDF_DEFINITIONS["voxel"]


@dataclass
class Grain:
    """One library grain (see the module docstring for frames and units).

    Attributes
    ----------
    id : int
        Label of the grain in the segmentation.
    mask : (nz, ny, nx) bool
        Grain voxels on its cropped lab-aligned grid.
    sdf : (nz, ny, nx) float32
        Signed distance, m, negative inside, on the same grid.
    origin : (3,) float
        Lab (x, y, z) of the grid's first voxel centre, m.
    spacing : (3,) float
        (dz, dy, dx), m.
    nodes : (N, 3) float
        Surface points in the body frame, m.
    volume : float
        m^3.
    centroid : (3,) float
        Lab (x, y, z), m.
    moments : (3,) float
        Principal moments of inertia per unit density, ascending, m^5.
    orientation : (4,) float
        Quaternion (w, x, y, z), body -> lab.
    equivalent_diameter, surface_area, sphericity : float
        m, m^2, dimensionless.
    touches_border : bool
        The grain is cut by the image border.

    Notes
    -----
    ``grain["sdf"]`` works like ``grain.sdf`` (records read like HDF5 groups).
    """

    id: int
    mask: np.ndarray
    sdf: np.ndarray
    origin: np.ndarray
    spacing: np.ndarray
    nodes: np.ndarray
    volume: float
    centroid: np.ndarray
    moments: np.ndarray
    orientation: np.ndarray
    equivalent_diameter: float = float("nan")
    surface_area: float = float("nan")
    sphericity: float = float("nan")
    touches_border: bool = False

    def __getitem__(self, key):
        try:
            return getattr(self, key)
        except AttributeError:
            raise KeyError(key) from None

    def keys(self):
        return [f for f in self.__dataclass_fields__]

    @property
    def axes(self):
        """(3, 3) body -> lab rotation matrix (columns = principal axes)."""
        from .rotations import quat_to_matrix

        return quat_to_matrix(self.orientation)

    def to_lab(self, points_body):
        """Body-frame points (..., 3) -> lab (x, y, z), m."""
        return np.asarray(points_body) @ self.axes.T + self.centroid

    def to_body(self, points_lab):
        """Lab points (..., 3) -> body frame, m."""
        return (np.asarray(points_lab) - self.centroid) @ self.axes

    def sdf_at(self, points_lab):
        """Trilinear interpolation of ``sdf`` at lab points (..., 3), m (outside the grid:
        the nearest grid value plus the distance to the grid)."""
        from scipy.ndimage import map_coordinates

        p = np.asarray(points_lab, float).reshape(-1, 3)
        c = [(p[:, 2 - a] - self.origin[2 - a]) / self.spacing[a] for a in range(3)]  # z, y, x
        v = map_coordinates(self.sdf.astype(np.float64), np.stack(c), order=1, mode="nearest")
        out = np.zeros(len(p))
        for a in range(3):
            e = np.maximum(0, np.maximum(-c[a], c[a] - (self.sdf.shape[a] - 1))) * self.spacing[a]
            out += e * e
        out = np.sqrt(out)
        return np.where(out > 0, np.maximum(v, 0) + out, v).reshape(np.shape(points_lab)[:-1])


@dataclass
class Library:
    """A grain library: list-like over :class:`Grain`, plus metadata.

    Attributes
    ----------
    grains : list of Grain
    voxel_size : (dz, dy, dx), m
    source : str
    distributions : dict of arrays (see the module docstring)
    attrs : dict
        Everything else stored at the top of the file.
    """

    grains: list
    voxel_size: tuple
    source: str = ""
    distributions: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)

    def __len__(self):
        return len(self.grains)

    def __iter__(self):
        return iter(self.grains)

    def __getitem__(self, i):
        return self.grains[i]

    def by_id(self, gid):
        """The grain with segmentation label ``gid``."""
        for g in self.grains:
            if g.id == gid:
                return g
        raise KeyError(gid)


# --------------------------------------------------------------------------- kernels
@njit(cache=True)
def _farthest_points(pts, n, start):
    """Indices of ``n`` points of ``pts`` (M, 3) chosen by farthest-point sampling."""
    m = pts.shape[0]
    out = np.empty(n, np.int64)
    d = np.full(m, np.inf)
    cur = start
    for k in range(n):
        out[k] = cur
        best = -1.0
        nxt = 0
        px, py, pz = pts[cur, 0], pts[cur, 1], pts[cur, 2]
        for i in range(m):
            dx = pts[i, 0] - px
            dy = pts[i, 1] - py
            dz = pts[i, 2] - pz
            dd = dx * dx + dy * dy + dz * dz
            if dd < d[i]:
                d[i] = dd
            if d[i] > best:
                best = d[i]
                nxt = i
        cur = nxt
    return out


SDF_METHODS = ("smooth", "voxel")
#: default ``fit_tol`` of :func:`signed_distance`: the rms depth, in voxels, by which the
#: voxel centres of the mask's surface band may lie on the wrong side of a fitted sphere or
#: ellipsoid for that shape to be taken as the grain's surface (exact masks: < 0.01; the
#: segmented glass spheres of ``sphere-bed-A``: 0.06-0.10; sand grains against their best
#: ellipsoid: 0.14-0.40; benchmarks/results/levelset.md)
FIT_TOL = 0.12
#: a fitted sphere or ellipsoid keeps its own volume where that lies within this
#: fraction of the mask's voxel count, else the nearest end of that range (the issue's
#: 1 % less 0.1 % for the sampling of the volume, ``VOLUME_SUB``)
VOLUME_TOL = 0.009
#: voxels of the DEM's body grid (:meth:`lbdem.dem.bodies.LevelSetShape.from_library_grain`)
#: beyond the surface nodes' box; :func:`build_library` makes each lab grid cover that
#: body grid, rotated, so that the resampling stays inside the library's sdf (defined here,
#: below the DEM, which imports it: the library does not import the DEM)
BODY_GRID_PAD = 3
#: samples per voxel and axis of the level set's volume (:func:`level_set_volume`, the
#: volume shift; 6^3: within 0.02 % of 10^3 for spheres of radius 4-16 voxels)
VOLUME_SUB = 6


def signed_distance(mask, spacing, method="smooth", *, sigma=1.0, upsample=4, fit_tol=FIT_TOL,
                    return_kind=False):
    """Signed distance (float32, m, negative inside) of a boolean mask.

    Parameters
    ----------
    mask : bool array [z, y, x]
        The grain's voxels (True = solid here), with at least one voxel of background
        around it.
    spacing : (dz, dy, dx), m
    method : {"smooth", "voxel"}
        ``smooth`` (default): distance to a smooth sub-voxel surface.  The mask is
        smoothed (Gaussian, ``sigma`` x the smallest spacing), resampled by a cubic
        spline on a grid ``upsample`` times finer whose nodes include the voxel
        centres, and cut at the level that keeps the voxel count (the number of fine
        nodes inside is ``upsample**3`` x the mask's voxel count).  Every fine node
        next to the cut gets its foot point on the surface (one Newton step along the
        smoothed field's gradient); every voxel centre within 4.5 voxels of the surface
        takes the distance to its nearest foot point (k-d tree), farther ones to the
        nearest of every eighth foot point (h/2 apart), refined within 3 voxels of the
        surface by three closest-point steps on the spline (project onto the tangent
        plane, Newton back onto the level).  Only the mask's box plus ``3 sigma + 2``
        voxels is refined, so padding costs little.  So
        ``|grad| ~ 1`` outside the grain (trilinear cell bound 1.15-1.25 against 1.73
        for the voxel faces), the surface has no facets, and the volume of ``sdf < 0``
        is the voxel count's (fine nodes; a final constant shift of at most 0.1 voxel
        makes the level set's volume, :func:`level_set_volume`, keep it too).  Before
        that, a sphere and an ellipsoid are fitted to the mask (see ``fit_tol``); where
        one is consistent with it, the distance is the exact distance to that shape,
        shifted only where the shape's own volume lies more than ``VOLUME_TOL`` (0.9 %)
        from the voxel count, onto the nearest end of that range.
        The volume is that of the zero level of the samples' interpolating cubic
        spline (unbiased on curved surfaces); a trilinear interpolant of ``sdf`` (the
        DEM's contact search, ``Grain.sdf_at``, ``lbdem.voxelise``) encloses less, by
        ``h^2 / 12`` x the surface integral of ``lap(sdf)`` (a sphere: ``h^2 / (6 R)``
        of its radius, 3.1 % of its volume at R = 4 voxels, 0.6 % at 16): that is the
        interpolation's bias, not the level set's (:func:`trilinear_volume`).
        ``voxel``: distance to the voxel faces,
        ``-(d_in - h/2)`` inside, ``d_out - h/2`` outside (d_in / d_out Euclidean
        distances to the nearest voxel of the other phase, h = min spacing); its
        trilinear interpolant has ``|grad| = sqrt(3)`` at convex voxel corners.
    sigma : float
        Smoothing length in units of the smallest spacing (``smooth`` only).
    upsample : int
        Refinement of the re-distancing grid (``smooth`` only).
    fit_tol : float
        ``smooth`` only: a sphere, then an ellipsoid, is fitted to the voxel centres
        within 2 voxels of the mask's surface (each must lie on its own side: a
        smooth hinge loss on the radial distance, sharpened to 0.01 voxel,
        Levenberg-Marquardt; the centre of the consistent set of shapes).  The rms
        depth by which those centres lie on the wrong side of the fitted shape, in
        voxels, decides: the sphere is taken if it is <= ``fit_tol`` and at most
        ``fit_tol / 4`` above the ellipsoid's, else the ellipsoid if its own is <=
        ``fit_tol``, else the smoothed mask.  0 switches the fit off.
    return_kind : bool
        Also return which surface was used: "sphere", "ellipsoid", "smooth" or "voxel".

    Notes
    -----
    A binary mask holds the surface only to within a voxel locally: on a voxelised
    sphere of radius 4-16 voxels the smoothed mask (``fit_tol=0``) is unbiased (mean
    error about 0.02 voxel) with an rms error of 0.08 voxel and a largest error of
    0.23-0.35 voxel at the poles, where the voxel faces lie half a voxel off the sphere.
    The mask holds it much better globally: the fitted sphere's distance is within
    0.02 voxel of the true one (0.020 / 0.013 / 0.007 / 0.005 / 0.004 / 0.005 at R = 4 /
    6 / 8.3 / 10 / 12.7 / 16 voxels, volume shift included), and on the segmented
    spheres of a noisy synthetic scan it is 3x closer to the true spheres than the
    smoothed mask (benchmarks/results/levelset.md).  Cost: about 0.1-1 s per grain
    (the fits: 10-50 ms).

    Examples
    --------
    >>> m = np.zeros((5, 5, 5), bool); m[1:4, 1:4, 1:4] = True
    >>> float(signed_distance(m, (1.0, 1.0, 1.0), method="voxel")[2, 2, 2])
    -1.5
    """
    from .segment import _edt

    if method not in SDF_METHODS:
        raise ParameterError(f"sdf_method={method!r}: use one of {', '.join(SDF_METHODS)}")
    mask = np.asarray(mask, bool)
    sp = tuple(float(s) for s in spacing)
    h = min(sp)
    nin = int(np.count_nonzero(mask))
    if fit_tol < 0:
        raise ParameterError(f"fit_tol={fit_tol}: give a tolerance >= 0 voxels (0: no shape fit)")
    if method == "smooth" and 0 < nin < mask.size and min(mask.shape) >= 2:
        out, kind = None, "smooth"
        if fit_tol > 0:
            out, kind = _quadric_signed_distance(mask, np.asarray(sp), float(fit_tol))
        if out is None:
            out = _smooth_signed_distance(mask, np.asarray(sp), float(sigma), int(upsample))
        return (out, kind) if return_kind else out
    d_in = _edt(mask, sampling=sp)
    d_out = _edt(~mask, sampling=sp)
    out = np.where(mask, -(d_in - 0.5 * h), d_out - 0.5 * h).astype(np.float32)
    return (out, "voxel") if return_kind else out


# --------------------------------------------------------------------------- shape fit
#: the hinge's softness, voxels, from coarse to sharp (each stage starts from the last)
_FIT_TAUS = (0.3, 0.1, 0.03, 0.01)
#: grains with fewer voxels are not fitted (too few constraints)
_FIT_MIN_VOXELS = 20


def _quadric_signed_distance(mask, sp, tol):
    """Sphere or ellipsoid fitted to ``mask`` (see :func:`signed_distance`, ``fit_tol``):
    (sdf float32 m, kind), or (None, "smooth") where neither is consistent with the mask."""
    from scipy import ndimage as ndi

    if np.count_nonzero(mask) < _FIT_MIN_VOXELS:
        return None, "smooth"
    h = float(sp.min())
    band = ndi.binary_dilation(mask, iterations=2) & ~ndi.binary_erosion(mask, iterations=2, border_value=0)
    idx = np.nonzero(band)
    s = np.where(mask[idx], -1.0, 1.0)  # wanted side: -1 inside, +1 outside
    scale = sp / h  # voxel units of the smallest spacing
    P = np.stack(idx, axis=1) * scale
    X = np.argwhere(mask) * scale
    c0 = X.mean(axis=0)
    cov = np.cov((X - c0).T, bias=True) + np.diag(scale**2) / 12.0
    P = P - c0
    fits = {}
    for kind in ("sphere", "ellipsoid"):
        try:
            fits[kind] = _fit_quadric(P, s, cov, kind == "sphere")
        except np.linalg.LinAlgError:  # pragma: no cover - degenerate mask
            fits[kind] = None
    rms = {k: (np.inf if f is None else f[3]) for k, f in fits.items()}
    if rms["sphere"] <= tol and rms["sphere"] <= rms["ellipsoid"] + 0.25 * tol:
        kind = "sphere"
    elif rms["ellipsoid"] <= tol:
        kind = "ellipsoid"
    else:
        return None, "smooth"
    c, V, a, _ = fits[kind]
    if not (np.all(np.isfinite(a)) and np.all(a > 0.5) and np.all(a < 2 * max(mask.shape) * scale.max())):
        return None, "smooth"
    grid = np.stack(np.meshgrid(*[np.arange(m) * scale[k] for k, m in enumerate(mask.shape)], indexing="ij"),
                    axis=-1).reshape(-1, 3)
    p = (grid - (c + c0)) @ V
    if kind == "sphere":
        d = np.sqrt((p * p).sum(axis=1)) - a[0]
    else:
        d = _ellipsoid_distance(np.ascontiguousarray(p), np.ascontiguousarray(a))
    sdf = (d * h).reshape(mask.shape)
    lo, hi = X.min(axis=0) / scale, X.max(axis=0) / scale  # the mask's box (+ 3 voxels) holds the solid
    core = tuple(slice(max(int(lo[k]) - 3, 0), int(hi[k]) + 4) for k in range(3))
    # the fitted shape's own volume (voxels), kept within VOLUME_TOL of the voxel count
    v_fit = 4.0 / 3.0 * np.pi * float(np.prod(a)) / float(np.prod(scale))
    return _volume_shift(sdf, mask, core, sp, target=v_fit, tol=VOLUME_TOL).astype(np.float32), kind


def _fit_quadric(P, s, cov, sphere):
    """(centre (3,), axes V (3, 3) columns, semi-axes (3,), rms violation) of the sphere or
    ellipsoid ``(x - c)^T M (x - c) = 1`` that puts the points ``P`` (N, 3) on their sides
    ``s`` (-1 inside, +1 outside): minimises ``tau sum softplus(-s g / tau)`` of the radial
    distance ``g = |x - c| (1 - q^-1/2)`` (exact for a sphere) by Levenberg-Marquardt
    (Gauss-Newton Hessian), for each ``tau`` of ``_FIT_TAUS``.  Start: the ellipsoid of
    equal second moments (``cov`` = the mask's covariance)."""
    M0 = np.linalg.inv(5.0 * cov)
    if sphere:
        x = np.array([0.0, 0.0, 0.0, 0.5 * np.log(3.0 / np.trace(M0))])
    else:
        L0 = np.linalg.cholesky(M0)
        L0[np.diag_indices(3)] = np.log(np.diag(L0))
        x = np.concatenate([np.zeros(3), L0[np.tril_indices(3)]])
    for tau in _FIT_TAUS:
        x, g = _fit_lm(x, P, s, tau, sphere)
    if sphere:
        V, a = np.eye(3), np.full(3, np.exp(x[3]))
    else:
        L = _fit_L(x)
        w, V = np.linalg.eigh(L @ L.T)
        a = 1.0 / np.sqrt(np.maximum(w, 1e-300))
    v = np.maximum(-s * g, 0.0)
    return x[:3], V, a, float(np.sqrt(np.mean(v * v)))


def _fit_L(x):
    """Lower-triangular factor of M from the parameters (log of the diagonal)."""
    L = np.zeros((3, 3))
    L[np.tril_indices(3)] = x[3:]
    L[np.diag_indices(3)] = np.exp(np.diag(L))
    return L


def _fit_g_jac(x, P, sphere):
    """Radial signed distance g of the points to the shape ``x`` and its Jacobian."""
    d = P - x[:3]
    r = np.maximum(np.sqrt((d * d).sum(axis=1)), 1e-30)
    if sphere:
        R = np.exp(x[3])
        return r - R, np.concatenate([-d / r[:, None], np.full((len(P), 1), -R)], axis=1)
    L = _fit_L(x)
    Md = d @ (L @ L.T)
    q = np.maximum((d * Md).sum(axis=1), 1e-30)
    qi = q**-0.5
    g = r * (1.0 - qi)
    dgdd = d / r[:, None] * (1.0 - qi)[:, None] + (r * qi**3)[:, None] * Md
    dL = (r * qi**3)[:, None, None] * d[:, :, None] * (d @ L)[:, None, :]  # dg / dL_ab
    dL[:, [0, 1, 2], [0, 1, 2]] *= np.diag(L)  # log-diagonal parameters
    t = np.tril_indices(3)
    return g, np.concatenate([-dgdd, dL[:, t[0], t[1]]], axis=1)


def _fit_lm(x, P, s, tau, sphere, iters=40):
    """Levenberg-Marquardt on ``tau sum softplus(-s g / tau)`` from ``x``: (x, g)."""
    def loss(g):
        return tau * np.logaddexp(0.0, -s * g / tau).sum()

    g, J = _fit_g_jac(x, P, sphere)
    f = loss(g)
    lam = 1e-3
    for _ in range(iters):
        sg = 0.5 * (1.0 + np.tanh(-0.5 * s * g / tau))  # sigmoid(-s g / tau)
        grad = J.T @ (-s * sg)
        H = (J * (sg * (1.0 - sg) / tau + 1e-12)[:, None]).T @ J
        while True:
            step = np.linalg.solve(H + lam * np.diag(np.diag(H)) + 1e-12 * np.eye(x.size), -grad)
            gn, Jn = _fit_g_jac(x + step, P, sphere)
            fn = loss(gn)
            if fn <= f:
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 4.0
            if lam > 1e8:
                return x, g
        done = f - fn <= 1e-12 * max(f, 1e-30) and np.abs(step).max() < 1e-7
        x, g, J, f = x + step, gn, Jn, fn
        if done:
            break
    return x, g


@njit(cache=True)
def _ellipsoid_distance(p, a):
    """Signed distance of points ``p`` (N, 3), in the principal frame, to the ellipsoid
    of semi-axes ``a`` (3,): the root t of sum (a_k p_k / (t + a_k^2))^2 = 1 (bisection;
    t > 0 outside), foot point y_k = a_k^2 p_k / (t + a_k^2)."""
    n = p.shape[0]
    out = np.empty(n)
    a2 = a * a
    q = np.empty(3)
    for i in range(n):
        for k in range(3):
            q[k] = max(abs(p[i, k]), 1e-12 * a[k])  # a point on a principal plane: the limit
        lo = -1e300
        hi = -1e300
        for k in range(3):
            lo = max(lo, a[k] * q[k] - a2[k])  # F(lo) >= 0
            hi = max(hi, 1.7320508075688772 * a[k] * q[k] - a2[k])  # F(hi) <= 0
        hi = max(hi, lo)
        for _ in range(200):
            t = 0.5 * (lo + hi)
            if t <= lo or t >= hi:
                break
            F = -1.0
            for k in range(3):
                r = a[k] * q[k] / (t + a2[k])
                F += r * r
            if F > 0.0:
                lo = t
            else:
                hi = t
        t = 0.5 * (lo + hi)
        d2 = 0.0
        for k in range(3):
            y = a2[k] * q[k] / (t + a2[k])
            d2 += (q[k] - y) ** 2
        out[i] = np.sqrt(d2) if t > 0.0 else -np.sqrt(d2)
    return out


def _trilinear_samples(s, sub, cap):
    """Midpoint samples of the trilinear interpolant of ``s`` (voxel centres on the
    nodes; beyond the outer centres the nearest value), ``sub``^3 per voxel region
    [i - 1/2, i + 1/2]^3, only where the region may hold a value within ``cap`` of 0:
    (voxels whose region lies wholly below ``-cap``, samples of the others (float64)).
    Along axis a the interpolant changes by at most the largest node difference D_a
    per voxel, so a region lies within ``sum_a D_a / 2`` of its centre's value (the
    test that skips the rest)."""
    s = np.ascontiguousarray(s, np.float64)
    reach = 0.5 * sum(float(np.abs(np.diff(s, axis=a)).max()) for a in range(3) if s.shape[a] > 1)
    n_full = int(np.count_nonzero(s < -(reach + cap)))
    idx = np.argwhere(np.abs(s) <= reach + cap).astype(np.int64)
    return n_full, _region_samples(s, idx, int(sub))


@njit(cache=True)
def _region_samples(s, idx, sub):
    """Trilinear values of ``s`` at the ``sub``^3 midpoints of each voxel region ``idx``
    (coordinates clamped to the grid: ``ndimage.map_coordinates(order=1, mode="nearest")``)."""
    n = s.shape
    m = idx.shape[0]
    ns = sub * sub * sub
    out = np.empty(m * ns)
    lo = np.empty((3, sub), np.int64)
    fr = np.empty((3, sub))
    for i in range(m):
        for a in range(3):
            for j in range(sub):
                x = min(max(idx[i, a] + (j + 0.5) / sub - 0.5, 0.0), n[a] - 1.0)
                k0 = min(int(x), n[a] - 2) if n[a] > 1 else 0
                lo[a, j] = k0
                fr[a, j] = x - k0
        k = i * ns
        for jz in range(sub):
            z0 = lo[0, jz]
            z1 = min(z0 + 1, n[0] - 1)
            wz = fr[0, jz]
            for jy in range(sub):
                y0 = lo[1, jy]
                y1 = min(y0 + 1, n[1] - 1)
                wy = fr[1, jy]
                for jx in range(sub):
                    x0 = lo[2, jx]
                    x1 = min(x0 + 1, n[2] - 1)
                    wx = fr[2, jx]
                    c00 = s[z0, y0, x0] * (1 - wx) + s[z0, y0, x1] * wx
                    c01 = s[z0, y1, x0] * (1 - wx) + s[z0, y1, x1] * wx
                    c10 = s[z1, y0, x0] * (1 - wx) + s[z1, y0, x1] * wx
                    c11 = s[z1, y1, x0] * (1 - wx) + s[z1, y1, x1] * wx
                    out[k] = (c00 * (1 - wy) + c01 * wy) * (1 - wz) + (c10 * (1 - wy) + c11 * wy) * wz
                    k += 1
    return out


def trilinear_volume(sdf, sub=VOLUME_SUB):
    """Volume, in voxels, of the region ``sdf < 0`` of the trilinear interpolant of
    ``sdf`` on the voxel centres (what the DEM's contact search, ``Grain.sdf_at`` and
    ``lbdem.voxelise`` interpolate; ``sub``^3 midpoint samples per voxel where the
    surface may pass, see :func:`_trilinear_samples`; outside the grid the nearest
    value).  On a curved surface it is biased low: the interpolant of a distance
    exceeds it between the nodes by ``h^2 / 2 sum_a t_a (1 - t_a) phi_aa``, on average
    ``h^2 / 12 lap(phi)``, so the solid loses ``h^2 / 12`` times the surface integral
    of the mean-curvature sum (a sphere: ``h^2 / (6 R)`` of its radius, 3.1 % of its
    volume at R = 4 voxels); :func:`level_set_volume` is the unbiased estimate."""
    sub = int(sub)
    n_full, v = _trilinear_samples(sdf, sub, 0.0)
    return (n_full * sub**3 + int(np.count_nonzero(v < 0))) / sub**3


def level_set_volume(sdf, sub=VOLUME_SUB):
    """Volume, in voxels, enclosed by the zero level of ``sdf`` read as samples of a
    smooth function: the region ``< 0`` of its interpolating cubic B-spline (``ndimage``
    order 3, mode "mirror"), ``sub``^3 midpoint samples per voxel where the surface may
    pass (:func:`_cubic_samples`).  The interpolation error is O(h^4): for the exact
    distance to a sphere of radius 4-16 voxels this is 4/3 pi R^3 within 0.1 %
    (``benchmarks/results/levelset.md``), where :func:`trilinear_volume` is 3.1-0.2 %
    low.  The volume that :func:`signed_distance` keeps."""
    sub = int(sub)
    n_full, v = _cubic_samples(sdf, sub, 0.0)
    return (n_full * sub**3 + int(np.count_nonzero(v < 0))) / sub**3


@njit(cache=True)
def _mirror(k, n):
    """Index ``k`` reflected into [0, n) about the end samples (``ndimage`` mode "mirror")."""
    if n == 1:
        return 0
    p = 2 * (n - 1)
    k = abs(k) % p
    return p - k if k >= n else k


def _cubic_weights(sub):
    """(sub, 5) cubic B-spline weights of the coefficients i - 2 .. i + 2 at the ``sub``
    midpoints ``i + (j + 1/2) / sub - 1/2`` of voxel region i (the same for every i)."""
    W = np.zeros((sub, 5))
    for j in range(sub):
        u = (j + 0.5) / sub - 0.5
        b, f = (-1, u + 1.0) if u < 0 else (0, u)  # cell [i + b, i + b + 1], fraction f
        w = ((1 - f) ** 3 / 6, 2 / 3 - f * f + f**3 / 2, 2 / 3 - (1 - f) ** 2 + (1 - f) ** 3 / 2, f**3 / 6)
        W[j, b + 1:b + 5] = w  # coefficients i + b - 1 .. i + b + 2
    return W


@njit(cache=True)
def _cubic_region_samples(c, idx, W):
    """Values of the cubic B-spline with coefficients ``c`` [z, y, x] (mirror extension)
    at the ``sub``^3 midpoints of each voxel region ``idx`` (M, 3), separably: 5^3
    coefficients per region, contracted along x, y, z with the weights ``W`` (sub, 5)."""
    n = c.shape
    m = idx.shape[0]
    sub = W.shape[0]
    ns = sub * sub * sub
    out = np.empty(m * ns)
    C = np.empty((5, 5, 5))
    T1 = np.empty((5, 5, sub))
    T2 = np.empty((5, sub, sub))
    for i in range(m):
        for a in range(5):
            za = _mirror(idx[i, 0] + a - 2, n[0])
            for b in range(5):
                yb = _mirror(idx[i, 1] + b - 2, n[1])
                for e in range(5):
                    C[a, b, e] = c[za, yb, _mirror(idx[i, 2] + e - 2, n[2])]
        for a in range(5):
            for b in range(5):
                for jx in range(sub):
                    acc = 0.0
                    for t in range(5):
                        acc += C[a, b, t] * W[jx, t]
                    T1[a, b, jx] = acc
        for a in range(5):
            for jy in range(sub):
                for jx in range(sub):
                    acc = 0.0
                    for t in range(5):
                        acc += T1[a, t, jx] * W[jy, t]
                    T2[a, jy, jx] = acc
        k = i * ns
        for jz in range(sub):
            for jy in range(sub):
                for jx in range(sub):
                    acc = 0.0
                    for t in range(5):
                        acc += T2[t, jy, jx] * W[jz, t]
                    out[k] = acc
                    k += 1
    return out


def _cubic_samples(s, sub, cap, inner=None):
    """As :func:`_trilinear_samples`, for the interpolating cubic B-spline of ``s``
    (coefficients over all of ``s``; samples only in the voxels of the ``inner`` box,
    default all): (voxels whose region lies wholly below ``-cap``, samples of the
    others).  The spline of samples of a distance stays within a few percent of the
    node range of the neighbourhood, so a region is skipped only where its centre lies
    ``1.25 x`` the trilinear reach beyond ``cap`` (the test pins the skip against full
    sampling)."""
    from scipy import ndimage as ndi

    s = np.ascontiguousarray(s, np.float64)
    reach = 1.25 * 0.5 * sum(float(np.abs(np.diff(s, axis=a)).max()) for a in range(3) if s.shape[a] > 1)
    inner = inner or tuple(slice(0, n) for n in s.shape)
    si = s[inner]
    n_full = int(np.count_nonzero(si < -(reach + cap)))
    idx = np.argwhere(np.abs(si) <= reach + cap).astype(np.int64) + np.array([c.start for c in inner], np.int64)
    c = ndi.spline_filter(s, order=3, mode="mirror")
    return n_full, _cubic_region_samples(c, idx, _cubic_weights(int(sub)))


def _volume_shift(sdf, mask, core, sp, target=None, tol=0.0):
    """``sdf`` minus the constant (clipped to 0.1 voxel) that gives the region ``< 0``
    of its interpolating cubic spline (:func:`level_set_volume`, ``VOLUME_SUB``^3
    samples per voxel of the ``core`` box, which holds the surface; the spline over the
    box grown by 3 voxels) the volume ``target`` (voxels; default: the mask's voxel
    count), itself clipped to within ``tol`` (relative) of the voxel count.  The
    spline's volume is unbiased on curved surfaces (the trilinear interpolant's is not:
    it cuts convex surfaces inwards by h^2 / 12 lap(phi) on average, and a shift that
    made the trilinear solid keep the volume moved a sphere's level set by h^2 / (6 R):
    0.042 voxel at R = 4), so the shift corrects only the level itself.  A fitted
    shape's own volume is a better estimate of a small grain's than its voxel count (a
    voxelised sphere of radius 4 voxels: the count is 1.1 % above 4/3 pi R^3 here), so
    a fit keeps its own volume as far as ``VOLUME_TOL`` of the count allows."""
    cap = 0.1 * float(sp.min())
    box = tuple(slice(max(c.start - 3, 0), min(c.stop + 3, n)) for c, n in zip(core, sdf.shape))
    inner = tuple(slice(c.start - b.start, c.stop - b.start) for c, b in zip(core, box))
    n_full, v = _cubic_samples(sdf[box], VOLUME_SUB, cap, inner)
    nvox = float(np.count_nonzero(mask))
    want = nvox if target is None or not np.isfinite(target) else float(target)
    want = min(max(want, nvox * (1.0 - tol)), nvox * (1.0 + tol))
    return sdf - _level_for(n_full, v, want, VOLUME_SUB, cap)


def _level_for(n_full, v, want, sub, cap):
    """The level (clipped to +-``cap``) below which ``want`` voxels' worth of samples lie:
    ``n_full`` whole voxels plus the samples ``v`` (``sub``^3 per voxel): of the levels
    that put k samples below (above the k-th smallest, up to the (k+1)-th), the one
    nearest 0 (a level set that holds the volume already is left as it is: a flat face
    on the grid keeps its nodes at 0 instead of the level jumping to the next sample)."""
    k = int(round(want * sub**3)) - n_full * sub**3
    if k <= 0:
        return -cap
    if k >= v.size:
        return cap
    p = np.partition(v, (k - 1, k))
    level = min(max(0.0, float(np.nextafter(p[k - 1], np.inf))), float(p[k]))
    return float(np.clip(level, -cap, cap))


def trilinear_level_shift(sdf, volume, cap, sub=VOLUME_SUB):
    """The constant ``c`` (units of ``sdf``, clipped to +-``cap``) for which the
    trilinear interpolant of ``sdf - c`` encloses ``volume`` voxels of its grid
    (:func:`trilinear_volume`, ``sub``^3 samples per voxel).  For a consumer that reads
    a level set trilinearly (the DEM's body grid: ``benchmarks/results/levelset.md``
    proposes it for :meth:`lbdem.dem.bodies.LevelSetShape.from_library_grain`), whose
    interpolation cuts a convex surface inwards by ``h^2 / 12 lap(phi)`` on average:
    shifted by this, it holds the grain's volume (the exact distance to a sphere:
    ``c = h^2 / (6 R)``)."""
    n_full, v = _trilinear_samples(sdf, int(sub), float(cap))
    return _level_for(n_full, v, float(volume), int(sub), float(cap))


def _smooth_signed_distance(mask, sp, sigma, up, refine=3.0):
    """The ``smooth`` method of :func:`signed_distance` (see there)."""
    from scipy import ndimage as ndi
    from scipy.spatial import cKDTree

    if up < 1:
        raise ParameterError(f"upsample={up}: give a refinement of at least 1")
    if sigma <= 0:
        raise ParameterError(f"sigma={sigma}: give a smoothing length > 0 voxels")
    n = np.array(mask.shape)
    g = ndi.gaussian_filter(mask.astype(np.float32), sigma * sp.min() / sp, mode="constant", cval=0.0)
    # the level lies within the mask's box plus a few sigma: refine only that core box
    # (the rest of a padded grid only needs its distance to the foot points below)
    nzi = [np.nonzero(mask.any(axis=tuple(b for b in range(3) if b != a)))[0] for a in range(3)]
    m = [int(np.ceil(3 * sigma * sp.min() / sp[a])) + 2 for a in range(3)]
    c0 = np.array([max(int(nzi[a][0]) - m[a], 0) for a in range(3)])
    c1 = np.array([min(int(nzi[a][-1]) + 1 + m[a], int(n[a])) for a in range(3)])
    core = tuple(slice(int(a), int(b)) for a, b in zip(c0, c1))
    gc = g[core]
    nc = np.array(gc.shape)
    # cubic spline of g on the node-aligned fine grid (fine node up*i = voxel centre i)
    # (zoom without grid_mode maps first and last centres onto each other: node i -> i/up)
    fshape = tuple(int(v) for v in up * (nc - 1) + 1)
    f = _upsample_cubic(gc, up)
    if f.shape != fshape:  # pragma: no cover - rounding of the zoomed shape
        raise RuntimeError(f"zoomed grid {f.shape} is not {fshape}")
    # the level that keeps the volume: as many fine nodes inside as up^3 x the voxels
    flat = f.ravel()
    target = min(int(np.count_nonzero(mask)) * up**3, flat.size - 1)
    t = float(np.partition(flat, flat.size - target)[flat.size - target])
    inside_f = f >= t
    st = ndi.generate_binary_structure(3, 1)
    band = (inside_f & ~ndi.binary_erosion(inside_f, st, border_value=0)) | (
        ~inside_f & ndi.binary_dilation(inside_f, st))
    bi = np.nonzero(band)
    hf = sp / up
    # gradient of f at the band nodes (central differences, one-sided at the edges)
    grad = np.empty((3, bi[0].size))
    for a in range(3):
        lo = list(bi)
        hi = list(bi)
        lo[a] = np.maximum(bi[a] - 1, 0)
        hi[a] = np.minimum(bi[a] + 1, fshape[a] - 1)
        grad[a] = (f[tuple(hi)] - f[tuple(lo)]) / (np.maximum(hi[a] - lo[a], 1) * hf[a])
    gn = np.maximum(np.sqrt((grad**2).sum(axis=0)), 1e-30)
    s = (f[bi] - t) / gn  # > 0 inside: distance to the level along the gradient
    # foot points [z, y, x], m from voxel centre [0, 0, 0] of the whole grid
    foot = (np.stack(bi).astype(np.float64) * hf[:, None] + (c0 * sp)[:, None]) - s * grad / gn
    del f, band, grad
    inside = np.zeros(mask.shape, bool)
    inside[core] = inside_f[::up, ::up, ::up]
    del inside_f
    # voxel centres within refine + 1.5 voxels of the surface: the distance to their
    # nearest foot point (k-d tree, bounded search); farther ones: to the nearest foot
    # point of their nearest such voxel (exact Euclidean feature transform)
    x_all = np.stack(np.meshgrid(*[np.arange(n[a]) * sp[a] for a in range(3)], indexing="ij"),
                     axis=-1).reshape(-1, 3)
    d, k = cKDTree(foot.T).query(x_all, distance_upper_bound=(refine + 1.5) * sp.min())
    d = d.reshape(mask.shape)
    k = k.reshape(mask.shape)
    got = np.isfinite(d)
    if not got.all():
        # the foot points of every second fine node per axis (h / 2 apart at up = 4)
        sel = np.nonzero((bi[0] % 2 == 0) & (bi[1] % 2 == 0) & (bi[2] % 2 == 0))[0]
        sel = sel if sel.size >= 4 else np.arange(bi[0].size)
        far = np.nonzero(~got)
        df, kf = cKDTree(foot[:, sel].T).query(np.stack(far, axis=1) * sp)
        d[far] = df
        k[far] = sel[kf]
    del x_all
    # closest-point refinement near the surface: from the foot point q, project the
    # voxel centre x onto the tangent plane at q and back onto the level (Newton)
    near = np.nonzero(d < refine * sp.min())
    if near[0].size and refine > 0:
        x = np.stack([near[a] * sp[a] for a in range(3)])
        q = foot[:, k[near]]
        spl = ndi.spline_filter(g.astype(np.float64), order=3, mode="mirror")
        for _ in range(3):
            _, gq = _spline_value_grad(spl, q, sp, t)
            nq = gq / np.maximum(np.sqrt((gq**2).sum(axis=0)), 1e-30)
            q = x - ((x - q) * nq).sum(axis=0) * nq
            fq, gq = _spline_value_grad(spl, q, sp, t)
            q = q - fq / np.maximum((gq**2).sum(axis=0), 1e-30) * gq
        fq, gq = _spline_value_grad(spl, q, sp, t)
        ok = np.abs(fq) / np.maximum(np.sqrt((gq**2).sum(axis=0)), 1e-30) < 1e-3 * sp.min()
        dq = np.sqrt(((x - q) ** 2).sum(axis=0))
        d[near] = np.where(ok, np.minimum(dq, d[near]), d[near])
    sdf = np.where(inside, -d, d)
    # the re-distancing moves the level slightly (foot points, nearest-point search):
    # shift by the constant (at most 0.1 voxel) that gives the level set's volume
    # (cubic spline of sdf, unbiased on curved surfaces) the voxel count
    return _volume_shift(sdf, mask, core, sp).astype(np.float32)


def _upsample_cubic(g, up):
    """Cubic B-spline interpolant (``ndimage`` order 3, mode "mirror") of ``g`` on the
    node-aligned grid ``up`` times finer (fine node ``up i`` = node ``i``; shape
    ``up (n - 1) + 1`` per axis), float32: one 4-tap filter per phase and axis (the
    same values as ``ndimage.zoom(..., order=3, mode="mirror", grid_mode=False)``)."""
    from scipy import ndimage as ndi

    c = ndi.spline_filter(np.asarray(g, np.float64), order=3, mode="mirror")
    u = np.arange(up) / up
    k = np.arange(-1, 3)
    x = np.abs(u[:, None] - k[None, :])  # (up, 4)
    w = np.where(x < 1, 2 / 3 - x**2 + 0.5 * x**3, np.where(x < 2, (2 - x) ** 3 / 6, 0.0))
    for ax in range(3):
        c = np.moveaxis(c, ax, 0)
        n = c.shape[0]
        cp = np.pad(c, [(1, 2)] + [(0, 0)] * (c.ndim - 1), mode="reflect") if n > 1 else np.repeat(c, 4, 0)
        out = np.zeros((n, up) + c.shape[1:])
        for j in range(4):
            out += w[:, j].reshape((1, up) + (1,) * (c.ndim - 1)) * cp[j:j + n, None]
        c = np.moveaxis(out.reshape((n * up,) + c.shape[1:])[:up * (n - 1) + 1], 0, ax)
    return np.ascontiguousarray(c, np.float32)


def _spline_value_grad(spl, q, sp, t):
    """Value minus ``t`` and gradient (per m) of the cubic spline with coefficients
    ``spl`` [z, y, x] at physical points ``q`` (3, N) (z, y, x, m from voxel 0)."""
    from scipy import ndimage as ndi

    c = q / sp[:, None]
    eps = 1e-3
    pts = [c]
    for a in range(3):
        for sgn in (1.0, -1.0):
            cc = c.copy()
            cc[a] += sgn * eps
            pts.append(cc)
    v = ndi.map_coordinates(spl, np.concatenate(pts, axis=1), order=3, prefilter=False, mode="mirror")
    v = v.reshape(7, -1)
    grad = np.stack([(v[1 + 2 * a] - v[2 + 2 * a]) / (2 * eps * sp[a]) for a in range(3)])
    return v[0] - t, grad


def surface_nodes(sdf, spacing, n):
    """``n`` evenly spread points on the zero level of ``sdf`` (grid coordinates, m).

    Returns
    -------
    (n, 3) array of (x, y, z) relative to the grid's first voxel centre (fewer
    points if the surface mesh has fewer vertices and face centres).
    """
    from skimage.measure import marching_cubes

    verts, faces, _, _ = marching_cubes(np.asarray(sdf, np.float32), 0.0, spacing=tuple(spacing))
    cand = np.concatenate([verts, verts[faces].mean(axis=1)])  # vertices and face centres
    cand = np.ascontiguousarray(cand[:, ::-1])  # (z, y, x) -> (x, y, z)
    if cand.shape[0] <= n:
        return cand
    start = int(np.argmax(((cand - cand.mean(axis=0)) ** 2).sum(axis=1)))
    return cand[_farthest_points(cand, int(n), start)]


def _ellipsoid_ratios(moments, volume):
    """Elongation b/a and flatness c/b of the ellipsoid with the same moments."""
    m = np.asarray(moments, float)
    v = np.asarray(volume, float)[:, None]
    i1, i2, i3 = m[:, 0], m[:, 1], m[:, 2]
    # I1 = V/5 (b^2 + c^2) <= I2 = V/5 (a^2 + c^2) <= I3 = V/5 (a^2 + b^2), a >= b >= c
    a2 = np.maximum(5 / (2 * v[:, 0]) * (i2 + i3 - i1), 0)
    b2 = np.maximum(5 / (2 * v[:, 0]) * (i1 + i3 - i2), 0)
    c2 = np.maximum(5 / (2 * v[:, 0]) * (i1 + i2 - i3), 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.sqrt(b2 / a2), np.sqrt(c2 / b2)


# --------------------------------------------------------------------------- build
def build_library(seg, *, nodes=500, exclude_border=False, pad=3, min_voxels=8, progress=None,
                  sdf_method="smooth", fit_tol=FIT_TOL):
    """Build the grain-shape library of a segmentation.

    Parameters
    ----------
    seg : xarray.Dataset or path
        Output of :func:`lbdem.segment.segment` or a ``seg.h5`` file.
    nodes : int
        Surface nodes per grain (fewer for grains whose mesh is smaller).
    exclude_border : bool
        Leave out grains cut by the image border (or touching the container wall).
    pad : int
        Voxels of background kept around each grain's bounding box (the sdf is
        positive there, so contacts are found just outside the grain).  The grid is
        grown further where the DEM's body-frame grid
        (:meth:`lbdem.dem.bodies.LevelSetShape.from_library_grain`: the surface nodes'
        box plus ``BODY_GRID_PAD`` voxels, rotated) reaches past it, so that the DEM
        resamples the level set everywhere.
    min_voxels : int
        Grains with fewer voxels are left out.
    progress : lbdem.progress.Progress, optional
    sdf_method : {"smooth", "voxel"}
        The grains' level sets (:func:`signed_distance`): distance to a smooth
        sub-voxel surface (default) or to the voxel faces.
    fit_tol : float
        ``smooth`` only: grains whose mask is consistent with a sphere or ellipsoid to
        this rms depth (voxels) get the exact distance to it (:func:`signed_distance`);
        0: the smoothed mask for every grain.  The counts are in the library's
        ``sdf_fits`` attribute.

    Returns
    -------
    Library

    Raises
    ------
    InputError
        If no grain is left.
    """
    from .segment import read_seg

    if nodes < 4:
        raise ParameterError(f"nodes={nodes}: give at least 4 surface nodes per grain")
    if pad < 1:
        raise ParameterError(f"pad={pad}: give at least 1 voxel of padding")
    if sdf_method not in SDF_METHODS:
        raise ParameterError(f"sdf_method={sdf_method!r}: use one of {', '.join(SDF_METHODS)}")
    source = ""
    if not hasattr(seg, "data_vars"):
        source = str(seg)
        seg = read_seg(seg)
    source = source or str(seg.attrs.get("source", ""))
    labels = seg["labels"].values
    vs = tuple(float(v) for v in seg.attrs["voxel_size"])
    img_origin = tuple(float(v) for v in seg.attrs.get("origin", (0.0, 0.0, 0.0)))  # z, y, x corner
    ids = seg["grain_id"].values
    bbox = seg["bbox"].values
    border = seg["touches_border"].values.astype(bool)
    if exclude_border and "touches_wall" in seg:
        border = border | seg["touches_wall"].values.astype(bool)
    vol = seg["volume"].values
    cnt = seg["voxel_count"].values if "voxel_count" in seg else np.round(vol / np.prod(vs))
    keep = (cnt >= min_voxels) & (~border if exclude_border else True)
    if not keep.any():
        why = " (all touch the border; try without --exclude-border)" if exclude_border else ""
        raise InputError(f"no grain left for the library{why}")
    shp = np.array(labels.shape)
    grains = []
    kinds = {}
    idx = np.nonzero(keep)[0]
    for n_done, i in enumerate(idx):  # one small grid per grain
        gid = int(ids[i])
        cen = np.asarray(seg["centroid"].values[i], float)
        R = np.asarray(seg["axes"].values[i], float)
        lo, hi = _grid_bounds(labels, gid, bbox[i], pad, vs, img_origin, cen, R)
        clo, chi = np.maximum(lo, 0), np.minimum(hi, shp)
        sub = labels[clo[0]:chi[0], clo[1]:chi[1], clo[2]:chi[2]] == gid
        mask = np.zeros(tuple(hi - lo), bool)
        mask[tuple(slice(a, b) for a, b in zip(clo - lo, chi - lo))] = sub
        sdf, kind = signed_distance(mask, vs, sdf_method, fit_tol=fit_tol, return_kind=True)
        kinds[kind] = kinds.get(kind, 0) + 1
        # lab (x, y, z) of the grid's first voxel centre
        origin = np.array([img_origin[2] + (lo[2] + 0.5) * vs[2],
                           img_origin[1] + (lo[1] + 0.5) * vs[1],
                           img_origin[0] + (lo[0] + 0.5) * vs[0]])
        pts = surface_nodes(sdf, vs, nodes) + origin
        body = (pts - cen) @ R
        grains.append(Grain(
            id=gid, mask=mask, sdf=sdf, origin=origin, spacing=np.asarray(vs, float), nodes=body,
            volume=float(vol[i]), centroid=cen, moments=np.asarray(seg["moments"].values[i], float),
            orientation=np.asarray(seg["orientation"].values[i], float),
            equivalent_diameter=float(seg["equivalent_diameter"].values[i]),
            surface_area=float(seg["surface_area"].values[i]) if "surface_area" in seg else float("nan"),
            sphericity=float(seg["sphericity"].values[i]) if "sphericity" in seg else float("nan"),
            touches_border=bool(seg["touches_border"].values[i]),
        ))
        if progress is not None:
            progress.update(n_done + 1)
    dist = distributions(grains)
    attrs = {"nodes_per_grain": int(nodes), "exclude_border": bool(exclude_border), "pad": int(pad),
             "sdf_method": sdf_method, "sdf_definition": SDF_DEFINITIONS[sdf_method],
             "sdf_fit_tol": float(fit_tol) if sdf_method == "smooth" else 0.0,
             "sdf_fits": ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())),
             "n_grains": len(grains), "segmentation_options": str(seg.attrs.get("options", ""))}
    attrs.update({k: dist.pop(k) for k in ("d10", "d50", "d90", "sphericity_median")})
    return Library(grains=grains, voxel_size=vs, source=source, distributions=dist, attrs=attrs)


def _grid_bounds(labels, gid, bbox, pad, vs, img_origin, centroid, R):
    """Voxel index range [lo, hi) (z, y, x) of a grain's library grid: its bounding box
    plus ``pad`` voxels, grown to cover the DEM's body-frame grid of the grain
    (:meth:`lbdem.dem.bodies.LevelSetShape.from_library_grain`: the box of the surface
    nodes in the body frame plus ``BODY_GRID_PAD`` voxels, rotated into the lab frame),
    so that the DEM resamples the smooth sdf everywhere instead of extending it beyond
    the grid by "nearest value + distance" (whose gradient bound is ~sqrt(2))."""
    lo = np.asarray(bbox[:3]) - pad
    hi = np.asarray(bbox[3:]) + pad
    b0, b1 = np.asarray(bbox[:3]), np.asarray(bbox[3:])
    idx = np.argwhere(labels[b0[0]:b1[0], b0[1]:b1[1], b0[2]:b1[2]] == gid) + b0  # z, y, x
    if len(idx) == 0:
        return lo, hi
    vsa = np.asarray(vs, float)
    org = np.asarray(img_origin, float)
    lab = (org + (idx + 0.5) * vsa)[:, ::-1]  # (x, y, z) voxel centres
    body = (lab - centroid) @ R
    h = float(vsa.min())
    # nodes lie within a voxel of the voxel centres; the body grid ends up to h past hi
    m = float(np.max(vsa)) + BODY_GRID_PAD * h
    blo = body.min(axis=0) - m
    bhi = body.max(axis=0) + m + h
    corners = np.array([[(blo, bhi)[(k >> a) & 1][a] for a in range(3)] for k in range(8)])
    lab_c = centroid + corners @ R.T  # (8, 3) lab (x, y, z)
    v = (lab_c[:, ::-1] - org) / vsa - 0.5  # lab voxel coordinates, z, y, x
    lo = np.minimum(lo, np.floor(v.min(axis=0)).astype(int) - 1)
    hi = np.maximum(hi, np.ceil(v.max(axis=0)).astype(int) + 2)
    return lo, hi


def distributions(grains):
    """Size and shape distributions of a list of grains (keys as in ``/distributions``)."""
    gid = np.array([g.id for g in grains])
    d = np.array([g.equivalent_diameter for g in grains])
    v = np.array([g.volume for g in grains])
    sph = np.array([g.sphericity for g in grains])
    mom = np.array([g.moments for g in grains]).reshape(-1, 3)
    el, fl = _ellipsoid_ratios(mom, v)
    order = np.argsort(d)
    cdf = np.cumsum(v[order]) / v.sum()

    def pct(p):
        return float(np.interp(p, cdf, d[order]))

    return {"grain_id": gid, "equivalent_diameter": d, "volume": v, "sphericity": sph,
            "elongation": el, "flatness": fl, "size_d": d[order], "size_cdf": cdf,
            "d10": pct(0.1), "d50": pct(0.5), "d90": pct(0.9),
            "sphericity_median": float(np.nanmedian(sph)) if np.isfinite(sph).any() else float("nan")}


# --------------------------------------------------------------------------- io
_ARRAYS = ("mask", "sdf", "origin", "spacing", "nodes", "volume", "centroid", "moments", "orientation")
_SCALARS = ("equivalent_diameter", "surface_area", "sphericity", "touches_border")


def write_library(lib, path, *, compression=1):
    """Write a :class:`Library` to ``library.h5`` (layout in the module docstring), atomically.

    Returns
    -------
    pathlib.Path
    """
    import h5py

    from .io import atomic_path

    kw = dict(compression="gzip", compression_opts=int(compression), shuffle=True) if compression else {}
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as fh:
            fh.attrs["format"] = FORMAT
            fh.attrs["voxel_size"] = np.asarray(lib.voxel_size, float)
            fh.attrs["source"] = str(lib.source)
            fh.attrs["units"] = "m"
            fh.attrs["sdf_definition"] = SDF_DEFINITION
            for k, v in lib.attrs.items():
                fh.attrs[k] = int(v) if isinstance(v, bool) else v
            fh.attrs["n_grains"] = len(lib.grains)
            gg = fh.create_group("grains")
            for g in lib.grains:
                h = gg.create_group(str(g.id))
                for k in _ARRAYS:
                    v = np.asarray(getattr(g, k))
                    if v.ndim == 3:
                        h.create_dataset(k, data=v, chunks=True, **kw)
                    else:
                        h.create_dataset(k, data=v)
                h.create_dataset("axes", data=g.axes)
                h.attrs["id"] = int(g.id)
                for k in _SCALARS:
                    v = float(getattr(g, k)) if k != "touches_border" else int(g.touches_border)
                    if np.isfinite(v):  # a scalar not computed (--no-areas) is absent, not NaN
                        h.attrs[k] = v
            dg = fh.create_group("distributions")
            for k, v in lib.distributions.items():
                declare_missing(dg.create_dataset(k, data=np.asarray(v)), "not computed")
    return Path(path)


@reader("grain library (library.h5)")
def read_library(path):
    """Read ``library.h5``.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    Library
        ``lib.grains`` is a list of :class:`Grain` in ascending id order (``lib[i]``,
        ``len(lib)`` and iteration work on the library directly); ``lib.voxel_size``,
        ``lib.source``, ``lib.distributions`` (dict of arrays), ``lib.attrs``.

    Raises
    ------
    InputError
        Missing file or not an lbdem grain library.
    """
    import h5py

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such grain library; run 'lbdem grains SEG.h5 --out {p.name}' first")
    try:
        fh = h5py.File(p, "r")
    except OSError as exc:
        raise InputError(f"{p}: not an HDF5 file ({exc})") from None
    with fh:
        if fh.attrs.get("format", "") != FORMAT or "grains" not in fh:
            raise InputError(f"{p}: not an lbdem grain library (format {FORMAT!r}); "
                             "make one with 'lbdem grains'")
        attrs = {}
        for k, v in fh.attrs.items():
            if isinstance(v, bytes):
                v = v.decode()
            elif isinstance(v, np.generic):
                v = v.item()
            attrs[k] = v
        grains = []
        for name in sorted(fh["grains"], key=int):
            h = fh["grains"][name]
            rec = {k: h[k][()] for k in _ARRAYS}
            sc = {k: h.attrs[k] for k in _SCALARS if k in h.attrs}
            grains.append(Grain(
                id=int(h.attrs.get("id", name)), mask=rec["mask"].astype(bool), sdf=rec["sdf"],
                origin=np.asarray(rec["origin"], float), spacing=np.asarray(rec["spacing"], float),
                nodes=np.asarray(rec["nodes"], float), volume=float(rec["volume"]),
                centroid=np.asarray(rec["centroid"], float), moments=np.asarray(rec["moments"], float),
                orientation=np.asarray(rec["orientation"], float),
                equivalent_diameter=float(sc.get("equivalent_diameter", np.nan)),
                surface_area=float(sc.get("surface_area", np.nan)),
                sphericity=float(sc.get("sphericity", np.nan)),
                touches_border=bool(sc.get("touches_border", 0))))
        dist = {k: fh["distributions"][k][()] for k in fh["distributions"]} if "distributions" in fh else {}
    vs = tuple(float(v) for v in attrs.pop("voxel_size"))
    source = attrs.pop("source", "")
    attrs.pop("format", None)
    return Library(grains=grains, voxel_size=vs, source=source, distributions=dist, attrs=attrs)


def library_summary(lib):
    """One-line-per-item summary dict of a library (for logs and the CLI)."""
    d = lib.distributions
    return {"n_grains": len(lib), "d10": lib.attrs.get("d10"), "d50": lib.attrs.get("d50"),
            "d90": lib.attrs.get("d90"), "sphericity_median": lib.attrs.get("sphericity_median"),
            "elongation_median": float(np.nanmedian(d["elongation"])) if len(lib) else None,
            "source": lib.source}


__all__ = ["Grain", "Library", "build_library", "write_library", "read_library", "signed_distance",
           "surface_nodes", "distributions", "library_summary", "level_set_volume", "trilinear_volume",
           "trilinear_level_shift"]
