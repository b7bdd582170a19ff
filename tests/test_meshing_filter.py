"""The CFD volume mesh around a deployed filter: a G2 Express-like filter placed in a 20 mm tube (real placement,
Gmsh and OpenFOAM)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from ivccommon.devices import catalog_design
from ivccommon.errors import InvalidInputError
from ivccommon.meshing import build_volume_mesh
from ivccommon.meshing.filter import CUT_SHARE, WIRE_FOLD_DEG, _without_pits, _without_short_edges, lumen_depth
from ivccommon.meshing.layers import MIN_THICKNESS_SHARE, Obstacles
from ivccommon.placement.deploy import place_filter, write_placement
from ivccommon.placement.site import PlacementSite
from ivccommon.schemas import MeshParams, PlacementParams, VesselWallParams
from ivccommon.surface.extraction import signed_volume_mm3
from ivccommon.surface.mesh import SurfaceMesh, read_surface
from ivccommon.surface.primitives import capped_tube
from ivccommon.surface.smoothing import fold_angles_deg, unfold
from tests.test_meshing import boundary_types, cell_volumes_mm3

WIRE_MM = 0.41  # the g2x-like wire


@pytest.fixture(scope="module")
def placed(tmp_path_factory):
    """The filter centred in a rigid 20 mm tube, written as a placement directory."""
    out = tmp_path_factory.mktemp("placement")
    site = PlacementSite(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    params = PlacementParams(wall=VesselWallParams(deformable=False))
    placement = place_filter(capped_tube(10.0), catalog_design("g2x-like"), site, params)
    write_placement(placement, out)
    return placement, out


@pytest.fixture(scope="module")
def meshed(placed, tmp_path_factory):
    placement, _ = placed
    out = tmp_path_factory.mktemp("mesh_with_filter")
    return build_volume_mesh(placement.vessel_surface, out, deployed=placement.deployed), out


def test_the_mesh_around_the_filter_passes_checkmesh_with_a_wall_typed_filter_patch(meshed):
    report, out = meshed
    assert report.checkmesh_ok, (out / "log.checkMesh").read_text()[-3000:]
    assert report.min_volume_mm3 > 0
    assert report.patches["filter"] > 10_000
    assert boundary_types(out) == {"wall": "wall", "filter": "wall", "inlet": "patch", "outlet": "patch"}
    written = json.loads((out / "mesh.json").read_text())
    assert written["filter"] == "g2x-like" and written["patches"]["filter"] == report.patches["filter"]


def test_the_cells_fill_the_lumen_less_the_filter(meshed, placed):
    """Every cell is valid and together they fill the wall as meshed (finer near the wires, moved outward under
    those on the wall) minus the meshed wires' solid (relative 1e-4: each wedge is measured as three tetrahedra,
    and neighbours split a shared side differently where it is warped, as where the stack tapers under a wire).
    The wall as meshed holds the vessel plus the reported push volume, to within what MMG's remeshing may move the
    wall (0.01 mm over 7,500 mm²)."""
    report, out = meshed
    volumes = cell_volumes_mm3(out / "mesh.vtu")
    assert volumes.min() > 0
    wall = read_surface(out / "wall_meshed.vtp")
    lumen = signed_volume_mm3(wall.vertices_mm, wall.faces)
    vessel = signed_volume_mm3(placed[0].vessel_surface.vertices_mm, placed[0].vessel_surface.faces)
    assert 5.0 < report.wall_push_volume_mm3 < report.wall_pushed_area_mm2 * report.wall_push_max_mm
    assert lumen - vessel == pytest.approx(report.wall_push_volume_mm3, abs=0.01 * 7500)
    filter_solid = read_surface(out / "filter_meshed.vtp")
    wires = signed_volume_mm3(filter_solid.vertices_mm, filter_solid.faces)
    assert wires > 10.0  # mm³: 480 mm of 0.41 mm wire plus the sleeve
    assert volumes.sum() == pytest.approx(lumen - wires, rel=1e-4)


def test_four_cells_across_every_wire(meshed):
    """The wire surface is made of triangles a quarter of the wire thick (±20 %)."""
    report, out = meshed
    wires = read_surface(out / "filter_meshed.vtp")
    triangles = wires.vertices_mm[wires.faces]
    edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2)
    assert report.filter_cell_mm == pytest.approx(WIRE_MM / 4)
    assert np.median(edges) == pytest.approx(WIRE_MM / 4, rel=0.2)
    assert fold_angles_deg(wires)[1].max() <= WIRE_FOLD_DEG  # no fin for Gmsh's boundary recovery to refuse


def test_a_pit_of_three_triangles_is_closed_over():
    """A vertex of only three triangles (here a pit 0.02 mm deep in one facet of a 1 mm sphere) is removed
    and its triangles replaced by the one over them, outward as before; Gmsh sealed such a pit with a tetrahedron
    of four boundary nodes (skewness 4.4 on the G2X-like's hub). A lone tetrahedron is left as it is."""
    import trimesh

    from ivccommon.surface.reconstruction import is_closed_manifold

    sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    a, b, c = sphere.faces[0]
    centre = sphere.vertices[[a, b, c]].mean(axis=0) * 0.98
    pit = len(sphere.vertices)
    faces = np.vstack([sphere.faces[1:], [[a, b, pit], [b, c, pit], [c, a, pit]]])
    pitted = SurfaceMesh(np.vstack([sphere.vertices, centre]), faces, None, ("filter",))
    assert np.bincount(pitted.faces.ravel()).min() == 3
    closed = _without_pits(pitted)
    assert len(closed.faces) == len(sphere.faces) and len(closed.vertices_mm) == len(sphere.vertices)
    assert np.bincount(closed.faces.ravel()).min() == 5 and is_closed_manifold(closed)
    assert signed_volume_mm3(closed.vertices_mm, closed.faces) == pytest.approx(sphere.volume, rel=1e-12)
    tetrahedron = SurfaceMesh(np.eye(4, 3), [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]], None, ("filter",))
    assert np.array_equal(_without_pits(tetrahedron).faces, tetrahedron.faces)


