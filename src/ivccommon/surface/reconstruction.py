"""Coarsen an over-refined marching-cubes surface by screened Poisson reconstruction (pymeshlab).

Why: marching cubes puts about one vertex per boundary voxel face, so its mean edge length
follows the voxel size. On the paper's patient CT (0.87 × 0.87 × 1.5 mm) that is ≈ 1.1 mm, close
to the 0.8 mm the volume mesher wants; on its idealized-model CT (0.44 × 0.44 × 0.6 mm) it is
≈ 0.5 mm, which gives about 4× the triangles the mesher needs (205 k instead of ~50 k on the
`idealized` phantom) and keeps the voxel staircase. Step 4 of the paper's chain (docs/science.md
§1) rebuilds such a surface by Poisson reconstruction at a coarser resolution.

How: MeshLab's screened Poisson filter (Kazhdan and Hoppe 2013) through pymeshlab
(``generate_surface_reconstruction_screened_poisson``) on the input's vertices with their
area-weighted outward vertex normals. The octree depth and the ``scale`` of its bounding cube are
chosen together so that the octree cell — and with it the result's mean edge, measured at
≈ 0.97 cell on the phantoms — is close to the target edge. The result is checked: spurious small
components are dropped (the largest one is kept), the orientation is made outward, and if the
mean edge is still more than 10% off the target an isotropic remeshing pass (pymeshlab
``meshing_isotropic_explicit_remeshing``) brings it there. It must come out as one watertight,
manifold component, otherwise :class:`~ivccommon.errors.EmptyResultError` is raised.

The result has a single ``wall`` patch: this step runs before the ends are capped.
"""

from __future__ import annotations

import math

import numpy as np
import pymeshlab
import trimesh
from scipy import sparse
from scipy.sparse import csgraph

from ivccommon.errors import EmptyResultError
from ivccommon.schemas import ReconstructionParams
from ivccommon.surface.extraction import signed_volume_mm3
from ivccommon.surface.mesh import SurfaceMesh

#: Mean edge length of MeshLab's screened Poisson output, in octree cells (measured on the phantoms).
_EDGE_PER_CELL = 0.97
#: Smallest ``scale`` (bounding-cube size / bounding-box size) given to the Poisson filter.
_MIN_SCALE = 1.1
#: Remesh after Poisson when its mean edge is further than this from the target (relative).
_EDGE_TOLERANCE = 0.10


def mean_edge_length_mm(surface: SurfaceMesh) -> float:
    """Mean length (mm) of the triangle edges, each interior edge counted once per triangle."""
    v = surface.vertices_mm[surface.faces]
    return float(np.linalg.norm(v - np.roll(v, -1, axis=1), axis=2).mean())


def is_over_refined(surface: SurfaceMesh, params: ReconstructionParams | None = None) -> bool:
    """True when the mean edge is below ``params.over_refined_ratio * params.target_edge_mm``.

    With the defaults (0.75 × 0.8 mm = 0.6 mm) the marching-cubes surface of the `patient`
    resolution phantom (mean edge ≈ 1.1 mm) is not over-refined; the `idealized` one (≈ 0.5 mm) is.
    """
    params = params or ReconstructionParams()
    return mean_edge_length_mm(surface) < params.over_refined_ratio * params.target_edge_mm


def _octree(extent_mm: float, target_edge_mm: float) -> tuple[int, float]:
    """Octree depth and bounding-cube scale whose cell size gives edges of ``target_edge_mm``."""
    cell = target_edge_mm / _EDGE_PER_CELL
    depth = max(4, math.ceil(math.log2(_MIN_SCALE * extent_mm / cell)))
    return depth, cell * 2**depth / extent_mm


