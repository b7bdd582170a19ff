"""Time of the whole virtual placement of `g2x-like` (crimp, release, contact, elastic wall), by phase.

    .venv/bin/python benchmarks/placement.py [--repeats 1] [--anatomy idealized] [--tubes]

Two cases, each :func:`ivccommon.placement.deploy.place_filter` with default settings (3 mm sheath,
nitinol at 37 °C, linear elastic wall E = 0.26 MPa, ν = 0.45, t = 0.5 mm on tissue support of 5e-4 N/mm³):

- a straight capped 24 mm tube (120 mm long, 0.8 mm triangles), the apex on its axis;
- the idealized phantom: ``make_phantom(anatomy)`` → :func:`ivccommon.pipeline.build_surface` of the
  truth label (default surface parameters) → :func:`ivccommon.surface.centerline.compute_centerline`
  of the truth → :func:`ivccommon.placement.site.placement_site` (apex 2 mm below the lowest renal
  vein). The phantom's surface and centerline are made once, outside the timing.

With ``--tubes``, also the issue's acceptance tubes, each placed once from one shared crimp (not timed against
the goal): the round 16, 20 and 28 mm tubes beside the 24 mm one, and an oval 26 × 16 mm tube. For each, besides
the figures: the mean force per leg, and at the leg tips' ring the radial wall displacement's largest value and
its dominant angular harmonic (six lobes under six legs) with that harmonic's ratio to the next largest.

Reports the median wall time of ``--repeats`` runs, the per-phase times of the last run, the Newton
iterations, wall iterations and the main figures (tilt, penetration, leg forces, wall displacement).
Goal: below 60 s per placement on the 2-core reference machine. Results go to
benchmarks/results/placement.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # dense work is small; threads only contend on 2 cores
sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from _common import median_seconds, save  # noqa: E402

from ivccommon.devices import catalog_design  # noqa: E402
from ivccommon.imaging.phantom import make_phantom  # noqa: E402
from ivccommon.pipeline import build_surface  # noqa: E402
from ivccommon.placement.deploy import crimp_for_placement, place_filter  # noqa: E402
from ivccommon.placement.site import PlacementSite, placement_site  # noqa: E402
from ivccommon.schemas import PlacementParams, SurfaceParams  # noqa: E402
from ivccommon.surface.centerline import Centerline, compute_centerline  # noqa: E402
from ivccommon.surface.mesh import SurfaceMesh  # noqa: E402
from ivccommon.surface.primitives import capped_tube, radial_harmonics  # noqa: E402

GOAL_SECONDS = 60.0
#: The acceptance tubes of ``--tubes``: name → semi-axes (mm) along x and y.
TUBES_MM = {"tube_16mm": (8.0, 8.0), "tube_20mm": (10.0, 10.0), "tube_24mm": (12.0, 12.0), "tube_28mm": (14.0, 14.0),
            "oval_26x16mm": (13.0, 8.0)}


def phantom_case(anatomy: str) -> tuple[SurfaceMesh, Centerline, dict]:
    """The phantom's flow-ready surface and its truth centerline (and how long they took)."""
    start = time.perf_counter()
    phantom = make_phantom(anatomy)
    made = time.perf_counter()
    surface = build_surface(phantom.truth, SurfaceParams()).surface
    built = time.perf_counter()
    centerline = compute_centerline(phantom.truth)
    done = time.perf_counter()
    return surface, centerline, {"phantom_s": round(made - start, 3), "surface_s": round(built - made, 3),
                                 "centerline_s": round(done - built, 3), "triangles": int(len(surface.faces))}


