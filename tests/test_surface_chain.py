"""The surface chain after marching cubes: Poisson coarsening, smoothing, remeshing, quality figures."""

import numpy as np
import pytest
import trimesh

from ivccommon.imaging.phantom import make_phantom
from ivccommon.schemas import ReconstructionParams, RemeshParams, SmoothingParams
from ivccommon.surface.extraction import marching_cubes_surface
from ivccommon.surface.mesh import SurfaceMesh
from ivccommon.surface.quality import surface_distance_mm, surface_quality, truth_surface
from ivccommon.surface.reconstruction import (
    is_over_refined,
    mean_edge_length_mm,
    reconstruct_if_over_refined,
)
from ivccommon.surface.remeshing import remesh_isotropic, repair_planar_patches
from ivccommon.surface.smoothing import smooth_surface


@pytest.fixture(scope="module")
def patient_truth():
    return make_phantom("idealized", "patient", noise_hu=0.0).truth


@pytest.fixture(scope="module")
def patient_surface(patient_truth):
    return marching_cubes_surface(patient_truth)


@pytest.fixture(scope="module")
def fine_surface():
    return marching_cubes_surface(make_phantom("idealized", "idealized", noise_hu=0.0).truth)


@pytest.fixture(scope="module")
def cylinder():
    """Radius 10 mm, height 40 mm along z: wall, inlet (bottom disk at z = -20), outlet (top, z = 20)."""
    mesh = trimesh.creation.cylinder(radius=10.0, height=40.0, sections=64)
    normal_z = mesh.face_normals[:, 2]
    patch = np.where(normal_z < -0.9, 1, np.where(normal_z > 0.9, 2, 0)).astype(np.int32)
    return SurfaceMesh(mesh.vertices, mesh.faces, patch, ("wall", "inlet", "outlet"))


def test_patient_resolution_surface_is_not_over_refined(patient_surface):
    assert 0.9 < mean_edge_length_mm(patient_surface) < 1.3
    assert not is_over_refined(patient_surface, ReconstructionParams())
    same, ran = reconstruct_if_over_refined(patient_surface, ReconstructionParams())
    assert same is patient_surface and not ran


def test_poisson_coarsens_the_idealized_resolution_surface(fine_surface):
    params = ReconstructionParams()
    assert is_over_refined(fine_surface, params)
    rebuilt, ran = reconstruct_if_over_refined(fine_surface, params)
    assert ran
    quality, before = surface_quality(rebuilt), surface_quality(fine_surface)
    assert abs(quality.mean_edge_length_mm / params.target_edge_mm - 1) < 0.25
    assert quality.watertight and quality.manifold and quality.connected_components == 1
    assert quality.enclosed_volume_mm3 > 0  # outward
    assert abs(quality.enclosed_volume_mm3 / before.enclosed_volume_mm3 - 1) < 0.01
    assert quality.triangle_count < before.triangle_count / 2
    assert quality.patch_triangles == {"wall": quality.triangle_count}
    assert surface_distance_mm(rebuilt, fine_surface)["mean"] < 0.25


def test_poisson_never_and_always():
    ball = trimesh.creation.icosphere(subdivisions=4, radius=10.0)  # mean edge 0.75 mm: over-refined
    surface = SurfaceMesh(ball.vertices, ball.faces)
    same, ran = reconstruct_if_over_refined(surface, ReconstructionParams(poisson="never"))
    assert same is surface and not ran
    rebuilt, ran = reconstruct_if_over_refined(surface, ReconstructionParams(poisson="always", target_edge_mm=1.5))
    assert ran and abs(mean_edge_length_mm(rebuilt) / 1.5 - 1) < 0.25
    assert surface_quality(rebuilt).watertight


def test_hc_smoothing_keeps_the_volume_where_laplacian_shrinks_it(patient_surface):
    volume = surface_quality(patient_surface).enclosed_volume_mm3
    change = {}
    for method in ("hc-laplacian", "laplacian"):
        smoothed = smooth_surface(patient_surface, params=SmoothingParams(method=method, iterations=10))
        change[method] = abs(surface_quality(smoothed).enclosed_volume_mm3 / volume - 1)
    assert change["hc-laplacian"] < 0.01
    assert change["hc-laplacian"] < change["laplacian"] / 3