def _largest_component(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The connected component (through shared vertices) with the most triangles, reindexed."""
    n = len(vertices)
    rows = np.repeat(np.arange(len(faces)), 3)
    incidence = sparse.csr_matrix((np.ones(rows.size), (rows, faces.ravel())), shape=(len(faces), n))
    count, labels = csgraph.connected_components(incidence.T @ incidence, directed=False)
    if count > 1:
        face_label = labels[faces[:, 0]]
        keep = faces[face_label == np.bincount(face_label).argmax()]
    else:
        keep = faces
    used, inverse = np.unique(keep, return_inverse=True)
    return vertices[used], inverse.reshape(-1, 3)


def _remesh(vertices: np.ndarray, faces: np.ndarray, target_edge_mm: float) -> tuple[np.ndarray, np.ndarray]:
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces))
    meshset.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PureValue(target_edge_mm), iterations=5)
    mesh = meshset.current_mesh()
    return mesh.vertex_matrix(), mesh.face_matrix().astype(np.int64)


def poisson_reconstruction(surface: SurfaceMesh, params: ReconstructionParams | None = None) -> SurfaceMesh:
    """Screened Poisson surface of ``surface`` with a mean edge close to ``params.target_edge_mm``.

    Parameters
    ----------
    surface : SurfaceMesh
        Closed surface with outward normals, LPS mm (typically a marching-cubes surface).
    params : ReconstructionParams, optional
        ``target_edge_mm`` sets the resolution; the other fields are not used here.

    Returns
    -------
    SurfaceMesh
        One watertight, manifold component, triangles counter-clockwise seen from outside, mean
        edge within ±10% of the target (±25% is guaranteed by the tests), one ``wall`` patch.
        On the phantoms its enclosed volume is within 0.2% of the input's.

    Raises
    ------
    EmptyResultError
        If the reconstruction is not a closed manifold surface.
    """
    params = params or ReconstructionParams()
    target = params.target_edge_mm
    mesh = trimesh.Trimesh(surface.vertices_mm, surface.faces, process=False)
    normals = np.asarray(mesh.vertex_normals)
    if signed_volume_mm3(surface.vertices_mm, surface.faces) < 0:
        normals = -normals
    extent = float(np.ptp(surface.vertices_mm, axis=0).max())
    depth, scale = _octree(extent, target)

    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=surface.vertices_mm, v_normals_matrix=normals))
    # one thread: with MeshLab's OpenMP threads the filter stalled for 10-50 s on a busy 2-core machine
    meshset.generate_surface_reconstruction_screened_poisson(depth=depth, scale=scale, preclean=False, threads=1)
    result = meshset.current_mesh()
    vertices, faces = result.vertex_matrix(), result.face_matrix().astype(np.int64)
    if len(faces) == 0:
        raise EmptyResultError("screened Poisson reconstruction produced no triangles")
    vertices, faces = _largest_component(vertices, faces)
    if signed_volume_mm3(vertices, faces) < 0:
        faces = faces[:, ::-1].copy()
    rebuilt = SurfaceMesh(vertices, faces)
    if abs(mean_edge_length_mm(rebuilt) / target - 1) > _EDGE_TOLERANCE:
        vertices, faces = _largest_component(*_remesh(vertices, faces, target))
        rebuilt = SurfaceMesh(vertices, faces)

    if not is_closed_manifold(rebuilt):
        raise EmptyResultError("screened Poisson reconstruction did not give a closed manifold surface")
    return rebuilt


def is_closed_manifold(surface: SurfaceMesh) -> bool:
    """No boundary edge, no non-manifold edge or vertex (MeshLab's topological measures)."""
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=surface.vertices_mm, face_matrix=surface.faces))
    topology = meshset.get_topological_measures()
    return (topology["boundary_edges"] == 0 and topology["non_two_manifold_edges"] == 0
            and topology["non_two_manifold_vertices"] == 0)


def reconstruct_if_over_refined(
    surface: SurfaceMesh, params: ReconstructionParams | None = None
) -> tuple[SurfaceMesh, bool]:
    """Apply :func:`poisson_reconstruction` as ``params.poisson`` says; returns (surface, whether it ran).

    ``"auto"`` runs it only when :func:`is_over_refined`; ``"always"`` and ``"never"`` do what they say.
    """
    params = params or ReconstructionParams()
    run = params.poisson == "always" or (params.poisson == "auto" and is_over_refined(surface, params))
    return (poisson_reconstruction(surface, params), True) if run else (surface, False)
