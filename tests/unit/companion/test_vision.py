"""Rendered frames of known poses: marker detection, undistortion, thesis angles and solvePnP against the truth.

Tolerances (stated in docs/camera.md): for the shipped 640 x 480 / 90 deg camera with its distortion,
noise and motion blur (up to ~8 px here), payload 0.6-1.5 m below the lens, tilted up to 0.25 rad
and yawed anyhow: marker centre ray within 0.25 deg, marker centre 3-D position (solvePnP) within
2 % of the distance, payload centre of mass within 2 cm.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.frames import euler_to_quat
from companion.params import VehicleParams
from companion.vision.camera_model import CameraConfig
from companion.vision.marker import MarkerDetector, diagonal_intersection
from sim_bridge.camera.render import CameraRenderer


@pytest.fixture(scope="module")
def setup():
    v = VehicleParams.from_toml()
    c = CameraConfig.from_toml()
    return v, c, CameraRenderer(v, c, ground_down_m=3.0, seed=3)


def _state(rng, depth_m):
    mount = np.array([0.0, 0.0, 0.15])
    pos = mount + np.array([rng.uniform(-0.25, 0.25) * depth_m, rng.uniform(-0.25, 0.25) * depth_m, depth_m + 0.05])
    return {"quad_position": np.zeros(3), "quad_velocity": rng.normal(0, 1.0, 3),
            "quad_quaternion": euler_to_quat(rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(-3, 3)),
            "quad_body_rate": rng.normal(0, 0.3, 3), "payload_position": pos, "payload_velocity": rng.normal(0, 1.0, 3),
            "payload_quaternion": euler_to_quat(rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25), rng.uniform(-3, 3))}


def test_known_poses_recovered(setup):
    """Every rendered marker in view is found; its centre ray (thesis path, sec. 5.3) and its solvePnP
    position and the payload's centre of mass match the pose it was drawn from."""
    v, c, r = setup
    det = MarkerDetector(c, v.cables[0].payload_attachment_m)
    rng = np.random.default_rng(11)
    n = 0
    for depth in (0.6, 0.9, 1.2, 1.5):
        for _ in range(6):
            f = r.render(0.0, _state(rng, depth))
            assert f.truth["marker_visible"]
            m = det.detect(f.image, 0.0)
            assert m is not None
            tc = f.truth["marker_centre_C_m"]
            ray = np.array([m.tan_xy[0], m.tan_xy[1], 1.0])
            ang = math.degrees(math.acos(ray @ tc / np.linalg.norm(ray) / np.linalg.norm(tc)))
            assert ang < 0.25
            assert np.linalg.norm(m.marker_centre_C_m - tc) < 0.02 * np.linalg.norm(tc)
            assert np.linalg.norm(m.payload_com_C_m - f.truth["payload_com_C_m"]) < 0.02
            np.testing.assert_allclose(m.corners_px, f.truth["marker_corners_px"], atol=1.5)
            n += 1
    assert n == 24


def test_marker_out_of_view_not_detected(setup):
    """A payload outside the field of view gives no detection (no false positive from the ground)."""
    v, c, r = setup
    det = MarkerDetector(c, v.cables[0].payload_attachment_m)
    s = _state(np.random.default_rng(2), 1.0)
    s["payload_position"] = np.array([3.0, 0.0, 1.2])          # ~70 deg off the axis, outside 45 deg half-FOV
    f = r.render(0.0, s)
    assert not f.truth["marker_visible"]
    assert det.detect(f.image) is None


def test_diagonal_intersection_is_projective_centre():
    """The image of a square's centre is the intersection of its image diagonals (perspective, not the mean)."""
    pts = np.array([[0.0, 0.0], [4.0, 0.0], [3.0, 2.0], [1.0, 2.0]])
    np.testing.assert_allclose(diagonal_intersection(pts), [2.0, 4.0 / 3.0])


def test_roi_tracking_gives_same_corners(setup):
    """Searching a window around the last detection finds the same sub-pixel corners as a full search."""
    v, c, r = setup
    f = r.render(0.0, _state(np.random.default_rng(5), 1.1))
    a = MarkerDetector(c, v.cables[0].payload_attachment_m, roi=False)
    b = MarkerDetector(c, v.cables[0].payload_attachment_m, roi=True)
    b.detect(f.image)
    cb = b.detect(f.image).corners_px
    assert b.roi_detections == 1
    np.testing.assert_allclose(a.detect(f.image).corners_px, cb, atol=0.05)
