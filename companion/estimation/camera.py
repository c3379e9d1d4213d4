"""Payload position and velocity from the downward camera, thesis sec. 5.3, eqs. (5.1)-(5.10).

The camera reports ``(tan theta_x, tan theta_y)`` of the payload in its frame
``F_C``; the depth ``delta`` along the optical axis is not measured but solved
from the known cable length (eqs. (5.5)-(5.7)), assuming a taut cable and a
point-mass payload. The inertial payload position follows from the quadrotor's
own pose (eq. (5.8)); its velocity from a low-pass-filtered finite difference
of successive camera positions plus the rigid-body terms of the quadrotor
(eqs. (5.9)-(5.10)).

Cable length used
-----------------
Eq. (5.5) asks for ``||r^{pq1}|| = l`` with ``l`` from eq. (3.20),
``l = l_1^0 + ||r_P^{p1}||``. The thesis's cable is elastic (eq. (3.9)) and
stretches by ``m^p g / k_1`` under the hanging payload (0.62 mm for Table 3.1),
so this estimator uses the static taut length
``l = l_1^0 + m^p g / k_1 + ||r_P^{p1}||`` by default; pass ``cable_length_m``
to override. The residual error is the cable's extra stretch under dynamic
tension (sub-millimetre for the Pelican).

Pure math: no I/O, no clocks; times are given by the caller.
"""
from __future__ import annotations

import math

import numpy as np

from companion.estimation import vehicle_time
from companion.estimation.geometry import camera_rotation, solve_depth, taut_cable_length_m
from companion.frames import quat_to_rotation, skew
from companion.params import VehicleParams


