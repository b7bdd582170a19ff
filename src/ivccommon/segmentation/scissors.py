"""Intelligent scissors (livewire): a user-guided contour on a few slices, interpolated in 3D.

The method of the reference paper (§4.2.3, after Mortensen & Barrett): on each marked slice the
pixels are graph nodes, the cost of travelling through a pixel falls as the gradient magnitude of
the intensity rises, and Dijkstra's shortest path joins each control point to the next, closing
back to the first. The closed path is filled into the slice's mask. It is the fallback when the
automatic methods fail on noisy images.

Per marked slice k:

1. ``G`` = in-plane gradient magnitude (HU/mm) after a Gaussian of ``gradient_sigma_mm``
   (anisotropic in-plane spacing ``(dj, di)`` respected);
2. cost = ``(1 - w) / (1 + G / G_s) + w · f_Z`` with ``G_s = cost_scale ×`` the slice's
   99.5th-percentile ``G`` and ``f_Z`` = 0 on zero crossings of the Laplacian of Gaussian, 1
   elsewhere (``w = laplacian_weight``, 0 by default);
3. every control point snaps to the cheapest pixel within ``snap_radius_mm``;
4. geometric Dijkstra (:class:`skimage.graph.MCP_Geometric`, 8-connected, ``sampling=(dj, di)``)
   from each point to the next; the closed polyline is filled with :func:`skimage.draw.polygon`
   and the path pixels are added.

Between two consecutive marked slices the label is interpolated shape-based: each marked mask
becomes a signed distance map (mm, positive inside, from :func:`scipy.ndimage.distance_transform_edt`
on the mask and its complement with ``sampling=(dj, di)``), the maps are interpolated linearly
in k and thresholded at 0. Slices outside the marked range stay empty.

Control points are given in LPS mm, ``(x, y)`` in the plane of slice k: for an axial volume
x runs to patient Left and y to Posterior.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from scipy import ndimage
from skimage.draw import polygon
from skimage.graph import MCP_Geometric

from ivccommon.errors import EmptyResultError, InvalidInputError, SeedError
from ivccommon.imaging.volume import LabelMap, Volume, VolumeGeometry
from ivccommon.progress import ProgressCallback
from ivccommon.schemas import ScissorsParams

__all__ = ["check_control_points", "intelligent_scissors", "read_control_points", "slice_cost", "trace_slice"]


def read_control_points(path: str | Path) -> dict[int, list[tuple[float, float]]]:
    """Read control points from a JSON file ``{"<slice index>": [[x, y], ...], ...}`` (mm).

    Raises
    ------
    InvalidInputError
        The file is missing, not JSON, or not a mapping of integer slice indices to lists of
        ``[x, y]`` pairs of finite numbers.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InvalidInputError(f"cannot read control points file {path}: {exc.strerror or exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInputError(
            f"control points file {path} is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); "
            'expected {"<slice index>": [[x, y], ...], ...}'
        ) from exc
    if not isinstance(data, dict) or not data:
        raise InvalidInputError(
            f'control points file {path} must hold a non-empty JSON object {{"<slice index>": [[x, y], ...]}}'
        )
    points: dict[int, list[tuple[float, float]]] = {}
    for key, value in data.items():
        try:
            k = int(str(key).strip())
        except ValueError:
            raise InvalidInputError(f"control points file {path}: key {key!r} is not an integer slice index") from None
        if k in points:
            raise InvalidInputError(f"control points file {path}: slice {k} is given twice")
        if not isinstance(value, list):
            raise InvalidInputError(f"control points file {path}: slice {k} must map to a list of [x, y] pairs")
        pts = []
        for n, p in enumerate(value):
            if (
                not isinstance(p, (list, tuple))
                or len(p) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in p)
                or not all(np.isfinite(v) for v in p)
            ):
                raise InvalidInputError(
                    f"control points file {path}: point {n} of slice {k} must be [x, y] in mm (two finite "
                    f"numbers), got {p!r}"
                )
            pts.append((float(p[0]), float(p[1])))
        points[k] = pts
    return points


def _gradient_magnitude(image: np.ndarray, spacing_ji: tuple[float, float], sigma_mm: float) -> np.ndarray:
    sigma = (sigma_mm / spacing_ji[0], sigma_mm / spacing_ji[1])
    gj = ndimage.gaussian_filter(image, sigma, order=(1, 0), mode="nearest") / spacing_ji[0]
    gi = ndimage.gaussian_filter(image, sigma, order=(0, 1), mode="nearest") / spacing_ji[1]
    return np.hypot(gj, gi)


