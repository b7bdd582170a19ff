"""Tests of the synthetic IVC CT phantoms (ivccommon.imaging.phantom)."""

from __future__ import annotations

import importlib.util
import json
import math
import time

import numpy as np
import pytest
from scipy import ndimage

from ivccommon.errors import InvalidInputError
from ivccommon.imaging.phantom import (
    ANATOMIES,
    RESOLUTIONS,
    TISSUE_LABELS,
    Phantom,
    PhantomInfo,
    make_phantom,
    write_phantom,
)

HAVE_IO = importlib.util.find_spec("ivccommon.imaging.io") is not None
CONNECTIVITY_26 = np.ones((3, 3, 3), bool)
_CACHE: dict[tuple[str, str], tuple[Phantom, float]] = {}


def _phantom(anatomy: str, resolution: str = "patient") -> Phantom:
    """Default phantoms are built once per test session (they are immutable)."""
    key = (anatomy, resolution)
    if key not in _CACHE:
        start = time.perf_counter()
        phantom = make_phantom(anatomy, resolution)
        _CACHE[key] = (phantom, time.perf_counter() - start)
    return _CACHE[key][0]


def _sampling(phantom: Phantom) -> tuple[float, float, float]:
    """Voxel size in array-axis order (k, j, i) for scipy.ndimage."""
    di, dj, dk = phantom.ct.spacing_mm
    return dk, dj, di


def _voxel(phantom: Phantom, point_mm: list[float]) -> tuple[int, int, int]:
    i, j, k = np.rint(phantom.ct.world_to_index(np.asarray(point_mm))).astype(int)
    return int(k), int(j), int(i)


def _k_of(phantom: Phantom, z_mm: float) -> int:
    return int(np.rint(phantom.ct.world_to_index(np.array([0.0, 0.0, z_mm]))[2]))


def _tissue(phantom: Phantom, *names: str) -> np.ndarray:
    assert phantom.tissue is not None
    return np.isin(phantom.tissue.array, [TISSUE_LABELS[n] for n in names])


# ----------------------------------------------------------------------------------------------
# Geometry of the grid
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("anatomy", ANATOMIES)
def test_shape_spacing_and_types(anatomy: str) -> None:
    p = _phantom(anatomy)
    info = p.info
    assert p.ct.spacing_mm == pytest.approx(RESOLUTIONS["patient"]) == info.spacing_mm
    assert p.ct.array.dtype == np.int16
    assert p.truth.array.dtype == np.uint8
    assert set(np.unique(p.truth.array)) == {0, 1}
    assert p.truth.same_geometry(p.ct)
    assert p.tissue is not None and p.tissue.same_geometry(p.ct)
    assert np.allclose(p.ct.direction, np.eye(3))
    assert p.ct.shape_ijk == tuple(info.shape_ijk)
    assert p.ct.array.shape == tuple(reversed(info.shape_ijk))
    # field of view about 170 x 120 x 160 mm
    extent = np.asarray(info.shape_ijk) * np.asarray(info.spacing_mm)
    assert extent == pytest.approx([170.0, 120.0, 160.0], abs=2.0)
    assert 2.0e6 <= p.ct.array.size <= 3.5e6
    assert np.allclose(p.ct.origin_mm, info.origin_mm)
    count = int(np.count_nonzero(p.truth.array))
    assert info.truth_voxel_count == count
    assert info.truth_volume_mm3 == pytest.approx(count * p.ct.voxel_volume_mm3, rel=1e-6)
    assert info.truth_volume_mm3 == pytest.approx(p.truth.foreground_volume_mm3, rel=1e-6)
    # the confluence lies inside the field of view, with the renal veins above it
    assert info.levels["fov_bottom"] < info.levels["iliac_confluence"] < info.levels["lowest_renal_vein"]
    assert info.levels["lowest_renal_vein"] < info.levels["fov_top"]


def test_patient_resolution_builds_in_seconds() -> None:
    _phantom("idealized")
    assert _CACHE[("idealized", "patient")][1] < 20.0


# ----------------------------------------------------------------------------------------------
# Truth topology, seeds and clearances
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("anatomy", ANATOMIES)
def test_truth_is_one_26_connected_component(anatomy: str) -> None:
    _, n = ndimage.label(_phantom(anatomy).truth.array, structure=CONNECTIVITY_26)
    assert n == 1


