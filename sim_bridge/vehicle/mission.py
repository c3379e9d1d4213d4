"""The MAVLink mission protocol of the simulated vehicle (mission, geofence and rally plans).

Pure logic, no I/O: :class:`MissionProtocol` is handed each mission message
(with the vehicle time) and returns :class:`Reply` records — the messages to
send back on the link the request came from, and STATUSTEXTs. The vehicle
(``sim_bridge.vehicle.vehicle``) encodes and sends them, and hands a completed plan to
the autopilot (``autopilot.set_mission`` / ``set_geofence`` / ``set_rally``).

What it imitates (PX4-Autopilot ``src/modules/mavlink/mavlink_mission.cpp``)
---------------------------------------------------------------------------
* One transfer at a time, per vehicle, with one partner (system, component);
  states IDLE, GETLIST (upload: the vehicle requests items) and SENDLIST
  (download: the vehicle answers requests).
* Upload: MISSION_COUNT -> MISSION_REQUEST_INT seq 0, 1, ... -> MISSION_ACK.
  A count of 0 clears that plan and is ACCEPTED at once; more items than the
  plan holds is NO_SPACE; an item with another seq than expected is ignored
  (the request is repeated after :data:`RETRY_TIMEOUT_S`); a transfer without
  traffic for :data:`PROTOCOL_TIMEOUT_S` is abandoned ("Operation timeout").
  The plan replaces the old one only when all items arrived and are valid.
* Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT
  (or MISSION_REQUEST: answered with float MISSION_ITEMs) -> MISSION_ACK.
  A request for the current seq or the one before is answered; any other is
  an ERROR that ends the transfer.
* MISSION_CLEAR_ALL clears one plan or all (MAV_MISSION_TYPE_ALL).
* Item checks (``parse_mavlink_mission_item``): global frames (GLOBAL,
  GLOBAL_RELATIVE_ALT and their _INT forms) for navigation items and
  MAV_FRAME_MISSION for the others; unknown commands are UNSUPPORTED, other
  frames UNSUPPORTED_FRAME; fence/rally commands are refused in a mission;
  polygon fence vertices need ``vertex_count >= 3``. Additionally (our inputs
  rule): latitude/longitude outside +-90/+-180 deg, infinite parameters and a
  non-finite altitude are refused with the INVALID_PARAMn result of the field.

MISSION_CURRENT / MISSION_ITEM_REACHED come from the autopilot's
:class:`MissionEvent` records (the vehicle sends them).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

from pymavlink.dialects.v20 import common as mavlink2

_M = mavlink2
MISSION, FENCE, RALLY, ALL = (_M.MAV_MISSION_TYPE_MISSION, _M.MAV_MISSION_TYPE_FENCE,
                              _M.MAV_MISSION_TYPE_RALLY, _M.MAV_MISSION_TYPE_ALL)
MISSION_TYPES = (MISSION, FENCE, RALLY)
TYPE_NAMES = {MISSION: "mission", FENCE: "geofence", RALLY: "rally"}

#: Largest plan per type (PX4 dataman on POSIX/SITL: UINT16_MAX - 1 waypoints, 64 fence points, 8 safe points).
MAX_COUNT = {MISSION: 65534, FENCE: 64, RALLY: 8}
#: MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT: repeat an unanswered item request after this [s].
RETRY_TIMEOUT_S = 0.25
#: MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT: abandon a silent transfer after this [s].
PROTOCOL_TIMEOUT_S = 5.0

GLOBAL_FRAMES = (_M.MAV_FRAME_GLOBAL, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 _M.MAV_FRAME_GLOBAL_INT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
#: Commands PX4 accepts with a global position (mavlink_mission.cpp, parse_mavlink_mission_item).
GLOBAL_COMMANDS = frozenset((
    _M.MAV_CMD_NAV_WAYPOINT, _M.MAV_CMD_NAV_LOITER_UNLIM, _M.MAV_CMD_NAV_LOITER_TIME, _M.MAV_CMD_NAV_LAND,
    _M.MAV_CMD_NAV_TAKEOFF, _M.MAV_CMD_NAV_LOITER_TO_ALT, _M.MAV_CMD_DO_SET_ROI_LOCATION,
    _M.MAV_CMD_NAV_VTOL_TAKEOFF, _M.MAV_CMD_NAV_VTOL_LAND, _M.MAV_CMD_CONDITION_GATE,
    _M.MAV_CMD_NAV_FENCE_RETURN_POINT, _M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    _M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, _M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    _M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, _M.MAV_CMD_NAV_RALLY_POINT, _M.MAV_CMD_NAV_ROI, _M.MAV_CMD_DO_SET_ROI,
))
#: Commands PX4 accepts in MAV_FRAME_MISSION (no position).
MISSION_FRAME_COMMANDS = frozenset((
    _M.MAV_CMD_DO_JUMP, _M.MAV_CMD_NAV_ROI, _M.MAV_CMD_DO_SET_ROI, _M.MAV_CMD_DO_WINCH, _M.MAV_CMD_DO_GRIPPER,
    _M.MAV_CMD_DO_CHANGE_SPEED, _M.MAV_CMD_DO_SET_HOME, _M.MAV_CMD_DO_LAND_START, _M.MAV_CMD_DO_TRIGGER_CONTROL,
    _M.MAV_CMD_DO_DIGICAM_CONTROL, _M.MAV_CMD_DO_MOUNT_CONFIGURE, _M.MAV_CMD_DO_MOUNT_CONTROL,
    _M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, _M.MAV_CMD_SET_CAMERA_FOCUS, _M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
    _M.MAV_CMD_IMAGE_START_CAPTURE, _M.MAV_CMD_IMAGE_STOP_CAPTURE, _M.MAV_CMD_VIDEO_START_CAPTURE,
    _M.MAV_CMD_VIDEO_STOP_CAPTURE, _M.MAV_CMD_DO_CONTROL_VIDEO, _M.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
    _M.MAV_CMD_OBLIQUE_SURVEY, _M.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL, _M.MAV_CMD_SET_CAMERA_MODE,
    _M.MAV_CMD_DO_VTOL_TRANSITION, _M.MAV_CMD_NAV_DELAY, _M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    _M.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET, _M.MAV_CMD_DO_SET_ROI_NONE, _M.MAV_CMD_CONDITION_DELAY,
    _M.MAV_CMD_CONDITION_DISTANCE, _M.MAV_CMD_DO_SET_ACTUATOR,
))
_FENCE_RALLY_COMMANDS = frozenset((
    _M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, _M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    _M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, _M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, _M.MAV_CMD_NAV_RALLY_POINT,
))
_POLYGON = (_M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, _M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, as received (MISSION_ITEM float items are converted to this form)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int          # latitude [1e-7 deg] in global frames, else MAVLink's x
    y: int          # longitude [1e-7 deg] in global frames, else MAVLink's y
    z: float        # altitude [m] (AMSL or relative to home, by frame)
    mission_type: int = 0

    @classmethod
    def from_msg(cls, msg) -> "MissionItem":
        """From MISSION_ITEM_INT, or from float MISSION_ITEM (lat/lon in degrees, scaled to 1e-7 deg)."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            if msg.frame in GLOBAL_FRAMES:
                x, y = _scaled_1e7(x), _scaled_1e7(y)
            else:
                x, y = _rounded(x), _rounded(y)
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current), int(msg.autocontinue),
                   float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4),
                   int(x), int(y), float(msg.z), int(getattr(msg, "mission_type", 0)))

    @property
    def is_global(self) -> bool:
        return self.frame in GLOBAL_FRAMES

    @property
    def relative_alt(self) -> bool:
        """True when ``z`` is relative to home (GLOBAL_RELATIVE_ALT[_INT]), False when AMSL."""
        return self.frame in (_M.MAV_FRAME_GLOBAL_RELATIVE_ALT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True)
