"""Beam models and a static Newton–Raphson solver with load, displacement and arc-length control.

Why our own: no maintained Python library offers large-rotation 3D beams with fibre sections and
a superelastic fibre law; this solver drives :class:`~ivccommon.placement.beam.CorotationalBeams`.

Model: nodes (mm), elements (two nodes, a :class:`FibreSection`, a :class:`UniaxialMaterial`, a
reference vector for the local axes), per-dof supports, a reference load pattern (N, N·mm) and
reference prescribed displacements (mm, rad), both scaled by the load factor λ, rigid ties of
slave nodes to a master node (exact nonlinear rigid links), and external force providers (wall
contact) evaluated at every iteration.

Dofs per node, in this order: u_x, u_y, u_z (mm), θ_x, θ_y, θ_z (rad). Rotational unknowns are
spins about the global axes (R ← exp(δθ̂) R); the "displacement" reported for a rotational dof is
the sum of its converged spins, which is the rotation angle for rotation about a fixed axis (the
true rotation is the rotation matrix).

Solver: full Newton–Raphson, each iteration solving K δu_a = −r and K δu_b = f_ref (bordered
formulation, with the prescribed pattern), δu = δu_a + δλ δu_b, δλ from the control:

- load control: λ goes to the step target in the first iteration;
- displacement control: a chosen free dof follows its target;
- cylindrical arc length (Crisfield): ‖Δu‖ = Δl over the step, the root nearest the previous
  direction; predictor sign from the previous step's increment.

A line search (Crisfield's secant on g(s) = δu·r(u + s δu)) is applied when a full step gives
non-finite forces or raises ‖r‖ beyond a set factor (off by default, see :class:`SolverSettings`). A step that
does not converge within ``max_iterations`` (or fails: singular matrix, no real arc-length root,
non-finite forces) is discarded and halved. Convergence (defaults in :class:`SolverSettings`):
‖r_free‖ ≤ 1e-8 · max(‖λ f_ref‖, ‖f_int‖, ‖f_ext‖, q̄) and ‖δu‖ ≤ 1e-6 · ‖Δu_step‖, where q̄ is
the mean of that force norm over the solver's converged steps (so that unloading to a
self-equilibrated, nearly force-free state still converges); norms over all dofs (N and N·mm, mm
and rad mixed), with a floor of 1e-9 × the model size for ‖Δu_step‖; a correction ‖δu‖ below 1e-12 × the
model size is converged in any case (rigid motions carry no force to compare with). Material states
(trial states from the fibre law) are committed only when a step converges.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import splu

from ivccommon.materials.base import State, UniaxialMaterial
from ivccommon.placement.beam import (
    CorotationalBeams,
    ElementEvaluation,
    ElementGroup,
    default_reference,
    element_frame,
    rotation_exp,
    skew,
)
from ivccommon.placement.sections import FibreSection
from ivccommon.progress import ProgressCallback

# SuperLU on the tangent: a symmetric ordering of K + Kᵀ and diagonal pivots unless one is below this share of
# its column's largest entry. With SuperLU's default (column ordering, partial pivoting) the contact penalties,
# 10⁵ times the beams' diagonal, pulled the pivots off the diagonal: on the TrapEase-like filter in the phantom
# (2,422 dofs) the fill grew from 76 k to 275 k entries, one factorisation 1.3–2.8 s instead of 0.02 s (loaded machine).
DIAGONAL_PIVOT = 0.1

DOF_NAMES = ("ux", "uy", "uz", "rx", "ry", "rz")
_ROUNDOFF = 1e-12  # a correction below this × the model size is converged whatever the residual


class ExternalForce(Protocol):
    """Configuration-dependent nodal forces (e.g. wall contact), evaluated at every iteration.

    Called with the current node positions (n, 3) mm and rotation matrices (n, 3, 3); returns the
    force on the nodes, shape (n, 6) or (6n,) in N and N·mm, and the stiffness to add to the
    tangent, K = −∂f/∂u (6n × 6n sparse, positive for a restoring spring; rotational columns with
    respect to spins), or ``None`` for a force that does not depend on the configuration.
    """

    def __call__(self, positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, sparse.spmatrix | None]:
        """Force (N, N·mm) and tangent stiffness K = −∂f/∂u at this configuration."""


def _dof(dof: int | str) -> int:
    if isinstance(dof, str):
        return DOF_NAMES.index(dof)
    if not 0 <= dof < 6:
        raise ValueError(f"dof must be 0..5 or one of {DOF_NAMES}")
    return int(dof)


@dataclass(frozen=True, eq=False)
class _ElementSpec:
    node_a: int
    node_b: int
    section: FibreSection
    material: UniaxialMaterial
    reference: np.ndarray | None


class BeamModel:
    """Nodes, beam elements, supports, loads, prescribed displacements, rigid ties, external forces.

    ``integration_points``: Gauss–Lobatto points per element (3–5).
    """

    def __init__(self, integration_points: int = 3) -> None:
        self.integration_points = integration_points
        self._coords: list[np.ndarray] = []
        self._elements: list[_ElementSpec] = []
        self.fixed: set[int] = set()
        self.prescribed: dict[int, float] = {}
        self.loads: dict[int, float] = {}
        self.ties: dict[int, int] = {}
        self.externals: list[ExternalForce] = []

    @property
    def n_nodes(self) -> int:
        return len(self._coords)

    @property
    def n_elements(self) -> int:
        return len(self._elements)

    @property
    def coordinates(self) -> np.ndarray:
        """Initial node coordinates (n, 3), mm."""
        return np.array(self._coords, dtype=float).reshape(-1, 3)

    def dof_index(self, node: int, dof: int | str) -> int:
        """Global index of ``dof`` (0..5 or 'ux'…'rz') of ``node``."""
        if not 0 <= node < self.n_nodes:
            raise ValueError(f"no node {node}")
        return 6 * node + _dof(dof)

    def _dofs(self, node: int, dofs: Sequence[int | str] | None) -> list[int]:
        return [self.dof_index(node, d) for d in (range(6) if dofs is None else dofs)]

    def add_node(self, xyz: Sequence[float]) -> int:
        """Add a node at ``xyz`` (mm); returns its index."""
        self._coords.append(np.asarray(xyz, dtype=float).reshape(3))
        return self.n_nodes - 1

    def add_nodes(self, xyz: np.ndarray) -> np.ndarray:
        """Add nodes (k, 3) mm; returns their indices."""
        return np.array([self.add_node(p) for p in np.asarray(xyz, dtype=float).reshape(-1, 3)], dtype=int)

    def add_element(
        self,
        node_a: int,
        node_b: int,
        section: FibreSection,
        material: UniaxialMaterial,
        reference: Sequence[float] | None = None,
    ) -> int:
        """Add a beam from ``node_a`` to ``node_b`` with its own section and material law.

        ``reference`` (any vector not parallel to the element) lies in the local x–z plane, i.e.
        it fixes the local z axis of the section (a strip's thickness direction); default global z
        (global y for elements near z).
        """
        for n in (node_a, node_b):
            if not 0 <= n < self.n_nodes:
                raise ValueError(f"no node {n}")
        ref = None if reference is None else np.asarray(reference, dtype=float).reshape(3)
        self._elements.append(_ElementSpec(int(node_a), int(node_b), section, material, ref))
        return self.n_elements - 1

    def add_polyline(
        self,
        nodes: Sequence[int],
        section: FibreSection,
        material: UniaxialMaterial,
        reference: Sequence[float] | None = None,
    ) -> list[int]:
        """Elements between consecutive ``nodes``; returns their indices."""
        return [
            self.add_element(a, b, section, material, reference) for a, b in zip(nodes[:-1], nodes[1:], strict=True)
        ]

    def fix(self, node: int, dofs: Sequence[int | str] | None = None) -> None:
        """Support ``dofs`` of ``node`` (all six by default) at zero displacement."""
        self.fixed.update(self._dofs(node, dofs))

    def prescribe(self, node: int, dof: int | str, value: float) -> None:
        """Prescribe ``dof`` of ``node``: reference value (mm or rad) scaled by λ, applied incrementally."""
        self.prescribed[self.dof_index(node, dof)] = float(value)

    def add_load(self, node: int, dof: int | str, value: float) -> None:
        """Add a dead reference load (N, or N·mm about a global axis) scaled by λ."""
        index = self.dof_index(node, dof)
        self.loads[index] = self.loads.get(index, 0.0) + float(value)

    def tie_rigid(self, master: int, slaves: Sequence[int]) -> None:
        """Tie ``slaves`` rigidly to ``master`` (e.g. wire ends in a hub): x_s = x_m + R_m (X_s − X_m), R_s = R_m."""
        for s in slaves:
            if s == master or not 0 <= s < self.n_nodes or not 0 <= master < self.n_nodes:
                raise ValueError(f"invalid rigid tie {master} -> {s}")
            self.ties[int(s)] = int(master)

    def add_external(self, force: ExternalForce) -> None:
        """Register an external force provider (see :class:`ExternalForce`)."""
        self.externals.append(force)


@dataclass(frozen=True)
class SolverSettings:
    """Newton–Raphson settings (tolerances are relative, see the module docstring).

    The line search runs when a full Newton step raises ‖r_free‖ above ``line_search_trigger`` ×
    its previous value or gives non-finite forces; it stops once |g(s)| ≤ ``line_search_ratio`` ×
    |g(0)|. The default trigger ∞ keeps full steps unless forces become non-finite: on the
    co-rotational elastica, full steps that raise ‖r‖ tenfold still converge quadratically, and a
    trigger of 10 doubled the iteration count. A finite trigger (e.g. 10) is the option to try when
    full steps diverge (softening laws, contact). From iteration ``backtrack_after`` on (None: never)
    every step that raises ‖r_free‖ at all is backtracked: a Newton iteration that has not converged by
    then is mostly cycling, contact nodes pressing and leaving in turn (a period-2 cycle at a constant
    residual), and the search along the step stops it at the kink. ``target_iterations`` sets the
    arc-length adaptation.
    """

    max_iterations: int = 25
    residual_tolerance: float = 1e-8
    displacement_tolerance: float = 1e-6
    line_search_trigger: float = math.inf
    backtrack_after: int | None = None
    line_search_ratio: float = 0.8
    max_line_search: int = 5
    max_cutbacks: int = 12
    target_iterations: int = 6


@dataclass(frozen=True)
class LoadPath:
    """Converged states of one analysis, starting with its initial state."""

    load_factor: np.ndarray  # (k,)
    displacements: np.ndarray  # (k, n, 6) mm and accumulated rad
    iterations: np.ndarray  # (k,) Newton iterations per step (0 for the initial state)


@dataclass(frozen=True)
class SolverResult:
    """State at the end of an analysis.

    Section forces are at the Gauss–Lobatto points of each element (ne, n_points): axial force N,
    bending moments M_y, M_z (N·mm) in the element's local axes; ``torque`` (ne,) N·mm.
    ``max_fibre_strain`` (ne,) is the largest |ε| over the element's points and fibres.
    ``reactions`` (n, 6) are the support forces (N, N·mm) on the constrained dofs, zero elsewhere.
    """

    converged: bool
    message: str
    load_factor: float
    positions: np.ndarray
    rotations: np.ndarray
    displacements: np.ndarray
    reactions: np.ndarray
    axial_force: np.ndarray
    moment_y: np.ndarray
    moment_z: np.ndarray
    torque: np.ndarray
    max_fibre_strain: np.ndarray
    path: LoadPath
    n_cutbacks: int


@dataclass
class _Config:
    u: np.ndarray
    rot: np.ndarray
    acc: np.ndarray
    lam: float

    def copy(self) -> _Config:
        return _Config(self.u.copy(), self.rot.copy(), self.acc.copy(), self.lam)


@dataclass(frozen=True)
class _Evaluation:
    elements: ElementEvaluation
    residual: np.ndarray  # full, f_int − λ f_ref − f_ext
    reduced: np.ndarray  # Tᵀ residual (rigid ties condensed)
    load: np.ndarray  # Tᵀ f_ref
    scale: float
    external_stiffness: sparse.spmatrix | None
    tie_matrix: sparse.csr_matrix | None


Constraint = Callable[[int, np.ndarray, np.ndarray, np.ndarray], float | None]


@dataclass
class _Run:
    """Book-keeping of one analysis."""

    path_lam: list[float] = field(default_factory=list)
    path_disp: list[np.ndarray] = field(default_factory=list)
    path_its: list[int] = field(default_factory=list)
    cutbacks: int = 0


class StaticSolver:
    """Static equilibrium of a :class:`BeamModel`; successive analyses continue from the last state.

    The model's structure (nodes, elements, supports, the set of prescribed dofs, ties, externals)
    is read once; the loads and the prescribed values are read at the start of each analysis.
    """

    def __init__(self, model: BeamModel, settings: SolverSettings | None = None) -> None:
        if model.n_elements == 0:
            raise ValueError("the model has no elements")
        self.model = model
        self.settings = settings or SolverSettings()
        x0 = model.coordinates
        self._x0 = x0
        n = model.n_nodes
        self.n_dof = 6 * n
        conn = np.array([[e.node_a, e.node_b] for e in model._elements], dtype=int)
        axis = x0[conn[:, 1]] - x0[conn[:, 0]]
        refs = default_reference(axis)
        for i, e in enumerate(model._elements):
            if e.reference is not None:
                refs[i] = e.reference
        groups: dict[tuple[int, int], list[int]] = {}
        for i, e in enumerate(model._elements):
            groups.setdefault((id(e.section), id(e.material)), []).append(i)
        element_groups = [
            ElementGroup(np.array(idx), model._elements[idx[0]].section, model._elements[idx[0]].material)
            for idx in groups.values()
        ]
        self.beams = CorotationalBeams(x0, conn, element_frame(axis, refs), element_groups, model.integration_points)
        self._edofs = (6 * conn[:, :, None] + np.arange(6)).reshape(-1, 12)
        self._build_pattern()

        self._slaves = np.array(sorted(model.ties), dtype=int)
        self._masters = np.array([model.ties[s] for s in self._slaves], dtype=int)
        if np.isin(self._masters, self._slaves).any():
            raise ValueError("a rigid-tie master cannot itself be a slave")
        self._tie_offset = x0[self._slaves] - x0[self._masters]
        slave_dofs = (6 * self._slaves[:, None] + np.arange(6)).ravel()
        constrained = np.array(sorted(model.fixed | set(model.prescribed)), dtype=int)
        if np.isin(constrained, slave_dofs).any():
            raise ValueError("a rigidly tied (slave) node cannot be supported or prescribed; constrain its master")
        self._constrained = constrained
        self._free = np.setdiff1d(np.arange(self.n_dof), np.concatenate([constrained, slave_dofs]))
        self._length_scale = float(np.linalg.norm(x0.max(axis=0) - x0.min(axis=0))) or 1.0

        self._config = _Config(np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), np.zeros((n, 3)), 0.0)
        self._states: list[State] = self.beams.initial_states()
        self._pattern()
        self._current = self._evaluate()
        self._trial = self._current
        self._committed = self._config.copy()
        self._force_sum, self._force_count = 0.0, 0  # time-averaged force of the converged steps

    # ----------------------------------------------------------------- assembly
    def _build_pattern(self) -> None:
        """CSR pattern of the element matrices and the map from element entries to CSR data."""
        rows = np.repeat(self._edofs[:, :, None], 12, axis=2)
        cols = np.repeat(self._edofs[:, None, :], 12, axis=1)
        diag = np.arange(self.n_dof)
        keys = np.concatenate([(rows * self.n_dof + cols).ravel(), diag * self.n_dof + diag])
        unique, inverse = np.unique(keys, return_inverse=True)
        self._k_map = inverse[: rows.size]
        self._k_nnz = unique.size
        self._k_indices = (unique % self.n_dof).astype(np.int32)
        counts = np.bincount(unique // self.n_dof, minlength=self.n_dof)
        self._k_indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)

    def _pattern(self) -> None:
        """Reference load vector and prescribed pattern on the constrained dofs, read from the model."""
        if not set(self.model.prescribed) <= set(self._constrained.tolist()):
            raise ValueError("dofs prescribed after the solver was built; build a new StaticSolver")
        self._f_ref = np.zeros(self.n_dof)
        for i, v in self.model.loads.items():
            self._f_ref[i] = v
        self._u_ref = np.array([self.model.prescribed.get(int(i), 0.0) for i in self._constrained])

    def _tie_matrix(self) -> sparse.csr_matrix | None:
        """T with δu_full = T δu_independent (slave columns zero), at the current configuration."""
        if self._slaves.size == 0:
            return None
        rho = (self._config.rot[self._masters] @ self._tie_offset[..., None])[..., 0]
        independent = np.ones(self.n_dof)
        independent[(6 * self._slaves[:, None] + np.arange(6)).ravel()] = 0.0
        rows, cols, vals = [np.arange(self.n_dof)], [np.arange(self.n_dof)], [independent]
        s6, m6 = 6 * self._slaves, 6 * self._masters
        sk = -skew(rho)
        for i in range(3):
            rows += [s6 + i, s6 + 3 + i]
            cols += [m6 + i, m6 + 3 + i]
            vals += [np.ones(len(s6)), np.ones(len(s6))]
            for j in range(3):
                rows.append(s6 + i)
                cols.append(m6 + 3 + j)
                vals.append(sk[:, i, j])
        return sparse.csr_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(self.n_dof, self.n_dof)
        )

    def _evaluate(self) -> _Evaluation:
        cfg = self._config
        ev = self.beams.evaluate(cfg.u, cfg.rot, self._states)
        f_int = np.bincount(self._edofs.ravel(), weights=ev.forces.ravel(), minlength=self.n_dof)
        f_ext = np.zeros(self.n_dof)
        k_ext = None
        positions = self._x0 + cfg.u
        for provider in self.model.externals:
            force, stiffness = provider(positions, cfg.rot)
            f_ext += np.asarray(force, dtype=float).ravel()
            if stiffness is not None:
                k_ext = stiffness if k_ext is None else k_ext + stiffness
        load = cfg.lam * self._f_ref
        residual = f_int - load - f_ext
        scale = max(float(np.linalg.norm(load)), float(np.linalg.norm(f_int)), float(np.linalg.norm(f_ext)))
        tie = self._tie_matrix()
        reduced, f_ref = (residual, self._f_ref) if tie is None else (tie.T @ residual, tie.T @ self._f_ref)
        return _Evaluation(ev, residual, reduced, f_ref, scale, k_ext, tie)

    def _stiffness(self, e: _Evaluation) -> sparse.csr_matrix:
        ke = self.beams.tangent(e.elements)
        data = np.bincount(self._k_map, weights=ke.ravel(), minlength=self._k_nnz)
        k = sparse.csr_matrix((data, self._k_indices, self._k_indptr), shape=(self.n_dof, self.n_dof))
        if e.external_stiffness is not None:
            k = k + e.external_stiffness
        if e.tie_matrix is None:
            return k
        t = e.tie_matrix
        rho = (self._config.rot[self._masters] @ self._tie_offset[..., None])[..., 0]
        force = e.residual.reshape(-1, 6)[self._slaves, :3]
        link = skew(force) @ skew(rho)  # ∂(ρ × f)/∂θ_master at fixed f
        rows = np.repeat((6 * self._masters + 3)[:, None, None] + np.arange(3)[None, :, None], 3, axis=2)
        cols = np.repeat((6 * self._masters + 3)[:, None, None] + np.arange(3)[None, None, :], 3, axis=1)
        k_link = sparse.csr_matrix((link.ravel(), (rows.ravel(), cols.ravel())), shape=k.shape)
        return (t.T @ k @ t + k_link).tocsr()

    # ----------------------------------------------------------------- state
    def _apply(self, du: np.ndarray, dlam: float) -> None:
        d = du.reshape(-1, 6)
        cfg = self._config
        cfg.u += d[:, :3]
        cfg.rot = rotation_exp(d[:, 3:]) @ cfg.rot
        cfg.acc += d[:, 3:]
        cfg.lam += dlam
        if self._slaves.size:
            m = self._masters
            x_m = self._x0[m] + cfg.u[m]
            cfg.u[self._slaves] = x_m + (cfg.rot[m] @ self._tie_offset[..., None])[..., 0] - self._x0[self._slaves]
            cfg.rot[self._slaves] = cfg.rot[m]
            cfg.acc[self._slaves] = cfg.acc[m]

    def _dof_value(self, index: int) -> float:
        node, dof = divmod(index, 6)
        return float(self._config.u[node, dof] if dof < 3 else self._config.acc[node, dof - 3])

    @property
    def load_factor(self) -> float:
        return self._config.lam

    @property
    def positions(self) -> np.ndarray:
        """Current node positions (n, 3), mm."""
        return self._x0 + self._config.u

    @property
    def rotations(self) -> np.ndarray:
        """Current node rotation matrices (n, 3, 3)."""
        return self._config.rot.copy()

    def value(self, node: int, dof: int | str) -> float:
        """Current displacement of a dof: mm, or accumulated rotation in rad."""
        return self._dof_value(self.model.dof_index(node, dof))

    # ----------------------------------------------------------------- Newton
    def _converged(self, e: _Evaluation, du: np.ndarray, du_step: np.ndarray) -> bool:
        s = self.settings
        correction = float(np.linalg.norm(du))
        if correction <= _ROUNDOFF * self._length_scale:
            return True
        r = float(np.linalg.norm(e.reduced[self._free]))
        scale = max(e.scale, self._force_sum / max(self._force_count, 1))
        step = max(float(np.linalg.norm(du_step)), 1e-9 * self._length_scale)
        return r <= s.residual_tolerance * scale and correction <= s.displacement_tolerance * step

    def _step(self, constraint: Constraint) -> tuple[int, np.ndarray] | None:
        """One load step from the committed state; (iterations, step increment) or None on failure."""
        e = self._current
        free, con = self._free, self._constrained
        du_step = np.zeros(self.n_dof)
        du = np.full(self.n_dof, np.inf)
        for k in range(self.settings.max_iterations + 1):
            if not np.all(np.isfinite(e.reduced)):
                return None
            if k > 0 and self._converged(e, du, du_step):
                self._trial = e
                return k, du_step
            if k == self.settings.max_iterations:
                return None
            kk = self._stiffness(e)
            k_free = kk[free]
            try:
                lu = splu(k_free[:, free].tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=DIAGONAL_PIVOT,
                          options={"SymmetricMode": True})
            except RuntimeError:
                return None
            da = np.zeros(self.n_dof)
            da[free] = lu.solve(-e.reduced[free])
            db = np.zeros(self.n_dof)
            rhs = e.load[free]
            if con.size and np.any(self._u_ref):
                rhs = rhs - k_free[:, con] @ self._u_ref
            db[free] = lu.solve(rhs)
            db[con] = self._u_ref
            dlam = constraint(k, da, db, du_step)
            if dlam is None or not np.isfinite(dlam) or not np.all(np.isfinite(da + db)):
                return None
            du = da + dlam * db
            e, s = self._line_search(e, du, dlam, k)
            du = s * du
            du_step += du
        return None

    def _line_search(self, e0: _Evaluation, du: np.ndarray, dlam: float, k: int) -> tuple[_Evaluation, float]:
        """Apply s·(δu, δλ): s = 1 unless the full step diverges, then a secant search on g(s) = δu·r(s)."""
        free = self._free
        base = self._config.copy()
        self._apply(du, dlam)
        e1 = self._evaluate()
        if k == 0:
            return e1, 1.0
        r0 = float(np.linalg.norm(e0.reduced[free]))
        r1 = float(np.linalg.norm(e1.reduced[free]))
        late = self.settings.backtrack_after is not None and k >= self.settings.backtrack_after
        trigger = 1.0 if late else self.settings.line_search_trigger
        if np.isfinite(r1) and r1 <= trigger * r0:
            return e1, 1.0
        eta = self.settings.line_search_ratio
        g0 = float(du[free] @ e0.reduced[free])
        g = float(du[free] @ e1.reduced[free])
        best = (abs(g) if np.isfinite(g) else np.inf, 1.0, e1)
        s = 1.0
        for _ in range(self.settings.max_line_search):
            ratio = g0 / (g0 - g) if np.isfinite(g) and g != g0 else 0.5
            s = s * float(np.clip(ratio, 0.1, 1.5))
            self._config = base.copy()
            self._apply(s * du, s * dlam)
            es = self._evaluate()
            g = float(du[free] @ es.reduced[free])
            if np.isfinite(g) and abs(g) < best[0]:
                best = (abs(g), s, es)
            if abs(g) <= eta * abs(g0):
                break
        if best[1] != s:
            self._config = base.copy()
            self._apply(best[1] * du, best[1] * dlam)
        return best[2], best[1]

    def _commit(self, run: _Run, iterations: int) -> None:
        self._force_sum += self._trial.scale
        self._force_count += 1
        self._current = self._trial
        self._states = self._trial.elements.trial_states
        self._committed = self._config.copy()
        run.path_lam.append(self._config.lam)
        run.path_disp.append(np.hstack([self._config.u, self._config.acc]))
        run.path_its.append(iterations)

    def _restore(self) -> None:
        self._config = self._committed.copy()

    def _start(self) -> _Run:
        self._pattern()
        self._current = self._evaluate()
        self._committed = self._config.copy()
        run = _Run()
        run.path_lam.append(self._config.lam)
        run.path_disp.append(np.hstack([self._config.u, self._config.acc]))
        run.path_its.append(0)
        return run

    # ----------------------------------------------------------------- controls
    def _load_constraint(self, target: float) -> Constraint:
        def constraint(k: int, da: np.ndarray, db: np.ndarray, du_step: np.ndarray) -> float:
            return target - self._config.lam

        return constraint

    def _displacement_constraint(self, index: int, target: float) -> Constraint:
        def constraint(k: int, da: np.ndarray, db: np.ndarray, du_step: np.ndarray) -> float | None:
            if abs(db[index]) < 1e-300:
                return None
            return (target - self._dof_value(index) - da[index]) / db[index]

        return constraint

    @staticmethod
    def _arc_constraint(length: float, previous: np.ndarray | None, direction: float) -> Constraint:
        def constraint(k: int, da: np.ndarray, db: np.ndarray, du_step: np.ndarray) -> float | None:
            if k == 0:
                sign = direction if previous is None else (1.0 if previous @ db >= 0 else -1.0)
                return sign * length / float(np.linalg.norm(db))
            v = du_step + da
            a, b, c = db @ db, 2.0 * db @ v, v @ v - length**2
            disc = b * b - 4.0 * a * c
            if disc < 0:
                return None
            roots = (-b + np.array([1.0, -1.0]) * np.sqrt(disc)) / (2.0 * a)
            return float(roots[np.argmax([(v + r * db) @ du_step for r in roots])])

        return constraint

    def _march(
        self,
        run: _Run,
        current: Callable[[], float],
        end: float,
        n_steps: int,
        make: Callable[[float], Constraint],
        label: str,
        progress: ProgressCallback | None,
    ) -> tuple[bool, str]:
        """Equal increments of a control parameter to ``end``, each halved on failure."""
        start = current()
        for i in range(1, n_steps + 1):
            goal = start + (end - start) * i / n_steps
            h = goal - current()
            failures = 0
            while True:
                value = current()
                trial = goal if abs(goal - value - h) <= 1e-12 * abs(end - start) else value + h
                result = self._step(make(trial))
                if result is None:
                    self._restore()
                    run.cutbacks += 1
                    failures += 1
                    if failures > self.settings.max_cutbacks:
                        return False, f"{label}: no convergence at {label} = {value + h:.6g} after {failures} cutbacks"
                    h *= 0.5
                    continue
                self._commit(run, result[0])
                failures = 0
                if progress is not None:
                    progress((trial - start) / (end - start), f"{label} = {trial:.6g}")
                if trial == goal:
                    break
                h = float(np.sign(h)) * min(2.0 * abs(h), abs(goal - trial))
        return True, "converged"

    def load_control(
        self, n_steps: int, load_factor: float = 1.0, progress: ProgressCallback | None = None
    ) -> SolverResult:
        """Take λ from its current value to ``load_factor`` in ``n_steps`` equal steps."""
        run = self._start()
        ok, message = self._march(
            run, lambda: self._config.lam, load_factor, n_steps, self._load_constraint, "load factor", progress
        )
        return self._result(run, ok, message)

    def displacement_control(
        self,
        node: int,
        dof: int | str,
        target: float,
        n_steps: int,
        progress: ProgressCallback | None = None,
    ) -> SolverResult:
        """Drive a free dof to ``target`` (mm, or accumulated rad) in ``n_steps``; λ is an unknown."""
        index = self.model.dof_index(node, dof)
        if index not in set(self._free.tolist()):
            raise ValueError("the displacement-control dof must be free (not supported, prescribed or tied)")
        run = self._start()
        ok, message = self._march(
            run,
            lambda: self._dof_value(index),
            target,
            n_steps,
            lambda t: self._displacement_constraint(index, t),
            f"{DOF_NAMES[index % 6]}[{index // 6}]",
            progress,
        )
        return self._result(run, ok, message)

    def arc_length(
        self,
        initial_length: float,
        max_steps: int,
        max_length: float | None = None,
        max_load_factor: float | None = None,
        stop: Callable[[StaticSolver], bool] | None = None,
        direction: float = 1.0,
        progress: ProgressCallback | None = None,
    ) -> SolverResult:
        """Cylindrical arc length (Crisfield): up to ``max_steps`` steps of length Δl (mm, rad).

        Δl adapts as Δl·√(target_iterations / iterations) (×0.5…×2, at most ``max_length``) and is
        halved on failure. Stops when |λ| ≥ ``max_load_factor`` or ``stop(solver)`` is true.
        ``direction`` (±1) is the sign of the first predictor.
        """
        run = self._start()
        length, floor = initial_length, initial_length * 0.5**self.settings.max_cutbacks
        cap = max_length or np.inf
        previous: np.ndarray | None = None
        steps = 0
        while steps < max_steps:
            result = self._step(self._arc_constraint(length, previous, direction))
            if result is None:
                self._restore()
                run.cutbacks += 1
                length *= 0.5
                if length < floor:
                    return self._result(run, False, f"arc length: no convergence at λ = {self.load_factor:.6g}")
                continue
            iterations, previous = result
            self._commit(run, iterations)
            steps += 1
            if progress is not None:
                progress(steps / max_steps, f"arc length step {steps}, λ = {self.load_factor:.6g}")
            if max_load_factor is not None and abs(self.load_factor) >= max_load_factor:
                break
            if stop is not None and stop(self):
                break
            ratio = np.sqrt(self.settings.target_iterations / max(iterations, 1))
            length = float(min(cap, length * np.clip(ratio, 0.5, 2.0)))
        return self._result(run, True, "converged")

    def _result(self, run: _Run, converged: bool, message: str) -> SolverResult:
        e = self._current
        reactions = np.zeros(self.n_dof)
        reactions[self._constrained] = e.reduced[self._constrained]
        ev = e.elements
        return SolverResult(
            converged=converged,
            message=message,
            load_factor=self._config.lam,
            positions=self.positions,
            rotations=self.rotations,
            displacements=np.hstack([self._config.u, self._config.acc]),
            reactions=reactions.reshape(-1, 6),
            axial_force=ev.axial_force,
            moment_y=ev.moment_y,
            moment_z=ev.moment_z,
            torque=ev.torque,
            max_fibre_strain=ev.max_fibre_strain,
            path=LoadPath(np.array(run.path_lam), np.array(run.path_disp), np.array(run.path_its)),
            n_cutbacks=run.cutbacks,
        )
