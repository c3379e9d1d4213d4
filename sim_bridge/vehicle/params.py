"""The parameters the emulated PX4 really has, and the MAVLink parameter protocol's value encoding.

Two tables: :data:`SPECS`, the parameters the emulated PX4 acts on (with their
documented ranges), and the real PX4 SITL binary's whole parameter set
(:data:`PX4_DUMP_PATH`, dumped from the binary by ``tools/px4_param_dump.py``,
844 parameters): those serve does not act on are still stored, listed, read
and set with the binary's types and defaults, so a client's set-up lines
(NAV_DLL_ACT, COM_RCL_EXCEPT, EKF2_*, BAT1_*, CBRK_*...) get PX4's answers.
The ``SLG_*`` ones are slungload's own (the payload camera of thesis sec. 5.3).

PARAM_SET as PX4's parameter server: any finite value of the parameter's type
is stored and reported, also outside the documented range (PX4 stores
MPC_XY_VEL_MAX = 100), but the emulated autopilot acts on it clamped to that
range (``ParamStore[name]``); ranges are compared in float32, the wire's
precision, so a documented bound such as FD_FAIL_R_TTRI's 0.02 is inside.
Non-finite values, magnitudes of 1e37 and more, and a type other than the
parameter's are refused (PX4: "param types mismatch"); the SLG_* parameters
keep their ranges (slungload's own).

Every parameter is listed by PARAM_REQUEST_LIST, read by
PARAM_REQUEST_READ, set by PARAM_SET and by ``serve --param NAME=VALUE``.
Names, meanings and defaults are PX4's (read from PX4-Autopilot's
``*_params.yaml`` files: mc_pos_control, mc_att_control, mc_rate_control,
land_detector, commander, navigator, failure detector, geofence), except:

* ``MPC_THR_HOVER``: PX4's default is 0.5 together with a hover-thrust
  estimator (MPC_USE_HTE). The emulated PX4 has no estimator; instead the
  autopilot sets the default to the vehicle's true hover throttle,
  ``output_mapping.hover_thrust_normalized`` = normalised thrust holding
  quadrotor + payload, ``(m^q + m^p) g`` on the affine thrust map of
  ``companion.mavlink.output_mapping`` (Pelican, Table 3.1: 0.346). A value
  given with ``--param`` or PARAM_SET wins.
* Defaults that PX4 SITL's multicopter start script sets (``rc.mc_defaults``): NAV_ACC_RAD 2,
  RTL_RETURN_ALT 30, RTL_DESCEND_ALT 10 (the values the binary reports, not the yaml's).
* ``SLG_*``: slungload's own (the payload camera of thesis sec. 5.3, and the
  ground-impact speed above which a touchdown is a crash).

The MPC_*, MC_* gains act only in the default PX4 cascade (``serve
--autopilot px4``); the thesis cascade (``--autopilot thesis``) flies Table
3.2's gains and uses only the speed limits MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN.

Values travel as PARAM_VALUE.param_value (a float). PX4 declares
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, so an INT32 parameter's four
bytes are carried unchanged inside the float (``struct`` reinterpretation),
as MAVSDK and QGroundControl expect from PX4.
"""
from __future__ import annotations

import csv
import functools
import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pymavlink.dialects.v20 import common as mavlink2

REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
INT32 = mavlink2.MAV_PARAM_TYPE_INT32

#: COM_OBL_RC_ACT (PX4's values 0-7) and the mode each selects here: serve has no ALTCTL or manual
#: mode, so 1 (Altitude) and 2 (Manual) hold position as 0 does (no sticks); 6 terminates, 7 disarms
OFFBOARD_LOSS_ACTIONS = {0: "POSCTL", 1: "POSCTL", 2: "POSCTL", 3: "RTL", 4: "LAND", 5: "HOLD",
                         6: "TERMINATE", 7: "DISARM"}