class MissionEvent:
    """What the autopilot reports about a mission: ``kind`` "current" (MISSION_CURRENT changed to ``seq``)
    or "reached" (MISSION_ITEM_REACHED ``seq``)."""

    kind: str
    seq: int


@dataclass(frozen=True)
class Reply:
    """One message to send back: ``name`` is the MAVLink message (``STATUSTEXT``: ``fields`` are severity, text)."""

    name: str
    fields: dict = field(default_factory=dict)


def _rounded(v: float) -> int:
    return int(round(v)) if math.isfinite(v) else 0


def _scaled_1e7(deg: float) -> int:
    if not math.isfinite(deg) or abs(deg) > 1000.0:
        return 2 ** 31 - 1                       # out of range: refused by check_item
    return int(round(deg * 1e7))


def check_item(item: MissionItem, mission_type: int) -> int:
    """MAV_MISSION_RESULT of one item for a plan of ``mission_type`` (ACCEPTED if it may be stored)."""
    if item.is_global:
        if item.command not in GLOBAL_COMMANDS:
            return _M.MAV_MISSION_UNSUPPORTED
        if not -900_000_000 <= item.x <= 900_000_000:
            return _M.MAV_MISSION_INVALID_PARAM5_X
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return _M.MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(item.z) or abs(item.z) > MAX_ALTITUDE_M:
            return _M.MAV_MISSION_INVALID_PARAM7
    elif item.frame == _M.MAV_FRAME_MISSION:
        if item.command not in MISSION_FRAME_COMMANDS:
            return _M.MAV_MISSION_UNSUPPORTED
        if math.isinf(item.z):
            return _M.MAV_MISSION_INVALID_PARAM7
    else:
        return _M.MAV_MISSION_UNSUPPORTED_FRAME
    for k, p in enumerate((item.param1, item.param2, item.param3, item.param4)):
        if math.isinf(p):          # NaN is MAVLink's "unset / default"; infinity is never meaningful
            return _M.MAV_MISSION_INVALID_PARAM1 + k
    if mission_type == MISSION and item.command in _FENCE_RALLY_COMMANDS:
        return _M.MAV_MISSION_ERROR
    if mission_type == FENCE and item.command in _POLYGON and _vertex_count(item.param1) < 3:
        return _M.MAV_MISSION_ERROR
    return _M.MAV_MISSION_ACCEPTED


