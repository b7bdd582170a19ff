"""Superelastic nitinol for beam fibres: the 1D Auricchio–Taylor law (docs/science.md §5).

Units: stress and moduli in MPa (N/mm²), strain dimensionless, temperature in °C, the
Clausius–Clapeyron slopes dσ/dT in MPa/K.

Why this is our own code: no maintained Python library offers the Auricchio–Taylor superelastic law
for an array of beam fibres (the commercial implementations live inside Abaqus as a built-in UMAT,
the open ones inside C++/Fortran FE codes). The update below follows the idea of OpenSees
``SMAMaterial`` (backward Euler on the linear kinetic rule has a closed form when E_A = E_M) but is
written from the equations, not from that code.

The law, per fibre (symmetric in tension and compression)::

    σ = E(ξ) (ε − ε_L ξ sign σ),        E(ξ) = E_A + ξ (E_M − E_A),        ξ ∈ [0, 1]

with the linear kinetic rules of Auricchio & Taylor, F = |σ|:

    forward  A→M, while F rises in [σ_L^S, σ_L^E]:   dξ = (1 − ξ) dF / (σ_L^E − F)
    reverse  M→A, while F falls in [σ_U^E, σ_U^S]:   dξ =      ξ  dF / (F − σ_U^E)

and critical stresses that shift with temperature, σ_crit(T) = σ_crit(T0) + (dσ/dT)(T − T0).

Integration: backward Euler from the committed state, with the transformation activated where the
elastic path of the step crosses the start stress (F_a = max(F_n, σ_L^S) forward,
F_a = min(F_n, σ_U^S) reverse). For these linear rules backward Euler is exact:

    forward  1 − ξ = (1 − ξ_n) (σ_L^E − F) / (σ_L^E − F_a)
    reverse      ξ =      ξ_n  (F − σ_U^E) / (F_a − σ_U^E)

so ξ is affine in F on each branch, ξ = a + b F, and monotonic paths give the same answer for any
step size. The stress then solves the scalar equation

    g(F) = F / E(a + b F) + ε_L (a + b F) − |ε| = 0

in closed form when E_A = E_M, and otherwise by a bracketed (Newton + bisection) iteration,
vectorised over all fibres. The consistent tangent is dσ/dε = 1 / g'(F) on a transformation branch
and E(ξ_n) on an elastic one. A step that completes the reverse transformation (ξ reaches 0) goes on
from the austenite state, so a single step may cross zero stress and start transforming the other
way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ivccommon.errors import InvalidInputError
from ivccommon.materials.base import FibreResponse, State

_NEWTON_MAX_ITERATIONS = 200
_NEWTON_RTOL = 1e-13


class CriticalStresses(NamedTuple):
    """Transformation stresses (MPa, magnitudes) at the material's temperature."""

    loading_start_mpa: float
    loading_end_mpa: float
    unloading_start_mpa: float
    unloading_end_mpa: float


