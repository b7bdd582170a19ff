"""Volume meshes of every phantom anatomy (no filter), and the time and memory of larger meshes.

    .venv/bin/python benchmarks/volume_mesh.py [--anatomies idealized,...] [--sizes 1.0,0.6]

For each anatomy, the flow-ready surface of the truth label (default surface parameters) is meshed
with default settings (10 layers, 0.05 mm, growth 1.1) at ``--sizes`` (global cell size, mm), each
in its own process so its peak memory (max RSS) is its own. Recorded: cells by type, checkMesh's
verdict, first-layer height, layer coverage, quality maxima, time by step. The reference in the
same run is Gmsh alone meshing the same surface with tetrahedra of the same size and no layers
(ratio = ours / Gmsh). Goal: a 1 M-cell mesh with layers in under 2 minutes on 2 cores. Results go
to benchmarks/results/volume_mesh.json.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine, save  # noqa: E402

GOAL_SECONDS = 120.0


def one_case(anatomy: str, size_mm: float) -> dict:
    """Mesh one anatomy at one size in this process; figures and peak memory."""
    import gmsh

    from ivccommon.imaging.phantom import make_phantom
    from ivccommon.meshing import build_volume_mesh
    from ivccommon.meshing.core import add_fixed_surface, gmsh_session
    from ivccommon.pipeline import build_surface
    from ivccommon.schemas import MeshParams, RemeshParams, SurfaceParams
    from ivccommon.surface.remeshing import remesh_isotropic

    surface = build_surface(make_phantom(anatomy).truth, SurfaceParams()).surface
    params = MeshParams(size_mm=size_mm)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        report = build_volume_mesh(surface, Path(out), params)
        ours = time.perf_counter() - start
    wall = remesh_isotropic(surface, RemeshParams(target_edge_mm=size_mm))
    start = time.perf_counter()
    with gmsh_session(2):  # the reference: Gmsh's HXT tetrahedra in the same surface, no layers
        gmsh.model.add("reference")
        add_fixed_surface(1, wall.faces, wall.vertices_mm)
        gmsh.model.geo.addVolume([gmsh.model.geo.addSurfaceLoop([1])])
        gmsh.model.geo.synchronize()
        gmsh.option.setNumber("Mesh.Algorithm3D", 10)
        gmsh.option.setNumber("Mesh.MeshSizeMax", size_mm)
        gmsh.model.mesh.generate(3)
        reference_cells = int(len(gmsh.model.mesh.getElementsByType(4)[0]))
    reference = time.perf_counter() - start
    return {
        "anatomy": anatomy, "size_mm": size_mm, "seconds": round(ours, 2),
        "cells": report.cells.model_dump(), "checkmesh_ok": report.checkmesh_ok,
        "first_layer_mm_measured": round(report.first_layer_mm_measured, 5),
        "first_layer_mm_range": [round(v, 5) for v in report.first_layer_mm_range],
        "layer_coverage": round(report.layer_coverage, 4),
        "max_non_orthogonality_deg": report.max_non_orthogonality_deg, "max_skewness": report.max_skewness,
        "timings_s": report.timings_s,
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "reference_gmsh_tets_s": round(reference, 2), "reference_cells": reference_cells,
        "ratio_to_gmsh": round(ours / reference, 2), "cells_per_s": int(report.cells.total / ours),
        "goal_met": bool(ours * 1e6 / report.cells.total < GOAL_SECONDS),  # time scaled to 1 M cells
        "surface_triangles": int(len(surface.faces)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--anatomies", default="idealized,left-sided,duplicated,retroaortic,circumaortic")
    parser.add_argument("--sizes", default="1.0")
    parser.add_argument("--one", nargs=2, metavar=("ANATOMY", "SIZE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(one_case(args.one[0], float(args.one[1]))))
        return
    results = []
    for anatomy in args.anatomies.split(","):
        for size in args.sizes.split(","):
            done = subprocess.run([sys.executable, __file__, "--one", anatomy, size], capture_output=True, text=True)
            if done.returncode != 0:
                results.append({"anatomy": anatomy, "size_mm": float(size), "error": done.stderr.strip()[-500:]})
            else:
                results.append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(json.dumps(results[-1]), flush=True)
    path = save("volume_mesh", {"machine": machine(), "goal_s_per_million_cells": GOAL_SECONDS, "cases": results})
    print(path)


if __name__ == "__main__":
    main()