def test_short_edges_of_the_wire_surface_are_collapsed():
    """Edges below a quarter of the wire cell go (MeshLab left 0.004 mm ones in the TrapEase-like's 0.087 mm
    surface, and a face that small failed checkMesh's skewness): here two vertices of a 1 mm sphere slid to
    within 1 % of a neighbour. The surface stays closed, its volume within 0.1 %; a tetrahedron, where every
    collapse would pinch the surface, is left as it is."""
    import trimesh

    from ivccommon.surface.reconstruction import is_closed_manifold

    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    points = sphere.vertices.copy()
    for a, b in sphere.edges_unique[[0, 500]]:
        points[a] = points[b] + 0.01 * (points[a] - points[b])
    slid = SurfaceMesh(points, sphere.faces, None, ("filter",))
    cell = float(sphere.edges_unique_length.mean())

    def shortest(surface):
        corners = surface.vertices_mm[surface.faces]
        return np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).min()

    assert shortest(slid) < 0.02 * cell
    collapsed = _without_short_edges(slid, 0.25 * cell)
    assert shortest(collapsed) >= 0.25 * cell and is_closed_manifold(collapsed)
    assert len(collapsed.faces) == len(sphere.faces) - 4
    assert signed_volume_mm3(collapsed.vertices_mm, collapsed.faces) == pytest.approx(
        signed_volume_mm3(points, sphere.faces), rel=1e-3)
    tetrahedron = SurfaceMesh(np.eye(4, 3), [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]], None, ("filter",))
    assert np.array_equal(_without_short_edges(tetrahedron, 10.0).faces, tetrahedron.faces)


