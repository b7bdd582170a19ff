"""Where a triangle surface passes through itself: edges that cross a triangle they share no vertex with.

Written here because the checks at hand report touching as crossing: MeshLab's
``compute_selection_by_self_intersections_per_face`` flags the coplanar triangles of every flat side
of a swept wire (614 faces on the G2X-like's wires, none of them crossing), and a Gmsh or TetGen
refusal names no place. An edge crosses a triangle when its two ends lie firmly on opposite sides of
the triangle's plane and the line through it passes inside the triangle's three edges; ends within
``PLANE_TOLERANCE`` (a share of the edge's length) of the plane count as touching, not crossing.
Candidates come from VTK's static cell locator (the triangles whose bounds a segment passes).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from vtkmodules.vtkCommonCore import vtkIdList
from vtkmodules.vtkCommonDataModel import vtkStaticCellLocator

from ivccommon.surface.mesh import SurfaceMesh, to_polydata, unique_edges

PLANE_TOLERANCE = 1e-7
"""An end nearer a triangle's plane than this share of the edge's length touches the plane."""


def crossings(surface: SurfaceMesh, near: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Edges (k, 2) of ``surface`` and the triangles (k,) they cross; with ``near`` (a mask over the vertices),
    only the crossings of edges or triangles that have a vertex in it."""
    vertices, faces = surface.vertices_mm, surface.faces
    edges = unique_edges(faces)
    if near is not None:
        touching = faces[near[faces].any(axis=1)]
        if not len(touching):
            return np.empty((0, 2), np.int64), np.empty(0, np.int64)
        centre = vertices[touching].mean(axis=1)
        spread = float(np.linalg.norm(vertices[touching] - centre[:, None], axis=2).max())
        middle = 0.5 * (vertices[edges[:, 0]] + vertices[edges[:, 1]])
        half = 0.5 * np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
        distance, _ = cKDTree(centre).query(middle)
        edges = edges[distance <= half + spread]  # an edge whose ball misses every touching triangle's
    locator = vtkStaticCellLocator()
    locator.SetDataSet(to_polydata(surface))
    locator.BuildLocator()
    found = vtkIdList()
    edge_rows, triangle_rows = [], []
    for row, (a, b) in enumerate(edges.tolist()):
        locator.FindCellsAlongLine(vertices[a], vertices[b], 0.0, found)
        cells = [found.GetId(i) for i in range(found.GetNumberOfIds())]
        edge_rows += [row] * len(cells)
        triangle_rows += cells
    edge_rows, triangle_rows = np.asarray(edge_rows, np.int64), np.asarray(triangle_rows, np.int64)
    pair_edges, pair_faces = edges[edge_rows], faces[triangle_rows]
    apart = ~(pair_faces[:, :, None] == pair_edges[:, None, :]).any(axis=(1, 2))
    if near is not None:
        apart &= near[pair_edges].any(axis=1) | near[pair_faces].any(axis=1)
    pair_edges, triangle_rows = pair_edges[apart], triangle_rows[apart]
    cross = _crosses(vertices[pair_edges[:, 0]], vertices[pair_edges[:, 1]], vertices[faces[triangle_rows]])
    return pair_edges[cross], triangle_rows[cross]


def _crosses(p: np.ndarray, q: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Whether each segment p–q (k, 3) passes firmly through its triangle (k, 3, 3)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]

    def volume(w, x, y, z):
        return np.einsum("ij,ij->i", np.cross(x - w, y - w), z - w)

    normal = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    length = np.linalg.norm(q - p, axis=1)
    side_p, side_q = volume(a, b, c, p), volume(a, b, c, q)
    firm = (np.abs(side_p) > PLANE_TOLERANCE * normal * length) & (np.abs(side_q) > PLANE_TOLERANCE * normal * length)
    around = np.stack([volume(p, q, a, b), volume(p, q, b, c), volume(p, q, c, a)])
    inside = (around > 0).all(axis=0) | (around < 0).all(axis=0)
    return firm & (side_p * side_q < 0) & inside
