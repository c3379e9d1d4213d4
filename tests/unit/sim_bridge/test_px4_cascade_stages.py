"""Stage-by-stage claims of the emulated PX4 cascade: per axis, per sign, each limit on both sides.

Complements ``test_px4_cascade.py`` (whole-stage claims and vehicle runs). The defaults are PX4's
documented parameter defaults (mc_pos_control / mc_att_control / mc_rate_control /
flight_mode_manager params); the behaviour is that of PositionControl.cpp, ControlMath.cpp,
AttitudeControl.cpp, rate_control.cpp and ControlAllocationPseudoInverse.cpp. NED / FRD frames.
"""
import math

import numpy as np
import pytest

from companion.control.allocation import mixer_matrix
from companion.frames import euler_to_quat, quat_from_axis_angle, quat_multiply, quat_to_rotation
from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot.px4_attitude import AttitudeGains, attitude_rate_setpoint, quat_between
from sim_bridge.vehicle.autopilot.px4_position import (
    PositionControl, PositionGains, bodyz_to_quaternion, constrain_xy, limit_tilt,
)
from sim_bridge.vehicle.autopilot.px4_rate import Allocation, RateControl, RateGains
from sim_bridge.vehicle.autopilot.smoothing import PositionSmoother, SmoothingLimits, filter_bandwidth

G = 9.80665
NAN3 = np.full(3, np.nan)
ZERO = np.zeros(3)
PELICAN = VehicleParams.from_toml()
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def _tilt_deg(thr):
    return math.degrees(math.atan2(math.hypot(thr[0], thr[1]), -thr[2]))


# ================================================================== mc_pos_control
def test_position_gains_defaults_are_px4s():
    g = PositionGains()
    assert g.pos_p == (0.95, 0.95, 1.0)                       # MPC_XY_P, MPC_Z_P
    assert g.vel_p == (1.8, 1.8, 4.0)                         # MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC
    assert g.vel_i == (0.4, 0.4, 2.0)                         # MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
    assert g.vel_d == (0.2, 0.2, 0.0)                         # MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC
    assert (g.vel_max_xy_m_s, g.vel_max_up_m_s, g.vel_max_down_m_s) == (12.0, 3.0, 1.5)
    assert math.degrees(g.tilt_max_rad) == pytest.approx(45.0)  # MPC_TILTMAX_AIR
    assert (g.hover_thrust, g.thrust_min, g.thrust_max, g.thrust_xy_margin) == (0.5, 0.12, 1.0, 0.3)


def test_position_gains_from_params_take_each_parameter_to_its_axis():
    p = {"MPC_XY_P": 0.7, "MPC_Z_P": 1.1, "MPC_XY_VEL_P_ACC": 2.1, "MPC_Z_VEL_P_ACC": 5.0,
         "MPC_XY_VEL_I_ACC": 0.6, "MPC_Z_VEL_I_ACC": 1.5, "MPC_XY_VEL_D_ACC": 0.3, "MPC_Z_VEL_D_ACC": 0.1,
         "MPC_XY_VEL_MAX": 8.0, "MPC_Z_VEL_MAX_UP": 2.5, "MPC_Z_VEL_MAX_DN": 1.0, "MPC_TILTMAX_AIR": 30.0,
         "MPC_THR_HOVER": 0.45, "MPC_THR_MIN": 0.1, "MPC_THR_MAX": 0.9, "MPC_THR_XY_MARG": 0.2}
    g = PositionGains.from_params(p)
    assert g == PositionGains((0.7, 0.7, 1.1), (2.1, 2.1, 5.0), (0.6, 0.6, 1.5), (0.3, 0.3, 0.1), 8.0, 2.5, 1.0,
                              math.radians(30.0), 0.45, 0.1, 0.9, 0.2)


def test_constrain_xy_near_parallel_vectors_still_keep_v0_whole():
    # v1 close to (but not equal to) v0: v0 is kept whole, v1 shortened along its own direction
    v0, v1 = np.array([1.0, 0.0]), np.array([1.5, 0.5])
    out = constrain_xy(v0, v1, 2.0)
    assert np.linalg.norm(out) == pytest.approx(2.0)
    d = out - v0
    assert d[0] * v1[1] - d[1] * v1[0] == pytest.approx(0.0, abs=1e-12) and d @ v1 > 0
    # v0 zero: v1's direction at the limit
    assert np.allclose(constrain_xy(np.zeros(2), np.array([0.0, 9.0]), 3.0), [0.0, 3.0])
    # v0 exactly at the limit (PX4: |v0| >= max): v0 is the answer, even with v1 pointing back
    assert np.allclose(constrain_xy(np.array([3.0, 4.0]), np.array([0.0, -20.0]), 5.0), [3.0, 4.0])
    # v0 alone over the limit: v0's direction at the limit (v1 dropped)
    assert np.allclose(constrain_xy(np.array([0.0, -6.0]), np.array([4.0, 0.0]), 3.0), [0.0, -3.0])


