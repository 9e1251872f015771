"""Tests of lbdem.segment against data_synth ground truth and exact geometry.

Accuracy targets (issue 4, default scan: sigma 1, CNR 5, cupping 10 %): porosity within
0.01, grain count within 3 %, >= 95 % of the true grains matched one-to-one with
IoU >= 0.8, median grain-volume error within 5 %, adapted Rand error <= 0.1.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lbdem.errors import InputError
from lbdem import segment as S

data_synth = pytest.importorskip("data_synth")


def _check_targets(sc):
    assert abs(sc["porosity_error"]) <= 0.01, sc
    assert abs(sc["count_error"]) <= 0.03, sc
    assert sc["matched_fraction"] >= 0.95, sc
    assert abs(sc["volume_error_median"]) <= 0.05, sc
    assert sc["adapted_rand_error"] <= 0.1, sc


@pytest.fixture(scope="module")
def bed_a():
    """sphere-bed-A at its default resolution (16 voxels per d, 92 x 92 x 160)."""
    stack, truth = data_synth.make_case("sphere-bed-A")
    seg = S.segment(stack)
    return stack, truth, seg


@pytest.fixture(scope="module")
def sand():
    """A 96^3 cube of sand-250 (20 voxels per d, no container)."""
    stack, truth = data_synth.make_case("sand-250", size=96)
    seg = S.segment(stack, areas=False)
    return stack, truth, seg


def test_sphere_bed_meets_accuracy_targets(bed_a):
    _, truth, seg = bed_a
    sc = S.score(seg, truth)
    assert sc["n_true"] > 150
    _check_targets(sc)


def test_sphere_bed_container_found(bed_a):
    stack, truth, seg = bed_a
    c = json.loads(seg.attrs["container"])
    dx = stack.attrs["voxel_size"][2]
    assert c["kind"] == "cylinder"
    cx, cy = truth.attrs["container_centre_xy"]
    assert abs(c["centre_x"] - cx) < 0.5 * dx and abs(c["centre_y"] - cy) < 0.5 * dx
    assert abs(c["r_inner"] - truth.attrs["container_inner_radius"]) < 0.5 * dx
    r_out = truth.attrs["container_inner_radius"] + truth.attrs["container_wall_thickness"]
    assert abs(c["r_outer"] - r_out) < 0.75 * dx
    lab, tl = seg["labels"].values, truth["labels"].values
    def iou(a, b):
        return (a & b).sum() / (a | b).sum()

    # a 4-voxel wall: a quarter-voxel error of each edge costs ~12 % of its IoU
    assert iou(lab == -1, tl == -1) > 0.8
    assert iou(lab == -2, tl == -2) > 0.95
    assert np.array_equal(seg["pore"].values, lab == 0)


def test_sand_cube_meets_targets_and_masks_nothing(sand):
    _, truth, seg = sand
    assert json.loads(seg.attrs["container"])["kind"] == "none"
    assert seg["labels"].values.min() == 0  # no wall, no outside in a cube
    sc = S.score(seg, truth)
    assert sc["n_true"] > 80
    _check_targets(sc)


def test_plain_otsu_is_biased_volume_threshold_is_not(sand):
    """Blur shrinks convex grains under Otsu (issue: ~0.04 porosity at 16 voxels/d)."""
    stack, truth, seg = sand
    otsu = S.segment(stack, threshold="otsu", areas=False)
    e_otsu = S.score(otsu, truth)["porosity_error"]
    e_vol = S.score(seg, truth)["porosity_error"]
    assert e_otsu > 0.015
    assert abs(e_vol) < 0.25 * e_otsu


def test_grain_table_of_a_rotated_ellipsoid():
    """Volume, centroid, principal moments and axes against the exact ellipsoid."""
    n = 64
    a, b, c = 20.0, 12.0, 7.0  # semi-axes, voxels
    ang = 0.6
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1.0]])
    c0 = np.array([31.3, 32.1, 32.7])  # x, y, z, voxels
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    p = np.stack([x - c0[0], y - c0[1], z - c0[2]], -1) @ R  # body coordinates
    lab = ((p[..., 0] / a) ** 2 + (p[..., 1] / b) ** 2 + (p[..., 2] / c) ** 2 < 1).astype(np.int32)
    dx = 1e-5
    t = S.grain_table(lab, dx)
    V = 4 / 3 * np.pi * a * b * c * dx**3
    assert t["volume"][0] == pytest.approx(V, rel=0.01)
    assert np.allclose(t["centroid"][0], c0 * dx, atol=0.05 * dx)
    mom = V / 5 * np.array([b * b + c * c, a * a + c * c, a * a + b * b]) * dx**2
    assert np.allclose(t["moments"][0], mom, rtol=0.02)  # ascending: long axis first
    ax = t["axes"][0]
    assert np.linalg.det(ax) == pytest.approx(1.0)
    assert np.allclose(np.abs(ax.T @ R), np.eye(3), atol=0.01)  # principal axes = R up to signs
    q = t["orientation"][0]
    assert np.allclose(S.quaternion_to_rotation(q), ax, atol=1e-9)
    assert t["equivalent_diameter"][0] == pytest.approx(2 * (a * b * c) ** (1 / 3) * dx, rel=0.005)
    assert not t["touches_border"][0]


def test_sphericity_of_a_digital_sphere():
    n, r = 40, 12.0
    z, y, x = np.mgrid[0:n, 0:n, 0:n] + 0.5
    lab = (((x - 20.2) ** 2 + (y - 19.7) ** 2 + (z - 20.4) ** 2) < r * r).astype(np.int32)
    t = S.grain_table(lab, 2e-6)
    assert t["sphericity"][0] == pytest.approx(1.0, abs=0.02)
    assert t["surface_area"][0] == pytest.approx(4 * np.pi * (r * 2e-6) ** 2, rel=0.03)


def test_quaternion_round_trip():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, :1])
    Rm = S.quaternion_to_rotation(q)
    assert np.allclose(S.rotation_to_quaternion(Rm), q, atol=1e-12)
    assert np.allclose(Rm @ np.swapaxes(Rm, 1, 2), np.eye(3), atol=1e-12)


def test_h_maxima_markers_match_scikit_image():
    from scipy import ndimage as ndi
    from skimage.morphology import h_maxima

    rng = np.random.default_rng(0)
    img = ndi.gaussian_filter(rng.random((40, 40, 40)).astype(np.float32), 2.0)
    img = (img - img.min()) / np.ptp(img) * 10
    mask = np.ones(img.shape, bool)
    for h in (0.5, 1.0):
        ours = S.h_maxima_markers(img, mask, h)
        ref, nref = ndi.label(h_maxima(img, h), np.ones((3, 3, 3)))
        assert ours.max() == nref
        hit = ref[ours > 0]
        assert np.unique(hit).size == nref and hit.min() > 0  # one marker per maximum


def test_seg_file_round_trip_and_layout(tmp_path, bed_a):
    import h5py

    _, _, seg = bed_a
    p = S.write_seg(seg, tmp_path / "seg.h5")
    with h5py.File(p, "r") as fh:
        assert fh["labels"].dtype == np.int32 and fh["pore"].dtype == bool
        assert tuple(fh.attrs["voxel_size"]) == tuple(seg.attrs["voxel_size"])
        for k in ("volume", "equivalent_diameter", "surface_area", "sphericity", "centroid", "moments",
                  "axes", "orientation", "bbox", "touches_border"):
            assert k in fh["grains"], k
        assert fh["grains/orientation"].shape == (seg.attrs["n_grains"], 4)
    back = S.read_seg(p)
    assert np.array_equal(back["labels"].values, seg["labels"].values)
    assert np.allclose(back["moments"].values, seg["moments"].values)
    assert json.loads(back.attrs["options"])["filter"] == "gaussian"


def test_profiles_use_the_analysis_function(bed_a):
    _, truth, seg = bed_a
    d = truth.attrs["sphere_diameter"]
    prof = S.seg_profiles(seg, grain_diameter=d)
    assert prof.attrs["mean_porosity"] == pytest.approx(seg.attrs["porosity"], abs=0.01)
    assert "porosity_r" in prof  # radial profile of a cylindrical bed
    from lbdem.analysis import porosity_profiles

    t = truth["labels"].values
    ref = porosity_profiles(t == 0, seg.attrs["voxel_size"], sample=t >= 0, grain_diameter=d)
    assert prof.attrs["mean_porosity"] == pytest.approx(ref.attrs["mean_porosity"], abs=0.01)
    assert prof.attrs["central_porosity"] == pytest.approx(ref.attrs["central_porosity"], abs=0.01)


@pytest.mark.parametrize("kind", ["uniform", "noise", "specks"])
def test_bad_input_stops_with_a_clear_message(kind):
    rng = np.random.default_rng(1)
    if kind == "uniform":
        img = np.full((32, 32, 32), 1000, np.uint16)
    elif kind == "noise":  # one phase: no bimodal histogram
        img = (20000 + 4000 * rng.normal(size=(32, 32, 32))).astype(np.uint16)
    else:  # all pore but a few bright voxels: no grain
        img = (10000 + 100 * rng.normal(size=(32, 32, 32))).astype(np.uint16)
        img[5, 5, 5] = img[20, 9, 3] = 60000
    with pytest.raises(InputError) as exc:
        S.segment(img, voxel_size=1e-5)
    assert "\n" not in str(exc.value)


def test_missing_voxel_size_and_bad_options():
    img = np.zeros((16, 16, 16), np.uint16)
    with pytest.raises(InputError, match="voxel size"):
        S.segment(img)
    from lbdem.errors import ParameterError

    with pytest.raises(ParameterError, match="filter"):
        S.segment(img, voxel_size=1e-5, filter="sharpen")


def test_cli_segment_and_errors(tmp_path, capsys):
    from lbdem.cli import main
    from lbdem.io import write_tiff

    stack, truth = data_synth.make_case("finney", size=48)
    tif = write_tiff(tmp_path / "s.tif", stack.values, stack.attrs["voxel_size"])
    out = tmp_path / "seg.h5"
    prof = tmp_path / "prof.nc"
    assert main(["segment", str(tif), "--out", str(out), "--profiles", str(prof), "--quiet"]) == 0
    seg = S.read_seg(out)
    assert abs(seg.attrs["porosity"] - truth.attrs["porosity"]) < 0.01
    assert prof.exists()
    np.save(tmp_path / "u.npy", np.full((16, 16, 16), 7, np.uint16))
    assert main(["segment", str(tmp_path / "u.npy"), "--voxel-size", "1e-5", "--out",
                 str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("lbdem segment: error:")
    assert not (tmp_path / "x.h5").exists()
