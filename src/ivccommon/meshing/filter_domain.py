"""The deployed filter as a hole in the fluid: checked, measured, trimmed at the wall and remeshed.

- **Checks**: the filter surface must be closed, free of self-intersections (MeshLab's test) and lie
  inside the vessel (vertices more than ``OUTSIDE_TOLERANCE_MM`` outside the wall are refused).
- **Wire diameter**: rays from the filter's triangles inward across the wire; the 10th percentile
  of their lengths is the thinnest wire (junctions and hubs give longer rays).
- **Trim**: legs and hooks pressed onto the wall cannot keep a prism stack between them and the
  wall. The filter is intersected (manifold3d) with the lumen shrunk to just above the thinned
  layers (``clearance_mm`` above their top), so wire within that band of the wall is cut away and
  its cut face becomes part of the filter patch. The depth cut away is reported.
- **Remesh**: isotropic triangles of the wire cell size (MeshLab), creases kept, so the
  tetrahedra next to the wires are that size.
"""

from __future__ import annotations

import numpy as np
import pymeshlab
from vtkmodules.vtkCommonCore import mutable

from ivccommon.errors import InvalidInputError
from ivccommon.meshing.layers import PrismLayers, distance_to_surface_mm, surface_locator
from ivccommon.surface.mesh import SurfaceMesh
from ivccommon.surface.reconstruction import is_closed_manifold

OUTSIDE_TOLERANCE_MM = 1.0
"""Filter vertices further than this outside the vessel wall mean the filter is not in this vessel."""
MIN_PIECE_MM3 = 1e-4
"""Pieces of wire smaller than this left after trimming are dropped (mm³)."""


def check_filter(filter_surface: SurfaceMesh, vessel: SurfaceMesh) -> None:
    """Refuse a filter surface that is open, self-intersecting or outside ``vessel`` (InvalidInputError)."""
    if not is_closed_manifold(filter_surface):
        raise InvalidInputError("the filter surface is not closed and manifold; export it as a watertight solid")
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=filter_surface.vertices_mm, face_matrix=filter_surface.faces))
    meshset.compute_selection_by_self_intersections_per_face()
    crossing = meshset.current_mesh().selected_face_number()
    if crossing:
        raise InvalidInputError(f"the filter surface intersects itself ({crossing} triangles); "
                                "a deployed filter must be one solid without overlapping wires")
    outside = _outside_depth_mm(filter_surface.vertices_mm, vessel)
    if outside.max() > OUTSIDE_TOLERANCE_MM:
        share = float((outside > OUTSIDE_TOLERANCE_MM).mean())
        raise InvalidInputError(f"{share:.0%} of the filter lies more than {OUTSIDE_TOLERANCE_MM} mm outside the "
                                f"vessel (up to {outside.max():.1f} mm): it was not placed in this vessel")


def wire_diameter_mm(filter_surface: SurfaceMesh) -> float:
    """The thinnest wire's diameter: 10th percentile of inward ray lengths across the wires (mm)."""
    vertices, faces = filter_surface.vertices_mm, filter_surface.faces
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = np.linalg.norm(normal, axis=1)
    keep = area > 0
    centroid, normal = tri[keep].mean(axis=1), normal[keep] / area[keep, None]
    step = max(1, len(centroid) // 4000)
    locator = surface_locator(vertices, faces)
    reach = float(np.ptp(vertices, axis=0).max())
    t, x, pcoords, sub, cell = mutable(0.0), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], mutable(0), mutable(0)
    lengths = []
    for c, n in zip(centroid[::step], normal[::step], strict=True):
        start = c - 1e-4 * n
        if locator.IntersectWithLine(start, c - reach * n, 1e-9, t, x, pcoords, sub, cell):
            lengths.append(np.linalg.norm(np.array(x) - c))
    if not lengths:
        raise InvalidInputError("could not measure the filter's wires (no ray crossed a wire)")
    return float(np.percentile(lengths, 10))


