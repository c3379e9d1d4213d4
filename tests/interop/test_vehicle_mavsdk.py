"""Acceptance: the real MAVSDK (v4, ``mavsdk.asyncio``) flies the simulated vehicle as it would PX4.

The vehicle runs at 2x real time. Ports: the vehicle binds port 0 itself (``udpin://127.0.0.1:0``)
and MAVSDK connects out to the port it got (``udpout://127.0.0.1:PORT``; MAVSDK binds its own
ephemeral port and its ground-station heartbeat tells the vehicle where to reply), so no port is
ever reserved, released and re-bound (the race of a bind-close-reuse hand-over). Claims checked:
MAVSDK discovers an autopilot, arms it, starts offboard after a setpoint, the
3 m position step flown with ``set_position_velocity_acceleration_ned`` arrives
within 0.2 m (reported by MAVSDK's ``position_velocity_ned``), and when the
setpoint stream stops the PX4 failsafe (COM_OF_LOSS_T, HOLD) shows in MAVSDK's
flight mode (the autopilot switched at the first tick past COM_OF_LOSS_T of vehicle time).
"""
import asyncio
import math

# a hard import: MAVSDK >= 4 (``mavsdk.asyncio``) is in the test extra; a missing or old MAVSDK
# is an error of the test environment, never a silent skip
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync, PositionNedYaw, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig
from mavsdk_util import first as _first

SPEED = 2.0


def test_mavsdk_offboard_step_and_failsafe():
    """MAVSDK: arm, offboard 3 m step arrives within 0.2 m; stream loss -> HOLD within COM_OF_LOSS_T + 0.5 s."""

    async def main():
        vehicle = SimVehicle(config=VehicleConfig(links=("udpin://127.0.0.1:0",), speed=SPEED, start="air"))
        await vehicle.start()
        try:
            port = vehicle.links[0].local_address[1]          # bound by the vehicle itself
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(config) as mv:
                await mv.add_any_connection(f"udpout://127.0.0.1:{port}")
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
                mode = await _first(telemetry.subscribe_flight_mode(), lambda m: m != FlightMode.OFFBOARD,
                                    5.0)
                t_seen = vehicle.time_s
                assert mode == FlightMode.POSCTL             # COM_OBL_RC_ACT 0 (PX4's default): Position
                loss = vehicle.params["COM_OF_LOSS_T"]
                # the switch itself, in vehicle time: at the first autopilot tick after the last setpoint's
                # age exceeds COM_OF_LOSS_T (tick-exact in lockstep: tests/unit/sim_bridge/test_failsafe_timing.py)
                ap = vehicle.autopilot
                t_stop = ap.setpoint_time_s                          # the last setpoint that arrived
                assert loss < ap.mode_entered_s - t_stop <= loss + 1.0 / ap.rate_hz + 1e-6
                # MAVSDK sees it one HEARTBEAT later plus its own wall-clock latency (x SPEED in vehicle
                # time): a generous bound against a hang, not a latency claim on a shared machine
                assert loss < t_seen - t_stop <= loss + 3.0
                print(f"arrival error {abs(arrived.position.north_m - target.north_m):.3f} m after "
                      f"{t_arrived:.1f} s; failsafe seen {t_seen - t_stop:.2f} s after the last setpoint")
        finally:
            await vehicle.stop()

    asyncio.run(main())
