"""Smooth grain level sets against voxel-face ones (issue 13, "Smooth grain level sets").

For the grains of a synthetic sand scan (``data_synth.make_case("sand-250", size=100,
seed=1)`` truth labels -> ``lbdem.segment.seg_from_labels`` ->
``lbdem.grains.build_library(exclude_border=True)``, as ``benchmarks/dem_sand_speed.py``
builds its library) and for voxelised spheres, with the methods ``fit`` (the library
default: a sphere or ellipsoid fitted to the mask where it is consistent with one, else
the smoothed mask), ``smooth`` (the smoothed mask alone, ``fit_tol=0``) and ``voxel``:

* cost per grain (``build_library`` wall time / grains, nodes included);
* the Lipschitz bound of the trilinear interpolant on the library grid over all
  cells and over the cells with a corner >= 0 (exterior: the only cells a path from
  outside to the surface crosses), and after the DEM's resampling into the body frame
  (``LevelSetShape.from_library_grain``): ``lbdem.dem.bodies._trilinear_lipschitz``
  (exterior cells: the bound the contact search uses) and over all cells; median and
  largest over the grains; the fraction of the body grid inside the library grid;
* volumes over the voxel count (8^3 samples per voxel where the surface may pass): the
  level set's (the zero level of the samples' cubic spline, ``levelset_volume``: what
  ``signed_distance`` keeps since 2026-12-18), the trilinear solid on the library grid
  (``volume_inside``) and on the DEM's resampled body grid;
* spheres of radius 4-16 voxels (centre off the grid): mean, rms and largest error of
  the distance within 3 voxels of the surface, and rms and largest over the grid, voxels;
  the error of its trilinear interpolant within 1 voxel of the surface (what the DEM and
  ``Grain.sdf_at`` read between the nodes); the volumes above and the Lipschitz bounds;
  the same within 3 voxels for a tilted 14 x 9 x 6 voxel ellipsoid;
* with ``--body-grid``: only the DEM body-grid rows of the spheres (``body_grid_study``:
  the resampled body grid as the DEM builds it, with the proposed volume shift, and with
  cubic resampling + shift, against the true distance);
* with ``--dem``: the 300-grain sand pour of ``benchmarks/dem_sand_speed.py`` with each
  library (``--t-max`` simulated seconds; runs interleaved smooth, voxel, ...):
  wall time per step, node evaluations per step, bed porosity.

* the sand grains' rms violation depth against their best sphere and ellipsoid;
* with ``--seg-spheres DIR``: only the segmented spheres of ``sphere-bed-A`` against their
  true spheres (``seg_sphere_study``).

Usage: ``python benchmarks/grain_levelset.py [--dem --t-max 0.05 --reps 1] [--pad 3] [--no-sphere]
[--methods fit,smooth,voxel] [--body-grid]``; ``--biharmonic``: only the sphere rows of a biharmonic refit
(prototype, not in the library); ``PYTHONPATH=TREE python benchmarks/grain_levelset.py --pour
LIB.h5 --t-max 10``: only the sand pour with TREE's code (before/after comparisons).
Prints JSON lines.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

METHODS = ("fit", "smooth", "voxel")
#: benchmark method -> (``sdf_method``, ``fit_tol``): "fit" is the library default (a fitted
#: sphere / ellipsoid where the mask is consistent with one, else the smoothed mask),
#: "smooth" the smoothed mask alone (the default before 2026-12-17), "voxel" the voxel faces
METHOD_ARGS = {"fit": ("smooth", None), "smooth": ("smooth", 0.0), "voxel": ("voxel", 0.0)}


def _sdf_kwargs(meth):
    from lbdem.grains import FIT_TOL

    m, tol = METHOD_ARGS[meth]
    return m, (FIT_TOL if tol is None else tol)


def exterior_bound(f, spacing):
    """Per-cell |grad| bound of the trilinear interpolant over cells with a corner >= 0."""
    cmax = f
    for ax in range(3):
        cmax = np.maximum(np.delete(cmax, -1, axis=ax), np.delete(cmax, 0, axis=ax))
    tot = 0.0
    for ax in range(3):
        e = np.abs(np.diff(f, axis=ax)) / spacing[ax]
        for o in range(3):
            if o != ax:
                e = np.maximum(np.delete(e, -1, axis=o), np.delete(e, 0, axis=o))
        tot = tot + e * e
    return float(np.sqrt(tot[cmax >= 0].max()))


def all_cells_bound(f, spacing):
    """Per-cell |grad| bound of the trilinear interpolant over all cells (the bound
    ``bodies._trilinear_lipschitz`` took before it kept only the cells with a corner >= 0)."""
    tot = 0.0
    for ax in range(3):
        e = np.abs(np.diff(f, axis=ax)) / spacing[ax]
        for o in range(3):
            if o != ax:
                e = np.maximum(np.delete(e, -1, axis=o), np.delete(e, 0, axis=o))
        tot = tot + e * e
    return float(np.sqrt(tot.max()))


def body_grid_covered(g, s):
    """Fraction of the DEM body grid's points (``s`` = LevelSetShape.from_library_grain(g))
    that fall inside the library grain's lab grid (1: no "nearest value + distance")."""
    nz, ny, nx = s.sdf.shape
    h = s.spacing[0]
    Z, Y, X = np.meshgrid(*(s.origin[2 - a] + h * np.arange(m) for a, m in enumerate((nz, ny, nx))),
                          indexing="ij")
    lab = g.to_lab(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1))
    c = (lab[:, ::-1] - g.origin[::-1]) / g.spacing  # z, y, x voxel coordinates
    ok = np.all((c >= -1e-9) & (c <= np.array(g.sdf.shape) - 1 + 1e-9), axis=1)
    return float(ok.mean())