def slice_cost(image: np.ndarray, spacing_ji: tuple[float, float], params: ScissorsParams) -> np.ndarray:
    """Per-pixel livewire cost (per mm of travel) of one 2D slice, shape (nj, ni), in (0, 1]."""
    image = np.asarray(image, dtype=np.float64)
    grad = _gradient_magnitude(image, spacing_ji, params.gradient_sigma_mm)
    reference = float(np.percentile(grad, 99.5))
    if not np.isfinite(reference) or reference <= 0:
        return np.ones_like(grad)  # a flat slice: no edge to follow
    cost = 1.0 / (1.0 + grad / (params.cost_scale * reference))
    if params.laplacian_weight > 0:
        sigma = (params.gradient_sigma_mm / spacing_ji[0], params.gradient_sigma_mm / spacing_ji[1])
        log = ndimage.gaussian_laplace(image, sigma, mode="nearest")
        sign = log > 0
        crossing = np.zeros_like(sign)
        crossing[:-1, :] |= sign[:-1, :] != sign[1:, :]
        crossing[:, :-1] |= sign[:, :-1] != sign[:, 1:]
        # only crossings on an edge, not those of the noise in flat regions
        crossing &= grad > params.cost_scale * reference
        w = params.laplacian_weight
        cost = (1.0 - w) * cost + w * np.where(crossing, 0.0, 1.0)
    return np.maximum(cost, 1e-6)


def _snap(cost: np.ndarray, ji: tuple[int, int], spacing_ji: tuple[float, float], radius_mm: float) -> tuple[int, int]:
    if radius_mm <= 0:
        return ji
    rj, ri = (int(np.floor(radius_mm / s)) for s in spacing_ji)
    j0, j1 = max(ji[0] - rj, 0), min(ji[0] + rj + 1, cost.shape[0])
    i0, i1 = max(ji[1] - ri, 0), min(ji[1] + ri + 1, cost.shape[1])
    jj, ii = np.mgrid[j0:j1, i0:i1]
    inside = np.hypot((jj - ji[0]) * spacing_ji[0], (ii - ji[1]) * spacing_ji[1]) <= radius_mm
    window = np.where(inside, cost[j0:j1, i0:i1], np.inf)
    n = int(np.argmin(window))
    return int(jj.flat[n]), int(ii.flat[n])


