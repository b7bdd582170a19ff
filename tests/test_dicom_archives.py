"""DICOM ingest of real-archive material: compressed transfer syntaxes, enhanced multi-frame CT,
pydicom's bundled CT test files, and series with missing slices (resampling)."""

from __future__ import annotations

import io as _io
import shutil
import warnings
from pathlib import Path

import numpy as np
import pydicom
import pydicom.data
import pytest
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.encaps import encapsulate
from pydicom.sequence import Sequence
from pydicom.uid import (
    EnhancedCTImageStorage,
    ExplicitVRLittleEndian,
    JPEG2000Lossless,
    JPEGBaseline8Bit,
    JPEGLSLossless,
    RLELossless,
    generate_uid,
)

from ivccommon.errors import ImageReadError
from ivccommon.imaging.io import (
    SliceResampledWarning,
    probe_volume,
    read_dicom_series,
    read_k_slice,
    read_volume,
    write_dicom_series,
)
from ivccommon.imaging.volume import Volume

SECRET_NAME = "SECRET^NAME"
SECRET_ID = "SECRETID42"
TEST_FILES = Path(pydicom.data.__file__).parent / "test_files"


def _volume(shape=(6, 9, 11), seed=0, spacing=(0.7, 0.8, 2.5), direction=None) -> Volume:
    rng = np.random.default_rng(seed)
    array = rng.integers(-1000, 2000, size=shape).astype(np.int16)
    return Volume(array, spacing, np.array([-100.0, 20.0, 300.0]), direction if direction is not None else np.eye(3))


def _read_error(func, *args, **kwargs) -> str:
    with pytest.raises(ImageReadError) as info:
        func(*args, **kwargs)
    message = str(info.value)
    assert "SECRET" not in message.upper()
    return message


# --------------------------------------------------------------------------------------------
# Compressed transfer syntaxes
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("syntax", [RLELossless, JPEGLSLossless, JPEG2000Lossless], ids=lambda u: u.name)
def test_lossless_compressed_series_gives_same_hu(tmp_path, syntax):
    volume = _volume(shape=(6, 36, 40))  # OpenJPEG's default 6 resolutions need at least 32 x 32
    files = write_dicom_series(volume, tmp_path / "series", patient_name=SECRET_NAME, patient_id=SECRET_ID)
    for path in files:
        ds = pydicom.dcmread(path)
        ds.compress(syntax)
        ds.save_as(path, enforce_file_format=True)
    assert pydicom.dcmread(files[0]).file_meta.TransferSyntaxUID == syntax
    back = read_volume(tmp_path / "series")
    np.testing.assert_array_equal(back.array, volume.array)
    np.testing.assert_allclose(back.spacing_mm, volume.spacing_mm, atol=1e-4)
    assert probe_volume(tmp_path / "series").shape_ijk == (40, 36, 6)
    np.testing.assert_array_equal(read_k_slice(tmp_path / "series", 2), volume.array[2])


def test_jpeg_baseline_series_decodes_within_tolerance(tmp_path):
    from PIL import Image

    directory = tmp_path / "series"
    directory.mkdir()
    series, study, frame_uid = generate_uid(), generate_uid(), generate_uid()
    rng = np.random.default_rng(5)
    smooth = np.linspace(0, 200, 32)[None, :] + np.linspace(0, 40, 24)[:, None]
    planes = []
    for k in range(4):
        stored = np.clip(smooth + 5 * k + rng.normal(0, 1, smooth.shape), 0, 255).astype(np.uint8)
        planes.append(stored)
        buffer = _io.BytesIO()
        Image.fromarray(stored, mode="L").save(buffer, format="JPEG", quality=95)
        ds = _classic_header(series, study, frame_uid, rows=24, columns=32, z=10.0 + 2.0 * k)
        ds.file_meta.TransferSyntaxUID = JPEGBaseline8Bit
        ds.BitsAllocated = ds.BitsStored = 8
        ds.HighBit = 7
        ds.RescaleSlope, ds.RescaleIntercept = "8", "-1024"
        ds.PixelData = encapsulate([buffer.getvalue()])
        ds["PixelData"].VR = "OB"
        ds.save_as(directory / f"im{k}.dcm", enforce_file_format=True)
    back = read_volume(directory)
    expected = np.stack(planes).astype(float) * 8 - 1024
    assert back.array.shape == expected.shape
    assert np.abs(back.array.astype(float) - expected).max() <= 8 * 6  # lossy: a few stored units
    assert back.spacing_mm[2] == pytest.approx(2.0)


