"""Small analytic volumes with known answers, for unit tests."""

from __future__ import annotations

import numpy as np

from ivccommon.imaging.volume import Volume


def tube_volume(*, radius_mm: float = 6.0, spacing=(0.8, 0.8, 1.5), shape_kji=(30, 40, 40), noise_hu: float = 15.0,
                seed: int = 0) -> tuple[Volume, np.ndarray]:
    """A bright (180 HU) vertical tube in 40 HU tissue, with Gaussian noise; returns (volume, truth mask)."""
    rng = np.random.default_rng(seed)
    nk, nj, ni = shape_kji
    k, j, i = np.meshgrid(np.arange(nk), np.arange(nj), np.arange(ni), indexing="ij")
    x = (i - (ni - 1) / 2) * spacing[0]
    y = (j - (nj - 1) / 2) * spacing[1]
    inside = x**2 + y**2 <= radius_mm**2
    array = np.where(inside, 180.0, 40.0) + rng.normal(0, noise_hu, inside.shape)
    origin = np.array([-(ni - 1) / 2 * spacing[0], -(nj - 1) / 2 * spacing[1], 0.0])
    return Volume(array.astype(np.int16), spacing, origin), inside


def write_tube_dicom(directory, **kwargs) -> list:
    """A small tube CT written as a DICOM series; returns the slice paths."""
    from ivccommon.imaging.io import write_dicom_series

    volume, _ = tube_volume(**kwargs)
    return write_dicom_series(volume, directory)
