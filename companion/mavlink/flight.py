"""The offboard flight: sequence, fixed-rate control task, safety, logging (thesis sec. 5.1, 5.3, 5.5).

One :class:`Flight` flies one maneuver schedule (Algorithm 4) against one
vehicle on a :class:`companion.mavlink.link.VehicleLink`, all in asyncio:

1. wait for the vehicle's heartbeat, request the telemetry it needs
   (MAV_CMD_SET_MESSAGE_INTERVAL) and wait for a complete state;
2. pre-stream setpoints holding the current position (PX4 refuses OFFBOARD
   without a live setpoint stream), then switch to OFFBOARD (MAV_CMD_DO_SET_MODE
   with the PX4 custom mode) and arm if asked;
3. fly the schedule from the measured state (Algorithm 4: every maneuver is
   planned from the state measured when it comes due), hold at the end for
   ``hold_s``;
4. hand back to HOLD (or LAND: then wait until EXTENDED_SYS_STATE reports
   ON_GROUND and the heartbeat disarmed, at most ``land_timeout_s``).

Tasks: the telemetry intake and heartbeat (``VehicleLink``), the control task
(fixed rate, default 100 Hz, jitter measured), a watchdog (telemetry silent
for more than ``link_timeout_s`` -> stop, command HOLD, exit 3 "link lost"),
and the console status line.

Output levels (``FlightConfig.output``):

* ``setpoint``: SET_POSITION_TARGET_LOCAL_NED with the shaped position,
  velocity and acceleration (and the held yaw); PX4's controllers track it.
  No slungload controller runs; the payload estimate is logged only.
* ``attitude``: the controller's oscillation, position and desired-attitude
  stages (eqs. (3.21)-(3.41), Appendix A) on the companion;
  SET_ATTITUDE_TARGET with ``q^Qd``, the flatness body rates ``omega^Qdf`` and
  the normalised thrust of ``F^thrust = f^des . h`` (eq. (3.38)).
* ``actuator``: all of the controller including allocation and saturation
  (eq. (3.48)); SET_ACTUATOR_CONTROL_TARGET with the four motor commands
  (``companion.mavlink.output_mapping``; PX4 <= v1.13 and sim_bridge).

A command that is not finite is never sent: the last finite command is
repeated instead and counted (``nonfinite_commands``).

Exit codes (``FlightResult.exit_code``): 0 done, 1 refused/failed, 3 link
lost, 4 the vehicle left OFFBOARD (pilot or failsafe), 130 interrupted (SIGINT).
"""
from __future__ import annotations

import asyncio
import math
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.estimation.camera import CameraPayloadSource
from companion.frames import angle_from_down_deg, quat_to_euler, quat_to_rotation
from companion.params import VehicleParams

OUTPUTS = ("setpoint", "attitude", "actuator")

EXIT_OK, EXIT_FAILED, EXIT_LINK_LOST, EXIT_MODE_LOST, EXIT_INTERRUPTED = 0, 1, 3, 4, 130

#: SET_POSITION_TARGET_LOCAL_NED.type_mask: use position, velocity, acceleration and yaw; ignore yaw rate.
POSITION_TARGET_TYPE_MASK = mavlink2.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
#: SET_ATTITUDE_TARGET.type_mask: attitude, body rates and thrust all valid.
ATTITUDE_TARGET_TYPE_MASK = 0


# ============================================================================ clocks
class RealtimeClock:
    """Wall clock (``time.monotonic``), optionally running ``speed`` times faster.

    ``now()`` is in the flight's time base [s]; under ``speed`` X one flight
    second passes in 1/X wall seconds (the vehicle must run at the same speed).
    """

    def __init__(self, speed: float = 1.0):
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a positive number, got {speed!r}")
        self.speed = float(speed)
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    async def sleep_until(self, t: float) -> None:
        dt = (t - self.now()) / self.speed
        if dt > 0:
            await asyncio.sleep(dt)
        else:
            await asyncio.sleep(0)

    def wall_per_tick(self, period: float) -> float:
        return period / self.speed


class VehicleClock:
    """The vehicle's own clock (the time stamps of its state telemetry).

    Used against a simulated vehicle running faster than real time or in
    lockstep: the control task ticks when the vehicle's time reaches the next
    tick, so it stays on the simulated time grid whatever the wall-clock
    speed. After the state message of the tick has arrived, the datagrams
    already waiting (the rest of the vehicle's tick: true payload, camera) are
    read before the tick runs. If no newer telemetry arrives for ``stall_s``
    wall seconds (a paused vehicle), the tick happens anyway.
    """

    #: A tick is due once the vehicle time is within this of it [s]: one microsecond, the resolution
    #: of ``time_usec`` (and far above the float round-off of the tick grid). sim_bridge rounds its
    #: stamps, so its ticks land exactly on the grid. A vehicle whose state stamps are off the grid
    #: (real PX4, which also truncates ``time_boot_ms``) simply makes the tick use the first state
    #: at or after the tick time; one that falls silent is covered by ``stall_s``.
    TOLERANCE_S = 1e-6

    def __init__(self, vlink, stall_s: float = 0.25):
        self.vlink = vlink
        self.stall_s = float(stall_s)
        self.speed = math.nan

    def now(self) -> float:
        t = self.vlink.telemetry.t_s
        return t if math.isfinite(t) else 0.0

    async def sleep_until(self, t: float) -> None:
        deadline = time.monotonic() + self.stall_s
        while self.now() < t - self.TOLERANCE_S:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            ev = self.vlink._state_event
            ev.clear()
            try:
                await asyncio.wait_for(ev.wait(), remaining)
            except asyncio.TimeoutError:
                return
        await self.drain()

    async def drain(self, max_iterations: int = 50) -> None:
        """Let the event loop read datagrams that are already waiting (until one pass reads none)."""
        quiet = 0
        for _ in range(max_iterations):
            n = self.vlink.rx_count
            await asyncio.sleep(0)
            if self.vlink.rx_count == n:
                quiet += 1
                if quiet >= 2:
                    return
            else:
                quiet = 0

    def wall_per_tick(self, period: float) -> float:
        return math.nan


