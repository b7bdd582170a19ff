import numpy as np
import pytest

from ivccommon.errors import EmptyResultError, SeedError
from ivccommon.imaging.volume import Volume
from ivccommon.schemas import RegionGrowingParams
from ivccommon.segmentation.region_growing import region_growing
from tests.synthetic import tube_volume


def test_grows_the_tube_and_nothing_else(tube):
    volume, truth = tube
    label = region_growing(volume, [(0.0, 0.0, 20.0)])
    grown = label.array.astype(bool)
    dice = 2 * np.count_nonzero(grown & truth) / (np.count_nonzero(grown) + np.count_nonzero(truth))
    assert dice > 0.97  # a clean 180/40 HU contrast with 15 HU noise: only the rim voxels differ
    assert label.same_geometry(volume)
    assert label.array.dtype == np.uint8


def test_several_seeds_join_separate_tubes():
    left, _ = tube_volume(radius_mm=4)
    array = left.array.copy()
    array[:, :, :8] = 40  # nothing
    shifted = np.roll(array, 14, axis=2) | 0
    both = np.maximum(array, shifted)
    volume = Volume(both, left.spacing_mm, left.origin_mm)
    one = region_growing(volume, [(0.0, 0.0, 10.0)])
    two = region_growing(volume, [(0.0, 0.0, 10.0), (14 * 0.8, 0.0, 10.0)])
    assert np.count_nonzero(two.array) > 1.8 * np.count_nonzero(one.array)


def test_explicit_window_is_used(tube):
    volume, truth = tube
    params = RegionGrowingParams(lower_hu=170, upper_hu=400, boundary_voxels=0, fill_holes=False)
    narrow = region_growing(volume, [(0.0, 0.0, 20.0)], params=params)
    assert np.count_nonzero(narrow.array) < 0.9 * np.count_nonzero(truth)


def test_seed_outside_the_volume_is_refused(tube):
    volume, _ = tube
    with pytest.raises(SeedError, match="outside the volume"):
        region_growing(volume, [(0.0, 0.0, 500.0)])


def test_seed_in_air_is_refused(tube):
    volume, _ = tube
    air = volume.with_array(np.full_like(volume.array, -1000))
    with pytest.raises(SeedError, match="air"):
        region_growing(air, [(0.0, 0.0, 20.0)])


def test_a_leak_into_everything_is_refused(tube):
    volume, _ = tube
    with pytest.raises(EmptyResultError, match="leaked"):
        region_growing(volume, [(0.0, 0.0, 20.0)], params=RegionGrowingParams(lower_hu=-500, upper_hu=1000))


def test_invalid_parameters_are_named():
    with pytest.raises(ValueError, match="connectivity"):
        RegionGrowingParams(connectivity=8)
    with pytest.raises(ValueError, match="lower_hu"):
        RegionGrowingParams(lower_hu=200, upper_hu=100)


def test_rim_growth_recovers_partial_volume_voxels():
    """A blurred edge: without the half-maximum rim step the window misses the wall voxels."""
    from scipy import ndimage

    volume, truth = tube_volume(noise_hu=0.0)
    blurred = volume.with_array(ndimage.gaussian_filter(volume.array.astype(float), 1.0))
    seeds = [(0.0, 0.0, 20.0)]
    params = RegionGrowingParams(lower_hu=150, upper_hu=400)  # well inside the lumen, like mean - 2.5 sd
    without = region_growing(blurred, seeds, params=params.model_copy(update={"boundary_voxels": 0}))
    with_rim = region_growing(blurred, seeds, params=params)
    ratio = [np.count_nonzero(label.array) / np.count_nonzero(truth) for label in (without, with_rim)]
    assert ratio[0] < 0.9
    assert abs(ratio[1] - 1) < 0.05  # the half-way level between 180 and 40 HU is the true edge


def test_holes_where_the_vessel_leaves_the_scan_are_filled(tube):
    volume, _ = tube
    array = volume.array.copy()
    array[-1, 19:21, 19:21] = 40  # a noise dip in the top slice, open to the volume's face
    label = region_growing(volume.with_array(array), [(0.0, 0.0, 20.0)], params=RegionGrowingParams(boundary_voxels=0))
    assert label.array[-1, 19:21, 19:21].all()
