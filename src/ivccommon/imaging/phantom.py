"""Synthetic venous-phase abdominal CT phantoms of the inferior vena cava (IVC), with exact truth.

No patient data ships with the project, so segmentation, surface, placement and CFD are tested on
these phantoms. :func:`make_phantom` builds an axial CT volume (int16 HU) of the lumbar region,
a ground-truth label map of the venous lumen and a JSON-serialisable :class:`PhantomInfo`.

Coordinates are DICOM patient LPS millimetres (+x patient Left, +y Posterior, +z Superior). The
volume is axial: ``direction`` is the identity, i runs to the Left, j to Posterior, k to Superior.
``z = 0`` is the level of the iliac confluence (the crotch where the two common iliac veins meet);
``x = 0`` is the centre of the spine.

Anatomy (all sizes are :class:`PhantomGeometry` parameters; defaults in mm):

- vertebral bodies L5..L1 (cortical shell around cancellous bone) with intervertebral discs every
  36 mm, the whole column bowed anteriorly by the lumbar lordosis (apex at L3), which every
  vessel follows, so the infrarenal IVC bows anteriorly by ~6 mm between confluence and renals;
- the aorta (Ø 20 mm, left of the midline) bifurcating at L4 into two common iliac arteries;
- the IVC right of the midline, an oval 24 × 17 mm (transverse × AP) below the renal veins,
  widening to 27 × 20 mm above them, from the iliac confluence to the top of the field of view;
- two common iliac veins (Ø 13 mm, inter-iliac angle 60°) leaving through the bottom;
- the right renal vein (Ø 8 mm) to the right edge and the left renal vein (Ø 10 mm) crossing
  anterior to the aorta to the left edge, ~85 mm above the confluence;
- retroperitoneal fat around the great vessels, the psoas muscles, soft tissue elsewhere.

Variants (``anatomy``): ``"idealized"`` (the normal anatomy above), ``"left-sided"`` (infrarenal
IVC left of the aorta, crossing anterior to it at the renal level), ``"duplicated"`` (a right and
a left infrarenal IVC, the left draining into the left renal vein), ``"retroaortic"`` (left renal
vein behind the aorta, inserting ~28 mm lower) and ``"circumaortic"`` (a pre-aortic and a lower
retroaortic left renal vein forming a ring around the aorta).

Leak case: ``"touching-aorta"`` is the normal anatomy with the aorta moved right until its wall
overlaps the IVC's by ``aorta_contact_overlap_mm`` (default 0.5 mm) from the aortic bifurcation
to 22 mm below the renal veins, where filters go: no fat between them, and the arterial lumen
(200 HU) barely brighter than the vein (180 HU), so a window grown from the IVC seeds spills into
the aorta unless a leak guard stops it.

Guarantees for the default geometry of the anatomical variants (``ANATOMIES``, checked by
``tests/test_phantom.py``): all venous structures form one 26-connected component; every venous
lumen stays at least 4 mm (surface to surface) from the arterial lumen and from bone; veins touch
the volume faces only where they leave it on purpose (suprarenal IVC at the top, iliac veins at
the bottom, renal veins at the sides); every seed point lies at least 3 mm inside its vessel.

All intensities are *assumed* venous-phase values (docs/science.md §3): no source was found.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy import ndimage
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from ivccommon.errors import InvalidInputError
from ivccommon.imaging.volume import LabelMap, Volume

Anatomy = Literal["idealized", "left-sided", "duplicated", "retroaortic", "circumaortic", "touching-aorta"]
Resolution = Literal["patient", "idealized"]

#: The anatomical variants, for which the clearance guarantees above hold.
ANATOMIES: tuple[str, ...] = ("idealized", "left-sided", "duplicated", "retroaortic", "circumaortic")
#: Phantoms built to provoke a leak (a bright artery touching the IVC).
LEAK_CASES: tuple[str, ...] = ("touching-aorta",)
ALL_ANATOMIES: tuple[str, ...] = ANATOMIES + LEAK_CASES
#: Voxel size (di, dj, dk) in mm: the paper's patient CT and its idealized-model CT (science.md §3).
RESOLUTIONS: dict[str, tuple[float, float, float]] = {
    "patient": (0.87, 0.87, 1.5),
    "idealized": (0.44, 0.44, 0.6),
}
MAX_NOISE_HU = 200.0

#: Codes of the internal tissue label map (:attr:`Phantom.tissue`); only code 1 is the truth.
TISSUE_LABELS: dict[str, int] = {
    "soft_tissue": 0,
    "vein": 1,
    "artery": 2,
    "cortical_bone": 3,
    "cancellous_bone": 4,
    "disc": 5,
    "fat": 6,
    "muscle": 7,
}

_BIG = np.float32(1e6)
_SLAB_SLICES = 32


# ----------------------------------------------------------------------------------------------
# Parameters and results
# ----------------------------------------------------------------------------------------------


class PhantomIntensities(BaseModel):
    """Tissue intensities in HU (*assumed* venous-phase values, science.md §3)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    vein: float = Field(180.0, ge=100, le=400, description="contrast-filled venous lumen")
    artery: float = Field(200.0, ge=100, le=500, description="aortic and iliac arterial lumen")
    soft_tissue: float = Field(40.0, ge=0, le=80, description="bowel, mesentery, unspecified")
    muscle: float = Field(50.0, ge=20, le=90, description="psoas muscles")
    fat: float = Field(-100.0, ge=-150, le=-50, description="retroperitoneal fat")
    cortical_bone: float = Field(700.0, ge=400, le=2000, description="vertebral cortex")
    cancellous_bone: float = Field(320.0, ge=260, le=800, description="vertebral cancellous bone")
    disc: float = Field(80.0, ge=50, le=120, description="intervertebral discs")