def volume_inside(sdf, sub=8):
    """Voxels of the trilinear interpolant's region sdf < 0 (``lbdem.grains.trilinear_volume``:
    sub^3 samples per voxel where the surface may pass; 8^3 are within ~0.02 % of 10^3 on a
    radius-4 sphere, the 4^3 used before 2026-12-18 were 0.2 % low there): the solid the
    DEM's contact search and ``lbdem.voxelise`` see on this grid."""
    from lbdem.grains import trilinear_volume

    return trilinear_volume(sdf, sub)


def levelset_volume(sdf, sub=8):
    """Voxels enclosed by the zero level of the interpolating cubic spline of ``sdf``
    (``lbdem.grains.level_set_volume``, unbiased on curved surfaces; for an older tree
    without it, the same estimate by ``ndimage.map_coordinates(order=3)`` on sub^3
    samples of every voxel within 2 voxels of the surface)."""
    try:
        from lbdem.grains import level_set_volume
    except ImportError:
        from scipy import ndimage as ndi

        f = np.asarray(sdf, float)
        h = np.abs(np.diff(f, axis=0)).max()
        idx = np.argwhere(np.abs(f) <= 2 * h)
        off = (np.stack(np.meshgrid(*[np.arange(sub)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) / sub - 0.5
        pts = (idx[:, None, :] + off[None]).reshape(-1, 3).T
        v = ndi.map_coordinates(f, pts, order=3, mode="mirror")
        return float(np.count_nonzero(f < -2 * h) + np.count_nonzero(v < 0) / sub**3)
    return level_set_volume(sdf, sub)


def dem_view(mask, meth, nodes=300):
    """What the DEM makes of ``mask``'s level set: the one-grain library of ``mask``
    (``build_library`` with method ``meth``, unit voxels, pad 3: its grid is grown to
    hold the body grid), resampled into the body frame by
    ``LevelSetShape.from_library_grain``: (trilinear solid of the body grid over the
    voxel count, the contact search's Lipschitz bound there)."""
    from lbdem.dem import bodies
    from lbdem.grains import build_library
    from lbdem.segment import seg_from_labels

    m, tol = _sdf_kwargs(meth)
    g = build_library(seg_from_labels(mask.astype(np.int32), 1.0), nodes=nodes, sdf_method=m, fit_tol=tol)[0]
    sh = bodies.LevelSetShape.from_library_grain(g)
    body = np.asarray(sh.sdf, float)
    return volume_inside(body) / mask.sum(), bodies._trilinear_lipschitz(body, sh.spacing)


def _level_shift(f, target, cap=0.1):
    """``lbdem.grains.trilinear_level_shift`` (unit voxels), or for a tree without it the
    same constant by bisection on the 6^3-sampled trilinear solid."""
    try:
        from lbdem.grains import trilinear_level_shift
    except ImportError:
        lo, hi = -cap, cap
        for _ in range(30):
            c = 0.5 * (lo + hi)
            lo, hi = (c, hi) if volume_inside(f - c, 6) < target else (lo, c)
        return 0.5 * (lo + hi)
    return trilinear_level_shift(f, target, cap)


def body_grid_study(radii=(4.0, 6.0, 8.3, 10.0, 12.7, 16.0), n_pts=20000, seed=0):
    """The DEM's view of a voxelised sphere's library level set (the default method),
    with the body grid built as ``LevelSetShape.from_library_grain`` builds it (nodes'
    box + ``BODY_GRID_PAD``, rotated; re-implemented here so that the variants can be
    compared on one tree): "dem" = trilinear resampling, as the DEM does before the
    proposal; "dem+shift" = the same shifted by the constant that gives the body grid's
    trilinear solid the grain's ``volume`` (the proposal, levelset.md); "cubic+shift" =
    cubic-spline resampling, then that shift.  Rows: body solid over the grain's volume
    and over 4/3 pi R^3, the shift (voxels), the error of the DEM's function (trilinear
    on the body grid) against the true distance at random points within 1 voxel of the
    surface (mean, rms, max), the contact search's Lipschitz bound."""
    from scipy import ndimage as ndi

    from lbdem.dem import bodies
    from lbdem.grains import build_library
    from lbdem.segment import seg_from_labels

    rng = np.random.default_rng(seed)
    for R in radii:
        n = int(2 * R + 12)
        c = n / 2 + np.array([0.2, -0.1, 0.37])  # (x, y, z)
        z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
        mask = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2) < R
        g = build_library(seg_from_labels(mask.astype(np.int32), 1.0), nodes=300)[0]
        h = 1.0
        lo = g.nodes.min(axis=0) - bodies.BODY_GRID_PAD * h
        hi = g.nodes.max(axis=0) + bodies.BODY_GRID_PAD * h
        nb = np.maximum(2, np.ceil((hi - lo) / h).astype(int) + 1)
        Z, Y, X = np.meshgrid(*(lo[k] + h * np.arange(nb[k]) for k in (2, 1, 0)), indexing="ij")
        L = g.centroid[:, None] + g.axes @ np.stack([X.ravel(), Y.ravel(), Z.ravel()])
        ci = np.stack([(L[2 - a] - g.origin[2 - a]) / g.spacing[a] for a in range(3)])
        pb = rng.uniform(lo + h, lo + h * (nb - 2), size=(40 * n_pts, 3))  # body (x, y, z)
        d = np.sqrt(((g.centroid + pb @ g.axes.T - c) ** 2).sum(axis=1)) - R
        keep = np.abs(d) < 1
        pb, d = pb[keep][:n_pts], d[keep][:n_pts]
        for name, order, shift in (("dem", 1, False), ("dem+shift", 1, True), ("cubic+shift", 3, True)):
            f = ndi.map_coordinates(g.sdf.astype(np.float64), ci, order=order, mode="nearest").reshape(Z.shape)
            s = _level_shift(f, g.volume) if shift else 0.0
            f = f - s
            vol = volume_inside(f)
            e = ndi.map_coordinates(f, ((pb - lo) / h)[:, ::-1].T, order=1) - d
            print(json.dumps({"study": "body_grid", "R_vox": R, "variant": name, "vol_over_grain": vol / g.volume,
                              "vol_over_exact": vol / (4 / 3 * np.pi * R**3), "shift_vox": s,
                              "fn_mean": float(e.mean()), "fn_rms": float(np.sqrt((e**2).mean())),
                              "fn_max": float(np.abs(e).max()), "lip": bodies._trilinear_lipschitz(f, (h, h, h))}),
                  flush=True)


def interp_error(phi, dist_fn, band_w=1.0, n=20000, seed=0):
    """(rms, largest) error of the TRILINEAR interpolant of ``phi`` (voxel units, as the
    DEM and ``Grain.sdf_at`` read it) against the true distance ``dist_fn`` (points
    (N, 3) z, y, x in voxel-index units -> distance) at random points within ``band_w``
    voxels of the surface."""
    from scipy import ndimage as ndi

    rng = np.random.default_rng(seed)
    f = np.asarray(phi, float)
    pts = rng.uniform(1, np.array(f.shape) - 2, size=(8 * n, 3))
    d = dist_fn(pts)
    keep = np.abs(d) < band_w
    pts, d = pts[keep][:n], d[keep][:n]
    e = ndi.map_coordinates(f, pts.T, order=1) - d
    return float(np.sqrt((e**2).mean())), float(np.abs(e).max())


def sand_seg():
    # appended, not prepended: an lbdem on PYTHONPATH (a before/after tree) must stay first
    sys.path.append(str(Path(__file__).resolve().parents[1]))
    from data_synth import make_case
    from lbdem.segment import seg_from_labels

    _, truth = make_case("sand-250", size=100, seed=1)
    return seg_from_labels(truth["labels"].values, truth.attrs["voxel_size"])


def library_study(seg, pad):
    from lbdem.dem import bodies
    from lbdem.grains import build_library

    libs = {}
    for meth in METHODS:
        t0, c0 = time.perf_counter(), time.process_time()
        m, tol = _sdf_kwargs(meth)
        lib = build_library(seg, nodes=500, exclude_border=True, pad=pad, sdf_method=m, fit_tol=tol)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        lab_all, lab_ext, dem, dem_all, cover, vol, vol_ls, vol_dem = [], [], [], [], [], [], [], []
        for g in lib:
            f = g.sdf.astype(float)
            lab_all.append(all_cells_bound(f, g.spacing))
            lab_ext.append(exterior_bound(f, g.spacing))
            s = bodies.LevelSetShape.from_library_grain(g)
            dem.append(bodies._trilinear_lipschitz(np.asarray(s.sdf, float), s.spacing))
            dem_all.append(all_cells_bound(np.asarray(s.sdf, float), s.spacing))
            cover.append(body_grid_covered(g, s))
            nv = np.count_nonzero(g.mask)
            vol.append(volume_inside(g.sdf) / nv)
            vol_ls.append(levelset_volume(g.sdf) / nv)
            vol_dem.append(volume_inside(np.asarray(s.sdf, float) / s.spacing[0]) * s.spacing[0] ** 3
                           / (nv * float(np.prod(g.spacing))))
        libs[meth] = lib
        q = lambda a: [float(np.median(a)), float(np.max(a))]  # noqa: E731
        print(json.dumps({"study": "library", "method": meth, "sdf_fits": lib.attrs["sdf_fits"],
                          "pad": pad, "grains": len(lib),
                          "s_per_grain": wall / len(lib), "cpu_s_build": cpu,
                          "mean_grain_voxels": float(np.mean([g.mask.sum() for g in lib])),
                          "lip_lab_all_median_max": q(lab_all), "lip_lab_exterior_median_max": q(lab_ext),
                          "lip_dem_resampled_median_max": q(dem), "lip_dem_all_cells_median_max": q(dem_all),
                          "body_grid_in_lab_grid_min": float(np.min(cover)),
                          "mean_grid_voxels": float(np.mean([g.sdf.size for g in lib])),
                          "vol_levelset_over_voxels_min_median_max": np.percentile(vol_ls, [0, 50, 100]).tolist(),
                          "vol_trilinear_over_voxels_min_median_max": np.percentile(vol, [0, 50, 100]).tolist(),
                          "vol_dem_body_over_voxels_min_median_max": np.percentile(vol_dem, [0, 50, 100]).tolist()}),
              flush=True)
    return libs


def sphere_study(radii=(4.0, 6.0, 8.3, 10.0, 12.7, 16.0), dem=True):
    """Voxelised spheres (voxel centres with r < R, centre off the grid): the error of
    the distance within 3 voxels of the surface and over the whole grid (6 voxels of
    background around the sphere), voxels; the error of its trilinear interpolant at
    random points within 3 voxels of the surface (what the DEM and ``Grain.sdf_at``
    read between the nodes); volumes over the voxel count and over 4/3 pi R^3: the
    level set's (cubic spline, ``levelset_volume``), the trilinear solid on the same grid
    and (``dem``) after the DEM's resampling into the body frame (``dem_view``)."""
    from lbdem.grains import signed_distance

    for R in radii:
        n = int(2 * R + 12)
        c = n / 2 + np.array([0.2, -0.1, 0.37])
        z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
        r = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2)
        band = np.abs(r - R) < 3
        nvox = np.count_nonzero(r < R)
        exact = 4 / 3 * np.pi * R**3

        def dist(pz, c=c, R=R):  # index (z, y, x) -> true distance
            return np.sqrt(((pz + 0.5 - c[::-1]) ** 2).sum(axis=1)) - R

        for meth in METHODS:
            t0 = time.perf_counter()
            m, tol = _sdf_kwargs(meth)
            c0 = time.process_time()
            phi, kind = signed_distance(r < R, (1.0, 1.0, 1.0), m, fit_tol=tol, return_kind=True)
            cpu = time.process_time() - c0
            wall = time.perf_counter() - t0
            e = phi - (r - R)
            vls, vtri = levelset_volume(phi), volume_inside(phi)
            irms, imax = interp_error(phi, dist)
            row = {"study": "sphere", "R_vox": R, "method": meth, "kind": kind, "grid": n, "s": wall,
                   "cpu_s": cpu, "vol_levelset_over_voxels": vls / nvox, "vol_levelset_over_exact": vls / exact,
                   "vol_trilinear_over_voxels": vtri / nvox, "vol_trilinear_over_exact": vtri / exact,
                   "lip_exterior": exterior_bound(phi.astype(float), (1.0, 1.0, 1.0)),
                   "band3_mean": float(e[band].mean()), "band3_rms": float(np.sqrt((e[band] ** 2).mean())),
                   "band3_max": float(np.abs(e[band]).max()), "all_rms": float(np.sqrt((e ** 2).mean())),
                   "all_max": float(np.abs(e).max()), "trilinear_band1_rms": irms, "trilinear_band1_max": imax}
            if dem:
                vd, lip = dem_view(r < R, meth)
                row.update({"vol_dem_body_over_voxels": vd, "vol_dem_body_over_exact": vd * nvox / exact,
                            "lip_dem_body": lip})
            print(json.dumps(row), flush=True)


def ellipsoid_study(axes=(14.0, 9.0, 6.0), centre=(23.6, 24.3, 24.1), ang=0.5, n=48):
    """The voxelised tilted ellipsoid of ``tests/test_grains.py`` (rotated by ``ang`` about
    y): error of each method's level set against the exact distance
    (``lbdem.grains._ellipsoid_distance`` in the principal frame) within 3 voxels of the
    surface, voxels, and the trilinear solid over the voxel count and over 4/3 pi abc."""
    from lbdem.grains import _ellipsoid_distance, signed_distance

    Rm = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1.0, 0], [-np.sin(ang), 0, np.cos(ang)]])
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    p = np.stack([x - centre[0], y - centre[1], z - centre[2]], -1) @ Rm
    m = ((p / np.array(axes)) ** 2).sum(-1) < 1
    d = _ellipsoid_distance(np.ascontiguousarray(p.reshape(-1, 3)), np.array(axes, float)).reshape(m.shape)
    band = np.abs(d) < 3
    exact = 4 / 3 * np.pi * float(np.prod(axes))
    for meth in METHODS:
        mm, tol = _sdf_kwargs(meth)
        c0 = time.process_time()
        phi, kind = signed_distance(m, (1.0, 1.0, 1.0), mm, fit_tol=tol, return_kind=True)
        cpu = time.process_time() - c0
        e = phi - d
        vol, vls = volume_inside(phi), levelset_volume(phi)
        print(json.dumps({"study": "ellipsoid", "axes_vox": list(axes), "method": meth, "kind": kind, "cpu_s": cpu,
                          "vol_levelset_over_voxels": vls / np.count_nonzero(m), "vol_levelset_over_exact": vls / exact,
                          "vol_trilinear_over_voxels": vol / np.count_nonzero(m), "vol_trilinear_over_exact": vol / exact,
                          "band3_mean": float(e[band].mean()), "band3_rms": float(np.sqrt((e[band] ** 2).mean())),
                          "band3_max": float(np.abs(e[band]).max())}), flush=True)


