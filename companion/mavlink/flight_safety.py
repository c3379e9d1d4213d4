"""The flight's safety gates and honest outcome (issue 13), used by ``companion.mavlink.flight``.

* :func:`preflight` - before OFFBOARD: read the PX4 limits from the vehicle
  (``companion.mavlink.px4_params``), build the envelope (``companion.envelope``, tightened by the
  schedule's ``[limits]``) and run the pre-flight check (``companion.preflight``) from the
  measured start position. A failing schedule is refused (exit 2) unless ``--force``.
* :class:`FlightGuard` - in flight: the replan validator for the scheduler (a replan that fails
  holds position, exit 5), the envelope monitor (breach: HOLD or LAND, exit 6), the reason a
  vehicle left OFFBOARD (its STATUSTEXTs since OFFBOARD and the new mode), and a companion
  stall (its own monotonic clock jumped: exit 8, not "link lost").
* :func:`summary_lines` - the summary printed at the end of every flight (the same keys are in
  metrics.json).
"""
from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from companion.exitcodes import ExitCode


async def preflight(vlink, schedule, config, start_position, log) -> tuple[Any, Any, dict]:
    """Envelope and pre-flight report for ``schedule`` flown from ``start_position``.

    Returns ``(envelope, report, px4_params)``; ``report`` is None without a schedule.
    Raises ``ValueError`` for a ``[limits]`` value looser than the vehicle's.
    """
    from companion.envelope import PX4_PARAMS, Envelope
    from companion.mavlink.px4_params import read_params
    from companion.preflight import check_schedule

    vehicle = config.vehicle
    px4 = await read_params(vlink, PX4_PARAMS, timeout_s=config.param_timeout_s)
    missing = [n for n in PX4_PARAMS if n not in px4]
    envelope = Envelope.from_vehicle(vehicle, px4)
    if schedule is None:
        return envelope, None, px4
    envelope = envelope.tightened(schedule.limits_dict, schedule.source)
    log(f"envelope: horizontal {envelope.max_horizontal_speed_m_s:g} m/s, climb {envelope.max_climb_speed_m_s:g} "
        f"m/s, descent {envelope.max_descent_speed_m_s:g} m/s, tilt {envelope.max_tilt_deg:g} deg"
        + (f" (PX4 defaults for {', '.join(missing)}: not reported by the vehicle)" if missing else ""))
    period = config.shaper_period_s if config.shaper_period_s is not None else vehicle.swing_period_s
    end_s = config.duration_s if config.duration_s is not None else schedule.end_time_s + config.hold_s
    report = check_schedule(schedule, envelope, period_s=period, g=vehicle.gravity_m_s2,
                            start_position=start_position,
                            start_velocity=config.check_start_velocity_m_s or (0.0, 0.0, 0.0), end_s=end_s)
    return envelope, report, px4


class FlightGuard:
    """In-flight gates of one flight (module docstring)."""

    def __init__(self, envelope, config, stall_s: float):
        from companion.envelope import EnvelopeMonitor

        self.envelope = envelope
        self.monitor = EnvelopeMonitor(envelope)
        self.config = config
        self.stall_s = float(stall_s)
        self.replans = 0
        self.replan_failures: list[str] = []
        self.breach = None
        self.statustext_index = 0
        self.mode_lost_texts: list[str] = []
        self.largest_gap_s = 0.0
        self._last_beat = time.monotonic()

    # -- replans ---------------------------------------------------------------
    def validator(self, end_s: float):
        """A ``ManeuverScheduler`` validator that counts the replans and checks each one."""
        from companion.preflight import replan_validator

        check = replan_validator(self.envelope, self.config.vehicle.gravity_m_s2, end_s)

        def validate(index, traj, t_start_s, t_until_s, start_position):
            self.replans += 1
            problems = check(index, traj, t_start_s, t_until_s, start_position)
            if problems:
                self.replan_failures += problems
            return problems
        return validate

    # -- envelope ----------------------------------------------------------------
    def check_tick(self, t_flight: float, tel, reference_position, swing_est_deg, payload_est_position, from_cam):
        """The envelope monitor on one control tick; returns the breach (once) or None."""
        pay = payload_est_position if from_cam else None
        swing = swing_est_deg if from_cam else None
        b = self.monitor.update(t_flight, tel.position, tel.quaternion, reference_position,
                                swing_deg=swing, payload_position=pay)
        if b is not None and self.breach is None:
            self.breach = b
            return b
        return None

    # -- OFFBOARD lost -------------------------------------------------------------
    def mark_offboard(self, vlink) -> None:
        """Remember which STATUSTEXTs came before OFFBOARD was ours."""
        self.statustext_index = len(vlink.statustexts)

    def mode_lost_reason(self, vlink) -> str:
        texts = list(vlink.statustexts[self.statustext_index:])[-3:]
        self.mode_lost_texts = texts
        said = "; ".join(f"'{t}'" for t in texts) if texts else "no STATUSTEXT from the vehicle"
        return f"vehicle left OFFBOARD for {vlink.telemetry.mode}: {said}; companion stopped"

    # -- stalls ------------------------------------------------------------------------
    def beat(self) -> float:
        """Called by the watchdog every few ms: the gap since the previous call [s] (wall clock)."""
        now = time.monotonic()
        gap = now - self._last_beat
        self._last_beat = now
        self.largest_gap_s = max(self.largest_gap_s, gap)
        return gap

    def stalled(self, gap_s: float) -> bool:
        """The companion itself did not run for longer than the link timeout."""
        return gap_s > self.stall_s

    # -- outcome -----------------------------------------------------------------------
    def metrics(self) -> dict[str, Any]:
        e = self.envelope
        m = {"replans": self.replans, "replan_failures": list(self.replan_failures),
             "envelope_breach": None if self.breach is None else self.breach.message,
             "envelope_on_breach": e.on_breach, "companion_largest_gap_s": self.largest_gap_s,
             "vehicle_statustexts_at_mode_loss": list(self.mode_lost_texts)}
        m.update(self.monitor.margins())
        return m


def summary_lines(m: dict[str, Any]) -> list[str]:
    """The end-of-flight summary (the same keys are in metrics.json)."""
    def f(key, fmt="{:.3g}", unit=""):
        v = m.get(key)
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return "--"
        return fmt.format(v) + unit

    code = m.get("exit_code")
    name = ExitCode(code).name if code in {int(c) for c in ExitCode} else str(code)
    margins = ", ".join(f"{k[len('envelope_margin_'):]} {v:+.3g}" for k, v in sorted(m.items())
                        if k.startswith("envelope_margin_") and isinstance(v, (int, float)) and np.isfinite(v))
    return [
        f"summary: exit {code} ({name}): {m.get('exit_reason')}",
        f"  XY error max {f('max_xy_error_m', unit=' m')}, RMS {f('rms_xy_error_m', unit=' m')}; "
        f"swing max {f('max_swing_deg', unit=' deg')}, residual {f('residual_swing_deg', unit=' deg')}; "
        f"stable {m.get('stable')}",
        f"  link loss {f('link_loss_fraction', '{:.1%}')}; replans {m.get('replans', 0)}; "
        f"final mode {m.get('final_mode')}",
        f"  envelope margins (limit - worst): {margins or '--'}",
    ]
