"""A simulated user for the phantoms: the contours a radiologist would mark for intelligent scissors.

Used by the scissors tests and the accuracy benchmark, and to demonstrate the method without a
person at the screen. The truth of the infrarenal IVC cross-sections comes with the points, so a
result can be scored on exactly the slices the user marked between.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from skimage.measure import find_contours

from ivccommon.errors import EmptyResultError
from ivccommon.imaging.phantom import Phantom
from ivccommon.imaging.volume import Volume


def _slice_of(volume: Volume, z_mm: float) -> int:
    return int(round(float(volume.world_to_index(np.array([0.0, 0.0, z_mm]))[2])))


def infrarenal_cross_sections(phantom: Phantom, k_lo: int, k_hi: int) -> dict[int, np.ndarray]:
    """Truth mask of the infrarenal IVC on each slice k_lo..k_hi (the 2D component holding the
    ``ivc_infrarenal`` seed on its slice, followed slice by slice by largest overlap)."""
    truth = phantom.truth.array.astype(bool)
    seed = np.asarray(phantom.info.seeds["ivc_infrarenal"], float)
    si, sj, sk = np.rint(phantom.truth.world_to_index(seed)).astype(int)

    def component(k, previous):
        labels, _ = ndimage.label(truth[k], structure=np.ones((3, 3)))
        if previous is None:
            value = labels[sj, si]
        else:
            overlap = labels[previous & (labels > 0)]
            value = int(np.bincount(overlap).argmax()) if overlap.size else 0
        if value == 0:
            raise EmptyResultError(f"no IVC cross-section on slice {k}")
        return labels == value

    masks = {sk: component(sk, None)}
    for k in range(sk + 1, k_hi + 1):
        masks[k] = component(k, masks[k - 1])
    for k in range(sk - 1, k_lo - 1, -1):
        masks[k] = component(k, masks[k + 1])
    return masks


def boundary_points(volume: Volume, k: int, mask: np.ndarray, n: int = 4) -> list[tuple[float, float]]:
    """``n`` points evenly spaced along the truth boundary of ``mask`` on slice k, (x, y) mm."""
    contour = max(find_contours(mask.astype(float), 0.5), key=len)  # (j, i), continuous
    arc = np.r_[0.0, np.cumsum(np.hypot(*np.diff(contour, axis=0).T))]
    points = []
    for t in np.arange(n) * arc[-1] / n:
        j, i = contour[min(int(np.searchsorted(arc, t)), len(contour) - 1)]
        x, y, _ = volume.index_to_world(np.array([i, j, k], float))
        points.append((float(x), float(y)))
    return points


def simulated_scissors_user(phantom: Phantom, *, n_slices: int = 10, n_points: int = 4
                            ) -> tuple[dict[int, np.ndarray], dict[int, list[tuple[float, float]]]]:
    """What a user marks for intelligent scissors on the infrarenal IVC of ``phantom``.

    Returns the truth cross-section (bool mask) of the infrarenal IVC on every slice from just
    above the iliac crotch to just below the lowest renal vein, and ``n_points`` boundary points
    (x, y mm) on each of ``n_slices`` slices evenly spread over that range.
    """
    levels = phantom.info.levels
    k_lo = _slice_of(phantom.ct, levels["iliac_confluence"] + 4.0)  # above the crotch
    k_hi = _slice_of(phantom.ct, min(levels["lowest_renal_vein"], levels["lowest_renal_vein_inferior_edge"]) - 2.0)
    masks = infrarenal_cross_sections(phantom, k_lo, k_hi)
    marked = sorted(set(np.linspace(k_lo, k_hi, n_slices).round().astype(int).tolist()))
    return masks, {k: boundary_points(phantom.ct, k, masks[k], n_points) for k in marked}
