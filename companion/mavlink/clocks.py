"""Clocks and the fixed-rate loop of the companion's control task (thesis sec. 5.5).

* :class:`RealtimeClock`: wall clock, optionally ``speed`` times faster (a vehicle running
  faster than real time);
* :class:`VehicleClock`: the vehicle's own clock, the time stamps of its state telemetry
  (lockstep or faster-than-real-time simulated vehicles);
* :class:`RateLoop`: ticks at a fixed rate on either clock, with the wall-clock jitter of
  every wake-up measured (``slungload bench``, metrics ``jitter_*``) into fixed-size
  histograms (:class:`WakeupHistogram`), so a flight of any length keeps the same memory.

Real-time ticks are deadline-scheduled: the loop sleeps (asyncio) until ``spin_s``
before the deadline and then spins on ``time.monotonic`` until the deadline itself, so a
wake-up delivered late by less than ``spin_s`` still lands on time. On a busy machine
the delay that matters is the scheduler's: :func:`request_realtime_priority` asks the
kernel for SCHED_FIFO where permitted (``fly --realtime-priority``), and the spin is on by
default only then (``slungload bench``: p99 |interval - period| at 100 and 250 Hz with the
other core busy; figures in docs/companion.md). The vehicle clock (lockstep) is
unchanged: it waits for telemetry, never spins.

Companion-paced lockstep: a :class:`VehicleClock` given ``progress`` calls it after every finished
control tick with that tick's vehicle time (:meth:`RateLoop.tick` reports the previous tick before
waiting for the next one). ``slungload fly --clock vehicle`` sends it on the payload link as MAVLink
SYSTEM_TIME (``time_boot_ms``: the vehicle time [ms] up to which the companion has done its ticks),
so ``slungload px4-sim --pace-companion`` holds the simulated world (and PX4 with it) within a small
lead of the companion instead of running away from a companion that gets too little CPU.
"""
from __future__ import annotations

import asyncio
import math
import os
import time

import numpy as np


class RealtimeClock:
    """Wall clock (``time.monotonic``), optionally running ``speed`` times faster.

    ``now()`` is in the flight's time base [s]; under ``speed`` X one flight
    second passes in 1/X wall seconds (the vehicle must run at the same speed).
    """

    #: spin before a deadline [s] (wall) under a real-time priority: covers asyncio's and the kernel's
    #: timer wake-up delay (about 0.3 ms, measured: docs/companion.md) at the cost of at most this much
    #: CPU per tick. Without a real-time priority the default is no spin: a process that is not even
    #: scheduled gains nothing from spinning (measured), and it would cost the other processes CPU.
    SPIN_S = 0.002

    def __init__(self, speed: float = 1.0, spin_s: float | None = None):
        if not (speed > 0 and math.isfinite(speed)):
            raise ValueError(f"speed must be a positive number, got {speed!r}")
        if spin_s is None:
            spin = self.SPIN_S if realtime_scheduled() else 0.0
        else:
            spin = float(spin_s)
        if not (0.0 <= spin < 1.0):
            raise ValueError(f"spin_s must be in [0, 1) s, got {spin_s!r}")
        self.speed = float(speed)
        self.spin_s = spin
        self._t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._t0) * self.speed

    async def sleep_until(self, t: float) -> None:
        """Sleep until clock time ``t``: asyncio until ``spin_s`` (wall) before it, then spin to it."""
        deadline = self._t0 + t / self.speed          # wall (monotonic) time of t
        coarse = deadline - self.spin_s - time.monotonic()
        if coarse > 0:
            await asyncio.sleep(coarse)
        else:
            await asyncio.sleep(0)                    # a late tick still lets the loop read its sockets
        while time.monotonic() < deadline:            # bounded by spin_s (plus an early wake-up)
            pass


def realtime_scheduled() -> bool:
    """This process runs under a real-time policy (SCHED_FIFO or SCHED_RR)."""
    getter = getattr(os, "sched_getscheduler", None)
    if getter is None:
        return False
    try:
        return getter(0) in (os.SCHED_FIFO, os.SCHED_RR)
    except OSError:
        return False


def request_realtime_priority(priority: int = 10) -> str:
    """Ask for SCHED_FIFO ``priority`` for this process (Linux, needs CAP_SYS_NICE).

    Returns what was obtained (``"SCHED_FIFO 10"``) or why not (``"not permitted: ..."``);
    never raises. The kernel's real-time throttling (sched_rt_runtime_us) still leaves
    other processes their share, and :class:`RealtimeClock`'s spin is bounded per tick.
    """
    setter = getattr(os, "sched_setscheduler", None)
    if setter is None:
        return "not available on this platform"
    try:
        setter(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, ValueError) as exc:
        return f"not permitted: {exc}"
    return f"SCHED_FIFO {int(priority)}"


