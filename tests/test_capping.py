"""Clipping and capping on a tilted tube whose answer is known: a right circular cylinder."""

import numpy as np
import pytest

from ivccommon.errors import EmptyResultError, InvalidInputError
from ivccommon.imaging.volume import LabelMap
from ivccommon.schemas import BranchEnd, CappingParams
from ivccommon.surface.capping import cap_angles_deg, clip_and_cap
from ivccommon.surface.extraction import marching_cubes_surface
from ivccommon.surface.quality import surface_quality
from ivccommon.surface.smoothing import smooth_surface

RADIUS_MM = 7.0
TILT = np.radians(25)
AXIS = np.array([np.sin(TILT), 0.0, np.cos(TILT)])
START = np.array([35.0, 35.0, 0.0])


@pytest.fixture(scope="module")
def tube():
    """A tube of radius 7 mm tilted 25° from z, leaving the scan through its bottom and top faces."""
    spacing = (0.87, 0.87, 1.5)
    shape = (60, 80, 130)
    k, j, i = np.meshgrid(*[np.arange(n) for n in shape], indexing="ij")
    offsets = np.stack([i * spacing[0], j * spacing[1], k * spacing[2]], axis=-1) - START
    along = offsets @ AXIS
    radial = np.linalg.norm(offsets - along[..., None] * AXIS, axis=-1)
    surface = smooth_surface(marching_cubes_surface(LabelMap((radial <= RADIUS_MM).astype(np.uint8), spacing)))
    top = START + AXIS * ((shape[0] - 1) * spacing[2] / AXIS[2])
    ends = [
        BranchEnd(branch="trunk", patch="outlet", point_mm=tuple(top), direction=tuple(AXIS), radius_mm=RADIUS_MM),
        BranchEnd(branch="iliac", patch="inlet", point_mm=tuple(START), direction=tuple(-AXIS), radius_mm=RADIUS_MM),
    ]
    return surface, ends


@pytest.mark.parametrize("diameters", [0.0, 2.0])
def test_caps_are_flat_perpendicular_named_and_the_volume_is_a_cylinders(tube, diameters):
    surface, ends = tube
    capped, caps = clip_and_cap(surface, ends, params=CappingParams(flow_extension_diameters=diameters))
    quality = surface_quality(capped)
    assert quality.watertight and quality.manifold and quality.connected_components == 1
    assert quality.self_intersecting_triangles == 0
    assert capped.patch_names == ("wall", "outlet", "inlet")
    assert all(quality.patch_triangles[name] > 20 for name in ("outlet", "inlet"))
    tangents = {end.patch: np.asarray(end.direction) for end in ends}  # a straight tube: the axis everywhere
    assert max(cap_angles_deg(capped, tangents).values()) < 0.1
    length = float((caps[0].centre_mm - caps[1].centre_mm) @ AXIS)  # along the axis, mm
    expected_length = (0.0 if diameters == 0 else 2 * diameters * 2 * RADIUS_MM) + np.linalg.norm(
        np.asarray(ends[0].point_mm) - START) - 2 * 1.5 * RADIUS_MM
    assert abs(length - expected_length) < 0.01  # inset 1.5 radii at both ends, plus the extensions, mm
    assert abs(quality.enclosed_volume_mm3 / (np.pi * RADIUS_MM**2 * length) - 1) < 0.01  # πr²L within 1%
    for cap in caps:  # every cap vertex on its plane
        corners = capped.vertices_mm[capped.faces[capped.face_patch == capped.patch_names.index(cap.patch)]]
        assert np.abs((corners - cap.centre_mm) @ cap.normal).max() < 1e-6


def test_outward_normals_on_the_caps(tube):
    surface, ends = tube
    capped, _ = clip_and_cap(surface, ends)
    corners = capped.vertices_mm[capped.faces]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    for end in ends:
        mine = capped.face_patch == capped.patch_names.index(end.patch)
        assert np.all(normals[mine] @ np.asarray(end.direction) > 0)


def test_clip_none_leaves_the_surface_alone(tube):
    surface, ends = tube
    same, caps = clip_and_cap(surface, ends, params=CappingParams(clip="none"))
    assert same is surface and caps == []


def test_bad_ends_are_refused(tube):
    surface, ends = tube
    with pytest.raises(InvalidInputError, match="own patch name"):
        clip_and_cap(surface, [ends[0], ends[0]])
    far = ends[0].model_copy(update={"point_mm": (500.0, 500.0, 500.0)})
    with pytest.raises(EmptyResultError, match="outlet"):
        clip_and_cap(surface, [far])
