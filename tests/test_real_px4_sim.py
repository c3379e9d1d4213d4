"""px4-sim's contracts checked against the real PX4 SITL binary (tests/px4_sitl.py: PX4 v1.17 in lockstep).

What PX4 itself says is the judge: its console, its parameter shell (``bin/px4-param``), its uORB
topics (``bin/px4-listener``) and MAVLink clients nobody here wrote.
"""
from __future__ import annotations

import re

import pytest

pytestmark = pytest.mark.real_px4


def _exported(run) -> dict[str, str]:
    rows = {}
    for line in run.params_path.read_text().splitlines():
        if not line.startswith("#"):
            _, _, name, value, _ = line.split("\t")
            rows[name] = value
    return rows


def test_px4_boots_ready_with_every_exported_parameter_known_and_no_stale_sensor(px4_sitl):
    """PX4 reaches "Ready for takeoff!" on px4-sim; every parameter --export-params wrote exists in PX4 and holds
    the exported value; PX4 reports no parameter missing and no sensor failure."""
    run = px4_sitl
    console = run.console_text()
    assert "Simulator connected on TCP port" in console and "Ready for takeoff!" in console
    exported = _exported(run)
    assert exported, "nothing exported"
    missing = [n for n in exported if re.search(rf"Parameter {n} not found", console)]
    assert not missing, f"PX4 has no {missing}"
    for name, value in exported.items():
        got = run.param(name)
        assert got is not None, f"{name}: PX4 shows no such parameter"
        assert float(got) == pytest.approx(float(value), rel=1e-3, abs=1e-3), name
    assert "STALE" not in console and "failed" not in console.lower().replace("failed (22)", "")


def _hover_controls(run, samples: int = 5) -> list[float]:
    """Mean of PX4's actuator_outputs_sim outputs 0..3 over ``samples`` listener reads (what px4-sim receives)."""
    import time
    values = []
    for _ in range(samples):
        out = run.shell("listener", "actuator_outputs_sim", "-n", "1").stdout
        m = re.search(r"output: \[([^\]]*)\]", out)
        assert m, out
        values.append([float(v) for v in m.group(1).split(",")[:4]])
        time.sleep(0.2)
    return [sum(v[i] for v in values) / len(values) for i in range(4)]


def _summary_counters(run) -> dict:
    """px4-sim's final counters (its summary line on SIGINT)."""
    import ast
    line = next(x for x in run.px4_sim_text().splitlines() if " simulated in " in x)
    return ast.literal_eval(line.split("; ")[1])


def test_no_noise_hover_output_and_lockstep_against_the_binary(px4_sitl_factory):
    """--no-noise: PX4 never flags a sensor STALE (the dither); PX4 hovers the slung load at px4-sim's predicted
    output u_h on all four motors; every HIL_SENSOR after PX4's first answer was answered in lockstep."""
    import asyncio

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import LandedState, TelemetryAsync
    from mavsdk_util import first

    from companion.params import VehicleParams
    from sim_bridge.px4_sim_params import hover_output

    run = px4_sitl_factory(px4_sim_args=("--no-noise",))
    got = {}

    async def fly():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mv:
            await mv.add_any_connection(run.mavsdk_url)
            drone = await mv.first_autopilot(timeout_s=30.0)
            action, tel = ActionAsync(drone), TelemetryAsync(drone)
            await first(tel.subscribe_health(), lambda h: h.is_armable, 120.0)
            await action.arm()
            await action.takeoff()
            await first(tel.subscribe_position_velocity_ned(),
                        lambda pv: pv.position.down_m < -2.2 and abs(pv.velocity.down_m_s) < 0.05, 120.0)
            await asyncio.sleep(3.0)                    # the payload's swing from the climb settles
            got["u"] = await asyncio.get_running_loop().run_in_executor(None, _hover_controls, run)
            await action.land()
            await first(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 120.0)
            await first(tel.subscribe_armed(), lambda a: not a, 120.0)

    asyncio.run(fly())
    u_h = hover_output(VehicleParams.from_toml())
    assert got["u"] == pytest.approx([u_h] * 4, abs=0.01), f"hover outputs {got['u']} vs predicted {u_h:.3f}"
    console = run.console_text()
    assert "STALE" not in console and "Disarmed by landing" in console
    run.stop()
    c = _summary_counters(run)
    assert c["lockstep_timeouts"] == 0 and c["future_actuator_times"] == 0 and c["disconnects"] == 1
    assert c["lockstep_steps"] > 5000 and c["sensor_messages"] == c["lockstep_steps"] + c["free_run_steps"]
