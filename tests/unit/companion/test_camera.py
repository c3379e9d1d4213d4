"""Downward camera emulation (thesis sec. 5.3): geometry of eqs. (5.2)-(5.3), sampling, noise, field of view."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.frames import euler_to_quat, quat_to_rotation
from companion.params import CameraParams, VehicleParams
from sim_bridge.camera.angles import CameraModel, payload_in_camera_frame


@pytest.fixture(scope="module")
def pelican():
    return VehicleParams.from_toml()


def _state(quad_pos, quat, payload_pos):
    return {"quad_position": np.asarray(quad_pos, float), "quad_quaternion": np.asarray(quat, float),
            "payload_position": np.asarray(payload_pos, float)}


def test_payload_straight_below_is_centred(pelican):
    """A payload hanging straight below the lens of a level quadrotor is seen at tan = (0, 0) (sec. 5.3)."""
    cam = CameraModel(pelican, field_of_view_deg=None)
    mount = np.array(pelican.cables[0].quad_attachment_m)
    s = _state([1.0, 2.0, -3.0], [1, 0, 0, 0], np.array([1.0, 2.0, -3.0]) + mount + [0, 0, 1.05])
    tx, ty = cam.observe(0.0, s)
    assert abs(tx) < 1e-12 and abs(ty) < 1e-12


def test_camera_frame_rotation_and_offset(pelican):
    """r_C^{pc} = R_QC^T (R_IQ^T (r^p - r^q) - r_Q^{q1} - r_Q^{cq1}) with R_QC of eq. (5.3):
    a payload north of the lens of a north-facing quad, camera yawed by +90 deg, appears at -y_C."""
    veh = pelican.replace(camera=CameraParams(offset_from_attachment_m=(0.02, -0.01, 0.03), yaw_rad=math.pi / 2))
    lens = np.array(veh.cables[0].quad_attachment_m) + np.array(veh.camera.offset_from_attachment_m)
    payload = lens + np.array([0.3, 0.0, 1.0])
    r_pc = payload_in_camera_frame(veh, np.zeros(3), [1, 0, 0, 0], payload)
    np.testing.assert_allclose(r_pc, [0.0, -0.3, 1.0], atol=1e-12)
    tx, ty = CameraModel(veh, field_of_view_deg=None).observe(0.0, _state(np.zeros(3), [1, 0, 0, 0], payload))
    assert abs(tx) < 1e-12 and ty == pytest.approx(-0.3, abs=1e-12)


def test_tilted_quadrotor_sees_plumb_payload_off_centre(pelican):
    """The camera is body-fixed: pitching the quad nose-up by 10 deg turns the optical axis
    (z_Q) forward, so a payload hanging plumb below the mount point appears behind,
    at tan(theta_x) = -tan(10 deg) (eq. (5.8) inverted)."""
    pitch = math.radians(10.0)
    q = euler_to_quat(0.0, pitch, 0.0)
    mount_i = quat_to_rotation(q) @ np.array(pelican.cables[0].quad_attachment_m)
    payload = mount_i + np.array([0.0, 0.0, 1.0])
    tx, ty = CameraModel(pelican, field_of_view_deg=None).observe(0.0, _state(np.zeros(3), q, payload))
    assert tx == pytest.approx(-math.tan(pitch), abs=1e-12)
    assert abs(ty) < 1e-12


def test_frames_due_on_the_rate_grid(pelican):
    """Frames are due at t = k / rate_hz: a 400 Hz caller over [0, 1] s gets 51 frames at 50 Hz, each once."""
    cam = CameraModel(pelican, rate_hz=50.0)
    mount = np.array(pelican.cables[0].quad_attachment_m)
    s = _state(np.zeros(3), [1, 0, 0, 0], mount + [0, 0, 1.0])
    got = [t for t in np.arange(0, 401) / 400.0 if cam.observe(float(t), s) is not None]
    assert len(got) == 51
    assert np.allclose(np.diff(got), 0.02)
    assert cam.observe(1.0, s) is None  # frame 50 already delivered


def test_field_of_view_and_payload_above_lens(pelican):
    """Pixy field of view 75 x 47 deg: a payload 30 deg off-axis along y_C (limit 23.5 deg) or above
    the lens is not seen; 20 deg is."""
    cam = CameraModel(pelican, field_of_view_deg=(75.0, 47.0))
    lens = np.array(pelican.cables[0].quad_attachment_m)
    for ang, seen in [(20.0, True), (30.0, False)]:
        p = lens + [0.0, math.sin(math.radians(ang)), math.cos(math.radians(ang))]
        assert (cam.measure(_state(np.zeros(3), [1, 0, 0, 0], p)) is not None) == seen
    # 30 deg along x_C is inside the 37.5 deg half-angle
    p = lens + [math.sin(math.radians(30)), 0.0, math.cos(math.radians(30))]
    assert cam.measure(_state(np.zeros(3), [1, 0, 0, 0], p)) is not None
    assert cam.measure(_state(np.zeros(3), [1, 0, 0, 0], lens + [0.1, 0.0, -0.5])) is None


def test_noise_and_dropouts_are_seeded_and_have_their_statistics(pelican):
    """Seeded Gaussian noise of the stated standard deviation and a Bernoulli dropout rate;
    the same seed gives the same sequence."""
    def run(seed):
        cam = CameraModel(pelican, noise_std_tan=0.01, dropout_probability=0.2, seed=seed, field_of_view_deg=None)
        s = _state(np.zeros(3), [1, 0, 0, 0], np.array(pelican.cables[0].quad_attachment_m) + [0, 0, 1.0])
        out = [cam.observe(k / 50.0, s) for k in range(4000)]
        return cam, out
    cam, out = run(7)
    _, out2 = run(7)
    assert out == out2
    vals = np.array([o for o in out if o is not None])
    drop_rate = 1 - len(vals) / len(out)
    assert abs(drop_rate - 0.2) < 0.03  # 4000 Bernoulli trials: sd 0.0063
    assert cam.frames_dropped == len(out) - len(vals)
    assert np.std(vals[:, 0]) == pytest.approx(0.01, rel=0.06)
    assert abs(np.mean(vals[:, 1])) < 0.0015


def test_bad_arguments(pelican):
    """Invalid camera settings raise ValueError naming the argument."""
    with pytest.raises(ValueError, match="rate_hz"):
        CameraModel(pelican, rate_hz=0.0)
    with pytest.raises(ValueError, match="dropout_probability"):
        CameraModel(pelican, dropout_probability=1.0)
    with pytest.raises(ValueError, match="field_of_view_deg"):
        CameraModel(pelican, field_of_view_deg=(200.0, 10.0))
