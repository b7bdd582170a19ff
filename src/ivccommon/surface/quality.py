"""Quality figures of a surface: topology from MeshLab (pymeshlab), geometry in mm from NumPy."""

from __future__ import annotations

import numpy as np
import pymeshlab

from ivccommon.schemas import SurfaceQuality
from ivccommon.surface.extraction import signed_volume_mm3
from ivccommon.surface.mesh import SurfaceMesh


def surface_quality(surface: SurfaceMesh) -> SurfaceQuality:
    """Measure topology and geometry of ``surface``."""
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=surface.vertices_mm, face_matrix=surface.faces))
    topology = meshset.get_topological_measures()
    meshset.compute_selection_by_self_intersections_per_face()
    self_intersecting = int(meshset.current_mesh().selected_face_number())

    v = surface.vertices_mm
    a, b, c = (v[surface.faces[:, n]] for n in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    edges = np.stack([b - a, c - b, a - c], axis=1)
    lengths = np.linalg.norm(edges, axis=2)
    cosines = []
    for first, second in ((0, 2), (1, 0), (2, 1)):
        dot = -np.einsum("ij,ij->i", edges[:, first], edges[:, second])
        cosines.append(dot / np.maximum(lengths[:, first] * lengths[:, second], 1e-300))
    min_angle = float(np.degrees(np.arccos(np.clip(np.max(cosines, axis=0), -1, 1))).min())

    boundary = int(topology["boundary_edges"])
    non_manifold_edges = int(topology["non_two_manifold_edges"])
    non_manifold_vertices = int(topology["non_two_manifold_vertices"])
    counts = np.bincount(surface.face_patch, minlength=len(surface.patch_names))
    return SurfaceQuality(
        watertight=boundary == 0 and non_manifold_edges == 0,
        manifold=non_manifold_edges == 0 and non_manifold_vertices == 0,
        boundary_edges=boundary,
        non_manifold_edges=non_manifold_edges,
        non_manifold_vertices=non_manifold_vertices,
        connected_components=int(topology["connected_components_number"]),
        self_intersecting_triangles=self_intersecting,
        enclosed_volume_mm3=signed_volume_mm3(v, surface.faces),
        area_mm2=float(area.sum()),
        triangle_count=len(surface.faces),
        vertex_count=len(v),
        min_angle_deg=min_angle,
        mean_edge_length_mm=float(lengths.mean()),
        patches={name: int(n) for name, n in zip(surface.patch_names, counts, strict=True)},
    )
