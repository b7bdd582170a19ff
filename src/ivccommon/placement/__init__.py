"""Virtual placement: a large-displacement 3D co-rotational beam solver for filter wires.

Why our own: no maintained Python library offers large-rotation 3D beams with fibre sections and
a superelastic fibre law. Units: mm, N, MPa (N/mm²), rad.
"""

from ivccommon.placement.beam import CorotationalBeams, ElementGroup, rotation_exp, rotation_log
from ivccommon.placement.sections import (
    FibreSection,
    circular_section,
    rectangle_torsion_constant,
    rectangular_section,
)
from ivccommon.placement.solver import (
    DOF_NAMES,
    BeamModel,
    ExternalForce,
    LoadPath,
    SolverResult,
    SolverSettings,
    StaticSolver,
)

__all__ = [
    "DOF_NAMES",
    "BeamModel",
    "CorotationalBeams",
    "ElementGroup",
    "ExternalForce",
    "FibreSection",
    "LoadPath",
    "SolverResult",
    "SolverSettings",
    "StaticSolver",
    "circular_section",
    "rectangle_torsion_constant",
    "rectangular_section",
    "rotation_exp",
    "rotation_log",
]