def test_limit_tilt_leaves_small_tilts_and_limits_large_ones_per_axis():
    z = np.array([0.0, 0.0, 1.0])
    small = np.array([0.0, math.sin(0.3), math.cos(0.3)])
    assert np.allclose(limit_tilt(small, z, math.radians(45.0)), small)
    big = np.array([-1.0, 1.0, 0.1]) / np.linalg.norm([-1.0, 1.0, 0.1])
    out = limit_tilt(big, z, math.radians(30.0))
    assert math.degrees(math.acos(out[2])) == pytest.approx(30.0)
    assert out[0] == pytest.approx(-out[1]) and out[0] < 0      # same azimuth, only the tilt reduced


def test_bodyz_attitude_tilts_the_right_way():
    # body z (0.2, 0, 1): thrust (along -z_body) points south and up: nose up, body x tips towards -z_NED
    bz = np.array([0.2, 0.0, 1.0]) / np.linalg.norm([0.2, 0.0, 1.0])
    r = quat_to_rotation(bodyz_to_quaternion(bz, 0.0))
    assert np.allclose(r[:, 2], bz) and np.allclose(r @ r.T, np.eye(3))
    assert r[2, 0] < 0 and r[0, 0] > 0.9 and abs(r[1, 0]) < 1e-12     # heading north, pitched up
    r = quat_to_rotation(bodyz_to_quaternion(np.array([0.0, -0.3, 1.0]), math.radians(90.0)))
    assert np.allclose(r[:, 2], np.array([0.0, -0.3, 1.0]) / np.linalg.norm([0.0, -0.3, 1.0]))
    assert r[1, 0] > 0.9                                        # heading east


def test_position_p_acts_per_axis():
    g = PositionGains(pos_p=(0.5, 0.7, 0.9))
    pc = PositionControl()
    pc.update(0.01, g, ZERO, ZERO, ZERO, np.array([1.0, -2.0, 0.5]), NAN3, NAN3)
    assert pc.vel_sp == pytest.approx([0.5, -1.4, 0.45])
    # the position error is the setpoint minus the position (not the other way round)
    pc.update(0.01, g, np.array([2.0, 1.0, -1.0]), ZERO, ZERO, ZERO, NAN3, NAN3)
    assert pc.vel_sp == pytest.approx([-1.0, -0.7, 0.9])


@pytest.mark.parametrize("dz, expected", [(100.0, 1.5), (-100.0, -3.0), (1.2, 1.2), (-2.5, -2.5)])
def test_vertical_velocity_limits_down_and_up(dz, expected):
    """MPC_Z_VEL_MAX_DN (1.5) limits descending (+z), MPC_Z_VEL_MAX_UP (3) climbing; inside them no change."""
    pc = PositionControl()
    pc.update(0.01, PositionGains(), ZERO, ZERO, ZERO, np.array([0.0, 0.0, dz]), NAN3, NAN3)
    assert pc.vel_sp[2] == pytest.approx(expected)


def test_horizontal_velocity_limit_is_mpc_xy_vel_max_12():
    pc = PositionControl()
    pc.update(0.01, PositionGains(), ZERO, ZERO, ZERO, np.array([0.0, -100.0, 0.0]), NAN3, NAN3)
    assert pc.vel_sp[0:2] == pytest.approx([0.0, -12.0])
    pc.update(0.01, PositionGains(), ZERO, ZERO, ZERO, np.array([0.0, -10.0, 0.0]), NAN3, NAN3)
    assert pc.vel_sp[1] == pytest.approx(-9.5)                  # below the limit: MPC_XY_P * error


def test_velocity_pid_per_axis_and_signs():
    g = PositionGains(vel_p=(1.0, 2.0, 3.0), vel_i=(0.0, 0.0, 0.0), vel_d=(0.5, 0.25, 0.1), hover_thrust=0.5)
    pc = PositionControl()
    # tracking the setpoint exactly: no acceleration, the thrust holds the weight
    v = np.array([1.0, -2.0, 0.5])
    thr = pc.update(0.01, g, ZERO, v, ZERO, NAN3, v, NAN3)
    assert pc.acc_sp == pytest.approx([0.0, 0.0, 0.0], abs=1e-12) and thr == pytest.approx([0.0, 0.0, -0.5])
    # P per axis on setpoint - velocity
    pc.update(0.01, g, ZERO, np.array([0.2, 0.1, -0.1]), ZERO, NAN3, np.array([0.4, -0.1, 0.1]), NAN3)
    assert pc.acc_sp == pytest.approx([0.2, -0.4, 0.6])
    # D on the error's derivative: an estimated acceleration is opposed
    pc.update(0.01, g, ZERO, ZERO, np.array([1.0, -2.0, 3.0]), NAN3, ZERO, NAN3)
    assert pc.acc_sp == pytest.approx([-0.5, 0.5, -0.3])


def test_velocity_integral_per_axis_adds_to_the_acceleration():
    g = PositionGains(vel_p=(1.0, 1.0, 1.0), vel_i=(0.5, 1.0, 2.0), vel_d=(0.0, 0.0, 0.0), hover_thrust=0.5)
    pc = PositionControl()
    e = np.array([0.2, -0.3, 0.0])          # level flight: the thrust produces the demanded acceleration
    pc.update(0.1, g, ZERO, ZERO, ZERO, NAN3, e, NAN3)
    assert pc.vel_int == pytest.approx([0.5 * 0.2 * 0.1, -1.0 * 0.3 * 0.1, 0.0])
    pc.update(0.1, g, ZERO, ZERO, ZERO, NAN3, e, NAN3)
    assert pc.acc_sp == pytest.approx(e + np.array([0.01, -0.03, 0.0]))    # P e + the integral so far
    # vertical integral of either sign integrates exactly (no scaling of its value) and adds to the demand
    for ez in (0.4, -0.4):
        pc = PositionControl()
        pc.update(0.1, g, ZERO, ZERO, ZERO, NAN3, np.array([0.0, 0.0, ez]), NAN3)
        assert pc.vel_int[2] == pytest.approx(2.0 * ez * 0.1)
        pc.update(0.1, g, ZERO, ZERO, ZERO, NAN3, np.array([0.0, 0.0, ez]), NAN3)
        assert pc.acc_sp[2] == pytest.approx(ez + 2.0 * ez * 0.1)


