import numpy as np
import pytest

from ivccommon.errors import EmptyResultError, SeedError
from ivccommon.imaging.phantom import ANATOMIES, make_phantom
from ivccommon.schemas import GradientGrowingParams
from ivccommon.segmentation.gradient_growing import gradient_growing, gradient_magnitude_mm


def dice(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a > 0, b > 0
    return 2 * np.count_nonzero(a & b) / (np.count_nonzero(a) + np.count_nonzero(b))


@pytest.fixture(scope="module", params=ANATOMIES)
def noisy_phantom(request):
    return make_phantom(request.param, "patient", noise_hu=30)


def test_reaches_the_truth_on_every_noisy_anatomy(noisy_phantom):
    seeds = [noisy_phantom.info.seeds["ivc_infrarenal"]]
    label = gradient_growing(noisy_phantom.ct, seeds)
    assert label.same_geometry(noisy_phantom.ct)
    assert label.array.dtype == np.uint8
    assert dice(label.array, noisy_phantom.truth.array) >= 0.90


@pytest.mark.parametrize("noise_hu", [10, 20])
def test_idealized_at_lower_noise(noise_hu):
    phantom = make_phantom("idealized", "patient", noise_hu=noise_hu)
    label = gradient_growing(phantom.ct, [phantom.info.seeds["ivc_infrarenal"]])
    assert dice(label.array, phantom.truth.array) >= 0.90


def test_the_rim_reaches_the_wall_at_fine_voxels():
    """The rim growth is set in mm: at 0.44 mm voxels it takes twice the steps and still reaches the wall."""
    phantom = make_phantom("idealized", "idealized", noise_hu=10)
    label = gradient_growing(phantom.ct, list(phantom.info.seeds.values()))
    truth_voxels = np.count_nonzero(phantom.truth.array)
    assert dice(label.array, phantom.truth.array) >= 0.97
    assert abs(np.count_nonzero(label.array) / truth_voxels - 1) < 0.03  # volume within 3% (it was -19%)


def test_gradient_is_in_hu_per_mm_on_anisotropic_voxels():
    """A ramp of 10 HU/mm along k (1.5 mm slices) and along i (0.8 mm) reads 10 HU/mm both ways."""
    k, _, i = np.meshgrid(np.arange(20), np.arange(20), np.arange(20), indexing="ij")
    spacing = (0.8, 0.8, 1.5)
    along_k = gradient_magnitude_mm(10.0 * k * spacing[2], spacing, 1.0)
    along_i = gradient_magnitude_mm(10.0 * i * spacing[0], spacing, 1.0)
    assert along_k[10, 10, 10] == pytest.approx(10.0, rel=0.01)
    assert along_i[10, 10, 10] == pytest.approx(10.0, rel=0.01)


def test_grows_the_tube(tube):
    volume, truth = tube
    label = gradient_growing(volume, [(0.0, 0.0, 20.0)])
    assert dice(label.array, truth) > 0.95


def test_seed_outside_the_volume_is_refused(tube):
    volume, _ = tube
    with pytest.raises(SeedError, match="outside the volume"):
        gradient_growing(volume, [(0.0, 0.0, 500.0)])


def test_seed_in_air_is_refused(tube):
    volume, _ = tube
    air = volume.with_array(np.full_like(volume.array, -1000))
    with pytest.raises(SeedError, match="air"):
        gradient_growing(air, [(0.0, 0.0, 20.0)])


def test_seed_on_an_edge_is_refused(tube):
    volume, _ = tube
    with pytest.raises(SeedError, match="edge"):
        gradient_growing(volume, [(6.0, 0.0, 20.0)], params=GradientGrowingParams(lower_hu=-200, upper_hu=1000))


def test_a_leak_into_everything_is_refused(tube):
    volume, _ = tube
    params = GradientGrowingParams(lower_hu=-500, upper_hu=1000, gradient_threshold=1e4)
    with pytest.raises(EmptyResultError, match="leaked"):
        gradient_growing(volume, [(0.0, 0.0, 20.0)], params=params)


def test_invalid_parameters_are_named():
    with pytest.raises(ValueError, match="connectivity"):
        GradientGrowingParams(connectivity=8)
    with pytest.raises(ValueError, match="min_edge_fraction"):
        GradientGrowingParams(min_edge_fraction=0.6, max_edge_fraction=0.4)