class RateLoop:
    """Fixed-rate ticks on a clock, with the wall-clock jitter of each wake-up measured.

    Tick ``k`` is due at ``t0 + k / rate_hz`` (clock time). After a tick the
    loop sleeps until the next one; a tick that is late by more than a whole
    period is skipped (counted in ``overruns``) rather than bunched.
    Jitter is measured as the wall-clock interval between successive wake-ups
    minus the nominal wall period (real-time clocks only).
    """

    def __init__(self, clock, rate_hz: float):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        self.clock = clock
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self._next: float | None = None
        self._last_wall: float | None = None
        self.intervals_s: list[float] = []
        self.lateness_s: list[float] = []
        self.overruns = 0
        self.ticks = 0

    async def tick(self) -> float:
        """Wait for the next tick; returns its scheduled clock time."""
        if self._next is None:
            self._next = self.clock.now()
        else:
            self._next += self.period
            now = self.clock.now()
            if now - self._next > self.period:
                missed = int((now - self._next) / self.period)
                self.overruns += missed
                self._next += missed * self.period
            await self.clock.sleep_until(self._next)
        wall = time.monotonic()
        if self._last_wall is not None:
            self.intervals_s.append(wall - self._last_wall)
        speed = getattr(self.clock, "speed", 1.0)
        if math.isfinite(speed):
            self.lateness_s.append((self.clock.now() - self._next) / speed)
        self._last_wall = wall
        self.ticks += 1
        return self._next

    def jitter(self) -> dict[str, float]:
        """Wake-up statistics [ms]: interval p50/p99/max, |interval - period| p50/p99, lateness p50/p99."""
        out: dict[str, float] = {"rate_hz": self.rate_hz, "ticks": self.ticks, "overruns": self.overruns}
        if len(self.intervals_s) >= 2:
            iv = np.asarray(self.intervals_s) * 1e3
            speed = getattr(self.clock, "speed", 1.0)
            nominal = self.period / speed * 1e3 if math.isfinite(speed) else float(np.median(iv))
            dev = np.abs(iv - nominal)
            out.update(interval_p50_ms=float(np.percentile(iv, 50)), interval_p99_ms=float(np.percentile(iv, 99)),
                       interval_max_ms=float(iv.max()), jitter_p50_ms=float(np.percentile(dev, 50)),
                       jitter_p99_ms=float(np.percentile(dev, 99)), jitter_max_ms=float(dev.max()))
        if self.lateness_s:
            la = np.asarray(self.lateness_s) * 1e3
            out.update(lateness_p50_ms=float(np.percentile(la, 50)), lateness_p99_ms=float(np.percentile(la, 99)))
        return out


# ======================================================================= messages
def _all_finite(*values) -> bool:
    for v in values:
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)):
            return False
    return True


def position_target_message(mav, target, t_ms: int, position, velocity, acceleration, yaw_rad: float):
    """SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED) with position, velocity, acceleration, yaw."""
    p, v, a = (np.asarray(x, dtype=float) for x in (position, velocity, acceleration))
    return mav.set_position_target_local_ned_encode(
        int(t_ms) & 0xFFFFFFFF, target[0], target[1], mavlink2.MAV_FRAME_LOCAL_NED, POSITION_TARGET_TYPE_MASK,
        float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]), float(v[2]),
        float(a[0]), float(a[1]), float(a[2]), float(yaw_rad), 0.0)


def attitude_target_message(mav, target, t_ms: int, q, body_rate, thrust_normalized: float):
    """SET_ATTITUDE_TARGET with attitude ``q`` (w, x, y, z), body rates [rad/s] and thrust in [0, 1]."""
    q = [float(x) for x in q]
    w = [float(x) for x in body_rate]
    return mav.set_attitude_target_encode(int(t_ms) & 0xFFFFFFFF, target[0], target[1],
                                          ATTITUDE_TARGET_TYPE_MASK, q, w[0], w[1], w[2],
                                          float(thrust_normalized))


def actuator_target_message(mav, target, t_us: int, controls):
    """SET_ACTUATOR_CONTROL_TARGET, group 0, the 8 ``controls``."""
    from companion.mavlink.output_mapping import ACTUATOR_GROUP
    return mav.set_actuator_control_target_encode(int(t_us), ACTUATOR_GROUP, target[0], target[1],
                                                  [float(c) for c in controls])


# ====================================================================== the flight
@dataclass(frozen=True)
class ControllerReference:
    """The reference handed to the controller on a flying tick (``parse_reference`` reads it).

    Attributes
    ----------
    sample : TrajectorySample
        Shaped position [m], velocity [m/s], acceleration [m/s^2], jerk, snap at this tick (NED).
    maneuvering : bool
    trajectory : ShapedTrajectory or None
        The scheduler's active trajectory (an MPC samples it over its horizon, eq. (4.23) references).
    t_maneuver_s : float or None
        Time within ``trajectory`` of this tick [s].
    yaw_rad : float
        Held yaw [rad].
    """

    sample: Any
    maneuvering: bool
    trajectory: Any
    t_maneuver_s: float | None
    yaw_rad: float


