"""Tests of lbdem.grains: level sets, surface nodes, body frame, library.h5 round trip."""

from __future__ import annotations

import numpy as np
import pytest

from lbdem import grains as G
from lbdem.errors import InputError
from lbdem.segment import seg_from_labels

DX = 1e-5


def _ellipsoid_labels(n=56, axes=(16.0, 10.0, 6.0), ang=0.5, centre=(27.6, 28.3, 28.1)):
    a, b, c = axes
    R = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1.0, 0], [-np.sin(ang), 0, np.cos(ang)]])
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    p = np.stack([x - centre[0], y - centre[1], z - centre[2]], -1) @ R
    lab = ((p[..., 0] / a) ** 2 + (p[..., 1] / b) ** 2 + (p[..., 2] / c) ** 2 < 1).astype(np.int32)
    return lab, R


@pytest.fixture(scope="module")
def ellipsoid_lib():
    lab, R = _ellipsoid_labels()
    seg = seg_from_labels(lab, DX)
    return G.build_library(seg, nodes=300), R


def test_sdf_is_a_distance_negative_inside():
    m = np.zeros((30, 30, 30), bool)
    z, y, x = np.mgrid[0:30, 0:30, 0:30] + 0.5
    r = np.sqrt((x - 15) ** 2 + (y - 15) ** 2 + (z - 15) ** 2)
    m[r < 9] = True
    sdf = G.signed_distance(m, (DX, DX, DX))
    assert sdf.dtype == np.float32
    assert (sdf[m] < 0).all() and (sdf[~m] > 0).all()
    # away from the surface it is the distance to the sphere of radius 9, within half a voxel
    far = np.abs(r - 9) > 1.5
    assert np.allclose(sdf[far], (r[far] - 9) * DX, atol=0.6 * DX)


def test_nodes_lie_on_the_surface_in_the_body_frame(ellipsoid_lib):
    lib, R = ellipsoid_lib
    assert len(lib) == 1
    g = lib[0]
    assert g.nodes.shape == (300, 3)
    # nodes map back onto the zero level of the sdf (within a fifth of a voxel)
    assert np.abs(g.sdf_at(g.to_lab(g.nodes))).max() < 0.2 * DX
    # body axes in ascending moment order: longest extent along body x
    ext = np.abs(g.nodes).max(axis=0) / DX
    assert ext[0] == pytest.approx(16.0, abs=1.0)
    assert ext[1] == pytest.approx(10.0, abs=1.0)
    assert ext[2] == pytest.approx(6.0, abs=1.0)
    assert np.allclose(g.nodes.mean(axis=0), 0, atol=0.5 * DX)
    # right-handed principal frame, aligned with the exact rotation up to axis signs
    assert np.linalg.det(g.axes) == pytest.approx(1.0)
    assert np.allclose(np.abs(g.axes.T @ R), np.eye(3), atol=0.02)


