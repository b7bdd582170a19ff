"""Small helpers on boolean voxel masks shared by the segmentation methods."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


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


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """``mask`` with its enclosed cavities filled (background not face-connected to the array border).

    The same result as ``scipy.ndimage.binary_fill_holes``, by one labelling of the background
    instead of an iterated dilation from the border, which is several times faster on large boxes.
    """
    background, _ = ndimage.label(~mask)
    border = np.zeros(background.max() + 1, dtype=bool)
    for axis in range(mask.ndim):
        for index in (0, -1):
            border[np.unique(np.take(background, index, axis=axis))] = True
    border[0] = True  # label 0 is the mask itself
    return mask | ~border[background]
