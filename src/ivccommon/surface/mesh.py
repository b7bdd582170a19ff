"""The SurfaceMesh type (triangles in LPS mm with named boundary patches) and its VTP/STL files.

Files are written and read with VTK (``vtkXMLPolyDataWriter`` / ``vtkSTLWriter`` and readers).
VTP keeps the patches as the cell array ``patch`` and their names as the field array
``PatchNames``; STL has no place for them, so an STL reads back as a single ``wall`` patch.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray, vtk_to_numpy
from vtkmodules.vtkCommonCore import vtkPoints, vtkStringArray
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkFiltersCore import vtkTriangleFilter
from vtkmodules.vtkIOGeometry import vtkSTLReader, vtkSTLWriter
from vtkmodules.vtkIOXML import vtkXMLPolyDataReader, vtkXMLPolyDataWriter

from ivccommon.errors import EmptyResultError, InvalidInputError

SURFACE_SUFFIXES = (".vtp", ".stl")


@dataclass(frozen=True, eq=False)
class SurfaceMesh:
    """A triangle surface.

    Attributes
    ----------
    vertices_mm : ndarray, shape (n, 3), float64
        Vertex positions in LPS mm.
    faces : ndarray, shape (m, 3), int64
        Vertex indices of each triangle, counter-clockwise seen from outside (normals point out).
    face_patch : ndarray, shape (m,), int32
        Index into ``patch_names`` for each triangle.
    patch_names : tuple of str
        Names of the boundary patches (``wall``, later ``inlet_iliac_left`` and so on).
    """

    vertices_mm: np.ndarray
    faces: np.ndarray
    face_patch: np.ndarray = field(default=None)  # type: ignore[assignment]
    patch_names: tuple[str, ...] = ("wall",)

    def __post_init__(self) -> None:
        vertices = np.ascontiguousarray(self.vertices_mm, dtype=np.float64)
        faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
            raise InvalidInputError("a surface needs vertices of shape (n, 3) and triangles of shape (m, 3)")
        if len(faces) == 0:
            raise EmptyResultError("the surface has no triangles")
        if faces.min() < 0 or faces.max() >= len(vertices):
            raise InvalidInputError("a triangle refers to a vertex that does not exist")
        patch = np.zeros(len(faces), np.int32) if self.face_patch is None else np.asarray(self.face_patch)
        if patch.shape != (len(faces),) or patch.min() < 0 or patch.max() >= len(self.patch_names):
            raise InvalidInputError("face_patch must give a valid patch index for every triangle")
        object.__setattr__(self, "vertices_mm", vertices)
        object.__setattr__(self, "faces", faces)
        object.__setattr__(self, "face_patch", patch.astype(np.int32))
        object.__setattr__(self, "patch_names", tuple(self.patch_names))

    def with_vertices(self, vertices_mm: np.ndarray) -> SurfaceMesh:
        """The same connectivity and patches with moved vertices."""
        return SurfaceMesh(vertices_mm, self.faces, self.face_patch, self.patch_names)


def unique_edges(faces: np.ndarray) -> np.ndarray:
    """The edges (k, 2) of triangles ``faces``, each once, smaller vertex id first."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(directed, axis=1), axis=0)


def to_polydata(surface: SurfaceMesh) -> vtkPolyData:
    """The surface as ``vtkPolyData`` with ``patch`` cell data and ``PatchNames`` field data."""
    points = vtkPoints()
    points.SetData(numpy_to_vtk(surface.vertices_mm, deep=True))
    cells = vtkCellArray()
    offsets = np.arange(0, 3 * len(surface.faces) + 1, 3, dtype=np.int64)
    cells.SetData(numpy_to_vtkIdTypeArray(offsets, deep=True),
                  numpy_to_vtkIdTypeArray(surface.faces.ravel().astype(np.int64), deep=True))
    polydata = vtkPolyData()
    polydata.SetPoints(points)
    polydata.SetPolys(cells)
    patch = numpy_to_vtk(surface.face_patch, deep=True)
    patch.SetName("patch")
    polydata.GetCellData().AddArray(patch)
    names = vtkStringArray()
    names.SetName("PatchNames")
    for name in surface.patch_names:
        names.InsertNextValue(name)
    polydata.GetFieldData().AddArray(names)
    return polydata


def from_polydata(polydata: vtkPolyData) -> SurfaceMesh:
    """A SurfaceMesh from triangle ``vtkPolyData`` (other polygons are triangulated)."""
    triangles = vtkTriangleFilter()
    triangles.SetInputData(polydata)
    triangles.PassVertsOff()
    triangles.PassLinesOff()
    triangles.Update()
    data = triangles.GetOutput()
    if data.GetNumberOfPolys() == 0:
        raise EmptyResultError("the file holds no triangles")
    vertices = vtk_to_numpy(data.GetPoints().GetData()).astype(np.float64)
    connectivity = vtk_to_numpy(data.GetPolys().GetConnectivityArray()).reshape(-1, 3)
    patch_array = data.GetCellData().GetArray("patch")
    names_array = data.GetFieldData().GetAbstractArray("PatchNames")
    if patch_array is not None and names_array is not None:
        patch = vtk_to_numpy(patch_array).astype(np.int32)
        names = tuple(names_array.GetValue(i) for i in range(names_array.GetNumberOfValues()))
        return SurfaceMesh(vertices, connectivity, patch, names)
    return SurfaceMesh(vertices, connectivity)


def write_surface(surface: SurfaceMesh, path: str | Path) -> Path:
    """Write ``.vtp`` (binary XML, patches kept) or ``.stl`` (binary) atomically; returns the path."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SURFACE_SUFFIXES:
        raise InvalidInputError(f"a surface file must end in .vtp or .stl, got {path.name!r}")
    if suffix == ".vtp":
        return write_polydata(to_polydata(surface), path)
    writer = vtkSTLWriter()
    writer.SetFileTypeToBinary()
    return write_polydata(to_polydata(surface), path, writer=writer)


def write_polydata(polydata: vtkPolyData, path: Path, *, writer=None) -> Path:
    """Write ``polydata`` atomically (temporary file, then rename); VTP (zlib) unless a writer is given."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if writer is None:
        writer = vtkXMLPolyDataWriter()
        writer.SetDataModeToAppended()
        writer.SetCompressorTypeToZLib()
    handle, temporary = tempfile.mkstemp(suffix=path.suffix, dir=path.parent, prefix=f".{path.stem}.")
    os.close(handle)
    try:
        writer.SetFileName(temporary)
        writer.SetInputData(polydata)
        if writer.Write() != 1:
            raise OSError(f"VTK could not write {path.name}")
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.unlink(temporary)
    return path


def read_surface(path: str | Path) -> SurfaceMesh:
    """Read a ``.vtp`` or ``.stl`` surface (STL vertices are merged)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SURFACE_SUFFIXES or not path.is_file():
        raise InvalidInputError(f"{path.name!r} is not a .vtp or .stl surface file")
    reader = vtkXMLPolyDataReader() if suffix == ".vtp" else vtkSTLReader()
    reader.SetFileName(str(path))
    reader.Update()
    output = reader.GetOutput()
    if output is None or output.GetNumberOfPoints() == 0:
        raise InvalidInputError(f"{path.name!r} could not be read as a surface")
    return from_polydata(output)
