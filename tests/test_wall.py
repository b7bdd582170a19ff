"""Verification of the flat-shell vein wall model (units mm, N, MPa).

Reference answers: the thin cylinder under internal pressure (science.md §9, w = pR²/(Et) with no
axial stress), the clamped square Kirchhoff plate (Timoshenko & Woinowsky-Krieger, Table 35 and
§4.4: w = 0.00126 q a⁴/D under uniform load, 0.00560 P a²/D under a central point load, D =
Et³/(12(1−ν²)); both coefficients hold for any ν when the edges are clamped), and the six-fold
symmetry of six equal radial leg loads on a ring.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy import sparse
from scipy.spatial import Delaunay

from ivccommon.errors import InvalidInputError
from ivccommon.placement.wall import NestedDissectionCholesky, VesselWall, closest_points_on_triangles
from ivccommon.surface.mesh import SurfaceMesh

E_VEIN = 0.26  # MPa, reference paper (science.md §5)
NU = 0.45  # assumed default
THICKNESS = 0.5  # mm, assumed default


def tube(radius: float, length: float, n_around: int, n_along: int, caps: bool = False) -> SurfaceMesh:
    """Structured open cylinder about the z axis (z from 0 to length), normals outward.

    With ``caps`` a fan of triangles closes each end, as patches ``inlet`` (z = 0) and ``outlet``.
    """
    theta = np.arange(n_around) * 2.0 * np.pi / n_around
    z = np.linspace(0.0, length, n_along + 1)
    t_grid, z_grid = np.meshgrid(theta, z, indexing="ij")
    vertices = np.c_[radius * np.cos(t_grid.ravel()), radius * np.sin(t_grid.ravel()), z_grid.ravel()]

    def index(i, j):
        return (i % n_around) * (n_along + 1) + j

    i, j = np.meshgrid(np.arange(n_around), np.arange(n_along), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a0, a1, a2, a3 = index(i, j), index(i + 1, j), index(i + 1, j + 1), index(i, j + 1)
    faces = np.concatenate([np.c_[a0, a1, a2], np.c_[a0, a2, a3]])
    patch = np.zeros(len(faces), np.int32)
    if not caps:
        return SurfaceMesh(vertices, faces)
    centre_in, centre_out = len(vertices), len(vertices) + 1
    vertices = np.vstack([vertices, [[0.0, 0.0, 0.0], [0.0, 0.0, length]]])
    ring = np.arange(n_around)
    inlet = np.c_[np.full(n_around, centre_in), index(ring + 1, 0), index(ring, 0)]  # normal −z
    outlet = np.c_[np.full(n_around, centre_out), index(ring, n_along), index(ring + 1, n_along)]  # normal +z
    faces = np.concatenate([faces, inlet, outlet])
    patch = np.concatenate([patch, np.full(n_around, 1), np.full(n_around, 2)]).astype(np.int32)
    return SurfaceMesh(vertices, faces, patch, ("wall", "inlet", "outlet"))


def irregular_tube(radius: float, length: float, spacing: float, seed: int = 0) -> SurfaceMesh:
    """Unstructured open tube: jittered staggered points, Delaunay in the unrolled (Rθ, z) plane (periodic)."""
    rng = np.random.default_rng(seed)
    circumference = 2.0 * np.pi * radius
    n_around = int(round(circumference / spacing))
    n_rows = int(round(length / (spacing * np.sqrt(3.0) / 2.0)))
    rows = np.linspace(0.0, length, n_rows + 1)
    step = circumference / n_around
    points = []
    for r, z in enumerate(rows):
        s = (np.arange(n_around) + 0.5 * (r % 2)) * step
        zz = np.full(n_around, z)
        if 0 < r < n_rows:  # the end rings stay planar
            s = s + rng.uniform(-0.3, 0.3, n_around) * step
            zz = zz + rng.uniform(-0.3, 0.3, n_around) * (rows[1] - rows[0])
        points.append(np.c_[s % circumference, zz])
    points = np.concatenate(points)
    n = len(points)
    copies = np.concatenate([points, points + [circumference, 0.0], points - [circumference, 0.0]])
    triangles = Delaunay(copies).simplices
    centres = copies[triangles].mean(axis=1)
    triangles = triangles[(centres[:, 0] >= 0.0) & (centres[:, 0] < circumference)] % n
    theta = points[:, 0] / radius
    vertices = np.c_[radius * np.cos(theta), radius * np.sin(theta), points[:, 1]]
    normal = np.cross(vertices[triangles[:, 1]] - vertices[triangles[:, 0]],
                      vertices[triangles[:, 2]] - vertices[triangles[:, 0]])
    inward = np.einsum("ij,ij->i", normal[:, :2], vertices[triangles].mean(axis=1)[:, :2]) < 0.0
    triangles[inward] = triangles[inward][:, [0, 2, 1]]
    return SurfaceMesh(vertices, triangles)


def square_plate(side: float, n: int) -> SurfaceMesh:
    """Square plate in z = 0 (0 <= x, y <= side), n × n squares with alternating diagonals, normal +z."""
    xs = np.linspace(0.0, side, n + 1)
    x_grid, y_grid = np.meshgrid(xs, xs, indexing="ij")
    vertices = np.c_[x_grid.ravel(), y_grid.ravel(), np.zeros(x_grid.size)]
    faces = []
    for i in range(n):
        for j in range(n):
            a0, a1, a2, a3 = i * (n + 1) + j, (i + 1) * (n + 1) + j, (i + 1) * (n + 1) + j + 1, i * (n + 1) + j + 1
            faces += [[a0, a1, a2], [a0, a2, a3]] if (i + j) % 2 else [[a0, a1, a3], [a1, a2, a3]]
    return SurfaceMesh(vertices, np.array(faces))


def radial(surface: SurfaceMesh, displacements: np.ndarray, mask: np.ndarray) -> np.ndarray:
    xy = surface.vertices_mm[mask, :2]
    return np.einsum("ij,ij->i", displacements[mask, :2], xy) / np.linalg.norm(xy, axis=1)


# --------------------------------------------------------------------------- thin cylinder
@pytest.mark.parametrize("youngs_modulus", [E_VEIN, 2.6])
def test_thin_cylinder_open_ends_matches_pr2_over_et(youngs_modulus):
    """Open-ended tube (no axial stress): w = pR²/(Et) at mid-length within 3%.

    Support: ``axial_free`` ends are held in their plane (no radial or tangential motion, no
    rotation) but slide freely along the axis, so the tube carries no axial stress and the
    hoop strain is σ_θ/E with no Poisson term; the one axial rigid translation is removed at a
    single end vertex (no axial load exists, so that support carries nothing). The radial hold
    at the ends disturbs the membrane state only within the bending boundary layer, decay length
    √(Rt)/(3(1−ν²))^¼ ≈ 1.8 mm, while mid-length is 60 mm (≈ 33 decay lengths) away.
    """
    radius, length, pressure = 10.0, 120.0, 4e-4  # mm, mm, MPa (3 mmHg)
    surface = tube(radius, length, 64, 96)
    wall = VesselWall(surface, youngs_modulus_mpa=youngs_modulus, poisson_ratio=NU, thickness_mm=THICKNESS,
                      end_condition="axial_free")
    u = wall.solve_nodal(wall.pressure_load(pressure))
    mid = np.isclose(surface.vertices_mm[:, 2], length / 2)
    w = radial(surface, u, mid)
    expected = pressure * radius**2 / (youngs_modulus * THICKNESS)
    print(f"E = {youngs_modulus} MPa: w = {w.mean():.6g} mm, pR²/(Et) = {expected:.6g} mm, "
          f"ratio {w.mean() / expected:.5f}")
    assert abs(w.mean() / expected - 1.0) < 0.03
    assert np.ptp(w) < 1e-6 * expected  # axisymmetric


def test_thin_cylinder_scales_exactly_with_one_over_e():
    """Linearity: the displacement field times E is the same for E = 0.26 and 2.6 MPa (to round-off)."""
    surface = tube(10.0, 60.0, 32, 40)
    responses = []
    for modulus in (E_VEIN, 2.6):
        wall = VesselWall(surface, youngs_modulus_mpa=modulus, end_condition="axial_free")
        responses.append(wall.solve_nodal(wall.pressure_load(4e-4)) * modulus)
    np.testing.assert_allclose(responses[0], responses[1], rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("support", [0.0, 5e-4, 5e-3])
def test_thin_cylinder_clamped_ends_shows_poisson_effect(support):
    """Both ends clamped: no axial strain far from the ends, so the hoop stiffness is Et/((1−ν²)R²) and, on
    tissue support k (N/mm³, springs in parallel), w = p / (Et/((1−ν²)R²) + k) within 3% (k = 0: pR²(1−ν²)/(Et);
    5e-4: the default, a third of the wall's hoop stiffness of 1.6e-3; 5e-3: three times it)."""
    radius, length, pressure = 10.0, 120.0, 4e-4
    surface = tube(radius, length, 64, 96)
    wall = VesselWall(surface, poisson_ratio=NU, foundation_n_per_mm3=support)
    w = radial(surface, wall.solve_nodal(wall.pressure_load(pressure)), np.isclose(surface.vertices_mm[:, 2], 60.0))
    expected = pressure / (E_VEIN * THICKNESS / ((1.0 - NU**2) * radius**2) + support)
    print(f"clamped ends, support {support:g} N/mm³: w = {w.mean():.6g} mm, expected {expected:.6g} mm, "
          f"ratio {w.mean() / expected:.5f}")
    assert abs(w.mean() / expected - 1.0) < 0.03


def test_thin_cylinder_on_an_unstructured_mesh():
    """Irregular Delaunay triangulation (quality ≥ 0.4): mean w within 3%, every mid-length vertex within 5%."""
    radius, length, pressure = 10.0, 80.0, 4e-4
    surface = irregular_tube(radius, length, 1.2)
    wall = VesselWall(surface, end_condition="axial_free")
    assert np.median(wall.triangle_quality) > 0.8
    u = wall.solve_nodal(wall.pressure_load(pressure))
    w = radial(surface, u, np.abs(surface.vertices_mm[:, 2] - length / 2) < 8.0)
    expected = pressure * radius**2 / (E_VEIN * THICKNESS)
    print(f"unstructured tube: w/(pR²/(Et)) mean {w.mean() / expected:.5f}, range "
          f"{w.min() / expected:.5f}–{w.max() / expected:.5f}")
    assert abs(w.mean() / expected - 1.0) < 0.03
    assert np.all(np.abs(w / expected - 1.0) < 0.05)


# --------------------------------------------------------------------------- plate bending
def test_clamped_square_plate_uniform_load():
    """Clamped square plate (a = 100 mm, t = 0.5 mm), uniform q: w_c = 0.00126 q a⁴/D within 5%."""
    side, q = 100.0, 1e-6
    plate = square_plate(side, 24)
    wall = VesselWall(plate, youngs_modulus_mpa=E_VEIN, poisson_ratio=NU, thickness_mm=THICKNESS)
    u = wall.solve_nodal(wall.pressure_load(q))
    centre = np.argmin(np.linalg.norm(plate.vertices_mm - [side / 2, side / 2, 0.0], axis=1))
    rigidity = E_VEIN * THICKNESS**3 / (12.0 * (1.0 - NU**2))
    expected = 0.00126 * q * side**4 / rigidity
    print(f"clamped plate, uniform load: w = {u[centre, 2]:.6g} mm, Kirchhoff {expected:.6g} mm, "
          f"ratio {u[centre, 2] / expected:.5f}")
    assert abs(u[centre, 2] / expected - 1.0) < 0.05
    assert np.allclose(u[:, :2], 0.0, atol=1e-12 * expected)  # a flat plate: bending only
    assert np.all(u[wall.boundary_vertices] == 0.0)


def test_clamped_square_plate_central_point_load():
    """Clamped square plate, central point load P (via solve at a point): w_c = 0.00560 P a²/D within 5%."""
    side, force = 100.0, 1e-3
    plate = square_plate(side, 24)
    wall = VesselWall(plate, youngs_modulus_mpa=E_VEIN, poisson_ratio=NU, thickness_mm=THICKNESS)
    u = wall.solve([[side / 2, side / 2, 0.0]], [[0.0, 0.0, force]])
    rigidity = E_VEIN * THICKNESS**3 / (12.0 * (1.0 - NU**2))
    expected = 0.00560 * force * side**2 / rigidity
    w = wall.displacement_at([[side / 2, side / 2, 0.0]])[0, 2]
    assert w == pytest.approx(u[np.argmin(np.linalg.norm(plate.vertices_mm - [side / 2, side / 2, 0.0], axis=1)), 2])
    print(f"clamped plate, point load: w = {w:.6g} mm, Kirchhoff {expected:.6g} mm, ratio {w / expected:.5f}")
    assert abs(w / expected - 1.0) < 0.05
    # the compliance query is the same number per unit load
    assert wall.compliance_at([[side / 2, side / 2, 0.0]])[0] == pytest.approx(w / force, rel=1e-9)


# --------------------------------------------------------------------------- six legs
def test_six_radial_leg_loads_give_six_lobes():
    """Six equal outward radial point loads on the mid ring: radial displacement has harmonic 6 and 6 maxima."""
    radius, length, n_around = 10.0, 80.0, 96
    surface = tube(radius, length, n_around, 64)
    wall = VesselWall(surface)  # clamped ends
    angles = np.deg2rad(2.0 + 60.0 * np.arange(6))  # between vertices (spacing 3.75°): barycentric sharing
    points = np.c_[radius * np.cos(angles), radius * np.sin(angles), np.full(6, length / 2)]
    forces = 0.01 * np.c_[np.cos(angles), np.sin(angles), np.zeros(6)]  # N, outward
    u = wall.solve(points, forces)
    ring = np.isclose(surface.vertices_mm[:, 2], length / 2)
    ring_angles = np.arctan2(surface.vertices_mm[ring, 1], surface.vertices_mm[ring, 0])
    order = np.argsort(ring_angles)
    w = radial(surface, u, ring)[order]
    ring_angles = ring_angles[order]
    spectrum = np.abs(np.fft.rfft(w))
    dominant = 1 + int(np.argmax(spectrum[1:]))
    off_harmonics = np.delete(spectrum[1:], np.arange(5, len(spectrum) - 1, 6))
    print(f"six legs: dominant harmonic {dominant}, |c6|/|c0| = {spectrum[6] / spectrum[0]:.3f}, "
          f"largest non-multiple-of-6 harmonic / |c6| = {off_harmonics.max() / spectrum[6]:.2e}")
    assert dominant == 6
    assert off_harmonics.max() < 1e-6 * spectrum[6]
    maxima = np.flatnonzero((w > np.roll(w, 1)) & (w > np.roll(w, -1)))
    assert len(maxima) == 6
    spacing = 2.0 * np.pi / n_around
    gap = np.angle(np.exp(1j * (ring_angles[maxima][:, None] - angles[None, :])))
    assert np.all(np.min(np.abs(gap), axis=1) <= spacing)
    # at the loaded points the wall moves outward, the most of anywhere on the ring
    at_points = np.einsum("ij,ij->i", wall.displacement_at(points), forces / 0.01)
    assert np.all(at_points > 0.0) and at_points.min() >= 0.9 * w.max()


def test_compliance_is_reciprocal_and_matches_solve():
    radius, length = 10.0, 60.0
    surface = tube(radius, length, 48, 40)
    wall = VesselWall(surface)
    angles = np.deg2rad([10.0, 100.0, 190.0])
    points = np.c_[radius * np.cos(angles), radius * np.sin(angles), [20.0, 30.0, 35.0]]
    normals = wall.normal_at(points)
    np.testing.assert_allclose(normals, np.c_[np.cos(angles), np.sin(angles), np.zeros(3)], atol=0.01)
    flexibility = wall.compliance_matrix(points)
    np.testing.assert_allclose(np.diag(flexibility), wall.compliance_at(points), rtol=1e-10)
    assert np.all(np.diag(flexibility) > 0.0)
    # column 0 by an explicit solve: unit normal load at point 0
    u = wall.solve(points[:1], normals[:1])
    response = np.einsum("ij,ij->i", wall.displacement_at(points, u), normals)
    np.testing.assert_allclose(response, flexibility[:, 0], rtol=1e-8, atol=1e-12)


def test_patch_loads_spread_one_newton_and_their_flexibility_is_what_the_wall_reads():
    radius, length = 10.0, 60.0
    surface = tube(radius, length, 48, 40)
    wall = VesselWall(surface)
    angles = np.deg2rad([10.0, 100.0, 190.0, 250.0])
    points = np.c_[radius * np.cos(angles), radius * np.sin(angles), [20.0, 30.0, 35.0, 28.0]]
    normals = wall.normal_at(points)
    loads = wall.patch_normal_loads(points, normals, 3.0)
    assert loads.shape == (wall.n_dofs, 4)
    # each column is a unit force along its normal, shared by the vertices within 3 mm (more than one)
    per_vertex = loads.toarray().reshape(-1, 6, 4)[:, :3, :]
    np.testing.assert_allclose(per_vertex.sum(axis=0).T, normals, atol=1e-12)
    carried = np.linalg.norm(per_vertex, axis=1) > 0.0
    coords = surface.vertices_mm[wall.wall_vertices]
    for j in range(4):
        assert carried[:, j].sum() > 3
        assert np.linalg.norm(coords[carried[:, j]] - points[j], axis=1).max() < 3.0
    flexibility = wall.flexibility(loads)
    np.testing.assert_allclose(flexibility, flexibility.T, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(flexibility) > 0.0)
    # the displacement under the loads times forces (N), read back by the same loads, is flexibility @ forces
    forces = np.array([0.01, 0.02, 0.005, 0.015])
    u = wall.solve_loads(loads, forces)
    dofs = np.zeros(wall.n_dofs)
    dofs.reshape(-1, 6)[:, :3] = u[wall.wall_vertices]
    np.testing.assert_allclose(loads.T @ dofs, flexibility @ forces, rtol=1e-8)
    # spread over a patch, a load dents the shell less than at a point (mm/N)
    assert np.all(np.diag(flexibility) < wall.compliance_at(points))


# --------------------------------------------------------------------------- solver, locator, surfaces
def test_cholesky_agrees_with_superlu():
    surface = tube(10.0, 40.0, 40, 30)
    points = np.array([[10.0, 0.0, 20.0], [0.0, -10.0, 12.0]])
    forces = np.array([[0.02, 0.0, 0.005], [0.0, -0.01, 0.0]])
    results = [VesselWall(surface, linear_solver=solver).solve(points, forces) for solver in ("cholesky", "splu")]
    scale = np.abs(results[1]).max()
    assert scale > 0.0
    np.testing.assert_allclose(results[0], results[1], atol=1e-9 * scale)


def test_nested_dissection_cholesky_solves_a_grid_laplacian():
    n = 30
    grid = np.arange(n * n).reshape(n, n)
    rows = np.concatenate([grid[:, :-1].ravel(), grid[:-1, :].ravel()])
    cols = np.concatenate([grid[:, 1:].ravel(), grid[1:, :].ravel()])
    adjacency = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n * n, n * n))
    adjacency = adjacency + adjacency.T
    matrix = sparse.diags(np.asarray(adjacency.sum(axis=1)).ravel() + 0.1) - adjacency
    coords = np.c_[np.repeat(np.arange(n), n), np.tile(np.arange(n), n), np.zeros(n * n)].astype(float)
    factor = NestedDissectionCholesky(matrix, np.arange(n * n), coords, leaf=16)
    rhs = np.random.default_rng(1).normal(size=(n * n, 3))
    x = factor.solve(rhs)
    assert np.linalg.norm(matrix @ x - rhs) < 1e-10 * np.linalg.norm(rhs)
    assert len(factor.fronts) > 3  # it did dissect


