"""Linear elastic vein wall: a flat-shell triangle model of the lumen surface, for filter contact.

Why our own: no maintained Python library offers a linear thin-shell solver on a triangle
surface, so the standard flat-shell element is implemented here from the literature — written
from the equations, no code copied.

Model (science.md §5): the vein wall is a linear elastic, isotropic shell of thickness ``t``
(*assumed* default 0.5 mm: no source), Young's modulus E = 0.26 MPa (reference paper; an artery's
value) and Poisson ratio ν (*assumed* default 0.45: veins are far from incompressible, so ν is a
parameter in [0, 0.5), never hard-coded to 0.5). Small displacements. Units: mm, N, MPa (N/mm²).

Element: the linear **flat-shell triangle**, in each triangle's local frame (e1 along the first
edge, e3 the outward normal, e2 = e3 × e1), six dofs per vertex (u_x, u_y, u_z in mm and the
rotations θ_x, θ_y, θ_z about the global axes in rad):

- membrane: constant-strain triangle (CST), plane stress, C = E t/(1−ν²)·[[1, ν, 0], [ν, 1, 0],
  [0, 0, (1−ν)/2]];
- bending: the discrete Kirchhoff triangle (DKT; Batoz, Bathe & Ho, Int. J. Numer. Meth. Eng. 15
  (1980) 1771). The normal rotations β are quadratic on the triangle; at the corners β = −∇w,
  at the mid-sides the tangential component follows from the cubic edge interpolation of w and the
  normal component is the mean of the corners'. Curvature κ = (β_x,x, β_y,y, β_x,y + β_y,x),
  moment–curvature D·[[1, ν, 0], [ν, 1, 0], [0, 0, (1−ν)/2]], D = E t³/(12(1−ν²)); stiffness
  integrated exactly (three mid-side points);
- drilling: a small penalty ½ k Σ_i (θ_z,i − ω)², ω = ½(∂v/∂x − ∂u/∂y) the CST's in-plane
  rotation and k = α E t A (α = ``drilling_factor``, default 1e-3); it removes the singular drilling
  dof of flat regions and is zero for rigid rotations.

Element matrices are computed vectorised over triangles (numpy), rotated to the global axes and
assembled sparse (scipy.sparse). Supports: the wall's boundary edges (the vessel ends, where the
wall meets a cap patch or is open) are clamped, or with ``end_condition="axial_free"`` held in the
plane of their end (in-plane translations and all rotations fixed) but free along the end's axis
(the normal of the end loop's best-fit plane); if every end has the same axis, the axial rigid
translation is then removed by fixing the axial displacement of one boundary vertex. An optional
Winkler foundation (springs k·A/3 on the vertex translations, N/mm³) models surrounding tissue
and supports a wall without open ends. The supported stiffness is factorised once — by default a
nested-dissection multifrontal Cholesky (:class:`NestedDissectionCholesky`, dense LAPACK fronts;
SuperLU, ``linear_solver="splu"``, was 5–10× slower on these matrices) — and the factorisation
is reused for every load case, including the unit loads of the compliance queries.

Loads: point forces at arbitrary points on the surface are located on the nearest wall triangle
(k-d tree over triangle centroids and an exact point–triangle projection) and shared among its
vertices by barycentric weights. ``pressure_load`` gives the nodal forces p·A/3 along each
triangle's outward normal (the SurfaceMesh convention: counter-clockwise seen from outside) —
positive p is an internal (inflating) pressure.

Faces of patches other than the wall patch (caps, inlets, outlets) are not part of the wall: they
carry no stiffness; in :meth:`VesselWall.deformed_surface` their vertices follow the mean
displacement of their patch's wall vertices so that caps move with the ends.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.linalg import LinAlgError, cholesky, solve_triangular
from scipy.linalg.blas import dgemm, dsyrk
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from ivccommon.errors import InvalidInputError
from ivccommon.surface.mesh import SurfaceMesh

DEFAULT_YOUNGS_MODULUS_MPA = 0.26  # reference paper (2.6e6 dyn/cm²), science.md §5
DEFAULT_POISSON_RATIO = 0.45  # assumed: no source; veins are compressible, ν < 0.5
DEFAULT_THICKNESS_MM = 0.5  # assumed: no source
END_CONDITIONS = ("clamped", "axial_free")
LINEAR_SOLVERS = ("cholesky", "splu")

_EDGES = ((1, 2), (2, 0), (0, 1))  # mid-side node 3 + k lies on edge _EDGES[k]
_GAUSS = np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5]])  # area coordinates, weight A/3 each
_CHUNK = 8192  # triangles per vectorised block (bounds the memory of the 18 × 18 element matrices)
_CANDIDATES = 12  # nearest triangle centroids examined per located point
_COMPLIANCE_BLOCK = 64  # right-hand sides solved at once
_LEAF_VERTICES = 48  # nested dissection stops at sub-domains of this many vertices
_BLAS_THREAD_SYMBOLS = (
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
)


@dataclass(frozen=True)
class SurfaceLocation:
    """Where points lie on the wall: triangle (index into ``VesselWall.wall_faces``), weights, distance."""

    faces: np.ndarray  # (p,) int, index into VesselWall.wall_faces
    barycentric: np.ndarray  # (p, 3) weights of the triangle's vertices (sum 1, each >= 0)
    closest_mm: np.ndarray  # (p, 3) nearest point on the wall
    distance_mm: np.ndarray  # (p,) distance from the given point to the wall


def _positive(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise InvalidInputError(f"{name} must be a finite number > 0, got {value}")
    return value


def _points(name: str, values, count: int | None = None) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim == 1 and array.shape == (3,):
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 3:
        raise InvalidInputError(f"{name} must have shape (p, 3), got {array.shape}")
    if count is not None and len(array) != count:
        raise InvalidInputError(f"{name} must have {count} rows, got {len(array)}")
    if not np.all(np.isfinite(array)):
        raise InvalidInputError(f"{name} holds non-finite values")
    return array


def closest_points_on_triangles(points: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Nearest points on triangles (a, b, c) to ``points`` (all (k, 3)); returns (closest, barycentric)."""
    ab, ac, ap = b - a, c - a, points - a
    normal = np.cross(ab, ac)
    nn = np.einsum("ij,ij->i", normal, normal)
    nn = np.where(nn > 0.0, nn, 1.0)
    # barycentric of the projection onto the plane
    w_b = np.einsum("ij,ij->i", np.cross(ap, ac), normal) / nn
    w_c = np.einsum("ij,ij->i", np.cross(ab, ap), normal) / nn
    bary = np.stack([1.0 - w_b - w_c, w_b, w_c], axis=1)
    inside = np.all(bary >= 0.0, axis=1)
    best_bary = bary.copy()
    best_d2 = np.full(len(points), np.inf)
    corners = (a, b, c)
    for i, j in ((0, 1), (1, 2), (2, 0)):
        p0, p1 = corners[i], corners[j]
        edge = p1 - p0
        ee = np.einsum("ij,ij->i", edge, edge)
        t = np.clip(np.einsum("ij,ij->i", points - p0, edge) / np.where(ee > 0.0, ee, 1.0), 0.0, 1.0)
        q = p0 + t[:, None] * edge
        d2 = np.einsum("ij,ij->i", points - q, points - q)
        better = ~inside & (d2 < best_d2)
        best_d2 = np.where(better, d2, best_d2)
        weights = np.zeros((len(points), 3))
        weights[:, i] = 1.0 - t
        weights[:, j] = t
        best_bary = np.where(better[:, None], weights, best_bary)
    closest = best_bary[:, :1] * a + best_bary[:, 1:2] * b + best_bary[:, 2:] * c
    return closest, best_bary