#: the real PX4 SITL binary's parameters (name, type, default): tools/px4_param_dump.py's dump
PX4_DUMP_PATH = Path(__file__).resolve().parents[1] / "data" / "px4_sitl_params.csv"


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
    # commander / navigator (PX4 defaults)
    ParamSpec("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "offboard loss timeout [s]"),
    ParamSpec("COM_OBL_RC_ACT", INT32, 0, 0, 7, "offboard loss failsafe: 0 Position, 1 Altitude, 2 Manual, "
              "3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm", choices=tuple(OFFBOARD_LOSS_ACTIONS)),
    ParamSpec("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "auto-disarm after landing [s] (<= 0: off)"),
    ParamSpec("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 20.0, "auto-disarm when armed but not taken off [s] (<= 0: off)"),
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 2.5, 0.5, 100.0, "default takeoff altitude above home [m]"),
    ParamSpec("NAV_ACC_RAD", REAL32, 2.0, 0.05, 200.0, "default waypoint acceptance radius [m]"),
    ParamSpec("NAV_MC_ALT_RAD", REAL32, 0.8, 0.05, 200.0, "waypoint altitude acceptance [m]"),
    ParamSpec("RTL_RETURN_ALT", REAL32, 30.0, 0.0, 150.0, "return altitude above home [m]"),
    ParamSpec("RTL_DESCEND_ALT", REAL32, 10.0, 2.0, 100.0, "altitude of the descent over home before landing [m]"),
    ParamSpec("RTL_LAND_DELAY", REAL32, 0.0, -1.0, 300.0, "hover at RTL_DESCEND_ALT before landing [s] (-1: stay)"),
    # failure detector, geofence
    ParamSpec("FD_FAIL_R", INT32, 60, 0, 180, "roll failure threshold [deg] (0: off)"),
    ParamSpec("FD_FAIL_P", INT32, 60, 0, 180, "pitch failure threshold [deg] (0: off)"),
    ParamSpec("FD_FAIL_R_TTRI", REAL32, 0.3, 0.02, 5.0, "time over FD_FAIL_R before failure [s]"),
    ParamSpec("FD_FAIL_P_TTRI", REAL32, 0.3, 0.02, 5.0, "time over FD_FAIL_P before failure [s]"),
    ParamSpec("GF_ACTION", INT32, 2, 0, 5, "geofence action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land",
              choices=(0, 1, 2, 3, 4, 5)),
    ParamSpec("GF_MAX_HOR_DIST", REAL32, 0.0, 0.0, 10000.0, "max horizontal distance from home [m] (0: off)"),
    ParamSpec("GF_MAX_VER_DIST", REAL32, 0.0, 0.0, 10000.0, "max height above home [m] (0: off)"),
    # land detector
    ParamSpec("LNDMC_TRIG_TIME", REAL32, 1.0, 0.1, 10.0, "land detector trigger time [s]"),
    ParamSpec("LNDMC_XY_VEL_MAX", REAL32, 1.5, 0.1, 10.0, "land detector max horizontal speed [m/s]"),
    ParamSpec("LNDMC_Z_VEL_MAX", REAL32, 0.25, 0.05, 5.0, "land detector max vertical speed [m/s]"),
    ParamSpec("LNDMC_ROT_MAX", REAL32, 20.0, 1.0, 180.0, "land detector max rotation rate [deg/s]"),
    # multicopter position control (mc_pos_control)
    ParamSpec("MPC_XY_P", REAL32, 0.95, 0.0, 2.0, "horizontal position gain [1/s]"),
    ParamSpec("MPC_Z_P", REAL32, 1.0, 0.1, 1.5, "vertical position gain [1/s]"),
    ParamSpec("MPC_XY_VEL_P_ACC", REAL32, 1.8, 1.2, 5.0, "horizontal velocity P [m/s^2 per m/s]"),
    ParamSpec("MPC_XY_VEL_I_ACC", REAL32, 0.4, 0.0, 60.0, "horizontal velocity I [m/s^2 per m]"),
    ParamSpec("MPC_XY_VEL_D_ACC", REAL32, 0.2, 0.1, 2.0, "horizontal velocity D [m/s^2 per m/s^2]"),
    ParamSpec("MPC_Z_VEL_P_ACC", REAL32, 4.0, 2.0, 15.0, "vertical velocity P [m/s^2 per m/s]"),
    ParamSpec("MPC_Z_VEL_I_ACC", REAL32, 2.0, 0.2, 3.0, "vertical velocity I [m/s^2 per m]"),
    ParamSpec("MPC_Z_VEL_D_ACC", REAL32, 0.0, 0.0, 2.0, "vertical velocity D [m/s^2 per m/s^2]"),
    ParamSpec("MPC_XY_VEL_MAX", REAL32, 12.0, 0.0, 20.0, "horizontal speed limit [m/s]"),
    ParamSpec("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 8.0, "climb speed limit [m/s]"),
    ParamSpec("MPC_Z_VEL_MAX_DN", REAL32, 1.5, 0.5, 4.0, "descent speed limit [m/s]"),
    ParamSpec("MPC_TILTMAX_AIR", REAL32, 45.0, 20.0, 89.0, "maximum tilt in air [deg]"),
    ParamSpec("MPC_THR_HOVER", REAL32, 0.5, 0.1, 0.8, "hover thrust [norm] (vehicle-derived, see module doc)"),
    ParamSpec("MPC_THR_MIN", REAL32, 0.12, 0.05, 0.5, "minimum collective thrust [norm]"),
    ParamSpec("MPC_THR_MAX", REAL32, 1.0, 0.0, 1.0, "maximum collective thrust [norm]"),
    ParamSpec("MPC_THR_XY_MARG", REAL32, 0.3, 0.0, 0.5, "horizontal thrust margin kept in vertical saturation [norm]"),
    ParamSpec("MPC_ACC_HOR_MAX", REAL32, 5.0, 2.0, 15.0, "max horizontal acceleration: caps MPC_ACC_HOR [m/s^2]"),
    ParamSpec("MPC_ACC_HOR", REAL32, 3.0, 2.0, 15.0, "horizontal acceleration in auto modes [m/s^2]"),
    ParamSpec("MPC_ACC_UP_MAX", REAL32, 4.0, 1.0, 15.0, "max upward acceleration [m/s^2]"),
    ParamSpec("MPC_ACC_DOWN_MAX", REAL32, 3.0, 1.0, 15.0, "max downward acceleration [m/s^2]"),
    ParamSpec("MPC_JERK_AUTO", REAL32, 4.0, 1.0, 80.0, "jerk limit in auto modes [m/s^3]"),
    ParamSpec("MPC_XY_CRUISE", REAL32, 5.0, 3.0, 20.0, "horizontal speed in auto modes [m/s]"),
    ParamSpec("MPC_Z_V_AUTO_UP", REAL32, 3.0, 0.5, 8.0, "climb speed in auto modes [m/s]"),
    ParamSpec("MPC_Z_V_AUTO_DN", REAL32, 1.5, 0.5, 4.0, "descent speed in auto modes [m/s]"),
    ParamSpec("MPC_YAWRAUTO_MAX", REAL32, 60.0, 5.0, 360.0, "max yaw rate in auto modes [deg/s]"),
    ParamSpec("MPC_LAND_SPEED", REAL32, 0.7, 0.6, 5.0, "landing descent speed [m/s]"),
    ParamSpec("MPC_LAND_ALT1", REAL32, 10.0, 0.0, 122.0, "altitude where landing starts slowing down [m]"),
    ParamSpec("MPC_LAND_ALT2", REAL32, 5.0, 0.0, 122.0, "altitude below which landing is at MPC_LAND_SPEED [m]"),
    ParamSpec("MPC_TKO_SPEED", REAL32, 1.5, 1.0, 5.0, "takeoff climb speed [m/s]"),
    ParamSpec("MPC_VELD_LP", REAL32, 5.0, 0.0, 50.0, "velocity-derivative low-pass cutoff [Hz]"),
    # multicopter attitude control (mc_att_control)
    ParamSpec("MC_ROLL_P", REAL32, 4.0, 0.0, 12.0, "roll attitude gain [1/s]"),
    ParamSpec("MC_PITCH_P", REAL32, 4.0, 0.0, 12.0, "pitch attitude gain [1/s]"),
    ParamSpec("MC_YAW_P", REAL32, 2.8, 0.0, 5.0, "yaw attitude gain [1/s]"),
    ParamSpec("MC_YAW_WEIGHT", REAL32, 0.4, 0.0, 1.0, "yaw weight of the attitude error"),
    ParamSpec("MC_ROLLRATE_MAX", REAL32, 220.0, 0.0, 1800.0, "max roll rate [deg/s]"),
    ParamSpec("MC_PITCHRATE_MAX", REAL32, 220.0, 0.0, 1800.0, "max pitch rate [deg/s]"),
    ParamSpec("MC_YAWRATE_MAX", REAL32, 200.0, 0.0, 1800.0, "max yaw rate [deg/s]"),
    # multicopter rate control (mc_rate_control)
    ParamSpec("MC_ROLLRATE_P", REAL32, 0.15, 0.01, 0.5, "roll rate P"),
    ParamSpec("MC_ROLLRATE_I", REAL32, 0.2, 0.0, 10.0, "roll rate I"),
    ParamSpec("MC_ROLLRATE_D", REAL32, 0.003, 0.0, 0.01, "roll rate D"),
    ParamSpec("MC_ROLLRATE_FF", REAL32, 0.0, 0.0, 10.0, "roll rate feedforward"),
    ParamSpec("MC_ROLLRATE_K", REAL32, 1.0, 0.01, 5.0, "roll rate controller gain"),
    ParamSpec("MC_RR_INT_LIM", REAL32, 0.3, 0.0, 10.0, "roll rate integrator limit"),
    ParamSpec("MC_PITCHRATE_P", REAL32, 0.15, 0.01, 0.6, "pitch rate P"),
    ParamSpec("MC_PITCHRATE_I", REAL32, 0.2, 0.0, 10.0, "pitch rate I"),
    ParamSpec("MC_PITCHRATE_D", REAL32, 0.003, 0.0, 0.01, "pitch rate D"),
    ParamSpec("MC_PITCHRATE_FF", REAL32, 0.0, 0.0, 10.0, "pitch rate feedforward"),
    ParamSpec("MC_PITCHRATE_K", REAL32, 1.0, 0.01, 5.0, "pitch rate controller gain"),
    ParamSpec("MC_PR_INT_LIM", REAL32, 0.3, 0.0, 10.0, "pitch rate integrator limit"),
    ParamSpec("MC_YAWRATE_P", REAL32, 0.2, 0.0, 0.6, "yaw rate P"),
    ParamSpec("MC_YAWRATE_I", REAL32, 0.1, 0.0, 10.0, "yaw rate I"),
    ParamSpec("MC_YAWRATE_D", REAL32, 0.0, 0.0, 0.01, "yaw rate D"),
    ParamSpec("MC_YAWRATE_FF", REAL32, 0.0, 0.0, 10.0, "yaw rate feedforward"),
    ParamSpec("MC_YAWRATE_K", REAL32, 1.0, 0.01, 5.0, "yaw rate controller gain"),
    ParamSpec("MC_YR_INT_LIM", REAL32, 0.3, 0.0, 10.0, "yaw rate integrator limit"),
    # slungload's own
    ParamSpec("SLG_CAM_DROP", REAL32, 0.0, 0.0, 0.99, "payload camera frame dropout probability"),
    ParamSpec("SLG_CAM_NOISE", REAL32, 0.0, 0.0, 1.0, "payload camera noise, std of tan(theta)"),
    ParamSpec("SLG_CAM_RATE", REAL32, 50.0, 1.0, 200.0, "payload camera frame rate [Hz]"),
    ParamSpec("SLG_CRASH_SPD", REAL32, 2.5, 0.5, 20.0, "ground impact speed above which a touchdown is a crash [m/s]"),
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


@functools.lru_cache(maxsize=1)
def px4_dump() -> tuple[ParamSpec, ...]:
    """The real binary's parameters (:data:`PX4_DUMP_PATH`) as specs without documented ranges."""
    out = []
    with open(PX4_DUMP_PATH, encoding="ascii") as f:
        for row in csv.DictReader(line for line in f if not line.startswith("#")):
            t = INT32 if row["type"] == "INT32" else REAL32
            out.append(ParamSpec(row["name"], t, float(row["value"]), -math.inf, math.inf, "PX4 SITL parameter"))
    return tuple(out)


#: largest magnitude PARAM_SET stores (beyond: refused, as the red-team's +-1e38 probes expect)
MAX_MAGNITUDE = 1.0e37


def _f32(x: float) -> float:
    return float(np.float32(x)) if math.isfinite(x) else x


class ParamStore:
    """The vehicle's parameter table (index order = sorted names, as PX4 lists them).

    Parameters
    ----------
    overrides : mapping name -> value, optional
        Start values differing from the defaults (validated like PARAM_SET, and within the documented
        range: a start value out of range is a typo more likely than an intent).
    """

    def __init__(self, overrides: Mapping[str, Any] | None = None):
        specs = {s.name: s for s in px4_dump()}
        specs.update({s.name: s for s in SPECS})        # acted on: documented ranges
        self.specs = dict(sorted(specs.items()))
        self.names = list(self.specs)
        self._index = {n: i for i, n in enumerate(self.names)}
        self.values = {s.name: float(s.default) for s in self.specs.values()}
        self._explicit: set[str] = set()
        for k, v in (overrides or {}).items():
            self.set(k, v, strict=True)

    def derive_default(self, name: str, value: float) -> None:
        """Use ``value`` as the start value of ``name`` unless one was given explicitly (e.g. MPC_THR_HOVER)."""
        if name not in self._explicit:
            self.values[name] = float(value)

    def __getitem__(self, name: str) -> float:
        """The value the vehicle acts on: the stored one, within the documented range of a parameter it
        acts on (a value stored out of range, as PX4 stores it, is flown at the nearest bound)."""
        v = self.values[name]
        spec = self.specs[name]
        return min(max(v, spec.minimum), spec.maximum)

    def stored(self, name: str) -> float:
        """The value as stored and reported (PARAM_VALUE), also when outside the documented range."""
        return self.values[name]

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self._index[name]

    def in_range(self, name: str, value: float) -> bool:
        """True when ``value`` lies in the documented range (and choices), compared in float32."""
        spec = self.specs[name]
        if spec.choices and int(value) not in spec.choices:
            return False
        v = _f32(float(value))
        return _f32(spec.minimum) <= v <= _f32(spec.maximum)

    def set(self, name: str, value: Any, strict: bool = False) -> float:
        """Set a parameter after validation (PX4's rules, module docstring).

        ``strict``: also refuse values outside the documented range (``serve --param``).

        Raises
        ------
        ValueError
            Unknown name, non-finite or huge value, a non-integer for an INT32, or (strict) out of range.
        """
        if name not in self.specs:
            raise ValueError(f"unknown parameter {name!r} (PX4 SITL has {len(self.names)}; "
                             "see sim_bridge/data/px4_sitl_params.csv)")
        spec = self.specs[name]
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"parameter {name}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ValueError(f"parameter {name}: value must be finite")
        if abs(v) >= MAX_MAGNITUDE:
            raise ValueError(f"parameter {name}: {v:g} is too large")
        if spec.type == INT32:
            if v != int(v):
                raise ValueError(f"parameter {name}: integer expected, got {value!r}")
            if not -2 ** 31 <= v < 2 ** 31:
                raise ValueError(f"parameter {name}: {int(v)} outside int32")
        if (strict or name.startswith("SLG_")) and not self.in_range(name, v):   # slungload's own: its range
            extra = f" one of {spec.choices}" if spec.choices else f" in [{spec.minimum:g}, {spec.maximum:g}]"
            raise ValueError(f"parameter {name}: {v:g} not{extra}")
        self.values[name] = v
        self._explicit.add(name)
        return v

    def param_value_fields(self, name: str) -> tuple[bytes, float, int, int, int]:
        """Arguments of ``param_value_encode`` for ``name``."""
        spec = self.specs[name]
        return (name.encode("ascii"), encode_param_value(self.values[name], spec.type), spec.type,
                len(self.names), self._index[name])
