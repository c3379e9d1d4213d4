"""MAVSDK-Python 4 (``mavsdk.asyncio``, a client nobody here wrote) uploads, downloads and clears a
mission and uploads a geofence on a plain ``slungload serve``, its guided actions
(goto_location, set_current_speed, do_orbit, return_to_launch) are accepted and flown, it
takes off again after a landing, and its MAVFTP request gets an answer (the NAK) instead of a timeout.

``serve`` runs as users run it, as a separate process; it listens on a port it binds itself
(``--listen udpin://127.0.0.1:0``, the port read from its ``[local HOST:PORT]`` line) and MAVSDK
connects to it (``udpout://``), so no port is reserved, released and re-bound. MAVSDK 4
refuses missions of a vehicle without the MISSION_INT capability bit
(INT_MESSAGES_NOT_SUPPORTED), so this also proves AUTOPILOT_VERSION, the
custom-mode HEARTBEAT from component 1 and COMMAND_ACKs addressed back to MAVSDK.
The items are those of MAVSDK's shipped ``mission.py`` example.
"""
import asyncio
import math
import signal
import subprocess
import sys

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, OrbitYawBehavior
from mavsdk.asyncio.plugins.ftp import FtpAsync, FtpError, FtpResult
from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point, Polygon
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from ports import serve_bound_port
from sim_bridge.vehicle.vehicle import DEFAULT_HOME
from mavsdk_util import first as _first

WAIT_S = 30.0    # upper bound for one protocol exchange (a hung run), not a speed claim



def _item(lat, lon):
    return MissionItem(lat, lon, 25, 10, True, math.nan, math.nan, MissionItem.CameraAction.NONE, math.nan,
                       math.nan, math.nan, math.nan, math.nan, MissionItem.VehicleAction.NONE)


@pytest.fixture
def serve_port(tmp_path, request):
    """A plain ``slungload serve`` (extra options from ``@pytest.mark.parametrize("serve_port", [...])``)."""
    extra = list(getattr(request, "param", ()))
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "serve", "--listen",
                             "udpin://127.0.0.1:0", "--no-gcs", "--status-interval", "0", "--ready-delay-s", "0", *extra],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        yield serve_bound_port(proc)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
        assert proc.returncode == 0, out


def test_mavsdk_mission_upload_download_clear_and_geofence(serve_port):
    async def main():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mv:
            await mv.add_any_connection(f"udpout://127.0.0.1:{serve_port}")
            drone = await mv.first_autopilot(timeout_s=WAIT_S)
            assert drone is not None, "MAVSDK found no autopilot"
            mission = MissionAsync(drone)
            lat0, lon0 = DEFAULT_HOME[0], DEFAULT_HOME[1]
            items = [_item(lat0 + 0.0001, lon0), _item(lat0 + 0.0002, lon0 + 0.0001), _item(lat0, lon0 + 0.0002)]
            await asyncio.wait_for(mission.upload_mission(MissionPlan(items)), WAIT_S)
            plan = await asyncio.wait_for(mission.download_mission(), WAIT_S)
            got = plan.mission_items
            assert len(got) == 3
            for a, b in zip(got, items):
                assert a.latitude_deg == pytest.approx(b.latitude_deg, abs=1e-7)
                assert a.longitude_deg == pytest.approx(b.longitude_deg, abs=1e-7)
                assert a.relative_altitude_m == pytest.approx(25.0)
                assert a.speed_m_s == pytest.approx(10.0)
            await asyncio.wait_for(mission.clear_mission(), WAIT_S)
            assert (await asyncio.wait_for(mission.download_mission(), WAIT_S)).mission_items == []
            fence = GeofenceAsync(drone)
            square = [Point(lat0 - 0.001, lon0 - 0.001), Point(lat0 + 0.001, lon0 - 0.001),
                      Point(lat0 + 0.001, lon0 + 0.001), Point(lat0 - 0.001, lon0 + 0.001)]
            data = GeofenceData([Polygon(square, FenceType.INCLUSION)],
                                [Circle(Point(lat0, lon0), 300.0, FenceType.INCLUSION)])
            await asyncio.wait_for(fence.upload_geofence(data), WAIT_S)
            back = await asyncio.wait_for(fence.download_geofence(), WAIT_S)
            assert len(back.polygons) == 1 and len(back.polygons[0].points) == 4
            assert len(back.circles) == 1 and back.circles[0].radius == pytest.approx(300.0)
            await asyncio.wait_for(fence.clear_geofence(), WAIT_S)
            # MAVFTP is refused with a NAK: MAVSDK's ftp plugin gets an answer (not its TIMEOUT)
            with pytest.raises(FtpError) as err:
                await asyncio.wait_for(FtpAsync(drone).list_directory("/"), WAIT_S)
            assert err.value.result not in (FtpResult.TIMEOUT, FtpResult.SUCCESS), err.value

    asyncio.run(main())


