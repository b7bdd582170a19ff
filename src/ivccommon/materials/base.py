"""The interface every uniaxial fibre law offers the beam solver, and the linear elastic law.

A law is evaluated for a whole array of fibres at once. It is path dependent through a *state*
(a dict of per-fibre arrays). :meth:`UniaxialMaterial.response` never mutates the committed state:
it returns a trial state, which the solver commits only once a load step has converged. Stress is
in MPa (N/mm²), strain is dimensionless, the tangent dσ/dε is in MPa.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

State = dict[str, np.ndarray]


@dataclass(frozen=True)
class FibreResponse:
    """Stress (MPa), consistent tangent dσ/dε (MPa) and trial state for an array of fibre strains."""

    stress: np.ndarray
    tangent: np.ndarray
    state: State


class UniaxialMaterial(Protocol):
    """A 1D stress–strain law for beam fibres."""

    name: str

    @property
    def elastic_modulus_mpa(self) -> float:
        """Initial (small-strain) Young's modulus, MPa."""

    @property
    def poisson_ratio(self) -> float:
        """Poisson's ratio, for the elastic shear modulus G = E / (2(1 + ν))."""

    def initial_state(self, n_fibres: int) -> State:
        """The virgin state of ``n_fibres`` fibres."""

    def response(self, strain: np.ndarray, committed: State) -> FibreResponse:
        """Stress, tangent and trial state at ``strain`` (array) from the ``committed`` state."""


@dataclass(frozen=True)
class LinearElastic:
    """σ = E ε; no state. ``yield_strength_mpa`` is recorded for checks (the law itself stays elastic)."""

    name: str
    youngs_modulus_mpa: float
    poisson: float = 0.3
    yield_strength_mpa: float | None = None

    @property
    def elastic_modulus_mpa(self) -> float:
        return self.youngs_modulus_mpa

    @property
    def poisson_ratio(self) -> float:
        return self.poisson

    def initial_state(self, n_fibres: int) -> State:
        return {}

    def response(self, strain: np.ndarray, committed: State) -> FibreResponse:
        strain = np.asarray(strain, dtype=float)
        return FibreResponse(self.youngs_modulus_mpa * strain, np.full_like(strain, self.youngs_modulus_mpa), {})
