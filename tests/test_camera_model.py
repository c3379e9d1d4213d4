"""Camera TOML (companion.vision.camera_model): the shipped default and the project's error style for bad files."""
from __future__ import annotations

import math

import pytest

from companion.vision.camera_model import CameraConfig, default_camera_path


def test_shipped_camera_is_640x480_90deg():
    c = CameraConfig.from_toml()
    assert (c.intrinsics.width_px, c.intrinsics.height_px) == (640, 480)
    assert math.isclose(c.intrinsics.horizontal_fov_deg, 90.0, abs_tol=0.5)
    assert c.marker.dictionary == "DICT_4X4_50" and c.marker.id == 0 and c.mount is None
    assert 30 <= c.sensor.rate_hz <= 60


@pytest.mark.parametrize("text, message", [
    ("[camera]\nfx_px = -3\n", "[camera] fx_px: must be > 0"),
    ("[camera]\ndistortion = [0.1, 0.2]\n", "[camera] distortion: expected [k1, k2, p1, p2, k3]"),
    ("[camera]\nwidth_px = 640.5\n", "[camera] width_px: expected an integer"),
    ("[camera]\ncx_px = 900.0\n", "[camera] cx_px: must lie inside the image"),
    ("[sensor]\ndropout_probability = 1.0\n", "[sensor] dropout_probability: must be in [0, 1)"),
    ("[sensor]\nrate_hz = 50\nexposure_s = 0.05\n", "[sensor] exposure_s: must be shorter than the frame interval"),
    ("[marker]\ndictionary = \"DICT_9X9_1\"\n", "[marker] dictionary: not an OpenCV ArUco dictionary"),
    ("[marker]\nside_m = 0.2\nface_side_m = 0.1\n", "[marker] face_side_m: must be >= side_m"),
    ("[camera]\nfocal = 3\n", "[camera]: unknown key(s) ['focal']"),
    ("[lens]\nx = 1\n", "unknown table(s) ['lens']"),
    ("[camera\n", "not valid TOML"),
])
def test_bad_camera_file_names_file_table_and_key(tmp_path, text, message):
    p = tmp_path / "cam.toml"
    p.write_text(text)
    with pytest.raises(ValueError) as exc:
        CameraConfig.from_toml(p)
    assert str(exc.value).startswith(f"{p}: ") and message in str(exc.value)


def test_mount_table_overrides_vehicle_camera(tmp_path):
    from companion.params import VehicleParams
    p = tmp_path / "cam.toml"
    p.write_text(default_camera_path().read_text() + "\n[mount]\noffset_from_attachment_m = [0.05, 0, -0.02]\n"
                 "yaw_rad = 0.5\n")
    v = CameraConfig.from_toml(p).vehicle_with_mount(VehicleParams.from_toml())
    assert v.camera.offset_from_attachment_m == (0.05, 0.0, -0.02) and v.camera.yaw_rad == 0.5
