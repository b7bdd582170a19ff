"""Surface smoothing through MeshLab's filters (pymeshlab).

HC-Laplacian (Vollmer, Mencl and Müller 1999) is the default because it pushes each vertex back
towards its previous position after the Laplacian step, which keeps the vessel's volume where a
plain Laplacian shrinks it. Connectivity and patches are unchanged: only vertices move.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import pymeshlab
from pydantic import BaseModel, Field

from ivccommon.surface.mesh import SurfaceMesh

SmoothingMethod = Literal["hc-laplacian", "laplacian", "taubin"]


class SmoothingParams(BaseModel):
    """Parameters of :func:`smooth_surface`."""

    method: SmoothingMethod = Field("hc-laplacian", description="smoothing filter")
    iterations: int = Field(10, ge=0, le=500, description="number of smoothing passes")


_FILTERS: dict[str, Callable[[pymeshlab.MeshSet], None]] = {
    "hc-laplacian": lambda ms: ms.apply_coord_hc_laplacian_smoothing(),
    "laplacian": lambda ms: ms.apply_coord_laplacian_smoothing(stepsmoothnum=1),
    "taubin": lambda ms: ms.apply_coord_taubin_smoothing(stepsmoothnum=1),
}


def smooth_surface(surface: SurfaceMesh, *, params: SmoothingParams | None = None) -> SurfaceMesh:
    """Smooth a surface by ``params.iterations`` passes of ``params.method``; vertices in LPS mm.

    Returns a new SurfaceMesh with the same triangles and patches; the input is not modified.
    """
    params = params or SmoothingParams()
    if params.iterations == 0:
        return surface
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(vertex_matrix=surface.vertices_mm, face_matrix=surface.faces))
    step = _FILTERS[params.method]
    for _ in range(params.iterations):
        step(meshset)
    smoothed = meshset.current_mesh()
    if smoothed.vertex_number() != len(surface.vertices_mm) or smoothed.face_number() != len(surface.faces):
        raise RuntimeError("pymeshlab changed the mesh connectivity while smoothing")
    return surface.with_vertices(smoothed.vertex_matrix())
