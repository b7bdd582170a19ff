"""Refinement of a segmentation by a morphological geodesic active contour (level set).

Any label map (region growing, gradient growing, ...) is the initial level set of
``skimage.segmentation.morphological_geodesic_active_contour``. The edge map is
``skimage.segmentation.inverse_gaussian_gradient`` of the CT, scaled to 0..1 over the
vessel-to-tissue contrast (so ``edge_alpha`` means the same on any scan), with the Gaussian
scale ``edge_sigma_mm`` converted to voxels per axis. Everything runs on the bounding box of the
initial label widened by ``margin_mm``, which keeps it to a fraction of a second.

With no balloon force the contour only moves towards the edges (the attraction term) and is
smoothed by the morphological curvature operator ``smoothing`` times per iteration, which
rounds the boundary and cuts bridges a couple of voxels wide, where a region leaked into a
neighbouring bright structure. The contour is stopped early once an iteration pair leaves it
unchanged (``iterations`` is the maximum). On thin vessels and the 1.5 mm slices the curvature
operator also peels about one voxel off the whole wall (some 5 % of the volume, which would cost
Dice), so the initial voxels within ``RESTORE_VOXELS`` (1) voxel of the evolved contour are given
back: only what vanished entirely — bridges, spurs — stays cut.

The vessel must not be lost: of the refined result only the piece overlapping most of the
initial label's largest component is kept, with any other piece containing a seed (when seeds are
given) or at least ``other_component_fraction`` of its size. Leaked blobs cut off by the
contour are therefore dropped.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage
from skimage.segmentation import inverse_gaussian_gradient, morphological_geodesic_active_contour

from ivccommon.errors import EmptyResultError, InvalidInputError
from ivccommon.imaging.volume import LabelMap, Volume
from ivccommon.progress import ProgressCallback
from ivccommon.schemas import LevelSetParams
from ivccommon.segmentation.masks import bounding_box
from ivccommon.segmentation.seeds import seed_indices

RESTORE_VOXELS = 1
"""Initial voxels within this many voxels of the evolved contour are given back (see the module docstring)."""

STILL_FRACTION = 0.002
"""The contour counts as converged once an iteration pair changes fewer than this share of its voxels."""


def level_set_refinement(
    volume: Volume,
    initial: LabelMap,
    *,
    params: LevelSetParams | None = None,
    seeds_mm: Sequence[Sequence[float]] | None = None,
    progress: ProgressCallback | None = None,
) -> LabelMap:
    """Smooth the boundary of ``initial`` and cut thin leaks with a geodesic active contour.

    Parameters
    ----------
    volume : Volume
        CT in HU, array shape (nk, nj, ni).
    initial : LabelMap
        The segmentation to refine (label > 0), on the volume's grid.
    params : LevelSetParams, optional
        Iterations, smoothing, balloon, edge map and safety limits; defaults as documented there.
    seeds_mm : sequence of (x, y, z), optional
        Seed points in LPS mm; pieces of the result containing one are always kept.
    progress : callable(fraction, message), optional
        Called with a fraction in [0, 1] as the work advances.

    Returns
    -------
    LabelMap
        Label 1 on the refined region, 0 elsewhere, on the volume's grid.

    Raises
    ------
    InvalidInputError
        ``initial`` is not on the volume's grid.
    EmptyResultError
        ``initial`` is empty, or the refinement kept less than ``min_kept_fraction`` of its vessel.
    """
    params = params or LevelSetParams()
    report = progress or (lambda fraction, message: None)
    if not initial.same_geometry(volume):
        raise InvalidInputError("the initial label map must be on the grid of the volume")
    mask = initial.array > 0
    if not mask.any():
        raise EmptyResultError("the initial label map is empty; segment the vessel first")
    labels, count = ndimage.label(mask)
    main_initial = labels == (1 + int(np.argmax(np.bincount(labels.ravel())[1:]))) if count > 1 else mask

    spacing_kji = np.asarray(volume.spacing_mm, dtype=float)[::-1]
    margin = int(np.ceil(params.margin_mm / spacing_kji.min())) + 1
    box = bounding_box(mask, margin=margin)
    values = volume.array[box].astype(np.float32)
    inside = values[mask[box]]
    ring = ndimage.binary_dilation(mask[box], iterations=3) & ~ndimage.binary_dilation(mask[box])
    vessel = float(np.median(inside))
    tissue = float(np.median(values[ring])) if ring.any() else float(np.percentile(values, 10))
    low, high = sorted((tissue, vessel))
    scaled = np.clip((values - low) / max(high - low, 1.0), 0.0, 1.0)
    edges = inverse_gaussian_gradient(scaled, alpha=params.edge_alpha, sigma=tuple(params.edge_sigma_mm / spacing_kji))
    report(0.3, f"edge map on a {'×'.join(str(s.stop - s.start) for s in box)} box")

    refined_box, done = _evolve(edges, mask[box], params)
    refined_box |= mask[box] & ndimage.binary_dilation(refined_box, iterations=RESTORE_VOXELS)
    report(0.8, f"{done} contour iterations")

    refined = np.zeros(mask.shape, dtype=bool)
    refined[box] = refined_box
    kept = _keep_vessel(refined, main_initial, volume, seeds_mm, params)
    kept_count = int(np.count_nonzero(kept & main_initial))
    if kept_count < params.min_kept_fraction * np.count_nonzero(main_initial):
        raise EmptyResultError(
            f"the refinement kept only {kept_count} of the {int(np.count_nonzero(main_initial))} voxels of the "
            "initial vessel; lower the iterations or smoothing, or check the initial segmentation"
        )
    report(1.0, f"{int(np.count_nonzero(kept))} voxels")
    return LabelMap(kept.astype(np.uint8), volume.spacing_mm, volume.origin_mm, volume.direction)


def _keep_vessel(refined: np.ndarray, main_initial: np.ndarray, volume: Volume,
                 seeds_mm: Sequence[Sequence[float]] | None, params: LevelSetParams) -> np.ndarray:
    """The pieces of ``refined`` that are the vessel (see the module docstring)."""
    labels, count = ndimage.label(refined)
    if count == 0:
        return refined
    overlap = np.bincount(labels[main_initial], minlength=count + 1)
    overlap[0] = 0
    if overlap.max() == 0:
        return np.zeros_like(refined)
    main = int(np.argmax(overlap))
    keep = {main}
    keep.update(int(v) for v in np.flatnonzero(overlap >= params.other_component_fraction * overlap[main]))
    if seeds_mm is not None:
        for seed in seed_indices(volume, seeds_mm):
            keep.add(int(labels[tuple(seed)]))
    keep.discard(0)
    return np.isin(labels, sorted(keep))


def _evolve(edges: np.ndarray, initial: np.ndarray, params: LevelSetParams) -> tuple[np.ndarray, int]:
    """Run the contour for at most ``params.iterations`` iterations, stopping once it no longer moves.

    Iterations are run two at a time, so the curvature operator keeps alternating its two
    compositions as in one long run; returns the level set and the iterations done.
    """
    level_set = initial.astype(np.int8)
    done = 0
    while done < params.iterations:
        steps = min(2, params.iterations - done)
        evolved = morphological_geodesic_active_contour(
            edges, steps, init_level_set=level_set, smoothing=params.smoothing, balloon=params.balloon
        ).astype(np.int8)
        done += steps
        changed = int(np.count_nonzero(evolved != level_set))
        level_set = evolved
        if changed <= STILL_FRACTION * np.count_nonzero(level_set):
            break
    return level_set.astype(bool), done
