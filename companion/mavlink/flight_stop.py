"""Shaped stops (``companion.shaped_stop``) in ``fly`` and ``hitl``: the flight's stop paths, as hooks of
``companion.mavlink.flight``.

When the flight has to stop while the vehicle moves, the companion flies a shaped stop
(``companion.shaped_stop``: Algorithm 1 from the measured state to rest, shaped, checked by the
feasibility and envelope gates) at the flight's output level before it hands back to HOLD:

* the end of a schedule whose last maneuver ends moving (a schedule flown from hover); the
  flight then holds at rest for ``max(hold_s, MIN_JUDGE_S)`` and ends normally (exit 0 if all else is well);
* the end of a thesis scenario's window (a run from its own start velocity, ``check_start_velocity_m_s``,
  to its ``duration_s``: ``hitl sim2``) with the vehicle moving (Sims 2, 3, 5, 6 fly on at the end velocity,
  eq. (2.30)): the window is flown as the thesis flies it, the stop begins ``LEAD_S`` after its end, then the
  same hold at rest; the thesis's metrics stay the window's (``flight_report.flight_metrics``, ``window_end_s``);
* Ctrl-C (SIGINT): a first one stops shaped, holds ``SETTLE_S`` (1 s) at rest, then exit 130
  (interrupted); a second one holds at once (also after a breach or a refused replan);
* an envelope breach with ``on_breach = "STOP"`` (``[limits]``; ``"HOLD"`` and ``"LAND"`` as before)
  while the vehicle is controllable (tilt within the envelope, telemetry fresh), then exit 6;
* a replan refused by the check (exit 5 after the stop).

The stop is planned from the state measured at the request, extrapolated ``LEAD_S`` (0.3 s) ahead,
in a worker thread while the control loop flies on (a refused replan: at once). A stop the gates
refuse (``StopRefused``: position held, the end of a schedule or window then exits 1), a flight without a
schedule, or ``FlightConfig.shaped_stop = False`` fall back to holding at once. PX4's own failsafes
(offboard loss) stay PX4's. While a stop is flown for a breach the envelope monitor does not end the flight again for the same excursion (the
stop started from it), but the tilt, floors and telemetry age still do: those abort at once.

The stop is shaped for the schedule's swing mode (the closed loop's at attitude, actuator and motors level,
``FlightStopper._closed_loop_periods``) with a ZV replaced by the ZVD of the same mode
(``companion.shaped_stop.robust_stop_shaper``): on real PX4 the loop that flies the stop damps that mode
(``zeta`` 0.03-0.11 measured in PX4's HOLD after a stop). After a Ctrl-C mid-traverse the largest true swing in
HOLD's first 8 s was 4.5-7.0 deg after a ZV stop at setpoint level and 1.9-3.1 deg after a ZVD one; at attitude
level 5.6-8.3 and 2.8-6.6 deg (docs/shaping_trajectory.md, "On real PX4").

The stop's braking limits are PX4's for its autonomous modes, MPC_ACC_HOR 3 m/s^2 and MPC_JERK_AUTO
4 m/s^3 (its defaults; the same limits PX4's HOLD brakes with), docs/shaping_trajectory.md.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

#: PX4's MPC_ACC_HOR and MPC_JERK_AUTO defaults [m/s^2], [m/s^3]: the stop's braking limits
STOP_ACCELERATION_M_S2 = 3.0
STOP_JERK_M_S3 = 4.0
#: held at the stop's rest position before an interrupted / breached / refused flight hands back [s]
#: (the vehicle settles on it: PX4's cascade at setpoint level lags the reference by a few tenths of a second)
SETTLE_S = 1.0
#: how far ahead of the request the stop begins [s]: its plan is computed meanwhile, off the control loop
LEAD_S = 0.3
#: breaches that are not "still controllable": the stop is not tried, the flight holds at once
UNCONTROLLABLE = ("tilt_deg", "quad_height_m", "payload_height_m", "telemetry_age_s")
#: ``stop_reason`` of the stop flown after a thesis scenario's window (``FlightStopper.window_end_s``)
WINDOW_END = "end of the thesis window, vehicle moving"


class FlightStopper:
    """The stop state of one flight (see the module docstring)."""

    def __init__(self, flight):
        self.flight = flight
        self.plan = None
        self.reason: str | None = None           # why the stop was flown: end, interrupt, breach, replan
        self.pending: tuple[int, str, str] | None = None     # (exit code, reason, why) requested for the next tick
        self.after: tuple[int, str] | None = None            # the abort once at rest (None: finish normally)
        self.refused: str | None = None
        self.end_checked = False
        self._job = None                         # (future of the plan, flight time it begins)
        #: plan in a worker thread, the stop beginning LEAD_S later (False: at once, in the control loop)
        self.asynchronous = True
        #: schedule period -> the closed loop's swing period the stop is shaped for (None: the schedule's)
        self.closed_loop_period_s = self._closed_loop_periods()

    def _closed_loop_periods(self):
        """``FlightConfig.stop_target = "closed_loop"``: the closed loop's swing period for the schedule's (or the
        adapted) pendulum period, linearised before the flight (10 ms each after the first, 0.3 s) so the stop's
        plan does not wait for it; None when adaptive shaping already aims at the closed loop, the target is the
        schedule's, or no closed-loop mode is predicted (``--output setpoint``)."""
        from companion.closed_loop_mode import closed_loop_period_for_flight

        f = self.flight
        if (getattr(f.config, "stop_target", "closed_loop") != "closed_loop" or f.scheduler is None
                or not getattr(f.config, "shaped_stop", True)):
            return None
        adaptive = getattr(f, "adaptive", None)
        if adaptive is not None and adaptive.closed_loop is not None:
            return None
        s = f.scheduler
        prior = s.period_s if s.period_s is not None else f.config.vehicle.swing_period_s
        cache: dict[float, float | None] = {}

        def period_for(pendulum_period_s: float) -> float:
            key = round(float(pendulum_period_s), 6)
            if key not in cache:
                cache[key] = closed_loop_period_for_flight(f.config, key)
            return cache[key] or pendulum_period_s
        period_for(prior)                                 # linearised now, before the flight
        return period_for if cache[round(float(prior), 6)] is not None else None

    @property
    def enabled(self) -> bool:
        f = self.flight
        return bool(getattr(f.config, "shaped_stop", True)) and f.scheduler is not None

    @property
    def active(self) -> bool:
        return self.plan is not None

    @property
    def window_end_s(self) -> float | None:
        """End [s of flight time] of a thesis scenario's window (``duration_s`` of a run started from the
        scenario's own velocity, ``check_start_velocity_m_s``), after which the vehicle is stopped before the
        hand-back if it moves; None for a schedule flown from hover (its end-of-schedule stop applies)."""
        cfg = self.flight.config
        if cfg.check_start_velocity_m_s is None or cfg.duration_s is None:
            return None
        return float(cfg.duration_s)

    def _moving(self, tel) -> bool:
        """The vehicle moves at the end of the window: measured speed above ``HANDBACK_AT_REST_SPEED_M_S``
        or the reference not at rest (the thesis's Sims 2, 3, 5, 6 fly on at the end velocity, eq. (2.30))."""
        from companion.metrics import HANDBACK_AT_REST_SPEED_M_S
        from companion.schedule import AT_REST_ACCELERATION_M_S2, AT_REST_SPEED_M_S

        v = np.asarray(getattr(tel, "velocity", np.zeros(3)), dtype=float)
        if not np.all(np.isfinite(v)) or float(np.linalg.norm(v)) > HANDBACK_AT_REST_SPEED_M_S:
            return True
        ref = self.flight.sched_out.sample if self.flight.sched_out is not None else None
        if ref is None:
            return False
        return (float(np.linalg.norm(ref.velocity)) > AT_REST_SPEED_M_S
                or float(np.linalg.norm(ref.acceleration)) > AT_REST_ACCELERATION_M_S2)

    # -- requests ---------------------------------------------------------------
    def request(self, code: int, reason: str, why: str) -> bool:
        """Ask for a shaped stop before ending with ``code`` (False: not possible now, the caller aborts)."""
        f = self.flight
        if not self.enabled or f.t_flight0 is None or f.abort_cause is not None or f.frozen:
            return False
        if self.active or self.pending is not None:
            return True                                  # already stopping: the first reason stands
        self.pending = (int(code), reason, why)
        f.event(f"shaped stop requested ({why}): {reason}")
        return True

    def on_sigint(self) -> bool:
        """First Ctrl-C: stop shaped (True); a second one (or none possible): the caller holds at once."""
        from companion.mavlink.flight_config import EXIT_INTERRUPTED

        if self.active or self.pending is not None:
            return False
        return self.request(EXIT_INTERRUPTED, "interrupted (SIGINT): shaped stop flown, then HOLD "
                            "(a second Ctrl-C holds at once)", "interrupt")

    def on_breach(self, breach) -> bool:
        """A breach with ``on_breach = "STOP"``: stop shaped if the vehicle is still controllable."""
        from companion.exitcodes import ExitCode

        if breach.what in UNCONTROLLABLE:
            return False
        if self.active:
            return True                                  # the stop started from this excursion
        return self.request(int(ExitCode.ENVELOPE_BREACH), breach.message + "; shaped stop flown, then HOLD",
                            "breach")

    # -- per tick ---------------------------------------------------------------
    def tick(self, t_flight: float, tel) -> None:
        """Start a requested (or end-of-schedule) stop from this tick's measured state; end it at rest."""
        f = self.flight
        if f.t_flight0 is None or f.abort_cause is not None or not self.enabled:
            return
        if (not self.end_checked and self.pending is None and not self.active
                and t_flight >= f.scheduler.end_time_s and f.config.check_start_velocity_m_s is None):
            self.end_checked = True
            last = f.scheduler.schedule.maneuvers[-1]
            if any(c != 0.0 for c in (*last.velocity_m_s, *last.acceleration_m_s2)):
                self.pending = (0, "done", "end of a schedule ending moving")
        window = self.window_end_s
        if (not self.end_checked and self.pending is None and not self.active and window is not None
                and t_flight >= window - 1e-6):       # the window's last row (as Flight._tick's end)
            self.end_checked = True
            if self._moving(tel):
                self.pending = (0, f"the thesis window ({window:g} s) ended with the vehicle moving", WINDOW_END)
        if self.pending is not None and not self.active:
            if self._job is None:
                # a refused replan plans at once: the scheduler has no reference to fly on meanwhile
                self._start_job(t_flight, tel, wait=not self.asynchronous or self.pending[2] == "replan")
                if self._job is None:
                    return
            job, t_plan = self._job
            if not job.done() or t_flight < t_plan - 1e-9:
                if f.end_s - 1e-6 <= t_flight:          # the flight must not finish while the plan is computed
                    f.end_s = t_flight + 1.0
                return                                   # the current reference flies on meanwhile
            self._job = None
            code, reason, why = self.pending
            self.pending = None
            self._adopt(job, why)
            if self.plan is None:                        # refused: hold at once
                f.abort(code or int(_exit_failed()), reason + f" (shaped stop refused: {self.refused}; position held)")
                return
            self.reason = why
            self.after = None if code == 0 else (code, reason)
            from companion.metrics import MIN_JUDGE_S
            f.end_s = max(f.end_s, self.plan.end_s + max(f.config.hold_s, MIN_JUDGE_S)) if code == 0 else math.inf
        if self.active and self.after is not None and t_flight >= self.plan.end_s + SETTLE_S:
            code, reason = self.after
            self.after = None
            f.abort(code, reason)

    def _start_job(self, t_flight: float, tel, wait: bool) -> None:
        """Plan the stop from the state measured now, extrapolated ``LEAD_S`` ahead with the reference's
        acceleration (Algorithm 4's rule for an unmeasured acceleration), in a worker thread: the control
        loop keeps flying the current reference until the stop begins at ``t + LEAD_S``."""
        import concurrent.futures

        from companion.shaped_stop import plan_shaped_stop, robust_stop_shaper

        f = self.flight
        env = getattr(f.guard, "envelope", None)
        if env is None:
            code, reason, _ = self.pending
            self.pending = None
            self.refused = "no envelope (pre-flight check not run)"
            f.abort(code or int(_exit_failed()), reason + f" (shaped stop refused: {self.refused}; position held)")
            return
        s = f.scheduler
        acc = getattr(tel, "acceleration", None) if f.config.plan_from_measured_acceleration else None
        if acc is None or not np.all(np.isfinite(acc)):
            ref = f.sched_out.sample if f.sched_out is not None else None
            acc = np.zeros(3) if ref is None else np.asarray(ref.acceleration, dtype=float)
        lead = 0.0 if wait else LEAD_S
        p0 = np.asarray(tel.position, float) + np.asarray(tel.velocity, float) * lead + 0.5 * acc * lead * lead
        v0 = np.asarray(tel.velocity, float) + acc * lead
        t_plan = t_flight + lead
        period = s.period_s if s.period_s is not None else f.config.vehicle.swing_period_s
        kwargs = dict(t_start_s=t_plan, envelope=env, start_position=f.start_position,
                      shaper=robust_stop_shaper(_current_shaper(s, self.closed_loop_period_s)),
                      period_s=period if self.closed_loop_period_s is None else self.closed_loop_period_s(period),
                      g=f.config.vehicle.gravity_m_s2, max_horizontal_acceleration_m_s2=STOP_ACCELERATION_M_S2,
                      max_jerk_m_s3=STOP_JERK_M_S3, index=s.n_maneuvers + 1)
        job: concurrent.futures.Future = concurrent.futures.Future()
        def run():
            try:
                job.set_result(plan_shaped_stop(p0, v0, acc, **kwargs))
            except BaseException as exc:         # noqa: BLE001 - handed to the control loop
                job.set_exception(exc)
        if wait:
            run()
        else:
            import threading
            threading.Thread(target=run, name="shaped-stop-plan", daemon=True).start()
        self._job = (job, t_plan)

    def _adopt(self, job, why: str) -> None:
        from companion.shaped_stop import StopRefused

        f = self.flight
        try:
            self.plan = job.result()
        except (StopRefused, ValueError) as exc:
            self.refused = str(exc)
            f.event(f"shaped stop refused: {exc}")
            return
        p = self.plan
        f.event(f"shaped stop ({why}): {p.kind} {p.duration_s:.2f} s from {p.start_speed_m_s:.2f} m/s, "
                 f"{p.stopping_distance_m:.1f} m, planned tilt {p.peak_tilt_deg:.1f} deg")
        f.phase = "stop"

    def reference(self, t_flight: float, yaw_rad: float):
        """``(Reference, TrajectorySample, None)`` of the stop at this tick (as ``Flight._reference``)."""
        from companion.control.interface import Reference
        from companion.shaped_stop import stop_reference

        smp, maneuvering, t_eval = stop_reference(self.plan, t_flight)
        return (Reference.from_sample(smp, maneuvering=maneuvering, yaw_rad=yaw_rad, trajectory=self.plan.trajectory,
                                      t_maneuver_s=t_eval), smp, None)

    def metrics(self) -> dict[str, Any]:
        out: dict[str, Any] = {"stop_mode": "shaped" if self.plan is not None else None, "stop_reason": self.reason}
        if self.refused:
            out["stop_refused"] = self.refused
        if self.plan is not None:
            out.update(self.plan.summary())
        return out


def _current_shaper(scheduler, closed_loop=None):
    """The shaper the last maneuver was planned with (adaptive shaping may have changed its period), designed for
    ``closed_loop(period)`` instead when given (``FlightStopper._closed_loop_periods``)."""
    from companion.shaping import make_shaper

    sh = scheduler.shaper
    periods = scheduler.maneuver_periods_s
    if sh is None or sh.kind == "si":
        return sh
    period = periods[-1] if periods and periods[-1] is not None else sh.period_s
    if closed_loop is not None:
        period = closed_loop(period)
    if abs(period - sh.period_s) < 1e-12:
        return sh
    spec = scheduler.schedule.shaper
    return make_shaper(spec.kind, period, zeta=spec.zeta, vtol=spec.vtol)


def _exit_failed() -> int:
    from companion.mavlink.flight_config import EXIT_FAILED
    return int(EXIT_FAILED)