def test_nodes_are_evenly_spread(ellipsoid_lib):
    lib, _ = ellipsoid_lib
    p = lib[0].nodes
    d = np.sqrt(((p[:, None] - p[None]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    nn = d.min(axis=1)
    # farthest-point sampling: nearest-neighbour distances within a factor 2.5 of each other
    assert nn.max() / nn.min() < 2.5


def test_mass_properties_match_the_exact_ellipsoid(ellipsoid_lib):
    lib, _ = ellipsoid_lib
    g = lib[0]
    a, b, c = (16.0 * DX, 10.0 * DX, 6.0 * DX)
    V = 4 / 3 * np.pi * a * b * c
    assert g.volume == pytest.approx(V, rel=0.01)
    mom = V / 5 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    assert np.allclose(g.moments, mom, rtol=0.02)
    assert np.allclose(g.centroid, np.array([27.6, 28.3, 28.1]) * DX, atol=0.05 * DX)
    d = lib.distributions
    assert d["elongation"][0] == pytest.approx(10 / 16, rel=0.03)
    assert d["flatness"][0] == pytest.approx(6 / 10, rel=0.03)
    assert lib.attrs["d50"] == pytest.approx(2 * (a * b * c) ** (1 / 3), rel=0.01)


def test_library_round_trip(tmp_path, ellipsoid_lib):
    import h5py

    lib, _ = ellipsoid_lib
    p = G.write_library(lib, tmp_path / "library.h5")
    with h5py.File(p, "r") as fh:
        grp = fh["grains"][str(lib[0].id)]
        for k in ("mask", "sdf", "origin", "spacing", "nodes", "volume", "centroid", "moments",
                  "orientation"):
            assert k in grp, k
        assert grp["mask"].dtype == bool and grp["sdf"].dtype == np.float32
        assert tuple(fh.attrs["voxel_size"]) == (DX, DX, DX)
    back = G.read_library(p)
    g0, g1 = lib[0], back[0]
    for k in ("mask", "sdf", "origin", "spacing", "nodes", "centroid", "moments", "orientation"):
        assert np.array_equal(np.asarray(g0[k]), np.asarray(g1[k])), k
    assert g1.volume == g0.volume and back.voxel_size == lib.voxel_size
    assert back.attrs["d50"] == pytest.approx(lib.attrs["d50"])
    with pytest.raises(InputError, match="not an lbdem grain library"):
        with h5py.File(tmp_path / "other.h5", "w") as fh:
            fh["x"] = 1
        G.read_library(tmp_path / "other.h5")
    with pytest.raises(InputError, match="no such grain library"):
        G.read_library(tmp_path / "missing.h5")


def test_dem_reads_the_library(ellipsoid_lib):
    """The DEM's body-frame level set of the grain is the ellipsoid (16, 10, 6) voxels."""
    from lbdem.dem import bodies

    lib, _ = ellipsoid_lib
    shape = bodies.LevelSetShape.from_library_grain(lib[0])  # checks moments against the sdf
    a, b, c = 16.0 * DX, 10.0 * DX, 6.0 * DX
    V = 4.0 / 3.0 * np.pi * a * b * c
    assert shape.volume == pytest.approx(V, rel=0.01)
    # principal moments per unit density of a solid ellipsoid, ascending: V/5 (b^2 + c^2), ...
    assert shape.moments == pytest.approx(V / 5 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]),
                                          rel=0.02)
    # the resampled body-frame sdf: its solid has the ellipsoid's volume ...
    h = shape.spacing[0]
    assert np.count_nonzero(shape.sdf < 0) * h**3 == pytest.approx(V, rel=0.05)
    # ... and its longest extent along body x, shortest along body z (ascending moments)
    z, y, x = np.nonzero(shape.sdf < 0)
    ext = np.array([np.ptp(x), np.ptp(y), np.ptp(z)]) * h / 2
    assert ext == pytest.approx([a, b, c], abs=1.0 * DX)


def test_exclude_border_and_origin():
    lab = np.zeros((40, 40, 40), np.int32)
    z, y, x = np.mgrid[0:40, 0:40, 0:40] + 0.5
    lab[(x - 20) ** 2 + (y - 20) ** 2 + (z - 20) ** 2 < 36] = 1
    lab[(x - 2) ** 2 + (y - 20) ** 2 + (z - 20) ** 2 < 36] = 2  # cut by the x = 0 face
    seg = seg_from_labels(lab, DX)
    full = G.build_library(seg, nodes=50)
    assert [g.id for g in full] == [1, 2]
    inner = G.build_library(seg, nodes=50, exclude_border=True)
    assert [g.id for g in inner] == [1]
    g = inner[0]
    # the grid's first voxel centre, and the mask placed where the grain is in the image
    k = np.argwhere(g.mask)[0]  # z, y, x index in the grid
    lab_pos = g.origin + k[::-1] * DX
    iz, iy, ix = np.round((lab_pos[::-1]) / DX - 0.5).astype(int)
    assert lab[iz, iy, ix] == 1
    only_border = np.where(lab == 2, 2, 0).astype(np.int32)
    with pytest.raises(InputError, match="no grain left"):
        G.build_library(seg_from_labels(only_border, DX), exclude_border=True)


def test_cli_grains(tmp_path):
    from lbdem.cli import main
    from lbdem.segment import write_seg

    lab, _ = _ellipsoid_labels()
    write_seg(seg_from_labels(lab, DX), tmp_path / "seg.h5")
    out = tmp_path / "library.h5"
    assert main(["grains", str(tmp_path / "seg.h5"), "--out", str(out), "--nodes", "64", "--quiet"]) == 0
    lib = G.read_library(out)
    assert len(lib) == 1 and lib[0].nodes.shape == (64, 3)
    assert main(["grains", str(tmp_path / "nope.h5"), "--out", str(out)]) == 2


# --------------------------------------------------------------------------- smooth level sets
def _sphere(n=40, R=8.3, centre=(20.2, 19.9, 20.4)):
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    r = np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2)
    return r < R, r - R


