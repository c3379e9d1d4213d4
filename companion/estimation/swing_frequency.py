"""The slung load's swing frequency and damping, estimated in flight (beyond the thesis).

Input shaping is only as good as the period ``T_d`` it is designed for (thesis
sec. 2.2.3; ZV degrades 51-fold for a 20 % wrong period, sec. 2.3.3). The thesis
takes ``T_d`` from a known cable length (eq. (2.56) / (3.20)). This module
estimates it from what the companion already has in flight: the payload's
position relative to the quadrotor (direct, from camera angles or from the
image) and the quadrotor's velocity.

Model (per horizontal NED axis, small angles)
---------------------------------------------
A pendulum of length ``L`` whose suspension point accelerates by ``a``
(the quadrotor's acceleration) obeys ``L thetaddot = -g theta - a`` (the
linearisation of eqs. (2.53)-(2.54) about the hanging position), with a
viscous term added for the damping the thesis's ``zeta_IS`` stands for::

    thetaddot = -omega^2 (sin theta + a cos theta / g) - 2 zeta omega thetadot,   omega^2 = g / L.   (E1)

(the planar pendulum of the exact gantry model, eqs. (2.53)-(2.54) before
their expansion; keeping ``sin theta`` makes the estimate the small-amplitude
frequency that eq. (2.56) and the shapers use, not the slower large-swing one)
``theta_n = atan2(r_n, r_d)``, ``theta_e = atan2(r_e, r_d)`` with ``r`` the
payload-minus-quadrotor position. (E1) is linear in ``p = [omega^2, 2 zeta omega]``.
For a rigid payload (eq. (2.76)) it fits the dominant (lower) mode.

Estimator
---------
The second derivative of a noisy angle is not differentiated numerically:
both sides of (E1) are passed through the same state-variable filter
``F(s) = lambda^3 / (s + lambda)^3`` (discretised exactly, zero-order hold),
which yields ``F theta``, ``s F theta``, ``s^2 F theta`` and ``F a`` (computed as
``s F v`` from the velocity). The filtered equation
``s^2 F theta = -omega^2 (F sin theta + (s F v) cos(F theta) / g) - c s F theta`` is solved by
recursive least squares with exponential forgetting, both axes sharing the
parameters; the first ``10 / lambda`` seconds after the filters start (or
restart after a gap) only settle the filters. The confidence measure is the estimate's relative standard
deviation from the RLS covariance scaled by the residual variance, together
with the swing excitation accumulated (in swing periods).

Pure math, no I/O. Frames NED, SI.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from companion.estimation.vehicle_time import CLOCK_RESET_S

__all__ = ["FrequencyEstimate", "SwingFrequencyEstimator"]


@dataclass(frozen=True)
class FrequencyEstimate:
    """The current swing-mode estimate.

    Attributes
    ----------
    frequency_hz : float
        Undamped natural frequency ``omega / (2 pi)`` [Hz].
    period_s : float
        Damped period ``T_d = 2 pi / (omega sqrt(1 - zeta^2))`` [s], eq. (2.4).
    damping_ratio : float
        ``zeta`` [-] (clipped to [0, 0.99]).
    cable_length_m : float
        Equivalent point-mass pendulum length ``g / omega^2`` [m], eq. (2.56).
    relative_std : float
        Estimated relative standard deviation of ``frequency_hz`` [-].
    excitation_periods : float
        Swing periods during which the swing was above the excitation threshold.
    confident : bool
        ``relative_std <= max_relative_std`` and ``excitation_periods >= min_periods``.
    samples : int
        Samples used.
    """

    frequency_hz: float
    period_s: float
    damping_ratio: float
    cable_length_m: float
    relative_std: float
    excitation_periods: float
    confident: bool
    samples: int


class SwingFrequencyEstimator:
    """Recursive least-squares estimate of the swing's natural frequency and damping, model (E1).

    Parameters
    ----------
    initial_period_s : float
        Prior ``T_d`` [s] (the configured or eq. (3.20) value); the estimate
        starts there and is not confident until the data says so.
    g : float
        Gravitational acceleration [m/s^2].
    filter_rad_s : float
        Bandwidth ``lambda`` of the state-variable filter [rad/s]; a few times
        the highest swing frequency expected (default 20 rad/s: 0.3 m cables swing at 5.3 rad/s).
    forgetting_time_s : float
        Time constant of the exponential forgetting [s].
    excitation_rad : float
        Swing angle above which a sample counts as excitation [rad].
    max_relative_std, min_periods : float
        Confidence thresholds (see :class:`FrequencyEstimate`).
    """

    def __init__(self, initial_period_s: float, g: float = 9.80, *, filter_rad_s: float = 20.0,
                 forgetting_time_s: float = 60.0, excitation_rad: float = math.radians(1.0),
                 max_relative_std: float = 0.01, min_periods: float = 1.0):
        for name, value in (("initial_period_s", initial_period_s), ("g", g), ("filter_rad_s", filter_rad_s),
                            ("forgetting_time_s", forgetting_time_s), ("excitation_rad", excitation_rad),
                            ("max_relative_std", max_relative_std)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        if not (math.isfinite(min_periods) and min_periods >= 0.0):
            raise ValueError(f"min_periods must be >= 0, got {min_periods!r}")
        self.g = float(g)
        self.initial_period_s = float(initial_period_s)
        self.filter_rad_s = float(filter_rad_s)
        self.forgetting_time_s = float(forgetting_time_s)
        self.excitation_rad = float(excitation_rad)
        self.max_relative_std = float(max_relative_std)
        self.min_periods = float(min_periods)
        lam = self.filter_rad_s
        # (s + lambda)^3 in controllable canonical form: x = [y, y', y''] of y = F(s) u
        self._a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-lam ** 3, -3.0 * lam ** 2, -3.0 * lam]])
        self._b = np.array([0.0, 0.0, lam ** 3])
        self._discrete: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        # the filter's start-up transient (t^2 e^{-lambda t}) is below 0.5 % after 10 / lambda
        self._warmup_s = 10.0 / self.filter_rad_s
        self.reset()

    def reset(self) -> None:
        """Forget all data; back to the prior."""
        w0 = 2.0 * math.pi / self.initial_period_s
        self._theta = np.array([w0 * w0, 0.0])          # [omega^2, 2 zeta omega]
        self._p = np.diag([1.0e3, 1.0e2])                 # weak prior
        self._x_theta = np.zeros((2, 3))                  # filter states of theta_n, theta_e
        self._x_sin = np.zeros((2, 3))                    # filter states of sin(theta_n), sin(theta_e)
        self._x_vel = np.zeros((2, 3))                    # filter states of v_n, v_e
        self._t_prev: float | None = None
        self._resid_ss = 0.0
        self._weight = 0.0
        self._excited_s = 0.0
        self._samples = 0
        self._primed = False
        self._since_prime_s = 0.0

    def _zoh(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        key = round(dt, 7)
        hit = self._discrete.get(key)
        if hit is None:
            from scipy.linalg import expm

            m = np.zeros((4, 4))
            m[:3, :3] = self._a * key
            m[:3, 3] = self._b * key
            e = expm(m)
            hit = (e[:3, :3].copy(), e[:3, 3].copy())
            if len(self._discrete) < 64:
                self._discrete[key] = hit
        return hit

    def update(self, t_s: float, payload_relative_position_m, quad_velocity_m_s) -> FrequencyEstimate:
        """Add one sample; returns the current estimate.

        Parameters
        ----------
        t_s : float
            Sample time [s], increasing (a repeated or older time is ignored; one more than
            ``vehicle_time.CLOCK_RESET_S`` older is the vehicle's clock reset: the filters restart from it,
            the parameters are kept, as after a long gap).
        payload_relative_position_m : (3,) array_like
            Payload minus quadrotor position, NED [m] (``r_d > 0``: hanging below).
        quad_velocity_m_s : (3,) array_like
            Quadrotor velocity, NED [m/s].

        A sample with a non-finite value, or with the payload not below the
        quadrotor, is skipped (the filters keep their state; dropouts are gaps).
        """
        r = np.asarray(payload_relative_position_m, dtype=float)
        v = np.asarray(quad_velocity_m_s, dtype=float)
        t = float(t_s)
        if (r.shape != (3,) or v.shape != (3,) or not np.all(np.isfinite(r)) or not np.all(np.isfinite(v))
                or not math.isfinite(t) or r[2] <= 0.0):
            return self.estimate()
        theta = np.array([math.atan2(r[0], r[2]), math.atan2(r[1], r[2])])
        if self._t_prev is None or not self._primed:
            self._prime(t, theta, v)
            return self.estimate()
        dt = t - self._t_prev
        # the vehicle's clock was reset (reboot), or a long gap: restart the filters, keep the parameters
        if dt < -CLOCK_RESET_S or dt > 0.5:
            self._prime(t, theta, v)
            return self.estimate()
        if not dt > 0.0:
            return self.estimate()
        self._t_prev = t
        self._filter(dt, theta, v)
        self._since_prime_s += dt
        if self._since_prime_s < self._warmup_s:
            # the filters started from a guessed (rest) state; their transient does not obey (E1)
            self._samples += 1
            return self.estimate()
        self._least_squares_step(dt)
        swing = float(np.hypot(*theta))
        if swing >= self.excitation_rad:
            self._excited_s += dt
        self._samples += 1
        return self.estimate()

    def _prime(self, t: float, theta: np.ndarray, v: np.ndarray) -> None:
        """Start the filters at steady state on this sample (no transient from zero; the DC gain of F is 1:
        ``x = [u, 0, 0]``); the parameters are kept."""
        self._x_theta[:, :] = 0.0
        self._x_theta[:, 0] = theta
        self._x_sin[:, :] = 0.0
        self._x_sin[:, 0] = np.sin(theta)
        self._x_vel[:, :] = 0.0
        self._x_vel[:, 0] = v[:2]
        self._t_prev = t
        self._primed = True
        self._since_prime_s = 0.0

    def _filter(self, dt: float, theta: np.ndarray, v: np.ndarray) -> None:
        """Advance the state-variable filters F(s) of theta, sin(theta) and v by ``dt`` (zero-order hold)."""
        ad, bd = self._zoh(dt)
        for i in range(2):
            self._x_theta[i] = ad @ self._x_theta[i] + bd * theta[i]
            self._x_sin[i] = ad @ self._x_sin[i] + bd * math.sin(theta[i])
            self._x_vel[i] = ad @ self._x_vel[i] + bd * v[i]

    def _least_squares_step(self, dt: float) -> None:
        """One recursive-least-squares step of the filtered (E1) on both axes, forgetting over ``dt``."""
        # states are [F u, s F u, s^2 F u]; F a = s F v
        f_theta = self._x_theta[:, 0]
        f_dtheta = self._x_theta[:, 1]
        f_ddtheta = self._x_theta[:, 2]
        f_sin = self._x_sin[:, 0]
        f_acc = self._x_vel[:, 1]
        rho = math.exp(-dt / self.forgetting_time_s)
        self._p /= rho
        self._resid_ss *= rho
        self._weight *= rho
        for i in range(2):
            phi = np.array([-(f_sin[i] + f_acc[i] * math.cos(f_theta[i]) / self.g), -f_dtheta[i]])
            y = f_ddtheta[i]
            err = y - float(phi @ self._theta)
            pphi = self._p @ phi
            gain = pphi / (1.0 + float(phi @ pphi))
            self._theta = self._theta + gain * err
            self._p = self._p - np.outer(gain, pphi)
            self._resid_ss += err * err
            self._weight += 1.0
        self._p = 0.5 * (self._p + self._p.T)

    def estimate(self) -> FrequencyEstimate:
        """The current estimate (the prior until data arrives)."""
        w2 = float(self._theta[0])
        c = float(self._theta[1])
        if not w2 > 0.0:
            w2 = (2.0 * math.pi / self.initial_period_s) ** 2
        omega = math.sqrt(w2)
        zeta = min(max(c / (2.0 * omega), 0.0), 0.99)
        if self._weight > 2.0:
            sigma2 = self._resid_ss / max(self._weight - 2.0, 1.0)
            var_w2 = max(float(self._p[0, 0]) * sigma2, 0.0)
            rel = 0.5 * math.sqrt(var_w2) / w2
        else:
            rel = math.inf
        periods = self._excited_s * omega / (2.0 * math.pi)
        confident = rel <= self.max_relative_std and periods >= self.min_periods
        return FrequencyEstimate(
            frequency_hz=omega / (2.0 * math.pi),
            period_s=2.0 * math.pi / (omega * math.sqrt(1.0 - zeta * zeta)),
            damping_ratio=zeta,
            cable_length_m=self.g / w2,
            relative_std=rel,
            excitation_periods=periods,
            confident=bool(confident),
            samples=self._samples,
        )