def trace_slice(
    cost: np.ndarray, points_ji: Sequence[tuple[int, int]], spacing_ji: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Closed livewire path through ``points_ji`` (pixel (j, i) indices) on a cost image.

    Returns the filled 2D mask (bool, shape of ``cost``) and the path pixels, shape (n, 2) (j, i).
    """
    mcp = MCP_Geometric(cost, fully_connected=True, sampling=spacing_ji)
    path: list[tuple[int, int]] = []
    for n, start in enumerate(points_ji):
        end = points_ji[(n + 1) % len(points_ji)]
        if start == end:
            continue
        mcp.find_costs([start], [end])
        segment = mcp.traceback(end)
        path.extend(tuple(p) for p in segment[:-1])  # the end is the next segment's start
    if not path:
        path = [tuple(points_ji[0])]
    coords = np.asarray(path, dtype=int).reshape(-1, 2)
    mask = np.zeros(cost.shape, dtype=bool)
    rr, cc = polygon(coords[:, 0], coords[:, 1], shape=cost.shape)
    mask[rr, cc] = True
    mask[coords[:, 0], coords[:, 1]] = True
    return mask, coords


def _plane_solver(volume: Volume | VolumeGeometry, k: int) -> Callable[[tuple[float, float]], np.ndarray]:
    """Map an in-plane (x, y) mm point on slice k to continuous (i, j) indices."""
    basis = volume.direction * np.asarray(volume.spacing_mm)[None, :]
    a = basis[:2, :2]  # d(x, y) / d(i, j)
    if abs(np.linalg.det(a)) < 1e-6 * np.prod(volume.spacing_mm[:2]) or np.linalg.cond(a) > 1e3:
        raise InvalidInputError(
            "intelligent scissors needs axial slices: the slice plane (i, j) of this volume does not project "
            "onto the LPS x-y plane; resample the volume to axial first"
        )
    offset = volume.index_to_world(np.array([0.0, 0.0, float(k)]))[:2]

    def solve(xy: tuple[float, float]) -> np.ndarray:
        return np.linalg.solve(a, np.asarray(xy, dtype=float) - offset)

    return solve


def _signed_distance(mask: np.ndarray, spacing_ji: tuple[float, float]) -> np.ndarray:
    inside = ndimage.distance_transform_edt(mask, sampling=spacing_ji)
    outside = ndimage.distance_transform_edt(~mask, sampling=spacing_ji)
    return inside - outside  # > 0 inside, < 0 outside; never 0 on either side


def check_control_points(
    volume: Volume | VolumeGeometry, control_points: Mapping[int, Sequence[tuple[float, float]]]
) -> dict[int, np.ndarray]:
    """Validate control points against a grid; their (j, i) voxel indices by slice, sorted by slice.

    Needs only the grid, so the API refuses bad points before a job is queued.

    Raises
    ------
    InvalidInputError
        Fewer than 2 slices, fewer than 3 points on a slice, or points that are not (x, y) numbers.
    SeedError
        A slice index outside the volume, or a point off the image.
    """
    if not isinstance(control_points, Mapping):
        raise InvalidInputError("control_points must map slice index k to a list of (x, y) points in mm")
    ni, nj, nk = volume.shape_ijk
    if len(control_points) < 2:
        raise InvalidInputError(
            f"intelligent scissors needs contours on at least 2 slices to interpolate between; got "
            f"{len(control_points)} marked slice(s)"
        )
    out: dict[int, np.ndarray] = {}
    for key in control_points:
        if isinstance(key, bool) or not isinstance(key, (int, np.integer)):
            raise InvalidInputError(f"slice index {key!r} is not an integer")
        k = int(key)
        if not 0 <= k < nk:
            raise SeedError(f"slice index {k} is out of range: the volume has slices 0..{nk - 1}")
        pts = control_points[key]
        try:
            xy = np.asarray(pts, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInputError(f"slice {k}: control points must be (x, y) pairs in mm") from None
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise InvalidInputError(f"slice {k}: control points must be (x, y) pairs in mm, got shape {xy.shape}")
        if len(xy) < 3:
            raise InvalidInputError(
                f"slice {k}: a closed contour needs at least 3 control points on the vessel boundary, got {len(xy)}"
            )
        if not np.all(np.isfinite(xy)):
            raise InvalidInputError(f"slice {k}: control points must be finite numbers")
        solve = _plane_solver(volume, k)
        ij = np.array([solve(tuple(p)) for p in xy])
        for p, (i, j) in zip(xy, ij, strict=True):
            if not (-0.5 <= i <= ni - 0.5 and -0.5 <= j <= nj - 0.5):
                lo, hi = volume.index_to_world(np.array([[0, 0, k], [ni - 1, nj - 1, k]], float))[:, :2]
                lo, hi = np.minimum(lo, hi), np.maximum(lo, hi)
                raise SeedError(
                    f"slice {k}: control point ({p[0]:.1f}, {p[1]:.1f}) mm is off the image; the slice spans "
                    f"x {lo[0]:.1f}..{hi[0]:.1f} mm, y {lo[1]:.1f}..{hi[1]:.1f} mm"
                )
        ji = np.clip(np.rint(ij[:, ::-1]).astype(int), 0, [nj - 1, ni - 1])
        out[k] = ji
    return dict(sorted(out.items()))


def intelligent_scissors(
    volume: Volume,
    control_points: Mapping[int, Sequence[tuple[float, float]]],
    *,
    params: ScissorsParams | None = None,
    progress: ProgressCallback | None = None,
) -> LabelMap:
    """Segment a vessel from livewire contours on a few slices, interpolated between them.

    Parameters
    ----------
    volume : Volume
        The CT, shape (nk, nj, ni), with axial slices (its i, j plane projects onto LPS x-y).
    control_points : dict of int → list of (x, y)
        Slice index k → points in LPS mm in that slice's plane, placed on the vessel boundary in
        order around it (at least 3 per slice, at least 2 slices).
    params : ScissorsParams, optional
        Cost and snapping parameters.
    progress : callable(fraction, message), optional
        Called as the slices are traced and interpolated.

    Returns
    -------
    LabelMap
        1 inside the traced and interpolated vessel between the first and last marked slices,
        0 elsewhere; the volume's geometry.

    Raises
    ------
    InvalidInputError
        Fewer than 2 marked slices, fewer than 3 points on a slice, malformed points, a non-axial volume.
    SeedError
        A slice index out of range or a control point off the image.
    EmptyResultError
        A traced contour encloses (almost) nothing, or the result is empty.
    """
    params = params or ScissorsParams()
    report = progress or (lambda fraction, message: None)
    marked = check_control_points(volume, control_points)
    di, dj, _ = volume.spacing_mm
    spacing_ji = (dj, di)
    keys = sorted(marked)

    masks: dict[int, np.ndarray] = {}
    for n, k in enumerate(keys):
        report(0.8 * n / len(keys), f"tracing slice {k}")
        cost = slice_cost(volume.array[k], spacing_ji, params)
        pts = [_snap(cost, (int(j), int(i)), spacing_ji, params.snap_radius_mm) for j, i in marked[k]]
        mask, _ = trace_slice(cost, pts, spacing_ji)
        area = float(np.count_nonzero(mask)) * di * dj
        if area < max(params.min_area_mm2, 1e-9) or np.count_nonzero(mask) < 3:
            raise EmptyResultError(
                f"slice {k}: the traced contour encloses only {area:.1f} mm²; place the control points around "
                "the vessel boundary, in order"
            )
        masks[k] = mask

    out = np.zeros(volume.array.shape, dtype=np.uint8)
    report(0.8, "interpolating between marked slices")
    distances = {k: _signed_distance(masks[k], spacing_ji) for k in keys}
    for k0, k1 in zip(keys[:-1], keys[1:], strict=True):
        out[k0] = masks[k0]
        for k in range(k0 + 1, k1):
            t = (k - k0) / (k1 - k0)
            out[k] = ((1.0 - t) * distances[k0] + t * distances[k1]) > 0
    out[keys[-1]] = masks[keys[-1]]
    if not np.any(out):
        raise EmptyResultError("intelligent scissors produced an empty segmentation")
    report(1.0, "intelligent scissors done")
    return LabelMap(out, volume.spacing_mm, volume.origin_mm.copy(), volume.direction.copy())
