"""Segmentation of the IVC and its tributaries: each method a pure function Volume → LabelMap."""

from ivccommon.segmentation.region_growing import RegionGrowingParams, region_growing

METHODS = {"region-growing": region_growing}
"""Segmentation methods by their CLI/API name."""

__all__ = ["METHODS", "RegionGrowingParams", "region_growing"]
