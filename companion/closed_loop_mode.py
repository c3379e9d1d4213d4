"""The swing mode of the closed loop: the period and damping the reference actually excites
(beyond the thesis: its linear model of sec. 4.2.1 closed with the controller).

Input shaping (eqs. (2.1)-(2.12)) cancels a lightly damped second-order mode. The thesis designs the
shaper for the pendulum's own period (eq. (2.56) / (3.20)), but with the controller in the loop the
payload does not swing at that period: Controller C (and A, B, the MPC) feeds the swing back through
the quadrotor's motion, which moves the pole pair and damps it. This module predicts that pole pair
from the identified pendulum and the controller in use:

1. The plant: the thesis's linear model of the quadrotor with a slung load about hover (sec. 4.2.1,
   eqs. (4.10)-(4.19); ``companion.control.mpc_model.linearize``) with the *true* masses and the pendulum
   length ``l`` (eq. (3.20); from an in-flight period estimate ``l = g (T / 2 pi)^2``), discretised with
   a zero-order hold at the control rate (eq. (4.1)): ``x_{k+1} = A* x_k + B* u_k``, ``u`` the four motor
   thrusts.
2. The controller, linearised as it runs: the controller object itself (``make_controller``, the same
   gains, rate and model scale) evaluated at hover on measurements built from perturbed model states
   (central differences), its at-rest reference (eq. (3.33)): ``u_k = K x_{k-d}`` with ``d`` ticks of
   delay between the measurement and the command taking effect.
3. The closed loop ``x_{k+1} = (A* + B* K) x_k`` (augmented with the delay line): its eigenvalues
   ``z``, ``s = ln(z) / dt``; the swing mode is the complex pair whose eigenvector lies most in the
   cable direction ``c_hat`` (horizontal), near the pendulum's frequency. Its damped period
   ``T_d = 2 pi / Im(s)`` (eq. (2.4)) and damping ``zeta = -Re(s) / |s|`` are what a damped shaper
   (eqs. (2.7)-(2.12) with ``zeta``) is designed for.

The controller is treated as static between ticks (its integrators act on the altitude only and
its filters are reset for each evaluation), the pivot is the cable's mount on the quadrotor
(``r^q + R_IQ r_Q^{q1}``), and the model's rod runs from the mount (as
``model_params_from_vehicle(cable_origin="attachment")``).

Pure math, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.pendulum import point_mass_length

__all__ = ["ClosedLoopMode", "ClosedLoopPredictor", "closed_loop_mode", "vehicle_with_pendulum_length",
           "pendulum_length_from_period", "closed_loop_period_s",
           "closed_loop_period_for_flight"]

#: the model's state indices (eq. (4.17)): c_hat x, y and Omega x, y
_C, _OM = slice(12, 14), slice(15, 17)


@dataclass(frozen=True)
class ClosedLoopMode:
    """The closed loop's swing mode (module docstring).

    Attributes
    ----------
    period_s : damped period ``T_d`` [s] of the swing pole pair (eq. (2.4)).
    zeta : its damping ratio [-].
    pendulum_period_s : the open-loop (pendulum) period of the same linear model [s].
    controller : the controller linearised ("A".."E").
    rate_hz : control rate [Hz]; delay_ticks : measurement-to-command delay [ticks].
    poles : the continuous-time closed-loop pole (upper half plane) of the mode [1/s].
    """

    period_s: float
    zeta: float
    pendulum_period_s: float
    controller: str
    rate_hz: float
    delay_ticks: int
    pole: complex

    @property
    def ratio(self) -> float:
        """``T_d / T_pendulum``: below 1 when the closed loop swings faster than the pendulum."""
        return self.period_s / self.pendulum_period_s


def vehicle_with_pendulum_length(vehicle, pendulum_length_m: float):
    """``vehicle`` with the first cable's unstretched length changed so that eq. (3.20)'s ``l`` is the given one."""
    extra = float(pendulum_length_m) - vehicle.pendulum_length_m
    c = vehicle.cables[0]
    new = c.unstretched_length_m + extra
    if not new > 0:
        raise ValueError(f"pendulum_length_m = {pendulum_length_m!r} m is shorter than the payload's attachment")
    return vehicle.with_cable(0, unstretched_length_m=new)


def _measurement(x: np.ndarray, mount: np.ndarray, length_m: float):
    """The controller's ``Measurement`` of a model state."""
    from companion.control.interface import Measurement
    from companion.frames import euler_to_quat, euler_to_rotation

    r, v, eta, w, c, om = x[0:3], x[3:6], x[6:9], x[9:12], x[12:15], x[15:18]
    rot = euler_to_rotation(*eta)
    pivot = r + rot @ mount
    pivot_v = v + rot @ np.cross(w, mount)
    return Measurement(quad_position=r.copy(), quad_velocity=v.copy(), quad_quaternion=euler_to_quat(*eta),
                       quad_body_rate=w.copy(), payload_position=pivot + length_m * c,
                       payload_velocity=pivot_v + length_m * np.cross(om, c))