def _classic_header(series, study, frame_uid, *, rows, columns, z) -> Dataset:
    from pydicom.uid import CTImageStorage

    sop = generate_uid()
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.MediaStorageSOPClassUID = CTImageStorage
    ds.file_meta.MediaStorageSOPInstanceUID = sop
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, sop
    ds.Modality = "CT"
    ds.PatientName, ds.PatientID = SECRET_NAME, SECRET_ID
    ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study, series, frame_uid
    ds.ImageType = ["ORIGINAL", "PRIMARY", "AXIAL"]
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.Rows, ds.Columns = rows, columns
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.PixelSpacing = ["0.5", "0.6"]
    ds.ImageOrientationPatient = ["1", "0", "0", "0", "1", "0"]
    ds.ImagePositionPatient = ["-10", "-20", f"{z:g}"]
    return ds


# --------------------------------------------------------------------------------------------
# Enhanced multi-frame CT
# --------------------------------------------------------------------------------------------


def _enhanced_ct(path: Path, volume: Volume, *, order=None, per_frame_rescale=False, shared_geometry=True,
                 syntax=None, localizer_frame=None) -> Path:
    """An Enhanced CT Image Storage file of ``volume`` (HU), frames in ``order`` (default k order)."""
    nk, rows, columns = volume.array.shape
    order = list(range(nk)) if order is None else list(order)
    stored = (volume.array.astype(np.int32) + 1024).astype(np.uint16)
    sop = generate_uid()
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.MediaStorageSOPClassUID = EnhancedCTImageStorage
    ds.file_meta.MediaStorageSOPInstanceUID = sop
    ds.file_meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds.SOPClassUID, ds.SOPInstanceUID = EnhancedCTImageStorage, sop
    ds.Modality = "CT"
    ds.PatientName, ds.PatientID = SECRET_NAME, SECRET_ID
    ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = generate_uid(), generate_uid(), generate_uid()
    ds.ImageType = ["ORIGINAL", "PRIMARY", "AXIAL", "NONE"]
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.Rows, ds.Columns = rows, columns
    ds.NumberOfFrames = len(order)
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    direction = volume.direction
    iop = [f"{v:.10g}" for v in (*direction[:, 0], *direction[:, 1])]
    di, dj, _ = volume.spacing_mm

    def item(**elements) -> Dataset:
        d = Dataset()
        for key, value in elements.items():
            setattr(d, key, value)
        return d

    shared = Dataset()
    if shared_geometry:
        shared.PlaneOrientationSequence = Sequence([item(ImageOrientationPatient=iop)])
        shared.PixelMeasuresSequence = Sequence([item(PixelSpacing=[f"{dj:g}", f"{di:g}"],
                                                      SliceThickness=f"{volume.spacing_mm[2]:g}")])
    if not per_frame_rescale:
        shared.PixelValueTransformationSequence = Sequence([item(RescaleSlope="1", RescaleIntercept="-1024",
                                                                 RescaleType="HU")])
    ds.SharedFunctionalGroupsSequence = Sequence([shared])
    frames, pixels = [], []
    for n, k in enumerate(order):
        groups = Dataset()
        position = volume.index_to_world(np.array([0.0, 0.0, float(k)]))
        groups.PlanePositionSequence = Sequence([item(ImagePositionPatient=[f"{v:.10g}" for v in position])])
        if not shared_geometry:
            groups.PlaneOrientationSequence = Sequence([item(ImageOrientationPatient=iop)])
            groups.PixelMeasuresSequence = Sequence([item(PixelSpacing=[f"{dj:g}", f"{di:g}"])])
        plane = stored[k]
        if per_frame_rescale:  # stored = (HU + 1024) / 2 + k would lose data; use slope 1, varying intercept
            intercept = -1024 - 10 * k
            plane = (volume.array[k].astype(np.int32) - intercept).astype(np.uint16)
            groups.PixelValueTransformationSequence = Sequence([item(RescaleSlope="1",
                                                                     RescaleIntercept=str(intercept))])
        frame_type = ["ORIGINAL", "PRIMARY", "LOCALIZER" if n == localizer_frame else "AXIAL", "NONE"]
        groups.CTImageFrameTypeSequence = Sequence([item(FrameType=frame_type)])
        frames.append(groups)
        pixels.append(plane)
    ds.PerFrameFunctionalGroupsSequence = Sequence(frames)
    ds.PixelData = np.ascontiguousarray(np.stack(pixels), dtype="<u2").tobytes()
    if syntax is not None:
        ds.compress(syntax)
    ds.save_as(path, enforce_file_format=True)
    return path


