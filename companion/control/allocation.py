"""Thrust allocation: the motor mixing of eq. (3.48) (thesis Fig. 3.4).

Motor numbering and spin directions (Fig. 3.4, NED/FRD body frame): motors 0
and 1 spin counter-clockwise, 2 and 3 clockwise; each sits ``a`` from the body
x and y axes.
"""
from __future__ import annotations

import numpy as np

from companion.params import VehicleParams


def mixer_matrix(vehicle: VehicleParams) -> np.ndarray:
    """4x4 map of eq. (3.48): ``[F_thrust, m_x, m_y, m_z] = M @ Omega^2``.

    Parameters
    ----------
    vehicle : VehicleParams
        Supplies ``k_t`` [N/RPM^2], ``k_q`` [N m/RPM^2] and arm length ``a`` [m].

    Returns
    -------
    ndarray, shape (4, 4)
        Rows: total thrust [N] (along -z_Q), body moments about x, y, z [N m];
        columns: squared speeds of motors 0..3 [RPM^2].
    """
    kt, kq, a = vehicle.k_t_N_per_rpm2, vehicle.k_q_Nm_per_rpm2, vehicle.arm_length_m
    return np.array([
        [kt, kt, kt, kt],
        [-kt * a, kt * a, kt * a, -kt * a],
        [kt * a, -kt * a, kt * a, -kt * a],
        [kq, kq, -kq, -kq],
    ])


class Allocator:
    """Thrust allocation and saturation of sec. 3.3.4 for one vehicle (scalar fast path).

    Inverts eq. (3.48), clips each squared speed to ``[rpm_min^2, rpm_max^2]``
    (a negative request becomes ``rpm_min^2``) and passes the clipped speeds
    back through eq. (3.48) to give the thrust and moment actually produced.

    The inverse is closed form: the sign pattern of eq. (3.48) is a Hadamard
    matrix ``H`` with ``H H^T = 4 I``.
    """

    __slots__ = ("kt", "kq", "a", "w2_min", "w2_max")

    def __init__(self, vehicle: VehicleParams):
        self.kt = float(vehicle.k_t_N_per_rpm2)
        self.kq = float(vehicle.k_q_Nm_per_rpm2)
        self.a = float(vehicle.arm_length_m)
        self.w2_min = float(vehicle.rpm_min) ** 2
        self.w2_max = float(vehicle.rpm_max) ** 2

    def squared_speeds(self, thrust_N: float, mx: float, my: float, mz: float):
        """Unclipped ``Omega_i^2`` [RPM^2] of eq. (3.48) inverted."""
        t = thrust_N / self.kt
        x = mx / (self.kt * self.a)
        y = my / (self.kt * self.a)
        z = mz / self.kq
        return (0.25 * (t - x + y + z), 0.25 * (t + x - y + z),
                0.25 * (t + x + y - z), 0.25 * (t - x - y - z))

    def allocate(self, thrust_N: float, mx: float, my: float, mz: float):
        """Allocate, saturate and back-substitute (sec. 3.3.4).

        Returns
        -------
        rpm : tuple of 4 float [RPM], clipped to [rpm_min, rpm_max]
        thrust_N : float, achieved total thrust [N]
        moment_Nm : tuple of 3 float, achieved body moment [N m] (FRD)
        saturated : bool, True if any motor was clipped
        """
        lo, hi = self.w2_min, self.w2_max
        w = self.squared_speeds(thrust_N, mx, my, mz)
        sat = False
        c = [0.0, 0.0, 0.0, 0.0]
        for i in range(4):
            v = w[i]
            if not v >= lo:          # also catches NaN
                v = lo
                sat = True
            elif v > hi:
                v = hi
                sat = True
            c[i] = v
        kt, kq, a = self.kt, self.kq, self.a
        f = kt * (c[0] + c[1] + c[2] + c[3])
        m = (kt * a * (-c[0] + c[1] + c[2] - c[3]),
             kt * a * (c[0] - c[1] + c[2] - c[3]),
             kq * (c[0] + c[1] - c[2] - c[3]))
        rpm = (c[0] ** 0.5, c[1] ** 0.5, c[2] ** 0.5, c[3] ** 0.5)
        return rpm, f, m, sat


