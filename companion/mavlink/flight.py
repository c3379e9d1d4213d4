"""The offboard flight: one cancellable sequence, a fixed-rate control task, monitors (thesis sec. 5.1, 5.3, 5.5).

One :class:`Flight` flies one maneuver schedule (Algorithm 4) against one
vehicle on a :class:`companion.mavlink.link.VehicleLink`, all in asyncio:

1. wait for the vehicle's heartbeat, read AUTOPILOT_VERSION (an output level the vehicle cannot
   take: exit 2), request the telemetry it needs (MAV_CMD_SET_MESSAGE_INTERVAL; kept at rate in
   flight by the stream keeper) and wait for a complete state; with ``arm`` on the ground wait
   until the vehicle is ready (``companion.mavlink.autopilot.readiness_missing``), arm (retried
   while TEMPORARILY_REJECTED) and take off; measure heights from home from then on
   (``Flight._set_height_reference``); run the pre-flight checks (``Flight.preflight_checks``);
2. pre-stream setpoints holding the current position (PX4 refuses OFFBOARD
   without a live setpoint stream), then switch to OFFBOARD (MAV_CMD_DO_SET_MODE
   with the PX4 custom mode) and arm if asked;
3. fly the schedule from the measured state (Algorithm 4: every maneuver is
   planned from the state measured when it comes due), hold at the end for
   ``hold_s``; a schedule that ends moving, or a thesis scenario whose window
   (``duration_s``) ends with the vehicle moving, is first brought to rest by the
   shaped stop (``companion.mavlink.flight_stop``), then held at rest;
4. hand back to HOLD (or LAND: then wait until EXTENDED_SYS_STATE reports
   ON_GROUND and the heartbeat disarmed, at most ``land_timeout_s``). A vehicle
   handed back moving is not exit 0 (``flight_report.flight_metrics``).

Steps 1-4 are one task (the *sequence*). Everything that ends a flight early
calls :meth:`Flight.abort`, which holds the position where the vehicle is and
cancels the sequence: the link watchdog (telemetry silent for more than
``link_timeout_s`` -> exit 3 "link lost"), Ctrl-C (SIGINT -> exit 130), a crashed
control task (exit 1), and the per-tick monitors (``Flight.monitors``; the
safety gates' ones: a stalled companion -> exit 8, the vehicle left OFFBOARD -> exit 4, an envelope
breach -> exit 6). A monitor or a pre-flight
check raises :class:`FlightAbort` with the exit code. After an abort the
control task keeps streaming the hold while OFFBOARD is handed back to HOLD.

Modules: ``clocks`` (clocks and the rate loop), ``messages`` (the command
encoders), ``flight_config`` (FlightConfig, FlightResult, FlightAbort, exit codes),
``flight_report`` (history.csv, metrics.json, plots), this module (the sequence
and the control task).

Output levels (``FlightConfig.output``):

* ``setpoint``: SET_POSITION_TARGET_LOCAL_NED with the shaped position,
  velocity and acceleration (and the held yaw); PX4's controllers track it.
  No slungload controller runs; the payload estimate is logged only.
* ``attitude``: the controller's oscillation, position and desired-attitude
  stages (eqs. (3.21)-(3.41), Appendix A) on the companion;
  SET_ATTITUDE_TARGET with ``q^Qd``, the flatness body rates ``omega^Qdf`` and
  the normalised thrust of ``F^thrust = f^des . h`` (eq. (3.38)).
* ``actuator``: all of the controller including allocation and saturation
  (eq. (3.48)); SET_ACTUATOR_CONTROL_TARGET group 0 as PX4 v1.13's mixer reads it (roll,
  pitch, yaw, thrust that make its stock mixer drive each motor at the commanded pulse;
  ``companion.mavlink.output_mapping`` section 3). Refused before arming (exit 2) on PX4 >= 1.14
  (AUTOPILOT_VERSION) and on a v1.13 lockstep build (on the ground, disarmed, in OFFBOARD, its
  ACTUATOR_CONTROL_TARGET does not echo the commands streamed, :meth:`Flight._probe_actuator_offboard`).
* ``motors``: the same controller, group 0 = the four motor commands (a passthrough mixer,
  sim_bridge's vehicle).

A command that is not finite is never sent: the last finite command is
repeated instead and counted (``nonfinite_commands``).

Safety gates (``companion.mavlink.flight_safety``, a :class:`FlightGuard` built by every flight, which
takes its pre-flight check, its monitors and its replan validator as hooks): the pre-flight
check of the schedule before anything is streamed (refused: exit 2 unless ``FlightConfig.force``),
the same check on every in-flight replan (exit 5, position held), the envelope monitor (exit 6,
HOLD or LAND), the vehicle's reason when it leaves OFFBOARD (exit 4), a stalled companion (exit 8).

Exit codes (``FlightResult.exit_code``): the table of ``companion.exitcodes`` (0 done, 1 failed,
2 refused, 3 link lost, 4 OFFBOARD lost, 5 replan refused, 6 envelope breach, 7 not stable,
8 companion stalled, 130 interrupted).
"""
from __future__ import annotations

import asyncio
import inspect
import math
import sys
import time
from typing import Any, Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion import history_schema as hs
from companion.control.interface import ControlOutput, Reference
from companion.estimation.camera import CameraPayloadSource
from companion.exitcodes import ExitCode
from companion.frames import angle_from_down_deg, quat_to_euler, quat_to_rotation
from companion.mavlink import flight_handover, flight_prepare
from companion.mavlink.clocks import RateLoop, RealtimeClock, VehicleClock
from companion.mavlink.flight_config import (EXIT_FAILED, EXIT_INTERRUPTED, EXIT_LINK_LOST, EXIT_MODE_LOST, EXIT_OK,
                                             FlightAbort, FlightConfig, FlightResult)
from companion.mavlink.messages import (actuator_target_message, all_finite, attitude_target_message,
                                        position_target_message, restamp)
from companion.mavlink.tasks import ErrorCounts, cancel_and_reap

def _version_text(v):
    from companion.mavlink.autopilot import version_text
    return version_text(v)


