"""Shaped stop: from a measured moving state to rest, input-shaped, at the shortest distance the limits allow.

Beyond the thesis. Whenever a flight has to stop while the vehicle moves (a schedule
that ends moving, an interruption, an envelope breach while still controllable, a refused
replan), the stop is itself a non-rest-to-rest maneuver of Algorithm 1
(``companion.trajectory.plan``): it starts at the measured position, velocity and acceleration
and ends at rest, ``v = a = 0``, shaped with an input shaper (eqs. (2.1)-(2.12), damped forms with
``zeta``), so the stop leaves as little swing as the maneuvers themselves.

Where it ends
    Per axis, the end position is the one that makes the *unshaped* extended trajectory
    ``x_ex`` (eqs. (2.30), (2.45)) the minimum-jerk quintic with a free end position: with
    the end position free, the transversality condition of ``min int jerk^2`` makes the
    position costate vanish, so the quintic's ``alpha`` of eq. (2.52) is zero:
    ``720 dp - 360 T_U dv + 60 T_U^2 da = 0``, i.e. ``dp = T_U dv / 2 - T_U^2 da / 12`` with
    ``dp, dv, da`` of eqs. (2.48)-(2.50) and the unshaped boundary states of eqs.
    (2.31)-(2.44) (:func:`companion.trajectory.unshaped_boundary_conditions`). A vehicle at
    ``v`` with no acceleration thus stops ``v T_U / 2`` beyond the shaped start's
    unshaped origin; a vehicle not moving on an axis stays where it is on that axis.

How long it takes
    The shortest unshaped duration ``T_U`` whose plan passes the same gates as every maneuver
    (``companion.preflight.check_trajectory``: Mueller et al.'s input-feasibility test on
    thrust and body rate, and the envelope on speed, tilt, heights, distance from the
    start) found by a geometric scan and a bisection (``T_U`` resolution ``resolution_s``).
    A limit that the measured state itself already exceeds (e.g. a tilt above the envelope at
    the moment of a breach) is accepted as long as the stop never makes it worse. The
    stopping distance grows with ``T_U`` (``|dp| ~ |v| T_U / 2``), so the shortest feasible
    duration is the shortest stop the limits allow for this family of plans.

Which shaper
    The schedule's shaper when it has one (the swing mode it was designed for), else the most
    robust of ``ROBUST_KINDS`` (2EI, then EI, then ZVD) designed for the given period that
    passes the gates within ``max_duration_s``; unshaped (``None``) only when no period is known.
    A flight's stop (``companion.mavlink.flight_stop``) passes the schedule's shaper through
    :func:`robust_stop_shaper` first: a ZV becomes the ZVD of the same mode. The loop that flies the
    stop damps the swing mode and moves its period (measured on real PX4 v1.17: ``zeta`` 0.03-0.11 in its
    HOLD after a stop, docs/shaping_trajectory.md), and a ZV has no robustness to either
    (eqs. (2.7)-(2.8): residual 13-23 % of the unshaped for ``zeta`` 0.08-0.13 and periods within
    10 %, against 2-5 % for the ZVD, eq. (2.9)).

Pure math, no I/O. NED, SI units.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from companion.frames import GRAVITY_M_S2
from companion.preflight import check_trajectory
from companion.shaping import Shaper, make_shaper
from companion.trajectory import AggressivePlanWarning, ShapedTrajectory, plan, unshaped_boundary_conditions
from companion.errors import SlungloadError

__all__ = ["StopPlan", "StopRefused", "ROBUST_KINDS", "plan_shaped_stop", "natural_stop_position",
           "stop_shaper_candidates", "robust_stop_shaper", "STOP_KIND_FOR"]

#: shapers tried for a stop when the schedule has none, most robust first (thesis Fig. 2.3)
ROBUST_KINDS = ("2ei", "ei", "zvd")
#: the shaper kind a flight's stop flies instead of the schedule's (:func:`robust_stop_shaper`)
STOP_KIND_FOR = {"zv": "zvd"}
#: settle time [s] after the stop's end over which the envelope is also checked (the plan holds there)
SETTLE_S = 1.0


class StopRefused(SlungloadError, ValueError):
    """No stop plan passes the gates within ``max_duration_s`` (the caller holds instead)."""

    def __init__(self, message: str, problems=()):
        super().__init__(message)
        self.problems = list(problems)


@dataclass(frozen=True)
class StopPlan:
    """A shaped stop (output of :func:`plan_shaped_stop`).

    Attributes
    ----------
    trajectory : the shaped (or unshaped) ``ShapedTrajectory``; its ``t = 0`` is ``t_start_s``.
    t_start_s : flight time [s] of the measured state the stop starts from.
    shaper : the shaper used (None: unshaped).
    duration_s : ``T_F = T_U + T_S`` [s].
    stop_position_m : where it comes to rest, NED [m].
    stopping_distance_m : horizontal distance from the measured position to the rest position [m].
    start_speed_m_s : horizontal speed of the measured state [m/s].
    peak_tilt_deg : largest tilt of the planned thrust direction [deg].
    tolerated : limits the measured state already exceeded (accepted while not made worse).
    """

    trajectory: ShapedTrajectory = field(repr=False)
    t_start_s: float
    shaper: Shaper | None
    duration_s: float
    stop_position_m: tuple[float, float, float]
    stopping_distance_m: float
    start_speed_m_s: float
    peak_tilt_deg: float
    tolerated: tuple[str, ...] = ()

    @property
    def end_s(self) -> float:
        """Flight time [s] at which the vehicle is at rest."""
        return self.t_start_s + self.duration_s

    @property
    def kind(self) -> str:
        return "none" if self.shaper is None else self.shaper.kind

    def summary(self) -> dict:
        """Flat metrics of the plan (for metrics.json and logs)."""
        return {"stop_shaper": self.kind,
                "stop_period_s": None if self.shaper is None else round(float(self.shaper.period_s), 4),
                "stop_start_s": round(self.t_start_s, 3), "stop_duration_s": round(self.duration_s, 3),
                "stop_planned_distance_m": round(self.stopping_distance_m, 3),
                "stop_start_speed_m_s": round(self.start_speed_m_s, 3),
                "stop_planned_peak_tilt_deg": round(self.peak_tilt_deg, 2)}


def _vec(name: str, value) -> np.ndarray:
    v = np.asarray(value, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    return v


def natural_stop_position(position, velocity, acceleration, unshaped_duration_s: float,
                          shaper: Shaper | None = None) -> np.ndarray:
    """End position of the minimum-jerk free-end stop (module docstring), NED [m].

    With the unshaped start ``(x0, v0, a0)`` from the shaped (measured) one by the inverse of
    eqs. (2.32)-(2.37) and a rest end (``vU = aU = 0``, so ``xF_IS = xU``), ``alpha = 0`` in
    eq. (2.52) gives ``xU = x0 + v0 T_U + a0 T_U^2 / 2 + T_U dv / 2 - T_U^2 da / 12`` with
    ``dv = -v0 - a0 T_U`` (2.49) and ``da = -a0`` (2.50).
    """
    p, v, a = (_vec(n, x) for n, x in (("position", position), ("velocity", velocity),
                                         ("acceleration", acceleration)))
    t = float(unshaped_duration_s)
    if not (math.isfinite(t) and t > 0):
        raise ValueError(f"unshaped_duration_s must be > 0, got {unshaped_duration_s!r}")
    amps = np.ones(1) if shaper is None else shaper.amplitudes
    times = np.zeros(1) if shaper is None else shaper.times
    z = np.zeros(3)
    x0, v0, a0, _, _, _ = unshaped_boundary_conditions(amps, times, p, v, a, z, z, z)
    dv = -v0 - a0 * t                    # (2.49)
    da = -a0                             # (2.50)
    dp = 0.5 * t * dv - t * t * da / 12.0
    return x0 + v0 * t + 0.5 * a0 * t * t + dp


def stop_shaper_candidates(schedule_shaper: Shaper | None, period_s: float | None, zeta: float = 0.0,
                           vtol: float = 0.05) -> list[Shaper | None]:
    """The shapers a stop tries, in order: the schedule's, else :data:`ROBUST_KINDS` at ``period_s``."""
    if schedule_shaper is not None:
        return [schedule_shaper]
    if period_s is None:
        return [None]
    return [make_shaper(k, period_s, zeta=zeta, vtol=vtol) for k in ROBUST_KINDS]