def test_mavsdk_guided_actions_are_accepted_and_flown(serve_port):
    """goto_location (DO_REPOSITION), set_current_speed (DO_CHANGE_SPEED), do_orbit (DO_ORBIT) and
    return_to_launch (NAV_RETURN_TO_LAUNCH): no ActionError, and the vehicle does what they ask."""
    async def main():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mv:
            await mv.add_any_connection(f"udpout://127.0.0.1:{serve_port}")
            drone = await mv.first_autopilot(timeout_s=WAIT_S)
            assert drone is not None
            action, telemetry = ActionAsync(drone), TelemetryAsync(drone)
            await _first(telemetry.subscribe_health_all_ok(), bool, WAIT_S)
            await action.arm()
            if not await _first(telemetry.subscribe_in_air(), lambda x: True, WAIT_S):
                await action.set_takeoff_altitude(10.0)
                await action.takeoff()
                await _first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 9.0, 60.0)
            home = DEFAULT_HOME
            dlat = 6.0 / 111195.0                           # 6 m north
            await action.goto_location(home[0] + dlat, home[1], home[2] + 12.0, math.nan)
            pos = await _first(telemetry.subscribe_position(),
                               lambda p: abs(p.latitude_deg - (home[0] + dlat)) < 0.3 / 111195.0
                               and abs(p.relative_altitude_m - 12.0) < 0.3, 60.0)
            assert abs(pos.longitude_deg - home[1]) < 0.5 / 75000.0
            await action.set_current_speed(3.0)
            # as MAVSDK's do_orbit.py example: a centre in lat/lon and an AMSL altitude
            await action.do_orbit(5.0, 1.0, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, home[0], home[1],
                                  home[2] + 12.0)
            await _first(telemetry.subscribe_position(),
                         lambda p: abs(math.hypot((p.latitude_deg - home[0]) * 111195.0,
                                                  (p.longitude_deg - home[1]) * 75000.0) - 5.0) < 0.5, 60.0)
            # at the commanded altitude: MAVSDK sends frame GLOBAL_RELATIVE_ALT_INT with the AMSL value,
            # which PX4's orbit reads as AMSL (serve once climbed without limit)
            for _ in range(3):
                p = await _first(telemetry.subscribe_position(), lambda p: True, WAIT_S)
                assert abs(p.relative_altitude_m - 12.0) < 1.0, p
                await asyncio.sleep(0.5)
            await action.return_to_launch()
            mode = await _first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH,
                                WAIT_S)
            assert mode == FlightMode.RETURN_TO_LAUNCH

    asyncio.run(main())


@pytest.mark.parametrize("serve_port", [("--speed", "2")], indirect=True)
def test_mavsdk_takes_off_again_after_landing(serve_port):
    """takeoff -> land -> (auto-disarm) -> arm -> takeoff: the second takeoff is accepted and climbs."""
    async def main():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mv:
            await mv.add_any_connection(f"udpout://127.0.0.1:{serve_port}")
            drone = await mv.first_autopilot(timeout_s=WAIT_S)
            assert drone is not None
            action, telemetry = ActionAsync(drone), TelemetryAsync(drone)
            await _first(telemetry.subscribe_health_all_ok(), bool, WAIT_S)
            for flight in range(2):
                await action.arm()
                await action.takeoff()
                await _first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 2.0, 60.0)
                await action.land()
                await _first(telemetry.subscribe_in_air(), lambda air: not air, 60.0)
                await _first(telemetry.subscribe_armed(), lambda armed: not armed, 60.0)   # COM_DISARM_LAND

    asyncio.run(main())


