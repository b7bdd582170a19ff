"""What a clot meets in a flow result: the velocity anywhere, the vessel wall, the inlets and outlets, and the
filter's wires (SI units: m, m/s).

The velocity is the solver's cell-centre field interpolated by inverse squared distance from the eight
nearest cells. Walls are the wall patch's faces (and the inlet caps: a clot does not swim back up an
iliac vein), each with its outward normal; the gap of a point to the wall is measured along the
normal of the nearest face. The wires are the deployed filter's centrelines every quarter millimetre
with their radii: all of them, also those the mesher cut near the wall, because the clot meets the
device, not its mesh.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from ivccommon.errors import InvalidInputError

NEIGHBOURS = 8
WIRE_SPACING_MM = 0.25


@dataclass(frozen=True)
class Faces:
    """Boundary faces: centres (n, 3) m, outward unit normals (n, 3), areas (n,) m², velocity (n, 3) m/s."""

    centres: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    velocity: np.ndarray | None = None


@dataclass(frozen=True)
class Port:
    """An inlet or outlet: its faces, its centre and normal (outward), and the radius of its opening (m)."""

    name: str
    faces: Faces
    centre: np.ndarray
    normal: np.ndarray
    radius_m: float


class FlowField:
    """A steady flow result, read from the directory ``ivc cfd`` wrote."""

    def __init__(self, result_dir: Path) -> None:
        result_dir = Path(result_dir)
        for name in ("flow.vtu", "metrics.json", "wall_shear_vessel.vtp"):
            if not (result_dir / name).is_file():
                raise InvalidInputError(f"{result_dir} holds no flow result ({name} missing); make one with `ivc cfd`")
        metrics = json.loads((result_dir / "metrics.json").read_text())
        self.density_kg_m3 = float(metrics.get("density_kg_m3", 1060.0))
        self.nu_m2_s = float(metrics.get("nu_m2_s", 4.4e-6))
        self.centres, self.velocity = _cells(result_dir / "flow.vtu")
        self._cells = cKDTree(self.centres)
        self.inlets = [_port(p) for p in sorted(result_dir.glob("boundary_inlet*.vtp"))]
        self.outlets = [_port(p) for p in sorted(result_dir.glob("boundary_outlet*.vtp"))]
        if not self.inlets or not self.outlets:
            raise InvalidInputError(f"{result_dir} lacks the inlet and outlet patches (boundary_*.vtp); "
                                    "run `ivc cfd` again with this version")
        self.vessel = _faces(result_dir / "wall_shear_vessel.vtp")
        self._vessel = cKDTree(self.vessel.centres)
        walls = [self.vessel, *(p.faces for p in self.inlets)]
        self._wall_normals = np.concatenate([w.normals for w in walls])
        self._wall_centres = np.concatenate([w.centres for w in walls])
        self._walls = cKDTree(self._wall_centres)
        self.filter_name, self.wire_points, self.wire_radii = None, np.empty((0, 3)), np.empty(0)
        deployed = result_dir / "filter_deployed.json"
        if deployed.is_file():
            from ivccommon.meshing.filter import load_deployed, wire_samples

            wires = load_deployed(deployed)
            samples = wire_samples(wires, WIRE_SPACING_MM)
            self.filter_name = wires.design.name
            self.wire_points, self.wire_radii = samples.points_mm * 1e-3, samples.radius_mm * 1e-3
        self._wires = cKDTree(self.wire_points) if len(self.wire_points) else None

    def velocity_at(self, points: np.ndarray) -> np.ndarray:
        """Fluid velocity (n, 3) m/s at ``points`` (n, 3) m."""
        distance, index = self._cells.query(points, k=NEIGHBOURS)
        weights = 1.0 / np.maximum(distance, 1e-9) ** 2
        weights /= weights.sum(axis=1, keepdims=True)
        return np.einsum("nk,nkc->nc", weights, self.velocity[index])

    def wall_gap(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance inside the wall (m, positive inside the lumen) and the wall's outward normal."""
        _, index = self._walls.query(points)
        normals = self._wall_normals[index]
        return np.einsum("nc,nc->n", self._wall_centres[index] - points, normals), normals

    def vessel_depth(self, points: np.ndarray) -> np.ndarray:
        """Distance from ``points`` to the nearest vessel wall face centre, m."""
        return self._vessel.query(points)[0]

    def wire_gap(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance from ``points`` to the nearest wire's surface (m; inf without a filter) and the unit
        direction from that wire to the point."""
        if self._wires is None:
            return np.full(len(points), np.inf), np.zeros_like(points)
        distance, index = self._wires.query(points)
        away = (points - self.wire_points[index]) / np.maximum(distance, 1e-12)[:, None]
        return distance - self.wire_radii[index], away


def _read(path: Path, reader_class):
    reader = reader_class()
    reader.SetFileName(str(path))
    reader.Update()
    return reader.GetOutput()


def _cells(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkFiltersCore import vtkCellCenters
    from vtkmodules.vtkIOXML import vtkXMLUnstructuredGridReader

    grid = _read(path, vtkXMLUnstructuredGridReader)
    centres = vtkCellCenters()
    centres.SetInputData(grid)
    centres.VertexCellsOff()
    centres.Update()
    return (vtk_to_numpy(centres.GetOutput().GetPoints().GetData()).astype(float),
            vtk_to_numpy(grid.GetCellData().GetArray("U")).astype(float))


def _faces(path: Path) -> Faces:
    """A patch's faces with their area vectors by Newell's formula (OpenFOAM orders a boundary face's points
    so that it points out of the domain)."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader

    patch = _read(path, vtkXMLPolyDataReader)
    points = vtk_to_numpy(patch.GetPoints().GetData()).astype(float)
    polys = patch.GetPolys()
    offsets = vtk_to_numpy(polys.GetOffsetsArray()).astype(np.int64)
    connectivity = vtk_to_numpy(polys.GetConnectivityArray()).astype(np.int64)
    counts = np.diff(offsets)
    face_of = np.repeat(np.arange(len(counts)), counts)
    position = np.arange(len(connectivity)) - np.repeat(offsets[:-1], counts)
    following = connectivity[offsets[:-1][face_of] + (position + 1) % counts[face_of]]
    here, there = points[connectivity], points[following]
    area_vectors = np.zeros((len(counts), 3))
    np.add.at(area_vectors, face_of, 0.5 * np.cross(here, there))
    centres = np.zeros((len(counts), 3))
    np.add.at(centres, face_of, here)
    centres /= counts[:, None]
    areas = np.linalg.norm(area_vectors, axis=1)
    velocity = patch.GetCellData().GetArray("U")
    return Faces(centres, area_vectors / np.maximum(areas, 1e-30)[:, None], areas,
                 vtk_to_numpy(velocity).astype(float) if velocity is not None else None)


def _port(path: Path) -> Port:
    faces = _faces(path)
    centre = np.average(faces.centres, axis=0, weights=faces.areas)
    normal = (faces.normals * faces.areas[:, None]).sum(axis=0)
    normal /= np.linalg.norm(normal)
    radius = float(np.sqrt(faces.areas.sum() / np.pi))
    return Port(path.stem.removeprefix("boundary_"), faces, centre, normal, radius)