@pytest.mark.parametrize("anatomy", ANATOMIES)
def test_seeds_lie_at_least_3_mm_inside_the_lumen(anatomy: str) -> None:
    p = _phantom(anatomy)
    expected = {"ivc_infrarenal", "ivc_suprarenal", "iliac_left", "iliac_right", "renal_left", "renal_right"}
    if anatomy == "duplicated":
        expected.add("ivc_left_infrarenal")
    assert expected <= set(p.info.seeds)
    depth = ndimage.distance_transform_edt(p.truth.array, sampling=_sampling(p))
    for name, point in p.info.seeds.items():
        kji = _voxel(p, point)
        assert p.truth.array[kji] == 1, name
        assert depth[kji] >= 3.0, (name, float(depth[kji]))
        assert p.info.seed_depths_mm[name] >= 3.5, name
    for name, point in p.info.non_venous_points.items():
        assert p.truth.array[_voxel(p, point)] == 0, name


@pytest.mark.parametrize("anatomy", ANATOMIES)
def test_veins_stay_4_mm_from_arteries_and_bone(anatomy: str) -> None:
    p = _phantom(anatomy)
    veins = p.truth.array.astype(bool)
    for names in (("artery",), ("cortical_bone", "cancellous_bone")):
        mask = _tissue(p, *names)
        assert mask.any()
        distance = ndimage.distance_transform_edt(~mask, sampling=_sampling(p))
        assert float(distance[veins].min()) >= 4.0, names


@pytest.mark.parametrize("anatomy", ANATOMIES)
def test_veins_leave_the_volume_only_where_intended(anatomy: str) -> None:
    p = _phantom(anatomy)
    t = p.truth.array.astype(bool)
    z = p.ct.origin_mm[2] + np.arange(t.shape[0]) * p.ct.spacing_mm[2]
    levels = p.info.levels
    renal_zone = (z > min(levels["renal_left"], levels["renal_right"]) - 25) & (
        z < max(levels["renal_left"], levels["renal_right"]) + 25)
    assert not t[:, 0, :].any() and not t[:, -1, :].any()  # anterior / posterior faces
    for face in (t[:, :, 0], t[:, :, -1]):  # right / left faces: one renal vein each
        rows = np.nonzero(face.any(axis=1))[0]
        assert rows.size and renal_zone[rows].all()
        assert ndimage.label(face)[1] == 1
    assert ndimage.label(t[-1])[1] == 1  # suprarenal IVC at the top
    assert ndimage.label(t[0])[1] == 2  # two common iliac veins at the bottom


# ----------------------------------------------------------------------------------------------
# Intensities and dimensions
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("anatomy", ANATOMIES)
def test_hu_statistics(anatomy: str) -> None:
    p = _phantom(anatomy)
    ct = p.ct.array
    lumen = ndimage.binary_erosion(p.truth.array.astype(bool), iterations=2)
    assert 160 <= np.median(ct[lumen]) <= 200
    tissue = ndimage.binary_erosion(_tissue(p, "soft_tissue"), iterations=2)
    assert abs(np.median(ct[tissue]) - p.info.hu.soft_tissue) <= 5
    assert abs(np.std(ct[tissue]) - p.info.noise_hu) <= 3
    aorta = ndimage.binary_erosion(_tissue(p, "artery"), iterations=2)
    assert 180 <= np.median(ct[aorta]) <= 220
    bone = ndimage.binary_erosion(_tissue(p, "cancellous_bone"), iterations=2)
    assert np.median(ct[bone]) > 250
    fat = ndimage.binary_erosion(_tissue(p, "fat"), iterations=2)
    assert np.median(ct[fat]) < -80


def test_infrarenal_ivc_cross_section_and_lordotic_bow() -> None:
    p = _phantom("idealized")
    info = p.info
    d = info.dimensions
    assert 14 <= d.ivc_major_axis_mm <= 33 and d.ivc_minor_axis_mm < d.ivc_major_axis_mm
    di, dj, _ = p.ct.spacing_mm
    x = p.ct.origin_mm[0] + np.arange(p.ct.array.shape[2]) * di
    centroids = []
    for z in (12.0, 42.0, 72.0):
        sl = p.truth.array[_k_of(p, z)].astype(bool)
        sl[:, x > 0] = False  # the IVC only
        rows, cols = np.nonzero(sl)
        # the area of the ellipse with the nominal axes, within a few per cent
        assert rows.size * di * dj == pytest.approx(math.pi * d.ivc_major_axis_mm * d.ivc_minor_axis_mm / 4,
                                                    rel=0.04)
        assert (np.ptp(cols) + 1) * di == pytest.approx(d.ivc_major_axis_mm, abs=1.8)
        assert (np.ptp(rows) + 1) * dj == pytest.approx(d.ivc_minor_axis_mm, abs=1.8)
        centroids.append(p.ct.origin_mm[1] + rows.mean() * dj)
    # the IVC bows anteriorly (-y) between the confluence and the renal veins
    assert centroids[1] < 0.5 * (centroids[0] + centroids[2]) - 3.0
    assert 5.0 <= d.ivc_lordotic_bow_mm <= 9.0


