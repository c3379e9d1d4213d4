"""Getting a real vehicle ready for ``companion.mavlink.flight.Flight``: what it is, whether it is ready, where
heights are measured from, and keeping its telemetry streams at rate.

* :func:`check_autopilot` -- AUTOPILOT_VERSION at connect; an output level the vehicle cannot take is refused
  (exit 2) before anything arms; PX4 < 1.14 gets a ground-station heartbeat (its STATUSTEXTs); THR_MDL_FAC for
  ``--output actuator``.
* :func:`wait_ready`, :func:`arm_when_accepted` -- before arming on the ground: wait for the readiness of
  ``companion.mavlink.autopilot.readiness_missing`` (saying what is missing), arm, retried while PX4 answers
  TEMPORARILY_REJECTED, for at most ``FlightConfig.ready_timeout_s``.
* :func:`probe_actuator_offboard` -- does the vehicle take SET_ACTUATOR_CONTROL_TARGET (a v1.13 lockstep build
  does not), found on the ground before arming.
* :func:`set_height_reference` -- every height from home (HOME_POSITION), else the takeoff point.
* :func:`stream_keeper` -- the telemetry streams asked again when they fall below half their rate.

Each takes the :class:`~companion.mavlink.flight.Flight` it serves (its link, config, clock, log).
"""
from __future__ import annotations

import asyncio
import math
import time

from pymavlink.dialects.v20 import common as mavlink2

from companion.exitcodes import ExitCode
from companion.mavlink.flight_config import EXIT_FAILED, FlightAbort
from companion.mavlink.messages import actuator_target_message
from companion.mavlink.tasks import cancel_and_reap


async def check_autopilot(flight) -> None:
    """AUTOPILOT_VERSION at connect (MAV_CMD_REQUEST_MESSAGE); refuse an output level the vehicle
    cannot take before anything is armed (``companion.mavlink.autopilot.output_refusal``: exit 2)."""
    from companion.mavlink.autopilot import output_refusal, version_text
    vl = flight.vlink
    if await vl.request_autopilot_version(1.0):
        flight.event(f"autopilot version {version_text(vl.telemetry.flight_sw_version)}")
    else:
        flight.event("no AUTOPILOT_VERSION from the vehicle (version unknown)")
    why = output_refusal(flight.config.output, vl.telemetry.flight_sw_version, vl.telemetry.capabilities)
    if why is not None:
        raise FlightAbort(int(ExitCode.BAD_INPUT), f"{why}; nothing armed")
    from companion.mavlink.autopilot import sends_statustext_to_gcs_only
    if sends_statustext_to_gcs_only(vl.telemetry.flight_sw_version):
        vl.announce_gcs = True       # PX4 v1.13 sends STATUSTEXT (its reasons) only to a ground station link
        flight.event("PX4 < 1.14: announcing a ground-station heartbeat on this link for its STATUSTEXTs")
    if flight.config.output == "actuator":
        from companion.mavlink.px4_params import read_params
        p = await read_params(vl, ["THR_MDL_FAC"], timeout_s=flight.config.param_timeout_s)
        flight.thr_mdl_fac = float(p.get("THR_MDL_FAC", 0.0))
        flight.event(f"actuator output: PX4 v1.13 mixer {flight.config.px4_mixer}, THR_MDL_FAC "
                     f"{flight.thr_mdl_fac:g}" + ("" if "THR_MDL_FAC" in p else " (not reported: PX4's default)"))


#: how long OFFBOARD is kept with the commands streaming [s of vehicle time]: past PX4's COM_OF_LOSS_T
#: default (1 s on v1.13 and v1.17), and long enough for the echo of :data:`ACTUATOR_PROBE_MARKER`
ACTUATOR_PROBE_HOLD_S = 1.5
#: (index, value) put in the probe's otherwise-zero commands: group 0 index 4 (flaps) drives nothing on a
#: multicopter mixer and nothing moves while disarmed; a vehicle that takes the message echoes it in
#: ACTUATOR_CONTROL_TARGET group 0 (PX4 v1.13's actuator_controls_0), one that drops it does not
ACTUATOR_PROBE_MARKER = (4, 0.25)
#: MAVLink id of ACTUATOR_CONTROL_TARGET (asked for at 50 Hz during the probe)
ACTUATOR_CONTROL_TARGET_ID = 140


def _refusal_text(texts) -> str | None:
    """A STATUSTEXT in which the vehicle says it drops SET_ACTUATOR_CONTROL_TARGET, else None."""
    for text in texts:
        if "SET_ACTUATOR_CONTROL_TARGET" in text and "not supported" in text:
            return text
    return None


