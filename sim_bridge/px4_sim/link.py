"""The PX4 simulator's links: PX4 SITL over TCP in lockstep, a flight controller over serial (HITL).

:class:`Px4SimServer` listens on TCP (default port 4560) for PX4's
``simulator_mavlink`` client (see :mod:`sim_bridge.px4_sim.simulator` for the protocol as
read from PX4's source). One PX4 at a time: a second client while one is
connected is closed at once and counted (``rejected_clients``). When PX4
disconnects the physics stops where it is; a reconnecting PX4 (a restart)
receives sensors from the same state with ``time_usec`` continuing, and the
lockstep gate is armed again (free-run until its first actuator message).
Bytes that are not MAVLink are skipped and counted (``bad_data``).

PX4 without lockstep (``flags`` bit 0 of its HIL_ACTUATOR_CONTROLS clear: a build without the lockstep
scheduler, e.g. ``px4-sitl -V 1.13-nolockstep``) runs on its own real-time clock and ignores
``time_usec``: px4-sim then runs in real time (1x whatever ``speed``, ``real_time_steps``) with the
latest controls held, and estimates PX4's clock from the actuator messages' ``time_usec`` (PX4's clock
when sent) against its own: the offset is the largest of the last :data:`OFFSET_WINDOW` samples (a
message's transit only makes a sample smaller), kept in ``Px4Simulator.px4_clock_offset_us``, so the
payload camera's LANDING_TARGET is stamped in PX4's clock as in lockstep (the companion's vehicle
clock is PX4's).

Hostile input: a HIL_ACTUATOR_CONTROLS stamped later than the last HIL_SENSOR sent (PX4's clock is
that sample's ``time_usec``; PX4 never answers ahead of it) is taken as an answer to that sample only
(clamped, counted in ``future_actuator_times``), so one ``time_usec = 2^64-1`` cannot switch the
lockstep gate off. A message whose handling raises is skipped and counted (``handler_errors``). An
error in the server's own connection task ends :meth:`Px4SimServer.run` with :attr:`failure` set
(``slungload px4-sim`` prints it and exits 1) instead of leaving a process that waits for ever.

:func:`run_realtime` drives the same :class:`~sim_bridge.px4_sim.simulator.Px4Simulator`
over any :mod:`companion.mavlink.transport` link in real time, with the latest
actuator controls held: PX4 in HITL mode (``SYS_HITL=1``) keeps its own clock
and does not lockstep.

Companion-paced lockstep (``companion_lead_s``, ``slungload px4-sim --pace-companion``): PX4 waits for
each HIL_SENSOR, but the companion (``slungload fly --clock vehicle``) is a third process nobody waited
for; starved of CPU it fell behind PX4's clock. ``fly`` reports on the payload link, after each control
tick, MAVLink SYSTEM_TIME with ``time_boot_ms`` = the vehicle time of that tick (PX4's clock).
Once a report has come, physics does not step (no next HIL_SENSOR, so PX4 does not move either) beyond
the companion's time plus ``companion_lead_s`` (PX4's clock; default :data:`COMPANION_LEAD_S`): the
setpoints reach PX4 as they would in real time, whoever is short of CPU. A companion silent for
``companion_timeout_s`` wall seconds (not started, finished, killed) releases the pace: physics runs
unpaced again (counted in ``companion_timeouts``) until the next report; nothing deadlocks. Counted:
``companion_reports``, ``paced_waits`` (steps that waited) and ``paced_wait_s`` (their wall time). PX4
without lockstep keeps its own clock: no pacing then.

``tlog_path`` writes every frame of the simulator link, both directions, as a
pymavlink telemetry log (the transport's writer), for reports of a mismatch
with a real PX4.
"""
from __future__ import annotations

import asyncio
import math
import socket
import time
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink2

from collections import deque

from companion.mavlink.transport import TlogWriter  # the project's one tlog format
from sim_bridge.px4_sim.simulator import Px4Simulator

#: actuator messages over which PX4's clock offset is estimated without lockstep (about 0.25 s at 250 Hz)
OFFSET_WINDOW = 64
#: HIL_ACTUATOR_CONTROLS flags bit: PX4 runs the lockstep scheduler (SimulatorMavlink.cpp)
FLAG_LOCKSTEP = 1
#: how far (PX4's clock) physics may run ahead of the companion's last finished tick [s] (companion-paced
#: lockstep): fly's 100 Hz tick k+1 needs a state stamped at or after its time, so at least one control
#: period plus the telemetry's interval and age must fit in it
COMPANION_LEAD_S = 0.03
#: a companion silent for this long [s] (wall) no longer paces physics
COMPANION_TIMEOUT_S = 1.0