def _element_matrices(x: np.ndarray, y: np.ndarray, area: np.ndarray, e: float, nu: float, t: float,
                      drilling_factor: float) -> np.ndarray:
    """Local 18 × 18 flat-shell stiffness (CST + DKT + drilling) of triangles with local coords x, y (m, 3)."""
    m = len(area)
    two_a = 2.0 * area
    b = np.stack([y[:, j] - y[:, k] for j, k in _EDGES], axis=1)  # dL_i/dx · 2A
    c = np.stack([x[:, k] - x[:, j] for j, k in _EDGES], axis=1)  # dL_i/dy · 2A
    iso = np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])
    k_local = np.zeros((m, 18, 18))

    # membrane: CST, dofs (u_i, v_i) at 6 i, 6 i + 1
    b_m = np.zeros((m, 3, 6))
    b_m[:, 0, 0::2] = b
    b_m[:, 1, 1::2] = c
    b_m[:, 2, 0::2] = c
    b_m[:, 2, 1::2] = b
    b_m /= two_a[:, None, None]
    c_m = e * t / (1.0 - nu * nu) * iso
    k_m = area[:, None, None] * (np.swapaxes(b_m, 1, 2) @ (c_m @ b_m))
    membrane = np.array([0, 1, 6, 7, 12, 13])
    k_local[:, membrane[:, None], membrane[None, :]] += k_m

    # drilling: penalty on θz_i − ω, ω = (Σ b_j v_j − c_j u_j) / (4A)
    k_dr = drilling_factor * e * t * area
    omega = np.zeros((m, 18))
    omega[:, membrane[1::2]] = b / (2.0 * two_a[:, None])
    omega[:, membrane[0::2]] = -c / (2.0 * two_a[:, None])
    for i in range(3):
        h = -omega.copy()
        h[:, 6 * i + 5] += 1.0
        k_local += k_dr[:, None, None] * h[:, :, None] * h[:, None, :]

    # bending: DKT, dofs (w_i, θx_i, θy_i) at 6 i + 2, 3, 4; β_x = θ_y, β_y = −θ_x at the corners
    beta = np.zeros((m, 12, 9))  # (node a of 6, component) × 9 dofs
    for i in range(3):
        beta[:, 2 * i, 3 * i + 2] = 1.0
        beta[:, 2 * i + 1, 3 * i + 1] = -1.0
    rot = np.array([[0.0, 1.0], [-1.0, 0.0]])  # β = rot · (θx, θy)
    for k, (i, j) in enumerate(_EDGES):
        dx, dy = x[:, j] - x[:, i], y[:, j] - y[:, i]
        length = np.hypot(dx, dy)
        s = np.stack([dx, dy], axis=1) / length[:, None]
        n = np.stack([dy, -dx], axis=1) / length[:, None]
        mix = 0.5 * n[:, :, None] * n[:, None, :] - 0.25 * s[:, :, None] * s[:, None, :]
        mix_rot = mix @ rot
        row = 2 * (3 + k)
        beta[:, row:row + 2, 3 * i] += 1.5 * s / length[:, None]
        beta[:, row:row + 2, 3 * j] -= 1.5 * s / length[:, None]
        beta[:, row:row + 2, 3 * i + 1:3 * i + 3] += mix_rot
        beta[:, row:row + 2, 3 * j + 1:3 * j + 3] += mix_rot
    d_b = e * t**3 / (12.0 * (1.0 - nu * nu)) * iso
    dl_dx = b / two_a[:, None]
    dl_dy = c / two_a[:, None]
    k_b = np.zeros((m, 9, 9))
    for point in _GAUSS:
        nx = np.zeros((m, 6))
        ny = np.zeros((m, 6))
        nx[:, :3] = (4.0 * point - 1.0) * dl_dx
        ny[:, :3] = (4.0 * point - 1.0) * dl_dy
        for k, (i, j) in enumerate(_EDGES):
            nx[:, 3 + k] = 4.0 * (point[j] * dl_dx[:, i] + point[i] * dl_dx[:, j])
            ny[:, 3 + k] = 4.0 * (point[j] * dl_dy[:, i] + point[i] * dl_dy[:, j])
        g = np.zeros((m, 3, 12))
        g[:, 0, 0::2] = nx
        g[:, 1, 1::2] = ny
        g[:, 2, 0::2] = ny
        g[:, 2, 1::2] = nx
        b_b = g @ beta
        k_b += (area / 3.0)[:, None, None] * (np.swapaxes(b_b, 1, 2) @ (d_b @ b_b))
    bending = np.array([2, 3, 4, 8, 9, 10, 14, 15, 16])
    k_local[:, bending[:, None], bending[None, :]] += k_b
    return k_local


