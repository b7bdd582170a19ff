"""Self-checks of a segmentation: figures a vein tree cannot have, whichever method made it.

A method that leaks still returns a label; what betrays it is the label's own shape and its place in
the CT. No IVC, iliac or renal vein holds a ball wider than a megacava's (17 mm radius) or cuts more
than about 1,500 mm² of one slice (the IVC with both renal veins in plane), nor is the whole tree
larger than a few hundred mL: a region that does has run into an organ (liver, kidney, spleen). Above
the iliac confluence the tree has one trunk: a second large lumen beside it, slice after slice, is
the aorta (or a duplicated IVC, which the warning names too). A vein that is hardly brighter than
what lies around it cannot have been told from it. Each check gives a figure; a figure beyond its
limit (:class:`ivccommon.schemas.SegmentationCheckParams`) gives a warning that says what it means.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from ivccommon.imaging.volume import LabelMap, Volume
from ivccommon.schemas import SegmentationCheck, SegmentationCheckParams
from ivccommon.segmentation.masks import bounding_box


def check_segmentation(volume: Volume, label: LabelMap, params: SegmentationCheckParams | None = None
                       ) -> SegmentationCheck:
    """The figures of ``label`` (a segmentation of ``volume``) and the warnings they raise."""
    params = params or SegmentationCheckParams()
    region = label.array > 0
    spacing_kji = np.asarray(volume.spacing_mm, dtype=float)[::-1]
    volume_ml = float(np.count_nonzero(region)) * volume.voxel_volume_mm3 / 1000.0
    if not region.any():
        return SegmentationCheck(volume_ml=0.0, vessel_hu=0.0, surroundings_hu=0.0, largest_ball_radius_mm=0.0,
                                 largest_slice_area_mm2=0.0, second_lumen_mm=0.0,
                                 warnings=["the segmentation is empty"])
    box = bounding_box(region, margin=int(np.ceil(4.0 / spacing_kji.min())) + 1)
    sub, values = region[box], volume.array[box]
    outside_distance = ndimage.distance_transform_edt(~sub, sampling=spacing_kji)
    shell = (outside_distance >= 2.0) & (outside_distance <= 4.0)
    vessel_hu = float(np.median(values[sub]))
    surroundings_hu = float(np.median(values[shell])) if shell.any() else vessel_hu
    radius = inscribed_radius_mm(sub, spacing_kji)
    slice_area = largest_slice_area_mm2(sub, spacing_kji)
    second = extra_lumen_mm(sub, spacing_kji, params.lumen_area_mm2, superior_last=volume.direction[2, 2] >= 0)

    warnings = []
    if vessel_hu - surroundings_hu < params.min_contrast_hu:
        warnings.append(f"the segmentation reads {vessel_hu:.0f} HU and what surrounds it {surroundings_hu:.0f} HU: "
                        f"less than {params.min_contrast_hu:.0f} HU apart: it ran into a neighbour of the vein's "
                        "intensity (liver, kidney, bowel) or the scan shows too little contrast")
    if radius > params.max_vein_radius_mm:
        warnings.append(f"a {radius:.0f} mm-radius ball fits inside the segmentation; no vein is that wide "
                        f"(limit {params.max_vein_radius_mm:.0f} mm): it reaches an organ-sized blob (liver, kidney)")
    if slice_area > params.max_cross_section_mm2:
        warnings.append(f"one slice cuts {slice_area:.0f} mm² of the segmentation, more than a vein tree "
                        f"({params.max_cross_section_mm2:.0f} mm²): it spreads into an organ")
    if volume_ml > params.max_vein_ml:
        warnings.append(f"the segmentation holds {volume_ml:.0f} mL, more than an IVC with its iliac veins "
                        f"({params.max_vein_ml:.0f} mL): it leaked")
    if second > params.max_second_lumen_mm:
        warnings.append(f"for {second:.0f} mm the segmentation holds a lumen more than the venous tree has there (a "
                        "second beside the IVC, a third beside the iliac veins): a leak into the aorta or the iliac "
                        "arteries (or a duplicated IVC: check)")
    return SegmentationCheck(volume_ml=round(volume_ml, 2), vessel_hu=round(vessel_hu, 1),
                             surroundings_hu=round(surroundings_hu, 1), largest_ball_radius_mm=round(radius, 1),
                             largest_slice_area_mm2=round(slice_area, 1), second_lumen_mm=round(second, 1),
                             warnings=warnings)


def inscribed_radius_mm(region: np.ndarray, spacing_kji: np.ndarray) -> float:
    """Radius of the largest ball inside ``region``, mm (0 when empty)."""
    if not region.any():
        return 0.0
    box = bounding_box(region, margin=1)
    return float(ndimage.distance_transform_edt(region[box], sampling=spacing_kji).max())


def largest_slice_area_mm2(region: np.ndarray, spacing_kji: np.ndarray) -> float:
    """The largest area of ``region`` in one slice of the array's first axis, mm²."""
    return float(np.count_nonzero(region, axis=(1, 2)).max() * spacing_kji[1] * spacing_kji[2])


def extra_lumen_mm(region: np.ndarray, spacing_kji: np.ndarray, lumen_area_mm2: float, *,
                   superior_last: bool, trunk_run_mm: float = 20.0) -> float:
    """Length (mm) of the slices holding a lumen more than the venous tree has there.

    Slices run along the array's first axis (``superior_last``: its last slice is the most superior).
    The iliac confluence is the lowest slice from which one lumen runs on for ``trunk_run_mm``: above
    it the tree has one trunk, below it two iliac veins. The figure is the larger of the length above
    the confluence with two or more lumens and the length anywhere with three or more.
    """
    pixel_mm2 = spacing_kji[1] * spacing_kji[2]
    counts = []
    for plane in region if superior_last else region[::-1]:
        labels, n = ndimage.label(plane)
        sizes = np.bincount(labels.ravel())[1:] * pixel_mm2 if n else np.zeros(0)
        counts.append(int(np.count_nonzero(sizes >= lumen_area_mm2)))
    counts = np.asarray(counts)
    step = float(spacing_kji[0])
    run = max(1, int(np.ceil(trunk_run_mm / step)))
    single = np.convolve((counts == 1).astype(int), np.ones(run, int), mode="valid") == run
    above = 0.0
    if single.any():
        confluence = int(np.flatnonzero(single)[0])
        above = float(np.count_nonzero(counts[confluence:] >= 2)) * step
    return max(above, float(np.count_nonzero(counts >= 3)) * step)