def biharmonic_fit(mask, phi0, w=3.0, mu=1e-3, iters=8):
    """Prototype (not in the library): the smooth sdf ``phi0`` (voxels) re-fitted within
    ``|phi0| < w`` by the least-squares minimiser of the squared discrete Laplacian
    (plus ``mu |phi - phi0|^2``), with ``phi0`` fixed outside that band and the sign of
    the mask imposed at every voxel centre (active set: violators clamped to 0 and
    refitted).  The distance to a sphere is biharmonic (Laplacian 2/r is harmonic), so
    this smoothing does not shrink spheres."""
    import scipy.sparse as sps
    import scipy.sparse.linalg as spl
    from scipy import ndimage as ndi

    shape = mask.shape
    n = int(np.prod(shape))
    idx = np.arange(n).reshape(shape)
    rows, cols, vals = [idx.ravel()], [idx.ravel()], [np.full(n, -6.0)]
    for a in range(3):
        for s0, s1 in ((slice(0, -1), slice(1, None)), (slice(1, None), slice(0, -1))):
            src = [slice(None)] * 3
            dst = [slice(None)] * 3
            src[a], dst[a] = s0, s1
            rows.append(idx[tuple(src)].ravel())
            cols.append(idx[tuple(dst)].ravel())
            vals.append(np.ones(rows[-1].size))
    L = sps.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    inner = np.zeros(shape, bool)
    inner[1:-1, 1:-1, 1:-1] = True
    band = (np.abs(phi0) < w) & inner
    LR = L[np.nonzero((ndi.binary_dilation(band) & inner).ravel())[0]]
    phi = phi0.ravel().astype(float).copy()
    sign = np.where(mask.ravel(), -1.0, 1.0)
    fixed = ~band.ravel()
    for _ in range(iters):
        U = np.nonzero(~fixed)[0]
        F = np.nonzero(fixed)[0]
        LU, LF = LR[:, U], LR[:, F]
        A = (LU.T @ LU + mu * sps.identity(U.size)).tocsr()
        b = -LU.T @ (LF @ phi[F]) + mu * phi0.ravel()[U]
        phi[U], _ = spl.cg(A, b, x0=phi[U], rtol=1e-8, maxiter=3000)
        viol = (~fixed) & (sign * phi < 0)
        if not viol.any():
            break
        phi[viol] = 0.0
        fixed |= viol
    return phi.reshape(shape)