_THREAD_CONTROLS: list[tuple] | None = None


def _openblas_thread_controls() -> list[tuple]:
    """(get, set) thread-count functions of the OpenBLAS libraries loaded in this process (Linux; cached)."""
    global _THREAD_CONTROLS
    if _THREAD_CONTROLS is None:
        _THREAD_CONTROLS = _find_openblas_thread_controls()
    return _THREAD_CONTROLS


def _find_openblas_thread_controls() -> list[tuple]:
    try:
        with open("/proc/self/maps", encoding="utf-8") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.lower()})
    except OSError:
        return []
    controls = []
    for path in paths:
        try:
            library = ctypes.CDLL(path)
        except OSError:
            continue
        for getter, setter in _BLAS_THREAD_SYMBOLS:
            if hasattr(library, getter) and hasattr(library, setter):
                controls.append((getattr(library, getter), getattr(library, setter)))
                break
    return controls


@contextlib.contextmanager
def blas_threads(count: int | None) -> Iterator[None]:
    """Limit OpenBLAS to ``count`` threads inside the block (``None``: leave as is); restored afterwards.

    The dense kernels of the factorisation are small to medium (fronts of a few hundred to a few
    thousand rows); on a shared machine, OpenBLAS threads busy-waiting for a core made them 5–40×
    slower than one thread in our measurements, hence the default of one thread.
    """
    controls = _openblas_thread_controls() if count is not None else []
    previous = [get() for get, _ in controls]
    for _, set_threads in controls:
        set_threads(int(count))
    try:
        yield
    finally:
        for (_, set_threads), value in zip(controls, previous, strict=True):
            set_threads(value)