def test_a_fin_on_a_wire_is_relaxed_and_its_square_edges_stay():
    """A wire's cut end is a 90° edge and stays; a fin (a vertex slid past its neighbour, two facets folded
    flat) is relaxed: Gmsh refused the TrapEase-like's evened wires for one ("two exactly self-intersecting
    facets"), at every attempt."""
    import trimesh

    box = trimesh.creation.box(extents=(0.4, 0.4, 2.0)).subdivide().subdivide().subdivide()
    wire = SurfaceMesh(box.vertices, box.faces)
    points = wire.vertices_mm.copy()
    on_side = np.flatnonzero((np.abs(points[:, 0] - 0.2) < 1e-9) & (np.abs(points[:, 1]) < 0.1)
                             & (np.abs(points[:, 2]) < 0.5))
    points[on_side[0], 2] += 0.4  # past its neighbour along the wire (0.25 mm away): the facets fold over
    finned = wire.with_vertices(points)
    assert fold_angles_deg(finned)[1].max() > 170
    relaxed = unfold(finned, max_fold_deg=WIRE_FOLD_DEG)
    angles = fold_angles_deg(relaxed)[1]
    assert angles.max() <= WIRE_FOLD_DEG and (np.abs(angles - 90) < 1e-6).sum() == (
        np.abs(fold_angles_deg(wire)[1] - 90) < 1e-6).sum()  # every square edge is still square


def test_layers_thin_under_the_wires_and_still_cover_the_wall(meshed):
    """The first layer is 0.05 mm ± 10 % on average and full over ≥ 95 % of the wall, thinned (never below
    its minimum share) where wires come near; the wires keep the thinnest stack and most of the gap from the wall
    as meshed (the cut's share of it, less 0.01 mm for the wire surface's remeshing)."""
    report, out = meshed
    assert report.layer_coverage >= 0.95
    assert report.first_layer_mm_measured == pytest.approx(0.05, rel=0.1)
    low, high = report.first_layer_mm_range
    assert low < 0.8 * 0.05 and low >= MIN_THICKNESS_SHARE * 0.05 * 0.99 and high == pytest.approx(0.05, rel=1e-3)
    depth, _ = lumen_depth(read_surface(out / "wall_meshed.vtp"))(read_surface(out / "filter_meshed.vtp").vertices_mm)
    assert depth.min() >= MIN_THICKNESS_SHARE * MeshParams().layer_stack_mm + CUT_SHARE * report.filter_gap_mm - 0.01


def test_wires_on_the_wall_are_kept_with_the_wall_moved_out_under_them(meshed):
    """The legs and arm tips pressing on the wall stay in the mesh (≥ 95 % of the wire length, against 72 % when
    they were cut at 0.9 mm from the wall): the wall is finer near them and moved outward under them by at most the
    thinnest stack plus the gap; only the hooks, which enter the wall, are cut."""
    report, out = meshed
    clearance = MIN_THICKNESS_SHARE * MeshParams().layer_stack_mm + report.filter_gap_mm
    assert report.filter_kept_share >= 0.95
    assert report.filter_gap_mm == pytest.approx(2 * WIRE_MM / 4) and report.wall_cell_near_filter_mm == (
        pytest.approx(2 * WIRE_MM / 4))
    assert 0.8 * clearance < report.wall_push_max_mm <= clearance + 1e-4  # rounded in mesh.json
    assert {f"leg{k}" for k in range(1, 7)} <= set(report.filter_cut_members)  # the hooks' tips
    assert report.filter_wire_length_mm == pytest.approx(480, rel=0.1)  # the design's wires, deployed
    assert not any("of the filter's wire length is meshed" in w for w in report.warnings)
    wall = read_surface(out / "wall_meshed.vtp")
    corners = wall.vertices_mm[wall.faces[wall.face_patch == wall.patch_names.index("wall")]]
    edges = np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2)
    assert edges.min() < 1.5 * report.wall_cell_near_filter_mm and np.median(edges) > 0.4  # fine only near wires