def test_collective_thrust_is_hover_thrust_per_g():
    h = 0.4
    g = PositionGains(hover_thrust=h)
    pc = PositionControl()
    thr = pc.update(0.01, g, ZERO, ZERO, ZERO, NAN3, NAN3, np.array([0.0, 0.0, -2.0]))     # 2 m/s^2 up
    assert thr == pytest.approx([0.0, 0.0, -h * (1.0 + 2.0 / G)])
    thr = pc.update(0.01, g, ZERO, ZERO, ZERO, NAN3, NAN3, np.array([0.0, 0.0, 2.0]))      # 2 m/s^2 down
    assert thr == pytest.approx([0.0, 0.0, -h * (1.0 - 2.0 / G)])
    # horizontal acceleration tilts: tan(tilt) = a / g, the vertical still holds the weight; y and x alike
    thr = pc.update(0.01, g, ZERO, ZERO, ZERO, NAN3, NAN3, np.array([0.0, -3.0, 0.0]))
    assert thr[0] == pytest.approx(0.0) and thr[1] == pytest.approx(-h * 3.0 / G) and thr[2] == pytest.approx(-h)


def test_thrust_floor_is_mpc_thr_min_and_free_fall_demand_keeps_the_axis():
    g = PositionGains(hover_thrust=0.5, thrust_min=0.12)
    pc = PositionControl()
    thr = pc.update(0.01, g, ZERO, ZERO, ZERO, NAN3, NAN3, np.array([0.0, 0.0, 30.0]))    # > g downwards
    assert thr == pytest.approx([0.0, 0.0, -0.12])
    # MPC_THR_MIN 0: PX4 keeps at least 10e-4 so that the thrust vector still gives the attitude
    g0 = PositionGains(hover_thrust=0.5, thrust_min=0.0)
    thr = pc.update(0.01, g0, ZERO, ZERO, ZERO, NAN3, NAN3, np.array([1.0, 0.0, 30.0]))
    assert np.linalg.norm(thr) == pytest.approx(10e-4)
    assert thr[2] < 0 and thr[0] > 0                           # still up and tilted towards the (north) demand


def test_thrust_ceiling_is_mpc_thr_max_with_and_without_horizontal_demand():
    g = PositionGains(hover_thrust=0.4, thrust_max=0.8, thrust_xy_margin=0.3)
    pc = PositionControl()
    thr = pc.update(0.01, g, ZERO, ZERO, ZERO, NAN3, NAN3, np.array([0.0, 0.0, -40.0]))
    assert thr == pytest.approx([0.0, 0.0, -0.8])
    # with a horizontal demand the margin 0.3 is kept and the total is MPC_THR_MAX
    thr = pc.update(0.01, g, ZERO, ZERO, ZERO, NAN3, NAN3, np.array([0.0, 8.0, -40.0]))
    assert np.linalg.norm(thr) == pytest.approx(0.8) and thr[1] == pytest.approx(0.3)
    assert -thr[2] == pytest.approx(math.sqrt(0.8 ** 2 - 0.3 ** 2))


def test_horizontal_demand_below_the_margin_takes_only_what_it_needs():
    """MPC_THR_XY_MARG is an upper bound on what the vertical gives up: a smaller demand takes only itself."""
    h = 0.4
    g = PositionGains(hover_thrust=h)
    pc = PositionControl()
    a_z = -40.0
    coll = a_z * h / G - h
    ax = 0.1 * G / -coll                                       # horizontal thrust 0.1 before the limits
    thr = pc.update(0.01, g, ZERO, ZERO, ZERO, NAN3, NAN3, np.array([ax, 0.0, a_z]))
    assert thr[0] == pytest.approx(0.1, rel=1e-6)
    assert -thr[2] == pytest.approx(math.sqrt(1.0 - 0.1 ** 2), rel=1e-9)


