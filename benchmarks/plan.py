"""A whole plan on the idealized phantom: designs × positions through placement, mesh, flow and capture, ranked.

    .venv/bin/python benchmarks/plan.py [--filters g2x-like,venatech-like,trapease-like] [--positions 2,15]
                                        [--cores 2] [--anatomy idealized]

The phantom's CT is segmented and its surface built as the service does, then ``pipeline.run_plan``
runs every candidate in this process, one after the other, with default settings except a rigid wall
(issue 6: the elastic wall does not converge in every anatomy) and the flow on ``--cores`` MPI
processes. Recorded: the whole plan's wall time, each candidate's stage times (placement, mesh, flow
and capture, from their own results), the capture stage's time per 1,000 releases, and the ranking.
The service runs the candidates side by side on its workers instead; this is the one-process figure.
Results go to benchmarks/results/plan.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import save  # noqa: E402


def main() -> None:
    from ivccommon.imaging.phantom import make_phantom
    from ivccommon.pipeline import build_surface, find_centerline, run_plan, segment
    from ivccommon.schemas import (
        CfdParams,
        PlacementParams,
        PlanRequest,
        SegmentationParams,
        SurfaceParams,
        VesselWallParams,
    )

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--anatomy", default="idealized")
    parser.add_argument("--filters", default="g2x-like,venatech-like,trapease-like")
    parser.add_argument("--positions", default="2,15", help="mm below the lowest renal vein")
    parser.add_argument("--cores", type=int, default=2)
    args = parser.parse_args()
    phantom = make_phantom(args.anatomy, "patient")
    start = time.perf_counter()
    label = segment(phantom.ct, SegmentationParams(seeds_mm=[phantom.info.seeds["ivc_infrarenal"]]))
    params = SurfaceParams()
    found = find_centerline(label, params.centerline)
    surface = build_surface(label, params, centerline=found.centerline).surface
    surface_s = time.perf_counter() - start
    request = PlanRequest(segmentation_job_id="benchmark", filters=args.filters.split(","),
                          positions_below_renal_mm=[float(p) for p in args.positions.split(",")],
                          placement=PlacementParams(wall=VesselWallParams(deformable=False)),
                          cfd=CfdParams(cores=args.cores))
    with tempfile.TemporaryDirectory() as work:
        start = time.perf_counter()
        plan = run_plan(surface, found.centerline, found.measurements, request, Path(work),
                        progress=lambda f, m: print(f"{f:6.1%} {m}", flush=True) if "iteration" not in m else None)
        plan_s = time.perf_counter() - start
        candidates = []
        for name, position in request.candidates():
            folder = Path(work) / f"{name}-{position:g}mm"

            def read(relative: str, folder=folder) -> dict:
                path = folder / relative
                return json.loads(path.read_text()) if path.is_file() else {}

            placement, mesh, flow, capture = (read("placement/placement.json"), read("mesh/mesh.json"),
                                              read("flow/metrics.json"), read("capture/capture.json"))
            released = sum(r["released"] for r in capture.get("results", []))
            candidates.append({
                "filter": name, "position_mm": position,
                "placement_s": placement.get("timings", {}).get("total"),
                "mesh_s": round(sum(mesh.get("timings_s", {}).values()), 1),
                "mesh_cells": mesh.get("cells", {}).get("total"),
                "cfd_s": flow.get("wall_time_s"), "cfd_iterations": flow.get("iterations"),
                "capture_s": capture.get("wall_time_s"), "releases": released,
                "capture_s_per_1000": round(1000 * capture["wall_time_s"] / released, 1) if released else None,
                "efficiency": {f"{r['shape']} {r['diameter_mm']:g} mm": r["efficiency"]
                               for r in capture.get("results", [])}})
            print(json.dumps(candidates[-1]), flush=True)
    result = {"anatomy": args.anatomy, "cores": args.cores, "surface_s": round(surface_s, 1),
              "plan_s": round(plan_s, 1), "candidates": candidates,
              "ranking": [json.loads(r.model_dump_json()) for r in plan.ranking]}
    print(save("plan", result))


if __name__ == "__main__":
    main()