def biharmonic_study(radii=(4.0, 6.0, 8.3, 10.0, 12.7, 16.0)):
    """Sphere rows of :func:`biharmonic_fit` applied to the library's smooth sdf."""
    from lbdem.grains import signed_distance

    for R in radii:
        n = int(2 * R + 12)
        c = n / 2 + np.array([0.2, -0.1, 0.37])
        z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
        r = np.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2 + (z - c[2]) ** 2)
        band = np.abs(r - R) < 3
        phi0 = signed_distance(r < R, (1.0, 1.0, 1.0), fit_tol=0.0).astype(float)  # the smoothed mask
        t0 = time.perf_counter()
        e = biharmonic_fit(r < R, phi0) - (r - R)
        wall = time.perf_counter() - t0
        print(json.dumps({"study": "sphere_biharmonic", "R_vox": R, "grid": n, "s_fit": wall,
                          "band3_mean": float(e[band].mean()), "band3_rms": float(np.sqrt((e[band] ** 2).mean())),
                          "band3_max": float(np.abs(e[band]).max()), "all_max": float(np.abs(e).max())}), flush=True)


def seg_sphere_study(workdir):
    """The whole grains of the segmented synthetic scan ``sphere-bed-A`` (glass spheres,
    d = 16 voxels, noise and blur; ``lbdem synth`` + ``lbdem segment`` into ``workdir`` if
    missing) against the distance to their true spheres (truth.nc, nearest centre): error
    of each method's level set within 3 voxels of the true surface, median and largest
    over the grains, voxels; the trilinear solid over the voxel count and over the true
    sphere's volume; and the rms depth of the mask's violations of the fits."""
    import subprocess

    import xarray as xr

    from lbdem.grains import FIT_TOL, signed_distance
    from lbdem.segment import read_seg

    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    if not (wd / "truth.nc").exists():
        subprocess.run(["lbdem", "synth", "--case", "sphere-bed-A", "--out", str(wd)], check=True)
    if not (wd / "seg.h5").exists():
        subprocess.run(["lbdem", "segment", str(wd / "stack.tif"), "--out", str(wd / "seg.h5")], check=True)
    seg = read_seg(wd / "seg.h5")
    tr = xr.open_dataset(wd / "truth.nc")
    vs = float(np.asarray(tr.attrs["voxel_size"]).ravel()[0])
    tc = tr["centre"].values[:, ::-1] / vs  # (z, y, x), voxel units (centre of voxel i at i + 0.5)
    trad = tr["radius"].values / vs
    lab = seg["labels"].values
    err = {m: [] for m in METHODS}
    kinds = {m: {} for m in METHODS}
    viol = {"sphere": [], "ellipsoid": []}

    for i, gid in enumerate(seg["grain_id"].values):
        if seg["touches_border"].values[i] or ("touches_wall" in seg and seg["touches_wall"].values[i]):
            continue
        b = seg["bbox"].values[i]
        lo = np.maximum(np.asarray(b[:3]) - 4, 0)
        hi = np.asarray(b[3:]) + 4
        m = lab[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] == gid
        cen = np.argwhere(m).mean(axis=0) + lo + 0.5
        j = int(np.argmin(((tc - cen) ** 2).sum(axis=1)))
        zz, yy, xx = np.meshgrid(*[np.arange(lo[a], lo[a] + m.shape[a]) + 0.5 for a in range(3)], indexing="ij")
        d_true = np.sqrt((zz - tc[j, 0]) ** 2 + (yy - tc[j, 1]) ** 2 + (xx - tc[j, 2]) ** 2) - trad[j]
        band = np.abs(d_true) < 3
        for meth in METHODS:
            mm, tol = _sdf_kwargs(meth)
            phi, kind = signed_distance(m, (1.0, 1.0, 1.0), mm, fit_tol=tol, return_kind=True)
            e = phi - d_true
            vol = volume_inside(phi)
            err[meth].append([float(np.sqrt((e[band] ** 2).mean())), float(np.abs(e[band]).max()),
                              float(e[band].mean()), vol / np.count_nonzero(m), vol / (4 / 3 * np.pi * trad[j] ** 3)])
            kinds[meth][kind] = kinds[meth].get(kind, 0) + 1
        for k in viol:
            viol[k].append(_violation(m, k == "sphere"))
    for meth in METHODS:
        a = np.array(err[meth])
        print(json.dumps({"study": "seg_spheres", "method": meth, "grains": len(a), "kinds": kinds[meth],
                          "true_radius_vox": float(np.median(trad)),
                          "band3_rms_median_max": [float(np.median(a[:, 0])), float(a[:, 0].max())],
                          "band3_max_median_max": [float(np.median(a[:, 1])), float(a[:, 1].max())],
                          "band3_mean_median": float(np.median(a[:, 2])),
                          "volume_over_voxels_min_median_max": np.percentile(a[:, 3], [0, 50, 100]).tolist(),
                          "volume_over_true_min_median_max": np.percentile(a[:, 4], [0, 50, 100]).tolist()}),
              flush=True)
    print(json.dumps({"study": "seg_spheres_violation", "fit_tol": FIT_TOL,
                      **{k: np.percentile(v, [0, 50, 100]).tolist() for k, v in viol.items()}}), flush=True)