def _polyhedron(n=40, seed=3):
    """A random convex polyhedral grain: 14 random half-spaces 6-9 voxels from the centre."""
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(14, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    off = rng.uniform(6.0, 9.0, 14)
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    p = np.stack([x, y, z], -1) - n / 2
    return ((p @ nrm.T) < off).all(axis=-1)


def _volume_inside(sdf, sub=8):
    """Voxels enclosed by the level set's zero surface (the interpolating cubic spline
    of the samples, unbiased on curved surfaces: what ``signed_distance`` keeps),
    counted on sub^3 samples per voxel where the surface may pass."""
    return G.level_set_volume(sdf, sub)


def test_trilinear_volume_skips_only_voxels_wholly_on_one_side():
    """The boundary-voxel sampling counts exactly what sampling every voxel counts, for
    the trilinear interpolant and for the cubic spline."""
    from scipy.ndimage import map_coordinates

    m, d = _sphere(n=20, R=5.0, centre=(10.2, 9.9, 10.4))
    sdf = G.signed_distance(m, (1.0, 1.0, 1.0)).astype(np.float64)
    for sub in (3, 4):
        ax = [(np.arange(sub * n) + 0.5) / sub - 0.5 for n in sdf.shape]
        c = np.stack(np.meshgrid(*ax, indexing="ij")).reshape(3, -1)
        full = np.count_nonzero(map_coordinates(sdf, c, order=1, mode="nearest") < 0) / sub**3
        assert G.trilinear_volume(sdf, sub) == full
        full3 = np.count_nonzero(map_coordinates(sdf, c, order=3, mode="mirror") < 0) / sub**3
        assert G.level_set_volume(sdf, sub) == full3


@pytest.mark.parametrize("R", [4.0, 8.3])
def test_level_set_volume_is_unbiased_where_the_trilinear_solid_is_not(R):
    """Of the exact distance to a sphere, the cubic spline's solid is the ball within
    0.1 %; the trilinear interpolant's is smaller by the analytic second-order bias
    (the interpolant exceeds the distance by h^2 / 12 lap(phi) = h^2 / (6 R) on average:
    a volume fraction h^2 / (2 R^2), 3.1 % at R = 4) to within 0.1 %."""
    n = int(2 * R + 10)
    _, d = _sphere(n=n, R=R, centre=(n / 2 + 0.2, n / 2 - 0.1, n / 2 + 0.37))
    ball = 4 / 3 * np.pi * R**3
    assert G.level_set_volume(d) == pytest.approx(ball, rel=1e-3)
    assert G.trilinear_volume(d, 8) == pytest.approx(ball * (1 - 0.5 / R**2), rel=1e-3)


def test_trilinear_level_shift_restores_the_volume_a_trilinear_reader_loses():
    """The shift that gives the trilinear solid a sphere's volume is the analytic
    h^2 / (6 R); a level set whose trilinear solid holds the volume already (a box on
    the grid) is left as it is."""
    R = 6.0
    _, d = _sphere(n=26, R=R, centre=(13.2, 12.9, 13.37))
    ball = 4 / 3 * np.pi * R**3
    c = G.trilinear_level_shift(d, ball, 0.1)
    assert c == pytest.approx(1 / (6 * R), rel=0.03)
    assert G.trilinear_volume(d - c) == pytest.approx(ball, rel=1e-4)  # the same 6^3 samples
    z, y, x = np.mgrid[0:16, 0:16, 0:16].astype(float)
    box = np.maximum.reduce([np.abs(x - 8) - 4, np.abs(y - 8) - 3, np.abs(z - 8) - 2])  # faces on nodes
    assert G.trilinear_volume(box) == 8 * 6 * 4
    assert G.trilinear_level_shift(box, 8 * 6 * 4, 0.1) == 0.0
    assert G.trilinear_level_shift(d, 2 * ball, 0.1) == 0.1  # clipped


def test_smooth_sdf_is_the_distance_to_a_sphere():
    m, d_true = _sphere()
    band = np.abs(d_true) < 5
    err = {}
    for meth in ("smooth", "voxel"):  # the smoothed mask (no shape fit: see the fit tests below)
        e = G.signed_distance(m, (DX, DX, DX), meth, fit_tol=0) / DX - d_true
        err[meth] = (e[band].mean(), np.sqrt((e[band] ** 2).mean()), np.abs(e[band]).max())
        if meth == "smooth":  # far from the surface too (sparser foot points there)
            assert np.abs(e).max() < 0.45 and np.sqrt((e**2).mean()) < 0.1
    mean, rms, mx = err["smooth"]
    # unbiased to 0.05 voxel; the rms and largest errors are set by the mask itself (a
    # voxelised sphere's faces lie up to half a voxel off the sphere at its poles)
    assert abs(mean) < 0.05
    assert rms < 0.1 and mx < 0.45
    assert rms < 0.5 * err["voxel"][1]


@pytest.mark.parametrize("shape", ["ellipsoid", "polyhedron"])
def test_smooth_sdf_keeps_the_volume(shape):
    if shape == "ellipsoid":
        m = _ellipsoid_labels(n=48, axes=(14.0, 9.0, 6.0), centre=(23.6, 24.3, 24.1))[0].astype(bool)
        a, b, c = 14.0, 9.0, 6.0
        exact = 4 / 3 * np.pi * a * b * c
    else:
        m = _polyhedron()
        exact = None
    sdf = G.signed_distance(m, (DX, DX, DX))
    nvox = np.count_nonzero(m)
    assert np.count_nonzero(sdf < 0) == pytest.approx(nvox, rel=0.01)
    assert _volume_inside(sdf) == pytest.approx(nvox, rel=0.01)
    if exact is not None:
        assert _volume_inside(sdf) == pytest.approx(exact, rel=0.01)


def _exterior_bound(f, spacing):
    """Largest and 99th-percentile per-cell bound of |grad| of the trilinear interpolant
    (as bodies._trilinear_lipschitz) over the cells with a corner >= 0 (every path from
    a point outside to the surface runs through these)."""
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
    return np.sqrt(tot[cmax >= 0].max()), np.sqrt(np.percentile(tot[cmax >= 0], 99))


def test_smooth_sdf_lipschitz_bound_the_contact_search_uses():
    """|grad| ~ 1 outside the grain: on the library grid, and as the DEM contact search
    bounds it (bodies._trilinear_lipschitz of the resampled body-frame level set)."""
    from lbdem.dem import bodies

    lab, _ = _ellipsoid_labels(n=60, axes=(14.0, 9.0, 6.0), centre=(29.6, 30.3, 30.1))
    seg = seg_from_labels(lab, DX)
    lab_ext, dem = {}, {}
    for meth in ("smooth", "voxel"):
        # default pad 3: the library grid is grown to hold the rotated body grid
        g = G.build_library(seg, nodes=200, sdf_method=meth)[0]
        lab_ext[meth] = _exterior_bound(g.sdf.astype(float), g.spacing)
        s = bodies.LevelSetShape.from_library_grain(g)
        dem[meth] = bodies._trilinear_lipschitz(np.asarray(s.sdf, float), s.spacing)
    assert lab_ext["voxel"][0] == pytest.approx(np.sqrt(3), rel=1e-3)  # the voxel corners
    assert lab_ext["smooth"][0] < 1.3 and lab_ext["smooth"][1] < 1.15
    assert dem["smooth"] < 1.3 and dem["smooth"] < dem["voxel"] - 0.08


def test_library_grid_holds_the_rotated_body_grid():
    """Every point of the DEM's body-frame grid (nodes' box + BODY_GRID_PAD voxels,
    rotated) falls inside the grain's lab grid, so the DEM never extends the sdf by
    "nearest value + distance"; the extra padding leaves the sdf near the grain as it is."""
    from lbdem.dem import bodies

    ang = 0.7  # a tilted elongated grain: its rotated body box sticks out of bbox + 3
    lab, _ = _ellipsoid_labels(n=64, axes=(16.0, 7.0, 5.0), ang=ang, centre=(31.6, 32.3, 32.1))
    g = G.build_library(seg_from_labels(lab, DX), nodes=200, pad=3)[0]
    s = bodies.LevelSetShape.from_library_grain(g)
    nz, ny, nx = s.sdf.shape
    h = s.spacing[0]
    Z, Y, X = np.meshgrid(*(s.origin[2 - a] + h * np.arange(m) for a, m in enumerate((nz, ny, nx))),
                          indexing="ij")
    pl = g.to_lab(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1))
    c = (pl[:, ::-1] - g.origin[::-1]) / g.spacing
    assert np.all(c >= 0) and np.all(c <= np.array(g.sdf.shape) - 1)
    bb = np.argwhere(lab == 1)
    assert np.any(np.array(g.sdf.shape) > bb.max(axis=0) - bb.min(axis=0) + 1 + 6)  # grown past bbox + 3
    # the same grain on its bare bbox + 3 grid: same distances where both grids are
    small = G.signed_distance(np.pad(lab[bb.min(0)[0]:bb.max(0)[0] + 1, bb.min(0)[1]:bb.max(0)[1] + 1,
                                         bb.min(0)[2]:bb.max(0)[2] + 1] == 1, 3), (DX, DX, DX))
    o = np.round((g.origin[::-1] / DX - 0.5) - (bb.min(axis=0) - 3)).astype(int)  # grid offset, z y x
    sub = g.sdf[-o[0]:-o[0] + small.shape[0], -o[1]:-o[1] + small.shape[1], -o[2]:-o[2] + small.shape[2]]
    near = np.abs(small) < 2 * DX
    assert np.abs(sub[near] - small[near]).max() < 0.02 * DX