@dataclass(frozen=True, kw_only=True)
class AuricchioTaylor:
    """The 1D Auricchio–Taylor superelastic law (all keyword arguments).

    Parameters follow docs/science.md §5, Table 1: E_A, ν_A, E_M, ν_M, ε_L, (dσ/dT)_L, σ_L^S, σ_L^E,
    T0, (dσ/dT)_U, σ_U^S, σ_U^E, and the temperature of use ``temperature_c`` (°C, default 37).

    State keys (one array entry per fibre): ``xi`` martensite fraction in [0, 1], ``stress`` signed
    stress in MPa, ``strain`` total strain (kept for diagnostics; the update does not need it).
    """

    e_austenite_mpa: float
    nu_austenite: float
    e_martensite_mpa: float
    nu_martensite: float
    transformation_strain: float
    loading_slope_mpa_per_k: float
    loading_start_mpa: float
    loading_end_mpa: float
    reference_temperature_c: float
    unloading_slope_mpa_per_k: float
    unloading_start_mpa: float
    unloading_end_mpa: float
    temperature_c: float = 37.0
    name: str = "nitinol"

    def __post_init__(self) -> None:
        where = f"material {self.name!r}"
        for field in ("e_austenite_mpa", "e_martensite_mpa"):
            value = getattr(self, field)
            if not (np.isfinite(value) and value > 0):
                raise InvalidInputError(f"{where}: {field} must be a positive modulus in MPa, got {value}")
        for field in ("nu_austenite", "nu_martensite"):
            value = getattr(self, field)
            if not 0 <= value < 0.5:
                raise InvalidInputError(f"{where}: {field} must be in [0, 0.5), got {value}")
        if not 0 < self.transformation_strain < 0.2:
            raise InvalidInputError(
                f"{where}: transformation_strain must be in (0, 0.2), got {self.transformation_strain}"
            )
        if not np.isfinite(self.temperature_c):
            raise InvalidInputError(f"{where}: temperature_c must be finite, got {self.temperature_c}")
        c = self.critical_stresses
        if c.unloading_end_mpa <= 0:
            limit = ""
            if self.unloading_slope_mpa_per_k > 0:
                t_min = self.reference_temperature_c - self.unloading_end_mpa / self.unloading_slope_mpa_per_k
                limit = f" (need temperature_c > {t_min:.4g} °C)"
            raise InvalidInputError(
                f"{where}: temperature_c = {self.temperature_c} °C gives a reverse transformation end stress "
                f"σ_U^E(T) = {c.unloading_end_mpa:.4g} MPa ≤ 0 (unloading_end_mpa): superelasticity is lost{limit}"
            )
        if not (c.unloading_end_mpa < c.unloading_start_mpa <= c.loading_start_mpa < c.loading_end_mpa):
            raise InvalidInputError(
                f"{where} at temperature_c = {self.temperature_c} °C: the critical stresses must satisfy "
                "unloading_end_mpa < unloading_start_mpa <= loading_start_mpa < loading_end_mpa, "
                f"got {tuple(round(x, 6) for x in c)} MPa"
            )

    # --- UniaxialMaterial protocol -------------------------------------------------------------------------------
    @property
    def elastic_modulus_mpa(self) -> float:
        return self.e_austenite_mpa

    @property
    def poisson_ratio(self) -> float:
        return self.nu_austenite

    def initial_state(self, n_fibres: int) -> State:
        return {"xi": np.zeros(n_fibres), "stress": np.zeros(n_fibres), "strain": np.zeros(n_fibres)}

    def response(self, strain: np.ndarray, committed: State) -> FibreResponse:
        eps = np.asarray(strain, dtype=float)
        shape = eps.shape
        eps = eps.reshape(-1)
        missing = {"xi", "stress"} - set(committed)
        if missing:
            raise InvalidInputError(
                f"material {self.name!r}: committed state lacks {sorted(missing)} (use initial_state)"
            )
        xi_n = _per_fibre(committed["xi"], shape)
        sig_n = _per_fibre(committed["stress"], shape)

        sig, tan, xi, reverted = self._step(eps, xi_n, sig_n)
        if reverted.any():
            # the reverse transformation completed inside the step: carry on from austenite
            zeros = np.zeros(int(reverted.sum()))
            sig[reverted], tan[reverted], xi[reverted], _ = self._step(eps[reverted], zeros, zeros)
        state = {"xi": xi.reshape(shape), "stress": sig.copy().reshape(shape), "strain": eps.copy().reshape(shape)}
        return FibreResponse(sig.reshape(shape), tan.reshape(shape), state)

    # --- helpers ---------------------------------------------------------------------------------------------------
    @property
    def critical_stresses(self) -> CriticalStresses:
        """σ_L^S, σ_L^E, σ_U^S, σ_U^E (MPa) shifted to ``temperature_c``."""
        dt = self.temperature_c - self.reference_temperature_c
        return CriticalStresses(
            self.loading_start_mpa + self.loading_slope_mpa_per_k * dt,
            self.loading_end_mpa + self.loading_slope_mpa_per_k * dt,
            self.unloading_start_mpa + self.unloading_slope_mpa_per_k * dt,
            self.unloading_end_mpa + self.unloading_slope_mpa_per_k * dt,
        )

    def modulus(self, xi: np.ndarray) -> np.ndarray:
        """E(ξ) = E_A + ξ (E_M − E_A), MPa."""
        return self.e_austenite_mpa + np.asarray(xi, dtype=float) * (self.e_martensite_mpa - self.e_austenite_mpa)

    def _step(
        self, eps: np.ndarray, xi_n: np.ndarray, sig_n: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One backward-Euler update; returns σ, dσ/dε, ξ and the mask of fibres whose ξ reached 0 on reversal."""
        c = self.critical_stresses
        e_a, e_m, eps_l = self.e_austenite_mpa, self.e_martensite_mpa, self.transformation_strain

        # work in the frame of the current sign: ξ > 0 keeps the sign of the committed stress
        s = np.where(xi_n > 0, np.sign(sig_n), 0.0)
        s = np.where(s == 0, np.sign(eps), s)
        s = np.where(s == 0, 1.0, s)
        e = s * eps
        f_n = s * sig_n

        e_n = self.modulus(xi_n)
        f_tr = e_n * (e - eps_l * xi_n)
        f_act_fwd = np.maximum(f_n, c.loading_start_mpa)
        f_act_rev = np.minimum(f_n, c.unloading_start_mpa)
        forward = (xi_n < 1.0) & (f_tr > f_act_fwd)
        reverse = (xi_n > 0.0) & (f_tr < f_act_rev) & ~forward

        f = f_tr.copy()
        tan = e_n.copy()
        xi = xi_n.copy()
        reverted = np.zeros(eps.shape, dtype=bool)

        if forward.any():
            # past the plateau end: fully martensitic, elastic with E_M
            past = forward & (e >= c.loading_end_mpa / e_m + eps_l)
            xi[past] = 1.0
            f[past] = e_m * (e[past] - eps_l)
            tan[past] = e_m
            on = forward & ~past
            if on.any():
                hi = np.full(int(on.sum()), c.loading_end_mpa)
                lo = np.minimum(f_act_fwd[on], hi)
                width = np.maximum(hi - lo, 1e-12 * c.loading_end_mpa)
                b = (1.0 - xi_n[on]) / width
                a = 1.0 - b * c.loading_end_mpa
                f[on], tan[on] = self._solve(a, b, e[on], lo, hi)
                xi[on] = np.clip(a + b * f[on], xi_n[on], 1.0)

        if reverse.any():
            width_all = f_act_rev - c.unloading_end_mpa
            full = reverse & ((e <= c.unloading_end_mpa / e_a) | (width_all <= 1e-12 * c.unloading_start_mpa))
            reverted |= full
            on = reverse & ~full
            if on.any():
                lo = np.full(int(on.sum()), c.unloading_end_mpa)
                hi = f_act_rev[on]
                b = xi_n[on] / width_all[on]
                a = -b * c.unloading_end_mpa
                f[on], tan[on] = self._solve(a, b, e[on], lo, hi)
                xi[on] = np.clip(a + b * f[on], 0.0, xi_n[on])

        return s * f, tan, xi, reverted

    def _solve(
        self, a: np.ndarray, b: np.ndarray, e: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Root F in [lo, hi] of g(F) = F/E(a + bF) + ε_L (a + bF) − e, with g(lo) ≤ 0 ≤ g(hi); returns F, 1/g'(F)."""
        e_a, eps_l = self.e_austenite_mpa, self.transformation_strain
        d_e = self.e_martensite_mpa - self.e_austenite_mpa
        if d_e == 0.0:
            compliance = 1.0 / e_a + eps_l * b
            f = np.clip((e - eps_l * a) / compliance, lo, hi)
            return f, 1.0 / compliance

        def g_and_slope(f: np.ndarray, a: np.ndarray, b: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            xi = a + b * f
            mod = e_a + d_e * xi
            g = f / mod + eps_l * xi - e
            slope = (mod - f * d_e * b) / mod**2 + eps_l * b
            return g, slope

        lo = lo.copy()
        hi = hi.copy()
        # start from the constant-modulus closed form with the modulus at the middle of the bracket
        mod0 = e_a + d_e * (a + b * 0.5 * (lo + hi))
        f = np.clip((e - eps_l * a) / (1.0 / mod0 + eps_l * b), lo, hi)
        active = np.ones(f.shape, dtype=bool)
        for _ in range(_NEWTON_MAX_ITERATIONS):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            fa = f[idx]
            g, slope = g_and_slope(fa, a[idx], b[idx], e[idx])
            below = g < 0
            lo[idx] = np.where(below, fa, lo[idx])
            hi[idx] = np.where(below, hi[idx], fa)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = g / slope
            newton = fa - step
            scale = np.maximum(np.abs(fa), 1.0)
            # a converged Newton step may land on the bracket end it just set: accept it before safeguarding
            converged = np.isfinite(step) & (slope > 0) & (np.abs(step) <= _NEWTON_RTOL * scale)
            bad = ~converged & (~np.isfinite(newton) | (newton <= lo[idx]) | (newton >= hi[idx]) | (slope <= 0))
            f[idx] = np.where(bad, 0.5 * (lo[idx] + hi[idx]), newton)
            done = converged | (hi[idx] - lo[idx] <= _NEWTON_RTOL * scale)
            active[idx[done]] = False
        _, slope = g_and_slope(f, a, b, e)
        return f, 1.0 / slope


def _per_fibre(values: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A committed state array as a flat array matching the strain array (same size, or broadcast)."""
    arr = np.asarray(values, dtype=float)
    if arr.size == int(np.prod(shape)):
        return arr.reshape(-1)
    try:
        return np.broadcast_to(arr, shape).reshape(-1)
    except ValueError as exc:
        raise InvalidInputError(f"state of {arr.size} fibres does not match a strain array of shape {shape}") from exc
