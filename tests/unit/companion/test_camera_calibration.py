"""``slungload calibrate camera``: intrinsics recovered from synthetic chessboard views of a known camera;
refused sets (too few views, high RMS, unreadable or pattern-less images) exit 2 and write nothing."""
from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest

from companion.cli import main
from companion.params import VehicleParams
from companion.vision.camera_model import CameraConfig, CameraIntrinsics
from sim_bridge.camera.render import chessboard_views

SIZE, SQUARE_M = (9, 6), 0.025


@pytest.fixture(scope="module")
def known_camera():
    """A camera unlike the shipped default: other focal lengths, off-centre principal point, distortion."""
    c = CameraConfig.from_toml()
    intr = CameraIntrinsics(640, 480, 352.0, 348.0, 331.0, 232.0, (-0.12, 0.03, 0.001, -0.0008, 0.0))
    return dataclasses.replace(c, intrinsics=intr, sensor=dataclasses.replace(c.sensor, noise_std_dn=1.5))


@pytest.fixture(scope="module")
def views(tmp_path_factory, known_camera):
    d = tmp_path_factory.mktemp("views")
    paths = []
    for i, (img, _, _) in enumerate(chessboard_views(VehicleParams.from_toml(), known_camera, SIZE, SQUARE_M, 14,
                                                     seed=3)):
        p = d / f"view{i:02d}.png"
        cv2.imwrite(str(p), img)
        paths.append(str(p))
    blank = d / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    return paths, str(blank)


def _cmd(images, out, *extra):
    return main(["calibrate", "camera", *images, "--pattern", "chessboard", "--size", "9x6", "--square-mm", "25",
                 "--out", str(out), *extra])


def test_recovers_known_intrinsics(views, known_camera, tmp_path, capsys):
    """fx, fy, cx, cy within 1 % of the camera the views were rendered with; camera.toml is a camera file
    the project reads (with the same numbers), camera.json has the contract keys; the image without the
    pattern is named and skipped."""
    paths, blank = views
    out = tmp_path / "cal"
    assert _cmd(paths + [blank], out) == 0
    err = capsys.readouterr().err
    assert "blank.png" in err
    d = json.loads((out / "camera.json").read_text())
    for key in ("width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px", "distortion", "rms_reprojection_px"):
        assert key in d
    k = known_camera.intrinsics
    for key in ("fx_px", "fy_px", "cx_px", "cy_px"):
        assert abs(d[key] - getattr(k, key)) < 0.01 * getattr(k, key), key
    assert (d["width_px"], d["height_px"]) == (640, 480) and len(d["distortion"]) == 5
    assert d["rms_reprojection_px"] < 0.5
    assert abs(d["distortion"][0] - k.distortion[0]) < 0.02
    cfg = CameraConfig.from_toml(out / "camera.toml")
    assert cfg.intrinsics.fx_px == pytest.approx(d["fx_px"]) and cfg.rms_reprojection_px == pytest.approx(
        d["rms_reprojection_px"])
    img = cv2.imread(str(out / "corners.png"))
    assert img is not None and img.shape[2] == 3


def test_too_few_views_refused_naming_images(views, tmp_path, capsys):
    paths, blank = views
    out = tmp_path / "few"
    assert _cmd(paths[:3] + [blank], out) == 2
    err = capsys.readouterr().err
    assert "3 of 4 images" in err and "blank.png" in err and "Traceback" not in err
    assert not out.exists()


def test_high_rms_refused(views, tmp_path, capsys):
    paths, _ = views
    out = tmp_path / "rms"
    assert _cmd(paths, out, "--max-rms-px", "0.01") == 2
    err = capsys.readouterr().err
    assert "RMS reprojection error" in err and "view" in err
    assert not out.exists()


def test_unreadable_image_refused(views, tmp_path, capsys):
    paths, _ = views
    bad = tmp_path / "not_an_image.png"
    bad.write_text("hello")
    out = tmp_path / "bad"
    assert _cmd(paths + [str(bad), str(tmp_path / "missing.png")], out) == 2
    err = capsys.readouterr().err
    assert "not_an_image.png" in err and "missing.png" in err
    assert not out.exists()


def test_charuco_recovers_known_intrinsics(known_camera, tmp_path):
    """--pattern charuco: a 7x5-square ChArUco board (30 mm squares, 22 mm DICT_4X4_50 markers) rendered with the
    known camera gives fx, fy, cx, cy within 1 %."""
    from sim_bridge.camera.render import charuco_views
    board = cv2.aruco.CharucoBoard((7, 5), 0.03, 0.022, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50))
    paths = []
    for i, (img, _, _) in enumerate(charuco_views(VehicleParams.from_toml(), known_camera, board, 12, seed=5)):
        p = tmp_path / f"c{i:02d}.png"
        cv2.imwrite(str(p), img)
        paths.append(str(p))
    out = tmp_path / "cal"
    assert main(["calibrate", "camera", *paths, "--pattern", "charuco", "--size", "7x5", "--square-mm", "30",
                 "--marker-mm", "22", "--out", str(out)]) == 0
    d = json.loads((out / "camera.json").read_text())
    k = known_camera.intrinsics
    for key in ("fx_px", "fy_px", "cx_px", "cy_px"):
        assert abs(d[key] - getattr(k, key)) < 0.01 * getattr(k, key), key
    assert d["pattern"] == "charuco"


def test_charuco_needs_marker_size(views, tmp_path, capsys):
    paths, _ = views
    assert main(["calibrate", "camera", *paths[:2], "--pattern", "charuco", "--size", "7x5", "--square-mm", "30",
                 "--out", str(tmp_path / "o")]) == 2
    assert "--marker-mm" in capsys.readouterr().err and not (tmp_path / "o").exists()


def _png_header(path, width, height):
    """A PNG whose IHDR claims ``width`` x ``height`` (grey, 8 bit) and holds one tiny IDAT: a decoder that
    trusts the header allocates width x height bytes."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 64))
                     + chunk(b"IEND", b""))
    return str(path)


def test_huge_image_header_refused_before_decoding(views, tmp_path, capsys):
    """A PNG header claiming 60000^2 pixels once gave a cv2 traceback and exit 1 (five 20000^2 PNGs ran past
    60 s at 4.2 GB). The header is read first: exit 2, one line naming the file, nothing written."""
    paths, _ = views
    from calibration.camera import image_header_size
    for side in (60000, 20000):
        big = _png_header(tmp_path / f"big{side}.png", side, side)
        assert image_header_size(big) == (side, side)
        out = tmp_path / f"o{side}"
        assert _cmd(paths[:5] + [big], out) == 2
        err = capsys.readouterr().err.strip()
        assert f"big{side}.png: {side}x{side} pixels" in err and "\n" not in err and "Traceback" not in err, err
        assert not out.exists()
    assert image_header_size(paths[0]) == (640, 480)
    jpg = tmp_path / "v.jpg"
    cv2.imwrite(str(jpg), cv2.imread(paths[0]))
    assert image_header_size(jpg) == (640, 480)


@pytest.mark.parametrize("n", ["0", "-1", "1"])
def test_min_views_out_of_range_refused(views, tmp_path, capsys, n):
    """--min-views 0 gave a cv2 traceback."""
    paths, _ = views
    out = tmp_path / "o"
    assert _cmd(paths, out, "--min-views", n) == 2
    err = capsys.readouterr().err
    assert "--min-views must be between 3" in err and "Traceback" not in err
    assert not out.exists()
