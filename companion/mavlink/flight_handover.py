"""The handover from PX4's own flight (AUTO.TAKEOFF, then HOLD) to the companion's controller.

At ``--output attitude`` (and ``actuator``/``motors``) the companion's controller (Controllers A-C,
Fig. 3.2; D/E of ch. 4) replaces PX4's position and attitude controllers the moment PX4 enters
OFFBOARD. Measured on PX4 v1.17 SITL with px4-sim (example schedule, PX4's default MIS_TAKEOFF_ALT
2.5 m), before this module: PX4's commanded thrust fell from 0.356 (its hover, ATTITUDE_TARGET) to
0.113 at the switch and the vehicle dropped 0.63 m (px4-sim's ground truth) to slungload's 2 m height
floor, three causes added up:

1. PX4 was still climbing when "takeoff complete" was judged (PX4 leaves TAKEOFF for HOLD within its
   altitude acceptance of the takeoff altitude, climbing at 0.5 m/s; it went on climbing 0.8 m in
   HOLD): the hold reference, taken at the end of the settle time, lay 0.2 m below the vehicle;
2. the controller ran (and its position integral of eq. (3.35) wound up against that reference) from
   the pre-stream on, while PX4 still flew the vehicle and ignored its commands;
3. at the schedule's t = 0 the controller was reset: the integral at zero leaves the thrust at the
   model weight of eq. (3.36), 0.9 of the true weight (the thesis's model scale) and 0.311 in PX4's
   normalised thrust against its hover 0.358.

What this module does instead (a bumpless transfer, as an autopilot's mode switch does it):

* :func:`wait_settled` -- after PX4's HOLD, hover until the vehicle has stopped (speed at most
  :data:`SETTLED_SPEED_M_S` for :data:`SETTLED_FOR_S`), at least ``takeoff_settle_s``;
* :class:`ThrustWatch` -- PX4's commanded collective thrust (ATTITUDE_TARGET, asked for at
  :data:`THRUST_STREAM_HZ`) over the last :data:`HOVER_WINDOW_S` of vehicle time: its hover thrust
  (:func:`hover_thrust`; else its MPC_THR_HOVER parameter, :func:`watch_hover_thrust`);
* :func:`prime` -- on every control tick until OFFBOARD is requested: the hold reference is the
  measured position and heading, and the controller starts afresh from that state with its
  integral set so that the thrust of eq. (3.38) is PX4's hover thrust
  (``GeometricController.start_from_hover``, eqs. (3.34)-(3.38)); the first command PX4 flies is
  then its own hover, where the vehicle is. From the OFFBOARD request on the controller runs on;
  the schedule's t = 0 does not reset it again (``Flight._start``; a thesis scenario gated by
  ``FlightConfig.start_gate``, ``slungload hitl``, still starts from a reset controller, as ``sim``).

Without ATTITUDE_TARGET from the vehicle (``serve`` does not send it) MPC_THR_HOVER is taken (``serve``:
the true hover on its thrust map, 0.346 for the Pelican); without either, and at the actuator levels
(whose thrust is the companion's own rotor model, not PX4's normalised thrust), the integral starts
at zero (the thesis's model weight); D and E (no integral of (3.35)) start from their reset.
"""
from __future__ import annotations

import asyncio
import math
import time
from collections import deque

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.frames import quat_to_euler

#: speed below which the vehicle counts as stopped after PX4's takeoff [m/s] (EKF velocity)
SETTLED_SPEED_M_S = 0.1
#: ... for this long of vehicle time [s]
SETTLED_FOR_S = 1.0
#: PX4's hover thrust: the mean of its commanded thrust over this much vehicle time before the handover [s]
HOVER_WINDOW_S = 0.5
#: ... unless its newest sample is older than this [s]
STALE_S = 1.0
#: ATTITUDE_TARGET rate asked for at the attitude level [Hz]
THRUST_STREAM_HZ = 50.0


class ThrustWatch:
    """PX4's commanded collective thrust (ATTITUDE_TARGET.thrust, 0..1) over the last
    :data:`HOVER_WINDOW_S` of its clock (``time_boot_ms``), from the link's listener."""

    def __init__(self, vlink, window_s: float = HOVER_WINDOW_S):
        self.vlink = vlink
        self.window_s = float(window_s)
        self.samples: deque[tuple[float, float]] = deque()
        self.received = 0
        vlink.link.add_listener(self.on_message)

    def on_message(self, msg) -> None:
        if msg.get_type() != "ATTITUDE_TARGET":
            return
        if self.vlink.target_system is not None and msg.get_srcSystem() != self.vlink.target_system:
            return
        t, thrust = msg.time_boot_ms * 1e-3, float(msg.thrust)
        if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            return
        self.received += 1
        self.samples.append((t, thrust))
        while self.samples and self.samples[0][0] < t - self.window_s:
            self.samples.popleft()

    def hover_thrust(self, now_s: float | None = None) -> float | None:
        """Mean commanded thrust over the window, or None (nothing received, or the newest sample
        more than :data:`STALE_S` older than ``now_s``, vehicle time)."""
        if not self.samples or (now_s is not None and self.samples[-1][0] < now_s - STALE_S):
            return None
        return float(sum(s for _, s in self.samples) / len(self.samples))