class ActuatorEcho:
    """What the vehicle echoes of the probe's commands: its ACTUATOR_CONTROL_TARGET group 0 messages
    (``messages``) and those of them, in OFFBOARD, that carry :data:`ACTUATOR_PROBE_MARKER` (``marked``)."""

    def __init__(self, vlink):
        self.vlink = vlink
        self.messages = 0
        self.marked = 0

    def on_message(self, msg) -> None:
        index, value = ACTUATOR_PROBE_MARKER
        if msg.get_type() == "ACTUATOR_CONTROL_TARGET" and int(getattr(msg, "group_mlx", 0)) == 0:
            self.messages += 1
            if self.vlink.telemetry.mode == "OFFBOARD" and abs(float(msg.controls[index]) - value) < 1e-3:
                self.marked += 1


def probe_controls() -> list[float]:
    """The probe's commands: zero (no thrust; the motors are disarmed) but for :data:`ACTUATOR_PROBE_MARKER`."""
    index, value = ACTUATOR_PROBE_MARKER
    controls = [0.0] * 8
    controls[index] = value
    return controls


async def probe_actuator_offboard(flight) -> None:
    """On the ground, disarmed, before arming: does the vehicle take SET_ACTUATOR_CONTROL_TARGET?

    Commands of zero (no thrust; the motors are disarmed) but for :data:`ACTUATOR_PROBE_MARKER` are
    streamed for 0.5 s, ACTUATOR_CONTROL_TARGET is asked for, and OFFBOARD is requested. A PX4 v1.13
    built with the lockstep scheduler drops the message (its console: "SET_ACTUATOR_CONTROL_TARGET not
    supported with lockstep enabled"; no STATUSTEXT), yet after an earlier flight of the same boot it
    was seen to accept OFFBOARD while disarmed and keep it. So the verdict is the vehicle's echo: taken
    when, in OFFBOARD, ACTUATOR_CONTROL_TARGET group 0 carries the marker (measured on v1.13.3: 0.25
    echoed without lockstep, 0.0 with it). A vehicle that does not stream ACTUATOR_CONTROL_TARGET is
    judged by OFFBOARD accepted and kept for :data:`ACTUATOR_PROBE_HOLD_S` (past COM_OF_LOSS_T).
    Refused: exit 2, nothing armed. Taken: the vehicle is put back in the mode it was in."""
    from companion.mavlink.link import CommandError
    vl = flight.vlink
    flight.phase = "probe"
    mode0 = vl.telemetry.mode
    target = (vl.target_system, vl.target_component or 1)
    controls = probe_controls()
    echo = ActuatorEcho(vl)

    async def stream():
        while True:
            vl.send(actuator_target_message(vl.mav, target, int(max(vl.telemetry.t_s, 0.0) * 1e6), controls))
            await asyncio.sleep(0.01)

    vl.link.add_listener(echo.on_message)
    task = asyncio.create_task(stream(), name="actuator-probe")
    try:
        refused = await _probe_verdict(flight, echo)
    finally:
        await cancel_and_reap(task)
        vl.link.remove_listener(echo.on_message)
        try:
            await vl.set_message_interval(ACTUATOR_CONTROL_TARGET_ID, 0.0, retries=1)   # stopped again
        except CommandError:
            pass
    await _probe_outcome(flight, echo, refused, mode0)


async def _probe_verdict(flight, echo: ActuatorEcho) -> str | None:
    """With the probe's commands streaming: ACTUATOR_CONTROL_TARGET asked for, OFFBOARD requested and judged
    (the vehicle's STATUSTEXT, OFFBOARD kept, the marker echoed). Why the vehicle refuses, or None."""
    from companion.mavlink.link import CommandError
    vl, cfg = flight.vlink, flight.config
    n_texts = len(vl.statustexts)

    def refusal_said() -> bool:
        return _refusal_text(vl.statustexts[n_texts:]) is not None

    def offboard_judged() -> bool:
        return refusal_said() or vl.telemetry.mode != "OFFBOARD" or echo.marked > 0

    refused = None
    try:
        await vl.set_message_interval(ACTUATOR_CONTROL_TARGET_ID, 50.0, retries=1)
    except CommandError:
        pass                                  # no echo then: judged by OFFBOARD kept
    await flight.wait_on_clock(cfg.prestream_s, until=refusal_said, wall_cap_s=2 * cfg.prestream_s + 1.0)
    try:
        await vl.set_mode("OFFBOARD")
        if not await vl.wait_mode("OFFBOARD", 2.0):
            refused = f"the vehicle stayed in {vl.telemetry.mode}"
        else:
            await flight.wait_on_clock(ACTUATOR_PROBE_HOLD_S, until=offboard_judged,
                                        wall_cap_s=2 * ACTUATOR_PROBE_HOLD_S + 1.0)
            if vl.telemetry.mode != "OFFBOARD" and not echo.marked:
                refused = (f"OFFBOARD accepted, then left for {vl.telemetry.mode} within "
                           f"{ACTUATOR_PROBE_HOLD_S:g} s")
            elif echo.messages and not echo.marked:
                refused = ("OFFBOARD accepted, but ACTUATOR_CONTROL_TARGET never carried the commands "
                           f"sent ({echo.messages} messages without the marker)")
    except CommandError as exc:
        if exc.result is None:
            raise
        refused = str(exc)
    said = _refusal_text(vl.statustexts[n_texts:])
    if said is not None:
        refused = f'the vehicle says "{said}"'
    return refused


