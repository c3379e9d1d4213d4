"""The emulated PX4 cascade (mc_pos_control, mc_att_control, mc_rate_control, allocation), its modes and failures.

Unit claims come from PX4's source (PositionControl.cpp, ControlMath.cpp, AttitudeControl.cpp,
rate_control.cpp, ControlAllocationPseudoInverse.cpp, MulticopterLandDetector.cpp); vehicle
claims run the simulated vehicle in lockstep (no wall clock).
"""
import math

import numpy as np
import pytest

from companion.frames import euler_to_quat, quat_to_euler, quat_to_rotation
from companion.mavlink import output_mapping
from companion.params import VehicleParams
from sim_bridge.vehicle.autopilot import PositionSetpoint
from sim_bridge.vehicle.autopilot.land_detector import LandDetector
from sim_bridge.vehicle.autopilot.px4_attitude import AttitudeGains, attitude_rate_setpoint
from sim_bridge.vehicle.autopilot.px4_position import (
    PositionControl, PositionGains, bodyz_to_quaternion, constrain_xy, limit_tilt,
)
from sim_bridge.vehicle.autopilot.px4_rate import Allocation, RateControl, RateGains
from sim_bridge.vehicle.autopilot.smoothing import PositionSmoother, SmoothingLimits
from sim_bridge.vehicle.params import ParamStore
from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

PELICAN = VehicleParams.from_toml()
NAN3 = np.full(3, np.nan)


# ------------------------------------------------------------------ PX4 math
def test_constrain_xy_gives_the_position_error_priority():
    v0, v1 = np.array([3.0, 0.0]), np.array([0.0, 10.0])
    out = constrain_xy(v0, v1, 5.0)
    assert np.linalg.norm(out) == pytest.approx(5.0)
    assert out[0] == pytest.approx(3.0)                        # v0 kept whole, v1 shortened to fit
    assert np.allclose(constrain_xy(np.array([6.0, 8.0]), np.zeros(2), 5.0), [3.0, 4.0])
    assert np.allclose(constrain_xy(np.array([1.0, 0.0]), np.array([1.0, 0.0]), 5.0), [2.0, 0.0])


def test_limit_tilt_and_bodyz_attitude():
    bz = limit_tilt(np.array([1.0, 0.0, 0.2]) / np.linalg.norm([1.0, 0.0, 0.2]), np.array([0.0, 0.0, 1.0]),
                    math.radians(45.0))
    assert math.degrees(math.acos(bz[2])) == pytest.approx(45.0)
    q = bodyz_to_quaternion(np.array([0.0, 0.0, 1.0]), math.radians(30.0))
    assert np.degrees(quat_to_euler(q)) == pytest.approx([0.0, 0.0, 30.0], abs=1e-9)
    q = bodyz_to_quaternion(bz, 0.0)
    assert np.allclose(quat_to_rotation(q)[:, 2], bz)


def test_position_control_setpoint_semantics():
    """NaN components are uncontrolled; position and velocity combine as feed-forward (PX4's _addIfNotNan)."""
    g = PositionGains(hover_thrust=0.4)
    pc = PositionControl()
    zero = np.zeros(3)
    # hover at the setpoint: thrust = hover thrust, straight up
    thr = pc.update(0.01, g, zero, zero, zero, zero, NAN3, NAN3)
    assert thr == pytest.approx([0.0, 0.0, -0.4])
    # position error 1 m north: velocity setpoint MPC_XY_P * 1
    pc.update(0.01, g, zero, zero, zero, np.array([1.0, 0.0, 0.0]), NAN3, NAN3)
    assert pc.vel_sp[0] == pytest.approx(0.95)
    # velocity-only setpoint (position NaN): the velocity is the setpoint
    pc.reset()
    pc.update(0.01, g, zero, zero, zero, NAN3, np.array([2.0, 0.0, 0.0]), NAN3)
    assert pc.vel_sp[0] == pytest.approx(2.0) and pc.acc_sp[0] == pytest.approx(1.8 * 2.0)
    # both: velocity feed-forward plus the position correction, limited to MPC_XY_VEL_MAX
    pc.update(0.01, g, zero, zero, zero, np.array([100.0, 0.0, 0.0]), np.array([5.0, 0.0, 0.0]), NAN3)
    assert pc.vel_sp[0] == pytest.approx(g.vel_max_xy_m_s)
    # a large acceleration demand is tilted at most MPC_TILTMAX_AIR
    thr = pc.update(0.01, g, zero, zero, zero, NAN3, NAN3, np.array([50.0, 0.0, 0.0]))
    assert math.degrees(math.atan2(math.hypot(thr[0], thr[1]), -thr[2])) == pytest.approx(45.0, abs=1e-6)
    # climb limited by MPC_Z_VEL_MAX_UP
    pc.update(0.01, g, zero, zero, zero, np.array([0.0, 0.0, -100.0]), NAN3, NAN3)
    assert pc.vel_sp[2] == pytest.approx(-g.vel_max_up_m_s)


