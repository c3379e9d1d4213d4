"""The vehicle's clock as its time stamps show it: one rule for every stamp the companion takes.

A vehicle stamps its state messages (ODOMETRY ``time_usec``, LOCAL_POSITION_NED and ATTITUDE_QUATERNION
``time_boot_ms``) and its camera samples (LANDING_TARGET ``time_usec``, MJPEG ``X-Vehicle-Time-Us``) on
its own clock. One stamp that is wrong must not poison that clock: taken, a stamp 1000 s in the future
froze the payload estimate for the rest of a flight (its age stayed negative) and would end a flight
at once (its time past the schedule's end). The rule, applied by :class:`VehicleTimeline`:

* **From the future**: a stamp more than :data:`MAX_AHEAD_S` after the newest time taken (plus the wall
  time since that time arrived: at real-time speed a vehicle's clock cannot have moved further, and a
  slow stream stays usable) is rejected and counted; it never moves the clock forward.
* **From far back**: a stamp more than :data:`CLOCK_RESET_S` before the newest time is rejected and
  counted too (a late datagram on a jittery link is late by its jitter, far less).
* **Confirmed**: :data:`CONFIRM_STAMPS` stamps in a row (nothing taken in between) that agree on such a
  new clock (each within the same tolerances of the one before) are the vehicle's clock itself: far
  back, a **clock reset** (the vehicle rebooted, the simulator restarted: counted, the estimators
  restart); ahead, a **jump** (the stream came back after a gap: counted). A single poisoned stamp is
  never confirmed: the next true stamp is taken and forgets it.

The camera's samples are checked against the vehicle's latest time (the control tick's) with the same
:data:`MAX_AHEAD_S`, and the estimators restart when that time goes back by more than
:data:`CLOCK_RESET_S` -- which, with the telemetry checked here, happens only on a confirmed reset
(``companion.estimation.camera.CameraPayloadSource``).

Pure: no I/O, no clocks (the caller gives the wall time of each stamp's arrival).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

#: a stamp more than this after the vehicle's newest time (plus the wall time since it arrived) is from
#: the future [s]: rejected and counted
MAX_AHEAD_S = 0.25
#: a stamp more than this before the vehicle's newest time is far back [s]: rejected, or with
#: :data:`CONFIRM_STAMPS` in a row a clock reset (reboot, simulator restart)
CLOCK_RESET_S = 1.0
#: stamps in a row that agree on a new clock make it the vehicle's (a reset, or a jump ahead)
CONFIRM_STAMPS = 3

#: :meth:`VehicleTimeline.check` verdicts: taken, or rejected
TAKEN = ("ok", "reset", "jump")
REJECTED = ("future", "past")


@dataclass
class _Candidate:
    kind: str            # "future" or "past"
    t_s: float           # newest stamp of the candidate clock
    wall_s: float        # its arrival (wall time)
    count: int


class VehicleTimeline:
    """The vehicle's newest time, checked stamp by stamp (see the module docstring).

    ``check(t_s, wall_s)`` returns ``"ok"`` (taken), ``"reset"`` / ``"jump"`` (taken: a confirmed new
    clock), ``"future"`` / ``"past"`` (rejected, counted). ``offset_s`` makes the vehicle's time
    continuous across resets (``newest_t_s + offset_s`` never goes back by more than a late stamp).
    """

    def __init__(self, max_ahead_s: float = MAX_AHEAD_S, reset_s: float = CLOCK_RESET_S,
                 confirm: int = CONFIRM_STAMPS):
        if not (max_ahead_s > 0 and reset_s > 0 and math.isfinite(max_ahead_s) and math.isfinite(reset_s)):
            raise ValueError(f"tolerances must be positive numbers, got {max_ahead_s!r}, {reset_s!r}")
        if int(confirm) < 2:
            raise ValueError(f"confirm must be at least 2 stamps, got {confirm!r}")
        self.max_ahead_s, self.reset_s, self.confirm = float(max_ahead_s), float(reset_s), int(confirm)
        self.newest_t_s: float | None = None
        self._newest_wall_s = 0.0
        self._candidate: _Candidate | None = None
        self.future_rejected = 0
        self.past_rejected = 0
        self.resets = 0
        self.jumps = 0
        #: added to the vehicle's time for a clock that never goes back across a reset [s]
        self.offset_s = 0.0
        #: ``(newest time before, time after, "reset" | "jump")`` of each confirmed new clock
        self.events: list[tuple[float, float, str]] = []

    def _within(self, t_s: float, ref_t_s: float, ref_wall_s: float, wall_s: float) -> str | None:
        """None if ``t_s`` is within the tolerances of ``ref_t_s`` (stamped at wall ``ref_wall_s``), else
        ``"future"`` or ``"past"``."""
        d = t_s - ref_t_s
        if d > self.max_ahead_s + max(0.0, wall_s - ref_wall_s):
            return "future"
        if d < -self.reset_s:
            return "past"
        return None

    def check(self, t_s: float, wall_s: float) -> str:
        """Judge one stamp ``t_s`` [s of vehicle time] that arrived at ``wall_s`` [s, monotonic]."""
        t_s, wall_s = float(t_s), float(wall_s)
        if not math.isfinite(t_s):
            self.past_rejected += 1
            return "past"
        if self.newest_t_s is None:
            self._take(t_s, wall_s)
            return "ok"
        kind = self._within(t_s, self.newest_t_s, self._newest_wall_s, wall_s)
        if kind is None:
            self._candidate = None
            if t_s >= self.newest_t_s:
                self._take(t_s, wall_s)
            return "ok"
        c = self._candidate
        if c is not None and c.kind == kind and self._within(t_s, c.t_s, c.wall_s, wall_s) is None:
            c.count += 1
            if t_s >= c.t_s:
                c.t_s, c.wall_s = t_s, wall_s
        else:
            c = self._candidate = _Candidate(kind, t_s, wall_s, 1)
        if c.count < self.confirm:
            if kind == "future":
                self.future_rejected += 1
            else:
                self.past_rejected += 1
            return kind
        # confirmed: the vehicle's clock is the candidate's
        before = self.newest_t_s
        self._candidate = None
        if kind == "past":
            self.resets += 1
            self.offset_s += before - c.t_s
            verdict = "reset"
        else:
            self.jumps += 1
            verdict = "jump"
        self.events.append((before, c.t_s, verdict))
        self._take(c.t_s, c.wall_s)
        return verdict

    def _take(self, t_s: float, wall_s: float) -> None:
        self.newest_t_s, self._newest_wall_s = t_s, wall_s

    def stats(self, prefix: str) -> dict[str, int]:
        """Counters for metrics.json: ``PREFIX_future_rejected``, ``_past_rejected``, ``_clock_resets``,
        ``_clock_jumps``."""
        return {f"{prefix}_future_rejected": self.future_rejected, f"{prefix}_past_rejected": self.past_rejected,
                f"{prefix}_clock_resets": self.resets, f"{prefix}_clock_jumps": self.jumps}