def test_levels_and_infrarenal_lengths() -> None:
    normal, retro = _phantom("idealized").info, _phantom("retroaortic").info
    assert 75 <= normal.infrarenal_length_mm <= 100
    assert normal.levels["renal_right"] >= normal.levels["renal_left"]
    assert retro.infrarenal_length_mm <= normal.infrarenal_length_mm - 15
    assert 25 <= retro.levels["renal_right"] - retro.levels["renal_left_retroaortic"] <= 30
    circ = _phantom("circumaortic").info
    assert circ.levels["renal_left_retroaortic"] < circ.levels["renal_left_preaortic"]
    assert circ.infrarenal_length_mm <= normal.infrarenal_length_mm - 15
    for info in (normal, retro, circ):
        edge = info.levels["lowest_renal_vein_inferior_edge"] - info.levels["iliac_confluence"]
        assert info.infrarenal_length_mm == pytest.approx(edge)


def test_variant_topology() -> None:
    # left-sided: the infrarenal IVC is left of the aorta, the suprarenal IVC right of it
    left = _phantom("left-sided").info
    aorta_x = left.non_venous_points["aorta"][0]
    assert left.seeds["ivc_infrarenal"][0] > aorta_x + 20
    assert left.seeds["ivc_suprarenal"][0] < aorta_x - 20
    # duplicated: two infrarenal IVCs on either side of the aorta, separate below the renals
    dup = _phantom("duplicated")
    xr, xl = dup.info.seeds["ivc_infrarenal"][0], dup.info.seeds["ivc_left_infrarenal"][0]
    assert xr < aorta_x < xl
    sl = dup.truth.array[_k_of(dup, 40.0)]
    assert ndimage.label(sl)[1] == 2
    assert dup.info.dimensions.extra["duplicated_ivc_major_axis_mm"] <= 18
    # retro- and circumaortic: venous lumen between the aorta and the spine at the crossing level
    for anatomy, n_expected in (("retroaortic", 1), ("circumaortic", 2)):
        p = _phantom(anatomy)
        ax, ay, _ = p.info.non_venous_points["aorta"]
        i_aorta = int(np.rint(p.ct.world_to_index(np.array([ax, ay, 0.0]))[0]))
        k0 = _k_of(p, p.info.levels["aortic_bifurcation"] + 10)  # above the iliac veins
        column = p.truth.array[k0:, :, i_aorta]  # sagittal plane through the aorta axis
        j_aorta = int(np.rint(p.ct.world_to_index(np.array([ax, ay, 0.0]))[1]))
        behind = column[:, j_aorta:].any(axis=1)  # posterior to the aortic centre
        in_front = column[:, :j_aorta].any(axis=1)
        assert behind.any()
        assert ndimage.label(behind)[1] + ndimage.label(in_front)[1] == n_expected


# ----------------------------------------------------------------------------------------------
# Determinism, noise and validation
# ----------------------------------------------------------------------------------------------


def test_same_seed_gives_identical_arrays() -> None:
    a = make_phantom("retroaortic", noise_hu=15.0, random_seed=7)
    b = make_phantom("retroaortic", noise_hu=15.0, random_seed=7)
    c = make_phantom("retroaortic", noise_hu=15.0, random_seed=8)
    assert np.array_equal(a.ct.array, b.ct.array)
    assert np.array_equal(a.truth.array, b.truth.array)
    assert a.info == b.info
    assert not np.array_equal(a.ct.array, c.ct.array)
    assert np.array_equal(a.truth.array, c.truth.array)
    clean = make_phantom("retroaortic", noise_hu=0.0)
    residual = a.ct.array.astype(float) - clean.ct.array
    assert np.std(residual) == pytest.approx(15.0, rel=0.05)


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"anatomy": "normal"}, ["anatomy", "idealized", "left-sided", "duplicated", "retroaortic",
                                 "circumaortic"]),
        ({"resolution": "high"}, ["resolution", "patient", "idealized"]),
        ({"noise_hu": -1.0}, ["noise_hu", "200"]),
        ({"noise_hu": 201.0}, ["noise_hu", "200"]),
        ({"noise_hu": float("nan")}, ["noise_hu"]),
        ({"random_seed": -3}, ["random_seed"]),
    ],
)
def test_invalid_inputs_raise(kwargs: dict, words: list[str]) -> None:
    with pytest.raises(InvalidInputError) as excinfo:
        make_phantom(**kwargs)
    for word in words:
        assert word in str(excinfo.value)