#: largest |altitude| [m] a global mission item may carry (a waypoint at 1e30 m is refused, not flown)
MAX_ALTITUDE_M = 1.0e4
_CIRCLE = (_M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, _M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)


def _vertex_count(param1: float) -> int:
    """A polygon vertex's declared vertex count, rounded half up as PX4 does (``(uint16_t)(param1 + 0.5f)``):
    2.5 is 3 (Python's ``round`` gave 2, refusing a plan PX4 takes), 4.5 is 5."""
    return int(math.floor(param1 + 0.5)) if math.isfinite(param1) else 0


def check_fence_plan(items: Sequence[MissionItem]) -> int:
    """MAV_MISSION_RESULT of a whole geofence plan: polygons whose vertex groups are complete (as many
    consecutive vertices of one kind as each declares), with distinct vertices (a polygon of repeated
    points encloses nothing); circles with a finite positive radius (param1)."""
    k = 0
    while k < len(items):
        it = items[k]
        if it.command in _CIRCLE:
            if not (math.isfinite(it.param1) and it.param1 > 0):
                return _M.MAV_MISSION_INVALID_PARAM1
            k += 1
            continue
        if it.command in _POLYGON:
            n = _vertex_count(it.param1)
            group = items[k:k + n]
            if len(group) < n or any(g.command != it.command or _vertex_count(g.param1) != n for g in group):
                return _M.MAV_MISSION_ERROR
            if len({(g.x, g.y) for g in group}) < 3:
                return _M.MAV_MISSION_ERROR
            k += n
            continue
        k += 1
    return _M.MAV_MISSION_ACCEPTED


