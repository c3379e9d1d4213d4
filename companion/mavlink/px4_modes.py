"""PX4 flight modes as they travel in MAVLink (HEARTBEAT.custom_mode, MAV_CMD_DO_SET_MODE).

PX4 packs its mode into the 32-bit ``custom_mode`` as the union
``px4_custom_mode`` of PX4-Autopilot ``src/modules/commander/px4_custom_mode.h``::

    struct { uint16_t reserved; uint8_t main_mode; uint8_t sub_mode; }

i.e. ``custom_mode = main_mode << 16 | sub_mode << 24`` on the little-endian
wire. ``HEARTBEAT.base_mode`` carries ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` and,
when armed, ``MAV_MODE_FLAG_SAFETY_ARMED``. ``MAV_CMD_DO_SET_MODE`` carries
param1 = base mode (with CUSTOM_MODE_ENABLED), param2 = main mode, param3 = sub mode.

MAVSDK's names (``mavsdk.telemetry.FlightMode``) for the modes used here:
HOLD = AUTO/LOITER, OFFBOARD = OFFBOARD, LAND = AUTO/LAND, POSCTL = POSCTL.
"""
from __future__ import annotations

from enum import IntEnum, StrEnum

from pymavlink.dialects.v20 import common as mavlink2


class MainMode(IntEnum):
    """PX4_CUSTOM_MAIN_MODE."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE_LEGACY = 8
    SIMPLE = 9
    TERMINATION = 10


class AutoSubMode(IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO (sub mode of MainMode.AUTO)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3      # "HOLD" in QGroundControl and MAVSDK
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


class Px4Mode(StrEnum):
    """The PX4 modes slungload uses, by the names people see (QGroundControl's and MAVSDK's); each member
    equals its name as a string, so telemetry, metrics.json and scripts keep comparing with "HOLD"."""

    MANUAL = "MANUAL"
    ALTCTL = "ALTCTL"
    POSCTL = "POSCTL"
    ACRO = "ACRO"
    OFFBOARD = "OFFBOARD"
    STABILIZED = "STABILIZED"
    READY = "READY"
    TAKEOFF = "TAKEOFF"
    HOLD = "HOLD"           # AUTO.LOITER
    MISSION = "MISSION"
    RTL = "RTL"
    LAND = "LAND"
    PRECLAND = "PRECLAND"


#: (main, sub) of each :class:`Px4Mode`.
MODES: dict[Px4Mode, tuple[int, int]] = {
    Px4Mode.MANUAL: (MainMode.MANUAL, 0),
    Px4Mode.ALTCTL: (MainMode.ALTCTL, 0),
    Px4Mode.POSCTL: (MainMode.POSCTL, 0),
    Px4Mode.ACRO: (MainMode.ACRO, 0),
    Px4Mode.OFFBOARD: (MainMode.OFFBOARD, 0),
    Px4Mode.STABILIZED: (MainMode.STABILIZED, 0),
    Px4Mode.READY: (MainMode.AUTO, AutoSubMode.READY),
    Px4Mode.TAKEOFF: (MainMode.AUTO, AutoSubMode.TAKEOFF),
    Px4Mode.HOLD: (MainMode.AUTO, AutoSubMode.LOITER),
    Px4Mode.MISSION: (MainMode.AUTO, AutoSubMode.MISSION),
    Px4Mode.RTL: (MainMode.AUTO, AutoSubMode.RTL),
    Px4Mode.LAND: (MainMode.AUTO, AutoSubMode.LAND),
    Px4Mode.PRECLAND: (MainMode.AUTO, AutoSubMode.PRECLAND),
}

BASE_MODE_CUSTOM = mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
BASE_MODE_ARMED = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


def encode_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """``custom_mode`` word of ``(main_mode, sub_mode)``: ``main << 16 | sub << 24``.

    Raises
    ------
    ValueError
        When a mode does not fit in 8 bits.
    """
    main_mode, sub_mode = int(main_mode), int(sub_mode)
    if not (0 <= main_mode <= 255 and 0 <= sub_mode <= 255):
        raise ValueError(f"PX4 main/sub mode must be 0..255, got {main_mode}, {sub_mode}")
    return (main_mode << 16) | (sub_mode << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """``(main_mode, sub_mode)`` of a ``custom_mode`` word (the inverse of :func:`encode_custom_mode`)."""
    c = int(custom_mode) & 0xFFFFFFFF
    return (c >> 16) & 0xFF, (c >> 24) & 0xFF


def mode_name(main_mode: int, sub_mode: int = 0) -> Px4Mode | str:
    """The :class:`Px4Mode` ("HOLD", "OFFBOARD", ...) of a PX4 main/sub mode, or the string ``"MAIN.SUB"`` if unknown.

    Modes other than AUTO ignore the sub mode (POSCTL sub modes ORBIT/SLOW read "POSCTL").
    """
    main_mode, sub_mode = int(main_mode), int(sub_mode)
    for name, (m, s) in MODES.items():
        if m == main_mode and (main_mode != MainMode.AUTO and s == 0 or s == sub_mode):
            return name
    return f"{main_mode}.{sub_mode}"


def mode_from_name(name: str) -> tuple[int, int]:
    """``(main, sub)`` of a mode name (case-insensitive; "LOITER" is an alias of "HOLD").

    Raises
    ------
    ValueError
        Naming the unknown mode and the known ones.
    """
    key = name.strip().upper().replace("AUTO.", "")
    if key == "LOITER":
        key = "HOLD"
    if key == "POSITION":
        key = "POSCTL"
    if key not in MODES:
        raise ValueError(f"unknown PX4 mode {name!r}; known: {', '.join(MODES)}")
    m, s = MODES[key]
    return int(m), int(s)


def heartbeat_mode_name(base_mode: int, custom_mode: int) -> Px4Mode | str:
    """Mode name shown by a HEARTBEAT, or "UNKNOWN" when CUSTOM_MODE_ENABLED is not set."""
    if not int(base_mode) & BASE_MODE_CUSTOM:
        return "UNKNOWN"
    return mode_name(*decode_custom_mode(custom_mode))


def is_armed(base_mode: int) -> bool:
    """True when ``base_mode`` has MAV_MODE_FLAG_SAFETY_ARMED."""
    return bool(int(base_mode) & BASE_MODE_ARMED)
