"""CFD volume meshes of the vessel lumen (minus a deployed filter): prism boundary layers and tetrahedra."""

from ivccommon.meshing.core import MeshingError
from ivccommon.meshing.volume import build_volume_mesh

__all__ = ["MeshingError", "build_volume_mesh"]
