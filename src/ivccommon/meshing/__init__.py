"""CFD volume meshes of the vessel lumen: prism boundary layers and tetrahedra (a deployed filter is to come)."""

from ivccommon.meshing.core import MeshingError
from ivccommon.meshing.volume import build_volume_mesh

__all__ = ["MeshingError", "build_volume_mesh"]