def trim_at_wall(filter_surface: SurfaceMesh, layers: PrismLayers, clearance_mm: float) -> tuple[SurfaceMesh, float]:
    """The filter inside the lumen shrunk to ``clearance_mm`` above the layers' top, and the deepest cut (mm)."""
    from manifold3d import Manifold, Mesh64

    bottom, top = layers.points_mm[0], layers.points_mm[-1]
    reach = (layers.thickness_mm + clearance_mm) / layers.thickness_mm
    clip_points = [bottom + reach[:, None] * (top - bottom)]
    clip_faces = [layers.wall_faces]
    next_id = len(bottom)
    for edges in layers.rims.values():
        centre = clip_points[0][np.unique(edges)].mean(axis=0)
        clip_points.append(centre[None])
        clip_faces.append(np.column_stack([edges, np.full(len(edges), next_id)]))
        next_id += 1
    clip = Manifold(Mesh64(np.ascontiguousarray(np.concatenate(clip_points)),
                           np.ascontiguousarray(np.concatenate(clip_faces), dtype=np.uint64)))
    solid = Manifold(Mesh64(np.ascontiguousarray(filter_surface.vertices_mm),
                            np.ascontiguousarray(filter_surface.faces, dtype=np.uint64)))
    if clip.is_empty() or solid.is_empty():
        raise InvalidInputError("the lumen or the filter is not a valid closed solid for trimming")
    trimmed = solid ^ clip
    pieces = [p for p in trimmed.decompose() if p.volume() > MIN_PIECE_MM3]
    if not pieces:
        raise InvalidInputError("no part of the filter is left inside the lumen's boundary layers")
    trimmed = Manifold.compose(pieces) if len(pieces) > 1 else pieces[0]
    mesh = trimmed.to_mesh64()
    result = SurfaceMesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts, dtype=np.int64))
    cut = distance_to_surface_mm(surface_locator(result.vertices_mm, result.faces), filter_surface.vertices_mm)
    return result, float(cut.max())


def remesh_filter(filter_surface: SurfaceMesh, edge_mm: float) -> SurfaceMesh:
    """Isotropic triangles of about ``edge_mm`` (creases kept); raises if the result is not closed."""
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=filter_surface.vertices_mm, face_matrix=filter_surface.faces))
    meshset.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PureValue(edge_mm), featuredeg=35,
                                                 iterations=6)
    meshset.meshing_remove_unreferenced_vertices()
    mesh = meshset.current_mesh()
    remeshed = SurfaceMesh(mesh.vertex_matrix(), mesh.face_matrix().astype(np.int64))
    if not is_closed_manifold(remeshed):
        raise InvalidInputError("remeshing the filter surface opened it; check the filter geometry")
    return remeshed


def _outside_depth_mm(points: np.ndarray, vessel: SurfaceMesh) -> np.ndarray:
    """How far each point lies outside the closed ``vessel`` (0 inside), mm."""
    from vtkmodules.util.numpy_support import numpy_to_vtk
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkPolyData
    from vtkmodules.vtkFiltersModeling import vtkSelectEnclosedPoints

    from ivccommon.surface.mesh import to_polydata

    query = vtkPoints()
    query.SetData(numpy_to_vtk(np.ascontiguousarray(points), deep=True))
    cloud = vtkPolyData()
    cloud.SetPoints(query)
    select = vtkSelectEnclosedPoints()
    select.SetInputData(cloud)
    select.SetSurfaceData(to_polydata(vessel))
    select.SetTolerance(1e-6)
    select.Update()
    inside = np.array([select.IsInside(i) for i in range(len(points))], bool)
    depth = np.zeros(len(points))
    if (~inside).any():
        depth[~inside] = distance_to_surface_mm(surface_locator(vessel.vertices_mm, vessel.faces), points[~inside])
    return depth
