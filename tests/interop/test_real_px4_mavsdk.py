"""MAVSDK-Python's example sequences on a real PX4 v1.17 SITL flying px4-sim's slung-load vehicle.

``examples/takeoff_and_land.py``, ``offboard_position_ned.py``, ``offboard_velocity_ned.py`` and
``mission.py`` of mavlink/MAVSDK-Python, the same plugin calls with the same values as
tests/interop/test_mavsdk_examples.py flies on ``serve``, through MAVSDK 4 on PX4's offboard link
(``udpin://0.0.0.0:14540+N``, tests/support/px4_sitl.py). Each flight ends landed and disarmed (the offboard
examples end hovering: ``action.land()`` as a user would).

Clock: PX4 runs in lockstep on px4-sim's clock at up to ``SPEED`` times real time. A loaded machine
makes it slower, never faster, so each of the examples' fixed ``asyncio.sleep(S)`` becomes a wait for
the state the example waits for (position reached, climb speed reached; bounded by a generous
timeout) instead of a wall-clock guess. MAVSDK streams offboard setpoints at 20 Hz of wall time, 5 Hz
of vehicle time at ``SPEED`` 4, above PX4's 2 Hz minimum; ``COM_OF_LOSS_T`` 3 s (PX4's default 1 s)
lets the test's event loop stall for 0.75 s of wall time without tripping the offboard failsafe.

Judged by PX4 itself: its landed state and armed flag (MAVSDK telemetry), its position estimate,
its mission progress, and its console (no sensor failure, no failsafe).
"""
from __future__ import annotations

import asyncio
import math

import pytest

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, OrbitYawBehavior
from mavsdk.asyncio.plugins.geofence import FenceType, GeofenceAsync, GeofenceData, Point, Polygon
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityBodyYawspeed, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync
from mavsdk_util import first as _first

pytestmark = pytest.mark.real_px4

SPEED = "4"
PARAMS = {"COM_OF_LOSS_T": 3.0}
#: upper bound of one wait in wall seconds (a hung run, not a speed claim)
WAIT_S = 120.0


async def _fly(run, sequence):
    """Connect MAVSDK to ``run``'s offboard link, run ``sequence(plugins)``, then wait for landed and disarmed."""
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mv:
        await mv.add_any_connection(run.mavsdk_url)
        drone = await mv.first_autopilot(timeout_s=30.0)
        assert drone is not None, "MAVSDK found no autopilot on " + run.mavsdk_url
        p = {"action": ActionAsync(drone), "offboard": OffboardAsync(drone),
             "telemetry": TelemetryAsync(drone), "mission": MissionAsync(drone), "geofence": GeofenceAsync(drone)}
        await _first(p["telemetry"].subscribe_health(),
                     lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable, WAIT_S)
        result = await asyncio.wait_for(sequence(p), 4 * WAIT_S)
        tel = p["telemetry"]
        await _first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, WAIT_S)
        await _first(tel.subscribe_armed(), lambda a: not a, WAIT_S)
        return result


async def _until_position(tel, north, east, down, tol_m, timeout_s=WAIT_S):
    """PX4's local position estimate within ``tol_m`` of (north, east, down)."""
    def near(pv):
        p = pv.position
        return math.dist((p.north_m, p.east_m, p.down_m), (north, east, down)) < tol_m
    return await _first(tel.subscribe_position_velocity_ned(), near, timeout_s)


def _assert_px4_healthy(run, failsafe_expected: bool = False):
    console = run.console_text()
    for bad in ("STALE", "crash", "Crash") + (() if failsafe_expected else ("Failsafe", "failsafe activated")):
        assert bad not in console, f"PX4 said {bad!r}"
    assert "Landing detected" in console and "Disarmed by landing" in console


@pytest.fixture
def px4(px4_sitl_factory):
    return px4_sitl_factory(params=PARAMS, speed=SPEED)


def test_takeoff_and_land_example_on_real_px4(px4):
    """takeoff_and_land.py: arm, takeoff to MIS_TAKEOFF_ALT (2.5 m), hold, land: PX4 lands and disarms."""
    log = {}

    async def sequence(p):
        tel, action = p["telemetry"], p["action"]
        await action.arm()
        await action.takeoff()
        log["top"] = await _until_position(tel, 0.0, 0.0, -2.5, 0.4)
        await asyncio.sleep(10 / float(SPEED))
        await action.land()

    asyncio.run(_fly(px4, sequence))
    assert log["top"].position.down_m == pytest.approx(-2.5, abs=0.4)
    _assert_px4_healthy(px4)


