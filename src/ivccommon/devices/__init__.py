"""IVC filter designs as wire graphs (mm, device axis +z, apex at the origin, free configuration).

The built-in catalog holds *generic* designs inspired by public facts about commercial filters, never a
manufacturer's geometry; see :mod:`ivccommon.devices.model` for the file format and
:mod:`ivccommon.devices.generic` for the builders.
"""

from ivccommon.devices.model import (
    DeployedFilter,
    DesignFacts,
    DesignSummary,
    FilterDesign,
    catalog_design,
    catalog_names,
    design_facts,
    design_from_dict,
    design_from_json,
    design_summary,
    load_design,
    wire_contacts,
    wire_graph,
)

__all__ = [
    "DesignFacts",
    "DeployedFilter",
    "DesignSummary",
    "FilterDesign",
    "catalog_design",
    "catalog_names",
    "design_facts",
    "design_from_dict",
    "design_from_json",
    "design_summary",
    "load_design",
    "wire_contacts",
    "wire_graph",
]
