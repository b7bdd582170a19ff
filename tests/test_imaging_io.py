"""Tests of ivccommon.imaging.io: NRRD, NIfTI and DICOM series reading and writing."""

from __future__ import annotations

import shutil
from pathlib import Path

import nibabel as nib
import nrrd
import numpy as np
import pydicom
import pytest
from pydicom.uid import CTImageStorage, generate_uid

from ivccommon.errors import ImageReadError, InvalidInputError
from ivccommon.imaging import io
from ivccommon.imaging.io import (
    read_dicom_series,
    read_label_map,
    read_volume,
    write_dicom_series,
    write_volume,
)
from ivccommon.imaging.volume import LabelMap, Volume

SECRET_NAME = "SECRET^NAME"
SECRET_ID = "SECRETID42"
NI, NJ, NK = 12, 10, 8


def _rotation(axis, degrees: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    axis /= np.linalg.norm(axis)
    angle = np.radians(degrees)
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


OBLIQUE = _rotation([0, 0, 1], 25.0) @ _rotation([1, 0, 0], 15.0)  # k = cross(i, j), det +1
FLIPPED = OBLIQUE @ np.diag([1.0, 1.0, -1.0])  # k = -cross(i, j), det -1


def _hu_volume(direction=OBLIQUE, *, shape=(NK, NJ, NI), seed=0, dtype=np.int16,
               spacing=(0.7, 0.8, 2.5), origin=(-120.5, 33.25, 410.0)) -> Volume:
    rng = np.random.default_rng(seed)
    array = rng.integers(-1000, 2000, size=shape).astype(dtype)
    return Volume(array, spacing, np.asarray(origin), direction)


def _write_series(directory: Path, volume: Volume | None = None, **kwargs) -> list[Path]:
    kwargs.setdefault("patient_name", SECRET_NAME)
    kwargs.setdefault("patient_id", SECRET_ID)
    return write_dicom_series(volume if volume is not None else _hu_volume(), directory, **kwargs)


def _read_error(func, *args, **kwargs) -> str:
    with pytest.raises(ImageReadError) as info:
        func(*args, **kwargs)
    message = str(info.value)
    assert "SECRET" not in message.upper()
    assert SECRET_ID not in message
    return message


def _assert_same_geometry(a: Volume, b: Volume, *, atol_mm: float = 1e-4) -> None:
    assert a.array.shape == b.array.shape
    np.testing.assert_allclose(a.spacing_mm, b.spacing_mm, atol=atol_mm)
    np.testing.assert_allclose(a.origin_mm, b.origin_mm, atol=atol_mm)
    np.testing.assert_allclose(a.direction, b.direction, atol=1e-6)
    corner = np.array([NI - 1, 3, NK - 2])
    np.testing.assert_allclose(a.index_to_world(corner), b.index_to_world(corner), atol=atol_mm)


# --------------------------------------------------------------------------------------------
# NRRD
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.float32, np.int16])
def test_nrrd_round_trip(tmp_path, dtype):
    direction = _rotation([1, 2, 3], 20.0)
    volume = _hu_volume(direction, dtype=dtype)
    if dtype == np.float32:
        volume = volume.with_array(volume.array + np.float32(0.25))
    path = write_volume(volume, tmp_path / "ct.nrrd")
    assert path == tmp_path / "ct.nrrd"
    header = nrrd.read_header(str(path))
    assert header["space"] == "left-posterior-superior"
    assert header["encoding"] == "gzip"
    back = read_volume(path)
    assert back.array.dtype == dtype
    np.testing.assert_array_equal(back.array, volume.array)
    _assert_same_geometry(back, volume, atol_mm=1e-9)
    assert [p.name for p in tmp_path.iterdir()] == ["ct.nrrd"]  # no temporary left behind


def test_nrrd_label_map_round_trip(tmp_path):
    labels = np.zeros((NK, NJ, NI), dtype=np.int32)
    labels[2:5, 3:7, 4:9] = 1
    labels[0, 0, 0] = 255
    label_map = LabelMap(labels, (1.0, 1.0, 2.0), np.array([1.0, 2.0, 3.0]), _rotation([0, 1, 0], 20.0))
    path = write_volume(label_map, tmp_path / "seg.nrrd")
    assert nrrd.read_header(str(path))["type"] in ("uint8", "unsigned char")
    back = read_label_map(path)
    assert isinstance(back, LabelMap)
    assert back.array.dtype == np.uint8
    np.testing.assert_array_equal(back.array, labels)
    _assert_same_geometry(back, label_map, atol_mm=1e-9)


