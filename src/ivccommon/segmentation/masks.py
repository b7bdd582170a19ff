"""Small helpers on boolean voxel masks shared by the segmentation methods."""

from __future__ import annotations

import numpy as np


def bounding_box(mask: np.ndarray, *, margin: int) -> tuple[slice, ...]:
    """Slices of the box around the non-zero voxels of ``mask``, widened by ``margin`` voxels.

    Found from the projections on each axis (no index list), so it stays fast on 100 M voxels.
    """
    bounds = []
    for axis in range(mask.ndim):
        others = tuple(a for a in range(mask.ndim) if a != axis)
        occupied = np.flatnonzero(mask.any(axis=others))
        if occupied.size == 0:
            raise ValueError("the mask is empty")
        low = max(int(occupied[0]) - margin, 0)
        high = min(int(occupied[-1]) + margin + 1, mask.shape[axis])
        bounds.append(slice(low, high))
    return tuple(bounds)