def test_vertical_anti_windup_on_both_thrust_limits():
    g = PositionGains(hover_thrust=0.5, vel_i=(0.4, 0.4, 2.0))
    dt = 0.1
    # at the lower limit (MPC_THR_MIN) a further downward wish (e_z > 0) does not wind up ...
    pc = PositionControl()
    pc.update(dt, g, ZERO, ZERO, ZERO, NAN3, np.array([0.0, 0.0, 0.2]), np.array([0.0, 0.0, 30.0]))
    assert pc.vel_int[2] == 0.0
    # ... but an upward one (e_z < 0) integrates (it unwinds)
    pc = PositionControl()
    pc.update(dt, g, ZERO, ZERO, ZERO, NAN3, np.array([0.0, 0.0, -0.2]), np.array([0.0, 0.0, 30.0]))
    assert pc.vel_int[2] == pytest.approx(2.0 * -0.2 * dt)
    # at the upper limit (MPC_THR_MAX) a further upward wish does not wind up ...
    pc = PositionControl()
    pc.update(dt, g, ZERO, ZERO, ZERO, NAN3, np.array([0.0, 0.0, -0.2]), np.array([0.0, 0.0, -40.0]))
    assert pc.vel_int[2] == 0.0
    # ... a small downward one integrates
    pc = PositionControl()
    pc.update(dt, g, ZERO, ZERO, ZERO, NAN3, np.array([0.0, 0.0, 0.03]), np.array([0.0, 0.0, -40.0]))
    assert pc.vel_int[2] == pytest.approx(2.0 * 0.03 * dt)
    # between the limits both signs integrate
    pc = PositionControl()
    pc.update(dt, g, ZERO, ZERO, ZERO, NAN3, np.array([0.0, 0.0, 0.03]), NAN3)
    assert pc.vel_int[2] == pytest.approx(2.0 * 0.03 * dt)


def test_horizontal_tracking_anti_windup_on_the_east_axis():
    h = 0.4
    g = PositionGains(hover_thrust=h, vel_i=(0.4, 0.4, 2.0), vel_d=(0.0, 0.0, 0.0))
    pc = PositionControl()
    dt = 0.01
    thr = pc.update(dt, g, ZERO, ZERO, ZERO, NAN3, np.array([0.0, -10.0, 0.0]), NAN3)
    assert _tilt_deg(thr) == pytest.approx(45.0) and thr[1] < 0 and thr[0] == pytest.approx(0.0)
    produced = thr[1] * G / h                                  # -g tan 45
    assert pc.vel_int[1] == pytest.approx(0.4 * dt * (-10.0 - 2.0 / 1.8 * (-18.0 - produced)))
    assert pc.vel_int[0] == 0.0


# ================================================================== mc_att_control
def test_attitude_gains_defaults_are_px4s():
    g = AttitudeGains()
    assert g.p == (4.0, 4.0, 2.8) and g.yaw_weight == 0.4         # MC_ROLL_P, MC_PITCH_P, MC_YAW_P, MC_YAW_WEIGHT
    assert np.degrees(g.rate_max_rad_s) == pytest.approx([220.0, 220.0, 200.0])   # MC_*RATE_MAX [deg/s]
    g = AttitudeGains.from_params({"MC_ROLL_P": 5.0, "MC_PITCH_P": 6.0, "MC_YAW_P": 2.0, "MC_YAW_WEIGHT": 0.5,
                                   "MC_ROLLRATE_MAX": 100.0, "MC_PITCHRATE_MAX": 150.0, "MC_YAWRATE_MAX": 50.0})
    assert g.p == (5.0, 6.0, 2.0) and g.yaw_weight == 0.5
    assert np.degrees(g.rate_max_rad_s) == pytest.approx([100.0, 150.0, 50.0])


@pytest.mark.parametrize("v1, v2", [((0.0, 0.0, 2.0), (0.0, 3.0, 0.0)),
                                    ((1.0, 0.0, 0.0), (-1.0, 1.0, 0.5)),     # more than 90 deg apart
                                    ((0.0, 0.5, 0.5), (1.0, 2.0, -3.0)),
                                    ((2.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),     # opposite, along x
                                    ((0.0, 0.0, 1.0), (0.0, 0.0, -4.0))])    # opposite, along z
def test_quat_between_rotates_v1_onto_v2(v1, v2):
    v1, v2 = np.array(v1), np.array(v2)
    q = quat_between(v1, v2)
    assert np.all(np.isfinite(q)) and np.linalg.norm(q) == pytest.approx(1.0)
    assert quat_to_rotation(q) @ (v1 / np.linalg.norm(v1)) == pytest.approx(v2 / np.linalg.norm(v2), abs=1e-9)
    # the shortest rotation: its axis is normal to both (its angle is the angle between them)
    angle = math.acos(np.clip(v1 @ v2 / np.linalg.norm(v1) / np.linalg.norm(v2), -1, 1))
    assert 2.0 * math.acos(min(1.0, abs(q[0]))) == pytest.approx(angle, abs=1e-6)


@pytest.mark.parametrize("axis", [0, 1])
def test_tilt_error_drives_its_own_axis_with_its_own_gain(axis):
    g = AttitudeGains(p=(3.0, 5.0, 2.0))
    for sign in (1.0, -1.0):
        e = [0.0, 0.0, 0.0]
        e[axis] = sign * math.radians(6.0)
        w = attitude_rate_setpoint(IDENTITY, euler_to_quat(*e), g)
        assert w[axis] == pytest.approx(sign * g.p[axis] * 2 * math.sin(math.radians(3.0)), rel=1e-9)
        assert w[1 - axis] == pytest.approx(0.0, abs=1e-12) and w[2] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("yaw_weight", [1.0, 0.4, 0.05, 0.001])
def test_small_yaw_errors_are_controlled_with_mc_yaw_p_whatever_the_weight(yaw_weight):
    """The weight scales the yaw error and divides the gain: for small errors the yaw gain is MC_YAW_P."""
    g = AttitudeGains(p=(4.0, 4.0, 2.8), yaw_weight=yaw_weight)
    for psi_deg in (2.0, -2.0):
        w = attitude_rate_setpoint(IDENTITY, euler_to_quat(0.0, 0.0, math.radians(psi_deg)), g)
        assert w[2] == pytest.approx(2.8 * math.radians(psi_deg), rel=2e-3)
        assert w[0:2] == pytest.approx([0.0, 0.0], abs=1e-12)


def test_yaw_weight_zero_gives_no_yaw_rate_from_a_yaw_error():
    g = AttitudeGains(yaw_weight=0.0)
    w = attitude_rate_setpoint(IDENTITY, euler_to_quat(0.0, 0.0, math.radians(30.0)), g)
    assert w == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)