class _Writer:
    """File-like sink for pymavlink's ``MAVLink.send``: the TCP stream and the tlog.

    Between :meth:`hold` and :meth:`flush` the frames are collected and written to the stream at once:
    one ``send`` system call per sensor period instead of one per message (under cProfile against PX4
    v1.17, 11,526 sends took 4.3 of px4-sim's 17.4 s; without the profiler the wall-clock gain is within
    this loaded machine's noise: 25 s simulated in 6.2-8.9 s before, 6.8-7.7 s after, PX4 sets the pace).
    """

    def __init__(self, writer: asyncio.StreamWriter, tlog: TlogWriter | None):
        self.writer, self.tlog = writer, tlog
        self._held: bytearray | None = None

    def write(self, data: bytes) -> None:
        if self._held is not None:
            self._held += data
        else:
            self.writer.write(data)
        if self.tlog is not None:
            self.tlog.write(data)

    def hold(self) -> None:
        if self._held is None:
            self._held = bytearray()

    def flush(self) -> None:
        held, self._held = self._held, None
        if held:
            self.writer.write(bytes(held))


class _Peer:
    """One connected PX4."""

    def __init__(self, reader, writer, mav):
        self.reader, self.writer, self.mav = reader, writer, mav
        self.closed = asyncio.Event()
        self.started = asyncio.Event()          # first message (PX4 sends its HEARTBEAT first)
        self.actuator = asyncio.Event()
        self.actuator_time_usec = -1
        self.sensor_time_usec = -1              # time_usec of the last HIL_SENSOR sent
        self.sensor_sent_wall_s = 0.0           # when it was sent (monotonic)
        self.lockstep: bool | None = None       # PX4's first actuator message decides
        self.offsets: deque = deque(maxlen=OFFSET_WINDOW)
        self.waiter: asyncio.Future | None = None     # the lockstep gate's wait (woken by an answer or a close)
        self.first_actuator = False
        self.unanswered = False      # the last lockstep sample went unanswered (wait one period, not a timeout)
        self.heartbeats = 0
        self.px4_armed = False

    def wake(self) -> None:
        if self.waiter is not None and not self.waiter.done():
            self.waiter.set_result(None)


def handle_px4_message(sim: Px4Simulator, msg, send: Callable, counters: dict) -> str:
    """Apply one message from PX4 to the simulator; returns its type. Shared by both link kinds."""
    mtype = msg.get_type()
    if mtype == "HIL_ACTUATOR_CONTROLS":
        sim.apply_actuators(msg)
    elif mtype == "COMMAND_LONG":
        if msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = sim.set_message_interval(msg.param1, msg.param2)
        else:
            result = mavlink2.MAV_RESULT_UNSUPPORTED
            counters["unsupported_commands"] = counters.get("unsupported_commands", 0) + 1
        send(lambda mav: mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(),
                                                msg.get_srcComponent()))
    elif mtype == "HEARTBEAT":
        counters["heartbeats"] = counters.get("heartbeats", 0) + 1
    else:
        counters["other_messages"] = counters.get("other_messages", 0) + 1
    return mtype


class _WallAnchor:
    """The wall time (monotonic) at which physics step ``k0`` was taken: step ``k`` is due ``(k + 1 - k0)``
    periods later. Reset after a wait or a stall so physics never races to catch up."""

    def __init__(self, k: int):
        self.reset(k)

    def reset(self, k: int) -> None:
        self.wall0_s, self.k0 = time.monotonic(), k

    def lag_s(self, k: int, dt_s: float, speed: float = 1.0) -> float:
        """Wall seconds until step ``k`` is due at ``dt_s / speed`` per step (negative: late)."""
        return self.wall0_s + (k + 1 - self.k0) * dt_s / speed - time.monotonic()


class _HeartbeatSchedule:
    """Every ``every`` sensor periods, from step ``next_k`` on, a HEARTBEAT goes with the sample."""

    def __init__(self, every: int, next_k: int):
        self.every, self.next_k = every, next_k

    def due(self, k: int) -> bool:
        if k < self.next_k:
            return False
        self.next_k = k + self.every
        return True


