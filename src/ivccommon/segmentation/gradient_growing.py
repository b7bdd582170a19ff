"""Seeded 3D region growing that stops on the gradient magnitude, for noisy scans.

The paper's gradient-based region growing (Amira) grows like region growing but terminates on the
magnitude of the intensity gradient, ``G = |∇I|``, rather than on intensity. Here ``G`` is the
3D Gaussian-derivative gradient magnitude in HU/mm: each axis's derivative is a Gaussian
derivative of scale ``gradient_sigma_mm`` converted to voxels per axis (the patient grid is
0.87 × 0.87 × 1.5 mm), divided by that axis's spacing. This is what
``scipy.ndimage.gaussian_gradient_magnitude`` computes, except that it works in voxel units and
would weigh the 1.5 mm axis wrongly; ``generic_gradient_magnitude`` with the spacing-aware
derivative keeps the same filter in mm.

A voxel joins the core if it is connected to a seed (face connectivity by default), its intensity
is inside a wide window ``mean ± window_sigma · std`` from the seeds (only to keep out bone, air
and fat; the gradient does the stopping) and ``G`` is below an adaptive threshold::

    threshold = clip(gradient_factor · G_seeds, min_edge_fraction · G_edge, max_edge_fraction · G_edge)

``G_seeds`` is the mean ``G`` around the seeds, i.e. what the noise alone produces in the lumen;
``G_edge = (vessel_mean - tissue_hu) / (sqrt(2π) · gradient_sigma_mm)`` is the peak gradient of
a step from lumen to tissue seen at that scale. The noise term keeps the core connected through a
noisy lumen; the clip keeps the threshold well below the wall whatever the noise is.

Since ``G`` is high on both sides of the wall, the core stops about a ``gradient_sigma_mm`` inside
the lumen. It is then grown on, as in :func:`region_growing`, by at most ``boundary_mm`` (or
``boundary_voxels`` voxels) into voxels brighter than the half-way level between the vessel and the
tissue beyond the rim (the half-maximum rule), and enclosed holes are filled, in 3D and in the face slices.
The seed window, rim step and hole filling are those of :mod:`region_growing`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from ivccommon.errors import SeedError
from ivccommon.imaging.volume import LabelMap, Volume
from ivccommon.progress import ProgressCallback
from ivccommon.schemas import GradientGrowingParams
from ivccommon.segmentation.masks import bounding_box
from ivccommon.segmentation.region_growing import (
    check_region_size,
    fill_holes_and_cut_leaks,
    flood_from_seeds,
    seed_window,
    values_around_seeds,
)
from ivccommon.segmentation.seeds import seed_indices


def gradient_magnitude_mm(array: np.ndarray, spacing_mm: Sequence[float], sigma_mm: float) -> np.ndarray:
    """Gaussian-derivative gradient magnitude of ``array`` (k, j, i) in units per mm, float32.

    ``spacing_mm`` is (di, dj, dk) as in :class:`Volume`; ``sigma_mm`` is converted per axis.
    """
    spacing_kji = np.asarray(spacing_mm, dtype=float)[::-1]
    sigma_vox = sigma_mm / spacing_kji

    def derivative(values, axis, output, mode, cval):
        order = [0, 0, 0]
        order[axis] = 1
        result = ndimage.gaussian_filter(values, sigma_vox, order=order, output=output, mode=mode, cval=cval)
        result /= spacing_kji[axis]
        return result

    return ndimage.generic_gradient_magnitude(
        np.asarray(array, dtype=np.float32), derivative, output=np.float32, mode="nearest"
    )


def gradient_threshold(params: GradientGrowingParams, seed_gradient: float, vessel_mean: float) -> float:
    """The stopping threshold on the gradient magnitude, HU/mm (see the module docstring)."""
    if params.gradient_threshold is not None:
        return float(params.gradient_threshold)
    edge = max(vessel_mean - params.tissue_hu, 1.0) / (math.sqrt(2 * math.pi) * params.gradient_sigma_mm)
    return float(np.clip(params.gradient_factor * seed_gradient, params.min_edge_fraction * edge,
                         params.max_edge_fraction * edge))


def gradient_growing(
    volume: Volume,
    seeds_mm: Sequence[Sequence[float]],
    *,
    params: GradientGrowingParams | None = None,
    progress: ProgressCallback | None = None,
) -> LabelMap:
    """Segment the structure connected to the seeds, stopping where the gradient magnitude is high.

    Parameters
    ----------
    volume : Volume
        CT in HU, array shape (nk, nj, ni).
    seeds_mm : sequence of (x, y, z)
        Seed points in LPS mm, each inside the structure.
    params : GradientGrowingParams, optional
        Gradient scale and threshold, window, rim and safety limits; defaults as documented there.
    progress : callable(fraction, message), optional
        Called with a fraction in [0, 1] as the work advances.

    Returns
    -------
    LabelMap
        Label 1 on the grown region, 0 elsewhere, on the volume's grid.

    Raises
    ------
    SeedError
        A seed outside the volume, in air, outside its window or on an edge (gradient above threshold).
    EmptyResultError
        The region is smaller than ``min_voxels`` or larger than ``max_volume_fraction``.
    """
    params = params or GradientGrowingParams()
    report = progress or (lambda fraction, message: None)
    seeds = seed_indices(volume, seeds_mm)
    lower, upper, vessel_mean = seed_window(volume, seeds, params)
    report(0.1, f"window {lower:.0f} to {upper:.0f}")

    gradient = gradient_magnitude_mm(volume.array, volume.spacing_mm, params.gradient_sigma_mm)
    seed_gradient = float(np.concatenate(
        values_around_seeds(gradient, seeds, volume.spacing_mm, params.neighbourhood_radius_mm)).mean())
    threshold = gradient_threshold(params, seed_gradient, vessel_mean)
    report(0.4, f"gradient threshold {threshold:.1f} HU/mm (seeds {seed_gradient:.1f} HU/mm)")

    allowed = (volume.array >= lower) & (volume.array <= upper) & (gradient < threshold)
    del gradient
    for seed in seeds:
        if not allowed[tuple(seed)]:
            value = float(volume.array[tuple(seed)])
            raise SeedError(
                f"the voxel at a seed ({value:.0f} HU) is outside the window {lower:.0f}..{upper:.0f} or on an "
                f"edge (gradient above {threshold:.1f} HU/mm); move the seed to the vessel's centre"
            )
    region = flood_from_seeds(allowed, seeds, params.connectivity)
    del allowed
    report(0.6, "connected low-gradient core found")

    structure = ndimage.generate_binary_structure(3, 1 if params.connectivity == 6 else 3)
    steps = rim_steps(params, volume.spacing_mm)
    box = bounding_box(region, margin=2 * steps + 3)
    if steps:
        _grow_past_the_wall(volume.array[box], region[box], vessel_mean, upper, params, structure, steps)
        report(0.8, "rim added up to the half-maximum level")
    fill_holes_and_cut_leaks(region, box, seeds, volume, upper, params, report)

    count = check_region_size(region, min_voxels=params.min_voxels, max_volume_fraction=params.max_volume_fraction,
                              remedy=f"change the gradient threshold ({threshold:.1f} HU/mm) or narrow the window")
    report(1.0, f"{count} voxels")
    return LabelMap(region.astype(np.uint8), volume.spacing_mm, volume.origin_mm, volume.direction)


def rim_steps(params: GradientGrowingParams, spacing_mm) -> int:
    """Voxel steps of the rim growth: ``boundary_mm`` over the smallest voxel size, else ``boundary_voxels``."""
    if params.boundary_mm is None:
        return params.boundary_voxels
    return math.ceil(params.boundary_mm / min(spacing_mm) - 1e-9)


def _grow_past_the_wall(values: np.ndarray, core: np.ndarray, vessel_mean: float, upper: float,
                        params: GradientGrowingParams, structure: np.ndarray, steps: int) -> None:
    """Grow ``core`` in place by up to ``steps`` voxels above the half-maximum level.

    Like the rim step of :func:`region_growing`, but the tissue level is sampled in a shell
    beyond the rim (``steps + 1`` to ``2 · steps + 2`` voxels from the core):
    the gradient stop leaves the core a few voxels inside the wall, where the shell right next to
    it is still lumen. ``values`` and ``core`` are views of the same box.
    """
    reach = ndimage.binary_dilation(core, structure, iterations=steps + 1)
    shell = ndimage.binary_dilation(reach, structure, iterations=steps + 1) & ~reach
    if not shell.any():
        return
    tissue = float(np.median(values[shell]))
    level = tissue + params.boundary_level * (vessel_mean - tissue)
    allowed = (values >= level) & (values <= upper)
    for _ in range(steps):
        added = ndimage.binary_dilation(core, structure) & allowed & ~core
        if not added.any():
            break
        core |= added
