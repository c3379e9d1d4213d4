"""The navigator task the emulated PX4 flies (pure; no I/O).

PX4's navigator runs one mode object at a time (``src/modules/navigator``: Loiter, Takeoff, Land, Mission,
RTL; the orbit is POSCTL's FlightTaskOrbit): :class:`NavigatorTask` names which one, so the autopilot's
``task`` is a closed set instead of free strings. Members equal their lower-case names (``StrEnum``), the
strings metrics and tests already compare with.
"""
from __future__ import annotations

from enum import StrEnum


class NavigatorTask(StrEnum):
    """What the autopilot's position setpoint follows outside OFFBOARD (and as OFFBOARD's fallback)."""

    HOLD = "hold"           # AUTO.LOITER: brake, then hold the loiter point
    TAKEOFF = "takeoff"     # AUTO.TAKEOFF: climb to MIS_TAKEOFF_ALT
    LAND = "land"           # AUTO.LAND (and the landings of missions and Return)
    MISSION = "mission"     # AUTO.MISSION: the uploaded plan
    RTL = "rtl"             # AUTO.RTL: climb, return, land
    ORBIT = "orbit"         # POSCTL's orbit sub mode (MAV_CMD_DO_ORBIT)
