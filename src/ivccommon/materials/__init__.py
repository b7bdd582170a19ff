"""Uniaxial material laws for beam fibres (units: MPa, strain dimensionless, temperature °C)."""

from ivccommon.materials.base import FibreResponse, LinearElastic, State, UniaxialMaterial
from ivccommon.materials.library import (
    DEFAULT_MATERIAL,
    LinearElasticRecord,
    SuperelasticRecord,
    list_materials,
    load_material,
    material_names,
    material_record,
)
from ivccommon.materials.nitinol import AuricchioTaylor, CriticalStresses

__all__ = [
    "DEFAULT_MATERIAL",
    "AuricchioTaylor",
    "CriticalStresses",
    "FibreResponse",
    "LinearElastic",
    "LinearElasticRecord",
    "State",
    "SuperelasticRecord",
    "UniaxialMaterial",
    "list_materials",
    "load_material",
    "material_names",
    "material_record",
]