class VehicleClock:
    """The vehicle's own clock (the time stamps of its state telemetry).

    Used against a simulated vehicle running faster than real time or in
    lockstep: the control task ticks when the vehicle's time reaches the next
    tick, so it stays on the simulated time grid whatever the wall-clock
    speed. After the state message of the tick has arrived, the datagrams
    already waiting (the rest of the vehicle's tick: true payload, camera) are
    read before the tick runs. If no newer telemetry arrives for ``stall_s``
    wall seconds (a paused vehicle), the tick happens anyway.

    The vehicle's time is the link's checked clock (``VehicleLink.timeline``: a stamp from the
    future never moves it). Across a confirmed clock reset (a reboot, a simulator restart) it stays
    continuous: :meth:`now` adds ``vlink.clock_offset_s`` (the time the clock went back), so the
    ticks go on from where they were instead of waiting for the old time to come back;
    ``progress`` is told the vehicle's own time (without the offset).
    """

    #: A tick is for the newest state (``Flight`` stamps it with the state's time): :class:`RateLoop` then
    #: moves its tick grid up to that state, so the next tick waits for a newer one (never two ticks, two
    #: commands and two history rows, for one state)
    TICKS_ON_STATES = True

    #: A tick is due once the vehicle time is within this of it [s]: one microsecond, the resolution
    #: of ``time_usec`` (and far above the float round-off of the tick grid). sim_bridge rounds its
    #: stamps, so its ticks land exactly on the grid. A vehicle whose state stamps are off the grid
    #: (real PX4, which also truncates ``time_boot_ms``) simply makes the tick use the first state
    #: at or after the tick time; one that falls silent is covered by ``stall_s``.
    TOLERANCE_S = 1e-6

    def __init__(self, vlink, stall_s: float = 0.25, progress=None):
        self.vlink = vlink
        self.stall_s = float(stall_s)
        self.speed = math.nan
        #: ``progress(t_s)`` after each finished tick (vehicle time of the tick), or None
        self.progress = progress
        #: ticks that went ahead after ``stall_s`` without the vehicle time reaching them
        self.stalls = 0

    def tick_done(self, t_s: float) -> None:
        """The control tick due at vehicle time ``t_s`` (of :meth:`now`) is finished: tell ``progress`` (in
        the vehicle's own time)."""
        if self.progress is not None:
            self.progress(t_s - self._offset())

    def _offset(self) -> float:
        off = getattr(self.vlink, "clock_offset_s", 0.0)
        return off if isinstance(off, float) and math.isfinite(off) else 0.0

    def now(self) -> float:
        t = self.vlink.telemetry.t_s
        return t + self._offset() if math.isfinite(t) else 0.0

    async def sleep_until(self, t: float) -> None:
        deadline = time.monotonic() + self.stall_s
        while self.now() < t - self.TOLERANCE_S:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.stalls += 1
                return
            ev = self.vlink.state_event
            ev.clear()
            try:
                await asyncio.wait_for(ev.wait(), remaining)
            except asyncio.TimeoutError:
                self.stalls += 1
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


class WakeupHistogram:
    """Fixed-size histogram of wake-up times [s] (``bin_s`` resolution, ``lo_s`` .. ``hi_s``, the rest
    clamped to the end bins) with the exact count, minimum and maximum: the jitter statistics of a
    flight of any length in constant memory (about 1 MB per histogram at the defaults)."""

    def __init__(self, bin_s: float = 1e-5, lo_s: float = -0.1, hi_s: float = 1.0):
        self.bin_s, self.lo_s = float(bin_s), float(lo_s)
        self.counts = np.zeros(int(math.ceil((hi_s - lo_s) / bin_s)) + 1, dtype=np.int64)
        self.n = 0
        self.min = math.inf
        self.max = -math.inf

    def add(self, x: float) -> None:
        i = int((x - self.lo_s) / self.bin_s)
        self.counts[min(max(i, 0), len(self.counts) - 1)] += 1
        self.n += 1
        if x < self.min:
            self.min = x
        if x > self.max:
            self.max = x

    def __len__(self) -> int:
        return self.n

    def centres(self) -> np.ndarray:
        return self.lo_s + (np.arange(len(self.counts)) + 0.5) * self.bin_s

    def percentile(self, q: float, values: np.ndarray | None = None, counts: np.ndarray | None = None) -> float:
        """``q``-th percentile (bin centre, within ``bin_s``; the exact min/max at 0/100)."""
        if self.n == 0:
            return math.nan
        if values is None:                    # the bins themselves: already in order
            if q <= 0:
                return self.min
            if q >= 100:
                return self.max
            cum = np.cumsum(self.counts)
            k = int(np.searchsorted(cum, q / 100.0 * cum[-1], side="left"))
            return float(self.lo_s + (k + 0.5) * self.bin_s)
        order = np.argsort(values, kind="stable")
        cum = np.cumsum(counts[order])
        k = int(np.searchsorted(cum, q / 100.0 * cum[-1], side="left"))
        return float(values[order][min(k, len(order) - 1)])

    def deviation_percentile(self, q: float, nominal: float) -> float:
        """``q``-th percentile of ``|x - nominal|``."""
        nz = np.nonzero(self.counts)[0]
        return self.percentile(q, np.abs(self.centres()[nz] - nominal), self.counts[nz])