def test_lipschitz_bound_counts_only_cells_the_contact_search_crosses():
    """bodies._trilinear_lipschitz bounds |grad| over cells with a corner >= 0: a level
    set whose interior is 3x steeper (a medial-axis kink would be the same) keeps the
    exterior bound ~1, and a cell with a corner >= 0 counts whatever its other corners."""
    from lbdem.dem import bodies

    n = 24
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    r = np.sqrt((x - 12.1) ** 2 + (y - 11.8) ** 2 + (z - 12.3) ** 2)
    f = np.where(r < 6, 3 * (r - 6), r - 6)
    L = bodies._trilinear_lipschitz(f, (1.0, 1.0, 1.0))
    assert 1.0 <= L < 1.25 * 3  # the surface cells mix the two slopes
    # the exact distance to a sphere: the per-cell edge bound overestimates it by ~h / r
    assert bodies._trilinear_lipschitz(r - 6, (1.0, 1.0, 1.0)) < 1.15
    f2 = np.where(r < 6, 3 * (r - 6), r - 6)
    f2[r < 4] = -50.0  # far inside: a cliff no path from outside crosses
    assert bodies._trilinear_lipschitz(f2, (1.0, 1.0, 1.0)) == pytest.approx(L)
    assert bodies._trilinear_lipschitz(-np.ones((4, 4, 4)), (1.0, 1.0, 1.0)) == 1.0


