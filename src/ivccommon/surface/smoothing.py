"""Surface smoothing: HC-Laplacian (trimesh), plain Laplacian and Taubin (MeshLab via pymeshlab).

HC-Laplacian (Vollmer, Mencl and Müller 1999) is the default because after each Laplacian step it
pushes vertices back towards the input surface, which keeps the vessel's volume where a plain
Laplacian shrinks it. It runs through trimesh's ``filter_humphrey`` (the same algorithm), not
MeshLab's filter: MeshLab's HC filter makes one pass per call anchored to the positions at that
call, so passes drift; on the `idealized` phantom's surface it lost 0.8% of the volume per pass
(7.8% after 10) and made self-intersections, while ``filter_humphrey`` (α = 0.1, β = 0.5) kept
it within 0.5% after 30 passes. Connectivity and patches are unchanged: only vertices move.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pymeshlab
import trimesh

from ivccommon.schemas import SmoothingParams
from ivccommon.surface.mesh import SurfaceMesh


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
    if params.iterations == 0:
        return surface
    return surface.with_vertices(_SMOOTHERS[params.method](surface, params))