class Px4SimServer:
    """PX4 SITL's external simulator on TCP, in lockstep.

    Parameters
    ----------
    sim : Px4Simulator
    host, port : where to listen (port 0: any free port, see :attr:`port` after :meth:`start`)
    speed : float or None
        At most this many times real time; ``None`` as fast as PX4 answers.
    payload_link : MavlinkLink, optional
        Link to the companion for the payload camera (LANDING_TARGET).
    tlog_path : path, optional
        tlog of the PX4 link (both directions).
    lockstep_timeout_s : float
        Wall time to wait for PX4's answer to one HIL_SENSOR. If it never comes (lost on the link),
        physics steps on with the held controls after this, as PX4's Gazebo bridge does after
        its 1 s poll timeout (counted in ``lockstep_timeouts``); until PX4 answers again each further
        sample waits one sensor period (``unanswered_steps``), so PX4's clock runs on in real time.
    companion_lead_s : float or None
        Companion-paced lockstep (module docstring): physics stays within this much vehicle time of the
        companion's last SYSTEM_TIME report on ``payload_link``; None: not paced.
    companion_timeout_s : float
        Wall seconds of companion silence after which physics runs unpaced again.
    """

    def __init__(self, sim: Px4Simulator, host: str = "0.0.0.0", port: int = 4560, speed: float | None = 1.0,
                 payload_link=None, tlog_path=None, lockstep_timeout_s: float = 1.0,
                 companion_lead_s: float | None = None, companion_timeout_s: float = COMPANION_TIMEOUT_S):
        if speed is not None and not (speed > 0):
            raise ValueError(f"speed: must be > 0 or None (as fast as PX4), got {speed!r}")
        if companion_lead_s is not None and not (0 <= companion_lead_s < 10):
            raise ValueError(f"companion_lead_s: must be in [0, 10) s or None, got {companion_lead_s!r}")
        if not (0 < companion_timeout_s < 3600):
            raise ValueError(f"companion_timeout_s: must be in (0, 3600) s, got {companion_timeout_s!r}")
        if companion_lead_s is not None and payload_link is None:
            raise ValueError("companion_lead_s: pacing needs the payload link the companion reports on")
        self.companion_lead_s = companion_lead_s
        self.companion_timeout_s = float(companion_timeout_s)
        self._companion_us = -1                  # vehicle time [us] of the companion's last finished tick
        self._companion_wall_s = -math.inf       # when that report came (monotonic)
        self._pace_waiter: asyncio.Future | None = None
        #: wall seconds physics waited for the companion (companion-paced lockstep)
        self.paced_wait_s = 0.0
        self.sim, self.host, self.port, self.speed = sim, host, int(port), speed
        self.lockstep_timeout_s = float(lockstep_timeout_s)
        self.payload_link = payload_link
        self._tlog = TlogWriter(tlog_path) if tlog_path else None
        self._server: asyncio.AbstractServer | None = None
        self._peer: _Peer | None = None
        self._handlers: set[asyncio.Task] = set()
        self._done = asyncio.Event()
        self.duration_s: float | None = None
        self.counters: dict[str, int] = {"connections": 0, "disconnects": 0, "rejected_clients": 0,
                                         "bad_data": 0, "parse_errors": 0, "lockstep_steps": 0, "lockstep_timeouts": 0, "unanswered_steps": 0,
                                         "free_run_steps": 0, "sensor_messages": 0, "gps_messages": 0,
                                         "ground_truth_messages": 0, "camera_messages": 0,
                                         "future_actuator_times": 0, "handler_errors": 0, "real_time_steps": 0,
                                         "companion_reports": 0, "paced_waits": 0, "companion_timeouts": 0}
        #: why the server stopped on its own (an error in its connection task), or None
        self.failure: str | None = None
        if companion_lead_s is not None:
            payload_link.add_listener(self._on_payload_message)

    # ------------------------------------------------------------------ companion-paced lockstep
    def _on_payload_message(self, msg) -> None:
        """The companion's SYSTEM_TIME: the vehicle time [ms] of its last finished control tick."""
        if msg.get_type() != "SYSTEM_TIME":
            return
        self.counters["companion_reports"] += 1
        self._companion_us = int(msg.time_boot_ms) * 1000
        self._companion_wall_s = time.monotonic()
        self._wake_pace()

    def _wake_pace(self) -> None:
        w = self._pace_waiter
        if w is not None and not w.done():
            w.set_result(None)

    async def _pace(self, peer: _Peer) -> bool:
        """Before the next physics step: wait while it would run more than the lead ahead of the companion.
        Returns True if it waited."""
        sim = self.sim
        lead_us = int(round(self.companion_lead_s * 1e6))
        step_us = int(round(sim.dt * 1e6))
        loop = asyncio.get_running_loop()
        waited = False
        t0 = time.monotonic()
        while not (peer.closed.is_set() or self._done.is_set()):
            if self._companion_us < 0:
                break                                       # no companion has reported yet
            silent_until = self._companion_wall_s + self.companion_timeout_s
            if time.monotonic() >= silent_until:
                if waited:
                    self.counters["companion_timeouts"] += 1
                self._companion_us = -1                     # unpaced until the next report
                break
            # PX4's clock of the next sample vs the companion's (PX4's clock) plus the lead
            if sim.time_usec + step_us + sim.px4_clock_offset_us <= self._companion_us + lead_us:
                break
            waited = True
            self._pace_waiter = loop.create_future()
            timer = loop.call_later(max(0.0, silent_until - time.monotonic()), self._wake_pace)
            try:
                await self._pace_waiter
            finally:
                timer.cancel()
                self._pace_waiter = None
        if waited:
            self.counters["paced_waits"] += 1
            self.paced_wait_s += time.monotonic() - t0
        return waited

    @property
    def connected(self) -> bool:
        return self._peer is not None

    async def start(self) -> int:
        """Listen; returns the bound port."""
        self._server = await asyncio.start_server(self._on_client, self.host, self.port, reuse_address=True)
        self.port = self._server.sockets[0].getsockname()[1]
        return self.port

    async def run(self, duration_s: float | None = None) -> None:
        """Serve PX4 until :meth:`stop` or until ``duration_s`` of simulated time have passed."""
        self.duration_s = duration_s
        if self._server is None:
            await self.start()
        await self._done.wait()

    def stop(self) -> None:
        self._done.set()
        self._wake_pace()
        if self._peer is not None:
            self._peer.wake()

    async def close(self) -> None:
        self.stop()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
            self._server = None
        if self._peer is not None:
            self._peer.closed.set()
            self._peer.wake()
        if self._handlers:
            await asyncio.wait(set(self._handlers), timeout=2.0)
        if self._tlog is not None:
            self._tlog.close()

    # ------------------------------------------------------------------ connections
    async def _on_client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if self._peer is not None or self._done.is_set():
            self.counters["rejected_clients"] += 1
            writer.close()
            return
        sock = writer.get_extra_info("socket")
        if sock is not None:
            try:
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                pass
        c = self.sim.config
        mav = mavlink2.MAVLink(_Writer(writer, self._tlog), srcSystem=c.system_id, srcComponent=c.component_id)
        mav.robust_parsing = True
        peer = self._peer = _Peer(reader, writer, mav)
        self.counters["connections"] += 1
        me = asyncio.current_task()
        self._handlers.add(me)
        reading = asyncio.create_task(self._read(peer))
        try:
            await self._serve(peer)
        except (ConnectionError, OSError):
            pass
        except Exception as exc:       # our own bug or an input we did not bound: stop, say why
            self.failure = f"connection task failed: {type(exc).__name__}: {exc}"
            self.stop()
        finally:
            self._handlers.discard(me)
            reading.cancel()
            try:
                await reading
            except asyncio.CancelledError:
                pass
            self.counters["disconnects"] += 1
            self._peer = None
            writer.close()

    async def _read(self, peer: _Peer) -> None:
        try:
            while True:
                data = await peer.reader.read(65536)
                if not data:
                    break
                self._feed(peer, data)
        except (ConnectionError, OSError):
            pass
        finally:
            peer.closed.set()
            peer.wake()
            self._wake_pace()

    def _feed(self, peer: _Peer, data: bytes) -> None:
        try:
            msgs = peer.mav.parse_buffer(data) or []
        except Exception:   # pymavlink can raise on some corrupt frames even when robust: resynchronise
            self.counters["parse_errors"] += 1
            c = self.sim.config
            fresh = mavlink2.MAVLink(peer.mav.file, srcSystem=c.system_id, srcComponent=c.component_id)
            fresh.robust_parsing = True
            fresh.seq = peer.mav.seq
            peer.mav = fresh
            return
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.counters["bad_data"] += 1
                continue
            if self._tlog is not None:
                self._tlog.write(m.get_msgbuf())
            peer.started.set()
            try:
                mtype = handle_px4_message(self.sim, m, lambda build: peer.mav.send(build(peer.mav)), self.counters)
            except Exception as exc:       # one bad message never ends PX4's connection
                self.counters["handler_errors"] += 1
                self.sim.last_error = f"{m.get_type()}: {type(exc).__name__}: {exc}"
                continue
            if mtype == "HIL_ACTUATOR_CONTROLS":
                peer.first_actuator = True
                if peer.lockstep is None:
                    peer.lockstep = bool(int(m.flags) & FLAG_LOCKSTEP)
                t = int(m.time_usec)
                if not peer.lockstep:              # PX4's own clock: estimate its offset from ours
                    ours = peer.sensor_time_usec + (time.monotonic() - peer.sensor_sent_wall_s) * 1e6
                    peer.offsets.append(t - ours)
                    self.sim.px4_clock_offset_us = int(round(max(peer.offsets)))
                    continue
                if t > peer.sensor_time_usec:      # PX4 answers at its clock, never ahead of our last sample
                    self.counters["future_actuator_times"] += 1
                    t = peer.sensor_time_usec
                peer.actuator_time_usec = max(peer.actuator_time_usec, t)
                peer.actuator.set()
                peer.wake()
            elif mtype == "HEARTBEAT":
                peer.heartbeats += 1
                peer.px4_armed = bool(m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    async def _wait(self, peer: _Peer, event: asyncio.Event, timeout_s: float | None = None) -> bool:
        """Wait for ``event``, the peer closing or ``timeout_s``; True if the event came."""
        if event.is_set():
            return True
        waiters = {asyncio.ensure_future(event.wait()), asyncio.ensure_future(peer.closed.wait()),
                   asyncio.ensure_future(self._done.wait())}
        try:
            await asyncio.wait(waiters, timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for w in waiters:
                w.cancel()
        return event.is_set() and not peer.closed.is_set()

    async def _serve(self, peer: _Peer) -> None:
        """One connected PX4, one sensor period per pass: send the sample, let PX4's answer (or the clock)
        gate the step, pace to the companion and to ``speed``, step physics."""
        sim = self.sim
        if not await self._wait(peer, peer.started):
            return
        anchor = _WallAnchor(sim.k)
        beat = _HeartbeatSchedule(max(1, int(round(sim.config.heartbeat_period_s / sim.dt))), sim.k)
        while not peer.closed.is_set() and not self._done.is_set():
            t_k = await self._send_sample(peer, beat)
            if peer.first_actuator and not peer.lockstep:
                await self._keep_real_time(anchor)
            elif peer.first_actuator:
                if not await self._await_answer(peer, t_k, anchor):
                    return      # an answer that arrived before the close still counts
            else:
                # PX4 boots on our clock: free-run in real time until its first actuator message
                await asyncio.sleep(sim.dt / (self.speed or 1.0))
                self.counters["free_run_steps"] += 1
                anchor.reset(sim.k)
            if self.companion_lead_s is not None and peer.first_actuator and peer.lockstep:
                if await self._pace(peer):
                    anchor.reset(sim.k)     # no race to catch up after waiting
                if peer.closed.is_set() or self._done.is_set():
                    return
            if self.speed is not None and peer.first_actuator and peer.lockstep:
                lag = anchor.lag_s(sim.k, sim.dt, self.speed)
                if lag > 0:
                    await asyncio.sleep(lag)
            sim.step()
            self._send_camera()
            if self.duration_s is not None and sim.plant.time_s >= self.duration_s - 1e-9:
                self._done.set()

    async def _send_sample(self, peer: _Peer, beat: "_HeartbeatSchedule") -> int:
        """This period's sensor messages (and the heartbeat when due) in one write; returns the sample's
        ``time_usec``."""
        sim = self.sim
        t_k = sim.time_usec
        msgs = sim.sensor_messages(peer.mav)
        peer.sensor_time_usec = t_k
        if beat.due(sim.k):
            msgs.append(sim.heartbeat_message(peer.mav))
            if self.payload_link is not None:
                # also on the payload link: the companion's udpin end learns where to send its progress
                # reports before the camera first sees the payload (on the ground it may not)
                self.payload_link.send(sim.heartbeat_message(self.payload_link.mav))
        out = peer.mav.file
        out.hold()                      # one write for the whole sensor period
        for m in msgs:
            peer.mav.send(m)
            name = m.get_type()
            if name == "HIL_SENSOR":
                self.counters["sensor_messages"] += 1
            elif name == "HIL_GPS":
                self.counters["gps_messages"] += 1
            elif name == "HIL_STATE_QUATERNION":
                self.counters["ground_truth_messages"] += 1
        out.flush()
        peer.sensor_sent_wall_s = time.monotonic()
        await peer.writer.drain()
        return t_k

    async def _keep_real_time(self, anchor: "_WallAnchor") -> None:
        """PX4 without lockstep: real time on PX4's clock, the latest controls held."""
        sim = self.sim
        lag = anchor.lag_s(sim.k, sim.dt)
        if lag > 0:
            await asyncio.sleep(lag)
        elif lag < -0.5:                  # fell behind (a stall): do not race to catch up
            anchor.reset(sim.k)
        self.counters["real_time_steps"] += 1

    async def _await_answer(self, peer: _Peer, t_k: int, anchor: "_WallAnchor") -> bool:
        """Lockstep: wait for the actuator message answering the sample ``t_k`` before physics moves.

        After an unanswered sample, wait one sensor period only (real time on PX4's clock) until PX4 answers
        again: PX4 v1.17 publishes no actuator outputs for a while after some mode requests (DO_SET_MODE
        OFFBOARD while disarmed and without setpoints), and a full timeout per sample then crawled at 4 ms of
        PX4 time per wall second (250 s for 1 s of PX4 time). False when the peer closed or the server
        stopped while waiting.
        """
        sim = self.sim
        wait_s = sim.dt if peer.unanswered else self.lockstep_timeout_s
        deadline = time.monotonic() + wait_s
        loop = asyncio.get_running_loop()
        while peer.actuator_time_usec < t_k:
            if peer.closed.is_set() or self._done.is_set():
                return False
            left = deadline - time.monotonic()
            if left <= 0:
                break
            peer.waiter = loop.create_future()
            timer = loop.call_later(left, peer.wake)
            try:
                await peer.waiter
            finally:
                timer.cancel()
                peer.waiter = None
        if peer.actuator_time_usec < t_k:
            if peer.unanswered:
                self.counters["unanswered_steps"] += 1
            else:
                self.counters["lockstep_timeouts"] += 1     # answer lost: step on, as PX4's Gazebo bridge
            peer.unanswered = True
            anchor.reset(sim.k)
        else:
            peer.unanswered = False
            self.counters["lockstep_steps"] += 1
        return True

    def _send_camera(self) -> None:
        link = self.payload_link
        if link is None:
            return
        m = self.sim.camera_message(link.mav)
        if m is not None:
            link.send(m)
            self.counters["camera_messages"] += 1


async def run_realtime(sim: Px4Simulator, link, payload_link=None, duration_s: float | None = None,
                       stop: asyncio.Event | None = None) -> dict[str, int]:
    """Drive ``sim`` in real time over a transport link (HITL over serial): sensors out, latest controls held.

    Returns the link counters. Ends after ``duration_s`` simulated seconds or when ``stop`` is set.
    """
    counters: dict[str, int] = {"sensor_messages": 0, "camera_messages": 0}
    link.add_listener(lambda m: handle_px4_message(sim, m, lambda build: link.send(build(link.mav)), counters))
    stop = stop or asyncio.Event()
    hb_every = max(1, int(round(sim.config.heartbeat_period_s / sim.dt)))
    wall0, k0 = time.monotonic(), sim.k
    while not stop.is_set():
        for m in sim.sensor_messages(link.mav):
            link.send(m)
        counters["sensor_messages"] += 1
        if (sim.k - k0) % hb_every == 0:
            link.send(sim.heartbeat_message(link.mav))
        lag = wall0 + (sim.k + 1 - k0) * sim.dt - time.monotonic()
        await asyncio.sleep(max(0.0, lag))
        sim.step()
        if payload_link is not None:
            m = sim.camera_message(payload_link.mav)
            if m is not None:
                payload_link.send(m)
                counters["camera_messages"] += 1
        if duration_s is not None and sim.plant.time_s >= duration_s - 1e-9:
            break
    return counters
