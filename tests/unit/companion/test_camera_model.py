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


def test_code_defaults_are_the_shipped_and_documented_camera():
    """A camera file that names only the lens's distortion (the code's default lens is ideal) gives the shipped
    camera: 640 x 480, f = 320 px (90 deg exactly), the principal point at the image centre ((w - 1) / 2,
    pixel-centre convention), and docs/camera.md's sensor, marker and ground defaults."""
    from companion.vision.camera_model import CameraIntrinsics

    shipped = CameraConfig.from_toml()
    bare = CameraConfig.from_dict({"camera": {"distortion": list(shipped.intrinsics.distortion)}})
    assert bare.intrinsics == shipped.intrinsics
    assert (bare.sensor, bare.marker, bare.ground) == (shipped.sensor, shipped.marker, shipped.ground)
    assert CameraConfig.from_dict({}).intrinsics == CameraIntrinsics()
    ideal = CameraIntrinsics()
    assert ideal.horizontal_fov_deg == pytest.approx(90.0, abs=1e-12) and ideal.distortion == (0.0,) * 5
    assert (ideal.cx_px, ideal.cy_px) == ((ideal.width_px - 1) / 2, (ideal.height_px - 1) / 2)
    s = bare.sensor
    assert (s.rate_hz, s.exposure_s, s.noise_std_dn, s.dropout_probability, s.seed, s.jpeg_quality) == \
        (50.0, 0.004, 2.0, 0.0, 0, 90)
    assert (bare.marker.side_m, bare.marker.face_side_m) == (0.12, 0.18)
    g = bare.ground
    assert (g.below_start_m, g.texture_seed, g.metres_per_texel) == (3.0, 7, 0.02)


def test_another_resolution_keeps_the_lens_and_the_pixel_centre_convention():
    """Half the resolution: half the focal length in pixels, the same field of view, and the centre of the first
    pixel stays at 0: c' = (c + 0.5) s - 0.5; a file giving only a size gets f scaled and c at its centre."""
    from companion.vision.camera_model import CameraIntrinsics

    half = CameraIntrinsics().scaled(320, 240)
    assert (half.width_px, half.height_px, half.fx_px, half.fy_px, half.cx_px, half.cy_px) == \
        (320, 240, 160.0, 160.0, 159.5, 119.5)
    assert half.horizontal_fov_deg == pytest.approx(CameraIntrinsics().horizontal_fov_deg)
    odd = CameraIntrinsics(fx_px=300.0, fy_px=310.0, cx_px=300.0, cy_px=250.0).scaled(1280, 960)
    assert (odd.fx_px, odd.fy_px, odd.cx_px, odd.cy_px) == (600.0, 620.0, 600.5, 500.5)
    big = CameraConfig.from_dict({"camera": {"width_px": 1280, "height_px": 960}}).intrinsics
    assert (big.fx_px, big.fy_px, big.cx_px, big.cy_px) == (640.0, 640.0, 639.5, 479.5)