def test_info_is_json_serialisable() -> None:
    info = _phantom("circumaortic").info
    text = info.model_dump_json(indent=2)
    assert PhantomInfo.model_validate_json(text) == info
    data = json.loads(text)
    assert "synthetic" in data["notes"].lower() and "assumed" in data["notes"].lower()
    for key in ("ivc_major_axis_mm", "ivc_minor_axis_mm", "iliac_diameter_mm", "renal_left_diameter_mm",
                "renal_right_diameter_mm", "aorta_diameter_mm"):
        assert data["dimensions"][key] > 0
    for key in ("iliac_confluence", "lowest_renal_vein", "renal_left", "renal_right", "fov_top"):
        assert key in data["levels"]


# ----------------------------------------------------------------------------------------------
# Files
# ----------------------------------------------------------------------------------------------


@pytest.mark.skipif(not HAVE_IO, reason="ivccommon.imaging.io is not available")
@pytest.mark.parametrize("image_format", ["nrrd", "dicom"])
def test_write_phantom_round_trip(tmp_path, image_format: str) -> None:
    from ivccommon.imaging.io import read_label_map, read_volume

    p = _phantom("duplicated")
    out = write_phantom(p, tmp_path / "case", image_format=image_format)
    assert set(out) == {"ct", "truth", "info"}
    if image_format == "nrrd":
        assert out["ct"] == tmp_path / "case" / "ct.nrrd" and out["ct"].is_file()
    else:
        assert out["ct"] == tmp_path / "case" / "dicom" and out["ct"].is_dir()
        assert len(list(out["ct"].glob("*.dcm"))) == p.ct.array.shape[0]
    assert out["truth"] == tmp_path / "case" / "truth.nrrd"
    ct = read_volume(out["ct"])
    assert ct.same_geometry(p.ct)
    assert np.array_equal(ct.array, p.ct.array)
    truth = read_label_map(out["truth"])
    assert truth.same_geometry(p.truth)
    assert np.array_equal(truth.array, p.truth.array)
    info = PhantomInfo.model_validate_json(out["info"].read_text(encoding="utf-8"))
    assert info == p.info


def test_write_phantom_rejects_unknown_format(tmp_path) -> None:
    with pytest.raises(InvalidInputError, match="nrrd"):
        write_phantom(_phantom("idealized"), tmp_path, image_format="png")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------------
# Idealized-model resolution (one anatomy: ~28 M voxels)
# ----------------------------------------------------------------------------------------------


def test_idealized_resolution() -> None:
    p = _phantom("idealized", "idealized")
    build_s = _CACHE[("idealized", "idealized")][1]
    assert build_s < 60.0
    assert p.ct.spacing_mm == pytest.approx(RESOLUTIONS["idealized"])
    assert 20e6 <= p.ct.array.size <= 40e6
    extent = np.asarray(p.info.shape_ijk) * np.asarray(p.info.spacing_mm)
    assert extent == pytest.approx([170.0, 120.0, 160.0], abs=1.0)
    _, n = ndimage.label(p.truth.array, structure=CONNECTIVITY_26)
    assert n == 1
    for name, point in p.info.seeds.items():
        assert p.truth.array[_voxel(p, point)] == 1, name
    # the same anatomy at both resolutions: truth volumes agree within 3 %
    coarse = _phantom("idealized").info.truth_volume_mm3
    assert p.info.truth_volume_mm3 == pytest.approx(coarse, rel=0.03)
    # HU near the IVC seed
    k, j, i = _voxel(p, p.info.seeds["ivc_infrarenal"])
    assert 160 <= np.median(p.ct.array[k - 5:k + 6, j - 5:j + 6, i - 5:i + 6]) <= 200


def test_partial_volume_narrow_band_matches_wide_band() -> None:
    """Supersampling only near surfaces gives the same occupancy as supersampling far more voxels."""
    from ivccommon.imaging import phantom as ph

    g = ph.PhantomGeometry()
    scene = ph._Scene(g)
    ph._build_common(scene)
    ph._build_veins(scene, "circumaortic")
    grid = ph._axes(g, RESOLUTIONS["patient"])
    band = 1.5 * float(np.linalg.norm(grid.half)) + 1e-3
    k0 = _k_of(_phantom("circumaortic"), 50.0)
    for cls in ("vein", "artery", "body"):
        narrow, inside = ph._occupancy(scene.classes[cls], grid, k0, k0 + 20, 3, band)
        wide, inside_wide = ph._occupancy(scene.classes[cls], grid, k0, k0 + 20, 3, 4.0)
        assert np.array_equal(inside, inside_wide)
        assert np.allclose(narrow, wide)
        # occupancy-weighted volume and voxel-centre count agree
        assert narrow.sum() == pytest.approx(inside.sum(), rel=0.02)