def _swing_pair(eig_z: np.ndarray, vecs: np.ndarray, dt: float, w_pend: float, n: int):
    """The pole (continuous) of the swing mode among the discrete eigenpairs (module docstring)."""
    best, best_score = None, -1.0
    for k, z in enumerate(eig_z):
        if z.imag <= 1e-12 or abs(z) == 0.0:
            continue
        s = np.log(z) / dt
        if not (0.4 * w_pend < abs(s) < 2.5 * w_pend):
            continue
        v = vecs[:n, k]
        share = float(np.sum(np.abs(v[_C]) ** 2) / max(np.sum(np.abs(v[:n]) ** 2), 1e-300))
        if share > best_score:
            best, best_score = s, share
    return best


def closed_loop_mode(vehicle, controller: str = "C", *, rate_hz: float = 100.0, model_scale: float = 0.9,
                     gains=None, pendulum_length_m: float | None = None, delay_ticks: int = 0,
                     controller_options=None, eps: float = 1e-5) -> ClosedLoopMode:
    """Predict the closed loop's swing mode (module docstring).

    Parameters
    ----------
    vehicle : companion.params.VehicleParams (the true one; its masses and mount).
    controller : "A", "B", "C" (ch. 3) or "D", "E" (the MPC, ch. 4).
    rate_hz : control rate [Hz].
    model_scale, gains, controller_options : as ``make_controller`` (the controller as flown).
    pendulum_length_m : the pendulum ``l`` of eq. (3.20) to predict for (e.g. from an estimated period);
        default the vehicle's. The controller is built for that pendulum too (its swing model).
    delay_ticks : ticks between the measurement and the command taking effect (0: ``slungload sim``).

    Returns
    -------
    ClosedLoopMode
    """
    from companion.control.factory import make_controller
    from companion.control.interface import Reference
    from companion.control.mpc_model import discretize_zoh, hover_point, linearize, model_params_from_vehicle

    veh = vehicle if pendulum_length_m is None else vehicle_with_pendulum_length(vehicle, pendulum_length_m)
    length = veh.pendulum_length_m
    g = veh.gravity_m_s2
    dt = 1.0 / float(rate_hz)
    p = model_params_from_vehicle(veh, model_scale=1.0)          # the true plant, rod from the mount
    a_c, b_c = linearize(p)
    ad, bd = discretize_zoh(a_c, b_c, dt)
    opts = dict(controller_options or {})
    key = str(controller).strip().upper()
    if key in ("A", "B", "C"):
        opts.setdefault("compiled", False)
    ctrl = make_controller(key, veh, model_scale=model_scale, rate_hz=rate_hz, gains=gains, **opts)
    x_eq, u_eq = hover_point(p)
    r0 = np.array([0.0, 0.0, -10.0])
    x_eq[0:3] = r0
    mount = np.asarray(veh.cables[0].quad_attachment_m, dtype=float)
    ref = Reference.hold(r0)

    def thrusts(x):
        ctrl.reset(0.0, None, None)
        out = ctrl.update(0.0, _measurement(x, mount, length), ref)
        return np.asarray(out.motor_thrust_N, dtype=float)

    n = x_eq.size
    k_gain = np.empty((4, n))
    for j in range(n):
        dx = np.zeros(n)
        dx[j] = eps
        k_gain[:, j] = (thrusts(x_eq + dx) - thrusts(x_eq - dx)) / (2.0 * eps)
    d = int(delay_ticks)
    if d < 0:
        raise ValueError(f"delay_ticks must be >= 0, got {delay_ticks!r}")
    # augmented state [x_k, x_{k-1}, ..., x_{k-d}]: u_k = K x_{k-d}
    m = n * (d + 1)
    big = np.zeros((m, m))
    big[:n, :n] = ad
    big[:n, d * n:(d + 1) * n] += bd @ k_gain
    for i in range(d):
        big[(i + 1) * n:(i + 2) * n, i * n:(i + 1) * n] = np.eye(n)
    z, vecs = np.linalg.eig(big)
    w_pend = math.sqrt(g / length)                   # eq. (2.56) of the model's rod
    s = _swing_pair(z, vecs, dt, w_pend, n)
    if s is None:
        raise ValueError(f"controller {key}: no swing pole pair found near {w_pend:.3g} rad/s")
    # the open loop's pendulum pole of the same model (attitude held: the plant alone is unstable otherwise)
    za, va = np.linalg.eig(ad)
    s_open = _swing_pair(za, va, dt, w_pend, n)
    t_open = 2.0 * math.pi / s_open.imag if s_open is not None else 2.0 * math.pi / w_pend
    return ClosedLoopMode(period_s=2.0 * math.pi / s.imag, zeta=float(-s.real / abs(s)),
                          pendulum_period_s=float(t_open), controller=key, rate_hz=float(rate_hz),
                          delay_ticks=d, pole=complex(s))


def pendulum_length_from_period(period_s: float, g: float) -> float:
    """``l = g (T / 2 pi)^2`` (eq. (2.56) inverted): the pendulum of an estimated period."""
    return point_mass_length(period_s, g)


