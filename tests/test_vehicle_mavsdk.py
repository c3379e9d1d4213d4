"""Acceptance: the real MAVSDK (v4, ``mavsdk.asyncio``) flies the simulated vehicle as it would PX4.

The vehicle runs at 2x real time and sends to a free UDP port, as PX4 SITL sends
to 14540; MAVSDK listens there with ``udpin://0.0.0.0:PORT``. Claims checked:
MAVSDK discovers an autopilot, arms it, starts offboard after a setpoint, the
3 m position step flown with ``set_position_velocity_acceleration_ned`` arrives
within 0.2 m (reported by MAVSDK's ``position_velocity_ned``), and when the
setpoint stream stops the PX4 failsafe (COM_OF_LOSS_T, HOLD) shows in MAVSDK's
flight mode within COM_OF_LOSS_T + 0.5 s of vehicle time.
"""
import asyncio
import math

# a hard import: MAVSDK >= 4 (``mavsdk.asyncio``) is in the test extra; a missing or old MAVSDK
# is an error of the test environment, never a silent skip
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from sim_bridge.vehicle import SimVehicle, VehicleConfig

SPEED = 2.0


async def _first(gen, predicate, timeout_s):
    async def inner():
        async for item in gen:
            if predicate(item):
                return item
    try:
        return await asyncio.wait_for(inner(), timeout_s)
    finally:
        await gen.aclose()


def test_mavsdk_offboard_step_and_failsafe(udp_port):
    """MAVSDK: arm, offboard 3 m step arrives within 0.2 m; stream loss -> HOLD within COM_OF_LOSS_T + 0.5 s."""
    port = udp_port.port

    async def main():
        vehicle = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{port}",), speed=SPEED, start="air"))
        await vehicle.start()
        try:
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(config) as mv:
                udp_port.release()                            # handed over: MAVSDK binds it now
                await mv.add_any_connection(f"udpin://0.0.0.0:{port}")
                drone = await mv.first_autopilot(timeout_s=10.0)
                assert drone is not None, "MAVSDK found no autopilot"
                action, offboard, telemetry = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
                await action.arm()
                start = await _first(telemetry.subscribe_position_velocity_ned(),
                                     lambda pv: math.isfinite(pv.position.north_m), 10.0)
                p0 = start.position
                here = PositionNedYaw(p0.north_m, p0.east_m, p0.down_m, 0.0)
                still, no_acc = VelocityNedYaw(0.0, 0.0, 0.0, 0.0), AccelerationNed(0.0, 0.0, 0.0)
                await offboard.set_position_velocity_acceleration_ned(here, still, no_acc)
                await asyncio.sleep(0.3 / SPEED + 0.1)      # let MAVSDK's 20 Hz stream establish (>= 2 Hz)
                await offboard.start()
                mode = await _first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5.0)
                assert mode == FlightMode.OFFBOARD
                target = PositionNedYaw(p0.north_m + 3.0, p0.east_m, p0.down_m, 0.0)
                await offboard.set_position_velocity_acceleration_ned(target, still, no_acc)
                t_cmd = vehicle.time_s
                arrived = await _first(
                    telemetry.subscribe_position_velocity_ned(),
                    lambda pv: (abs(pv.position.north_m - target.north_m) < 0.2
                                and abs(pv.position.east_m - target.east_m) < 0.2
                                and abs(pv.position.down_m - target.down_m) < 0.2
                                and math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s) < 0.1),
                    30.0 / SPEED + 5.0)
                t_arrived = vehicle.time_s - t_cmd
                assert abs(arrived.position.north_m - (p0.north_m + 3.0)) < 0.2
                assert t_arrived < 15.0
                # stop streaming (as if the companion died): the offboard plugin goes away
                offboard._plugin.destroy()
                t_stop = vehicle.autopilot.setpoint_time_s
                mode = await _first(telemetry.subscribe_flight_mode(), lambda m: m != FlightMode.OFFBOARD,
                                    5.0)
                t_seen = vehicle.time_s
                assert mode == FlightMode.HOLD
                loss = vehicle.params["COM_OF_LOSS_T"]
                assert t_seen - t_stop <= loss + 0.5
                assert t_seen - t_stop >= loss - 0.1
                print(f"arrival error {abs(arrived.position.north_m - target.north_m):.3f} m after "
                      f"{t_arrived:.1f} s; failsafe seen {t_seen - t_stop:.2f} s after the last setpoint")
        finally:
            await vehicle.stop()

    asyncio.run(main())
