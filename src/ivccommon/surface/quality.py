"""Quality figures of a surface: topology from MeshLab (pymeshlab), geometry in mm from NumPy.

Also the distance between two surfaces (point-to-triangle, MeshLab's Hausdorff filter) and the
definition of a phantom's *truth surface*, the reference those distances are measured against.
"""

from __future__ import annotations

import numpy as np
import pymeshlab

from ivccommon.imaging.volume import LabelMap
from ivccommon.schemas import SmoothingParams, SurfaceQuality
from ivccommon.surface.extraction import marching_cubes_surface, signed_volume_mm3
from ivccommon.surface.mesh import SurfaceMesh
from ivccommon.surface.smoothing import fold_angles_deg, smooth_surface

#: Seed of the random surface samples of :func:`surface_distance_mm` (results are reproducible).
DISTANCE_SEED = 0
#: Upper bound on the area-weighted random samples per surface, on top of its vertices.
MAX_RANDOM_SAMPLES = 100_000


def truth_surface(truth_label: LabelMap) -> SurfaceMesh:
    """The reference surface of a phantom: marching cubes of its truth label, then default HC smoothing.

    Definition used by every ``distance_to_truth_mm`` in the project: the marching-cubes surface
    (:func:`~ivccommon.surface.extraction.marching_cubes_surface`) of all non-zero voxels of
    ``truth_label``, smoothed by :func:`~ivccommon.surface.smoothing.smooth_surface` with the
    default :class:`~ivccommon.schemas.SmoothingParams` (HC-Laplacian, 10 passes). It is the
    best reference available: the phantom's analytic surface is not exposed, and the truth label
    is exact at voxel centres, so this reference carries the voxel discretisation (≈ half a voxel
    of staircase before smoothing) of the label's grid.
    """
    return smooth_surface(marching_cubes_surface(truth_label), params=SmoothingParams())


def _samples(surface: SurfaceMesh, rng: np.random.Generator) -> np.ndarray:
    """Vertices plus area-weighted uniform random points on the triangles, shape (p, 3), mm."""
    corners = surface.vertices_mm[surface.faces]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    count = min(len(surface.faces), MAX_RANDOM_SAMPLES)
    face = rng.choice(len(area), size=count, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(count))[:, None], rng.random(count)[:, None]
    a, b, c = corners[face, 0], corners[face, 1], corners[face, 2]
    return np.vstack([surface.vertices_mm, (1 - r1) * a + r1 * (1 - r2) * b + r1 * r2 * c])


def _point_to_surface_mm(points: np.ndarray, surface: SurfaceMesh, reach_mm: float) -> np.ndarray:
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=surface.vertices_mm, face_matrix=surface.faces))
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=points))
    meshset.get_hausdorff_distance(sampledmesh=1, targetmesh=0, savesample=True, samplevert=True,
                                   sampleedge=False, sampleface=False, samplenum=len(points),
                                   maxdist=pymeshlab.PureValue(reach_mm))
    distances = meshset.mesh(2).vertex_scalar_array()
    if len(distances) != len(points):
        raise RuntimeError("MeshLab's Hausdorff filter did not measure every sample point")
    return distances


def surface_distance_mm(surface: SurfaceMesh, reference: SurfaceMesh) -> dict[str, float]:
    """Symmetric distance (mm) between two surfaces: ``{"mean", "p95", "hausdorff"}``.

    Each surface is sampled at its vertices plus ``min(triangles, 100 000)`` area-weighted random
    points (seed :data:`DISTANCE_SEED`); every sample's exact point-to-triangle distance to the
    *other* surface is found by MeshLab's Hausdorff filter (``get_hausdorff_distance``, via
    pymeshlab). ``mean`` and ``p95`` are over the samples of both directions pooled, ``hausdorff``
    is the largest of them (the symmetric Hausdorff distance, up to the sampling).
    """
    rng = np.random.default_rng(DISTANCE_SEED)
    both = np.vstack([surface.vertices_mm, reference.vertices_mm])
    reach = 2.0 * float(np.linalg.norm(np.ptp(both, axis=0))) + 1.0  # farther than any possible distance
    distances = np.concatenate([
        _point_to_surface_mm(_samples(surface, rng), reference, reach),
        _point_to_surface_mm(_samples(reference, rng), surface, reach),
    ])
    return {"mean": float(distances.mean()), "p95": float(np.percentile(distances, 95)),
            "hausdorff": float(distances.max())}


def surface_quality(surface: SurfaceMesh, *, truth: SurfaceMesh | None = None,
                    cap_angles_deg: dict[str, float] | None = None) -> SurfaceQuality:
    """Measure topology and geometry of ``surface`` (lengths mm, areas mm², volumes mm³).

    Parameters
    ----------
    surface : SurfaceMesh
        The surface to measure, LPS mm.
    truth : SurfaceMesh, optional
        Reference surface (for a phantom, :func:`truth_surface`); when given,
        ``distance_to_truth_mm`` is filled by :func:`surface_distance_mm`.
    cap_angles_deg : dict, optional
        Cap name → angle (deg) between the cap normal and the centerline, measured by the capping
        step; copied into the result.

    ``max_aspect_ratio`` is the largest, over the triangles, of longest edge / shortest altitude
    (= longest edge² / (2 · area)); it is 2/√3 ≈ 1.155 for an equilateral triangle, not 1.
    ``patches`` maps each patch name to its index (the cell array ``patch`` written in the files).
    """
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
    longest = lengths.max(axis=1)
    max_aspect = float((longest**2 / np.maximum(2.0 * area, 1e-300)).max())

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
        max_fold_deg=float(fold_angles_deg(surface)[1].max(initial=0.0)),
        max_aspect_ratio=max_aspect,
        mean_edge_length_mm=float(lengths.mean()),
        patches={name: i for i, name in enumerate(surface.patch_names)},
        patch_triangles={name: int(n) for name, n in zip(surface.patch_names, counts, strict=True)},
        distance_to_truth_mm=None if truth is None else surface_distance_mm(surface, truth),
        cap_angles_deg=dict(cap_angles_deg or {}),
    )