class CameraPayloadEstimator:
    """Payload state from camera tan-angles and the quadrotor's state, eqs. (5.1)-(5.10).

    Parameters
    ----------
    vehicle : VehicleParams
        Camera geometry (``camera.offset_from_attachment_m`` = ``r_Q^{cq1}``,
        ``camera.yaw_rad`` = ``phi_c``) and cable (``cables[0]``: mount
        ``r_Q^{q1}``, lengths for ``l``).
    velocity_filter_tau_s : float
        Time constant of the first-order low-pass filter on the finite
        difference of eq. (5.10) [s]; the thesis uses 0.125 s.
    max_stale_s : float
        Age of the last camera sample [s] after which :meth:`estimate`
        returns None (the caller falls back to the swing-free reference).
    cable_length_m : float, optional
        ``l`` of eq. (5.5) [m]; default :func:`taut_cable_length_m`.

    Notes
    -----
    The filter is the exact zero-order-hold discretisation of
    ``tau y' = x - y`` over the (possibly irregular) sample interval,
    ``y += (1 - exp(-dt / tau)) (x - y)``. It is initialised with the first
    finite difference (two camera samples are needed before the velocity term
    is non-zero); before that the relative velocity is taken as zero.
    """

    def __init__(self, vehicle: VehicleParams, velocity_filter_tau_s: float = 0.125,
                 max_stale_s: float = 0.5, cable_length_m: float | None = None):
        if not (velocity_filter_tau_s >= 0 and math.isfinite(velocity_filter_tau_s)):
            raise ValueError(f"velocity_filter_tau_s must be >= 0, got {velocity_filter_tau_s!r}")
        if not (max_stale_s > 0 and math.isfinite(max_stale_s)):
            raise ValueError(f"max_stale_s must be > 0, got {max_stale_s!r}")
        self.vehicle = vehicle
        self.cable_length_m = float(cable_length_m) if cable_length_m is not None else taut_cable_length_m(vehicle)
        self.offset_m = np.asarray(vehicle.camera.offset_from_attachment_m, dtype=float)   # r_Q^{cq1}
        self.mount_m = np.asarray(vehicle.cables[0].quad_attachment_m, dtype=float)       # r_Q^{q1}
        if not np.linalg.norm(self.offset_m) < self.cable_length_m:
            raise ValueError("vehicle [camera] offset_from_attachment_m must lie inside the cable "
                             f"length ({np.linalg.norm(self.offset_m):.3f} m >= l = {self.cable_length_m:.3f} m)")
        self.yaw_rad = float(vehicle.camera.yaw_rad)
        self.r_qc = camera_rotation(self.yaw_rad)
        self.tau_s = float(velocity_filter_tau_s)
        self.max_stale_s = float(max_stale_s)
        self.reset()

    def reset(self) -> None:
        """Forget all camera samples."""
        self.last_sample_t_s: float | None = None
        self._r_pc_prev: np.ndarray | None = None
        self.r_pq1_Q: np.ndarray | None = None          # r_Q^{pq1}, eq. (5.4)
        self.r_pq1_dot_Q: np.ndarray = np.zeros(3)      # filtered r_Q^{pq1} rate, eq. (5.10)
        self._rate_initialised = False
        self.samples = 0

    # -- geometry ------------------------------------------------------------
    def relative_position(self, tan_x: float, tan_y: float) -> tuple[np.ndarray, np.ndarray]:
        """``(r_C^{pc}, r_Q^{pq1})`` [m] of a camera sample, eqs. (5.2), (5.4), (5.7)."""
        delta = solve_depth(tan_x, tan_y, self.offset_m, self.yaw_rad, self.cable_length_m)
        r_pc = delta * np.array([tan_x, tan_y, 1.0])
        return r_pc, self.offset_m + self.r_qc @ r_pc

    def _inertial(self, quad_position, quad_velocity, quad_quaternion, quad_body_rate):
        r_iq = quat_to_rotation(np.asarray(quad_quaternion, dtype=float))
        arm = self.mount_m + self.r_pq1_Q
        pos = np.asarray(quad_position, dtype=float) + r_iq @ arm                              # eq. (5.8)
        vel = (np.asarray(quad_velocity, dtype=float) + r_iq @ self.r_pq1_dot_Q
               + r_iq @ (skew(np.asarray(quad_body_rate, dtype=float)) @ arm))                  # eq. (5.9)
        return pos, vel

    # -- samples -------------------------------------------------------------
    def update(self, t_s: float, tan_x: float, tan_y: float, quad_position, quad_velocity,
               quad_quaternion, quad_body_rate) -> tuple[np.ndarray, np.ndarray]:
        """Take one camera sample and return the payload ``(r^p, v^p)`` [m, m/s], NED.

        Parameters
        ----------
        t_s : float
            Time the camera frame was taken [s]; must not decrease.
        tan_x, tan_y : float
            ``tan theta_x``, ``tan theta_y`` of the payload in ``F_C``.
        quad_position, quad_velocity : array (3,)
            ``r^q`` [m], ``v^q`` [m/s], NED.
        quad_quaternion : array (4,)
            Body-to-NED ``q^Q`` (w, x, y, z).
        quad_body_rate : array (3,)
            ``omega^Q`` [rad/s] in ``F_Q``.
        """
        if not (math.isfinite(tan_x) and math.isfinite(tan_y) and math.isfinite(t_s)):
            raise ValueError(f"camera sample must be finite, got t={t_s!r}, tan=({tan_x!r}, {tan_y!r})")
        r_pc, _ = self.relative_position(tan_x, tan_y)
        return self.update_relative(t_s, r_pc, quad_position, quad_velocity, quad_quaternion, quad_body_rate)

    def update_relative(self, t_s: float, r_pc, quad_position, quad_velocity, quad_quaternion,
                        quad_body_rate) -> tuple[np.ndarray, np.ndarray]:
        """Take one camera sample given as ``r_C^{pc}`` [m] (the payload in ``F_C``, e.g. from a
        marker's pose) and return the payload ``(r^p, v^p)``: eqs. (5.2), (5.8)-(5.10) without the
        depth solve of (5.5)-(5.7)."""
        r_pc = np.asarray(r_pc, dtype=float).reshape(3)
        if not (np.all(np.isfinite(r_pc)) and math.isfinite(t_s)):
            raise ValueError(f"camera sample must be finite, got t={t_s!r}, r_pc={r_pc!r}")
        if self.last_sample_t_s is not None and t_s < self.last_sample_t_s:
            raise ValueError(f"camera sample time went backwards: {t_s} < {self.last_sample_t_s}")
        r_pq1 = self.offset_m + self.r_qc @ r_pc                                                # eq. (5.2)
        if self._r_pc_prev is not None and self.last_sample_t_s is not None:
            dt = t_s - self.last_sample_t_s
            if dt > 0.0:
                raw = self.r_qc @ ((r_pc - self._r_pc_prev) / dt)                              # eq. (5.10)
                if not self._rate_initialised or self.tau_s == 0.0:
                    self.r_pq1_dot_Q = raw
                    self._rate_initialised = True
                else:
                    alpha = 1.0 - math.exp(-dt / self.tau_s)
                    self.r_pq1_dot_Q = self.r_pq1_dot_Q + alpha * (raw - self.r_pq1_dot_Q)
        self._r_pc_prev = r_pc
        self.r_pq1_Q = r_pq1
        self.last_sample_t_s = float(t_s)
        self.samples += 1
        return self._inertial(quad_position, quad_velocity, quad_quaternion, quad_body_rate)

    def age_s(self, t_s: float) -> float:
        """Time since the last camera sample [s] (inf if none yet)."""
        return math.inf if self.last_sample_t_s is None else t_s - self.last_sample_t_s

    def estimate(self, t_s: float, quad_position, quad_velocity, quad_quaternion,
                 quad_body_rate) -> tuple[np.ndarray, np.ndarray] | None:
        """Payload ``(r^p, v^p)`` between camera samples, or None if stale.

        The last relative estimate (``r_Q^{pq1}`` and its filtered rate) is
        held and combined with the current quadrotor state through eqs. (5.8)
        and (5.9). Returns None before the first sample and once the last
        sample is older than ``max_stale_s``.
        """
        if self.r_pq1_Q is None or self.age_s(t_s) > self.max_stale_s:
            return None
        return self._inertial(quad_position, quad_velocity, quad_quaternion, quad_body_rate)