def test_yaw_error_takes_the_short_way_round_and_quaternion_sign_does_not_matter():
    g = AttitudeGains()
    ref = attitude_rate_setpoint(IDENTITY, euler_to_quat(0.0, 0.0, math.radians(-10.0)), g)
    assert ref[2] < 0
    assert attitude_rate_setpoint(IDENTITY, euler_to_quat(0.0, 0.0, math.radians(350.0)), g) == pytest.approx(ref)
    qd = euler_to_quat(math.radians(10.0), math.radians(-5.0), math.radians(20.0))
    q = euler_to_quat(0.0, math.radians(3.0), math.radians(-160.0))
    assert attitude_rate_setpoint(-q, -qd, g) == pytest.approx(attitude_rate_setpoint(q, qd, g))
    assert attitude_rate_setpoint(q, -qd, g) == pytest.approx(attitude_rate_setpoint(q, qd, g))


def test_error_is_taken_in_the_body_frame():
    """Yawed 90 deg (facing east), a northward tilt setpoint is a roll for the body, not a pitch."""
    g = AttitudeGains()
    q = euler_to_quat(0.0, 0.0, math.radians(90.0))
    # the same attitude as q, then pitched -6 deg (nose down towards east) about the body y axis
    qd = euler_to_quat(0.0, math.radians(-6.0), math.radians(90.0))
    w = attitude_rate_setpoint(q, qd, g)
    assert w[1] == pytest.approx(4.0 * 2 * math.sin(math.radians(-3.0)), rel=1e-9)
    assert w[0] == pytest.approx(0.0, abs=1e-12) and w[2] == pytest.approx(0.0, abs=1e-12)


def test_yawspeed_feed_forward_is_world_z_in_the_body_frame():
    g = AttitudeGains()
    assert attitude_rate_setpoint(IDENTITY, IDENTITY, g, 0.5) == pytest.approx([0.0, 0.0, 0.5])
    roll = math.radians(30.0)
    q = euler_to_quat(roll, 0.0, 0.0)
    w = attitude_rate_setpoint(q, q, g, 1.0)
    assert w == pytest.approx([0.0, math.sin(roll), math.cos(roll)], abs=1e-12)
    pitch = math.radians(20.0)
    q = euler_to_quat(0.0, pitch, 0.0)
    assert attitude_rate_setpoint(q, q, g, 1.0) == pytest.approx([-math.sin(pitch), 0.0, math.cos(pitch)])
    assert attitude_rate_setpoint(q, q, g, math.nan) == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rate_setpoint_limited_per_axis_on_both_sides(axis):
    g = AttitudeGains(p=(4.0, 4.0, 2.8), yaw_weight=1.0, rate_max_rad_s=(1.0, 2.0, 0.5))
    for sign in (1.0, -1.0):
        e = [0.0, 0.0, 0.0]
        e[axis] = sign * math.radians(60.0)
        w = attitude_rate_setpoint(IDENTITY, euler_to_quat(*e), g)
        assert w[axis] == pytest.approx(sign * g.rate_max_rad_s[axis])
    # inside the limit: untouched
    e = [0.0, 0.0, 0.0]
    e[axis] = math.radians(2.0)
    w = attitude_rate_setpoint(IDENTITY, euler_to_quat(*e), g)
    assert 0.0 < w[axis] < g.rate_max_rad_s[axis]


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("tilt_deg", [170.0, 178.0])
def test_almost_inverted_tilt_error_is_still_corrected_tilt_first(axis, tilt_deg):
    """Short of exactly 180 deg the reduced attitude is used: with MC_YAW_WEIGHT 0 a tilt-plus-yaw error
    commands the pure tilt correction, about the tilt axis only."""
    g = AttitudeGains(yaw_weight=0.0, rate_max_rad_s=(100.0, 100.0, 100.0))
    tilt_axis = np.eye(3)[axis]
    qd = quat_multiply(quat_from_axis_angle(tilt_axis, math.radians(tilt_deg)),
                       quat_from_axis_angle([0.0, 0.0, 1.0], math.radians(40.0)))
    w = attitude_rate_setpoint(IDENTITY, qd, g)
    assert w[axis] == pytest.approx(g.p[axis] * 2 * math.sin(math.radians(tilt_deg / 2)), rel=1e-6)
    assert abs(w[1 - axis]) < 1e-6 and abs(w[2]) < 1e-6


def test_exactly_inverted_setpoint_uses_the_full_attitude_error():
    """PX4's singular case (tilt error 180 deg): the full quaternion error, here a pure roll of 180 deg."""
    g = AttitudeGains(rate_max_rad_s=(100.0, 100.0, 100.0))
    w = attitude_rate_setpoint(IDENTITY, np.array([0.0, 1.0, 0.0, 0.0]), g)
    assert w == pytest.approx([2.0 * g.p[0], 0.0, 0.0], abs=1e-9)