async def watch_hover_thrust(flight) -> None:
    """At ``--output attitude``: ask for ATTITUDE_TARGET (PX4's attitude setpoint and thrust; kept at
    rate by the stream keeper once accepted) and watch it; read MPC_THR_HOVER, PX4's hover thrust
    parameter (where its hover-thrust estimator starts), for a vehicle that does not send it."""
    if flight.controller is None or flight.config.output != "attitude":
        return
    from companion.mavlink.px4_params import read_params
    vl = flight.vlink
    flight.thrust_watch = ThrustWatch(vl)
    res = await vl.request_telemetry({mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: THRUST_STREAM_HZ})
    p = await read_params(vl, ["MPC_THR_HOVER"], timeout_s=flight.config.param_timeout_s)
    hover = p.get("MPC_THR_HOVER")
    flight.hover_thrust_param = hover if hover is not None and 0.0 < hover < 1.0 else None
    if any(v != mavlink2.MAV_RESULT_ACCEPTED for v in res.values()):
        flight.event("ATTITUDE_TARGET not accepted: the handover starts at "
                     + (f"MPC_THR_HOVER {hover:g}" if flight.hover_thrust_param is not None
                         else "the controller's model weight"))


def hover_thrust(flight, now_s: float | None = None) -> tuple[float | None, str]:
    """PX4's hover thrust (0..1) and where it came from: ATTITUDE_TARGET's mean over the last
    :data:`HOVER_WINDOW_S`, else MPC_THR_HOVER, else (None, "model weight")."""
    watch = getattr(flight, "thrust_watch", None)
    thrust = watch.hover_thrust(now_s) if watch is not None else None
    if thrust is not None:
        return thrust, "ATTITUDE_TARGET"
    param = getattr(flight, "hover_thrust_param", None)
    if param is not None:
        return param, "MPC_THR_HOVER"
    return None, "model weight"


async def wait_settled(flight, t_takeoff0: float, wall0: float) -> None:
    """After PX4's HOLD: hover ``takeoff_settle_s`` (the lifted payload settles), then until the
    vehicle has stopped (speed <= :data:`SETTLED_SPEED_M_S` for :data:`SETTLED_FOR_S`), at most until
    ``takeoff_timeout_s`` from the takeoff (then it goes on, saying so).

    Not waited for: the payload's swing (PX4's HOLD does not damp it; the camera's swing stayed at
    2.3 deg for 54 s in one run, and meanwhile the EKF's GPS-fused height drifted 0.9 m), nor a level
    attitude (PX4 tilts against the swing: the handover steps the attitude by 2-4 deg, measured)."""
    cfg, tel, clock = flight.config, flight.vlink.telemetry, flight.clock
    t1 = clock.now()
    still_since = None
    while True:
        now = clock.now()
        speed = float(np.linalg.norm(tel.velocity)) if tel.valid else math.inf
        if speed <= SETTLED_SPEED_M_S:
            still_since = now if still_since is None else still_since
        else:
            still_since = None
        if now - t1 >= cfg.takeoff_settle_s and still_since is not None and now - still_since >= SETTLED_FOR_S:
            flight.event(f"vehicle stopped (speed {speed:.2f} m/s) after {now - t1:.1f} s of HOLD")
            return
        if now - t_takeoff0 > cfg.takeoff_timeout_s or time.monotonic() - wall0 > cfg.takeoff_timeout_s:
            flight.log(f"warning: vehicle still moving ({speed:.2f} m/s) {now - t1:.1f} s after the takeoff; "
                       f"handing over anyway")
            return
        await asyncio.sleep(0.02)


def prime(flight, tel) -> None:
    """One control tick before OFFBOARD is requested: hold where the vehicle is, the controller
    started afresh from that state at PX4's hover thrust (module docstring; eqs. (3.34)-(3.38))."""
    flight.hold_position = np.array(tel.position, dtype=float)
    flight.hold_yaw = float(quat_to_euler(tel.quaternion)[2])
    ctrl = flight.controller
    ctrl.reset(tel.t_s, None, None)
    flight.handover_thrust, flight.handover_thrust_source = None, "model weight"
    start = getattr(ctrl, "start_from_hover", None)
    thrust, source = hover_thrust(flight, tel.t_s)
    if start is None or thrust is None or flight.config.output != "attitude":
        return
    from companion.control.allocation import thrust_from_normalized
    if start(thrust_from_normalized(thrust, flight.config.vehicle)):
        flight.handover_thrust, flight.handover_thrust_source = thrust, source