def _shifted(deployed, offset):
    offset = np.asarray(offset, float)
    return deployed.model_copy(update={
        "apex_mm": tuple(np.asarray(deployed.apex_mm) + offset),
        "node_positions_mm": {k: tuple(np.asarray(v) + offset) for k, v in deployed.node_positions_mm.items()},
        "rigid_parts": {k: (tuple(np.asarray(c) + offset), a) for k, (c, a) in deployed.rigid_parts.items()}})


def test_a_filter_outside_the_vessel_is_refused(placed, tmp_path):
    placement, _ = placed
    with pytest.raises(InvalidInputError, match="outside the vessel"):
        build_volume_mesh(placement.vessel_surface, tmp_path, deployed=_shifted(placement.deployed, (30.0, 0, 0)))


def test_a_filter_whose_wires_cross_is_refused(placed, tmp_path):
    placement, _ = placed
    deployed = placement.deployed
    positions = dict(deployed.node_positions_mm)
    positions["leg1-08"] = positions["leg2-08"]  # leg 1 bent through leg 2
    crossed = deployed.model_copy(update={"node_positions_mm": positions})
    with pytest.raises(InvalidInputError, match="intersects itself: leg1 runs through leg2"):
        build_volume_mesh(placement.vessel_surface, tmp_path, deployed=crossed)


def test_the_cli_takes_the_placement_directory_and_refuses_a_filter_without_its_wires(placed, tmp_path):
    _, directory = placed
    vessel = directory / "vessel_deformed.vtp"
    stray = tmp_path / "filter.stl"
    stray.write_bytes((directory / "filter_deployed.stl").read_bytes())
    done = subprocess.run([sys.executable, "-m", "ivccommon.cli", "mesh", str(vessel), "--filter-deployed",
                           str(stray), "--out", str(tmp_path / "m")], capture_output=True, text=True)
    assert done.returncode == 2 and "filter_deployed.json" in done.stderr
    placed_json = json.loads((directory / "filter_deployed.json").read_text())
    assert placed_json["design"]["name"] == "g2x-like" and len(placed_json["node_positions_mm"]) > 100


def test_the_wall_moves_out_under_a_wire_on_it_and_nowhere_else():
    """A 0.4 mm wire lying 0.05 mm from a 20 mm tube's wall over 10 mm: the wall is finer near it, and moved
    outward under it until the wire is the clearance (0.3 mm) from it (within 0.02 mm, the wall's chords); 5 mm
    from the wire and on the caps nothing moves."""
    from ivccommon.meshing.filter import wall_near_wires

    tube = capped_tube(10.0, length_mm=40.0, z0_mm=0.0, edge_mm=1.0)
    z = np.arange(15.0, 25.01, 0.1)
    wire = Obstacles(np.column_stack([np.full_like(z, 10.0 - 0.05 - 0.2), np.zeros_like(z), z]), np.full(len(z), 0.2))
    made = wall_near_wires(tube, wire, cell_mm=0.2, size_mm=1.0, clearance_mm=0.3)
    wall = made.surface
    radius = np.hypot(wall.vertices_mm[:, 0], wall.vertices_mm[:, 1])
    on_wall = np.zeros(len(radius), bool)
    on_wall[wall.faces[wall.face_patch == 0].ravel()] = True
    on_wall[wall.faces[wall.face_patch != 0].ravel()] = False
    assert made.max_push_mm == pytest.approx(0.25, abs=0.01)
    assert wire.clearance_mm(wall.vertices_mm[on_wall]).min() == pytest.approx(0.3, abs=0.02)
    far = wire.clearance_mm(wall.vertices_mm) > 5.0
    assert np.abs(radius[far & on_wall] - 10.0).max() < 0.01  # MMG's Hausdorff bound
    cap_z = wall.vertices_mm[~on_wall, 2]
    assert np.minimum(np.abs(cap_z), np.abs(cap_z - 40.0)).max() < 1e-9  # the caps and their rims stay
    assert 0 < made.added_volume_mm3 < made.pushed_area_mm2 * made.max_push_mm