def test_nrrd_ras_space_is_converted_to_lps(tmp_path):
    volume = _hu_volume(_rotation([0, 0, 1], 30.0))
    flip = np.array([-1.0, -1.0, 1.0])
    header = {
        "space": "right-anterior-superior",
        "space directions": flip[None, :] * (volume.direction * np.asarray(volume.spacing_mm)).T,
        "space origin": flip * volume.origin_mm,
    }
    nrrd.write(str(tmp_path / "ras.nrrd"), volume.array, header, index_order="C")
    back = read_volume(tmp_path / "ras.nrrd")
    np.testing.assert_array_equal(back.array, volume.array)
    _assert_same_geometry(back, volume, atol_mm=1e-9)


def test_nrrd_space_dimension_without_space_is_lps(tmp_path):
    volume = _hu_volume(np.eye(3))
    header = {
        "space dimension": 3,
        "space directions": (volume.direction * np.asarray(volume.spacing_mm)).T,
        "space origin": volume.origin_mm,
    }
    nrrd.write(str(tmp_path / "plain.nrrd"), volume.array, header, index_order="C")
    _assert_same_geometry(read_volume(tmp_path / "plain.nrrd"), volume, atol_mm=1e-9)


def test_nrrd_4d_is_rejected(tmp_path):
    data = np.zeros((2, 4, 5, 6), dtype=np.int16)  # (t, k, j, i)
    header = {"space": "left-posterior-superior", "kinds": ["list", "domain", "domain", "domain"],
              "space directions": np.array([[np.nan] * 3, [1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])}
    nrrd.write(str(tmp_path / "four.nrrd"), data, header, index_order="C")
    assert "4D" in _read_error(read_volume, tmp_path / "four.nrrd")


def test_nhdr_data_file_outside_directory_is_rejected(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "evil.nhdr").write_text(
        "NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nspace: left-posterior-superior\n"
        "space directions: (1,0,0) (0,1,0) (0,0,1)\nencoding: raw\ndata file: ../../etc/passwd\n\n"
    )
    assert "outside" in _read_error(read_volume, tmp_path / "evil.nhdr")


# --------------------------------------------------------------------------------------------
# NIfTI
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".nii.gz", ".nii"])
def test_nifti_round_trip_keeps_lps(tmp_path, suffix):
    volume = _hu_volume(_rotation([3, -1, 2], 20.0))
    path = write_volume(volume, tmp_path / f"ct{suffix}")
    back = read_volume(path)
    assert back.array.dtype == np.int16
    np.testing.assert_array_equal(back.array, volume.array)
    _assert_same_geometry(back, volume, atol_mm=1e-4)
    # The NIfTI file itself is RAS: its affine maps voxel (0,0,0) to (-x, -y, z) of LPS.
    image = nib.load(str(path))
    np.testing.assert_allclose(image.affine[:3, 3], volume.origin_mm * [-1, -1, 1], atol=1e-4)
    assert image.shape == (NI, NJ, NK)
    assert [p.name for p in tmp_path.iterdir()] == [f"ct{suffix}"]


def test_nifti_scaling_is_applied(tmp_path):
    raw = np.arange(NI * NJ * NK, dtype=np.int16).reshape(NI, NJ, NK)
    image = nib.Nifti1Image(raw, np.diag([-0.5, -0.5, 2.0, 1.0]), dtype=np.int16)
    image.header.set_slope_inter(2.0, -1000.0)
    nib.save(image, str(tmp_path / "scaled.nii.gz"))
    back = read_volume(tmp_path / "scaled.nii.gz")
    assert back.array.dtype == np.float32
    np.testing.assert_allclose(back.array, np.transpose(raw, (2, 1, 0)) * 2.0 - 1000.0)
    np.testing.assert_allclose(back.direction, np.eye(3), atol=1e-9)  # RAS (-,-,+) is LPS (+,+,+)
    assert back.spacing_mm == (0.5, 0.5, 2.0)