class NestedDissectionCholesky:
    """Sparse Cholesky K = L Lᵀ of a symmetric positive definite matrix: nested dissection + multifrontal.

    Why: SuperLU (``splu``) is a general LU without supernodal dense kernels for this case; on the
    wall's 6-dof-per-vertex surface matrices it took 5–10× longer. Here the unknowns are grouped
    (one group per mesh vertex), ordered by geometric nested dissection (each sub-domain is split
    at the median of its principal axis; the vertices of one side touching the other form the
    separator, eliminated after both halves), and factorised front by front with dense LAPACK/BLAS
    (potrf, trsm, syrk): a front holds its pivots P and the later unknowns B they couple to;
    L_PP = chol(F_PP), W = L_PP⁻¹ F_PB, and F_BB − WᵀW is added into the parent's front.

    Parameters: ``matrix`` (n × n sparse SPD), ``groups`` (n,) the vertex of each unknown, and
    ``coords`` (g, 3) the position of each distinct group value in sorted order.
    """

    def __init__(self, matrix, groups: np.ndarray, coords: np.ndarray, leaf: int = _LEAF_VERTICES) -> None:
        matrix = sparse.csr_matrix(matrix)
        n = matrix.shape[0]
        _, group = np.unique(np.asarray(groups), return_inverse=True)
        n_groups = int(group.max()) + 1 if n else 0
        coo = matrix.tocoo()
        graph = sparse.csr_matrix((np.ones(coo.nnz), (group[coo.row], group[coo.col])), shape=(n_groups, n_groups))
        pivots, parents = self._dissect(np.asarray(coords, dtype=float), graph, leaf)
        by_group = np.argsort(group, kind="stable")
        starts = np.concatenate([[0], np.cumsum(np.bincount(group, minlength=n_groups))])
        perm, ranges, position = [], [], 0
        for vertices in pivots:
            dofs = np.concatenate([by_group[starts[v]:starts[v + 1]] for v in vertices])
            perm.append(dofs)
            ranges.append((position, position + len(dofs)))
            position += len(dofs)
        self.perm = np.concatenate(perm)
        self.n = n
        permuted = matrix[self.perm][:, self.perm].tocsr()
        permuted.sort_indices()
        children: list[list[int]] = [[] for _ in parents]
        for node, parent in enumerate(parents):
            if parent >= 0:
                children[parent].append(node)
        self.fronts: list[tuple[int, int, np.ndarray, np.ndarray, np.ndarray]] = []
        updates: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for node, (start, end) in enumerate(ranges):
            n_pivots = end - start
            rows = permuted[start:end]
            coupled = [rows.indices[rows.indices >= end]]
            coupled += [updates[child][0][updates[child][0] >= end] for child in children[node]]
            later = np.unique(np.concatenate(coupled))
            index = np.concatenate([np.arange(start, end), later])
            front = np.zeros((len(index), len(index)))  # lower triangle used
            row_of = np.repeat(np.arange(n_pivots), np.diff(rows.indptr))
            lower = rows.indices >= start + row_of
            front[np.searchsorted(index, rows.indices[lower]), row_of[lower]] = rows.data[lower]
            for child in children[node]:
                child_index, update = updates.pop(child)
                where = np.searchsorted(index, child_index)
                front[np.ix_(where, where)] += update
            if n_pivots == 0:  # an empty separator (the halves did not touch): pass the front on
                if len(later):
                    updates[node] = (later, front)
                continue
            l_pp = cholesky(front[:n_pivots, :n_pivots], lower=True, check_finite=False)
            w = solve_triangular(l_pp, front[n_pivots:, :n_pivots].T, lower=True, check_finite=False)
            if len(later):
                updates[node] = (later, dsyrk(-1.0, w, beta=1.0, c=front[n_pivots:, n_pivots:], trans=1, lower=1))
            self.fronts.append((start, end, later, l_pp, w))
        self.factor_entries = int(sum(f[3].shape[0] * (f[3].shape[0] + 1) // 2 + f[4].size for f in self.fronts))

    @staticmethod
    def _dissect(coords: np.ndarray, graph: sparse.csr_matrix, leaf: int) -> tuple[list[np.ndarray], list[int]]:
        """Pivot groups of the dissection tree's nodes in postorder, and each node's parent (−1: root)."""
        nodes: list[list] = []  # [pivot groups, parent, children]
        stack: list[tuple[np.ndarray, int]] = [(np.arange(graph.shape[0]), -1)]
        while stack:
            members, parent = stack.pop()
            me = len(nodes)
            nodes.append([members, parent, []])
            if parent >= 0:
                nodes[parent][2].append(me)
            if len(members) <= leaf:
                continue
            centred = coords[members] - coords[members].mean(axis=0)
            axis = np.linalg.svd(centred, full_matrices=False)[2][0]
            along = centred @ axis
            side_a = along <= np.median(along)
            if side_a.all() or not side_a.any():
                continue
            in_b = np.zeros(graph.shape[0])
            in_b[members[~side_a]] = 1.0
            part_a = members[side_a]
            touches = (graph[part_a] @ in_b) > 0.0
            separator = part_a[touches]
            if len(separator) >= len(members) // 2:
                continue
            nodes[me][0] = separator
            for part in (part_a[~touches], members[~side_a]):
                if len(part):
                    stack.append((part, me))
        order: list[int] = []
        visit = [(0, False)]
        while visit:
            node, done = visit.pop()
            if done:
                order.append(node)
                continue
            visit.append((node, True))
            visit.extend((child, False) for child in nodes[node][2])
        new = {old: i for i, old in enumerate(order)}
        return [nodes[i][0] for i in order], [new[nodes[i][1]] if nodes[i][1] >= 0 else -1 for i in order]

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """K⁻¹ rhs for rhs (n,) or (n, k)."""
        rhs = np.asarray(rhs, dtype=float)
        y = (rhs[:, None] if rhs.ndim == 1 else rhs)[self.perm]
        for start, end, later, l_pp, w in self.fronts:
            y[start:end] = solve_triangular(l_pp, y[start:end], lower=True, check_finite=False)
            if len(later):
                y[later] -= dgemm(1.0, w, y[start:end], trans_a=1)
        for start, end, later, l_pp, w in reversed(self.fronts):
            right = y[start:end] - dgemm(1.0, w, y[later]) if len(later) else y[start:end]
            y[start:end] = solve_triangular(l_pp, right, lower=True, trans="T", check_finite=False)
        x = np.empty_like(y)
        x[self.perm] = y
        return x[:, 0] if rhs.ndim == 1 else x


class VesselWall:
    """Linear flat-shell model of the vein wall on a lumen :class:`SurfaceMesh` (mm, N, MPa).

    Parameters
    ----------
    surface
        The lumen surface. Faces of the patch ``wall_patch`` form the wall (all faces if the surface
        has a single patch); other patches (caps) are ignored for stiffness.
    youngs_modulus_mpa, poisson_ratio, thickness_mm
        Linear elastic wall (defaults 0.26 MPa from the reference paper; ν = 0.45 and t = 0.5 mm
        *assumed*). Need E > 0, 0 <= ν < 0.5, t > 0.
    end_condition
        ``"clamped"`` (all six dofs of the wall's boundary vertices fixed) or ``"axial_free"``.
    drilling_factor
        α of the drilling penalty k = α E t A (> 0, default 1e-3).
    foundation_n_per_mm3
        Optional Winkler foundation on all wall vertices (N/mm³ = MPa/mm; default 0).
    point_tolerance_mm
        A load or query point farther than this from the wall is an error (default 1 mm).
    linear_solver
        ``"cholesky"`` (default: :class:`NestedDissectionCholesky`) or ``"splu"`` (SuperLU), both
        factorised once and reused for every right-hand side.
    blas_threads
        OpenBLAS threads during factorisation and solves (default 1, see :func:`blas_threads`;
        ``None`` leaves the library's setting).

    Attributes: ``wall_faces`` (m, 3) surface vertex indices of the wall triangles,
    ``wall_vertices``, ``boundary_vertices`` (surface vertex indices), ``stiffness`` (the assembled
    6-dof-per-wall-vertex matrix before supports), ``triangle_quality`` (m,) 4√3·A/Σ edge²,
    ``n_degenerate_faces`` (zero-area wall triangles dropped; their edges become supported
    boundary), ``end_axes`` (axis of each end loop, ``axial_free`` only), ``timings``
    (``assembly_s``, ``factorisation_s``).

    Mesh quality matters, as for any flat-facet shell: on isotropic meshes (the pipeline's
    remeshing stage; median quality ≳ 0.8) a pressurised tube's vertex displacements scatter by
    about ±1% around the exact value, but on a sliver mesh (median quality 0.28, aspect ratios up to
    30) they scattered by ±15% — uniform membrane stress on an irregular polyhedron is not in
    equilibrium with the lumped nodal loads, and the facets' bending takes up the difference.
    """

    def __init__(self, surface: SurfaceMesh, *, youngs_modulus_mpa: float = DEFAULT_YOUNGS_MODULUS_MPA,
                 poisson_ratio: float = DEFAULT_POISSON_RATIO, thickness_mm: float = DEFAULT_THICKNESS_MM,
                 end_condition: str = "clamped", wall_patch: str = "wall", drilling_factor: float = 1e-3,
                 foundation_n_per_mm3: float = 0.0, point_tolerance_mm: float = 1.0,
                 linear_solver: str = "cholesky", blas_threads: int | None = 1) -> None:
        if not isinstance(surface, SurfaceMesh):
            raise InvalidInputError(f"surface must be a SurfaceMesh, got {type(surface).__name__}")
        self.youngs_modulus_mpa = _positive("youngs_modulus_mpa", youngs_modulus_mpa)
        self.thickness_mm = _positive("thickness_mm", thickness_mm)
        self.drilling_factor = _positive("drilling_factor", drilling_factor)
        self.point_tolerance_mm = _positive("point_tolerance_mm", point_tolerance_mm)
        try:
            nu = float(poisson_ratio)
        except (TypeError, ValueError):
            raise InvalidInputError(f"poisson_ratio must be a number, got {poisson_ratio!r}") from None
        if not (0.0 <= nu < 0.5):
            raise InvalidInputError(f"poisson_ratio must be in [0, 0.5) (a shell needs ν < 0.5), got {nu}")
        self.poisson_ratio = nu
        try:
            foundation = float(foundation_n_per_mm3)
        except (TypeError, ValueError):
            raise InvalidInputError(f"foundation_n_per_mm3 must be a number, got {foundation_n_per_mm3!r}") from None
        if not math.isfinite(foundation) or foundation < 0.0:
            raise InvalidInputError(f"foundation_n_per_mm3 must be a finite number >= 0, got {foundation}")
        self.foundation_n_per_mm3 = foundation
        if end_condition not in END_CONDITIONS:
            raise InvalidInputError(f"end_condition must be one of {END_CONDITIONS}, got {end_condition!r}")
        self.end_condition = end_condition
        if linear_solver not in LINEAR_SOLVERS:
            raise InvalidInputError(f"linear_solver must be one of {LINEAR_SOLVERS}, got {linear_solver!r}")
        self.linear_solver = linear_solver
        if blas_threads is not None and (not isinstance(blas_threads, int) or blas_threads < 1):
            raise InvalidInputError(f"blas_threads must be None or an integer >= 1, got {blas_threads!r}")
        self.blas_threads = blas_threads
        self.surface = surface
        self.timings: dict[str, float] = {}
        start = time.perf_counter()
        self._select_wall(wall_patch)
        self._build_locator()
        self._assemble()
        self._constrain()
        self.timings["assembly_s"] = time.perf_counter() - start
        self._factor = None
        self._last_displacements: np.ndarray | None = None

    # ------------------------------------------------------------------ set-up
    def _select_wall(self, wall_patch: str) -> None:
        surface = self.surface
        if wall_patch in surface.patch_names:
            mask = surface.face_patch == surface.patch_names.index(wall_patch)
        elif len(surface.patch_names) == 1:
            mask = np.ones(len(surface.faces), bool)
        else:
            raise InvalidInputError(
                f"wall_patch {wall_patch!r} is not a patch of the surface (patches: {surface.patch_names})")
        faces = surface.faces[mask]
        corners = surface.vertices_mm[faces]
        doubled = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
        scale = np.median(doubled) if len(doubled) else 0.0
        keep = doubled > 1e-10 * max(scale, 1e-300)
        if not np.any(keep):
            raise InvalidInputError(f"wall_patch {wall_patch!r} has no triangles of non-zero area")
        self.n_degenerate_faces = int(np.count_nonzero(~keep))
        self.wall_face_ids = np.flatnonzero(mask)[keep]  # indices into surface.faces
        self.wall_faces = surface.faces[self.wall_face_ids]  # (m, 3) surface vertex indices
        self.wall_vertices, local = np.unique(self.wall_faces, return_inverse=True)
        self._local_faces = local.reshape(-1, 3)
        self._wall_index = np.full(len(surface.vertices_mm), -1, np.int64)
        self._wall_index[self.wall_vertices] = np.arange(len(self.wall_vertices))
        self.n_dofs = 6 * len(self.wall_vertices)

        # vertex normals (area weighted) for contact directions
        points = surface.vertices_mm[self.wall_vertices]
        tri = points[self._local_faces]
        face_normal2 = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # 2 A n
        normals = np.zeros_like(points)
        for i in range(3):
            np.add.at(normals, self._local_faces[:, i], face_normal2)
        norm = np.linalg.norm(normals, axis=1)
        self._vertex_normals = normals / np.where(norm > 0.0, norm, 1.0)[:, None]
        self._face_normal2 = face_normal2
        edges2 = np.sum((tri - np.roll(tri, 1, axis=1)) ** 2, axis=(1, 2))
        # 4√3 A / Σ edge²: 1 for an equilateral triangle, → 0 for a sliver (see the class docstring)
        self.triangle_quality = 2.0 * np.sqrt(3.0) * np.linalg.norm(face_normal2, axis=1) / edges2

    def _build_locator(self) -> None:
        tri = self.surface.vertices_mm[self.wall_faces]
        centroids = tri.mean(axis=1)
        self._centroids = centroids
        self._tree = cKDTree(centroids)
        self._max_radius = float(np.max(np.linalg.norm(tri - centroids[:, None, :], axis=2)))
        self._vertex_tree = cKDTree(self.surface.vertices_mm[self.wall_vertices])  # wall vertices, for patch loads

    def _assemble(self) -> None:
        points = self.surface.vertices_mm[self.wall_vertices]
        faces = self._local_faces
        e, nu, t = self.youngs_modulus_mpa, self.poisson_ratio, self.thickness_mm
        n = self.n_dofs
        stiffness = sparse.csr_matrix((n, n))
        offsets = np.arange(6)
        for start in range(0, len(faces), _CHUNK):
            block = faces[start:start + _CHUNK]
            tri = points[block]
            e1 = tri[:, 1] - tri[:, 0]
            e1 /= np.linalg.norm(e1, axis=1)[:, None]
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            area = 0.5 * np.linalg.norm(normal, axis=1)
            e3 = normal / (2.0 * area)[:, None]
            e2 = np.cross(e3, e1)
            frame = np.stack([e1, e2, e3], axis=1)  # rows: local axes in global coordinates
            rel = tri - tri[:, :1]
            x = np.einsum("mvk,mk->mv", rel, e1)
            y = np.einsum("mvk,mk->mv", rel, e2)
            k_local = _element_matrices(x, y, area, e, nu, t, self.drilling_factor)
            m = len(block)
            # K_global = Tᵀ K_local T, T = diag(R, R, ..., R) over the six 3-dof blocks
            rotation = np.zeros((m, 18, 18))
            for node_block in range(6):
                rotation[:, 3 * node_block:3 * node_block + 3, 3 * node_block:3 * node_block + 3] = frame
            blocks = np.swapaxes(rotation, 1, 2) @ k_local @ rotation
            dofs = (6 * block[:, :, None] + offsets[None, None, :]).reshape(m, 18)
            rows = np.broadcast_to(dofs[:, :, None], (m, 18, 18)).ravel()
            cols = np.broadcast_to(dofs[:, None, :], (m, 18, 18)).ravel()
            stiffness = stiffness + sparse.csr_matrix((blocks.reshape(-1), (rows, cols)), shape=(n, n))
        if self.foundation_n_per_mm3 > 0.0:
            lumped = np.zeros(len(points))
            for i in range(3):
                np.add.at(lumped, faces[:, i], np.linalg.norm(self._face_normal2, axis=1) / 6.0)
            springs = np.zeros(n)
            for comp in range(3):
                springs[comp::6] = self.foundation_n_per_mm3 * lumped
            stiffness = stiffness + sparse.diags(springs)
        self.stiffness = stiffness.tocsr()  # (6 n_wall)², global axes, before supports

    def _constrain(self) -> None:
        faces = self._local_faces
        edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        unique, counts = np.unique(edges, axis=0, return_counts=True)
        boundary_edges = unique[counts == 1]
        self.boundary_vertices = self.wall_vertices[np.unique(boundary_edges)]  # surface vertex indices
        n_wall = len(self.wall_vertices)
        # every connected piece of the wall must be supported
        adjacency = sparse.coo_matrix((np.ones(len(unique)), (unique[:, 0], unique[:, 1])), shape=(n_wall, n_wall))
        n_pieces, piece = connected_components(adjacency, directed=False)
        if self.foundation_n_per_mm3 == 0.0:
            supported = np.zeros(n_pieces, bool)
            supported[piece[np.unique(boundary_edges)]] = True
            if not np.all(supported):
                raise InvalidInputError(
                    f"{int(np.count_nonzero(~supported))} of {n_pieces} wall pieces have no open end to support "
                    "(a closed surface needs caps as separate patches, or foundation_n_per_mm3 > 0)")

        fixed = np.zeros(self.n_dofs, bool)
        self.end_axes: list[np.ndarray] = []  # axis (unit normal of the best-fit plane) of each end loop
        self._transform = None  # dof basis change (axial_free ends): u_global = Q u_solved
        on_boundary = np.unique(boundary_edges)
        if len(on_boundary) and self.end_condition == "clamped":
            fixed[(6 * on_boundary[:, None] + np.arange(6)).ravel()] = True
        elif len(on_boundary):
            graph = sparse.coo_matrix((np.ones(len(boundary_edges)), (boundary_edges[:, 0], boundary_edges[:, 1])),
                                      shape=(n_wall, n_wall))
            _, loop = connected_components(graph, directed=False)
            points = self.surface.vertices_mm[self.wall_vertices]
            bases = np.zeros((len(on_boundary), 3, 3))
            for label in np.unique(loop[on_boundary]):
                members = loop[on_boundary] == label
                centred = points[on_boundary[members]] - points[on_boundary[members]].mean(axis=0)
                axis = np.linalg.svd(centred, full_matrices=True)[2][2]
                self.end_axes.append(axis)
                t1 = np.cross(axis, np.eye(3)[np.argmin(np.abs(axis))])
                t1 /= np.linalg.norm(t1)
                bases[members] = np.stack([t1, np.cross(axis, t1), axis], axis=1)  # columns
            base = 6 * on_boundary
            fixed[(base[:, None] + np.array([0, 1, 3, 4, 5])).ravel()] = True  # in-plane translations, rotations
            axes = np.array(self.end_axes)
            if self.foundation_n_per_mm3 == 0.0 and np.all(np.abs(axes @ axes[0]) > 0.999):
                fixed[base[0] + 2] = True  # the axial rigid translation, at one vertex
            plain = np.ones(self.n_dofs, bool)
            plain[(base[:, None] + np.arange(3)).ravel()] = False
            rows = [np.flatnonzero(plain)]
            cols = [np.flatnonzero(plain)]
            values = [np.ones(int(plain.sum()))]
            for r in range(3):
                for c in range(3):
                    rows.append(base + r)
                    cols.append(base + c)
                    values.append(bases[:, r, c])
            entries = (np.concatenate(values), (np.concatenate(rows), np.concatenate(cols)))
            self._transform = sparse.csr_matrix(entries, shape=(self.n_dofs, self.n_dofs))
        self._free = np.flatnonzero(~fixed)
        rotated = self.stiffness if self._transform is None else self._transform.T @ self.stiffness @ self._transform
        self._k_free = sparse.csr_matrix(rotated)[self._free][:, self._free].tocsc()

    def factorise(self) -> None:
        """Factorise the supported stiffness (done once; called by the first solve)."""
        if self._factor is not None or len(self._free) == 0:
            return
        start = time.perf_counter()
        try:
            with blas_threads(self.blas_threads):
                if self.linear_solver == "cholesky":
                    groups = self._free // 6
                    coords = self.surface.vertices_mm[self.wall_vertices[np.unique(groups)]]
                    factor = NestedDissectionCholesky(self._k_free, groups, coords)
                    self._factor = factor.solve
                else:
                    lu = splu(self._k_free, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                              options={"SymmetricMode": True})
                    self._factor = lu.solve
        except (LinAlgError, RuntimeError) as error:
            raise InvalidInputError(
                f"the wall stiffness is singular or not positive definite ({error}): is every wall piece supported?"
            ) from None
        self.timings["factorisation_s"] = time.perf_counter() - start

    # ------------------------------------------------------------------ locating points
    def locate(self, points_mm) -> SurfaceLocation:
        """Nearest wall triangle, barycentric weights and distance for each point (p, 3) mm."""
        points = _points("points_mm", points_mm)
        p = len(points)
        k = min(_CANDIDATES, len(self.wall_faces))
        centroid_dist, candidates = self._tree.query(points, k=k)
        centroid_dist = np.asarray(centroid_dist).reshape(p, k)
        candidates = np.asarray(candidates).reshape(p, k)
        vertices = self.surface.vertices_mm
        tri = vertices[self.wall_faces[candidates.ravel()]]
        closest, bary = closest_points_on_triangles(np.repeat(points, k, axis=0), tri[:, 0], tri[:, 1], tri[:, 2])
        dist = np.linalg.norm(closest - np.repeat(points, k, axis=0), axis=1).reshape(p, k)
        pick = np.argmin(dist, axis=1)
        rows = np.arange(p)
        faces = candidates[rows, pick]
        best = dist[rows, pick]
        closest = closest.reshape(p, k, 3)[rows, pick]
        bary = bary.reshape(p, k, 3)[rows, pick]
        # exactness: the true nearest triangle's centroid lies within best + max_radius
        unsure = np.flatnonzero(centroid_dist[:, -1] <= best + self._max_radius) if k < len(self.wall_faces) else []
        for q in unsure:
            near = np.asarray(self._tree.query_ball_point(points[q], best[q] + self._max_radius))
            tri = vertices[self.wall_faces[near]]
            c, w = closest_points_on_triangles(np.repeat(points[q:q + 1], len(near), axis=0),
                                               tri[:, 0], tri[:, 1], tri[:, 2])
            d = np.linalg.norm(c - points[q], axis=1)
            j = int(np.argmin(d))
            if d[j] < best[q]:
                faces[q], best[q], closest[q], bary[q] = near[j], d[j], c[j], w[j]
        return SurfaceLocation(faces, bary, closest, best)

    def _located(self, points_mm, name: str = "points_mm") -> SurfaceLocation:
        location = self.locate(_points(name, points_mm))
        far = location.distance_mm > self.point_tolerance_mm
        if np.any(far):
            q = int(np.flatnonzero(far)[0])
            raise InvalidInputError(
                f"{name}[{q}] lies {location.distance_mm[q]:.3g} mm from the wall surface "
                f"(more than point_tolerance_mm = {self.point_tolerance_mm} mm; {int(far.sum())} point(s) too far)")
        return location

    def normal_at(self, points_mm) -> np.ndarray:
        """Unit outward wall normals (p, 3) at points, interpolated from area-weighted vertex normals."""
        location = self._located(points_mm)
        local = self._local_faces[location.faces]
        normals = np.einsum("pv,pvk->pk", location.barycentric, self._vertex_normals[local])
        return normals / np.linalg.norm(normals, axis=1)[:, None]

    # ------------------------------------------------------------------ loads
    def point_load(self, points_mm, forces_n) -> np.ndarray:
        """Nodal forces (n, 3) N of point forces (p, 3) N at points (p, 3) mm (barycentric sharing)."""
        points = _points("points_mm", points_mm)
        forces = _points("forces_n", forces_n, len(points))
        location = self._located(points)
        nodal = np.zeros_like(self.surface.vertices_mm)
        targets = self.wall_faces[location.faces]
        for i in range(3):
            np.add.at(nodal, targets[:, i], location.barycentric[:, i:i + 1] * forces)
        return nodal

    def pressure_load(self, p_mpa: float) -> np.ndarray:
        """Nodal forces (n, 3) N of a uniform internal pressure p (MPa) on the wall: p·A/3 along each outward normal."""
        try:
            pressure = float(p_mpa)
        except (TypeError, ValueError):
            raise InvalidInputError(f"p_mpa must be a number, got {p_mpa!r}") from None
        if not math.isfinite(pressure):
            raise InvalidInputError(f"p_mpa must be finite, got {pressure}")
        share = pressure * self._face_normal2 / 6.0  # p · (2A n) / 6 = p A n / 3
        nodal = np.zeros_like(self.surface.vertices_mm)
        for i in range(3):
            np.add.at(nodal, self.wall_faces[:, i], share)
        return nodal

    # ------------------------------------------------------------------ solving
    def _solve_dofs(self, rhs: np.ndarray) -> np.ndarray:
        """Full dof displacements (n_dofs, k) in global axes for global-axes loads (n_dofs, k)."""
        self.factorise()
        solution = np.zeros((self.n_dofs, rhs.shape[1]))
        if len(self._free) == 0:
            return solution
        reduced = (rhs if self._transform is None else self._transform.T @ rhs)[self._free]
        with blas_threads(self.blas_threads):
            solution[self._free] = self._factor(np.asfortranarray(reduced))
        return solution if self._transform is None else self._transform @ solution

    def solve_nodal(self, nodal_forces_n) -> np.ndarray:
        """Vertex displacements (n, 3) mm under nodal forces (n, 3) N (rows of non-wall vertices must be 0)."""
        forces = _points("nodal_forces_n", nodal_forces_n, len(self.surface.vertices_mm))
        outside = self._wall_index < 0
        if np.any(forces[outside] != 0.0):
            raise InvalidInputError("nodal_forces_n loads vertices that are not on the wall patch")
        rhs = np.zeros((self.n_dofs, 1))
        for comp in range(3):
            rhs[comp::6, 0] = forces[self.wall_vertices, comp]
        return self._vertex_displacements(rhs)

    def _vertex_displacements(self, rhs: np.ndarray) -> np.ndarray:
        """Vertex displacements (n, 3) mm for one dof-space load (n_dofs, 1), kept for :meth:`displacement_at`."""
        full = self._solve_dofs(rhs)[:, 0]
        displacements = np.zeros_like(self.surface.vertices_mm)
        displacements[self.wall_vertices] = full.reshape(-1, 6)[:, :3]
        self._last_displacements = displacements
        return displacements

    def solve(self, points_mm, forces_n) -> np.ndarray:
        """Vertex displacements (n, 3) mm under point forces (p, 3) N at points (p, 3) mm on the wall."""
        return self.solve_nodal(self.point_load(points_mm, forces_n))

    def displacement_at(self, points_mm, displacements=None) -> np.ndarray:
        """Displacements (p, 3) mm at points, interpolated (barycentric) from vertex displacements.

        ``displacements`` (n, 3) defaults to the result of the last :meth:`solve` / :meth:`solve_nodal`.
        """
        if displacements is None:
            if self._last_displacements is None:
                raise InvalidInputError("displacement_at needs displacements (or a solve before it)")
            displacements = self._last_displacements
        field = _points("displacements", displacements, len(self.surface.vertices_mm))
        location = self._located(points_mm)
        corners = field[self.wall_faces[location.faces]]
        return np.einsum("pv,pvk->pk", location.barycentric, corners)

    def _unit_normal_loads(self, points_mm) -> tuple[sparse.csc_matrix, np.ndarray]:
        """Dof-space loads (n_dofs × p) of unit outward normal point loads at the points, and the normals."""
        location = self._located(points_mm)
        local = self._local_faces[location.faces]
        normals = np.einsum("pv,pvk->pk", location.barycentric, self._vertex_normals[local])
        normals /= np.linalg.norm(normals, axis=1)[:, None]
        p = len(normals)
        rows = (6 * local[:, :, None] + np.arange(3)).reshape(p, 9)
        values = (location.barycentric[:, :, None] * normals[:, None, :]).reshape(p, 9)
        cols = np.repeat(np.arange(p), 9)
        loads = sparse.csc_matrix((values.ravel(), (rows.ravel(), cols)), shape=(self.n_dofs, p))
        return loads, normals

    def patch_normal_loads(self, points_mm, normals, radius_mm: float) -> sparse.csc_matrix:
        """Dof-space loads (n_dofs × p) of unit loads along ``normals`` (p, 3, unit directions) at the points,
        each spread over the wall vertices within ``radius_mm`` of its point (Wendland C² weights summing to one;
        the nearest wall vertex alone where none is that close).

        A load spread over a patch stands for a length of wire pressing on the wall: a point load dents a soft
        shell at the mesh scale. The same matrix read transposed gives the patch's mean displacement along the
        normal.
        """
        radius = _positive("radius_mm", radius_mm)
        points = _points("points_mm", points_mm)
        normals = _points("normals", normals, len(points))
        coords, tree = self.surface.vertices_mm[self.wall_vertices], self._vertex_tree
        rows, cols, values = [], [], []
        for j, (point, normal) in enumerate(zip(points, normals, strict=True)):
            near = np.asarray(tree.query_ball_point(point, radius), dtype=np.int64)
            if len(near) == 0:
                near = np.asarray([tree.query(point)[1]], dtype=np.int64)
            t = np.linalg.norm(coords[near] - point, axis=1) / radius
            weight = np.clip(1.0 - t, 0.0, None) ** 4 * (4.0 * t + 1.0)
            weight = weight / weight.sum() if weight.sum() > 0.0 else np.full(len(near), 1.0 / len(near))
            rows.append((6 * near[:, None] + np.arange(3)).ravel())
            values.append((weight[:, None] * normal[None, :]).ravel())
            cols.append(np.full(3 * len(near), j))
        shape = (self.n_dofs, len(points))
        if not rows:
            return sparse.csc_matrix(shape)
        return sparse.csc_matrix((np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))), shape=shape)

    def flexibility(self, loads: sparse.csc_matrix) -> np.ndarray:
        """Flexibility (p, p) mm/N of dof-space unit loads (n_dofs × p): entry (i, j) = the displacement load i
        reads (loads[:, i]ᵀ u) under load j."""
        p = loads.shape[1]
        out = np.zeros((p, p))
        for start in range(0, p, _COMPLIANCE_BLOCK):
            block = slice(start, min(p, start + _COMPLIANCE_BLOCK))
            out[:, block] = loads.T @ self._solve_dofs(loads[:, block].toarray())
        return 0.5 * (out + out.T)

    def solve_loads(self, loads: sparse.csc_matrix, magnitudes: np.ndarray) -> np.ndarray:
        """Vertex displacements (n, 3) mm under the dof-space unit loads (n_dofs × p) times ``magnitudes`` (p,) N."""
        rhs = np.asarray(loads @ np.asarray(magnitudes, dtype=float).reshape(-1), dtype=float).reshape(-1, 1)
        return self._vertex_displacements(rhs)

    def compliance_matrix(self, points_mm) -> np.ndarray:
        """Normal flexibility (p, p) mm/N: entry (i, j) = normal displacement at i per unit normal load at j."""
        return self.flexibility(self._unit_normal_loads(points_mm)[0])

    def compliance_at(self, points_mm) -> np.ndarray:
        """Local normal compliance (p,) mm/N: outward normal displacement per unit outward normal load.

        The diagonal of :meth:`compliance_matrix` (each point loaded alone); the factorisation is reused.
        """
        loads, _ = self._unit_normal_loads(points_mm)
        p = loads.shape[1]
        out = np.zeros(p)
        for start in range(0, p, _COMPLIANCE_BLOCK):
            block = loads[:, start:min(p, start + _COMPLIANCE_BLOCK)]
            response = self._solve_dofs(block.toarray())
            out[start:start + block.shape[1]] = np.asarray(block.multiply(response).sum(axis=0))[0]
        return out

    # ------------------------------------------------------------------ output
    def deformed_surface(self, displacements) -> SurfaceMesh:
        """The surface moved by vertex displacements (n, 3) mm; faces and patches kept.

        Vertices off the wall (inside caps) move with the mean displacement of their patch's wall vertices.
        """
        field = _points("displacements", displacements, len(self.surface.vertices_mm)).copy()
        surface = self.surface
        on_wall = self._wall_index >= 0
        for patch in np.unique(surface.face_patch):
            verts = np.unique(surface.faces[surface.face_patch == patch])
            off = verts[~on_wall[verts]]
            if len(off) == 0:
                continue
            shared = verts[on_wall[verts]]
            field[off] = field[shared].mean(axis=0) if len(shared) else 0.0
        return SurfaceMesh(surface.vertices_mm + field, surface.faces, surface.face_patch, surface.patch_names)
