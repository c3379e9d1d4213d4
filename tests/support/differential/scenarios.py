"""The differential scenarios: short pymavlink client scripts run on ``serve`` and on PX4 SITL (harness.py).

Each entry of :data:`SCENARIOS` is (name, coroutine, compare options). Every scenario ends with the
vehicle landed and disarmed (the PX4 instance is shared by the module's tests).
"""
from __future__ import annotations

import math

import numpy as np

from pymavlink.dialects.v20 import common as mavlink2

M = mavlink2
NAN = math.nan


async def _land_and_disarm(d, timeout_s=40.0):
    d.stream = None
    d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN)
    await d.wait_until(lambda d: d.trace.armed and not d.trace.armed[-1], timeout_s)


async def _takeoff(d):
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await d.wait(0.5)
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
    await d.wait_until(lambda d: d.mode == "HOLD" and d.position[2] < -2.0, 20.0)
    await d.wait(2.0)


async def arm_disarm(d):
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await d.wait(3.0)          # (a disarm within ~1 s of arming stalled PX4 + px4-sim's lockstep for minutes)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    await d.wait(1.0)


async def takeoff_while_disarmed(d):
    d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN)
    await d.wait(1.0)
    d.set_mode("HOLD")
    await d.wait(1.0)


async def offboard_without_stream(d):
    d.set_mode("OFFBOARD")
    await d.wait(1.0)
    d.set_mode("HOLD")
    await d.wait(1.0)


PARAMS = ("NAV_ACC_RAD", "RTL_RETURN_ALT", "RTL_DESCEND_ALT", "COM_OBL_RC_ACT", "MPC_XY_VEL_MAX", "NAV_DLL_ACT",
          "COM_OF_LOSS_T", "MIS_TAKEOFF_ALT", "MPC_TKO_SPEED", "MPC_LAND_SPEED", "GF_ACTION", "COM_RCL_EXCEPT")


async def params_read(d):
    for name in PARAMS:
        d.param_read(name)
    await d.wait(1.0)


async def param_set_above_max(d):
    d.send(d.mav.param_set_encode(d.sys, 1, b"MPC_XY_VEL_MAX", 100.0, M.MAV_PARAM_TYPE_REAL32))
    await d.wait(0.5)
    d.param_read("MPC_XY_VEL_MAX")
    await d.wait(0.5)
    d.trace.params["MPC_XY_VEL_MAX@set"] = d.trace.params.get("MPC_XY_VEL_MAX")
    d.send(d.mav.param_set_encode(d.sys, 1, b"MPC_XY_VEL_MAX", 12.0, M.MAV_PARAM_TYPE_REAL32))
    await d.wait(0.5)


async def param_set_wrong_type(d):
    d.send(d.mav.param_set_encode(d.sys, 1, b"MPC_TKO_SPEED", 2.0, M.MAV_PARAM_TYPE_INT32))
    await d.wait(0.5)
    d.param_read("MPC_TKO_SPEED")
    await d.wait(0.5)


async def unsupported_command(d):
    d.command(M.MAV_CMD_USER_1)
    await d.wait(0.5)


async def takeoff_and_land(d):
    await _takeoff(d)
    await _land_and_disarm(d)


async def offboard_loss_and_resume(d):
    await _takeoff(d)
    hold = d.position
    d.stream = d.position_setpoint(hold[0], hold[1], hold[2])
    await d.wait(0.5)
    d.set_mode("OFFBOARD")
    await d.wait(2.0)
    d.stream = None
    await d.wait(2.5)
    d.stream = d.position_setpoint(hold[0], hold[1], hold[2])
    await d.wait(1.5)
    await _land_and_disarm(d)


async def arm_without_gcs(d):
    """NAV_DLL_ACT 2 makes a ground station a pre-arm requirement: silent for 16 s (PX4 counts COM_DL_LOSS_T,
    10 s, from 2.5 s after the last heartbeat), arming is refused; with the heartbeat back it is accepted."""
    d.param_set("NAV_DLL_ACT", 2, M.MAV_PARAM_TYPE_INT32)
    d.gcs_heartbeat = False
    await d.wait(16.0)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await d.wait(1.0)
    d.gcs_heartbeat = True
    await d.wait(1.5)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await d.wait(3.0)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    await d.wait(1.0)
    d.param_set("NAV_DLL_ACT", 0, M.MAV_PARAM_TYPE_INT32)
    await d.wait(0.5)


