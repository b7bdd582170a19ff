"""The leak guard: growth from the IVC must not cross into a touching aorta (issue 3 acceptance)."""

from __future__ import annotations

import numpy as np
import pytest

from ivccommon.errors import SeedError
from ivccommon.imaging.phantom import TISSUE_LABELS, make_phantom
from ivccommon.imaging.volume import Volume
from ivccommon.schemas import LevelSetParams, RegionGrowingParams
from ivccommon.segmentation.gradient_growing import gradient_growing
from ivccommon.segmentation.leak_guard import cut_leaks
from ivccommon.segmentation.level_set import level_set_refinement
from ivccommon.segmentation.region_growing import region_growing
from ivccommon.segmentation.seeds import seed_indices

DICE_MIN = 0.90  # issue 3: the touching-aorta phantom does not leak
AORTA_MAX_FRACTION = 0.01  # aorta voxels labelled, as a fraction of the IVC truth volume


def dice(a: np.ndarray, b: np.ndarray) -> float:
    return 2.0 * np.count_nonzero(a & b) / (np.count_nonzero(a) + np.count_nonzero(b))


def aorta_fraction(segmentation: np.ndarray, phantom) -> float:
    arterial = phantom.tissue.array == TISSUE_LABELS["artery"]
    return np.count_nonzero(segmentation & arterial) / np.count_nonzero(phantom.truth.array)


@pytest.fixture(scope="module")
def touching():
    return make_phantom("touching-aorta", "patient", noise_hu=20.0)


def test_the_phantom_aorta_touches_the_ivc(touching):
    vein = touching.truth.array.astype(bool)
    artery = touching.tissue.array == TISSUE_LABELS["artery"]
    # face neighbours of vein voxels that are arterial: the lumens touch, with no tissue between
    contact = np.zeros_like(vein)
    contact[:, 1:, :] |= vein[:, :-1, :] & artery[:, 1:, :]
    contact[:, :-1, :] |= vein[:, 1:, :] & artery[:, :-1, :]
    contact[:, :, 1:] |= vein[:, :, :-1] & artery[:, :, 1:]
    contact[:, :, :-1] |= vein[:, :, 1:] & artery[:, :, :-1]
    k_contact = np.flatnonzero(contact.any(axis=(1, 2)))
    z = touching.ct.origin_mm[2] + k_contact * touching.ct.spacing_mm[2]
    # in-plane contact over at least 25 mm of the infrarenal IVC, below the renal veins (z ~ 85 mm)
    assert z.max() - z.min() >= 25.0 and z.max() < 75.0, (z.min(), z.max())


def test_without_the_guard_region_growing_leaks(touching):
    seeds = list(touching.info.seeds.values())
    grown = region_growing(touching.ct, seeds, params=RegionGrowingParams(leak_guard_mm=0)).array.astype(bool)
    assert aorta_fraction(grown, touching) > 0.2  # the case is a real test: it leaks unguarded


@pytest.mark.parametrize("seed_names", [None, ["ivc_infrarenal"]], ids=["all-seeds", "one-seed"])
def test_region_growing_does_not_cross_into_the_aorta(touching, seed_names):
    seeds = [touching.info.seeds[n] for n in (seed_names or touching.info.seeds)]
    grown = region_growing(touching.ct, seeds).array.astype(bool)
    assert dice(grown, touching.truth.array.astype(bool)) >= DICE_MIN
    assert aorta_fraction(grown, touching) < AORTA_MAX_FRACTION


@pytest.mark.parametrize("resolution", ["patient", "idealized"])
def test_a_porous_aorta_at_low_noise_is_cut_too(resolution):
    """At 10 HU the window excludes a third of the aorta's voxels: the grown aorta is a sponge."""
    phantom = make_phantom("touching-aorta", resolution, noise_hu=10.0)
    grown = region_growing(phantom.ct, list(phantom.info.seeds.values())).array.astype(bool)
    assert dice(grown, phantom.truth.array.astype(bool)) >= DICE_MIN
    assert aorta_fraction(grown, phantom) < AORTA_MAX_FRACTION