def swing_free_payload(quad_position, quad_velocity, cable_length_m: float, controller_output=None,
                       reference=None) -> tuple[np.ndarray, np.ndarray]:
    """Payload state that makes the Oscillation Controller's feedback zero (Controller A behaviour).

    Used when the camera has lost the payload for longer than ``max_stale_s``:
    with ``c = c^d`` and ``c_dot = c_dot^d`` in eqs. (3.22)-(3.27) both error
    terms vanish, so ``f^oscil = 0``. The desired cable vector is taken from
    the controller's last swing prediction (``payload_ref_position`` /
    ``payload_ref_velocity`` in its output, eqs. (3.29)-(3.33)) relative to the
    reference quadrotor state; without those it is the hanging cable of
    eq. (3.33), ``[0, 0, l]`` with no relative velocity.

    Parameters
    ----------
    quad_position, quad_velocity : array (3,)
        Measured ``r^q`` [m], ``v^q`` [m/s].
    cable_length_m : float
        ``l`` [m].
    controller_output : companion.control.interface.ControlOutput, optional
        The controller's previous output.
    reference : TrajectorySample-like, optional
        The reference (``position``, ``velocity``) the output was computed for.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        ``(r^p, v^p)`` [m, m/s].
    """
    r_q = np.asarray(quad_position, dtype=float)
    v_q = np.asarray(quad_velocity, dtype=float)
    c = np.array([0.0, 0.0, cable_length_m])
    c_dot = np.zeros(3)
    if controller_output is not None and reference is not None:
        cd = np.asarray(controller_output.payload_ref_position, dtype=float) - np.asarray(reference.position, dtype=float)
        cdd = np.asarray(controller_output.payload_ref_velocity, dtype=float) - np.asarray(reference.velocity, dtype=float)
        if np.all(np.isfinite(cd)) and np.all(np.isfinite(cdd)) and np.linalg.norm(cd) > 0:
            c, c_dot = cd, cdd
    return r_q + c, v_q + c_dot


