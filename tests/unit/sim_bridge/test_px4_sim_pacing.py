"""Companion-paced lockstep: px4-sim (``companion_lead_s``) holds physics within a lead of the companion's reports.

A scripted PX4 (tests/support/px4_peer.py) answers every HIL_SENSOR at once, as lockstep PX4 does; the companion's
side is fly's own :class:`~companion.mavlink.fly_cmd.ProgressReport` on a real UDP payload link (SYSTEM_TIME,
``time_boot_ms`` = the vehicle time of its last finished tick), read back with pymavlink's own parser.
"""
import asyncio
import threading
import time

import pytest
from px4_peer import Px4Peer
from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink.fly_cmd import ProgressReport
from companion.mavlink.transport import open_link
from companion.params import VehicleParams
from sim_bridge.px4_sim.hil_sensors import HilSensorConfig
from sim_bridge.px4_sim.simulator import Px4SimConfig, Px4Simulator
from sim_bridge.px4_sim.link import Px4SimServer

VEHICLE = VehicleParams.from_toml()
PERIOD_US = 4000
LEAD_S = 0.03


class _Vehicle:
    """What ProgressReport reads from fly's VehicleLink: the newest state's time."""

    class telemetry:
        t_s = float("nan")


class Paced:
    """px4-sim's server with pacing on, and the companion's payload link, on a loop in a thread."""

    def __init__(self, timeout_s: float = 5.0):
        self.sim = Px4Simulator(VEHICLE, Px4SimConfig(sensors=HilSensorConfig(noise=False)))
        self.loop = asyncio.new_event_loop()
        self.received = []

        async def setup():
            companion = await open_link("udpin://127.0.0.1:0", source_system=245, source_component=191, queue_size=0)
            sim_side = await open_link(f"udpout://127.0.0.1:{companion.local_address[1]}", source_system=1,
                                       source_component=100, queue_size=0)
            sim_side.add_listener(self.received.append)
            server = Px4SimServer(self.sim, "127.0.0.1", 0, speed=None, payload_link=sim_side,
                                  companion_lead_s=LEAD_S, companion_timeout_s=timeout_s)
            await server.start()
            return companion, sim_side, server

        self.companion, self.sim_side, self.server = self.loop.run_until_complete(setup())
        self.report = ProgressReport(self.companion, _Vehicle())
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def tick(self, t_s: float) -> None:
        """The companion finished its tick at vehicle time t_s (sent from the loop's thread, as fly does)."""
        n = self.server.counters["companion_reports"]      # read before sending: the loop may answer first
        self.loop.call_soon_threadsafe(self.report.tick, t_s)
        deadline = time.monotonic() + 5.0
        while self.server.counters["companion_reports"] == n and time.monotonic() < deadline:
            time.sleep(0.005)
        assert self.server.counters["companion_reports"] == n + 1, "the report did not reach px4-sim"

    def close(self):
        async def close():
            await self.server.close()
            self.companion.close()
            self.sim_side.close()
        asyncio.run_coroutine_threadsafe(close(), self.loop).result(5)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)
        self.loop.close()


@pytest.fixture
def paced():
    p = Paced()
    yield p
    p.close()


def _fly_until_held(peer: Px4Peer, hold_s: float = 0.2) -> int:
    """Answer HIL_SENSORs until none comes for ``hold_s``; the time_usec of the last one."""
    while peer.next_sensor(timeout_s=hold_s) is not None:
        peer.answer()
    return peer.clock_us


def test_physics_waits_for_the_companion_and_runs_on_when_it_falls_silent(paced):
    """Unpaced before the first report; then no HIL_SENSOR (and no physics step) past the companion's time plus
    the lead, each report releasing exactly up to its own time plus the lead; silence releases the pace."""
    peer = Px4Peer(paced.server.port)
    peer.boot()
    assert peer.fly(300) == 300                         # no companion yet: PX4's pace only
    assert paced.server.counters["paced_waits"] == 0
    t_c = peer.clock_us // 1000 * 1e-3                  # the companion is at the vehicle's time now
    paced.tick(t_c)
    for report in (t_c, t_c + 0.1, t_c + 0.25):
        if report != t_c:
            paced.tick(report)
        last = _fly_until_held(peer)
        # the last sample sent is the last one the lead allows, never one more
        assert last <= round(report * 1e6) + LEAD_S * 1e6 < last + PERIOD_US, (last, report)
        assert paced.sim.time_usec == last                   # physics has not moved past it either
    assert paced.server.counters["paced_waits"] == 2 and paced.server.paced_wait_s > 0    # the third still waits
    # the companion falls silent: after the timeout (5 s wall) physics runs on, counted once
    before = peer.clock_us
    assert peer.fly(200, timeout_s=10.0) == 200
    assert peer.clock_us == before + 200 * PERIOD_US
    assert paced.server.counters["companion_timeouts"] == 1 and paced.server.counters["paced_waits"] == 3
    # a new report paces again
    t_c = peer.clock_us // 1000 * 1e-3
    paced.tick(t_c)
    last = _fly_until_held(peer)
    assert last <= round(t_c * 1e6) + LEAD_S * 1e6 < last + PERIOD_US
    peer.close()


