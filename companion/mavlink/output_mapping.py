"""The shared meaning of the low-level MAVLink setpoints (companion and vehicle both import this).

Two mappings are defined here, once, so that the companion (``slungload fly
--output attitude|actuator``) and the emulated autopilot (``sim_bridge``)
agree on what the numbers on the wire mean.

1. SET_ATTITUDE_TARGET.thrust (normalised collective thrust, 0..1) <-> Newtons
   -----------------------------------------------------------------------
   PX4's normalised thrust runs from motor idle (0) to full throttle (1). With
   its thrust-curve parameter matched to the propeller (THR_MDL_FAC) PX4 makes
   this command proportional to *thrust*, so here it is affine in total thrust
   between all four motors at ``Omega_min`` and all four at ``Omega_max``::

       F = 4 k_t Omega_min^2 + thrust * 4 k_t (Omega_max^2 - Omega_min^2)      (eqs. 3.48, 5.11)

   (Pelican, Table 3.1: 0.56 N .. 48.5 N; hover with the 0.4 kg payload,
   17.2 N, is thrust = 0.346.)

2. SET_ACTUATOR_CONTROL_TARGET (PX4 <= v1.13) <-> motor RPM
   -------------------------------------------------------
   The companion's ``--output actuator`` runs all of Controller C, including
   allocation and saturation (eqs. 3.46-3.48), so the vehicle must receive
   *per-motor* commands, not the roll/pitch/yaw/thrust of a standard mixer.
   The chosen convention is that of a PX4 passthrough mixer on the main outputs:

   * ``group_mlx = 0``; ``controls[i]`` for i = 0..3 is the command of motor i
     (thesis Fig. 3.4 numbering: 0, 1 counter-clockwise, 2, 3 clockwise);
     ``controls[4..7]`` must be 0.
   * ``controls[i]`` in [-1, 1] maps linearly to the ESC pulse width, as PX4
     maps a mixer output to PWM:
     ``PWM = PWM_min + (u + 1) / 2 (PWM_max - PWM_min)`` (1000..2000 us).
   * PWM maps to rotor speed through the ESC curve eq. (5.13),
     ``PWM = a Omega^2 + b Omega + c`` (sign of ``a`` corrected, see
     companion/data/pelican.toml), inverted on its increasing branch; the
     result is clipped to [Omega_min, Omega_max].

   This is the thesis's own output chain (sec. 5.4, Fig. 5.4): desired motor
   force -> RPM by eq. (5.11) -> PWM by eq. (5.13). Choosing PWM, rather than
   a normalised RPM, keeps the companion honest about the ESC curve, which
   is exactly the mismatch the thesis found on the real vehicle. On a real
   PX4 <= 1.13 this requires a passthrough mixer (group 0 control i -> main
   output i); PX4 >= 1.14 removed the message.
"""
from __future__ import annotations

import numpy as np

from companion.control.allocation import normalized_thrust, pwm_from_rpm, rpm_from_pwm
from companion.params import VehicleParams

#: SET_ACTUATOR_CONTROL_TARGET.group_mlx carrying the four motor commands.
ACTUATOR_GROUP = 0
#: Number of motor channels in ``controls`` (the rest must be zero).
MOTOR_CHANNELS = 4


# ---------------------------------------------------------------- thrust <-> N
def collective_thrust_range_N(vehicle: VehicleParams) -> tuple[float, float]:
    """(min, max) total thrust [N]: all motors at Omega_min / Omega_max, eq. (5.11)."""
    return 4.0 * vehicle.thrust_min_N, 4.0 * vehicle.thrust_max_N


def thrust_N_to_normalized(thrust_N, vehicle: VehicleParams):
    """SET_ATTITUDE_TARGET.thrust for a total thrust [N] (clipped to 0..1).

    Parameters
    ----------
    thrust_N : float or array
        Collective thrust along -z_Q [N].
    vehicle : VehicleParams

    Returns
    -------
    float or ndarray
        Normalised thrust in [0, 1].
    """
    return normalized_thrust(thrust_N, vehicle)


