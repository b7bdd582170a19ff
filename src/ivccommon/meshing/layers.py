"""Prism boundary layers grown inward from the vessel wall, thinned where the wall comes near something.

Each wall vertex moves along an inward direction (the angle-weighted average of its faces'
normals, turned into the cap plane on the rim of an inlet or outlet so the side faces of the
stack stay flat in the cap) by a stack thickness ``t`` split into layers that grow geometrically.
The stack is thinned, never dropped, where it would not fit:

- where the lumen is narrow (a ray along the direction meets the wall again within 2.5 t);
- where something inside the lumen (a filter's wires, :class:`Obstacles`) comes nearer the wall than
  the stack plus a gap;
- where a prism would turn inside out (any of its six corner Jacobians not positive).

Directions that graze a face around a crease are turned until they point into the lumen from every
face (where no such direction exists, the wall is folded and the surface is refused).

Thickness changes no faster than a slope (``THICKNESS_SLOPE`` mm per mm along the wall by default), so the
layers taper smoothly. Written here because the meshers we use do not grow layers from a given
triangulated wall with these controls: Gmsh's ``extrudeBoundaryLayer`` works on its own CAD
entities without proximity limits, and snappyHexMesh collapses layers instead of thinning them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from vtkmodules.vtkCommonCore import mutable
from vtkmodules.vtkCommonDataModel import vtkStaticCellLocator

from ivccommon.errors import InvalidInputError
from ivccommon.schemas import MeshParams
from ivccommon.surface.mesh import SurfaceMesh, to_polydata, unique_edges

THICKNESS_SLOPE = 0.25
"""Largest change of stack thickness per mm along the wall (mm/mm), by default."""
NARROW_FACTOR = 0.4
"""A stack may fill at most this share of the distance to the opposite wall."""
VISIBILITY_MARGIN = 0.2
"""A growth direction must make at least this cosine with the inward normal of every face around it."""
VISIBILITY_PASSES = 50
MIN_THICKNESS_SHARE = 0.1
"""The thinnest stack, as a share of the full stack (its layers keep their ratios)."""
LAST_RESORT_SHARE = 0.03
"""Thinner still, only where a prism would invert even at MIN_THICKNESS_SHARE (a tight bump of the wall)."""


@dataclass(frozen=True, eq=False)
class Obstacles:
    """Balls inside the lumen the layers' top must keep a gap from: centres (k, 3) and radii (k,), mm."""

    points_mm: np.ndarray
    radius_mm: np.ndarray

    def clearance_mm(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point (n, 3) to the nearest ball's surface, mm (negative inside one; inf if none)."""
        from scipy.spatial import cKDTree

        if len(self.points_mm) == 0:
            return np.full(len(points), np.inf)
        k = min(8, len(self.points_mm))
        distance, nearest = cKDTree(self.points_mm).query(points, k=k)
        distance, nearest = distance.reshape(len(points), k), nearest.reshape(len(points), k)
        return (distance - self.radius_mm[nearest]).min(axis=1)


@dataclass(frozen=True, eq=False)
class PrismLayers:
    """Prism layers on the wall patch.

    Attributes
    ----------
    points_mm : ndarray, shape (layers + 1, n, 3)
        Position of each wall vertex at each layer level (level 0 is the wall), mm.
    wall_vertices : ndarray, shape (n,)
        Indices of the wall vertices in the surface.
    wall_faces : ndarray, shape (m, 3)
        Wall triangles in local vertex indices, outward (out of the lumen).
    thickness_mm : ndarray, shape (n,)
        Stack thickness at each wall vertex, mm.
    full_thickness_mm : float
        The stack thickness asked for, mm.
    rims : dict of str to ndarray (e, 2)
        For each cap patch, its rim edges in local indices, ordered as in the cap's outward triangles.
    """

    points_mm: np.ndarray
    wall_vertices: np.ndarray
    wall_faces: np.ndarray
    thickness_mm: np.ndarray
    full_thickness_mm: float
    rims: dict[str, np.ndarray]

    @property
    def thinnest_count(self) -> int:
        """Stacks thinned below MIN_THICKNESS_SHARE (the last resort at tight bumps or folds)."""
        return int(np.count_nonzero(self.thickness_mm < MIN_THICKNESS_SHARE * self.full_thickness_mm * 0.999))

    @property
    def thinnest_at_mm(self) -> list[float]:
        """Where the thinnest stack stands, mm (rounded)."""
        return self.points_mm[0][int(np.argmin(self.thickness_mm))].round(1).tolist()

    @property
    def n_layers(self) -> int:
        return self.points_mm.shape[0] - 1

    def prisms(self) -> np.ndarray:
        """Prism cells (layers · m, 6) in node ids ``level · n + vertex``, Gmsh's order (bottom normal inward)."""
        n = len(self.wall_vertices)
        bottom = self.wall_faces[:, [0, 2, 1]]
        return np.concatenate([np.hstack([bottom + k * n, bottom + (k + 1) * n]) for k in range(self.n_layers)])

    def rim_quads(self, patch: str) -> np.ndarray:
        """The stack's side faces (layers · e, 4) in the cap plane of ``patch``, in node ids, outward."""
        n, edges = len(self.wall_vertices), self.rims[patch]
        return np.concatenate([np.column_stack([edges[:, 0] + k * n, edges[:, 1] + k * n,
                                                edges[:, 1] + (k + 1) * n, edges[:, 0] + (k + 1) * n])
                               for k in range(self.n_layers)])

    def coverage(self) -> tuple[float, np.ndarray]:
        """Share of the wall area whose layers are all within 10% of their heights, and each face's area (mm²)."""
        wall = self.points_mm[0][self.wall_faces]
        area = 0.5 * np.linalg.norm(np.cross(wall[:, 1] - wall[:, 0], wall[:, 2] - wall[:, 0]), axis=1)
        full = (self.thickness_mm >= 0.9 * self.full_thickness_mm)[self.wall_faces].all(axis=1)
        return float(area[full].sum() / area.sum()), area

    def first_layer_heights_mm(self) -> np.ndarray:
        """Height of the first layer above each wall triangle (m,), at its centroid along the face normal, mm."""
        wall = self.points_mm[0][self.wall_faces]
        first = self.points_mm[1][self.wall_faces]
        normal = np.cross(wall[:, 1] - wall[:, 0], wall[:, 2] - wall[:, 0])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        return np.einsum("ij,ij->i", (wall - first).mean(axis=1), normal)


def layer_levels_mm(params: MeshParams) -> np.ndarray:
    """Height of each layer level above the wall (layers + 1,), from 0 to the full stack, mm."""
    heights = params.first_layer_mm * params.growth ** np.arange(params.layers)
    return np.concatenate([[0.0], np.cumsum(heights)])


def grow_layers(surface: SurfaceMesh, params: MeshParams, obstacles: Obstacles | None = None, *,
                gap_mm: float = 0.0, slope: float = THICKNESS_SLOPE) -> PrismLayers:
    """Grow ``params.layers`` prism layers inward from the ``wall`` patch of a closed vessel surface, thinned
    so that their top stays ``gap_mm`` from the ``obstacles`` where it can, the stack changing by at most
    ``slope`` mm per mm along the wall.

    Raises InvalidInputError when the surface has no wall patch or a stack cannot be made valid.
    """
    if "wall" not in surface.patch_names:
        raise InvalidInputError("the surface has no 'wall' patch to grow boundary layers on")
    wall_index = surface.patch_names.index("wall")
    wall_global = surface.faces[surface.face_patch == wall_index]
    wall_vertices, wall_faces = np.unique(wall_global, return_inverse=True)
    wall_faces = wall_faces.reshape(-1, 3)
    points = surface.vertices_mm[wall_vertices]
    local = np.full(len(surface.vertices_mm), -1)
    local[wall_vertices] = np.arange(len(wall_vertices))
    rims, cap_normal = _rims(surface, wall_index, local)
    levels = layer_levels_mm(params)
    full = levels[-1]
    edges = unique_edges(wall_faces)
    direction = _inward_directions(points, wall_faces, cap_normal)
    room = None if obstacles is None else obstacles.clearance_mm(points) - gap_mm
    thickness, bad = _fitted_thickness(points, direction, wall_faces, edges, full, room, slope)
    if bad.any():
        where = points[wall_faces[bad][0]].mean(axis=0).round(1).tolist()
        raise InvalidInputError(f"{int(bad.sum())} boundary-layer prisms would be inverted even when thinned, "
                                f"first near {where} mm; the wall is folded there (no direction leaves every "
                                "triangle around a vertex into the lumen)")
    stack = points[None] + (levels / full)[:, None, None] * (thickness[:, None] * direction)[None]
    return PrismLayers(stack, wall_vertices, wall_faces, thickness, float(full), rims)


def _fitted_thickness(points: np.ndarray, direction: np.ndarray, faces: np.ndarray, edges: np.ndarray,
                      full: float, room: np.ndarray | None, slope: float) -> tuple[np.ndarray, np.ndarray]:
    """Stack thickness at each vertex (narrow places, the ``room`` below obstacles and inverting prisms
    thinned, slope limited) and which wall triangles still have an inverted prism at the thinnest stack."""
    locator = _locator(points, faces)
    thickness = np.minimum(full, NARROW_FACTOR * _ray_clearance_mm(locator, points, direction, 2.5 * full))
    if room is not None:
        thickness = np.minimum(thickness, room)
    thickness = np.maximum(thickness, MIN_THICKNESS_SHARE * full)
    for floor in (MIN_THICKNESS_SHARE * full, LAST_RESORT_SHARE * full):
        for _ in range(20):
            thickness = _limit_slope(thickness, points, edges, slope)
            bad = _inverted_prisms(points, direction, thickness, faces)
            if not bad.any():
                return thickness, bad
            culprits = np.unique(faces[bad])
            if np.all(thickness[culprits] <= floor * 1.0001):
                break
            thickness[culprits] = np.maximum(0.5 * thickness[culprits], floor)
    return thickness, _inverted_prisms(points, direction, thickness, faces)


def _rims(surface: SurfaceMesh, wall_index: int, local: np.ndarray
          ) -> tuple[dict[str, np.ndarray], dict[int, tuple[np.ndarray, np.ndarray]]]:
    """Rim edges of each cap (local indices, in the cap triangles' order) and, for each rim vertex, its cap's
    unit normal and centre."""
    rims: dict[str, np.ndarray] = {}
    cap_normal: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    wall_edges = {tuple(e) for e in _directed_edges(surface.faces[surface.face_patch == wall_index])}
    for index, name in enumerate(surface.patch_names):
        if index == wall_index:
            continue
        cap = surface.faces[surface.face_patch == index]
        if len(cap) == 0:
            continue
        tri = surface.vertices_mm[cap]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).sum(axis=0)
        normal /= np.linalg.norm(normal)
        rim = np.array([e for e in _directed_edges(cap) if (e[1], e[0]) in wall_edges], dtype=np.int64)
        if len(rim) == 0:
            continue
        rims[name] = local[rim]
        centre = surface.vertices_mm[np.unique(rim)].mean(axis=0)
        for vertex in np.unique(rims[name]):
            cap_normal[int(vertex)] = (normal, centre)
    return rims, cap_normal