async def _probe_outcome(flight, echo: ActuatorEcho, refused: str | None, mode0: str) -> None:
    """Refused: back out of OFFBOARD, exit 2 (nothing armed). Taken: back in the mode the vehicle was in."""
    from companion.mavlink.link import CommandError
    vl, cfg = flight.vlink, flight.config
    back = mode0 if mode0 not in ("OFFBOARD", "UNKNOWN") else "HOLD"
    if refused is not None:
        if vl.telemetry.mode == "OFFBOARD":
            try:
                await vl.set_mode(back)
            except CommandError:
                pass
        raise FlightAbort(int(ExitCode.BAD_INPUT),
                          f"--output {cfg.output}: this vehicle does not take SET_ACTUATOR_CONTROL_TARGET "
                          f"(OFFBOARD with actuator commands streaming: {refused}; a PX4 v1.13 built with "
                          f"lockstep drops the message); fly --output attitude instead, or a PX4 v1.13 built "
                          f"without lockstep; nothing armed")
    await vl.set_mode(back)
    await vl.wait_mode(back, 2.0)
    how = (f"its ACTUATOR_CONTROL_TARGET echoes the commands ({echo.marked} messages)" if echo.marked
           else f"OFFBOARD accepted while disarmed and kept {ACTUATOR_PROBE_HOLD_S:g} s")
    flight.event(f"vehicle takes actuator commands ({how}); back in {vl.telemetry.mode}")


async def wait_ready(flight) -> None:
    """Before arming on the ground: wait until the vehicle is ready (``readiness_missing``: system
    status, pre-arm checks, home, GPS fix), saying what it waits for; at most ``ready_timeout_s``."""
    from companion.mavlink.autopilot import readiness_missing
    cfg, tel = flight.config, flight.vlink.telemetry
    flight.phase = "ready"
    flight.ready_t0 = (flight.clock.now(), time.monotonic())
    if tel.mode == "OFFBOARD" and not tel.armed:
        # PX4 >= 1.14 judges arming for the current mode, and OFFBOARD without a setpoint stream never passes
        # (measured on v1.17 after a flight: PX4 lands, disarms and returns to the intended mode OFFBOARD,
        # then reports MAV_STATE_UNINIT and no pre-arm bit until another mode is set; in HOLD: STANDBY, ready)
        flight.event("vehicle disarmed in OFFBOARD (PX4 checks arming for that mode, which needs a setpoint "
                     "stream): switching to HOLD before arming")
        await flight.vlink.set_mode("HOLD")
        await flight.vlink.wait_mode("HOLD", 2.0)
    said = None
    while True:
        missing = readiness_missing(tel)
        if not missing:
            break
        if missing != said:
            flight.event("waiting for " + ", ".join(missing))
            said = missing
        if ready_expired(flight):
            raise FlightAbort(EXIT_FAILED, f"vehicle not ready to arm within {cfg.ready_timeout_s:g} s: "
                              f"no {', '.join(missing)}" + texts_since(flight, 0, " (vehicle: ", ")"))
        await asyncio.sleep(0.05)
    if said is not None:
        flight.event("vehicle ready to arm")


def ready_expired(flight) -> bool:
    t0, wall0 = getattr(flight, "ready_t0", (flight.clock.now(), time.monotonic()))
    limit = flight.config.ready_timeout_s
    return flight.clock.now() - t0 > limit or time.monotonic() - wall0 > limit


def texts_since(flight, index: int, before: str = "", after: str = "") -> str:
    texts = flight.vlink.statustexts[index:][-3:]
    return (before + "; ".join(texts) + after) if texts else ""


