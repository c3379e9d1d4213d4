"""MAVLink commands (COMMAND_LONG / COMMAND_INT) of the simulated vehicle, as a table keyed by MAV_CMD.

:class:`CommandHandler` decodes the seven parameters of either message into a
:class:`Command`, looks the command up in its table, checks the parameters
against the command's :class:`Rule` s, calls the handler, and answers with
COMMAND_ACK addressed back to the sender (MAVLink command protocol). A handler
returns a :class:`CommandOutcome`: the MAV_RESULT, a text for STATUSTEXT, and
optionally an action run after the ACK (e.g. the message a REQUEST_MESSAGE
asked for). Unknown commands are answered UNSUPPORTED and counted.

Input checks (docs/sim_bridge.md, "What the vehicle refuses"): an infinite
parameter in any command, a NaN where the command gives NaN no meaning, and a
value outside the range of its :class:`Rule` are DENIED and counted in
``counters.commands_denied_input`` before the command reaches the
autopilot. NaN is MAVLink's "unset / use the default" where a Rule allows it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink import px4_modes
from sim_bridge.vehicle.autopilot import SEV_INFO, SEV_WARNING
from sim_bridge.vehicle.telemetry import msg_name

if TYPE_CHECKING:
    from sim_bridge.vehicle.context import VehicleContext

_C = mavlink2
ACCEPTED, DENIED, UNSUPPORTED = _C.MAV_RESULT_ACCEPTED, _C.MAV_RESULT_DENIED, _C.MAV_RESULT_UNSUPPORTED


@dataclass(frozen=True)
class Command:
    """One received command: MAV_CMD, params 1..7 (COMMAND_INT's x, y, z as params 5..7), origin."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    is_int: bool
    frame: int
    msg: object
    link: object

    def __getitem__(self, i: int) -> float:      # 1-based, as the MAVLink spec numbers them
        return self.params[i - 1]


@dataclass(frozen=True)
class CommandOutcome:
    result: int
    text: str = ""
    after: Callable[[], None] | None = None


@dataclass(frozen=True)
class Rule:
    """Accepted values of one parameter: ``lo <= value <= hi``; ``nan_ok``: NaN means "unset"."""

    lo: float = -math.inf
    hi: float = math.inf
    nan_ok: bool = True

    def check(self, value: float) -> bool:
        if math.isnan(value):
            return self.nan_ok
        return math.isfinite(value) and self.lo <= value <= self.hi


#: Largest |altitude| [m] and |local coordinate| [m] a command may carry.
ALT_LIMIT_M = 1.0e4
SPEED_LIMIT_M_S = 100.0
_LAT, _LON = Rule(-90.0, 90.0), Rule(-180.0, 180.0)
_LAT_INT, _LON_INT = Rule(-9.0e8, 9.0e8), Rule(-1.8e9, 1.8e9)
_ALT = Rule(-ALT_LIMIT_M, ALT_LIMIT_M)
INT32_MAX = 2 ** 31 - 1


def decode_command(msg, link) -> Command:
    """A :class:`Command` from COMMAND_LONG or COMMAND_INT."""
    is_int = msg.get_type() == "COMMAND_INT"
    p5, p6, p7 = (msg.x, msg.y, msg.z) if is_int else (msg.param5, msg.param6, msg.param7)
    params = tuple(float(x) for x in (msg.param1, msg.param2, msg.param3, msg.param4, p5, p6, p7))
    return Command(int(msg.command), params, is_int, int(getattr(msg, "frame", 0)), msg, link)


class CommandHandler:
    """Command table of a vehicle (:class:`sim_bridge.vehicle.context.VehicleContext`, e.g. a
    :class:`~sim_bridge.vehicle.vehicle.SimVehicle`)."""

    def __init__(self, vehicle: "VehicleContext"):
        self.v = vehicle
        byte, flag = Rule(0, 255, nan_ok=False), Rule(0, 1, nan_ok=False)
        msg_id = Rule(0, 2 ** 24 - 1, nan_ok=False)
        speed = Rule(-2.0, SPEED_LIMIT_M_S)
        #: MAV_CMD -> (handler, {param number: Rule}); parameters without a rule only must not be infinite
        self.table: dict[int, tuple[Callable[[Command], CommandOutcome], dict[int, Rule]]] = {
            _C.MAV_CMD_COMPONENT_ARM_DISARM: (self._arm_disarm, {1: flag}),
            _C.MAV_CMD_DO_SET_MODE: (self._set_mode, {1: byte, 2: byte, 3: byte}),
            _C.MAV_CMD_NAV_TAKEOFF: (self._takeoff, {1: Rule(-90, 90), 4: Rule(-360, 360), 7: _ALT}),
            _C.MAV_CMD_NAV_LAND: (self._land, {4: Rule(-360, 360)}),
            _C.MAV_CMD_NAV_RETURN_TO_LAUNCH: (self._return_to_launch, {}),
            _C.MAV_CMD_MISSION_START: (self._mission_start, {1: Rule(0, 65535), 2: Rule(0, 65535)}),
            _C.MAV_CMD_DO_SET_MISSION_CURRENT: (self._set_mission_current, {1: Rule(-1, 65535, nan_ok=False),
                                                                            2: Rule(0, 1)}),
            _C.MAV_CMD_DO_REPOSITION: (self._reposition, {1: speed, 2: Rule(0, 255), 4: Rule(-360, 360),
                                                          7: _ALT}),
            _C.MAV_CMD_DO_CHANGE_SPEED: (self._change_speed, {1: Rule(0, 3, nan_ok=False),
                                                              2: Rule(-2.0, SPEED_LIMIT_M_S, nan_ok=False),
                                                              3: Rule(-2.0, 100.0)}),
            _C.MAV_CMD_DO_ORBIT: (self._orbit, {1: Rule(-1.0e4, 1.0e4), 2: Rule(-SPEED_LIMIT_M_S, SPEED_LIMIT_M_S),
                                                3: Rule(0, 5), 7: _ALT}),
            _C.MAV_CMD_SET_MESSAGE_INTERVAL: (self._set_message_interval, {1: msg_id,
                                                                           2: Rule(-1, 1.0e9, nan_ok=False)}),
            _C.MAV_CMD_GET_MESSAGE_INTERVAL: (self._get_message_interval, {1: msg_id}),
            _C.MAV_CMD_REQUEST_MESSAGE: (self._request_message, {1: msg_id}),
            _C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (self._request_capabilities, {}),
            _C.MAV_CMD_GET_HOME_POSITION: (self._get_home_position, {}),
            _C.MAV_CMD_PREFLIGHT_CALIBRATION: (self._preflight_calibration, {}),
        }

    def handle(self, msg, link) -> None:
        """Run one COMMAND_LONG / COMMAND_INT addressed to us and ACK it to its sender."""
        v = self.v
        v.counters.commands += 1
        cmd = decode_command(msg, link)
        entry = self.table.get(cmd.command)
        if entry is None:
            v.counters.commands_unsupported += 1
            out = CommandOutcome(UNSUPPORTED)
        else:
            handler, rules = entry
            bad = self.invalid_param(cmd, rules)
            if bad:
                v.counters.commands_denied_input += 1
                out = CommandOutcome(DENIED, f"Command {cmd.command} denied: param{bad} = {cmd[bad]!r} not valid")
            else:
                out = handler(cmd)
        link.send(link.mav.command_ack_encode(cmd.command, out.result, 0, 0,
                                              msg.get_srcSystem(), msg.get_srcComponent()))
        if out.after is not None:
            out.after()
        if out.text:
            v.statustext(SEV_INFO if out.result == ACCEPTED else SEV_WARNING, out.text)

    @staticmethod
    def invalid_param(cmd: Command, rules: dict[int, Rule]) -> int:
        """Number (1..7) of the first parameter that breaks the command's rules, 0 if all are valid."""
        for i in range(1, 8):
            value = cmd[i]
            rule = rules.get(i)
            if rule is None:
                if math.isinf(value):
                    return i
                continue
            if not rule.check(value):
                return i
        if _has_position(cmd.command):
            lat_rule, lon_rule = (_LAT_INT, _LON_INT) if cmd.is_int else (_LAT, _LON)
            for i, rule in ((5, lat_rule), (6, lon_rule)):
                if not (cmd.is_int and cmd[i] == INT32_MAX) and not rule.check(cmd[i]):
                    return i
        return 0

    def _global_to_local(self, c: Command) -> tuple[float, float, float]:
        """(north, east, down) [m] of a command's position params 5..7 (NaN where unset).

        COMMAND_INT: x, y in 1e-7 deg (INT32_MAX: unset); z AMSL for MAV_FRAME_GLOBAL[_INT], relative to
        home for MAV_FRAME_GLOBAL_RELATIVE_ALT[_INT]. COMMAND_LONG: degrees and AMSL, as PX4 reads them.
        """
        geo = self.v.geo
        if c.is_int:
            lat = math.nan if c[5] == INT32_MAX else c[5] * 1e-7
            lon = math.nan if c[6] == INT32_MAX else c[6] * 1e-7
            relative = c.frame in (_C.MAV_FRAME_GLOBAL_RELATIVE_ALT, _C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        else:
            lat, lon, relative = c[5], c[6], False
        north = east = math.nan
        if math.isfinite(lat) and math.isfinite(lon):
            north, east = geo.project(lat, lon)
        down = math.nan
        if math.isfinite(c[7]):
            down = -c[7] if relative else geo.alt_m - c[7]
        return north, east, down

    # ------------------------------------------------------------- handlers
    def _arm_disarm(self, c: Command) -> CommandOutcome:
        v = self.v
        if not math.isfinite(c[1]) or c[1] not in (0.0, 1.0):
            return CommandOutcome(DENIED)
        if c[1] == 1.0 and not v.booted() and not v.autopilot.armed:
            return CommandOutcome(_C.MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: system not ready (booting)")
        return CommandOutcome(*v.autopilot.arm(c[1] == 1.0, c[2] == 21196.0, v.time_s, v.plant.state))

    def _set_mode(self, c: Command) -> CommandOutcome:
        v = self.v
        base = int(c[1]) if math.isfinite(c[1]) else 0
        if not base & _C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED or not all(math.isfinite(x) for x in c.params[1:3]):
            return CommandOutcome(DENIED, "Only PX4 custom modes are supported")
        name = px4_modes.mode_name(int(c[2]), int(c[3]))
        return CommandOutcome(*v.autopilot.request_mode(name, v.time_s, v.plant.state))

    def _takeoff(self, c: Command) -> CommandOutcome:
        v = self.v
        rel = c[7] - v.config.home[2] if math.isfinite(c[7]) else math.nan
        return CommandOutcome(*v.autopilot.takeoff(rel, v.time_s, v.plant.state))

    def _land(self, c: Command) -> CommandOutcome:
        v = self.v
        return CommandOutcome(*v.autopilot.land(v.time_s, v.plant.state))

    def _set_message_interval(self, c: Command) -> CommandOutcome:
        return CommandOutcome(self.v.set_message_interval(c.link, c[1], c[2]))

    def _get_message_interval(self, c: Command) -> CommandOutcome:
        v = self.v
        name = msg_name(c[1])
        iv = v.message_interval(c.link, name)
        if iv is False:
            return CommandOutcome(UNSUPPORTED)
        link = c.link
        return CommandOutcome(ACCEPTED, after=lambda: link.send(link.mav.message_interval_encode(
            int(c[1]), -1 if iv is None else int(round(iv * 1e6)))))

    def _request_message(self, c: Command) -> CommandOutcome:
        name = msg_name(c[1])
        if not self.v.can_send(name):
            return CommandOutcome(UNSUPPORTED)
        if name == "LANDING_TARGET" and self.v.last_landing_target is None:
            return CommandOutcome(DENIED, "No camera frame yet")
        return CommandOutcome(ACCEPTED, after=lambda: self.v.send_message(c.link, name))

    def _request_capabilities(self, c: Command) -> CommandOutcome:
        return CommandOutcome(ACCEPTED, after=lambda: self.v.send_message(c.link, "AUTOPILOT_VERSION"))

    def _get_home_position(self, c: Command) -> CommandOutcome:
        return CommandOutcome(ACCEPTED, after=lambda: self.v.send_message(c.link, "HOME_POSITION"))

    def _return_to_launch(self, c: Command) -> CommandOutcome:
        v = self.v
        return CommandOutcome(*v.autopilot.request_mode("RTL", v.time_s, v.plant.state))

    def _preflight_calibration(self, c: Command) -> CommandOutcome:
        """PX4 accepts a PREFLIGHT_CALIBRATION that asks for nothing (all zero); a simulated vehicle has
        no sensors to calibrate, so any real request is UNSUPPORTED."""
        return CommandOutcome(ACCEPTED if all(x == 0 for x in c.params) else UNSUPPORTED)

    def _mission_start(self, c: Command) -> CommandOutcome:
        v = self.v
        first = c[1]
        if not v.missions.plans[0]:
            return CommandOutcome(DENIED, "Mission start denied! No valid mission")
        if math.isfinite(first) and first > 0 and not v.mission_service.set_current(int(first)):
            return CommandOutcome(DENIED, f"Mission start denied: item {int(first)} not in the mission")
        return CommandOutcome(*v.autopilot.request_mode("MISSION", v.time_s, v.plant.state))

    def _set_mission_current(self, c: Command) -> CommandOutcome:
        v = self.v
        seq = int(c[1])
        if seq == -1:                       # -1: keep the current item (param2 may only reset it)
            seq = v.autopilot.mission_current_seq
        if not v.mission_service.set_current(seq):
            return CommandOutcome(DENIED, f"Mission item {seq} not in the mission")
        return CommandOutcome(ACCEPTED)

    def _reposition(self, c: Command) -> CommandOutcome:
        v = self.v
        north, east, down = self._global_to_local(c)
        speed = c[1] if math.isfinite(c[1]) and c[1] > 0 else math.nan     # -1 / NaN: keep the current speed
        yaw = math.radians(c[4]) if math.isfinite(c[4]) else math.nan
        return CommandOutcome(*v.autopilot.reposition(v.time_s, v.plant.state, north, east, down, speed, yaw))

    def _change_speed(self, c: Command) -> CommandOutcome:
        v = self.v
        if int(c[1]) not in (0, 1):         # a multicopter's airspeed is its ground speed here
            return CommandOutcome(DENIED, "Only ground speed changes are supported")
        if c[2] == -1.0:
            return CommandOutcome(ACCEPTED)  # -1: no change
        if c[2] == -2.0:
            speed = -1.0                     # -2: back to the default (the autopilot's "negative": MPC_XY_CRUISE)
        elif c[2] > 0.0:
            speed = c[2]
        else:
            return CommandOutcome(DENIED, f"Speed {c[2]} m/s not valid")
        return CommandOutcome(*v.autopilot.change_speed(speed))

    def _orbit(self, c: Command) -> CommandOutcome:
        """DO_ORBIT: PX4 passes param7 / z through to its orbit task, which reads it as AMSL in every frame
        (MAVSDK's ``do_orbit`` sends COMMAND_INT frame GLOBAL_RELATIVE_ALT_INT carrying the AMSL altitude)."""
        v = self.v
        north, east, _ = self._global_to_local(c)
        down = v.geo.alt_m - c[7] if math.isfinite(c[7]) else math.nan
        if math.isfinite(c[1]) and abs(c[1]) < 1.0:
            return CommandOutcome(DENIED, f"Orbit radius {c[1]} m below 1 m")
        behaviour = int(c[3]) if math.isfinite(c[3]) else -1
        return CommandOutcome(*v.autopilot.orbit(v.time_s, v.plant.state, north, east, down, c[1], c[2], behaviour))


def _has_position(command: int) -> bool:
    return command in (_C.MAV_CMD_DO_REPOSITION, _C.MAV_CMD_DO_ORBIT)
