"""Clocks that cannot be poisoned, end to end: poisoned stamps on the real link, `slungload fly --clock vehicle` as
its own process on the simulated vehicle (`serve`'s SimVehicle, lockstep: each vehicle tick waits for the command
computed from its telemetry, as hitl). Between them a UDP proxy (sim_bridge.hitl.impairment's, without impairments) that
restamps mid-maneuver (one flight: a LANDING_TARGET 1.3 s after OFFBOARD and an ODOMETRY 0.5 s later, each +1000 s;
another: a reboot):

* (a) one LANDING_TARGET: before the camera clock check the estimate froze on it (its age negative:
  never stale, every later sample refused), the swing feedback was lost while ``camera_ok`` said 100 %
  (alone: residual 41.4 vs 35.4 deg, last second 21.9 vs 5.0 deg, and exit 0, stable);
* (b) one ODOMETRY (the state ``telemetry.t_s`` comes from): before this change the vehicle clock jumped
  1000 s ahead with it, the control tick passed the flight's end at once (hand-back mid-maneuver) and the
  next true stamp looked like a vehicle reboot to the camera estimator (flight time 1001.8 s, handed back at
  0.97 m/s mid-maneuver, exit 1);
* a reboot: from then on every stamp as on a clock restarted at 0.2 s (a vehicle reboot, px4-sim restarted):
  before, the control task died ('t_global went backwards'), exit 1; now the reset is confirmed by three
  stamps, counted, the camera estimator restarts, the flight's clock stays continuous and it flies on.

Asserted against the same flight without poison: the residual swing within a small margin of the clean
flight's, the sample counted as rejected, the camera fallback fraction as the clean flight's, the same flight
time and exit 0 (docs/reliability.md)."""
from __future__ import annotations

import asyncio
import json
import os
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from ports import bound_port  # noqa: E402
from fly_process import read_until  # noqa: E402
from schedules import hop  # noqa: E402

from sim_bridge.hitl.command import SETPOINT_TYPES  # noqa: E402
from sim_bridge.hitl.impairment import ImpairmentProxy  # noqa: E402

#: an unshaped 1.5 m hop: Controller C's swing feedback (the camera) is what damps the payload after it
SCHEDULE = hop(north_m=1.5, duration_s=2.0, kind="none")
#: what is poisoned, after how long in OFFBOARD [s] (mid-maneuver: the schedule starts about when OFFBOARD is
#: confirmed); one flight carries both +1000 s stamps, a LANDING_TARGET first, an ODOMETRY later
POISONS = {"stamps": (("LANDING_TARGET", 1.3), ("ODOMETRY", 1.8)), "reboot": (("reboot", 1.5),)}
POISON_US = 1_000_000_000          # +1000 s
#: "reboot": from the poison time on, every stamp the vehicle sends is as if it had booted this long ago [s]
REBOOT_NEW_TIME_S = 0.2