def _violation(m, sphere):
    """rms violation depth (voxels) of the best sphere (or ellipsoid) fitted to the voxel
    centres within 2 voxels of mask ``m``'s surface (lbdem.grains' shape fit)."""
    from scipy import ndimage as ndi

    from lbdem.grains import _fit_quadric

    sh = ndi.binary_dilation(m, iterations=2) & ~ndi.binary_erosion(m, iterations=2)
    idx = np.nonzero(sh)
    X = np.argwhere(m).astype(float)
    c0 = X.mean(axis=0)
    cov = np.cov((X - c0).T, bias=True) + np.eye(3) / 12
    return _fit_quadric(np.stack(idx, 1) - c0, np.where(m[idx], -1.0, 1.0), cov, sphere)[3]


def sand_violation_study(seg):
    """rms violation depth (voxels) of the best sphere and ellipsoid for the sand grains."""

    from lbdem.grains import FIT_TOL

    lab = seg["labels"].values
    viol = {"sphere": [], "ellipsoid": []}
    for i, gid in enumerate(seg["grain_id"].values):
        if seg["touches_border"].values[i]:
            continue
        b = seg["bbox"].values[i]
        lo = np.maximum(np.asarray(b[:3]) - 3, 0)
        m = lab[lo[0]:b[3] + 3, lo[1]:b[4] + 3, lo[2]:b[5] + 3] == gid
        for k in viol:
            viol[k].append(_violation(m, k == "sphere"))
    print(json.dumps({"study": "sand_violation", "fit_tol": FIT_TOL, "grains": len(viol["sphere"]),
                      **{k: np.percentile(v, [0, 10, 50, 100]).tolist() for k, v in viol.items()}}), flush=True)


