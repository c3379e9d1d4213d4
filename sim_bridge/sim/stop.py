"""How a ``slungload sim`` flight stops moving: the scenario's ``[stop]`` table
(``companion.shaped_stop``, or PX4-like HOLD braking).

A schedule that ends moving (or an interruption at ``[stop] at_s``) is followed by a stop: the
shaped stop of ``companion.shaped_stop`` (default), PX4's HOLD braking as the emulated autopilot
flies it, or nothing (``mode = "none"``: the last maneuver's extension, eq. (2.30), as the thesis's
Sims 2, 3, 5, 6). A flight that ends at rest without ``at_s`` is not touched (the compiled loop,
``sim_bridge.sim.fast_loop``, then runs as before).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np


#: ``mode = "hold"``: the braking reference counts as at rest below this speed [m/s] (as the vehicle's speed
#: in tools/shaped_stop_table.py's hand-back to HOLD)
HOLD_REST_M_S = 0.3


class Stopper:
    """The scenario's ``[stop]``: when the flight stops moving and what it flies then.

    Due at ``[stop] at_s`` (an interruption, as Ctrl-C in ``fly``) or, without it, at the end of a
    schedule whose last maneuver ends moving. ``"shaped"``: ``companion.shaped_stop`` from the measured
    position and velocity and the reference's acceleration (Algorithm 4's rule), with the schedule's
    shaper (``kind = "schedule"``, default) or ``kind``, for the period of the closed loop's swing mode with the
    controller flown (``target = "closed_loop"``, default: ``companion.closed_loop_mode``, as adaptive shaping
    aims) or the schedule's (``target = "schedule"``); a refused stop falls back to ``"hold"``.
    ``"hold"``: PX4's HOLD braking as the emulated autopilot flies it (``sim_bridge.vehicle.autopilot.braking``:
    MPC_ACC_HOR 3 m/s^2, MPC_JERK_AUTO 4 m/s^3, PX4's defaults) onto PX4's loiter point, the braking distance
    ahead of where HOLD was entered (``sim_bridge.vehicle.autopilot.navigation.braking_stop_position``), flown by the
    same controller at rest (eq. (3.33)).
    """

    def __init__(self, scenario, scheduler, vehicle, r0, dt_s: float, closed_loop=None):
        cfg = dict(scenario.stop)
        #: pendulum period -> the closed loop's swing period (``[stop] target = "closed_loop"``), or None
        self.closed_loop = closed_loop
        self.mode = cfg.get("mode", "shaped")
        self.kind = cfg.get("kind", "schedule")
        self.max_duration_s = float(cfg.get("max_duration_s", 30.0))
        from sim_bridge.vehicle.autopilot.smoothing import SmoothingLimits
        lim = SmoothingLimits()                      # PX4's MPC_ACC_HOR / MPC_JERK_AUTO defaults, as HOLD brakes
        self.acc_m_s2 = float(cfg.get("max_acceleration_m_s2", lim.acc_xy_m_s2))
        self.jerk_m_s3 = float(cfg.get("max_jerk_m_s3", lim.jerk_m_s3))
        self.scheduler, self.vehicle, self.r0, self.dt_s = scheduler, vehicle, np.asarray(r0, float), dt_s
        self.schedule_limits = scheduler.schedule.limits_dict if scheduler is not None else {}
        # the envelope's heights are above z = 0; the thesis's plant flies without a ground
        self.ground = scenario.plant.get("ground_z_m") == 0.0
        self.due_s: float | None = None
        self.event = None
        if self.mode != "none":
            if "at_s" in cfg:
                self.due_s, self.event = float(cfg["at_s"]), "interrupt"
            elif scheduler is not None:
                last = scheduler.schedule.maneuvers[-1]
                if any(c != 0.0 for c in last.velocity_m_s + last.acceleration_m_s2):
                    self.due_s, self.event = scheduler.end_time_s, "end_moving"
        self.plan = None
        self.refused = None
        self.started_s: float | None = None
        self.start_position = None
        self._brake = None                          # mode = "hold": PX4's brake onto its loiter point
        self._rest_s: float | None = None

    def due_within(self, end_s: float) -> bool:
        """A stop comes due before ``end_s`` (the run then takes the Python loop)."""
        return self.due_s is not None and self.due_s <= end_s + 1e-9

    def active(self, t: float) -> bool:
        return self.due_s is not None and t >= self.due_s - 1e-9

    def _begin(self, t: float, meas, sample) -> None:
        from companion.envelope import Envelope
        from companion.shaped_stop import StopRefused, plan_shaped_stop

        p = np.asarray(meas.quad_position, dtype=float)
        v = np.asarray(meas.quad_velocity, dtype=float)
        if self.scheduler is not None and t <= self.scheduler.end_time_s + 1e-9 or sample is None:
            out = self.scheduler.reference(t, p, v) if self.scheduler is not None else None
            sample = out.sample if out is not None else sample
        a = np.zeros(3) if sample is None else np.asarray(sample.acceleration, dtype=float)
        self.started_s, self.start_position = t, p.copy()
        mode = self.mode
        if mode == "shaped":
            env = Envelope.from_vehicle(self.vehicle).tightened(self.schedule_limits)
            shaper, period = self._shaper()
            try:
                self.plan = plan_shaped_stop(p, v, a, t_start_s=t, envelope=env, start_position=self.r0,
                                             shaper=shaper, period_s=period, g=self.vehicle.gravity_m_s2,
                                             max_duration_s=self.max_duration_s,
                                             max_horizontal_acceleration_m_s2=self.acc_m_s2,
                                             max_jerk_m_s3=self.jerk_m_s3, ground=self.ground)
            except StopRefused as exc:
                self.refused = str(exc)
                mode = "hold"
        if mode == "hold":
            from sim_bridge.vehicle.autopilot.braking import BrakingProfile
            from sim_bridge.vehicle.autopilot.navigation import braking_stop_position
            from sim_bridge.vehicle.autopilot.smoothing import SmoothingLimits

            lim = SmoothingLimits()
            # PX4's Loiter point, the braking distance ahead (navigator's calculate_breaking_stop), braked onto
            target = braking_stop_position(p, v, {"MPC_ACC_HOR": lim.acc_xy_m_s2})
            self._brake = BrakingProfile(p, v, target, lim.acc_xy_m_s2, lim.jerk_m_s3, acc_z_m_s2=lim.acc_down_m_s2)

    def _shaper(self):
        from companion.shaping import make_shaper

        s = self.scheduler
        period = self.vehicle.swing_period_s
        if s is not None and s.maneuver_periods_s and s.maneuver_periods_s[-1] is not None:
            period = s.maneuver_periods_s[-1]
        elif s is not None and s.period_s is not None:
            period = s.period_s
        if self.closed_loop is not None:
            period = self.closed_loop(period) or period    # the swing mode the controller's loop has
        if self.kind != "schedule":
            return make_shaper(self.kind, period), period
        if s is None or s.shaper is None:
            return None, period                      # unshaped schedule: the most robust shaper that fits
        spec = s.schedule.shaper
        if spec.kind == "si":
            return s.shaper, period
        return make_shaper(spec.kind, period, zeta=spec.zeta, vtol=spec.vtol), period

    def reference(self, t: float, meas, sample):
        from companion.control.interface import Reference
        from companion.shaped_stop import stop_reference
        from companion.trajectory import TrajectorySample

        if self.started_s is None:
            self._begin(t, meas, sample)
        if self.plan is not None:
            smp, maneuvering, t_eval = stop_reference(self.plan, t)
            ref = Reference.from_sample(smp, maneuvering=maneuvering, trajectory=self.plan.trajectory,
                                        t_maneuver_s=t_eval)
            return ref, smp, maneuvering
        if t > self.started_s + 1e-9:
            pos, vel, acc = self._brake.update(self.dt_s)
        else:
            pos, vel, acc = self._brake.position, self._brake.velocity, self._brake.acceleration
        # at rest: the reference below HOLD_REST_M_S (PX4's brake creeps onto its point for seconds)
        if self._rest_s is None and float(np.linalg.norm(vel)) < HOLD_REST_M_S and t > self.started_s:
            self._rest_s = t
        z = np.zeros(3)
        smp = TrajectorySample(pos, vel, acc, z, z.copy())
        return Reference.from_sample(smp, maneuvering=False), smp, False

    @property
    def rest_s(self) -> float | None:
        """Flight time [s] at which the stop's reference is at rest (None: no stop flown, or never)."""
        if self.plan is not None:
            return self.plan.end_s
        return self._rest_s

    def maneuver_end_s(self, default: float) -> float:
        """The swing is judged after the stop's rest (``compute_metrics``' ``maneuver_end_s``)."""
        if self.started_s is None:
            return default
        return self.rest_s if self.rest_s is not None else self.started_s

    def metrics(self, history) -> dict[str, Any]:
        """``stop_*`` metrics: the plan, and measured stopping distance, peak tilt, residual swing."""
        if self.started_s is None:
            return {}
        from companion.envelope import quad_tilt_deg

        out: dict[str, Any] = {"stop_mode": "hold" if self.plan is None else "shaped", "stop_event": self.event,
                               "stop_event_s": round(self.started_s, 3)}
        if self.refused:
            out["stop_refused"] = self.refused
        if self.plan is not None:
            out.update(self.plan.summary())
        t = np.asarray(history["t_s"], dtype=float)
        after = t >= self.started_s - 1e-9
        if not after.any():
            return out
        q = np.column_stack([history[c] for c in ("quad_qw", "quad_qx", "quad_qy", "quad_qz")])[after]
        xy = np.column_stack([history["quad_x_m"], history["quad_y_m"]])[after]
        vx, vy = (np.asarray(history[c], dtype=float)[after] for c in ("quad_vx_m_s", "quad_vy_m_s"))
        out["stop_start_speed_m_s"] = round(math.hypot(vx[0], vy[0]), 3)
        out["stop_peak_tilt_deg"] = round(max(quad_tilt_deg(qq) for qq in q), 2)
        d = np.hypot(*(xy - self.start_position[:2]).T)
        out["stop_distance_m"] = round(float(d[-1]), 3)
        out["stop_max_excursion_m"] = round(float(d.max()), 3)
        rest = self.rest_s
        out["stop_rest_s"] = None if rest is None else round(rest, 3)
        swing = np.asarray(history["swing_angle_deg"], dtype=float)
        if rest is not None and (t >= rest).any():
            out["stop_residual_swing_deg"] = round(float(swing[t >= rest].max()), 3)
        out["stop_peak_swing_deg"] = round(float(swing[after].max()), 3)
        return out
