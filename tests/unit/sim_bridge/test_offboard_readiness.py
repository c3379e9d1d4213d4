"""Readiness in OFFBOARD while disarmed, as PX4 v1.17 reports it (measured on the SITL binary after a flight:
PX4 lands, disarms and returns to the intended mode OFFBOARD; with no setpoint stream its arming checks for
that mode fail: HEARTBEAT system_status MAV_STATE_UNINIT, no SYS_STATUS pre-arm bit; after DO_SET_MODE HOLD:
MAV_STATE_STANDBY, pre-arm healthy). ``serve`` reports the same, and ``fly`` sets HOLD before it waits for
readiness (tests/interop/test_real_px4_fly.py flies twice on one PX4 for the real binary)."""
from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.vehicle.telemetry import build_heartbeat, build_sys_status
from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

MAV = mavlink2.MAVLink(None)


def _status(v):
    hb = build_heartbeat(v, MAV)
    ss = build_sys_status(v, MAV)
    return hb.system_status, bool(ss.onboard_control_sensors_health & mavlink2.MAV_SYS_STATUS_PREARM_CHECK)


def test_offboard_without_a_stream_is_not_ready_to_arm_and_hold_is():
    v = SimVehicle(config=VehicleConfig(links=(), lockstep=True))
    for _ in range(50):
        v.step()
    assert v.autopilot.mode != "OFFBOARD" and _status(v) == (mavlink2.MAV_STATE_STANDBY, True)
    v.autopilot.mode = "OFFBOARD"                        # where PX4 returns after landing an offboard flight
    assert not v.autopilot.armed and not v.autopilot.offboard_stream_ok(v.time_s)
    assert _status(v) == (mavlink2.MAV_STATE_UNINIT, False)
    v.autopilot.mode = "HOLD"
    assert _status(v) == (mavlink2.MAV_STATE_STANDBY, True)