def test_position_control_saturation_and_anti_windup_as_px4():
    """PositionControl.cpp (current PX4): tilt-limited thrust, MPC_THR_XY_MARG, tracking anti-windup in m/s^2."""
    G = 9.80665
    h = 0.4
    g = PositionGains(hover_thrust=h, vel_i=(0.4, 0.4, 2.0), vel_d=(0.0, 0.0, 0.0))
    zero = np.zeros(3)
    # 10 m/s north velocity error: P * 10 = 18 m/s^2 asks for 61 deg, the tilt limit gives 45 deg
    pc = PositionControl()
    dt = 0.01
    thr = pc.update(dt, g, zero, zero, zero, NAN3, np.array([10.0, 0.0, 0.0]), NAN3)
    assert math.degrees(math.atan2(thr[0], -thr[2])) == pytest.approx(45.0)
    assert -thr[2] == pytest.approx(h)                         # vertical thrust still holds the weight
    produced = thr[0] * G / h                                  # = g tan(45 deg)
    assert produced == pytest.approx(G)
    # integrator: I * dt * (e - 2 / P * (a_sp - a_produced)): the saturation unwinds it
    expected = 0.4 * dt * (10.0 - 2.0 / 1.8 * (1.8 * 10.0 - produced))
    assert pc.vel_int[0] == pytest.approx(expected)
    assert pc.vel_int[0] < 0.4 * dt * 10.0
    # unsaturated and level: produced = demanded, the integrator sees the plain error
    pc = PositionControl()
    pc.update(dt, g, zero, zero, zero, NAN3, np.array([0.5, 0.0, 0.0]), NAN3)
    assert pc.vel_int[0] == pytest.approx(0.4 * dt * 0.5)
    # full climb demand with a horizontal demand: the vertical thrust leaves MPC_THR_XY_MARG (0.3) horizontally
    pc = PositionControl()
    thr = pc.update(dt, g, zero, zero, zero, NAN3, np.array([2.0, 0.0, -3.0]), np.array([0.0, 0.0, -40.0]))
    assert -thr[2] == pytest.approx(math.sqrt(1.0 - 0.3 ** 2))
    assert math.hypot(thr[0], thr[1]) == pytest.approx(0.3)
    # the vertical integral is limited to one g (thrust limits out of the way)
    pc = PositionControl()
    g_wide = PositionGains(hover_thrust=h, thrust_max=100.0)
    for _ in range(2000):
        pc.update(0.04, g_wide, zero, np.array([0.0, 0.0, 1.0]), zero, NAN3, np.array([0.0, 0.0, -0.5]), NAN3)
    assert abs(pc.vel_int[2]) == pytest.approx(G)