class RateLoop:
    """Fixed-rate ticks on a clock, with the wall-clock jitter of each wake-up measured.

    Tick ``k`` is due at ``t0 + k / rate_hz`` (clock time). After a tick the
    loop sleeps until the next one; a tick that is late by more than a whole
    period is skipped (counted in ``overruns``) rather than bunched.

    On a clock whose ticks are states (:class:`VehicleClock`, ``TICKS_ON_STATES``) a tick that wakes to a
    state one or more whole periods past its due time is that later grid tick: the ticks in between are
    skipped (``overruns``), and the next tick waits for a newer state. A free-running vehicle that got
    ahead of a starved companion (its catch-up sends several states at once) otherwise had the ticks in
    between run at once on the one newest state: up to half of a loaded run's ticks were such repeats
    (183 of 945, and 299 of 760, at load 10-13 on 2 cores), each a second command and a second history
    row for the same state, at the cost of CPU the companion was short of.
    Jitter is measured as the wall-clock interval between successive wake-ups
    minus the nominal wall period (real-time clocks only), into
    :class:`WakeupHistogram` s of constant size (10 us resolution).
    """

    def __init__(self, clock, rate_hz: float):
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        self.clock = clock
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self._next: float | None = None
        self._last_wall: float | None = None
        self.intervals_s = WakeupHistogram()
        self.lateness_s = WakeupHistogram()
        self.overruns = 0
        self.ticks = 0

    async def tick(self) -> float:
        """Wait for the next tick; returns its scheduled clock time."""
        done = getattr(self.clock, "tick_done", None)
        if done is not None and self._next is not None:
            done(self._next)                  # the previous tick (due at _next) has finished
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
        if getattr(self.clock, "TICKS_ON_STATES", False):
            ahead = int((self.clock.now() - self._next) / self.period + 1e-6)
            if ahead > 0:                     # woke to a later grid tick's state: it is that tick
                self.overruns += ahead
                self._next += ahead * self.period
        wall = time.monotonic()
        if self._last_wall is not None:
            self.intervals_s.add(wall - self._last_wall)
        speed = getattr(self.clock, "speed", 1.0)
        if math.isfinite(speed):
            self.lateness_s.add((self.clock.now() - self._next) / speed)
        self._last_wall = wall
        self.ticks += 1
        return self._next

    def jitter(self) -> dict[str, float]:
        """Wake-up statistics [ms]: interval p50/p99/max, |interval - period| p50/p99/max, lateness p50/p99
        (percentiles within the histograms' 10 us bins)."""
        out: dict[str, float] = {"rate_hz": self.rate_hz, "ticks": self.ticks, "overruns": self.overruns}
        if hasattr(self.clock, "stalls"):
            out["clock_stalls"] = self.clock.stalls
        iv = self.intervals_s
        if len(iv) >= 2:
            speed = getattr(self.clock, "speed", 1.0)
            nominal = self.period / speed if math.isfinite(speed) else iv.percentile(50)
            out.update(interval_p50_ms=iv.percentile(50) * 1e3, interval_p99_ms=iv.percentile(99) * 1e3,
                       interval_max_ms=iv.max * 1e3, jitter_p50_ms=iv.deviation_percentile(50, nominal) * 1e3,
                       jitter_p99_ms=iv.deviation_percentile(99, nominal) * 1e3,
                       jitter_max_ms=max(abs(iv.max - nominal), abs(iv.min - nominal)) * 1e3)
        la = self.lateness_s
        if len(la):
            out.update(lateness_p50_ms=la.percentile(50) * 1e3, lateness_p99_ms=la.percentile(99) * 1e3)
        return out