def test_enhanced_ct_reads_like_a_classic_series(tmp_path):
    oblique = np.linalg.qr(np.array([[0.9, -0.3, 0.1], [0.3, 0.9, 0.2], [-0.1, -0.2, 1.0]]))[0]
    oblique = oblique * np.sign(np.linalg.det(oblique))
    volume = _volume(direction=oblique)
    (tmp_path / "enh").mkdir()
    _enhanced_ct(tmp_path / "enh" / "ct.dcm", volume, order=[3, 0, 5, 1, 4, 2])  # shuffled frames
    back = read_volume(tmp_path / "enh")
    np.testing.assert_array_equal(back.array, volume.array)
    np.testing.assert_allclose(back.spacing_mm, volume.spacing_mm, atol=1e-4)
    np.testing.assert_allclose(back.origin_mm, volume.origin_mm, atol=1e-4)
    np.testing.assert_allclose(back.direction, volume.direction, atol=1e-6)
    geometry = probe_volume(tmp_path / "enh")
    assert geometry.shape_ijk == (11, 9, 6)
    for k in (0, 3, 5):  # one frame decoded from the multi-frame file
        np.testing.assert_array_equal(read_k_slice(tmp_path / "enh", k), volume.array[k])


def test_enhanced_ct_per_frame_rescale_and_geometry(tmp_path):
    volume = _volume(seed=3)
    (tmp_path / "enh").mkdir()
    _enhanced_ct(tmp_path / "enh" / "ct.dcm", volume, per_frame_rescale=True, shared_geometry=False)
    np.testing.assert_array_equal(read_volume(tmp_path / "enh").array, volume.array)


def test_enhanced_ct_compressed(tmp_path):
    volume = _volume(seed=4, shape=(5, 32, 34))
    (tmp_path / "enh").mkdir()
    _enhanced_ct(tmp_path / "enh" / "ct.dcm", volume, syntax=JPEG2000Lossless)
    np.testing.assert_array_equal(read_volume(tmp_path / "enh").array, volume.array)
    np.testing.assert_array_equal(read_k_slice(tmp_path / "enh", 4), volume.array[4])


def test_enhanced_ct_localizer_frame_is_ignored(tmp_path):
    volume = _volume(seed=6, shape=(5, 6, 7))
    full = Volume(np.concatenate([volume.array, volume.array[:1]]), volume.spacing_mm, volume.origin_mm,
                  volume.direction)
    (tmp_path / "enh").mkdir()
    # The last frame is flagged LOCALIZER (here it duplicates slice 0's position, so it must be dropped).
    _enhanced_ct(tmp_path / "enh" / "ct.dcm", full, order=[0, 1, 2, 3, 4, 0], localizer_frame=5)
    np.testing.assert_array_equal(read_volume(tmp_path / "enh").array, volume.array)


def test_enhanced_ct_missing_frame_and_duplicates_are_refused(tmp_path):
    volume = _volume(seed=7)
    (tmp_path / "gap").mkdir()
    _enhanced_ct(tmp_path / "gap" / "ct.dcm", volume, order=[0, 1, 3, 4, 5])
    message = _read_error(read_volume, tmp_path / "gap")
    assert "missing or unevenly spaced" in message and "frame" in message
    (tmp_path / "dup").mkdir()
    _enhanced_ct(tmp_path / "dup" / "ct.dcm", volume, order=[0, 1, 2, 2, 3])
    assert "duplicate" in _read_error(read_volume, tmp_path / "dup")


def test_enhanced_ct_without_plane_position_is_refused(tmp_path):
    volume = _volume(seed=8)
    (tmp_path / "enh").mkdir()
    path = _enhanced_ct(tmp_path / "enh" / "ct.dcm", volume)
    ds = pydicom.dcmread(path)
    del ds.PerFrameFunctionalGroupsSequence[2].PlanePositionSequence
    ds.save_as(path)
    message = _read_error(read_volume, tmp_path / "enh")
    assert "PlanePositionSequence" in message and "frame 3" in message