def test_offboard_position_ned_example_on_real_px4(px4):
    """offboard_position_ned.py: climb to 5 m, north 5 m with yaw 90, east 10 m, down to z = 0 with yaw 180; land."""
    async def sequence(p):
        tel, action, offboard = p["telemetry"], p["action"], p["offboard"]
        await action.arm()
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
        await _until_position(tel, 0.0, 0.0, -5.0, 0.3)
        await offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -5.0, 90.0))
        await _until_position(tel, 5.0, 0.0, -5.0, 0.5)
        await offboard.set_position_ned(PositionNedYaw(5.0, 10.0, -5.0, 90.0))
        await _until_position(tel, 5.0, 10.0, -5.0, 0.5)
        await offboard.set_position_ned(PositionNedYaw(0.0, 10.0, 0.0, 180.0))
        await _until_position(tel, 0.0, 10.0, -0.5, 1.0)        # down to the ground (the gear stops it)
        await offboard.stop()
        await action.land()
        return await _first(tel.subscribe_position_velocity_ned(), lambda pv: True, WAIT_S)

    end = asyncio.run(_fly(px4, sequence))
    assert math.hypot(end.position.north_m - 0.0, end.position.east_m - 10.0) < 1.0
    _assert_px4_healthy(px4)


def test_offboard_velocity_ned_example_on_real_px4(px4):
    """offboard_velocity_ned.py: up at 2 m/s, north/south/west/east at 2 m/s with yaw turns, down at 1 m/s; land."""
    log = {}

    async def sequence(p):
        tel, action, offboard = p["telemetry"], p["action"], p["offboard"]
        pv = tel.subscribe_position_velocity_ned
        await action.arm()
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 0.0))
        log["up"] = await _first(pv(), lambda s: abs(s.velocity.down_m_s + 2.0) < 0.3, WAIT_S)
        await _first(pv(), lambda s: s.position.down_m < -6.0, WAIT_S)
        for vn, ve, yaw in ((2.0, 0.0, 90.0), (-2.0, 0.0, 270.0), (0.0, -2.0, 90.0), (0.0, 2.0, 90.0)):
            await offboard.set_velocity_ned(VelocityNedYaw(vn, ve, 0.0, yaw))
            s = await _first(pv(), lambda s: math.hypot(s.velocity.north_m_s - vn, s.velocity.east_m_s - ve) < 0.3,
                             WAIT_S)
            log.setdefault("horizontal", []).append(s)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 180.0))
        await _first(pv(), lambda s: math.hypot(s.velocity.north_m_s, s.velocity.east_m_s) < 0.3, WAIT_S)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 1.0, 0.0))
        log["down"] = await _first(pv(), lambda s: abs(s.velocity.down_m_s - 1.0) < 0.2, WAIT_S)
        await offboard.stop()
        await action.land()

    asyncio.run(_fly(px4, sequence))
    assert len(log["horizontal"]) == 4 and log["up"].velocity.down_m_s == pytest.approx(-2.0, abs=0.3)
    _assert_px4_healthy(px4)


def test_mission_example_on_real_px4(px4):
    """mission.py: three waypoints at 25 m and 10 m/s, return to launch after the mission; PX4 lands it home."""
    reached = []

    async def sequence(p):
        tel, action, mission = p["telemetry"], p["action"], p["mission"]
        items = []
        for lat, lon in ((47.398039859999997, 8.5455725400000002), (47.398036222362471, 8.5450146439425509),
                         (47.397825620791885, 8.5450092830163271)):
            items.append(MissionItem(lat, lon, 25, 10, True, float('nan'), float('nan'),
                                     MissionItem.CameraAction.NONE, float('nan'), float('nan'), float('nan'),
                                     float('nan'), float('nan'), MissionItem.VehicleAction.NONE))
        await mission.set_return_to_launch_after_mission(True)
        await mission.upload_mission(MissionPlan(items))
        # PX4's states recorded from before the arm, so that neither a short climb nor the order in which
        # MAVSDK delivers its streams can hide a take-off, and a failure says what PX4 did
        seen = {"in_air": [], "mode": [], "armed": []}

        async def record(name, gen):
            async for value in gen:
                if not seen[name] or seen[name][-1] != value:
                    seen[name].append(value)

        async def progress():
            async for prog in mission.subscribe_mission_progress():
                reached.append((prog.current, prog.total))
        tasks = [asyncio.ensure_future(c) for c in (
            record("in_air", tel.subscribe_in_air()), record("mode", tel.subscribe_flight_mode()),
            record("armed", tel.subscribe_armed()), progress())]
        try:
            await action.arm()
            for _ in range(10):
                await mission.start_mission()
                try:
                    await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.MISSION, 3.0)
                    break
                except asyncio.TimeoutError:
                    # PX4 ACKs the switch but refuses it ("Switching to Mission is currently not available")
                    # until its navigator has checked the uploaded plan; seen in CI, then auto-disarmed
                    # (COM_DISARM_PRFLT) and the test waited 480 s. A user's script retries; so does this.
                    if not await _first(tel.subscribe_armed(), lambda a: True, WAIT_S):
                        await action.arm()
            deadline = asyncio.get_running_loop().time() + 4 * WAIT_S
            while not (True in seen["in_air"] and seen["in_air"][-1] is False):
                assert asyncio.get_running_loop().time() < deadline, f"no take-off and landing: {seen}"
                await asyncio.sleep(0.1)
        finally:
            for t in tasks:
                t.cancel()
        # MAVSDK's own verdict, as serve's mission with RTL waits for it
        # (tests/interop/test_mission_mavsdk.py::test_mavsdk_mission_with_rtl_after_mission_finishes)
        reached.append(("finished", await asyncio.wait_for(mission.is_mission_finished(), WAIT_S)))
        return await _first(tel.subscribe_position_velocity_ned(), lambda pv: True, WAIT_S)

    end = asyncio.run(_fly(px4, sequence))
    assert reached.pop() == ("finished", True), "is_mission_finished() not true after the RTL landed"
    assert reached and max(c for c, _ in reached) >= 2 and reached[-1][1] == 3
    assert math.hypot(end.position.north_m, end.position.east_m) < 2.0      # landed back home (RTL)
    _assert_px4_healthy(px4)