def test_the_report_is_a_standard_system_time_and_only_it_paces(paced):
    """fly's report is SYSTEM_TIME (time_boot_ms in ms of vehicle time, time_unix_usec this computer's UTC) as
    pymavlink decodes it; other messages on the payload link (a camera, a heartbeat) do not pace."""
    peer = Px4Peer(paced.server.port)
    peer.boot()
    peer.fly(100)                           # the camera's first frames give the companion's udpin link its peer
    paced.tick(12.3456)
    msg = next(m for m in paced.received if m.get_type() == "SYSTEM_TIME")
    assert msg.time_boot_ms == 12345
    assert abs(msg.time_unix_usec * 1e-6 - time.time()) < 60.0
    assert msg.get_srcSystem() == 245
    frame = msg.get_msgbuf()
    decoded = mavlink2.MAVLink(None).parse_char(frame)      # a fresh parser: a standard MAVLink 2 frame
    assert decoded.get_type() == "SYSTEM_TIME" and decoded.time_boot_ms == 12345
    n = paced.server.counters["companion_reports"]
    paced.loop.call_soon_threadsafe(lambda: paced.companion.send(paced.companion.mav.heartbeat_encode(18, 8, 0, 0, 4)))
    time.sleep(0.1)
    assert paced.server.counters["companion_reports"] == n
    peer.close()


def test_pacing_options_are_checked():
    """A lead outside [0, 10) s, a timeout outside (0, 3600) s or pacing without a payload link: ValueError."""
    sim = Px4Simulator(VEHICLE, Px4SimConfig(sensors=HilSensorConfig(noise=False)))
    with pytest.raises(ValueError, match="payload link"):
        Px4SimServer(sim, "127.0.0.1", 0, companion_lead_s=0.03)
    with pytest.raises(ValueError, match="companion_lead_s"):
        Px4SimServer(sim, "127.0.0.1", 0, companion_lead_s=-0.01, payload_link=object())
    with pytest.raises(ValueError, match="companion_timeout_s"):
        Px4SimServer(sim, "127.0.0.1", 0, companion_timeout_s=0.0)


@pytest.mark.parametrize("argv, says", [
    (["--pace-companion", "--serial", "/dev/null:921600"], "not with --serial"),
    (["--pace-companion", "--payload-link", "none"], "--payload-link none"),
    (["--pace-companion", "--companion-lead-s", "-1"], "--companion-lead-s"),
    (["--pace-companion", "--companion-timeout-s", "0"], "--companion-timeout-s"),
    (["--companion-lead-s", "0.05"], "only with --pace-companion"),
])
def test_px4_sim_refuses_bad_pacing_options(argv, says, capsys):
    """`slungload px4-sim` names the option and exits 2 before opening anything."""
    from companion.cli import main
    assert main(["px4-sim", "--listen", "tcpin://127.0.0.1:0", *argv]) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err


def test_the_rate_loop_reports_each_finished_tick_at_its_scheduled_vehicle_time():
    """VehicleClock(progress=...) under RateLoop: tick k is reported (its scheduled time) when tick k+1 is
    asked for, so a report always means 'done'; a vehicle that never reaches a tick counts a stall."""
    from companion.mavlink.clocks import RateLoop, VehicleClock

    class Link:
        class telemetry:
            t_s = 5.0
        rx_count = 0

        def __init__(self):
            self.state_event = asyncio.Event()

    reports = []
    clock = VehicleClock(Link(), stall_s=0.01, progress=reports.append)
    loop = RateLoop(clock, 100.0)

    async def fly():
        t0 = await loop.tick()
        assert reports == []                          # nothing finished yet
        Link.telemetry.t_s = 5.01
        t1 = await loop.tick()
        assert reports == [t0] and t1 == pytest.approx(5.01)
        await loop.tick()                             # the vehicle stays at 5.01: due 5.02, a stall
        assert reports == [t0, t1] and clock.stalls == 1
    asyncio.run(fly())
    assert loop.jitter()["clock_stalls"] == 1
