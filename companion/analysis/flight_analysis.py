"""A PX4 flight and the companion's log of it, on one time axis: alignment, maneuvers, swing, PX4's thrust margin.

Pure math on arrays (no I/O); ``companion.analysis.report`` reads the logs and writes the figures.

Time axis: PX4's boot time [s] (a ULog ``timestamp`` [us] / 1e6; in lockstep SITL the simulator's
``time_usec``). The companion stamps each history row with ``vehicle_t_s``, the time stamp of the
vehicle telemetry (LOCAL_POSITION_NED / ATTITUDE ``time_boot_ms``, ODOMETRY ``time_usec``) the row
used, which PX4 fills from the same clock: the two logs share it, no offset is fitted.
:func:`clock_check` measures that claim on every log: the offset that best lines up the companion's
``quad_x_m``/``quad_y_m`` with PX4's ``vehicle_local_position`` x/y and the RMS difference at offset 0.

Maneuvers come from the history's ``maneuver_index`` (1..n while maneuver k is the active one) and
``maneuvering`` (1 while the shaped reference moves): maneuver k ends at the last row with
``maneuvering`` = 1 before the next maneuver starts or the motion stops. The residual swing of a
maneuver is the maximum swing angle from its end to the next maneuver's start (or the log's end),
the companion's own definition (``companion.metrics``: maximum at or after ``maneuver_end_s``) per
maneuver. A maneuver followed within half a swing period by the next has no residual (``None``):
its swing has not peaked before the next maneuver moves the vehicle again.

Thrust margin: ``1 - max_i u_i`` with ``u_i`` PX4's normalised motor commands (``actuator_motors.control``,
0..1): the fraction of full thrust left on the most loaded motor; negative never, 0 at saturation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Maneuver:
    """One maneuver of the companion's schedule, in PX4's clock [s]."""

    index: int
    start_s: float           # first row of the maneuver
    end_s: float             # last row with the reference moving
    window_end_s: float      # next maneuver's start, or the end of the log


def maneuvers(t_s: np.ndarray, maneuver_index: np.ndarray, maneuvering: np.ndarray) -> list[Maneuver]:
    """The maneuvers of a history (times ``t_s`` on PX4's clock)."""
    t = np.asarray(t_s, dtype=float)
    k = np.nan_to_num(np.asarray(maneuver_index, dtype=float), nan=0.0).astype(int)
    moving = np.nan_to_num(np.asarray(maneuvering, dtype=float), nan=0.0) > 0.5
    out = []
    ids = [int(i) for i in np.unique(k) if i > 0]
    for j, idx in enumerate(ids):
        rows = np.nonzero(k == idx)[0]
        first = rows[0]
        nxt = np.nonzero(k == ids[j + 1])[0][0] if j + 1 < len(ids) else len(t)
        span = np.arange(first, nxt)
        moving_rows = span[moving[span]]
        last = moving_rows[-1] if len(moving_rows) else first
        out.append(Maneuver(idx, float(t[first]), float(t[last]), float(t[nxt]) if nxt < len(t) else float(t[-1])))
    return out


def residual_swing_deg(t_s: np.ndarray, swing_deg: np.ndarray, m: Maneuver, is_last: bool,
                       min_window_s: float = 0.0) -> float | None:
    """Maximum swing from the end of ``m`` to the next maneuver's start (the last: to the log's end); None when
    that window is shorter than ``min_window_s`` (back-to-back maneuvers: the swing's peak has not come)."""
    t = np.asarray(t_s, dtype=float)
    s = np.asarray(swing_deg, dtype=float)
    sel = (t >= m.end_s - 1e-9) & ((t <= t[-1]) if is_last else (t < m.window_end_s - 1e-9))
    if not is_last and m.window_end_s - m.end_s < max(min_window_s, 1e-9):
        return None
    vals = s[sel & np.isfinite(s)]
    return float(np.max(vals)) if len(vals) else None


def clock_check(t_companion_s, x_companion, y_companion, t_px4_s, x_px4, y_px4,
                max_offset_s: float = 1.0, step_s: float = 0.002) -> dict[str, float]:
    """The shared-clock check: RMS horizontal difference [m] between the companion's quadrotor position and
    PX4's at offset 0, and the offset [s] (PX4 time = companion time + offset) minimising it on a grid."""
    tc = np.asarray(t_companion_s, dtype=float)
    xc, yc = np.asarray(x_companion, dtype=float), np.asarray(y_companion, dtype=float)
    tp = np.asarray(t_px4_s, dtype=float)
    ok = np.isfinite(tc) & np.isfinite(xc) & np.isfinite(yc) & (tc >= tp[0]) & (tc <= tp[-1])
    if ok.sum() < 2:
        raise ValueError("the companion's log does not overlap PX4's in time (not the same flight, or not "
                         "stamped in the vehicle's clock)")
    tc, xc, yc = tc[ok], xc[ok], yc[ok]

    def rms(off: float) -> float:
        return float(np.sqrt(np.mean((np.interp(tc + off, tp, x_px4) - xc) ** 2
                                     + (np.interp(tc + off, tp, y_px4) - yc) ** 2)))

    offsets = np.arange(-max_offset_s, max_offset_s + step_s / 2, step_s)
    errs = np.array([rms(o) for o in offsets])
    best = int(np.argmin(errs))
    return {"clock_offset_s": round(float(offsets[best]), 6), "clock_offset_rms_m": float(errs[best]),
            "aligned_position_rms_m": rms(0.0), "aligned_samples": int(ok.sum())}


def thrust_margin(motor_controls: np.ndarray) -> np.ndarray:
    """``1 - max_i u_i`` per sample of PX4's normalised motor commands ``(n, motors)`` (NaN rows stay NaN)."""
    u = np.asarray(motor_controls, dtype=float)
    with np.errstate(invalid="ignore"):
        return 1.0 - np.nanmax(np.where(np.isfinite(u), u, -np.inf), axis=1)


def offline_swing_frequency(t_s, payload_position_m, quad_position_m, quad_velocity_m_s, quad_quaternion,
                            quad_body_rate_rad_s, camera_ok, quad_attachment_m, initial_period_s: float,
                            g: float) -> dict[str, float | bool | int]:
    """The in-flight estimator (``companion.estimation.swing_frequency``, the one adaptive shaping runs) over
    the log's rows: the camera's payload estimate relative to the cable's mount
    (``companion.adaptive_shaping.pivot_relative``, eqs. (3.2), (3.4)) and the mount's velocity; rows without
    a camera estimate are gaps. The prior ``initial_period_s`` is the vehicle's T_d (eq. (3.20)). Returns its
    last estimate."""
    from companion.adaptive_shaping import pivot_relative
    from companion.estimation.swing_frequency import SwingFrequencyEstimator
    est = SwingFrequencyEstimator(initial_period_s, g=g)
    e = est.estimate()
    for i in range(len(t_s)):
        if not camera_ok[i] > 0.5:
            continue
        rel = pivot_relative({"quad_position": quad_position_m[i], "quad_velocity": quad_velocity_m_s[i],
                              "quad_quaternion": quad_quaternion[i], "quad_body_rate": quad_body_rate_rad_s[i],
                              "payload_position": payload_position_m[i]}, quad_attachment_m)
        if rel is None:
            continue
        e = est.update(float(t_s[i]), rel[0], rel[1])
    return {"swing_frequency_hz": e.frequency_hz, "swing_period_s": e.period_s, "swing_damping_ratio": e.damping_ratio,
            "swing_cable_length_m": e.cable_length_m, "swing_frequency_relative_std": e.relative_std,
            "swing_excitation_periods": e.excitation_periods, "swing_frequency_confident": bool(e.confident),
            "swing_frequency_samples": int(e.samples)}


def finite_max(x) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if len(x) else None


def finite_min(x) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.min(x)) if len(x) else None


def finite_last(x) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x[-1]) if len(x) else None


def rms(x) -> float | None:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(math.sqrt(np.mean(x * x))) if len(x) else None
