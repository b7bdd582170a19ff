"""Seed points: from LPS millimetres to voxel indices, checked against a grid.

Needs only the grid, so the API checks seeds against a study's geometry without its voxels.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ivccommon.errors import SeedError
from ivccommon.imaging.volume import Volume, VolumeGeometry

AIR_HU = -500.0
"""Mean seed-neighbourhood intensity (HU) below which a seed is taken to lie in air or lung."""
BONE_HU = 300.0
"""Mean seed-neighbourhood intensity (HU) above which a seed is taken to lie in bone or calcium.

Contrast-filled venous blood in the venous phase reads ~100–250 HU (science.md §3); cancellous
bone 260 HU and more, cortical bone several hundred more.
"""


def seed_indices(volume: Volume | VolumeGeometry, seeds_mm: Sequence[Sequence[float]]) -> np.ndarray:
    """Voxel indices (k, j, i) of seed points given in LPS mm; shape (n, 3), int.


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


def refuse_seed_outside_blood(seed_kji: np.ndarray, mean_hu: float) -> None:
    """Raise SeedError when the mean intensity around a seed (HU) is that of air or of bone."""
    where = f"seed at voxel (i, j, k) = {tuple(int(v) for v in seed_kji[::-1])}"
    if mean_hu < AIR_HU:
        raise SeedError(f"{where} lies in air (mean {mean_hu:.0f} HU around it, below {AIR_HU:.0f}); "
                        "place seeds inside the contrast-filled vein")
    if mean_hu > BONE_HU:
        raise SeedError(f"{where} lies in bone (mean {mean_hu:.0f} HU around it, above {BONE_HU:.0f}); "
                        "place seeds inside the contrast-filled vein")


def check_seed_intensities(image_path, geometry: VolumeGeometry, seeds_mm: Sequence[Sequence[float]], *,
                           radius_mm: float = 2.0) -> None:
    """Refuse seeds in air or bone by reading only their slices of the image at ``image_path`` (any format).

    For the API, which checks a request before queueing it without loading the volume; the disc
    of ``radius_mm`` in the seed's slice is averaged.
    """
    from ivccommon.imaging.io import read_k_slice

    di, dj, _ = geometry.spacing_mm
    for seed in seed_indices(geometry, seeds_mm):
        k, j, i = (int(v) for v in seed)
        plane = read_k_slice(image_path, k)
        rows, columns = np.ogrid[: plane.shape[0], : plane.shape[1]]
        disc = ((rows - j) * dj) ** 2 + ((columns - i) * di) ** 2 <= max(radius_mm, di, dj) ** 2
        refuse_seed_outside_blood(seed, float(plane[disc].mean()))


def _fmt(point: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in point) + ")"