def dem_study(libs, workdir, t_max, reps):
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import contextlib
    import io

    import dem_sand_speed

    from lbdem.grains import write_library

    paths = {}
    for meth, lib in libs.items():
        paths[meth] = Path(workdir) / f"sandlib_{meth}.h5"
        write_library(lib, paths[meth])
    for rep in range(reps):
        for meth in METHODS:
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                dem_sand_speed.main(["--library", str(paths[meth]), "--t-max", str(t_max), "--threads", "1"])
            r = json.loads(buf.getvalue().strip().splitlines()[-1])
            steps = max(int(r["steps"]), 1)
            print(json.dumps({"study": "dem", "method": meth, "rep": rep, "t_max": t_max, "steps": steps,
                              "wall_s": r["wall_s"], "ms_per_step": 1e3 * r["wall_s"] / steps,
                              "node_evals_per_step": r["node_evals_per_s"] * r["wall_s"] / steps,
                              "stop": r["stop"], "mean_porosity": r["mean_porosity"],
                              "contacts": r["contacts"]}), flush=True)


def pour(lib, t_max):
    """The 300-grain sand pour of ``dem_sand_speed`` with the ``lbdem`` on ``sys.path``
    (``PYTHONPATH`` picks the tree): library built into ``lib`` if missing, a short
    warm-up pour (numba caches), then the timed pour; one JSON line with CPU time."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import contextlib
    import io

    import dem_sand_speed

    import lbdem

    t0, w0 = time.process_time(), time.perf_counter()
    dem_sand_speed.library(lib)
    tl, wl = time.process_time() - t0, time.perf_counter() - w0
    with contextlib.redirect_stdout(io.StringIO()):
        dem_sand_speed.main(["--library", str(lib), "--t-max", "2e-5", "--threads", "1"])
    buf = io.StringIO()
    c0 = time.process_time()
    with contextlib.redirect_stdout(buf):
        dem_sand_speed.main(["--library", str(lib), "--t-max", str(t_max), "--threads", "1"])
    cpu = time.process_time() - c0
    r = json.loads(buf.getvalue().strip().splitlines()[-1])
    steps = max(int(r["steps"]), 1)
    print(json.dumps({"study": "pour", "lbdem": lbdem.__file__, "library_build_cpu_s": tl,
                      "library_build_wall_s": wl, "steps": steps, "wall_s": r["wall_s"], "cpu_s": cpu,
                      "cpu_ms_per_step": 1e3 * cpu / steps,
                      "node_evals_per_step": r["node_evals_per_s"] * r["wall_s"] / steps, "stop": r["stop"],
                      "mean_porosity": r["mean_porosity"], "contacts": r["contacts"]}), flush=True)


def main(argv=None):
    global METHODS
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pad", type=int, default=3, help="library padding, voxels")
    ap.add_argument("--dem", action="store_true", help="also time the 300-grain sand pour")
    ap.add_argument("--t-max", type=float, default=0.05, help="simulated time of each pour, s")
    ap.add_argument("--reps", type=int, default=1, help="interleaved repetitions of the pours")
    ap.add_argument("--workdir", default="/tmp", help="where the two libraries are written")
    ap.add_argument("--no-sphere", action="store_true", help="skip the sphere rows")
    ap.add_argument("--body-grid", action="store_true",
                    help="only the DEM body-grid rows of the spheres (the volume-shift proposal)")
    ap.add_argument("--biharmonic", action="store_true", help="only the biharmonic-refit sphere rows")
    ap.add_argument("--pour", default=None, metavar="LIB.h5",
                    help="only the sand pour with the lbdem on PYTHONPATH (library built into LIB.h5 if missing)")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated methods: fit, smooth, voxel")
    ap.add_argument("--seg-spheres", default=None, metavar="DIR",
                    help="only the segmented sphere-bed-A grains against their true spheres (synth/segment in DIR)")
    args = ap.parse_args(argv)
    METHODS = tuple(args.methods.split(","))
    if args.pour:
        pour(args.pour, args.t_max)
        return 0
    if args.biharmonic:
        biharmonic_study()
        return 0
    if args.body_grid:
        body_grid_study()
        return 0
    if args.seg_spheres:
        seg_sphere_study(args.seg_spheres)
        return 0
    if not args.no_sphere:
        sphere_study()
        ellipsoid_study()
    seg = sand_seg()
    sand_violation_study(seg)
    libs = library_study(seg, args.pad)
    if args.dem:
        dem_study(libs, args.workdir, args.t_max, args.reps)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
