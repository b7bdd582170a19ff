"""Marching-cubes surface of a label map, in LPS millimetres (scikit-image's Lewiner variant).

The label is cropped to its bounding box and padded with one background voxel on every side, so
a vessel cut by the edge of the scan still gives a closed surface (flat at the cut). Vertices are
found in voxel indices and mapped to LPS mm through the volume's full affine, which keeps oblique
and anisotropic grids right; triangles are oriented so that normals point out of the lumen.
"""

from __future__ import annotations

import numpy as np
from skimage import measure

from ivccommon.errors import EmptyResultError
from ivccommon.imaging.volume import LabelMap
from ivccommon.surface.mesh import SurfaceMesh


def signed_volume_mm3(vertices_mm: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume (mm³) by the divergence theorem; negative when triangles face inwards."""
    a, b, c = (vertices_mm[faces[:, n]] for n in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def marching_cubes_surface(label: LabelMap, *, label_value: int | None = None) -> SurfaceMesh:
    """Triangle surface of the voxels of ``label`` equal to ``label_value`` (any non-zero if None).

    Parameters
    ----------
    label : LabelMap
        Segmentation, array shape (nk, nj, ni).
    label_value : int, optional
        The structure to mesh; all non-zero voxels when omitted.

    Returns
    -------
    SurfaceMesh
        Closed surface at the 0.5 iso-level of the binary mask, one ``wall`` patch, LPS mm.

    Raises
    ------
    EmptyResultError
        If the label has no voxel of the structure.
    """
    mask = label.array > 0 if label_value is None else label.array == label_value
    occupied = np.argwhere(mask)
    if len(occupied) == 0:
        raise EmptyResultError("the label map is empty: there is no structure to build a surface from")
    low = occupied.min(axis=0)
    high = occupied.max(axis=0) + 1
    cropped = mask[low[0] : high[0], low[1] : high[1], low[2] : high[2]]
    padded = np.pad(cropped, 1).astype(np.float32)
    vertices_kji, faces, _normals, _values = measure.marching_cubes(padded, level=0.5, allow_degenerate=False)
    vertices_kji += low - 1
    vertices_mm = label.index_to_world(vertices_kji[:, ::-1])
    faces = faces.astype(np.int64)
    if signed_volume_mm3(vertices_mm, faces) < 0:
        faces = faces[:, ::-1].copy()
    return SurfaceMesh(vertices_mm, faces)
