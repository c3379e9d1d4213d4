"""Adaptive input shaping: each maneuver shaped with the swing period estimated in flight (beyond the thesis).

The thesis designs the shaper for a ``T_d`` known in advance (eq. (2.56) /
(3.20)). With ``[shaper] adapt = true`` in a schedule, :class:`AdaptiveShaping`
runs :class:`companion.estimation.swing_frequency.SwingFrequencyEstimator` on the
payload estimate every control tick and, once the estimate is confident, hands
its period to the scheduler (Algorithm 4), which shapes every maneuver that
comes due from then on with it (``ManeuverScheduler.set_swing_period``);
maneuvers already planned are not changed. When a maneuver is planned with a
new period, Controller C's swing prediction (eqs. (3.28)-(3.33)) is given the
same ``T_d`` and ``l = g (T_d / 2 pi)^2`` (sec. 3.3.1.1: the prediction must match
the shaper's design).

With a ``closed_loop`` predictor (``companion.closed_loop_mode.ClosedLoopPredictor``) the
shaper aims at the swing mode the controller actually excites instead of the pendulum's: the
estimated pendulum period ``T_p`` gives ``l = g (T_p / 2 pi)^2``, the predictor the damped period of the
closed loop's swing pole pair for that pendulum, and the maneuver is shaped for it, while Controller
C's swing prediction keeps the pendulum (``T_p``, ``l``): it models the payload, the shaper the loop.

The same object serves ``slungload sim`` (in process) and the flight sequence
(``hitl``, ``fly``). Pure logic, no I/O.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from companion.control.interface import Measurement
from companion.estimation.swing_frequency import FrequencyEstimate, SwingFrequencyEstimator
from companion.frames import quat_to_rotation
from companion.pendulum import point_mass_length


def pivot_relative(measurement: Measurement | Mapping[str, Any], quad_attachment_m) -> tuple[np.ndarray, np.ndarray] | None:
    """The payload relative to the cable's mount on the quadrotor, and the mount's velocity (NED, SI).

    ``pivot = r^q + R_IQ r_Q^{q1}``, ``v_pivot = v^q + R_IQ (omega x r_Q^{q1})`` (eqs. (3.2), (3.4));
    None when a needed measurement is missing or non-finite (a camera dropout).
    """
    m = Measurement.of(measurement)
    try:
        rq = np.asarray(m.quad_position, dtype=float)
        vq = np.asarray(m.quad_velocity, dtype=float)
        q = np.asarray(m.quad_quaternion, dtype=float)
        w = np.asarray(m.quad_body_rate, dtype=float)
        rp = np.asarray(m.payload_position, dtype=float)
    except (TypeError, ValueError):
        return None
    if not all(np.all(np.isfinite(x)) for x in (rq, vq, q, w, rp)) or rp.shape != (3,):
        return None
    rot = quat_to_rotation(q)
    mount = np.asarray(quad_attachment_m, dtype=float)
    return rp - (rq + rot @ mount), vq + rot @ np.cross(w, mount)


class AdaptiveShaping:
    """Estimate ``T_d`` in flight and feed it to the scheduler and Controller C.

    Parameters
    ----------
    scheduler : companion.schedule.ManeuverScheduler
        Its ``adapt`` flag must be set (``[shaper] adapt = true``).
    quad_attachment_m : (3,) float
        The cable's mount on the quadrotor, FRD [m] (``VehicleParams.cables[0].quad_attachment_m``).
    g : float
        Gravitational acceleration [m/s^2].
    true_period_s : float, optional
        The plant's true ``T_d`` (simulation only), reported beside the estimate.
    closed_loop : ClosedLoopPredictor, optional
        Shape for the closed-loop swing mode of the estimated pendulum (module docstring); None: for
        the pendulum's own period.
    """

    def __init__(self, scheduler, quad_attachment_m, g: float, true_period_s: float | None = None,
                 closed_loop=None):
        if not getattr(scheduler, "adapt", False):
            raise ValueError("AdaptiveShaping needs a schedule with [shaper] adapt = true")
        if scheduler.period_s is None:
            raise ValueError("AdaptiveShaping needs a shaped schedule (a prior T_d)")
        self.scheduler = scheduler
        self.quad_attachment_m = tuple(float(x) for x in quad_attachment_m)
        self.g = float(g)
        self.true_period_s = true_period_s
        self.estimator = SwingFrequencyEstimator(scheduler.period_s, g=self.g)
        self.estimate: FrequencyEstimate = self.estimator.estimate()
        self.handed_over = 0
        self.closed_loop = closed_loop
        #: the pendulum period behind the shaper period handed over last (the swing prediction's T_d)
        self._pendulum_period_s: float | None = None
        #: pendulum T_d [s] each planned maneuver's prediction was given (None: the configured one)
        self.maneuver_pendulum_periods_s: list[float | None] = []
        if closed_loop is not None and scheduler.shaper is not None and scheduler.shaper.kind != "si":
            # until the estimate is confident: the closed-loop mode of the configured pendulum
            prior = float(scheduler.period_s)
            scheduler.set_swing_period(closed_loop.shaper_period_s(prior))
            self._pendulum_period_s = prior

    def update(self, t_s: float, measurement: Measurement | Mapping[str, Any]) -> FrequencyEstimate:
        """One control tick: estimate, and once confident hand the period to the scheduler."""
        rel = pivot_relative(measurement, self.quad_attachment_m)
        if rel is not None:
            self.estimate = self.estimator.update(t_s, rel[0], rel[1])
            if self.estimate.confident and math.isfinite(self.estimate.period_s):
                pendulum = self.estimate.period_s
                target = pendulum if self.closed_loop is None else self.closed_loop.shaper_period_s(pendulum)
                self.scheduler.set_swing_period(target)
                self._pendulum_period_s = pendulum
                self.handed_over += 1
        return self.estimate

    def on_new_maneuver(self, controller) -> None:
        """After the scheduler planned a maneuver: Controller C's prediction gets the shaper's T_d, or with a
        closed-loop predictor the pendulum period the shaper's T_d was derived from."""
        periods = self.scheduler.maneuver_periods_s
        set_model = getattr(controller, "set_swing_model", None)   # A-C have it; the MPC (D, E) has no prediction
        if not periods or periods[-1] is None:
            return
        adapted = self._pendulum_period_s is not None
        period = self._pendulum_period_s if (self.closed_loop is not None and adapted) else periods[-1]
        if self.closed_loop is not None and not adapted:
            period = None                        # not adapted yet: the prediction keeps its configured model
        self.maneuver_pendulum_periods_s.append(None if period is None else float(period))
        if period is not None and set_model is not None:
            set_model(period, point_mass_length(period, self.g))

    def metrics(self) -> dict[str, Any]:
        """Flat metrics: the T_d each maneuver was shaped with, the estimate, the truth when known."""
        e = self.estimate
        out = {"maneuver_swing_periods_s": [None if p is None else round(p, 4)
                                            for p in self.scheduler.maneuver_periods_s],
               "estimated_swing_period_s": round(e.period_s, 4),
               "estimated_swing_damping_ratio": round(e.damping_ratio, 4),
               "swing_estimate_confident": bool(e.confident),
               "swing_estimate_relative_std": None if not math.isfinite(e.relative_std) else round(e.relative_std, 5)}
        if self.true_period_s is not None:
            out["true_swing_period_s"] = round(float(self.true_period_s), 4)
        if self.closed_loop is not None:
            out["shaping_target"] = "closed_loop"
            if math.isfinite(e.period_s):
                t_cl, z_cl = self.closed_loop.mode(e.period_s)
                out["closed_loop_swing_period_s"] = round(t_cl, 4)
                out["closed_loop_swing_damping_ratio"] = round(z_cl, 4)
            out["maneuver_pendulum_periods_s"] = [None if p is None else round(p, 4)
                                                  for p in self.maneuver_pendulum_periods_s]
        return out
