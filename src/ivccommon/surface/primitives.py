"""Analytic vessel surfaces for verification: straight capped tubes with known geometry.

Used by the placement tests and benchmarks (round and oval tubes whose contact forces and wall
deformation have known symmetry), and meant for the flow verification cases (Poiseuille flow in
a straight round tube). Units: mm.
"""

from __future__ import annotations

import numpy as np

from ivccommon.errors import InvalidInputError
from ivccommon.surface.mesh import SurfaceMesh


def capped_tube(a_mm: float, b_mm: float | None = None, *, length_mm: float = 120.0, z0_mm: float = -30.0,
                edge_mm: float = 0.8, multiple: int = 12) -> SurfaceMesh:
    """An elliptic tube along +z (semi-axes ``a_mm`` along x, ``b_mm`` along y; round if None) from ``z0_mm`` over
    ``length_mm``, with planar fan caps: patches ``wall``, ``inlet`` (at z0) and ``outlet``; outward normals.

    Rings of n vertices (n a multiple of ``multiple``: 12 keeps a six-legged device's symmetry), every other
    ring turned by half a step, edges of about ``edge_mm``.
    """
    b_mm = a_mm if b_mm is None else b_mm
    for name, value in (("a_mm", a_mm), ("b_mm", b_mm), ("length_mm", length_mm), ("edge_mm", edge_mm)):
        if not (np.isfinite(value) and value > 0):
            raise InvalidInputError(f"{name} must be a positive number of mm, got {value!r}")
    h = ((a_mm - b_mm) / (a_mm + b_mm)) ** 2
    perimeter = np.pi * (a_mm + b_mm) * (1 + 3 * h / (10 + np.sqrt(4 - 3 * h)))  # Ramanujan
    n = int(np.ceil(perimeter / edge_mm / multiple)) * multiple
    m = int(np.ceil(length_mm / (edge_mm * np.sqrt(3) / 2)))
    z = z0_mm + np.linspace(0.0, length_mm, m + 1)
    rings = []
    for k, zk in enumerate(z):
        t = 2 * np.pi * (np.arange(n) + 0.5 * (k % 2)) / n
        rings.append(np.column_stack([a_mm * np.cos(t), b_mm * np.sin(t), np.full(n, zk)]))
    vertices = np.concatenate(rings + [np.array([[0.0, 0.0, z[0]], [0.0, 0.0, z[-1]]])])
    j = np.arange(n)
    faces = []
    for k in range(m):
        a0, a1 = k * n + j, k * n + (j + 1) % n
        b0, b1 = a0 + n, a1 + n
        if k % 2 == 0:
            faces += [np.stack([a0, a1, b0], 1), np.stack([a1, b1, b0], 1)]
        else:
            faces += [np.stack([a0, b1, b0], 1), np.stack([a0, a1, b1], 1)]
    wall = np.concatenate(faces)
    bottom, top = (m + 1) * n, (m + 1) * n + 1
    inlet = np.stack([np.full(n, bottom), (j + 1) % n, j], 1)
    outlet = np.stack([np.full(n, top), m * n + j, m * n + (j + 1) % n], 1)
    patch = np.concatenate([np.zeros(len(wall)), np.ones(n), np.full(n, 2)]).astype(np.int32)
    return SurfaceMesh(vertices, np.concatenate([wall, inlet, outlet]), patch, ("wall", "inlet", "outlet"))


def radial_harmonics(before: SurfaceMesh, after: SurfaceMesh, z_mm: float,
                     half_width_mm: float = 0.8) -> tuple[np.ndarray, np.ndarray]:
    """Amplitudes (mm) of the angular harmonics 1…12 of the radial wall displacement in a ring of a tube along z.

    ``before`` is a tube along +z through the origin (as :func:`capped_tube` makes it), ``after`` the same mesh
    deformed; the ring is the wall vertices within ``half_width_mm`` of ``z_mm``. Returns the amplitudes (index
    k - 1 for harmonic k: six lobes under six legs show as the largest at index 5) and the radial displacements
    (mm, outward positive) of the ring's vertices.
    """
    wall = np.unique(before.faces[before.face_patch == 0])
    ring = wall[np.abs(before.vertices_mm[wall, 2] - z_mm) < half_width_mm]
    if len(ring) == 0:
        raise InvalidInputError(f"no wall vertex within {half_width_mm} mm of z = {z_mm} mm")
    phi = np.arctan2(before.vertices_mm[ring, 1], before.vertices_mm[ring, 0])
    radial = np.column_stack([np.cos(phi), np.sin(phi)])
    u = np.einsum("ij,ij->i", (after.vertices_mm - before.vertices_mm)[ring, :2], radial)
    return np.array([abs(np.mean(u * np.exp(-1j * k * phi))) for k in range(1, 13)]), u
