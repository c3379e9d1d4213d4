"""Acceptance: the sequences of MAVSDK-Python's shipped examples fly the plain simulated vehicle.

``examples/takeoff_and_land.py``, ``offboard_position_ned.py``, ``offboard_velocity_ned.py``
and ``mission.py`` of mavlink/MAVSDK-Python: the same plugin calls with the same values,
through MAVSDK 4 (``mavsdk.asyncio``, a client nobody here wrote), against the vehicle as
``slungload serve`` runs it with no options (``VehicleConfig()``: on the ground, disarmed,
PX4 cascade, PX4 defaults) except that it listens on a port it binds itself (port 0, MAVSDK
connects to it with ``udpout://``) and runs at ``SPEED``
times real time; the examples' ``asyncio.sleep(S)`` become ``S / SPEED`` so that the
vehicle sees the examples' timing. Each flight ends landed and disarmed (after the
offboard examples, which end hovering, with ``action.land()`` as a user would).

Claims, checked on every physics tick: the tilt never exceeds MPC_TILTMAX_AIR + 5 deg and
neither the landing gear nor the payload goes below the ground (more than 5 mm of contact
compression). Margins: SPEED 2 keeps MAVSDK's 20 Hz offboard stream at 10 Hz of vehicle
time against PX4's 2 Hz minimum, and COM_OF_LOSS_T = 1 s is 0.5 s of wall time (a stall of
the event loop longer than that would trip the offboard failsafe); the mission, which
streams nothing, runs at 5x. Waits are upper bounds of hung runs, not speed claims.
"""
import asyncio
import math

import numpy as np
import pytest

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw, VelocityBodyYawspeed
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from companion.frames import quat_to_rotation
from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig
from mavsdk_util import first as _first

SPEED = 2.0
PENETRATION_M = 0.005



class Recorder:
    """Wraps the vehicle's tick: the largest tilt [deg] and the deepest ground contact [m] of the flight."""

    def __init__(self, vehicle: SimVehicle):
        self.vehicle = vehicle
        self.max_tilt_deg = 0.0
        self.min_clearance_m = math.inf
        self.max_altitude_m = 0.0
        tick = vehicle.step

        def recorded():
            tick()
            s = vehicle.plant.state
            r = quat_to_rotation(s.quad_quaternion)
            self.max_tilt_deg = max(self.max_tilt_deg, math.degrees(math.acos(min(1.0, float(r[2, 2])))))
            self.min_clearance_m = min(self.min_clearance_m, *vehicle.plant.ground_clearance_m())
            self.max_altitude_m = max(self.max_altitude_m, -float(s.quad_position[2]))
        vehicle.step = recorded


async def _fly(sequence, speed=SPEED, timeout_s=240.0):
    """Run ``sequence(drone_plugins, vehicle)`` against a default vehicle; return the recorder and the vehicle."""
    # the vehicle binds port 0 itself; MAVSDK connects out to it (no port reserved and re-bound)
    vehicle = SimVehicle(config=VehicleConfig(links=("udpin://127.0.0.1:0",), speed=speed))
    rec = Recorder(vehicle)
    await vehicle.start()
    try:
        port = vehicle.links[0].local_address[1]
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mv:
            await mv.add_any_connection(f"udpout://127.0.0.1:{port}")
            drone = await mv.first_autopilot(timeout_s=10.0)
            assert drone is not None, "MAVSDK found no autopilot"
            plugins = {"action": ActionAsync(drone), "offboard": OffboardAsync(drone),
                       "telemetry": TelemetryAsync(drone), "mission": MissionAsync(drone)}
            await asyncio.wait_for(sequence(plugins, vehicle), timeout_s)
            tel = plugins["telemetry"]
            await _first(tel.subscribe_in_air(), lambda a: not a, 60.0 / speed + 10.0)
            await _first(tel.subscribe_armed(), lambda a: not a, 60.0 / speed + 10.0)
    finally:
        await vehicle.stop()
    return rec, vehicle


async def _wait_position_ok(tel):
    await _first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok, 20.0)