def test_attitude_rate_setpoint_yaw_weight_and_limits():
    g = AttitudeGains()
    q = np.array([1.0, 0.0, 0.0, 0.0])
    # a small roll error: rate = MC_ROLL_P * angle
    w = attitude_rate_setpoint(q, euler_to_quat(math.radians(5.0), 0.0, 0.0), g)
    assert w[0] == pytest.approx(g.p[0] * 2 * math.sin(math.radians(2.5)), rel=1e-6)
    # a yaw error: MC_YAW_P applies to the yaw (the yaw weight divides the gain and scales the error back)
    w = attitude_rate_setpoint(q, euler_to_quat(0.0, 0.0, math.radians(10.0)), g)
    assert w[2] == pytest.approx(g.p[2] / g.yaw_weight * 2 * math.sin(math.radians(10.0) * g.yaw_weight / 2),
                                 rel=1e-6)
    # limits MC_*RATE_MAX
    w = attitude_rate_setpoint(q, euler_to_quat(math.radians(170.0), 0.0, 0.0), g)
    assert abs(w[0]) <= g.rate_max_rad_s[0] + 1e-12


def test_allocation_is_normalised_as_px4():
    """Roll/pitch columns +-1/sqrt(2), yaw +-1, thrust 1 (ControlAllocationPseudoInverse normalisation)."""
    a = Allocation(PELICAN)
    assert np.allclose(np.abs(a.mix[:, 0:2]), 1 / math.sqrt(2))
    assert np.allclose(np.abs(a.mix[:, 2]), 1.0) and np.allclose(a.mix[:, 3], 1.0)
    u, _, _ = a.allocate(np.zeros(3), output_mapping.hover_thrust_normalized(PELICAN))
    thrust = float(np.sum(PELICAN.k_t_N_per_rpm2 * a.rpm(u) ** 2))
    assert thrust == pytest.approx(PELICAN.total_mass_kg * PELICAN.gravity_m_s2, rel=1e-9)
    # saturation: a huge yaw demand is cut first, roll/pitch and thrust survive
    u, sp, _ = a.allocate(np.array([0.1, 0.0, 5.0]), 0.5)
    assert sp[2] and not sp[0] and np.all((u >= 0) & (u <= 1))
    assert float(np.mean(u)) == pytest.approx(0.5)


def test_rate_integrator_rules():
    rc, g = RateControl(), RateGains()
    rc.update(g, np.zeros(3), np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.01, landed=True)
    assert np.all(rc.rate_int == 0.0)                          # not while landed
    for _ in range(10000):
        rc.update(g, np.zeros(3), np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.01, landed=False)
    assert rc.rate_int[0] == pytest.approx(g.int_lim[0])       # MC_RR_INT_LIM
    rc.reset()
    rc.sat_pos[0] = True
    rc.update(g, np.zeros(3), np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.01, landed=False)
    assert rc.rate_int[0] == 0.0                                # frozen in positive saturation


def test_smoother_never_overshoots_and_respects_limits():
    lim = SmoothingLimits(speed_xy_m_s=10.0)
    for tgt in ((40.0, 0.0, 0.0), (0.0, 0.0, -25.0), (5.0, -3.0, -2.0)):
        sm = PositionSmoother()
        sm.reset((0.0, 0.0, 0.0), lim=lim)
        t = np.array(tgt)
        n = t / np.linalg.norm(t)
        peak_v = 0.0
        for _ in range(3000):
            p, v, a = sm.update(0.01, t, lim)
            assert float(p @ n) <= np.linalg.norm(t) + 1e-9
            peak_v = max(peak_v, math.hypot(v[0], v[1]))
            assert math.hypot(a[0], a[1]) <= lim.acc_xy_m_s2 * 1.01
        assert np.allclose(p, t, atol=1e-3) and peak_v <= lim.speed_xy_m_s


