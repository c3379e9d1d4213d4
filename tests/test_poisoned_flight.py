"""Issue 26 item 2 end to end: one poisoned stamp on the real link, `slungload fly --clock vehicle` as its own
process on the simulated vehicle (`serve`'s SimVehicle, lockstep: each vehicle tick waits for the command computed
from its telemetry, as hitl). Between them a UDP proxy (sim_bridge.impairment's, without impairments) that restamps
one datagram 1000 s into the future, 1.5 s after OFFBOARD (mid-maneuver):

* (a) one LANDING_TARGET: before issue 26's camera clock check the estimate froze on it (its age negative:
  never stale, every later sample refused), the swing feedback was lost while ``camera_ok`` said 100 %;
* (b) one ODOMETRY (the state ``telemetry.t_s`` comes from): before this change the vehicle clock jumped
  1000 s ahead with it, the control tick passed the flight's end at once (hand-back mid-maneuver) and the
  next true stamp looked like a vehicle reboot to the camera estimator.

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

sys.path.insert(0, str(Path(__file__).parent))
from conftest import bound_port  # noqa: E402
from test_fly import _read_until  # noqa: E402

from sim_bridge.hitl_cmd import SETPOINT_TYPES  # noqa: E402
from sim_bridge.impairment import ImpairmentProxy  # noqa: E402

#: an unshaped 1.5 m hop: Controller C's swing feedback (the camera) is what damps the payload after it
SCHEDULE = """
name = "hop"
[shaper]
kind = "none"
[[maneuver]]
start_s = 0.5
duration_s = 2.0
position_m = [1.5, 0.0, 0.0]
"""
POISON_AFTER_OFFBOARD_S = 1.5
POISON_US = 1_000_000_000          # +1000 s


class _Poisoner(ImpairmentProxy):
    """Forwards every datagram at once, in order; restamps the first ``message`` due after ``arm_at()``."""

    def __init__(self, *a, message: str | None = None, due=None, **kw):
        super().__init__(*a, **kw)
        self.message, self.due = message, due
        self.poisoned_at_s: float | None = None
        self._parser = mavlink2.MAVLink(None)
        self._packer = mavlink2.MAVLink(None)

    def _impair(self, send, data: bytes) -> None:
        send(data)

    def _from_vehicle(self, data, addr):
        if self.message is not None and self.poisoned_at_s is None and self.due is not None and self.due():
            data = self._poison(data)
        super()._from_vehicle(data, addr)

    def _poison(self, data: bytes) -> bytes:
        try:
            msgs = self._parser.parse_buffer(bytearray(data)) or []
        except Exception:
            return data
        if not any(m.get_type() == self.message for m in msgs):
            return data
        out = b""
        for m in msgs:
            if m.get_type() == self.message and self.poisoned_at_s is None:
                self.poisoned_at_s = m.time_usec * 1e-6
                m.time_usec += POISON_US
            p = self._packer
            p.seq, p.srcSystem, p.srcComponent = m.get_seq(), m.get_srcSystem(), m.get_srcComponent()
            out += m.pack(p)
        return out


async def _flight(tmp_path: Path, poison: str | None) -> tuple[int, str, dict, float | None]:
    from sim_bridge.vehicle import SimVehicle, VehicleConfig

    tmp_path.mkdir(parents=True, exist_ok=True)
    sched = tmp_path / "hop.toml"
    sched.write_text(SCHEDULE)
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect", "udpin://127.0.0.1:0",
        "--output", "motors", "--clock", "vehicle", "--hold-s", "2", "--log", str(tmp_path / "log"),
        "--no-plots", "--quiet", stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: list[str] = []
    assert await _read_until(proc, "[local ", lines, 60.0), "".join(lines)
    port = bound_port(lines[-1])
    offboard = {"t": None}
    sim = None
    proxy = await _Poisoner.start(port, loss=0.0, duplicate=0.0, jitter_s=0.0)
    proxy.message = poison
    proxy.due = lambda: (offboard["t"] is not None and sim.time_s >= offboard["t"] + POISON_AFTER_OFFBOARD_S)
    sim = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{proxy.vehicle_port}",), lockstep=True,
                                          start="air"))
    last_cmd = {"t": -1.0}
    got = asyncio.Event()

    def on_message(msg, _link):
        mtype = msg.get_type()
        if mtype in SETPOINT_TYPES:
            t = msg.time_usec * 1e-6 if mtype == "SET_ACTUATOR_CONTROL_TARGET" else msg.time_boot_ms * 1e-3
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
            deadline = time.monotonic() + (0.25 if streaming else 0.01)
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
        return {p: await _flight(base / str(p), p) for p in (None, "LANDING_TARGET", "ODOMETRY")}
    return asyncio.run(go())


def _same_flight_as_clean(flights, poison):
    rc0, err0, m0, _ = flights[None]
    rc, err, m, poisoned_at = flights[poison]
    assert rc0 == 0 and m0["stable"] is True, err0
    assert poisoned_at is not None, "the proxy never saw a message to poison"
    assert rc == 0 and m["exit_code"] == 0 and m["stable"] is True, err
    assert m["completed"] is True and "Traceback" not in err
    assert m["flight_time_s"] == pytest.approx(m0["flight_time_s"], abs=0.02)
    # physics: the swing after the maneuver and in the last second as without the poison (the camera's feedback
    # kept damping it; one camera sample fewer moves the residual by up to about 0.4 deg). Before, with the
    # LANDING_TARGET: residual 40.6 vs 35.4 deg, last second 34.1 vs 17.3 deg, exit 1 (handed back at 0.41 m/s);
    # with the ODOMETRY: flight time 1001.5 s, handed back at 1.24 m/s mid-maneuver, exit 1
    assert m["residual_swing_deg"] == pytest.approx(m0["residual_swing_deg"], abs=1.0), (m["residual_swing_deg"],
                                                                                         m0["residual_swing_deg"])
    assert m["max_swing_deg"] == pytest.approx(m0["max_swing_deg"], abs=1.0)
    assert m["end_swing_deg"] == pytest.approx(m0["end_swing_deg"], abs=1.0), (m["end_swing_deg"], m0["end_swing_deg"])
    assert m["camera_fallback_fraction"] == pytest.approx(m0["camera_fallback_fraction"], abs=0.02)
    assert m["camera_fallback_fraction"] < 0.05 and m["camera_usable"] is not False
    return m0, m


def test_landing_target_from_the_future_is_rejected_and_the_flight_is_the_clean_one(flights):
    m0, m = _same_flight_as_clean(flights, "LANDING_TARGET")
    assert m["camera_future_rejected"] == 1 and m0["camera_future_rejected"] == 0
    assert m["camera_clock_resets"] == 0
    assert m["link_telemetry_future_rejected"] == 0


def test_state_from_the_future_is_rejected_and_the_flight_is_the_clean_one(flights):
    m0, m = _same_flight_as_clean(flights, "ODOMETRY")
    assert m["link_telemetry_future_rejected"] == 1 and m0["link_telemetry_future_rejected"] == 0
    assert m["link_telemetry_clock_resets"] == 0 and m["link_telemetry_clock_jumps"] == 0
    assert m["camera_clock_resets"] == 0 and m["camera_future_rejected"] == 0
    # the poisoned state's tick had no state of its own: it waited out one stall (VehicleClock.stall_s), no more
    assert m["loop_clock_stalls"] <= m0["loop_clock_stalls"] + 1
