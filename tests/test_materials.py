"""Tests of the fibre material laws and the material library (docs/science.md §5 and §9).

Tolerances are stated at each assertion. Closed forms for the §9 case (constant E = 60000 MPa,
ε_L = 0.075, σ_L 520/600, σ_U 300/200 MPa): the loading plateau runs from ε = σ_L^S/E to σ_L^E/E + ε_L
with tangent 1/(1/E + ε_L/(σ_L^E − σ_L^S)); the unloading plateau from σ_U^S/E + ε_L to σ_U^E/E with
tangent 1/(1/E + ε_L/(σ_U^S − σ_U^E)).
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from ivccommon.errors import InvalidInputError
from ivccommon.materials import (
    AuricchioTaylor,
    LinearElastic,
    UniaxialMaterial,
    list_materials,
    load_material,
    material_names,
    material_record,
)
from ivccommon.materials.library import DATA_DIR

E = 60000.0
EPS_L = 0.075
SLS, SLE, SUS, SUE = 520.0, 600.0, 300.0, 200.0
K_LOAD = 1.0 / (1.0 / E + EPS_L / (SLE - SLS))
K_UNLOAD = 1.0 / (1.0 / E + EPS_L / (SUS - SUE))


def section9(**overrides) -> AuricchioTaylor:
    params = dict(
        e_austenite_mpa=E,
        nu_austenite=0.3,
        e_martensite_mpa=E,
        nu_martensite=0.3,
        transformation_strain=EPS_L,
        loading_slope_mpa_per_k=6.7,
        loading_start_mpa=SLS,
        loading_end_mpa=SLE,
        reference_temperature_c=37.0,
        unloading_slope_mpa_per_k=6.7,
        unloading_start_mpa=SUS,
        unloading_end_mpa=SUE,
        temperature_c=37.0,
        name="section9",
    )
    params.update(overrides)
    return AuricchioTaylor(**params)


def make(name: str) -> AuricchioTaylor:
    """The §9 material, a shipped set, or the Table 1 set with a martensite stiffer than austenite (E_M > E_A)."""
    if name == "section9":
        return section9()
    if name == "stiff-martensite":
        return dataclasses.replace(load_material("nitinol"), e_martensite_mpa=70000.0, name=name)
    return load_material(name)


def run(material: UniaxialMaterial, strains, state=None):
    """Strain-driven path, committing every step; returns stress, tangent, ξ (arrays over steps) and the state."""
    strains = np.asarray(strains, dtype=float)
    n = strains.shape[1] if strains.ndim == 2 else 1
    state = material.initial_state(n) if state is None else state
    sig, tan, xi = [], [], []
    for eps in strains:
        r = material.response(np.atleast_1d(eps), state)
        state = r.state
        sig.append(r.stress.copy())
        tan.append(r.tangent.copy())
        xi.append(state["xi"].copy())
    return np.squeeze(np.array(sig)), np.squeeze(np.array(tan)), np.squeeze(np.array(xi)), state


def state_at(material: UniaxialMaterial, history, n: int = 1):
    """Committed state after the strain path ``history`` (fine steps)."""
    return run(material, np.repeat(np.asarray(history, dtype=float)[:, None], n, axis=1))[3]


def path(*knots: float, step: float = 1e-3) -> np.ndarray:
    """Piecewise linear strain path through ``knots`` (starting after the first), about ``step`` apart."""
    pieces = []
    for a, b in zip(knots[:-1], knots[1:], strict=True):
        n = max(1, int(np.ceil(abs(b - a) / step)))
        pieces.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(pieces)


def line_intersection(p1, p2, q1, q2) -> tuple[float, float]:
    """Intersection of the line through points p1, p2 with the line through q1, q2 (ε, σ)."""
    k1 = (p2[1] - p1[1]) / (p2[0] - p1[0])
    k2 = (q2[1] - q1[1]) / (q2[0] - q1[0])
    x = (q1[1] - p1[1] + k1 * p1[0] - k2 * q1[0]) / (k1 - k2)
    return x, p1[1] + k1 * (x - p1[0])


def stress_at(material, state, eps):
    return material.response(np.array([eps]), state).stress[0]


# --- §9 loop with constant E --------------------------------------------------------------------------------------


def test_section9_loading_plateau_matches_closed_form():
    m = section9()
    v = m.initial_state(1)
    pts = {e: (e, stress_at(m, v, e)) for e in (0.002, 0.004, 0.03, 0.06, 0.09, 0.095)}
    start, s_start = line_intersection(pts[0.002], pts[0.004], pts[0.03], pts[0.06])
    end, s_end = line_intersection(pts[0.03], pts[0.06], pts[0.09], pts[0.095])
    # closed form: 0.008667 and 0.085 (science.md §9), relative error < 1e-6
    assert start == pytest.approx(SLS / E, rel=1e-6)
    assert start == pytest.approx(0.008667, abs=5e-7)
    assert end == pytest.approx(SLE / E + EPS_L, rel=1e-6)
    assert s_start == pytest.approx(SLS, rel=1e-6)
    assert s_end == pytest.approx(SLE, rel=1e-6)
    # plateau tangent: algorithmic tangent and secant both 1/(1/E + ε_L/Δσ) ≈ 1048 MPa, rel < 1e-6
    sig, tan, xi, _ = run(m, path(0.0, 0.084))
    on_plateau = (xi > 0) & (xi < 1)
    assert on_plateau.sum() > 50
    np.testing.assert_allclose(tan[on_plateau], K_LOAD, rtol=1e-6)
    assert (pts[0.06][1] - pts[0.03][1]) / 0.03 == pytest.approx(K_LOAD, rel=1e-6)
    assert K_LOAD == pytest.approx(1048.0, abs=0.5)


def test_section9_unloading_plateau_matches_closed_form():
    m = section9()
    top = state_at(m, path(0.0, 0.10))
    assert top["xi"][0] == 1.0
    assert top["stress"][0] == pytest.approx(E * (0.10 - EPS_L), rel=1e-12)
    pts = {e: (e, stress_at(m, top, e)) for e in (0.095, 0.09, 0.05, 0.02, 0.002, 0.001)}
    start, s_start = line_intersection(pts[0.095], pts[0.09], pts[0.05], pts[0.02])
    end, s_end = line_intersection(pts[0.05], pts[0.02], pts[0.002], pts[0.001])
    # closed form: 0.080 and 0.00333 (science.md §9), relative error < 1e-6
    assert start == pytest.approx(SUS / E + EPS_L, rel=1e-6)
    assert start == pytest.approx(0.080, rel=1e-6)
    assert end == pytest.approx(SUE / E, rel=1e-6)
    assert end == pytest.approx(0.00333, abs=5e-6)
    assert s_start == pytest.approx(SUS, rel=1e-6)
    assert s_end == pytest.approx(SUE, rel=1e-6)
    sig, tan, xi, _ = run(m, path(0.10, 0.004), state=copy.deepcopy(top))
    on_plateau = (xi > 0) & (xi < 1)
    assert on_plateau.sum() > 50
    np.testing.assert_allclose(tan[on_plateau], K_UNLOAD, rtol=1e-6)
    assert (pts[0.05][1] - pts[0.02][1]) / 0.03 == pytest.approx(K_UNLOAD, rel=1e-6)
    assert K_UNLOAD == pytest.approx(1304.0, abs=0.5)


def test_section9_hysteresis_and_no_residual_strain():
    m = section9()
    up = path(0.0, 0.10)
    down = path(0.10, 0.0)
    s_up, _, xi_up, top = run(m, up)
    s_down, _, xi_down, bottom = run(m, down, state=top)
    # loading and unloading follow different paths: at ε = 0.04 the closed forms (rel < 1e-9) differ by ~305 MPa
    i_up = int(np.argmin(np.abs(up - 0.04)))
    i_down = int(np.argmin(np.abs(down - 0.04)))
    assert s_up[i_up] == pytest.approx(SLS + K_LOAD * (0.04 - SLS / E), rel=1e-9)
    assert s_down[i_down] == pytest.approx(SUE + K_UNLOAD * (0.04 - SUE / E), rel=1e-9)
    assert s_up[i_up] - s_down[i_down] > 300.0
    loop = np.concatenate([[0.0], up, down])
    sig = np.concatenate([[0.0], s_up, s_down])
    dissipated = np.trapezoid(sig, loop)  # ∮σ dε, MPa = MJ/m³
    assert dissipated > 20.0
    # back at ε = 0: σ = 0, ξ = 0 (abs 1e-9); the zero-stress strain of the unloaded state is 0 (abs 1e-9)
    assert abs(bottom["stress"][0]) < 1e-9
    assert bottom["xi"][0] == 0.0
    near = state_at(m, np.concatenate([up, path(0.10, 0.002)]))
    r = m.response(np.array([0.002]), near)
    eps_zero = 0.002 - r.stress[0] / r.tangent[0]
    assert abs(eps_zero) < 1e-9
    assert abs(m.response(np.array([eps_zero]), near).stress[0]) < 1e-9 * E


@pytest.mark.parametrize("name", ["section9", "nitinol", "nitinol-abaqus"])
@pytest.mark.parametrize("start,stop", [(0.0, 0.07), (0.0, 0.12), (0.10, 0.03), (0.10, 0.0), (0.0, -0.09)])
def test_monotonic_paths_do_not_depend_on_step_size(name, start, stop):
    m = make(name)
    s0 = state_at(m, path(0.0, 0.10)) if start == 0.10 else m.initial_state(1)
    results = []
    for n in (1, 3, 17, 1000):
        sig, tan, xi, st = run(m, np.linspace(start, stop, n + 1)[1:], state=copy.deepcopy(s0))
        results.append((np.atleast_1d(sig)[-1], np.atleast_1d(tan)[-1], st["xi"][0]))
    for sig, tan, xi in results[1:]:
        # same end point for 1, 3, 17 and 1000 steps: rel < 1e-9 (abs 1e-9 MPa near zero stress)
        assert sig == pytest.approx(results[0][0], rel=1e-9, abs=1e-9)
        assert tan == pytest.approx(results[0][1], rel=1e-9)
        assert xi == pytest.approx(results[0][2], rel=1e-9, abs=1e-12)


# --- the Table 1 set ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("temperature,shift", [(37.0, 0.0), (47.0, 67.0)])
def test_table1_nitinol_plateaus_and_temperature_shift(temperature, shift):
    m = load_material("nitinol", temperature_c=temperature)
    assert isinstance(m, AuricchioTaylor)
    c = m.critical_stresses
    # critical stresses shift by (dσ/dT)(T − T0) = 6.7 × 10 = 67 MPa at 47 °C (abs 1e-9 MPa)
    assert c.loading_start_mpa == pytest.approx(489.0 + shift, abs=1e-9)
    assert c.loading_end_mpa == pytest.approx(572.0 + shift, abs=1e-9)
    assert c.unloading_start_mpa == pytest.approx(230.0 + shift, abs=1e-9)
    assert c.unloading_end_mpa == pytest.approx(147.0 + shift, abs=1e-9)
    up, down = path(0.0, 0.10, step=2e-4), path(0.10, 0.0, step=2e-4)
    s_up, _, xi_up, top = run(m, up)
    s_down, _, xi_down, _ = run(m, down, state=top)
    plateau_up = (xi_up > 0) & (xi_up < 1)
    plateau_down = (xi_down > 0) & (xi_down < 1)
    assert plateau_up.sum() > 100 and plateau_down.sum() > 100
    # loading plateau spans σ_L^S..σ_L^E: ξ linear in σ (rel 1e-9), first/last points within 2 MPa of the ends
    np.testing.assert_allclose(s_up[plateau_up], 489.0 + shift + 83.0 * xi_up[plateau_up], rtol=1e-9)
    assert s_up[plateau_up].min() == pytest.approx(489.0 + shift, abs=2.0)
    assert s_up[plateau_up].max() == pytest.approx(572.0 + shift, abs=2.0)
    np.testing.assert_allclose(s_down[plateau_down], 147.0 + shift + 83.0 * xi_down[plateau_down], rtol=1e-9)
    assert s_down[plateau_down].max() == pytest.approx(230.0 + shift, abs=2.0)
    assert s_down[plateau_down].min() == pytest.approx(147.0 + shift, abs=2.0)
    # the plateau starts where the austenite line meets σ_L^S (rel 1e-6)
    v = m.initial_state(1)
    eps_s = (489.0 + shift) / 35877.0
    assert m.response(np.array([eps_s * (1 - 1e-7)]), v).state["xi"][0] == 0.0
    assert m.response(np.array([eps_s * (1 + 1e-7)]), v).state["xi"][0] > 0.0
    # hysteresis
    i = int(np.argmin(np.abs(up - 0.04)))
    j = int(np.argmin(np.abs(down - 0.04)))
    assert s_up[i] - s_down[j] > 250.0


@pytest.mark.parametrize("name", ["nitinol", "stiff-martensite"])
def test_constitutive_relation_holds_with_different_moduli(name):
    m = make(name)
    strains = path(0.0, 0.09, 0.03, 0.07, -0.08, 0.0, step=1.5e-3)
    sig, tan, xi, _ = run(m, strains)
    assert ((xi >= 0) & (xi <= 1)).all()
    # σ = E(ξ)(ε − ε_L ξ sign σ): residual < 1e-9 relative to E_A·1e-2
    residual = sig - m.modulus(xi) * (strains - m.transformation_strain * xi * np.sign(sig))
    assert np.abs(residual).max() < 1e-9 * 35877.0 * 1e-2


def test_below_superelastic_temperature_is_refused():
    # σ_U^E(T) = 147 + 6.7 (T − 37) ≤ 0 below T ≈ 15.06 °C
    with pytest.raises(InvalidInputError, match="temperature_c"):
        load_material("nitinol", temperature_c=10.0)
    with pytest.raises(InvalidInputError, match="superelasticity is lost"):
        section9(temperature_c=37.0 - 200.0 / 6.7)
    assert load_material("nitinol", temperature_c=16.0).critical_stresses.unloading_end_mpa > 0


def test_abaqus_set_at_its_reference_and_body_temperature():
    at_ref = load_material("nitinol-abaqus", temperature_c=22.0)
    assert tuple(at_ref.critical_stresses) == pytest.approx((440.0, 540.0, 250.0, 140.0), abs=1e-9)
    body = load_material("nitinol-abaqus")
    assert tuple(body.critical_stresses) == pytest.approx((540.5, 640.5, 350.5, 240.5), abs=1e-9)
    assert body.elastic_modulus_mpa == 40000.0 and body.e_martensite_mpa == 32000.0


# --- symmetry, state handling, partial loops --------------------------------------------------------------------


@pytest.mark.parametrize("name", ["section9", "nitinol"])
def test_compression_mirrors_tension(name):
    m = make(name)
    strains = path(0.0, 0.09, 0.03, 0.06, 0.0, step=2e-3)
    both = np.stack([strains, -strains], axis=1)
    sig, tan, xi, _ = run(m, both)
    # exact mirror (abs 1e-9 MPa) and tangent/ξ identical (rel 1e-12)
    np.testing.assert_allclose(sig[:, 1], -sig[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tan[:, 1], tan[:, 0], rtol=1e-12)
    np.testing.assert_allclose(xi[:, 1], xi[:, 0], rtol=1e-12, atol=1e-15)
    assert sig[:, 0].max() > 500 and sig[:, 1].min() < -500


def test_vectorised_response_equals_fibre_by_fibre():
    m = load_material("nitinol")
    rng = np.random.default_rng(3)
    n = 64
    state = m.initial_state(n)
    for _ in range(30):
        eps = rng.uniform(-0.1, 0.1, n)
        r = m.response(eps, state)
        for k in range(0, n, 7):
            one = m.response(eps[k : k + 1], {key: v[k : k + 1] for key, v in state.items()})
            assert one.stress[0] == pytest.approx(r.stress[k], rel=1e-12, abs=1e-9)
            assert one.tangent[0] == pytest.approx(r.tangent[k], rel=1e-12)
        state = r.state
    r2 = m.response(np.zeros((3, 4)), m.initial_state(12))
    assert r2.stress.shape == (3, 4) and r2.tangent.shape == (3, 4)


@pytest.mark.parametrize("name", ["section9", "nitinol"])
@pytest.mark.parametrize("history", [(0.0, 0.10), (0.0, 0.05), (0.0, 0.10, 0.04)])
def test_one_step_that_completes_the_reverse_transformation_continues_from_austenite(name, history):
    """A single (Newton) step from a transformed state to small or compressive strain: as from the virgin state."""
    m = make(name)
    committed = state_at(m, path(*history))
    assert committed["xi"][0] > 0.1
    eps = np.array([0.002, 0.0, -0.005, -0.04, -0.1])
    n = eps.size
    r = m.response(eps, {k: np.repeat(v, n) for k, v in committed.items()})
    fresh = m.response(eps, m.initial_state(n))
    # identical to the response from austenite (abs 1e-9 MPa, ξ exact)
    np.testing.assert_allclose(r.stress, fresh.stress, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(r.tangent, fresh.tangent, rtol=1e-12)
    np.testing.assert_array_equal(r.state["xi"], fresh.state["xi"])
    assert r.stress[0] > 0 and r.stress[2] < 0 and r.stress[3] < -400 and r.state["xi"][4] == 1.0


def test_response_does_not_mutate_committed_state():
    m = load_material("nitinol")
    committed = state_at(m, path(0.0, 0.05), n=5)
    before = {k: v.copy() for k, v in committed.items()}
    r = m.response(np.array([0.08, 0.0, -0.05, 0.05, 0.03]), committed)
    for key in before:
        np.testing.assert_array_equal(committed[key], before[key])
        assert not np.shares_memory(committed[key], r.state[key])
    assert not np.shares_memory(r.stress, r.state["stress"])
    assert set(m.initial_state(2)) == {"xi", "stress", "strain"}
    with pytest.raises(InvalidInputError, match="xi"):
        m.response(np.zeros(2), {"stress": np.zeros(2)})


def test_partial_unloading_and_reloading_inside_the_loop():
    m = section9()
    s_p, _, xi_p, peak = run(m, path(0.0, 0.045))
    xi_peak, sig_peak = peak["xi"][0], peak["stress"][0]
    assert 0.3 < xi_peak < 0.6
    # elastic unloading with ξ fixed until σ reaches σ_U^S = 300
    eps_rev = 0.045 - (sig_peak - SUS) / E
    down = path(0.045, eps_rev + 1e-6, 0.02, step=2e-4)
    s_d, t_d, xi_d, low = run(m, down, state=copy.deepcopy(peak))
    elastic = down > eps_rev
    np.testing.assert_array_equal(xi_d[elastic], xi_peak)
    np.testing.assert_allclose(s_d[elastic], sig_peak - E * (0.045 - down[elastic]), rtol=1e-12)
    np.testing.assert_allclose(t_d[elastic], E, rtol=1e-12)
    # then reverse transformation: ξ = ξ_peak (σ − σ_U^E)/(σ_U^S − σ_U^E) (rel 1e-9)
    rev = down < eps_rev
    assert (xi_d[rev] < xi_peak).all()
    np.testing.assert_allclose(xi_d[rev], xi_peak * (s_d[rev] - SUE) / (SUS - SUE), rtol=1e-9)
    np.testing.assert_allclose(t_d[rev], 1.0 / (1.0 / E + EPS_L * xi_peak / (SUS - SUE)), rtol=1e-9)
    # reloading: elastic until σ_L^S = 520, then forward with 1 − ξ = (1 − ξ_r)(σ_L^E − σ)/(σ_L^E − σ_L^S)
    xi_r, sig_r = low["xi"][0], low["stress"][0]
    up = path(0.02, 0.07, step=2e-4)
    s_u, _, xi_u, _ = run(m, up, state=copy.deepcopy(low))
    el = s_u < SLS
    np.testing.assert_array_equal(xi_u[el], xi_r)
    np.testing.assert_allclose(s_u[el], sig_r + E * (up[el] - 0.02), rtol=1e-12)
    fw = (s_u > SLS) & (xi_u < 1)
    assert fw.sum() > 10
    np.testing.assert_allclose(1 - xi_u[fw], (1 - xi_r) * (SLE - s_u[fw]) / (SLE - SLS), rtol=1e-9)
    # the inner loop stays inside the outer loop (abs 1e-9 MPa)
    for eps, sig in zip(np.concatenate([down, up]), np.concatenate([s_d, s_u]), strict=True):
        outer_up = min(E * eps, SLS + K_LOAD * (eps - SLS / E)) if eps < SLE / E + EPS_L else E * (eps - EPS_L)
        outer_down = min(E * eps, SUE + K_UNLOAD * (eps - SUE / E)) if eps < SUS / E + EPS_L else E * (eps - EPS_L)
        assert outer_down - 1e-9 <= sig <= outer_up + 1e-9


# --- consistent tangent vs finite differences -----------------------------------------------------------------


def _kinks(m: AuricchioTaylor) -> dict[str, float]:
    c = m.critical_stresses
    return {
        "load_start": c.loading_start_mpa / m.e_austenite_mpa,
        "load_end": c.loading_end_mpa / m.e_martensite_mpa + m.transformation_strain,
        "unload_start": c.unloading_start_mpa / m.e_martensite_mpa + m.transformation_strain,
        "unload_end": c.unloading_end_mpa / m.e_austenite_mpa,
    }


TANGENT_CASES = [
    # (label, history knots, strain at which to evaluate, or a kink name with an offset)
    ("elastic virgin", (0.0,), 0.005),
    ("loading plateau from virgin", (0.0,), 0.03),
    ("loading plateau mid-step", (0.0, 0.03), 0.031),
    ("loading plateau large step", (0.0, 0.02), 0.06),
    ("just after loading start", (0.0,), ("load_start", 2e-5)),
    ("just before loading start", (0.0,), ("load_start", -2e-5)),
    ("just before loading end", (0.0, 0.04), ("load_end", -2e-5)),
    ("just after loading end", (0.0, 0.04), ("load_end", 2e-5)),
    ("past loading end", (0.0,), 0.11),
    ("elastic unloading in loop", (0.0, 0.05), 0.045),
    ("elastic unloading from martensite", (0.0, 0.10), 0.09),
    ("just before unloading start", (0.0, 0.10), ("unload_start", 2e-5)),
    ("just after unloading start", (0.0, 0.10), ("unload_start", -2e-5)),
    ("unloading plateau", (0.0, 0.10), 0.04),
    ("unloading plateau mid-step", (0.0, 0.10, 0.05), 0.045),
    ("just before unloading end", (0.0, 0.10, 0.03), ("unload_end", 2e-5)),
    ("just after unloading end", (0.0, 0.10, 0.03), ("unload_end", -2e-5)),
    ("step through zero into compression plateau", (0.0, 0.10), -0.04),
    ("compression plateau", (0.0, -0.03), -0.05),
    ("compression unloading plateau", (0.0, -0.10), -0.03),
    ("reloading after partial reverse", (0.0, 0.05, 0.02), 0.045),
]


@pytest.mark.parametrize("name", ["section9", "nitinol", "nitinol-abaqus", "stiff-martensite"])
@pytest.mark.parametrize("label,history,where", TANGENT_CASES, ids=[c[0] for c in TANGENT_CASES])
def test_consistent_tangent_matches_central_differences(name, label, history, where):
    m = make(name)
    if isinstance(where, tuple):
        eps = _kinks(m)[where[0]] + where[1]
    else:
        eps = where
    committed = state_at(m, path(*history)) if len(history) > 1 else m.initial_state(1)
    h = 1e-7  # kinks are ≥ 2e-5 away, so both FD points lie on the branch of ε
    r = m.response(np.array([eps]), committed)
    plus = m.response(np.array([eps + h]), committed).stress[0]
    minus = m.response(np.array([eps - h]), committed).stress[0]
    fd = (plus - minus) / (2 * h)
    # central finite difference agrees with the algorithmic tangent, rel < 1e-5
    assert r.tangent[0] == pytest.approx(fd, rel=1e-5), (label, r.tangent[0], fd, r.state["xi"][0])


def test_tangent_regimes_are_distinct():
    """The FD cases above cover genuinely different tangents (elastic, both plateaus, martensite)."""
    m = load_material("nitinol")
    v = m.initial_state(1)
    t_el = m.response(np.array([0.005]), v).tangent[0]
    t_load = m.response(np.array([0.04]), v).tangent[0]
    t_mart = m.response(np.array([0.09]), v).tangent[0]
    top = state_at(m, path(0.0, 0.10))
    t_unload = m.response(np.array([0.04]), top).tangent[0]
    assert t_el == pytest.approx(35877.0)
    assert t_mart == pytest.approx(24462.0)
    assert 1000 < t_load < 1500 and 1000 < t_unload < 1500 and t_load != pytest.approx(t_unload, rel=1e-3)


# --- library ------------------------------------------------------------------------------------------------------


def test_library_lists_the_shipped_materials():
    names = list_materials()
    assert {"nitinol", "nitinol-abaqus", "cobalt-chromium", "stainless-steel", "titanium"} <= set(names)
    assert material_names() == names
    for name in names:
        record = material_record(name)
        assert record["name"] == name
        assert record["source"]
        assert record["kind"] in ("superelastic", "linear-elastic")
    assert load_material().name == "nitinol"
    rec = material_record("nitinol")
    assert rec["e_austenite_mpa"] == 35877.0 and rec["reference_temperature_c"] == 37.0


@pytest.mark.parametrize(
    "name,modulus,nu",
    [("cobalt-chromium", 210000.0, 0.3), ("stainless-steel", 193000.0, 0.3), ("titanium", 114000.0, 0.34)],
)
def test_linear_elastic_materials_load_with_their_modulus(name, modulus, nu):
    m = load_material(name, temperature_c=20.0)
    assert isinstance(m, LinearElastic)
    assert m.elastic_modulus_mpa == modulus and m.poisson_ratio == nu
    assert m.yield_strength_mpa is not None and m.yield_strength_mpa > 0
    assert 190000.0 <= modulus <= 230000.0 or name == "titanium"
    eps = np.array([-0.002, 0.0, 0.001])
    r = m.response(eps, m.initial_state(3))
    np.testing.assert_allclose(r.stress, modulus * eps, rtol=1e-15)
    np.testing.assert_allclose(r.tangent, modulus, rtol=1e-15)
    assert "assumed typical" in material_record(name)["source"].lower()


def _write(tmp_path: Path, record: dict, filename: str = "custom.json") -> Path:
    p = tmp_path / filename
    p.write_text(json.dumps(record), encoding="utf-8")
    return p


def _nitinol_record() -> dict:
    return json.loads((DATA_DIR / "nitinol.json").read_text(encoding="utf-8"))


def test_user_file_loads(tmp_path):
    rec = _nitinol_record() | {"name": "my-wire", "loading_start_mpa": 450.0}
    m = load_material(_write(tmp_path, rec), temperature_c=37.0)
    assert m.name == "my-wire" and m.critical_stresses.loading_start_mpa == 450.0
    assert load_material(str(tmp_path / "custom.json")).name == "my-wire"


@pytest.mark.parametrize(
    "change,field",
    [
        (lambda r: r.pop("loading_end_mpa"), "loading_end_mpa"),
        (lambda r: r.update(loading_start_mpa=700.0), "loading_start_mpa"),
        (lambda r: r.update(e_austenite_mpa=-35877.0), "e_austenite_mpa"),
        (lambda r: r.update(nu_martensite=0.5), "nu_martensite"),
        (lambda r: r.update(transformation_strain=0.25), "transformation_strain"),
        (lambda r: r.update(unloading_end_mpa=240.0), "unloading_end_mpa"),
        (lambda r: r.update(unloading_start_mpa=500.0), "unloading_start_mpa"),
        (lambda r: r.update(kind="plastic"), "kind"),
        (lambda r: r.update(e_austenit_mpa=1.0), "e_austenit_mpa"),
        (lambda r: r.update(e_martensite_mpa="stiff"), "e_martensite_mpa"),
    ],
)
def test_bad_superelastic_files_name_the_field_and_file(tmp_path, change, field):
    rec = _nitinol_record()
    change(rec)
    p = _write(tmp_path, rec)
    with pytest.raises(InvalidInputError) as err:
        load_material(p)
    assert field in str(err.value)
    assert str(p) in str(err.value)


def test_bad_linear_elastic_file(tmp_path):
    rec = {"kind": "linear-elastic", "name": "x", "source": "assumed", "youngs_modulus_mpa": -1.0, "poisson_ratio": 0.3}
    p = _write(tmp_path, rec)
    with pytest.raises(InvalidInputError, match="youngs_modulus_mpa"):
        load_material(p)
    with pytest.raises(InvalidInputError, match="poisson_ratio"):
        load_material(_write(tmp_path, rec | {"youngs_modulus_mpa": 1.0, "poisson_ratio": 0.6}))


def test_unknown_name_missing_file_and_bad_json(tmp_path):
    with pytest.raises(InvalidInputError) as err:
        load_material("unobtainium")
    for known in ("nitinol", "cobalt-chromium", "titanium"):
        assert known in str(err.value)
    with pytest.raises(InvalidInputError, match="does not exist"):
        load_material(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(InvalidInputError, match="not valid JSON"):
        load_material(bad)
    with pytest.raises(InvalidInputError, match="unknown material"):
        material_record("unobtainium")


def test_direct_construction_is_validated():
    with pytest.raises(InvalidInputError, match="e_martensite_mpa"):
        section9(e_martensite_mpa=0.0)
    with pytest.raises(InvalidInputError, match="loading_start_mpa"):
        section9(loading_start_mpa=650.0)
    m = section9()
    assert m.elastic_modulus_mpa == E and m.poisson_ratio == 0.3
