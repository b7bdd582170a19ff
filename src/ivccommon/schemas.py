"""Typed parameters and results of the stages, shared by the CLI, the API and the worker.

Pure pydantic, importing no numerical library, so the API process stays small. Units are in the
field names or descriptions (mm, HU); defaults are the documented method defaults.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field, model_validator

Point3 = tuple[float, float, float]
SmoothingMethod = Literal["hc-laplacian", "laplacian", "taubin"]


class RegionGrowingParams(BaseModel):
    """Parameters of :func:`region_growing` (HU for intensities, mm for lengths)."""

    window_sigma: float = Field(2.5, gt=0, le=10, description="half-width of the window in seed std devs")
    neighbourhood_radius_mm: float = Field(2.0, gt=0, le=20, description="radius of the seed sample, mm")
    lower_hu: float | None = Field(None, description="explicit lower bound (HU); overrides the adaptive one")
    upper_hu: float | None = Field(None, description="explicit upper bound (HU); overrides the adaptive one")
    connectivity: int = Field(6, description="6 (faces) or 26 (faces, edges, corners)")
    fill_holes: bool = Field(True, description="fill cavities enclosed by the region")
    boundary_voxels: int = Field(1, ge=0, le=10, description="partial-volume rim growth, voxels (0: none)")
    boundary_level: float = Field(
        0.5, gt=0, lt=1, description="rim threshold as a fraction from the tissue to the vessel mean"
    )
    max_volume_fraction: float = Field(
        0.3, gt=0, le=1, description="refuse a region larger than this fraction of the volume (a leak)"
    )
    min_voxels: int = Field(20, ge=1, description="refuse a region smaller than this")

    @model_validator(mode="after")
    def _check(self) -> RegionGrowingParams:
        if self.connectivity not in (6, 26):
            raise ValueError("connectivity must be 6 or 26")
        if self.lower_hu is not None and self.upper_hu is not None and self.lower_hu >= self.upper_hu:
            raise ValueError("lower_hu must be below upper_hu")
        return self


class SmoothingParams(BaseModel):
    """Parameters of :func:`smooth_surface`."""

    method: SmoothingMethod = Field("hc-laplacian", description="smoothing filter")
    iterations: int = Field(10, ge=0, le=500, description="number of smoothing passes")
    hc_alpha: float = Field(0.1, ge=0, le=1, description="HC: pull towards the input surface (0 to 1)")
    hc_beta: float = Field(0.5, ge=0, le=1, description="HC: share of a vertex's own correction (0 to 1)")


class SurfaceQuality(BaseModel):
    """What a user checks before trusting a surface (lengths mm, areas mm², volumes mm³)."""

    watertight: bool = Field(description="no boundary edge and every edge shared by exactly two triangles")
    manifold: bool = Field(description="edge- and vertex-manifold")
    boundary_edges: int
    non_manifold_edges: int
    non_manifold_vertices: int
    connected_components: int
    self_intersecting_triangles: int
    enclosed_volume_mm3: float = Field(description="divergence-theorem volume; meaningful when watertight")
    area_mm2: float
    triangle_count: int
    vertex_count: int
    min_angle_deg: float = Field(description="smallest interior angle of any triangle")
    mean_edge_length_mm: float
    patches: dict[str, int] = Field(description="triangle count per named patch")


class SegmentationParams(BaseModel):
    """What to segment: seeds (LPS mm), the method and its parameters."""

    seeds_mm: list[Point3] = Field(min_length=1, max_length=64, description="seed points, LPS mm")
    method: Literal["region-growing"] = "region-growing"
    region_growing: RegionGrowingParams = Field(default_factory=RegionGrowingParams)


class SurfaceParams(BaseModel):
    """How to turn a label map into a surface."""

    smoothing: SmoothingParams = Field(default_factory=SmoothingParams)


class SegmentationRequest(BaseModel):
    """A segmentation job: segmentation, then the smoothed surface of the result."""

    segmentation: SegmentationParams
    surface: SurfaceParams = Field(default_factory=SurfaceParams)
