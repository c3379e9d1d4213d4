"""MAVLink commands (COMMAND_LONG / COMMAND_INT) of the simulated vehicle, as a table keyed by MAV_CMD.

:class:`CommandHandler` decodes the seven parameters of either message into a
:class:`Command`, looks the command up in its table, calls the handler, and
answers with COMMAND_ACK addressed back to the sender (MAVLink command
protocol). A handler returns a :class:`CommandOutcome`: the MAV_RESULT, a text
for STATUSTEXT, and optionally an action run after the ACK (e.g. the message a
REQUEST_MESSAGE asked for). Unknown commands are answered UNSUPPORTED and counted.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink import px4_modes
from sim_bridge.autopilot import SEV_INFO, SEV_WARNING
from sim_bridge.telemetry import BUILDERS, msg_name

if TYPE_CHECKING:
    from sim_bridge.vehicle import SimVehicle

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


def decode_command(msg, link) -> Command:
    """A :class:`Command` from COMMAND_LONG or COMMAND_INT."""
    is_int = msg.get_type() == "COMMAND_INT"
    p5, p6, p7 = (msg.x, msg.y, msg.z) if is_int else (msg.param5, msg.param6, msg.param7)
    params = tuple(float(x) for x in (msg.param1, msg.param2, msg.param3, msg.param4, p5, p6, p7))
    return Command(int(msg.command), params, is_int, int(getattr(msg, "frame", 0)), msg, link)


class CommandHandler:
    """Command table of a :class:`~sim_bridge.vehicle.SimVehicle`."""

    def __init__(self, vehicle: "SimVehicle"):
        self.v = vehicle
        self.table: dict[int, Callable[[Command], CommandOutcome]] = {
            _C.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            _C.MAV_CMD_DO_SET_MODE: self._set_mode,
            _C.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            _C.MAV_CMD_NAV_LAND: self._land,
            _C.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            _C.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            _C.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            _C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            _C.MAV_CMD_GET_HOME_POSITION: self._get_home_position,
        }

    def handle(self, msg, link) -> None:
        """Run one COMMAND_LONG / COMMAND_INT addressed to us and ACK it to its sender."""
        v = self.v
        v.counters["commands"] += 1
        cmd = decode_command(msg, link)
        handler = self.table.get(cmd.command)
        if handler is None:
            v.counters["commands_unsupported"] += 1
            out = CommandOutcome(UNSUPPORTED)
        else:
            out = handler(cmd)
        link.send(link.mav.command_ack_encode(cmd.command, out.result, 0, 0,
                                              msg.get_srcSystem(), msg.get_srcComponent()))
        if out.after is not None:
            out.after()
        if out.text:
            v.statustext(SEV_INFO if out.result == ACCEPTED else SEV_WARNING, out.text)

    # ------------------------------------------------------------- handlers
    def _arm_disarm(self, c: Command) -> CommandOutcome:
        v = self.v
        if not math.isfinite(c[1]) or c[1] not in (0.0, 1.0):
            return CommandOutcome(DENIED)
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
        if name not in BUILDERS:
            return CommandOutcome(UNSUPPORTED)
        return CommandOutcome(ACCEPTED, after=lambda: self.v.send_message(c.link, name))

    def _request_capabilities(self, c: Command) -> CommandOutcome:
        return CommandOutcome(ACCEPTED, after=lambda: self.v.send_message(c.link, "AUTOPILOT_VERSION"))

    def _get_home_position(self, c: Command) -> CommandOutcome:
        return CommandOutcome(ACCEPTED, after=lambda: self.v.send_message(c.link, "HOME_POSITION"))
