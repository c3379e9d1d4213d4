"""The vehicle's request/reply services on MAVLink: missions, parameters, MAVFTP refusal.

Each service is bound to a vehicle (:class:`sim_bridge.vehicle.context.VehicleContext`: a
:class:`sim_bridge.vehicle.vehicle.SimVehicle`, never imported here) and handles
the messages the vehicle's message table routes to it, answering on the link
the request came from (as PX4's mavlink module does per instance).

* :class:`MissionService`: runs :class:`sim_bridge.vehicle.mission.MissionProtocol` on
  the links, hands completed plans to the autopilot, and turns the autopilot's
  :class:`~sim_bridge.vehicle.mission.MissionEvent` s into MISSION_CURRENT /
  MISSION_ITEM_REACHED.
* :class:`ParamService`: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET
  over :class:`sim_bridge.vehicle.params.ParamStore`.
* :func:`ftp_nak`: the NAK every MAVFTP request gets.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

from sim_bridge.vehicle.mission import FENCE, MISSION, RALLY, MissionEvent, Reply
from sim_bridge.vehicle.params import decode_param_value

if TYPE_CHECKING:
    from sim_bridge.vehicle.context import VehicleContext

#: MAVFTP (FILE_TRANSFER_PROTOCOL) opcodes and errors (mavlink.io "File Transfer Protocol").
FTP_OP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 9
_SEV_WARNING, _SEV_CRITICAL = mavlink2.MAV_SEVERITY_WARNING, mavlink2.MAV_SEVERITY_CRITICAL


def ftp_nak(payload) -> bytearray:
    """The 251-byte FILE_TRANSFER_PROTOCOL payload answering request ``payload`` with NAK UnknownCommand.

    Header (MAVFTP): seq u16 (request + 1), session u8, opcode u8 (NAK), size u8 (1: the error
    code), req_opcode u8 (the request's), burst_complete, padding, offset u32; data[0] = error.
    """
    req = bytes(payload)
    seq = int.from_bytes(req[0:2], "little")
    nak = bytearray(251)
    nak[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
    nak[2], nak[3], nak[4], nak[5] = req[2], FTP_OP_NAK, 1, req[3]
    nak[12] = FTP_ERR_UNKNOWN_COMMAND
    return nak


class MissionService:
    """The mission protocol on the vehicle's links, connected to the autopilot."""

    def __init__(self, vehicle: "VehicleContext"):
        self.v = vehicle
        self.protocol = vehicle.missions
        self._link = None            # link of the running transfer (retries go there)

    def handle(self, msg, link) -> None:
        """One mission-protocol message (MISSION_COUNT, _ITEM[_INT], _REQUEST*, _ACK, _CLEAR_ALL)."""
        replies = self.protocol.handle(msg, self.v.time_s)
        if self.protocol.state != self.protocol.IDLE:
            self._link = link
        self._send(replies, link)
        self._apply_plans()

    def poll(self) -> None:
        """Each tick: the protocol's retries and timeouts of a running transfer."""
        if self.protocol.state != self.protocol.IDLE and self._link is not None:
            self._send(self.protocol.poll(self.v.time_s), self._link)

    def set_current_msg(self, msg, link) -> None:
        """MISSION_SET_CURRENT (the message form)."""
        if not self.set_current(int(msg.seq)):
            self.v.statustext(_SEV_CRITICAL, "WPM: WP CURR CMD: Not in list", link)

    def set_current(self, seq: int) -> bool:
        """Make mission item ``seq`` current (MISSION_SET_CURRENT, DO_SET_MISSION_CURRENT, MISSION_START)."""
        if not self.protocol.set_current(seq) or not self.v.autopilot.set_mission_current(seq):
            return False
        self.broadcast_current()
        return True

    def event(self, ev: MissionEvent) -> None:
        """The autopilot's mission progress: MISSION_CURRENT / MISSION_ITEM_REACHED on every link."""
        if ev.kind == "current":
            self.protocol.set_current(ev.seq)
            self.broadcast_current()
        elif ev.kind == "reached":
            for link in self.v.running_links():
                link.send(link.mav.mission_item_reached_encode(int(ev.seq)))

    def broadcast_current(self) -> None:
        for link in self.v.running_links():
            self.v.send_message(link, "MISSION_CURRENT")

    def _send(self, replies: list[Reply], link) -> None:
        for r in replies:
            if r.name == "STATUSTEXT":
                self.v.statustext(r.fields["severity"], r.fields["text"], link)
            else:   # mission items may carry NaN ("unset", e.g. yaw); check_item refused infinities
                link.send(getattr(link.mav, r.name.lower() + "_encode")(**r.fields),
                          allow_nonfinite=r.name in ("MISSION_ITEM_INT", "MISSION_ITEM"))

    def _apply_plans(self) -> None:
        """Hand plans that changed to the autopilot (mission, geofence, rally)."""
        changed, self.protocol.changed = self.protocol.changed, []
        ap = self.v.autopilot
        for mtype in dict.fromkeys(changed):
            items = self.protocol.plans[mtype]
            {MISSION: ap.set_mission, FENCE: ap.set_geofence, RALLY: ap.set_rally}[mtype](items)
            if mtype == MISSION:
                seq = self.protocol.current_seq
                if seq and not self.set_current(seq):
                    self.protocol.current_seq = 0
                self.broadcast_current()


class ParamService:
    """PX4's parameter protocol over the vehicle's :class:`~sim_bridge.vehicle.params.ParamStore`."""

    #: PARAM_VALUEs sent per vehicle tick while a list is going out (PX4 paces its list too: 848
    #: datagrams at once overflow a client's socket buffer)
    LIST_PER_TICK = 25

    def __init__(self, vehicle: "VehicleContext"):
        self.v = vehicle
        self.params = vehicle.params
        self._pending: list[tuple[object, list[str]]] = []     # (link, names still to send)

    def request_list(self, msg, link) -> None:
        self._pending = [(lk, names) for lk, names in self._pending if lk is not link]
        self._pending.append((link, list(self.params.names)))
        self.poll()

    def poll(self) -> None:
        """Send the next part of every list in progress (called once per tick)."""
        for link, names in self._pending:
            batch, names[:] = names[:self.LIST_PER_TICK], names[self.LIST_PER_TICK:]
            for name in batch:
                link.send(link.mav.param_value_encode(*self.params.param_value_fields(name)),
                          allow_nonfinite=True)   # INT32 -1 bytewise is a NaN float
        self._pending = [(lk, names) for lk, names in self._pending if names]

    def request_read(self, msg, link) -> None:
        name = self._name(msg.param_id, msg.param_index)
        if name is not None:
            link.send(link.mav.param_value_encode(*self.params.param_value_fields(name)),
                          allow_nonfinite=True)   # INT32 -1 bytewise is a NaN float

    def set(self, msg, link) -> None:
        """PARAM_SET; PX4 answers a set (accepted or not) with the current value, on all links."""
        name = self._name(msg.param_id, -1)
        if name is None:
            self.v.statustext(_SEV_WARNING, f"Unknown parameter {msg.param_id!r}", link)
            return
        spec = self.params.specs[name]
        try:
            if msg.param_type not in (spec.type, 0):        # PX4: "param types mismatch" (not stored)
                raise ValueError(f"parameter {name}: wrong type {msg.param_type}")
            self.params.set(name, decode_param_value(msg.param_value, spec.type))   # stored as PX4 (range not enforced)
        except ValueError as exc:
            self.v.statustext(_SEV_WARNING, str(exc), link)
        fields = self.params.param_value_fields(name)
        for lk in self.v.running_links():
            lk.send(lk.mav.param_value_encode(*fields), allow_nonfinite=True)

    def _name(self, raw_id, index: int) -> str | None:
        if index is not None and 0 <= index < len(self.params):
            return self.params.names[index]
        name = raw_id.decode("ascii", "replace") if isinstance(raw_id, (bytes, bytearray)) else str(raw_id)
        name = name.rstrip("\x00")
        return name if name in self.params.specs else None
