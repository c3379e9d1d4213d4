"""What the vehicle is and whether it is ready: AUTOPILOT_VERSION and the readiness to arm (pure).

* :func:`px4_version` -- PX4's ``flight_sw_version`` (AUTOPILOT_VERSION, read at connect with
  MAV_CMD_REQUEST_MESSAGE) as ``(major, minor, patch, type)``; PX4 packs it as
  ``major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE`` (v1.17.0-alpha1: 0x01110040).
* :func:`output_refusal` -- why the vehicle cannot take an output level (``fly --output``), or None.
  PX4 removed SET_ACTUATOR_CONTROL_TARGET in v1.14 (its mavlink receiver no longer handles the
  message: actuator commands would be ignored and OFFBOARD never entered), so on PX4 >= 1.14
  ``--output actuator`` is refused before anything arms.
* :func:`readiness_missing` -- what the vehicle still lacks before arming makes sense: its
  HEARTBEAT ``system_status`` past boot (MAV_STATE_STANDBY or later; PX4 reports MAV_STATE_UNINIT
  while its checks have not run), the pre-arm checks of SYS_STATUS (bit MAV_SYS_STATUS_PREARM_CHECK
  of ``onboard_control_sensors_health``; PX4 v1.17 sets it in ``health`` only, about 2 s after
  "home set", when it prints "Ready for takeoff!"), a home position (HOME_POSITION) and a 3D GPS
  fix (GPS_RAW_INT ``fix_type`` >= 3, when the vehicle reports GPS at all).

Measured on PX4 v1.17 SITL with px4-sim, PX4 started 0.5 s before (PX4 time): GPS 3D fix 4.1 s,
first HOME_POSITION 4.8 s, system_status STANDBY 7.8 s, pre-arm bit 9.4 s; arming before that is
answered MAV_RESULT_TEMPORARILY_REJECTED.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

#: PX4 versions from which SET_ACTUATOR_CONTROL_TARGET is gone (PX4-Autopilot v1.14.0 release notes:
#: control allocation replaced the mixers; mavlink_receiver no longer handles the message)
ACTUATOR_REMOVED_IN = (1, 14)

#: MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET (bit 10; current MAVLink calls it RESERVED3, pymavlink has no name
#: for it). PX4 v1.17 does not set it (capabilities 0xe8ff, measured)
CAPABILITY_SET_ACTUATOR_TARGET = 1024

_FW_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc", 255: "official"}


def px4_version(flight_sw_version: int | None) -> tuple[int, int, int, int] | None:
    """``(major, minor, patch, type)`` of AUTOPILOT_VERSION.flight_sw_version (None: unknown)."""
    if not flight_sw_version:
        return None
    v = int(flight_sw_version)
    return (v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF, v & 0xFF


def version_text(flight_sw_version: int | None) -> str:
    """``"1.17.0-alpha"`` (``"unknown"`` without a version)."""
    v = px4_version(flight_sw_version)
    if v is None:
        return "unknown"
    kind = _FW_TYPES.get(v[3], str(v[3]))
    return f"{v[0]}.{v[1]}.{v[2]}" + ("" if kind == "official" else f"-{kind}")


def output_refusal(output: str, flight_sw_version: int | None, capabilities: int | None = None) -> str | None:
    """The reason the vehicle cannot fly ``output`` (``fly --output``), or None when it may.

    ``actuator`` on PX4 >= 1.14 is refused; so is ``actuator`` on a vehicle whose AUTOPILOT_VERSION
    capabilities lack MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET.
    """
    if output not in ("actuator", "motors"):
        return None
    v = px4_version(flight_sw_version)
    if v is not None and v[:2] >= ACTUATOR_REMOVED_IN:
        return (f"--output {output} needs SET_ACTUATOR_CONTROL_TARGET, which PX4 removed in v1.14 "
                f"(this vehicle runs PX4 {version_text(flight_sw_version)}: it would ignore the commands "
                f"and never enter OFFBOARD); fly --output attitude instead (Controller C's attitude, "
                f"body rates and thrust as SET_ATTITUDE_TARGET)")
    if capabilities is not None and not capabilities & CAPABILITY_SET_ACTUATOR_TARGET:
        return (f"--output {output} needs SET_ACTUATOR_CONTROL_TARGET, and this vehicle's AUTOPILOT_VERSION "
                f"does not offer it (capability SET_ACTUATOR_TARGET missing); fly --output attitude instead")
    return None


def sends_statustext_to_gcs_only(flight_sw_version: int | None) -> bool:
    """PX4 before v1.14 sends STATUSTEXT on a link only after a ground-station (MAV_TYPE_GCS) heartbeat
    there (measured on v1.13.3: a companion-only link got no reasons); None version: False."""
    v = px4_version(flight_sw_version)
    return v is not None and v[:2] < ACTUATOR_REMOVED_IN


def readiness_missing(tel, require_prearm: bool | None = None) -> list[str]:
    """What ``tel`` (a ``companion.mavlink.link.Telemetry``) still lacks before arming (empty: ready).

    ``require_prearm``: wait for the SYS_STATUS pre-arm bit (default: when the vehicle has reported
    the bit at all, or runs PX4 >= 1.14, which sets it once its pre-arm checks pass).
    """
    missing = []
    if tel.system_status in (mavlink2.MAV_STATE_UNINIT, mavlink2.MAV_STATE_BOOT, mavlink2.MAV_STATE_CALIBRATING):
        name = mavlink2.enums["MAV_STATE"][tel.system_status].name if tel.system_status in \
            mavlink2.enums["MAV_STATE"] else str(tel.system_status)
        missing.append(f"system status past boot (HEARTBEAT {name})")
    if require_prearm is None:
        v = px4_version(tel.flight_sw_version)
        require_prearm = tel.prearm_reported or (v is not None and v[:2] >= ACTUATOR_REMOVED_IN)
    if require_prearm and not tel.prearm_ok:
        missing.append("pre-arm checks (SYS_STATUS health bit PREARM_CHECK)")
    if not tel.has_home:
        missing.append("home position (HOME_POSITION)")
    if tel.gps_fix_type is not None and tel.gps_fix_type < mavlink2.GPS_FIX_TYPE_3D_FIX:
        missing.append(f"GPS 3D fix (GPS_RAW_INT fix_type {tel.gps_fix_type})")
    return missing