async def arm_when_accepted(flight) -> None:
    """MAV_CMD_COMPONENT_ARM_DISARM, repeated every second while the vehicle answers
    TEMPORARILY_REJECTED (PX4 while its checks settle), until ``ready_timeout_s`` from the readiness wait."""
    from companion.mavlink.link import CommandError
    vl = flight.vlink
    n_texts = len(vl.statustexts)
    while True:
        try:
            await vl.arm(True)
            return
        except CommandError as exc:
            if exc.result != mavlink2.MAV_RESULT_TEMPORARILY_REJECTED:
                raise CommandError(f"{exc}{texts_since(flight, n_texts, ' (vehicle: ', ')')}", exc.result,
                                   exc.command) from None
            if ready_expired(flight):
                raise FlightAbort(EXIT_FAILED, f"arming still TEMPORARILY_REJECTED after {flight.config.ready_timeout_s:g} s"
                                  + texts_since(flight, n_texts, " (vehicle: ", ")"))
            flight.log(f"arming temporarily rejected{texts_since(flight, n_texts, ' (vehicle: ', ')')}; retrying")
            n_texts = len(vl.statustexts)
        t1, wall1 = flight.clock.now(), time.monotonic()
        while flight.clock.now() - t1 < 1.0 and time.monotonic() - wall1 < 1.0:
            await asyncio.sleep(0.02)


def set_height_reference(flight, takeoff_z: float | None, final: bool = False) -> None:
    """Measure every height from home: slungload's frame origin (``VehicleLink.frame_origin_z_m``)
    at HOME_POSITION's z, else at the takeoff point (``takeoff_z``, in slungload's frame), else
    PX4's EKF origin (warned). Positions, the pre-flight check, the envelope, the history and
    the metrics then all read heights above that point. ``final``: fixed for the flight."""
    if flight.height_fixed:
        return
    vl, tel = flight.vlink, flight.vlink.telemetry
    old = vl.frame_origin_z_m
    if tel.has_home:
        new, ref = float(tel.home_position_local[2]), "home"
    elif takeoff_z is not None and math.isfinite(takeoff_z):
        new, ref = old + float(takeoff_z), "takeoff point"
    elif flight.height_reference in ("home", "takeoff point"):
        new, ref = old, flight.height_reference
    else:
        new, ref = 0.0, "EKF origin"
    vl.frame_origin_z_m = new
    if tel.valid:
        tel.position[2] -= new - old          # the state already received, in the new frame
    flight.height_reference = ref
    if final:
        flight.height_fixed = True
        if ref == "EKF origin":
            flight.log("warning: no HOME_POSITION from the vehicle and no takeoff seen: heights are "
                     "measured from PX4's EKF origin (not the ground)")
        else:
            flight.event(f"heights from {ref}: EKF origin {new:+.2f} m above it; vehicle at "
                        f"{-tel.position[2]:.2f} m")


async def stream_keeper(flight, period_s: float = 2.0) -> None:
    """Keep the streams the flight needs at the rates it asked for: every ``period_s`` (flight clock),
    a stream the vehicle sends (it was seen) at less than half its accepted SET_MESSAGE_INTERVAL rate
    is asked for again (counted in ``stream_rerequests``; a vehicle may restart its link or another
    client may change the rate)."""
    from companion.mavlink.dialect import message_name
    vl = flight.vlink
    t0, n0 = flight.clock.now(), dict(vl.msg_counts)
    while True:
        t1, w1 = flight.clock.now(), time.monotonic()
        while flight.clock.now() - t1 < period_s and time.monotonic() - w1 < 2 * period_s:
            await asyncio.sleep(0.05)
        t, counts = flight.clock.now(), dict(vl.msg_counts)
        dt = t - t0
        if dt <= 0:
            continue
        for mid, hz in vl.requested_rates_hz.items():
            if mid not in counts:
                continue             # never sent (e.g. LANDING_TARGET by PX4): nothing to keep
            rate = (counts[mid] - n0.get(mid, 0)) / dt
            flight.stream_rates_hz[message_name(mid)] = round(rate, 1)
            if rate < 0.5 * hz:
                name = message_name(mid)
                flight.stream_rerequests[name] = flight.stream_rerequests.get(name, 0) + 1
                if flight.stream_rerequests[name] == 1:
                    flight.log(f"{name} at {rate:.0f} Hz (asked {hz:g} Hz): asked again")
                try:
                    await vl.set_message_interval(mid, hz, check=False, retries=1)
                except Exception as exc:        # counted; the next round asks again
                    flight.errors.record("stream_keeper", exc)
        t0, n0 = t, counts