def allocate(thrust_N: float, moment_Nm, vehicle: VehicleParams):
    """Thrust allocation and saturation of sec. 3.3.4 (eq. (3.48) inverted, clipped, re-applied).

    Parameters
    ----------
    thrust_N : float
        Requested total thrust F^thrust [N] along -z_Q.
    moment_Nm : array_like, shape (3,)
        Requested body moment m_Q^T [N m] (FRD).
    vehicle : VehicleParams

    Returns
    -------
    rpm : ndarray (4,)
        Motor speeds [RPM] in [rpm_min, rpm_max].
    thrust_achieved : float
        Thrust [N] the clipped speeds produce.
    moment_achieved : ndarray (3,)
        Moment [N m] the clipped speeds produce.
    """
    m = np.asarray(moment_Nm, dtype=float).ravel()
    rpm, f, mom, _ = Allocator(vehicle).allocate(float(thrust_N), float(m[0]), float(m[1]), float(m[2]))
    return np.array(rpm), f, np.array(mom)


# ----------------------------------------------------------------------------- ESC curve
def normalized_thrust(thrust_N, vehicle: VehicleParams):
    """Collective thrust [N] as a 0..1 fraction between all motors at ``Omega_min`` and all at ``Omega_max``.

    ``(F - 4 k_t Omega_min^2) / (4 k_t (Omega_max^2 - Omega_min^2))`` (eqs. (3.48), (5.11)),
    clipped to [0, 1]; SET_ATTITUDE_TARGET's thrust (``companion.mavlink.output_mapping``).
    A float for a scalar, an array for an array.
    """
    lo, hi = 4.0 * vehicle.thrust_min_N, 4.0 * vehicle.thrust_max_N
    if isinstance(thrust_N, (int, float)):
        t = (float(thrust_N) - lo) / (hi - lo)
        return 0.0 if t < 0.0 else (1.0 if t > 1.0 else (t if t == t else float("nan")))
    t = np.clip((np.asarray(thrust_N, dtype=float) - lo) / (hi - lo), 0.0, 1.0)
    return float(t) if t.ndim == 0 else t


def thrust_from_normalized(thrust_normalized: float, vehicle: VehicleParams) -> float:
    """Collective thrust [N] of a 0..1 normalised thrust: the inverse of :func:`normalized_thrust`
    (eqs. (3.48), (5.11)), ``4 k_t Omega_min^2 + t 4 k_t (Omega_max^2 - Omega_min^2)``."""
    lo, hi = 4.0 * vehicle.thrust_min_N, 4.0 * vehicle.thrust_max_N
    return lo + float(thrust_normalized) * (hi - lo)


def pwm_from_rpm(rpm, coefficients):
    """ESC pulse width [us] for a rotor speed: ``PWM = a RPM^2 + b RPM + c``, eq. (5.13).

    The one implementation of the ESC curve: the actuator output, the simulated
    vehicle and ``slungload calibrate esc`` all use it. ``coefficients`` is
    ``(a, b, c)``, e.g. ``VehicleParams.pwm_coefficients`` (whose ``a`` carries the
    sign correction of eq. (5.13), see the vehicle file).
    """
    a, b, c = (float(v) for v in coefficients)
    rpm = np.asarray(rpm, dtype=float)
    out = (a * rpm + b) * rpm + c
    return float(out) if out.ndim == 0 else out


def rpm_from_pwm(pwm_us, coefficients):
    """Invert eq. (5.13) on its rising branch (``dPWM/dRPM = 2 a RPM + b > 0``).

    Returns NaN where the pulse width lies beyond the parabola's vertex (no
    rotor speed on the rising branch produces it).
    """
    a, b, c = (float(v) for v in coefficients)
    pwm = np.asarray(pwm_us, dtype=float)
    if a == 0.0:
        out = (pwm - c) / b
    else:
        disc = b * b + 4.0 * a * (pwm - c)
        with np.errstate(invalid="ignore"):
            # stable form of (-b + sqrt(disc)) / (2a): the root where 2 a RPM + b = sqrt(disc) > 0
            out = np.where(disc >= 0, 2.0 * (pwm - c) / (b + np.sqrt(disc)), np.nan)
    return float(out) if np.ndim(out) == 0 else out
