"""The controller contract: one reference type in, one output type out, for Controllers A-E.

Every controller (``geometric.GeometricController`` A/B/C of ch. 3,
``mpc.MPCController`` D/E of ch. 4) satisfies :class:`Controller`::

    controller.reset(t_s, measurement=None, reference=None)
    controller.update(t_s, measurement, reference: Reference) -> ControlOutput

and every caller (the ``slungload sim`` loop, the offboard flight, the
emulated autopilot, the tools) builds a :class:`Reference` and reads the
named fields of :class:`ControlOutput`. NED, FRD, SI (``companion.frames``).

The measurement is a :class:`Measurement` (frozen) with ``quad_position``, ``quad_velocity``,
``quad_quaternion`` (w, x, y, z body-to-NED), ``quad_body_rate``,
``payload_position``, ``payload_velocity``; a missing or non-finite entry (sensor
dropout) makes the controller hold its last safe command (``held``). The companion builds
it with ``Telemetry.measurement`` (``companion.mavlink.link``), the simulator with
``PlantState.measurement``; controllers also take a mapping with those keys
(:meth:`Measurement.of`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar, Mapping, Protocol, runtime_checkable

import numpy as np

__all__ = ["Measurement", "Reference", "ControlOutput", "Controller", "finite_vector"]

_ZERO3 = (0.0, 0.0, 0.0)


def finite_vector(v: Any, n: int) -> list[float] | None:
    """``v`` as a list of ``n`` finite floats, or None if missing, mis-shaped or non-finite."""
    if v is None:
        return None
    try:
        lst = v.tolist() if hasattr(v, "tolist") else list(v)
    except TypeError:
        return None
    if len(lst) != n:
        return None
    try:
        for x in lst:
            if not math.isfinite(x):
                return None
    except TypeError:
        return None
    return lst


@dataclass(frozen=True, slots=True, eq=False)
class Measurement:
    """What a controller measures at one tick (NED, SI; ``companion.frames``).

    Attributes
    ----------
    quad_position, quad_velocity : (3,) array-like or None
        ``r^q`` [m], ``v^q`` [m/s] (eqs. (3.5), (3.6)).
    quad_quaternion : (4,) array-like or None
        ``q^Q`` (w, x, y, z), body (FRD) to NED (eqs. (3.1)-(3.3)).
    quad_body_rate : (3,) array-like or None
        ``omega^Q`` [rad/s], FRD.
    payload_position, payload_velocity : (3,) array-like or None
        ``r^p`` [m], ``v^p`` [m/s] (measured, estimated from the camera (eqs. (5.1)-(5.10)) or the
        swing-free fallback).

    A value may be None (not measured) or non-finite (sensor dropout): the controller then holds its
    last safe command and says so (``ControlOutput.held``). Values are kept as given (no copy).
    """

    quad_position: Any = None
    quad_velocity: Any = None
    quad_quaternion: Any = None
    quad_body_rate: Any = None
    payload_position: Any = None
    payload_velocity: Any = None

    #: The field names, in order (also the keys of the mapping form a controller takes).
    FIELDS: ClassVar[tuple[str, ...]] = ("quad_position", "quad_velocity", "quad_quaternion", "quad_body_rate",
                                         "payload_position", "payload_velocity")

    @classmethod
    def of(cls, source: Any) -> "Measurement":
        """``source`` as a Measurement: itself, or the fields of a mapping with the :attr:`FIELDS` keys
        (a missing key is None), or of an object with those attributes (a plant state); None: all missing."""
        if isinstance(source, Measurement):
            return source
        if source is None:
            return cls()
        if isinstance(source, Mapping):
            return cls(*(source.get(k) for k in cls.FIELDS))
        return cls(*(getattr(source, k, None) for k in cls.FIELDS))

    def with_payload(self, position: Any, velocity: Any) -> "Measurement":
        """The same quadrotor state with this payload position [m] and velocity [m/s]."""
        return replace(self, payload_position=position, payload_velocity=velocity)


@dataclass(frozen=True, slots=True)
class Reference:
    """What the controller should fly at one tick (NED, SI).

    Attributes
    ----------
    position, velocity, acceleration, jerk, snap : (3,) array-like
        Shaped trajectory sample [m, m/s, m/s^2, m/s^3, m/s^4] (Algs. 1, 2).
    yaw_rad, yaw_rate_rad_s, yaw_acc_rad_s2 : float
        Heading reference and its derivatives (flatness feed-forward, Appendix A).
    maneuvering : bool
        An accelerating maneuver is being flown (drives the swing prediction,
        eqs. (3.28)-(3.33); False: the at-rest reference (3.33)).
    trajectory : object with ``sample(t)``, or None
        The active trajectory, for controllers that look ahead (the MPC samples it
        over its horizon, sec. 4.2.3); None: extrapolate this sample.
    t_maneuver_s : float or None
        Time within ``trajectory`` of this tick [s].
    """

    position: Any
    velocity: Any
    acceleration: Any = _ZERO3
    jerk: Any = _ZERO3
    snap: Any = _ZERO3
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    yaw_acc_rad_s2: float = 0.0
    maneuvering: bool = True
    trajectory: Any = None
    t_maneuver_s: float | None = None

    @classmethod
    def hold(cls, position, yaw_rad: float = 0.0) -> "Reference":
        """Hold ``position`` at rest (no maneuver)."""
        return cls(np.asarray(position, dtype=float), _ZERO3, yaw_rad=float(yaw_rad), maneuvering=False)

    @classmethod
    def from_sample(cls, sample, *, maneuvering: bool = True, yaw_rad: float = 0.0, yaw_rate_rad_s: float = 0.0,
                    yaw_acc_rad_s2: float = 0.0, trajectory=None, t_maneuver_s: float | None = None) -> "Reference":
        """From a ``TrajectorySample`` (``companion.trajectory``)."""
        return cls(sample.position, sample.velocity, sample.acceleration, sample.jerk, sample.snap,
                   float(yaw_rad), float(yaw_rate_rad_s), float(yaw_acc_rad_s2), bool(maneuvering),
                   trajectory, t_maneuver_s)

    @classmethod
    def from_scheduler(cls, out, yaw_rad: float = 0.0) -> "Reference":
        """From a ``companion.schedule.SchedulerOutput`` (sample, maneuvering, active trajectory)."""
        return cls.from_sample(out.sample, maneuvering=bool(out.maneuvering), yaw_rad=yaw_rad,
                               trajectory=out.trajectory, t_maneuver_s=out.t_maneuver_s)

    def vectors(self) -> tuple[list[float], ...] | None:
        """``(position, velocity, acceleration, jerk, snap)`` as lists of 3 floats, or None if one is not finite."""
        out = []
        for v in (self.position, self.velocity, self.acceleration, self.jerk, self.snap):
            f = finite_vector(v, 3)
            if f is None:
                return None
            out.append(f)
        return tuple(out)

    def yaws_finite(self) -> bool:
        return (math.isfinite(self.yaw_rad) and math.isfinite(self.yaw_rate_rad_s)
                and math.isfinite(self.yaw_acc_rad_s2))


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """One controller command; every field is always set and finite.

    Attributes
    ----------
    rpm : (4,) ndarray
        Motor speed commands [RPM] (thesis Fig. 3.4 numbering), within the motor limits.
    thrust_N : float
        Collective thrust achieved by ``rpm`` [N] (after saturation, eq. (3.48)).
    moment_Nm : (3,) ndarray
        Body moment achieved by ``rpm`` [N m] (FRD).
    motor_thrust_N : (4,) ndarray
        Per-motor thrust ``k_t Omega^2`` [N].
    q_des : (4,) ndarray
        Desired attitude ``q^Qd`` (w, x, y, z), unit norm.
    body_rate_des_rad_s : (3,) ndarray
        Desired body rates (the flatness feed-forward ``omega^Qdf``, Appendix A) [rad/s].
    thrust_normalized : float
        Desired collective thrust (before allocation) as SET_ATTITUDE_TARGET's 0..1 thrust
        (``allocation.normalized_thrust``).
    payload_ref_position, payload_ref_velocity : (3,) ndarray
        Reference payload state ``r^dp``, ``v^dp`` (eqs. (3.28)-(3.33)) [m, m/s].
    held : bool
        The input was invalid: this is the last safe command repeated.
    saturated : bool
        A motor is at a speed bound.
    diagnostics : mapping
        Controller-specific extras for logging: ``f_des_N``, ``f_oscil_N``, ``f_path_N`` (3,),
        ``ref_swing_angle_deg`` (both families), and the MPC's ``solver_status``,
        ``solve_time_s``, ``qp_iterations``, ``qp_failures``, ``rate_limited``, ``altitude_trim_N``.
    """

    rpm: np.ndarray
    thrust_N: float
    moment_Nm: np.ndarray
    motor_thrust_N: np.ndarray
    q_des: np.ndarray
    body_rate_des_rad_s: np.ndarray
    thrust_normalized: float
    payload_ref_position: np.ndarray
    payload_ref_velocity: np.ndarray
    held: bool
    saturated: bool = False
    diagnostics: Mapping[str, Any] = field(default_factory=dict)

    #: (name, shape) of the array fields; the float fields are thrust_N and thrust_normalized
    ARRAY_FIELDS = (("rpm", (4,)), ("moment_Nm", (3,)), ("motor_thrust_N", (4,)), ("q_des", (4,)),
                    ("body_rate_des_rad_s", (3,)), ("payload_ref_position", (3,)), ("payload_ref_velocity", (3,)))

    def as_held(self) -> "ControlOutput":
        """The same command, marked as held (invalid input this tick)."""
        return replace(self, held=True)

    def problems(self) -> list[str]:
        """What violates the contract (shape, finiteness, range); empty when the output is valid."""
        bad = []
        for name, shape in self.ARRAY_FIELDS:
            a = np.asarray(getattr(self, name), dtype=float)
            if a.shape != shape:
                bad.append(f"{name}: shape {a.shape}, expected {shape}")
            elif not np.all(np.isfinite(a)):
                bad.append(f"{name}: not finite")
        for name in ("thrust_N", "thrust_normalized"):
            v = getattr(self, name)
            if not (isinstance(v, float) and math.isfinite(v)):
                bad.append(f"{name}: {v!r} is not a finite float")
        if not 0.0 <= self.thrust_normalized <= 1.0:
            bad.append(f"thrust_normalized: {self.thrust_normalized} outside [0, 1]")
        if not isinstance(self.held, bool) or not isinstance(self.saturated, bool):
            bad.append("held and saturated must be bool")
        q = np.asarray(self.q_des, dtype=float)
        if q.shape == (4,) and np.all(np.isfinite(q)) and abs(float(np.linalg.norm(q)) - 1.0) > 1e-6:
            bad.append("q_des: not a unit quaternion")
        if not isinstance(self.diagnostics, Mapping):
            bad.append("diagnostics: not a mapping")
        return bad


@runtime_checkable
class Controller(Protocol):
    """What every controller A-E provides (see the module docstring)."""

    variant: str
    rate_hz: float

    def reset(self, t_s: float = 0.0, measurement: Measurement | Mapping | None = None,
              reference: Reference | None = None) -> None:
        """Forget integrators and history; the next update starts fresh."""

    def update(self, t_s: float, measurement: Measurement | Mapping, reference: Reference | None) -> ControlOutput:
        """One control step at time ``t_s`` [s]."""
