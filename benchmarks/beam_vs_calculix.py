"""Our co-rotational beam solver against CalculiX (ccx) on the elastica cantilever: time ratio and accuracy.

    .venv/bin/python benchmarks/beam_vs_calculix.py [--repeats 3] [--loads 1,5,10] [--ccx-elements B31,B32]

Case (docs/science.md §9): cantilever L = 100 mm, round wire d = 1 mm, E = 35877 MPa (nitinol austenite,
linear elastic), ν = 0.33, clamped root, dead tip load perpendicular to the beam (−y) with PL²/EI = 1, 5, 10
(EI with the exact I = πd⁴/64), 40 elements and 20 equal load increments in both codes, no cutbacks needed.

- Ours: :class:`~ivccommon.placement.BeamModel` + :meth:`StaticSolver.load_control` (20 steps). Timed: model
  build + solve, in this process (Python start and imports excluded), median of ``--repeats`` runs.
- CalculiX: ``ccx -i job`` in a temporary directory, ``*STEP, NLGEOM`` with ``*STATIC, DIRECT`` (20 fixed
  increments of 0.05). Timed: wall clock of the whole ``ccx`` process, i.e. including its start, input
  parsing, the internal expansion of the beams into 3D bricks and its own file output (.dat, .sta, .cvg,
  .12d; no .frd is requested), median of ``--repeats`` runs; ccx's own "Total CalculiX Time" is recorded
  too. The input file is written once, outside the timing. Element variants (``--ccx-elements``):

  * ``B31``: 2-node beams like ours (expanded to C3D8I). ccx refuses SECTION=CIRC on linear beams, so the
    section is the square of the same I (side (12 I)^¼ = 0.877 mm; area 2 % smaller, irrelevant here).
  * ``B32``: 3-node beams (81 nodes, expanded to C3D20) with the true SECTION=CIRC (its data line gives the
    diameters). The expanded circle is about 0.7 % too stiff in bending (small-load check), see the JSON.
  * ``B32R``: as B32 with reduced integration (C3D20R), about 1.6 % too stiff. (B31R is unusable: with one
    brick through the thickness it hourglasses, 5× too soft.)

  Tip displacements come from ``*NODE PRINT, NSET=TIP`` with ``U`` (the beam nodes, which ccx interpolates
  from the expanded bricks). ccx prints no rotations for expanded beams: the tip rotation is the angle of the
  end tangent from the one-sided 3-point difference of the last three beam nodes (equally spaced in s).

Both codes single-threaded: OMP_NUM_THREADS = OPENBLAS_NUM_THREADS = MKL_NUM_THREADS = 1 (set here before
numpy loads) and the same for ccx plus NUMBER_OF_CPUS and CCX_NPROC_* = 1. Needs ``ccx`` on PATH (Debian:
``apt-get install -y calculix-ccx``); the script never installs it. Results go to
benchmarks/results/beam_vs_calculix.json.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from _common import median_seconds, save  # noqa: E402

from ivccommon.materials import LinearElastic  # noqa: E402
from ivccommon.placement import BeamModel, StaticSolver, circular_section  # noqa: E402

LENGTH_MM = 100.0
DIAMETER_MM = 1.0
MODULUS_MPA = 35877.0  # nitinol austenite (science.md §5)
POISSON = 0.33
N_ELEMENTS = 40
N_INCREMENTS = 20
INERTIA_MM4 = math.pi * DIAMETER_MM**4 / 64.0
EI = MODULUS_MPA * INERTIA_MM4
EXACT = {  # PL²/EI: v/L, u/L, tip rotation (rad) — science.md §9 elastica table
    1.0: (0.30172, 0.05643, 0.4614),
    5.0: (0.71379, 0.38763, 1.2154),
    10.0: (0.81061, 0.55500, 1.4303),
}
CCX_ENV = {
    "OMP_NUM_THREADS": "1",
    "NUMBER_OF_CPUS": "1",
    "CCX_NPROC_EQUATION_SOLVER": "1",
    "CCX_NPROC_RESULTS": "1",
    "CCX_NPROC_STIFFNESS": "1",
}
CCX_VARIANTS = {  # element type: (nodes per element, section keyword, section data line)
    "B31": (2, "RECT", f"{(12.0 * INERTIA_MM4) ** 0.25:.12g}, {(12.0 * INERTIA_MM4) ** 0.25:.12g}"),
    "B32": (3, "CIRC", f"{DIAMETER_MM:.12g}, {DIAMETER_MM:.12g}"),
    "B32R": (3, "CIRC", f"{DIAMETER_MM:.12g}, {DIAMETER_MM:.12g}"),
}
NOT_INSTALLED = (
    "ccx (CalculiX) not found on PATH. Install it with `apt-get install -y calculix-ccx` "
    "(Debian/Ubuntu package calculix-ccx) and run this benchmark again."
)


# ----------------------------------------------------------------- ours
def solve_ours(load: float) -> dict:
    """Build and solve our 40-element cantilever to PL²/EI = ``load`` in 20 load-control steps."""
    section = circular_section(DIAMETER_MM)
    model = BeamModel()
    s = np.linspace(0.0, LENGTH_MM, N_ELEMENTS + 1)
    nodes = model.add_nodes(np.column_stack([s, np.zeros_like(s), np.zeros_like(s)]))
    model.add_polyline(list(nodes), section, LinearElastic("elastic", MODULUS_MPA, POISSON))
    model.fix(0)
    tip = model.n_nodes - 1
    model.add_load(tip, "uy", -load * EI / LENGTH_MM**2)
    result = StaticSolver(model).load_control(n_steps=N_INCREMENTS)
    d = result.displacements[tip]
    rot = result.rotations[tip]
    return {
        "converged": bool(result.converged),
        "v_over_l": float(-d[1] / LENGTH_MM),
        "u_over_l": float(-d[0] / LENGTH_MM),
        "rotation_rad": float(-math.atan2(rot[1, 0], rot[0, 0])),
        "newton_iterations": int(result.path.iterations.sum()),
        "cutbacks": int(result.n_cutbacks),
        "dofs": 6 * model.n_nodes,
        "fibre_i_over_exact_i": float(section.fibre_i_z / INERTIA_MM4),
    }


# ----------------------------------------------------------------- CalculiX
def ccx_input(element: str, load: float, nonlinear: bool = True) -> str:
    """The .inp deck of the cantilever with ``element`` beams; tip node is the last, TIP its last three nodes."""
    per_element, section, data = CCX_VARIANTS[element]
    n_nodes = (per_element - 1) * N_ELEMENTS + 1
    lines = ["*HEADING", f"elastica cantilever, {element}, PL2/EI = {load:g}", "*NODE, NSET=NALL"]
    lines += [f"{i + 1}, {LENGTH_MM * i / (n_nodes - 1):.12g}, 0., 0." for i in range(n_nodes)]
    lines += [f"*ELEMENT, TYPE={element}, ELSET=EALL"]
    step = per_element - 1
    for e in range(N_ELEMENTS):
        lines.append(", ".join(str(n) for n in [e + 1, *range(step * e + 1, step * e + 1 + per_element)]))
    lines += ["*NSET, NSET=TIP", f"{n_nodes - 2}, {n_nodes - 1}, {n_nodes}", "*NSET, NSET=ROOT", "1"]
    lines += ["*MATERIAL, NAME=ELASTIC", "*ELASTIC", f"{MODULUS_MPA:.12g}, {POISSON:.12g}"]
    lines += [f"*BEAM SECTION, ELSET=EALL, MATERIAL=ELASTIC, SECTION={section}", data, "0., 0., 1."]
    lines += ["*BOUNDARY", "ROOT, 1, 6"]
    if nonlinear:
        lines += ["*STEP, NLGEOM, INC=1000", "*STATIC, DIRECT", f"{1.0 / N_INCREMENTS:.12g}, 1."]
    else:
        lines += ["*STEP", "*STATIC"]
    lines += ["*CLOAD", f"{n_nodes}, 2, {-load * EI / LENGTH_MM**2:.15g}", "*NODE PRINT, NSET=TIP", "U", "*END STEP"]
    return "\n".join(lines) + "\n"


def run_ccx(ccx: str, workdir: Path) -> tuple[float, str]:
    """Run ``ccx -i job`` in ``workdir``; wall seconds and its standard output."""
    env = {**os.environ, **CCX_ENV}
    start = time.perf_counter()
    proc = subprocess.run([ccx, "-i", "job"], cwd=workdir, env=env, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - start
    if proc.returncode != 0 or "*ERROR" in proc.stdout:
        errors = [line for line in proc.stdout.splitlines() if "ERROR" in line] or proc.stdout.splitlines()[-5:]
        raise RuntimeError(f"ccx failed (exit {proc.returncode}): {' | '.join(errors)}")
    return seconds, proc.stdout


def last_tip_block(dat: str) -> tuple[float, dict[int, np.ndarray]]:
    """Time and node displacements of the last ``displacements (vx,vy,vz) for set TIP`` block of a .dat file."""
    blocks = list(re.finditer(r"displacements \(vx,vy,vz\) for set TIP and time\s+(\S+)", dat))
    if not blocks:
        raise RuntimeError("no TIP displacement block in the ccx .dat file")
    last = blocks[-1]
    values: dict[int, np.ndarray] = {}
    for line in dat[last.end() :].splitlines():
        parts = line.split()
        if not parts:
            if values:
                break
            continue
        if len(parts) != 4:
            break
        values[int(parts[0])] = np.array([float(p) for p in parts[1:]])
    return float(last.group(1)), values


def tip_from_dat(dat: str, element: str) -> dict:
    """v/L, u/L and end-tangent rotation from the last three beam nodes (one-sided 3-point difference)."""
    time_, u = last_tip_block(dat)
    per_element = CCX_VARIANTS[element][0]
    n_nodes = (per_element - 1) * N_ELEMENTS + 1
    h = LENGTH_MM / (n_nodes - 1)
    x = {n: np.array([h * (n - 1), 0.0, 0.0]) + u[n] for n in (n_nodes - 2, n_nodes - 1, n_nodes)}
    tangent = 3.0 * x[n_nodes] - 4.0 * x[n_nodes - 1] + x[n_nodes - 2]
    chord = x[n_nodes] - x[n_nodes - 1]
    return {
        "time": time_,
        "v_over_l": float(-u[n_nodes][1] / LENGTH_MM),
        "u_over_l": float(-u[n_nodes][0] / LENGTH_MM),
        "rotation_rad": float(-math.atan2(tangent[1], tangent[0])),
        "rotation_chord_last_two_nodes_rad": float(-math.atan2(chord[1], chord[0])),
    }


def sta_summary(sta: str) -> tuple[int, int]:
    """Increments and total equilibrium iterations from a .sta file."""
    rows = [line.split() for line in sta.splitlines()]
    rows = [r for r in rows if len(r) >= 7 and r[0].isdigit()]
    return len(rows), sum(int(r[3]) for r in rows)


def solve_ccx(ccx: str, element: str, load: float, repeats: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="ccx_elastica_") as tmp:
        workdir = Path(tmp)
        (workdir / "job.inp").write_text(ccx_input(element, load))
        walls, internal, stdout = [], [], ""
        for _ in range(repeats):
            seconds, stdout = run_ccx(ccx, workdir)
            walls.append(seconds)
            found = re.search(r"Total CalculiX Time:\s*(\S+)", stdout)
            if found:
                internal.append(float(found.group(1)))
        tip = tip_from_dat((workdir / "job.dat").read_text(), element)
        increments, iterations = sta_summary((workdir / "job.sta").read_text())
        equations = re.search(r"number of equations\s+(\d+)", stdout)
    if abs(tip.pop("time") - 1.0) > 1e-9:
        raise RuntimeError(f"ccx {element} did not reach the full load at PL²/EI = {load:g}")
    return {
        **tip,
        "seconds": statistics.median(walls),
        "seconds_all": [round(t, 4) for t in walls],
        "ccx_internal_seconds": statistics.median(internal) if internal else None,
        "increments": increments,
        "iterations": iterations,
        "equations": int(equations.group(1)) if equations else None,
    }


def ccx_linear_stiffness_check(ccx: str, element: str) -> float:
    """Linear tip deflection / (PL³/3EI) at PL²/EI = 0.01: the bending stiffness of the expanded section."""
    with tempfile.TemporaryDirectory(prefix="ccx_linear_") as tmp:
        workdir = Path(tmp)
        (workdir / "job.inp").write_text(ccx_input(element, 0.01, nonlinear=False))
        run_ccx(ccx, workdir)
        tip = tip_from_dat((workdir / "job.dat").read_text(), element)
    return tip["v_over_l"] / (0.01 / 3.0)


def ccx_version(ccx: str) -> dict:
    proc = subprocess.run([ccx, "-v"], capture_output=True, text=True, check=False)
    found = re.search(r"Version\s+(\S+)", proc.stdout + proc.stderr)
    package = None
    if shutil.which("dpkg-query"):
        query = subprocess.run(
            ["dpkg-query", "-W", "-f=${Version}", "calculix-ccx"], capture_output=True, text=True, check=False
        )
        package = query.stdout.strip() or None
    return {"ccx": found.group(1) if found else proc.stdout.strip(), "debian_package": package, "path": ccx}


# ----------------------------------------------------------------- main
def rel(value: float, exact: float) -> float:
    return round((value - exact) / exact, 6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--loads", default="1,5,10", help="PL²/EI values, from 1, 5, 10")
    parser.add_argument("--ccx-elements", default="B31,B32", help="from B31, B32, B32R")
    args = parser.parse_args()
    ccx = shutil.which("ccx")
    if ccx is None:
        sys.exit(NOT_INSTALLED)
    loads = [float(v) for v in args.loads.split(",")]
    elements = [e.strip().upper() for e in args.ccx_elements.split(",")]
    for load in loads:
        if load not in EXACT:
            sys.exit(f"no exact elastica value for PL²/EI = {load:g} (choose from {sorted(EXACT)})")
    for element in elements:
        if element not in CCX_VARIANTS:
            sys.exit(f"unknown ccx element {element} (choose from {sorted(CCX_VARIANTS)})")

    version = ccx_version(ccx)
    stiffness = {e: round(ccx_linear_stiffness_check(ccx, e), 6) for e in elements}
    cases = []
    for load in loads:
        v_ex, u_ex, r_ex = EXACT[load]
        seconds, ours = median_seconds(lambda load=load: solve_ours(load), repeats=args.repeats)
        ours = {
            **ours,
            "seconds": round(seconds, 4),
            "v_rel_error": rel(ours["v_over_l"], v_ex),
            "u_rel_error": rel(ours["u_over_l"], u_ex),
            "rotation_rel_error": rel(ours["rotation_rad"], r_ex),
        }
        case = {
            "pl2_over_ei": load,
            "tip_load_n": round(load * EI / LENGTH_MM**2, 8),
            "exact": {"v_over_l": v_ex, "u_over_l": u_ex, "rotation_rad": r_ex},
            "ours": ours,
            "ccx": {},
        }
        line = (
            f"PL²/EI = {load:4g}  exact v/L {v_ex:.5f} u/L {u_ex:.5f} rot {r_ex:.4f}\n"
            f"  ours      v/L {ours['v_over_l']:.5f} u/L {ours['u_over_l']:.5f} rot {ours['rotation_rad']:.4f}"
            f"  {seconds:7.3f} s  ({ours['newton_iterations']} iterations)"
        )
        for element in elements:
            ref = solve_ccx(ccx, element, load, args.repeats)
            ref.update(
                v_rel_error=rel(ref["v_over_l"], v_ex),
                u_rel_error=rel(ref["u_over_l"], u_ex),
                rotation_rel_error=rel(ref["rotation_rad"], r_ex),
                seconds=round(ref["seconds"], 4),
                ratio_ours_over_ccx=round(seconds / ref["seconds"], 4),
            )
            case["ccx"][element] = ref
            line += (
                f"\n  ccx {element:<5} v/L {ref['v_over_l']:.5f} u/L {ref['u_over_l']:.5f} "
                f"rot {ref['rotation_rad']:.4f}  {ref['seconds']:7.3f} s  ({ref['iterations']} iterations)"
                f"  ratio ours/ccx {ref['ratio_ours_over_ccx']:.3f}"
            )
        print(line, flush=True)
        cases.append(case)

    payload = {
        "case": {
            "length_mm": LENGTH_MM,
            "diameter_mm": DIAMETER_MM,
            "youngs_modulus_mpa": MODULUS_MPA,
            "poisson": POISSON,
            "ei_n_mm2": EI,
            "elements": N_ELEMENTS,
            "load_increments": N_INCREMENTS,
            "load": "dead tip force along -y, beam along +x, clamped root",
        },
        "repeats": args.repeats,
        "threads": "1 each: OMP/OPENBLAS/MKL_NUM_THREADS=1 (ours); OMP_NUM_THREADS, NUMBER_OF_CPUS, CCX_NPROC_*=1",
        "timing": {
            "ours": "median wall s of model build + StaticSolver.load_control, in-process (imports excluded)",
            "ccx": "median wall s of the ccx process: start, input, beam expansion, solve, file output (.dat .sta)",
            "ratio": "ours seconds / ccx seconds (below 1: ours faster)",
        },
        "ccx_version": version,
        "ccx_sections": {
            "B31": "SECTION=RECT square of the same I (ccx rejects CIRC on linear beams), expanded to C3D8I",
            "B32": "SECTION=CIRC (data line = diameters), expanded to C3D20",
            "B32R": "SECTION=CIRC (data line = diameters), expanded to C3D20R",
        },
        "ccx_linear_deflection_over_beam_theory": {e: stiffness[e] for e in elements},
        "ccx_rotation": "not printed by ccx for expanded beams: end-tangent angle from the last three beam nodes",
        "cases": cases,
    }
    print(f"ccx {version['ccx']} (package {version['debian_package']}); linear check deflection/theory: {stiffness}")
    print(f"written {save('beam_vs_calculix', payload)}")


if __name__ == "__main__":
    main()