def robust_stop_shaper(shaper: Shaper | None) -> Shaper | None:
    """The shaper a flight's stop flies for the schedule's ``shaper``: the same mode (period, ``zeta``, ``vtol``)
    with a ZV replaced by a ZVD (:data:`STOP_KIND_FOR`; module docstring, "Which shaper"); any other kind, or
    None, unchanged. The ZVD is ``T_d / 2`` longer than the ZV (eq. (2.9)), so the stop is too."""
    if shaper is None or shaper.kind not in STOP_KIND_FOR:
        return shaper
    return make_shaper(STOP_KIND_FOR[shaper.kind], float(shaper.period_s), zeta=float(shaper.zeta),
                       vtol=float(shaper.vtol))


def _start_values(velocity, acceleration, position, start_position, envelope, g) -> dict[str, float]:
    """The measured state's own value of each envelope quantity (a limit it already breaks is tolerated)."""
    from companion.envelope import tilt_deg

    v, a, p = velocity, acceleration, position
    h = -p[2]
    return {"max_horizontal_speed_m_s": math.hypot(v[0], v[1]), "max_climb_speed_m_s": -v[2],
            "max_descent_speed_m_s": v[2], "max_tilt_deg": float(tilt_deg(a, g)),
            "min_quad_height_m": h, "min_payload_height_m": h - envelope.payload_below_quad_m,
            "max_distance_from_start_m": float(np.linalg.norm(p - start_position))}


