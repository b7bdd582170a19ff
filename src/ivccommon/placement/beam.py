"""Three-dimensional co-rotational beam elements with fibre sections, vectorised over elements.

Why our own: no maintained Python library offers large-rotation 3D beams with fibre sections and
a path-dependent (superelastic) fibre law, so the formulation is implemented here from the
literature (Crisfield, *Non-linear Finite Element Analysis of Solids and Structures* vol. 2, and
Battini & Pacoste, Int. J. Solids Struct. 39 (2002) 2507) — written from the equations, no code
copied.

Kinematics
----------
Each node carries a displacement (mm) and a rotation matrix R (never additive angles): an
iteration's rotation increment δθ (a spatial spin, rad) updates R ← exp(δθ̂) R. An element (nodes
a, b) has an initial frame E0 = [e1 e2 e3] from its axis and a reference vector. The co-rotated
frame R_r follows the chord (e1) and the mean of the nodes' rotated e2 axes (Battini–Pacoste). In
it, the element deforms little: the local dofs are the elongation ū = l − L0 and the local nodal
rotations θ̄ = log(R_rᵀ R_node E0) (twist, θ_y, θ_z) at both ends.

Local element: Euler–Bernoulli with cubic Hermite bending, ε0 = ū/L0 and κ_y = θ_y', κ_z = θ_z'
(linear along the element). At Gauss–Lobatto points the fibre strain ε = ε0 + z κ_y − y κ_z is
passed to the material law; N = Σσ A, M_y = Σσ A z, M_z = −Σσ A y and the section tangent come
from the fibres. Torsion is elastic, T = G J (θ̄_1b − θ̄_1a)/L0 with G = E/(2(1+ν)).

Global forces f = Bᵀ f_l with the exact variation B of the local dofs (including the inverse
tangent operator H⁻¹ of the rotation log map and the spin of the co-rotated frame). The tangent
is consistent: K = Bᵀ K_l B + ∂(Bᵀ f_l)/∂d|f_l, the second (geometric) part in closed form (the
terms of the chord direction, of H⁻ᵀ and of the frame spin, cf. Battini–Pacoste §3), so Newton
converges quadratically. It is not symmetric away from equilibrium. Global dofs per node:
(u_x, u_y, u_z) in mm and the spin (θ_x, θ_y, θ_z) in rad; the conjugate forces are N and N·mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ivccommon.materials.base import State, UniaxialMaterial
from ivccommon.placement.sections import FibreSection

_LOBATTO = {
    3: (np.array([-1.0, 0.0, 1.0]), np.array([1.0, 4.0, 1.0]) / 3.0),
    4: (np.array([-1.0, -1.0 / np.sqrt(5.0), 1.0 / np.sqrt(5.0), 1.0]), np.array([1.0, 5.0, 5.0, 1.0]) / 6.0),
    5: (
        np.array([-1.0, -np.sqrt(3.0 / 7.0), 0.0, np.sqrt(3.0 / 7.0), 1.0]),
        np.array([9.0, 49.0, 64.0, 49.0, 9.0]) / 90.0,
    ),
}
_SERIES_ANGLE = 0.05  # rad: below, η(θ) and η'(θ)/θ from their Taylor series


def skew(v: np.ndarray) -> np.ndarray:
    """Skew matrices v̂ (…, 3, 3) with v̂ w = v × w."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def rotation_exp(theta: np.ndarray) -> np.ndarray:
    """Rotation matrices exp(θ̂) (…, 3, 3) of rotation vectors θ (…, 3), rad (Rodrigues)."""
    theta = np.asarray(theta, dtype=float)
    angle = np.linalg.norm(theta, axis=-1)[..., None, None]
    small = angle < 1e-6
    safe = np.where(small, 1.0, angle)
    a = np.where(small, 1.0 - angle**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - angle**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    w = skew(theta)
    return np.eye(3) + a * w + b * (w @ w)


def rotation_log(rot: np.ndarray) -> np.ndarray:
    """Rotation vectors θ (…, 3), rad, |θ| ≤ π, of rotation matrices (…, 3, 3)."""
    rot = np.asarray(rot, dtype=float)
    v = 0.5 * np.stack(
        [rot[..., 2, 1] - rot[..., 1, 2], rot[..., 0, 2] - rot[..., 2, 0], rot[..., 1, 0] - rot[..., 0, 1]], axis=-1
    )
    s = np.linalg.norm(v, axis=-1)
    c = 0.5 * (np.trace(rot, axis1=-2, axis2=-1) - 1.0)
    angle = np.arctan2(s, c)
    near_pi = c < -0.99
    factor = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 1.0 + s**2 / 6.0)
    out = factor[..., None] * v
    if np.any(near_pi):
        out[near_pi] = _log_near_pi(rot[near_pi], angle[near_pi])
    return out