#: how long the vehicle has to report OFFBOARD after DO_SET_MODE [s of the flight's clock]
OFFBOARD_WAIT_S = 2.0
#: wall-time cap of a wait on the flight's clock [s]: a vehicle whose clock stopped ends the wait
WALL_CAP_S = 10.0
#: after an accepted arm command, the wait for a heartbeat that says armed, on the flight's clock [s] (PX4 sends
#: HEARTBEAT at 1 Hz of its time; in companion-paced lockstep at load 30 on 2 cores a wait of 1.5 wall seconds
#: ended a real-PX4 flight "vehicle did not arm for the takeoff" right after PX4 had accepted the arm command)
ARMED_WAIT_S = 3.0


#: a per-tick monitor: ``monitor(flight, telemetry, t_flight_s)``; raises FlightAbort to end the flight
Monitor = Callable[["Flight", Any, float], None]
#: a pre-flight check: ``check(flight, telemetry)`` (may be async); raises FlightAbort to refuse the flight
PreflightCheck = Callable[["Flight", Any], Any]


class Flight:
    """One offboard flight of ``schedule`` (see the module docstring).

    Parameters
    ----------
    vlink : VehicleLink
        Started (``vlink.start()``) link to the vehicle.
    schedule : companion.schedule.Schedule or None
        None: hold the position of the start tick for ``config.duration_s`` (a disturbance-only
        scenario such as thesis Sims 1 and 4).
    config : FlightConfig
    clock : RealtimeClock or VehicleClock, optional
        Default: real time.

    Hook points
    -----------
    preflight_checks : list of ``check(flight, telemetry)``
        Run once the first complete state has arrived, before any setpoint is streamed;
        a check raises :class:`FlightAbort` to refuse the flight (nothing was commanded).
    monitors : list of ``monitor(flight, telemetry, t_flight_s)``
        Run on every control tick from the schedule's t = 0 to its end, before the command
        is computed; a monitor raises :class:`FlightAbort` to end the flight with its exit
        code (the position is held, OFFBOARD handed back).

    Flight state the helper modules (``flight_prepare``, ``flight_handover``, ``flight_report``,
    ``flight_stop``) read and set: ``abort_cause`` (the :class:`FlightAbort` that ended the flight,
    or None), ``frozen`` (an abort froze the reference), ``hold_position`` / ``hold_yaw``,
    ``t_flight0`` (clock time of schedule t = 0), ``start_position``, ``end_s`` (flight time the
    flight ends), ``sched_out`` (the scheduler's last output), ``height_fixed``, ``thr_mdl_fac``
    (PX4 v1.13's THR_MDL_FAC), ``ready_t0``; :meth:`event`, :meth:`counters`, :meth:`link_summary`.

    Both lists start with the safety gates' hooks (``self.guard``, a
    :class:`companion.mavlink.flight_safety.FlightGuard`): its pre-flight check, then its stall,
    OFFBOARD and envelope monitors; the guard's replan validator is the scheduler's.
    """

    def __init__(self, vlink, schedule, config: FlightConfig, clock=None):
        self.vlink = vlink
        self.schedule = schedule
        self.config = config
        self.clock = clock or RealtimeClock()
        self.phase = "connect"
        self.events: list[tuple[float, str]] = []
        self.errors = ErrorCounts()
        self.preflight_checks: list[PreflightCheck] = []
        self.monitors: list[Monitor] = []
        self.nonfinite_commands = 0
        self.commands_sent = 0
        self.fallback_warned = False
        self.loop = RateLoop(self.clock, config.rate_hz)
        self._init_payload()
        self._init_output()
        self._init_scheduler(schedule)
        self._init_flight_state()
        from companion.flightlog import RowLog
        no_ctrl = set() if self.controller is not None else {*hs.CONTROL_COLUMNS, "ref_swing_angle_deg",
                                                                "thrust_normalized"}
        self.history_log = RowLog([c for c in hs.FLIGHT_COLUMNS if c not in no_ctrl], config.history_path,
                                  flush_interval_s=config.history_flush_s,
                                  track=("swing_angle_deg", "xy_error_m"))
        # tasks
        self._sequence_task: asyncio.Task | None = None
        self._canceller: asyncio.Task | None = None
        self._background: list[asyncio.Task] = []
        self._stream = config.status_stream if config.status_stream is not None else sys.stderr
        if self.frames is None:
            self.vlink.on_camera(self._on_camera)
        #: mode commanded after an abort (an envelope breach with on_breach = "LAND" sets "LAND")
        self.abort_mode = "HOLD"
        #: monotonic time of the watchdog's last round (a jump means this process stalled)
        self.watchdog_beat = time.monotonic()
        self._init_safety()

    def _init_payload(self) -> None:
        """The payload estimate: from camera images (``config.camera_source``: detection in the camera's
        reader thread) or from LANDING_TARGET angles (eqs. (5.1)-(5.10))."""
        config = self.config
        self.frames = config.camera_source
        self.camera_frames_skipped = 0
        if self.frames is not None:
            from companion.vision.camera_model import CameraConfig
            from companion.vision.pipeline import ImagePayloadSource
            self.payload = ImagePayloadSource(config.vehicle, config.camera or CameraConfig.from_toml(),
                                              measurement=config.camera_measurement,
                                              estimator=config.camera_estimator,
                                              max_stale_s=config.camera_max_stale_s,
                                              velocity_filter_tau_s=config.camera_filter_tau_s)
            self.frames.process = self.payload.detect        # detection in the camera's reader thread
        else:
            self.payload = CameraPayloadSource(config.vehicle, velocity_filter_tau_s=config.camera_filter_tau_s,
                                               max_stale_s=config.camera_max_stale_s)

    def _init_output(self) -> None:
        """The output level's stages: PX4 v1.13's mixer (``actuator``), the companion's controller (all but
        ``setpoint``)."""
        config = self.config
        self._mix = None
        self.thr_mdl_fac = 0.0
        if config.output == "actuator":
            from companion.mavlink.output_mapping import px4_mix
            self._mix = px4_mix(config.px4_mixer)
        self.controller = None
        if config.output in ("attitude", "actuator", "motors"):
            from companion.control.factory import make_controller
            self.controller = make_controller(config.controller, config.vehicle, model_scale=config.model_scale,
                                              rate_hz=config.rate_hz, gains=config.gains)

    def _init_scheduler(self, schedule) -> None:
        """The maneuver scheduler (Algorithm 4) and, with ``[shaper] adapt = true``, the adaptive shaping."""
        from companion.schedule import ManeuverScheduler
        config = self.config
        if schedule is None:
            # no maneuvers (thesis Sims 1 and 4: hold the start position against a swing disturbance)
            if config.duration_s is None:
                raise ValueError("a flight without a schedule needs FlightConfig.duration_s")
            self.scheduler = None
        else:
            period = config.shaper_period_s if config.shaper_period_s is not None else config.vehicle.swing_period_s
            self.scheduler = ManeuverScheduler(schedule, period_s=period,   # T_d of eq. (3.20) by default
                                               g=config.vehicle.gravity_m_s2)
        # beyond the thesis: [shaper] adapt = true shapes each maneuver with the in-flight T_d estimate
        self.adaptive = None
        if self.scheduler is not None and self.scheduler.adapt:
            from companion.adaptive_shaping import AdaptiveShaping
            from companion.closed_loop_mode import predictor_for_flight   # the closed loop's swing mode
            self.adaptive = AdaptiveShaping(self.scheduler, config.vehicle.cables[0].quad_attachment_m,
                                            config.vehicle.gravity_m_s2, closed_loop=predictor_for_flight(config))

    def _init_flight_state(self) -> None:
        """The state the sequence, the control task and the helper modules read and set (class docstring)."""
        self.abort_cause: FlightAbort | None = None
        self.frozen = False                            # an abort froze the reference at the hold position
        self.hold_position: np.ndarray | None = None
        self.hold_yaw = 0.0
        self.t_flight0: float | None = None            # clock time of schedule t = 0
        self.start_position: np.ndarray | None = None
        self._start_requested = False
        self._start_after_t = -math.inf
        self._started = asyncio.Event()
        self._finished = asyncio.Event()
        self.end_s = math.inf
        self._offboard_entered = False
        self._handed_back = False
        #: the handover (companion.mavlink.flight_handover): OFFBOARD requested, PX4's thrust watched, its hover
        self._handover_requested = False
        self.thrust_watch = None
        self.hover_thrust_param: float | None = None
        self.handover_thrust: float | None = None
        self.handover_thrust_source = "model weight"
        #: where heights are measured from ("home", "takeoff point", "EKF origin"; _set_height_reference)
        self.height_reference = "EKF origin"
        self.height_fixed = False
        #: the stream keeper's record: measured rates [Hz] (last window) and re-requests, by message name
        self.stream_rates_hz: dict[str, float] = {}
        self.stream_rerequests: dict[str, int] = {}
        # control task state
        self._last_cmd = None
        self.sched_out = None
        self._ctrl_out: ControlOutput | None = None
        self._ctrl_ref = None

    def _init_safety(self) -> None:
        """The safety gates (``flight_safety.FlightGuard``: pre-flight check first, its monitors first, the
        scheduler's replan validator) and the shaped stops (``flight_stop.FlightStopper``)."""
        from companion.mavlink.flight_safety import FlightGuard
        self.guard = FlightGuard(self, force=self.config.force)
        self.preflight_checks.insert(0, self.guard.preflight_check)
        self.monitors[:0] = self.guard.monitors()
        if self.scheduler is not None:
            self.scheduler.validator = self.guard.validate_replan
        from companion.mavlink.flight_stop import FlightStopper   # shaped stops (companion.shaped_stop)
        self.stopper = FlightStopper(self)

    # ---------------------------------------------------------------- logging
    def log(self, text: str) -> None:
        """A line on the console (ends the status line first)."""
        print(("\r\033[K" if self._isatty() else "") + text, file=self._stream, flush=True)

    def _isatty(self) -> bool:
        isatty = getattr(self._stream, "isatty", None)
        try:
            return bool(isatty()) if isatty is not None else False
        except (ValueError, OSError):        # a closed stream
            return False

    async def wait_on_clock(self, duration_s: float, until=None, wall_cap_s: float = WALL_CAP_S) -> bool:
        """Wait ``duration_s`` on the flight's clock (the vehicle's with ``--clock vehicle``: in companion-paced
        lockstep a starved companion slows the vehicle too, so wall seconds say nothing of what the vehicle
        saw), at most ``wall_cap_s`` of wall time; ``until`` (a predicate) ends it early. Returns whether
        ``until`` held at the end (True without one)."""
        t0, w0 = self.clock.now(), time.monotonic()
        while True:
            if until is not None and until():
                return True
            if self.clock.now() - t0 >= duration_s or time.monotonic() - w0 >= wall_cap_s:
                return until is None or bool(until())
            await asyncio.sleep(0.01)

    def event(self, text: str) -> None:
        """Record ``text`` in ``events`` (at the vehicle's time) and log it with the phase."""
        t = self.vlink.telemetry.t_s    # the vehicle's clock, as the camera's events (NaN before its first state)
        self.events.append((t, text))
        self.log(f"[{self.phase}] {text}")

    # ------------------------------------------------------------- camera in
    def _on_camera(self, sample) -> None:
        tel = self.vlink.telemetry
        if not tel.valid:
            return
        try:
            self.payload.camera_sample(sample.t_s, sample.tan_x, sample.tan_y, tel.position, tel.velocity,
                                       tel.quaternion, tel.body_rate)
        except ValueError as exc:             # out-of-order sample (reordered datagram): ignored, counted
            self.errors.record("camera", exc)

    def _camera_frames(self, tel) -> None:
        """Detect the marker in the newest frame received since the last tick (camera images); older
        ones waiting with it are skipped (counted): a late control tick must not fall further behind."""
        waiting = self.frames.poll()
        done = [f for f in waiting if f.processed]          # detected in the reader thread: all used
        rest = [f for f in waiting if not f.processed]
        self.camera_frames_skipped += max(0, len(rest) - 1)
        q = (tel.position, tel.velocity, tel.quaternion, tel.body_rate)
        for f in done + rest[-1:]:
            try:
                if f.processed:
                    self.payload.detected(f.t_s, f.result, *q, state_t_s=tel.t_s)
                else:
                    self.payload.frame(f.t_s, f.image, *q, state_t_s=tel.t_s)
                if self.config.camera_frame_hook is not None:
                    self.config.camera_frame_hook(f.image, f.result if f.processed else self.payload.last_detection,
                                                  f.t_s)
            except ValueError as exc:         # a frame the estimator refuses: ignored, counted
                self.errors.record("camera", exc)

    # ------------------------------------------------------------------ abort
    def abort(self, code: int, reason: str) -> None:
        """End the flight: hold where the vehicle is now and cancel the sequence (the first abort wins)."""
        if self.abort_cause is not None:
            return
        self.abort_cause = FlightAbort(code, reason)
        self._hold_here()
        seq = self._sequence_task
        if seq is not None and not seq.done():
            self._canceller = asyncio.get_running_loop().create_task(cancel_and_reap(seq), name="flight-abort")

    def _hold_here(self) -> None:
        tel = self.vlink.telemetry
        if tel.valid:
            self.hold_position = tel.position.copy()
        self.frozen = True

    def interrupt(self) -> None:
        """Ctrl-C (SIGINT, installed by ``companion.mavlink.flight_runner.sigint_handling``): a first one stops
        shaped (``flight_stop``), a second one holds at once and leaves OFFBOARD (exit 130)."""
        if self.stopper.on_sigint():     # a first Ctrl-C stops shaped, a second one holds at once
            return
        self.abort(EXIT_INTERRUPTED, "interrupted (SIGINT): maneuvers stopped, position held, OFFBOARD left")

    def _on_control_done(self, task: asyncio.Task) -> None:
        """A crashed control task ends the flight (the vehicle's offboard-loss failsafe would follow)."""
        if not task.cancelled() and task.exception() is not None:
            self.abort(EXIT_FAILED, f"control task stopped: {task.exception()!r}")

    # ---------------------------------------------------------- the sequence
    async def run(self) -> FlightResult:
        """Fly; never raises for vehicle-side failures (they become the exit code). Ctrl-C is
        :meth:`interrupt` when the caller installs it (``flight_runner.sigint_handling``)."""
        code, reason = EXIT_FAILED, "not started"
        wall_t0 = time.monotonic()
        seq = self._sequence_task = asyncio.create_task(self._sequence(), name="flight-sequence")
        try:
            await asyncio.wait({seq})
            code, reason = self._outcome(seq)
        except BaseException as exc:
            code, reason = EXIT_FAILED, f"companion error: {exc!r}"
            raise
        finally:
            if code != EXIT_OK and not (self._handed_back and code == EXIT_FAILED):
                await self._emergency_handback(code, reason)
            await cancel_and_reap(seq, self._canceller, *self._background)
        self.phase = "done" if code == EXIT_OK else self.phase
        # the reason of a flight that ended early is printed once, in the summary
        self.log("flight done" if code == EXIT_OK else f"flight ended (exit {code})")
        self.history_log.close()
        return FlightResult(code, reason, self.history(), self.loop.jitter(), self.link_summary(),
                            self.counters(), list(self.events) + [(t, f"camera {e}") for t, e in self.payload.events],
                            self.vlink.telemetry.mode, wall_time_s=time.monotonic() - wall_t0,
                            safety=self.guard.metrics())

    def _outcome(self, seq: asyncio.Task) -> tuple[int, str]:
        """Exit code and reason of the finished sequence task."""
        from companion.mavlink.link import CommandError
        if seq.cancelled():
            if self.abort_cause is None:
                raise asyncio.CancelledError()
            return self.abort_cause.code, self.abort_cause.reason
        exc = seq.exception()
        if exc is None:
            return seq.result()
        if isinstance(exc, FlightAbort):
            return exc.code, exc.reason
        if isinstance(exc, (TimeoutError, CommandError)):       # timed out, command refused
            return EXIT_FAILED, str(exc)
        raise exc

    async def _sequence(self) -> tuple[int, str]:
        """Steps 1-4 of the module docstring; cancelled by :meth:`abort`."""
        cfg = self.config
        vl = self.vlink
        self.phase = "connect"
        await vl.wait_heartbeat(cfg.heartbeat_timeout_s)
        self.event(f"vehicle {vl.target_system}/{vl.target_component} heartbeat, mode {vl.telemetry.mode}")
        await self._check_autopilot()
        from companion.mavlink.link import telemetry_rates
        res = await vl.request_telemetry(telemetry_rates(cfg.rate_hz, cfg.telemetry_rates_hz))
        refused = [k for k, v in res.items() if v != mavlink2.MAV_RESULT_ACCEPTED]
        if refused:
            self.event(f"SET_MESSAGE_INTERVAL not accepted for {', '.join(refused)} (using default rates)")
        await flight_handover.watch_hover_thrust(self)         # PX4's hover thrust for the handover
        tel = await vl.wait_state(5.0)
        if cfg.arm and await self._on_ground():
            await self._wait_ready()
            if cfg.output in ("actuator", "motors") and not vl.telemetry.armed:
                await self._probe_actuator_offboard()
            self._set_height_reference(tel.position[2])        # home, or here (the takeoff point)
            await self._takeoff()
            tel = await vl.wait_state(5.0)
        self._set_height_reference(None, final=True)           # home as PX4 re-set it at arming
        self.hold_position = tel.position.copy()
        self.hold_yaw = float(quat_to_euler(tel.quaternion)[2])
        self.phase = "preflight"
        for check in self.preflight_checks:
            res = check(self, tel)
            if inspect.isawaitable(res):
                await res
        self._start_background()

        self.phase = "prestream"
        await self.wait_on_clock(cfg.prestream_s)         # the vehicle's time: PX4 judges the stream on its own
        self.phase = "offboard"
        if self.controller is not None:      # bumpless transfer: the controller primed until now flies on
            self._handover_requested = True
            thr = self.handover_thrust
            self.event(f"handover at {-vl.telemetry.position[2]:.2f} m: "
                       + (f"PX4's hover thrust {thr:.3f} ({self.handover_thrust_source}), the controller starts there"
                           if thr is not None else "the controller starts at its model weight"))
        await vl.set_mode("OFFBOARD")
        if not await self.wait_on_clock(OFFBOARD_WAIT_S, until=lambda: vl.telemetry.mode == "OFFBOARD"):
            raise FlightAbort(EXIT_FAILED, f"vehicle did not enter OFFBOARD (mode {vl.telemetry.mode})")
        self._offboard_entered = True
        if cfg.arm:
            # sent even to an armed vehicle: PX4 accepts arming when armed (nothing changes)
            self.phase = "arm"
            await vl.arm(True)
            await self.wait_on_clock(ARMED_WAIT_S, until=lambda: vl.telemetry.armed)
        if not vl.telemetry.armed:
            raise FlightAbort(EXIT_FAILED, "vehicle is not armed (arm it, or pass --arm)")
        self.event("OFFBOARD" + (", armed" if vl.telemetry.armed else ""))
        from companion.metrics import MIN_JUDGE_S   # hold long enough for the run to be judged (companion.metrics)
        self.end_s = cfg.duration_s if cfg.duration_s is not None else \
            self._schedule_end_s() + max(cfg.hold_s, MIN_JUDGE_S)
        # the control task starts the schedule on its first tick with telemetry newer than the
        # OFFBOARD confirmation (the state the vehicle is in once it obeys us)
        self._start_after_t = vl.telemetry.t_s
        self._start_requested = True
        await self._started.wait()
        await self._finished.wait()

        self.phase = "handback"
        target = "LAND" if cfg.land else "HOLD"
        await vl.set_mode(target)
        await vl.wait_mode(target, 2.0)
        self.event(f"handed back: {vl.telemetry.mode}")
        self._handed_back = True
        if cfg.land:
            self.phase = "land"
            if not await self._wait_landed(cfg.land_timeout_s):
                return EXIT_FAILED, (f"vehicle did not report landed and disarmed within {cfg.land_timeout_s:g} s "
                                     f"of LAND (left in {vl.telemetry.mode})")
        return EXIT_OK, "done"

    # ------------------------------------------------ getting the vehicle ready (companion.mavlink.flight_prepare)
    async def _check_autopilot(self) -> None:
        await flight_prepare.check_autopilot(self)

    async def _probe_actuator_offboard(self) -> None:
        await flight_prepare.probe_actuator_offboard(self)

    async def _wait_ready(self) -> None:
        await flight_prepare.wait_ready(self)

    async def _arm_when_accepted(self) -> None:
        await flight_prepare.arm_when_accepted(self)

    def _set_height_reference(self, takeoff_z: float | None, final: bool = False) -> None:
        flight_prepare.set_height_reference(self, takeoff_z, final)

    async def _on_ground(self, timeout_s: float = 1.5) -> bool:
        """EXTENDED_SYS_STATE says ON_GROUND (waits up to ``timeout_s`` for its first report)."""
        tel = self.vlink.telemetry
        wall0 = time.monotonic()
        while tel.landed_state == mavlink2.MAV_LANDED_STATE_UNDEFINED and time.monotonic() - wall0 < timeout_s:
            await asyncio.sleep(0.02)
        return tel.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND

    async def _takeoff(self) -> None:
        """``--arm`` on the ground: arm, AUTO.TAKEOFF (PX4 climbs to MIS_TAKEOFF_ALT), wait for its HOLD.

        PX4's own sequence (what MAVSDK's ``arm()`` + ``takeoff()`` and QGroundControl do): the
        vehicle leaves TAKEOFF for HOLD (AUTO.LOITER) when the takeoff altitude is reached (within its
        acceptance, still climbing); then at least ``takeoff_settle_s`` of hover, until the vehicle has
        stopped, let the lifted payload settle before OFFBOARD (``flight_handover.wait_settled``).
        """
        cfg, vl = self.config, self.vlink
        self.phase = "takeoff"
        await self._arm_when_accepted()
        if not await self.wait_on_clock(ARMED_WAIT_S, until=lambda: vl.telemetry.armed):
            raise FlightAbort(EXIT_FAILED, "vehicle did not arm for the takeoff")
        await vl.set_mode("TAKEOFF")
        self.event("armed on the ground: taking off (AUTO.TAKEOFF to MIS_TAKEOFF_ALT)")
        tel = vl.telemetry
        t0, wall0 = self.clock.now(), time.monotonic()
        seen_takeoff = False
        while True:
            seen_takeoff = seen_takeoff or tel.mode == "TAKEOFF" or tel.landed_state == mavlink2.MAV_LANDED_STATE_TAKEOFF
            if seen_takeoff and tel.mode == "HOLD" and tel.landed_state == mavlink2.MAV_LANDED_STATE_IN_AIR:
                break
            if not tel.armed and self.clock.now() - t0 > 1.0:
                raise FlightAbort(EXIT_FAILED, "vehicle disarmed during the takeoff")
            if self.clock.now() - t0 > cfg.takeoff_timeout_s or time.monotonic() - wall0 > cfg.takeoff_timeout_s:
                raise FlightAbort(EXIT_FAILED, f"takeoff not complete within {cfg.takeoff_timeout_s:g} s "
                                  f"(mode {tel.mode})")
            await asyncio.sleep(0.02)
        self.event(f"takeoff complete at {-tel.position[2]:.2f} m after {self.clock.now() - t0:.1f} s, holding")
        # PX4 leaves TAKEOFF within its altitude acceptance, still climbing: hover until it has stopped
        await flight_handover.wait_settled(self, t0, wall0)

    def _start_background(self) -> None:
        """The control task, the link watchdog and the status line (reaped by :meth:`run`)."""
        control = asyncio.create_task(self._control_task(), name="control")
        control.add_done_callback(self._on_control_done)
        self._background += [control, asyncio.create_task(self._watchdog(), name="link-watchdog"),
                             asyncio.create_task(self._stream_keeper(), name="stream-keeper")]
        if self.config.status:
            self._background.append(asyncio.create_task(self._status_task(), name="status"))

    def _schedule_end_s(self) -> float:
        """End of the last maneuver [s] of flight time (0 without a schedule)."""
        return self.scheduler.end_time_s if self.scheduler is not None else 0.0

    async def _wait_landed(self, timeout_s: float) -> bool:
        """After LAND: wait (flight clock) until EXTENDED_SYS_STATE says ON_GROUND and the vehicle is disarmed."""
        tel = self.vlink.telemetry
        t0 = self.clock.now()
        wall0 = time.monotonic()
        while not (tel.landed_state == mavlink2.MAV_LANDED_STATE_ON_GROUND and not tel.armed):
            # flight time (vehicle time under --clock vehicle), bounded in wall time as well
            if self.clock.now() - t0 > timeout_s or time.monotonic() - wall0 > timeout_s:
                return False
            await asyncio.sleep(0.02)
        self.event(f"landed (EXTENDED_SYS_STATE ON_GROUND) and disarmed after {self.clock.now() - t0:.1f} s")
        return True

    def _flight_time(self) -> float:
        return -math.inf if self.t_flight0 is None else self.clock.now() - self.t_flight0

    async def _stream_keeper(self, period_s: float = 2.0) -> None:
        await flight_prepare.stream_keeper(self, period_s)

    async def _watchdog(self) -> None:
        from companion.mavlink.flight_safety import stall_reason
        timeout = self.config.link_timeout_s
        self.watchdog_beat = time.monotonic()
        while True:
            now = time.monotonic()
            gap, self.watchdog_beat = now - self.watchdog_beat, now
            if gap > timeout:            # this process did not run: the companion stalled, not the link
                self.abort(int(ExitCode.COMPANION_STALLED), stall_reason(gap, self))
                return
            silence = self.vlink.silence_s()
            if silence > timeout:
                self.abort(EXIT_LINK_LOST, f"link lost: no telemetry from the vehicle for {silence:.2f} s "
                                           f"(limit {timeout:g} s); schedule stopped, HOLD commanded")
                return
            await asyncio.sleep(min(0.02, timeout / 10))

    async def _emergency_handback(self, code: int, reason: str) -> None:
        """After an abort: hold position and leave OFFBOARD (to HOLD), bounded in time."""
        self._hold_here()
        vl = self.vlink
        if vl.target_system is None:
            return
        if code != EXIT_LINK_LOST and (code == EXIT_MODE_LOST or not self._offboard_entered):
            return                       # OFFBOARD never ours (or taken back): leave the mode alone
        # the reason itself is printed once, in the end-of-flight summary
        self.log(f"aborting (exit {code}): holding position, leaving OFFBOARD")
        if code == EXIT_LINK_LOST:
            # the vehicle is silent: one DO_SET_MODE HOLD (twice), without waiting for an ACK
            from companion.mavlink import px4_modes
            main, sub = px4_modes.mode_from_name("HOLD")
            sysid, compid = vl.target_system, vl.target_component or 1
            for _ in range(2):
                vl.send(vl.mav.command_long_encode(sysid, compid, mavlink2.MAV_CMD_DO_SET_MODE, 0,
                                                   px4_modes.BASE_MODE_CUSTOM, main, sub, 0, 0, 0, 0))
            return
        if code == EXIT_MODE_LOST or not self._offboard_entered:
            return                       # OFFBOARD never ours (or taken back): leave the mode alone
        self.phase = "handback"
        target = self.abort_mode
        try:
            await asyncio.wait_for(vl.set_mode(target, timeout_s=0.3, retries=3), 1.5)
            await vl.wait_mode(target, 1.0)
        except Exception as exc:         # reported and counted; the flight's exit code stands
            self.errors.record("handback", exc)
            self.log(f"could not command {target}: {exc!r}")
        self.log(f"vehicle mode now {vl.telemetry.mode}")

    # ------------------------------------------------------------ control task
    async def _control_task(self) -> None:
        while True:
            t_tick = await self.loop.tick()
            if isinstance(self.clock, VehicleClock):
                t_tick = self.clock.now()        # the time stamp of the state this tick uses
            tel = self.vlink.telemetry
            if tel.valid:
                self._tick(t_tick, tel)

    def _tick(self, t_tick: float, tel) -> None:
        """One control tick: start, reference, payload, monitors, command, history row."""
        if self.t_flight0 is None and self.abort_cause is None and self._start_due(tel):
            self._start(t_tick, tel)
        if (self.controller is not None and self.t_flight0 is None and not self._handover_requested
                and self.abort_cause is None):
            flight_handover.prime(self, tel)     # hold here, controller at PX4's hover (bumpless transfer)
        flying = self.t_flight0 is not None and not self._finished.is_set()
        t_flight = t_tick - self.t_flight0 if self.t_flight0 is not None else -math.inf
        if self.t_flight0 is not None and self.phase == "fly" and t_flight >= self._schedule_end_s():
            self.phase = "hold"
        if flying and self.abort_cause is None:
            try:
                for monitor in self.monitors:
                    monitor(self, tel, t_flight)
            except FlightAbort as exc:
                self.abort(exc.code, exc.reason)
        if flying:
            self.stopper.tick(t_flight, tel)     # start a shaped stop, or end one at rest
        ref, sample, sched_out = self._reference(t_flight, tel)
        self.sched_out = sched_out
        # payload from the camera (eqs. 5.1-5.10), vehicle time base
        # (the swing-free fallback uses the previous controller output with the reference it was for)
        if self.frames is not None:
            self._camera_frames(tel)
        pay_p, pay_v, from_cam = self.payload.measurement(
            tel.t_s, tel.position, tel.velocity, tel.quaternion, tel.body_rate, self._ctrl_out, self._ctrl_ref)
        if flying:
            self._camera_notice(from_cam, t_flight)
            if self.adaptive is not None:
                if from_cam:          # a real payload estimate, not the swing-free fallback
                    self.adaptive.update(tel.t_s, tel.measurement(pay_p))
                if sched_out is not None and sched_out.new_maneuver:
                    self.adaptive.on_new_maneuver(self.controller)
        out = self._command(t_tick, tel, ref, sample, pay_p, pay_v)
        if flying:
            self._record(t_flight, tel, sample, sched_out, pay_p, pay_v, from_cam, out, ref.maneuvering)
            if t_flight >= self.end_s - 1e-6:
                self._finished.set()           # the last row is at (or just past) the end
                if self.frames is not None:
                    self.payload.end_stats()

    def _start_due(self, tel) -> bool:
        gate = self.config.start_gate
        if gate is not None:
            return bool(gate(tel))
        return self._start_requested and tel.t_s > self._start_after_t + 1e-9

    def _start(self, t_tick: float, tel) -> None:
        """Schedule t = 0: this tick, from the state measured now (Algorithm 4)."""
        self.t_flight0 = t_tick
        self.start_position = tel.position.copy()
        if self.scheduler is not None:
            self.scheduler.start(tel.position.copy())
        # the camera estimator starts afresh with the flight (as in ``slungload sim``): its
        # filter is initialised from the first two frames of the flight, not from the hover
        self.payload.estimator.reset()
        if self.frames is not None:
            self.payload.begin_stats()          # detection rate and latency of the flown part only
        cam = tel.camera if self.frames is None else None
        if cam is not None and cam.t_s >= tel.t_s - 1e-9:      # this tick's frame counts
            self._on_camera(cam)
        if self.controller is not None and self.config.start_gate is not None:
            # a thesis scenario (hitl) starts from a reset controller, as ``sim``; a flight from hover keeps
            # the controller that has flown the vehicle since the handover (flight_handover: bumpless)
            self.controller.reset(t_tick, None, None)
        self.phase = "fly"
        self._started.set()

    def _reference(self, t_flight: float, tel) -> tuple[Reference, Any, Any]:
        """(Reference, TrajectorySample, scheduler output or None) for this tick."""
        from companion.trajectory import TrajectorySample
        z = np.zeros(3)
        if self.t_flight0 is None or self.frozen:
            p = self.hold_position if self.hold_position is not None else tel.position
            sample = TrajectorySample(np.asarray(p, float), z, z, z, z)
            return Reference.from_sample(sample, maneuvering=False, yaw_rad=self.hold_yaw), sample, None
        if self.stopper.active:          # the shaped stop's reference
            return self.stopper.reference(t_flight, self.hold_yaw)
        if self.scheduler is None:       # no schedule: hold the start position (as ``slungload sim``)
            sample = TrajectorySample(np.asarray(self.start_position, float), z, z, z, z)
            return Reference.from_sample(sample, maneuvering=False, yaw_rad=self.hold_yaw), sample, None
        from companion.schedule import ReplanRejected
        acc = tel.acceleration if self.config.plan_from_measured_acceleration else None
        try:
            out = self.scheduler.reference(t_flight, tel.position, tel.velocity, acc)
        except ReplanRejected as exc:    # the replan from the measured state failed the check: stop here
            if self.stopper.request(int(ExitCode.REPLAN_REFUSED), f"{exc}; shaped stop flown, then HOLD", "replan"):
                self.stopper.tick(t_flight, tel)
            if not self.stopper.active:
                self.abort(int(ExitCode.REPLAN_REFUSED), f"{exc}; position held")
            return self._reference(t_flight, tel)
        # with the scheduler's active trajectory (as ``slungload sim``): an MPC (D/E) samples it
        # over its horizon instead of extrapolating this tick's sample
        return Reference.from_scheduler(out, yaw_rad=self.hold_yaw), out.sample, out

    def _camera_notice(self, from_cam: bool, t_flight: float) -> None:
        # the estimator starts afresh at t = 0: no frame can have been missing for max_stale_s before then
        if (not from_cam and not self.fallback_warned and t_flight >= self.config.camera_max_stale_s
                and not (self.controller is not None and self.controller.variant == "A")):
            self.fallback_warned = True
            self.log(f"warning: no camera frame for {self.config.camera_max_stale_s:g} s at t={t_flight:.2f} s; "
                     "swing feedback off (Controller A behaviour) until the payload is seen again")
        elif from_cam and self.fallback_warned:
            self.fallback_warned = False
            self.log(f"camera sees the payload again at t={t_flight:.2f} s")

    def _command(self, t_tick: float, tel, ref: Reference, sample, pay_p, pay_v) -> ControlOutput | None:
        """Compute and send this tick's command at the configured output level; returns the controller output."""
        cfg = self.config
        vl = self.vlink
        t_ms = int(round(max(tel.t_s, 0.0) * 1e3))
        target = (vl.target_system, vl.target_component or 1)
        out = None
        msg = None
        if cfg.output == "setpoint":
            if all_finite(sample.position, sample.velocity, sample.acceleration, self.hold_yaw):
                msg = position_target_message(vl.mav, target, t_ms, vl.to_vehicle_frame(sample.position),
                                              sample.velocity, sample.acceleration, self.hold_yaw)
        else:
            out = self.controller.update(t_tick, tel.measurement(pay_p, pay_v), ref)
            self._ctrl_out, self._ctrl_ref = out, sample
            if cfg.output == "attitude":
                # thrust of F^thrust = f^des . h, eq. (3.38), normalised by the controller
                if all_finite(out.q_des, out.body_rate_des_rad_s, out.thrust_normalized):
                    msg = attitude_target_message(vl.mav, target, t_ms, out.q_des, out.body_rate_des_rad_s,
                                                  out.thrust_normalized)
            elif all_finite(out.rpm):
                from companion.mavlink.output_mapping import rpm_to_actuator_controls, rpm_to_mixer_controls
                if cfg.output == "actuator":      # PX4 v1.13's mixer input: roll, pitch, yaw, thrust
                    controls = rpm_to_mixer_controls(out.rpm, cfg.vehicle, self._mix, self.thr_mdl_fac)
                else:                             # "motors": controls[i] = motor i (passthrough, serve)
                    controls = rpm_to_actuator_controls(out.rpm, cfg.vehicle)
                msg = actuator_target_message(vl.mav, target, int(round(max(tel.t_s, 0.0) * 1e6)), controls)
        if msg is None:
            # never send a non-finite command: repeat the last finite one, stamped with this tick's time
            self.nonfinite_commands += 1
            msg = restamp(self._last_cmd, t_ms)
        if msg is not None and vl.send(msg):
            self.commands_sent += 1
            self._last_cmd = msg
        return out


    # ------------------------------------------------------------------ history
    def _record(self, t_flight, tel, sample, sched_out, pay_p, pay_v, from_cam, out, maneuvering) -> None:
        """One history row (``companion.history_schema.FLIGHT_COLUMNS``; the names of ``slungload sim``)."""
        if not math.isfinite(t_flight):
            return
        tp, tv = tel.true_payload_position, tel.true_payload_velocity
        if tp is not None and not abs(tel.t_s - tel.true_payload_t_s) <= 0.6 / self.config.rate_hz:
            tp = tv = None                  # the evaluation channel is not of this tick: not used
        nan3 = (math.nan,) * 3
        mount = quat_to_rotation(tel.quaternion) @ np.asarray(self.config.vehicle.cables[0].quad_attachment_m)
        est_angle = float(angle_from_down_deg(np.asarray(pay_p) - tel.position - mount))       # eq. (3.49)
        row: dict[str, float] = {"t_s": t_flight, "vehicle_t_s": tel.t_s}
        row.update(zip(hs.rigid_body_columns("quad"),
                       (*tel.position, *tel.velocity, *tel.quaternion, *tel.body_rate)))
        row.update(zip(hs.position_columns("payload"), tp if tp is not None else nan3))
        row.update(zip(hs.velocity_columns("payload"), tv if tv is not None else nan3))
        row["swing_angle_deg"] = (float(angle_from_down_deg(np.asarray(tp) - tel.position - mount))
                                  if tp is not None else est_angle)
        row["swing_angle_est_deg"] = est_angle
        row.update(zip(hs.position_columns("ref"), sample.position))
        row.update(zip(hs.velocity_columns("ref"), sample.velocity))
        row.update(zip(hs.acceleration_columns("ref"), sample.acceleration))
        row["xy_error_m"] = float(np.hypot(sample.position[0] - tel.position[0], sample.position[1] - tel.position[1]))
        row.update(zip(hs.position_columns("payload_est"), pay_p))
        row.update(zip(hs.velocity_columns("payload_est"), pay_v))
        row["camera_ok"] = 1.0 if from_cam else 0.0
        row["true_payload_age_s"] = tel.t_s - tel.true_payload_t_s
        row["maneuvering"] = 1.0 if maneuvering else 0.0
        row["maneuver_index"] = float(sched_out.maneuver_index) if sched_out is not None else 0.0
        if out is not None:
            row.update(zip(hs.CONTROL_COLUMNS, hs.control_values(out)))
            row["ref_swing_angle_deg"] = out.diagnostics.get("ref_swing_angle_deg", math.nan)
            row["thrust_normalized"] = out.thrust_normalized
        self.history_log.append_mapping(row)

    @property
    def last_row(self) -> dict[str, float] | None:
        """The history row recorded last (read by the monitors), or None before the first."""
        return self.history_log.last or None

    def history(self):
        """The flight's history as named columns (``history_schema.FLIGHT_COLUMNS``; the controller's
        columns only when a controller ran on the companion): arrays, or with
        ``FlightConfig.history_path`` a ``companion.flightlog.HistoryFile`` read from the stream."""
        return self.history_log.history()

    def link_summary(self) -> dict[str, Any]:
        """The link's counters (received, lost, reordered, ...), ``link_*`` in metrics.json."""
        vl = self.vlink
        d = {"rx_from_vehicle": vl.rx_count, "rx_lost": vl.rx_lost, "loss_fraction": vl.loss_fraction,
             "rx_reordered": vl.rx_reordered, "rx_duplicated": vl.rx_duplicated,
             "heartbeats": vl.heartbeats, "stale_heartbeats": vl.stale_heartbeats,
             "camera_samples": vl.telemetry.camera_samples}
        d.update(vl.errors.as_metrics())
        stats = getattr(vl.link, "stats", None)
        if stats is not None:
            d.update({f"transport_{k}": v for k, v in stats.as_dict().items()})
        return d

    def counters(self) -> dict[str, Any]:
        """The flight's own counters (commands sent, non-finite commands, control ticks, ...)."""
        return {"commands_sent": self.commands_sent, "nonfinite_commands": self.nonfinite_commands,
                "camera_fallback_ticks": self.payload.fallback_ticks, "control_ticks": self.loop.ticks,
                **self.payload.clock_stats(),     # camera samples from the future, vehicle clock resets
                **(self.payload.stats() if self.frames is not None else {}),
                **(self.frames.stats() if self.frames is not None else {}),
                **({"camera_frames_skipped_late": self.camera_frames_skipped} if self.frames is not None else {}),
                "output": self.config.output, "controller": self.config.controller if self.controller else "PX4",
                "height_reference": self.height_reference,
                # PX4's EKF origin above the point heights are measured from [m] (NED z of that point)
                "ekf_origin_height_above_home_m": self.vlink.frame_origin_z_m,
                "autopilot_version": _version_text(self.vlink.telemetry.flight_sw_version),
                "stream_rates_hz": dict(self.stream_rates_hz), "stream_rerequests": dict(self.stream_rerequests),
                **self.stopper.metrics(),
                **(self.adaptive.metrics() if self.adaptive is not None else {}),
                **self.errors.as_metrics()}

    # ------------------------------------------------------------------ status
    async def _status_task(self) -> None:
        tty = self._isatty()
        period = 0.2 if tty else 1.0
        while True:
            await asyncio.sleep(period)
            self._print_status(tty)

    def status_line(self) -> str:
        """Phase, maneuver k of n, swing angle, XY error, link quality, errors survived (if any)."""
        r = self.history_log.last
        so = self.sched_out
        k = so.maneuver_index if so is not None else 0
        n = so.n_maneuvers if so is not None else (self.scheduler.n_maneuvers if self.scheduler else 0)
        t = self._flight_time()
        ts = f"t={t:6.2f}s" if math.isfinite(t) else "t=  --  "
        cam = "cam ok" if r.get("camera_ok", 0.0) else "cam --"
        n_err = self.errors.total + self.vlink.errors.total
        err = f"  err {n_err}" if n_err else ""
        return (f"{self.phase:<9} {ts} maneuver {k}/{n}  swing {r.get('swing_angle_deg', math.nan):5.1f} deg  "
                f"xy err {r.get('xy_error_m', math.nan):5.2f} m  h {-self.vlink.telemetry.position[2]:5.2f} m  {cam}  link {self.vlink.rx_rate_hz():4.0f} msg/s "
                f"loss {100 * self.vlink.loss_fraction:4.1f}% (reord {self.vlink.rx_reordered} dup "
                f"{self.vlink.rx_duplicated})  mode {self.vlink.telemetry.mode}{err}")

    def _print_status(self, tty: bool) -> None:
        line = self.status_line()
        if tty:
            print("\r\033[K" + line, end="", file=self._stream, flush=True)
        else:
            print(line, file=self._stream, flush=True)