def summary(result) -> dict:
    """The figures of a placement result that the placement benchmarks record."""
    return {
        "tilt_deg": result.tilt_deg,
        "max_wall_penetration_mm": result.max_wall_penetration_mm,
        "max_mesh_penetration_mm": result.max_mesh_penetration_mm,
        "prestrain_max": result.prestrain_max,
        "strain_max": result.strain_max,
        "legs_in_contact": f"{result.legs_in_contact}/{result.legs}",
        "leg_force_min_n": result.leg_force_min_n,
        "leg_force_max_n": result.leg_force_max_n,
        "asymmetry": result.asymmetry,
        "max_wall_displacement_mm": result.max_wall_displacement_mm,
        "wall_iterations": result.wall_iterations,
        "apex_holder_scale": result.apex_holder_scale,
        "wall_vertices": result.wall_vertices,
        "newton_iterations": result.newton_iterations,
        "cutbacks": result.cutbacks,
        "vessel_major_diameter_mm": result.vessel_major_diameter_mm,
        "vessel_minor_diameter_mm": result.vessel_minor_diameter_mm,
        "warnings": result.warnings,
        "phases_s": result.timings,
    }


def leg_tip_ring(tube: SurfaceMesh, placement) -> dict:
    """The mean force per leg and the radial wall displacement at the leg tips' ring (mm): largest, dominant lobes."""
    legs = [m for m in placement.device.design.members if m.kind == "leg"]
    z_tips = float(np.mean([placement.node_positions[m.nodes[-1]][2] for m in legs]))
    amplitudes, radial = radial_harmonics(tube, placement.vessel_surface, z_tips)
    order = np.argsort(amplitudes)[::-1]
    return {"leg_force_mean_n": placement.result.leg_force_mean_n, "leg_tip_z_mm": round(z_tips, 3),
            "leg_tip_max_radial_mm": round(float(radial.max()), 4), "lobes": int(order[0]) + 1,
            "lobe_dominance": round(float(amplitudes[order[0]] / amplitudes[order[1]]), 2)}


def acceptance_tubes(design, params: PlacementParams, site: PlacementSite) -> dict:
    """Every tube of :data:`TUBES_MM` placed once from one crimp: the figures and the leg-tip ring."""
    crimped = crimp_for_placement(design, params)
    out = {}
    for name, (a_mm, b_mm) in TUBES_MM.items():
        tube = capped_tube(a_mm, b_mm)
        start = time.perf_counter()
        placement = place_filter(tube, design, site, params, crimped=crimped)
        out[name] = {"seconds": round(time.perf_counter() - start, 3), **leg_tip_ring(tube, placement),
                     **summary(placement.result)}
        print(name, {k: v for k, v in out[name].items() if k not in ("warnings", "phases_s")}, flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--anatomy", default="idealized")
    parser.add_argument("--tubes", action="store_true", help="also the acceptance tubes (16-28 mm round, 26 x 16 oval)")
    args = parser.parse_args()
    design = catalog_design("g2x-like")
    params = PlacementParams()
    cases = {}

    tube = capped_tube(12.0)
    tube_site = PlacementSite(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))
    seconds, placement = median_seconds(lambda: place_filter(tube, design, tube_site, params), repeats=args.repeats)
    cases["tube_24mm"] = {"seconds": round(seconds, 3), "within_goal": seconds < GOAL_SECONDS,
                          "triangles": int(len(tube.faces)), **summary(placement.result)}
    print("tube_24mm", cases["tube_24mm"], flush=True)

    surface, centerline, preparation = phantom_case(args.anatomy)
    site = placement_site(centerline, params, design)
    seconds, placement = median_seconds(lambda: place_filter(surface, design, site, params), repeats=args.repeats)
    cases[f"phantom_{args.anatomy}"] = {"seconds": round(seconds, 3), "within_goal": seconds < GOAL_SECONDS,
                                        "preparation": preparation, "apex_mm": placement.result.apex_mm,
                                        **summary(placement.result)}
    print(f"phantom_{args.anatomy}", cases[f"phantom_{args.anatomy}"], flush=True)

    payload = {"design": design.name, "repeats": args.repeats, "goal_seconds": GOAL_SECONDS,
               "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "cases": cases}
    if args.tubes:
        payload["acceptance_tubes"] = acceptance_tubes(design, params, site=tube_site)
    print(f"written {save('placement', payload)}")


if __name__ == "__main__":
    main()
