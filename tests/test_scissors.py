"""Intelligent scissors (livewire) on the phantoms: a simulated user marks the infrarenal IVC."""

import json

import numpy as np
import pytest

from ivccommon.errors import EmptyResultError, InvalidInputError, SeedError
from ivccommon.imaging.phantom import ANATOMIES, make_phantom
from ivccommon.imaging.phantom_user import simulated_scissors_user
from ivccommon.segmentation.scissors import intelligent_scissors, read_control_points

N_SLICES = 10
N_POINTS = 4


@pytest.fixture(scope="module", params=ANATOMIES)
def phantom(request):
    return make_phantom(request.param, "patient")


@pytest.fixture(scope="module")
def small_phantom():
    return make_phantom("idealized", "patient")


def test_scissors_segments_the_infrarenal_ivc(phantom):
    masks, points = simulated_scissors_user(phantom, n_slices=N_SLICES, n_points=N_POINTS)
    label = intelligent_scissors(phantom.ct, points)
    assert label.same_geometry(phantom.ct) and label.array.dtype == np.uint8
    result = label.array.astype(bool)
    first, last = min(points), max(points)
    truth = np.zeros_like(result)
    for k in range(first, last + 1):
        truth[k] = masks[k]
    assert not result[:first].any() and not result[last + 1 :].any()
    dice = 2 * np.count_nonzero(result & truth) / (np.count_nonzero(result) + np.count_nonzero(truth))
    print(f"{phantom.info.anatomy}: Dice {dice:.4f} over slices {first}..{last} ({len(points)} marked)")
    assert dice >= 0.90


def _two_slices(phantom):
    _, points = simulated_scissors_user(phantom)
    keys = sorted(points)
    return {keys[0]: points[keys[0]], keys[-1]: points[keys[-1]]}


def test_point_off_the_image_is_refused(small_phantom):
    points = _two_slices(small_phantom)
    k = min(points)
    points[k] = points[k][:-1] + [(500.0, 0.0)]
    with pytest.raises(SeedError, match="off the image"):
        intelligent_scissors(small_phantom.ct, points)


def test_two_points_on_a_slice_are_refused(small_phantom):
    points = _two_slices(small_phantom)
    k = max(points)
    points[k] = points[k][:2]
    with pytest.raises(InvalidInputError, match="at least 3 control points"):
        intelligent_scissors(small_phantom.ct, points)


def test_one_marked_slice_is_refused(small_phantom):
    points = _two_slices(small_phantom)
    k = min(points)
    with pytest.raises(InvalidInputError, match="at least 2 slices"):
        intelligent_scissors(small_phantom.ct, {k: points[k]})


def test_slice_index_out_of_range_is_refused(small_phantom):
    points = _two_slices(small_phantom)
    points[small_phantom.ct.array.shape[0]] = points[min(points)]
    with pytest.raises(SeedError, match="out of range"):
        intelligent_scissors(small_phantom.ct, points)


def test_control_points_file_round_trip(tmp_path, small_phantom):
    points = _two_slices(small_phantom)
    path = tmp_path / "points.json"
    path.write_text(json.dumps({str(k): [list(p) for p in v] for k, v in points.items()}))
    assert read_control_points(path) == points
    assert np.count_nonzero(intelligent_scissors(small_phantom.ct, read_control_points(path)).array) > 0


@pytest.mark.parametrize(
    "text, message",
    [
        ("{not json", "not valid JSON"),
        ("[[1, 2], [3, 4], [5, 6]]", "JSON object"),
        ('{"ten": [[1, 2], [3, 4], [5, 6]]}', "not an integer slice index"),
        ('{"10": [[1, 2], [3], [5, 6]]}', "point 1 of slice 10"),
        ('{"10": {"x": 1}}', "list of"),
    ],
)
def test_bad_control_points_file_is_refused(tmp_path, text, message):
    path = tmp_path / "points.json"
    path.write_text(text)
    with pytest.raises(InvalidInputError, match=message):
        read_control_points(path)


def test_missing_control_points_file_is_refused(tmp_path):
    with pytest.raises(InvalidInputError, match="cannot read"):
        read_control_points(tmp_path / "absent.json")


def test_degenerate_contour_is_refused(small_phantom):
    points = _two_slices(small_phantom)
    k = min(points)
    points[k] = [points[k][0]] * 3  # three clicks on one spot enclose nothing
    with pytest.raises(EmptyResultError, match="encloses only"):
        intelligent_scissors(small_phantom.ct, points)


def test_progress_is_reported(small_phantom):
    calls = []
    intelligent_scissors(small_phantom.ct, _two_slices(small_phantom), progress=lambda f, m: calls.append(f))
    assert calls[-1] == 1.0 and calls == sorted(calls)
