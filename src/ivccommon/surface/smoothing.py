"""Surface smoothing: HC-Laplacian (trimesh), plain Laplacian and Taubin (MeshLab via pymeshlab).

HC-Laplacian (Vollmer, Mencl and Müller 1999) is the default because after each Laplacian step it
pushes vertices back towards the input surface, which keeps the vessel's volume where a plain
Laplacian shrinks it. It runs through trimesh's ``filter_humphrey`` (the same algorithm), not
MeshLab's filter: MeshLab's HC filter makes one pass per call anchored to the positions at that
call, so passes drift; on the `idealized` phantom's surface it lost 0.8% of the volume per pass
(7.8% after 10) and made self-intersections, while ``filter_humphrey`` (α = 0.1, β = 0.5) kept
it within 0.5% after 30 passes. Connectivity and patches are unchanged: only vertices move.

Every smoothing ends by relaxing folds (:func:`unfold`): where two triangles of one patch meet with
normals more than ``max_fold_deg`` apart, the vertices around that edge take plain Laplacian steps
(trimesh's ``filter_laplacian`` with every other vertex pinned) until no fold is left or they stop easing. A vessel
wall sampled at about 1 mm bends far less from one triangle to the next; HC smoothing can keep
or sharpen a fold where marching cubes' staircase was steep. On the `idealized` phantom it left a
132° fold 2.6 mm off the truth by the left renal vein (0.6 mm after unfolding); the volume mesher's
prism layers then had skewed faces there (checkMesh failed).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pymeshlab
import trimesh

from ivccommon.schemas import SmoothingParams
from ivccommon.surface.mesh import SurfaceMesh

UNFOLD_RINGS = 2
"""Vertices within this many edges of a fold relax with it."""
UNFOLD_PASSES = 30
"""Rounds of fold detection and relaxation (3 Laplacian steps each) before the rest is left as it is."""
UNFOLD_PATIENCE = 5
"""Rounds without the sharpest fold easing after which the folds left are taken as not relaxable (held by a
cap's rim, or two sheets of the wall that touch)."""


def _hc_laplacian(surface: SurfaceMesh, params: SmoothingParams) -> np.ndarray:
    mesh = trimesh.Trimesh(surface.vertices_mm.copy(), surface.faces, process=False)
    trimesh.smoothing.filter_humphrey(mesh, alpha=params.hc_alpha, beta=params.hc_beta,
                                      iterations=params.iterations)
    return np.asarray(mesh.vertices)


def _meshlab(step: Callable[[pymeshlab.MeshSet], None]) -> Callable[[SurfaceMesh, SmoothingParams], np.ndarray]:
    def run(surface: SurfaceMesh, params: SmoothingParams) -> np.ndarray:
        meshset = pymeshlab.MeshSet()
        meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=surface.vertices_mm, face_matrix=surface.faces))
        for _ in range(params.iterations):
            step(meshset)
        smoothed = meshset.current_mesh()
        if smoothed.vertex_number() != len(surface.vertices_mm) or smoothed.face_number() != len(surface.faces):
            raise RuntimeError("pymeshlab changed the mesh connectivity while smoothing")
        return smoothed.vertex_matrix()

    return run


_SMOOTHERS: dict[str, Callable[[SurfaceMesh, SmoothingParams], np.ndarray]] = {
    "hc-laplacian": _hc_laplacian,
    "laplacian": _meshlab(lambda ms: ms.apply_coord_laplacian_smoothing(stepsmoothnum=1)),
    "taubin": _meshlab(lambda ms: ms.apply_coord_taubin_smoothing(stepsmoothnum=1)),
}


def smooth_surface(surface: SurfaceMesh, *, params: SmoothingParams | None = None) -> SurfaceMesh:
    """Smooth a surface by ``params.iterations`` passes of ``params.method``; vertices in LPS mm.

    Returns a new SurfaceMesh with the same triangles and patches; the input is not modified.
    """
    params = params or SmoothingParams()
    smoothed = surface.with_vertices(_SMOOTHERS[params.method](surface, params)) if params.iterations else surface
    return smoothed if params.max_fold_deg is None else unfold(smoothed, max_fold_deg=params.max_fold_deg)


def fold_angles_deg(surface: SurfaceMesh) -> tuple[np.ndarray, np.ndarray]:
    """Edges (k, 2) between two triangles of the same patch, and the angle between their normals (k,), deg."""
    mesh = trimesh.Trimesh(surface.vertices_mm, surface.faces, process=False)
    pairs = mesh.face_adjacency
    same = surface.face_patch[pairs[:, 0]] == surface.face_patch[pairs[:, 1]]
    return mesh.face_adjacency_edges[same], np.degrees(mesh.face_adjacency_angles[same])


def unfold(surface: SurfaceMesh, *, max_fold_deg: float) -> SurfaceMesh:
    """Relax every fold sharper than ``max_fold_deg`` (deg between neighbouring normals of one patch).

    The vertices within :data:`UNFOLD_RINGS` edges of a fold take three equal-weight Laplacian steps,
    every other vertex pinned, and the folds are found again, for at most :data:`UNFOLD_PASSES` rounds.
    Vertices of triangles of two patches (a cap's rim) never move, nor does the region reach across
    them, so caps stay planar. Folds that do not relax (the sharpest no longer eases for
    :data:`UNFOLD_PATIENCE` rounds) stay: the volume mesher reports them. Same triangles and patches.
    """
    mesh = trimesh.Trimesh(surface.vertices_mm.copy(), surface.faces, process=False)
    neighbours = mesh.vertex_neighbors
    corners, corner_patch = surface.faces.ravel(), np.repeat(surface.face_patch, 3)
    lowest = np.full(len(surface.vertices_mm), len(surface.patch_names))
    highest = np.full(len(surface.vertices_mm), -1)
    np.minimum.at(lowest, corners, corner_patch)
    np.maximum.at(highest, corners, corner_patch)
    on_rim = lowest != highest
    sharpest, stalled = np.inf, 0
    for _ in range(UNFOLD_PASSES):
        edges, angles = fold_angles_deg(surface.with_vertices(mesh.vertices))
        sharp = angles > max_fold_deg
        worst = angles.max(initial=0.0)
        stalled = 0 if worst < sharpest - 0.1 else stalled + 1
        sharpest = min(sharpest, worst)
        if not sharp.any() or stalled == UNFOLD_PATIENCE:  # none left, or those left do not relax
            break
        region = {v for v in edges[sharp].ravel().tolist() if not on_rim[v]}
        for _ring in range(UNFOLD_RINGS):  # across the patch, never over a rim into a cap
            region |= {n for v in region for n in neighbours[v] if not on_rim[n]}
        free = np.zeros(len(on_rim), bool)
        free[list(region)] = True
        operator = trimesh.smoothing.laplacian_calculation(mesh, equal_weight=True,
                                                           pinned_vertices=np.flatnonzero(~free))
        trimesh.smoothing.filter_laplacian(mesh, lamb=1.0, iterations=3, volume_constraint=False,
                                           laplacian_operator=operator)
    return surface.with_vertices(np.asarray(mesh.vertices))
