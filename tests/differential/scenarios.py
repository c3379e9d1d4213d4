"""The differential scenarios: short pymavlink client scripts run on ``serve`` and on PX4 SITL (harness.py).

Each entry of :data:`SCENARIOS` is (name, coroutine, compare options). Every scenario ends with the
vehicle landed and disarmed (the PX4 instance is shared by the module's tests).
"""
from __future__ import annotations

import math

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
    await d.wait(1.0)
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


async def z_only_setpoint_holds(d):
    await _takeoff(d)
    hold = d.position
    d.stream = d.position_setpoint(0.0, 0.0, hold[2] - 1.0, mask=0b0000_1101_1111_1011)   # x, y ignored
    await d.wait(0.5)
    d.set_mode("OFFBOARD")
    await d.wait(3.0)
    await _land_and_disarm(d)


async def body_velocity(d):
    await _takeoff(d)
    d.stream = d.position_setpoint(0, 0, 0, mask=0b0000_1101_1100_0111, frame=M.MAV_FRAME_BODY_NED, vx=1.0)
    await d.wait(0.5)
    d.set_mode("OFFBOARD")
    await d.wait(4.0)
    await _land_and_disarm(d)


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
    ("takeoff_and_land", takeoff_and_land, FLIGHT),
    ("offboard_loss_and_resume", offboard_loss_and_resume, FLIGHT),
    ("z_only_setpoint_holds", z_only_setpoint_holds, FLIGHT),
    ("body_velocity", body_velocity, dict(FLIGHT, samples_s=(4.0, 8.0, 12.0))),
]
