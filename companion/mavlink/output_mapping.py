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

2. SET_ACTUATOR_CONTROL_TARGET, per-motor (``--output motors``) <-> motor RPM
   -------------------------------------------------------------------------
   The companion's ``--output motors`` runs all of Controller C, including
   allocation and saturation (eqs. 3.46-3.48), and sends *per-motor* commands,
   for targets that take them: a PX4 v1.13 with a passthrough mixer, ``serve``.
   The convention is that of a PX4 passthrough mixer on the main outputs:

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

3. SET_ACTUATOR_CONTROL_TARGET as PX4 v1.13 reads it (``--output actuator``)
   -----------------------------------------------------------------------
   PX4 v1.13's group 0 is its mixer's *input*: ``controls[0..3]`` = normalised
   roll, pitch and yaw torque in [-1, 1] and collective thrust in [0, 1]
   (``controls[4..7]`` = 0). Its multirotor mixer (src/lib/mixer/MultirotorMixer)
   turns them into the motor outputs ``m_i = r_i c_0 + p_i c_1 + y_i c_2 + t_i c_3``
   (then desaturation, airmode, the thrust model and ``2 m - 1`` to the output's
   [-1, 1]), with the rotor table ``(r_i, p_i, y_i, t_i)`` that
   ``px_generate_mixers.py --normalize`` derives from the geometry file
   (rotor positions ``x_i``, unit axes ``z_i = (0, 0, -1)``, ``C_t = 1``,
   ``C_m = 0.05``, direction ``d_i = +1`` CCW, -1 CW):

       A = [ C_t x_i  x  z_i  -  C_m d_i z_i ;  C_t z_i ]      (6 x N: torque over thrust)
       B = pinv(A)                                               (N x 6)
       r = B_0 / n_rp,  p = B_1 / n_rp,  n_rp = max(|B_0|, |B_1|) / sqrt(N / 2)
       y = B_2 / max_i |B_2,i|,  t = -B_5 / n_t,  n_t = -sum_i B_5,i / N

   (:func:`px4_normalized_mix`; quad_x gives r, p = -+0.707107, y = +-1, t = 1, PX4's
   table exactly; quad_w, the v1.13 SITL iris mixer, r = -+0.495383, p = +-0.707107,
   y = 0.765306 / 1, t = 1, the table found in the v1.13.3 binary). So that PX4's
   standard mixer drives motor ``i`` at the pulse Controller C's allocation asked
   for, ``x_i = (PWM_i - PWM_min) / (PWM_max - PWM_min)`` in [0, 1] (eqs. (3.46)-(3.48),
   (5.11), (5.13)), the companion sends the mixer input that produces it:

       m_i = (1 - k) x_i + k x_i^2      (PX4's thrust model, k = THR_MDL_FAC; 0 in v1.13 SITL)
       c = M^-1 m,  M = [r p y t]       (4 x 4, invertible for a quad)

   Where ``m`` lies in [0, 1] (Controller C's saturated motors) PX4's desaturation
   leaves the sum unchanged and the outputs are exactly ``x``; where it does not,
   PX4's own saturation and airmode (MC_AIRMODE) act, as on any PX4 flight. In
   terms of Controller C's moments ``tau`` and collective thrust ``T`` (eq. (3.46),
   ``f = E^-1 [T, tau]``): for a thrust-linear output (``x_i = (f_i - f_min) /
   (f_max - f_min)``, ``k = 0``) this is ``c = M^-1 (E^-1 [T, tau] - f_min) / (f_max - f_min)``,
   a fixed linear normalisation of ``(tau, T)`` by the geometry and PX4's scales; the
   Pelican's ESC curve (eq. (5.13)) makes ``x`` nonlinear in ``f``, so ``x`` is used.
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


# ------------------------------------------------------ PX4 v1.13 mixer input
#: PX4's multirotor geometry files (src/lib/mixer/MultirotorMixer/geometries): rotor positions
#: [m] in FRD and spin (True: CCW), in PX4's motor order (= the motor order of eq. (3.48))
PX4_GEOMETRIES = {
    "quad_x": (((0.707107, 0.707107, 0.0), (-0.707107, -0.707107, 0.0), (0.707107, -0.707107, 0.0),
                (-0.707107, 0.707107, 0.0)), (True, True, False, False)),
    # quad_wide.toml (key "4w"; ROMFS mixer quad_w.main.mix, PX4 v1.13's SITL iris airframe)
    "quad_w": (((0.1515, 0.245, 0.0), (-0.1515, -0.1875, 0.0), (0.1515, -0.245, 0.0),
                (-0.1515, 0.1875, 0.0)), (True, True, False, False)),
}
#: the mixer PX4 v1.13 SITL (airframe iris) flies with
DEFAULT_PX4_MIXER = "quad_w"


def px4_normalized_mix(positions, ccw, ct: float = 1.0, cm: float = 0.05) -> np.ndarray:
    """PX4's normalised multirotor mix (module docstring, section 3): rows ``(r_i, p_i, y_i, t_i)``, (N, 4)."""
    x = np.asarray(positions, dtype=float)
    z = np.tile([0.0, 0.0, -1.0], (len(x), 1))
    d = np.where(np.asarray(ccw, dtype=bool), 1.0, -1.0)[:, None]
    a = np.vstack([(ct * np.cross(x, z) - cm * z * d).T, (ct * z).T])       # 6 x N
    b = np.linalg.pinv(a)                                                    # N x 6
    n_rp = max(np.linalg.norm(b[:, 0]), np.linalg.norm(b[:, 1])) / np.sqrt(b.shape[0] / 2.0)
    n_y = np.abs(b[:, 2]).max()
    n_t = -b[:, 5].sum() / np.count_nonzero(b[:, 5])
    return np.column_stack([b[:, 0] / n_rp, b[:, 1] / n_rp, b[:, 2] / n_y, -b[:, 5] / n_t])


def px4_mix(name: str = DEFAULT_PX4_MIXER) -> np.ndarray:
    """The (4, 4) normalised mix of PX4 geometry ``name`` (:data:`PX4_GEOMETRIES`)."""
    try:
        positions, ccw = PX4_GEOMETRIES[name]
    except KeyError:
        raise ValueError(f"unknown PX4 mixer {name!r}: expected one of {', '.join(PX4_GEOMETRIES)}") from None
    return px4_normalized_mix(positions, ccw)


def motor_outputs_to_mixer_controls(outputs, mix: np.ndarray, thr_mdl_fac: float = 0.0) -> list[float]:
    """The 8 ``controls`` of group 0 (PX4 v1.13 mixer input) that make PX4's mixer ``mix`` output
    ``outputs`` (4 motor outputs in [0, 1], PX4's motor order): ``c = M^-1 ((1 - k) x + k x^2)``."""
    x = np.clip(np.asarray(outputs, dtype=float).reshape(-1), 0.0, 1.0)
    if x.shape != (MOTOR_CHANNELS,) or not np.all(np.isfinite(x)):
        raise ValueError(f"outputs must be 4 finite motor outputs, got {outputs!r}")
    k = float(thr_mdl_fac)
    m = (1.0 - k) * x + k * x * x
    c = np.linalg.solve(np.asarray(mix, dtype=float), m)
    c[:3] = np.clip(c[:3], -1.0, 1.0)    # PX4 clips its inputs so (quad_w: |roll| reaches 1.009 with motors 1, 2 or 0, 3 at 1)
    c[3] = np.clip(c[3], 0.0, 1.0)
    return [float(v) for v in c] + [0.0] * (8 - MOTOR_CHANNELS)


def mixer_controls_to_motor_outputs(controls, mix: np.ndarray, thr_mdl_fac: float = 0.0) -> np.ndarray:
    """PX4's mixer without saturation: motor outputs in [0, 1] of group-0 ``controls`` (the thrust model
    inverted as PX4 does); the inverse of :func:`motor_outputs_to_mixer_controls` for unsaturated motors."""
    c = np.asarray(controls, dtype=float).reshape(-1)[:MOTOR_CHANNELS]
    m = np.asarray(mix, dtype=float) @ c
    k = float(thr_mdl_fac)
    if k > 0.0:
        m = -(1.0 - k) / (2.0 * k) + np.sqrt((1.0 - k) ** 2 / (4.0 * k * k) + np.maximum(m, 0.0) / k)
    return np.clip(m, 0.0, 1.0)


def rpm_to_mixer_controls(rpm, vehicle: VehicleParams, mix: np.ndarray, thr_mdl_fac: float = 0.0) -> list[float]:
    """``--output actuator``: the group-0 mixer input (roll, pitch, yaw, thrust) of PX4 v1.13 for four
    motor speeds [RPM] (eq. (3.48) order): their pulses (eq. (5.13)) as outputs ``x`` in [0, 1], then
    :func:`motor_outputs_to_mixer_controls`."""
    u = rpm_to_actuator_controls(rpm, vehicle)[:MOTOR_CHANNELS]
    x = (np.asarray(u) + 1.0) / 2.0
    return motor_outputs_to_mixer_controls(x, mix, thr_mdl_fac)


def hover_thrust_normalized(vehicle: VehicleParams) -> float:
    """Normalised thrust that holds the whole system (quadrotor + payload) in hover."""
    return thrust_N_to_normalized(vehicle.total_mass_kg * vehicle.gravity_m_s2, vehicle)

