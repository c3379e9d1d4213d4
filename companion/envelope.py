"""The flight envelope: limits a schedule is checked against before flight and watched in flight.

One frozen :class:`Envelope` holds every limit, with where its value came from:

| field | default | from |
|---|---|---|
| ``max_horizontal_speed_m_s`` | 12 m/s | PX4 ``MPC_XY_VEL_MAX`` |
| ``max_climb_speed_m_s`` | 3 m/s | PX4 ``MPC_Z_VEL_MAX_UP`` |
| ``max_descent_speed_m_s`` | 1.5 m/s | PX4 ``MPC_Z_VEL_MAX_DN`` |
| ``max_tilt_deg`` | 45 deg | PX4 ``MPC_TILTMAX_AIR`` |
| ``max_body_rate_deg_s`` | 220 deg/s | PX4 ``MC_ROLLRATE_MAX`` / ``MC_PITCHRATE_MAX`` |
| ``thrust_min_m_s2``, ``thrust_max_m_s2`` | ``4 k_t Omega_min/max^2 / (m^q + m^p)`` | vehicle file (eq. (4.21)) |
| ``min_quad_height_m`` | 2 m | slungload |
| ``min_payload_height_m`` | 0.5 m | slungload |
| ``max_distance_from_start_m`` | 200 m | slungload |
| ``max_tracking_error_m`` | 5 m | slungload (in flight only) |
| ``max_swing_deg`` | 80 deg | slungload (in flight only) |
| ``max_telemetry_age_s`` | 0.4 s | slungload (in flight only: older telemetry is a breach) |
| ``on_breach`` | ``"HOLD"`` | slungload (``"LAND"``, or ``"STOP"``: a shaped stop, then HOLD) |

The PX4 defaults are PX4's own (``src/modules/mc_pos_control/multicopter_position_control_limits_params.c``,
``src/modules/mc_rate_control/mc_rate_control_params.c``); ``fly`` and ``hitl`` replace them by the
values read from the vehicle at connect (:meth:`Envelope.from_vehicle` ``px4_params``), with two
ceilings: a value outside PX4's documented range (:data:`PX4_RANGES`, the ``@min``/``@max``
of those files) is not taken (PX4's default is used and the origin says so), and no value is taken
looser than slungload's hard limit for a vehicle carrying a slung payload (:data:`HARD_LIMITS`:
60 deg of tilt, 20 m/s horizontal, 8 m/s climb, 4 m/s descent, 720 deg/s body rate). A vehicle
reporting ``MPC_TILTMAX_AIR = 89`` thus flies with a 60 deg limit, one reporting 1e30 with the default.
The slungload
defaults were chosen with margin over thesis Simulations 1-6 (max swing 65.5 deg, max tilt 25 deg,
max XY error 0.6 m in ``slungload sim``, docs/schedule.md).

The payload hangs ``payload_below_quad_m`` below the quadrotor's centre of mass when at rest:
the quadrotor attachment's z offset, the unstretched cable (the static stretch under the payload's
weight, < 1 mm for Table 3.1, is neglected) and the payload attachment's offset above the payload's
centre (eq. (3.20)'s ``l``, plus ``r_Q^{q1}``). A swinging payload is higher, so this is the
conservative height of the payload when only the quadrotor's is known.

A schedule's ``[limits]`` table may only tighten: a looser value (a larger maximum, a smaller
minimum) is an error naming the file and the key (:meth:`Envelope.tightened`).

Heights are above the ground at ``z = 0`` of the local NED frame (PX4's local position origin is
where the EKF started, normally the take-off point on the ground).

Pure: no I/O.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

#: PX4's defaults (v1.14, see the module docstring) for the parameters the envelope reads.
PX4_DEFAULTS: dict[str, float] = {
    "MPC_XY_VEL_MAX": 12.0,
    "MPC_Z_VEL_MAX_UP": 3.0,
    "MPC_Z_VEL_MAX_DN": 1.5,
    "MPC_TILTMAX_AIR": 45.0,
    "MC_ROLLRATE_MAX": 220.0,
    "MC_PITCHRATE_MAX": 220.0,
}
#: PX4 parameter names the companion reads at connect.
PX4_PARAMS = tuple(PX4_DEFAULTS)
#: PX4's documented range (``@min``, ``@max``) of each parameter the envelope reads
PX4_RANGES: dict[str, tuple[float, float]] = {
    "MPC_XY_VEL_MAX": (0.0, 20.0),
    "MPC_Z_VEL_MAX_UP": (0.5, 8.0),
    "MPC_Z_VEL_MAX_DN": (0.5, 4.0),
    "MPC_TILTMAX_AIR": (20.0, 89.0),
    "MC_ROLLRATE_MAX": (0.0, 1800.0),
    "MC_PITCHRATE_MAX": (0.0, 1800.0),
}
#: slungload's hard limits: no value read from a vehicle is taken looser than these
HARD_LIMITS: dict[str, float] = {
    "max_horizontal_speed_m_s": 20.0,
    "max_climb_speed_m_s": 8.0,
    "max_descent_speed_m_s": 4.0,
    "max_tilt_deg": 60.0,
    "max_body_rate_deg_s": 720.0,
}

#: Envelope field -> PX4 parameter it defaults to.
_PX4_FIELD = {
    "max_horizontal_speed_m_s": "MPC_XY_VEL_MAX",
    "max_climb_speed_m_s": "MPC_Z_VEL_MAX_UP",
    "max_descent_speed_m_s": "MPC_Z_VEL_MAX_DN",
    "max_tilt_deg": "MPC_TILTMAX_AIR",
}

BREACH_ACTIONS = ("HOLD", "LAND", "STOP")     # STOP: a shaped stop (companion.shaped_stop), then HOLD

#: slungload's own defaults (module docstring).
DEFAULT_MIN_QUAD_HEIGHT_M = 2.0
DEFAULT_MIN_PAYLOAD_HEIGHT_M = 0.5
DEFAULT_MAX_DISTANCE_FROM_START_M = 200.0
DEFAULT_MAX_TRACKING_ERROR_M = 5.0
DEFAULT_MAX_SWING_DEG = 80.0
DEFAULT_MAX_TELEMETRY_AGE_S = 0.4


@dataclass(frozen=True)
class Envelope:
    """Limits of a flight (module docstring for the defaults and their sources)."""

    max_horizontal_speed_m_s: float
    max_climb_speed_m_s: float
    max_descent_speed_m_s: float
    max_tilt_deg: float
    max_body_rate_deg_s: float
    thrust_min_m_s2: float
    thrust_max_m_s2: float
    min_quad_height_m: float = DEFAULT_MIN_QUAD_HEIGHT_M
    min_payload_height_m: float = DEFAULT_MIN_PAYLOAD_HEIGHT_M
    max_distance_from_start_m: float = DEFAULT_MAX_DISTANCE_FROM_START_M
    max_tracking_error_m: float = DEFAULT_MAX_TRACKING_ERROR_M
    max_swing_deg: float = DEFAULT_MAX_SWING_DEG
    max_telemetry_age_s: float = DEFAULT_MAX_TELEMETRY_AGE_S
    #: not a limit: how far the hanging payload's centre is below the quadrotor's [m]
    payload_below_quad_m: float = 0.0
    on_breach: str = "HOLD"
    #: (field, where its value came from) pairs, for messages
    origins: tuple[tuple[str, str], ...] = ()

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name in ("on_breach", "origins"):
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"envelope {f.name}: expected a finite number >= 0, got {v!r}")
        if not self.thrust_max_m_s2 > self.thrust_min_m_s2:
            raise ValueError(f"envelope thrust_max_m_s2 = {self.thrust_max_m_s2!r} must exceed "
                             f"thrust_min_m_s2 = {self.thrust_min_m_s2!r}")
        if self.on_breach not in BREACH_ACTIONS:
            raise ValueError(f"envelope on_breach: expected one of {', '.join(BREACH_ACTIONS)}, got "
                             f"{self.on_breach!r}")

    # ---------------------------------------------------------------- building
    @classmethod
    def from_vehicle(cls, vehicle, px4_params: Mapping[str, float] | None = None) -> "Envelope":
        """Defaults from a ``VehicleParams`` and PX4 parameters (missing ones: :data:`PX4_DEFAULTS`).

        Parameters
        ----------
        vehicle : companion.params.VehicleParams
            Thrust bounds ``4 k_t Omega^2 / (m^q + m^p)`` (eq. (4.21), mass-normalised over the
            whole system: the payload is carried) and the payload's hanging depth.
        px4_params : mapping name -> value read from the vehicle at connect, or None.
        """
        given = dict(px4_params or {})
        origins = []
        vals: dict[str, float] = {}

        def read(name: str) -> tuple[float, str]:
            v = given.get(name)
            lo, hi = PX4_RANGES[name]
            if v is None:
                return PX4_DEFAULTS[name], f"{name}, PX4 default"
            ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and v > 0 \
                and lo <= v <= hi
            if not ok:
                return PX4_DEFAULTS[name], (f"{name}, PX4 default (the vehicle's {v!r} is outside PX4's "
                                            f"range [{lo:g}, {hi:g}])")
            return float(v), f"{name} from the vehicle"

        def ceiling(fld: str, v: float, origin: str) -> None:
            hard = HARD_LIMITS[fld]
            if v > hard:
                v, origin = hard, f"slungload hard limit (below {origin}: {v:g})"
            vals[fld] = v
            origins.append((fld, origin))

        for fld, name in _PX4_FIELD.items():
            ceiling(fld, *read(name))
        (roll, o_roll), (pitch, o_pitch) = read("MC_ROLLRATE_MAX"), read("MC_PITCHRATE_MAX")
        ceiling("max_body_rate_deg_s", *((roll, o_roll) if roll <= pitch else (pitch, o_pitch)))
        m = vehicle.total_mass_kg
        vals["thrust_min_m_s2"] = 4.0 * vehicle.thrust_min_N / m
        vals["thrust_max_m_s2"] = 4.0 * vehicle.thrust_max_N / m
        origins += [("thrust_min_m_s2", "vehicle file: 4 k_t rpm_min^2 / total mass"),
                    ("thrust_max_m_s2", "vehicle file: 4 k_t rpm_max^2 / total mass")]
        c = vehicle.cables[0]
        below = c.quad_attachment_m[2] + c.unstretched_length_m - c.payload_attachment_m[2]
        for fld in ("min_quad_height_m", "min_payload_height_m", "max_distance_from_start_m",
                    "max_tracking_error_m", "max_swing_deg", "max_telemetry_age_s"):
            origins.append((fld, "slungload default"))
        return cls(**vals, payload_below_quad_m=max(0.0, float(below)), origins=tuple(origins))

    def origin(self, field_name: str) -> str:
        """Where a limit's value came from (``"[limits]"`` once tightened by a schedule)."""
        return dict(self.origins).get(field_name, "")

    def tightened(self, limits: Mapping[str, Any] | None, source: str = "<schedule>") -> "Envelope":
        """A copy with a schedule's ``[limits]`` applied; a looser value is a ``ValueError``.

        Raises
        ------
        ValueError
            ``"FILE: [limits] KEY: VALUE is looser than ORIGIN's DEFAULT; [limits] may only tighten"``.
        """
        if not limits:
            return self
        changes: dict[str, Any] = {}
        origins = dict(self.origins)
        for key, value in limits.items():
            if key == "on_breach":
                changes["on_breach"] = str(value).upper()
                continue
            if key not in LIMIT_KEYS:
                raise ValueError(f"{source}: [limits] unknown key {key!r}; expected "
                                 f"{', '.join(sorted(LIMIT_KEYS + ('on_breach',)))}")
            current = getattr(self, key)
            v = float(value)
            looser = v < current if key in MIN_KEYS else v > current
            if looser:
                raise ValueError(f"{source}: [limits] {key}: {v:g} is looser than {current:g} "
                                 f"({self.origin(key) or 'default'}); [limits] may only tighten")
            changes[key] = v
            origins[key] = f"[limits] of {source}"
        return dataclasses.replace(self, **changes, origins=tuple(origins.items()))


