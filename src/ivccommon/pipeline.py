"""Stage composition: which stages exist, their parameters, and how they chain.

Each stage is a pure function of typed inputs (see the stage modules; their parameter models are
in :mod:`ivccommon.schemas`); this module runs them in order, reporting progress. The Celery
worker runs the same functions, one task per stage.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ivccommon.imaging.volume import LabelMap, Volume
from ivccommon.schemas import SegmentationParams, SurfaceParams, SurfaceQuality
from ivccommon.segmentation.region_growing import region_growing
from ivccommon.surface.extraction import marching_cubes_surface
from ivccommon.surface.mesh import SurfaceMesh
from ivccommon.surface.quality import surface_quality
from ivccommon.surface.smoothing import smooth_surface

ProgressCallback = Callable[[float, str], None]

SEGMENTATION_METHODS = {"region-growing": region_growing}
"""Segmentation methods by their CLI/API name."""


@dataclass(frozen=True)
class SurfaceResult:
    """A vessel surface and its quality figures."""

    surface: SurfaceMesh
    quality: SurfaceQuality


def segment(volume: Volume, params: SegmentationParams, progress: ProgressCallback | None = None) -> LabelMap:
    """Run the requested segmentation method on ``volume``."""
    method = SEGMENTATION_METHODS[params.method]
    return method(volume, params.seeds_mm, params=params.region_growing, progress=progress)


def build_surface(label: LabelMap, params: SurfaceParams, progress: ProgressCallback | None = None) -> SurfaceResult:
    """Marching cubes, then smoothing, then quality figures."""
    report = progress or (lambda fraction, message: None)
    raw = marching_cubes_surface(label)
    report(0.4, f"marching cubes: {len(raw.faces)} triangles")
    smoothed = smooth_surface(raw, params=params.smoothing)
    report(0.8, f"{params.smoothing.method} smoothing, {params.smoothing.iterations} passes")
    quality = surface_quality(smoothed)
    report(1.0, "quality measured")
    return SurfaceResult(smoothed, quality)


def run_demo(out_dir: Path, *, anatomy: str = "idealized", progress: ProgressCallback | None = None) -> dict:
    """Every stage that exists, in process, on a built-in phantom; returns a summary with timings.

    Writes under ``out_dir``: the phantom (``dicom/``, ``truth.nrrd``, ``phantom.json``),
    ``label.nrrd``, ``segmentation.png``, ``surface.vtp``, ``surface.stl``, ``surface.json``,
    ``surface.png`` and ``summary.json``.
    """
    from ivccommon.imaging.io import read_volume, write_volume
    from ivccommon.imaging.phantom import make_phantom, write_phantom
    from ivccommon.report.figures import segmentation_figure, surface_figure
    from ivccommon.surface.mesh import write_surface

    report = progress or (lambda fraction, message: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}

    def timed(name: str, start: float) -> None:
        seconds[name] = round(time.perf_counter() - start, 3)

    start = time.perf_counter()
    phantom = make_phantom(anatomy, "patient")
    paths = write_phantom(phantom, out_dir, image_format="dicom")
    timed("phantom", start)
    report(0.2, "phantom written as a DICOM series")

    start = time.perf_counter()
    volume = read_volume(paths["ct"])
    timed("read_dicom", start)
    seeds = [phantom.info.seeds["ivc_infrarenal"]]
    start = time.perf_counter()
    label = segment(volume, SegmentationParams(seeds_mm=seeds), progress=lambda f, m: report(0.3 + 0.3 * f, m))
    timed("segment", start)
    write_volume(label, out_dir / "label.nrrd")
    segmentation_figure(volume, label, out_dir / "segmentation.png", point_mm=seeds[0])

    start = time.perf_counter()
    result = build_surface(label, SurfaceParams(), progress=lambda f, m: report(0.6 + 0.35 * f, m))
    timed("surface", start)
    for suffix in (".vtp", ".stl"):
        write_surface(result.surface, out_dir / f"surface{suffix}")
    (out_dir / "surface.json").write_text(result.quality.model_dump_json(indent=2))
    surface_figure(result.surface, out_dir / "surface.png", title=f"{anatomy} phantom, vessel surface")

    truth_mm3 = phantom.truth.foreground_volume_mm3
    summary = {
        "anatomy": anatomy,
        "seeds_mm": seeds,
        "truth_volume_mm3": round(truth_mm3, 1),
        "label_volume_mm3": round(label.foreground_volume_mm3, 1),
        "surface_volume_mm3": round(result.quality.enclosed_volume_mm3, 1),
        "surface_volume_error": round(result.quality.enclosed_volume_mm3 / truth_mm3 - 1, 4),
        "watertight": result.quality.watertight,
        "triangles": result.quality.triangle_count,
        "seconds": seconds,
        "outputs": {name: str(out_dir / name) for name in
                    ("dicom", "truth.nrrd", "phantom.json", "label.nrrd", "segmentation.png", "surface.vtp",
                     "surface.stl", "surface.json", "surface.png")},
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    report(1.0, "done")
    return summary
