"""The documented ``serve`` + ``fly --arm --output setpoint`` flight of the shipped example (README.md).

Plain ``slungload serve`` (on the ground, disarmed, PX4's cascade and defaults) and ``fly
companion/data/example_schedule.toml --output setpoint --arm --land``: the companion arms, takes
off with AUTO.TAKEOFF (MIS_TAKEOFF_ALT), flies the schedule offboard, lands and waits for the
disarm. Lockstep (``sim_bridge.hitl.command.run_hitl``, vehicle time): no wall clock in the figures.
"""
import asyncio
from pathlib import Path

from sim_bridge.hitl import command as hitl_cmd

EXAMPLE = Path(__file__).resolve().parents[2] / "companion" / "data" / "example_schedule.toml"


def test_documented_serve_fly_sequence_from_the_ground_tracks_within_0_3_m():
    scenario, is_schedule = hitl_cmd.load_target(str(EXAMPLE))
    result, m = asyncio.run(hitl_cmd.run_hitl(
        scenario, output="setpoint", status=False, plots=False, is_schedule=is_schedule,
        start="ground", autopilot="px4", vehicle_params={}, arm=True, land=True))
    assert result.exit_code == 0, result.reason
    texts = [t for _, t in result.events]
    assert any(t.startswith("takeoff complete") for t in texts)
    assert any(t.startswith("landed (EXTENDED_SYS_STATE ON_GROUND) and disarmed") for t in texts)
    # measured 0.123 m max, 0.064 m RMS, swing 7.3 deg (lockstep); the acceptance bound is 0.3 m
    assert m["max_xy_error_m"] < 0.3
    assert m["rms_xy_error_m"] < 0.1
    assert m["max_swing_deg"] < 12.0
