"""Vehicle parameters (thesis Table 3.1) as frozen dataclasses, loaded from TOML.

The vehicle file is shared by the plant (``sim_bridge``), the controllers'
model, the camera estimator and ``slungload calibrate --update``; its format is
the shipped ``companion/data/pelican.toml``. Units are in the key names.

Loading (through ``companion.config``) is the only I/O here; everything else is pure.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from companion.config import FromToml, Reader
from companion.config import load_toml  # noqa: F401  transitional: only companion/schedule.py still imports it from here
from companion.frames import GRAVITY_M_S2
from companion.pendulum import pendulum_length, point_mass_period

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class CableParams:
    """One elastic, damped, tension-only cable, eq. (3.9)."""

    unstretched_length_m: float
    stiffness_N_per_m: float
    damping_N_s_per_m: float
    quad_attachment_m: Vec3 = (0.0, 0.0, 0.0)      # r_Q^{qN}, quadrotor FRD frame
    payload_attachment_m: Vec3 = (0.0, 0.0, 0.0)   # r_P^{pN}, payload FRD frame


@dataclass(frozen=True)
class CameraParams:
    """Downward camera geometry of thesis sec. 5.3 (eqs. (5.1)-(5.4))."""

    offset_from_attachment_m: Vec3 = (0.0, 0.0, 0.0)  # r_Q^{cq1}
    yaw_rad: float = 0.0                             # phi_c


@dataclass(frozen=True)
class VehicleParams(FromToml):
    """Quadrotor-slung-load parameters of thesis Table 3.1."""
    DATA_FILE = "pelican.toml"              # from_toml(None): the shipped Pelican (Table 3.1)
    FILE_KIND = "vehicle file"

    quad_mass_kg: float
    quad_inertia_kg_m2: Vec3            # diagonal of J^q
    payload_mass_kg: float
    payload_inertia_kg_m2: Vec3         # diagonal of J^p
    cables: tuple[CableParams, ...]
    arm_length_m: float
    k_t_N_per_rpm2: float
    k_q_Nm_per_rpm2: float
    rpm_min: float
    rpm_max: float
    motor_tau_up_s: float = 0.0
    motor_tau_down_s: float = 0.0
    pwm_coefficients: Vec3 = (-1.661e-6, 0.149847, 931.336)  # eq. (5.13), sign corrected
    pwm_min_us: float = 1000.0
    pwm_max_us: float = 2000.0
    camera: CameraParams = field(default_factory=CameraParams)
    gravity_m_s2: float = GRAVITY_M_S2
    quad_drag_coefficient_N_s2_m2: float = 0.0   # [aerodynamics]: quadratic airframe drag (0: the thesis's plant)

    # -- derived quantities -------------------------------------------------
    @property
    def total_mass_kg(self) -> float:
        return self.quad_mass_kg + self.payload_mass_kg

    @property
    def pendulum_length_m(self) -> float:
        """``l = l_1^0 + ||r_P^{p1}||``, eq. (3.20) (first cable)."""
        c = self.cables[0]
        return pendulum_length(c.unstretched_length_m, c.payload_attachment_m)

    @property
    def swing_period_s(self) -> float:
        """``T_d = 2 pi sqrt(l / g)``, eq. (3.20)."""
        return point_mass_period(self.pendulum_length_m, self.gravity_m_s2)

    @property
    def thrust_min_N(self) -> float:
        """Per-motor minimum thrust ``k_t Omega_min^2`` (eq. (4.21))."""
        return self.k_t_N_per_rpm2 * self.rpm_min ** 2

    @property
    def thrust_max_N(self) -> float:
        """Per-motor maximum thrust ``k_t Omega_max^2`` (eq. (4.21))."""
        return self.k_t_N_per_rpm2 * self.rpm_max ** 2

    def replace(self, **changes: Any) -> "VehicleParams":
        """Copy with fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def with_cable(self, index: int = 0, **changes: Any) -> "VehicleParams":
        """Copy with fields of cable ``index`` changed."""
        cables = list(self.cables)
        cables[index] = dataclasses.replace(cables[index], **changes)
        return dataclasses.replace(self, cables=tuple(cables))

    # -- loading ---------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<vehicle>") -> "VehicleParams":
        """Build from the nested mapping of a vehicle TOML file."""
        r = Reader(data, source)
        cables_raw = data.get("cable")
        if not isinstance(cables_raw, list) or not cables_raw:
            raise r.error("cable", None, "at least one [[cable]] table is required")
        cables = []
        for i, c in enumerate(cables_raw):
            cr = Reader({"cable": c}, source, label=f"cable {i + 1}")
            cables.append(CableParams(
                unstretched_length_m=cr.positive("cable", "unstretched_length_m"),
                stiffness_N_per_m=cr.positive("cable", "stiffness_N_per_m"),
                damping_N_s_per_m=cr.nonnegative("cable", "damping_N_s_per_m"),
                quad_attachment_m=cr.vec3("cable", "quad_attachment_m", (0.0, 0.0, 0.0)),
                payload_attachment_m=cr.vec3("cable", "payload_attachment_m", (0.0, 0.0, 0.0)),
            ))
        params = cls(
            quad_mass_kg=r.positive("quadrotor", "mass_kg"),
            quad_inertia_kg_m2=r.vec3("quadrotor", "inertia_kg_m2", positive=True),
            payload_mass_kg=r.positive("payload", "mass_kg"),
            payload_inertia_kg_m2=r.vec3("payload", "inertia_kg_m2", positive=True),
            cables=tuple(cables),
            arm_length_m=r.positive("quadrotor", "arm_length_m"),
            k_t_N_per_rpm2=r.positive("propeller", "k_t_N_per_rpm2"),
            k_q_Nm_per_rpm2=r.positive("propeller", "k_q_Nm_per_rpm2"),
            rpm_min=r.nonnegative("motor", "rpm_min"),
            rpm_max=r.positive("motor", "rpm_max"),
            motor_tau_up_s=r.nonnegative("motor", "tau_up_s", 0.0),
            motor_tau_down_s=r.nonnegative("motor", "tau_down_s", 0.0),
            pwm_coefficients=r.vec3("esc", "pwm_coefficients", (-1.661e-6, 0.149847, 931.336)),
            pwm_min_us=r.positive("esc", "pwm_min_us", 1000.0),
            pwm_max_us=r.positive("esc", "pwm_max_us", 2000.0),
            camera=CameraParams(
                offset_from_attachment_m=r.vec3("camera", "offset_from_attachment_m", (0.0, 0.0, 0.0)),
                yaw_rad=r.number("camera", "yaw_rad", 0.0),
            ),
            gravity_m_s2=r.positive("environment", "gravity_m_s2", GRAVITY_M_S2),
            quad_drag_coefficient_N_s2_m2=r.nonnegative("aerodynamics", "quad_drag_coefficient_N_s2_m2", 0.0),
        )
        if params.rpm_min >= params.rpm_max:
            raise r.error("motor", "rpm_min", "must be below rpm_max")
        return params
