import numpy as np
import pytest

from ivccommon.errors import EmptyResultError, InvalidInputError, SeedError
from ivccommon.imaging.phantom import ANATOMIES, make_phantom
from ivccommon.imaging.volume import LabelMap
from ivccommon.segmentation.level_set import level_set_refinement
from ivccommon.segmentation.region_growing import region_growing
from ivccommon.segmentation.seeds import seed_indices


def dice(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a > 0, b > 0
    return 2 * np.count_nonzero(a & b) / (np.count_nonzero(a) + np.count_nonzero(b))


@pytest.fixture(scope="module", params=ANATOMIES)
def grown(request):
    phantom = make_phantom(request.param, "patient", noise_hu=20)
    seeds = [phantom.info.seeds["ivc_infrarenal"]]
    return phantom, seeds, region_growing(phantom.ct, seeds)


def test_refinement_keeps_the_vessel_on_every_anatomy(grown):
    phantom, seeds, initial = grown
    refined = level_set_refinement(phantom.ct, initial)
    before, after = dice(initial.array, phantom.truth.array), dice(refined.array, phantom.truth.array)
    assert after >= 0.93
    assert after >= before - 0.01
    assert refined.same_geometry(phantom.ct)
    assert refined.array.dtype == np.uint8
    for seed in seed_indices(phantom.ct, seeds):
        assert refined.array[tuple(seed)] == 1


def test_a_thin_leak_into_a_bright_blob_is_cut():
    """A 2 × 2-voxel bridge from the IVC wall into a contrast-bright ball in the fat beside it."""
    phantom = make_phantom("idealized", "patient", noise_hu=20)
    seed = phantom.info.seeds["ivc_infrarenal"]
    k, j, i = seed_indices(phantom.ct, [seed])[0]
    truth = phantom.truth.array > 0
    wall = i
    while truth[k, j, wall - 1]:
        wall -= 1
    radius, gap = 4, 6  # voxels along i (0.87 mm)
    centre = wall - gap - radius
    kk, jj, ii = np.ogrid[: truth.shape[0], : truth.shape[1], : truth.shape[2]]
    dk, dj, di = np.asarray(phantom.ct.spacing_mm)[::-1]
    ball = ((kk - k) * dk) ** 2 + ((jj - j) * dj) ** 2 + ((ii - centre) * di) ** 2 <= (radius * di) ** 2
    bridge = np.zeros_like(truth)
    bridge[k : k + 2, j : j + 2, centre : wall + 1] = True
    assert not (ball & truth).any()
    array = phantom.ct.array.copy()
    rng = np.random.default_rng(1)
    for part in (ball, bridge):
        array[part] = np.round(180 + rng.normal(0, 20, np.count_nonzero(part))).astype(array.dtype)
    ct = phantom.ct.with_array(array)
    leaked = region_growing(ct, [seed])
    assert np.mean(leaked.array[ball] > 0) > 0.9  # the premise: region growing follows the bridge
    refined = level_set_refinement(ct, leaked)
    assert not refined.array[ball].any()
    assert dice(refined.array, truth) > dice(leaked.array, truth)


def test_seeds_keep_their_pieces(tube):
    volume, truth = tube
    initial = LabelMap(truth.astype(np.uint8), volume.spacing_mm, volume.origin_mm)
    refined = level_set_refinement(volume, initial, seeds_mm=[(0.0, 0.0, 20.0)])
    assert dice(refined.array, truth) > 0.95


def test_seed_outside_the_volume_is_refused(tube):
    volume, truth = tube
    initial = LabelMap(truth.astype(np.uint8), volume.spacing_mm, volume.origin_mm)
    with pytest.raises(SeedError, match="outside the volume"):
        level_set_refinement(volume, initial, seeds_mm=[(0.0, 0.0, 500.0)])


def test_bad_initial_labels_are_refused(tube):
    volume, truth = tube
    with pytest.raises(EmptyResultError, match="empty"):
        level_set_refinement(volume, LabelMap(np.zeros_like(truth, dtype=np.uint8), volume.spacing_mm,
                                              volume.origin_mm))
    with pytest.raises(InvalidInputError, match="grid"):
        level_set_refinement(volume, LabelMap(truth[:-1].astype(np.uint8), volume.spacing_mm, volume.origin_mm))