def _assert_safe(rec, vehicle):
    limit = vehicle.params["MPC_TILTMAX_AIR"] + 5.0
    assert rec.max_tilt_deg <= limit, f"tilt {rec.max_tilt_deg:.1f} deg > {limit} deg"
    assert rec.min_clearance_m > -PENETRATION_M, f"{-rec.min_clearance_m * 1000:.1f} mm into the ground"
    ap = vehicle.autopilot
    assert ap.landed and not ap.armed and not ap.crashed and not ap.terminated
    foot, bottom = vehicle.plant.ground_clearance_m()
    assert abs(foot) < 0.002 and abs(bottom) < 0.002            # both bodies rest on the ground
    assert vehicle.counters.tick_errors == 0 and vehicle.state_is_finite()


def test_takeoff_and_land_example():
    """takeoff_and_land.py: arm, takeoff (MIS_TAKEOFF_ALT 2.5 m, the payload lifted), 10 s, land, disarmed."""
    texts = []

    async def sequence(p, vehicle):
        tel, action = p["telemetry"], p["action"]
        await _wait_position_ok(tel)
        await action.arm()
        await action.takeoff()
        await asyncio.sleep(10 / SPEED)
        state = vehicle.plant.state
        texts.append((float(state.quad_position[2]), float(state.payload_position[2])))
        await action.land()

    rec, vehicle = asyncio.run(_fly(sequence))
    _assert_safe(rec, vehicle)
    z_quad, z_payload = texts[0]
    assert z_quad == pytest.approx(-vehicle.params["MIS_TAKEOFF_ALT"], abs=0.2)
    foot_to_payload = vehicle.plant.config.ground_z_m - vehicle.plant.config.payload_bottom_m
    assert z_payload < foot_to_payload - 0.5                     # the payload was lifted off the ground
    said = [t for _, _, t in vehicle.statustexts]
    assert "Landing detected" in said and "Disarmed by landing" in said


def test_offboard_position_ned_example():
    """offboard_position_ned.py: position steps with yaw turns, back down to z = 0; then land."""
    log = {}

    async def sequence(p, vehicle):
        action, offboard = p["action"], p["offboard"]
        await action.arm()
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -5.0, 0.0))
        await asyncio.sleep(10 / SPEED)
        log["climb"] = np.array(vehicle.plant.state.quad_position)
        await offboard.set_position_ned(PositionNedYaw(5.0, 0.0, -5.0, 90.0))
        await asyncio.sleep(10 / SPEED)
        log["north"] = np.array(vehicle.plant.state.quad_position)
        await offboard.set_position_ned(PositionNedYaw(5.0, 10.0, -5.0, 90.0))
        await asyncio.sleep(15 / SPEED)
        log["east"] = np.array(vehicle.plant.state.quad_position)
        await offboard.set_position_ned(PositionNedYaw(0.0, 10.0, 0.0, 180.0))
        await asyncio.sleep(10 / SPEED)
        await offboard.stop()
        await action.land()

    rec, vehicle = asyncio.run(_fly(sequence))
    _assert_safe(rec, vehicle)
    np.testing.assert_allclose(log["climb"], [0.0, 0.0, -5.0], atol=0.3)
    np.testing.assert_allclose(log["north"], [5.0, 0.0, -5.0], atol=0.5)
    np.testing.assert_allclose(log["east"], [5.0, 10.0, -5.0], atol=0.5)
    np.testing.assert_allclose(vehicle.plant.state.quad_position[:2], [0.0, 10.0], atol=0.5)


def test_offboard_velocity_ned_example():
    """offboard_velocity_ned.py: up, north, south, west, east at 2 m/s with yaw turns, down 1 m/s; then land."""
    log = {}

    async def sequence(p, vehicle):
        tel, action, offboard = p["telemetry"], p["action"], p["offboard"]
        await _wait_position_ok(tel)
        await action.arm()
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -2.0, 0.0))
        log["up_vz"] = 0.0
        for _ in range(8):                      # the fastest climb of the 4 s (MAVSDK sleeps in wall time)
            await asyncio.sleep(0.5 / SPEED)
            log["up_vz"] = min(log["up_vz"], float(vehicle.plant.state.quad_velocity[2]))
        await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 90.0))
        await asyncio.sleep(4 / SPEED)
        log["north_v"] = np.array(vehicle.plant.state.quad_velocity)
        await offboard.set_velocity_ned(VelocityNedYaw(-2.0, 0.0, 0.0, 270.0))
        await asyncio.sleep(4 / SPEED)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, -2.0, 0.0, 90.0))
        await asyncio.sleep(4 / SPEED)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 2.0, 0.0, 90.0))
        await asyncio.sleep(4 / SPEED)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 180.0))
        await asyncio.sleep(2 / SPEED)
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 1.0, 0.0))
        await asyncio.sleep(4 / SPEED)
        await offboard.stop()
        await action.land()

    rec, vehicle = asyncio.run(_fly(sequence))
    _assert_safe(rec, vehicle)
    # the 4 s after offboard.start() are PX4's spool-up (1 s) and takeoff ramp (MPC_TKO_RAMP_T 3 s, from
    # g / MPC_Z_VEL_P_ACC downwards to the 2 m/s asked): climbing, not yet at 2 m/s when it ends
    assert -2.3 < log["up_vz"] < -0.5
    assert log["north_v"][0] == pytest.approx(2.0, abs=0.3)
    assert rec.max_altitude_m > 1.0          # the 4 s climb is mostly spool-up and ramp (before: > 5 m)