def test_cubic_upsampling_matches_ndimage_zoom():
    from scipy import ndimage as ndi

    g = np.random.default_rng(0).random((7, 9, 5))
    for up in (1, 2, 4):
        fs = tuple(up * (np.array(g.shape) - 1) + 1)
        ref = ndi.zoom(g, [a / b for a, b in zip(fs, g.shape)], order=3, mode="mirror", grid_mode=False)
        assert np.abs(G._upsample_cubic(g, up) - ref).max() < 1e-6


def test_sdf_method_is_checked():
    from lbdem.errors import ParameterError

    with pytest.raises(ParameterError, match="sdf_method"):
        G.signed_distance(np.ones((3, 3, 3), bool), (DX, DX, DX), "spline")


# --------------------------------------------------------------------------- shape fit
@pytest.mark.parametrize("R", [4.0, 6.0, 8.3, 12.7])
def test_fitted_sdf_is_the_true_distance_to_a_voxelised_sphere(R):
    """A voxelised sphere (centre off the grid) is recognised as one, and its level set is
    the true distance within 0.05 voxel (measured 0.020 / 0.013 / 0.007 / 0.004 at R = 4 /
    6 / 8.3 / 12.7), with |grad| ~ 1 (the trilinear cell bound of the exact distance,
    1 + O(h / R)); the level set's volume is the fitted sphere's (within 0.5 % of
    4/3 pi R^3) and the voxel count's within 1 %; the smoothed mask alone is 0.2-0.35
    voxel off at the poles."""
    n = int(2 * R + 12)
    m, d_true = _sphere(n=n, R=R, centre=(n / 2 + 0.2, n / 2 - 0.1, n / 2 + 0.37))
    band = np.abs(d_true) < 3
    phi, kind = G.signed_distance(m, (DX, DX, DX), return_kind=True)
    assert kind == "sphere"
    e = phi / DX - d_true
    assert np.abs(e[band]).max() < 0.05
    assert np.abs(e).max() < 0.05  # the whole grid: an exact distance
    e0 = G.signed_distance(m, (DX, DX, DX), fit_tol=0) / DX - d_true
    assert np.abs(e0[band]).max() > 3 * np.abs(e[band]).max()
    assert _volume_inside(phi / DX) == pytest.approx(np.count_nonzero(m), rel=0.01)
    assert _volume_inside(phi / DX) == pytest.approx(4 / 3 * np.pi * R**3, rel=0.005)
    assert _exterior_bound(phi.astype(float), (DX, DX, DX))[0] < 1 + 0.9 / R


