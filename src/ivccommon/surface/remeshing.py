"""Isotropic remeshing to a target edge length for the volume mesher, keeping the patches (pymeshlab).

MeshLab's explicit isotropic remeshing (``meshing_isotropic_explicit_remeshing``: split long
edges, collapse short ones, flip towards valence 6, tangential smoothing, reprojection onto the
input) runs with an absolute target length (``pymeshlab.PureValue``). Edges whose dihedral angle
is sharper than ``feature_angle_deg`` are kept as features, so the ~90° rim where a planar cap
meets the wall stays where it was and no triangle straddles it.

Patches ride along as a MeshLab per-face scalar: a split copies it to both halves, so every new
triangle carries the patch of the old triangle it came from. A check then restores planar patches
(caps) exactly: a triangle labelled with a cap that does not lie on the cap's plane goes to the
nearest other patch, and an unlabelled triangle lying on the plane, inside the old cap, joins it.

Where the edge length must vary over the surface (the wall finer under a deployed filter's wires),
:func:`remesh_to_sizes` uses MMG's surface remesher (``mmgs``, through ``mmgpy``) with a size per
vertex: MeshLab's remeshing takes one target length, and remeshing nested selections of the wall to
ever smaller targets left slivers at the selections' borders (168 triangles of quality below 0.3 on the
G2X-like's 20 mm tube, where mmgs leaves none below 0.4).
"""

from __future__ import annotations

import mmgpy
import numpy as np
import pymeshlab
from scipy.spatial import cKDTree

from ivccommon.errors import EmptyResultError
from ivccommon.schemas import RemeshParams
from ivccommon.surface.mesh import SurfaceMesh
from ivccommon.surface.reconstruction import is_closed_manifold

#: A patch is planar when its vertices lie within this distance (mm) of their best-fit plane.
PLANE_TOLERANCE_MM = 1e-3


def _plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centroid, unit normal and largest deviation (mm) of the best-fit plane of ``points``."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    normal = vt[2]
    return centre, normal, float(np.abs((points - centre) @ normal).max())