def test_offboard_velocity_body_example():
    """offboard_velocity_body.py (once: start() was DENIED, body velocities dropped to HOLD): climb, then
    forward at 5 m/s in MAV_FRAME_BODY_NED with a yaw rate, flown; then land."""
    log = {}

    async def sequence(p, vehicle):
        tel, action, offboard = p["telemetry"], p["action"], p["offboard"]
        await _wait_position_ok(tel)
        await action.arm()
        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, 0.0))
        await asyncio.sleep(6 / SPEED)
        assert vehicle.autopilot.mode == "OFFBOARD"
        r0 = np.array(vehicle.plant.state.quad_position)
        await offboard.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 30.0))
        await asyncio.sleep(5 / SPEED)
        log["mode"] = vehicle.autopilot.mode
        log["moved_m"] = float(np.hypot(*(np.array(vehicle.plant.state.quad_position) - r0)[:2]))
        await offboard.stop()
        await action.land()

    rec, vehicle = asyncio.run(_fly(sequence))
    _assert_safe(rec, vehicle)
    assert log["mode"] == "OFFBOARD"
    assert log["moved_m"] > 5.0          # about 2 m/s along a turning heading for 5 s


def test_mission_example():
    """mission.py: three waypoints at 25 m and 10 m/s, return to launch after the mission; ends landed, disarmed."""
    reached = []

    async def sequence(p, vehicle):
        tel, action, mission = p["telemetry"], p["action"], p["mission"]
        items = []
        for lat, lon in ((47.398039859999997, 8.5455725400000002), (47.398036222362471, 8.5450146439425509),
                         (47.397825620791885, 8.5450092830163271)):
            items.append(MissionItem(lat, lon, 25, 10, True, float('nan'), float('nan'),
                                     MissionItem.CameraAction.NONE, float('nan'), float('nan'), float('nan'),
                                     float('nan'), float('nan'), MissionItem.VehicleAction.NONE))
        await mission.set_return_to_launch_after_mission(True)
        await mission.upload_mission(MissionPlan(items))
        await _wait_position_ok(tel)
        await action.arm()
        await mission.start_mission()

        async def progress():
            async for prog in mission.subscribe_mission_progress():
                reached.append((prog.current, prog.total))
        task = asyncio.ensure_future(progress())
        # as the example: observe in_air, done when it lands (the RTL after the mission lands it)
        await _first(tel.subscribe_in_air(), lambda a: a, 20.0)
        await _first(tel.subscribe_in_air(), lambda a: not a, 200.0 / 5.0 + 20.0)
        task.cancel()

    rec, vehicle = asyncio.run(_fly(sequence, speed=5.0, timeout_s=120.0))
    _assert_safe(rec, vehicle)
    ap = vehicle.autopilot
    # every item, DO_CHANGE_SPEEDs and the RTL item, but the first waypoint: from the ground PX4 flies it as
    # the takeoff and reports no REACHED for it (measured, docs/sim_bridge.md "Differential tests")
    assert ap.mission.reached == list(range(1, 7))
    assert "RTL" in [m for _, m in vehicle.mode_history]
    assert reached and max(c for c, _ in reached) >= 2 and reached[-1][1] == 3   # MAVSDK saw the progress
    assert rec.max_altitude_m > 24.0
    np.testing.assert_allclose(vehicle.plant.state.quad_position[:2], [0.0, 0.0], atol=1.0)   # back home
