"""Payload state from the camera with a Kalman filter on the pendulum model (beyond thesis sec. 5.3).

The thesis estimates the payload's velocity by a low-pass-filtered finite
difference (eq. (5.10)) and names a state estimator fusing the vehicle's own
state with the camera as the better way (sec. 5.3, citing an EKF in its ref.
[37]). This is that estimator, linear and small:

State. ``d = r^p - r^{q1}``, the payload's centre of mass relative to the cable
mount point ``q1``, resolved in ``F_I`` (NED), and its rate ``d_dot``; one
independent filter per axis.

Model. Horizontal axes (N, E): the point-mass pendulum of eq. (3.20) hanging
from the accelerating mount point, linearised about the vertical,
``d_ddot = -(g_eff / l) d - a^{q1}``, with ``g_eff = g - a^{q1}_D`` and ``l``
the mount-to-payload distance (``taut_cable_length_m``); ``a^{q1}`` is the
mount point's acceleration, taken from the finite difference of the mount
point's velocity ``v^{q1} = v^q + R_IQ (omega^Q x r_Q^{q1})`` (the vehicle's
own estimate, as eq. (5.9) uses it). The transition over ``dt`` with ``a``
held is the exact harmonic-oscillator solution around ``d_eq = -a / omega^2``.
Vertical axis (D): constant velocity (the cable is stiff; this axis carries
the stretch that a marker's 3-D pose measures). Process noise: white
acceleration of density ``accel_noise_m2_s3`` on each axis.

Measurement. ``d = R_IQ (r_Q^{cq1} + R_QC r_C^{pc})`` (eqs. (5.2), (5.8)) from
either camera path: tan angles with the depth of eqs. (5.5)-(5.7), or the
marker's full 3-D position. ``H = [1, 0]`` per axis, variance
``measurement_std_m^2``.

Output. At any time ``t`` the posterior at the last camera sample is
predicted to ``t`` (so camera latency and short gaps are predicted through),
and ``r^p = r^{q1} + d``, ``v^p = v^{q1} + d_dot``. After ``max_stale_s``
without a sample :meth:`estimate` returns None (dropout; the caller falls back
as with the thesis estimator).

Pure math: no I/O, no clocks.
"""
from __future__ import annotations

import math

import numpy as np

from companion.estimation.geometry import camera_rotation, solve_depth, taut_cable_length_m
from companion.frames import quat_to_rotation, skew
from companion.params import VehicleParams


def pendulum_transition(omega_rad_s: float, dt_s: float) -> np.ndarray:
    """``F`` of ``d_ddot = -omega^2 d`` over ``dt``: ``[[cos, sin / omega], [-omega sin, cos]]``."""
    if omega_rad_s <= 0.0:
        return np.array([[1.0, dt_s], [0.0, 1.0]])
    c, s = math.cos(omega_rad_s * dt_s), math.sin(omega_rad_s * dt_s)
    return np.array([[c, s / omega_rad_s], [-omega_rad_s * s, c]])


def white_accel_noise(q: float, dt_s: float) -> np.ndarray:
    """Process noise of white acceleration with density ``q`` over ``dt``."""
    return q * np.array([[dt_s ** 3 / 3.0, dt_s ** 2 / 2.0], [dt_s ** 2 / 2.0, dt_s]])


