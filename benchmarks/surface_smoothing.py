"""Smoothing filters compared on every phantom anatomy, and the time of each surface step.

    .venv/bin/python benchmarks/surface_smoothing.py [--repeats 3]

For each anatomy at `patient` resolution (0.87 × 0.87 × 1.5 mm): the marching-cubes surface of
the truth label, smoothed by HC-Laplacian (trimesh), plain Laplacian and Taubin (MeshLab) at 5,
10 and 20 passes. Recorded: the relative change of enclosed volume against the unsmoothed surface
and the mean / p95 / Hausdorff distance (mm, symmetric, ``surface_distance_mm``) to a reference,
the marching-cubes surface of the truth label of the *same anatomy* at `idealized` resolution
(0.44 × 0.44 × 0.6 mm): finer voxels, so closer to the analytic shape. Both phantoms are built
from the same PhantomGeometry on grids centred on the same field of view, so they share LPS mm
coordinates (checked below).

``step_seconds``: median wall time of each surface step on the `idealized` anatomy at both
resolutions — marching cubes, Poisson reconstruction (only where over-refined), default HC
smoothing, isotropic remeshing to 0.8 mm and ``surface_quality``.
Results go to benchmarks/results/surface_smoothing.json; a markdown table is printed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import median_seconds, save  # noqa: E402

from ivccommon.imaging.phantom import ANATOMIES, RESOLUTIONS, make_phantom  # noqa: E402
from ivccommon.schemas import ReconstructionParams, RemeshParams, SmoothingParams  # noqa: E402
from ivccommon.surface.extraction import marching_cubes_surface, signed_volume_mm3  # noqa: E402
from ivccommon.surface.quality import surface_distance_mm, surface_quality  # noqa: E402
from ivccommon.surface.reconstruction import is_over_refined, poisson_reconstruction  # noqa: E402
from ivccommon.surface.remeshing import remesh_isotropic  # noqa: E402
from ivccommon.surface.smoothing import smooth_surface  # noqa: E402

METHODS = ("hc-laplacian", "laplacian", "taubin")
ITERATIONS = (5, 10, 20)


def compare_smoothing(anatomy: str) -> list[dict]:
    coarse = make_phantom(anatomy, "patient")
    fine = make_phantom(anatomy, "idealized")
    # same world frame: identical geometry and the two grids centred on the same field of view
    assert coarse.info.geometry == fine.info.geometry
    centre = [np.asarray(p.truth.index_to_world(np.array([(np.array(p.truth.shape_ijk) - 1) / 2.0])))[0]
              for p in (coarse, fine)]
    assert np.allclose(centre[0], centre[1], atol=1e-3), centre
    raw = marching_cubes_surface(coarse.truth)
    reference = marching_cubes_surface(fine.truth)
    volume = signed_volume_mm3(raw.vertices_mm, raw.faces)
    rows = [{"anatomy": anatomy, "method": "none", "iterations": 0, "volume_change": 0.0,
             "distance_mm": surface_distance_mm(raw, reference)}]
    for method in METHODS:
        for iterations in ITERATIONS:
            smoothed = smooth_surface(raw, params=SmoothingParams(method=method, iterations=iterations))
            rows.append({
                "anatomy": anatomy, "method": method, "iterations": iterations,
                "volume_change": signed_volume_mm3(smoothed.vertices_mm, smoothed.faces) / volume - 1,
                "distance_mm": surface_distance_mm(smoothed, reference),
            })
            print(f"{anatomy:13s} {method:13s} {iterations:3d}  {rows[-1]['volume_change']:+.4%}  "
                  f"{rows[-1]['distance_mm']['mean']:.3f} mm", flush=True)
    return rows


def step_times(resolution: str, repeats: int) -> dict:
    phantom = make_phantom("idealized", resolution)
    seconds: dict[str, float | None] = {}
    seconds["marching_cubes"], surface = median_seconds(lambda: marching_cubes_surface(phantom.truth),
                                                        repeats=repeats)
    reconstruction = ReconstructionParams()
    over_refined = is_over_refined(surface, reconstruction)
    if over_refined:
        seconds["poisson"], surface = median_seconds(lambda: poisson_reconstruction(surface, reconstruction),
                                                     repeats=repeats)
    else:
        seconds["poisson"] = None
    seconds["smoothing"], smoothed = median_seconds(lambda: smooth_surface(surface), repeats=repeats)
    seconds["remeshing_0.8mm"], remeshed = median_seconds(
        lambda: remesh_isotropic(smoothed, RemeshParams(target_edge_mm=0.8)), repeats=repeats)
    seconds["quality"], quality = median_seconds(lambda: surface_quality(remeshed), repeats=repeats)
    return {"spacing_mm": RESOLUTIONS[resolution], "over_refined": over_refined, "seconds": seconds,
            "triangles_before_remeshing": len(smoothed.faces), "triangles": quality.triangle_count,
            "mean_edge_mm": quality.mean_edge_length_mm, "watertight": quality.watertight}


def table(rows: list[dict]) -> str:
    lines = ["| anatomy | method | passes | volume change | mean dist (mm) | p95 dist (mm) |",
             "|---|---|---:|---:|---:|---:|"]
    for row in rows:
        d = row["distance_mm"]
        lines.append(f"| {row['anatomy']} | {row['method']} | {row['iterations']} | {row['volume_change']:+.2%} | "
                     f"{d['mean']:.3f} | {d['p95']:.3f} |")
    return "\n".join(lines)


def step_table(steps: dict) -> str:
    names = list(next(iter(steps.values()))["seconds"])
    lines = ["| resolution | " + " | ".join(names) + " | triangles |", "|---|" + "---:|" * (len(names) + 1)]
    for resolution, entry in steps.items():
        cells = ["—" if entry["seconds"][n] is None else f"{entry['seconds'][n]:.2f} s" for n in names]
        lines.append(f"| {resolution} | " + " | ".join(cells) + f" | {entry['triangles']} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs per timed step (median)")
    args = parser.parse_args()
    rows = [row for anatomy in ANATOMIES for row in compare_smoothing(anatomy)]
    steps = {resolution: step_times(resolution, args.repeats) for resolution in RESOLUTIONS}
    path = save("surface_smoothing", {
        "reference": "marching cubes of the truth label of the same anatomy at idealized resolution "
                     "(0.44 x 0.44 x 0.6 mm)",
        "distance": "symmetric point-to-triangle, vertices + area-weighted random samples (seed 0), "
                    "MeshLab get_hausdorff_distance",
        "smoothing": rows,
        "step_seconds": steps,
    })
    print()
    print(table(rows))
    print()
    print(step_table(steps))
    print(f"\nwritten to {path}")


if __name__ == "__main__":
    main()