class _Poisoner(ImpairmentProxy):
    """Forwards every datagram at once, in order. For each ``(message, after_s)`` of ``poisons``, once
    ``due(after_s)``: the first such message restamped +1000 s; or with ``"reboot"`` every stamped message from
    then on as on a clock restarted at ``REBOOT_NEW_TIME_S`` (the vehicle rebooted, px4-sim restarted)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.poisons: tuple = ()
        self.due = None
        #: message -> its vehicle time (true) when poisoned
        self.poisoned_at_s: dict[str, float] = {}
        #: how far the vehicle's stamps are shifted back now [s], and the latest shifted stamp sent [s] (the
        #: lockstep driver reads the companion's command stamps with them)
        self.shift_s = 0.0
        self.latest_shifted_s = -1.0
        self._parser = mavlink2.MAVLink(None)
        self._packer = mavlink2.MAVLink(None)

    def _impair(self, send, data: bytes) -> None:
        send(data)

    def _from_vehicle(self, data, addr):
        todo = [(name, after) for name, after in self.poisons
                if (name == "reboot" or name not in self.poisoned_at_s) and self.due(after)]
        if todo:
            data = self._restamp(data, {name for name, _ in todo})
        super()._from_vehicle(data, addr)

    def _restamp(self, data: bytes, names: set[str]) -> bytes:
        try:
            msgs = self._parser.parse_buffer(bytearray(data)) or []
        except Exception:
            return data
        if not msgs:
            return data
        out = b""
        for m in msgs:
            name = m.get_type()
            if "reboot" in names:
                if hasattr(m, "time_usec"):
                    if "reboot" not in self.poisoned_at_s:
                        self.poisoned_at_s["reboot"] = m.time_usec * 1e-6
                        self.shift_s = round(m.time_usec * 1e-6 - REBOOT_NEW_TIME_S, 3)
                    m.time_usec = max(0, m.time_usec - int(round(self.shift_s * 1e6)))
                    self.latest_shifted_s = max(self.latest_shifted_s, m.time_usec * 1e-6)
                elif hasattr(m, "time_boot_ms") and "reboot" in self.poisoned_at_s:
                    m.time_boot_ms = max(0, m.time_boot_ms - int(round(self.shift_s * 1e3)))
            elif name in names and name not in self.poisoned_at_s:
                self.poisoned_at_s[name] = m.time_usec * 1e-6
                m.time_usec += POISON_US
            p = self._packer
            p.seq, p.srcSystem, p.srcComponent = m.get_seq(), m.get_srcSystem(), m.get_srcComponent()
            out += m.pack(p)
        return out


async def _flight(tmp_path: Path, poison: str | None) -> tuple[int, str, dict, dict]:
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

    tmp_path.mkdir(parents=True, exist_ok=True)
    sched = tmp_path / "hop.toml"
    sched.write_text(SCHEDULE)
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect", "udpin://127.0.0.1:0",
        "--output", "motors", "--clock", "vehicle", "--hold-s", "3", "--log", str(tmp_path / "log"),
        "--no-plots", "--quiet", stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: list[str] = []
    assert await read_until(proc, "[local ", lines, 60.0), "".join(lines)
    port = bound_port(lines[-1])
    offboard = {"t": None}
    sim = None
    proxy = await _Poisoner.start(port, loss=0.0, duplicate=0.0, jitter_s=0.0)
    proxy.poisons = POISONS.get(poison, ())
    proxy.due = lambda after_s: offboard["t"] is not None and sim.time_s >= offboard["t"] + after_s
    sim = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{proxy.vehicle_port}",), lockstep=True,
                                          start="air"))
    last_cmd = {"t": -1.0}
    got = asyncio.Event()

    def on_message(msg, _link):
        mtype = msg.get_type()
        if mtype in SETPOINT_TYPES:
            t = msg.time_usec * 1e-6 if mtype == "SET_ACTUATOR_CONTROL_TARGET" else msg.time_boot_ms * 1e-3
            if proxy.shift_s and t <= proxy.latest_shifted_s + 0.5:   # stamped on the vehicle's new clock
                t += proxy.shift_s                                      # (the driver waits in the true time)
            last_cmd["t"] = max(last_cmd["t"], t)
            got.set()

    sim.add_listener(on_message)
    await sim.start()
    err_task = asyncio.create_task(proc.stderr.read())
    try:
        # lockstep (hitl's driver): each tick waits for the command of its telemetry; about real time before
        streaming = False
        wall0 = time.monotonic()
        while proc.returncode is None and time.monotonic() - wall0 < 120.0:
            await sim.advance(sim.dt)
            if offboard["t"] is None and sim.autopilot.mode == "OFFBOARD":
                offboard["t"] = sim.time_s
            t_now = sim.time_s
            # (after a reboot the companion takes 3 stamps to confirm the new clock and ticks on none of them:
            # the vehicle moves on after 0.1 s instead of 0.25 s, within fly's 0.5 s link watchdog)
            deadline = time.monotonic() + ((0.1 if proxy.shift_s else 0.25) if streaming else 0.01)
            while last_cmd["t"] < t_now - 5e-4 and proc.returncode is None:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                got.clear()
                try:
                    await asyncio.wait_for(got.wait(), remaining)
                except asyncio.TimeoutError:
                    break
            streaming = streaming or last_cmd["t"] >= t_now - 5e-4
            if proc.returncode is None and sim.time_s > 60.0:
                break
        if proc.returncode is None:
            proc.kill()
        rc = await asyncio.wait_for(proc.wait(), 30.0)
        err = "".join(lines) + (await asyncio.wait_for(err_task, 10.0)).decode(errors="replace")
    finally:
        if proc.returncode is None:
            proc.kill()
        await sim.stop()
        proxy.close()
    m = json.loads((tmp_path / "log" / "metrics.json").read_text())
    m["end_swing_deg"] = _end_swing_deg(tmp_path / "log" / "history.csv")
    return rc, err, m, proxy.poisoned_at_s


def _end_swing_deg(path: Path) -> float:
    """The largest true swing angle in the flight's last second (history.csv)."""
    import numpy as np
    h = np.genfromtxt(path, delimiter=",", names=True)
    t, sw = h["t_s"], h["swing_angle_deg"]
    return float(np.nanmax(sw[t >= t[-1] - 1.0]))


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    base = tmp_path_factory.mktemp("poison")

    async def go():
        return {p: await _flight(base / str(p), p) for p in (None, "stamps", "reboot")}
    return asyncio.run(go())