class PhantomGeometry(BaseModel):
    """Sizes and positions of the phantom anatomy, in mm (LPS; z = 0 at the iliac confluence).

    ``*_xy_mm`` are (x, y) positions in the un-bowed frame; the lumbar lordosis then shifts every
    structure at height z by ``-lordosis_mm * exp(-((z - lordosis_apex_z_mm) / lordosis_width_mm)²)``
    in y (anteriorly). The 4 mm clearance guarantees hold for the defaults; other values are
    accepted within physiological ranges but are not re-checked.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    # field of view
    fov_x_mm: tuple[float, float] = (-85.0, 85.0)
    fov_y_mm: tuple[float, float] = (-72.0, 48.0)
    fov_z_mm: tuple[float, float] = (-45.0, 115.0)
    # spine
    spine_xy_mm: tuple[float, float] = (0.0, 27.0)
    vertebral_body_semi_axes_mm: tuple[float, float] = (22.0, 16.0)
    vertebral_body_height_mm: float = Field(26.0, ge=15, le=40)
    vertebral_waist_fraction: float = Field(0.06, ge=0, le=0.2)
    disc_height_mm: float = Field(10.0, ge=4, le=16)
    cortical_thickness_mm: float = Field(1.5, ge=0.5, le=4)
    l4_center_z_mm: float = 5.0
    lordosis_mm: float = Field(8.0, ge=0, le=15)
    lordosis_apex_z_mm: float = 40.0
    lordosis_width_mm: float = Field(35.0, ge=15, le=150)
    # arteries
    aorta_xy_mm: tuple[float, float] = (12.0, -17.0)
    aorta_diameter_mm: float = Field(20.0, ge=12, le=35)
    aorta_distal_diameter_mm: float = Field(17.0, ge=10, le=35)
    aortic_bifurcation_z_mm: float = 18.0
    aorta_contact_overlap_mm: float = Field(
        0.5, ge=0, le=3, description="touching-aorta case: overlap of the aortic and caval lumens, mm")
    iliac_artery_diameter_mm: float = Field(10.0, ge=6, le=16)
    iliac_artery_half_angle_deg: float = Field(23.0, ge=10, le=40)
    iliac_artery_end_y_mm: float = -31.0
    # IVC
    ivc_xy_mm: tuple[float, float] = (-25.0, -8.0)
    ivc_major_axis_mm: float = Field(24.0, ge=14, le=33)
    ivc_minor_axis_mm: float = Field(17.0, ge=10, le=30)
    ivc_suprarenal_major_axis_mm: float = Field(27.0, ge=14, le=36)
    ivc_suprarenal_minor_axis_mm: float = Field(20.0, ge=10, le=32)
    # iliac veins
    iliac_vein_diameter_mm: float = Field(13.0, ge=8, le=20)
    iliac_junction_height_mm: float = Field(10.0, ge=4, le=20)
    iliac_vein_angle_right_deg: float = Field(25.0, ge=5, le=50)
    iliac_vein_angle_left_deg: float = Field(35.0, ge=5, le=50)
    iliac_vein_end_y_mm: float = -2.0
    # renal veins
    renal_left_z_mm: float = Field(85.0, ge=50, le=100)
    renal_right_z_mm: float = Field(88.0, ge=50, le=100)
    renal_left_diameter_mm: float = Field(10.0, ge=6, le=14)
    renal_right_diameter_mm: float = Field(8.0, ge=7.5, le=14)
    # variants
    left_ivc_xy_mm: tuple[float, float] = (46.0, -8.0)
    duplicated_ivc_major_axis_mm: float = Field(17.0, ge=12, le=24)
    duplicated_ivc_minor_axis_mm: float = Field(13.0, ge=10, le=20)
    left_sided_crossing_diameter_mm: float = Field(18.0, ge=12, le=24)
    retroaortic_drop_mm: float = Field(28.0, ge=10, le=35)
    retroaortic_diameter_mm: float = Field(7.5, ge=7, le=9)
    # soft tissue compartments
    fat_center_xy_mm: tuple[float, float] = (6.0, -10.0)
    fat_semi_axes_mm: tuple[float, float] = (76.0, 42.0)
    psoas_semi_axes_top_mm: tuple[float, float] = (6.0, 6.0)
    psoas_semi_axes_bottom_mm: tuple[float, float] = (20.0, 16.0)


class PhantomDimensions(BaseModel):
    """Nominal vessel sizes (mm) built into the phantom."""

    ivc_major_axis_mm: float
    ivc_minor_axis_mm: float
    ivc_suprarenal_major_axis_mm: float
    ivc_suprarenal_minor_axis_mm: float
    iliac_diameter_mm: float
    renal_left_diameter_mm: float
    renal_right_diameter_mm: float
    aorta_diameter_mm: float
    iliac_artery_diameter_mm: float
    ivc_lordotic_bow_mm: float = Field(description="max anterior deviation of the infrarenal IVC "
                                       "centreline from the chord confluence → lowest renal vein")
    extra: dict[str, float] = Field(default_factory=dict, description="variant-specific sizes")


class PhantomInfo(BaseModel):
    """Everything needed to check a segmentation of the phantom; JSON-serialisable.

    Positions are LPS mm; ``levels`` are z values in mm (z = 0 at the iliac confluence).
    """

    anatomy: str
    resolution: str
    spacing_mm: tuple[float, float, float] = Field(description="(di, dj, dk)")
    shape_ijk: tuple[int, int, int]
    origin_mm: tuple[float, float, float]
    direction: list[list[float]]
    noise_hu: float
    random_seed: int
    blur_sigma_voxels: float
    supersampling: int = Field(description="sub-samples per voxel edge for partial volume")
    truth_rule: str
    seeds: dict[str, list[float]] = Field(description="name → [x, y, z] mm, inside venous lumen")
    seed_depths_mm: dict[str, float] = Field(description="seed → distance to its vessel wall")
    non_venous_points: dict[str, list[float]] = Field(description="points NOT in the truth")
    levels: dict[str, float]
    vertebral_levels: dict[str, float] = Field(description="vertebral body centre z (mm)")
    infrarenal_length_mm: float = Field(description="from the confluence to the inferior edge of "
                                        "the lowest renal vein ostium")
    dimensions: PhantomDimensions
    exits: dict[str, str] = Field(description="vessel → volume face it leaves through")
    hu: PhantomIntensities
    tissue_labels: dict[str, int]
    geometry: PhantomGeometry
    truth_voxel_count: int
    truth_volume_mm3: float
    notes: str


@dataclass(frozen=True)
class Phantom:
    """A synthetic CT with its truth.

    Attributes
    ----------
    ct : Volume
        int16 HU, shape (nk, nj, ni), axial (direction = identity).
    truth : LabelMap
        uint8, same grid: 1 = venous lumen (voxel centre inside), 0 elsewhere.
    info : PhantomInfo
        Seeds, levels, dimensions, intensities and geometry.
    tissue : LabelMap or None
        Internal tissue classes at voxel centres (codes :data:`TISSUE_LABELS`), for tests that
        need the aorta or bone mask; not a segmentation target and not written to disk.
    """

    ct: Volume
    truth: LabelMap
    info: PhantomInfo
    tissue: LabelMap | None = field(default=None, repr=False)


# ----------------------------------------------------------------------------------------------
# Geometric primitives: signed distance-like functions (negative inside), 1-Lipschitz or nearly
# ----------------------------------------------------------------------------------------------


class _Segment:
    """A tube piece along the segment a → b whose radius varies linearly from r0 to r1."""

    __slots__ = ("ax", "ay", "az", "ux", "uy", "uz", "inv_len2", "r0", "dr", "lo", "hi")

    def __init__(self, a: np.ndarray, b: np.ndarray, r0: float, r1: float) -> None:
        self.ax, self.ay, self.az = (float(v) for v in a)
        u = np.asarray(b, float) - np.asarray(a, float)
        self.ux, self.uy, self.uz = (float(v) for v in u)
        self.inv_len2 = 1.0 / max(float(u @ u), 1e-12)
        self.r0, self.dr = float(r0), float(r1 - r0)
        rmax = max(r0, r1)
        self.lo = np.minimum(a, b) - rmax
        self.hi = np.maximum(a, b) + rmax

    def sdf(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        px, py, pz = x - self.ax, y - self.ay, z - self.az
        t = (px * self.ux + py * self.uy + pz * self.uz) * self.inv_len2
        t = np.clip(t, 0.0, 1.0)
        dx, dy, dz = px - t * self.ux, py - t * self.uy, pz - t * self.uz
        return np.sqrt(dx * dx + dy * dy + dz * dz) - (self.r0 + t * self.dr)


class _Extrusion:
    """Axial elliptic cross-sections: centre (cx, cy)(z), semi-axes (a, b)(z), for z0 ≤ z ≤ z1.

    The in-plane function min(a, b) * (sqrt((dx/a)² + (dy/b)²) - 1) is 1-Lipschitz and never
    exceeds the true distance, so it is safe for the narrow-band partial-volume test.
    """

    def __init__(self, z: np.ndarray, cx: np.ndarray, cy: np.ndarray, a: np.ndarray, b: np.ndarray,
                 z0: float, z1: float) -> None:
        self.z, self.cx, self.cy, self.a, self.b = (np.asarray(v, float) for v in (z, cx, cy, a, b))
        self.z0, self.z1 = float(z0), float(z1)
        self.lo = np.array([np.min(self.cx - self.a), np.min(self.cy - self.b), self.z0])
        self.hi = np.array([np.max(self.cx + self.a), np.max(self.cy + self.b), self.z1])

    def sdf(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        shape = np.broadcast_shapes(np.shape(z), np.shape(x), np.shape(y))
        zf = np.asarray(z).ravel()

        def at(tab: np.ndarray) -> np.ndarray:
            return np.interp(zf, self.z, tab).astype(np.float32).reshape(np.shape(z))

        cx, cy, a, b = at(self.cx), at(self.cy), at(self.a), at(self.b)
        u, v = (x - cx) / a, (y - cy) / b
        phi = np.minimum(a, b) * (np.sqrt(u * u + v * v) - 1.0)
        phi = np.maximum(phi, np.maximum(self.z0 - z, z - self.z1))
        return np.broadcast_to(phi, shape)


_Primitive = _Segment | _Extrusion


def _smooth_profile(z: np.ndarray, knots: list[tuple[float, ...]]) -> np.ndarray:
    """Values at z of a piecewise smoothstep (C1) curve through knots (z_k, v_k1, v_k2, ...)."""
    kz = np.array([k[0] for k in knots], float)
    kv = np.array([k[1:] for k in knots], float)
    idx = np.clip(np.searchsorted(kz, z, side="right") - 1, 0, len(kz) - 2)
    z_lo, z_hi = kz[idx], kz[idx + 1]
    t = np.clip((z - z_lo) / np.maximum(z_hi - z_lo, 1e-9), 0.0, 1.0)
    s = (t * t * (3.0 - 2.0 * t))[:, None]
    out = kv[idx] * (1 - s) + kv[idx + 1] * s
    out[z <= kz[0]] = kv[0]
    out[z >= kz[-1]] = kv[-1]
    return out


class _Scene:
    """Primitives by tissue class plus the named centrelines, seeds and levels of one anatomy."""

    def __init__(self, g: PhantomGeometry) -> None:
        self.g = g
        self.classes: dict[str, list[_Primitive]] = {
            "vein": [], "artery": [], "body": [], "cancellous": [], "disc": [], "fat": [], "muscle": []}
        self.seeds: dict[str, list[float]] = {}
        self.seed_depths: dict[str, float] = {}
        self.levels: dict[str, float] = {}
        self.vertebral_levels: dict[str, float] = {}
        self.extra_dims: dict[str, float] = {}
        self.exits: dict[str, str] = {}
        self.non_venous: dict[str, list[float]] = {}
        z0, z1 = g.fov_z_mm
        self.z_tab = np.arange(z0 - 60.0, z1 + 60.0 + 0.5, 1.0)

    def lordosis(self, z: np.ndarray | float) -> np.ndarray:
        g = self.g
        return -g.lordosis_mm * np.exp(-(((np.asarray(z, float) - g.lordosis_apex_z_mm)
                                          / g.lordosis_width_mm) ** 2))

    def warp(self, p: np.ndarray) -> np.ndarray:
        """Un-bowed (flat) positions (..., 3) to LPS positions (lordosis applied to y)."""
        q = np.array(p, float)
        q[..., 1] = q[..., 1] + self.lordosis(q[..., 2])
        return q

    def tube(self, cls: str, points: list[tuple[float, float, float]], radii: list[float] | float,
             *, step_mm: float = 3.0) -> np.ndarray:
        """A smooth tube through flat-frame control points; returns its warped centreline (N, 4).

        Columns: x, y, z, radius.
        """
        pts = np.asarray(points, float)
        rad = np.broadcast_to(np.asarray(radii, float), (len(pts),))
        chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        n = max(2, int(math.ceil(chord[-1] / step_mm)) + 1)
        s = np.linspace(0.0, chord[-1], n)
        if len(pts) >= 3:
            centre = CubicSpline(chord, pts, axis=0, bc_type="natural")(s)
        else:
            centre = pts[0] + (s / chord[-1])[:, None] * (pts[-1] - pts[0])
        r = np.interp(s, chord, rad)
        centre = self.warp(centre)
        for k in range(n - 1):
            self.classes[cls].append(_Segment(centre[k], centre[k + 1], r[k], r[k + 1]))
        return np.column_stack([centre, r])

    def extrusion(self, cls: str, xy: tuple[float, float], knots: list[tuple[float, ...]],
                  z0: float, z1: float, *, follow_lordosis: bool = True,
                  x_knots: list[tuple[float, float]] | None = None) -> _Extrusion:
        """Elliptic extrusion; knots are (z, a, b) semi-axes, optional x_knots (z, cx)."""
        z = self.z_tab
        ab = _smooth_profile(z, knots)
        cx = (np.full_like(z, xy[0]) if x_knots is None
              else _smooth_profile(z, [(zk, xk) for zk, xk in x_knots])[:, 0])
        cy = xy[1] + (self.lordosis(z) if follow_lordosis else 0.0)
        prim = _Extrusion(z, cx, cy, ab[:, 0], ab[:, 1], z0, z1)
        self.classes[cls].append(prim)
        return prim

    def seed_on(self, name: str, centreline: np.ndarray, *, axis: int, value: float) -> None:
        """Seed at the centreline sample whose coordinate ``axis`` is closest to ``value``."""
        k = int(np.argmin(np.abs(centreline[:, axis] - value)))
        self.seeds[name] = [round(float(v), 3) for v in centreline[k, :3]]
        self.seed_depths[name] = round(float(centreline[k, 3]), 3)

    def seed_in_extrusion(self, name: str, prim: _Extrusion, z: float) -> None:
        cx, cy, a, b = (float(np.interp(z, prim.z, t)) for t in (prim.cx, prim.cy, prim.a, prim.b))
        self.seeds[name] = [round(cx, 3), round(cy, 3), round(float(z), 3)]
        self.seed_depths[name] = round(min(a, b), 3)


# ----------------------------------------------------------------------------------------------
# Anatomy
# ----------------------------------------------------------------------------------------------


def _build_common(sc: _Scene, *, touching: bool = False) -> None:
    """Spine, aorta with iliac arteries, fat and psoas: the same for every variant.

    ``touching``: the aorta is moved right until it touches the infrarenal IVC from its
    bifurcation to 22 mm below the lowest renal vein; it returns to ``g.aorta_xy_mm`` at the renal
    veins, so the left renal vein still crosses in front of it with its usual clearance.
    """
    g = sc.g
    zlo, zhi = g.fov_z_mm
    sx, sy = g.spine_xy_mm
    a0, b0 = g.vertebral_body_semi_axes_mm
    h, dh, t = g.vertebral_body_height_mm, g.disc_height_mm, g.cortical_thickness_mm
    period = h + dh
    names = {-2: "S1", -1: "L5", 0: "L4", 1: "L3", 2: "L2", 3: "L1", 4: "T12", 5: "T11", 6: "T10"}
    for n in range(-6, 7):
        zc = g.l4_center_z_mm + n * period
        if zc + h / 2 + dh < zlo - 5 or zc - h / 2 > zhi + 5:
            continue
        if n in names and zlo <= zc <= zhi:
            sc.vertebral_levels[names[n]] = zc
        zz = np.linspace(zc - h / 2, zc + h / 2, 9)
        scale = 1.0 - g.vertebral_waist_fraction * (1.0 - ((zz - zc) / (h / 2)) ** 2)
        sc.extrusion("body", (sx, sy), [(z_, a0 * s_, b0 * s_) for z_, s_ in zip(zz, scale, strict=True)],
                     zc - h / 2, zc + h / 2)
        sc.extrusion("cancellous", (sx, sy),
                     [(z_, a0 * s_ - t, b0 * s_ - t) for z_, s_ in zip(zz, scale, strict=True)],
                     zc - h / 2 + t, zc + h / 2 - t)
        sc.extrusion("disc", (sx, sy), [(0.0, a0, b0)], zc + h / 2, zc + h / 2 + dh)

    # aorta, tapering to its bifurcation, and the common iliac arteries
    ax, ay = g.aorta_xy_mm
    ra, rd = g.aorta_diameter_mm / 2, g.aorta_distal_diameter_mm / 2
    zb = g.aortic_bifurcation_z_mm
    if touching:  # against the infrarenal IVC, back in its usual place at the renal veins
        x_touch = _touching_aorta_x(g, (g.ivc_major_axis_mm / 2, g.ivc_minor_axis_mm / 2))
        z_touch = min(g.renal_left_z_mm, g.renal_right_z_mm) - 22.0
        sc.tube("artery", [(ax, ay, zhi + 20), (ax, ay, z_touch + 17), (x_touch, ay, z_touch),
                           (x_touch, ay, zb + 25), (x_touch, ay, zb)], [ra, ra, ra, ra, rd], step_mm=1.5)
        sc.levels["aorta_contact_top"] = z_touch
        sc.non_venous["aorta"] = [round(float(v), 3) for v in sc.warp(np.array([x_touch, ay, zb + 25.0]))]
    else:
        sc.tube("artery", [(ax, ay, zhi + 20), (ax, ay, zb + 25), (ax, ay, zb)], [ra, ra, rd])
        sc.non_venous["aorta"] = [round(float(v), 3) for v in sc.warp(np.array([ax, ay, zb + 45.0]))]
    rcia = g.iliac_artery_diameter_mm / 2
    z_end = zlo - 10.0
    spread = (zb + 6 - z_end) * math.tan(math.radians(g.iliac_artery_half_angle_deg))
    for side, sign in (("right", -1.0), ("left", 1.0)):
        sc.tube("artery", [(ax, ay, zb + 6), (ax + sign * spread, g.iliac_artery_end_y_mm, z_end)], rcia)
        sc.exits[f"iliac_artery_{side}"] = "inferior (k = 0)"
    sc.levels["aortic_bifurcation"] = zb
    l3 = sc.vertebral_levels.get("L3", g.l4_center_z_mm + period)
    sc.non_venous["vertebral_body_L3"] = [round(float(v), 3) for v in sc.warp(np.array([sx, sy, l3]))]
    sc.non_venous["soft_tissue"] = [-60.0, -60.0, 30.0]

    # retroperitoneal fat around the great vessels; psoas muscles lateral to the spine
    fx, fy = g.fat_center_xy_mm
    sc.extrusion("fat", (fx, fy), [(0.0, *g.fat_semi_axes_mm)], zlo - 50, zhi + 50)
    (at, bt), (ab, bb) = g.psoas_semi_axes_top_mm, g.psoas_semi_axes_bottom_mm
    knots = [(zlo, ab, bb), (zhi, at, bt)]
    for sign in (-1.0, 1.0):
        xk = [(zlo, sx + sign * (a0 + 0.8 * ab)), (zhi, sx + sign * (a0 + 0.8 * at))]
        sc.extrusion("muscle", (0.0, sy + 4.0), knots, zlo - 50, zhi + 50, x_knots=xk)


def _touching_aorta_x(g: PhantomGeometry, semi_axes_mm: tuple[float, float]) -> float:
    """x (mm) of the aortic centre at which its lumen overlaps an IVC ellipse by the set overlap."""
    xr, yr = g.ivc_xy_mm
    a, b = semi_axes_mm
    t = np.linspace(0.0, 2 * np.pi, 20001)
    ex, ey = xr + a * np.cos(t), yr + b * np.sin(t)
    reach = g.aorta_diameter_mm / 2 - g.aorta_contact_overlap_mm
    ay = g.aorta_xy_mm[1]

    def gap(x: float) -> float:
        return float(np.min(np.hypot(ex - x, ey - ay))) - reach

    return float(brentq(gap, xr, xr + a + g.aorta_diameter_mm + 5.0))


def _ivc(sc: _Scene, xy: tuple[float, float], knots: list[tuple[float, float, float]],
         z0: float, z1: float) -> _Extrusion:
    return sc.extrusion("vein", xy, knots, z0, z1)


def _iliac_vein(sc: _Scene, junction: tuple[float, float, float], angle_deg: float, sign: float,
                end_y: float) -> np.ndarray:
    """A straight common iliac vein from a junction point inside the IVC down through the bottom."""
    g = sc.g
    z_end = g.fov_z_mm[0] - 10.0
    dx = (junction[2] - z_end) * math.tan(math.radians(angle_deg))
    end = (junction[0] + sign * dx, end_y, z_end)
    return sc.tube("vein", [junction, end], g.iliac_vein_diameter_mm / 2)


def _right_renal(sc: _Scene, ivc_xy: tuple[float, float], z: float) -> np.ndarray:
    g = sc.g
    x, y = ivc_xy
    r = g.renal_right_diameter_mm / 2
    pts = [(x, y, z), (x - 20, y + 3, z - 1), (x - 45, y + 8, z - 3), (g.fov_x_mm[0] - 15, y + 12, z - 5)]
    line = sc.tube("vein", pts, r)
    sc.seed_on("renal_right", line, axis=0, value=x - 30)
    sc.exits["renal_right"] = "patient right (i = 0)"
    sc.levels["renal_right"] = z
    return line


def _preaortic_left_renal(sc: _Scene, ivc_xy: tuple[float, float], z: float, r_medial: float,
                          r_lateral: float) -> np.ndarray:
    """Left renal vein from the left edge, anterior to the aorta, into the IVC at height z."""
    g = sc.g
    x, y = ivc_xy
    ax, ay = g.aorta_xy_mm
    ya = ay - g.aorta_diameter_mm / 2 - 6.5 - r_medial  # clears the aorta anteriorly
    pts = [(g.fov_x_mm[1] + 15, y - 1, z + 6), (ax + 53, y - 7, z + 4), (ax + 28, y - 19, z + 2.5),
           (ax + 8, ya, z + 1.5), (ax - 7, ya + 1, z + 1), (x + 13, y - 18, z + 0.5), (x, y, z)]
    radii = [r_lateral, r_lateral, r_lateral, r_medial, r_medial, r_medial, r_medial]
    line = sc.tube("vein", pts, radii)
    sc.seed_on("renal_left", line, axis=0, value=ax + 43)
    sc.exits["renal_left"] = "patient left (i = ni - 1)"
    return line


def _retroaortic_path(sc: _Scene, ivc_xy: tuple[float, float], z: float) -> list[tuple[float, float, float]]:
    """Control points behind the aorta, in front of the spine, from its left side to the IVC."""
    g = sc.g
    x, y = ivc_xy
    ax, ay = g.aorta_xy_mm
    yb = ay + g.aorta_diameter_mm / 2 + 5.75 + g.retroaortic_diameter_mm / 2  # behind the aorta
    return [(ax + 12, yb + 0.5, z + 7), (ax, yb, z + 4), (ax - 12, yb - 2.5, z + 2), (x + 13, y + 3, z + 1),
            (x, y, z)]


def _build_veins(sc: _Scene, anatomy: str) -> None:
    g = sc.g
    zhi = g.fov_z_mm[1] + 20.0
    xr, yr = g.ivc_xy_mm
    a, b = g.ivc_major_axis_mm / 2, g.ivc_minor_axis_mm / 2
    sa, sb = g.ivc_suprarenal_major_axis_mm / 2, g.ivc_suprarenal_minor_axis_mm / 2
    ri = g.iliac_vein_diameter_mm / 2
    hj = g.iliac_junction_height_mm
    zl, zr = g.renal_left_z_mm, g.renal_right_z_mm
    rl, rr = g.renal_left_diameter_mm / 2, g.renal_right_diameter_mm / 2
    top_renal = max(zl, zr)
    sc.levels["iliac_confluence"] = 0.0
    sc.exits["ivc_suprarenal"] = "superior (k = nk - 1)"
    sc.exits["iliac_right"] = sc.exits["iliac_left"] = "inferior (k = 0)"
    normal_knots = [(0.0, a, ri), (hj + 2, a, b), (top_renal, a, b), (top_renal + 12, sa, sb)]

    if anatomy in ("idealized", "retroaortic", "circumaortic"):
        ivc = _ivc(sc, (xr, yr), normal_knots, 0.0, zhi)
        right = _iliac_vein(sc, (xr, yr, hj), g.iliac_vein_angle_right_deg, -1.0, g.iliac_vein_end_y_mm)
        left = _iliac_vein(sc, (xr, yr, hj), g.iliac_vein_angle_left_deg, 1.0, g.iliac_vein_end_y_mm)
        _right_renal(sc, (xr, yr), zr)
        if anatomy == "idealized":
            _preaortic_left_renal(sc, (xr, yr), zl, rl, rl)
            sc.levels["renal_left"] = zl
            lowest, r_low = min((zl, rl), (zr, rr))
        elif anatomy == "retroaortic":
            z_ins = zr - g.retroaortic_drop_mm
            rv = g.retroaortic_diameter_mm / 2
            ax, _ = g.aorta_xy_mm
            lateral = [(g.fov_x_mm[1] + 15, yr + 2, z_ins + 20), (ax + 58, yr + 2, z_ins + 16),
                       (ax + 33, yr + 6, z_ins + 11)]
            pts = lateral + _retroaortic_path(sc, (xr, yr), z_ins)
            radii = [rl, rl, 0.5 * (rl + rv)] + [rv] * 5
            line = sc.tube("vein", pts, radii)
            sc.seed_on("renal_left", line, axis=0, value=ax + 43)
            sc.exits["renal_left"] = "patient left (i = ni - 1)"
            sc.levels["renal_left"] = z_ins
            sc.levels["renal_left_retroaortic"] = z_ins
            sc.extra_dims["renal_left_retroaortic_diameter_mm"] = 2 * rv
            lowest, r_low = z_ins, rv
        else:  # circumaortic
            rv = g.retroaortic_diameter_mm / 2
            r_pre = max(rl - 0.5, 4.0)
            pre = _preaortic_left_renal(sc, (xr, yr), zl, r_pre, rl)
            z_ins = zr - g.retroaortic_drop_mm
            ax, _ = g.aorta_xy_mm
            k = int(np.argmin(np.abs(pre[:, 0] - (ax + 31))))
            start = pre[k, :3].copy()
            start[1] -= float(sc.lordosis(start[2]))  # back to the flat frame
            pts = [tuple(start), (ax + 24, yr - 1, zl - 8)] + _retroaortic_path(sc, (xr, yr), z_ins)
            sc.tube("vein", pts, rv)
            sc.levels["renal_left"] = zl
            sc.levels["renal_left_preaortic"] = zl
            sc.levels["renal_left_retroaortic"] = z_ins
            sc.extra_dims["renal_left_preaortic_diameter_mm"] = 2 * r_pre
            sc.extra_dims["renal_left_retroaortic_diameter_mm"] = 2 * rv
            lowest, r_low = z_ins, rv
        sc.seed_in_extrusion("ivc_infrarenal", ivc, 0.5 * lowest)
        sc.seed_in_extrusion("ivc_suprarenal", ivc, top_renal + 18)
        sc.seed_on("iliac_right", right, axis=2, value=-25.0)
        sc.seed_on("iliac_left", left, axis=2, value=-25.0)

    elif anatomy == "left-sided":
        xl, yl = g.left_ivc_xy_mm
        rc = g.left_sided_crossing_diameter_mm / 2
        z_left = zl - 1.0  # left renal vein joins the left IVC just below its crossing
        z_cross = z_left + 3.0
        z_join = z_cross + 8.0  # the crossing segment ends in the right suprarenal IVC
        left_ivc = _ivc(sc, (xl, yl), [(0.0, a, ri), (hj + 2, a, b), (z_cross - 10, a, b),
                                       (z_cross, rc, rc)], 0.0, z_cross)
        ax, ay = g.aorta_xy_mm
        ya = ay - g.aorta_diameter_mm / 2 - 6.5 - rc
        cross = [(xl, yl, z_cross - 8), (xl - 3, yl - 9, z_cross + 1), (ax + 17, ya + 7, z_cross + 4),
                 (ax, ya, z_cross + 5.5), (ax - 17, ya + 6, z_cross + 7), (xr + 4, yr - 11, z_cross + 9.5),
                 (xr, yr, z_join + 2), (xr, yr, z_join + 8)]
        sc.tube("vein", cross, rc)
        ivc = _ivc(sc, (xr, yr), [(z_join, rc, rc), (z_join + 12, sa, sb)], z_join, zhi)
        right = _iliac_vein(sc, (xl, yl, hj), 42.0, -1.0, g.iliac_vein_end_y_mm)
        left = _iliac_vein(sc, (xl, yl, hj), 18.0, 1.0, g.iliac_vein_end_y_mm)
        lr = sc.tube("vein", [(g.fov_x_mm[1] + 15, yl - 2, z_left + 3), (xl + 22, yl - 1, z_left + 1),
                              (xl, yl, z_left)], rl)
        sc.seed_on("renal_left", lr, axis=0, value=xl + 20)
        sc.exits["renal_left"] = "patient left (i = ni - 1)"
        _right_renal(sc, (xr, yr), z_join + 2)
        sc.levels["renal_left"] = z_left
        sc.levels["left_ivc_crossing"] = z_cross + 5.5
        sc.extra_dims["left_sided_crossing_diameter_mm"] = 2 * rc
        lowest, r_low = z_left, rl
        sc.seed_in_extrusion("ivc_infrarenal", left_ivc, 0.5 * lowest)
        sc.seed_in_extrusion("ivc_suprarenal", ivc, min(z_join + 14, g.fov_z_mm[1] - 8))
        sc.seed_on("iliac_right", right, axis=2, value=-25.0)
        sc.seed_on("iliac_left", left, axis=2, value=-25.0)

    elif anatomy == "duplicated":
        da, db = g.duplicated_ivc_major_axis_mm / 2, g.duplicated_ivc_minor_axis_mm / 2
        xl, yl = g.left_ivc_xy_mm
        r_lrv = max(rl + 1.0, 5.0)  # the left renal vein also drains the left IVC
        ivc = _ivc(sc, (xr, yr), [(0.0, ri, ri), (hj + 2, da, db), (top_renal, da, db),
                                  (top_renal + 12, sa, sb)], 0.0, zhi)
        left_ivc = _ivc(sc, (xl, yl), [(0.0, ri, ri), (hj + 2, da, db), (zl - 16, da, db),
                                       (zl - 6, db, db)], 0.0, zl - 6)
        sc.tube("vein", [(xl, yl, zl - 14), (xl - 1, yl - 5, zl - 4), (xl - 6, yl - 14, zl + 2)], db)
        right = _iliac_vein(sc, (xr, yr, hj), 18.0, -1.0, g.iliac_vein_end_y_mm)
        left = _iliac_vein(sc, (xl, yl, hj), 15.0, 1.0, g.iliac_vein_end_y_mm)
        _preaortic_left_renal(sc, (xr, yr), zl, r_lrv, rl)
        _right_renal(sc, (xr, yr), zr)
        sc.levels["renal_left"] = zl
        sc.extra_dims["duplicated_ivc_major_axis_mm"] = 2 * da
        sc.extra_dims["duplicated_ivc_minor_axis_mm"] = 2 * db
        sc.extra_dims["renal_left_medial_diameter_mm"] = 2 * r_lrv
        lowest, r_low = min((zl, r_lrv), (zr, rr))
        sc.seed_in_extrusion("ivc_infrarenal", ivc, 0.5 * lowest)
        sc.seed_in_extrusion("ivc_left_infrarenal", left_ivc, 0.5 * lowest)
        sc.seed_in_extrusion("ivc_suprarenal", ivc, top_renal + 18)
        sc.seed_on("iliac_right", right, axis=2, value=-25.0)
        sc.seed_on("iliac_left", left, axis=2, value=-25.0)
    else:  # pragma: no cover - validated by make_phantom
        raise InvalidInputError(f"unknown anatomy {anatomy!r}")

    sc.levels["lowest_renal_vein"] = lowest
    sc.levels["lowest_renal_vein_inferior_edge"] = lowest - r_low
    # bow of the infrarenal IVC: the lordotic shift relative to the straight chord
    zz = np.linspace(0.0, lowest, 200)
    shift = sc.lordosis(zz)
    chord = shift[0] + (shift[-1] - shift[0]) * zz / max(lowest, 1e-9)
    sc.extra_dims["ivc_lordotic_bow_mm"] = float(np.max(chord - shift))


# ----------------------------------------------------------------------------------------------
# Voxelisation
# ----------------------------------------------------------------------------------------------


@dataclass
class _Grid:
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    spacing: tuple[float, float, float]

    @property
    def half(self) -> np.ndarray:
        return 0.5 * np.asarray(self.spacing)


def _axes(g: PhantomGeometry, spacing: tuple[float, float, float]) -> _Grid:
    out = []
    for (lo, hi), d in zip((g.fov_x_mm, g.fov_y_mm, g.fov_z_mm), spacing, strict=True):
        n = max(1, int(round((hi - lo) / d)))
        out.append((0.5 * (lo + hi) + (np.arange(n) - (n - 1) / 2.0) * d).astype(np.float32))
    return _Grid(out[0], out[1], out[2], spacing)


def _index_range(axis: np.ndarray, lo: float, hi: float) -> tuple[int, int]:
    return int(np.searchsorted(axis, lo, "left")), int(np.searchsorted(axis, hi, "right"))


def _occupancy(prims: list[_Primitive], grid: _Grid, k0: int, k1: int, n_sub: int, band: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of each voxel of slab k0:k1 inside the union of prims, and centre-inside mask.

    The union's distance-like function is evaluated at voxel centres; voxels within ``band`` mm
    of the surface are supersampled with n_sub³ points.
    """
    shape = (k1 - k0, grid.y.size, grid.x.size)
    phi = np.full(shape, _BIG, np.float32)
    zs = grid.z[k0:k1]
    boxes = []
    for p in prims:
        i0, i1 = _index_range(grid.x, p.lo[0] - band, p.hi[0] + band)
        j0, j1 = _index_range(grid.y, p.lo[1] - band, p.hi[1] + band)
        ka, kb = _index_range(zs, p.lo[2] - band, p.hi[2] + band)
        if i0 >= i1 or j0 >= j1 or ka >= kb:
            boxes.append(None)
            continue
        boxes.append((ka, kb))
        v = p.sdf(grid.x[None, None, i0:i1], grid.y[None, j0:j1, None], zs[ka:kb, None, None])
        sub = phi[ka:kb, j0:j1, i0:i1]
        np.minimum(sub, v, out=sub)
    inside = phi < 0
    occ = inside.astype(np.float32)
    kk, jj, ii = np.nonzero(np.abs(phi) <= band)
    if kk.size:
        off = (np.arange(n_sub) + 0.5) / n_sub - 0.5
        oz, oy, ox = (o.ravel() for o in np.meshgrid(off, off, off, indexing="ij"))
        dx, dy, dz = grid.spacing
        cx, cy, cz = grid.x[ii], grid.y[jj], zs[kk]
        px = cx[:, None] + (ox * dx).astype(np.float32)[None, :]
        py = cy[:, None] + (oy * dy).astype(np.float32)[None, :]
        pz = cz[:, None] + (oz * dz).astype(np.float32)[None, :]
        hx, hy, _ = grid.half
        phi_pts = np.full(px.shape, _BIG, np.float32)
        for p, box in zip(prims, boxes, strict=True):
            if box is None:
                continue
            m0, m1 = int(np.searchsorted(kk, box[0], "left")), int(np.searchsorted(kk, box[1] - 1, "right"))
            if m0 >= m1:
                continue
            sel = np.arange(m0, m1)
            cxs, cys = cx[m0:m1], cy[m0:m1]
            keep = ((cxs >= p.lo[0] - hx) & (cxs <= p.hi[0] + hx) & (cys >= p.lo[1] - hy)
                    & (cys <= p.hi[1] + hy))
            sel = sel[keep]
            if sel.size == 0:
                continue
            v = p.sdf(px[sel], py[sel], pz[sel])
            phi_pts[sel] = np.minimum(phi_pts[sel], v)
        occ[kk, jj, ii] = (phi_pts < 0).mean(axis=1)
    return occ, inside


