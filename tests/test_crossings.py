"""Where a surface passes through itself (:mod:`ivccommon.surface.crossings`), and the wire surface's relaxing moves
taken back where they made it cross itself (:func:`ivccommon.meshing.filter._undo_crossings`)."""

from __future__ import annotations

import numpy as np
import trimesh

from ivccommon.meshing.filter import _undo_crossings
from ivccommon.surface.crossings import crossings
from ivccommon.surface.mesh import SurfaceMesh


def two_boxes(gap_mm=0.05):
    """Two unit cubes side by side along x, ``gap_mm`` apart, each side split into 32 coplanar triangles."""
    box = trimesh.creation.box((1.0, 1.0, 1.0)).subdivide().subdivide()
    second = box.vertices + [1.0 + gap_mm, 0.0, 0.0]
    return SurfaceMesh(np.vstack([box.vertices, second]), np.vstack([box.faces, box.faces + len(box.vertices)]))


def test_coplanar_triangles_that_touch_do_not_cross():
    """Every side of the boxes is 32 triangles in one plane, meeting at shared corners: no crossing."""
    edges, triangles = crossings(two_boxes())
    assert len(edges) == 0 and len(triangles) == 0


def test_a_corner_pushed_into_the_other_box_crosses_its_side():
    boxes = two_boxes()
    first = np.arange(len(boxes.vertices_mm)) < len(boxes.vertices_mm) // 2
    corner = int(np.argmax(boxes.vertices_mm @ [1.0, 1.0, 1.0] * first))
    vertices = boxes.vertices_mm.copy()
    vertices[corner] += [0.3, -0.1, -0.1]  # from x = 0.5 to 0.8, through the second box's side at x = 0.55
    pushed = boxes.with_vertices(vertices)
    edges, triangles = crossings(pushed)
    from_corner = (edges == corner).any(axis=1)
    assert from_corner.sum() >= 3 and (from_corner | (pushed.faces[triangles] == corner).any(axis=1)).all()
    assert np.allclose(pushed.vertices_mm[pushed.faces[triangles[from_corner]]][:, :, 0], 0.55)  # the side
    near = np.zeros(len(vertices), bool)
    near[corner] = True
    assert len(crossings(pushed, near)[0]) == len(edges)
    far = np.zeros(len(vertices), bool)
    far[int(np.argmin(boxes.vertices_mm[:, 0]))] = True  # a corner of the first box's far side
    assert len(crossings(pushed, far)[0]) == 0


def test_only_the_moves_that_make_the_surface_cross_are_taken_back():
    boxes = two_boxes()
    first = np.arange(len(boxes.vertices_mm)) < len(boxes.vertices_mm) // 2
    corner = int(np.argmax(boxes.vertices_mm @ [1.0, 1.0, 1.0] * first))
    far = int(np.argmin(boxes.vertices_mm @ [1.0, 1.0, 1.0]))  # the opposite corner, out of reach of the undo
    vertices = boxes.vertices_mm.copy()
    vertices[corner] += [0.3, -0.1, -0.1]
    vertices[far] += [-0.01, 0.0, 0.0]
    undone = _undo_crossings(boxes, boxes.with_vertices(vertices))
    assert len(crossings(undone)[0]) == 0
    assert np.array_equal(undone.vertices_mm[corner], boxes.vertices_mm[corner])
    assert np.array_equal(undone.vertices_mm[far], vertices[far])
