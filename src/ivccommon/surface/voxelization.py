"""A closed surface back to a label map (VTK's vtkPolyDataToImageStencil), for stages that need voxels.

The centerline is computed on voxels; a user who has only a surface (``ivc centerline SURFACE``)
gets it voxelized here on an axis-aligned grid in LPS mm.
"""

from __future__ import annotations

import numpy as np
from vtkmodules.util.numpy_support import vtk_to_numpy
from vtkmodules.vtkCommonDataModel import vtkImageData
from vtkmodules.vtkImagingStencil import vtkImageStencil, vtkPolyDataToImageStencil

from ivccommon.imaging.volume import LabelMap
from ivccommon.surface.mesh import SurfaceMesh, to_polydata


def label_from_surface(surface: SurfaceMesh, *, spacing_mm: float = 0.5, margin_mm: float = 2.0) -> LabelMap:
    """Voxels (label 1) whose centres lie inside ``surface``, on an axial grid of ``spacing_mm``.

    Parameters
    ----------
    surface : SurfaceMesh
        A closed surface in LPS mm.
    spacing_mm : float
        Isotropic voxel size, mm.
    margin_mm : float
        Background added around the surface's bounding box, mm.
    """
    if spacing_mm <= 0 or margin_mm < 0:
        raise ValueError("spacing_mm must be positive and margin_mm non-negative")
    low = surface.vertices_mm.min(axis=0) - margin_mm
    high = surface.vertices_mm.max(axis=0) + margin_mm
    shape_ijk = np.ceil((high - low) / spacing_mm).astype(int) + 1
    blank = vtkImageData()
    blank.SetSpacing(spacing_mm, spacing_mm, spacing_mm)
    blank.SetOrigin(*low)
    blank.SetDimensions(*(int(n) for n in shape_ijk))
    blank.AllocateScalars(3, 1)  # VTK_UNSIGNED_CHAR
    blank.GetPointData().GetScalars().Fill(1)
    stencil = vtkPolyDataToImageStencil()
    stencil.SetInputData(to_polydata(surface))
    stencil.SetOutputOrigin(*low)
    stencil.SetOutputSpacing(spacing_mm, spacing_mm, spacing_mm)
    stencil.SetOutputWholeExtent(0, int(shape_ijk[0]) - 1, 0, int(shape_ijk[1]) - 1, 0, int(shape_ijk[2]) - 1)
    stencil.Update()
    cut = vtkImageStencil()
    cut.SetInputData(blank)
    cut.SetStencilConnection(stencil.GetOutputPort())
    cut.ReverseStencilOff()
    cut.SetBackgroundValue(0)
    cut.Update()
    array = vtk_to_numpy(cut.GetOutput().GetPointData().GetScalars()).reshape(tuple(shape_ijk[::-1]))
    return LabelMap(array.astype(np.uint8), (spacing_mm,) * 3, low, np.eye(3))
