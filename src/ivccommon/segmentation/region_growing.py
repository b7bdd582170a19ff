"""Seeded 3D region growing with an intensity window from the seeds' neighbourhood.

The window is ``mean ± window_sigma · std`` of the voxels within ``neighbourhood_radius_mm`` of
the seeds (pooled over all seeds), or explicit HU bounds. Voxels inside the window that are
connected to a seed (face connectivity by default, which leaks least) form the region.

A window wide enough to stay inside the lumen despite noise misses the partial-volume rim: the
scanner blurs the wall, so rim voxels whose centres are in the lumen read between vessel and
tissue. The region is therefore grown on by at most ``boundary_voxels`` voxels into voxels
brighter than the half-way level between the vessel mean and the tissue just outside it (the
half-maximum rule for a blurred edge). Last, enclosed holes (noise dips in the lumen) are filled.

Thresholding and connected components come from ``scipy.ndimage``; only the seed statistics and
the checks that make the result trustworthy are written here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from pydantic import BaseModel, Field, model_validator
from scipy import ndimage

from ivccommon.errors import EmptyResultError, SeedError
from ivccommon.imaging.volume import LabelMap, Volume, VolumeGeometry

ProgressCallback = Callable[[float, str], None]

AIR_HU = -500.0
"""Mean seed-neighbourhood intensity (HU) below which a seed is taken to lie in air or lung."""


class RegionGrowingParams(BaseModel):
    """Parameters of :func:`region_growing` (HU for intensities, mm for lengths)."""

    window_sigma: float = Field(2.5, gt=0, le=10, description="half-width of the window in seed std devs")
    neighbourhood_radius_mm: float = Field(2.0, gt=0, le=20, description="radius of the seed sample, mm")
    lower_hu: float | None = Field(None, description="explicit lower bound (HU); overrides the adaptive one")
    upper_hu: float | None = Field(None, description="explicit upper bound (HU); overrides the adaptive one")
    connectivity: int = Field(6, description="6 (faces) or 26 (faces, edges, corners)")
    fill_holes: bool = Field(True, description="fill cavities enclosed by the region")
    boundary_voxels: int = Field(1, ge=0, le=10, description="partial-volume rim growth, voxels (0: none)")
    boundary_level: float = Field(
        0.5, gt=0, lt=1, description="rim threshold as a fraction from the tissue to the vessel mean"
    )
    max_volume_fraction: float = Field(
        0.3, gt=0, le=1, description="refuse a region larger than this fraction of the volume (a leak)"
    )
    min_voxels: int = Field(20, ge=1, description="refuse a region smaller than this")

    @model_validator(mode="after")
    def _check(self) -> RegionGrowingParams:
        if self.connectivity not in (6, 26):
            raise ValueError("connectivity must be 6 or 26")
        if self.lower_hu is not None and self.upper_hu is not None and self.lower_hu >= self.upper_hu:
            raise ValueError("lower_hu must be below upper_hu")
        return self


def seed_indices(volume: Volume | VolumeGeometry, seeds_mm: Sequence[Sequence[float]]) -> np.ndarray:
    """Voxel indices (k, j, i) of seed points given in LPS mm; shape (n, 3), int.

    Only the grid is needed, so the API checks seeds against a study's geometry without its voxels.

    Raises
    ------
    SeedError
        If there is no seed or a seed lies outside the volume.
    """
    if len(seeds_mm) == 0:
        raise SeedError("at least one seed point (x, y, z in mm, LPS) is needed")
    rows = []
    for seed in seeds_mm:
        point = np.asarray(seed, dtype=float)
        if point.shape != (3,) or not np.all(np.isfinite(point)):
            raise SeedError(f"a seed must be three finite numbers in mm, got {list(seed)}")
        index = volume.world_to_index(point)
        if not volume.contains_index(index):
            low, high = volume.bounds_mm()
            raise SeedError(
                f"seed {_fmt(point)} mm lies outside the volume, which spans {_fmt(low)} to {_fmt(high)} mm (LPS)"
            )
        i, j, k = np.rint(index).astype(int)
        rows.append((k, j, i))
    return np.asarray(rows, dtype=int)


def seed_window(volume: Volume, seeds_kji: np.ndarray, params: RegionGrowingParams) -> tuple[float, float, float]:
    """Intensity window (lower, upper) and the seeds' mean, in the volume's units (HU for CT)."""
    samples = []
    radius_vox = np.maximum(
        1, np.ceil(params.neighbourhood_radius_mm / np.asarray(volume.spacing_mm)[::-1]).astype(int)
    )
    spacing_kji = np.asarray(volume.spacing_mm)[::-1]
    for seed in seeds_kji:
        lo = np.maximum(seed - radius_vox, 0)
        hi = np.minimum(seed + radius_vox + 1, volume.array.shape)
        block = volume.array[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]].astype(float)
        grid = np.stack(
            np.meshgrid(*[np.arange(a, b) for a, b in zip(lo, hi, strict=True)], indexing="ij"), axis=-1
        )
        dist_mm = np.linalg.norm((grid - seed) * spacing_kji, axis=-1)
        inside = dist_mm <= max(params.neighbourhood_radius_mm, float(spacing_kji.max()))
        values = block[inside]
        mean = float(values.mean())
        if mean < AIR_HU:
            raise SeedError(
                f"seed at voxel (i, j, k) = {tuple(int(v) for v in seed[::-1])} lies in air "
                f"(mean {mean:.0f} HU around it); place seeds inside the contrast-filled vein"
            )
        samples.append(values)
    pooled = np.concatenate(samples)
    mean, std = float(pooled.mean()), float(pooled.std())
    std = max(std, 1.0)
    lower = params.lower_hu if params.lower_hu is not None else mean - params.window_sigma * std
    upper = params.upper_hu if params.upper_hu is not None else mean + params.window_sigma * std
    return lower, upper, mean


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
    structure = ndimage.generate_binary_structure(3, 1 if params.connectivity == 6 else 3)
    components, _ = ndimage.label(in_window, structure=structure)
    del in_window
    report(0.6, "connected components")
    wanted = np.unique(components[tuple(seeds.T)])
    region = np.isin(components, wanted)
    del components
    if params.boundary_voxels:
        _grow_rim(volume.array, region, vessel_mean, upper, params, structure)
        report(0.8, "partial-volume rim added")
    if params.fill_holes:
        region = ndimage.binary_fill_holes(region)
    report(0.9, "holes filled")

    count = int(np.count_nonzero(region))
    if count < params.min_voxels:
        raise EmptyResultError(f"the region has only {count} voxels; check the seeds and the window")
    fraction = count / region.size
    if fraction > params.max_volume_fraction:
        raise EmptyResultError(
            f"the region covers {100 * fraction:.0f}% of the volume, more than the limit of "
            f"{100 * params.max_volume_fraction:.0f}%: it leaked out of the vessel; narrow the window "
            "or move the seeds"
        )
    report(1.0, f"{count} voxels")
    return LabelMap(region.astype(np.uint8), volume.spacing_mm, volume.origin_mm, volume.direction)


def _grow_rim(array: np.ndarray, region: np.ndarray, vessel_mean: float, upper: float,
              params: RegionGrowingParams, structure: np.ndarray) -> None:
    """Add, in place, rim voxels above the half-way level between tissue and vessel (see module doc)."""
    margin = params.boundary_voxels + 3
    occupied = np.argwhere(region)
    low = np.maximum(occupied.min(axis=0) - margin, 0)
    high = np.minimum(occupied.max(axis=0) + margin + 1, region.shape)
    window = tuple(slice(a, b) for a, b in zip(low, high, strict=True))
    core, values = region[window], array[window]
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


def _fmt(point: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in point) + ")"