def _same_flight_as_clean(flights, poison):
    rc0, err0, m0, _ = flights[None]
    rc, err, m, poisoned_at = flights[poison]
    assert rc0 == 0 and m0["stable"] is True, err0
    assert sorted(poisoned_at) == sorted(name for name, _ in POISONS[poison]), poisoned_at
    assert rc == 0 and m["exit_code"] == 0 and m["stable"] is True, err
    assert m["completed"] is True and "Traceback" not in err
    assert m["flight_time_s"] == pytest.approx(m0["flight_time_s"], abs=0.02)
    # physics: the swing after the maneuver and in the last second as without the poison (the camera's feedback
    # kept damping it; one camera sample fewer moves the residual by up to about 0.4 deg; measured: within
    # 0.02 deg for the stamps, 0.14 deg for the reboot; last second 5.0 deg clean, 5.0 and 5.3 deg)
    assert m["residual_swing_deg"] == pytest.approx(m0["residual_swing_deg"], abs=1.0), (m["residual_swing_deg"],
                                                                                         m0["residual_swing_deg"])
    assert m["max_swing_deg"] == pytest.approx(m0["max_swing_deg"], abs=1.0)
    assert m["end_swing_deg"] == pytest.approx(m0["end_swing_deg"], abs=1.0), (m["end_swing_deg"], m0["end_swing_deg"])
    assert m["camera_fallback_fraction"] == pytest.approx(m0["camera_fallback_fraction"], abs=0.02)
    assert m["camera_fallback_fraction"] < 0.05 and m["camera_usable"] is not False
    return m0, m


def test_stamps_from_the_future_are_rejected_and_the_flight_is_the_clean_one(flights):
    """(a) the LANDING_TARGET and (b) the ODOMETRY, each counted once where it was checked."""
    m0, m = _same_flight_as_clean(flights, "stamps")
    assert m["camera_future_rejected"] == 1 and m0["camera_future_rejected"] == 0
    assert m["link_telemetry_future_rejected"] == 1 and m0["link_telemetry_future_rejected"] == 0
    assert m["link_telemetry_clock_resets"] == 0 and m["link_telemetry_clock_jumps"] == 0
    assert m["link_telemetry_past_rejected"] == 0 and m["camera_clock_resets"] == 0
    # the poisoned state's tick had no state of its own: it waited out one stall (VehicleClock.stall_s), no more
    assert m["loop_clock_stalls"] <= m0["loop_clock_stalls"] + 1


def test_vehicle_reboot_is_a_counted_reset_and_the_flight_flies_on(flights):
    m0, m = _same_flight_as_clean(flights, "reboot")
    assert m["link_telemetry_clock_resets"] == 1 and m["link_telemetry_past_rejected"] == 2   # 3 stamps confirm it
    assert m["camera_clock_resets"] == 1                   # the estimator restarted on the new clock
    assert m0["link_telemetry_clock_resets"] == 0 and m0["camera_clock_resets"] == 0
    assert m["link_telemetry_future_rejected"] == 0 and m["camera_future_rejected"] == 0
