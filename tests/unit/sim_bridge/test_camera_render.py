"""Rendered downward camera (sim_bridge.camera.render): frame clock, time stamps, dropouts, seeding, blur, distortion."""
from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from companion.params import VehicleParams
from companion.vision.camera_model import CameraConfig
from sim_bridge.camera.render import CameraRenderer, RenderedCamera, camera_pose


@pytest.fixture(scope="module")
def vc():
    return VehicleParams.from_toml(), CameraConfig.from_toml()


def _hover(vx=0.0, rate=(0.0, 0.0, 0.0)):
    return {"quad_position": np.zeros(3), "quad_velocity": np.array([vx, 0.0, 0.0]),
            "quad_quaternion": np.array([1.0, 0, 0, 0]), "quad_body_rate": np.array(rate, float),
            "payload_position": np.array([0.0, 0.0, 1.2]), "payload_velocity": np.array([vx, 0.0, 0.0]),
            "payload_quaternion": np.array([1.0, 0, 0, 0])}


def test_frames_on_the_clock_with_exposure_stamp(vc):
    """Frames are due at k / rate_hz and each is stamped with the vehicle time it was exposed at."""
    v, c = vc
    cam = RenderedCamera(v, c, ground_down_m=3.0)
    got = [cam.observe(k * 0.01, _hover()) for k in range(11)]          # 100 Hz ticks, 50 Hz camera
    frames = [f for f in got if f is not None]
    assert [f.index for f in frames] == [0, 1, 2, 3, 4, 5]
    np.testing.assert_allclose([f.t_s for f in frames], [0.0, 0.02, 0.04, 0.06, 0.08, 0.1])
    assert frames[0].image.shape == (480, 640) and frames[0].image.dtype == np.uint8


def test_dropouts_seeded_and_counted(vc):
    """Dropped frames follow [sensor] dropout_probability from a seeded generator (same seed, same frames)."""
    v, c = vc
    c2 = dataclasses.replace(c, sensor=dataclasses.replace(c.sensor, dropout_probability=0.3))
    runs = []
    for _ in range(2):
        cam = RenderedCamera(v, c2, ground_down_m=3.0, seed=4)
        runs.append([cam.observe(k / 50, _hover()) is None for k in range(200)])
        assert cam.frames_dropped == sum(runs[-1]) and cam.frames_due == 200
    assert runs[0] == runs[1]
    assert 0.2 < np.mean(runs[0]) < 0.4


def test_noise_is_seeded(vc):
    """Same seed, same image; another seed, other noise of about noise_std_dn grey levels."""
    v, c = vc
    a = CameraRenderer(v, c, 3.0, seed=1).render(0.0, _hover()).image
    b = CameraRenderer(v, c, 3.0, seed=1).render(0.0, _hover()).image
    d = CameraRenderer(v, c, 3.0, seed=2).render(0.0, _hover()).image
    assert np.array_equal(a, b)
    diff = a.astype(float) - d.astype(float)
    assert 0.5 * c.sensor.noise_std_dn < diff.std() / np.sqrt(2) < 1.5 * c.sensor.noise_std_dn


def test_motion_blur_follows_image_motion(vc):
    """Flying north at 5 m/s over ground 3 m below the lens moves the ground image by f v T / h pixels along
    -x_C (image columns point to the nose for phi_c = 0; the scene moves backwards); the hanging payload
    moving with the vehicle does not blur."""
    v, c = vc
    f = CameraRenderer(v, c, 3.0).render(0.0, _hover(vx=5.0))
    r_c, _ = camera_pose(v, np.zeros(3), [1, 0, 0, 0])
    h = 3.0 - r_c[2]
    expect = c.intrinsics.fx_px * 5.0 * c.sensor.exposure_s / h
    np.testing.assert_allclose(f.truth["blur_ground_px"], [-expect, 0.0], atol=1e-9)
    np.testing.assert_allclose(f.truth["blur_marker_px"], [0.0, 0.0], atol=1e-9)
    # a yaw rate turns the image about the principal point: the marker on the axis stays, corners would move
    g = CameraRenderer(v, c, 3.0).render(0.0, _hover(rate=(0.0, 0.0, 2.0)))
    assert np.linalg.norm(g.truth["blur_marker_px"]) < 1e-9


def test_distorted_marker_corners_match_opencv_projection(vc):
    """The renderer's distortion (remap through undistortPoints) agrees with cv2.projectPoints: the marker's
    dark border is where projectPoints puts its corners, near the image edge where distortion is largest."""
    v, c = vc
    s = _hover()
    s["payload_position"] = np.array([0.55, 0.4, 1.2])
    f = CameraRenderer(v, dataclasses.replace(c, sensor=dataclasses.replace(c.sensor, noise_std_dn=0.0)),
                       3.0).render(0.0, s)
    px = f.truth["marker_corners_px"]
    centre = px.mean(axis=0)
    inside = centre + 0.8 * (px - centre)        # a little inside each corner: black border
    for p in inside:
        assert f.image[int(round(p[1])), int(round(p[0]))] < 80
    # and the undistorted centre ray is not the distorted pixel's ray (the distortion is really applied)
    ideal = cv2.undistortPoints(centre.reshape(1, 1, 2), c.intrinsics.matrix, c.intrinsics.dist_coeffs).ravel()
    naive = (centre - [c.intrinsics.cx_px, c.intrinsics.cy_px]) / c.intrinsics.fx_px
    assert np.linalg.norm(ideal - naive) > 1e-3
