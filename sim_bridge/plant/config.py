"""Simulation settings of the plant that are not vehicle properties.

The vehicle itself (Table 3.1) is :class:`companion.params.VehicleParams`;
:class:`PlantConfig` holds how it is simulated (integrator, physics step) and
the disturbances acting on it (wind and gusts on the payload, an impulse on
the payload, rotor-speed lag on/off). All fields have SI units in their names.
Scenario files can hold a ``[plant]`` table with these keys
(:meth:`PlantConfig.from_dict`).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from companion.config import FieldError, Reader

Vec3 = tuple[float, float, float]

INTEGRATORS = ("rk4", "reference")
REFERENCE_METHODS = ("Radau", "BDF", "LSODA")
CABLE_MODELS = ("thesis", "strict")


def _bad(name: str, message: str) -> FieldError:
    return FieldError("PlantConfig", name, message)


def _vec3(name: str, v: Any) -> Vec3:
    try:
        vals = tuple(float(c) for c in v)
    except (TypeError, ValueError):
        raise _bad(name, f"expected 3 numbers, got {v!r}") from None
    if len(vals) != 3 or not all(math.isfinite(c) for c in vals):
        raise _bad(name, f"expected 3 finite numbers, got {v!r}")
    return vals  # type: ignore[return-value]


@dataclass(frozen=True)
class PlantConfig:
    """How the quadrotor-slung-load plant is integrated and disturbed.

    Parameters
    ----------
    integrator : {"rk4", "reference"}
        ``"rk4"``: fixed-step classical Runge-Kutta (numba-compiled), each
        ``step(dt)`` subdivided into equal physics steps ``<= physics_dt_s``.
        ``"reference"``: ``scipy.integrate.solve_ivp`` with a stiff method on
        each held-input segment, as the thesis's ode15s (sec. 3.2.1).
    physics_dt_s : float
        Largest fixed physics step [s]. The Table 3.1 cable's fast mode is near
        -950 1/s, so explicit RK4 is stable only below about 2.9 ms.
    reference_method : {"Radau", "BDF", "LSODA"}
        Stiff solver of the reference mode. Default Radau (implicit, order 5):
        on an undamped 10 s test it conserves energy to ~1e-8 relative at the
        thesis tolerances, where BDF (ode15s's family, order <= 5) drifts
        ~1e-4 through its numerical damping.
    reference_rtol, reference_atol : float
        Tolerances of the reference mode (thesis: RelTol 1e-6, AbsTol 1e-8).
    wind_velocity_m_s : (3,) floats
        Constant wind velocity (NED) [m/s].
    wind_gust_amplitude_m_s : float or (3,) floats
        Sinusoidal gust added to the wind,
        ``w(t) = wind + gust * sin(2 pi t / wind_gust_period_s)``. A scalar acts
        along the mean wind direction (north if there is no mean wind).
    wind_gust_period_s : float
        Gust period [s] (> 0).
    payload_drag_coefficient_N_s2_m2 : float
        Quadratic drag of the payload, ``f = c |v_air| v_air`` with
        ``v_air = w(t) - v^p`` [N s^2/m^2]; 0 disables wind and drag.
    impulse_time_s : float or None
        Plant time at which an impulse acts on the payload centre of mass.
    impulse_N_s : (3,) floats
        That impulse (NED) [N s]: ``v^p += impulse / m^p``.
    motor_lag : bool or None
        First-order rotor-speed lag with the vehicle's ``motor_tau_up_s`` /
        ``motor_tau_down_s``. ``None`` (default): on iff a time constant is > 0
        (the shipped Pelican has 0 = off, as in the thesis); ``False``: off.
    cable_model : {"thesis", "strict"}
        ``"thesis"``: eq. (3.9) literally, ``T = max(0, k (l - l0) + b l_dot)``,
        which lets a cable shorter than ``l0`` pull while it lengthens fast.
        ``"strict"``: additionally ``T = 0`` whenever ``l < l0``.
    ground_z_m : float or None
        NED z of a flat ground plane [m]; None (default): no ground, as in the
        thesis's simulations. With a ground, the quadrotor stands on four
        landing-gear feet and the payload on its bottom point, each a
        spring-damper normal force (never pulling) with Coulomb friction
        (not a thesis model: slungload's, for takeoff and landing). Contact
        forces are exactly zero while nothing touches the ground.
    gear_height_m, gear_half_width_m : float
        Feet at ``(+-w, +-w, h)`` in the quadrotor body frame (FRD) [m]. The
        default 0.30 m leaves room under the body for the payload hanging from
        the mount 0.15 m below the centre of mass (Table 3.1).
    gear_stiffness_N_per_m, gear_damping_N_s_per_m : float
        Per foot. 2e4 N/m sinks the 1.35 kg Pelican 0.17 mm at rest.
    payload_bottom_m : float
        Payload bottom below its centre of mass [m] (0.05: as far as the
        cable mount is above it, Table 3.1's r_P^{p1}).
    payload_contact_stiffness_N_per_m, payload_contact_damping_N_s_per_m : float
        Payload contact (0.4 kg sinks 0.2 mm at rest).
    ground_friction_coefficient : float
        Coulomb friction coefficient of both bodies on the ground.
    friction_damping_N_s_per_m : float
        Largest slope of the friction force [N s/m]: below the sliding speed
        ``mu N / c`` friction is viscous (a creeping stick), so that the
        explicit integrator stays stable at any normal force.
    """

    integrator: str = "rk4"
    physics_dt_s: float = 0.001
    reference_method: str = "Radau"
    reference_rtol: float = 1e-6
    reference_atol: float = 1e-8
    wind_velocity_m_s: Vec3 = (0.0, 0.0, 0.0)
    wind_gust_amplitude_m_s: float | Vec3 = 0.0
    wind_gust_period_s: float = 5.0
    payload_drag_coefficient_N_s2_m2: float = 0.0
    impulse_time_s: float | None = None
    impulse_N_s: Vec3 = (0.0, 0.0, 0.0)
    motor_lag: bool | None = None
    cable_model: str = "thesis"
    ground_z_m: float | None = None
    gear_height_m: float = 0.30
    gear_half_width_m: float = 0.20
    gear_stiffness_N_per_m: float = 2.0e4
    gear_damping_N_s_per_m: float = 60.0
    payload_bottom_m: float = 0.05
    payload_contact_stiffness_N_per_m: float = 2.0e4
    payload_contact_damping_N_s_per_m: float = 60.0
    ground_friction_coefficient: float = 0.5
    friction_damping_N_s_per_m: float = 100.0

    def __post_init__(self) -> None:
        if self.integrator not in INTEGRATORS:
            raise _bad("integrator", f"expected one of {INTEGRATORS}, got {self.integrator!r}")
        if self.reference_method not in REFERENCE_METHODS:
            raise _bad("reference_method", f"expected one of {REFERENCE_METHODS}, "
                             f"got {self.reference_method!r}")
        if self.cable_model not in CABLE_MODELS:
            raise _bad("cable_model", f"expected one of {CABLE_MODELS}, got {self.cable_model!r}")
        for name in ("physics_dt_s", "reference_rtol", "reference_atol", "wind_gust_period_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise _bad(name, f"must be a finite number > 0, got {v!r}")
        c = self.payload_drag_coefficient_N_s2_m2
        if isinstance(c, bool) or not isinstance(c, (int, float)) or not math.isfinite(c) or c < 0:
            raise _bad("payload_drag_coefficient_N_s2_m2", f"must be >= 0, got {c!r}")
        object.__setattr__(self, "wind_velocity_m_s", _vec3("wind_velocity_m_s", self.wind_velocity_m_s))
        object.__setattr__(self, "impulse_N_s", _vec3("impulse_N_s", self.impulse_N_s))
        g = self.wind_gust_amplitude_m_s
        if isinstance(g, (int, float)) and not isinstance(g, bool):
            if not math.isfinite(g):
                raise _bad("wind_gust_amplitude_m_s", f"must be finite, got {g!r}")
            object.__setattr__(self, "wind_gust_amplitude_m_s", float(g))
        else:
            object.__setattr__(self, "wind_gust_amplitude_m_s", _vec3("wind_gust_amplitude_m_s", g))
        t = self.impulse_time_s
        if t is not None:
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
                raise _bad("impulse_time_s", f"must be None or a finite time >= 0, got {t!r}")
            object.__setattr__(self, "impulse_time_s", float(t))
        gz = self.ground_z_m
        if gz is not None:
            if isinstance(gz, bool) or not isinstance(gz, (int, float)) or not math.isfinite(gz):
                raise ValueError(f"PlantConfig.ground_z_m: must be None or a finite number, got {gz!r}")
            object.__setattr__(self, "ground_z_m", float(gz))
        for name in ("gear_height_m", "gear_half_width_m", "gear_stiffness_N_per_m", "payload_contact_stiffness_N_per_m",
                     "friction_damping_N_s_per_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"PlantConfig.{name}: must be a finite number > 0, got {v!r}")
        for name in ("gear_damping_N_s_per_m", "payload_bottom_m", "payload_contact_damping_N_s_per_m",
                     "ground_friction_coefficient"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"PlantConfig.{name}: must be a finite number >= 0, got {v!r}")
        if self.motor_lag not in (None, True, False):
            raise _bad("motor_lag", f"expected true, false or None, got {self.motor_lag!r}")

    @property
    def gust_vector_m_s(self) -> Vec3:
        """Gust amplitude as a NED vector [m/s] (a scalar acts along the mean wind)."""
        g = self.wind_gust_amplitude_m_s
        if isinstance(g, tuple):
            return g
        w = self.wind_velocity_m_s
        n = math.sqrt(sum(c * c for c in w))
        d = (w[0] / n, w[1] / n, w[2] / n) if n > 0 else (1.0, 0.0, 0.0)
        return (g * d[0], g * d[1], g * d[2])

    def replace(self, **changes: Any) -> "PlantConfig":
        """Copy with fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<plant>", section: str = "plant") -> "PlantConfig":
        """Build from a mapping (a scenario's ``[plant]`` table); unknown keys are errors.

        Errors read ``SOURCE: [plant] field: message`` (``companion.config``).
        """
        r = Reader({section: data}, source)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise r.error(section, None, f"unknown plant setting(s) {unknown}; known: {sorted(names)}")
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        return r.build(section, cls, **kwargs)
