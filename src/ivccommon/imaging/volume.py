"""The Volume and LabelMap types: a voxel array placed in DICOM patient space (LPS, mm).

Conventions (the same as ITK's and DICOM's):

- ``array`` has shape ``(nk, nj, ni)``: axis 0 is the slice index k, axis 1 the row index j,
  axis 2 the column index i (C order, as ``pydicom`` stacks slices and ``nrrd`` reads with
  ``index_order="C"``).
- ``spacing_mm`` is ``(di, dj, dk)``, in index order i, j, k (not array-axis order).
- ``direction`` is a 3 × 3 matrix whose columns are the unit vectors of the i, j and k axes in
  LPS; ``origin_mm`` is the LPS position of the centre of voxel (i, j, k) = (0, 0, 0).

So ``world_mm = origin_mm + direction @ (spacing_mm * ijk)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ivccommon.errors import InvalidInputError


@dataclass(frozen=True, eq=False)
class VolumeGeometry:
    """Where a voxel grid lies in LPS space, without its voxels.

    Attributes
    ----------
    shape_ijk : tuple of 3 int
        Number of voxels along i, j, k.
    spacing_mm : tuple of 3 float
        Voxel size along i, j, k in mm.
    origin_mm : ndarray, shape (3,)
        LPS position (mm) of the centre of voxel (0, 0, 0).
    direction : ndarray, shape (3, 3)
        Columns are the LPS unit vectors of the i, j, k index axes.
    """

    shape_ijk: tuple[int, int, int]
    spacing_mm: tuple[float, float, float]
    origin_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    direction: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        shape = tuple(int(n) for n in self.shape_ijk)
        if len(shape) != 3 or min(shape) < 1:
            raise InvalidInputError(f"a grid needs three positive sizes, got {self.shape_ijk}")
        spacing = tuple(float(s) for s in self.spacing_mm)
        if len(spacing) != 3 or not all(np.isfinite(s) and s > 0 for s in spacing):
            raise InvalidInputError(f"spacing_mm must be three positive numbers, got {self.spacing_mm}")
        origin = np.asarray(self.origin_mm, dtype=float).reshape(3)
        direction = np.asarray(self.direction, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(origin)) or not np.allclose(direction.T @ direction, np.eye(3), atol=1e-4):
            raise InvalidInputError("direction must be orthonormal (columns are unit axis vectors)")
        object.__setattr__(self, "shape_ijk", shape)
        object.__setattr__(self, "spacing_mm", spacing)
        object.__setattr__(self, "origin_mm", origin)
        object.__setattr__(self, "direction", direction)

    @property
    def voxel_volume_mm3(self) -> float:
        """Volume of one voxel in mm³."""
        return float(np.prod(self.spacing_mm))

    @property
    def affine(self) -> np.ndarray:
        """4 × 4 matrix mapping homogeneous (i, j, k, 1) to LPS mm."""
        matrix = np.eye(4)
        matrix[:3, :3] = self.direction * np.asarray(self.spacing_mm)[None, :]
        matrix[:3, 3] = self.origin_mm
        return matrix

    def index_to_world(self, ijk: np.ndarray) -> np.ndarray:
        """Continuous (i, j, k) indices, shape (..., 3), to LPS mm, shape (..., 3)."""
        ijk = np.asarray(ijk, dtype=float)
        return ijk @ (self.direction * np.asarray(self.spacing_mm)[None, :]).T + self.origin_mm

    def world_to_index(self, point_mm: np.ndarray) -> np.ndarray:
        """LPS mm, shape (..., 3), to continuous (i, j, k) indices, shape (..., 3)."""
        point_mm = np.asarray(point_mm, dtype=float)
        return ((point_mm - self.origin_mm) @ self.direction) / np.asarray(self.spacing_mm)

    def contains_index(self, ijk: np.ndarray) -> bool:
        """Whether rounded (i, j, k) indices lie inside the voxel grid."""
        rounded = np.rint(np.asarray(ijk, dtype=float)).astype(int)
        return bool(np.all(rounded >= 0) and np.all(rounded < np.asarray(self.shape_ijk)))

    def bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest LPS coordinates (mm) of the voxel centres, each shape (3,)."""
        corners = np.array(np.meshgrid(*[[0, n - 1] for n in self.shape_ijk], indexing="ij")).reshape(3, -1).T
        world = self.index_to_world(corners)
        return world.min(axis=0), world.max(axis=0)

    def same_as(self, other: VolumeGeometry, *, atol_mm: float = 1e-4) -> bool:
        """Whether ``other`` is the same grid (shape, spacing, origin, direction)."""
        return (
            self.shape_ijk == other.shape_ijk
            and np.allclose(self.spacing_mm, other.spacing_mm, atol=atol_mm)
            and np.allclose(self.origin_mm, other.origin_mm, atol=atol_mm)
            and np.allclose(self.direction, other.direction, atol=1e-6)
        )