_HEIGHT_LIMITS = ("min_quad_height_m", "min_payload_height_m")


def _problems(traj, t_start_s, start_position, envelope, g, start_values, index, motion_limits=(None, None),
              ground: bool = True):
    """The gates' violations that count (those not merely inherited from the measured state)."""
    out, tolerated = [], []
    acc_max, jerk_max = motion_limits
    if acc_max is not None or jerk_max is not None:
        tau = np.linspace(0.0, traj.duration, max(2, int(math.ceil(traj.duration / 0.01)) + 1))
        smp = traj.sample(tau)
        a0 = float(np.hypot(*np.asarray(traj.start["acceleration"])[:2]))
        if acc_max is not None:
            a_h = float(np.max(np.hypot(smp.acceleration[:, 0], smp.acceleration[:, 1])))
            if a_h > max(acc_max, a0) + 1e-6:
                out.append(f"stop horizontal acceleration {a_h:.3g} m/s^2 > {acc_max:.3g} m/s^2 (MPC_ACC_HOR)")
        if jerk_max is not None:
            j = float(np.max(np.linalg.norm(smp.jerk, axis=1)))
            if j > jerk_max + 1e-6:
                out.append(f"stop jerk {j:.3g} m/s^3 > {jerk_max:.3g} m/s^3 (MPC_JERK_AUTO)")
        if out:
            return out, tolerated
    for viol in check_trajectory(traj, index, t_start_s, t_start_s + traj.duration + SETTLE_S,
                                 start_position, envelope, g):
        if not ground and viol.limit in _HEIGHT_LIMITS:
            continue
        s0 = start_values.get(viol.limit)
        if s0 is not None and math.isfinite(viol.value):
            lower = viol.limit.startswith("min_")
            inherited = (s0 <= viol.limit_value) if lower else (s0 >= viol.limit_value)
            no_worse = (viol.value >= s0 - 1e-6) if lower else (viol.value <= s0 + 1e-6)
            if inherited and no_worse:
                tolerated.append(viol.limit)
                continue
        out.append(viol.text)
    return out, tolerated


def _plan_for(p, v, a, t_u, shaper):
    t_s = 0.0 if shaper is None else shaper.duration
    end = natural_stop_position(p, v, a, t_u, shaper)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AggressivePlanWarning)    # short stops are aggressive by design
        return plan({"position": p, "velocity": v, "acceleration": a},
                    {"position": end}, t_u + t_s, shaper=shaper)