def test_locate_finds_the_nearest_triangle():
    surface = tube(10.0, 30.0, 24, 12)
    wall = VesselWall(surface)
    rng = np.random.default_rng(3)
    points = np.c_[rng.uniform(-11, 11, 200), rng.uniform(-11, 11, 200), rng.uniform(0, 30, 200)]
    found = wall.locate(points)
    corners = surface.vertices_mm[wall.wall_faces]
    brute = np.empty(len(points))
    for k, point in enumerate(points):
        closest, _ = closest_points_on_triangles(np.repeat(point[None], len(corners), axis=0),
                                                 corners[:, 0], corners[:, 1], corners[:, 2])
        brute[k] = np.linalg.norm(closest - point, axis=1).min()
    np.testing.assert_allclose(found.distance_mm, brute, atol=1e-9)
    np.testing.assert_allclose(np.einsum("pv,pvk->pk", found.barycentric, corners[found.faces]), found.closest_mm,
                               atol=1e-9)
    assert np.all(found.barycentric >= -1e-12) and np.allclose(found.barycentric.sum(axis=1), 1.0)


def test_caps_are_not_wall_and_deformed_surface_keeps_faces_and_patches():
    surface = tube(10.0, 40.0, 32, 20, caps=True)
    wall = VesselWall(surface)
    assert len(wall.wall_faces) == int(np.count_nonzero(surface.face_patch == 0))
    load = wall.pressure_load(4e-4)
    assert np.all(load[-2:] == 0.0)  # the cap centres carry no pressure load
    u = wall.solve_nodal(load)
    rim = np.isclose(surface.vertices_mm[:, 2], 0.0) | np.isclose(surface.vertices_mm[:, 2], 40.0)
    assert np.all(u[rim] == 0.0)  # clamped where the wall meets the caps
    deformed = wall.deformed_surface(u)
    assert isinstance(deformed, SurfaceMesh)
    np.testing.assert_array_equal(deformed.faces, surface.faces)
    np.testing.assert_array_equal(deformed.face_patch, surface.face_patch)
    assert deformed.patch_names == surface.patch_names
    np.testing.assert_allclose(deformed.vertices_mm, surface.vertices_mm + u)
    assert radial(surface, u, np.isclose(surface.vertices_mm[:, 2], 20.0)).min() > 0.0

    # axially free ends: the cap centres follow their rims
    sliding = VesselWall(surface, end_condition="axial_free")
    u = sliding.solve([[10.0, 0.0, 20.0]], [[0.0, 0.0, 0.01]])
    moved = sliding.deformed_surface(u).vertices_mm - surface.vertices_mm
    outlet_rim = np.isclose(surface.vertices_mm[:-2, 2], 40.0)
    assert np.abs(u[:-2][outlet_rim, 2]).max() > 0.0
    np.testing.assert_allclose(moved[-1], u[:-2][outlet_rim].mean(axis=0), atol=1e-14)