class ClosedLoopPredictor:
    """The closed-loop swing mode as a function of the pendulum's period, for one controller as flown.

    :func:`closed_loop_mode` is evaluated before flight on a grid of pendulum lengths around the
    prior (``spread`` = 0.5 ... 2 times it, geometric); in flight :meth:`mode` interpolates the
    table at the estimated pendulum period (``l = g (T / 2 pi)^2``, eq. (2.56)) in microseconds,
    so the control loop never waits for a linearisation.

    Parameters
    ----------
    vehicle : the true vehicle (masses, mount; its pendulum is the prior).
    controller, rate_hz, model_scale, gains, delay_ticks, controller_options : as :func:`closed_loop_mode`.
    n_points : grid size.
    """

    def __init__(self, vehicle, controller: str = "C", *, rate_hz: float = 100.0, model_scale: float = 0.9,
                 gains=None, delay_ticks: int = 0, controller_options=None, n_points: int = 9,
                 spread: tuple[float, float] = (0.5, 2.0)):
        g = vehicle.gravity_m_s2
        mount_below = vehicle.pendulum_length_m
        lo, hi = spread
        lengths = mount_below * np.geomspace(lo, hi, int(n_points))
        periods, modes, damping = [], [], []
        for length in lengths:
            try:
                m = closed_loop_mode(vehicle, controller, rate_hz=rate_hz, model_scale=model_scale, gains=gains,
                                     pendulum_length_m=float(length), delay_ticks=delay_ticks,
                                     controller_options=controller_options)
            except ValueError:
                continue                                  # no swing pair (or a cable too short to build)
            periods.append(2.0 * math.pi * math.sqrt(length / g))     # eq. (2.56) of that pendulum
            modes.append(m.period_s)
            damping.append(m.zeta)
        if len(periods) < 2:
            raise ValueError(f"controller {controller}: the closed-loop swing mode could not be predicted")
        self.controller = str(controller).upper()
        self.pendulum_periods_s = np.array(periods)
        self.mode_periods_s = np.array(modes)
        self.mode_damping = np.array(damping)

    def mode(self, pendulum_period_s: float) -> tuple[float, float]:
        """``(T_d, zeta)`` of the closed-loop swing mode for a pendulum of this period (linear interpolation,
        clamped to the grid)."""
        t = float(pendulum_period_s)
        return (float(np.interp(t, self.pendulum_periods_s, self.mode_periods_s)),
                float(np.interp(t, self.pendulum_periods_s, self.mode_damping)))

    def shaper_period_s(self, pendulum_period_s: float) -> float:
        """The period to shape for: the closed-loop mode's damped period ``T_d`` (its damping is not used:
        measured in docs/shaping_trajectory.md, the damped ZV of the closed loop's zeta leaves more swing,
        the reference-to-swing path of Controller C keeps the undamped swing prediction of eqs. (3.28)-(3.33))."""
        return self.mode(pendulum_period_s)[0]


def predictor_for_flight(config) -> "ClosedLoopPredictor | None":
    """The closed-loop predictor for a ``fly``/``hitl`` flight (``FlightConfig``): the companion's controller as
    configured when it closes the loop (``--output attitude`` / ``actuator`` / ``motors``); None at
    ``--output setpoint`` (PX4's cascade is the controller, not linearised here: adaptive shaping then aims at
    the pendulum), and None when the controller's loop has no swing pole pair to predict."""
    if getattr(config, "output", None) not in ("attitude", "actuator", "motors"):
        return None
    try:
        return ClosedLoopPredictor(config.vehicle, config.controller, rate_hz=config.rate_hz,
                                   model_scale=config.model_scale, gains=config.gains)
    except ValueError:
        return None


def closed_loop_period_s(vehicle, controller: str, pendulum_period_s: float, *, rate_hz: float = 100.0,
                         model_scale: float = 0.9, gains=None) -> float | None:
    """The damped period ``T_d`` [s] of the closed loop's swing mode with ``controller`` for a pendulum of
    ``pendulum_period_s`` (the single point :class:`ClosedLoopPredictor` would tabulate: one linearisation, about
    10 ms after the first); None when the loop has no swing pole pair."""
    try:
        return closed_loop_mode(vehicle, str(controller).upper(), rate_hz=rate_hz, model_scale=model_scale,
                                gains=gains, pendulum_length_m=pendulum_length_from_period(
                                    float(pendulum_period_s), vehicle.gravity_m_s2)).period_s
    except ValueError:
        return None


def closed_loop_period_for_flight(config, pendulum_period_s: float | None = None) -> float | None:
    """:func:`closed_loop_period_s` for a ``fly``/``hitl`` flight (``FlightConfig``), the pendulum by default the
    vehicle's (eq. (3.20)); None where :func:`predictor_for_flight` is None (``--output setpoint``: PX4's
    cascade is the controller)."""
    if getattr(config, "output", None) not in ("attitude", "actuator", "motors"):
        return None
    vehicle = config.vehicle
    period = vehicle.swing_period_s if pendulum_period_s is None else pendulum_period_s
    return closed_loop_period_s(vehicle, config.controller, period, rate_hz=config.rate_hz,
                                model_scale=config.model_scale, gains=config.gains)