def _log_near_pi(rot: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation vectors for angles near π, from the symmetric part of R (axis sign from the skew part)."""
    sym = 0.5 * (rot + np.swapaxes(rot, -1, -2)) - np.cos(angle)[:, None, None] * np.eye(3)
    col = np.argmax(np.abs(np.diagonal(sym, axis1=-2, axis2=-1)), axis=-1)
    axis = sym[np.arange(len(rot)), :, col]
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    skew_part = np.stack([rot[:, 2, 1] - rot[:, 1, 2], rot[:, 0, 2] - rot[:, 2, 0], rot[:, 1, 0] - rot[:, 0, 1]], 1)
    sign = np.where(np.sum(axis * skew_part, axis=-1) < 0, -1.0, 1.0)
    return (sign * angle)[:, None] * axis


def _eta(angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """η(θ) = (1 − (θ/2) cot(θ/2))/θ² of H⁻¹ and μ = η'(θ)/θ, for arrays of angles θ ≥ 0."""
    small = angle < _SERIES_ANGLE
    t2 = angle**2
    phi = 0.5 * np.where(small, 1.0, angle)
    cot = 1.0 / np.tan(phi)
    eta_exact = (1.0 - phi * cot) / (4.0 * phi**2)
    deta = 0.5 * ((phi / np.sin(phi) ** 2 - cot) / (4.0 * phi**2) - (1.0 - phi * cot) / (2.0 * phi**3))
    eta = np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0, eta_exact)
    mu = np.where(small, 1.0 / 360.0 + t2 / 7560.0 + t2**2 / 201600.0, deta / (2.0 * phi))
    return eta, mu


