"""Run metrics of thesis sec. 3.4 (swing, damping time, tracking error, effort), a pure function.

Used by ``slungload sim`` and by the MAVLink companion (``slungload fly``) on
its own logs. Input is a history mapping with (at least) the columns
``t_s``, ``swing_angle_deg`` and ``quad_x_m``, ``quad_y_m``; optional columns
``ref_x_m``, ``ref_y_m`` (reference position), ``xy_error_m``,
``f_oscil_{0,1,2}_N`` (k^oscil f^oscil), ``saturated`` (0/1 per row),
``quad_qw..quad_qz``.

Definitions (the thesis's Tables 3.3 / 3.4 and Figs. 3.5-3.15):

* ``max_swing_deg``: maximum of the swing angle of eq. (3.49).
* ``residual_swing_deg``: maximum swing angle at or after ``maneuver_end_s``.
* ``time_to_damp_{3,1}deg_s``: first recorded time from which the swing angle
  stays within the threshold until the end of the run (0 if it never leaves
  it, None if it is outside it at the end).
* ``max_xy_error_m``, ``rms_xy_error_m``: horizontal distance between the
  quadrotor and its reference position.
* ``max_quad_displacement_m``: maximum ``|x^q - x^dq|`` along the inertial x
  axis (Tables 3.3/3.4: the reference is the held start position).
* ``max_oscil_force_n``: maximum of ``|k^oscil f^oscil|`` (Fig. 3.10).
* ``motor_saturation_fraction``: fraction of rows with a clipped motor command.
* ``stable``: judged on every run from the whole history (docs/reliability.md, "Honest outcomes"):

  - False at any time: the run diverged (``diverged=True`` or non-finite values), stopped before
    ``duration_s``, the quadrotor flipped (body z axis above the horizon), or the motors were
    saturated during the whole last second;
  - False at the end, over the part after the last maneuver (``maneuver_end_s``): with the judging
    window ``W = min(SWING_WINDOW_S, span / 2)`` (``span``: the time after the last maneuver), the
    swing in the last ``W`` is above ``SWING_END_LIMIT_DEG`` (large at the end, decaying or not),
    or above ``SWING_NOT_DECAYED_DEG`` and at least ``SWING_DECAY_RATIO`` of its maximum in the
    ``W`` before (not decaying: thesis Table 3.3 calls Controller C on a 0.2 m cable, whose swing
    stays near 69 deg, unstable; Controller A on a 2 m cable falls to about 0.6 of its value every
    2 s), or above ``SWING_GROWING_FLOOR_DEG`` and more than ``SWING_GROWTH_RATIO`` of its maximum
    in the ``W`` before (growing);
  - a run that ends before its last maneuver does (a ``sim``/``hitl`` scenario shorter than its
    schedule; ``fly`` never does: it holds after the schedule) has no end to judge: the rules at
    any time above decide;
  - a run with ``0 < span < MIN_JUDGE_S`` (too short to see a decay) is judged by its end only: True
    when the swing in its last second stays within ``SWING_GROWING_FLOOR_DEG``, else None (not
    judged): not a success (``companion.exitcodes.with_stability`` gives it exit 7). ``fly``
    holds at least ``MIN_JUDGE_S`` after the last maneuver so that its runs are always judged.
* ``handback_*`` (when the history has them): the state at the last row, when the vehicle is
  handed back to PX4: ``handback_speed_m_s`` (horizontal and vertical speed of the quadrotor,
  from ``quad_vx_m_s..quad_vz_m_s``), ``handback_tilt_deg`` (``quad_qw..quad_qz``, eq. (3.2)),
  ``handback_swing_deg``. A flight handed back faster than ``HANDBACK_AT_REST_SPEED_M_S`` was not
  brought to rest (:func:`handback_problem`; ``fly``/``hitl`` then exit 1, docs/reliability.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np


#: the end-of-run swing rules (module docstring): window [s], bounds [deg], ratios, minimum span [s]
SWING_WINDOW_S = 2.0
SWING_END_LIMIT_DEG = 30.0
SWING_NOT_DECAYED_DEG = 10.0
SWING_DECAY_RATIO = 0.8
SWING_GROWING_FLOOR_DEG = 5.0
SWING_GROWTH_RATIO = 1.25
MIN_JUDGE_S = 2.0
#: slack on MIN_JUDGE_S for a history sampled at the control rate (last row at 3.99999 s of 4 s)
_SPAN_SLACK_S = 0.05
#: measured speed [m/s] of the quadrotor at hand-back up to which it counts as at rest. PX4's HOLD stops
#: it from there at once; a velocity step ``v`` leaves a pendulum of length ``L`` swinging by about
#: ``v / sqrt(g L)`` rad: 5.4 deg on the 1 m cable, within ``SWING_GROWING_FLOOR_DEG``. (``schedule.
#: AT_REST_SPEED_M_S``, 1e-6 m/s, is the planned reference's tolerance, not a measurable speed.)
HANDBACK_AT_REST_SPEED_M_S = 0.3


def handback_problem(handback_speed_m_s) -> str | None:
    """Why the vehicle was not handed back at rest (speed above :data:`HANDBACK_AT_REST_SPEED_M_S`, or not
    finite), or None. No speed recorded (nothing flown): None, nothing to judge."""
    if handback_speed_m_s is None:
        return None
    v = float(handback_speed_m_s)
    if math.isfinite(v) and v <= HANDBACK_AT_REST_SPEED_M_S:
        return None
    return (f"handed back moving: {v:.3g} m/s at hand-back, above the at-rest bound of "
            f"{HANDBACK_AT_REST_SPEED_M_S:g} m/s (PX4's HOLD brakes it as hard as its limits allow)")


def swing_verdict(t: np.ndarray, swing: np.ndarray, maneuver_end_s: float = 0.0) -> tuple[bool | None, str]:
    """The end-of-run swing rules of the module docstring: ``(True | False | None, why)``.

    True: judged and fine; False: large, not decaying or growing at the end; None: fewer than
    ``MIN_JUDGE_S`` after the last maneuver (not judged)."""
    t = np.asarray(t, dtype=float)
    swing = np.asarray(swing, dtype=float)
    if len(t) < 2:
        return None, "no history"
    start = max(float(t[0]), float(maneuver_end_s))
    span = float(t[-1]) - start
    if float(maneuver_end_s) > 0 and float(t[-1]) <= float(maneuver_end_s) + 1e-9:
        # a scenario cut before its last maneuver ends: the swing is the maneuver's, there is no end to judge
        return True, (f"ended mid-maneuver (at {t[-1]:.3g} s of {maneuver_end_s:.3g} s): judged by the rules at any "
                      "time only")
    if span < MIN_JUDGE_S - _SPAN_SLACK_S:
        # too short to see a decay: judged by its end only (a small swing there cannot hide a large one)
        tail = swing[t >= t[-1] - 1.0]
        tail = tail[np.isfinite(tail)]
        m_tail = float(tail.max()) if tail.size else math.inf
        if m_tail <= SWING_GROWING_FLOOR_DEG:
            return True, (f"short run ({max(span, 0.0):.2f} s after the last maneuver): swing {m_tail:.3g} deg "
                          f"at the end, within {SWING_GROWING_FLOOR_DEG:g} deg")
        return None, (f"{max(span, 0.0):.2f} s after the last maneuver, fewer than the {MIN_JUDGE_S:g} s "
                      f"needed to judge a swing of {m_tail:.3g} deg (> {SWING_GROWING_FLOOR_DEG:g} deg) at the end")
    w = min(SWING_WINDOW_S, span / 2.0)
    last = swing[t >= t[-1] - w]
    before = swing[(t >= t[-1] - 2.0 * w) & (t < t[-1] - w)]
    last, before = last[np.isfinite(last)], before[np.isfinite(before)]
    if not (last.size and before.size):
        return None, "no finite swing samples at the end"
    m_last, m_before = float(last.max()), float(before.max())
    if m_last > SWING_END_LIMIT_DEG:
        return False, f"swing {m_last:.3g} deg in the last {w:.2g} s > {SWING_END_LIMIT_DEG:g} deg"
    if m_last > SWING_NOT_DECAYED_DEG and m_last >= SWING_DECAY_RATIO * m_before:
        return False, (f"swing {m_last:.3g} deg in the last {w:.2g} s, not decaying ({m_before:.3g} deg "
                       "before)")
    if m_last > SWING_GROWING_FLOOR_DEG and m_last > SWING_GROWTH_RATIO * m_before:
        return False, f"swing growing: {m_before:.3g} -> {m_last:.3g} deg over the last {2 * w:.2g} s"
    return True, f"swing {m_last:.3g} deg at the end ({m_before:.3g} deg before)"


#: a flight flown with a camera whose swing feedback was off (the swing-free fallback) for at least this
#: fraction of its rows is not judged: the camera delivered nothing usable (``camera_verdict``)
CAMERA_UNUSABLE_FRACTION = 0.5


def camera_verdict(camera_used: bool, fallback_fraction: float | None) -> str | None:
    """Why a camera flight's outcome cannot be a success, or None: a camera was configured (frames or
    LANDING_TARGET samples arrived, or an image stream was opened) and the estimator fell back to the
    swing-free payload for at least :data:`CAMERA_UNUSABLE_FRACTION` of the rows (a marker never found:
    1.0). Such a flight is ``stable: None`` (exit 7), ``camera_usable: false`` in metrics.json."""
    if not camera_used or fallback_fraction is None or not fallback_fraction >= CAMERA_UNUSABLE_FRACTION:
        return None
    return (f"the camera delivered nothing usable for {fallback_fraction:.0%} of the flight (swing feedback "
            "off, Controller A behaviour): not judged")


def _swing_not_decaying(t: np.ndarray, swing: np.ndarray, maneuver_end_s: float = 0.0) -> bool:
    """True when :func:`swing_verdict` finds the end of the run large, not decaying or growing."""
    return swing_verdict(t, swing, maneuver_end_s)[0] is False


def _time_to_damp(t: np.ndarray, angle: np.ndarray, threshold: float):
    outside = ~(np.abs(angle) <= threshold)          # NaN counts as outside
    if not outside.any():
        return 0.0
    last = int(np.nonzero(outside)[0][-1])
    if last + 1 >= len(t):
        return None
    return round(float(t[last + 1]), 6)        # a sample time, for people: 6.525, not 6.5249999999999995


def _rms(x: np.ndarray, mask=None) -> float | None:
    if mask is not None:
        x = x[mask]
    if x.size == 0:
        return None
    return float(np.sqrt(np.mean(x * x)))


def compute_metrics(history: Mapping[str, np.ndarray], *, controller: str, scenario: str,
                    maneuver_end_s: float = 0.0, duration_s: float | None = None,
                    wall_time_s: float | None = None, diverged: bool = False,
                    details: bool = False) -> dict[str, Any]:
    """Metrics of one run (module docstring for the definitions).

    Parameters
    ----------
    history : mapping of column name -> 1-D array
    controller, scenario : str
        Labels copied into the result.
    maneuver_end_s : float
        End of the last maneuver [s] (0 for a hold-position run).
    duration_s : float, optional
        Intended duration; a shorter history means the run stopped early (unstable).
    wall_time_s : float, optional
        Wall-clock time the run took [s].
    diverged : bool
        The simulation stopped because the plant diverged.
    details : bool
        Add ``stable_reason`` (why ``stable`` is what it is) and the ``handback_*`` keys (the
        keys of ``slungload sim``'s metrics.json stay as they are without it).

    Returns
    -------
    dict with keys controller, scenario, max_swing_deg, residual_swing_deg,
    time_to_damp_3deg_s, time_to_damp_1deg_s, max_xy_error_m, rms_xy_error_m,
    max_quad_displacement_m, max_oscil_force_n, motor_saturation_fraction,
    stable (True, False or None: not judged), with ``details`` stable_reason and handback_*,
    sim_time_s, wall_time_s (None where undefined).
    """
    t = np.asarray(history["t_s"], dtype=float)
    n = len(t)
    swing = np.asarray(history["swing_angle_deg"], dtype=float)
    qx = np.asarray(history["quad_x_m"], dtype=float)
    qy = np.asarray(history["quad_y_m"], dtype=float)
    rx, xy = _reference_x_and_xy_error(history, qx, qy)
    after = t >= maneuver_end_s - 1e-9
    sat = np.asarray(history["saturated"], dtype=float) if "saturated" in history else np.zeros(n)
    tilt = _tilt(history) if n else None
    stable, why = _stability(history, t, swing, sat, tilt, maneuver_end_s=maneuver_end_s, duration_s=duration_s,
                             diverged=diverged)
    return {
        "controller": controller,
        "scenario": scenario,
        "max_swing_deg": _finite_max(swing),
        "residual_swing_deg": _finite_max(swing[after]) if after.any() else None,
        "time_to_damp_3deg_s": _time_to_damp(t, swing, 3.0) if n else None,
        "time_to_damp_1deg_s": _time_to_damp(t, swing, 1.0) if n else None,
        "max_xy_error_m": _finite_max(xy),
        "rms_xy_error_m": _rms(xy[np.isfinite(xy)]),
        "max_quad_displacement_m": _finite_max(np.abs(qx - rx)),
        "max_oscil_force_n": _max_oscillation_force_N(history),
        "motor_saturation_fraction": float(np.mean(sat > 0.5)) if n else None,
        "stable": None if stable is None else bool(stable),
        **({"stable_reason": why, **(_handback(history, swing, tilt) if n else {})} if details else {}),
        "sim_time_s": round(float(t[-1]), 6) if n else 0.0,
        "wall_time_s": None if wall_time_s is None else float(wall_time_s),
    }


def _finite_max(a: np.ndarray) -> float | None:
    """The largest finite value of ``a``, or None when there is none."""
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _reference_x_and_xy_error(history: Mapping[str, np.ndarray], qx: np.ndarray,
                              qy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The reference x [m] (the held start position without ``ref_x_m``) and the horizontal error [m]
    (``xy_error_m`` when recorded, else the distance to ``ref_x_m``, ``ref_y_m``)."""
    n = len(qx)
    rx = np.asarray(history["ref_x_m"], dtype=float) if "ref_x_m" in history else np.full(n, qx[0] if n else 0)
    ry = np.asarray(history["ref_y_m"], dtype=float) if "ref_y_m" in history else np.full(n, qy[0] if n else 0)
    if "xy_error_m" in history:
        return rx, np.asarray(history["xy_error_m"], dtype=float)
    return rx, np.hypot(qx - rx, qy - ry)


def _max_oscillation_force_N(history: Mapping[str, np.ndarray]) -> float | None:
    """``max |k^oscil f^oscil|`` [N] (Fig. 3.10), None without the ``f_oscil_{0,1,2}_N`` columns."""
    if not all(f"f_oscil_{i}_N" in history for i in range(3)):
        return None
    return _finite_max(np.sqrt(sum(np.asarray(history[f"f_oscil_{i}_N"], dtype=float) ** 2 for i in range(3))))


@dataclass(frozen=True)
class _Tilt:
    """Tilt of the body z axis from the vertical per row, ``deg`` = ``arccos R_IQ[2, 2]`` (eq. (3.2)),
    and ``flipped``: that axis above the horizon at some row (``R_IQ[2, 2] <= 0``, or NaN)."""

    deg: np.ndarray
    flipped: bool


def _tilt(history: Mapping[str, np.ndarray]) -> _Tilt | None:
    """The run's :class:`_Tilt`, None without the ``quad_qw..quad_qz`` columns."""
    if not all(k in history for k in ("quad_qw", "quad_qx", "quad_qy", "quad_qz")):
        return None
    qx_, qy_ = np.asarray(history["quad_qx"], dtype=float), np.asarray(history["quad_qy"], dtype=float)
    r33 = 1.0 - 2.0 * (qx_ ** 2 + qy_ ** 2)      # (3.2): z-z element of R_IQ
    return _Tilt(np.degrees(np.arccos(np.clip(r33, -1.0, 1.0))), bool(np.any(~(r33 > 0.0))))


def _stability(history: Mapping[str, np.ndarray], t: np.ndarray, swing: np.ndarray, sat: np.ndarray,
               tilt: _Tilt | None, *, maneuver_end_s: float, duration_s: float | None,
               diverged: bool) -> tuple[bool | None, str]:
    """``stable`` and its reason: the rules at any time, then (if none failed) the end's (swing_verdict)."""
    n = len(t)
    finite = bool(n) and all(np.all(np.isfinite(np.asarray(history[k], dtype=float)))
                             for k in ("swing_angle_deg", "quad_x_m", "quad_y_m"))
    stable: bool | None = finite and not diverged
    why = "" if stable else ("diverged" if diverged else "non-finite values")
    if duration_s is not None and n and t[-1] < duration_s - 1e-6:
        stable, why = False, f"stopped at {t[-1]:.3g} s of {duration_s:.3g} s"
    if tilt is not None and tilt.flipped:
        stable, why = False, "flipped (body z axis above the horizon)"
    if n:
        last_s = t >= t[-1] - 1.0
        if t[-1] >= 1.0 and np.all(sat[last_s] > 0.5):
            stable, why = False, "motors saturated for the whole last second"
    if stable:
        stable, why = swing_verdict(t, swing, maneuver_end_s or 0.0) if n else (None, "no history")
    return stable, why


def _handback(history: Mapping[str, np.ndarray], swing: np.ndarray,
              tilt: _Tilt | None) -> dict[str, Any]:
    """The ``handback_*`` keys: speed, tilt and swing at the last row (None where not finite)."""
    handback: dict[str, Any] = {}
    if all(f"quad_v{a}_m_s" in history for a in "xyz"):
        v = np.array([float(np.asarray(history[f"quad_v{a}_m_s"], dtype=float)[-1]) for a in "xyz"])
        handback["handback_speed_m_s"] = float(np.linalg.norm(v)) if np.all(np.isfinite(v)) else None
    if tilt is not None:
        handback["handback_tilt_deg"] = float(tilt.deg[-1]) if np.isfinite(tilt.deg[-1]) else None
    handback["handback_swing_deg"] = float(swing[-1]) if np.isfinite(swing[-1]) else None
    return handback