def _gcs_loss(action: int, silent_s: float):
    async def scenario(d):
        """NAV_DLL_ACT ``action``: in a hover the ground station's HEARTBEAT stops for ``silent_s``
        (COM_DL_LOSS_T is 10 s), then comes back; the vehicle ends landed and disarmed."""
        d.param_set("NAV_DLL_ACT", action, M.MAV_PARAM_TYPE_INT32)
        await d.wait(0.5)
        await _takeoff(d)
        d.gcs_heartbeat = False
        await d.wait(silent_s)
        d.gcs_heartbeat = True
        await d.wait(4.0)
        if d.trace.armed[-1]:
            await _land_and_disarm(d, 60.0)
        d.param_set("NAV_DLL_ACT", 0, M.MAV_PARAM_TYPE_INT32)
        await d.wait(0.5)
    return scenario


def _sticks(d, x=0, y=0, z=500, r=0):
    """MANUAL_CONTROL as a joystick sends it (x pitch/forward, y roll/right, z throttle 0..1000, r yaw)."""
    return lambda: d.mav.manual_control_encode(d.sys, x, y, z, r, 0)


async def posctl_sticks(d):
    """POSCTL flown by MANUAL_CONTROL (COM_RC_IN_MODE 1, joystick): half forward stick for 4 s, centred
    for 4 s; then HOLD (COM_RCL_EXCEPT's Hold bit set: the sticks' end is not a failsafe here) and land."""
    d.param_set("COM_RCL_EXCEPT", 2, M.MAV_PARAM_TYPE_INT32)
    await _takeoff(d)
    d.stream = _sticks(d)
    await d.wait(1.0)
    d.set_mode("POSCTL")
    await d.wait(1.0)
    d.trace.params["sticks_start_s"] = d.t_s - d.t0_s
    p0 = d.position
    d.stream = _sticks(d, x=500)
    await d.wait(4.0)
    # the stick is in the heading frame and the shared PX4 keeps earlier flights' heading: distances, not north
    d.trace.params["distance_after_4s_forward"] = float(np.hypot(*(d.position - p0)[:2]))
    d.stream = _sticks(d)
    await d.wait(4.0)
    d.trace.params["distance_after_4s_centred"] = float(np.hypot(*(d.position - p0)[:2]))
    d.stream = _sticks(d, z=800)
    await d.wait(3.0)
    d.trace.params["climb_after_3s_up"] = float(p0[2] - d.position[2])
    d.stream = _sticks(d)
    await d.wait(2.0)
    d.set_mode("HOLD")
    await d.wait(1.0)
    d.stream = None
    await d.wait(2.0)
    await _land_and_disarm(d)
    d.param_set("COM_RCL_EXCEPT", 0, M.MAV_PARAM_TYPE_INT32)
    await d.wait(0.5)


async def manual_control_loss(d):
    """POSCTL on MANUAL_CONTROL, 4 m north; then the sticks stop (COM_RC_LOSS_T 0.5 s): NAV_RCL_ACT 2."""
    await _takeoff(d)
    d.stream = _sticks(d)
    await d.wait(1.0)
    d.set_mode("POSCTL")
    await d.wait(1.0)
    d.stream = _sticks(d, x=500)
    await d.wait(2.5)
    d.stream = _sticks(d)
    await d.wait(3.0)
    d.stream = None
    await d.wait(25.0)
    if d.trace.armed[-1]:
        await _land_and_disarm(d, 60.0)


async def z_only_setpoint_holds(d):
    await _takeoff(d)
    hold = d.position
    d.stream = d.position_setpoint(0.0, 0.0, hold[2] - 1.0, mask=0b0000_1101_1111_1011)   # x, y ignored
    await d.wait(0.5)
    d.set_mode("OFFBOARD")
    await d.wait(3.0)
    await _land_and_disarm(d)


