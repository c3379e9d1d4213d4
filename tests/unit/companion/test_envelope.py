"""Flight envelope (companion/envelope.py): defaults from the vehicle file and PX4, [limits] only tightens,
the in-flight monitor's breach message."""
import math

import numpy as np
import pytest

from companion.envelope import PX4_DEFAULTS, Envelope, EnvelopeMonitor, quad_tilt_deg, tilt_deg
from companion.params import VehicleParams

V = VehicleParams.from_toml(None)


def test_defaults_from_vehicle_file_and_px4():
    """Thrust bounds are 4 k_t Omega^2 / (m^q + m^p) (eq. (4.21), Table 3.1); speeds and tilt are
    PX4's defaults (MPC_XY_VEL_MAX 12, MPC_Z_VEL_MAX_UP 3, _DN 1.5, MPC_TILTMAX_AIR 45) unless read."""
    e = Envelope.from_vehicle(V)
    assert e.thrust_max_m_s2 == pytest.approx(4 * 1.993e-7 * 7800 ** 2 / 1.75)
    assert e.thrust_min_m_s2 == pytest.approx(4 * 1.993e-7 * 840 ** 2 / 1.75)
    assert (e.max_horizontal_speed_m_s, e.max_climb_speed_m_s, e.max_descent_speed_m_s, e.max_tilt_deg) == \
        (PX4_DEFAULTS["MPC_XY_VEL_MAX"], 3.0, 1.5, 45.0)
    # payload hangs r_Q^{q1}_z + l_1^0 - r_P^{p1}_z = 0.15 + 1.0 + 0.05 m below the quadrotor
    assert e.payload_below_quad_m == pytest.approx(1.2)
    read = Envelope.from_vehicle(V, {"MPC_XY_VEL_MAX": 1.0, "MPC_TILTMAX_AIR": 30.0, "MPC_Z_VEL_MAX_UP": float("nan")})
    assert read.max_horizontal_speed_m_s == 1.0 and read.max_tilt_deg == 30.0
    assert read.max_climb_speed_m_s == 3.0                     # unusable value: PX4's default
    assert "from the vehicle" in read.origin("max_tilt_deg")


def test_limits_only_tighten():
    e = Envelope.from_vehicle(V)
    t = e.tightened({"max_tilt_deg": 30.0, "min_payload_height_m": 3.0, "on_breach": "land"}, "s.toml")
    assert t.max_tilt_deg == 30.0 and t.min_payload_height_m == 3.0 and t.on_breach == "LAND"
    assert "s.toml" in t.origin("max_tilt_deg")
    with pytest.raises(ValueError, match=r"s.toml: \[limits\] max_tilt_deg: 60 is looser than 45"):
        e.tightened({"max_tilt_deg": 60.0}, "s.toml")
    with pytest.raises(ValueError, match=r"\[limits\] min_quad_height_m: 1 is looser than 2"):
        e.tightened({"min_quad_height_m": 1.0}, "s.toml")


def test_tilt_of_thrust_direction():
    """Hover: 0 deg; a = g horizontally: 45 deg; free fall plus: the thrust points down (180 deg)."""
    g = 9.81
    assert tilt_deg([0, 0, 0], g) == pytest.approx(0.0)
    assert tilt_deg([g, 0, 0], g) == pytest.approx(45.0)
    assert tilt_deg([0, 0, 2 * g], g) == pytest.approx(180.0)
    q = [math.cos(math.radians(15)), math.sin(math.radians(15)), 0, 0]     # 30 deg roll
    assert quad_tilt_deg(q) == pytest.approx(30.0)


def test_monitor_breach_message_and_margins():
    e = Envelope.from_vehicle(V)
    mon = EnvelopeMonitor(e)
    level = [1.0, 0, 0, 0]
    assert mon.update(1.0, [0, 0, -10], level, [0.5, 0, -10], swing_deg=20.0) is None
    b = mon.update(2.5, [0, 0, -10], level, [0, 0, -10], swing_deg=148.0)
    assert b is not None and b.what == "swing_deg"
    assert b.message == "envelope: swing_deg 148 deg > 80 deg at t = 2.50 s"
    b = EnvelopeMonitor(e).update(3.0, [0, 0, -2.5], level, [0, 0, -2.5])       # payload at 1.3 m: fine
    assert b is None
    b = EnvelopeMonitor(e).update(3.0, [0, 0, -1.5], level, [0, 0, -1.5])
    assert b.what == "quad_height_m" and "<" in b.message
    m = mon.margins()
    assert m["envelope_margin_tracking_error_m"] == pytest.approx(4.5)
    assert m["envelope_margin_swing_deg"] == pytest.approx(80.0 - 148.0)
    assert np.isfinite(m["envelope_margin_payload_height_m"])


def test_vehicle_values_have_ceilings():
    """`serve --param MPC_TILTMAX_AIR=89` once made fly accept 88 deg of tilt, and a vehicle
    reporting 1e30 removed a limit. A value inside PX4's range is taken up to slungload's hard limit; one
    outside it is not taken (PX4's default, the origin says why)."""
    from companion.envelope import HARD_LIMITS, PX4_RANGES
    e = Envelope.from_vehicle(V, {"MPC_TILTMAX_AIR": 89.0, "MPC_XY_VEL_MAX": 1e30, "MC_ROLLRATE_MAX": 1800.0,
                                  "MC_PITCHRATE_MAX": 1000.0, "MPC_Z_VEL_MAX_UP": 8.0, "MPC_Z_VEL_MAX_DN": 0.1})
    assert e.max_tilt_deg == HARD_LIMITS["max_tilt_deg"] == 60.0
    assert "hard limit" in e.origin("max_tilt_deg") and "89" in e.origin("max_tilt_deg")
    assert e.max_horizontal_speed_m_s == PX4_DEFAULTS["MPC_XY_VEL_MAX"]
    assert "outside PX4's range" in e.origin("max_horizontal_speed_m_s")
    assert e.max_body_rate_deg_s == HARD_LIMITS["max_body_rate_deg_s"]
    assert e.max_climb_speed_m_s == 8.0 and e.max_descent_speed_m_s == PX4_DEFAULTS["MPC_Z_VEL_MAX_DN"]
    assert PX4_RANGES["MPC_TILTMAX_AIR"] == (20.0, 89.0)
    # the tilt monitor now breaches at 60 deg, not 89
    q = [np.cos(np.radians(65.0) / 2), np.sin(np.radians(65.0) / 2), 0.0, 0.0]
    b = EnvelopeMonitor(e).update(1.0, [0, 0, -10], q, [0, 0, -10])
    assert b is not None and b.what == "tilt_deg"


def test_stale_telemetry_is_a_breach():
    """Telemetry older than max_telemetry_age_s during a flight is a breach in itself (the
    vehicle may be flipping while its last state still looks fine)."""
    e = Envelope.from_vehicle(V)
    mon = EnvelopeMonitor(e)
    level = [1.0, 0.0, 0.0, 0.0]
    assert mon.update(1.0, [0, 0, -10], level, [0, 0, -10], telemetry_age_s=0.05) is None
    b = mon.update(1.1, [0, 0, -10], level, [0, 0, -10], telemetry_age_s=e.max_telemetry_age_s + 0.05)
    assert b is not None and b.what == "telemetry_age_s" and b.unit == "s"
    assert "telemetry_age_s" in b.message and mon.margins()["envelope_margin_telemetry_age_s"] < 0