def test_orbit_body_velocity_and_fence_breach_on_real_px4(px4):
    """Orbit, body velocity and fence breach on PX4 with MAVSDK (serve: tests/interop/test_mission_mavsdk.py,
    tests/interop/test_mavsdk_examples.py):
    ``do_orbit`` (MAVSDK sends the AMSL altitude in frame GLOBAL_RELATIVE_ALT_INT) orbits 5 m around home at
    the commanded altitude; ``set_velocity_body`` flies forward; an inclusion polygon of +-15 m (MAVSDK's
    geofence plugin) breached in offboard triggers GF_ACTION 2, Hold."""
    log = {}

    async def sequence(p):
        tel, action, offboard, fence = p["telemetry"], p["action"], p["offboard"], p["geofence"]
        home = await _first(tel.subscribe_home(), lambda h: True, WAIT_S)
        lat0, lon0, alt0 = home.latitude_deg, home.longitude_deg, home.absolute_altitude_m
        m_lat, m_lon = 111195.0, 111195.0 * math.cos(math.radians(lat0))
        dn, de = 15.0 / m_lat, 15.0 / m_lon
        square = [Point(lat0 - dn, lon0 - de), Point(lat0 + dn, lon0 - de),
                  Point(lat0 + dn, lon0 + de), Point(lat0 - dn, lon0 + de)]
        await fence.upload_geofence(GeofenceData([Polygon(square, FenceType.INCLUSION)], []))
        await action.set_takeoff_altitude(5.0)
        await action.arm()
        await action.takeoff()
        await _first(tel.subscribe_position(), lambda q: q.relative_altitude_m > 4.5, WAIT_S)

        def from_home(q):
            return math.hypot((q.latitude_deg - lat0) * m_lat, (q.longitude_deg - lon0) * m_lon)
        await action.do_orbit(5.0, 2.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat0, lon0, alt0 + 8.0)
        log["orbit"] = await _first(tel.subscribe_position(), lambda q: abs(from_home(q) - 5.0) < 0.7
                                    and abs(q.relative_altitude_m - 8.0) < 1.0, WAIT_S)
        await asyncio.sleep(2.0)
        log["orbit_later"] = await _first(tel.subscribe_position(), lambda q: True, WAIT_S)
        pv = tel.subscribe_position_velocity_ned
        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        start = (await _first(pv(), lambda s: True, WAIT_S)).position
        await offboard.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 0.0))
        log["body"] = await _first(pv(), lambda s: math.hypot(s.position.north_m - start.north_m,
                                                               s.position.east_m - start.east_m) > 3.0, WAIT_S)
        await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))        # north, out of the fence
        log["mode"] = await _first(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, WAIT_S)
        await asyncio.sleep(3.0)
        log["held"] = await _first(tel.subscribe_position(), lambda q: True, WAIT_S)
        log["lat0"], log["m_lat"] = lat0, m_lat
        await fence.clear_geofence()
        await action.land()

    asyncio.run(_fly(px4, sequence))
    assert abs(log["orbit_later"].relative_altitude_m - 8.0) < 1.0, log["orbit_later"]
    assert math.hypot(log["body"].velocity.north_m_s, log["body"].velocity.east_m_s) > 1.5
    assert log["mode"] == FlightMode.HOLD
    north = (log["held"].latitude_deg - log["lat0"]) * log["m_lat"]
    assert 12.0 < north < 25.0, north          # stopped just past the +-15 m fence, not flown on
    assert "Geofence" in px4.console_text()     # PX4's own words for the breach
    _assert_px4_healthy(px4, failsafe_expected=True)
