import numpy as np
import pytest

from ivccommon.errors import EmptyResultError, InvalidInputError
from ivccommon.imaging.volume import LabelMap
from ivccommon.schemas import SmoothingParams
from ivccommon.surface.extraction import marching_cubes_surface
from ivccommon.surface.mesh import read_surface, write_surface
from ivccommon.surface.primitives import capped_tube
from ivccommon.surface.quality import surface_quality
from ivccommon.surface.smoothing import fold_angles_deg, smooth_surface, unfold


def ball_label(radius_mm=10.0, spacing=(0.87, 0.87, 1.5), centre=(5.0, -3.0, 2.0), direction=None):
    direction = np.eye(3) if direction is None else direction
    shape_kji = tuple(int(np.ceil(2.6 * radius_mm / s)) for s in spacing[::-1])
    k, j, i = np.meshgrid(*[np.arange(n) for n in shape_kji], indexing="ij")
    offsets = np.stack([(i - shape_kji[2] / 2) * spacing[0], (j - shape_kji[1] / 2) * spacing[1],
                        (k - shape_kji[0] / 2) * spacing[2]], axis=-1)
    inside = np.linalg.norm(offsets, axis=-1) <= radius_mm
    origin = np.asarray(centre) - direction @ (np.array([shape_kji[2], shape_kji[1], shape_kji[0]]) / 2 * spacing)
    return LabelMap(inside.astype(np.uint8), spacing, origin, direction)


def test_marching_cubes_gives_a_closed_outward_surface_of_the_right_volume():
    label = ball_label()
    surface = marching_cubes_surface(label)
    quality = surface_quality(surface)
    exact = 4 / 3 * np.pi * 10.0**3
    assert quality.watertight and quality.manifold
    assert quality.connected_components == 1
    assert quality.self_intersecting_triangles == 0
    assert quality.enclosed_volume_mm3 > 0  # outward normals
    assert abs(quality.enclosed_volume_mm3 / exact - 1) < 0.02  # staircase at 0.87/1.5 mm voxels: within 2%
    centre = surface.vertices_mm.mean(axis=0)
    np.testing.assert_allclose(centre, (5.0, -3.0, 2.0), atol=0.3)  # world placement in mm


def test_oblique_grid_places_the_surface_in_world_coordinates():
    angle = np.radians(30)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    flipped = rotation @ np.diag([1, 1, -1])  # left-handed grid: orientation must still come out right
    for direction in (rotation, flipped):
        surface = marching_cubes_surface(ball_label(direction=direction))
        quality = surface_quality(surface)
        assert quality.enclosed_volume_mm3 > 0
        np.testing.assert_allclose(surface.vertices_mm.mean(axis=0), (5.0, -3.0, 2.0), atol=0.3)