#: limits whose value is a lower bound (tightening raises them)
MIN_KEYS = ("thrust_min_m_s2", "min_quad_height_m", "min_payload_height_m")
#: every key a schedule's ``[limits]`` table may set (besides ``on_breach``)
LIMIT_KEYS = tuple(f.name for f in dataclasses.fields(Envelope)
                   if f.name not in ("payload_below_quad_m", "on_breach", "origins"))
#: units of each limit, for messages
UNITS = {k: ("deg" if k.endswith("_deg") else "deg/s" if k.endswith("_deg_s") else "m/s^2"
             if k.endswith("_m_s2") else "m/s" if k.endswith("_m_s") else "s" if k.endswith("_s")
             else "m") for k in LIMIT_KEYS}


def tilt_deg(acceleration, g: float) -> np.ndarray:
    """Tilt of the thrust direction from the vertical for a reference acceleration [deg].

    The specific thrust is ``a - g e_z`` (NED, Newton's law for the carried system, as in
    ``companion.feasibility``); its angle from straight up is ``acos((g - a_z) / ||a - g e_z||)``.
    """
    a = np.asarray(acceleration, dtype=float)
    spec = a - np.array([0.0, 0.0, g])
    n = np.linalg.norm(spec, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(n > 0, -spec[..., 2] / n, -1.0)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def quad_tilt_deg(quaternion) -> float:
    """Tilt of the body z axis from the vertical for a body-to-NED quaternion (w, x, y, z) [deg].

    ``R_33 = 1 - 2 (q_x^2 + q_y^2)`` (eq. (3.2)) is the cosine of the tilt.
    """
    q = np.asarray(quaternion, dtype=float)
    r33 = 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)
    return float(np.degrees(np.arccos(np.clip(r33, -1.0, 1.0))))


