"""Hold compensation (beyond the thesis): the measurement predicted tau = dt/2 + lead ahead, eqs. (3.1)-(3.4)."""
import math

import numpy as np
import pytest

from companion.control.hold_compensation import HoldCompensation
from companion.frames import quat_from_axis_angle, quat_multiply


def _meas(t, a=np.array([1.0, -2.0, 0.5]), w0=np.array([0.3, -0.1, 0.2]), alpha=np.array([2.0, 0.0, -1.0])):
    """Constant linear acceleration a and angular acceleration alpha (exactly predictable states)."""
    p = np.array([1.0, 2.0, -10.0]) + np.array([0.5, 0.0, 0.0]) * t + 0.5 * a * t * t
    v = np.array([0.5, 0.0, 0.0]) + a * t
    return {"quad_position": p, "quad_velocity": v, "payload_position": p + [0.0, 0.0, 1.0],
            "payload_velocity": v, "quad_body_rate": w0 + alpha * t,
            "quad_quaternion": np.array([1.0, 0.0, 0.0, 0.0])}


def test_constant_accelerations_are_predicted_exactly():
    comp = HoldCompensation(100.0, lead_s=0.005)
    assert comp.tau_s == pytest.approx(0.01)
    first = comp(0.0, _meas(0.0))
    assert np.array_equal(first.quad_position, _meas(0.0)["quad_position"])   # nothing known yet
    got = comp(0.01, _meas(0.01))
    want = _meas(0.02)
    for key in ("quad_position", "quad_velocity", "payload_position", "payload_velocity", "quad_body_rate"):
        assert np.allclose(getattr(got, key), want[key], atol=1e-12), key


def test_attitude_is_integrated_with_the_mean_body_rate():
    comp = HoldCompensation(250.0, lead_s=0.0)
    m0 = _meas(0.0, alpha=np.zeros(3))
    comp(0.0, m0)
    m1 = dict(m0)
    got = comp(0.004, m1)
    w = m0["quad_body_rate"]
    want = quat_multiply(m0["quad_quaternion"], quat_from_axis_angle(w / np.linalg.norm(w), np.linalg.norm(w) * 0.002))
    assert np.allclose(got.quad_quaternion, want, atol=1e-14)


def test_missing_payload_passes_through_and_input_is_not_modified():
    comp = HoldCompensation(100.0)
    m0, m1 = _meas(0.0), _meas(0.01)
    comp(0.0, m0)
    m1["payload_position"] = np.full(3, np.nan)
    keep = m1["quad_position"].copy()
    got = comp(0.01, m1)
    assert np.all(np.isnan(got.payload_position))
    assert np.array_equal(m1["quad_position"], keep)


@pytest.mark.parametrize("bad", [dict(rate_hz=0.0), dict(rate_hz=100.0, lead_s=-1.0), dict(rate_hz=math.inf)])
def test_bad_parameters_raise(bad):
    with pytest.raises(ValueError):
        HoldCompensation(**bad)


# ---- added for the mutation report (docs/testing.md)
def test_acceleration_is_the_last_step_difference_at_any_start_time():
    """The acceleration estimate is (v_k - v_{k-1}) / (t_k - t_{k-1}): at a start time far from 0, with an
    acceleration that changes every step, and a repeated time that must not replace the previous sample."""
    comp = HoldCompensation(100.0, lead_s=0.005)
    tau = comp.tau_s
    ts = [50.0, 50.01, 50.02, 50.03]
    vs = [np.array([0.0, 1.0, 0.0]), np.array([0.1, 1.0, 0.0]), np.array([0.4, 0.9, 0.0]), np.array([0.5, 0.5, 0.1])]
    p = np.array([1.0, 2.0, 3.0])
    comp(ts[0], {"quad_position": p, "quad_velocity": vs[0]})
    for k in (1, 2):
        got = comp(ts[k], {"quad_position": p, "quad_velocity": vs[k]})
        acc = (vs[k] - vs[k - 1]) / (ts[k] - ts[k - 1])
        np.testing.assert_allclose(got.quad_position, p + vs[k] * tau + 0.5 * acc * tau * tau, atol=1e-12)
        np.testing.assert_allclose(got.quad_velocity, vs[k] + acc * tau, atol=1e-12)
    same = comp(ts[2], {"quad_position": p, "quad_velocity": vs[3]})     # repeated time: passes unchanged
    np.testing.assert_array_equal(same.quad_velocity, vs[3])
    got = comp(ts[3], {"quad_position": p, "quad_velocity": vs[3]})
    acc = (vs[3] - vs[2]) / (ts[3] - ts[2])
    np.testing.assert_allclose(got.quad_velocity, vs[3] + acc * tau, atol=1e-12)


def test_attitude_with_angular_acceleration_about_a_fixed_axis_is_exact():
    """Rate w0 + alpha t about one fixed axis: the attitude tau ahead is the rotation by w0 tau + alpha tau^2 / 2
    (the mean rate w0 + alpha tau / 2 times tau); a very low rate is accepted."""
    HoldCompensation(0.02)
    comp = HoldCompensation(100.0, lead_s=0.0)
    axis = np.array([0.6, 0.0, -0.8])
    w0, alpha, h = 0.5, 4.0, 0.01
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    comp(0.0, {"quad_body_rate": axis * w0, "quad_quaternion": q0})
    w1 = w0 + alpha * h
    got = comp(h, {"quad_body_rate": axis * w1, "quad_quaternion": q0})
    tau = comp.tau_s
    want = quat_multiply(q0, quat_from_axis_angle(axis, w1 * tau + 0.5 * alpha * tau * tau))
    np.testing.assert_allclose(got.quad_quaternion, want, atol=1e-14)
    np.testing.assert_allclose(got.quad_body_rate, axis * (w1 + alpha * tau), atol=1e-14)
