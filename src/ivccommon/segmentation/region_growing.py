"""Seeded 3D region growing with an intensity window from the seeds' neighbourhood.

The window is ``mean ± window_sigma · std`` of the voxels within ``neighbourhood_radius_mm`` of
the seeds (pooled over all seeds), or explicit HU bounds. Voxels inside the window that are
connected to a seed (face connectivity by default, which leaks least) form the region.

A window wide enough to stay inside the lumen despite noise misses the partial-volume rim: the
scanner blurs the wall, so rim voxels whose centres are in the lumen read between vessel and
tissue. The region is therefore grown on by at most ``boundary_voxels`` voxels into voxels
brighter than the half-way level between the vessel mean and the tissue just outside it (the
half-maximum rule for a blurred edge). Last, enclosed holes (noise dips in the lumen) are filled,
in 3D and, where a vessel leaves the scan, in the face slices, and the leak guard
(:mod:`ivccommon.segmentation.leak_guard`) cuts off any touching bright structure the flood
spilled into.

The flood fill comes from scikit-image and the morphology from ``scipy.ndimage``; only the seed
statistics, the rim rule and the checks that make the result trustworthy are written here.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage
from skimage.morphology import flood

from ivccommon.errors import EmptyResultError, SeedError
from ivccommon.imaging.volume import LabelMap, Volume
from ivccommon.progress import ProgressCallback
from ivccommon.schemas import RegionGrowingParams
from ivccommon.segmentation.leak_guard import cut_leaks
from ivccommon.segmentation.masks import bounding_box, fill_holes
from ivccommon.segmentation.seeds import refuse_seed_outside_blood, seed_indices


def values_around_seeds(array: np.ndarray, seeds_kji: np.ndarray, spacing_mm, radius_mm: float) -> list[np.ndarray]:
    """For each seed, the values of ``array`` within ``radius_mm`` of it (at least one voxel away)."""
    spacing_kji = np.asarray(spacing_mm, dtype=float)[::-1]
    radius_vox = np.maximum(1, np.ceil(radius_mm / spacing_kji).astype(int))
    radius = max(radius_mm, float(spacing_kji.max()))
    samples = []
    for seed in seeds_kji:
        lo = np.maximum(seed - radius_vox, 0)
        hi = np.minimum(seed + radius_vox + 1, array.shape)
        grid = np.ogrid[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
        dist2 = sum(((axis - s) * d) ** 2 for axis, s, d in zip(grid, seed, spacing_kji, strict=True))
        samples.append(array[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]][dist2 <= radius**2].astype(float))
    return samples


def seed_statistics(volume: Volume, seeds_kji: np.ndarray, radius_mm: float) -> tuple[float, float]:
    """Mean and standard deviation (HU, std at least 1) around the seeds; refuses seeds in air."""
    samples = values_around_seeds(volume.array, seeds_kji, volume.spacing_mm, radius_mm)
    for seed, values in zip(seeds_kji, samples, strict=True):
        refuse_seed_outside_blood(seed, float(values.mean()))
    pooled = np.concatenate(samples)
    return float(pooled.mean()), max(float(pooled.std()), 1.0)


def seed_window(volume: Volume, seeds_kji: np.ndarray, params: RegionGrowingParams) -> tuple[float, float, float]:
    """Intensity window (lower, upper) and the seeds' mean, in the volume's units (HU for CT)."""
    mean, std = seed_statistics(volume, seeds_kji, params.neighbourhood_radius_mm)
    lower = params.lower_hu if params.lower_hu is not None else mean - params.window_sigma * std
    upper = params.upper_hu if params.upper_hu is not None else mean + params.window_sigma * std
    return lower, upper, mean


def flood_from_seeds(allowed: np.ndarray, seeds_kji: np.ndarray, connectivity: int) -> np.ndarray:
    """Voxels of the boolean mask ``allowed`` connected to any seed (connectivity 6 or 26)."""
    region = np.zeros(allowed.shape, dtype=bool)
    allowed_bytes = allowed.view(np.uint8)
    for seed in seeds_kji:
        if not region[tuple(seed)]:
            region |= flood(allowed_bytes, tuple(int(v) for v in seed), connectivity=1 if connectivity == 6 else 3)
    return region


def check_region_size(region: np.ndarray, *, min_voxels: int, max_volume_fraction: float, remedy: str) -> int:
    """The region's voxel count; EmptyResultError when too small or a leak (``remedy`` says what to try)."""
    count = int(np.count_nonzero(region))
    if count < min_voxels:
        raise EmptyResultError(f"the region has only {count} voxels; check the seeds, or {remedy}")
    fraction = count / region.size
    if fraction > max_volume_fraction:
        raise EmptyResultError(
            f"the region covers {100 * fraction:.0f}% of the volume, more than the limit of "
            f"{100 * max_volume_fraction:.0f}%: it leaked out of the vessel; move the seeds, or {remedy}"
        )
    return count