def plan_shaped_stop(position, velocity, acceleration, *, t_start_s: float, envelope, start_position,
                     shaper: Shaper | None = None, period_s: float | None = None, zeta: float = 0.0,
                     vtol: float = 0.05, g: float = GRAVITY_M_S2, max_duration_s: float = 30.0,
                     min_unshaped_s: float = 0.2, resolution_s: float = 0.02, index: int = 0,
                     max_horizontal_acceleration_m_s2: float | None = None,
                     max_jerk_m_s3: float | None = None, ground: bool = True) -> StopPlan:
    """The shaped stop from a measured state (module docstring).

    Parameters
    ----------
    position, velocity, acceleration : measured state, NED [m], [m/s], [m/s^2] (acceleration may be
        the reference's when none is measured, as Algorithm 4 does).
    t_start_s : flight time of that state [s] (for the gates' messages and :attr:`StopPlan.end_s`).
    envelope : ``companion.envelope.Envelope`` of the flight (already tightened by ``[limits]``).
    start_position : ``r_start`` of the flight, NED [m] (heights and the distance-from-start limit).
    shaper : the schedule's shaper (None: try :data:`ROBUST_KINDS` designed for ``period_s``).
    period_s, zeta, vtol : the swing mode for a robust shaper (the closed-loop mode when known).
    max_duration_s : longest stop considered [s].
    min_unshaped_s, resolution_s : smallest ``T_U`` tried and the bisection's resolution [s].
    index : maneuver number used in the gates' messages (0: the stop).
    max_horizontal_acceleration_m_s2, max_jerk_m_s3 : optional braking limits of the stop itself, as
        PX4 brakes its autonomous modes (MPC_ACC_HOR, MPC_JERK_AUTO; None: only the envelope). An
        acceleration the measured state already has is tolerated (never exceeded).

    Raises
    ------
    StopRefused
        No candidate shaper gives a plan passing the gates within ``max_duration_s``.
    """
    p, v, a = (_vec(n, x) for n, x in (("position", position), ("velocity", velocity),
                                         ("acceleration", acceleration)))
    r0 = _vec("start_position", start_position)
    t0 = float(t_start_s)
    start_values = _start_values(v, a, p, r0, envelope, g)
    limits = (max_horizontal_acceleration_m_s2, max_jerk_m_s3)
    last_problems: list[str] = []
    for sh in stop_shaper_candidates(shaper, period_s, zeta, vtol):
        t_s = 0.0 if sh is None else sh.duration
        t_hi_max = max_duration_s - t_s
        if t_hi_max <= min_unshaped_s:
            continue
        # geometric scan for the first passing T_U, then bisection between it and the last failure
        lo, hi, best = None, None, None
        t_u = min_unshaped_s
        while t_u <= t_hi_max + 1e-9:
            traj = _plan_for(p, v, a, t_u, sh)
            probs, tol = _problems(traj, t0, r0, envelope, g, start_values, index, limits, ground)
            if not probs:
                hi, best = t_u, (traj, tol)
                break
            lo, last_problems = t_u, probs
            t_u = min(t_u * 1.25, t_hi_max) if t_u < t_hi_max else t_hi_max + 1.0
        if best is None:
            continue
        while lo is not None and hi - lo > resolution_s:
            mid = 0.5 * (lo + hi)
            traj = _plan_for(p, v, a, mid, sh)
            probs, tol = _problems(traj, t0, r0, envelope, g, start_values, index, limits, ground)
            if probs:
                lo = mid
            else:
                hi, best = mid, (traj, tol)
        traj, tol = best
        from companion.envelope import tilt_deg

        tau = np.linspace(0.0, traj.duration, max(2, int(traj.duration / 0.01) + 1))
        tilt = float(np.max(tilt_deg(np.asarray(traj.sample(tau).acceleration), g)))
        end = np.asarray(traj.end["position"], dtype=float)
        return StopPlan(traj, t0, sh, float(traj.duration), tuple(float(x) for x in end),
                        float(math.hypot(*(end[:2] - p[:2]))), float(math.hypot(v[0], v[1])), tilt,
                        tuple(sorted(set(tol))))
    raise StopRefused(f"no shaped stop from v = {np.round(v, 2).tolist()} m/s within {max_duration_s:g} s "
                      f"passes the checks: " + "; ".join(last_problems[:3]), last_problems)


def stop_reference(stop: StopPlan, t_s: float):
    """The stop's reference at flight time ``t_s``: ``(sample, maneuvering, t_eval_s)``.

    ``sample`` is Algorithm 2's ``TrajectorySample`` at ``t_eval_s = t_s - t_start_s`` (held at the rest
    position after the end); ``maneuvering`` is True until the stop's end (Controller C's swing
    prediction, eqs. (3.28)-(3.33), follows the stop as it follows a maneuver).
    """
    t_eval = float(t_s) - stop.t_start_s
    return stop.trajectory.sample(t_eval), bool(t_eval <= stop.duration_s), t_eval
