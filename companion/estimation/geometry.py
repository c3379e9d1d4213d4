"""Camera and cable geometry shared by the payload estimators, thesis sec. 5.3, eqs. (5.3), (5.5)-(5.7).

The camera's mounting rotation ``R_QC`` (eq. (5.3)), the length ``l`` of the taut cable from the mount
point to the payload's centre of mass (eq. (3.20) plus the static stretch of eq. (3.9)), and the depth
``delta`` of the payload along the optical axis that puts it on the cable sphere (eqs. (5.5)-(5.7)).
Used by the thesis's estimator (``companion.estimation.camera``, eqs. (5.1)-(5.10)), the pendulum
Kalman filter (``companion.estimation.kalman``) and the simulated camera (``sim_bridge.camera.angles``,
``sim_bridge.camera.render``).

Pure math: no I/O, no state.
"""
from __future__ import annotations

import math

import numpy as np

from companion.params import VehicleParams


def camera_rotation(yaw_rad: float) -> np.ndarray:
    """``R_QC`` of eq. (5.3): rotation by ``phi_c`` about ``z_Q``."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def taut_cable_length_m(vehicle: VehicleParams) -> float:
    """Mount-point-to-payload-CoM distance of the hanging payload [m].

    ``l = l_1^0 + m^p g / k_1 + ||r_P^{p1}||``: eq. (3.20) plus the static
    stretch of the elastic cable (eq. (3.9)) under the payload's weight.
    """
    c = vehicle.cables[0]
    stretch = vehicle.payload_mass_kg * vehicle.gravity_m_s2 / c.stiffness_N_per_m
    return c.unstretched_length_m + stretch + float(np.linalg.norm(c.payload_attachment_m))


def solve_depth(tan_x: float, tan_y: float, offset_m, yaw_rad: float, cable_length_m: float) -> float:
    """Depth ``delta`` [m] of the payload along the optical axis, eqs. (5.5)-(5.7).

    With ``a = cos(phi_c) tan(theta_x) - sin(phi_c) tan(theta_y)`` and
    ``b = sin(phi_c) tan(theta_x) + cos(phi_c) tan(theta_y)`` the taut-cable
    condition (5.5) is the quadratic (5.6),
    ``(1 + a^2 + b^2) delta^2 + 2 (a Dx + b Dy + Dz) delta + (|D|^2 - l^2) = 0``.
    Its constant term is negative whenever the lens lies inside the cable
    sphere (``|D| < l``), so the roots have opposite signs and the positive one
    of (5.7) is taken. It is evaluated in the cancellation-free form
    (``2C / (-B - sqrt(disc))`` when ``B > 0``), which is algebraically
    identical to (5.7)'s ``+`` root.
    """
    dx, dy, dz = (float(v) for v in offset_m)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    a = c * tan_x - s * tan_y
    b = s * tan_x + c * tan_y
    qa = 1.0 + a * a + b * b
    qb = 2.0 * (a * dx + b * dy + dz)
    qc = dx * dx + dy * dy + dz * dz - cable_length_m ** 2
    disc = qb * qb - 4.0 * qa * qc
    root = math.sqrt(max(disc, 0.0))
    if qb > 0.0:
        return 2.0 * qc / (-qb - root)
    return (-qb + root) / (2.0 * qa)