def test_gradient_growing_and_level_set_do_not_cross_into_the_aorta():
    phantom = make_phantom("touching-aorta", "patient", noise_hu=30.0, random_seed=3)
    seeds = list(phantom.info.seeds.values())
    truth = phantom.truth.array.astype(bool)
    grown = gradient_growing(phantom.ct, seeds)
    assert dice(grown.array.astype(bool), truth) >= DICE_MIN
    assert aorta_fraction(grown.array.astype(bool), phantom) < AORTA_MAX_FRACTION
    refined = level_set_refinement(phantom.ct, grown, params=LevelSetParams(), seeds_mm=seeds).array.astype(bool)
    assert dice(refined, truth) >= DICE_MIN
    assert aorta_fraction(refined, phantom) < AORTA_MAX_FRACTION


def _balls(centres_mm, radii_mm, shape=(40, 40, 70), spacing=1.0):
    k, j, i = np.indices(shape, dtype=float) * spacing
    region = np.zeros(shape, bool)
    for (x, y, z), r in zip(centres_mm, radii_mm, strict=True):
        region |= (i - x) ** 2 + (j - y) ** 2 + (k - z) ** 2 <= r * r
    return region


def test_a_ball_touching_through_a_waist_is_cut_and_only_it():
    region = _balls([(20, 20, 20), (20, 20, 37.5)], [9, 9])  # overlap 0.5: a narrow waist
    alone = _balls([(20, 20, 20)], [9])
    seeds = np.array([[20, 20, 20]])
    cut = cut_leaks(region, seeds, (1.0, 1.0, 1.0), 3.0)
    assert cut.parts == 1
    assert np.count_nonzero(region & ~alone) <= 0.01 * np.count_nonzero(alone)
    assert np.count_nonzero(alone & ~region) <= 0.01 * np.count_nonzero(alone)


def test_the_guard_gives_the_same_cut_on_fine_voxels():
    """Voxels finer than the guard grid are merged in blocks; the cut must stay where it is on coarse voxels."""
    spacing_kji = np.array([0.4, 0.25, 0.25])  # (dk, dj, di), mm: blocks of 2 × 3 × 3
    shape = (40 / spacing_kji[0] * np.array([1.75, 0, 0]) + 40 / spacing_kji * np.array([0, 1, 1])).astype(int)
    k, j, i = (np.indices(shape).T * spacing_kji).T
    alone = (i - 20) ** 2 + (j - 20) ** 2 + (k - 20) ** 2 <= 81
    region = alone | ((i - 20) ** 2 + (j - 20) ** 2 + (k - 37.5) ** 2 <= 81)
    seed = np.rint(np.array([20, 20, 20]) / spacing_kji).astype(int)
    cut = cut_leaks(region, seed[None, :], tuple(spacing_kji[::-1]), 3.0)
    assert cut.parts == 1
    assert np.count_nonzero(region ^ alone) <= 0.02 * np.count_nonzero(alone)


def test_a_branch_without_a_waist_is_kept():
    shape = (40, 40, 70)
    k, j, i = np.indices(shape)
    trunk = (i - 20) ** 2 + (j - 20) ** 2 <= 81  # a vertical tube, r = 9 voxels
    branch = ((j - 20) ** 2 + (k - 35) ** 2 <= 16) & (i >= 20)  # a side branch, r = 4, joining it
    region = trunk | branch
    before = region.copy()
    cut = cut_leaks(region, np.array([[10, 20, 20]]), (1.0, 1.0, 1.0), 3.0)
    assert cut.parts == 0 and np.array_equal(region, before)


def test_a_seeded_structure_is_never_cut():
    region = _balls([(20, 20, 20), (20, 20, 37.5)], [9, 9])
    before = region.copy()
    cut = cut_leaks(region, np.array([[20, 20, 20], [37, 20, 20]]), (1.0, 1.0, 1.0), 3.0)
    assert cut.parts == 0 and np.array_equal(region, before)


def test_seed_in_bone_is_refused():
    array = np.full((20, 20, 20), 40, np.int16)
    array[:, :, :10] = 700
    volume = Volume(array, (1.0, 1.0, 1.0), np.zeros(3))
    with pytest.raises(SeedError, match="lies in bone"):
        region_growing(volume, [[3.0, 10.0, 10.0]])
    assert seed_indices(volume, [[3.0, 10.0, 10.0]]).shape == (1, 3)