def test_attitudes_need_not_be_normalised_and_no_default_yaw_feed_forward():
    g = AttitudeGains()
    q = euler_to_quat(0.1, -0.05, 0.3)
    qd = euler_to_quat(0.0, 0.1, 0.2)
    ref = attitude_rate_setpoint(q, qd, g)
    assert attitude_rate_setpoint(2.0 * q, 0.5 * qd, g) == pytest.approx(ref, rel=1e-12)
    assert attitude_rate_setpoint(q, q, g) == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)


# ================================================================== mc_rate_control
def test_rate_gains_defaults_are_px4s():
    g = RateGains()
    assert g.p == (0.15, 0.15, 0.2) and g.i == (0.2, 0.2, 0.1) and g.d == (0.003, 0.003, 0.0)
    assert g.ff == (0.0, 0.0, 0.0) and g.k == (1.0, 1.0, 1.0) and g.int_lim == (0.3, 0.3, 0.3)
    names = {}
    for j, a in enumerate(("ROLL", "PITCH", "YAW")):
        for k, what in enumerate(("P", "I", "D", "FF", "K")):
            names[f"MC_{a}RATE_{what}"] = 0.01 * (j + 1) + 0.1 * (k + 1)
    names.update({"MC_RR_INT_LIM": 0.31, "MC_PR_INT_LIM": 0.32, "MC_YR_INT_LIM": 0.33})
    g = RateGains.from_params(names)
    assert g.p == pytest.approx((0.11, 0.12, 0.13)) and g.i == pytest.approx((0.21, 0.22, 0.23))
    assert g.d == pytest.approx((0.31, 0.32, 0.33)) and g.ff == pytest.approx((0.41, 0.42, 0.43))
    assert g.k == pytest.approx((0.51, 0.52, 0.53)) and g.int_lim == (0.31, 0.32, 0.33)


def test_rate_pid_terms_per_axis():
    g = RateGains(p=(0.1, 0.2, 0.3), i=(0.0, 0.0, 0.0), d=(0.01, 0.02, 0.03), ff=(0.5, 0.6, 0.7), k=(2.0, 1.0, 0.5))
    rc = RateControl()
    # P (times K) on setpoint - rate, FF on the setpoint (not scaled by K), D against the angular acceleration
    tau = rc.update(g, np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.3, -0.1]), np.zeros(3), 0.01, landed=True)
    assert tau == pytest.approx([2.0 * 0.1 * 0.4 + 0.5 * 0.5, 0.2 * 0.5 + 0.6 * 0.3, 0.5 * 0.3 * -0.4 + 0.7 * -0.1])
    tau = rc.update(g, np.zeros(3), np.zeros(3), np.array([1.0, -1.0, 2.0]), 0.01, landed=True)
    assert tau == pytest.approx([-2.0 * 0.01, 0.02, -0.5 * 0.03 * 2.0])


def test_rate_integral_per_axis_with_k_and_the_large_error_attenuation():
    g = RateGains(i=(0.2, 0.4, 0.1), k=(1.0, 2.0, 1.0), int_lim=(10.0, 10.0, 10.0))
    dt = 0.01
    rc = RateControl()
    e = np.array([0.5, -0.25, 0.1])
    rc.update(g, np.zeros(3), e, np.zeros(3), dt, landed=False)
    att = 1.0 - (e / math.radians(400.0)) ** 2
    assert rc.rate_int == pytest.approx(np.array([0.2, 0.8, 0.1]) * att * e * dt, rel=1e-12)
    # the integral enters the next torque with a plus sign
    tau = rc.update(g, np.zeros(3), np.zeros(3), np.zeros(3), dt, landed=False)
    assert tau == pytest.approx(np.array([0.2, 0.8, 0.1]) * att * e * dt)
    # at 200 deg/s the gain is 3/4, at 400 deg/s and beyond nothing, for both signs
    for sign in (1.0, -1.0):
        for deg, factor in ((200.0, 0.75), (400.0, 0.0), (600.0, 0.0)):
            rc = RateControl()
            err = sign * math.radians(deg)
            rc.update(g, np.zeros(3), np.array([err, 0.0, 0.0]), np.zeros(3), dt, landed=False)
            assert rc.rate_int[0] == pytest.approx(0.2 * factor * err * dt, abs=1e-15)


def test_rate_integral_limits_per_axis_on_both_sides():
    g = RateGains(int_lim=(0.1, 0.2, 0.05))
    for sign in (1.0, -1.0):
        rc = RateControl()
        for _ in range(5000):
            rc.update(g, np.zeros(3), sign * np.array([1.0, 1.0, 1.0]), np.zeros(3), 0.01, landed=False)
        assert rc.rate_int == pytest.approx(sign * np.array([0.1, 0.2, 0.05]))