def _inside_triangles_2d(points: np.ndarray, triangles: np.ndarray, tol: float) -> np.ndarray:
    """Whether each 2D point (p, 2) lies in any of the 2D triangles (t, 3, 2), within ``tol`` mm."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    ab, ac = b - a, c - a
    orientation = np.sign(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0])
    inside = np.zeros(len(points), bool)
    for start in range(0, len(points), 256):
        p = points[start : start + 256, None, :]
        signs = []
        for u, w in ((a, b), (b, c), (c, a)):
            edge = w - u
            length = np.maximum(np.linalg.norm(edge, axis=1), 1e-300)
            signs.append((edge[:, 0] * (p[..., 1] - u[:, 1]) - edge[:, 1] * (p[..., 0] - u[:, 0])) / length)
        signs = np.stack(signs)
        inside[start : start + 256] = (signs * orientation[None, None, :] >= -tol).all(axis=0).any(axis=1)
    return inside


def repair_planar_patches(reference: SurfaceMesh, surface: SurfaceMesh) -> SurfaceMesh:
    """Make every planar patch of ``reference`` (except ``wall``) exactly the triangles of ``surface`` on it.

    For each patch of ``reference`` whose vertices lie on one plane (within
    :data:`PLANE_TOLERANCE_MM`): triangles of ``surface`` labelled with it but not lying on that
    plane get the patch of the nearest ``reference`` triangle of another patch (by centroid); and
    triangles lying on the plane whose centroid falls inside the reference patch get it. Both
    surfaces must share ``patch_names``; vertices in LPS mm.
    """
    if surface.patch_names != reference.patch_names:
        raise ValueError("repair_planar_patches needs two surfaces with the same patch_names")
    patch = surface.face_patch.copy()
    new_corners = surface.vertices_mm[surface.faces]
    new_centroids = new_corners.mean(axis=1)
    old_centroids = reference.vertices_mm[reference.faces].mean(axis=1)
    for index, name in enumerate(reference.patch_names):
        old = reference.face_patch == index
        if name == "wall" or not old.any() or old.all():
            continue
        old_corners = reference.vertices_mm[reference.faces[old]]
        centre, normal, deviation = _plane(old_corners.reshape(-1, 3))
        if deviation > PLANE_TOLERANCE_MM:
            continue
        on_plane = (np.abs((new_corners - centre) @ normal) <= PLANE_TOLERANCE_MM).all(axis=1)
        stray = (patch == index) & ~on_plane
        if stray.any():
            others = np.flatnonzero(~old)
            _, nearest = cKDTree(old_centroids[others]).query(new_centroids[stray])
            patch[stray] = reference.face_patch[others[nearest]]
        candidates = np.flatnonzero(on_plane & (patch != index))
        if len(candidates):
            u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
            u /= np.linalg.norm(u)
            basis = np.stack([u, np.cross(normal, u)], axis=1)
            inside = _inside_triangles_2d((new_centroids[candidates] - centre) @ basis,
                                          (old_corners - centre) @ basis, PLANE_TOLERANCE_MM)
            patch[candidates[inside]] = index
    return SurfaceMesh(surface.vertices_mm, surface.faces, patch, surface.patch_names)


def remesh_isotropic(surface: SurfaceMesh, params: RemeshParams | None = None) -> SurfaceMesh:
    """Remesh ``surface`` to edges of ``params.target_edge_mm`` (mm), keeping its patches.

    Parameters
    ----------
    surface : SurfaceMesh
        Triangle surface in LPS mm, with its boundary patches (``wall``, caps).
    params : RemeshParams, optional
        ``target_edge_mm`` (None: return ``surface`` unchanged), ``iterations`` and
        ``feature_angle_deg`` (dihedral angle above which an edge is kept as a feature).

    Returns
    -------
    SurfaceMesh
        New triangles with the same ``patch_names``; every triangle carries the patch of the old
        triangle it was made from, and planar caps are restored exactly
        (:func:`repair_planar_patches`). Closed and manifold when the input was.

    Raises
    ------
    EmptyResultError
        If remeshing removed every triangle, or opened or broke a closed manifold surface.
    """
    params = params or RemeshParams()
    if params.target_edge_mm is None:
        return surface
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=surface.vertices_mm, face_matrix=surface.faces,
                                    f_scalar_array=surface.face_patch.astype(np.float64)))
    meshset.meshing_isotropic_explicit_remeshing(
        targetlen=pymeshlab.PureValue(params.target_edge_mm),
        featuredeg=params.feature_angle_deg,
        iterations=params.iterations,
    )
    meshset.meshing_remove_unreferenced_vertices()
    mesh = meshset.current_mesh()
    if mesh.face_number() == 0:
        raise EmptyResultError("isotropic remeshing removed every triangle")
    vertices, faces = mesh.vertex_matrix(), mesh.face_matrix().astype(np.int64)
    if mesh.has_face_scalar():
        patch = np.clip(np.rint(mesh.face_scalar_array()), 0, len(surface.patch_names) - 1).astype(np.int32)
    else:  # older MeshLab builds that drop face attributes: nearest old triangle by centroid
        old_centroids = surface.vertices_mm[surface.faces].mean(axis=1)
        _, nearest = cKDTree(old_centroids).query(vertices[faces].mean(axis=1))
        patch = surface.face_patch[nearest]
    remeshed = repair_planar_patches(surface, SurfaceMesh(vertices, faces, patch, surface.patch_names))
    if is_closed_manifold(surface) and not is_closed_manifold(remeshed):
        raise EmptyResultError("isotropic remeshing did not keep the surface closed and manifold")
    return remeshed


def remesh_to_sizes(surface: SurfaceMesh, sizes_mm: np.ndarray, *, hausdorff_mm: float,
                    region: np.ndarray | None = None, gradation: float = 1.3) -> SurfaceMesh:
    """Remesh ``surface`` so that its edges near each vertex are about ``sizes_mm`` (one per vertex, mm) long; only
    the triangles of ``region`` (a mask over the faces; all by default), the others kept exactly as they are.

    MMG's ``mmgs`` splits, collapses, swaps and moves on its own smooth model of the input, keeping the boundary
    between patches as ridges (each patch is an MMG reference), the region's border as required edges, and no
    farther than ``hausdorff_mm`` from the input (a planar cap stays planar; MMG refines wherever a coarser triangle
    would stray farther, so on a segmented, slightly bumpy wall a small bound refines everything); ``gradation``
    caps the ratio of neighbouring edges. (Marking triangles as required made MMG 5.8 ignore the sizes altogether.)

    Raises EmptyResultError when MMG fails or the result is not closed and manifold though the input was.
    """
    sizes_mm = np.asarray(sizes_mm, float)
    if sizes_mm.shape != (len(surface.vertices_mm),) or not np.all(sizes_mm > 0):
        raise ValueError("one positive size per vertex")
    region = np.ones(len(surface.faces), bool) if region is None else np.asarray(region, bool)
    if not region.any():
        return surface
    used, local = np.unique(surface.faces[region], return_inverse=True)
    local = local.reshape(-1, 3)
    sides = np.sort(np.concatenate([local[:, [0, 1]], local[:, [1, 2]], local[:, [2, 0]]]), axis=1)
    sides, count = np.unique(sides, axis=0, return_counts=True)
    border = sides[count == 1]
    mesh = mmgpy.MmgMeshS()
    mesh.set_mesh_size(len(used), len(local), len(border))
    mesh.set_vertices(np.ascontiguousarray(surface.vertices_mm[used], float))
    mesh.set_triangles(local.astype(np.int32), (surface.face_patch[region] + 1).astype(np.int32))
    if len(border):
        mesh.set_edges(border.astype(np.int32), np.zeros(len(border), np.int32))
    mesh.set_field("metric", sizes_mm[used].reshape(-1, 1))
    if len(border):
        mesh.set_required_edges(np.arange(len(border), dtype=np.int32))
    try:
        mesh.remesh(hausd=hausdorff_mm, hgrad=gradation, verbose=-1)
    except RuntimeError as exc:
        raise EmptyResultError(f"MMG could not remesh the surface: {exc}") from exc
    points, (triangles, references) = mesh.get_vertices(), mesh.get_triangles_with_refs()
    ids = len(surface.vertices_mm) + np.arange(len(points))  # new vertices after the old ones...
    if len(border):  # ...but the border's own, which MMG kept where they were
        ends = used[np.unique(border)]
        offset, match = cKDTree(points).query(surface.vertices_mm[ends])
        if offset.max() > 1e-9:
            raise EmptyResultError(f"MMG moved the remeshed region's border by {offset.max():.2g} mm")
        ids[match] = ends
    faces = np.vstack([surface.faces[~region], ids[triangles]])
    patches = np.concatenate([surface.face_patch[~region], references - 1])
    kept, renumbered = np.unique(faces, return_inverse=True)
    remeshed = SurfaceMesh(np.vstack([surface.vertices_mm, points])[kept], renumbered.reshape(-1, 3),
                           patches.astype(np.int32), surface.patch_names)
    if is_closed_manifold(surface) and not is_closed_manifold(remeshed):
        raise EmptyResultError("MMG's remeshing did not keep the surface closed and manifold")
    return remeshed
