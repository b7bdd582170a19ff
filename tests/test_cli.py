import json
import subprocess
import sys

import pytest

from ivccommon.cli import join_coordinate_values, main
from ivccommon.imaging.io import read_label_map


def test_negative_coordinates_need_no_equals_sign():
    argv = ["segment", "ct.nrrd", "--seed", "-25.5,10,-3", "--seed", "1e-3,-2,3", "--out", "x.nrrd"]
    assert join_coordinate_values(argv) == ["segment", "ct.nrrd", "--seed=-25.5,10,-3", "--seed=1e-3,-2,3",
                                            "--out", "x.nrrd"]


def test_phantom_segment_surface_from_the_command_line(tmp_path, capsys):
    assert main(["phantom", "--anatomy", "retroaortic", "--format", "dicom", "--out", str(tmp_path)]) == 0
    info = json.loads((tmp_path / "phantom.json").read_text())
    x, y, z = info["seeds"]["ivc_infrarenal"]
    assert x < 0  # the IVC lies on the patient's right: the seed needs a negative x
    label_path = tmp_path / "label.nrrd"
    code = main(["segment", str(tmp_path / "dicom"), "--seed", f"{x},{y},{z}", "--window-sigma", "2.5",
                 "--out", str(label_path)])
    assert code == 0
    label = read_label_map(label_path)
    truth = read_label_map(tmp_path / "truth.nrrd")
    assert abs(label.foreground_volume_mm3 / truth.foreground_volume_mm3 - 1) < 0.05
    surface_path = tmp_path / "surface.stl"
    assert main(["surface", str(label_path), "--out", str(surface_path), "--smoothing-iterations", "5"]) == 0
    quality = json.loads((tmp_path / "surface.json").read_text())
    assert quality["watertight"] and quality["triangle_count"] > 1000
    for picture in (tmp_path / "label.png", tmp_path / "surface.png"):
        assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["segment", "missing.nrrd", "--seed", "0,0,0", "--out", "l.nrrd"], "does not exist"),
        (["surface", "missing.nrrd", "--out", "s.obj"], "must end in .vtp or .stl"),
        (["phantom", "--noise-hu", "-5", "--out", "p"], "noise"),
    ],
)
def test_errors_are_one_line_and_exit_2(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("ivc: error: ") and message in err[-1]


def test_seed_outside_the_volume_exits_2(tmp_path, capsys):
    main(["phantom", "--out", str(tmp_path)])
    assert main(["segment", str(tmp_path / "ct.nrrd"), "--seed", "0,0,5000", "--out", str(tmp_path / "l.nrrd")]) == 2
    assert "outside the volume" in capsys.readouterr().err
    assert not (tmp_path / "l.nrrd").exists()


def test_installed_entry_point_has_useful_help():
    result = subprocess.run([sys.executable, "-m", "ivccommon.cli", "segment", "--help"], capture_output=True,
                            text=True, check=True)
    assert "--seed X,Y,Z" in result.stdout and "--window-sigma" in result.stdout and "LPS" in result.stdout


def test_centerline_and_flow_extensions_from_the_command_line(tmp_path):
    main(["phantom", "--out", str(tmp_path)])
    info = json.loads((tmp_path / "phantom.json").read_text())
    seed = ",".join(str(v) for v in info["seeds"]["ivc_infrarenal"])
    label = tmp_path / "label.nrrd"
    assert main(["segment", str(tmp_path / "ct.nrrd"), "--seed", seed, "--out", str(label)]) == 0
    assert main(["centerline", str(label), "--out", str(tmp_path / "from_label" / "centerline.vtp")]) == 0
    measured = json.loads((tmp_path / "from_label" / "measurements.json").read_text())
    assert abs(measured["infrarenal"]["major_axis_mm"] - info["dimensions"]["ivc_major_axis_mm"]) < 1.0

    surface = tmp_path / "surface.vtp"
    assert main(["surface", str(label), "--out", str(surface), "--flow-extension-diameters", "1"]) == 0
    quality = json.loads((tmp_path / "surface.json").read_text())
    assert quality["watertight"] and len(quality["patches"]) == 6 and quality["patches"]["wall"] == 0
    assert main(["centerline", str(surface), "--out", str(tmp_path / "from_surface" / "centerline.vtp")]) == 0
    from_surface = json.loads((tmp_path / "from_surface" / "measurements.json").read_text())
    # the capped, extended surface voxelized at 0.5 mm measures the same IVC
    assert abs(from_surface["infrarenal"]["major_axis_mm"] - measured["infrarenal"]["major_axis_mm"]) < 1.0
