"""Crimping into a delivery sheath and release (issue 5); units mm, N, MPa.

Acceptance (tolerances stated where they are checked): the ``g2x-like`` catalog design crimps into a
3 mm sheath (every wire centreline within the sheath radius minus the wire radius + 0.05 mm, max
penetration < 0.05 mm), its prestrain is reported, reaches the nitinol loading plateau (> σ_L^S/E_A,
some martensite) and stays below 10 %; after release it is back in its free shape within 1 % of its
length; fewer steps give the same prestrain within 1 %. Unit checks of the sheath contact: its
tangent against finite differences, and a cantilever pushed at its tip against 3EI·δ/L³ (2 %).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from ivccommon.devices import catalog_design, design_facts, design_from_dict
from ivccommon.errors import InvalidInputError
from ivccommon.materials import LinearElastic, load_material
from ivccommon.placement import BeamModel, StaticSolver, circular_section
from ivccommon.placement.crimp import CrimpError, CrimpResult, SheathContact, crimp_and_release
from ivccommon.placement.device_model import beam_model_from_design

SHEATH_MM = 3.0
TOLERANCE_MM = 0.05


@pytest.fixture(scope="module")
def g2x() -> CrimpResult:
    return crimp_and_release(catalog_design("g2x-like"), sheath_diameter_mm=SHEATH_MM)


def one_leg_design(material: str = "stainless-steel", hub_radius: float = 0.8) -> dict:
    """A one-wire 'filter': a straight conical leg from a sleeve, 30 mm long, Ø 0.3 mm wire."""
    t = np.linspace(0.0, 1.0, 9)
    leg = np.column_stack([0.5 + 7.5 * t, np.zeros_like(t), 0.5 + 29.5 * t])
    nodes = {"apex": [0.0, 0.0, 0.0]} | {f"w-{k:02d}": [float(c) for c in p] for k, p in enumerate(leg)}
    return {
        "name": "one-leg",
        "title": "one straight leg",
        "generic": True,
        "indicated_caval_diameter_mm": [10, 20],
        "length_mm": 30.0,
        "material": material,
        "nodes": nodes,
        "members": [
            {
                "name": "leg1",
                "kind": "leg",
                "nodes": list(nodes)[1:],
                "section": {"shape": "circular", "diameter_mm": 0.3},
            }
        ],
        "rigid_parts": [
            {
                "name": "sleeve",
                "kind": "sleeve",
                "nodes": ["apex", "w-00"],
                "radius_mm": hub_radius,
                "length_mm": 1.0,
                "center_mm": [0.0, 0.0, 0.5],
            }
        ],
    }


# ----------------------------------------------------------------- the sheath contact
def test_sheath_contact_tangent_is_minus_the_force_derivative():
    rng = np.random.default_rng(5)
    n = 6
    positions = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(0, 10, n)])
    positions[0, :2] = [0.0, 0.0]  # on the axis: never in contact
    rotations = np.tile(np.eye(3), (n, 1, 1))
    radius = float(np.median(np.hypot(positions[:, 0], positions[:, 1])))
    sheath = SheathContact(n, np.arange(n), np.full(n, 0.1), 50.0, radius)
    force, stiffness = sheath(positions, rotations)
    gap = sheath.penetration(positions)
    inside = gap <= 0
    assert np.all(force[inside] == 0.0) and np.any(~inside)
    r = np.hypot(positions[:, 0], positions[:, 1])
    assert np.linalg.norm(force[~inside, :2], axis=1) == pytest.approx(50.0 * gap[~inside])
    assert np.all(np.einsum("ij,ij->i", force[~inside, :2], positions[~inside, :2]) < 0)  # inward
    assert np.all(force[:, 2:] == 0.0)  # frictionless: no axial force, no moment
    h = 1e-6
    dense = stiffness.toarray()
    for node in range(n):
        if abs(gap[node]) < 1e-3 or r[node] < 1e-3:
            continue
        for dof in range(3):
            plus, minus = positions.copy(), positions.copy()
            plus[node, dof] += h
            minus[node, dof] -= h
            column = -(sheath(plus, rotations)[0] - sheath(minus, rotations)[0]).ravel() / (2 * h)
            assert dense[:, 6 * node + dof] == pytest.approx(column, abs=1e-5 * 50.0)


def test_sheath_pushing_a_cantilever_tip_gives_the_tip_force_3EI_delta_over_L3():
    length, offset, diameter, modulus = 40.0, 5.0, 0.4, 200000.0
    section = circular_section(diameter)
    model = BeamModel()
    z = np.linspace(0.0, length, 9)
    nodes = model.add_nodes(np.column_stack([np.full_like(z, offset), np.zeros_like(z), z]))
    model.add_polyline(list(nodes), section, LinearElastic("steel", modulus))
    model.fix(int(nodes[0]))
    tip = int(nodes[-1])
    ei = modulus * section.i_z_mm4
    k_beam = 3.0 * ei / length**3
    delta = 1e-3 * length  # small: linear range
    wire_radius = 0.5 * diameter
    sheath = SheathContact(model.n_nodes, [tip], [wire_radius], 50.0 * k_beam, offset + wire_radius - delta)
    model.add_external(sheath)
    result = StaticSolver(model).load_control(n_steps=1)
    assert result.converged
    tip_displacement = -result.displacements[tip, 0]
    contact_force = sheath.stiffness * float(sheath.penetration(result.positions)[0])
    assert contact_force == pytest.approx(k_beam * tip_displacement, rel=0.02)  # tip force 3EI·δ/L³
    assert tip_displacement == pytest.approx(delta * sheath.stiffness / (sheath.stiffness + k_beam), rel=0.02)
    assert result.reactions[nodes[0], 0] == pytest.approx(contact_force, rel=0.02)  # the clamp reacts it
    assert abs(result.displacements[tip, 1]) < 1e-12 * length  # radial push, no sideways motion


# ----------------------------------------------------------------- the device model
def test_device_model_maps_members_parts_and_strut_orientation():
    design = catalog_design("option-like")  # laser-cut: rectangular struts
    device = beam_model_from_design(design)
    assert device.n_elements == sum(len(m.nodes) - 1 for m in design.members)
    assert len(device.materials) == 1 and set(device.rigid_masters) == {p.name for p in design.rigid_parts}
    master = device.rigid_masters[design.rigid_parts[0].name]
    assert device.model.coordinates[master] == pytest.approx(design.rigid_parts[0].center_mm)
    assert set(device.model.ties.values()) == {master}
    solver = StaticSolver(device.model)  # the strut frames: local z (thickness) is radial
    frames = solver.beams.frames
    x = device.model.coordinates
    conn = solver.beams.connectivity
    mid = 0.5 * (x[conn[:, 0]] + x[conn[:, 1]])
    radial = np.column_stack([mid[:, :2], np.zeros(len(mid))])
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    along = np.abs(np.einsum("ij,ij->i", frames[:, :, 1], radial))  # local y (width) ⟂ radial
    assert np.mean(along < 1e-9) > 0.9
    sub = beam_model_from_design(design, subdivide=2)
    assert sub.n_elements == 2 * device.n_elements


# ----------------------------------------------------------------- g2x-like acceptance
def test_g2x_crimps_into_the_sheath(g2x):
    design = catalog_design("g2x-like")
    wire_radius = 0.5 * design.members[0].section.diameter_mm
    limit = SHEATH_MM / 2 - wire_radius + TOLERANCE_MM
    crimped = g2x.crimped_positions[g2x.device.wire_nodes]
    assert np.hypot(crimped[:, 0], crimped[:, 1]).max() <= limit
    assert g2x.crimped_max_radius_mm <= limit
    assert g2x.max_penetration_mm < TOLERANCE_MM
    assert g2x.crimped_length_mm > g2x.free_length_mm  # frictionless sheath: the filter elongates
    assert g2x.free_length_mm == pytest.approx(design_facts(design).length_mm, abs=0.01)


def test_g2x_prestrain_reaches_the_plateau_and_stays_sane(g2x):
    nitinol = load_material("nitinol")
    plateau_start = nitinol.critical_stresses.loading_start_mpa / nitinol.elastic_modulus_mpa
    assert 0.01 < g2x.prestrain < 0.10
    assert g2x.prestrain > plateau_start
    assert g2x.max_martensite_fraction is not None and g2x.max_martensite_fraction > 0.0
    assert 0.0 < g2x.transformed_fibre_share < 1.0
    assert set(g2x.prestrain_by_member) == {m.name for m in catalog_design("g2x-like").members}
    assert max(g2x.prestrain_by_member.values()) == pytest.approx(g2x.prestrain)
    crimp_strains = [h["max_fibre_strain"] for h in g2x.strain_history if h["phase"] == "crimp"]
    assert crimp_strains[-1] == pytest.approx(g2x.prestrain, rel=1e-6)


def test_g2x_returns_to_its_free_shape(g2x):
    design = catalog_design("g2x-like")
    assert g2x.return_error_fraction < 0.01
    assert g2x.return_error_mm == pytest.approx(g2x.return_error_fraction * design.length_mm)
    distance = np.linalg.norm(g2x.released_positions - g2x.free_positions, axis=1)
    assert distance.max() < 0.01 * design.length_mm
    assert g2x.strain_history[-1]["contact_nodes"] == 0
    summary = json.loads(json.dumps(g2x.to_json()))
    for key in ("prestrain", "return_error_mm", "newton_iterations", "wall_seconds", "max_penetration_mm"):
        assert key in summary
    assert summary["newton_iterations"] == sum(h["iterations"] for h in g2x.strain_history)


def test_g2x_prestrain_does_not_depend_on_the_step_count(g2x):
    coarse = crimp_and_release(catalog_design("g2x-like"), sheath_diameter_mm=SHEATH_MM, steps=20)
    assert coarse.prestrain == pytest.approx(g2x.prestrain, rel=0.01)
    assert coarse.crimped_max_radius_mm == pytest.approx(g2x.crimped_max_radius_mm, abs=0.01)
    assert coarse.return_error_fraction < 0.01


# ----------------------------------------------------------------- small designs, errors
def test_linear_elastic_leg_crimps_and_releases_along_the_same_path():
    calls = []
    result = crimp_and_release(
        design_from_dict(one_leg_design()), sheath_diameter_mm=2.0, steps=8, progress=lambda f, m: calls.append((f, m))
    )
    assert result.return_error_fraction < 1e-6
    assert result.max_martensite_fraction is None
    crimp = {h["sheath_diameter_mm"]: h["max_fibre_strain"] for h in result.strain_history if h["phase"] == "crimp"}
    release = {h["sheath_diameter_mm"]: h["max_fibre_strain"] for h in result.strain_history if h["phase"] == "release"}
    common = sorted(set(crimp) & set(release))
    assert len(common) >= 6
    for d in common:  # elastic: no hysteresis
        assert release[d] == pytest.approx(crimp[d], rel=1e-4, abs=1e-9)
    fractions = [f for f, _ in calls]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    assert result.prestrain > 290.0 / 193000.0
    assert any("elastic limit" in w for w in result.warnings)  # 316L beyond yield: flagged


def test_crimp_reports_failure_and_bad_input():
    design = design_from_dict(one_leg_design())
    with pytest.raises(CrimpError, match="no equilibrium at sheath diameter"):
        crimp_and_release(design, sheath_diameter_mm=2.0, steps=1, max_iterations=1, max_cutbacks=1)
    with pytest.raises(InvalidInputError, match="does not fit"):
        crimp_and_release(design_from_dict(one_leg_design(hub_radius=1.2)), sheath_diameter_mm=2.0)
    with pytest.raises(InvalidInputError, match="sheath_diameter_mm"):
        crimp_and_release(design, sheath_diameter_mm=-1.0)