def test_fitted_ellipsoid_and_its_exact_distance():
    """A voxelised tilted ellipsoid: recognised, semi-axes within 0.05 voxel of the exact
    ones, the distance kernel against a dense sampling of the surface, volume kept."""
    from scipy.spatial import cKDTree

    axes, cen = (14.0, 9.0, 6.0), (23.6, 24.3, 24.1)
    lab, R = _ellipsoid_labels(n=48, axes=axes, centre=cen)
    m = lab.astype(bool)
    phi, kind = G.signed_distance(m, (DX, DX, DX), return_kind=True)
    assert kind == "ellipsoid"
    assert _volume_inside(phi) == pytest.approx(np.count_nonzero(m), rel=0.01)
    assert _volume_inside(phi) == pytest.approx(4 / 3 * np.pi * np.prod(axes), rel=0.01)
    # the fit: P in voxel units relative to the moment centre (as _quadric_signed_distance)
    from scipy import ndimage as ndi

    band = ndi.binary_dilation(m, iterations=2) & ~ndi.binary_erosion(m, iterations=2)
    idx = np.nonzero(band)
    X = np.argwhere(m).astype(float)
    c0 = X.mean(axis=0)
    cov = np.cov((X - c0).T, bias=True) + np.eye(3) / 12
    c, V, a, viol = G._fit_quadric(np.stack(idx, 1) - c0, np.where(m[idx], -1.0, 1.0), cov, False)
    assert np.allclose(np.sort(a), np.sort(axes), atol=0.05)
    assert np.allclose(c + c0 + 0.5, np.array(cen)[::-1], atol=0.05)  # (z, y, x) voxel centres at i + 0.5
    assert viol < 0.01
    # the kernel: points 1-3 units off the exact ellipsoid against 2e6 surface samples
    rng = np.random.default_rng(1)
    u, v = np.meshgrid(np.linspace(0, np.pi, 1000), np.linspace(0, 2 * np.pi, 2000, endpoint=False), indexing="ij")
    S = np.stack([14 * np.sin(u) * np.cos(v), 9 * np.sin(u) * np.sin(v), 6 * np.cos(u)], -1).reshape(-1, 3)
    p = rng.normal(size=(400, 3))
    p *= (np.array([14.0, 9.0, 6.0]) / np.linalg.norm(p / [14.0, 9.0, 6.0], axis=1)[:, None])  # on the surface
    p += rng.normal(size=(400, 3)) * 2.0
    d_ref = cKDTree(S).query(p)[0] * np.where(((p / [14.0, 9.0, 6.0]) ** 2).sum(1) < 1, -1, 1)
    far = np.abs(d_ref) > 0.5
    d = G._ellipsoid_distance(np.ascontiguousarray(p), np.array([14.0, 9.0, 6.0]))
    assert np.abs(d[far] - d_ref[far]).max() < 0.01