def test_rate_integral_frozen_only_in_the_saturated_direction():
    g = RateGains()
    dt = 0.01
    rc = RateControl()
    rc.sat_neg[1] = True
    rc.update(g, np.zeros(3), np.array([0.0, -1.0, 0.0]), np.zeros(3), dt, landed=False)
    assert rc.rate_int[1] == 0.0                                  # negative saturation: no more negative
    rc.update(g, np.zeros(3), np.array([0.0, 0.5, 0.0]), np.zeros(3), dt, landed=False)
    assert rc.rate_int[1] > 0.0                                   # the other way still integrates
    rc = RateControl()
    rc.sat_pos[2] = True
    rc.update(g, np.zeros(3), np.array([0.0, 0.0, -0.5]), np.zeros(3), dt, landed=False)
    assert rc.rate_int[2] < 0.0
    assert rc.rate_int[0] == 0.0 and rc.rate_int[1] == 0.0


def _moments(a, u):
    """Physical (thrust, m_x, m_y, m_z) of normalised motor thrusts ``u``."""
    return mixer_matrix(PELICAN) @ (a.rpm(u) ** 2)


def test_allocation_idle_and_full_motor_speeds():
    a = Allocation(PELICAN)
    assert a.rpm(np.zeros(4)) == pytest.approx([PELICAN.rpm_min] * 4)
    assert a.rpm(np.ones(4)) == pytest.approx([PELICAN.rpm_max] * 4)
    assert a.rpm(np.full(4, 2.0)) == pytest.approx([PELICAN.rpm_max] * 4)       # clipped


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_allocation_torque_goes_to_its_own_axis_with_its_sign(axis):
    a = Allocation(PELICAN)
    base = _moments(a, a.allocate(np.zeros(3), 0.5)[0])
    for sign in (1.0, -1.0):
        tau = np.zeros(3)
        tau[axis] = sign * 0.1
        u, sp, sn = a.allocate(tau, 0.5)
        d = _moments(a, u) - base
        assert d[1 + axis] == pytest.approx(sign * 0.1 * a.torque_scale_Nm[axis], rel=1e-9)
        others = [i for i in range(3) if i != axis]
        assert abs(d[1 + others[0]]) < 1e-9 and abs(d[1 + others[1]]) < 1e-9
        assert float(np.mean(u)) == pytest.approx(0.5)            # collective thrust unchanged
        assert not sp.any() and not sn.any()
    assert a.torque_scale_Nm[axis] > 0


def test_allocation_shifts_thrust_to_keep_roll_and_pitch():
    a = Allocation(PELICAN)
    for thrust in (0.95, 0.05):
        u, sp, sn = a.allocate(np.array([0.2, -0.1, 0.0]), thrust)
        assert float(u.max()) <= 1.0 + 1e-12 and float(u.min()) >= -1e-12
        assert (u.max() == pytest.approx(1.0)) if thrust > 0.5 else (u.min() == pytest.approx(0.0))
        ref, _, _ = a.allocate(np.array([0.2, -0.1, 0.0]), 0.5)
        assert u - u.mean() == pytest.approx(ref - ref.mean())   # the differential (roll/pitch) intact
        assert not sp.any() and not sn.any()


def test_allocation_scales_roll_pitch_that_alone_do_not_fit():
    a = Allocation(PELICAN)
    u, sp, sn = a.allocate(np.array([3.0, -1.5, 0.0]), 0.5)
    assert float(u.max() - u.min()) == pytest.approx(1.0)
    assert np.all((u >= 0.0) & (u <= 1.0))
    d = _moments(a, u) - _moments(a, a.allocate(np.zeros(3), 0.5)[0])
    assert d[2] / d[1] == pytest.approx(-0.5 * a.torque_scale_Nm[1] / a.torque_scale_Nm[0], rel=1e-6)
    assert sp.tolist() == [True, False, False] and sn.tolist() == [False, True, False]


def test_allocation_yaw_gives_way_to_thrust_on_both_sides():
    a = Allocation(PELICAN)
    # 0.9 + 0.13 over the top: yaw reduced to fit, thrust kept, positive yaw saturation only
    u, sp, sn = a.allocate(np.array([0.0, 0.0, 0.13]), 0.9)
    assert float(np.mean(u)) == pytest.approx(0.9) and float(u.max()) == pytest.approx(1.0)
    assert sp.tolist() == [False, False, True] and not sn.any()
    u, sp, sn = a.allocate(np.array([0.0, 0.0, -0.13]), 0.1)
    assert float(np.mean(u)) == pytest.approx(0.1) and float(u.min()) == pytest.approx(0.0)
    assert sn.tolist() == [False, False, True] and not sp.any()
    # full (or zero) collective thrust: nothing is left for yaw
    for thrust in (1.0, 0.0):
        u, _, _ = a.allocate(np.array([0.0, 0.0, 0.5]), thrust)
        assert u == pytest.approx([thrust] * 4)
    # a yaw that fits is not touched
    u, sp, sn = a.allocate(np.array([0.0, 0.0, 0.05]), 0.9)
    assert not sp.any() and not sn.any() and float(u.max()) == pytest.approx(0.95)


# ================================================================== trajectory smoothing
def test_smoothing_defaults_are_px4s():
    lim = SmoothingLimits()
    assert (lim.speed_xy_m_s, lim.speed_up_m_s, lim.speed_down_m_s) == (5.0, 3.0, 1.5)   # MPC_XY_CRUISE, MPC_Z_V_AUTO_*
    assert (lim.acc_xy_m_s2, lim.acc_up_m_s2, lim.acc_down_m_s2) == (3.0, 4.0, 3.0)    # MPC_ACC_HOR, _UP_MAX, _DOWN_MAX
    assert lim.jerk_m_s3 == 4.0                                                         # MPC_JERK_AUTO


