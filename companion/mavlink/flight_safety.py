"""The flight's safety gates and honest outcome, used by ``companion.mavlink.flight``.

* :func:`preflight` - before OFFBOARD: read the PX4 limits from the vehicle
  (``companion.mavlink.px4_params``), build the envelope (``companion.envelope``, tightened by the
  schedule's ``[limits]``) and run the pre-flight check (``companion.preflight``) from the
  measured start position. A failing schedule is refused (exit 2) unless ``--force``.
* :class:`FlightGuard` - in flight: the replan validator for the scheduler (a replan that fails
  holds position, exit 5), the envelope monitor (breach: HOLD or LAND, exit 6), the reason a
  vehicle left OFFBOARD (its STATUSTEXTs since OFFBOARD and the new mode), and a companion
  stall (its own monotonic clock jumped: exit 8, not "link lost"). The flight takes these as
  hooks (:meth:`FlightGuard.preflight_check`, :meth:`FlightGuard.monitors`,
  :meth:`FlightGuard.validate_replan`); the guard sees the flight only through
  :class:`GuardedFlight` and never imports ``companion.mavlink.flight``.
* :func:`summary_lines` - the summary printed at the end of every flight (the same keys are in
  metrics.json).
"""
from __future__ import annotations

import math
import time
from typing import Any, Protocol

import numpy as np

from companion.exitcodes import ExitCode


async def preflight(vlink, schedule, config, start_position, log, *, force: bool = False) -> tuple[Any, Any, dict]:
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
    from companion.schedule import MAX_HOLD_S, end_motion_problem
    if config.duration_s is None and not config.hold_s <= MAX_HOLD_S:
        raise ValueError(f"--hold-s: at most {MAX_HOLD_S:g} s, got {config.hold_s:g}")
    if config.duration_s is not None and not config.duration_s <= schedule.end_time_s + MAX_HOLD_S:
        raise ValueError(f"duration {config.duration_s:g} s: at most {MAX_HOLD_S:g} s after the last maneuver")
    # a schedule flown from hover is handed back at its end: it must end at rest (a thesis scenario,
    # started at its own velocity and ended at its fixed duration, is the thesis's run and is judged)
    moving = end_motion_problem(schedule, shaped_stop=bool(getattr(config, "shaped_stop", False)))
    if config.check_start_velocity_m_s is not None:
        moving = None
    log(f"limits: horizontal {envelope.max_horizontal_speed_m_s:g} m/s, climb {envelope.max_climb_speed_m_s:g} "
        f"m/s, descent {envelope.max_descent_speed_m_s:g} m/s, tilt {envelope.max_tilt_deg:g} deg"
        + (f" (PX4 defaults for {', '.join(missing)}: not reported by the vehicle)" if missing else ""))
    period = config.shaper_period_s if config.shaper_period_s is not None else vehicle.swing_period_s
    end_s = config.duration_s if config.duration_s is not None else schedule.end_time_s + config.hold_s
    report = check_schedule(schedule, envelope, period_s=period, g=vehicle.gravity_m_s2,
                            start_position=start_position,
                            start_velocity=config.check_start_velocity_m_s or (0.0, 0.0, 0.0), end_s=end_s)
    if moving:
        if force or not report.ok:      # --force flies it; a failing check is refused with its own lines
            log(("WARNING (--force): " if force else "") + moving)
        else:
            raise ValueError(moving + "; nothing flown (--force flies it anyway)")
    return envelope, report, px4


class GuardedFlight(Protocol):
    """What the gates use of the flight (``companion.mavlink.flight.Flight`` has all of it)."""
    vlink: Any                   # the VehicleLink: statustexts, telemetry, last_state_monotonic, clock_offset_s
    schedule: Any
    config: Any                  # FlightConfig
    clock: Any
    scheduler: Any               # ManeuverScheduler or None
    stopper: Any                 # the shaped stop (FlightStopper.on_breach)
    abort_mode: str
    #: monotonic time of the flight's watchdog's last round
    watchdog_beat: float

    @property
    def last_row(self) -> dict[str, float] | None: ...

    def log(self, text: str) -> None: ...