def test_land_detector_needs_low_thrust_no_motion_and_time():
    p = ParamStore()
    ld = LandDetector()
    g = np.array([0.0, 0.0, -9.81])
    hover = p["MPC_THR_HOVER"]
    t = 0.0
    for _ in range(200):                    # hover thrust: never landed
        assert not ld.update(t, p, True, hover, np.zeros(3), np.zeros(3), g, True)
        t += 0.01
    landed_at = None
    for _ in range(300):                    # idle-ish thrust, still, descending: landed after 3 x trig / 3
        if ld.update(t, p, True, p["MPC_THR_MIN"], np.zeros(3), np.zeros(3), g, True) and landed_at is None:
            landed_at = t
        t += 0.01
    assert landed_at is not None and landed_at - 2.0 == pytest.approx(p["LNDMC_TRIG_TIME"], abs=0.03)


def test_hover_thrust_default_is_the_vehicles():
    v = SimVehicle(config=VehicleConfig(links=(), lockstep=True))
    assert v.params["MPC_THR_HOVER"] == pytest.approx(output_mapping.hover_thrust_normalized(PELICAN), abs=1e-3)
    v2 = SimVehicle(config=VehicleConfig(links=(), lockstep=True, params={"MPC_THR_HOVER": 0.5}))
    assert v2.params["MPC_THR_HOVER"] == 0.5                   # an explicit value wins


# ------------------------------------------------------------ vehicle claims
def _vehicle(**cfg):
    return SimVehicle(config=VehicleConfig(links=(), lockstep=True, **cfg))


def _run(v, seconds, record=None):
    for _ in range(int(round(seconds / v.dt))):
        v.step()
        if record is not None:
            record.append(min(v.plant.ground_clearance_m()))


def _texts(v):
    return [t for _, _, t in v.statustexts]


def test_boot_on_the_ground_disarmed_payload_resting_cable_slack():
    v = _vehicle()
    ap, s = v.autopilot, v.plant.state
    assert not ap.armed and ap.landed and ap.mode == "HOLD"
    assert s.quad_position == pytest.approx([0.0, 0.0, 0.0], abs=1e-3)        # LOCAL_POSITION origin at home
    assert v.plant.cable_tensions()[0] == 0.0
    _run(v, 2.0)
    assert np.linalg.norm(v.plant.state.quad_velocity) < 1e-4 and v.plant.motor_rpm().tolist() == [0.0] * 4


def test_takeoff_lifts_the_payload_and_land_sets_it_down_first():
    v = _vehicle()
    ap = v.autopilot
    assert ap.arm(True, False, v.time_s, v.plant.state)[0] == 0
    assert ap.takeoff(math.nan, v.time_s, v.plant.state)[0] == 0
    clearance = []
    _run(v, 12.0, clearance)
    s = v.plant.state
    assert ap.mode == "HOLD" and s.quad_position[2] == pytest.approx(-v.params["MIS_TAKEOFF_ALT"], abs=0.1)
    assert v.plant.ground_clearance_m()[1] > 0.5 and v.plant.cable_tensions()[0] > 0     # payload hanging
    ap.land(v.time_s, v.plant.state)
    payload_down = quad_down = None
    for _ in range(2000):
        v.step()
        clearance.append(min(v.plant.ground_clearance_m()))
        foot, bottom = v.plant.ground_clearance_m()
        if payload_down is None and bottom < 0.001:
            payload_down = v.time_s
        if quad_down is None and foot < 0.001:
            quad_down = v.time_s
        if not ap.armed:
            break
    assert payload_down is not None and quad_down is not None and payload_down < quad_down
    assert not ap.armed and ap.landed and "Disarmed by landing" in _texts(v)
    assert min(clearance) > -0.005


def test_disarmed_in_the_air_falls_and_the_impact_is_a_crash():
    v = _vehicle(start="air", altitude_m=6.0)
    ap = v.autopilot
    assert ap.arm(False, True, v.time_s, v.plant.state)[0] == 0          # forced disarm in the air
    _run(v, 0.5)
    assert v.plant.state.quad_velocity[2] > 4.0                          # falling (g t, motors off)
    clearance = []
    _run(v, 2.0, clearance)
    assert ap.crashed and any(t.startswith("Crash detected") for t in _texts(v))
    assert min(clearance) > -0.05                                        # the ground holds (a 10 m/s impact)
    assert ap.arm(True, False, v.time_s, v.plant.state)[0] != 0          # stays down
    _run(v, 1.0)
    assert abs(v.plant.state.quad_position[2]) < 0.01


