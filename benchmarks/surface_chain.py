"""Time of every step of the surface chain on the `idealized` phantom at both resolutions.

    .venv/bin/python benchmarks/surface_chain.py [--repeats 3]

From the segmented CT (region growing from the phantom's seed): centerline (with measurements),
marching cubes, Poisson (when over-refined), HC smoothing, clipping and capping, remeshing to
0.8 mm, quality. The centerline is set against scikit-image's bare 3D thinning of the same mask
resampled to the same 0.87 mm grid (the reference: what graph building, naming, radii and
measurements add). Results go to benchmarks/results/surface_chain.json.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy import ndimage
from skimage.morphology import skeletonize

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import save  # noqa: E402

from ivccommon.imaging.phantom import make_phantom  # noqa: E402
from ivccommon.pipeline import build_surface, find_centerline, segment  # noqa: E402
from ivccommon.schemas import RemeshParams, SegmentationParams, SurfaceParams  # noqa: E402


def bare_skeleton(mask: np.ndarray, spacing_kji: np.ndarray, step_mm: float = 0.87) -> int:
    resampled = ndimage.zoom(mask.astype(np.uint8), spacing_kji / step_mm, order=0)
    return int(np.count_nonzero(skeletonize(resampled)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    params = SurfaceParams(remeshing=RemeshParams(target_edge_mm=0.8))
    results = {}
    for resolution in ("patient", "idealized"):
        phantom = make_phantom("idealized", resolution)
        label = segment(phantom.ct, SegmentationParams(seeds_mm=[phantom.info.seeds["ivc_infrarenal"]]))
        runs, centerline_s, skeleton_s = [], [], []
        for _ in range(args.repeats):
            start = time.perf_counter()
            found = find_centerline(label, params.centerline)
            centerline_s.append(time.perf_counter() - start)
            start = time.perf_counter()
            bare_skeleton(label.array > 0, np.asarray(label.spacing_mm)[::-1])
            skeleton_s.append(time.perf_counter() - start)
            runs.append(build_surface(label, params, centerline=found.centerline))
        steps = {name: round(statistics.median(r.step_seconds[name] for r in runs), 3) for name in runs[0].step_seconds}
        last = runs[-1]
        results[resolution] = {
            "voxels": int(label.array.size),
            "centerline_s": round(statistics.median(centerline_s), 3),
            "reference_skimage_skeletonize_s": round(statistics.median(skeleton_s), 3),
            "centerline_ratio": round(statistics.median(centerline_s) / statistics.median(skeleton_s), 2),
            "steps_s": steps,
            "total_surface_s": round(sum(steps.values()), 3),
            "poisson_applied": last.poisson_applied,
            "triangles": last.quality.triangle_count,
            "mean_edge_mm": round(last.quality.mean_edge_length_mm, 3),
            "watertight": last.quality.watertight,
        }
        print(resolution, results[resolution], flush=True)
    print(f"written {save('surface_chain', {'anatomy': 'idealized', 'repeats': args.repeats, **results})}")


if __name__ == "__main__":
    main()
