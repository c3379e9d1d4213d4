"""Flight envelope (companion/envelope.py): each limit's boundary on both sides, the documented
defaults and ranges, and the in-flight monitor's floors, signs and axes."""
import dataclasses
import math

import numpy as np
import pytest

from companion.envelope import (BREACH_ACTIONS, HARD_LIMITS, PX4_DEFAULTS, PX4_RANGES, Envelope, EnvelopeMonitor,
                                quad_tilt_deg, tilt_deg)
from companion.params import VehicleParams

V = VehicleParams.from_toml(None)
LEVEL = [1.0, 0.0, 0.0, 0.0]


def _envelope(**changes):
    """An envelope built directly (PX4 defaults, Pelican-like thrust bounds), fields changed."""
    base = dict(max_horizontal_speed_m_s=12.0, max_climb_speed_m_s=3.0, max_descent_speed_m_s=1.5,
                max_tilt_deg=45.0, max_body_rate_deg_s=220.0, thrust_min_m_s2=0.3, thrust_max_m_s2=27.7,
                payload_below_quad_m=1.2)
    base.update(changes)
    return Envelope(**base)


def _quat(axis, angle_deg):
    """Body-to-NED quaternion (w, x, y, z) of a rotation by angle_deg about body axis 0, 1 or 2."""
    q = [math.cos(math.radians(angle_deg) / 2), 0.0, 0.0, 0.0]
    q[1 + axis] = math.sin(math.radians(angle_deg) / 2)
    return q


