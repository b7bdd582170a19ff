"""Where a filter goes: the apex point and device axis in the patient's IVC (LPS mm).

By default the apex sits on the infrarenal centerline ``below_renal_mm`` below the inferior edge of
the lowest renal vein (clinical practice: apex just below the renals), and the device axis (apex →
legs, the device's +z) is the line fitted to the centerline from the apex down over the device's
length: the vein's axis where the filter will lie, which is also what its tilt is measured against.
A tangent of the centerline at the apex alone would follow the bend where a renal vein joins and,
in the retroaortic phantom, tip a 47 mm device into the wall at its far end. An explicit apex and
axis override the default (the tilt is then measured against the line fitted below the centerline
point nearest the apex). A deliberate tilt turns the axis about a line perpendicular to it (towards
the patient's anterior, -y, unless the axis is itself anterior).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ivccommon.devices.model import FilterDesign, design_facts
from ivccommon.errors import InvalidInputError
from ivccommon.schemas import PlacementParams, VesselMeasurements
from ivccommon.surface.centerline import Centerline, infrarenal_path

MIN_FIT_LENGTH_MM = 10.0
"""The centerline's direction is fitted over at least this length (mm)."""
FIT_STEP_MM = 1.0
"""Spacing of the centerline samples the line is fitted to (mm)."""


@dataclass(frozen=True)
class PlacementSite:
    """Apex (mm), unit device axis (apex → legs), the centerline's direction over the device's length, the room
    below."""

    apex_mm: np.ndarray
    axis: np.ndarray
    centerline_tangent: np.ndarray
    landing_length_mm: float | None = None  # centerline length from the apex down to the iliac confluence
    warnings: list[str] = field(default_factory=list)


def placement_site(centerline: Centerline | None, params: PlacementParams, design: FilterDesign) -> PlacementSite:
    """The apex and axis of ``design`` for ``params`` on the patient's infrarenal centerline (None: only an explicit
    site)."""
    device_length_mm = design_facts(design).length_mm
    if centerline is None:
        path, warnings = None, ["no centerline: the tilt is measured against the given axis"]
    else:
        _, path, _, warnings = infrarenal_path(centerline)
    if params.apex_mm is not None:
        apex = np.asarray(params.apex_mm, dtype=float)
        axis = _unit(np.asarray(params.axis, dtype=float))
        if path is None:
            tangent = axis
        else:
            s = _arc(path)
            nearest = int(np.argmin(np.linalg.norm(path - apex, axis=1)))
            tangent = _fitted_direction(path, s, s[nearest], device_length_mm)
        if float(np.dot(tangent, axis)) < 0:
            tangent = -tangent
        landing = None
    else:
        if path is None:
            raise InvalidInputError("no infrarenal IVC on the centerline to place the filter on; give an apex and axis")
        s = _arc(path)
        s_apex = s[-1] - params.below_renal_mm
        if s_apex <= 0:
            raise InvalidInputError(
                f"the apex {params.below_renal_mm:g} mm below the renal veins would lie below the iliac confluence: "
                f"the infrarenal IVC is only {s[-1]:.0f} mm long")
        apex = _point_at(path, s, s_apex)
        tangent = _fitted_direction(path, s, s_apex, device_length_mm)
        axis = tangent
        landing = float(s_apex)
    if params.tilt_deg:
        axis = _tilted(axis, params.tilt_deg)
    return PlacementSite(apex, axis, tangent, landing, list(warnings))


def fit_warnings(site: PlacementSite, measurements: VesselMeasurements | None, *, device_length_mm: float,
                 indicated_mm: tuple[float, float]) -> list[str]:
    """Warnings on the fit of a device (its length, mm, and indicated caval diameter range, mm) to the vessel."""
    out = []
    if site.landing_length_mm is not None and device_length_mm > site.landing_length_mm:
        out.append(f"the device ({device_length_mm:.0f} mm) is longer than the infrarenal IVC below its apex "
                   f"({site.landing_length_mm:.0f} mm): its legs reach the iliac confluence")
    if measurements is not None:
        major, minor = measurements.infrarenal.major_axis_mm, measurements.infrarenal.minor_axis_mm
        low, high = indicated_mm
        if major > high:
            out.append(f"the IVC's major axis ({major:.1f} mm) exceeds the device's indicated maximum ({high:g} mm): "
                       "risk of migration")
        if minor < low:
            out.append(f"the IVC's minor axis ({minor:.1f} mm) is below the device's indicated minimum ({low:g} mm)")
    return out


def _tilted(axis: np.ndarray, degrees: float) -> np.ndarray:
    anterior = np.array([0.0, -1.0, 0.0])
    hinge = np.cross(axis, anterior)
    if np.linalg.norm(hinge) < 1e-6:
        hinge = np.cross(axis, [1.0, 0.0, 0.0])
    hinge = _unit(hinge)
    angle = np.radians(degrees)
    # Rodrigues' rotation of ``axis`` about ``hinge`` (perpendicular to it)
    return _unit(axis * np.cos(angle) + np.cross(hinge, axis) * np.sin(angle))


def _fitted_direction(path: np.ndarray, s: np.ndarray, s_apex: float, length_mm: float) -> np.ndarray:
    """Unit direction, downwards (towards the confluence, ``path`` running upwards from it, ``s`` its arc lengths),
    of the least-squares line through the centerline from arc length ``s_apex`` down over ``length_mm``. A device
    shorter than MIN_FIT_LENGTH_MM gets that length, centred on it; the fit stays within the path."""
    reach = max(length_mm, MIN_FIT_LENGTH_MM)
    top = min(s[-1], s_apex + max(0.0, MIN_FIT_LENGTH_MM - length_mm) / 2)
    bottom = max(0.0, top - reach)
    steps = max(3, round((top - bottom) / FIT_STEP_MM) + 1)
    samples = np.array([_point_at(path, s, q) for q in np.linspace(bottom, top, steps)])
    direction = np.linalg.svd(samples - samples.mean(axis=0), full_matrices=False)[2][0]
    return _unit(direction if np.dot(direction, samples[0] - samples[-1]) > 0 else -direction)


def _arc(points: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def _point_at(points: np.ndarray, s: np.ndarray, s_query: float) -> np.ndarray:
    s_query = float(np.clip(s_query, 0.0, s[-1]))
    return np.array([np.interp(s_query, s, points[:, a]) for a in range(3)])


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise InvalidInputError("a direction of zero length")
    return np.asarray(v, dtype=float) / n
