"""Region growing on a 512 × 512 × 400 CT, timed against SimpleITK's ConnectedThreshold in the same run.

    .venv/bin/python benchmarks/region_growing_large.py

The patient phantom (20 HU noise) is resampled (linear) onto a 512 × 512 × 400 grid of the same
field of view (0.33 × 0.23 × 0.40 mm voxels, 105 M voxels, int16). Both tools get the same seeds
(all the phantom's seeds) and the same window (our adaptive window from the seed statistics,
rounded inwards to whole HU and passed to both as explicit bounds); the two floods must agree
voxel for voxel (``flood_voxels_differing_from_sitk``). Timed, median of 3 runs each:

- ``sitk_connected_threshold``: ``sitk.ConnectedThreshold`` from a numpy array (the conversion to
  a SimpleITK image is timed too, since our function takes the array);
- ``ivc_flood``: our :func:`region_growing` with the same job, window and connectivity only (no
  partial-volume rim, no hole filling, no leak guard): the like-for-like comparison;
- ``ivc_default``: our :func:`region_growing` with its defaults (rim, hole filling, leak guard).

Peak memory is not compared here (see upload_memory.py for the service). Results go to
benchmarks/results/region_growing_large.json.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import SimpleITK as sitk
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import median_seconds, save  # noqa: E402

from ivccommon.imaging.phantom import make_phantom  # noqa: E402
from ivccommon.imaging.volume import Volume  # noqa: E402
from ivccommon.schemas import RegionGrowingParams  # noqa: E402
from ivccommon.segmentation.region_growing import region_growing, seed_window  # noqa: E402
from ivccommon.segmentation.seeds import seed_indices  # noqa: E402

SHAPE_KJI = (400, 512, 512)
REPEATS = 3


def large_volume() -> tuple[Volume, list[list[float]]]:
    """The patient phantom resampled onto SHAPE_KJI voxels over the same field of view."""
    phantom = make_phantom("idealized", "patient", noise_hu=20.0)
    ct = phantom.ct
    factors = [n / m for n, m in zip(SHAPE_KJI, ct.array.shape, strict=True)]
    array = ndimage.zoom(ct.array, factors, order=1, output=np.int16, grid_mode=False)
    spacing = tuple(float(s * (m - 1) / (n - 1)) for s, m, n in
                    zip(ct.spacing_mm, ct.array.shape[::-1], SHAPE_KJI[::-1], strict=True))
    return Volume(array, spacing, ct.origin_mm, ct.direction), list(phantom.info.seeds.values())


def main() -> None:
    volume, seeds_mm = large_volume()
    seeds = seed_indices(volume, seeds_mm)
    lower, upper, _ = seed_window(volume, seeds, RegionGrowingParams())
    lower, upper = math.ceil(lower), math.floor(upper)  # integer HU: SimpleITK casts bounds to the pixel type
    flood_only = RegionGrowingParams(lower_hu=lower, upper_hu=upper, boundary_voxels=0, fill_holes=False,
                                     leak_guard_mm=0)

    def sitk_run() -> np.ndarray:
        image = sitk.GetImageFromArray(volume.array)
        grown = sitk.ConnectedThreshold(image, seedList=[tuple(int(v) for v in s[::-1]) for s in seeds],
                                        lower=float(lower), upper=float(upper), replaceValue=1)
        return sitk.GetArrayViewFromImage(grown).astype(bool)

    t_sitk, reference = median_seconds(sitk_run, repeats=REPEATS)
    t_flood, flood = median_seconds(lambda: region_growing(volume, seeds_mm, params=flood_only).array.astype(bool),
                                    repeats=REPEATS)
    t_default, default = median_seconds(lambda: region_growing(volume, seeds_mm).array.astype(bool),
                                        repeats=REPEATS)
    differing = int(np.count_nonzero(flood != reference))
    payload = {
        "shape_kji": list(SHAPE_KJI), "voxels": int(np.prod(SHAPE_KJI)), "spacing_mm": list(volume.spacing_mm),
        "window_hu": [round(lower, 1), round(upper, 1)], "seeds": len(seeds),
        "seconds": {"sitk_connected_threshold": round(t_sitk, 3), "ivc_flood": round(t_flood, 3),
                    "ivc_default": round(t_default, 3)},
        "ratio_vs_sitk": {"ivc_flood": round(t_flood / t_sitk, 2), "ivc_default": round(t_default / t_sitk, 2)},
        "voxels_grown": {"sitk": int(reference.sum()), "ivc_flood": int(flood.sum()),
                         "ivc_default": int(default.sum())},
        "flood_voxels_differing_from_sitk": differing,
    }
    path = save("region_growing_large", payload)
    print(payload)
    print(path)


if __name__ == "__main__":
    main()