def _log_inverse_tangent(theta: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian of exp: δθ = H⁻¹(θ) δw, H⁻¹ = I − θ̂/2 + η θ̂² (…, 3, 3)."""
    eta, _ = _eta(np.linalg.norm(theta, axis=-1))
    w = skew(theta)
    return np.eye(3) - 0.5 * w + eta[..., None, None] * (w @ w)


def _log_inverse_tangent_derivative(theta: np.ndarray, moment: np.ndarray) -> np.ndarray:
    """L = ∂(H⁻ᵀ(θ) m)/∂θ (…, 3, 3) at fixed m, H⁻ᵀ m = m + θ×m/2 + η θ×(θ×m)."""
    eta, mu = _eta(np.linalg.norm(theta, axis=-1))
    tm = np.sum(theta * moment, axis=-1)
    outer_tm = theta[..., :, None] * moment[..., None, :]
    outer_mt = moment[..., :, None] * theta[..., None, :]
    tt_m = theta * tm[..., None] - moment * np.sum(theta * theta, axis=-1)[..., None]  # θ×(θ×m)
    return (
        -0.5 * skew(moment)
        + eta[..., None, None] * (tm[..., None, None] * np.eye(3) + outer_tm - 2.0 * outer_mt)
        + mu[..., None, None] * tt_m[..., :, None] * theta[..., None, :]
    )


def element_frame(axis: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Initial local frames [e1 e2 e3] as columns (…, 3, 3).

    e1 is along ``axis``; ``reference`` lies in the local x–z plane: e2 = reference × e1 normalised,
    e3 = e1 × e2 (so the local z axis is the reference vector made perpendicular to the axis).
    """
    e1 = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    e2 = np.cross(reference, e1)
    norm = np.linalg.norm(e2, axis=-1, keepdims=True)
    if np.any(norm < 1e-8):
        raise ValueError("an element's reference vector is parallel to its axis")
    e2 = e2 / norm
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def default_reference(axis: np.ndarray) -> np.ndarray:
    """Global z as reference vector, or global y for elements within ~25° of z."""
    e1 = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    ref = np.zeros_like(e1)
    near_z = np.abs(e1[..., 2]) > 0.9
    ref[..., 2] = np.where(near_z, 0.0, 1.0)
    ref[..., 1] = np.where(near_z, 1.0, 0.0)
    return ref


@dataclass(frozen=True)
class _Geometry:
    """Co-rotational kinematics of the elements (global components unless stated)."""

    length: np.ndarray  # (m,) current chord length l
    rr: np.ndarray  # (m, 3, 3) co-rotated frame, columns e1 e2 e3
    q: np.ndarray  # (m, 3) mean of the nodal e2 axes
    qa: np.ndarray  # (m, 3) nodal e2 axis at a
    qb: np.ndarray
    q1: np.ndarray  # (m,) e1·q
    q2: np.ndarray  # (m,) e2·q = |e1 × q|
    theta_a: np.ndarray  # (m, 3) local rotation at node a (co-rotated components)
    theta_b: np.ndarray
    spin: np.ndarray  # (m, 3, 12) W: spin of the co-rotated frame δw_r = W δd
    b_global: np.ndarray  # (m, 7, 12) B: δq_local = B δd


def _geometry(chord: np.ndarray, ra: np.ndarray, rb: np.ndarray, e0: np.ndarray) -> _Geometry:
    """Co-rotated frame, local rotations, frame spin W and variation matrix B (7 × 12) per element."""
    m = chord.shape[0]
    length = np.linalg.norm(chord, axis=-1)
    e1 = chord / length[:, None]
    qa = (ra @ e0[:, :, 1:2])[..., 0]
    qb = (rb @ e0[:, :, 1:2])[..., 0]
    q = 0.5 * (qa + qb)
    n = np.cross(e1, q)
    q2 = np.linalg.norm(n, axis=-1)
    e3 = n / q2[:, None]
    e2 = np.cross(e3, e1)
    q1 = np.sum(e1 * q, axis=-1)
    rr = np.stack([e1, e2, e3], axis=-1)
    rrt = np.swapaxes(rr, -1, -2)
    theta_a = rotation_log(rrt @ ra @ e0)
    theta_b = rotation_log(rrt @ rb @ e0)

    inv_l = (1.0 / length)[:, None]
    q_ratio = (q1 / q2)[:, None]
    half_q2 = (0.5 / q2)[:, None]
    zero = np.zeros((m, 3))
    # local components of the frame spin: ω_i = row_i · δd (Battini–Pacoste G matrix, in global form)
    omega1 = np.concatenate(
        [q_ratio * inv_l * e3, half_q2 * np.cross(qa, e3), -q_ratio * inv_l * e3, half_q2 * np.cross(qb, e3)], axis=1
    )
    omega2 = np.concatenate([inv_l * e3, zero, -inv_l * e3, zero], axis=1)
    omega3 = np.concatenate([-inv_l * e2, zero, inv_l * e2, zero], axis=1)
    spin = (
        e1[:, :, None] * omega1[:, None, :] + e2[:, :, None] * omega2[:, None, :] + e3[:, :, None] * omega3[:, None, :]
    )

    b_global = np.zeros((m, 7, 12))
    b_global[:, 0, 0:3], b_global[:, 0, 6:9] = -e1, e1
    rel_a = -spin
    rel_a[:, :, 3:6] += np.eye(3)
    rel_b = -spin
    rel_b[:, :, 9:12] += np.eye(3)
    b_global[:, 1:4] = _log_inverse_tangent(theta_a) @ rrt @ rel_a
    b_global[:, 4:7] = _log_inverse_tangent(theta_b) @ rrt @ rel_b
    return _Geometry(length, rr, q, qa, qb, q1, q2, theta_a, theta_b, spin, b_global)


@dataclass(frozen=True, eq=False)
class ElementGroup:
    """Elements sharing one section and one material law (evaluated together)."""

    elements: np.ndarray
    section: FibreSection
    material: UniaxialMaterial


@dataclass(frozen=True)
class ElementEvaluation:
    """Element results at a trial configuration (all arrays per element)."""

    forces: np.ndarray  # (ne, 12) global nodal forces N, N·mm
    local_forces: np.ndarray  # (ne, 7) conjugate to (ū, θ̄_a, θ̄_b)
    local_tangent: np.ndarray  # (ne, 7, 7)
    geometry: _Geometry
    trial_states: list[State]  # one per group
    axial_force: np.ndarray  # (ne, n_points) N
    moment_y: np.ndarray  # (ne, n_points) N·mm
    moment_z: np.ndarray  # (ne, n_points) N·mm
    torque: np.ndarray  # (ne,) N·mm
    max_fibre_strain: np.ndarray  # (ne,) max |ε| over points and fibres


class CorotationalBeams:
    """All beam elements of a model: internal forces and tangent, vectorised over elements.

    ``coordinates`` (n, 3) mm; ``connectivity`` (ne, 2) node indices; ``frames`` (ne, 3, 3) initial
    local frames; ``groups`` partition the elements by (section, material); ``n_points`` is the
    number of Gauss–Lobatto points per element (3–5; 3 integrates the elastic stiffness exactly
    and samples the end strains).
    """

    def __init__(
        self,
        coordinates: np.ndarray,
        connectivity: np.ndarray,
        frames: np.ndarray,
        groups: list[ElementGroup],
        n_points: int = 3,
    ) -> None:
        if n_points not in _LOBATTO:
            raise ValueError(f"n_points must be one of {sorted(_LOBATTO)}")
        self.connectivity = np.asarray(connectivity, dtype=int)
        self.frames = np.asarray(frames, dtype=float)
        self.groups = groups
        x = np.asarray(coordinates, dtype=float)
        self.chord0 = x[self.connectivity[:, 1]] - x[self.connectivity[:, 0]]
        self.length0 = np.linalg.norm(self.chord0, axis=-1)
        if np.any(self.length0 <= 0):
            raise ValueError("zero-length beam element")
        self.n_elements = len(self.connectivity)
        points, weights = _LOBATTO[n_points]
        xi = 0.5 * (points + 1.0)
        self.weights = 0.5 * weights
        self.n_points = n_points
        # generalized strains (ε0, κ_y, κ_z) = bhat q_l / L0 at each point
        self.bhat = np.zeros((n_points, 3, 7))
        self.bhat[:, 0, 0] = 1.0
        self.bhat[:, 1, 2], self.bhat[:, 1, 5] = 6.0 * xi - 4.0, 6.0 * xi - 2.0
        self.bhat[:, 2, 3], self.bhat[:, 2, 6] = 6.0 * xi - 4.0, 6.0 * xi - 2.0
        self.torsional_stiffness = np.zeros(self.n_elements)  # G J, N·mm²
        for g in groups:
            mat = g.material
            shear_modulus = mat.elastic_modulus_mpa / (2.0 * (1.0 + mat.poisson_ratio))
            self.torsional_stiffness[g.elements] = shear_modulus * g.section.torsion_constant_mm4

    def initial_states(self) -> list[State]:
        """Virgin material states, one per group (n_elements × n_points × n_fibres fibres)."""
        return [g.material.initial_state(len(g.elements) * self.n_points * g.section.n_fibres) for g in self.groups]

    def evaluate(self, displacement: np.ndarray, rotation: np.ndarray, committed: list[State]) -> ElementEvaluation:
        """Forces and local tangents at nodal displacements (n, 3) mm and rotations (n, 3, 3)."""
        a, b = self.connectivity[:, 0], self.connectivity[:, 1]
        du = displacement[b] - displacement[a]
        chord = self.chord0 + du
        # elongation without cancellation: (l² − L0²)/(l + L0)
        length = np.linalg.norm(chord, axis=-1)
        elongation = np.einsum("ij,ij->i", 2.0 * self.chord0 + du, du) / (length + self.length0)
        ra, rb = rotation[a], rotation[b]
        geo = _geometry(chord, ra, rb, self.frames)
        q_local = np.column_stack([elongation, geo.theta_a, geo.theta_b])

        ne, npt = self.n_elements, self.n_points
        f_local = np.zeros((ne, 7))
        k_local = np.zeros((ne, 7, 7))
        axial, moment_y, moment_z = np.zeros((ne, npt)), np.zeros((ne, npt)), np.zeros((ne, npt))
        max_strain = np.zeros(ne)
        trial_states = []
        for group, state in zip(self.groups, committed, strict=True):
            idx = group.elements
            sec = group.section
            inv_l0 = 1.0 / self.length0[idx]
            gen = np.einsum("pij,ej->epi", self.bhat, q_local[idx]) * inv_l0[:, None, None]  # (e, p, 3)
            strain = gen[..., 0:1] + sec.z_mm * gen[..., 1:2] - sec.y_mm * gen[..., 2:3]  # (e, p, f)
            resp = group.material.response(strain.ravel(), state)
            trial_states.append(resp.state)
            stress = resp.stress.reshape(strain.shape) * sec.fibre_area_mm2
            tangent = resp.tangent.reshape(strain.shape) * sec.fibre_area_mm2
            lever = np.stack([np.ones_like(sec.y_mm), sec.z_mm, -sec.y_mm])  # (3, f)
            resultant = stress @ lever.T  # (e, p, 3): N, M_y, M_z
            sec_tangent = (tangent[:, :, None, :] * lever) @ lever.T  # (e, p, 3, 3)
            weighted_bt = self.weights[:, None, None] * np.swapaxes(self.bhat, 1, 2)  # (p, 7, 3)
            f_local[idx] = (weighted_bt @ resultant[..., None]).sum(axis=1)[..., 0]
            k_local[idx] = (weighted_bt @ sec_tangent @ self.bhat).sum(axis=1) * inv_l0[:, None, None]
            axial[idx], moment_y[idx], moment_z[idx] = resultant[..., 0], resultant[..., 1], resultant[..., 2]
            max_strain[idx] = np.abs(strain).reshape(len(idx), -1).max(axis=1)

        gj_l = self.torsional_stiffness / self.length0
        torque = gj_l * (q_local[:, 4] - q_local[:, 1])
        f_local[:, 1] -= torque
        f_local[:, 4] += torque
        k_local[:, 1, 1] += gj_l
        k_local[:, 4, 4] += gj_l
        k_local[:, 1, 4] -= gj_l
        k_local[:, 4, 1] -= gj_l

        forces = np.einsum("eij,ei->ej", geo.b_global, f_local)
        return ElementEvaluation(
            forces=forces,
            local_forces=f_local,
            local_tangent=k_local,
            geometry=geo,
            trial_states=trial_states,
            axial_force=axial,
            moment_y=moment_y,
            moment_z=moment_z,
            torque=torque,
            max_fibre_strain=max_strain,
        )

    def tangent(self, ev: ElementEvaluation) -> np.ndarray:
        """Consistent element tangent (ne, 12, 12) in global dofs: Bᵀ K_l B + ∂(Bᵀ f_l)/∂d|f_l."""
        g = ev.geometry
        bg = g.b_global
        k = np.swapaxes(bg, 1, 2) @ ev.local_tangent @ bg
        return k + _geometric_stiffness(g, ev.local_forces)


def _geometric_stiffness(g: _Geometry, f_local: np.ndarray) -> np.ndarray:
    """∂(Bᵀ f_l)/∂d at fixed local forces f_l = (N, m_a, m_b), (m, 12, 12).

    With M_i = R_r H⁻ᵀ(θ̄_i) m_i (global), Bᵀ f_l = N r + S_aᵀ M_a + S_bᵀ M_b − Wᵀ (M_a + M_b);
    r = (−e1, 0, e1, 0), S_i selects the spin of node i, W is the frame spin.
    """
    m = f_local.shape[0]
    eye = np.eye(3)
    rr, w = g.rr, g.spin
    e1, e3 = rr[:, :, 0], rr[:, :, 2]
    inv_l = 1.0 / g.length
    axial = f_local[:, 0]
    moment_a = (rr @ np.swapaxes(_log_inverse_tangent(g.theta_a), 1, 2) @ f_local[:, 1:4, None])[..., 0]
    moment_b = (rr @ np.swapaxes(_log_inverse_tangent(g.theta_b), 1, 2) @ f_local[:, 4:7, None])[..., 0]
    moment_s = moment_a + moment_b
    # δM_i = −M̂_i W δd + R_r L_i δθ̄_i
    dm_a = -skew(moment_a) @ w + rr @ _log_inverse_tangent_derivative(g.theta_a, f_local[:, 1:4]) @ g.b_global[:, 1:4]
    dm_b = -skew(moment_b) @ w + rr @ _log_inverse_tangent_derivative(g.theta_b, f_local[:, 4:7]) @ g.b_global[:, 4:7]

    k = np.zeros((m, 12, 12))
    d = (eye - e1[:, :, None] * e1[:, None, :]) * inv_l[:, None, None]  # ∂e1/∂u_b
    nd = axial[:, None, None] * d
    k[:, 0:3, 0:3] += nd
    k[:, 0:3, 6:9] -= nd
    k[:, 6:9, 0:3] -= nd
    k[:, 6:9, 6:9] += nd
    k[:, 3:6] += dm_a
    k[:, 9:12] += dm_b
    k -= np.swapaxes(w, 1, 2) @ (dm_a + dm_b)

    # −∂(Wᵀ M_s)/∂d at fixed M_s; Wᵀ M_s = (h_ua, h_wa, −h_ua, h_wb) with
    # h_ua = (e1 × M_s + c e3)/l, c = q1 s1/q2, s1 = e1·M_s; h_wi = s1/(2 q2) q_i × e3
    zero = np.zeros((m, 3, 3))
    j_e1 = np.concatenate([-d, zero, d, zero], axis=2)
    j_l = np.concatenate([-e1, np.zeros((m, 3)), e1, np.zeros((m, 3))], axis=1)
    j_qa = np.concatenate([zero, -skew(g.qa), zero, zero], axis=2)
    j_qb = np.concatenate([zero, zero, zero, -skew(g.qb)], axis=2)
    j_q = 0.5 * (j_qa + j_qb)
    j_n = -skew(g.q) @ j_e1 + skew(e1) @ j_q
    q2 = g.q2[:, None]
    j_e3 = (eye - e3[:, :, None] * e3[:, None, :]) @ j_n / q2[:, :, None]
    j_q2 = np.einsum("mi,mij->mj", e3, j_n)
    j_q1 = np.einsum("mi,mij->mj", g.q, j_e1) + np.einsum("mi,mij->mj", e1, j_q)
    s1 = np.sum(e1 * moment_s, axis=-1)[:, None]
    j_s1 = np.einsum("mi,mij->mj", moment_s, j_e1)
    q1 = g.q1[:, None]
    c = q1 * s1 / q2
    j_c = (s1 * j_q1 + q1 * j_s1) / q2 - c / q2 * j_q2
    h_ua = (np.cross(e1, moment_s) + c * e3) * inv_l[:, None]
    j_hua = inv_l[:, None, None] * (
        -h_ua[:, :, None] * j_l[:, None, :]
        - skew(moment_s) @ j_e1
        + e3[:, :, None] * j_c[:, None, :]
        + c[:, :, None] * j_e3
    )
    kw = s1 / (2.0 * q2)
    j_kw = (j_s1 - s1 / q2 * j_q2) / (2.0 * q2)
    j_h = np.zeros((m, 12, 12))
    j_h[:, 0:3] = j_hua
    j_h[:, 6:9] = -j_hua
    for rows, qi, j_qi in ((slice(3, 6), g.qa, j_qa), (slice(9, 12), g.qb, j_qb)):
        j_h[:, rows] = np.cross(qi, e3)[:, :, None] * j_kw[:, None, :] + kw[:, :, None] * (
            -skew(e3) @ j_qi + skew(qi) @ j_e3
        )
    return k - j_h