def test_remeshing_keeps_patches_and_watertightness(cylinder):
    remeshed = remesh_isotropic(cylinder, RemeshParams(target_edge_mm=1.5))
    quality = surface_quality(remeshed)
    assert quality.watertight and quality.manifold and quality.connected_components == 1
    assert abs(quality.mean_edge_length_mm / 1.5 - 1) < 0.2
    assert remeshed.patch_names == cylinder.patch_names
    assert quality.patches == {"wall": 0, "inlet": 1, "outlet": 2}
    corners = remeshed.vertices_mm[remeshed.faces]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    for index, plane_z in ((1, -20.0), (2, 20.0)):
        cap = remeshed.face_patch == index
        assert cap.sum() > 50
        assert np.abs(corners[cap][..., 2] - plane_z).max() < 0.05
        assert abs(area[cap].sum() / (np.pi * 10.0**2) - 1) < 0.02
    wall = remeshed.face_patch == 0  # no wall triangle lies flat in a cap plane
    assert (np.abs(np.abs(corners[wall][..., 2]) - 20.0) > 1e-3).any(axis=1).all()


def test_planar_patches_are_repaired(cylinder):
    remeshed = remesh_isotropic(cylinder, RemeshParams(target_edge_mm=1.5))
    spoiled = remeshed.face_patch.copy()
    rng = np.random.default_rng(3)
    spoiled[rng.choice(np.flatnonzero(spoiled > 0), 15, replace=False)] = 0  # cap triangles called wall
    spoiled[rng.choice(np.flatnonzero(spoiled == 0), 15, replace=False)] = 1  # wall triangles called inlet
    wrong = SurfaceMesh(remeshed.vertices_mm, remeshed.faces, spoiled, remeshed.patch_names)
    assert np.array_equal(repair_planar_patches(cylinder, wrong).face_patch, remeshed.face_patch)


def test_no_target_edge_means_no_remeshing(cylinder):
    assert remesh_isotropic(cylinder, RemeshParams()) is cylinder


def test_distance_to_truth_is_in_mm(patient_surface):
    itself = surface_quality(patient_surface, truth=patient_surface).distance_to_truth_mm
    assert set(itself) == {"mean", "p95", "hausdorff"}
    assert itself["hausdorff"] < 1e-6
    shifted = patient_surface.with_vertices(patient_surface.vertices_mm + [0.5, 0.0, 0.0])
    distance = surface_distance_mm(patient_surface, shifted)
    # a shift s along x moves a surface point with unit normal n by s·|n_x| along its normal
    mesh = trimesh.Trimesh(patient_surface.vertices_mm, patient_surface.faces, process=False)
    expected = 0.5 * np.average(np.abs(mesh.face_normals[:, 0]), weights=mesh.area_faces)
    assert abs(distance["mean"] / expected - 1) < 0.15
    assert 0.45 < distance["hausdorff"] <= 0.5 + 1e-6
    assert distance["mean"] <= distance["p95"] <= distance["hausdorff"]


def test_shifted_slab_distance_is_the_shift():
    slab = trimesh.creation.box(extents=(2.0, 60.0, 60.0))  # faces mostly normal to x
    surface = SurfaceMesh(slab.vertices, slab.faces)
    mean = surface_distance_mm(surface, surface.with_vertices(surface.vertices_mm + [0.5, 0, 0]))["mean"]
    assert 0.3 < mean < 0.5


def test_quality_without_truth_is_unchanged(patient_surface):
    quality = surface_quality(patient_surface)
    assert quality.distance_to_truth_mm is None and quality.cap_angles_deg == {}
    assert quality.patches == {"wall": 0} and quality.patch_triangles == {"wall": len(patient_surface.faces)}
    assert quality.watertight and quality.max_aspect_ratio >= 2 / np.sqrt(3)
    angles = surface_quality(patient_surface, cap_angles_deg={"outlet_suprarenal": 2.5}).cap_angles_deg
    assert angles == {"outlet_suprarenal": 2.5}


def test_equilateral_aspect_ratio():
    surface = SurfaceMesh(np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]]), np.array([[0, 1, 2]]))
    assert surface_quality(surface).max_aspect_ratio == pytest.approx(2 / np.sqrt(3))


def test_truth_surface_is_smoothed_marching_cubes(patient_truth, patient_surface):
    reference = truth_surface(patient_truth)
    assert np.array_equal(reference.faces, patient_surface.faces)
    assert 0 < surface_distance_mm(reference, patient_surface)["mean"] < 0.5