@dataclass(frozen=True, eq=False)
class Volume:
    """A scalar image in LPS millimetres.

    Attributes
    ----------
    array : ndarray, shape (nk, nj, ni)
        Voxel values; for CT, Hounsfield units after rescale.
    spacing_mm : tuple of 3 float
        Voxel size along i, j, k in mm.
    origin_mm : ndarray, shape (3,)
        LPS position (mm) of the centre of voxel (0, 0, 0).
    direction : ndarray, shape (3, 3)
        Columns are the LPS unit vectors of the i, j, k index axes.

    The geometry methods (``index_to_world``, ``world_to_index``, ``contains_index``, ``affine``,
    ``voxel_volume_mm3``, ``bounds_mm``) are those of :attr:`geometry`.
    """

    array: np.ndarray
    spacing_mm: tuple[float, float, float]
    origin_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    direction: np.ndarray = field(default_factory=lambda: np.eye(3))

    def __post_init__(self) -> None:
        if self.array.ndim != 3:
            raise InvalidInputError(f"a volume must be 3D, got an array of shape {self.array.shape}")
        nk, nj, ni = self.array.shape
        geometry = VolumeGeometry((ni, nj, nk), self.spacing_mm, self.origin_mm, self.direction)
        object.__setattr__(self, "geometry", geometry)
        object.__setattr__(self, "spacing_mm", geometry.spacing_mm)
        object.__setattr__(self, "origin_mm", geometry.origin_mm)
        object.__setattr__(self, "direction", geometry.direction)

    geometry: VolumeGeometry = field(init=False, repr=False)

    @property
    def shape_ijk(self) -> tuple[int, int, int]:
        return self.geometry.shape_ijk

    @property
    def voxel_volume_mm3(self) -> float:
        return self.geometry.voxel_volume_mm3

    @property
    def affine(self) -> np.ndarray:
        return self.geometry.affine

    def index_to_world(self, ijk: np.ndarray) -> np.ndarray:
        return self.geometry.index_to_world(ijk)

    def world_to_index(self, point_mm: np.ndarray) -> np.ndarray:
        return self.geometry.world_to_index(point_mm)

    def contains_index(self, ijk: np.ndarray) -> bool:
        return self.geometry.contains_index(ijk)

    def bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        return self.geometry.bounds_mm()

    def with_array(self, array: np.ndarray) -> Volume:
        """A volume with the same geometry and another array of the same shape."""
        if array.shape != self.array.shape:
            raise InvalidInputError(f"array shape {array.shape} differs from {self.array.shape}")
        return type(self)(array, self.spacing_mm, self.origin_mm.copy(), self.direction.copy())

    def same_geometry(self, other: Volume, *, atol_mm: float = 1e-4) -> bool:
        """Whether ``other`` has the same grid (shape, spacing, origin, direction)."""
        return self.geometry.same_as(other.geometry, atol_mm=atol_mm)


@dataclass(frozen=True, eq=False)
class LabelMap(Volume):
    """A segmentation on a voxel grid: 0 is background, positive integers are structures.

    ``array`` is ``uint8``, shape (nk, nj, ni), with the geometry conventions of :class:`Volume`.
    """

    def __post_init__(self) -> None:
        super().__post_init__()
        if not np.issubdtype(self.array.dtype, np.integer) and self.array.dtype != bool:
            raise InvalidInputError(f"a label map must hold integers, got {self.array.dtype}")
        if self.array.dtype != np.uint8:
            if self.array.size and (self.array.min() < 0 or self.array.max() > 255):
                raise InvalidInputError("label values must lie in 0..255")
            object.__setattr__(self, "array", self.array.astype(np.uint8))

    @property
    def foreground_volume_mm3(self) -> float:
        """Volume of all non-zero voxels in mm³."""
        return float(np.count_nonzero(self.array)) * self.voxel_volume_mm3