class CameraPayloadSource:
    """Camera estimator plus the stale-data policy; the same object in ``sim`` and ``fly``/``hitl``.

    Feed camera samples with :meth:`camera_sample` (eqs. (5.1)-(5.10)); ask for
    the controller's payload measurement with :meth:`measurement`. While the
    last sample is at most ``max_stale_s`` old the held estimate is used
    (:meth:`CameraPayloadEstimator.estimate`); after that
    :func:`swing_free_payload` is returned, which turns Controller C into
    Controller A until the camera sees the payload again. Transitions are
    recorded in ``events`` as ``(t_s, "lost" | "regained")`` for the caller to
    report (this class does no I/O).
    """

    #: a camera sample stamped more than this after the vehicle's latest time is from the future [s]
    #: (rejected and counted: accepted, its age would stay negative and freeze the estimate); the
    #: telemetry's rule (``companion.estimation.vehicle_time``)
    MAX_AHEAD_S = vehicle_time.MAX_AHEAD_S
    #: the vehicle's clock going back by more than this is a reset (reboot, simulator restart) [s]:
    #: the estimator starts afresh. The tick time given to :meth:`measurement` is the link's checked
    #: clock (``VehicleLink.timeline``), which goes back only on a reset it confirmed
    CLOCK_RESET_S = vehicle_time.CLOCK_RESET_S

    #: estimators: the thesis's finite difference + low-pass filter (eqs. (5.9)-(5.10)) or the
    #: Kalman filter on the pendulum model (``companion.estimation.kalman``)
    ESTIMATORS = ("thesis", "kalman")

    def __init__(self, vehicle: VehicleParams, velocity_filter_tau_s: float = 0.125, max_stale_s: float = 0.5,
                 cable_length_m: float | None = None, estimator: str = "thesis", **kalman_options):
        if estimator == "thesis":
            if kalman_options:
                raise ValueError(f"options {sorted(kalman_options)} apply to the kalman estimator only")
            self.estimator = CameraPayloadEstimator(vehicle, velocity_filter_tau_s, max_stale_s, cable_length_m)
        elif estimator == "kalman":
            from companion.estimation.kalman import PendulumKalmanEstimator
            self.estimator = PendulumKalmanEstimator(vehicle, max_stale_s=max_stale_s, cable_length_m=cable_length_m,
                                                     **kalman_options)
        else:
            raise ValueError(f"estimator must be one of {self.ESTIMATORS}, got {estimator!r}")
        self.estimator_name = estimator
        self.fallback = False
        self.fallback_ticks = 0
        self.ticks = 0
        self.events: list[tuple[float, str]] = []
        #: the vehicle's latest time seen (:meth:`measurement`), samples from the future, clock resets
        self.vehicle_t_s: float | None = None
        self.future_rejected = 0
        self.clock_resets = 0

    def accept_time(self, t_s: float) -> bool:
        """False (counted in ``future_rejected``) for a sample stamped more than :data:`MAX_AHEAD_S` after
        the vehicle's latest time; True otherwise (before the first tick every finite time is taken)."""
        if self.vehicle_t_s is not None and math.isfinite(t_s) and t_s > self.vehicle_t_s + self.MAX_AHEAD_S:
            self.future_rejected += 1
            return False
        return True

    def _check_time(self, t_s: float) -> None:
        if not self.accept_time(t_s):
            raise ValueError(f"camera sample from the future: t = {t_s:.3f} s, vehicle clock {self.vehicle_t_s:.3f} s "
                             f"(more than {self.MAX_AHEAD_S:g} s ahead): rejected")

    def _vehicle_clock(self, t_s: float) -> None:
        """Track the vehicle's clock: a reset restarts the estimator; a sample already taken that is
        from the future of this clock (taken before any tick) is dropped with it."""
        if not math.isfinite(t_s):
            return
        if self.vehicle_t_s is not None and t_s < self.vehicle_t_s - self.CLOCK_RESET_S:
            self.clock_resets += 1
            self.estimator.reset()
            self.events.append((float(t_s), "clock reset"))
        last = self.estimator.last_sample_t_s
        if last is not None and last > t_s + self.MAX_AHEAD_S:
            self.future_rejected += 1
            self.estimator.reset()
        self.vehicle_t_s = float(t_s)

    def clock_stats(self) -> dict:
        """``camera_future_rejected``, ``camera_clock_resets`` (metrics.json)."""
        return {"camera_future_rejected": self.future_rejected, "camera_clock_resets": self.clock_resets}

    def camera_sample(self, t_s: float, tan_x: float, tan_y: float, quad_position, quad_velocity,
                      quad_quaternion, quad_body_rate) -> tuple[np.ndarray, np.ndarray]:
        """One camera frame (see :meth:`CameraPayloadEstimator.update`); a sample from the future of the
        vehicle's clock is a ``ValueError`` (counted)."""
        self._check_time(t_s)
        return self.estimator.update(t_s, tan_x, tan_y, quad_position, quad_velocity, quad_quaternion,
                                     quad_body_rate)

    def relative_sample(self, t_s: float, r_pc, quad_position, quad_velocity, quad_quaternion,
                        quad_body_rate) -> tuple[np.ndarray, np.ndarray]:
        """One camera frame as the payload's position ``r_C^{pc}`` in ``F_C`` (e.g. a marker's pose)."""
        self._check_time(t_s)
        return self.estimator.update_relative(t_s, r_pc, quad_position, quad_velocity, quad_quaternion,
                                              quad_body_rate)

    def measurement(self, t_s: float, quad_position, quad_velocity, quad_quaternion, quad_body_rate,
                    controller_output=None, reference=None) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(r^p, v^p, from_camera)`` for the controller at time ``t_s``.

        ``from_camera`` is False when the swing-free fallback is in use.
        """
        self.ticks += 1
        self._vehicle_clock(t_s)
        est = self.estimator.estimate(t_s, quad_position, quad_velocity, quad_quaternion, quad_body_rate)
        if est is not None:
            if self.fallback:
                self.fallback = False
                self.events.append((float(t_s), "regained"))
            return est[0], est[1], True
        if not self.fallback:
            self.fallback = True
            self.events.append((float(t_s), "lost"))
        self.fallback_ticks += 1
        pos, vel = swing_free_payload(quad_position, quad_velocity, self.estimator.cable_length_m,
                                      controller_output, reference)
        return pos, vel, False