@dataclass(frozen=True)
class Breach:
    """One envelope breach found by :class:`EnvelopeMonitor`."""

    what: str          # e.g. "swing_deg"
    value: float
    limit: float
    t_s: float
    unit: str

    @property
    def message(self) -> str:
        """``envelope: WHAT VALUE > LIMIT at t = ... s`` (``<`` for floors)."""
        op = "<" if self.what.endswith("height_m") else ">"
        return (f"envelope: {self.what} {self.value:.3g} {self.unit} {op} {self.limit:.3g} {self.unit} "
                f"at t = {self.t_s:.2f} s")


class EnvelopeMonitor:
    """In-flight envelope watch: tracking error, swing, tilt, quadrotor and payload floors.

    :meth:`update` is called on every control tick with the measured state and the reference;
    it returns the first :class:`Breach`, or None. Margins (the smallest distance to each
    limit seen so far, as a fraction of the limit) are kept for the flight summary.
    """

    def __init__(self, envelope: Envelope):
        self.envelope = envelope
        self.worst: dict[str, float] = {}

    def update(self, t_s: float, quad_position, quad_quaternion, reference_position,
               swing_deg: float | None = None, payload_position=None,
               telemetry_age_s: float | None = None) -> Breach | None:
        """``telemetry_age_s``: how old the state telemetry is (the limit ``max_telemetry_age_s``):
        a state that old cannot show a vehicle out of control, so it is a breach in itself."""
        e = self.envelope
        p = np.asarray(quad_position, dtype=float)
        r = np.asarray(reference_position, dtype=float)
        checks = [("tracking_error_m", float(np.hypot(*(p[:2] - r[:2]))), e.max_tracking_error_m, "m", False),
                  ("tilt_deg", quad_tilt_deg(quad_quaternion), e.max_tilt_deg, "deg", False),
                  ("quad_height_m", float(-p[2]), e.min_quad_height_m, "m", True)]
        if swing_deg is not None and math.isfinite(swing_deg):
            checks.append(("swing_deg", float(swing_deg), e.max_swing_deg, "deg", False))
        if payload_position is not None and np.all(np.isfinite(payload_position)):
            h_pay = float(-np.asarray(payload_position, dtype=float)[2])
        else:
            h_pay = float(-p[2]) - e.payload_below_quad_m
        checks.append(("payload_height_m", h_pay, e.min_payload_height_m, "m", True))
        if telemetry_age_s is not None and not math.isnan(telemetry_age_s):
            checks.insert(0, ("telemetry_age_s", float(telemetry_age_s), e.max_telemetry_age_s, "s", False))
        breach = None
        for what, value, limit, unit, floor in checks:
            if not math.isfinite(value):
                value = math.inf if not floor else -math.inf
            w = self.worst.get(what)
            self.worst[what] = value if w is None else (min(w, value) if floor else max(w, value))
            bad = value < limit if floor else value > limit
            if bad and breach is None:
                breach = Breach(what, value, limit, float(t_s), unit)
        return breach

    def margins(self) -> dict[str, float]:
        """``{envelope_margin_WHAT: limit - worst (or worst - limit for floors)}`` in the limit's unit."""
        e = self.envelope
        limits = {"tracking_error_m": (e.max_tracking_error_m, False), "tilt_deg": (e.max_tilt_deg, False),
                  "swing_deg": (e.max_swing_deg, False), "quad_height_m": (e.min_quad_height_m, True),
                  "telemetry_age_s": (e.max_telemetry_age_s, False),
                  "payload_height_m": (e.min_payload_height_m, True)}
        out = {}
        for what, (limit, floor) in limits.items():
            if what in self.worst:
                w = self.worst[what]
                out[f"envelope_margin_{what}"] = float(w - limit) if floor else float(limit - w)
        return out
