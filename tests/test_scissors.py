"""Intelligent scissors (livewire) on the phantoms: a simulated user marks the infrarenal IVC."""

import json

import numpy as np
import pytest
from scipy import ndimage
from skimage.measure import find_contours

from ivccommon.errors import EmptyResultError, InvalidInputError, SeedError
from ivccommon.imaging.phantom import ANATOMIES, make_phantom
from ivccommon.segmentation.scissors import intelligent_scissors, read_control_points

N_SLICES = 10
N_POINTS = 4


@pytest.fixture(scope="module", params=ANATOMIES)
def phantom(request):
    return make_phantom(request.param, "patient")


@pytest.fixture(scope="module")
def small_phantom():
    return make_phantom("idealized", "patient")


def _slice_of(volume, z_mm):
    return int(round(float(volume.world_to_index(np.array([0.0, 0.0, z_mm]))[2])))


def _ivc_cross_sections(phantom, k_lo, k_hi):
    """Truth mask of the infrarenal IVC on each slice k_lo..k_hi (the 2D component holding the
    ``ivc_infrarenal`` seed on its slice, followed slice by slice by largest overlap)."""
    truth = phantom.truth.array.astype(bool)
    seed = np.asarray(phantom.info.seeds["ivc_infrarenal"], float)
    si, sj, sk = np.rint(phantom.truth.world_to_index(seed)).astype(int)
    assert k_lo <= sk <= k_hi

    def component(k, previous):
        labels, _ = ndimage.label(truth[k], structure=np.ones((3, 3)))
        if previous is None:
            value = labels[sj, si]
        else:
            overlap = labels[previous & (labels > 0)]
            value = int(np.bincount(overlap).argmax()) if overlap.size else 0
        assert value > 0, f"no IVC cross-section on slice {k}"
        return labels == value

    masks = {sk: component(sk, None)}
    for k in range(sk + 1, k_hi + 1):
        masks[k] = component(k, masks[k - 1])
    for k in range(sk - 1, k_lo - 1, -1):
        masks[k] = component(k, masks[k + 1])
    return masks


def _boundary_points(volume, k, mask, n=N_POINTS):
    """``n`` points evenly spaced along the truth boundary of ``mask`` on slice k, (x, y) mm."""
    contour = max(find_contours(mask.astype(float), 0.5), key=len)  # (j, i), continuous
    arc = np.r_[0.0, np.cumsum(np.hypot(*np.diff(contour, axis=0).T))]
    points = []
    for t in np.arange(n) * arc[-1] / n:
        j, i = contour[min(int(np.searchsorted(arc, t)), len(contour) - 1)]
        x, y, _ = volume.index_to_world(np.array([i, j, k], float))
        points.append((float(x), float(y)))
    return points


def _simulated_user(phantom):
    levels = phantom.info.levels
    k_lo = _slice_of(phantom.ct, levels["iliac_confluence"] + 4.0)  # above the crotch
    k_hi = _slice_of(phantom.ct, min(levels["lowest_renal_vein"], levels["lowest_renal_vein_inferior_edge"]) - 2.0)
    masks = _ivc_cross_sections(phantom, k_lo, k_hi)
    marked = sorted(set(np.linspace(k_lo, k_hi, N_SLICES).round().astype(int).tolist()))
    return masks, {k: _boundary_points(phantom.ct, k, masks[k]) for k in marked}


def test_scissors_segments_the_infrarenal_ivc(phantom):
    masks, points = _simulated_user(phantom)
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
    _, points = _simulated_user(phantom)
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