def normalized_to_thrust_N(thrust, vehicle: VehicleParams):
    """Total thrust [N] of a normalised SET_ATTITUDE_TARGET.thrust (clipped to 0..1 first).

    Raises
    ------
    ValueError
        If ``thrust`` is not finite.
    """
    t = np.asarray(thrust, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError("thrust must be finite")
    lo, hi = collective_thrust_range_N(vehicle)
    f = lo + np.clip(t, 0.0, 1.0) * (hi - lo)
    return float(f) if f.ndim == 0 else f


# ------------------------------------------------------------ PWM <-> RPM <-> u
def rpm_to_pwm_us(rpm, vehicle: VehicleParams):
    """ESC pulse width [us] for a rotor speed [RPM], eq. (5.13) (sign of ``a`` corrected)."""
    return pwm_from_rpm(rpm, vehicle.pwm_coefficients)


def pwm_us_to_rpm(pwm_us, vehicle: VehicleParams):
    """Rotor speed [RPM] of a pulse width [us]: eq. (5.13) inverted on its increasing branch.

    PWM above the curve's maximum gives the speed at the maximum; the result is
    clipped to [Omega_min, Omega_max] (Table 3.1).
    """
    a, b, _ = vehicle.pwm_coefficients
    w = np.asarray(rpm_from_pwm(pwm_us, vehicle.pwm_coefficients), dtype=float)
    if a != 0.0:
        w = np.where(np.isnan(w), -b / (2.0 * a), w)      # beyond the vertex: the vertex speed
    w = np.clip(w, vehicle.rpm_min, vehicle.rpm_max)
    return float(w) if w.ndim == 0 else w


def pwm_us_to_control(pwm_us, vehicle: VehicleParams):
    """Normalised actuator control in [-1, 1] of a pulse width (PX4 output scaling)."""
    p = np.asarray(pwm_us, dtype=float)
    u = 2.0 * (p - vehicle.pwm_min_us) / (vehicle.pwm_max_us - vehicle.pwm_min_us) - 1.0
    u = np.clip(u, -1.0, 1.0)
    return float(u) if u.ndim == 0 else u


def control_to_pwm_us(control, vehicle: VehicleParams):
    """Pulse width [us] of a normalised actuator control (clipped to [-1, 1])."""
    u = np.clip(np.asarray(control, dtype=float), -1.0, 1.0)
    p = vehicle.pwm_min_us + 0.5 * (u + 1.0) * (vehicle.pwm_max_us - vehicle.pwm_min_us)
    return float(p) if p.ndim == 0 else p


def rpm_to_actuator_controls(rpm, vehicle: VehicleParams) -> list[float]:
    """The 8 ``controls`` of SET_ACTUATOR_CONTROL_TARGET (group 0) for four motor speeds.

    Parameters
    ----------
    rpm : array (4,)
        Motor speeds [RPM], motors numbered as Fig. 3.4.

    Returns
    -------
    list of 8 float
        ``controls[0..3]`` in [-1, 1], ``controls[4..7] = 0``.

    Raises
    ------
    ValueError
        Unless ``rpm`` holds 4 finite values.
    """
    w = np.asarray(rpm, dtype=float).reshape(-1)
    if w.shape != (MOTOR_CHANNELS,) or not np.all(np.isfinite(w)):
        raise ValueError(f"rpm must be 4 finite motor speeds, got {rpm!r}")
    w = np.clip(w, vehicle.rpm_min, vehicle.rpm_max)
    u = np.clip(pwm_us_to_control(rpm_to_pwm_us(w, vehicle), vehicle), -1.0, 1.0)   # rounding stays in range
    return [float(x) for x in u] + [0.0] * (8 - MOTOR_CHANNELS)


def actuator_controls_to_rpm(controls, vehicle: VehicleParams) -> np.ndarray:
    """Motor speeds [RPM] (4,) commanded by SET_ACTUATOR_CONTROL_TARGET ``controls`` (group 0).

    Raises
    ------
    ValueError
        When ``controls`` is not 8 finite numbers, a motor control lies outside PX4's
        actuator range [-1, 1] (refused, not clipped), or a non-motor channel is non-zero.
    """
    u = np.asarray(controls, dtype=float).reshape(-1)
    if u.shape != (8,) or not np.all(np.isfinite(u)):
        raise ValueError("controls must be 8 finite numbers")
    if np.any(np.abs(u[:MOTOR_CHANNELS]) > 1.0):
        raise ValueError(f"controls[0..3] must lie in [-1, 1], got {[float(x) for x in u[:MOTOR_CHANNELS]]}")
    if np.any(u[MOTOR_CHANNELS:] != 0.0):
        raise ValueError("controls[4..7] must be 0 (only motors 0..3 are mapped)")
    return np.asarray(pwm_us_to_rpm(control_to_pwm_us(u[:MOTOR_CHANNELS], vehicle), vehicle))


def hover_thrust_normalized(vehicle: VehicleParams) -> float:
    """Normalised thrust that holds the whole system (quadrotor + payload) in hover."""
    return thrust_N_to_normalized(vehicle.total_mass_kg * vehicle.gravity_m_s2, vehicle)

