"""Agreement between a segmentation and a reference: Dice, 95th-percentile Hausdorff distance, volume error.

The surface distance follows the usual definition (as in MONAI's ``compute_hausdorff_distance`` with
``percentile=95``): boundary voxels are those of a mask with a background face neighbour; the
distance from each boundary voxel of one mask to the nearest boundary voxel of the other is
measured in mm with the voxel size (Euclidean distance transform), and the larger of the two
directed 95th percentiles is reported.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field
from scipy import ndimage

from ivccommon.errors import InvalidInputError
from ivccommon.segmentation.masks import bounding_box


class Agreement(BaseModel):
    """How well a segmentation matches a reference."""

    dice: float = Field(description="2|A∩B| / (|A| + |B|), 0 to 1")
    hd95_mm: float = Field(description="95th-percentile symmetric surface distance, mm")
    volume_error: float = Field(description="(|A| − |B|) / |B|, relative (negative: too small)")


def agreement(segmentation: np.ndarray, reference: np.ndarray, spacing_mm) -> Agreement:
    """Dice, HD95 (mm) and relative volume error of boolean ``segmentation`` against ``reference``.

    ``spacing_mm`` is (di, dj, dk) for arrays indexed (k, j, i).
    """
    a, b = np.asarray(segmentation, bool), np.asarray(reference, bool)
    if a.shape != b.shape:
        raise InvalidInputError(f"masks of different shapes: {a.shape} and {b.shape}")
    if not b.any():
        raise InvalidInputError("the reference mask is empty")
    overlap = np.count_nonzero(a & b)
    size_a, size_b = np.count_nonzero(a), np.count_nonzero(b)
    dice = 2.0 * overlap / (size_a + size_b)
    hd95 = float("inf") if size_a == 0 else hausdorff95_mm(a, b, spacing_mm)
    return Agreement(dice=round(dice, 5), hd95_mm=round(hd95, 3), volume_error=round((size_a - size_b) / size_b, 5))


def hausdorff95_mm(a: np.ndarray, b: np.ndarray, spacing_mm) -> float:
    """Symmetric 95th-percentile distance (mm) between the boundaries of two non-empty boolean masks."""
    sampling = np.asarray(spacing_mm, dtype=float)[::-1]
    box = bounding_box(a | b, margin=1)
    a, b = np.pad(a[box], 1), np.pad(b[box], 1)
    edge_a, edge_b = _boundary(a), _boundary(b)
    to_b = ndimage.distance_transform_edt(~edge_b, sampling=sampling)[edge_a]
    to_a = ndimage.distance_transform_edt(~edge_a, sampling=sampling)[edge_b]
    return float(max(np.percentile(to_b, 95), np.percentile(to_a, 95)))


def _boundary(mask: np.ndarray) -> np.ndarray:
    return mask & ~ndimage.binary_erosion(mask)

