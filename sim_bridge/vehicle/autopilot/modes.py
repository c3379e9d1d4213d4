"""What PX4's navigator flies in its autonomous modes: mission items, Return, orbit. No I/O.

Each task turns the vehicle state into a *navigation target* (:class:`Nav`):
a point to fly to (smoothed by :mod:`smoothing`), or a landing, with the
cruise speed and heading. The autopilot (``core``) owns the modes and feeds
the target through the active cascade. PX4 sources read for the facts:
``src/modules/navigator`` (mission.cpp, mission_block.cpp, rtl.cpp, loiter.cpp)
and ``src/modules/flight_mode_manager/tasks`` (Auto, Orbit).

Mission (AUTO.MISSION), as PX4 for a multicopter:

* NAV_TAKEOFF: climb above the current position to the item's altitude;
  reached within NAV_MC_ALT_RAD. A mission started on the ground whose first
  navigation item is not a takeoff gets one (to that item's altitude, at
  least MIS_TAKEOFF_ALT), as PX4 does.
* NAV_WAYPOINT: fly to the point; reached when closer horizontally than the
  acceptance radius (param2, or NAV_ACC_RAD when 0) and vertically than
  NAV_MC_ALT_RAD; then hold param1 seconds; param4 is the heading (NaN:
  towards the waypoint, MPC_YAW_MODE 0).
* NAV_LOITER_TIME: fly to the point, hold param1 seconds; NAV_LOITER_UNLIM: hold.
* NAV_LAND: fly to the point at the current altitude, then land (AUTO.LAND's descent).
* NAV_RETURN_TO_LAUNCH: continue in AUTO.RTL.
* DO_CHANGE_SPEED: param2 > 0 sets the cruise speed (-1: back to MPC_XY_CRUISE).
* Other DO_/camera/gimbal items take no time and do nothing here.
* Every item is reported reached (MISSION_ITEM_REACHED) when completed, DO items
  included, as PX4 does: MAVSDK's ``is_mission_finished`` counts them.
* After the last item the vehicle holds (loiters) where it is.

Return (AUTO.RTL): climb to the return altitude (if lower), fly home, descend to
RTL_DESCEND_ALT, wait RTL_LAND_DELAY (-1: stay), land. The return altitude is PX4's
for a multicopter (navigator ``rtl.cpp``, :func:`rtl_return_altitude_m`): RTL_RETURN_ALT,
lowered inside RTL_MIN_DIST to the return cone (RTL_CONE_ANG), 2 x the distance within
NAV_ACC_RAD, never below the current altitude. (Rally points are not emulated.)

Coordinates: global frames through ``companion.geo.GeoReference`` (home);
MAV_FRAME_GLOBAL(_INT) altitudes are AMSL, the _RELATIVE_ALT frames above home;
local frames carry metres (x, y as MISSION_ITEM_INT's 1e-4 m integers).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.geo import GeoReference
from sim_bridge.vehicle.mission import MissionEvent

_M = mavlink2
GLOBAL_AMSL = (_M.MAV_FRAME_GLOBAL, _M.MAV_FRAME_GLOBAL_INT)
GLOBAL_RELATIVE = (_M.MAV_FRAME_GLOBAL_RELATIVE_ALT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
LOCAL = (_M.MAV_FRAME_LOCAL_NED, _M.MAV_FRAME_LOCAL_OFFSET_NED)
NAV_COMMANDS = (_M.MAV_CMD_NAV_WAYPOINT, _M.MAV_CMD_NAV_TAKEOFF, _M.MAV_CMD_NAV_LOITER_TIME,
                _M.MAV_CMD_NAV_LOITER_UNLIM, _M.MAV_CMD_NAV_LAND, _M.MAV_CMD_NAV_RETURN_TO_LAUNCH)


@dataclass
class Nav:
    """A navigation target. ``kind``: "goto" (fly to ``target``), "land" (descend at ``target``'s xy)
    or "rtl" (hand over to Return)."""

    kind: str
    target: np.ndarray
    yaw_rad: float = math.nan          # NaN: face the direction of travel
    climb_speed_m_s: float = math.nan  # NaN: MPC_Z_V_AUTO_UP


def item_position(item, home: GeoReference, current: np.ndarray) -> np.ndarray:
    """NED position [m] of a mission item; 0/0 latitude-longitude or NaN altitude keep the current value."""
    pos = np.array(current, dtype=float)
    f = int(item.frame)
    if f in GLOBAL_AMSL + GLOBAL_RELATIVE:
        if item.x != 0 or item.y != 0:
            pos[0], pos[1] = home.project(item.x * 1e-7, item.y * 1e-7)
        if math.isfinite(item.z):
            pos[2] = home.alt_m - item.z if f in GLOBAL_AMSL else -float(item.z)
    elif f in LOCAL:
        pos[0], pos[1] = item.x * 1e-4, item.y * 1e-4
        if math.isfinite(item.z):
            pos[2] = float(item.z)
    return pos


class MissionRunner:
    """Progress through a mission plan (see module docstring); emits :class:`MissionEvent` records."""

    def __init__(self):
        self.items: list = []
        self.current = 0
        self.events: list[MissionEvent] = []
        self.reached: list[int] = []            # seq of every item reached, in order
        self.speed_m_s: float | None = None     # DO_CHANGE_SPEED
        self._phase = "idle"                    # "takeoff" (inserted), "item", "hold", "done"
        self._hold_until = math.inf
        self._target: np.ndarray | None = None
        self._inserted_takeoff: np.ndarray | None = None
        self._first_nav_pending = False

    def set_items(self, items) -> None:
        self.items = [it for it in items if int(getattr(it, "mission_type", 0)) == _M.MAV_MISSION_TYPE_MISSION]
        self.current = 0
        self._phase = "idle"
        self.events.append(MissionEvent("current", 0))

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(len(self.items), 1):
            return False
        self.current = int(seq)
        if self._phase == "done":
            self._phase = "item"
        self._target = None
        self.events.append(MissionEvent("current", self.current))
        return True

    def start(self, landed: bool, position: np.ndarray, home: GeoReference, params) -> bool:
        """Begin (or resume) at the current item; False when there is nothing to fly."""
        if self.current >= len(self.items):
            return False
        self._phase = "item"
        self._target = None
        self._inserted_takeoff = None
        self._first_nav_pending = False
        if landed:
            nav = next((it for it in self.items[self.current:] if int(it.command) in NAV_COMMANDS), None)
            if nav is not None and int(nav.command) != _M.MAV_CMD_NAV_TAKEOFF:
                alt = -item_position(nav, home, position)[2]
                alt = max(alt, params["MIS_TAKEOFF_ALT"])
                self._inserted_takeoff = np.array([position[0], position[1], -alt])
                self._phase = "takeoff"
                self._first_nav_pending = int(nav.command) == _M.MAV_CMD_NAV_WAYPOINT and nav is self.items[self.current]
        return True

    @property
    def finished(self) -> bool:
        """True once the mission has been flown to its end (or handed over to Return by its RTL item)."""
        return bool(self.items) and self._phase == "done"

    @property
    def taking_off(self) -> bool:
        """True while the mission climbs: its inserted takeoff or a NAV_TAKEOFF item."""
        if self._phase == "takeoff":
            return True
        return (self._phase == "item" and self.current < len(self.items)
                and int(self.items[self.current].command) == _M.MAV_CMD_NAV_TAKEOFF)

    def _reach(self) -> None:
        if self._inserted_takeoff is not None and self._first_nav_pending:
            # PX4 flies a first waypoint from the ground as its takeoff and reports no REACHED for it
            self._first_nav_pending = False
            return
        self.reached.append(self.current)
        self.events.append(MissionEvent("reached", self.current))

    def _advance(self) -> None:
        self.current += 1
        self._target = None
        self._phase = "item" if self.current < len(self.items) else "done"
        if self.current < len(self.items):
            self.events.append(MissionEvent("current", self.current))

    def step(self, t_s: float, position: np.ndarray, home: GeoReference, params) -> Nav:
        """The navigation target now; advances through reached items."""
        pos = np.asarray(position, dtype=float)
        alt_rad = params["NAV_MC_ALT_RAD"]
        if self._phase == "takeoff":
            tgt = self._inserted_takeoff
            if abs(pos[2] - tgt[2]) < alt_rad:
                self._phase = "item"
            else:
                return Nav("goto", tgt, climb_speed_m_s=params["MPC_TKO_SPEED"])
        for _ in range(len(self.items) + 1):      # skip non-navigation items in one tick
            if self._phase == "done" or self.current >= len(self.items):
                self._phase = "done"
                if self._target is None:
                    self._target = pos.copy()
                return Nav("goto", self._target)
            it = self.items[self.current]
            cmd = int(it.command)
            if cmd == _M.MAV_CMD_DO_CHANGE_SPEED:
                self.speed_m_s = float(it.param2) if math.isfinite(it.param2) and it.param2 > 0 else None
                self._reach()           # PX4 reports every item it completes, DO items included
                self._advance()
                continue
            if cmd not in NAV_COMMANDS:
                self._reach()
                self._advance()
                continue
            if cmd == _M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                # the mission hands over to Return: the item is reached and the mission is complete
                # (MISSION_CURRENT mission_state COMPLETE, which MAVSDK's is_mission_finished reads)
                self._reach()
                self._phase = "done"
                return Nav("rtl", pos.copy())
            if self._target is None:
                self._target = item_position(it, home, pos)
                if cmd == _M.MAV_CMD_NAV_TAKEOFF:
                    self._target[0:2] = pos[0:2]
                if cmd == _M.MAV_CMD_NAV_LAND:
                    self._target[2] = pos[2]
            tgt = self._target
            if cmd == _M.MAV_CMD_NAV_LAND:
                if math.hypot(*(tgt[0:2] - pos[0:2])) < 1.0:
                    return Nav("land", tgt)
                return Nav("goto", tgt)
            if self._phase == "hold":
                if t_s >= self._hold_until:
                    self._advance()
                    continue
                return Nav("goto", tgt, yaw_rad=_yaw_param(it))
            radius = float(it.param2) if cmd == _M.MAV_CMD_NAV_WAYPOINT and it.param2 > 0 else params["NAV_ACC_RAD"]
            if cmd in (_M.MAV_CMD_NAV_LOITER_TIME, _M.MAV_CMD_NAV_LOITER_UNLIM, _M.MAV_CMD_NAV_TAKEOFF):
                radius = min(radius, 1.0) if cmd != _M.MAV_CMD_NAV_TAKEOFF else math.inf
            reached = (math.hypot(*(tgt[0:2] - pos[0:2])) < radius and abs(tgt[2] - pos[2]) < alt_rad)
            if not reached:
                return Nav("goto", tgt, yaw_rad=_yaw_param(it),
                           climb_speed_m_s=params["MPC_TKO_SPEED"] if cmd == _M.MAV_CMD_NAV_TAKEOFF else math.nan)
            self._reach()
            hold = 0.0
            if cmd in (_M.MAV_CMD_NAV_WAYPOINT, _M.MAV_CMD_NAV_LOITER_TIME):
                hold = max(float(it.param1), 0.0) if math.isfinite(it.param1) else 0.0
            if cmd == _M.MAV_CMD_NAV_LOITER_UNLIM:
                hold = math.inf
            if hold > 0.0:
                self._phase = "hold"
                self._hold_until = t_s + hold
                return Nav("goto", tgt, yaw_rad=_yaw_param(it))
            self._advance()
        return Nav("goto", pos.copy())


def _yaw_param(item) -> float:
    y = float(item.param4)
    return math.radians(y) if math.isfinite(y) and int(item.command) != _M.MAV_CMD_NAV_TAKEOFF else math.nan


def rtl_return_altitude_m(position: np.ndarray, params) -> float:
    """The height above home PX4's multicopter RTL returns at, from ``position`` (NED, home at the origin).

    RTL_CONE_ANG > 0 (PX4's default 45 deg): within NAV_ACC_RAD of home 2 x the distance; else
    RTL_RETURN_ALT, inside RTL_MIN_DIST lowered to the cone's height ``d / tan(angle)`` (the angle
    clamped to 1..89 deg), and at least 2 x NAV_ACC_RAD. RTL_CONE_ANG 0: RTL_RETURN_ALT. Never below
    the current height (measured on PX4 v1.17: hovering 2.5 m over home it returns "2 m above
    destination" and lands, 30 m after a mission 70 m away)."""
    height = -float(position[2])
    d = math.hypot(float(position[0]), float(position[1]))
    alt = float(params["RTL_RETURN_ALT"])
    cone_deg = float(params["RTL_CONE_ANG"])
    if cone_deg > 0:
        acc = float(params["NAV_ACC_RAD"])
        if d <= acc:
            alt = 2.0 * d
        else:
            if d <= params["RTL_MIN_DIST"]:
                alt = min(d / math.tan(math.radians(min(max(cone_deg, 1.0), 89.0))), alt)
            alt = max(alt, 2.0 * acc)
    return max(alt, height)


class RtlRunner:
    """AUTO.RTL phases: climb, return, descend, delay, land (module docstring)."""

    def __init__(self):
        self.phase = "climb"
        self._alt = 0.0
        self._climb_xy = np.zeros(2)
        self._delay_until = math.inf

    def start(self, position: np.ndarray, params) -> None:
        self.phase = "climb"
        self._alt = rtl_return_altitude_m(position, params)
        self._climb_xy = np.array(position[0:2], dtype=float)

    def step(self, t_s: float, position: np.ndarray, params) -> Nav:
        pos = np.asarray(position, dtype=float)
        alt_rad = params["NAV_MC_ALT_RAD"]
        if self.phase == "climb":
            tgt = np.array([pos[0], pos[1], -self._alt])
            if abs(pos[2] - tgt[2]) < alt_rad:
                self.phase = "return"
            else:
                return Nav("goto", np.array([self._climb_xy[0], self._climb_xy[1], -self._alt]))
        if self.phase == "return":
            tgt = np.array([0.0, 0.0, -self._alt])
            if math.hypot(pos[0], pos[1]) < 1.0:
                self.phase = "descend"
            else:
                return Nav("goto", tgt)
        if self.phase == "descend":
            alt = min(self._alt, params["RTL_DESCEND_ALT"])
            tgt = np.array([0.0, 0.0, -alt])
            if abs(pos[2] - tgt[2]) < alt_rad:
                delay = params["RTL_LAND_DELAY"]
                self.phase = "delay"
                self._delay_until = math.inf if delay < 0 else t_s + delay
            else:
                return Nav("goto", tgt)
        if self.phase == "delay":
            if t_s < self._delay_until:
                return Nav("goto", np.array([0.0, 0.0, -min(self._alt, params["RTL_DESCEND_ALT"])]))
            self.phase = "land"
        return Nav("land", np.array([0.0, 0.0, pos[2]]))


@dataclass
class Orbit:
    """MAV_CMD_DO_ORBIT: circle ``centre`` at ``radius`` (> 0: clockwise seen from above) and ``speed``."""

    centre: np.ndarray
    radius_m: float
    speed_m_s: float
    yaw_behaviour: int
    angle_rad: float = 0.0

    def setpoint(self, dt: float):
        """Advance along the circle; returns position, velocity, acceleration, yaw (NED)."""
        r = abs(self.radius_m)
        direction = 1.0 if self.radius_m * self.speed_m_s >= 0 else -1.0
        w = direction * abs(self.speed_m_s) / r
        self.angle_rad = math.remainder(self.angle_rad + w * dt, 2 * math.pi)
        c, s = math.cos(self.angle_rad), math.sin(self.angle_rad)
        pos = self.centre + np.array([r * c, r * s, 0.0])
        vel = np.array([-r * w * s, r * w * c, 0.0])
        acc = np.array([-r * w * w * c, -r * w * w * s, 0.0])
        yaw = math.atan2(-s, -c)        # 0 (ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TO_CIRCLE_CENTER)
        if self.yaw_behaviour == 3:     # front tangent to the circle
            yaw = math.atan2(vel[1], vel[0])
        elif self.yaw_behaviour in (1, 2):  # hold initial heading / uncontrolled
            yaw = math.nan
        return pos, vel, acc, yaw