@dataclass
class FlightConfig:
    """Settings of one offboard flight (see the module docstring)."""

    vehicle: VehicleParams
    output: str = "setpoint"
    controller: str = "C"
    rate_hz: float = 100.0
    gains: Any = None
    model_scale: float = 0.9
    arm: bool = False
    land: bool = False
    #: With ``land``: how long to wait for the vehicle to report ON_GROUND and disarm [s] (flight clock).
    land_timeout_s: float = 120.0
    hold_s: float = 2.0
    duration_s: float | None = None
    prestream_s: float = 0.5
    link_timeout_s: float = 0.5
    camera_max_stale_s: float = 0.5
    camera_filter_tau_s: float = 0.125
    heartbeat_timeout_s: float = 10.0
    status: bool = True
    status_stream: Any = None
    shaper_period_s: float | None = None
    plan_from_measured_acceleration: bool = False
    telemetry_rates_hz: dict | None = None
    label: str = "flight"
    #: Optional ``gate(telemetry) -> bool`` deciding the tick at which the schedule's t = 0 is (used by
    #: ``slungload hitl`` to start exactly at the simulated scenario's initial state); default: the
    #: first tick with telemetry newer than the OFFBOARD confirmation.
    start_gate: Any = None

    def __post_init__(self):
        if self.output not in OUTPUTS:
            raise ValueError(f"--output must be one of {', '.join(OUTPUTS)}, got {self.output!r}")
        for name in ("rate_hz", "link_timeout_s", "camera_max_stale_s", "land_timeout_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        if not (self.hold_s >= 0):
            raise ValueError(f"hold_s must be >= 0, got {self.hold_s!r}")


@dataclass
class FlightResult:
    """What a flight did: exit code and reason, its history and statistics."""

    exit_code: int
    reason: str
    history: dict[str, np.ndarray]
    jitter: dict[str, float]
    link: dict[str, Any]
    counters: dict[str, Any]
    events: list[tuple[float, str]] = field(default_factory=list)
    final_mode: str = "UNKNOWN"
    metrics: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float | None = None     # wall-clock duration of Flight.run [s]


class _Abort(Exception):
    def __init__(self, code: int, reason: str):
        super().__init__(reason)
        self.code, self.reason = code, reason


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
    """

    def __init__(self, vlink, schedule, config: FlightConfig, clock=None):
        self.vlink = vlink
        self.schedule = schedule
        self.config = config
        self.clock = clock or RealtimeClock()
        self.phase = "connect"
        self.events: list[tuple[float, str]] = []
        self._rows: list[dict[str, float]] = []
        self._abort: _Abort | None = None
        self._hold_position: np.ndarray | None = None
        self._hold_yaw = 0.0
        self._t_flight0: float | None = None       # clock time of schedule t = 0
        self._last_cmd = None
        self.nonfinite_commands = 0
        self.commands_sent = 0
        self.fallback_warned = False
        self.loop = RateLoop(self.clock, config.rate_hz)
        self.payload = CameraPayloadSource(config.vehicle, velocity_filter_tau_s=config.camera_filter_tau_s,
                                           max_stale_s=config.camera_max_stale_s)
        self.vlink.on_camera(self._on_camera)
        self.controller = None
        if config.output in ("attitude", "actuator"):
            from companion.control.factory import make_controller
            self.controller = make_controller(config.controller, config.vehicle, model_scale=config.model_scale,
                                              rate_hz=config.rate_hz, gains=config.gains)
        from companion.schedule import ManeuverScheduler
        period = config.shaper_period_s if config.shaper_period_s is not None else config.vehicle.swing_period_s
        if schedule is None:
            # no maneuvers (thesis Sims 1 and 4: hold the start position against a swing disturbance)
            if config.duration_s is None:
                raise ValueError("a flight without a schedule needs FlightConfig.duration_s")
            self.scheduler = None
        else:
            self.scheduler = ManeuverScheduler(schedule, period_s=period,   # T_d of eq. (3.20) by default
                                               g=config.vehicle.gravity_m_s2)
        self._start_position: np.ndarray | None = None
        self._sched_out = None
        self._ctrl_out = None
        self._ctrl_ref = None
        self._start_requested = False
        self._start_after_t = -math.inf
        self._started = asyncio.Event()
        self._finished = asyncio.Event()
        self._end_s = math.inf
        self._status_last = 0.0
        self._stream = config.status_stream if config.status_stream is not None else sys.stderr
        self._handed_back = False

    # ---------------------------------------------------------------- logging
    def log(self, text: str) -> None:
        """A line on the console (ends the status line first)."""
        print(("\r\033[K" if self._isatty() else "") + text, file=self._stream, flush=True)

    def _isatty(self) -> bool:
        try:
            return self._stream.isatty()
        except Exception:
            return False

    def _event(self, text: str) -> None:
        t = self.clock.now()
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
        except ValueError:
            pass  # out-of-order sample (reordered datagram): ignore

    # ---------------------------------------------------------- the sequence
    async def run(self) -> FlightResult:
        """Fly; never raises for vehicle-side failures (they become the exit code)."""
        cfg = self.config
        code, reason = EXIT_OK, "done"
        watchdog = control = status = None
        loop = asyncio.get_running_loop()
        wall_t0 = time.monotonic()
        sigint_installed = False
        try:
            loop.add_signal_handler(signal.SIGINT, self._on_sigint)
            sigint_installed = True
        except (NotImplementedError, RuntimeError, ValueError):
            pass
        try:
            self.phase = "connect"
            await self.vlink.wait_heartbeat(cfg.heartbeat_timeout_s)
            self._event(f"vehicle {self.vlink.target_system}/{self.vlink.target_component} "
                        f"heartbeat, mode {self.vlink.telemetry.mode}")
            from companion.mavlink.link import telemetry_rates
            res = await self.vlink.request_telemetry(telemetry_rates(cfg.rate_hz, cfg.telemetry_rates_hz))
            refused = [k for k, v in res.items() if v != mavlink2.MAV_RESULT_ACCEPTED]
            if refused:
                self._event(f"SET_MESSAGE_INTERVAL not accepted for {', '.join(refused)} (using default rates)")
            tel = await self.vlink.wait_state(5.0)
            self._hold_position = tel.position.copy()
            self._hold_yaw = float(quat_to_euler(tel.quaternion)[2])
            watchdog = asyncio.create_task(self._watchdog(), name="link-watchdog")
            control = asyncio.create_task(self._control_task(), name="control")
            self._control = control
            if cfg.status:
                status = asyncio.create_task(self._status_task(), name="status")

            self.phase = "prestream"
            t_wall = time.monotonic()
            while time.monotonic() - t_wall < cfg.prestream_s:
                await self._check(0.02)
            self.phase = "offboard"
            await self._guarded(self.vlink.set_mode("OFFBOARD"))
            if not await self._guarded(self.vlink.wait_mode("OFFBOARD", 2.0)):
                raise _Abort(EXIT_FAILED, f"vehicle did not enter OFFBOARD (mode {self.vlink.telemetry.mode})")
            self._offboard_entered = True
            if cfg.arm:
                # sent even to an armed vehicle: PX4 accepts arming when armed (nothing changes)
                self.phase = "arm"
                await self._guarded(self.vlink.arm(True))
                await self._guarded(self.vlink.wait_armed(True, 1.5))
            if not self.vlink.telemetry.armed:
                raise _Abort(EXIT_FAILED, "vehicle is not armed (arm it, or pass --arm)")
            self._event("OFFBOARD" + (", armed" if self.vlink.telemetry.armed else ""))
            self._end_s = cfg.duration_s if cfg.duration_s is not None else self._schedule_end_s() + cfg.hold_s
            # the control task starts the schedule on its first tick with telemetry newer than the
            # OFFBOARD confirmation (the state the vehicle is in once it obeys us)
            self._start_after_t = self.vlink.telemetry.t_s
            self._start_requested = True
            await self._wait_event(self._started)
            while not self._finished.is_set():
                await self._wait_event(self._finished, 0.05)
                if self.vlink.telemetry.mode != "OFFBOARD" and not self._finished.is_set():
                    raise _Abort(EXIT_MODE_LOST, f"vehicle left OFFBOARD (now {self.vlink.telemetry.mode}); "
                                 "companion stopped")
            self.phase = "handback"
            target = "LAND" if cfg.land else "HOLD"
            await self._guarded(self.vlink.set_mode(target))
            await self._guarded(self.vlink.wait_mode(target, 2.0))
            self._event(f"handed back: {self.vlink.telemetry.mode}")
            self._handed_back = True
            if cfg.land:
                self.phase = "land"
                if not await self._wait_landed(cfg.land_timeout_s):
                    code, reason = EXIT_FAILED, (f"vehicle did not report landed and disarmed within "
                                                 f"{cfg.land_timeout_s:g} s of LAND (left in "
                                                 f"{self.vlink.telemetry.mode})")
        except _Abort as exc:
            code, reason = exc.code, exc.reason
        except TimeoutError as exc:
            code, reason = EXIT_FAILED, str(exc)
        except Exception as exc:  # command refused etc.
            from companion.mavlink.link import CommandError
            if isinstance(exc, CommandError):
                code, reason = EXIT_FAILED, str(exc)
            else:
                raise
        finally:
            if code != EXIT_OK and not (self._handed_back and code == EXIT_FAILED):
                await self._emergency_handback(code, reason)
            await _cancel_tasks(watchdog, control, status)
            if sigint_installed:
                loop.remove_signal_handler(signal.SIGINT)
        self.phase = "done" if code == EXIT_OK else self.phase
        self.log(f"flight {'done' if code == EXIT_OK else 'ended'}: {reason}")
        return FlightResult(code, reason, self.history(), self.loop.jitter(), self._link_summary(),
                            self._counters(), list(self.events) + [(t, f"camera {e}") for t, e in self.payload.events],
                            self.vlink.telemetry.mode, wall_time_s=time.monotonic() - wall_t0)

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
            await self._check(0.02)
        self._event(f"landed (EXTENDED_SYS_STATE ON_GROUND) and disarmed after {self.clock.now() - t0:.1f} s")
        return True

    def _control_failed(self) -> None:
        """Turn a crashed control task into an abort (the vehicle's offboard-loss failsafe follows)."""
        c = getattr(self, "_control", None)
        if c is not None and c.done() and self._abort is None:
            exc = c.exception() if not c.cancelled() else None
            self._abort = _Abort(EXIT_FAILED, f"control task stopped: {exc!r}")

    async def _wait_event(self, ev: asyncio.Event, timeout_s: float | None = None) -> None:
        """Wait for ``ev`` (at most ``timeout_s``), raising a pending abort at once."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not ev.is_set():
            self._control_failed()
            if self._abort is not None:
                raise self._abort
            step = 0.02 if deadline is None else min(0.02, max(0.0, deadline - time.monotonic()))
            try:
                await asyncio.wait_for(ev.wait(), step)
            except asyncio.TimeoutError:
                pass
            if deadline is not None and time.monotonic() >= deadline:
                break
        if self._abort is not None:
            raise self._abort

    def _flight_time(self) -> float:
        return -math.inf if self._t_flight0 is None else self.clock.now() - self._t_flight0

    async def _check(self, wall_s: float) -> None:
        """Sleep a little, raising the pending abort if any."""
        self._control_failed()
        if self._abort is not None:
            raise self._abort
        await asyncio.sleep(wall_s)
        if self._abort is not None:
            raise self._abort

    async def _guarded(self, aw):
        """Await ``aw`` but give up as soon as an abort is raised (link lost / SIGINT)."""
        task = asyncio.ensure_future(aw)
        while not task.done():
            if self._abort is not None:
                task.cancel()
                raise self._abort
            await asyncio.wait({task}, timeout=0.02)
        if self._abort is not None:
            raise self._abort
        return task.result()

    def _on_sigint(self) -> None:
        if self._abort is None:
            self._abort = _Abort(EXIT_INTERRUPTED, "interrupted (SIGINT): maneuvers stopped, position held, "
                                                   "OFFBOARD left")

    async def _watchdog(self) -> None:
        timeout = self.config.link_timeout_s
        while True:
            silence = self.vlink.silence_s()
            if silence > timeout:
                self._abort = _Abort(EXIT_LINK_LOST, f"link lost: no telemetry from the vehicle for {silence:.2f} s "
                                     f"(limit {timeout:g} s); schedule stopped, HOLD commanded")
                return
            await asyncio.sleep(min(0.02, timeout / 10))

    async def _emergency_handback(self, code: int, reason: str) -> None:
        """After an abort: hold position and leave OFFBOARD (to HOLD), bounded in time."""
        self._hold_here()
        if self.vlink.target_system is None:
            return
        if code == EXIT_LINK_LOST:
            # the vehicle is silent: one DO_SET_MODE HOLD, without waiting for an ACK
            try:
                from companion.mavlink import px4_modes
                main, sub = px4_modes.mode_from_name("HOLD")
                sysid, compid = self.vlink.target_system, self.vlink.target_component or 1
                for _ in range(2):
                    self.vlink.send(self.vlink.mav.command_long_encode(
                        sysid, compid, mavlink2.MAV_CMD_DO_SET_MODE, 0, px4_modes.BASE_MODE_CUSTOM, main, sub,
                        0, 0, 0, 0))
            except Exception:
                pass
            self.log(reason)
            return
        self.log(reason)
        if code == EXIT_MODE_LOST or not getattr(self, "_offboard_entered", False):
            return                       # OFFBOARD never ours (or taken back): leave the mode alone
        self.phase = "handback"
        try:
            await asyncio.wait_for(self.vlink.set_mode("LAND" if (self.config.land and code == EXIT_OK) else "HOLD",
                                                       timeout_s=0.3, retries=3), 1.5)
            await self.vlink.wait_mode("HOLD", 1.0)
        except Exception as exc:
            self.log(f"could not command HOLD: {exc}")
        self.log(f"vehicle mode now {self.vlink.telemetry.mode}")

    def _hold_here(self) -> None:
        tel = self.vlink.telemetry
        if tel.valid:
            self._hold_position = tel.position.copy()
        self._frozen = True

    # ------------------------------------------------------------ control task
    def _reference(self, t_flight: float, tel):
        """(sample-like, scheduler output or None, maneuvering) for this tick."""
        from companion.trajectory import TrajectorySample
        if self._abort is not None and not getattr(self, "_frozen", False):
            self._hold_here()            # stop the maneuvers: hold where the vehicle is now
        if self._t_flight0 is None or getattr(self, "_frozen", False):
            z = np.zeros(3)
            p = self._hold_position if self._hold_position is not None else tel.position
            return TrajectorySample(np.asarray(p, float), z, z, z, z), None, False
        if self.scheduler is None:       # no schedule: hold the start position (as ``slungload sim``)
            z = np.zeros(3)
            return TrajectorySample(np.asarray(self._start_position, float), z, z, z, z), None, False
        acc = tel.acceleration if self.config.plan_from_measured_acceleration else None
        out = self.scheduler.reference(t_flight, tel.position, tel.velocity, acc)
        return out.sample, out, bool(out.maneuvering)

    async def _control_task(self) -> None:
        cfg = self.config
        vl = self.vlink
        while True:
            t_tick = await self.loop.tick()
            if isinstance(self.clock, VehicleClock):
                t_tick = self.clock.now()        # the time stamp of the state this tick uses
            tel = vl.telemetry
            if not tel.valid:
                continue
            gate = cfg.start_gate
            if self._t_flight0 is None and self._abort is None and (
                    gate(tel) if gate is not None else
                    (self._start_requested and tel.t_s > self._start_after_t + 1e-9)):
                # schedule t = 0: this tick, from the state measured now (Algorithm 4)
                self._t_flight0 = t_tick
                self._start_position = tel.position.copy()
                if self.scheduler is not None:
                    self.scheduler.start(tel.position.copy())
                # the camera estimator starts afresh with the flight (as in ``slungload sim``): its
                # filter is initialised from the first two frames of the flight, not from the hover
                self.payload.estimator.reset()
                cam = tel.camera
                if cam is not None and cam.t_s >= tel.t_s - 1e-9:      # this tick's frame counts
                    self._on_camera(cam)
                if self.controller is not None:
                    self.controller.reset(t_tick, None, None)
                self.phase = "fly"
                self._started.set()
            t_flight = t_tick - self._t_flight0 if self._t_flight0 is not None else -math.inf
            if self._t_flight0 is not None and self.phase == "fly" and t_flight >= self._schedule_end_s():
                self.phase = "hold"
            sample, sched_out, maneuvering = self._reference(t_flight, tel)
            self._sched_out = sched_out
            # payload from the camera (eqs. 5.1-5.10), vehicle time base
            # (the swing-free fallback uses the previous controller output with the reference it was for)
            pay_p, pay_v, from_cam = self.payload.measurement(
                tel.t_s, tel.position, tel.velocity, tel.quaternion, tel.body_rate, self._ctrl_out, self._ctrl_ref)
            if self._t_flight0 is not None and not self._finished.is_set():
                if not from_cam and not self.fallback_warned and not (self.controller is not None
                                                                      and self.controller.variant == "A"):
                    self.fallback_warned = True
                    self.log(f"warning: no camera frame for {cfg.camera_max_stale_s:g} s at t={t_flight:.2f} s; "
                             "swing feedback off (Controller A behaviour) until the payload is seen again")
                elif from_cam and self.fallback_warned:
                    self.fallback_warned = False
                    self.log(f"camera sees the payload again at t={t_flight:.2f} s")
            if sched_out is not None:
                # the scheduler's output itself (as ``slungload sim`` passes it): an MPC (D/E) samples
                # the active trajectory over its horizon instead of extrapolating this tick's sample
                ref = ControllerReference(sample, maneuvering, getattr(sched_out, "trajectory", None),
                                          getattr(sched_out, "t_maneuver_s", None), self._hold_yaw)
            else:
                ref = {"position": sample.position, "velocity": sample.velocity,
                       "acceleration": sample.acceleration, "jerk": sample.jerk, "snap": sample.snap,
                       "yaw_rad": self._hold_yaw, "maneuvering": maneuvering}
            t_ms = int(round(max(tel.t_s, 0.0) * 1e3))
            target = (vl.target_system, vl.target_component or 1)
            out = None
            thrust_norm = math.nan
            msg = None
            if cfg.output == "setpoint":
                ok = _all_finite(sample.position, sample.velocity, sample.acceleration, self._hold_yaw)
                if ok:
                    msg = position_target_message(vl.mav, target, t_ms, sample.position, sample.velocity,
                                                  sample.acceleration, self._hold_yaw)
            else:
                meas = {"quad_position": tel.position, "quad_velocity": tel.velocity,
                        "quad_quaternion": tel.quaternion, "quad_body_rate": tel.body_rate,
                        "payload_position": pay_p, "payload_velocity": pay_v}
                out = self.controller.update(t_tick, meas, ref)
                self._ctrl_out, self._ctrl_ref = out, sample
                if cfg.output == "attitude":
                    from companion.mavlink.output_mapping import thrust_N_to_normalized
                    f_des = np.asarray(out["f_des_N"], dtype=float)
                    heading = -quat_to_rotation(tel.quaternion)[:, 2]
                    thrust_N = float(f_des @ heading)                                   # eq. (3.38)
                    ok = _all_finite(out["q_des"], out["body_rate_des_rad_s"], thrust_N)
                    if ok:
                        thrust_norm = thrust_N_to_normalized(thrust_N, cfg.vehicle)
                        msg = attitude_target_message(vl.mav, target, t_ms, out["q_des"],
                                                      out["body_rate_des_rad_s"], thrust_norm)
                else:
                    from companion.mavlink.output_mapping import rpm_to_actuator_controls
                    ok = _all_finite(out["rpm"])
                    if ok:
                        msg = actuator_target_message(vl.mav, target, int(round(max(tel.t_s, 0.0) * 1e6)),
                                                      rpm_to_actuator_controls(out["rpm"], cfg.vehicle))
            if msg is None:
                # never send a non-finite command: repeat the last finite one, stamped with this tick's time
                self.nonfinite_commands += 1
                msg = self._restamp(self._last_cmd, t_ms)
            if msg is not None and vl.send(msg):
                self.commands_sent += 1
                self._last_cmd = msg
            if self._t_flight0 is not None and not self._finished.is_set():
                self._record(t_flight, tel, sample, sched_out, pay_p, pay_v, from_cam, out, thrust_norm,
                             maneuvering)
                if t_flight >= self._end_s - 1e-6:
                    self._finished.set()           # the last row is at (or just past) the end

    @staticmethod
    def _restamp(msg, t_ms: int):
        if msg is None:
            return None
        import copy
        m = copy.copy(msg)
        if hasattr(m, "time_usec"):
            m.time_usec = int(t_ms) * 1000
        elif hasattr(m, "time_boot_ms"):
            m.time_boot_ms = int(t_ms)
        return m

    # ------------------------------------------------------------------ history
    def _record(self, t_flight, tel, sample, sched_out, pay_p, pay_v, from_cam, out, thrust_norm,
                maneuvering) -> None:
        """One history row; column names as ``slungload sim`` (sim_bridge.history) where they mean the same."""
        if not math.isfinite(t_flight):
            return
        row: dict[str, float] = {"t_s": t_flight, "vehicle_t_s": tel.t_s}
        for name, vec in (("quad_{}_m", tel.position), ("quad_v{}_m_s", tel.velocity)):
            for k, ax in enumerate("xyz"):
                row[name.format(ax)] = vec[k]
        for k, c in enumerate("wxyz"):
            row[f"quad_q{c}"] = tel.quaternion[k]
        for k, c in enumerate("pqr"):
            row[f"quad_{c}_rad_s"] = tel.body_rate[k]
        tp, tv = tel.true_payload_position, tel.true_payload_velocity
        if tp is not None and not abs(tel.t_s - tel.true_payload_t_s) <= 0.6 / self.config.rate_hz:
            tp = tv = None                  # the evaluation channel is not of this tick: not used
        for k, ax in enumerate("xyz"):
            row[f"payload_{ax}_m"] = tp[k] if tp is not None else math.nan
        for k, ax in enumerate("xyz"):
            row[f"payload_v{ax}_m_s"] = tv[k] if tv is not None else math.nan
        mount = quat_to_rotation(tel.quaternion) @ np.asarray(self.config.vehicle.cables[0].quad_attachment_m)
        est_angle = float(angle_from_down_deg(np.asarray(pay_p) - tel.position - mount))       # eq. (3.49)
        row["swing_angle_deg"] = (float(angle_from_down_deg(np.asarray(tp) - tel.position - mount))
                                  if tp is not None else est_angle)
        row["swing_angle_est_deg"] = est_angle
        for name, vec in (("ref_{}_m", sample.position), ("ref_v{}_m_s", sample.velocity),
                          ("ref_a{}_m_s2", sample.acceleration)):
            for k, ax in enumerate("xyz"):
                row[name.format(ax)] = vec[k]
        row["xy_error_m"] = float(np.hypot(sample.position[0] - tel.position[0], sample.position[1] - tel.position[1]))
        for name, vec in (("payload_est_{}_m", pay_p), ("payload_est_v{}_m_s", pay_v)):
            for k, ax in enumerate("xyz"):
                row[name.format(ax)] = vec[k]
        row["camera_ok"] = 1.0 if from_cam else 0.0
        row["true_payload_age_s"] = tel.t_s - tel.true_payload_t_s
        row["maneuvering"] = 1.0 if maneuvering else 0.0
        row["maneuver_index"] = float(sched_out.maneuver_index) if sched_out is not None else 0.0
        if out is not None:
            for k in range(4):
                row[f"rpm_cmd_{k}"] = out["rpm"][k]
            row["thrust_cmd_N"] = out["thrust_N"]
            for key, col in (("f_des_N", "f_des_{}_N"), ("f_oscil_N", "f_oscil_{}_N"), ("f_path_N", "f_path_{}_N"),
                             ("payload_ref_position", "payload_ref_{}_m")):
                for k in range(3):
                    row[col.format(k)] = out[key][k]
            row["ref_swing_angle_deg"] = out.get("ref_swing_angle_deg", math.nan)
            row["saturated"] = float(bool(out.get("saturated", False)))
            row["held"] = float(bool(out.get("held", False)))
        row["thrust_normalized"] = thrust_norm
        self._rows.append(row)

    def history(self) -> dict[str, np.ndarray]:
        """The flight's history as named columns (units in the names)."""
        if not self._rows:
            return {}
        names: list[str] = []
        for r in self._rows:
            for k in r:
                if k not in names:
                    names.append(k)
        return {n: np.array([float(r.get(n, math.nan)) for r in self._rows]) for n in names}

    def _link_summary(self) -> dict[str, Any]:
        vl = self.vlink
        d = {"rx_from_vehicle": vl.rx_count, "rx_lost": vl.rx_lost, "loss_fraction": vl.loss_fraction,
             "rx_reordered": vl.rx_reordered, "rx_duplicated": vl.rx_duplicated,
             "heartbeats": vl.heartbeats, "camera_samples": vl.telemetry.camera_samples}
        try:
            d.update({f"transport_{k}": v for k, v in vl.link.stats.as_dict().items()})
        except Exception:
            pass
        return d

    def _counters(self) -> dict[str, Any]:
        return {"commands_sent": self.commands_sent, "nonfinite_commands": self.nonfinite_commands,
                "camera_fallback_ticks": self.payload.fallback_ticks, "control_ticks": self.loop.ticks,
                "output": self.config.output, "controller": self.config.controller if self.controller else "PX4"}

    # ------------------------------------------------------------------ status
    async def _status_task(self) -> None:
        tty = self._isatty()
        period = 0.2 if tty else 1.0
        while True:
            await asyncio.sleep(period)
            self._print_status(tty)

    def status_line(self) -> str:
        """Phase, maneuver k of n, swing angle, XY error, link quality."""
        r = self._rows[-1] if self._rows else {}
        so = self._sched_out
        k = so.maneuver_index if so is not None else 0
        n = so.n_maneuvers if so is not None else (self.scheduler.n_maneuvers if self.scheduler else 0)
        t = self._flight_time()
        ts = f"t={t:6.2f}s" if math.isfinite(t) else "t=  --  "
        cam = "cam ok" if r.get("camera_ok", 0.0) else "cam --"
        return (f"{self.phase:<9} {ts} maneuver {k}/{n}  swing {r.get('swing_angle_deg', math.nan):5.1f} deg  "
                f"xy err {r.get('xy_error_m', math.nan):5.2f} m  {cam}  link {self.vlink.rx_rate_hz():4.0f} msg/s "
                f"loss {100 * self.vlink.loss_fraction:4.1f}% (reord {self.vlink.rx_reordered} dup "
                f"{self.vlink.rx_duplicated})  mode {self.vlink.telemetry.mode}")

    def _print_status(self, tty: bool) -> None:
        line = self.status_line()
        if tty:
            print("\r\033[K" + line, end="", file=self._stream, flush=True)
        else:
            print(line, file=self._stream, flush=True)


async def _cancel_tasks(*tasks) -> None:
    """Cancel and reap ``tasks``, cancelling again while one is still running: Python 3.11's
    ``asyncio.wait_for`` can swallow a cancellation that coincides with its inner wait finishing
    (CPython gh-86296), which would leave a ``while True`` task (the control loop) running forever."""
    pending = {t for t in tasks if t is not None}
    while pending:
        for t in pending:
            t.cancel()
        done, pending = await asyncio.wait(pending, timeout=0.05)
        for t in done:
            if not t.cancelled():
                t.exception()           # retrieved: no "exception was never retrieved" warning


# ======================================================================= outputs
def write_flight_logs(result: FlightResult, log_dir: str | Path, *, vehicle: VehicleParams, plots: bool = True,
                      extra_metrics: dict | None = None, scenario: str = "flight",
                      maneuver_end_s: float | None = None, duration_s: float | None = None) -> dict[str, Path]:
    """history.csv, metrics.json (the keys of ``slungload sim`` plus flight statistics) and plots in ``log_dir``."""
    from companion.flightlog import write_history_csv, write_json
    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    hist = result.history
    if hist:
        paths["history"] = write_history_csv(log_dir / "history.csv", hist)
    metrics = flight_metrics(result, vehicle, scenario=scenario, maneuver_end_s=maneuver_end_s,
                             duration_s=duration_s)
    if extra_metrics:
        metrics.update(extra_metrics)
    paths["metrics"] = write_json(log_dir / "metrics.json", metrics)
    result.metrics = metrics
    if plots and hist:
        try:
            label = str(result.counters.get("controller", "C"))
            label = label if label in ("A", "B", "C", "D", "E") else "PX4"
            paths.update(_plots(hist, log_dir, label=label, title=scenario))
        except Exception as exc:  # plotting must never lose a flight's log
            print(f"plots skipped: {exc}", file=sys.stderr)
    return paths


def flight_metrics(result: FlightResult, vehicle: VehicleParams, *, scenario: str = "flight",
                   maneuver_end_s: float | None = None, duration_s: float | None = None) -> dict[str, Any]:
    """``companion.metrics.compute_metrics`` of the flown part (the keys of ``slungload sim``)
    plus exit code, control-loop jitter, link and command statistics."""
    from companion.metrics import compute_metrics
    hist = result.history
    m: dict[str, Any] = {}
    if hist and len(hist.get("t_s", ())) > 1:
        m.update(compute_metrics(hist, controller=str(result.counters.get("controller", "")), scenario=scenario,
                                 maneuver_end_s=maneuver_end_s or 0.0, duration_s=duration_s,
                                 wall_time_s=result.wall_time_s))
        m["max_swing_est_deg"] = float(np.nanmax(hist["swing_angle_est_deg"]))
        m["camera_fallback_fraction"] = float(1.0 - np.mean(hist["camera_ok"]))
    else:   # nothing flown (e.g. the link was lost first): every key of `slungload sim`, undefined
        empty = {k: np.zeros(0) for k in ("t_s", "swing_angle_deg", "quad_x_m", "quad_y_m")}
        m.update(compute_metrics(empty, controller=str(result.counters.get("controller", "")), scenario=scenario,
                                 wall_time_s=result.wall_time_s))
    m["exit_code"] = result.exit_code
    m["exit_reason"] = result.reason
    m["final_mode"] = result.final_mode
    m.update({(k if k.startswith("jitter") else f"loop_{k}"): v for k, v in result.jitter.items()})
    m.update({f"link_{k}": v for k, v in result.link.items()})
    m.update(result.counters)
    return m


def _plots(hist: dict[str, np.ndarray], log_dir: Path, label: str = "C", title: str = "") -> dict[str, Path]:
    """The ``companion.plots`` figures that apply to a flight, plus the camera estimate against truth."""
    from companion import plots as cplots
    hs = {label: hist}
    pre = f"{title}: " if title else ""
    paths: dict[str, Path] = {
        "plot_swing": cplots.plot_swing_angle(hs, log_dir / "swing_angle.png", pre + "swing angle"),
        "plot_xy_error": cplots.plot_xy_error(hs, log_dir / "xy_error.png", pre + "XY tracking error"),
        "plot_top_view": cplots.plot_top_view(hs, log_dir / "top_view.png", pre + "top view"),
    }
    if "f_oscil_0_N" in hist:
        paths["plot_oscillation_force"] = cplots.plot_oscillation_force(
            hs, log_dir / "oscillation_force.png", pre + "oscillation force")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.0, 4.0), dpi=110)
    t = hist["t_s"]
    if np.any(np.isfinite(hist.get("payload_x_m", np.array([np.nan])))):
        ax.plot(t, hist["swing_angle_deg"], label="true (evaluation channel)")
    ax.plot(t, hist["swing_angle_est_deg"], "--", label="camera estimate, eqs. (5.1)-(5.10)")
    lost = hist["camera_ok"] < 0.5
    if lost.any():
        ax.fill_between(t, 0, 1, where=lost, transform=ax.get_xaxis_transform(), alpha=0.15, color="red",
                        label="no frame for > max_stale_s (Controller A behaviour)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("swing angle (deg)")
    ax.set_title(pre + "payload swing from the camera")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    fig.tight_layout()
    p = log_dir / "camera_estimate.png"
    fig.savefig(p)
    plt.close(fig)
    paths["plot_camera"] = p
    return paths
