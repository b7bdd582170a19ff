"""Accuracy of the flow-ready surface and the measurements on every phantom anatomy (`patient` resolution).

    .venv/bin/python benchmarks/surface_accuracy.py

From the CT through region growing, the centerline and the surface chain (defaults): watertight
and manifold, patches, the largest cap angle against the local centerline, the mean and p95
distance to the truth surface (capped the same way), and the infrarenal axes against the
phantom's. Then the `idealized` anatomy at `idealized` resolution (0.44 × 0.44 × 0.6 mm), which must
be found over-refined and coarsened by Poisson to the target edge. Results go to
benchmarks/results/surface_accuracy.json and tables are printed.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import save  # noqa: E402

from ivccommon.imaging.phantom import ANATOMIES, make_phantom  # noqa: E402
from ivccommon.pipeline import build_surface, find_centerline, segment  # noqa: E402
from ivccommon.schemas import SegmentationParams, SurfaceParams  # noqa: E402


def main() -> None:
    rows = []
    for anatomy in ANATOMIES:
        phantom = make_phantom(anatomy, "patient")
        label = segment(phantom.ct, SegmentationParams(seeds_mm=[phantom.info.seeds["ivc_infrarenal"]]))
        found = find_centerline(label, SurfaceParams().centerline)
        result = build_surface(label, SurfaceParams(), centerline=found.centerline, truth=phantom.truth)
        quality, infrarenal = result.quality, found.measurements.infrarenal
        geometry = phantom.info.geometry
        duplicated = anatomy == "duplicated"
        true_major = geometry.duplicated_ivc_major_axis_mm if duplicated else phantom.info.dimensions.ivc_major_axis_mm
        true_minor = geometry.duplicated_ivc_minor_axis_mm if duplicated else phantom.info.dimensions.ivc_minor_axis_mm
        rows.append({
            "anatomy": anatomy,
            "watertight": quality.watertight,
            "manifold": quality.manifold,
            "self_intersections": quality.self_intersecting_triangles,
            "patches": len(quality.patches),
            "max_cap_angle_deg": round(max(quality.cap_angles_deg.values()), 2),
            "mean_distance_mm": round(quality.distance_to_truth_mm["mean"], 3),
            "p95_distance_mm": round(quality.distance_to_truth_mm["p95"], 3),
            "major_axis_mm": infrarenal.major_axis_mm, "true_major_axis_mm": true_major,
            "minor_axis_mm": infrarenal.minor_axis_mm, "true_minor_axis_mm": true_minor,
            "infrarenal_length_mm": infrarenal.length_mm,
            "warnings": found.measurements.warnings,
        })
        print(rows[-1], flush=True)
    print("| anatomy | closed | patches | max cap angle (°) | mean / p95 distance (mm) | major (true) | minor (true) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        closed = "yes" if r["watertight"] and r["manifold"] and not r["self_intersections"] else "no"
        print(f"| {r['anatomy']} | {closed} | {r['patches']} | {r['max_cap_angle_deg']} | {r['mean_distance_mm']} / "
              f"{r['p95_distance_mm']} | {r['major_axis_mm']:.2f} ({r['true_major_axis_mm']}) | "
              f"{r['minor_axis_mm']:.2f} ({r['true_minor_axis_mm']}) |")
    phantom = make_phantom("idealized", "idealized")
    label = segment(phantom.ct, SegmentationParams(seeds_mm=[phantom.info.seeds["ivc_infrarenal"]]))
    found = find_centerline(label, SurfaceParams().centerline)
    result = build_surface(label, SurfaceParams(), centerline=found.centerline, truth=phantom.truth)
    fine = {
        "poisson_applied": result.poisson_applied,
        "target_edge_mm": SurfaceParams().reconstruction.target_edge_mm,
        "mean_edge_mm": round(result.quality.mean_edge_length_mm, 3),
        "triangles": result.quality.triangle_count,
        "watertight": result.quality.watertight and result.quality.manifold,
        "max_cap_angle_deg": round(max(result.quality.cap_angles_deg.values()), 2),
        "mean_distance_mm": round(result.quality.distance_to_truth_mm["mean"], 3),
        "p95_distance_mm": round(result.quality.distance_to_truth_mm["p95"], 3),
        "major_axis_mm": found.measurements.infrarenal.major_axis_mm,
        "minor_axis_mm": found.measurements.infrarenal.minor_axis_mm,
    }
    print("idealized resolution:", fine)
    print(f"written {save('surface_accuracy', {'resolution': 'patient', 'rows': rows, 'idealized_resolution': fine})}")


if __name__ == "__main__":
    main()