def region_growing(
    volume: Volume,
    seeds_mm: Sequence[Sequence[float]],
    *,
    params: RegionGrowingParams | None = None,
    progress: ProgressCallback | None = None,
) -> LabelMap:
    """Segment the structure connected to the seeds within an intensity window.

    Parameters
    ----------
    volume : Volume
        CT in HU, array shape (nk, nj, ni).
    seeds_mm : sequence of (x, y, z)
        Seed points in LPS mm, each inside the structure.
    params : RegionGrowingParams, optional
        Window, connectivity and safety limits; defaults as documented there.
    progress : callable(fraction, message), optional
        Called with a fraction in [0, 1] as the work advances.

    Returns
    -------
    LabelMap
        Label 1 on the grown region, 0 elsewhere, on the volume's grid.

    Raises
    ------
    SeedError
        A seed outside the volume, in air, or outside its own window.
    EmptyResultError
        The region is smaller than ``min_voxels`` or larger than ``max_volume_fraction``.
    """
    params = params or RegionGrowingParams()
    report = progress or (lambda fraction, message: None)
    seeds = seed_indices(volume, seeds_mm)
    lower, upper, vessel_mean = seed_window(volume, seeds, params)
    report(0.1, f"window {lower:.0f} to {upper:.0f}")

    in_window = (volume.array >= lower) & (volume.array <= upper)
    for seed in seeds:
        if not in_window[tuple(seed)]:
            value = float(volume.array[tuple(seed)])
            raise SeedError(
                f"the voxel at a seed ({value:.0f}) is outside the window {lower:.0f}..{upper:.0f}; "
                "move the seed to the vessel's centre or give explicit bounds"
            )
    region = flood_from_seeds(in_window, seeds, params.connectivity)
    del in_window
    report(0.6, "connected region found")
    structure = ndimage.generate_binary_structure(3, 1 if params.connectivity == 6 else 3)
    box = bounding_box(region, margin=params.boundary_voxels + 3)
    if params.boundary_voxels:
        _grow_rim(volume.array[box], region[box], vessel_mean, upper, params, structure)
        report(0.8, "partial-volume rim added")
    fill_holes_and_cut_leaks(region, box, seeds, volume, upper, params, report)

    count = check_region_size(region, min_voxels=params.min_voxels, max_volume_fraction=params.max_volume_fraction,
                              remedy="narrow the window")
    report(1.0, f"{count} voxels")
    return LabelMap(region.astype(np.uint8), volume.spacing_mm, volume.origin_mm, volume.direction)


def fill_holes_and_cut_leaks(region: np.ndarray, box: tuple[slice, ...], seeds_kji: np.ndarray, volume: Volume,
                             upper: float, params: RegionGrowingParams, report: ProgressCallback) -> None:
    """Fill enclosed holes (in ``box``, and on the volume's faces), then apply the leak guard; in place.

    ``upper``: the window's upper bound (HU); brighter voxels next to the region count as lumen for the guard.
    """
    if params.fill_holes:
        region[box] = fill_holes(region[box])
        _fill_holes_on_faces(region)
        report(0.85, "holes filled")
    cut = cut_leaks(region, seeds_kji, volume.spacing_mm, params.leak_guard_mm, values=volume.array, upper=upper)
    if cut.parts:
        volume_mm3 = cut.voxels * volume.voxel_volume_mm3
        report(0.95, f"leak guard: cut {cut.parts} touching structure(s) off the vessel ({volume_mm3:.0f} mm³)")


def _fill_holes_on_faces(region: np.ndarray) -> None:
    """Fill, in place, the 2D holes of the six boundary slices.

    A noise dip in a vessel where it leaves the scan opens onto the volume's face, so 3D hole
    filling cannot see it as enclosed; within the face slice it is.
    """
    for axis in range(3):
        for index in (0, region.shape[axis] - 1):
            face = np.take(region, index, axis=axis)
            filled = fill_holes(face)
            slicer = [slice(None)] * 3
            slicer[axis] = index
            region[tuple(slicer)] = filled


def _grow_rim(values: np.ndarray, core: np.ndarray, vessel_mean: float, upper: float,
              params: RegionGrowingParams, structure: np.ndarray) -> None:
    """Add to ``core``, in place, rim voxels above the half-way level between tissue and vessel.

    ``values`` and ``core`` are views of the same box, at least 3 voxels wider than the region.
    """
    near = ndimage.binary_dilation(core, structure, iterations=1)
    outside = ndimage.binary_dilation(core, structure, iterations=3) & ~near
    if not outside.any():
        return
    tissue = float(np.median(values[outside]))
    level = tissue + params.boundary_level * (vessel_mean - tissue)
    allowed = (values >= level) & (values <= upper)
    for _ in range(params.boundary_voxels):
        added = ndimage.binary_dilation(core, structure) & allowed & ~core
        if not added.any():
            break
        core |= added