def test_shape_fit_leaves_other_grains_to_the_smoothed_mask():
    """A polyhedral grain and an ellipsoid with a flat cut are not taken for an ellipsoid
    (the voxel centres lie too deep on the wrong side of the best one)."""
    assert G.signed_distance(_polyhedron(), (DX, DX, DX), return_kind=True)[1] == "smooth"
    lab, _ = _ellipsoid_labels(n=48, axes=(14.0, 9.0, 6.0), centre=(23.6, 24.3, 24.1))
    m = lab.astype(bool)
    m[:, :, :22] = False  # cut off ~40 % along x
    assert G.signed_distance(m, (DX, DX, DX), return_kind=True)[1] == "smooth"
    with pytest.raises(G.ParameterError, match="fit_tol"):
        G.signed_distance(m, (DX, DX, DX), fit_tol=-1)


def test_shape_fit_of_a_noisy_sphere_is_closer_to_the_truth():
    """A sphere whose surface voxels are flipped at random (as segmentation noise does):
    still a sphere, and its distance far closer to the true one than the smoothed mask's."""
    R = 8.0
    m, d_true = _sphere(n=32, R=R, centre=(16.2, 15.9, 16.4))
    rng = np.random.default_rng(2)
    flip = (np.abs(d_true) < 0.6) & (rng.random(m.shape) < 0.15)
    m = m ^ flip
    band = np.abs(d_true) < 3
    phi, kind = G.signed_distance(m, (DX, DX, DX), return_kind=True)
    assert kind == "sphere"
    e = phi / DX - d_true
    e0 = G.signed_distance(m, (DX, DX, DX), fit_tol=0) / DX - d_true
    rms = lambda x: np.sqrt((x[band] ** 2).mean())  # noqa: E731
    assert rms(e) < 0.1 and rms(e) < 0.5 * rms(e0)


def test_cli_fit_tol_default_is_the_library_default():
    import argparse

    from lbdem.commands import grains as cmd

    p = argparse.ArgumentParser()
    cmd.add_arguments(p)
    assert p.parse_args(["seg.h5", "--out", "x.h5"]).fit_tol == G.FIT_TOL