def _soft_occupancy(prims: list[_Primitive], grid: _Grid, k0: int, k1: int, width: float) -> np.ndarray:
    """Smooth occupancy clip(0.5 - phi / width) of a union: for compartments with soft edges."""
    shape = (k1 - k0, grid.y.size, grid.x.size)
    phi = np.full(shape, _BIG, np.float32)
    zs = grid.z[k0:k1]
    for p in prims:
        i0, i1 = _index_range(grid.x, p.lo[0] - width, p.hi[0] + width)
        j0, j1 = _index_range(grid.y, p.lo[1] - width, p.hi[1] + width)
        ka, kb = _index_range(zs, p.lo[2] - width, p.hi[2] + width)
        if i0 >= i1 or j0 >= j1 or ka >= kb:
            continue
        v = p.sdf(grid.x[None, None, i0:i1], grid.y[None, j0:j1, None], zs[ka:kb, None, None])
        sub = phi[ka:kb, j0:j1, i0:i1]
        np.minimum(sub, v, out=sub)
    return np.clip(0.5 - phi / width, 0.0, 1.0)


def _render(sc: _Scene, grid: _Grid, hu: PhantomIntensities, n_sub: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise-free, un-blurred HU (float32), truth (uint8) and tissue labels (uint8), slab by slab."""
    nk, nj, ni = grid.z.size, grid.y.size, grid.x.size
    hu_img = np.empty((nk, nj, ni), np.float32)
    truth = np.zeros((nk, nj, ni), np.uint8)
    tissue = np.zeros((nk, nj, ni), np.uint8)
    half_diag = float(np.linalg.norm(grid.half))
    band = 1.5 * half_diag + 1e-3
    hard = ("vein", "artery", "body", "cancellous", "disc")
    lab = TISSUE_LABELS
    for k0 in range(0, nk, _SLAB_SLICES):
        k1 = min(nk, k0 + _SLAB_SLICES)
        occ, inside = {}, {}
        for name in hard:
            occ[name], inside[name] = _occupancy(sc.classes[name], grid, k0, k1, n_sub, band)
        muscle = _soft_occupancy(sc.classes["muscle"], grid, k0, k1, 2.0)
        fat = _soft_occupancy(sc.classes["fat"], grid, k0, k1, 3.0) * (1.0 - muscle)
        f_v, f_a, f_b, f_c, f_d = (occ[n] for n in hard)
        f_c = np.minimum(f_c, f_b)
        total = f_v + f_a + f_b + f_d
        scale = 1.0 / np.maximum(total, 1.0)
        rest = np.clip(1.0 - total, 0.0, 1.0)
        soft = muscle * hu.muscle + fat * hu.fat + (1.0 - muscle - fat) * hu.soft_tissue
        hu_img[k0:k1] = scale * (f_v * hu.vein + f_a * hu.artery + (f_b - f_c) * hu.cortical_bone
                                 + f_c * hu.cancellous_bone + f_d * hu.disc) + rest * soft
        t = np.full(f_v.shape, lab["soft_tissue"], np.uint8)
        t[fat >= 0.5] = lab["fat"]
        t[muscle >= 0.5] = lab["muscle"]
        t[inside["disc"]] = lab["disc"]
        t[inside["body"]] = lab["cortical_bone"]
        t[inside["cancellous"] & inside["body"]] = lab["cancellous_bone"]
        t[inside["artery"]] = lab["artery"]
        t[inside["vein"]] = lab["vein"]
        tissue[k0:k1] = t
        truth[k0:k1] = inside["vein"]
    return hu_img, truth, tissue


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------


def _validate(anatomy: str, resolution: str, noise_hu: float, random_seed: int) -> None:
    if anatomy not in ALL_ANATOMIES:
        raise InvalidInputError(f"anatomy must be one of {', '.join(ALL_ANATOMIES)}; got {anatomy!r}")
    if resolution not in RESOLUTIONS:
        raise InvalidInputError(f"resolution must be one of {', '.join(RESOLUTIONS)}; got {resolution!r}")
    try:
        noise = float(noise_hu)
    except (TypeError, ValueError):
        raise InvalidInputError(f"noise_hu must be a number in [0, {MAX_NOISE_HU:g}] HU; "
                                f"got {noise_hu!r}") from None
    if not (math.isfinite(noise) and 0.0 <= noise <= MAX_NOISE_HU):
        raise InvalidInputError(f"noise_hu must lie in [0, {MAX_NOISE_HU:g}] HU; got {noise_hu!r}")
    if isinstance(random_seed, bool) or not isinstance(random_seed, (int, np.integer)) or random_seed < 0:
        raise InvalidInputError(f"random_seed must be a non-negative integer; got {random_seed!r}")


def make_phantom(anatomy: str = "idealized", resolution: str = "patient", *, noise_hu: float = 20.0,
                 random_seed: int = 0, geometry: PhantomGeometry | None = None,
                 intensities: PhantomIntensities | None = None, blur_sigma_voxels: float = 0.6,
                 supersampling: int | None = None) -> Phantom:
    """Build a synthetic venous-phase CT of the IVC and its exact venous truth.

    Parameters
    ----------
    anatomy : {"idealized", "left-sided", "duplicated", "retroaortic", "circumaortic", "touching-aorta"}
        Normal anatomy, one of the IVC / left renal vein variants, or the leak case (module docstring).
    resolution : {"patient", "idealized"}
        Voxel size (di, dj, dk): 0.87 × 0.87 × 1.5 mm (~2.9 M voxels) or 0.44 × 0.44 × 0.6 mm
        (~28 M voxels), the paper's patient and idealized-model CT.
    noise_hu : float
        Standard deviation of the additive white Gaussian noise, HU, in [0, 200].
    random_seed : int
        Seed of ``numpy.random.default_rng``; the same arguments give identical arrays.
    geometry, intensities : optional
        Anatomy sizes (mm) and tissue HU; defaults are :class:`PhantomGeometry` and
        :class:`PhantomIntensities`.
    blur_sigma_voxels : float
        Gaussian point-spread sigma, in voxels along each axis (0 disables the blur).
    supersampling : int, optional
        Sub-samples per voxel edge for partial volume (default 3, i.e. 27 per boundary voxel).

    Returns
    -------
    Phantom
        ``ct``: int16 HU, shape (nk, nj, ni); ``truth``: uint8 label map on the same grid where
        a voxel is 1 when its *centre* lies inside the venous lumen; ``info``: seeds, levels,
        dimensions and intensities.

    The CT is made by mixing tissue HU with each voxel's partial-volume occupancy (supersampled
    near surfaces), blurring with a Gaussian of ``blur_sigma_voxels``, adding noise and rounding.

    Examples
    --------
    >>> p = make_phantom("retroaortic", noise_hu=0.0)
    >>> p.ct.array.dtype.name, int(p.truth.array.max()), p.info.infrarenal_length_mm < 60
    ('int16', 1, True)
    """
    _validate(anatomy, resolution, noise_hu, random_seed)
    g = geometry or PhantomGeometry()
    hu = intensities or PhantomIntensities()
    n_sub = 3 if supersampling is None else int(supersampling)
    if not 1 <= n_sub <= 6:
        raise InvalidInputError(f"supersampling must be an integer in 1..6; got {supersampling!r}")
    if not (math.isfinite(blur_sigma_voxels) and 0.0 <= blur_sigma_voxels <= 3.0):
        raise InvalidInputError(f"blur_sigma_voxels must lie in [0, 3]; got {blur_sigma_voxels!r}")
    spacing = RESOLUTIONS[resolution]

    sc = _Scene(g)
    _build_common(sc, touching=anatomy == "touching-aorta")
    _build_veins(sc, "idealized" if anatomy == "touching-aorta" else anatomy)
    if anatomy == "touching-aorta":
        sc.extra_dims["aorta_ivc_overlap_mm"] = g.aorta_contact_overlap_mm
    grid = _axes(g, spacing)
    hu_img, truth, tissue = _render(sc, grid, hu, n_sub)

    if blur_sigma_voxels > 0:
        blurred = np.empty_like(hu_img)
        ndimage.gaussian_filter(hu_img, sigma=blur_sigma_voxels, output=blurred, mode="nearest", truncate=4.0)
        hu_img = blurred
    rng = np.random.default_rng(int(random_seed))
    ct = np.empty(hu_img.shape, np.int16)
    for k in range(hu_img.shape[0]):
        sl = hu_img[k]
        if noise_hu > 0:
            sl = sl + np.float32(noise_hu) * rng.standard_normal(sl.shape, dtype=np.float32)
        ct[k] = np.clip(np.rint(sl), -1024, 3071).astype(np.int16)
    del hu_img

    origin = np.array([grid.x[0], grid.y[0], grid.z[0]], float)
    ct_vol = Volume(ct, spacing, origin, np.eye(3))
    truth_map = LabelMap(truth, spacing, origin.copy(), np.eye(3))
    tissue_map = LabelMap(tissue, spacing, origin.copy(), np.eye(3))
    count = int(np.count_nonzero(truth))

    levels = dict(sc.levels)
    levels["fov_bottom"] = float(grid.z[0])
    levels["fov_top"] = float(grid.z[-1])
    levels = {k: round(float(v), 3) for k, v in sorted(levels.items())}
    dims = PhantomDimensions(
        ivc_major_axis_mm=g.ivc_major_axis_mm, ivc_minor_axis_mm=g.ivc_minor_axis_mm,
        ivc_suprarenal_major_axis_mm=g.ivc_suprarenal_major_axis_mm,
        ivc_suprarenal_minor_axis_mm=g.ivc_suprarenal_minor_axis_mm,
        iliac_diameter_mm=g.iliac_vein_diameter_mm, renal_left_diameter_mm=g.renal_left_diameter_mm,
        renal_right_diameter_mm=g.renal_right_diameter_mm, aorta_diameter_mm=g.aorta_diameter_mm,
        iliac_artery_diameter_mm=g.iliac_artery_diameter_mm,
        ivc_lordotic_bow_mm=round(sc.extra_dims.pop("ivc_lordotic_bow_mm"), 3),
        extra={k: round(v, 3) for k, v in sc.extra_dims.items()},
    )
    info = PhantomInfo(
        anatomy=anatomy, resolution=resolution, spacing_mm=spacing, shape_ijk=ct_vol.shape_ijk,
        origin_mm=tuple(round(float(v), 6) for v in origin), direction=np.eye(3).tolist(),
        noise_hu=float(noise_hu), random_seed=int(random_seed), blur_sigma_voxels=float(blur_sigma_voxels),
        supersampling=n_sub,
        truth_rule="label 1 where the voxel centre lies inside the venous lumen (IVC, iliac and renal "
                   "veins); 0 elsewhere",
        seeds=sc.seeds, seed_depths_mm=sc.seed_depths, non_venous_points=sc.non_venous, levels=levels,
        vertebral_levels={k: round(v, 3) for k, v in sc.vertebral_levels.items()},
        infrarenal_length_mm=round(levels["lowest_renal_vein_inferior_edge"] - levels["iliac_confluence"], 3),
        dimensions=dims, exits=sc.exits, hu=hu, tissue_labels=dict(TISSUE_LABELS), geometry=g,
        truth_voxel_count=count, truth_volume_mm3=round(count * ct_vol.voxel_volume_mm3, 3),
        notes=("Synthetic phantom, not patient data. Geometry is idealised from published ranges "
               "(science.md §3: IVC oval 24 x 17 mm vs AP 16.3 +/- 2.9 / transverse 25.8 +/- 3.5 mm at "
               "renal level; confluence ~L4; inter-iliac angle 60 deg; lowest renal vein at L1-L2). "
               "All HU values, the renal and iliac vessel diameters, the lordotic bow, the variant "
               "courses, the fat/psoas compartments, the blur and the white noise are assumed."),
    )
    return Phantom(ct=ct_vol, truth=truth_map, info=info, tissue=tissue_map)


def write_phantom(phantom: Phantom, out_dir: Path, *, image_format: Literal["nrrd", "dicom"] = "nrrd"
                  ) -> dict[str, Path]:
    """Write the CT, the truth and the info of a phantom into ``out_dir`` (created if missing).

    Files: ``ct.nrrd`` (or the CT series in ``dicom/``), ``truth.nrrd`` and ``phantom.json``.
    Returns ``{"ct": path, "truth": path, "info": path}`` (``"ct"`` is the directory for DICOM).
    NRRD files are replaced if present; a DICOM ``dicom/`` directory must be absent or empty
    (:func:`ivccommon.imaging.io.write_dicom_series` refuses to mix series).
    """
    if image_format not in ("nrrd", "dicom"):
        raise InvalidInputError(f"image_format must be 'nrrd' or 'dicom'; got {image_format!r}")
    from ivccommon.imaging.io import write_dicom_series, write_volume

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if image_format == "nrrd":
        ct_path = Path(write_volume(phantom.ct, out_dir / "ct.nrrd"))
    else:
        dicom_dir = out_dir / "dicom"
        write_dicom_series(phantom.ct, dicom_dir,
                           series_description=f"IVC phantom {phantom.info.anatomy} (synthetic)")
        ct_path = dicom_dir
    truth_path = Path(write_volume(phantom.truth, out_dir / "truth.nrrd"))
    info_path = out_dir / "phantom.json"
    info_path.write_text(phantom.info.model_dump_json(indent=2), encoding="utf-8")
    return {"ct": ct_path, "truth": truth_path, "info": info_path}