def _directed_edges(faces: np.ndarray) -> np.ndarray:
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def _inward_directions(points: np.ndarray, faces: np.ndarray,
                       caps: dict[int, tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Unit inward direction at each vertex: angle-weighted face normals; on a rim, towards the cap's centre in
    its plane (the wall may meet an oblique cap at any angle, where its normal would leave the plane)."""
    tri = points[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    direction = np.zeros_like(points)
    for corner in range(3):
        a = tri[:, (corner + 1) % 3] - tri[:, corner]
        b = tri[:, (corner + 2) % 3] - tri[:, corner]
        cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        np.add.at(direction, faces[:, corner], -np.arccos(np.clip(cos, -1, 1))[:, None] * normal)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    direction = _visible(direction, normal, faces, set(caps))
    for vertex, (n, centre) in caps.items():
        towards = centre - points[vertex]
        direction[vertex] = towards - towards.dot(n) * n
    return direction / np.linalg.norm(direction, axis=1, keepdims=True)


def _visible(direction: np.ndarray, normal: np.ndarray, faces: np.ndarray, fixed: set[int]) -> np.ndarray:
    """Turn directions that graze or leave an adjacent face (at creases and saddles) until each points into
    the lumen from all its faces, by pushing them away from the outward normals of the faces they fail."""
    direction = direction.copy()
    for _ in range(VISIBILITY_PASSES):
        failing = np.einsum("fcj,fj->fc", direction[faces], normal) > -VISIBILITY_MARGIN
        failing &= ~np.isin(faces, list(fixed))
        if not failing.any():
            break
        push = np.zeros_like(direction)
        rows, corners = np.nonzero(failing)
        np.add.at(push, faces[rows, corners], normal[rows])
        direction -= 0.5 * push
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    failing = np.einsum("fcj,fj->fc", direction[faces], normal) > -VISIBILITY_MARGIN
    failing &= ~np.isin(faces, list(fixed))
    for vertex in np.unique(faces[failing]):
        best = _most_visible(-normal[(faces == vertex).any(axis=1)])
        if best is not None:
            direction[vertex] = best
    return direction


def _most_visible(inward: np.ndarray) -> np.ndarray | None:
    """The unit direction that makes the largest smallest cosine with the ``inward`` normals (k, 3) of the faces
    around a vertex (a small linear programme), or None when none makes a positive one (a fold)."""
    from scipy.optimize import linprog

    # maximise t subject to inward · d >= t, -1 <= d <= 1
    count = len(inward)
    solved = linprog(c=[0, 0, 0, -1], A_ub=np.hstack([-inward, np.ones((count, 1))]), b_ub=np.zeros(count),
                     bounds=[(-1, 1)] * 3 + [(None, 1)], method="highs")
    if not solved.success or solved.x[3] <= 1e-6:
        return None
    direction = solved.x[:3]
    return direction / np.linalg.norm(direction)


def _limit_slope(thickness: np.ndarray, points: np.ndarray, edges: np.ndarray, slope: float) -> np.ndarray:
    """Lower ``thickness`` until it changes by at most ``slope`` mm per mm along every edge."""
    allowed = slope * np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    thickness = thickness.copy()
    for _ in range(1000):
        before = thickness.copy()
        np.minimum.at(thickness, edges[:, 0], thickness[edges[:, 1]] + allowed)
        np.minimum.at(thickness, edges[:, 1], thickness[edges[:, 0]] + allowed)
        if np.array_equal(before, thickness):
            break
    return thickness


def _inverted_prisms(points: np.ndarray, direction: np.ndarray, thickness: np.ndarray, faces: np.ndarray
                     ) -> np.ndarray:
    """Which wall triangles' stacks are not valid prisms: a corner Jacobian at the wall or at the top <= 0."""
    top = points + thickness[:, None] * direction
    bad = np.zeros(len(faces), bool)
    for level in (points, top):
        tri = level[faces]
        for corner in range(3):
            a = tri[:, (corner + 1) % 3] - tri[:, corner]
            b = tri[:, (corner + 2) % 3] - tri[:, corner]
            up = (top - points)[faces[:, corner]]
            # the wall's outward normal is a × b; the stack goes inward, so a valid corner has (a × b)·up < 0
            bad |= np.einsum("ij,ij->i", np.cross(a, b), up) >= 0
    return bad


def _locator(vertices: np.ndarray, faces: np.ndarray) -> vtkStaticCellLocator:
    polydata = to_polydata(SurfaceMesh(vertices, faces))
    locator = vtkStaticCellLocator()
    locator.SetDataSet(polydata)
    locator.BuildLocator()
    locator._polydata = polydata  # keep the data alive with the locator
    return locator


def _ray_clearance_mm(locator: vtkStaticCellLocator, points: np.ndarray, direction: np.ndarray, reach_mm: float
                      ) -> np.ndarray:
    """Distance along each inward ray to where it meets the surface again (``reach_mm`` if it does not)."""
    out = np.full(len(points), reach_mm)
    t, x, pcoords, sub, cell = mutable(0.0), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], mutable(0), mutable(0)
    start_offset = 1e-3
    for i, (p, d) in enumerate(zip(points, direction, strict=True)):
        a = p + start_offset * d
        if locator.IntersectWithLine(a, p + reach_mm * d, 1e-9, t, x, pcoords, sub, cell):
            out[i] = start_offset + float(t) * (reach_mm - start_offset)
    return out
