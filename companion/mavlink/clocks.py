"""Clocks and the fixed-rate loop of the companion's control task (thesis sec. 5.5).

* :class:`RealtimeClock`: wall clock, optionally ``speed`` times faster (a vehicle running
  faster than real time);
* :class:`VehicleClock`: the vehicle's own clock, the time stamps of its state telemetry
  (lockstep or faster-than-real-time simulated vehicles);
* :class:`RateLoop`: ticks at a fixed rate on either clock, with the wall-clock jitter of
  every wake-up measured (``slungload bench``, metrics ``jitter_*``).
"""
from __future__ import annotations

import asyncio
import math
import time

import numpy as np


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
            ev = self.vlink.state_event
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