class PendulumKalmanEstimator:
    """Kalman filter on the pendulum model; same interface as ``CameraPayloadEstimator``.

    Parameters
    ----------
    vehicle : VehicleParams
        Camera geometry, cable mount ``r_Q^{q1}``, gravity, cable (for ``l``).
    accel_noise_m2_s3 : float
        Density of the white acceleration process noise on the horizontal axes [m^2/s^3].
    vertical_accel_noise_m2_s3 : float
        The same on the vertical axis (the stiff cable: small).
    measurement_std_m : float
        Standard deviation of the camera's ``d`` per axis [m].
    max_stale_s : float
        Prediction horizon [s]; beyond it :meth:`estimate` returns None.
    cable_length_m : float, optional
        ``l`` [m]; default :func:`taut_cable_length_m`.
    accel_filter_tau_s : float
        Time constant of the low-pass filter on the mount point's acceleration [s].
    """

    def __init__(self, vehicle: VehicleParams, accel_noise_m2_s3: float = 0.3, measurement_std_m: float = 0.004,
                 max_stale_s: float = 0.5, cable_length_m: float | None = None, accel_filter_tau_s: float = 0.02,
                 vertical_accel_noise_m2_s3: float = 0.02):
        for name, v in (("accel_noise_m2_s3", accel_noise_m2_s3), ("measurement_std_m", measurement_std_m),
                        ("max_stale_s", max_stale_s), ("vertical_accel_noise_m2_s3", vertical_accel_noise_m2_s3)):
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} must be > 0, got {v!r}")
        if not (accel_filter_tau_s >= 0 and math.isfinite(accel_filter_tau_s)):
            raise ValueError(f"accel_filter_tau_s must be >= 0, got {accel_filter_tau_s!r}")
        self.vehicle = vehicle
        self.cable_length_m = float(cable_length_m) if cable_length_m is not None else taut_cable_length_m(vehicle)
        self.offset_m = np.asarray(vehicle.camera.offset_from_attachment_m, dtype=float)   # r_Q^{cq1}
        self.mount_m = np.asarray(vehicle.cables[0].quad_attachment_m, dtype=float)       # r_Q^{q1}
        self.yaw_rad = float(vehicle.camera.yaw_rad)
        self.r_qc = camera_rotation(self.yaw_rad)
        self.g = float(vehicle.gravity_m_s2)
        self.q = float(accel_noise_m2_s3)
        self.q_vertical = float(vertical_accel_noise_m2_s3)
        self.r_var = float(measurement_std_m) ** 2
        self.max_stale_s = float(max_stale_s)
        self.accel_tau_s = float(accel_filter_tau_s)
        self.reset()

    def reset(self) -> None:
        """Forget all samples."""
        self.last_sample_t_s: float | None = None
        self.x = np.zeros((3, 2))                     # per axis (N, E, D): [d, d_dot]
        self.P = np.zeros((3, 2, 2))
        self._mount_prev: tuple[float, np.ndarray] | None = None
        self.mount_accel = np.zeros(3)                # a^{q1}, NED [m/s^2]
        self.samples = 0
        self.r_pq1_Q: np.ndarray | None = None        # last measured r_Q^{pq1} (for the caller's logs)

    # -- mount point ---------------------------------------------------------------
    def _mount(self, t_s, quad_position, quad_velocity, quad_quaternion, quad_body_rate):
        r_iq = quat_to_rotation(np.asarray(quad_quaternion, dtype=float))
        r_q1 = np.asarray(quad_position, dtype=float) + r_iq @ self.mount_m
        v_q1 = np.asarray(quad_velocity, dtype=float) + r_iq @ (skew(np.asarray(quad_body_rate, dtype=float))
                                                                @ self.mount_m)
        if self._mount_prev is not None:
            t0, v0 = self._mount_prev
            dt = t_s - t0
            if dt > 1e-6:
                raw = (v_q1 - v0) / dt
                alpha = 1.0 if self.accel_tau_s == 0.0 else 1.0 - math.exp(-dt / self.accel_tau_s)
                self.mount_accel = self.mount_accel + alpha * (raw - self.mount_accel)
                self._mount_prev = (t_s, v_q1)
        else:
            self._mount_prev = (t_s, v_q1)
        return r_iq, r_q1, v_q1

    # -- model ---------------------------------------------------------------------------
    def _predict(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(x, P)`` predicted ``dt`` ahead of the last sample (does not change the filter)."""
        a = self.mount_accel
        g_eff = max(self.g - a[2], 0.1 * self.g)
        omega = math.sqrt(g_eff / self.cable_length_m)
        x = self.x.copy()
        P = self.P.copy()
        F_h = pendulum_transition(omega, dt)
        F_v = pendulum_transition(0.0, dt)
        Q_h = white_accel_noise(self.q, dt)
        Q_v = white_accel_noise(self.q_vertical, dt)
        for i in range(3):
            if i < 2:
                d_eq = np.array([-a[i] / omega ** 2, 0.0])
                x[i] = d_eq + F_h @ (x[i] - d_eq)
                F, Q = F_h, Q_h
            else:
                x[i] = F_v @ x[i]
                F, Q = F_v, Q_v
            P[i] = F @ P[i] @ F.T + Q
        return x, P

    def _output(self, x, r_q1, v_q1):
        return r_q1 + x[:, 0], v_q1 + x[:, 1]

    # -- samples -------------------------------------------------------------------
    def update(self, t_s: float, tan_x: float, tan_y: float, quad_position, quad_velocity, quad_quaternion,
               quad_body_rate) -> tuple[np.ndarray, np.ndarray]:
        """A camera sample as tan angles; the depth from the taut cable, eqs. (5.5)-(5.7)."""
        if not (math.isfinite(tan_x) and math.isfinite(tan_y) and math.isfinite(t_s)):
            raise ValueError(f"camera sample must be finite, got t={t_s!r}, tan=({tan_x!r}, {tan_y!r})")
        delta = solve_depth(tan_x, tan_y, self.offset_m, self.yaw_rad, self.cable_length_m)
        return self.update_relative(t_s, delta * np.array([tan_x, tan_y, 1.0]), quad_position, quad_velocity,
                                    quad_quaternion, quad_body_rate)

    def update_relative(self, t_s: float, r_pc, quad_position, quad_velocity, quad_quaternion,
                        quad_body_rate) -> tuple[np.ndarray, np.ndarray]:
        """A camera sample as ``r_C^{pc}`` [m]; returns the payload ``(r^p, v^p)`` at ``t_s``."""
        r_pc = np.asarray(r_pc, dtype=float).reshape(3)
        if not (np.all(np.isfinite(r_pc)) and math.isfinite(t_s)):
            raise ValueError(f"camera sample must be finite, got t={t_s!r}, r_pc={r_pc!r}")
        if self.last_sample_t_s is not None and t_s < self.last_sample_t_s:
            raise ValueError(f"camera sample time went backwards: {t_s} < {self.last_sample_t_s}")
        r_iq, r_q1, v_q1 = self._mount(t_s, quad_position, quad_velocity, quad_quaternion, quad_body_rate)
        r_pq1 = self.offset_m + self.r_qc @ r_pc                                  # eq. (5.2)
        d = r_iq @ r_pq1                                                          # eq. (5.8) less r^{q1}
        if self.last_sample_t_s is None or self.age_s(t_s) > self.max_stale_s:
            # (re)start: position from the camera, rate unknown (a swing of ~1 m/s)
            self.x = np.column_stack([d, np.zeros(3)])
            self.P = np.array([np.diag([self.r_var, 1.0])] * 3)
        else:
            self.x, self.P = self._predict(t_s - self.last_sample_t_s)
            for i in range(3):
                s = self.P[i, 0, 0] + self.r_var
                k = self.P[i, :, 0] / s
                self.x[i] = self.x[i] + k * (d[i] - self.x[i, 0])
                self.P[i] = self.P[i] - np.outer(k, self.P[i, 0, :])
        self.last_sample_t_s = float(t_s)
        self.samples += 1
        self.r_pq1_Q = r_pq1
        return self._output(self.x, r_q1, v_q1)

    def age_s(self, t_s: float) -> float:
        """Time since the last camera sample [s] (inf if none yet)."""
        return math.inf if self.last_sample_t_s is None else t_s - self.last_sample_t_s

    def estimate(self, t_s: float, quad_position, quad_velocity, quad_quaternion,
                 quad_body_rate) -> tuple[np.ndarray, np.ndarray] | None:
        """Payload ``(r^p, v^p)`` at ``t_s``, predicted from the last sample; None once stale."""
        _, r_q1, v_q1 = self._mount(t_s, quad_position, quad_velocity, quad_quaternion, quad_body_rate)
        if self.last_sample_t_s is None or self.age_s(t_s) > self.max_stale_s:
            return None
        x, _ = self._predict(max(0.0, t_s - self.last_sample_t_s))
        return self._output(x, r_q1, v_q1)