class MissionProtocol:
    """PX4's mission manager state machine (see the module docstring).

    Parameters
    ----------
    system_id, component_id : int
        The vehicle's ids (requests for other targets are ignored; component
        0 and MAV_COMP_ID_MISSIONPLANNER are accepted, as PX4 does).

    Attributes
    ----------
    plans : dict
        mission type -> tuple of :class:`MissionItem` (the stored plans).
    changed : list of int
        Mission types whose plan changed since the caller last emptied the list.
    current_seq : int
        The current mission item as the protocol knows it (the vehicle keeps it
        equal to the autopilot's ``mission_current_seq``).
    counters : dict
        uploads, downloads, clears, errors, timeouts.
    """

    IDLE, GETLIST, SENDLIST = "idle", "getlist", "sendlist"

    def __init__(self, system_id: int = 1, component_id: int = 1):
        self.system_id = system_id
        self.component_id = component_id
        self.plans: dict[int, tuple[MissionItem, ...]] = {t: () for t in MISSION_TYPES}
        self.current_seq = 0
        self.changed: list[int] = []
        self.counters = {"uploads": 0, "downloads": 0, "clears": 0, "errors": 0, "timeouts": 0}
        self.state = self.IDLE
        self._type = MISSION
        self._partner = (0, 0)
        self._seq = 0
        self._count = 0
        self._int_mode = True
        self._received: list[MissionItem] = []
        self._t_sent = -math.inf
        self._t_recv = -math.inf

    # ------------------------------------------------------------ helpers
    def _for_us(self, msg) -> bool:
        return (msg.target_system == self.system_id
                and msg.target_component in (self.component_id, _M.MAV_COMP_ID_MISSIONPLANNER, _M.MAV_COMP_ID_ALL))

    def _ack(self, to: tuple[int, int], result: int, mission_type: int | None = None) -> Reply:
        if result != _M.MAV_MISSION_ACCEPTED:
            self.counters["errors"] += 1
        return Reply("MISSION_ACK", {"target_system": to[0], "target_component": to[1], "type": result,
                                     "mission_type": self._type if mission_type is None else mission_type})

    @staticmethod
    def _text(text: str, severity: int = _M.MAV_SEVERITY_CRITICAL) -> Reply:
        return Reply("STATUSTEXT", {"severity": severity, "text": text})

    def _request(self, now_s: float) -> Reply:
        self._t_sent = now_s
        name = "MISSION_REQUEST_INT" if self._int_mode else "MISSION_REQUEST"
        return Reply(name, {"target_system": self._partner[0], "target_component": self._partner[1],
                            "seq": self._seq, "mission_type": self._type})

    def _item_reply(self, seq: int, now_s: float) -> Reply:
        self._t_sent = now_s
        it = self.plans[self._type][seq]
        f = {"target_system": self._partner[0], "target_component": self._partner[1], "seq": seq,
             "frame": it.frame, "command": it.command,
             "current": int(self._type == MISSION and seq == self.current_seq), "autocontinue": it.autocontinue,
             "param1": it.param1, "param2": it.param2, "param3": it.param3, "param4": it.param4,
             "x": it.x, "y": it.y, "z": it.z, "mission_type": self._type}
        if self._int_mode:
            return Reply("MISSION_ITEM_INT", f)
        if it.is_global:
            f["frame"] = {_M.MAV_FRAME_GLOBAL_INT: _M.MAV_FRAME_GLOBAL,
                          _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: _M.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(it.frame, it.frame)
            f["x"], f["y"] = it.x * 1e-7, it.y * 1e-7
        else:
            f["x"], f["y"] = float(it.x), float(it.y)
        return Reply("MISSION_ITEM", f)

    def _store(self, mission_type: int, items: Sequence[MissionItem]) -> None:
        self.plans[mission_type] = tuple(items)
        if mission_type == MISSION:
            self.current_seq = 0
        self.changed.append(mission_type)

    # ------------------------------------------------------------ messages
    def handle(self, msg, now_s: float) -> list[Reply]:
        """Handle one mission-protocol message; returns the replies (empty if not ours)."""
        handler = {
            "MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item, "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_LIST": self._on_request_list, "MISSION_REQUEST_INT": self._on_request,
            "MISSION_REQUEST": self._on_request, "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all,
        }.get(msg.get_type())
        if handler is None or not self._for_us(msg):
            return []
        return handler(msg, (msg.get_srcSystem(), msg.get_srcComponent()), now_s)

    def _on_count(self, msg, src, now_s) -> list[Reply]:
        mtype = int(msg.mission_type)
        if self.state == self.GETLIST:
            self._t_recv = now_s
            if src != self._partner:
                return [self._ack(src, _M.MAV_MISSION_ERROR, mtype)]
            if self._seq == 0:                 # our first request was lost: ask again
                return [self._request(now_s)]
            return [self._text("WPM: REJ. CMD: Busy"), self._ack(src, _M.MAV_MISSION_ERROR, mtype)]
        if self.state != self.IDLE:
            return [self._text("WPM: IGN MISSION_COUNT: Busy"), self._ack(src, _M.MAV_MISSION_ERROR, mtype)]
        self._t_recv = now_s
        self._type = mtype
        self._partner = src
        if mtype not in MISSION_TYPES:
            return [self._ack(src, _M.MAV_MISSION_INVALID)]
        if msg.count > MAX_COUNT[mtype]:
            return [self._ack(src, _M.MAV_MISSION_NO_SPACE)]
        if msg.count == 0:
            self._store(mtype, ())
            self.counters["clears"] += 1
            return [self._ack(src, _M.MAV_MISSION_ACCEPTED)]
        self.state = self.GETLIST
        self._seq, self._count = 0, int(msg.count)
        self._received = []
        self._int_mode = True
        return [self._request(now_s)]

    def _on_item(self, msg, src, now_s) -> list[Reply]:
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        if src != self._partner:
            return [self._text("REJ. MIS ITEM: partner id mismatch")]
        if int(msg.mission_type) != self._type:
            return [self._ack(src, _M.MAV_MISSION_ERROR, int(msg.mission_type))]
        if self.state == self.IDLE:
            if self._count and self._seq == msg.seq + 1:   # our final ACK was lost: repeat it
                return [self._ack(src, _M.MAV_MISSION_ACCEPTED)]
            return [self._text("IGN MISSION_ITEM: No transfer"), self._ack(src, _M.MAV_MISSION_ERROR)]
        if self.state != self.GETLIST:
            return [self._text("IGN MISSION_ITEM: Busy"), self._ack(src, _M.MAV_MISSION_ERROR)]
        self._t_recv = now_s
        if msg.seq != self._seq:
            return []                                       # not the expected one: ignored, re-requested
        self._int_mode = is_int
        item = MissionItem.from_msg(msg)
        result = check_item(item, self._type)
        if result != _M.MAV_MISSION_ACCEPTED:
            self.state = self.IDLE
            return [self._text("IGN MISSION_ITEM: Invalid item"), self._ack(src, result)]
        self._received.append(item)
        self._seq += 1
        if self._seq < self._count:
            return [self._request(now_s)]
        self.state = self.IDLE
        if self._type == FENCE:
            result = check_fence_plan(self._received)
            if result != _M.MAV_MISSION_ACCEPTED:
                return [self._text("Geofence rejected: invalid polygon or circle"), self._ack(src, result)]
        self._store(self._type, self._received)
        if self._type == MISSION:
            marked = [it.seq for it in self._received if it.current]
            self.current_seq = marked[-1] if marked else 0
        self.counters["uploads"] += 1
        return [self._ack(src, _M.MAV_MISSION_ACCEPTED)]

    def _on_request_list(self, msg, src, now_s) -> list[Reply]:
        mtype = int(msg.mission_type)
        if self.state == self.SENDLIST and self._seq == self._count:
            self.state = self.IDLE                          # finished, final ACK lost: start over
        if not (self.state == self.IDLE or (self.state == self.SENDLIST and mtype == self._type
                                            and src == self._partner)):
            return [self._text("Mission download request ignored, already active", _M.MAV_SEVERITY_INFO)]
        if mtype not in MISSION_TYPES:
            return [self._ack(src, _M.MAV_MISSION_INVALID, mtype)]
        self._t_recv = now_s
        self.state = self.SENDLIST
        self._type, self._partner = mtype, src
        self._seq, self._count = 0, len(self.plans[mtype])
        self._t_sent = now_s
        if self._count == 0:
            self.state = self.IDLE
        self.counters["downloads"] += 1
        return [Reply("MISSION_COUNT", {"target_system": src[0], "target_component": src[1],
                                        "count": self._count, "mission_type": mtype})]

    def _on_request(self, msg, src, now_s) -> list[Reply]:
        self._int_mode = msg.get_type() == "MISSION_REQUEST_INT"
        if src != self._partner:
            return [self._text("WPM: REJ. CMD: partner id mismatch")]
        if self.state == self.IDLE:
            return []                     # PX4 ignores requests outside a transfer silently
        if self.state != self.SENDLIST:
            return [self._text("WPM: REJ. CMD: Busy")]
        if int(msg.mission_type) != self._type:
            return []
        self._t_recv = now_s
        if msg.seq == self._seq and self._seq < self._count:
            self._seq += 1
        elif msg.seq != self._seq - 1:
            self.state = self.IDLE
            return [self._ack(src, _M.MAV_MISSION_ERROR), self._text("WPM: REJ. CMD: Req. WP was unexpected")]
        return [self._item_reply(int(msg.seq), now_s)]

    def _on_ack(self, msg, src, now_s) -> list[Reply]:
        if src != self._partner:
            return [self._text("REJ. WP CMD: partner id mismatch")]
        if self.state == self.SENDLIST and int(msg.mission_type) == self._type:
            self.state = self.IDLE
        elif self.state == self.GETLIST:
            if msg.type == _M.MAV_MISSION_UNSUPPORTED:      # the partner wants the other item form
                self._int_mode = not self._int_mode
                return [self._request(now_s)]
            if msg.type == _M.MAV_MISSION_OPERATION_CANCELLED:
                self.state = self.IDLE
        return []

    def _on_clear_all(self, msg, src, now_s) -> list[Reply]:
        if self.state != self.IDLE:
            return [self._text("WPM: IGN CLEAR CMD: Busy")]
        mtype = int(msg.mission_type)
        self._type = mtype
        types = MISSION_TYPES if mtype == ALL else ((mtype,) if mtype in MISSION_TYPES else ())
        if not types:
            return [self._ack(src, _M.MAV_MISSION_ERROR)]
        for t in types:
            self._store(t, ())
        self.counters["clears"] += 1
        return [self._ack(src, _M.MAV_MISSION_ACCEPTED)]

    # -------------------------------------------------------------- timing
    def poll(self, now_s: float) -> list[Reply]:
        """Retries and timeouts (call every tick): repeat an unanswered item request; abandon silent transfers."""
        if self.state == self.GETLIST and now_s - self._t_sent > RETRY_TIMEOUT_S:
            if now_s - self._t_recv > PROTOCOL_TIMEOUT_S:
                self.state = self.IDLE
                self.counters["timeouts"] += 1
                return [self._text("Operation timeout")]
            return [self._request(now_s)]
        if self.state == self.SENDLIST and now_s - max(self._t_recv, self._t_sent) > PROTOCOL_TIMEOUT_S:
            self.state = self.IDLE
            self.counters["timeouts"] += 1
            return [self._text("Operation timeout")]
        return []

    # ---------------------------------------------------------------- plans
    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current mission item (False when it is not in the mission)."""
        if not 0 <= seq < len(self.plans[MISSION]):
            return False
        self.current_seq = int(seq)
        return True