async def body_velocity(d):
    """MAVSDK's set_velocity_body: 1 m/s forward (the shared PX4 keeps the heading of earlier flights,
    so the distance flown is compared, not the direction)."""
    await _takeoff(d)
    d.stream = d.position_setpoint(0, 0, 0, mask=0b0000_1101_1100_0111, frame=M.MAV_FRAME_BODY_NED, vx=1.0)
    await d.wait(0.5)
    p0 = d.position
    d.set_mode("OFFBOARD")
    await d.wait(4.0)
    d.trace.params["body_distance_4s"] = float(np.hypot(*(d.position - p0)[:2]))
    await _land_and_disarm(d)


async def battery_critical_return(d):
    """PX4 SITL's simulated pack (SIM_BAT_DRAIN 25 s to SIM_BAT_MIN_PCT 6 %) in a hover: below BAT_LOW_THR
    a warning, below BAT_CRIT_THR (7 %) COM_LOW_BAT_ACT 3's Return; the vehicle lands home and disarms."""
    for name, value in (("SIM_BAT_DRAIN", 25.0), ("SIM_BAT_MIN_PCT", 6.0)):
        d.param_set(name, value)
    await d.wait(0.5)
    await _takeoff(d)
    await d.wait_until(lambda d: d.trace.armed and not d.trace.armed[-1], 60.0)
    for name, value in (("SIM_BAT_DRAIN", 60.0), ("SIM_BAT_MIN_PCT", 50.0)):
        d.param_set(name, value)
    await d.wait(1.5)
    if d.trace.armed[-1]:
        await _land_and_disarm(d)


async def _hover_thrust(d) -> float:
    d.param_read("MPC_THR_HOVER")
    await d.wait(0.3)
    return float(d.trace.params["MPC_THR_HOVER"])


def _attitude_offboard(pitch_deg: float):
    async def scenario(d):
        """SET_ATTITUDE_TARGET in OFFBOARD at the vehicle's MPC_THR_HOVER: level for 1 s, pitched
        ``pitch_deg`` (nose down, forward) for 1.5 s, level again for 2.5 s; the heading kept."""
        await _takeoff(d)
        thrust = await _hover_thrust(d)
        yaw = d.yaw_rad
        d.stream = d.attitude_setpoint(0.0, 0.0, yaw, thrust)
        await d.wait(0.5)
        p0 = d.position
        d.set_mode("OFFBOARD")
        await d.wait(1.0)
        d.stream = d.attitude_setpoint(0.0, math.radians(pitch_deg), yaw, thrust)
        await d.wait(1.5)
        d.trace.params["tilt_while_pitched_deg"] = float(d.trace.track[-1][4])
        d.stream = d.attitude_setpoint(0.0, 0.0, yaw, thrust)
        await d.wait(2.5)
        d.trace.params["attitude_distance_5s"] = float(np.hypot(*(d.position - p0)[:2]))
        d.stream = None
        d.set_mode("HOLD")
        await d.wait(3.0)
        await _land_and_disarm(d)
    return scenario


async def body_rates_zero(d):
    """SET_ATTITUDE_TARGET with zero body rates (attitude ignored) at MPC_THR_HOVER: the vehicle keeps
    its (level) attitude for 2 s."""
    await _takeoff(d)
    thrust = await _hover_thrust(d)
    d.stream = d.attitude_setpoint(0.0, 0.0, 0.0, thrust, body_rates=(0.0, 0.0, 0.0))
    await d.wait(0.5)
    d.set_mode("OFFBOARD")
    await d.wait(2.0)
    d.trace.params["tilt_after_rates_2s_deg"] = float(d.trace.track[-1][4])
    d.stream = None
    d.set_mode("HOLD")
    await d.wait(3.0)
    await _land_and_disarm(d)


#: PX4 sends HEARTBEAT at 1 Hz only: a mode or arming change is seen up to 1 s later
SEEN_S = 1.2


def _one_command(command, *params, wait_s=SEEN_S):
    async def scenario(d):
        d.command(command, *params)
        await d.wait(wait_s)
        if d.mode != "HOLD":
            d.set_mode("HOLD")
            await d.wait(SEEN_S)
        if d.trace.armed and d.trace.armed[-1]:
            d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
            await d.wait(SEEN_S)
    return scenario