class FlightGuard:
    """The in-flight gates of one flight (module docstring).

    The flight runs :meth:`preflight_check` first among its pre-flight checks, :meth:`monitors` first
    on every tick, and :meth:`validate_replan` as its scheduler's validator.
    """

    def __init__(self, flight: GuardedFlight, *, force: bool = False):
        self.flight = flight
        self.force = bool(force)
        self.envelope = None
        self.monitor = None
        self.report = None
        self.px4_params: dict[str, float] = {}
        self.replans = 0
        self.replan_failures: list[str] = []
        self.breach = None
        self.statustext_index = 0
        self.mode_lost_texts: list[str] = []
        self._min_offset: float | None = None
        self._replan_check = None              # set by the pre-flight check (the envelope is known then)

    # -- pre-flight ----------------------------------------------------------------
    async def preflight_check(self, flight, tel) -> None:
        """Refuse (exit 2) a schedule that fails the pre-flight check, unless ``force``."""
        from companion.envelope import EnvelopeMonitor
        from companion.mavlink.flight_config import FlightAbort

        try:
            self.envelope, self.report, self.px4_params = await preflight(
                flight.vlink, flight.schedule, flight.config, tel.position.copy(), flight.log, force=self.force)
        except ValueError as exc:              # a [limits] value looser than the vehicle's, ...
            raise FlightAbort(int(ExitCode.BAD_INPUT), str(exc)) from None
        self.monitor = EnvelopeMonitor(self.envelope)
        self.statustext_index = len(flight.vlink.statustexts)
        r = self.report
        if r is not None and not r.ok:
            for line in r.lines():
                flight.log(("WARNING (--force): " if self.force else "") + line)
            if not self.force:
                raise FlightAbort(int(ExitCode.BAD_INPUT), f"pre-flight check: {r.summary().split(': ', 1)[1]}; "
                                  "nothing flown (--force flies it anyway)")
            flight.log(f"WARNING: --force: flying {r.source}, which fails the pre-flight check "
                       f"({len(r.lines())} maneuver(s)); the envelope monitor stays on")
        elif r is not None:
            flight.log(r.summary())
        if flight.scheduler is not None and not self.force:
            end_s = flight.config.duration_s if flight.config.duration_s is not None else \
                flight.scheduler.end_time_s + flight.config.hold_s
            self._replan_check = self.validator(end_s)
        elif flight.scheduler is not None:
            self._replan_check = self._count_only

    # -- replans ---------------------------------------------------------------
    def validate_replan(self, index, traj, t_start_s, t_until_s, start_position) -> list[str]:
        """The scheduler's validator: before the pre-flight check no replan is checked or counted."""
        if self._replan_check is None:
            return []
        return self._replan_check(index, traj, t_start_s, t_until_s, start_position)

    def _count_only(self, index, traj, t_start_s, t_until_s, start_position):
        self.replans += 1
        return []

    def validator(self, end_s: float):
        """A ``ManeuverScheduler`` validator that counts the replans and checks each one."""
        from companion.preflight import replan_validator

        check = replan_validator(self.envelope, self.flight.config.vehicle.gravity_m_s2, end_s)

        def validate(index, traj, t_start_s, t_until_s, start_position):
            self.replans += 1
            problems = check(index, traj, t_start_s, t_until_s, start_position)
            if problems:
                self.replan_failures += problems
            return problems
        return validate

    # -- per-tick monitors ---------------------------------------------------------
    def monitors(self) -> list:
        """The per-tick monitors, in order: stall (exit 8), OFFBOARD (exit 4), envelope (exit 6)."""
        return [self.stall_monitor, self.offboard_monitor, self.envelope_monitor]

    def stall_monitor(self, flight, tel, t_flight: float) -> None:
        """The companion's own loop did not run for longer than the link timeout: say so (exit 8)."""
        from companion.mavlink.flight_config import FlightAbort

        gap = time.monotonic() - flight.watchdog_beat
        if gap > flight.config.link_timeout_s:
            raise FlightAbort(int(ExitCode.COMPANION_STALLED), stall_reason(gap, flight))

    def offboard_monitor(self, flight, tel, t_flight: float) -> None:
        """The vehicle left OFFBOARD: exit 4 with its STATUSTEXT(s) since OFFBOARD and the new mode."""
        from companion.mavlink.flight_config import FlightAbort

        if tel.mode != "OFFBOARD":
            vl = flight.vlink
            texts = list(vl.statustexts[self.statustext_index:])[-3:]
            self.mode_lost_texts = texts
            said = "; ".join(f"'{t}'" for t in texts) if texts else "no STATUSTEXT from the vehicle"
            raise FlightAbort(int(ExitCode.MODE_LOST),
                              f"vehicle left OFFBOARD for {tel.mode}: {said}; companion stopped")

    def envelope_monitor(self, flight, tel, t_flight: float) -> None:
        """Tracking error, swing, tilt, quadrotor and payload floors, telemetry age (how late the last state
        arrived, :meth:`telemetry_lag_s`, against ``max_telemetry_age_s``) (exit 6; HOLD, or LAND if configured)."""
        from companion.mavlink.flight_config import FlightAbort

        r = flight.last_row                    # the previous tick's estimate and reference (10 ms old)
        if self.monitor is None or r is None:
            return
        cam = r.get("camera_ok", 0.0) > 0.5
        pay = np.array([r.get("payload_est_x_m"), r.get("payload_est_y_m"), r.get("payload_est_z_m")], float)
        ref = np.array([r.get("ref_x_m"), r.get("ref_y_m"), r.get("ref_z_m")], float)
        b = self.monitor.update(t_flight, tel.position, tel.quaternion, ref,
                                swing_deg=r.get("swing_angle_est_deg") if cam else None,
                                payload_position=pay if cam else None,
                                telemetry_age_s=self.telemetry_lag_s(flight, tel))
        if b is not None:
            if self.envelope.on_breach == "STOP" and flight.stopper.on_breach(b):   # stop shaped
                self.breach = self.breach or b
                return
            self.breach = b
            if self.envelope.on_breach == "LAND":
                flight.abort_mode = "LAND"
            raise FlightAbort(int(ExitCode.ENVELOPE_BREACH), b.message)

    def telemetry_lag_s(self, flight, tel) -> float | None:
        """How late the latest state telemetry arrived [s]: its (arrival wall time - vehicle time stamp)
        minus the smallest such offset of the flight (the link's fastest delivery). A state that arrived
        ``max_telemetry_age_s`` late is too old to show a vehicle losing control. Only on the
        wall clock at real-time speed (elsewhere the two clocks do not run together: None, not checked).
        A link that falls silent is the watchdog's (exit 3), not this."""
        from companion.mavlink.clocks import RealtimeClock

        clock = flight.clock
        arrival = getattr(flight.vlink, "last_state_monotonic", math.nan)
        if not (isinstance(clock, RealtimeClock) and clock.speed == 1.0 and math.isfinite(arrival)
                and math.isfinite(tel.t_s)):
            return None
        # on the link's continuous clock: a vehicle reboot restarts tel.t_s, not the state's lateness
        offset = arrival - (float(tel.t_s) + float(getattr(flight.vlink, "clock_offset_s", 0.0)))
        if self._min_offset is None or offset < self._min_offset:
            self._min_offset = offset
        return offset - self._min_offset

    # -- outcome -----------------------------------------------------------------------
    def metrics(self) -> dict[str, Any]:
        r = self.report
        m: dict[str, Any] = {
            "preflight_ok": None if r is None else bool(r.ok),
            "preflight_violations": [] if r is None else r.lines(),
            "preflight_forced": self.force,
            "px4_params": dict(self.px4_params),
            "replans": self.replans, "replan_failures": list(self.replan_failures),
            "envelope_breach": None if self.breach is None else self.breach.message,
            "envelope_on_breach": None if self.envelope is None else self.envelope.on_breach,
            "vehicle_statustexts": list(self.flight.vlink.statustexts[self.statustext_index:])[-10:],
            "vehicle_statustexts_at_mode_loss": list(self.mode_lost_texts),
        }
        if self.monitor is not None:
            m.update(self.monitor.margins())
        return m


