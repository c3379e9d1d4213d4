"""The parameters the emulated PX4 really has, and the MAVLink parameter protocol's value encoding.

Only parameters that change the vehicle's behaviour are listed (no decorative
ones). Names and meanings follow PX4 where PX4 has the parameter; the
``SLG_*`` ones are slungload's own (the payload camera of thesis sec. 5.3).

| name | type | default | meaning |
|---|---|---|---|
| COM_OF_LOSS_T | float | 1.0 s | offboard setpoint-loss timeout before the failsafe |
| COM_OBL_RC_ACT | int32 | 5 | failsafe after offboard loss: 0 Position, 4 Land, 5 Hold |
| MPC_LAND_SPEED | float | 0.7 m/s | descent speed of LAND |
| MPC_TKO_SPEED | float | 1.5 m/s | climb speed of TAKEOFF |
| MPC_XY_VEL_MAX | float | 1.0 m/s | horizontal speed limit of the position loop |
| MPC_Z_VEL_MAX_UP, _DN | float | 1.0 m/s | vertical speed limits of the position loop |
| MIS_TAKEOFF_ALT | float | 2.5 m | takeoff altitude above home when NAV_TAKEOFF gives none |
| SLG_CAM_RATE | float | 50 Hz | payload camera frame rate (LANDING_TARGET) |
| SLG_CAM_NOISE | float | 0.0 | camera noise, std of tan(theta) |
| SLG_CAM_DROP | float | 0.0 | camera frame dropout probability |

The speed limits act as in PX4's position loop: the position error handed
to Controller A is clipped so that its steady velocity (K_p e = K_d v, eq.
(3.35)) does not exceed the limit, and velocity feed-forward is clipped to the
limit. PX4's default MPC_XY_VEL_MAX is 12 m/s; 1 m/s here, because the thesis's
attitude gains (Table 3.2) saturate the motors for the large tilts a 12 m/s
position loop would request on a position step.

PX4's own default for COM_OBL_RC_ACT is 0 (Position mode, which without
sticks holds position); the issue asks for HOLD, so the default here is 5.

Values travel as PARAM_VALUE.param_value (a float). PX4 declares
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, so an INT32 parameter's four
bytes are carried unchanged inside the float (``struct`` reinterpretation),
as MAVSDK and QGroundControl expect from PX4.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any, Mapping

from pymavlink.dialects.v20 import common as mavlink2

REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT32 = mavlink2.MAV_PARAM_TYPE_INT32

#: allowed values of COM_OBL_RC_ACT and the mode each selects
OFFBOARD_LOSS_ACTIONS = {0: "POSCTL", 4: "LAND", 5: "HOLD"}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name (<= 16 chars), MAVLink type, default, bounds, description."""

    name: str
    type: int
    default: float
    minimum: float
    maximum: float
    description: str
    choices: tuple[int, ...] = ()


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "offboard loss timeout [s]"),
    ParamSpec("COM_OBL_RC_ACT", INT32, 5, 0, 5, "offboard loss failsafe: 0 Position, 4 Land, 5 Hold",
              choices=tuple(OFFBOARD_LOSS_ACTIONS)),
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.5, 100.0, "default takeoff altitude above home [m]"),
    ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, 0.1, 5.0, "landing descent speed [m/s]"),
    ParamSpec("MPC_XY_VEL_MAX", REAL32, 1.0, 0.1, 12.0, "horizontal speed limit [m/s]"),
    ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.0, 0.1, 4.0, "descent speed limit [m/s]"),
    ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 1.0, 0.1, 8.0, "climb speed limit [m/s]"),
    ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, 0.1, 5.0, "takeoff climb speed [m/s]"),
    ParamSpec("SLG_CAM_DROP", REAL32, 0.0, 0.0, 0.99, "payload camera frame dropout probability"),
    ParamSpec("SLG_CAM_NOISE", REAL32, 0.0, 0.0, 1.0, "payload camera noise, std of tan(theta)"),
    ParamSpec("SLG_CAM_RATE", REAL32, 50.0, 1.0, 200.0, "payload camera frame rate [Hz]"),
)


def encode_param_value(value: float, param_type: int) -> float:
    """The float carried in PARAM_VALUE / PARAM_SET for ``value`` (bytewise for INT32)."""
    if param_type == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param_value(wire: float, param_type: int) -> float:
    """Inverse of :func:`encode_param_value`."""
    if param_type == INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParamStore:
    """The vehicle's parameter table (index order = sorted names, as PX4 lists them).

    Parameters
    ----------
    overrides : mapping name -> value, optional
        Start values differing from the defaults (validated like PARAM_SET).
    """

    def __init__(self, overrides: Mapping[str, Any] | None = None):
        self.specs = {s.name: s for s in sorted(SPECS, key=lambda s: s.name)}
        self.names = list(self.specs)
        self.values = {s.name: float(s.default) for s in self.specs.values()}
        for k, v in (overrides or {}).items():
            self.set(k, v)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def set(self, name: str, value: Any) -> float:
        """Set a parameter after validation.

        Raises
        ------
        ValueError
            Unknown name, non-finite value, out of range or not an allowed choice.
        """
        if name not in self.specs:
            raise ValueError(f"unknown parameter {name!r}; known: {', '.join(self.names)}")
        spec = self.specs[name]
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"parameter {name}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ValueError(f"parameter {name}: value must be finite")
        if spec.type == INT32:
            if v != int(v):
                raise ValueError(f"parameter {name}: integer expected, got {value!r}")
            if spec.choices and int(v) not in spec.choices:
                raise ValueError(f"parameter {name}: {int(v)} not one of {spec.choices}")
        if not (spec.minimum <= v <= spec.maximum):
            raise ValueError(f"parameter {name}: {v} outside [{spec.minimum}, {spec.maximum}]")
        self.values[name] = v
        return v

    def param_value_fields(self, name: str) -> tuple[bytes, float, int, int, int]:
        """Arguments of ``param_value_encode`` for ``name``."""
        spec = self.specs[name]
        return (name.encode("ascii"), encode_param_value(self.values[name], spec.type), spec.type,
                len(self.names), self.names.index(name))