def test_a_structure_cut_by_the_scan_edge_is_still_closed():
    label = ball_label()
    cut = label.with_array(label.array.copy())
    cut.array[: cut.array.shape[0] // 2] = 0
    cut.array[cut.array.shape[0] // 2] = label.array[cut.array.shape[0] // 2]
    edge = LabelMap(cut.array[cut.array.shape[0] // 2 :], label.spacing_mm, label.origin_mm, label.direction)
    assert surface_quality(marching_cubes_surface(edge)).watertight


def test_empty_label_is_an_explicit_error():
    label = ball_label()
    with pytest.raises(EmptyResultError, match="empty"):
        marching_cubes_surface(label.with_array(np.zeros_like(label.array)))


def test_smoothing_keeps_connectivity_and_lowers_roughness():
    surface = marching_cubes_surface(ball_label())
    smoothed = smooth_surface(surface, params=SmoothingParams(iterations=5))
    assert np.array_equal(smoothed.faces, surface.faces)
    radius_spread = [np.linalg.norm(s.vertices_mm - s.vertices_mm.mean(0), axis=1).std() for s in (surface, smoothed)]
    assert radius_spread[1] < radius_spread[0]
    assert surface_quality(smoothed).watertight


@pytest.mark.parametrize("next_to_the_rim", [False, True])
def test_a_fold_is_relaxed_where_it_is_and_the_rims_stay(next_to_the_rim):
    """A wall vertex of a capped 20 mm tube (0.78 mm edges) pushed 2 mm into the lumen folds its triangles
    76° against their neighbours. Unfolding leaves no fold above the 60° limit, moves only vertices within
    3 mm of the dent and never a vertex of a cap's rim; the dent stays partly (a local relaxation, not a
    global smoothing)."""
    tube = capped_tube(10.0)
    points = tube.vertices_mm
    rim = np.intersect1d(tube.faces[tube.face_patch == 0], tube.faces[tube.face_patch != 0])
    wall = np.setdiff1d(tube.faces[tube.face_patch == 0], rim)
    target = points[rim].min(axis=0)[2] + 0.8 if next_to_the_rim else points[:, 2].mean()
    dent = wall[np.argmin(np.abs(points[wall, 2] - target) + np.abs(points[wall, 1]))]
    radial = np.r_[points[dent, :2] / np.linalg.norm(points[dent, :2]), 0.0]
    dented = tube.with_vertices(points - 2.0 * radial * (np.arange(len(points)) == dent)[:, None])
    assert fold_angles_deg(tube)[1].max() < 5 and 70 < surface_quality(dented).max_fold_deg < 80

    relaxed = unfold(dented, max_fold_deg=60.0)
    assert surface_quality(relaxed).max_fold_deg <= 60.0
    moved = np.linalg.norm(relaxed.vertices_mm - dented.vertices_mm, axis=1) > 0
    assert moved[dent] and not moved[rim].any()
    assert np.linalg.norm(points[moved] - points[dent], axis=1).max() < 3.0
    assert 8.0 < np.linalg.norm(relaxed.vertices_mm[dent, :2]) < 10.0
    assert np.array_equal(relaxed.faces, tube.faces) and np.array_equal(relaxed.face_patch, tube.face_patch)


@pytest.mark.parametrize("suffix", [".vtp", ".stl"])
def test_surface_files_round_trip(tmp_path, suffix):
    surface = marching_cubes_surface(ball_label())
    path = write_surface(surface, tmp_path / f"s{suffix}")
    back = read_surface(path)
    assert back.faces.shape == surface.faces.shape
    assert abs(surface_quality(back).enclosed_volume_mm3 - surface_quality(surface).enclosed_volume_mm3) < 1e-3
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def test_wrong_surface_suffix_is_refused(tmp_path):
    with pytest.raises(InvalidInputError, match=".vtp or .stl"):
        write_surface(marching_cubes_surface(ball_label()), tmp_path / "s.obj")


def test_voxelizing_a_surface_gives_back_its_volume():
    from ivccommon.surface.voxelization import label_from_surface

    surface = marching_cubes_surface(ball_label())
    label = label_from_surface(surface, spacing_mm=0.4)
    assert abs(label.foreground_volume_mm3 / surface_quality(surface).enclosed_volume_mm3 - 1) < 0.01
    centre_ijk = np.argwhere(label.array > 0).mean(axis=0)[::-1]
    np.testing.assert_allclose(label.index_to_world(centre_ijk), (5.0, -3.0, 2.0), atol=0.2)  # LPS mm


def test_vtp_keeps_named_patches_as_an_integer_cell_array(tmp_path):
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    surface = marching_cubes_surface(ball_label())
    patch = (surface.vertices_mm[surface.faces].mean(axis=1)[:, 2] > 2.0).astype(np.int32)
    named = type(surface)(surface.vertices_mm, surface.faces, patch, ("wall", "outlet_suprarenal"))
    path = write_surface(named, tmp_path / "s.vtp")
    reader = vtkXMLPolyDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    assert reader.GetOutput().GetCellData().GetArray("patch").GetDataTypeAsString() == "int"
    back = read_surface(path)
    assert back.patch_names == ("wall", "outlet_suprarenal")
    assert np.array_equal(back.face_patch, patch)


@pytest.mark.parametrize("a_mm, b_mm", [(12.0, None), (13.0, 8.0)])
def test_a_capped_tube_is_closed_outward_with_the_ellipse_volume(a_mm, b_mm):
    tube = capped_tube(a_mm, b_mm, length_mm=60.0, edge_mm=0.8)
    quality = surface_quality(tube)
    exact = np.pi * a_mm * (b_mm or a_mm) * 60.0
    assert quality.watertight and quality.manifold and quality.self_intersecting_triangles == 0
    # inscribed polygon rings of ~0.8 mm edges: the volume falls short by ~(π/n)²·⅓ of the ellipse's, well within 1 %
    assert 0.0 < quality.enclosed_volume_mm3 < exact and abs(quality.enclosed_volume_mm3 / exact - 1) < 0.01
    assert sorted(tube.patch_names) == ["inlet", "outlet", "wall"]
    with pytest.raises(InvalidInputError, match="a_mm"):
        capped_tube(0.0)


def test_remeshing_to_sizes_follows_them_and_keeps_the_caps_planar():
    """MMG remeshes a 20 mm tube to 0.25 mm within 3 mm of a point on its wall, growing to 1 mm beyond 6 mm: the
    median edge near the point is within 30 % of 0.25 mm, and far from it between 0.5 and 1 mm (the 0.01 mm
    Hausdorff bound asks for chords below 0.9 mm on a 10 mm radius). The surface stays closed, on the tube (radius
    within the Hausdorff bound) and its caps planar (1e-9 mm)."""
    from ivccommon.surface.reconstruction import is_closed_manifold
    from ivccommon.surface.remeshing import remesh_to_sizes

    tube = capped_tube(10.0, length_mm=40.0, z0_mm=0.0, edge_mm=1.0)
    spot = np.array([10.0, 0.0, 20.0])
    sizes = np.clip(0.25 + 0.25 * (np.linalg.norm(tube.vertices_mm - spot, axis=1) - 3.0), 0.25, 1.0)
    fine = remesh_to_sizes(tube, sizes, hausdorff_mm=0.01)
    assert is_closed_manifold(fine) and fine.patch_names == tube.patch_names
    corners = fine.vertices_mm[fine.faces]
    edges = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2)
    distance = np.linalg.norm(corners.mean(axis=1) - spot, axis=1)
    assert np.median(edges[distance < 2.0]) == pytest.approx(0.25, rel=0.3)
    assert 0.5 < np.median(edges[distance > 8.0]) <= 1.0
    wall = np.unique(fine.faces[fine.face_patch == 0])
    assert np.abs(np.hypot(*fine.vertices_mm[wall, :2].T) - 10.0).max() < 0.01
    for patch, z in ((1, 0.0), (2, 40.0)):
        assert np.abs(fine.vertices_mm[np.unique(fine.faces[fine.face_patch == patch]), 2] - z).max() < 1e-9
    with pytest.raises(ValueError, match="one positive size per vertex"):
        remesh_to_sizes(tube, sizes[:-1], hausdorff_mm=0.01)


def test_remeshing_a_region_to_sizes_leaves_the_rest_as_it_was():
    """Only the triangles where a size below 1 mm is asked for (0.25 mm within 3 mm of a point, growing to 1 mm at
    6 mm) are remeshed, to a median edge within 30 % of 0.25 mm near the point; every other triangle comes back with
    the same corners, and the surface stays closed across the region's border."""
    from ivccommon.surface.reconstruction import is_closed_manifold
    from ivccommon.surface.remeshing import remesh_to_sizes

    tube = capped_tube(10.0, length_mm=40.0, z0_mm=0.0, edge_mm=1.0)
    spot = np.array([10.0, 0.0, 20.0])
    sizes = np.clip(0.25 + 0.25 * (np.linalg.norm(tube.vertices_mm - spot, axis=1) - 3.0), 0.25, 1.0)
    region = (sizes[tube.faces] < 1.0).any(axis=1)
    fine = remesh_to_sizes(tube, sizes, hausdorff_mm=0.1, region=region)  # the mesher's bound at 1 mm
    assert is_closed_manifold(fine)
    edges = np.linalg.norm(fine.vertices_mm[fine.faces] - np.roll(fine.vertices_mm[fine.faces], 1, axis=1), axis=2)
    near = np.linalg.norm(fine.vertices_mm[fine.faces].mean(axis=1) - spot, axis=1) < 2.0
    assert np.median(edges[near]) == pytest.approx(0.25, rel=0.3)

    def corners(mesh, mask):
        return {tuple(sorted(map(tuple, mesh.vertices_mm[f].round(12)))) for f in mesh.faces[mask]}

    outside = corners(tube, ~region)
    assert outside <= corners(fine, np.ones(len(fine.faces), bool))
    assert len(fine.faces) - (~region).sum() > 4 * region.sum()  # the region, finer
