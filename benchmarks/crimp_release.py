"""Time of crimping the `g2x-like` catalog design into a 3 mm sheath and releasing it (issue 5).

    .venv/bin/python benchmarks/crimp_release.py [--repeats 3] [--steps 40]

Runs :func:`ivccommon.placement.crimp.crimp_and_release` (nitinol at 37 °C, frictionless penalty
sheath, ``--steps`` crimp and as many release steps) ``--repeats`` times and reports the median wall
time with the Newton iterations, model size (elements, dofs), prestrain, largest penetration and the
return error. Goal: below 20 s on the 2-core reference machine. Results go to
benchmarks/results/crimp_release.json.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import median_seconds, save  # noqa: E402

from ivccommon.devices import catalog_design  # noqa: E402
from ivccommon.placement.crimp import crimp_and_release  # noqa: E402

GOAL_SECONDS = 20.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--sheath-mm", type=float, default=3.0)
    args = parser.parse_args()
    design = catalog_design("g2x-like")
    seconds, result = median_seconds(
        lambda: crimp_and_release(design, sheath_diameter_mm=args.sheath_mm, steps=args.steps), repeats=args.repeats
    )
    summary = result.to_json()
    payload = {
        "design": design.name,
        "repeats": args.repeats,
        "seconds": round(seconds, 3),
        "goal_seconds": GOAL_SECONDS,
        "within_goal": seconds < GOAL_SECONDS,
        "sheath_diameter_mm": args.sheath_mm,
        "crimp_steps": result.crimp_steps,
        "release_steps": result.release_steps,
        "converged_steps": result.converged_steps,
        "cutbacks": result.cutbacks,
        "newton_iterations": result.newton_iterations,
        "seconds_per_iteration": round(seconds / max(result.newton_iterations, 1), 5),
        "elements": result.n_elements,
        "dofs": result.n_dofs,
        "prestrain": summary["prestrain"],
        "prestrain_member": result.prestrain_member,
        "max_martensite_fraction": summary["max_martensite_fraction"],
        "crimped_max_radius_mm": summary["crimped_max_radius_mm"],
        "crimped_length_mm": summary["crimped_length_mm"],
        "max_penetration_mm": summary["max_penetration_mm"],
        "return_error_mm": summary["return_error_mm"],
        "return_error_fraction": summary["return_error_fraction"],
        "penalty_stiffness_n_per_mm": summary["penalty_stiffness_n_per_mm"],
    }
    print({k: v for k, v in payload.items()}, flush=True)
    print(f"written {save('crimp_release', payload)}")


if __name__ == "__main__":
    main()