def test_nifti_label_map_round_trip(tmp_path):
    labels = np.zeros((NK, NJ, NI), dtype=np.uint8)
    labels[3, 4, 5] = 7
    path = write_volume(LabelMap(labels, (1.0, 2.0, 3.0)), tmp_path / "seg.nii.gz")
    back = read_label_map(path)
    np.testing.assert_array_equal(back.array, labels)


def test_label_map_rejects_bad_values(tmp_path):
    floats = _hu_volume(np.eye(3), dtype=np.float32)
    write_volume(floats.with_array(np.full(floats.array.shape, 0.5, np.float32)), tmp_path / "half.nrrd")
    assert "non-integer" in _read_error(read_label_map, tmp_path / "half.nrrd")
    write_volume(floats.with_array(np.full(floats.array.shape, 300, np.int16)), tmp_path / "big.nrrd")
    assert "0..255" in _read_error(read_label_map, tmp_path / "big.nrrd")


# --------------------------------------------------------------------------------------------
# write_volume
# --------------------------------------------------------------------------------------------


def test_write_volume_rejects_unknown_suffix(tmp_path):
    with pytest.raises(InvalidInputError):
        write_volume(_hu_volume(), tmp_path / "ct.mha")


def test_write_volume_is_atomic(tmp_path, monkeypatch):
    target = tmp_path / "ct.nrrd"
    write_volume(_hu_volume(seed=1), target)
    before = target.read_bytes()

    def failing_write(filename, *args, **kwargs):
        Path(filename).write_bytes(b"NRRD0005\npartial")
        raise OSError("disk full")

    monkeypatch.setattr(io.nrrd, "write", failing_write)
    with pytest.raises(OSError):
        write_volume(_hu_volume(seed=2), target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["ct.nrrd"]


# --------------------------------------------------------------------------------------------
# DICOM: round trips
# --------------------------------------------------------------------------------------------


def test_dicom_round_trip_oblique(tmp_path):
    volume = _hu_volume(OBLIQUE)
    files = _write_series(tmp_path / "series", volume)
    assert [f.name for f in files] == [f"slice_{k:04d}.dcm" for k in range(NK)]
    ds = pydicom.dcmread(files[0], force=False)
    assert ds.SOPClassUID == CTImageStorage
    assert ds.file_meta.TransferSyntaxUID == pydicom.uid.ExplicitVRLittleEndian
    assert ds.Modality == "CT" and ds.BitsAllocated == 16 and ds.PixelRepresentation == 0
    assert float(ds.RescaleIntercept) == -1024 and float(ds.RescaleSlope) == 1
    for keyword in ("ImagePositionPatient", "ImageOrientationPatient", "PixelSpacing"):
        assert all(len(str(v)) <= 16 for v in ds[keyword].value)
    assert ds.InstanceNumber == 1

    back = read_dicom_series(tmp_path / "series")
    assert back.array.dtype == np.int16
    np.testing.assert_array_equal(back.array, volume.array)
    _assert_same_geometry(back, volume, atol_mm=1e-4)
    assert read_volume(tmp_path / "series").same_geometry(volume)


def test_dicom_round_trip_k_against_normal(tmp_path):
    volume = _hu_volume(FLIPPED, seed=3)
    assert np.linalg.det(volume.direction) < 0
    _write_series(tmp_path / "series", volume)
    back = read_dicom_series(tmp_path / "series")
    np.testing.assert_array_equal(back.array, volume.array)
    _assert_same_geometry(back, volume, atol_mm=1e-4)


def test_dicom_without_ordered_instance_numbers_still_places_voxels(tmp_path):
    volume = _hu_volume(FLIPPED, seed=4)
    files = _write_series(tmp_path / "series", volume)
    for number, path in zip([5, 2, 8, 1, 7, 3, 6, 4], files, strict=True):
        ds = pydicom.dcmread(path)
        ds.InstanceNumber = number
        ds.save_as(path)
    back = read_dicom_series(tmp_path / "series")
    # Ordered along +normal now: k reversed, but every voxel keeps its world position and value.
    np.testing.assert_allclose(back.direction[:, 2], -volume.direction[:, 2], atol=1e-6)
    np.testing.assert_array_equal(back.array, volume.array[::-1])
    ijk = np.array([4.0, 7.0, 2.0])
    world = volume.index_to_world(ijk)
    np.testing.assert_allclose(back.world_to_index(world), [4.0, 7.0, NK - 1 - 2.0], atol=1e-4)


def test_dicom_float_hu_within_one(tmp_path):
    volume = _hu_volume(OBLIQUE, dtype=np.float32)
    volume = volume.with_array(volume.array + np.float32(0.3))
    _write_series(tmp_path / "series", volume)
    back = read_dicom_series(tmp_path / "series")
    assert back.array.dtype == np.int16
    assert np.abs(back.array.astype(float) - volume.array).max() <= 1.0


def test_dicom_write_is_atomic_and_refuses_non_empty(tmp_path, monkeypatch):
    original = pydicom.dataset.Dataset.save_as
    calls = {"n": 0}

    def failing_save(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return original(self, *args, **kwargs)

    monkeypatch.setattr(pydicom.dataset.Dataset, "save_as", failing_save)
    with pytest.raises(OSError):
        _write_series(tmp_path / "series")
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()

    _write_series(tmp_path / "series")
    with pytest.raises(InvalidInputError):
        _write_series(tmp_path / "series")


def test_dicom_names_shuffled_still_spatial_order(tmp_path):
    volume = _hu_volume(OBLIQUE, seed=5)
    files = _write_series(tmp_path / "series", volume)
    rng = np.random.default_rng(0)
    permutation = rng.permutation(NK)
    assert not np.array_equal(permutation, np.arange(NK))
    staged = [path.rename(path.with_name(f"tmp_{index}")) for index, path in enumerate(files)]
    for path, new_index in zip(staged, permutation, strict=True):
        path.rename(path.with_name(f"IM{new_index:03d}"))
    back = read_dicom_series(tmp_path / "series")
    np.testing.assert_array_equal(back.array, volume.array)
    _assert_same_geometry(back, volume)


def test_dicom_subdirectory_and_dicomdir_and_hidden_files(tmp_path):
    volume = _hu_volume(seed=6)
    (tmp_path / "export").mkdir()
    _write_series(tmp_path / "export" / "SE0001", volume)
    (tmp_path / "export" / "DICOMDIR").write_bytes(b"not really a dicomdir")
    (tmp_path / "export" / ".DS_Store").write_bytes(b"\x00\x01junk")
    back = read_volume(tmp_path / "export")
    np.testing.assert_array_equal(back.array, volume.array)


def test_dicom_localizer_is_ignored(tmp_path):
    volume = _hu_volume(seed=7)
    files = _write_series(tmp_path / "series", volume)
    scout = pydicom.dcmread(files[2])
    scout.ImageType = ["ORIGINAL", "PRIMARY", "LOCALIZER"]
    scout.SOPInstanceUID = scout.file_meta.MediaStorageSOPInstanceUID = generate_uid()
    scout.ImageOrientationPatient = [1, 0, 0, 0, 0, -1]
    scout.ImagePositionPatient = [-250, 0, 250]
    scout.Rows, scout.Columns = 6, 7
    scout.PixelData = np.zeros((6, 7), dtype="<u2").tobytes()
    scout.save_as(tmp_path / "series" / "scout.dcm")
    back = read_dicom_series(tmp_path / "series")
    np.testing.assert_array_equal(back.array, volume.array)


# --------------------------------------------------------------------------------------------
# DICOM: defensive reading
# --------------------------------------------------------------------------------------------


def test_dicom_truncated_file(tmp_path):
    files = _write_series(tmp_path / "series")
    data = files[3].read_bytes()
    files[3].write_bytes(data[: len(data) // 2])
    message = _read_error(read_dicom_series, tmp_path / "series")
    assert "slice_0003.dcm" in message


def test_dicom_last_slice_cut_anywhere_is_an_error(tmp_path):
    files = _write_series(tmp_path / "series")
    data = files[-1].read_bytes()
    for cut in range(0, len(data), 11):
        files[-1].write_bytes(data[:cut])
        assert files[-1].name in _read_error(read_dicom_series, tmp_path / "series"), cut


def test_dicom_large_slices_deferred_reading(tmp_path):
    volume = _hu_volume(shape=(3, 190, 180), seed=10)  # 68 kB per slice: pixel data read lazily
    files = _write_series(tmp_path / "series", volume)
    np.testing.assert_array_equal(read_dicom_series(tmp_path / "series").array, volume.array)
    data = files[1].read_bytes()
    files[1].write_bytes(data[: len(data) // 2])
    assert "slice_0001.dcm" in _read_error(read_dicom_series, tmp_path / "series")


def test_dicom_pixel_data_shorter_than_rows_columns(tmp_path):
    files = _write_series(tmp_path / "series")
    ds = pydicom.dcmread(files[2])
    ds.PixelData = ds.PixelData[: NI * NJ]  # half the bytes 16-bit pixels need; file itself complete
    ds.save_as(files[2])
    message = _read_error(read_dicom_series, tmp_path / "series")
    assert "slice_0002.dcm" in message and "ValueError" in message


def test_dicom_pixel_data_slightly_short(tmp_path):
    files = _write_series(tmp_path / "series")
    data = files[5].read_bytes()
    files[5].write_bytes(data[:-7])
    assert "slice_0005.dcm" in _read_error(read_dicom_series, tmp_path / "series")


def test_dicom_mixed_sizes(tmp_path):
    files = _write_series(tmp_path / "series")
    ds = pydicom.dcmread(files[4])
    ds.Rows, ds.Columns = 6, 5
    ds.PixelData = np.zeros((6, 5), dtype="<u2").tobytes()
    ds.save_as(files[4])
    message = _read_error(read_dicom_series, tmp_path / "series")
    assert f"{NJ}x{NI}" in message and "6x5" in message


def test_dicom_mixed_pixel_spacing(tmp_path):
    files = _write_series(tmp_path / "series")
    ds = pydicom.dcmread(files[1])
    ds.PixelSpacing = ["0.9", "0.9"]
    ds.save_as(files[1])
    assert "PixelSpacing" in _read_error(read_dicom_series, tmp_path / "series")


def test_dicom_mixed_orientation(tmp_path):
    files = _write_series(tmp_path / "series", _hu_volume(np.eye(3)))
    ds = pydicom.dcmread(files[1])
    ds.ImageOrientationPatient = [1, 0, 0, 0, 0.999, 0.0447]
    ds.save_as(files[1])
    assert "ImageOrientationPatient" in _read_error(read_dicom_series, tmp_path / "series")


def test_dicom_missing_slice(tmp_path):
    files = _write_series(tmp_path / "series")
    files[4].unlink()
    message = _read_error(read_dicom_series, tmp_path / "series")
    assert "missing or unevenly spaced" in message
    assert "5 mm" in message  # the gap found (twice the 2.5 mm spacing)


def test_dicom_duplicate_slice(tmp_path):
    files = _write_series(tmp_path / "series")
    ds = pydicom.dcmread(files[2])
    ds.SOPInstanceUID = ds.file_meta.MediaStorageSOPInstanceUID = generate_uid()
    ds.save_as(tmp_path / "series" / "copy.dcm")
    assert "duplicate" in _read_error(read_dicom_series, tmp_path / "series")


def test_dicom_gantry_tilt(tmp_path):
    files = _write_series(tmp_path / "series", _hu_volume(np.eye(3)))
    for k, path in enumerate(files):
        ds = pydicom.dcmread(path)
        x, y, z = (float(v) for v in ds.ImagePositionPatient)
        ds.ImagePositionPatient = [x, y + 0.8 * k, z]  # sheared along y: a tilted gantry
        ds.save_as(path)
    assert "tilt" in _read_error(read_dicom_series, tmp_path / "series")


def test_dicom_missing_position_tag(tmp_path):
    files = _write_series(tmp_path / "series")
    ds = pydicom.dcmread(files[6])
    del ds.ImagePositionPatient
    ds.save_as(files[6])
    message = _read_error(read_dicom_series, tmp_path / "series")
    assert "ImagePositionPatient" in message and "slice_0006.dcm" in message


def test_dicom_single_slice(tmp_path):
    _write_series(tmp_path / "series", _hu_volume(shape=(1, NJ, NI)))
    assert "single slice" in _read_error(read_dicom_series, tmp_path / "series")


def test_dicom_two_series(tmp_path):
    files_a = _write_series(tmp_path / "a", _hu_volume(seed=8), series_description="Arterial")
    volume_b = _hu_volume(shape=(5, 6, 7), seed=9)
    files_b = _write_series(tmp_path / "b", volume_b, series_description="Venous")
    for path in files_b:
        shutil.move(path, tmp_path / "a" / f"venous_{path.name}")
    uid_a = str(pydicom.dcmread(files_a[0]).SeriesInstanceUID)
    uid_b = str(pydicom.dcmread(tmp_path / "a" / "venous_slice_0000.dcm").SeriesInstanceUID)

    message = _read_error(read_dicom_series, tmp_path / "a")
    assert uid_a in message and uid_b in message
    assert "Arterial" in message and "Venous" in message
    assert f"{NK} slices" in message and "5 slices" in message

    chosen = read_dicom_series(tmp_path / "a", series_uid=uid_b)
    np.testing.assert_array_equal(chosen.array, volume_b.array)
    assert "not in" in _read_error(read_dicom_series, tmp_path / "a", series_uid="1.2.3.4")


def test_dicom_dir_with_stray_text_file(tmp_path):
    _write_series(tmp_path / "series")
    (tmp_path / "series" / "notes.txt").write_text("scanned on Tuesday\n")
    assert "notes.txt" in _read_error(read_dicom_series, tmp_path / "series")


def test_directory_without_dicom(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "readme.txt").write_text("hello")
    assert "no DICOM files" in _read_error(read_volume, tmp_path / "empty")


def test_text_and_random_files_are_rejected(tmp_path):
    rng = np.random.default_rng(1)
    (tmp_path / "notes.txt").write_text("just some text\n")
    (tmp_path / "blob.bin").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    (tmp_path / "fake.nii.gz").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    (tmp_path / "fake.nii").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    (tmp_path / "fake.nrrd").write_text("this is not a nrrd header\n")
    assert "not a NRRD, NIfTI or DICOM series" in _read_error(read_volume, tmp_path / "notes.txt")
    assert "not a NRRD, NIfTI or DICOM series" in _read_error(read_volume, tmp_path / "blob.bin")
    for name in ("fake.nii.gz", "fake.nii", "fake.nrrd"):
        assert name in _read_error(read_volume, tmp_path / name)
    assert "does not exist" in _read_error(read_volume, tmp_path / "missing.nrrd")


def test_single_dicom_file_asks_for_directory(tmp_path):
    files = _write_series(tmp_path / "series")
    renamed = files[0].rename(tmp_path / "series" / "IM0001")  # no suffix: found by its preamble
    for path in (files[1], renamed):
        assert "directory" in _read_error(read_volume, path)


@pytest.mark.parametrize("kind", ["nrrd-gzip", "nrrd-raw", "nifti", "dicom"])
def test_read_k_slice_reads_one_slice_in_every_format(tmp_path, kind):
    from ivccommon.imaging.io import read_k_slice

    rng = np.random.default_rng(3)
    volume = Volume(rng.integers(-1000, 1000, (6, 5, 7)).astype(np.int16), (0.8, 0.9, 1.5), np.array([1.0, 2, 3]))
    if kind == "nrrd-gzip":
        path = write_volume(volume, tmp_path / "ct.nrrd")
    elif kind == "nrrd-raw":
        path = tmp_path / "raw.nrrd"
        nrrd.write(str(path), volume.array, {"encoding": "raw", "space": "left-posterior-superior",
                                             "space directions": np.diag(volume.spacing_mm),
                                             "space origin": volume.origin_mm}, index_order="C")
    elif kind == "nifti":
        path = write_volume(volume, tmp_path / "ct.nii.gz")
    else:
        write_dicom_series(volume, tmp_path / "series")
        path = tmp_path / "series"
    for k in (0, 3, 5):
        assert np.array_equal(read_k_slice(path, k), volume.array[k])
    with pytest.raises(ImageReadError, match="no slice 6"):
        read_k_slice(path, 6)


def test_dicom_missing_slice_resampled_on_request(tmp_path):
    files = _write_series(tmp_path / "series")
    files[4].unlink()
    assert "resample_uneven" in _read_error(read_volume, tmp_path / "series")
    with pytest.warns(io.SliceResampledWarning) as record:
        back = read_volume(tmp_path / "series", resample_uneven=True)
    assert all("SECRET" not in str(w.message).upper() for w in record)
    assert back.array.shape == (NK, NJ, NI)
    assert back.spacing_mm[2] == pytest.approx(2.5)
