"""Seed points: from LPS millimetres to voxel indices, checked against a grid.

Needs only the grid, so the API checks seeds against a study's geometry without its voxels.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ivccommon.errors import SeedError
from ivccommon.imaging.volume import Volume, VolumeGeometry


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


def _fmt(point: np.ndarray) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in point) + ")"
