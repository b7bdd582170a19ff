"""CFD volume meshes of the vessel lumen less a deployed filter: prism boundary layers and tetrahedra."""

from ivccommon.errors import MeshingError
from ivccommon.meshing.volume import build_volume_mesh

__all__ = ["MeshingError", "build_volume_mesh"]
