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
    assert np.array_equal(first["quad_position"], _meas(0.0)["quad_position"])   # nothing known yet
    got = comp(0.01, _meas(0.01))
    want = _meas(0.02)
    for key in ("quad_position", "quad_velocity", "payload_position", "payload_velocity", "quad_body_rate"):
        assert np.allclose(got[key], want[key], atol=1e-12), key


def test_attitude_is_integrated_with_the_mean_body_rate():
    comp = HoldCompensation(250.0, lead_s=0.0)
    m0 = _meas(0.0, alpha=np.zeros(3))
    comp(0.0, m0)
    m1 = dict(m0)
    got = comp(0.004, m1)
    w = m0["quad_body_rate"]
    want = quat_multiply(m0["quad_quaternion"], quat_from_axis_angle(w / np.linalg.norm(w), np.linalg.norm(w) * 0.002))
    assert np.allclose(got["quad_quaternion"], want, atol=1e-14)


def test_missing_payload_passes_through_and_input_is_not_modified():
    comp = HoldCompensation(100.0)
    m0, m1 = _meas(0.0), _meas(0.01)
    comp(0.0, m0)
    m1["payload_position"] = np.full(3, np.nan)
    keep = m1["quad_position"].copy()
    got = comp(0.01, m1)
    assert np.all(np.isnan(got["payload_position"]))
    assert np.array_equal(m1["quad_position"], keep)


@pytest.mark.parametrize("bad", [dict(rate_hz=0.0), dict(rate_hz=100.0, lead_s=-1.0), dict(rate_hz=math.inf)])
def test_bad_parameters_raise(bad):
    with pytest.raises(ValueError):
        HoldCompensation(**bad)
