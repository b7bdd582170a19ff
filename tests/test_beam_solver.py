"""Acceptance tests of the co-rotational beam solver (units mm, N, MPa, rad).

Reference answers: docs/science.md §9 (inextensible elastica, end-moment circle, Lee's frame),
the small-displacement cantilever on a spring, and the fully-plastic moment of a rectangle.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import pytest
from scipy import sparse

from ivccommon.materials import FibreResponse, LinearElastic
from ivccommon.placement import (
    BeamModel,
    CorotationalBeams,
    ElementGroup,
    SolverSettings,
    StaticSolver,
    circular_section,
    rectangle_torsion_constant,
    rectangular_section,
    rotation_exp,
    rotation_log,
)
from ivccommon.placement.beam import element_frame
from ivccommon.placement.crimp import ContinuationStats, CrimpError, ViscousDamping, drive_parameter

E_NITINOL = 35877.0  # MPa, austenite (science.md §5)

ELASTICA = [  # PL²/EI, v/L, u/L, tip rotation (rad)
    (0.5, 0.16214, 0.01592, 0.2445),
    (1.0, 0.30172, 0.05643, 0.4614),
    (2.0, 0.49346, 0.16064, 0.7818),
    (5.0, 0.71379, 0.38763, 1.2154),
    (10.0, 0.81061, 0.55500, 1.4303),
]


def cantilever(
    length: float = 100.0,
    n_elements: int = 40,
    diameter: float = 1.0,
    modulus: float = E_NITINOL,
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0),
) -> tuple[BeamModel, float]:
    """Round-wire cantilever clamped at node 0 along ``direction``; returns the model and EI (N·mm²)."""
    section = circular_section(diameter)
    model = BeamModel()
    s = np.linspace(0.0, length, n_elements + 1)
    nodes = model.add_nodes(s[:, None] * np.asarray(direction) / np.linalg.norm(direction))
    model.add_polyline(list(nodes), section, LinearElastic("elastic", modulus))
    model.fix(0)
    return model, modulus * section.fibre_i_z


# ----------------------------------------------------------------- sections
def test_fibre_sums_reproduce_section_properties_at_default_resolution():
    for sec in (
        circular_section(0.33),
        circular_section(2.0),
        rectangular_section(3.0, 2.0),
        rectangular_section(0.5, 0.2),
    ):
        assert sec.fibre_area_sum == pytest.approx(sec.area_mm2, rel=0.01)
        assert sec.fibre_i_y == pytest.approx(sec.i_y_mm4, rel=0.01)
        assert sec.fibre_i_z == pytest.approx(sec.i_z_mm4, rel=0.01)
        assert np.sum(sec.fibre_area_mm2 * sec.y_mm) == pytest.approx(0.0, abs=1e-12)
        assert np.sum(sec.fibre_area_mm2 * sec.z_mm) == pytest.approx(0.0, abs=1e-12)
    d = 0.33
    assert circular_section(d).torsion_constant_mm4 == pytest.approx(np.pi * d**4 / 32.0, rel=1e-12)
    # Saint-Venant coefficients β in J = β a c³: 0.1406 (square), 0.229 (a/c = 2), → 1/3 (thin strip)
    assert rectangle_torsion_constant(1.0, 1.0) == pytest.approx(0.1406, rel=2e-3)
    assert rectangle_torsion_constant(2.0, 1.0) == pytest.approx(0.229 * 2.0, rel=2e-3)
    assert rectangle_torsion_constant(1.0, 100.0) / 100.0 == pytest.approx((1.0 - 0.630 / 100.0) / 3.0, rel=1e-3)


# ----------------------------------------------------------------- rotations
def test_rotation_log_inverts_exp_up_to_pi():
    rng = np.random.default_rng(7)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-9, 1e-4], rng.uniform(0.0, np.pi, 44), [3.1, 3.14, np.pi - 1e-7]])
    theta = axes * angles[:, None]
    assert np.allclose(rotation_log(rotation_exp(theta)), theta, atol=1e-7)


# ----------------------------------------------------------------- element tangent
def test_element_tangent_is_consistent_with_its_forces():
    rng = np.random.default_rng(3)
    x = np.array([[0.0, 0.0, 0.0], [10.0, 1.0, 2.0], [18.0, 5.0, 3.0]])
    conn = np.array([[0, 1], [1, 2]])
    frames = element_frame(x[conn[:, 1]] - x[conn[:, 0]], np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 1.0]]))
    beams = CorotationalBeams(
        x, conn, frames, [ElementGroup(np.array([0, 1]), rectangular_section(2.0, 1.0), LinearElastic("e", 1000.0))]
    )
    u = rng.normal(size=(3, 3)) * 0.5
    rot = rotation_exp(rng.normal(size=(3, 3)) * 0.4)  # local rotations of a few tenths of a radian
    states = beams.initial_states()
    tangent = beams.tangent(beams.evaluate(u, rot, states))
    h = 1e-6
    for e, (a, b) in enumerate(conn):
        for j in range(12):
            node, rotational, comp = (a, a, b, b)[j // 3], (j // 3) % 2, j % 3
            forces = []
            for sign in (1.0, -1.0):
                u2, rot2 = u.copy(), rot.copy()
                if rotational:
                    rot2[node] = rotation_exp(sign * h * np.eye(3)[comp]) @ rot2[node]  # spin perturbation
                else:
                    u2[node, comp] += sign * h
                forces.append(beams.evaluate(u2, rot2, states).forces[e])
            column = (forces[0] - forces[1]) / (2.0 * h)
            assert np.allclose(tangent[e, :, j], column, atol=1e-7 * np.abs(tangent).max())


# ----------------------------------------------------------------- elastica
def test_cantilever_tip_load_matches_elastica_table():
    length = 100.0
    model, ei = cantilever(length)
    tip = model.n_nodes - 1
    p_max = 10.0 * ei / length**2
    model.add_load(tip, "uy", -p_max)
    fractions = []
    t0 = time.perf_counter()
    result = StaticSolver(model).load_control(n_steps=20, progress=lambda f, msg: fractions.append(f))
    wall = time.perf_counter() - t0
    assert fractions[-1] == pytest.approx(1.0) and np.all(np.diff(fractions) > 0)
    print(f"\n40-element cantilever to PL²/EI = 10 (20 steps): {wall:.3f} s, {result.path.iterations.sum()} iterations")
    assert result.converged
    for load, v_ref, u_ref, rot_ref in ELASTICA:
        k = int(np.argmin(np.abs(result.path.load_factor * 10.0 - load)))
        assert result.path.load_factor[k] * 10.0 == pytest.approx(load)
        d = result.path.displacements[k, tip]
        v, u, rot = -d[1] / length, -d[0] / length, -d[5]  # in-plane: accumulated spin = rotation
        print(
            f"PL²/EI = {load:4.1f}: v/L = {v:.5f} ({v_ref}), u/L = {u:.5f} ({u_ref}), rotation = {rot:.4f} ({rot_ref})"
        )
        assert v == pytest.approx(v_ref, rel=0.01)
        assert u == pytest.approx(u_ref, rel=0.01)
        assert rot == pytest.approx(rot_ref, rel=0.01)
    rot_tip = result.rotations[tip]
    assert np.arctan2(rot_tip[1, 0], rot_tip[0, 0]) == pytest.approx(-1.4303, rel=0.01)
    # a clamped root carries the whole load: reaction equals the applied force
    assert result.reactions[0, 1] == pytest.approx(p_max, rel=1e-6)


def test_line_search_gives_the_same_equilibrium():
    length = 100.0
    model, ei = cantilever(length, n_elements=20)
    model.add_load(model.n_nodes - 1, "uy", -2.0 * ei / length**2)
    result = StaticSolver(model, SolverSettings(line_search_trigger=1.0)).load_control(n_steps=4)
    assert result.converged
    assert -result.displacements[-1, 1] / length == pytest.approx(0.49346, rel=0.01)


# ----------------------------------------------------------------- end moment
@pytest.mark.parametrize(
    ("direction", "axis"),
    [
        ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),  # in the x–y plane
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # in the x–z plane
        ((1.0, 1.0, 1.0), (1.0, -1.0, 0.0)),  # skew beam, moment about a skew axis
    ],
)
def test_end_moment_rolls_cantilever_into_full_circle(direction, axis):
    length = 100.0
    model, ei = cantilever(length, n_elements=40, direction=direction)
    tip = model.n_nodes - 1
    m_axis = np.asarray(axis) / np.linalg.norm(axis)
    moment = 2.0 * np.pi * ei / length
    for i, dof in enumerate(("rx", "ry", "rz")):
        model.add_load(tip, dof, moment * m_axis[i])
    result = StaticSolver(model).load_control(n_steps=20)
    assert result.converged
    gap = np.linalg.norm(result.positions[tip] - result.positions[0])
    assert gap < 0.005 * length
    # accumulated spin of the tip is 2π about the moment axis; its rotation matrix is back to I
    assert result.displacements[tip, 3:] @ m_axis == pytest.approx(2.0 * np.pi, rel=0.005)
    assert np.linalg.norm(np.cross(result.displacements[tip, 3:], m_axis)) < 1e-6
    assert np.allclose(result.rotations[tip], np.eye(3), atol=0.01)
    # half way the wire is a semicircle: the tip is a diameter 2R = 2L/π from the root, tangent reversed
    half = int(np.argmin(np.abs(result.path.load_factor - 0.5)))
    e1 = np.asarray(direction) / np.linalg.norm(direction)
    tip_half = model.coordinates[tip] + result.path.displacements[half, tip, :3]
    assert np.linalg.norm(tip_half) == pytest.approx(2.0 * length / np.pi, rel=0.005)
    assert abs(tip_half @ e1) < 0.005 * length
    assert np.cross(m_axis, e1) @ tip_half > 0  # curls towards m × e1
    assert result.path.displacements[half, tip, 3:] @ m_axis == pytest.approx(np.pi, rel=0.005)


# ----------------------------------------------------------------- Lee's frame
def lee_frame() -> tuple[BeamModel, int]:
    """Lee's frame (science.md §9): two 120 mm members, 2 × 3 mm section, E = 720 MPa, pinned ends, in the
    x–y plane; returns the model and the node 24 mm from the corner where the load acts."""
    section = rectangular_section(2.0, 3.0)  # A = 6, I_z (in-plane, local y in the plane) = 3·2³/12 = 2
    material = LinearElastic("lee", 720.0)
    model = BeamModel()
    column = model.add_nodes(np.column_stack([np.zeros(11), np.linspace(0.0, 120.0, 11), np.zeros(11)]))
    beam = model.add_nodes(np.column_stack([np.linspace(12.0, 120.0, 10), np.full(10, 120.0), np.zeros(10)]))
    model.add_polyline(list(column), section, material)
    model.add_polyline([int(column[-1]), *beam.tolist()], section, material)
    for n in range(model.n_nodes):
        model.fix(n, ("uz", "rx", "ry"))
    model.fix(int(column[0]), ("ux", "uy"))  # pinned
    model.fix(int(beam[-1]), ("ux", "uy"))  # pinned
    return model, int(beam[1])


def test_lee_frame_first_limit_load_and_snap_through():
    section = rectangular_section(2.0, 3.0)
    assert section.fibre_area_sum == pytest.approx(6.0)
    assert section.fibre_i_z == pytest.approx(2.0)
    model, load_node = lee_frame()
    assert model.coordinates[load_node] == pytest.approx([24.0, 120.0, 0.0])
    model.add_load(load_node, "uy", -1.0)
    t0 = time.perf_counter()
    solver = StaticSolver(model)
    result = solver.arc_length(
        initial_length=2.0, max_length=4.0, max_steps=200, stop=lambda s: s.value(load_node, "uy") < -90.0
    )
    wall = time.perf_counter() - t0
    lam = result.path.load_factor
    v = -result.path.displacements[:, load_node, 1]
    print(f"\nLee's frame arc length: {wall:.3f} s, {len(lam) - 1} steps, {result.path.iterations.sum()} iterations")
    assert result.converged
    k = int(np.argmax(np.diff(lam) < 0))  # first step where λ falls: the path passed the first limit point
    assert 0 < k
    # parabola through the three states around the discrete maximum
    coef = np.polyfit(v[k - 1 : k + 2], lam[k - 1 : k + 2], 2)
    limit = float(np.polyval(coef, -coef[1] / (2.0 * coef[0])))
    print(f"Lee's frame first limit load {limit:.4f} (reference 1.856) at v = {v[k]:.2f} mm")
    assert limit == pytest.approx(1.856, rel=0.01)
    assert lam.min() < 0.0  # traced past the limit point and through the snap into negative load


def test_lee_frame_displacement_control_agrees_with_arc_length():
    model, load_node = lee_frame()
    model.add_load(load_node, "uy", -1.0)
    result = StaticSolver(model).displacement_control(load_node, "uy", -60.0, n_steps=60)
    assert result.converged
    assert result.path.load_factor.max() == pytest.approx(1.856, rel=0.01)
    assert result.load_factor < result.path.load_factor.max()  # past the limit point


@dataclass
class DownwardLoad:
    """A point load of ``value`` N in −y on one node, as an external force (a parameter to drive)."""

    n_nodes: int
    node: int
    value: float = 0.0

    def __call__(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, sparse.spmatrix]:
        force = np.zeros((self.n_nodes, 6))
        force[self.node, 1] = -self.value
        return force, sparse.csr_matrix((6 * self.n_nodes, 6 * self.n_nodes))


def lee_frame_far_deflection(load: float) -> float:
    """Deflection (mm) of Lee's frame's loaded node on the far branch (after the snap) at ``load`` N, from
    displacement control in 1 mm steps (interpolated)."""
    model, node = lee_frame()
    model.add_load(node, "uy", -1.0)
    path = StaticSolver(model).displacement_control(node, "uy", -93.0, n_steps=93)
    assert path.converged
    v, lam = -path.path.displacements[:, node, 1], path.path.load_factor
    far = v > 70.0  # after the snap, the load rises again
    return float(np.interp(load, lam[far], v[far]))


def drive_lee_frame(target: float, max_cutbacks: int, damping: bool) -> tuple[float, ContinuationStats, list[float]]:
    """Lee's frame's point load driven from 0 to ``target`` N in one :func:`drive_parameter` change (Newton
    iterations capped at 12): the deflection (mm), the stats, and the sizes of the converged changes (N), with
    ``nan`` for every failed one, in order."""
    model, node = lee_frame()
    load, damper = DownwardLoad(model.n_nodes, node), ViscousDamping(model.n_nodes, initial=0.01)
    model.add_external(load)
    model.add_external(damper)
    solver = StaticSolver(model, SolverSettings(max_iterations=12, max_cutbacks=0))
    changes: list[float] = []

    def apply(value: float, positions: np.ndarray | None) -> None:
        load.value = value
        if positions is None:  # restored after a failed change
            changes.append(math.nan)

    stats = ContinuationStats()
    result = drive_parameter(solver, apply, 0.0, target, max_cutbacks=max_cutbacks, stats=stats,
                             failure=lambda trial, current, cutbacks, message: f"no equilibrium at {trial:.4g} N",
                             on_converged=lambda previous, value, result: changes.append(value - previous),
                             damping=damper if damping else None)
    assert damper.coefficient == 0.0  # the damping is off again: the state is the undamped equilibrium
    return -float(result.displacements[node, 1]), stats, changes


def test_damped_continuation_snaps_through_lees_frame_to_the_far_equilibrium():
    """Past the limit load (1.856 N) the nearest equilibrium at 2 N lies on the far branch, 46 mm further down.
    Halving the load step cannot get there; the damped solves of drive_parameter must, and they must end on the
    undamped equilibrium that displacement control finds at that load (within 0.5 % of the deflection: the
    reference is interpolated between 1 mm steps)."""
    with pytest.raises(CrimpError, match="no equilibrium at 1.8"):
        drive_lee_frame(2.0, max_cutbacks=2, damping=False)
    deflection, stats, _ = drive_lee_frame(2.0, max_cutbacks=2, damping=True)
    assert stats.damped >= 1
    assert deflection == pytest.approx(lee_frame_far_deflection(2.0), rel=0.005)


def test_a_drive_that_may_stop_short_ends_on_the_last_equilibrium_it_reached():
    """Undamped, the load cannot pass Lee's frame's limit (1.866 N at 49 mm in displacement control, 1 mm steps): with
    ``stop_short`` the drive ends at its last converged load, at the limit on the near branch (the far branch at 2 N
    lies 46 mm further down), instead of raising."""
    model, node = lee_frame()
    load = DownwardLoad(model.n_nodes, node)
    model.add_external(load)
    solver = StaticSolver(model, SolverSettings(max_iterations=12, max_cutbacks=0))
    converged: list[float] = []

    def apply(value: float, positions: np.ndarray | None) -> None:
        load.value = value

    result = drive_parameter(solver, apply, 0.0, 2.0, max_cutbacks=2, stop_short=True,
                             failure=lambda trial, current, cutbacks, message: "not raised",
                             on_converged=lambda previous, value, result: converged.append(value))
    assert load.value == converged[-1]
    assert load.value == pytest.approx(1.866, rel=0.005)
    assert result.converged and np.array_equal(result.positions, solver.positions)
    assert -float(result.displacements[node, 1]) == pytest.approx(49.0, abs=2.0)


@pytest.mark.parametrize("max_cutbacks", [6, 8, 12])
def test_a_generous_halving_budget_does_not_crawl_into_the_limit_point(max_cutbacks):
    """With more halvings allowed (8 in the placement's release), halving alone creeps towards the limit load in
    ever smaller converged changes, each followed by a failed one, until a change too close to the singular
    tangent cannot even be damped. Damped solves must take the snap once small changes (≤ 1/32 of the whole) have
    failed three times, and end on the far equilibrium (0.5 %). After a halving, the next converged change is not
    doubled at once (REGROW_AFTER)."""
    deflection, stats, changes = drive_lee_frame(2.0, max_cutbacks=max_cutbacks, damping=True)
    assert stats.damped == 1
    assert stats.cutbacks <= 8
    assert deflection == pytest.approx(lee_frame_far_deflection(2.0), rel=0.005)
    sizes = np.array(changes)
    checked = 0
    for i in np.flatnonzero(np.isnan(sizes[:-2])):
        after = sizes[i + 1 : i + 3]
        if not np.isnan(after).any() and np.nansum(sizes[: i + 3]) < 2.0 - 1e-9:  # not capped by the target
            assert after[1] <= after[0] * (1 + 1e-12)
            checked += 1
    assert checked >= 1


# ----------------------------------------------------------------- external forces
@dataclass
class TipSpring:
    """A grounded linear spring on one dof: f = −k (x − x0); stiffness K = k."""

    node: int
    dof: int
    stiffness: float
    rest: float
    n_nodes: int

    def __call__(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, sparse.spmatrix]:
        force = np.zeros((self.n_nodes, 6))
        force[self.node, self.dof] = -self.stiffness * (positions[self.node, self.dof] - self.rest)
        i = 6 * self.node + self.dof
        k = sparse.csr_matrix(([self.stiffness], ([i], [i])), shape=(6 * self.n_nodes, 6 * self.n_nodes))
        return force, k


def test_external_spring_gives_small_displacement_answer():
    length = 100.0
    model, ei = cantilever(length, n_elements=10)
    tip = model.n_nodes - 1
    k_beam = 3.0 * ei / length**3
    spring = 2.0 * k_beam
    load = 1e-4 * ei / length**2  # v/L ~ 1e-5: linear range
    model.add_load(tip, "uy", load)
    model.add_external(TipSpring(tip, 1, spring, 0.0, model.n_nodes))
    result = StaticSolver(model).load_control(n_steps=1)
    assert result.converged
    expected = load / (spring + k_beam)
    assert result.displacements[tip, 1] == pytest.approx(expected, rel=0.005)
    assert result.path.iterations[-1] <= 4  # the spring's stiffness enters the tangent


@dataclass
class RootSpring:
    """A grounded spring on one dof with a force like a root of its stretch: f = −F sign(y) |y|^0.4,
    y = (x − x0) / w (N, mm). Every full Newton step on it overshoots the rest position by 1.5 times the
    distance (y → −1.5 y): the iteration oscillates with a growing amplitude while the residual grows by only
    1.5^0.4 = 1.18 per iteration, never tenfold."""

    node: int
    dof: int
    force: float
    width: float
    rest: float
    n_nodes: int
    power: float = 0.4

    def __call__(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, sparse.spmatrix]:
        y = (positions[self.node, self.dof] - self.rest) / self.width
        force = np.zeros((self.n_nodes, 6))
        force[self.node, self.dof] = -self.force * math.copysign(abs(y) ** self.power, y)
        i = 6 * self.node + self.dof
        k = self.force / self.width * self.power * max(abs(y), 1e-12) ** (self.power - 1.0)
        return force, sparse.csr_matrix(([k], ([i], [i])), shape=(6 * self.n_nodes, 6 * self.n_nodes))


@pytest.mark.parametrize("backtrack_after", [None, 1, 3])
def test_late_backtracking_stops_an_overshooting_newton_iteration(backtrack_after):
    """A cantilever tip held by a root-law spring whose anchor jumps 3 widths away. With the placement's
    trigger of 10 alone the full steps overshoot ever farther and the solve fails; with ``backtrack_after``,
    from that iteration on the steps raising the residual are backtracked, and the solve ends on the
    equilibrium k_beam x = F ((x0 − x) / w)^0.4 (to 0.1 %; a 0.3 mm deflection of a 100 mm cantilever is
    linear)."""
    length = 100.0
    model, ei = cantilever(length, n_elements=10)
    tip = model.n_nodes - 1
    k_beam = 3.0 * ei / length**3
    width = 0.1
    spring = RootSpring(tip, 1, force=100.0 * k_beam * width, width=width, rest=0.0, n_nodes=model.n_nodes)
    model.add_external(spring)
    solver = StaticSolver(model, SolverSettings(max_iterations=40, line_search_trigger=10.0,
                                                backtrack_after=backtrack_after))
    spring.rest = 3.0 * width
    result = solver.load_control(n_steps=1, load_factor=0.0)
    if backtrack_after is None:
        assert not result.converged
        return
    assert result.converged
    lo, hi = 0.0, spring.rest  # bisection of k_beam x − F ((x0 − x) / w)^0.4, increasing in x
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if k_beam * mid < spring.force * ((spring.rest - mid) / width) ** 0.4 else (lo, mid)
    assert result.displacements[tip, 1] == pytest.approx(0.5 * (lo + hi), rel=1e-3)


# ----------------------------------------------------------------- rigid ties
def hub_with_wire(length: float = 50.0, offset: float = 5.0, n_elements: int = 10) -> tuple[BeamModel, int, int, float]:
    """A hub (master node at the origin) and one wire from the hub rim at (0, offset, 0) along +x."""
    model = BeamModel()
    hub = model.add_node((0.0, 0.0, 0.0))
    wire = model.add_nodes(
        np.column_stack(
            [np.linspace(0.0, length, n_elements + 1), np.full(n_elements + 1, offset), np.zeros(n_elements + 1)]
        )
    )
    section = circular_section(0.5)
    model.add_polyline(list(wire), section, LinearElastic("wire", E_NITINOL))
    model.tie_rigid(hub, [int(wire[0])])
    return model, hub, int(wire[-1]), E_NITINOL * section.fibre_i_z


def test_rigid_tie_carries_a_large_hub_rotation_without_straining_the_wire():
    model, hub, tip, _ = hub_with_wire()
    model.fix(hub, ("ux", "uy", "uz", "ry", "rz"))
    model.prescribe(hub, "rx", np.pi / 2.0)
    result = StaticSolver(model).load_control(n_steps=6)
    assert result.converged
    assert result.positions[tip] == pytest.approx([50.0, 0.0, 5.0], abs=1e-8)
    assert result.positions[1] == pytest.approx([0.0, 0.0, 5.0], abs=1e-8)  # the tied wire root
    assert np.allclose(result.rotations[tip], rotation_exp(np.array([np.pi / 2.0, 0.0, 0.0])), atol=1e-8)
    assert np.abs(result.max_fibre_strain).max() < 1e-10
    assert np.abs(result.reactions).max() < 1e-8


def test_rigid_tie_to_a_fixed_hub_clamps_the_wire():
    model, hub, tip, ei = hub_with_wire()
    model.fix(hub)
    load = 1e-5 * ei / 50.0**2
    model.add_load(tip, "uz", load)
    result = StaticSolver(model).load_control(n_steps=1)
    assert result.displacements[tip, 2] == pytest.approx(load * 50.0**3 / (3.0 * ei), rel=0.005)
    # the hub reacts the force and its moment about the hub centre (the wire root is 5 mm off-axis)
    assert result.reactions[hub, :3] == pytest.approx([0.0, 0.0, -load], abs=1e-9 * load)
    assert result.reactions[hub, 3:] == pytest.approx([-5.0 * load, 50.0 * load, 0.0], rel=1e-3, abs=1e-9 * load)


def test_moments_on_a_free_hub_are_carried_through_the_tie():
    model, hub, tip, ei = hub_with_wire()
    model.fix(hub, ("ux", "uy", "uz"))  # hub pinned at its centre, free to rotate
    model.fix(tip)  # far end of the wire clamped
    applied = np.array([0.0, 2.0, 1.0]) * ei / 50.0
    for dof, value in zip(("rx", "ry", "rz"), applied, strict=True):
        model.add_load(hub, dof, value)
    result = StaticSolver(model).load_control(n_steps=10)
    assert result.converged
    assert result.path.iterations[1:].max() <= 6  # the tie's geometric stiffness keeps Newton quadratic
    reaction_force, reaction_moment = result.reactions[tip, :3], result.reactions[tip, 3:]
    assert result.reactions[hub, :3] + reaction_force == pytest.approx(np.zeros(3), abs=1e-8)
    moment_about_hub = applied + reaction_moment + np.cross(result.positions[tip], reaction_force)
    assert moment_about_hub == pytest.approx(np.zeros(3), abs=1e-6 * np.abs(applied).max())


# ----------------------------------------------------------------- units
def test_scaled_cantilever_gives_scaled_answer():
    base, ei = cantilever(100.0, n_elements=20, diameter=1.0, modulus=E_NITINOL)
    scaled, ei_scaled = cantilever(1000.0, n_elements=20, diameter=10.0, modulus=E_NITINOL / 100.0)
    assert ei_scaled == pytest.approx(100.0 * ei)
    p = 2.0 * ei / 100.0**2  # PL²/EI = 2 in both: L ×10, EI ×100 → same P
    base.add_load(base.n_nodes - 1, "uy", -p)
    scaled.add_load(scaled.n_nodes - 1, "uy", -p)
    r1 = StaticSolver(base).load_control(8)
    r2 = StaticSolver(scaled).load_control(8)
    assert np.allclose(r2.displacements[:, :3], 10.0 * r1.displacements[:, :3], rtol=1e-6, atol=1e-9)
    assert np.allclose(r2.displacements[:, 3:], r1.displacements[:, 3:], rtol=1e-6, atol=1e-9)
    assert -r1.displacements[-1, 1] / 100.0 == pytest.approx(0.49346, rel=0.01)
    # bending moment at the root ×10 (same P, ten times the lever arm)
    assert r2.moment_z[0, 0] == pytest.approx(10.0 * r1.moment_z[0, 0], rel=1e-6)


# ----------------------------------------------------------------- fibre plasticity
@dataclass(frozen=True)
class BilinearPlastic:
    """Bilinear law with linear kinematic hardening (H ≪ E: nearly elastic–perfectly plastic)."""

    name: str = "bilinear"
    youngs_modulus_mpa: float = 200000.0
    yield_stress_mpa: float = 250.0
    hardening_mpa: float = 20.0
    poisson: float = 0.3

    @property
    def elastic_modulus_mpa(self) -> float:
        return self.youngs_modulus_mpa

    @property
    def poisson_ratio(self) -> float:
        return self.poisson

    def initial_state(self, n_fibres: int) -> dict[str, np.ndarray]:
        return {"plastic_strain": np.zeros(n_fibres)}

    def response(self, strain: np.ndarray, committed: dict[str, np.ndarray]) -> FibreResponse:
        e, h, sy = self.youngs_modulus_mpa, self.hardening_mpa, self.yield_stress_mpa
        ep = committed["plastic_strain"]
        trial = e * (strain - ep)
        over = np.abs(trial - h * ep) - sy
        yielding = over > 0
        dep = np.where(yielding, over / (e + h) * np.sign(trial - h * ep), 0.0)
        ep_new = ep + dep
        tangent = np.where(yielding, e * h / (e + h), e)
        return FibreResponse(e * (strain - ep_new), tangent, {"plastic_strain": ep_new})


@dataclass
class RecordingLaw:
    """Wraps a law and records the identity of every committed state it is handed."""

    law: BilinearPlastic
    name: str = "recording"

    def __post_init__(self) -> None:
        self.seen: dict[int, np.ndarray] = {}  # keeps the arrays alive so that ids are not reused

    @property
    def elastic_modulus_mpa(self) -> float:
        return self.law.elastic_modulus_mpa

    @property
    def poisson_ratio(self) -> float:
        return self.law.poisson_ratio

    def initial_state(self, n_fibres: int) -> dict[str, np.ndarray]:
        return self.law.initial_state(n_fibres)

    def response(self, strain: np.ndarray, committed: dict[str, np.ndarray]) -> FibreResponse:
        self.seen[id(committed["plastic_strain"])] = committed["plastic_strain"]
        return self.law.response(strain, committed)


def plastic_cantilever(material, length: float = 50.0, n_elements: int = 5) -> tuple[BeamModel, float, float, float]:
    """Rectangular strip (b = 2, h = 1) in uniform bending about local y; returns model, EI, M_p, κ_yield."""
    b, h = 2.0, 1.0
    section = rectangular_section(b, h, n_width=2, n_thickness=16)
    model = BeamModel()
    nodes = model.add_nodes(np.column_stack([np.linspace(0.0, length, n_elements + 1), np.zeros((n_elements + 1, 2))]))
    model.add_polyline(list(nodes), section, material, reference=(0.0, 0.0, 1.0))  # local z = global z
    model.fix(0)
    model.add_load(int(nodes[-1]), "ry", 1.0)  # λ is the end moment in N·mm
    law = material if isinstance(material, BilinearPlastic) else material.law
    e, sy = law.youngs_modulus_mpa, law.yield_stress_mpa
    return model, e * section.fibre_i_y, sy * b * h**2 / 4.0, 2.0 * sy / (e * h)


def test_fully_plastic_moment_and_elastic_unloading():
    length = 50.0
    law = BilinearPlastic()
    model, ei, m_plastic, kappa_yield = plastic_cantilever(law, length)
    tip = model.n_nodes - 1
    solver = StaticSolver(model)
    rotation = 20.0 * kappa_yield * length  # uniform curvature 20 κ_y
    loaded = solver.displacement_control(tip, "ry", rotation, n_steps=40)
    assert loaded.converged
    assert loaded.load_factor == pytest.approx(m_plastic, rel=0.02)
    assert loaded.load_factor < 1.01 * m_plastic
    print(f"\nM(20 κ_y) / M_p = {loaded.load_factor / m_plastic:.4f}")
    # moment–curvature of the fibres (exact for this discretisation): M at first yield = (2/3) M_p
    first = int(np.argmax(np.abs(loaded.path.displacements[:, tip, 4]) >= kappa_yield * length))
    assert loaded.path.load_factor[first] == pytest.approx(2.0 / 3.0 * m_plastic, rel=0.01)
    # unload to zero moment: elastic springback M_max L / EI leaves the residual rotation
    m_max = loaded.load_factor
    unloaded = solver.load_control(n_steps=4, load_factor=0.0)
    assert unloaded.converged
    assert unloaded.displacements[tip, 4] == pytest.approx(rotation - m_max * length / ei, rel=1e-6)


def test_states_are_committed_only_at_converged_steps():
    length = 50.0
    reference_model, _, m_plastic, kappa_yield = plastic_cantilever(BilinearPlastic(), length)
    tip = reference_model.n_nodes - 1
    rotation = 10.0 * kappa_yield * length
    smooth = StaticSolver(reference_model).displacement_control(tip, "ry", rotation, n_steps=40)

    recording = RecordingLaw(BilinearPlastic())
    model, *_ = plastic_cantilever(recording, length)
    forced = StaticSolver(model, SolverSettings(max_iterations=3)).displacement_control(tip, "ry", rotation, n_steps=1)
    assert forced.converged
    assert forced.n_cutbacks > 0  # the single step failed at least once and was discarded
    # path-independent monotonic loading: same moment whether or not failed iterations happened
    assert forced.load_factor == pytest.approx(smooth.load_factor, rel=1e-6)
    # the law only ever saw the virgin state and the states of converged steps
    n_converged = len(forced.path.load_factor) - 1
    assert 2 <= len(recording.seen) <= n_converged + 1
