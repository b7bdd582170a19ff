"""Crimping a filter into its delivery sheath and releasing it again (issue 5).

Units: mm, N, MPa (N/mm²), rad; temperature °C. The device frame is the design's: axis +z, apex at
the origin, free (shape-set) configuration.

Procedure (:func:`crimp_and_release`):

1. The design becomes a beam model (:func:`~ivccommon.placement.device_model.beam_model_from_design`,
   at ``temperature_c``, body temperature by default). The master node of the rigid part holding the
   apex (the sleeve or hub) is held: all six dofs fixed. Every other node is free.
2. A rigid cylindrical **sheath**, coaxial with the device axis, acts on every free wire node (not
   on hub/sleeve nodes, which the held part carries) through a penalty contact
   (:class:`SheathContact`): a node whose outer surface lies outside the sheath, penetration
   p = r + a − R > 0 (r the node's distance from the axis, a its section's radial half size — the
   wire radius, half a strut's thickness), gets the radial inward force k·p, and the consistent
   tangent k·(e_r e_rᵀ + p/r (I − e_r e_rᵀ)) in the x–y plane (the second part from the turning
   radial direction). The contact is **frictionless**: no axial or circumferential force, so the
   legs slide axially and the filter elongates freely as it is crimped.
3. Crimp: the sheath's inner radius R goes in ``steps`` equal decrements from just outside the free
   outer radius (max r + a of the free shape plus 0.05 mm) to ``sheath_diameter_mm / 2``, so the
   wires' outer surfaces end inside the sheath (their centrelines inside R − a).
4. Release: R grows back in ``release_steps`` equal increments to its start value, beyond the free
   radius; the wires spring back. The return error is the largest distance of a node from its free
   position after the release.

Each radius is one static equilibrium, solved by :class:`~ivccommon.placement.solver.StaticSolver`
(Newton–Raphson, ``load_control`` with no loads: only the sheath's radius changes between calls).
Predictor: in the first Newton iteration after a radius change the nodes that were in contact at the
last converged state follow the sheath (the contact acts on them as a two-sided spring once), so the
wires are carried with the sheath instead of being released or kicked; the later iterations use the
exact one-sided law. A radius change that does not converge is halved (up to ``max_cutbacks``
times) and the full change taken again once a half step converged; material states are committed
only at converged radii (path-dependent superelasticity is followed step by step).

Penalty stiffness: k = ``penalty_factor`` × min over members of E·I/ℓ³ (E the material's initial
modulus, I the smaller second moment of the section, ℓ the member's median element length), i.e.
a contact spring ``penalty_factor`` times stiffer than the bending stiffness of one element; the
largest penetration over all converged states is reported (``max_penetration_mm``; a few µm for the
catalog designs).

Prestrain: the largest |fibre strain| (axial plus bending, over every element's Gauss–Lobatto
points and fibres) at the fully crimped state — the strain the alloy must survive in the sheath
(docs/science.md §8: it should stay below ~6 %). For superelastic nitinol the largest martensite
fraction and the share of transformed fibres at the crimped state are reported too.

Reuse (virtual placement, :mod:`ivccommon.placement.deploy`): :func:`drive_parameter` is the generic
continuation above — any parameter of the external forces (the sheath radius, a moving vessel wall, a
holding spring) driven between single-step ``load_control`` calls with the predictor armed and halving
cutbacks, and, where halving cannot help (the equilibrium jumps), damped solves settling to the undamped
equilibrium (:class:`ViscousDamping`); :class:`SheathedDevice` (made by :func:`sheathe`) bundles a
design's beam model, the sheath and the solver so that a caller may set its own supports and add its
own external forces (wall contact) before crimping and releasing; :func:`crimped_figures` gives the
prestrain figures.

Assumptions and limits: rigid, frictionless, coaxial sheath with the radius changing uniformly along
the whole device (not a sheath advancing from the apex); quasi-static; isothermal at ``temperature_c``;
no wire–wire contact (wires may pass through each other and through the axis: the hooked leg ends
of ``g2x-like`` fold across the axis to the opposite side of the sheath); hubs and sleeves rigid and
held; Euler–Bernoulli beams with elastic torsion.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import sparse

from ivccommon.devices.model import FilterDesign
from ivccommon.errors import InvalidInputError, IvcError
from ivccommon.placement.device_model import DeviceBeamModel, beam_model_from_design
from ivccommon.placement.solver import SolverResult, SolverSettings, StaticSolver
from ivccommon.progress import ProgressCallback

SHEATH_MARGIN_MM = 0.05  # the sheath starts (and ends) this far outside the free outer radius
PRESTRAIN_LIMIT = 0.06  # docs/science.md §8: the prestrain from sheathing should stay below ~6 %
DEFAULT_PENALTY_FACTOR = 100.0
DAMPED_MAX_SOLVES = 200  # damped solves allowed for one change
DAMPED_EASY_ITERATIONS = 4  # a damped solve this easy halves the damping
DAMPED_SLOW_SHARE = 0.2  # damped motion slowed to this share of its fastest: the undamped equilibrium is tried
DAMPED_TRIAL_EVERY = 3  # ... not more often than every this many damped solves
DAMPED_TRIAL_ITERATIONS = 10  # Newton iterations allowed to such an undamped trial
DAMPED_BELOW_SHARE = 1.0 / 32.0  # failed changes at most this share of the whole ...
DAMPED_AFTER_FAILURES = 3  # ... this many times in one drive: the continuation crawls, damped solves take the change
REGROW_AFTER = 2  # after a halving, this many converged changes before the change may double again
_AXIS_MIN_MM = 1e-9  # nodes this close to the axis have no radial direction (and are never in contact)


class CrimpError(IvcError):
    """Crimping or releasing a design found no equilibrium (the message says where and what to try)."""


@dataclass(eq=False)
class SheathContact:
    """A rigid frictionless cylinder of inner radius ``radius`` (mm) around the z axis, as an external force.

    Follows the :class:`~ivccommon.placement.solver.ExternalForce` protocol. ``nodes`` are the beam
    nodes it acts on, ``half_size`` (same length, mm) their sections' radial half sizes (the node's
    outer surface is at r + a), ``stiffness`` the penalty k (N/mm), ``n_nodes`` the model's node count.

    :meth:`set_radius` with the converged positions arms the predictor: the next evaluation (the
    solver's first, at the start of an analysis) treats the nodes then in contact as two-sided springs
    to the new radius and ignores the others, unless no node was in contact; every later evaluation is
    the exact one-sided law.
    """

    n_nodes: int
    nodes: np.ndarray
    half_size: np.ndarray
    stiffness: float
    radius: float
    _glued: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.nodes = np.asarray(self.nodes, dtype=int).reshape(-1)
        self.half_size = np.broadcast_to(np.asarray(self.half_size, dtype=float), self.nodes.shape).copy()
        if not self.stiffness > 0:
            raise InvalidInputError(f"sheath penalty stiffness must be > 0 N/mm, got {self.stiffness}")

    def penetration(self, positions: np.ndarray) -> np.ndarray:
        """p = r + a − R (mm) of every contact node at ``positions`` (n, 3); positive inside the sheath wall."""
        p = np.asarray(positions, dtype=float)[self.nodes]
        return np.hypot(p[:, 0], p[:, 1]) + self.half_size - self.radius

    def set_radius(self, radius: float, positions: np.ndarray | None = None) -> None:
        """Move the sheath to ``radius`` (mm); with the current (converged) ``positions``, arm the predictor."""
        self._glued = None if positions is None else self.penetration(positions) > 0.0
        if self._glued is not None and not self._glued.any():
            self._glued = None
        self.radius = float(radius)

    def __call__(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, sparse.csr_matrix]:
        p = np.asarray(positions, dtype=float)[self.nodes]
        r = np.hypot(p[:, 0], p[:, 1])
        gap = r + self.half_size - self.radius
        if self._glued is not None:
            active = self._glued & (r > _AXIS_MIN_MM)
            self._glued = None
        else:
            active = (gap > 0.0) & (r > _AXIS_MIN_MM)
        nodes, gap, r = self.nodes[active], gap[active], r[active]
        radial = p[active, :2] / r[:, None]
        force = np.zeros((self.n_nodes, 6))
        force[nodes, :2] = -self.stiffness * gap[:, None] * radial
        outer = radial[:, :, None] * radial[:, None, :]
        block = self.stiffness * (outer + (gap / r)[:, None, None] * (np.eye(2) - outer))
        base = 6 * nodes[:, None, None]
        rows = np.broadcast_to(base + np.arange(2)[None, :, None], block.shape)
        cols = np.broadcast_to(base + np.arange(2)[None, None, :], block.shape)
        n_dof = 6 * self.n_nodes
        stiffness = sparse.csr_matrix((block.ravel(), (rows.ravel(), cols.ravel())), shape=(n_dof, n_dof))
        return force, stiffness


@dataclass
class CrimpResult:
    """Outcome of :func:`crimp_and_release` (mm, N, strain dimensionless, s).

    ``prestrain`` is the largest |fibre strain| at the fully crimped state (``prestrain_by_member``
    per member); ``strain_history`` has one entry per converged sheath radius (phase, sheath
    diameter, largest fibre strain, largest penetration, contact nodes, Newton iterations).
    ``crimped_max_radius_mm`` is the largest centreline distance of a wire node from the axis when
    crimped (``crimped_outer_radius_mm`` adds the section's half size); ``return_error_mm`` the
    largest distance of a node from its free position after release (``return_error_fraction`` of
    the design's length). ``warnings``: a prestrain above ~6 % (docs/science.md §8), members of a
    linear elastic alloy strained beyond its elastic limit σ_y/E (the law does not yield, so their
    return is optimistic). The position arrays are per beam node (see ``device.node_index``).
    """

    design: str
    materials: dict[str, str]
    temperature_c: float
    sheath_diameter_mm: float
    crimp_steps: int
    release_steps: int
    penalty_stiffness_n_per_mm: float
    prestrain: float
    prestrain_member: str
    prestrain_by_member: dict[str, float]
    max_martensite_fraction: float | None
    transformed_fibre_share: float | None
    crimped_max_radius_mm: float
    crimped_outer_radius_mm: float
    free_length_mm: float
    crimped_length_mm: float
    max_penetration_mm: float
    crimped_max_penetration_mm: float
    return_error_mm: float
    return_error_fraction: float
    released_max_fibre_strain: float
    newton_iterations: int
    converged_steps: int
    cutbacks: int
    wall_seconds: float
    n_elements: int
    n_dofs: int
    strain_history: list[dict[str, Any]]
    warnings: list[str]
    free_positions: np.ndarray = field(repr=False)
    crimped_positions: np.ndarray = field(repr=False)
    released_positions: np.ndarray = field(repr=False)
    device: DeviceBeamModel = field(repr=False)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready summary (no position arrays; the history is kept)."""

        def rounded(value: float | None, digits: int = 6) -> float | None:
            return None if value is None else round(float(value), digits)

        return {
            "design": self.design,
            "materials": self.materials,
            "temperature_c": self.temperature_c,
            "sheath_diameter_mm": self.sheath_diameter_mm,
            "crimp_steps": self.crimp_steps,
            "release_steps": self.release_steps,
            "penalty_stiffness_n_per_mm": rounded(self.penalty_stiffness_n_per_mm, 4),
            "prestrain": rounded(self.prestrain),
            "prestrain_percent": rounded(100.0 * self.prestrain, 4),
            "prestrain_member": self.prestrain_member,
            "prestrain_by_member": {k: rounded(v) for k, v in self.prestrain_by_member.items()},
            "max_martensite_fraction": rounded(self.max_martensite_fraction),
            "transformed_fibre_share": rounded(self.transformed_fibre_share),
            "crimped_max_radius_mm": rounded(self.crimped_max_radius_mm),
            "crimped_outer_radius_mm": rounded(self.crimped_outer_radius_mm),
            "free_length_mm": rounded(self.free_length_mm),
            "crimped_length_mm": rounded(self.crimped_length_mm),
            "max_penetration_mm": rounded(self.max_penetration_mm, 8),
            "crimped_max_penetration_mm": rounded(self.crimped_max_penetration_mm, 8),
            "return_error_mm": float(f"{self.return_error_mm:.6g}"),
            "return_error_fraction": float(f"{self.return_error_fraction:.6g}"),
            "released_max_fibre_strain": float(f"{self.released_max_fibre_strain:.6g}"),
            "newton_iterations": self.newton_iterations,
            "converged_steps": self.converged_steps,
            "cutbacks": self.cutbacks,
            "wall_seconds": rounded(self.wall_seconds, 3),
            "n_elements": self.n_elements,
            "n_dofs": self.n_dofs,
            "warnings": self.warnings,
            "strain_history": self.strain_history,
        }


def penalty_stiffness(device: DeviceBeamModel, factor: float = DEFAULT_PENALTY_FACTOR) -> float:
    """k = ``factor`` × min over members of E·I/ℓ³ (N/mm), ℓ the member's median element length."""
    x = device.model.coordinates
    values = []
    for name, nodes in device.member_nodes.items():
        lengths = np.linalg.norm(np.diff(x[nodes], axis=0), axis=1)
        section = device.member_sections[name]
        ei = device.member_materials[name].elastic_modulus_mpa * min(section.i_y_mm4, section.i_z_mm4)
        values.append(ei / float(np.median(lengths)) ** 3)
    return float(factor * min(values))


def _strain_warnings(device: DeviceBeamModel, prestrain: float, by_member: dict[str, float]) -> list[str]:
    """Readable findings on the crimped strains (prestrain limit, elastic limits of linear elastic alloys)."""
    found = []
    if prestrain > PRESTRAIN_LIMIT:
        found.append(
            f"prestrain {100 * prestrain:.2f} % exceeds the ~{100 * PRESTRAIN_LIMIT:g} % limit for sheathing "
            "(docs/science.md §8)"
        )
    beyond: dict[str, list[str]] = {}
    limits: dict[str, float] = {}
    for member, strain in by_member.items():
        material = device.member_materials[member]
        yield_mpa = getattr(material, "yield_strength_mpa", None)
        if yield_mpa:
            limits[material.name] = yield_mpa / material.elastic_modulus_mpa
            if strain > limits[material.name]:
                beyond.setdefault(material.name, []).append(member)
    for name, members in beyond.items():
        worst = max(by_member[m] for m in members)
        listed = ", ".join(members[:4]) + (f" and {len(members) - 4} more" if len(members) > 4 else "")
        found.append(
            f"{listed} ({name}) strained up to {100 * worst:.2f} %, beyond the elastic limit σ_y/E = "
            f"{100 * limits[name]:.3f} %: the linear elastic law does not yield, the return to the free shape is "
            "optimistic"
        )
    return found


def _martensite(solver: StaticSolver) -> tuple[float | None, float | None]:
    """Largest martensite fraction and share of fibres with ξ > 0 over the superelastic groups (None if none)."""
    # the solver keeps the committed fibre states per element group (no public accessor yet)
    states = getattr(solver, "_states", None) or []
    xi = [np.asarray(s["xi"]).ravel() for s in states if "xi" in s]
    if not xi:
        return None, None
    values = np.concatenate(xi)
    return float(values.max()), float(np.mean(values > 1e-12))


@dataclass
class ContinuationStats:
    """Counts kept by :func:`drive_parameter` over the calls it is given to (Newton iterations, steps, cutbacks)."""

    iterations: int = 0
    steps: int = 0
    cutbacks: int = 0
    damped: int = 0  # changes taken by damped solves


@dataclass(eq=False)
class ViscousDamping:
    """Pseudo-viscous damping of every node's translation towards a reference state (an external force).

    Force −c (x − x_ref) on each node's translation, tangent c·I (N/mm per node). Added to the
    equilibrium, it makes each solve a proximal step, x = argmin E(x) + ½ c |x − x_ref|²: the tangent
    stays positive definite where the filter has a soft or unstable mode (a frictionless filter sliding
    sideways on the wall, a basket snapping through once the sheath lets it go), and a move the
    undamped Newton method cannot make in one step is made in several. ``coefficient`` 0 switches it
    off; with the reference updated after every converged solve, the damped solves converge to the
    undamped equilibrium (:meth:`settle`, which starts at ``initial`` N/mm per node).
    """

    n_nodes: int
    initial: float
    coefficient: float = 0.0
    reference: np.ndarray | None = None

    def __call__(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, sparse.csr_matrix]:
        n_dof = 6 * self.n_nodes
        force = np.zeros((self.n_nodes, 6))
        if self.coefficient == 0.0 or self.reference is None:
            return force, sparse.csr_matrix((n_dof, n_dof))
        force[:, :3] = -self.coefficient * (positions - self.reference)
        dofs = (6 * np.arange(self.n_nodes)[:, None] + np.arange(3)[None, :]).ravel()
        values = np.full(len(dofs), self.coefficient)
        return force, sparse.csr_matrix((values, (dofs, dofs)), shape=(n_dof, n_dof))

    def settle(
        self,
        solver: StaticSolver,
        rearm: Callable[[np.ndarray], None],
        *,
        max_solves: int = DAMPED_MAX_SOLVES,
    ) -> tuple[SolverResult | None, int, str]:
        """Damped solves at the current parameter until the undamped equilibrium is reached.

        Starting at ``initial`` (N/mm per node), each converged solve moves the reference to its
        result; the coefficient halves after an easy solve (≤ ``DAMPED_EASY_ITERATIONS`` Newton
        iterations) and quadruples after a failed one. Once the motion has slowed to
        ``DAMPED_SLOW_SHARE`` of its fastest, an undamped solve of at most ``DAMPED_TRIAL_ITERATIONS``
        iterations is tried (not more often than every ``DAMPED_TRIAL_EVERY`` solves); its result ends
        the settling. ``rearm(positions)`` re-arms the contacts' predictors before each solve. Returns
        (the undamped result or None, the Newton iterations spent, the last solver message); the
        damping is off again on return.
        """
        iterations, message, fastest, since_trial = 0, "", 0.0, 0
        settings = solver.settings
        self.coefficient = float(self.initial)
        self.reference = solver.positions.copy()
        try:
            for _ in range(max_solves):
                rearm(solver.positions)
                result = solver.load_control(n_steps=1, load_factor=solver.load_factor)
                message = result.message
                if not result.converged:
                    self.coefficient *= 4.0
                    continue
                spent = int(result.path.iterations[-1])
                iterations += spent
                moved = float(np.linalg.norm(result.positions - self.reference, axis=1).max(initial=0.0))
                self.reference = result.positions.copy()
                fastest, since_trial = max(fastest, moved), since_trial + 1
                if spent <= DAMPED_EASY_ITERATIONS:
                    self.coefficient *= 0.5
                if moved > DAMPED_SLOW_SHARE * fastest or since_trial < DAMPED_TRIAL_EVERY:
                    continue
                damped, since_trial = self.coefficient, 0
                self.coefficient = 0.0
                solver.settings = replace(settings, max_iterations=DAMPED_TRIAL_ITERATIONS)
                rearm(solver.positions)
                result = solver.load_control(n_steps=1, load_factor=solver.load_factor)
                solver.settings = settings
                message = result.message
                if result.converged:
                    return result, iterations + int(result.path.iterations[-1]), message
                self.coefficient = damped
            return None, iterations, message
        finally:
            self.coefficient = 0.0
            solver.settings = settings


def drive_parameter(
    solver: StaticSolver,
    apply: Callable[[float, np.ndarray | None], None],
    current: float,
    target: float,
    *,
    max_cutbacks: int,
    failure: Callable[[float, float, int, str], str],
    on_converged: Callable[[float, float, SolverResult], None] | None = None,
    stats: ContinuationStats | None = None,
    error: type[IvcError] = CrimpError,
    damping: ViscousDamping | None = None,
    damped_max_solves: int = DAMPED_MAX_SOLVES,
    stop_short: bool = False,
) -> SolverResult:
    """Take a parameter of the external forces from ``current`` to ``target``: one equilibrium per change.

    ``apply(value, positions)`` sets the parameter (a sheath radius, a wall position…); with the
    converged ``positions`` (n, 3) it also arms the external forces' predictor, with ``None`` it only
    restores the value (after a failed change, the solver having restored its own state). Each change
    is one single-step :meth:`StaticSolver.load_control` at the current load factor. A change that
    does not converge is halved, up to ``max_cutbacks`` times in a row, then ``error`` is raised with
    ``failure(trial, current, cutbacks, solver_message)``; converged changes let it grow
    again (never past ``target``). ``on_converged(previous, value, result)`` is called after
    every converged change; ``stats`` accumulates iterations, steps and cutbacks. Returns the result
    at ``target``. After a halving the change doubles again only after ``REGROW_AFTER`` converged
    changes: a change that failed once mostly fails again, and a failed change costs the solver's
    whole iteration budget where a converged one costs a few iterations.

    With ``damping`` (a :class:`ViscousDamping` in the solver's model), a change is taken by damped
    solves (:meth:`ViscousDamping.settle`) after ``max_cutbacks`` halvings, or once changes of at most
    ``DAMPED_BELOW_SHARE`` of the whole have failed ``DAMPED_AFTER_FAILURES`` times: where the
    equilibrium jumps (a snap-through, a filter sliding on the wall), halving does not help, the
    changes that converge shrink towards the jump and the continuation crawls; letting the filter move
    there in several damped solves does. Where the equilibrium is nearly neutral (a frictionless
    filter's tilt), damped solves may settle on another equilibrium than the continuation would have
    reached. A settling that has not reached the undamped equilibrium in ``damped_max_solves`` solves
    fails the change, which is then halved.

    With ``stop_short``, a change still failing after ``max_cutbacks`` halvings ends the drive at the last converged
    value instead of raising, when one converged (the parameter and the solver are already back there; the caller
    learns the value from its last ``apply``), and returns that result.
    """
    h = target - current
    small = abs(h) * DAMPED_BELOW_SHARE
    failures, regrow, small_failures = 0, 0, 0
    last: SolverResult | None = None
    while True:
        trial = target if abs(target - current - h) <= 1e-12 * max(1.0, abs(target)) else current + h
        apply(trial, solver.positions)
        result = solver.load_control(n_steps=1, load_factor=solver.load_factor)
        small_failures += int(not result.converged and abs(h) <= small)
        if not result.converged and damping is not None and (
                failures == max_cutbacks or small_failures >= DAMPED_AFTER_FAILURES):
            small_failures = 0
            settled, spent, message = damping.settle(solver, lambda x, value=trial: apply(value, x),
                                                     max_solves=damped_max_solves)
            if stats is not None:
                stats.iterations += spent
                stats.damped += 1
            result = settled if settled is not None else replace(result, message=f"{result.message}; damped: {message}")
        if not result.converged:
            apply(current, None)
            failures += 1
            if stats is not None:
                stats.cutbacks += 1
            if failures > max_cutbacks:
                if stop_short and last is not None:
                    return last
                raise error(failure(trial, current, failures - 1, result.message))
            h *= 0.5
            regrow = REGROW_AFTER
            continue
        failures = 0
        if stats is not None:
            stats.iterations += int(result.path.iterations[-1])
            stats.steps += 1
        if on_converged is not None:
            on_converged(current, trial, result)
        current, last = trial, result
        if trial == target:
            return result
        growth = 1.0 if regrow > 0 else 2.0
        regrow = max(regrow - 1, 0)
        h = float(np.sign(h)) * min(growth * abs(h), abs(target - current))


def check_sheath_fit(design: FilterDesign, sheath_diameter_mm: float) -> float:
    """The sheath's inner radius (mm) after checking that the diameter is valid and the rigid parts fit."""
    if not (np.isfinite(sheath_diameter_mm) and sheath_diameter_mm > 0):
        raise InvalidInputError(f"sheath_diameter_mm must be a positive number of mm, got {sheath_diameter_mm}")
    sheath_radius = 0.5 * float(sheath_diameter_mm)
    for part in design.rigid_parts:
        if part.radius_mm > sheath_radius:
            raise InvalidInputError(
                f"design {design.name!r}: rigid part {part.name!r} (radius {part.radius_mm:g} mm) does not fit a "
                f"sheath of {sheath_diameter_mm:g} mm inner diameter"
            )
    return sheath_radius


@dataclass(eq=False)
class SheathedDevice:
    """A design's beam model in a coaxial sheath with its solver: the crimp/release machinery, reusable.

    Made by :func:`sheathe`. :meth:`move_sheath` drives the sheath radius (mm) to a value through
    :func:`drive_parameter`, recording one ``history`` entry per converged radius (as in
    :attr:`CrimpResult.strain_history`); :meth:`crimp` and :meth:`release` take equal radius steps
    between the open radius and the sheath radius. Other external forces (wall contact) may be added
    to ``device.model`` at any time; supports must be set before :func:`sheathe` builds the solver.
    With ``damping`` (in ``device.model``), sheath moves that halving cannot take are taken by damped
    solves (see :func:`drive_parameter`).
    """

    design: FilterDesign
    device: DeviceBeamModel
    solver: StaticSolver
    sheath: SheathContact
    sheath_radius: float
    open_radius: float
    stiffness: float
    max_cutbacks: int
    history: list[dict[str, Any]] = field(default_factory=list)
    stats: ContinuationStats = field(default_factory=ContinuationStats)
    max_penetration: float = 0.0
    damping: ViscousDamping | None = None

    @property
    def contact_nodes(self) -> np.ndarray:
        return self.sheath.nodes

    def move_sheath(
        self, radius: float, phase: str, on_step: Callable[[float, float, SolverResult], None] | None = None
    ) -> SolverResult:
        """Move the sheath to ``radius`` (mm) in halving substeps; ``on_step(previous, radius, result)`` after each."""

        def apply(value: float, positions: np.ndarray | None) -> None:
            self.sheath.set_radius(value, positions)

        def failure(trial: float, current: float, cutbacks: int, message: str) -> str:
            return (
                f"{phase} {self.design.name!r}: no equilibrium at sheath diameter {2 * trial:.4g} mm (from "
                f"{2 * current:.4g} mm) after {cutbacks} cutbacks ({message}); try more steps or another "
                "penalty_factor"
            )

        def converged(previous: float, value: float, result: SolverResult) -> None:
            penetration = self.sheath.penetration(result.positions)
            max_pen = float(penetration.max(initial=0.0))
            self.max_penetration = max(self.max_penetration, max_pen)
            self.history.append(
                {
                    "phase": phase,
                    "sheath_diameter_mm": round(2.0 * value, 6),
                    "max_fibre_strain": round(float(result.max_fibre_strain.max()), 8),
                    "max_penetration_mm": round(max(max_pen, 0.0), 8),
                    "contact_nodes": int(np.count_nonzero(penetration > 0)),
                    "iterations": int(result.path.iterations[-1]),
                }
            )
            if on_step is not None:
                on_step(previous, value, result)

        return drive_parameter(
            self.solver,
            apply,
            self.sheath.radius,
            float(radius),
            max_cutbacks=self.max_cutbacks,
            failure=failure,
            on_converged=converged,
            stats=self.stats,
            damping=self.damping,
        )

    def crimp(self, steps: int, on_step: Callable[[float, float, SolverResult], None] | None = None) -> SolverResult:
        """Close the sheath in ``steps`` equal decrements from its current radius to ``sheath_radius``."""
        result = None
        for radius in np.linspace(self.sheath.radius, self.sheath_radius, steps + 1)[1:]:
            result = self.move_sheath(float(radius), "crimp", on_step)
        return result

    def release(
        self,
        steps: int,
        on_step: Callable[[float, float, SolverResult], None] | None = None,
        to_radius: float | None = None,
    ) -> SolverResult:
        """Open the sheath in ``steps`` equal increments to ``to_radius`` (default the open radius)."""
        end = self.open_radius if to_radius is None else float(to_radius)
        result = None
        for radius in np.linspace(self.sheath.radius, end, steps + 1)[1:]:
            result = self.move_sheath(float(radius), "release", on_step)
        return result


def sheathe(
    design: FilterDesign,
    *,
    sheath_diameter_mm: float = 3.0,
    temperature_c: float = 37.0,
    penalty_factor: float = DEFAULT_PENALTY_FACTOR,
    max_cutbacks: int = 8,
    max_iterations: int = 20,
    subdivide: int = 1,
    supports: Callable[[DeviceBeamModel], None] | None = None,
    externals: tuple = (),
    line_search_trigger: float = math.inf,
    backtrack_after: int | None = None,
) -> SheathedDevice:
    """The beam model of ``design`` (free shape) in an open sheath, ready to crimp (see the module doc).

    ``supports(device)`` sets the supports (default: the primary master's six dofs fixed);
    ``externals`` are further :class:`~ivccommon.placement.solver.ExternalForce` providers;
    ``line_search_trigger`` and ``backtrack_after`` are the solver's (see
    :class:`~ivccommon.placement.solver.SolverSettings`: a finite trigger, e.g. 10, backtracks Newton
    steps that overshoot, as when a soft wire loses a stiff contact). The sheath starts open,
    ``SHEATH_MARGIN_MM`` outside the free outer radius.
    """
    if not penalty_factor > 0:
        raise InvalidInputError(f"penalty_factor must be > 0, got {penalty_factor}")
    sheath_radius = check_sheath_fit(design, sheath_diameter_mm)
    device = beam_model_from_design(design, temperature_c=temperature_c, subdivide=subdivide)
    model = device.model
    if supports is None:
        model.fix(device.primary_master)
    else:
        supports(device)
    contact_nodes = device.wire_nodes
    half_size = device.node_half_size[contact_nodes]
    if half_size.size and half_size.max() >= sheath_radius:
        raise InvalidInputError(
            f"design {design.name!r}: a section of {2 * half_size.max():g} mm does not fit a sheath of "
            f"{sheath_diameter_mm:g} mm inner diameter"
        )
    x_free = model.coordinates
    outer_free = np.hypot(x_free[contact_nodes, 0], x_free[contact_nodes, 1]) + half_size
    open_radius = max(float(outer_free.max(initial=0.0)), sheath_radius) + SHEATH_MARGIN_MM
    stiffness = penalty_stiffness(device, penalty_factor)
    sheath = SheathContact(model.n_nodes, contact_nodes, half_size, stiffness, open_radius)
    model.add_external(sheath)
    for provider in externals:
        model.add_external(provider)
    settings = SolverSettings(max_iterations=max_iterations, max_cutbacks=0, line_search_trigger=line_search_trigger,
                              backtrack_after=backtrack_after)
    solver = StaticSolver(model, settings)
    return SheathedDevice(design, device, solver, sheath, sheath_radius, open_radius, stiffness, int(max_cutbacks))


@dataclass(frozen=True)
class CrimpedFigures:
    """Strain figures of a crimped state (see :class:`CrimpResult`)."""

    prestrain: float
    prestrain_member: str
    prestrain_by_member: dict[str, float]
    max_martensite_fraction: float | None
    transformed_fibre_share: float | None
    crimped_max_radius_mm: float
    crimped_outer_radius_mm: float
    crimped_max_penetration_mm: float
    warnings: list[str]


def crimped_figures(sheathed: SheathedDevice, crimped: SolverResult) -> CrimpedFigures:
    """Prestrain (largest |fibre strain|), per member, martensite and radii of the crimped state ``crimped``."""
    device = sheathed.device
    xi_max, xi_share = _martensite(sheathed.solver)
    by_member = device.member_max_strain(crimped.max_fibre_strain)
    prestrain = float(crimped.max_fibre_strain.max())
    nodes = sheathed.contact_nodes
    radial = np.hypot(crimped.positions[nodes, 0], crimped.positions[nodes, 1])
    half_size = device.node_half_size[nodes]
    return CrimpedFigures(
        prestrain=prestrain,
        prestrain_member=max(by_member, key=by_member.get),
        prestrain_by_member=by_member,
        max_martensite_fraction=xi_max,
        transformed_fibre_share=xi_share,
        crimped_max_radius_mm=float(radial.max(initial=0.0)),
        crimped_outer_radius_mm=float((radial + half_size).max(initial=0.0)),
        crimped_max_penetration_mm=max(float(sheathed.sheath.penetration(crimped.positions).max(initial=0.0)), 0.0),
        warnings=_strain_warnings(device, prestrain, by_member),
    )


def crimp_and_release(
    design: FilterDesign,
    *,
    sheath_diameter_mm: float = 3.0,
    temperature_c: float = 37.0,
    steps: int = 40,
    release_steps: int | None = None,
    penalty_factor: float = DEFAULT_PENALTY_FACTOR,
    max_cutbacks: int = 8,
    max_iterations: int = 20,
    subdivide: int = 1,
    progress: ProgressCallback | None = None,
) -> CrimpResult:
    """Crimp ``design`` into a sheath of inner diameter ``sheath_diameter_mm`` and release it (see module doc).

    ``steps`` equal radius decrements crimp, ``release_steps`` (default ``steps``) equal increments
    release; ``penalty_factor`` sets the contact stiffness (see :func:`penalty_stiffness`); a radius
    change that does not converge within ``max_iterations`` Newton iterations is halved up to
    ``max_cutbacks`` times before :class:`CrimpError` is raised. ``subdivide`` elements per design
    segment refine the beam model (a mesh study). ``progress(fraction, message)`` is
    called after every converged radius.
    """
    start_time = time.perf_counter()
    release_steps = steps if release_steps is None else release_steps
    if steps < 1 or release_steps < 1:
        raise InvalidInputError(f"crimp needs steps >= 1 and release_steps >= 1, got {steps} and {release_steps}")
    sheathed = sheathe(
        design,
        sheath_diameter_mm=sheath_diameter_mm,
        temperature_c=temperature_c,
        penalty_factor=penalty_factor,
        max_cutbacks=max_cutbacks,
        max_iterations=max_iterations,
        subdivide=subdivide,
    )
    device = sheathed.device
    x_free = device.model.coordinates
    travel = 2.0 * (sheathed.open_radius - sheathed.sheath_radius)
    done = [0.0]

    def report(phase: str) -> Callable[[float, float, SolverResult], None]:
        def on_step(previous: float, radius: float, result: SolverResult) -> None:
            done[0] += abs(radius - previous)
            if progress is not None:
                progress(min(done[0] / travel, 1.0) if travel > 0 else 1.0, f"{phase}: sheath Ø {2 * radius:.3f} mm")

        return on_step

    crimped = sheathed.crimp(steps, report("crimp"))
    figures = crimped_figures(sheathed, crimped)
    released = sheathed.release(release_steps, report("release"))
    distance = np.linalg.norm(released.positions - x_free, axis=1)
    return_error = float(distance.max())

    def z_extent(x: np.ndarray) -> float:
        return float(x[:, 2].max() - x[:, 2].min())

    return CrimpResult(
        design=design.name,
        materials={name: m.name for name, m in device.materials.items()},
        temperature_c=float(temperature_c),
        sheath_diameter_mm=float(sheath_diameter_mm),
        crimp_steps=int(steps),
        release_steps=int(release_steps),
        penalty_stiffness_n_per_mm=sheathed.stiffness,
        prestrain=figures.prestrain,
        prestrain_member=figures.prestrain_member,
        prestrain_by_member=figures.prestrain_by_member,
        max_martensite_fraction=figures.max_martensite_fraction,
        transformed_fibre_share=figures.transformed_fibre_share,
        crimped_max_radius_mm=figures.crimped_max_radius_mm,
        crimped_outer_radius_mm=figures.crimped_outer_radius_mm,
        free_length_mm=z_extent(x_free),
        crimped_length_mm=z_extent(crimped.positions),
        max_penetration_mm=max(sheathed.max_penetration, 0.0),
        crimped_max_penetration_mm=figures.crimped_max_penetration_mm,
        return_error_mm=return_error,
        return_error_fraction=return_error / float(design.length_mm),
        released_max_fibre_strain=float(released.max_fibre_strain.max()),
        newton_iterations=int(sheathed.stats.iterations),
        converged_steps=int(sheathed.stats.steps),
        cutbacks=int(sheathed.stats.cutbacks),
        wall_seconds=time.perf_counter() - start_time,
        n_elements=device.n_elements,
        n_dofs=device.n_dofs,
        strain_history=sheathed.history,
        warnings=figures.warnings,
        free_positions=x_free,
        crimped_positions=crimped.positions,
        released_positions=released.positions,
        device=device,
    )