def test_multiframe_without_functional_groups_is_refused(tmp_path):
    volume = _volume(seed=9)
    files = write_dicom_series(volume, tmp_path / "series")
    ds = pydicom.dcmread(files[0])
    ds.NumberOfFrames = 2
    ds.PixelData = ds.PixelData * 2
    for path in files[1:]:
        path.unlink()
    ds.save_as(files[0])
    assert "per-frame functional groups" in _read_error(read_volume, tmp_path / "series")


def test_single_frame_enhanced_is_a_single_slice(tmp_path):
    volume = _volume(seed=10, shape=(1, 5, 6))
    (tmp_path / "enh").mkdir()
    _enhanced_ct(tmp_path / "enh" / "ct.dcm", volume)
    assert "single slice" in _read_error(read_volume, tmp_path / "enh")


# --------------------------------------------------------------------------------------------
# Missing / uneven slices
# --------------------------------------------------------------------------------------------


def test_missing_slice_refused_by_default_and_resampled_on_request(tmp_path):
    rng = np.random.default_rng(11)
    ramp = np.arange(8, dtype=np.int16)[:, None, None] * 100 + rng.integers(-5, 5, (1, 6, 7)).astype(np.int16)
    volume = Volume(ramp, (0.7, 0.8, 2.5), np.array([1.0, 2.0, 3.0]))
    files = write_dicom_series(volume, tmp_path / "series")
    files[3].unlink()
    message = _read_error(read_volume, tmp_path / "series")
    assert "missing or unevenly spaced" in message and "resample_uneven" in message
    with pytest.warns(SliceResampledWarning, match="linear interpolation"):
        back = read_volume(tmp_path / "series", resample_uneven=True)
    assert back.array.shape == volume.array.shape
    assert back.spacing_mm[2] == pytest.approx(2.5)
    np.testing.assert_allclose(back.origin_mm, volume.origin_mm, atol=1e-4)
    kept = [0, 1, 2, 4, 5, 6, 7]
    np.testing.assert_array_equal(back.array[kept], volume.array[kept])
    # A linear ramp is reproduced by linear interpolation (up to rounding).
    expected = (volume.array[2].astype(float) + volume.array[4]) / 2
    assert np.abs(back.array[3] - expected).max() <= 0.5
    assert probe_volume(tmp_path / "series", resample_uneven=True).shape_ijk == (7, 6, 8)


def test_resample_keeps_acquisition_order_against_normal(tmp_path):
    flipped = np.diag([1.0, 1.0, -1.0])
    volume = _volume(seed=12, direction=flipped, shape=(7, 5, 6))
    files = write_dicom_series(volume, tmp_path / "series")
    files[5].unlink()
    with pytest.warns(SliceResampledWarning):
        back = read_dicom_series(tmp_path / "series", resample_uneven=True)
    np.testing.assert_allclose(back.direction, flipped, atol=1e-6)
    np.testing.assert_array_equal(back.array[[0, 1, 2, 3, 4, 6]], volume.array[[0, 1, 2, 3, 4, 6]])


def test_resample_refuses_a_huge_gap(tmp_path):
    volume = _volume(seed=13, shape=(9, 5, 6))
    files = write_dicom_series(volume, tmp_path / "series")
    for path in files[2:6]:
        path.unlink()
    message = _read_error(read_volume, tmp_path / "series", resample_uneven=True)
    assert "too large to fill" in message


def test_even_series_is_not_resampled(tmp_path):
    volume = _volume(seed=14)
    write_dicom_series(volume, tmp_path / "series")
    with warnings.catch_warnings():
        warnings.simplefilter("error", SliceResampledWarning)
        back = read_volume(tmp_path / "series", resample_uneven=True)
    np.testing.assert_array_equal(back.array, volume.array)


# --------------------------------------------------------------------------------------------
# pydicom's bundled CT test files
# --------------------------------------------------------------------------------------------


def _bundled(relative: str) -> Path:
    path = TEST_FILES / relative
    if not path.exists():  # some test files come from the pydicom-data download: never fetched here
        pytest.skip(f"{relative} is not available locally")
    return path