def test_filter_peaks_of_a_speed_step():
    """(w/(s+w))^3 after a speed step v: acceleration v w (wt)^2/2 e^-wt, jerk v w^2 (wt - (wt)^2/2) e^-wt."""
    t = np.linspace(0.0, 10.0, 200001)
    acc_peak = float(np.max(t ** 2 / 2 * np.exp(-t)))
    jerk_peak = float(np.max((t - t ** 2 / 2) * np.exp(-t)))
    v, a, j = 2.0, 1.0, 1e9                                     # acceleration-limited
    assert filter_bandwidth(v, a, j) == pytest.approx(a / (acc_peak * v), rel=1e-6)
    v, a, j = 2.0, 1e9, 1.5                                     # jerk-limited
    assert filter_bandwidth(v, a, j) == pytest.approx(math.sqrt(j / (jerk_peak * v)), rel=1e-6)


def _fly(lim, target, seconds, dt=0.002, start=(0.0, 0.0, 0.0)):
    sm = PositionSmoother()
    sm.reset(start, lim=lim)
    ps, vs, acs = [], [], []
    for _ in range(int(round(seconds / dt))):
        p, v, a = sm.update(dt, np.array(target, dtype=float), lim)
        ps.append(p)
        vs.append(v)
        acs.append(a)
    return np.array(ps), np.array(vs), np.array(acs)


@pytest.mark.parametrize("jerk, binding", [(40.0, "acc"), (4.0, "jerk")])
def test_smoother_reaches_the_binding_limit_horizontally(jerk, binding):
    lim = SmoothingLimits(speed_xy_m_s=5.0, acc_xy_m_s2=3.0, jerk_m_s3=jerk)
    dt = 0.002
    p, v, a = _fly(lim, (0.0, -60.0, 0.0), 8.0, dt)
    assert np.all(np.abs(p[:, 0]) < 1e-12) and np.all(np.abs(p[:, 2]) < 1e-12)
    assert float(np.min(v[:, 1])) == pytest.approx(-5.0, rel=0.01)          # cruise speed, westward
    peak_a = float(np.max(np.abs(a[:, 1])))
    peak_j = float(np.max(np.abs(np.diff(a[:, 1])))) / dt
    assert peak_a <= 3.0 * 1.01 and peak_j <= jerk * 1.03
    if binding == "acc":
        assert peak_a == pytest.approx(3.0, rel=0.02)
    else:
        assert peak_j == pytest.approx(jerk, rel=0.03)


@pytest.mark.parametrize("dz, speed", [(-30.0, 3.0), (30.0, 1.5)])
def test_smoother_climbs_at_mpc_z_v_auto_up_and_descends_at_dn(dz, speed):
    lim = SmoothingLimits(jerk_m_s3=40.0)
    p, v, a = _fly(lim, (0.0, 0.0, dz), 30.0, dt=0.002)
    vz = v[:, 2]
    assert float(np.max(np.abs(vz))) == pytest.approx(speed, rel=0.01)
    assert np.sign(vz[np.argmax(np.abs(vz))]) == np.sign(dz)
    # upward acceleration (-z) within MPC_ACC_UP_MAX, downward (+z) within MPC_ACC_DOWN_MAX
    assert float(np.max(-a[:, 2])) <= lim.acc_up_m_s2 * 1.01
    assert float(np.max(a[:, 2])) <= lim.acc_down_m_s2 * 1.01
    assert p[-1] == pytest.approx([0.0, 0.0, dz], abs=1e-3)


def test_smoother_reset_starts_at_the_given_state():
    lim = SmoothingLimits()
    sm = PositionSmoother()
    sm.reset((1.0, -2.0, -3.0), (2.0, -1.0, 0.5), lim)
    assert sm.position == pytest.approx([1.0, -2.0, -3.0])
    assert sm.velocity == pytest.approx([2.0, -1.0, 0.5])
    assert sm.acceleration == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    # a target at the current position while moving: it brakes back onto it without accelerating first
    p, v, a = sm.update(0.01, np.array([1.0, -2.0, -3.0]), lim)
    assert np.sign(a[0]) == -1 and np.sign(a[1]) == 1 and np.sign(a[2]) == -1


def test_smoother_is_step_size_independent_even_when_stiff():
    """A coarse caller step (slow loop) is sub-stepped: a stiff (high-limit) filter stays stable and accurate."""
    lim = SmoothingLimits(speed_xy_m_s=5.0, acc_xy_m_s2=1000.0, jerk_m_s3=1e6)
    tgt = np.array([3.0, 0.0, -1.0])
    coarse = PositionSmoother()
    coarse.reset((0.0, 0.0, 0.0), lim=lim)
    fine = PositionSmoother()
    fine.reset((0.0, 0.0, 0.0), lim=lim)
    for _ in range(20):
        pc, _, _ = coarse.update(0.1, tgt, lim)
        for _ in range(100):
            pf, _, _ = fine.update(0.001, tgt, lim)
        assert np.all(np.isfinite(pc)) and pc[0] <= 3.0 + 1e-9
        assert pc == pytest.approx(pf, abs=0.05)