@pytest.mark.parametrize("serve_port", [("--speed", "5")], indirect=True)
def test_mavsdk_mission_with_rtl_after_mission_finishes(serve_port):
    """MAVSDK's mission with RTL: 3 waypoints 20 m apart at 10 m, set_return_to_launch_after_mission(True),
    is_mission_finished() then the disarm. On PX4 it finishes, returns and lands; MAVSDK counts the
    MISSION_ITEM_REACHED of every item it uploaded (its DO_CHANGE_SPEED items included)."""
    async def main():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mv:
            await mv.add_any_connection(f"udpout://127.0.0.1:{serve_port}")
            drone = await mv.first_autopilot(timeout_s=WAIT_S)
            assert drone is not None
            mission, action, telemetry = MissionAsync(drone), ActionAsync(drone), TelemetryAsync(drone)
            lat0, lon0 = DEFAULT_HOME[0], DEFAULT_HOME[1]
            d = 20.0 / 111195.0
            items = [MissionItem(lat0 + k * d, lon0, 10, 5, True, math.nan, math.nan,
                                 MissionItem.CameraAction.NONE, math.nan, math.nan, math.nan, math.nan, math.nan,
                                 MissionItem.VehicleAction.NONE) for k in (1, 2, 3)]
            await asyncio.wait_for(mission.set_return_to_launch_after_mission(True), WAIT_S)
            await asyncio.wait_for(mission.upload_mission(MissionPlan(items)), WAIT_S)
            await _first(telemetry.subscribe_health_all_ok(), bool, WAIT_S)
            await action.arm()
            await mission.start_mission()
            for _ in range(240):                       # MAVSDK's own verdict, polled (0.5 s wall = 2.5 s here)
                if await asyncio.wait_for(mission.is_mission_finished(), WAIT_S):
                    break
                await asyncio.sleep(0.5)
            assert await asyncio.wait_for(mission.is_mission_finished(), WAIT_S), "is_mission_finished() never true"
            await _first(telemetry.subscribe_armed(), lambda a: not a, 120.0)
            pos = await _first(telemetry.subscribe_position(), lambda p: True, WAIT_S)
            assert math.hypot((pos.latitude_deg - lat0) * 111195.0, (pos.longitude_deg - lon0) * 75000.0) < 1.0

    asyncio.run(main())


def test_mavsdk_polygon_fence_breach_triggers_gf_action(serve_port):
    """An inclusion polygon of +-11 m around home (MAVSDK's geofence plugin): a goto 40 m north is not flown
    (PX4's navigator checks the target: "Reposition is outside geofence"); flown out in offboard at 2 m/s
    north, the breach triggers GF_ACTION (PX4's default 2, HOLD) before the vehicle is far outside (serve once
    stored the plan and flew 50 m outside)."""
    async def main():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mv:
            await mv.add_any_connection(f"udpout://127.0.0.1:{serve_port}")
            drone = await mv.first_autopilot(timeout_s=WAIT_S)
            assert drone is not None
            action, telemetry, fence = ActionAsync(drone), TelemetryAsync(drone), GeofenceAsync(drone)
            lat0, lon0, alt0 = DEFAULT_HOME
            dn, de = 11.0 / 111195.0, 11.0 / 75000.0
            square = [Point(lat0 - dn, lon0 - de), Point(lat0 + dn, lon0 - de),
                      Point(lat0 + dn, lon0 + de), Point(lat0 - dn, lon0 + de)]
            await asyncio.wait_for(fence.upload_geofence(GeofenceData([Polygon(square, FenceType.INCLUSION)], [])),
                                   WAIT_S)
            await _first(telemetry.subscribe_health_all_ok(), bool, WAIT_S)
            await action.arm()
            await action.set_takeoff_altitude(5.0)
            await action.takeoff()
            await _first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 4.5, 60.0)
            await action.goto_location(lat0 + 40.0 / 111195.0, lon0, alt0 + 5.0, math.nan)
            await asyncio.sleep(3.0)
            pos = await _first(telemetry.subscribe_position(), lambda p: True, WAIT_S)
            assert abs((pos.latitude_deg - lat0) * 111195.0) < 1.0, "a goto outside the fence was flown"
            offboard = OffboardAsync(drone)
            await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
            await offboard.start()
            await _first(telemetry.subscribe_position(), lambda p: (p.latitude_deg - lat0) * 111195.0 > 11.0, 60.0)
            await asyncio.sleep(6.0)
            pos = await _first(telemetry.subscribe_position(), lambda p: True, WAIT_S)
            north = (pos.latitude_deg - lat0) * 111195.0
            assert 10.0 < north < 20.0, north
            assert (await _first(telemetry.subscribe_flight_mode(), lambda m: True, WAIT_S)) == FlightMode.HOLD

    asyncio.run(main())