@pytest.mark.parametrize(
    ("keyword", "value"),
    [
        ("thickness_mm", 0.0),
        ("thickness_mm", -0.5),
        ("poisson_ratio", 0.5),
        ("poisson_ratio", 0.6),
        ("poisson_ratio", -0.1),
        ("youngs_modulus_mpa", 0.0),
        ("youngs_modulus_mpa", -0.26),
        ("youngs_modulus_mpa", float("nan")),
        ("end_condition", "glued"),
        ("wall_patch", "vessel"),
    ],
)
def test_bad_parameters_name_the_field(keyword, value):
    surface = tube(10.0, 20.0, 12, 6, caps=True)
    with pytest.raises(InvalidInputError, match=keyword):
        VesselWall(surface, **{keyword: value})


def test_bad_points_name_the_field():
    wall = VesselWall(tube(10.0, 20.0, 16, 8))
    with pytest.raises(InvalidInputError, match="points_mm"):
        wall.solve([[0.0, 0.0, 10.0]], [[1.0, 0.0, 0.0]])  # on the axis, 10 mm from the wall
    with pytest.raises(InvalidInputError, match="points_mm"):
        wall.compliance_at([[30.0, 0.0, 10.0]])
    with pytest.raises(InvalidInputError, match="forces_n"):
        wall.solve([[10.0, 0.0, 10.0]], [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    with pytest.raises(InvalidInputError, match="displacements"):
        wall.deformed_surface(np.zeros((3, 3)))


def test_closed_surface_without_ends_is_refused_unless_on_a_foundation():
    closed = tube(10.0, 20.0, 16, 8, caps=True)
    closed = SurfaceMesh(closed.vertices_mm, closed.faces)  # one patch: the caps count as wall
    with pytest.raises(InvalidInputError, match="foundation_n_per_mm3"):
        VesselWall(closed)
    wall = VesselWall(closed, foundation_n_per_mm3=1e-3)
    u = wall.solve_nodal(wall.pressure_load(4e-4))
    assert np.all(np.isfinite(u)) and np.abs(u).max() > 0.0


def test_assembly_and_factorisation_time_for_30k_triangles(capsys):
    surface = tube(10.0, 120.0, 128, 118)  # 30 208 triangles, 15 104 vertices
    start = time.perf_counter()
    wall = VesselWall(surface)
    assembled = time.perf_counter()
    wall.factorise()
    factorised = time.perf_counter()
    u = wall.solve(np.array([[10.0, 0.0, 60.0]]), np.array([[0.01, 0.0, 0.0]]))
    solved = time.perf_counter()
    ring = np.arange(12) * np.pi / 6.0
    compliance = wall.compliance_at(np.c_[10.0 * np.cos(ring), 10.0 * np.sin(ring), np.full(12, 60.0)])
    queried = time.perf_counter()
    with capsys.disabled():
        print(f"\n[wall timing] {len(surface.faces)} triangles, {len(wall._free)} free dofs: assembly "
              f"{assembled - start:.2f} s, factorisation {factorised - assembled:.2f} s, one solve "
              f"{solved - factorised:.3f} s, 12 compliances {queried - solved:.3f} s")
    assert np.all(np.isfinite(u)) and np.all(compliance > 0.0)