def _mode_request(name):
    async def scenario(d):
        d.set_mode(name)
        await d.wait(SEEN_S)
        d.set_mode("HOLD")
        await d.wait(SEEN_S)
    return scenario


async def arm_twice(d):
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await d.wait(1.5)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await d.wait(1.5)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    await d.wait(SEEN_S)


async def armed_on_ground_auto_disarms(d):
    """COM_DISARM_PRFLT: armed without taking off, PX4 disarms by itself."""
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await d.wait_until(lambda d: d.trace.armed[-1] is False and len(d.trace.armed) > 2, 15.0)


MORE_PARAMS = ("NAV_RCL_ACT", "COM_ARM_WO_GPS", "CBRK_SUPPLY_CHK", "EKF2_HGT_REF", "BAT1_N_CELLS", "COM_DISARM_LAND",
               "COM_DISARM_PRFLT", "MPC_Z_VEL_MAX_UP", "MPC_XY_CRUISE", "LNDMC_TRIG_TIME", "FD_FAIL_R", "GF_MAX_HOR_DIST")


async def params_read_more(d):
    for name in MORE_PARAMS:
        d.param_read(name)
    await d.wait(1.0)


async def param_set_at_float32_bound(d):
    """A documented bound not exact in float32 (FD_FAIL_R_TTRI's minimum 0.02) is stored."""
    d.send(d.mav.param_set_encode(d.sys, 1, b"FD_FAIL_R_TTRI", 0.02, M.MAV_PARAM_TYPE_REAL32))
    await d.wait(0.5)
    d.param_read("FD_FAIL_R_TTRI")
    await d.wait(0.5)
    d.trace.params["FD_FAIL_R_TTRI@set"] = d.trace.params.get("FD_FAIL_R_TTRI")
    d.send(d.mav.param_set_encode(d.sys, 1, b"FD_FAIL_R_TTRI", 0.3, M.MAV_PARAM_TYPE_REAL32))
    await d.wait(0.5)


async def param_set_int(d):
    import struct
    wire = struct.unpack("<f", struct.pack("<i", 4))[0]
    d.send(d.mav.param_set_encode(d.sys, 1, b"COM_OBL_RC_ACT", wire, M.MAV_PARAM_TYPE_INT32))
    await d.wait(0.5)
    d.param_read("COM_OBL_RC_ACT")
    await d.wait(0.5)
    d.trace.params["COM_OBL_RC_ACT@set"] = d.trace.params.get("COM_OBL_RC_ACT")
    d.send(d.mav.param_set_encode(d.sys, 1, b"COM_OBL_RC_ACT", 0.0, M.MAV_PARAM_TYPE_INT32))
    await d.wait(0.5)


HOME = (473977420, 85455940, 488.0)          # PX4 SITL's home (1e-7 deg, m AMSL)
D_LAT_PER_M = 1e7 / 111195.0


def _wp(north_m, alt_m, cmd=M.MAV_CMD_NAV_WAYPOINT, p2=0.0):
    return (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0.0, p2, 0.0, NAN,
            HOME[0] + int(round(north_m * D_LAT_PER_M)), HOME[1], alt_m)


