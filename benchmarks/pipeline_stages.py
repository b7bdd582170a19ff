"""Per-stage times on the `patient` phantom, each against a reference tool in the same run.

    .venv/bin/python benchmarks/pipeline_stages.py [--anatomy idealized] [--repeats 5]

Reference tools: SimpleITK's ImageSeriesReader (DICOM read) and ConnectedThreshold (region
growing with the same window, no rim step), VTK's vtkDiscreteFlyingEdges3D (surface extraction of
the same mask) and MeshLab's HC filter through pymeshlab (smoothing, same number of passes).
A ratio above 1 means ours is slower. Results go to benchmarks/results/pipeline_stages.json.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import pymeshlab
import SimpleITK as sitk
from vtkmodules.util.numpy_support import numpy_to_vtk
from vtkmodules.vtkCommonDataModel import vtkImageData
from vtkmodules.vtkFiltersGeneral import vtkDiscreteFlyingEdges3D

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import median_seconds, save  # noqa: E402

from ivccommon.imaging.io import read_volume, write_dicom_series  # noqa: E402
from ivccommon.imaging.phantom import make_phantom  # noqa: E402
from ivccommon.schemas import RegionGrowingParams, SmoothingParams  # noqa: E402
from ivccommon.segmentation.region_growing import region_growing, seed_window  # noqa: E402
from ivccommon.segmentation.seeds import seed_indices  # noqa: E402
from ivccommon.surface.extraction import marching_cubes_surface  # noqa: E402
from ivccommon.surface.quality import surface_quality  # noqa: E402
from ivccommon.surface.smoothing import smooth_surface  # noqa: E402


def sitk_read(directory: Path):
    reader = sitk.ImageSeriesReader()
    reader.SetFileNames(sitk.ImageSeriesReader.GetGDCMSeriesFileNames(str(directory)))
    return reader.Execute()


def sitk_grow(image, seed_kji, lower, upper):
    return sitk.ConnectedThreshold(image, seedList=[tuple(int(v) for v in seed_kji[::-1])], lower=lower, upper=upper)


def vtk_flying_edges(mask: np.ndarray, spacing):
    padded = np.pad(mask, 1).astype(np.uint8)
    image = vtkImageData()
    image.SetDimensions(padded.shape[2], padded.shape[1], padded.shape[0])
    image.SetSpacing(*spacing)
    image.GetPointData().SetScalars(numpy_to_vtk(padded.ravel(), deep=True))
    contour = vtkDiscreteFlyingEdges3D()
    contour.SetInputData(image)
    contour.SetValue(0, 1)
    contour.Update()
    return contour.GetOutput().GetNumberOfPolys()


def meshlab_hc(surface, iterations):
    meshset = pymeshlab.MeshSet()
    meshset.add_mesh(pymeshlab.Mesh(surface.vertices_mm, surface.faces))
    for _ in range(iterations):
        meshset.apply_coord_hc_laplacian_smoothing()
    return meshset.current_mesh().vertex_matrix()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--anatomy", default="idealized")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rows = []

    def record(stage, ours, reference=None, reference_name=None, note=""):
        row = {"stage": stage, "ours_s": round(ours, 4), "reference": reference_name,
               "reference_s": None if reference is None else round(reference, 4),
               "ratio": None if reference is None else round(ours / reference, 2), "note": note}
        rows.append(row)
        print(f"{stage:24s} {ours:8.3f} s" + (f"   {reference_name}: {reference:.3f} s  ratio {ours / reference:.2f}"
                                               if reference is not None else ""), flush=True)

    seconds, phantom = median_seconds(lambda: make_phantom(args.anatomy, "patient"), repeats=args.repeats)
    record("phantom", seconds, note=f"{phantom.ct.array.size / 1e6:.2f} M voxels")
    with tempfile.TemporaryDirectory() as scratch:
        counter = iter(range(10**6))
        seconds, _ = median_seconds(lambda: write_dicom_series(phantom.ct, Path(scratch) / f"s{next(counter)}"),
                                    repeats=args.repeats)
        record("dicom_write", seconds, note=f"{phantom.ct.array.shape[0]} slices")
        series = Path(scratch) / "s0"
        ours, volume = median_seconds(lambda: read_volume(series), repeats=args.repeats)
        reference, image = median_seconds(lambda: sitk_read(series), repeats=args.repeats)
        assert np.array_equal(sitk.GetArrayViewFromImage(image), volume.array)
        record("dicom_read", ours, reference, "SimpleITK ImageSeriesReader")

    seeds = [phantom.info.seeds["ivc_infrarenal"]]
    params = RegionGrowingParams()
    ours, label = median_seconds(lambda: region_growing(volume, seeds, params=params), repeats=args.repeats)
    seed = seed_indices(volume, seeds)[0]
    lower, upper, _ = seed_window(volume, seed[None], params)
    reference, _ = median_seconds(lambda: sitk_grow(image, seed, lower, upper), repeats=args.repeats)
    flood_only = params.model_copy(update={"boundary_voxels": 0, "fill_holes": False, "leak_guard_mm": 0.0})
    ours_flood, _ = median_seconds(lambda: region_growing(volume, seeds, params=flood_only), repeats=args.repeats)
    record("region_growing_flood", ours_flood, reference, "SimpleITK ConnectedThreshold",
           note="same work as the reference: window and flood only")
    truth = phantom.truth.array > 0
    grown = label.array > 0
    dice = 2 * np.count_nonzero(grown & truth) / (np.count_nonzero(grown) + np.count_nonzero(truth))
    record("region_growing", ours, reference, "SimpleITK ConnectedThreshold",
           note=f"Dice {dice:.4f} vs truth; ours adds the rim step, hole filling and the leak guard")

    ours, raw = median_seconds(lambda: marching_cubes_surface(label), repeats=args.repeats)
    reference, _ = median_seconds(lambda: vtk_flying_edges(label.array, label.spacing_mm), repeats=args.repeats)
    record("marching_cubes", ours, reference, "VTK vtkDiscreteFlyingEdges3D", note=f"{len(raw.faces)} triangles")

    smoothing = SmoothingParams()
    ours, smoothed = median_seconds(lambda: smooth_surface(raw, params=smoothing), repeats=args.repeats)
    reference, meshlab_vertices = median_seconds(lambda: meshlab_hc(raw, smoothing.iterations), repeats=args.repeats)
    volume_raw = surface_quality(raw).enclosed_volume_mm3
    change_ours = surface_quality(smoothed).enclosed_volume_mm3 / volume_raw - 1
    change_meshlab = surface_quality(raw.with_vertices(meshlab_vertices)).enclosed_volume_mm3 / volume_raw - 1
    record("hc_smoothing", ours, reference, "pymeshlab HC filter",
           note=f"{smoothing.iterations} passes; volume change ours {100 * change_ours:+.2f}%, "
           f"MeshLab {100 * change_meshlab:+.2f}%")

    seconds, quality = median_seconds(lambda: surface_quality(smoothed), repeats=args.repeats)
    error = quality.enclosed_volume_mm3 / phantom.truth.foreground_volume_mm3 - 1
    record("quality", seconds, note=f"surface volume vs truth {100 * error:+.2f}%")
    path = save("pipeline_stages", {"anatomy": args.anatomy, "resolution": "patient", "repeats": args.repeats,
                                    "stages": rows})
    print(f"written {path}")


if __name__ == "__main__":
    main()