def test_attitude_failure_terminates_the_flight():
    v = _vehicle(start="air", altitude_m=20.0)
    ap = v.autopilot
    v.plant.set_state(quad_quaternion=euler_to_quat(math.radians(120.0), 0.0, 0.0),
                      quad_body_rate=(6.0, 0.0, 0.0))
    _run(v, 0.6)
    assert ap.terminated and not ap.armed
    assert any("flight terminated" in t for t in _texts(v))
    assert v.plant.motor_rpm().tolist() == [0.0] * 4


def test_geofence_hold_at_the_vertical_limit():
    v = _vehicle(params={"GF_MAX_VER_DIST": 4.0, "MIS_TAKEOFF_ALT": 8.0})
    ap = v.autopilot
    ap.arm(True, False, v.time_s, v.plant.state)
    ap.takeoff(math.nan, v.time_s, v.plant.state)
    _run(v, 15.0)
    assert any(t.startswith("Geofence breached") for t in _texts(v))
    assert ap.mode == "HOLD" and -v.plant.state.quad_position[2] < 5.5        # GF_ACTION 2: hold


def test_setpoint_below_the_ground_cannot_push_into_it():
    v = _vehicle(start="air", altitude_m=3.0)
    ap = v.autopilot
    clearance = []
    below = PositionSetpoint(np.array([0.0, 0.0, 40.0]), NAN3, NAN3, 0.0, math.nan)
    for k in range(3):
        ap.accept_setpoint(v.time_s + 0.01 * k, below)
    _run(v, 0.03)
    assert ap.request_mode("OFFBOARD", v.time_s, v.plant.state)[0] == 0
    for _ in range(800):
        ap.accept_setpoint(v.time_s, below)
        v.step()
        clearance.append(min(v.plant.ground_clearance_m()))
    assert min(clearance) > -0.005 and not ap.crashed
    assert ap.landed                                   # PX4's land detector: commanded down, not moving


@pytest.mark.parametrize("speed_m_s", [3.0, 6.0])
def test_hold_entered_at_speed_brakes_ahead_and_never_flies_back(speed_m_s):
    # PX4 v1.17 SITL (differential scenarios hold_from_3m_s / hold_from_6m_s): rest 3.70 m and 10.77 m
    # beyond the HOLD entry from 3.19 and 6.31 m/s, the largest excursion only 0.02 m beyond the rest point
    v = _vehicle(start="air", altitude_m=10.0)
    ap = v.autopilot
    north = PositionSetpoint(NAN3, np.array([speed_m_s, 0.0, 0.0]), NAN3, 0.0, math.nan)
    for k in range(3):
        ap.accept_setpoint(v.time_s + 0.01 * k, north)
    _run(v, 0.03)
    assert ap.request_mode("OFFBOARD", v.time_s, v.plant.state)[0] == 0
    for _ in range(int(6.0 / v.dt)):
        ap.accept_setpoint(v.time_s, north)
        v.step()
    s = v.plant.state
    r0, v0 = s.quad_position.copy(), float(s.quad_velocity[0])
    assert v0 == pytest.approx(speed_m_s, rel=0.1)
    assert ap.request_mode("HOLD", v.time_s, s)[0] == 0
    north_m = []
    for _ in range(int(10.0 / v.dt)):
        v.step()
        north_m.append(v.plant.state.quad_position[0] - r0[0])
    expected = v0 * (v0 / (2.0 * v.params["MPC_ACC_HOR"]) + 0.6)
    assert north_m[-1] == pytest.approx(expected, rel=0.1)
    assert max(north_m) - north_m[-1] < 0.1                        # brakes onto the point: no fly-back
    assert np.linalg.norm(v.plant.state.quad_velocity) < 0.1
