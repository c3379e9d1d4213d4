"""Pre-flight and replan check: every maneuver planned, then checked for feasibility and the envelope.

The schedule is run through the scheduler itself (Algorithm 4, ``companion.schedule``) with
perfect tracking: maneuver 1 is planned from the nominal start state (the start position, and
the start velocity if the maneuver is due at ``t = 0``, else at rest: the vehicle holds until
then), every later maneuver from the reference in force when it comes due (the state the
vehicle would be in if it tracked perfectly). Each planned trajectory is then checked

* with ``companion.feasibility.check_feasibility`` (Mueller et al.) on ``[0, T_F]`` against the
  envelope's thrust bounds and body-rate limit; an ``indeterminable`` answer counts as a failure
  (nothing unproven flies), and
* against the envelope (``companion.envelope``) on the interval it is in force (until the next
  maneuver is due, or the end of the flight), sampled every ``dt_s``: horizontal speed, climb
  and descent speed, tilt of the thrust direction, height of the quadrotor and of the hanging
  payload above the ground, distance from the start.

The same :func:`check_trajectory` checks every in-flight replan (``ManeuverScheduler``'s
``validator``), planned from the measured state.

Pure: no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.envelope import UNITS, Envelope, tilt_deg
from companion.feasibility import check_feasibility

#: envelope sampling step of the check [s]
CHECK_DT_S = 0.01


@dataclass(frozen=True)
class Violation:
    """One limit a maneuver breaks: the worst value and when (flight time) it occurs."""

    maneuver: int
    limit: str
    value: float
    limit_value: float
    t_s: float
    unit: str
    note: str = ""

    @property
    def text(self) -> str:
        op = "<" if self.limit.startswith("min_") or self.limit == "thrust_min_m_s2" else ">"
        s = (f"{self.limit}: {self.value:.4g} {self.unit} {op} {self.limit_value:.4g} {self.unit} "
             f"at t = {self.t_s:.2f} s")
        return s + (f" ({self.note})" if self.note else "")


@dataclass
class CheckReport:
    """Outcome of :func:`check_schedule`."""

    source: str
    n_maneuvers: int
    violations: list[Violation] = field(default_factory=list)
    #: planned reference for plots: t_s (n,), position, velocity, acceleration (n, 3)
    planned: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.violations

    def lines(self) -> list[str]:
        """One line per failing maneuver: ``FILE: maneuver N: LIMIT: VALUE > LIMIT at t = ... s; ...``."""
        by: dict[int, list[Violation]] = {}
        for v in self.violations:
            by.setdefault(v.maneuver, []).append(v)
        return [f"{self.source}: maneuver {k}: " + "; ".join(v.text for v in vs) for k, vs in sorted(by.items())]

    def summary(self) -> str:
        if self.ok:
            return f"{self.source}: {self.n_maneuvers} maneuver(s) pass the pre-flight check"
        return (f"{self.source}: {len(self.lines())} of {self.n_maneuvers} maneuver(s) fail the pre-flight check")


def _worst(values: np.ndarray, t: np.ndarray, lower: bool):
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.argmax(bad))
        return (-math.inf if lower else math.inf), float(t[i])
    i = int(np.argmin(values) if lower else np.argmax(values))
    return float(values[i]), float(t[i])


def check_trajectory(traj, maneuver: int, t_start_s: float, t_until_s: float, start_position,
                     envelope: Envelope, g: float, dt_s: float = CHECK_DT_S) -> list[Violation]:
    """Check one planned maneuver (see the module docstring).

    Parameters
    ----------
    traj : ShapedTrajectory planned for maneuver ``maneuver`` (1-based), its ``t = 0`` at flight
        time ``t_start_s``.
    t_until_s : flight time until which it is in force [s] (next maneuver due, or the flight's end).
    start_position : r_start, NED [m]; heights are ``-z`` (ground at ``z = 0``).
    """
    e = envelope
    out: list[Violation] = []
    fr = check_feasibility(traj, e.thrust_min_m_s2, e.thrust_max_m_s2, math.radians(e.max_body_rate_deg_s), g=g)
    if not fr.feasible:
        t = t_start_s + (fr.t_s or 0.0)
        if fr.status == "infeasible":
            if fr.bound == "body_rate_max_rad_s":
                out.append(Violation(maneuver, "max_body_rate_deg_s", math.degrees(fr.value), e.max_body_rate_deg_s,
                                     t, "deg/s"))
            else:
                lim = e.thrust_max_m_s2 if fr.bound == "thrust_max_m_s2" else e.thrust_min_m_s2
                out.append(Violation(maneuver, fr.bound, float(fr.value), lim, t, "m/s^2"))
        else:
            out.append(Violation(maneuver, str(fr.bound), math.nan, math.nan, t, "",
                                 note="feasibility could not be proven (Mueller test indeterminable)"))
    span = max(0.0, float(t_until_s) - float(t_start_s))
    n = max(2, int(math.ceil(span / dt_s)) + 1)
    tau = np.linspace(0.0, span, n)
    s = traj.sample(tau)
    t = t_start_s + tau
    p, v, a = np.asarray(s.position), np.asarray(s.velocity), np.asarray(s.acceleration)
    r0 = np.asarray(start_position, dtype=float)
    height = -p[:, 2]
    checks = (
        ("max_horizontal_speed_m_s", np.hypot(v[:, 0], v[:, 1]), False),
        ("max_climb_speed_m_s", -v[:, 2], False),
        ("max_descent_speed_m_s", v[:, 2], False),
        ("max_tilt_deg", tilt_deg(a, g), False),
        ("min_quad_height_m", height, True),
        ("min_payload_height_m", height - e.payload_below_quad_m, True),
        ("max_distance_from_start_m", np.linalg.norm(p - r0, axis=1), False),
    )
    for name, values, lower in checks:
        worst, tw = _worst(values, t, lower)
        limit = getattr(e, name)
        if (worst < limit) if lower else (worst > limit):
            out.append(Violation(maneuver, name, worst, limit, tw, UNITS[name], note=e.origin(name)))
    return out


def check_schedule(schedule, envelope: Envelope, *, period_s: float | None, g: float, start_position,
                   start_velocity=(0.0, 0.0, 0.0), end_s: float | None = None,
                   dt_s: float = CHECK_DT_S) -> CheckReport:
    """Plan every maneuver of ``schedule`` from its nominal start state, in order, and check it.

    Parameters
    ----------
    schedule : companion.schedule.Schedule
    envelope : Envelope (already tightened by the schedule's ``[limits]``)
    period_s : the vehicle's T_d (eq. (3.20)) for a ``[shaper]`` without a period
    g : gravity [m/s^2]
    start_position : r_start, NED [m] (e.g. ``[0, 0, -10]`` for a hover 10 m above the ground)
    start_velocity : velocity at ``t = 0`` [m/s] (a scenario may start in motion)
    end_s : end of the flight [s] (default: the schedule's end); the last maneuver's
        extension (eq. (2.30)) is checked up to it.

    Raises
    ------
    ValueError : the schedule cannot be planned at all (e.g. a maneuver not longer than its shaper).
    """
    from companion.schedule import ManeuverScheduler

    sched = ManeuverScheduler(schedule, period_s=period_s, g=g)
    r0 = np.asarray(start_position, dtype=float)
    v0 = np.asarray(start_velocity, dtype=float)
    sched.start(r0)
    man = schedule.maneuvers
    end = float(end_s) if end_s is not None else schedule.end_time_s
    end = max(end, schedule.end_time_s)
    report = CheckReport(schedule.source, len(man))
    ts, ps, vs, accs = [np.array([0.0])], [r0[None]], [np.zeros((1, 3))], [np.zeros((1, 3))]
    if man[0].start_s > 0:
        th = np.arange(0.0, man[0].start_s, dt_s)
        ts.append(th)
        ps.append(np.repeat(r0[None], th.size, 0))
        vs.append(np.zeros((th.size, 3)))
        accs.append(np.zeros((th.size, 3)))
    for k, m in enumerate(man, start=1):
        if k == 1:
            vel = v0 if m.start_s <= 0 else np.zeros(3)
            out = sched.reference(m.start_s, r0, vel, None)
        else:
            out = sched.reference(m.start_s)              # from the reference in force (perfect tracking)
        until = man[k].start_s if k < len(man) else end
        report.violations += check_trajectory(out.trajectory, k, m.start_s, until, r0, envelope, g, dt_s)
        tk = np.arange(m.start_s, until + 0.5 * dt_s, dt_s)
        smp = out.trajectory.sample(tk - m.start_s)
        ts.append(tk)
        ps.append(np.asarray(smp.position))
        vs.append(np.asarray(smp.velocity))
        accs.append(np.asarray(smp.acceleration))
    report.planned = {"t_s": np.concatenate(ts), "position": np.concatenate(ps),
                      "velocity": np.concatenate(vs), "acceleration": np.concatenate(accs)}
    return report


def replan_validator(envelope: Envelope, g: float, end_s: float, dt_s: float = CHECK_DT_S):
    """A ``ManeuverScheduler`` validator running :func:`check_trajectory` on every replan in flight.

    Returns ``validator(index, trajectory, t_start_s, t_until_s, start_position) -> list[str]``
    (the failing limits; empty when the replan passes).
    """
    def validate(index, trajectory, t_start_s, t_until_s, start_position):
        until = end_s if t_until_s is None else t_until_s
        return [v.text for v in check_trajectory(trajectory, index, t_start_s, until, start_position,
                                                 envelope, g, dt_s)]
    return validate