def _bundled_ct_files() -> list[Path]:
    found = []
    if not TEST_FILES.is_dir():
        return found
    for path in sorted(TEST_FILES.rglob("*")):
        if not path.is_file() or path.name.upper() == "DICOMDIR":
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                ds = pydicom.dcmread(path, stop_before_pixels=True)
        except Exception:
            continue
        if ds.get("Modality") == "CT" and "Rows" in ds:
            found.append(path)
    return found


BUNDLED_CT = _bundled_ct_files()


@pytest.mark.parametrize("series", ["dicomdirtests/98892001/CT5N"])
def test_bundled_ct_series_loads(tmp_path, series):
    source = _bundled(series)
    target = tmp_path / "series"
    shutil.copytree(source, target)
    volume = read_volume(target)
    assert volume.array.shape == (5, 16, 16)
    assert volume.spacing_mm[2] == pytest.approx(2.5, abs=1e-3)
    assert volume.array.dtype in (np.int16, np.float32)


def test_bundled_ct_series_with_a_gap_is_refused_even_with_resampling(tmp_path):
    target = tmp_path / "series"
    shutil.copytree(_bundled("dicomdirtests/77654033/CT2"), target)
    assert "missing or unevenly spaced" in _read_error(read_volume, target)
    assert "too large to fill" in _read_error(read_volume, target, resample_uneven=True)


def test_bundled_localizer_only_series_is_refused(tmp_path):
    target = tmp_path / "series"
    shutil.copytree(_bundled("dicomdirtests/98892001/CT2N"), target)
    assert "localizers" in _read_error(read_volume, target)


@pytest.mark.skipif(not BUNDLED_CT, reason="pydicom's test files are not installed")
@pytest.mark.parametrize("path", BUNDLED_CT, ids=lambda p: str(p.relative_to(TEST_FILES)))
def test_every_bundled_ct_file_loads_or_is_refused_clearly(tmp_path, path):
    """Each bundled CT file on its own: a multi-frame CT must load; a single slice gives the clear
    "single slice" refusal and a localizer the "only localizers" one (never a crash)."""
    (tmp_path / "one").mkdir()
    shutil.copy(path, tmp_path / "one" / path.name)
    ds = pydicom.dcmread(path, stop_before_pixels=True)
    frames = int(ds.get("NumberOfFrames", 1) or 1)
    if "LOCALIZER" in [str(v).upper() for v in ds.get("ImageType", [])]:
        assert "localizers" in _read_error(read_volume, tmp_path / "one")
    elif frames > 1:
        volume = read_volume(tmp_path / "one")
        assert volume.array.shape[0] == frames
    else:
        assert "single slice" in _read_error(read_volume, tmp_path / "one")


@pytest.mark.parametrize("name", ["CT_small.dcm", "693_J2KI.dcm", "J2K_pixelrep_mismatch.dcm"])
def test_bundled_single_ct_slices_decode(name):
    """The pixel data of the bundled single CT slices (JPEG 2000 among them) decode with the plugins."""
    ds = pydicom.dcmread(_bundled(name))
    assert ds.pixel_array.shape == (int(ds.Rows), int(ds.Columns))


def test_bundled_single_slice_stacked_into_a_series(tmp_path):
    """CT_small.dcm copied to three positions forms a volume (the pixel path works end to end)."""
    source = pydicom.dcmread(_bundled("CT_small.dcm"))
    series = tmp_path / "series"
    series.mkdir()
    normal = np.cross(np.asarray(source.ImageOrientationPatient[:3], float),
                      np.asarray(source.ImageOrientationPatient[3:], float))
    for k in range(3):
        ds = pydicom.dcmread(_bundled("CT_small.dcm"))
        ds.ImagePositionPatient = [f"{v:.6f}" for v in np.asarray(source.ImagePositionPatient, float) + 3 * k * normal]
        ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID = generate_uid()
        ds.InstanceNumber = k + 1
        ds.save_as(series / f"ct{k}.dcm")
    volume = read_volume(series)
    assert volume.array.shape == (3, 128, 128)
    assert volume.spacing_mm[2] == pytest.approx(3.0, abs=1e-3)
    expected = source.pixel_array.astype(float) * float(source.RescaleSlope) + float(source.RescaleIntercept)
    np.testing.assert_allclose(volume.array[1], expected)