async def mission_with_rtl(d):
    """The mission of tests/interop/test_mission_mavsdk.py: three waypoints 20 m apart (here 8 m, the suite's time) at 5 m,
    then RTL."""
    items = [_wp(8, 5), (M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 1, 5, -1, 0, 0, 0, NAN),
             _wp(16, 5), _wp(24, 5), (M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0.0)]
    for name, value in (("RTL_RETURN_ALT", 6.0), ("RTL_DESCEND_ALT", 4.0)):    # a short Return (both sides)
        d.send(d.mav.param_set_encode(d.sys, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
    await d.upload(items)
    d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    await d.wait(0.5)
    d.command(M.MAV_CMD_MISSION_START, 0, 0)
    await d.wait_until(lambda d: d.trace.armed and not d.trace.armed[-1] and d.t_s - d.t0_s > 5, 120.0)
    await d.upload([])                   # clear (MISSION_COUNT 0)
    for name, value in (("RTL_RETURN_ALT", 30.0), ("RTL_DESCEND_ALT", 10.0)):
        d.send(d.mav.param_set_encode(d.sys, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32))
    await d.wait(0.3)
    # (at the end) the mode after the disarm is PX4's user-intended mode, HOLD in 6 of 7 runs and MISSION in one
    # (docs/sim_bridge.md, differences): compared up to the RTL only
    if "RTL" in d.trace.modes:
        d.trace.modes = d.trace.modes[:d.trace.modes.index("RTL") + 1]


def _fence_around_here(d, half_m: float):
    """An inclusion square of +-``half_m`` around the vehicle's own position (a shared PX4 starts where the
    previous scenario landed, and PX4 ignores a fence that does not contain its home: "Geofence invalid,
    doesn't contain Home position")."""
    lat, lon = d.lat_lon_e7
    dn, de = int(half_m * D_LAT_PER_M), int(half_m * 1e7 / 75000.0)
    return [(M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4, 0, 0, 0,
             lat + a * dn, lon + b * de, 0.0) for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]


async def geofence_polygon_breach(d):
    """An inclusion polygon of +-11 m; offboard 2 m/s north: the breach at 11 m triggers GF_ACTION (2, HOLD).
    (A DO_REPOSITION to a point outside the fence is not flown at all by PX4: its navigator checks the
    target first.)"""
    fence = _fence_around_here(d, 11.0)
    await d.upload(fence, mission_type=M.MAV_MISSION_TYPE_FENCE)
    await _takeoff(d)
    d.stream = d.position_setpoint(0, 0, 0, mask=0b0000_1101_1100_0111, vx=2.0)
    await d.wait(0.5)
    d.set_mode("OFFBOARD")
    await d.wait(12.0)
    d.trace.params["north_after_breach"] = float(d.position[0])
    await _land_and_disarm(d)
    await d.upload([], mission_type=M.MAV_MISSION_TYPE_FENCE)


async def reposition_outside_fence(d):
    """MAVSDK's goto_location (DO_REPOSITION) to 40 m north, outside an inclusion polygon of +-11 m: PX4's
    navigator checks the target against the fence first."""
    fence = _fence_around_here(d, 11.0)
    await d.upload(fence, mission_type=M.MAV_MISSION_TYPE_FENCE)
    await _takeoff(d)
    d.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL, -1.0, 1.0, 0.0, NAN,
                  d.lat_lon_e7[0] + int(40 * D_LAT_PER_M), d.lat_lon_e7[1], d.altitude_amsl_m)
    await d.wait(8.0)
    d.trace.params["distance_after_reposition_8s"] = float(np.hypot(*d.position[:2]))
    await _land_and_disarm(d)
    await d.upload([], mission_type=M.MAV_MISSION_TYPE_FENCE)


async def orbit_at_amsl_altitude(d):
    """MAVSDK's do_orbit: COMMAND_INT frame GLOBAL_RELATIVE_ALT_INT carrying the AMSL altitude."""
    await _takeoff(d)
    d.command_int(M.MAV_CMD_DO_ORBIT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 5.0, 1.0, 0, NAN,
                  HOME[0], HOME[1], HOME[2] + 2.5)
    await d.wait(10.0)
    # judged in the vehicle's own AMSL (GLOBAL_POSITION_INT): PX4's is GPS-referenced and sat 1.05 m from
    # px4-sim's true home altitude in one run, so a height above the start point measured its GPS error
    d.trace.params["orbit_amsl_error_m"] = float(d.altitude_amsl_m - (HOME[2] + 2.5))
    await _land_and_disarm(d)


async def offboard_velocity_ned(d):
    await _takeoff(d)
    d.stream = d.position_setpoint(0, 0, 0, mask=0b0000_1101_1100_0111, vy=1.0)
    await d.wait(0.5)
    d.set_mode("OFFBOARD")
    await d.wait(4.0)
    d.trace.params["east_after_4s"] = float(d.position[1])
    await _land_and_disarm(d)


def _hold_from_velocity(speed_m_s):
    async def scenario(d):
        """OFFBOARD velocity north at ``speed_m_s`` for 6 s (steady), then HOLD: PX4's Loiter sets its point at
        the braking distance ahead (navigator's calculate_breaking_stop: v (v / (2 MPC_ACC_HOR) + 0.6 s)) and
        brakes onto it jerk-limited; recorded: how far beyond the HOLD entry it comes to rest, its largest
        excursion (10 s after the switch) and its peak tilt meanwhile (how hard it brakes)."""
        await _takeoff(d)
        d.stream = d.position_setpoint(0, 0, 0, mask=0b0000_1101_1100_0111, vx=speed_m_s)
        await d.wait(0.5)
        d.set_mode("OFFBOARD")
        await d.wait(6.0)
        p0 = d.position
        d.trace.params["speed_at_hold_m_s"] = float(np.hypot(*d.trace.track[-1][5:7]))
        d.stream = None
        d.set_mode("HOLD")
        t0 = d.t_s
        await d.wait(10.0)
        rows = [r for r in d.trace.track if r[0] >= t0 - d.t0_s]
        d.trace.params["hold_max_excursion_m"] = float(max(np.hypot(r[1] - p0[0], r[2] - p0[1]) for r in rows))
        d.trace.params["hold_rest_distance_m"] = float(np.hypot(*(d.position - p0)[:2]))
        d.trace.params["hold_peak_tilt_deg"] = float(max(r[4] for r in rows))
        await _land_and_disarm(d)
    return scenario


def _position_step(dn, dd):
    async def scenario(d):
        """An offboard position step from a hover (PX4 flies it raw, as `set_position_ned`)."""
        await _takeoff(d)
        p0 = d.position
        d.stream = d.position_setpoint(p0[0], p0[1], p0[2])
        await d.wait(0.5)
        d.set_mode("OFFBOARD")
        await d.wait(1.0)
        d.trace.params["step_start_s"] = d.t_s - d.t0_s
        d.stream = d.position_setpoint(p0[0] + dn, p0[1], p0[2] + dd)
        await d.wait(8.0)
        await _land_and_disarm(d)
    return scenario


GROUND = dict(fields=("acks", "modes", "armed", "landed"))
FLIGHT = dict(fields=("acks", "modes", "armed", "landed"), samples_s=(4.0, 8.0))

SCENARIOS = [
    ("arm_disarm", arm_disarm, GROUND),
    ("takeoff_while_disarmed", takeoff_while_disarmed, GROUND),
    ("offboard_without_stream", offboard_without_stream, GROUND),
    ("params_read", params_read, dict(fields=("acks",), params=PARAMS)),
    ("param_set_above_max", param_set_above_max, dict(fields=("acks",), params=("MPC_XY_VEL_MAX@set",))),
    ("param_set_wrong_type", param_set_wrong_type, dict(fields=("acks",), params=("MPC_TKO_SPEED",))),
    ("unsupported_command", unsupported_command, dict(fields=("acks",))),
    ("arm_twice", arm_twice, GROUND),
    ("armed_on_ground_auto_disarms", armed_on_ground_auto_disarms, GROUND),
    ("params_read_more", params_read_more, dict(fields=("acks",), params=MORE_PARAMS)),
    ("param_set_at_float32_bound", param_set_at_float32_bound, dict(fields=("acks",), params=("FD_FAIL_R_TTRI@set",))),
    ("param_set_int", param_set_int, dict(fields=("acks",), params=("COM_OBL_RC_ACT@set",))),
    ("disarm_when_disarmed", _one_command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0), GROUND),
    ("land_on_ground", _one_command(M.MAV_CMD_NAV_LAND, 0, 0, 0, NAN, NAN, NAN, NAN), GROUND),
    ("rtl_disarmed", _one_command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH), GROUND),
    ("mission_start_without_mission", _one_command(M.MAV_CMD_MISSION_START, 0, 0), GROUND),
    ("change_speed_on_ground", _one_command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 3, -1), GROUND),
    ("reposition_on_ground", _one_command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, NAN), GROUND),
    ("orbit_on_ground", _one_command(M.MAV_CMD_DO_ORBIT, 5, 1, 0, NAN, NAN, NAN, NAN), GROUND),
    ("get_home_position", _one_command(M.MAV_CMD_GET_HOME_POSITION), GROUND),
    ("request_autopilot_version", _one_command(M.MAV_CMD_REQUEST_MESSAGE, 148), GROUND),
    ("request_capabilities", _one_command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1), GROUND),
    ("set_message_interval", _one_command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 100000), GROUND),
    ("set_message_interval_default", _one_command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0), GROUND),
    ("get_message_interval", _one_command(M.MAV_CMD_GET_MESSAGE_INTERVAL, 30), GROUND),
    ("preflight_calibration", _one_command(M.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 0, 0, 0, 0, 0, 0), GROUND),
    ("set_mode_posctl_disarmed", _mode_request("POSCTL"), GROUND),
    ("set_mode_mission_without_mission", _mode_request("MISSION"), GROUND),
    ("set_mode_rtl_disarmed", _mode_request("RTL"), GROUND),
    ("set_mode_land_disarmed", _mode_request("LAND"), GROUND),
    ("set_mode_altctl", _mode_request("ALTCTL"), GROUND),
    ("set_mode_stabilized", _mode_request("STABILIZED"), GROUND),
    ("takeoff_and_land", takeoff_and_land, FLIGHT),
    ("mission_with_rtl", mission_with_rtl, dict(fields=("acks", "modes", "armed", "landed", "reached"))),
    ("geofence_polygon_breach", geofence_polygon_breach,
     dict(fields=("acks", "modes", "armed", "landed"), params=("north_after_breach",), param_tol=3.0)),
    ("reposition_outside_fence", reposition_outside_fence,
     dict(fields=("acks", "modes", "armed", "landed"), params=("distance_after_reposition_8s",), param_tol=1.0)),
    ("orbit_at_amsl_altitude", orbit_at_amsl_altitude, dict(fields=("acks", "modes", "armed", "landed"),
                                                            params=("orbit_amsl_error_m",), param_tol=0.5)),
    ("offboard_velocity_ned", offboard_velocity_ned, dict(fields=("acks", "modes", "armed", "landed"),
                                                          params=("east_after_4s",), param_rel=0.1)),
    ("offboard_loss_and_resume", offboard_loss_and_resume, FLIGHT),
    ("z_only_setpoint_holds", z_only_setpoint_holds, FLIGHT),
    ("body_velocity", body_velocity, dict(fields=("acks", "modes", "armed", "landed"),
                                          params=("body_distance_4s",), param_rel=0.15)),
    ("gcs_loss_land", _gcs_loss(3, 28.0), FLIGHT),
    ("gcs_loss_return", _gcs_loss(2, 32.0), FLIGHT),
    ("gcs_loss_ignored", _gcs_loss(0, 16.0), FLIGHT),
    ("arm_without_gcs", arm_without_gcs, GROUND),
    ("posctl_sticks", posctl_sticks, dict(fields=("acks", "modes", "armed", "landed"),
                                          params=("distance_after_4s_forward", "distance_after_4s_centred",
                                                  "climb_after_3s_up"), param_rel=0.15, param_tol=0.3)),
    ("manual_control_loss", manual_control_loss, FLIGHT),
    ("attitude_pitch_forward", _attitude_offboard(-5.0), dict(
        fields=("acks", "modes", "armed", "landed"), params=("tilt_while_pitched_deg", "attitude_distance_5s"),
        param_rel=0.2, param_tol=0.5)),
    ("battery_critical_return", battery_critical_return, FLIGHT),
    ("body_rates_zero", body_rates_zero, dict(fields=("acks", "modes", "armed", "landed"),
                                              params=("tilt_after_rates_2s_deg",), param_tol=2.0)),
    ("north_step_5m", _position_step(5.0, 0.0), dict(fields=("acks", "modes", "armed", "landed"))),
    ("climb_5m", _position_step(0.0, -5.0), dict(fields=("acks", "modes", "armed", "landed"))),
    ("hold_from_3m_s", _hold_from_velocity(3.0), dict(
        fields=("acks", "modes", "armed", "landed"),
        params=("hold_rest_distance_m", "hold_max_excursion_m", "hold_peak_tilt_deg"),
        param_rel=0.15, param_tol=0.5)),
    ("hold_from_6m_s", _hold_from_velocity(6.0), dict(
        fields=("acks", "modes", "armed", "landed"),
        params=("hold_rest_distance_m", "hold_max_excursion_m", "hold_peak_tilt_deg"),
        param_rel=0.15, param_tol=0.5)),
]