def stall_reason(gap_s: float, flight) -> str:
    return (f"companion stalled: its own clock jumped {gap_s:.2f} s (this process did not run; the link was "
            f"not at fault); schedule stopped, HOLD commanded (vehicle mode {flight.vlink.telemetry.mode})")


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
    if not m.get("sim_time_s"):
        return [f"summary: exit {code} ({name}): {m.get('exit_reason')}",
                f"  nothing flown; link loss {f('link_loss_fraction', '{:.1%}')}; final mode {m.get('final_mode')}"]
    return [
        f"summary: exit {code} ({name}): {m.get('exit_reason')}",
        f"  XY error max {f('max_xy_error_m', unit=' m')}, RMS {f('rms_xy_error_m', unit=' m')}; "
        f"swing max {f('max_swing_deg', unit=' deg')}, residual {f('residual_swing_deg', unit=' deg')}; "
        f"stable {m.get('stable')}" + (f" ({m['stable_reason']})" if m.get("stable_reason") else ""),
        f"  hand-back: speed {f('handback_speed_m_s', unit=' m/s')}, tilt {f('handback_tilt_deg', unit=' deg')}, "
        f"swing {f('handback_swing_deg', unit=' deg')}",
        f"  link loss {f('link_loss_fraction', '{:.1%}')}; replans {m.get('replans', 0)}; "
        f"final mode {m.get('final_mode')}",
        f"  envelope margins (limit - worst): {margins or '--'}",
    ]
