"""PX4's battery warning levels and its low-battery failsafe (COM_LOW_BAT_ACT). No I/O.

PX4 (``Battery::determineWarning``, commander's battery check and ``failsafe.cpp``): the state of
charge below BAT_LOW_THR (15 %) is LOW, below BAT_CRIT_THR (7 %) CRITICAL, below BAT_EMERGEN_THR
(5 %) EMERGENCY; while armed a level only gets worse. COM_LOW_BAT_ACT: 0 a warning only, 1 Return
at CRITICAL, 2 Land at CRITICAL, 3 (default) Return at CRITICAL and Land at EMERGENCY; LOW is always
a warning. A level no worse than the one at arming only warns. Return and Land hold COM_FAIL_ACT_T
first, as every PX4 failsafe that lets the user take over (:mod:`datalink`).
"""
from __future__ import annotations

NONE, LOW, CRITICAL, EMERGENCY = 0, 1, 2, 3
#: PX4's STATUSTEXT for each level, all at severity CRITICAL (LOW and CRITICAL measured on the v1.17 SITL
#: binary; EMERGENCY's by the same pattern, not measured)
WARNING_TEXTS = {LOW: "Low battery", CRITICAL: "Critical battery", EMERGENCY: "Emergency battery"}


def warning_level(remaining: float, params) -> int:
    """PX4's battery warning for a state of charge ``remaining`` (0..1; negative: unknown)."""
    if remaining < 0:
        return NONE
    if remaining < params["BAT_EMERGEN_THR"]:
        return EMERGENCY
    if remaining < params["BAT_CRIT_THR"]:
        return CRITICAL
    if remaining < params["BAT_LOW_THR"]:
        return LOW
    return NONE


def low_battery_action(com_low_bat_act: int, level: int) -> str | None:
    """The failsafe mode COM_LOW_BAT_ACT asks for at ``level`` (None: a warning only)."""
    act = int(com_low_bat_act)
    if level == CRITICAL:
        return {1: "RTL", 2: "LAND", 3: "RTL"}.get(act)
    if level == EMERGENCY:
        return {1: "RTL", 2: "LAND", 3: "LAND"}.get(act)
    return None