# ------------------------------------------------------------------------------ documented defaults
def test_documented_defaults():
    """The module docstring's table: PX4 v1.14 defaults, PX4's @min/@max, slungload's hard limits and defaults."""
    assert PX4_DEFAULTS == {"MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5,
                            "MPC_TILTMAX_AIR": 45.0, "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0}
    assert PX4_RANGES == {"MPC_XY_VEL_MAX": (0.0, 20.0), "MPC_Z_VEL_MAX_UP": (0.5, 8.0),
                          "MPC_Z_VEL_MAX_DN": (0.5, 4.0), "MPC_TILTMAX_AIR": (20.0, 89.0),
                          "MC_ROLLRATE_MAX": (0.0, 1800.0), "MC_PITCHRATE_MAX": (0.0, 1800.0)}
    assert HARD_LIMITS == {"max_horizontal_speed_m_s": 20.0, "max_climb_speed_m_s": 8.0,
                           "max_descent_speed_m_s": 4.0, "max_tilt_deg": 60.0, "max_body_rate_deg_s": 720.0}
    e = Envelope.from_vehicle(V)
    assert (e.max_horizontal_speed_m_s, e.max_climb_speed_m_s, e.max_descent_speed_m_s, e.max_tilt_deg,
            e.max_body_rate_deg_s) == (12.0, 3.0, 1.5, 45.0, 220.0)
    assert (e.min_quad_height_m, e.min_payload_height_m, e.max_distance_from_start_m, e.max_tracking_error_m,
            e.max_swing_deg, e.max_telemetry_age_s, e.on_breach) == (2.0, 0.5, 200.0, 5.0, 80.0, 0.4, "HOLD")
    assert BREACH_ACTIONS == ("HOLD", "LAND", "STOP")
    for fld in ("max_tilt_deg", "max_body_rate_deg_s"):
        assert "PX4 default" in e.origin(fld)
    assert e.origin("min_quad_height_m") == "slungload default"
    d = _envelope(payload_below_quad_m=0.0)
    assert (d.min_quad_height_m, d.min_payload_height_m, d.max_distance_from_start_m, d.max_tracking_error_m,
            d.max_swing_deg, d.max_telemetry_age_s, d.on_breach) == (2.0, 0.5, 200.0, 5.0, 80.0, 0.4, "HOLD")


# ------------------------------------------------------------------------------ validation
def test_fields_must_be_finite_and_not_negative():
    """0 is a valid limit (">= 0"); a negative, non-finite, boolean or non-number value is refused."""
    zero = _envelope(min_payload_height_m=0.0, min_quad_height_m=0.0, thrust_min_m_s2=0.0,
                     payload_below_quad_m=0.0, max_distance_from_start_m=0)
    assert zero.min_payload_height_m == 0.0 and zero.thrust_min_m_s2 == 0.0
    for bad in (-0.01, -1e-12, float("nan"), float("inf"), True, "2", None):
        with pytest.raises(ValueError, match="min_quad_height_m"):
            _envelope(min_quad_height_m=bad)
    with pytest.raises(ValueError, match="payload_below_quad_m"):
        _envelope(payload_below_quad_m=-0.1)


def test_thrust_max_must_exceed_thrust_min():
    assert _envelope(thrust_min_m_s2=5.0, thrust_max_m_s2=5.0 + 1e-9).thrust_max_m_s2 > 5.0
    for lo, hi in ((5.0, 5.0), (6.0, 5.0)):
        with pytest.raises(ValueError, match="must exceed"):
            _envelope(thrust_min_m_s2=lo, thrust_max_m_s2=hi)


def test_on_breach_must_be_a_known_action():
    for action in BREACH_ACTIONS:
        assert _envelope(on_breach=action).on_breach == action
    for bad in ("hold", "RTL", ""):
        with pytest.raises(ValueError, match="on_breach"):
            _envelope(on_breach=bad)


# ------------------------------------------------------------------------------ reading PX4 parameters
PARAM_FIELD = {"MPC_XY_VEL_MAX": "max_horizontal_speed_m_s", "MPC_Z_VEL_MAX_UP": "max_climb_speed_m_s",
               "MPC_Z_VEL_MAX_DN": "max_descent_speed_m_s", "MPC_TILTMAX_AIR": "max_tilt_deg"}


@pytest.mark.parametrize("name", sorted(PARAM_FIELD))
def test_px4_range_bounds_are_inclusive_on_both_sides(name):
    """A value at PX4's @min or @max is taken (up to the hard limit); one just outside is not (PX4's default)."""
    fld = PARAM_FIELD[name]
    lo, hi = PX4_RANGES[name]
    hard = HARD_LIMITS[fld]
    inside = [hi] + ([lo] if lo > 0 else [])
    for v in inside:
        e = Envelope.from_vehicle(V, {name: v})
        assert getattr(e, fld) == min(v, hard), v
        assert "PX4 default" not in e.origin(fld)
    outside = [hi * (1 + 1e-6), hi + 1.0] + ([lo * (1 - 1e-6), lo - 0.1] if lo > 0 else [0.0, -1.0])
    for v in outside:
        e = Envelope.from_vehicle(V, {name: v})
        assert getattr(e, fld) == PX4_DEFAULTS[name], v
        assert "outside PX4's range" in e.origin(fld)
    for v in (float("nan"), float("inf"), True, "5"):
        assert getattr(Envelope.from_vehicle(V, {name: v}), fld) == PX4_DEFAULTS[name]


def test_a_value_at_the_hard_limit_is_the_vehicles_own():
    """Exactly at slungload's hard limit is not looser than it: taken, its origin the vehicle; just above is cut."""
    e = Envelope.from_vehicle(V, {"MPC_TILTMAX_AIR": 60.0, "MPC_Z_VEL_MAX_DN": 4.0})
    assert e.max_tilt_deg == 60.0 and e.origin("max_tilt_deg") == "MPC_TILTMAX_AIR from the vehicle"
    assert e.max_descent_speed_m_s == 4.0 and "hard limit" not in e.origin("max_descent_speed_m_s")
    e = Envelope.from_vehicle(V, {"MPC_TILTMAX_AIR": 60.5, "MPC_Z_VEL_MAX_UP": 7.9})
    assert e.max_tilt_deg == 60.0 and "hard limit" in e.origin("max_tilt_deg")
    assert e.max_climb_speed_m_s == 7.9                     # below the hard limit of 8: the vehicle's
    assert e.origin("max_climb_speed_m_s") == "MPC_Z_VEL_MAX_UP from the vehicle"


def test_body_rate_is_the_smaller_of_roll_and_pitch_rate():
    """Either axis may be the limiting one: the envelope takes the smaller, whichever it is."""
    e = Envelope.from_vehicle(V, {"MC_ROLLRATE_MAX": 300.0, "MC_PITCHRATE_MAX": 200.0})
    assert e.max_body_rate_deg_s == 200.0 and "MC_PITCHRATE_MAX" in e.origin("max_body_rate_deg_s")
    e = Envelope.from_vehicle(V, {"MC_ROLLRATE_MAX": 150.0, "MC_PITCHRATE_MAX": 400.0})
    assert e.max_body_rate_deg_s == 150.0 and "MC_ROLLRATE_MAX" in e.origin("max_body_rate_deg_s")
    assert Envelope.from_vehicle(V, {"MC_ROLLRATE_MAX": 1000.0}).max_body_rate_deg_s == 220.0   # pitch: default
    assert Envelope.from_vehicle(V, {"MC_ROLLRATE_MAX": 0.0}).max_body_rate_deg_s == 220.0      # 0: not a rate


# ------------------------------------------------------------------------------ geometry from the vehicle
def test_payload_depth_uses_the_vertical_offsets_only():
    """payload_below_quad_m = r_Q^{q1}_z + l_1^0 - r_P^{p1}_z (NED z down): horizontal offsets do not count."""
    v = V.with_cable(quad_attachment_m=(0.3, 0.2, 0.1), payload_attachment_m=(0.07, 0.09, -0.02),
                     unstretched_length_m=2.0)
    assert Envelope.from_vehicle(v).payload_below_quad_m == pytest.approx(0.1 + 2.0 + 0.02)


def test_payload_depth_is_never_negative():
    """A geometry putting the payload's centre above the quadrotor's is taken as 0 m below, not a height bonus."""
    v = V.with_cable(quad_attachment_m=(0.0, 0.0, -0.5), payload_attachment_m=(0.0, 0.0, 0.2),
                     unstretched_length_m=0.1)
    assert Envelope.from_vehicle(v).payload_below_quad_m == 0.0


def test_thrust_bounds_scale_with_total_mass():
    """eq. (4.21): mass-normalised over quadrotor plus payload (the payload is carried)."""
    heavy = V.replace(payload_mass_kg=V.payload_mass_kg + 1.75)
    e, eh = Envelope.from_vehicle(V), Envelope.from_vehicle(heavy)
    ratio = V.total_mass_kg / heavy.total_mass_kg
    assert eh.thrust_max_m_s2 == pytest.approx(e.thrust_max_m_s2 * ratio)
    assert eh.thrust_min_m_s2 == pytest.approx(e.thrust_min_m_s2 * ratio)


# ------------------------------------------------------------------------------ [limits]
def test_tightening_to_the_same_value_is_allowed_and_looser_on_either_side_is_not():
    e = Envelope.from_vehicle(V)
    same = e.tightened({"max_tracking_error_m": 5.0, "min_quad_height_m": 2.0, "thrust_min_m_s2": e.thrust_min_m_s2})
    assert same.max_tracking_error_m == 5.0 and same.min_quad_height_m == 2.0
    t = e.tightened({"max_swing_deg": 79.0, "min_quad_height_m": 2.5, "thrust_max_m_s2": e.thrust_max_m_s2 - 1})
    assert (t.max_swing_deg, t.min_quad_height_m) == (79.0, 2.5)
    for key, v in (("max_swing_deg", 80.001), ("min_quad_height_m", 1.999), ("thrust_min_m_s2", 0.0),
                   ("min_payload_height_m", 0.0), ("max_telemetry_age_s", 1.0)):
        with pytest.raises(ValueError, match=f"{key}: .* is looser than"):
            e.tightened({key: v}, "s.toml")
    assert e.tightened({}) is e and e.tightened(None) is e
    with pytest.raises(ValueError, match="unknown key 'payload_below_quad_m'"):
        e.tightened({"payload_below_quad_m": 0.5})


def test_tightening_keeps_the_other_origins():
    e = Envelope.from_vehicle(V, {"MPC_TILTMAX_AIR": 30.0})
    t = e.tightened({"max_swing_deg": 50.0}, "s.toml")
    assert t.origin("max_swing_deg") == "[limits] of s.toml"
    assert t.origin("max_tilt_deg") == "MPC_TILTMAX_AIR from the vehicle"
    assert t.origin("nope") == ""


# ------------------------------------------------------------------------------ tilt
def test_tilt_of_thrust_direction_signs_and_axes():
    """NED: upward acceleration (a_z < 0) keeps the thrust vertical; any horizontal axis tilts it alike;
    free fall (zero thrust) counts as the worst tilt, never as NaN (which would pass every limit)."""
    g = 9.81
    assert tilt_deg([0.0, 0.0, -5.0], g) == pytest.approx(0.0, abs=1e-9)
    assert tilt_deg([0.0, 0.0, 5.0], g) == pytest.approx(0.0, abs=1e-9)           # thrust still up
    assert tilt_deg([0.0, -g, 0.0], g) == pytest.approx(45.0)
    assert tilt_deg([g * math.sqrt(3.0), 0.0, 0.0], g) == pytest.approx(60.0)
    assert float(tilt_deg([0.0, 0.0, g], g)) == 180.0
    many = tilt_deg([[0.0, 0.0, 0.0], [g, 0.0, 0.0], [0.0, 0.0, g]], g)
    assert np.allclose(many, [0.0, 45.0, 180.0])


def test_quad_tilt_counts_roll_and_pitch_not_yaw():
    """R_33 = 1 - 2 (q_x^2 + q_y^2): roll and pitch tilt the body z axis, yaw does not."""
    assert quad_tilt_deg(_quat(1, 30.0)) == pytest.approx(30.0)        # pitch
    assert quad_tilt_deg(_quat(0, -50.0)) == pytest.approx(50.0)       # roll, other way
    assert quad_tilt_deg(_quat(2, 90.0)) == pytest.approx(0.0, abs=1e-6)
    assert quad_tilt_deg(LEVEL) == 0.0
    assert quad_tilt_deg(_quat(0, 180.0)) == pytest.approx(180.0)     # upside down


# ------------------------------------------------------------------------------ monitor
def test_each_limit_is_not_breached_at_its_value_and_breached_beyond_it():
    """Maxima breach strictly above, floors strictly below: a value exactly at the limit is inside."""
    e = Envelope.from_vehicle(V)
    up = [0.0, 0.0, -10.0]
    at = [
        dict(quad_position=[3.0, 4.0, -10.0], reference_position=[0.0, 0.0, -10.0]),    # 5 m exactly
        dict(quad_position=[0.0, 0.0, -2.0], reference_position=[0.0, 0.0, -2.0]),      # quad 2 m
        dict(quad_position=up, reference_position=up, swing_deg=80.0),
        dict(quad_position=up, reference_position=up, telemetry_age_s=0.4),
        dict(quad_position=up, reference_position=up, payload_position=[0.0, 0.0, -0.5]),
    ]
    for kw in at:
        assert EnvelopeMonitor(e).update(1.0, quad_quaternion=LEVEL, **kw) is None, kw
    beyond = [
        ("tracking_error_m", dict(quad_position=[3.0, 4.01, -10.0], reference_position=[0.0, 0.0, -10.0])),
        ("quad_height_m", dict(quad_position=[0.0, 0.0, -1.99], reference_position=[0.0, 0.0, -2.0])),
        ("swing_deg", dict(quad_position=up, reference_position=up, swing_deg=80.01)),
        ("telemetry_age_s", dict(quad_position=up, reference_position=up, telemetry_age_s=0.41)),
        ("payload_height_m", dict(quad_position=up, reference_position=up, payload_position=[0.0, 0.0, -0.49])),
    ]
    for what, kw in beyond:
        b = EnvelopeMonitor(e).update(1.0, quad_quaternion=LEVEL, **kw)
        assert b is not None and b.what == what, (what, b)
    assert EnvelopeMonitor(e).update(1.0, up, _quat(1, 44.0), up) is None
    assert EnvelopeMonitor(e).update(1.0, up, _quat(1, 46.0), up).what == "tilt_deg"


def test_tracking_error_is_horizontal_on_either_axis():
    """The tracking limit is on the XY error (docs/schedule.md: max XY error); a height error is not one."""
    e = Envelope.from_vehicle(V)
    mon = EnvelopeMonitor(e)
    assert mon.update(1.0, [0.0, 0.0, -10.0], LEVEL, [0.0, 0.0, -20.0]) is None
    assert mon.update(1.1, [0.0, 0.0, -10.0], LEVEL, [0.0, 5.5, -10.0]).what == "tracking_error_m"
    assert EnvelopeMonitor(e).update(1.0, [-5.5, 0.0, -10.0], LEVEL, [0.0, 0.0, -10.0]).what == "tracking_error_m"
    far = [120.0, -80.0, -10.0]                     # on its reference, far from the start: no error
    assert EnvelopeMonitor(e).update(1.0, far, LEVEL, far) is None
    b = EnvelopeMonitor(e).update(1.0, [126.0, -88.0, -10.0], LEVEL, far)
    assert b is not None and b.what == "tracking_error_m" and b.value == pytest.approx(10.0)


def test_payload_height_estimate_and_measurement():
    """Without a payload position the payload is taken payload_below_quad_m below the quadrotor (the
    conservative, hanging depth); a measured (finite) payload position replaces the estimate."""
    e = Envelope.from_vehicle(V).tightened({"min_payload_height_m": 1.0})
    assert EnvelopeMonitor(e).update(1.0, [0, 0, -2.3], LEVEL, [0, 0, -2.3]) is None          # 1.1 m
    b = EnvelopeMonitor(e).update(1.0, [0, 0, -2.1], LEVEL, [0, 0, -2.1])                     # 0.9 m
    assert b is not None and b.what == "payload_height_m" and b.value == pytest.approx(0.9)
    assert "<" in b.message
    swung_up = EnvelopeMonitor(e).update(1.0, [0, 0, -2.1], LEVEL, [0, 0, -2.1], payload_position=[1.0, 0.0, -1.5])
    assert swung_up is None
    b = EnvelopeMonitor(e).update(1.0, [0, 0, -2.1], LEVEL, [0, 0, -2.1], payload_position=[np.nan, 0.0, -1.5])
    assert b is not None and b.what == "payload_height_m"                    # unusable: the estimate again
    b = EnvelopeMonitor(e).update(1.0, [0, 0, -10.0], LEVEL, [0, 0, -10.0], payload_position=[0.0, 0.0, -0.8])
    assert b is not None and b.what == "payload_height_m" and b.value == pytest.approx(0.8)


def test_unknown_values_are_breaches_except_an_unknown_swing():
    """A non-finite position breaches (a maximum as +inf, a floor as -inf); an infinite telemetry age
    breaches; a NaN swing or age means "not measured" and is not checked."""
    e = Envelope.from_vehicle(V)
    up = [0.0, 0.0, -10.0]
    b = EnvelopeMonitor(e).update(1.0, [np.nan, 0.0, -10.0], LEVEL, up)
    assert b is not None and b.what == "tracking_error_m" and b.value == math.inf
    mon = EnvelopeMonitor(e)
    b = mon.update(1.0, [0.0, 0.0, np.nan], LEVEL, [0.0, 0.0, np.nan])
    assert b is not None and b.what == "quad_height_m" and b.value == -math.inf
    b = EnvelopeMonitor(e).update(1.0, up, LEVEL, up, telemetry_age_s=math.inf)
    assert b is not None and b.what == "telemetry_age_s"
    mon = EnvelopeMonitor(e)
    assert mon.update(1.0, up, LEVEL, up, swing_deg=float("nan"), telemetry_age_s=float("nan")) is None
    assert "envelope_margin_swing_deg" not in mon.margins()
    assert "envelope_margin_telemetry_age_s" not in mon.margins()


def test_stale_telemetry_is_reported_before_what_it_shows():
    """Telemetry too old is the breach named even when the stale state also shows another one."""
    e = Envelope.from_vehicle(V)
    b = EnvelopeMonitor(e).update(1.0, [9.0, 0, -10], LEVEL, [0, 0, -10], swing_deg=100.0, telemetry_age_s=1.0)
    assert b.what == "telemetry_age_s" and b.limit == 0.4 and b.unit == "s"
    b = EnvelopeMonitor(e).update(1.0, [9.0, 0, -10], LEVEL, [0, 0, -10], swing_deg=100.0)
    assert b.what == "tracking_error_m" and b.limit == 5.0 and b.unit == "m" and b.t_s == 1.0


def test_margins_keep_the_worst_value_each_way():
    """Margins are limit - worst for maxima (largest value seen) and worst - limit for floors (lowest seen),
    in the limit's unit; positive when inside, negative after a breach."""
    e = Envelope.from_vehicle(V)
    mon = EnvelopeMonitor(e)
    mon.update(1.0, [1.0, 0.0, -10.0], _quat(0, 10.0), [0.0, 0.0, -10.0], swing_deg=30.0, telemetry_age_s=0.1)
    mon.update(2.0, [2.0, 0.0, -4.0], _quat(0, 20.0), [0.0, 0.0, -4.0], swing_deg=50.0, telemetry_age_s=0.3,
               payload_position=[0.0, 0.0, -3.0])
    mon.update(3.0, [0.5, 0.0, -8.0], LEVEL, [0.0, 0.0, -8.0], swing_deg=10.0, telemetry_age_s=0.05,
               payload_position=[0.0, 0.0, -7.0])
    m = mon.margins()
    assert m["envelope_margin_tracking_error_m"] == pytest.approx(5.0 - 2.0)
    assert m["envelope_margin_tilt_deg"] == pytest.approx(45.0 - 20.0)
    assert m["envelope_margin_swing_deg"] == pytest.approx(80.0 - 50.0)
    assert m["envelope_margin_telemetry_age_s"] == pytest.approx(0.4 - 0.3)
    assert m["envelope_margin_quad_height_m"] == pytest.approx(4.0 - 2.0)
    assert m["envelope_margin_payload_height_m"] == pytest.approx(3.0 - 0.5)          # measured, not estimated
    assert set(m) == {f"envelope_margin_{w}" for w in ("tracking_error_m", "tilt_deg", "swing_deg",
                                                       "telemetry_age_s", "quad_height_m", "payload_height_m")}
    assert EnvelopeMonitor(e).margins() == {}


def test_breach_message_names_the_side():
    from companion.envelope import Breach
    assert Breach("quad_height_m", 1.5, 2.0, 3.0, "m").message == "envelope: quad_height_m 1.5 m < 2 m at t = 3.00 s"
    assert Breach("tilt_deg", 50.0, 45.0, 1.0, "deg").message == "envelope: tilt_deg 50 deg > 45 deg at t = 1.00 s"


def test_units_of_the_limits():
    from companion.envelope import LIMIT_KEYS, MIN_KEYS, UNITS
    assert UNITS["max_tilt_deg"] == "deg" and UNITS["max_body_rate_deg_s"] == "deg/s"
    assert UNITS["thrust_max_m_s2"] == "m/s^2" and UNITS["max_climb_speed_m_s"] == "m/s"
    assert UNITS["max_telemetry_age_s"] == "s" and UNITS["min_quad_height_m"] == "m"
    assert set(MIN_KEYS) <= set(LIMIT_KEYS) and "payload_below_quad_m" not in LIMIT_KEYS
    assert "on_breach" not in LIMIT_KEYS and "origins" not in LIMIT_KEYS
    assert dataclasses.is_dataclass(Envelope)
