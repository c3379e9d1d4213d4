"""px4-sim's contracts checked against the real PX4 SITL binary (tests/support/px4_sitl.py: PX4 v1.17 in lockstep).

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


def test_px4_boots_ready_with_every_exported_parameter_known_and_no_stale_sensor(px4_sitl_module):
    """PX4 reaches "Ready for takeoff!" on px4-sim; every parameter --export-params wrote exists in PX4 and holds
    the exported value; PX4 reports no parameter missing and no sensor failure. (Read-only: the module's PX4.)"""
    run = px4_sitl_module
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
    from sim_bridge.px4_sim.params_file import hover_output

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
    # PX4 connected once and never came back mid-flight; whether px4-sim saw PX4's disconnect before its own
    # SIGINT depends on which of the two stop() signals is handled first (fresh-clone CI: 0 once, 1 before)
    assert c["lockstep_timeouts"] == 0 and c["future_actuator_times"] == 0, c
    assert c["connections"] == 1 and c["disconnects"] <= 1, c
    # every sample answered; at most the one in flight when px4-sim was stopped is not
    assert c["lockstep_steps"] > 5000
    assert c["sensor_messages"] - (c["lockstep_steps"] + c["free_run_steps"]) in (0, 1)


def _camera_minus_px4_clock_s(run, listen_s: float = 2.0) -> float:
    """Median over ``listen_s`` of wall seconds of (LANDING_TARGET time_usec from px4-sim's payload link) minus
    (PX4's own clock: time_boot_ms of the ATTITUDE PX4 sent on its offboard link last before it), in seconds."""
    import statistics
    import time

    from pymavlink import mavutil
    port = int(run.payload_link_url.rsplit(":", 1)[1])
    cam = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    px4 = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + run.instance}", source_system=255)
    diffs, px4_s = [], None
    try:
        end = time.monotonic() + listen_s
        while time.monotonic() < end:
            m = px4.recv_match(type="ATTITUDE", blocking=False)
            if m is not None:
                px4_s = m.time_boot_ms * 1e-3
            c = cam.recv_match(type="LANDING_TARGET", blocking=False)
            if c is not None and px4_s is not None:
                diffs.append(c.time_usec * 1e-6 - px4_s)
            if m is None and c is None:
                time.sleep(0.001)
    finally:
        cam.close()
        px4.close()
    assert len(diffs) > 10, f"{len(diffs)} camera frames with PX4 time beside them"
    return statistics.median(diffs)


@pytest.mark.parametrize("version", ["1.17", "1.13", "1.13-nolockstep"])
def test_each_px4_build_boots_ready_with_its_parameters_and_the_camera_in_its_clock(px4_sitl_factory, version):
    """v1.17 and v1.13.3 (lockstep and without): PX4 is ready on px4-sim; every parameter exported for that
    version exists in PX4 with its value; the payload camera is stamped in PX4's clock: within 0.1 s of the
    time_boot_ms of PX4's ATTITUDE received just before it -- without lockstep from px4-sim's estimate of PX4's
    clock (before, px4-sim stepped ahead of a real-time PX4 and the two clocks ran seconds apart)."""
    run = px4_sitl_factory(version=version)
    # v1.17 started without CAP_SYS_NICE (the runner): no SCHED_FIFO thread preempts the companion beside it;
    # the v1.13.3 builds keep their real-time threads (the runner's realtime_threads: why)
    from sim_bridge.px4_sim.sitl_runner import thread_policies
    policies = thread_policies(run.px4.pid)
    if version.startswith("1.13"):
        assert policies.get("SCHED_FIFO", 0) > 10, policies
    else:
        assert policies and set(policies) == {"SCHED_OTHER"}, policies
    for name, value in (_exported(run) if version != "1.17" else {}).items():   # 1.17: the first test's
        got = run.param(name)
        assert got is not None and float(got) == pytest.approx(float(value), rel=1e-3, abs=1e-3), name
    assert abs(_camera_minus_px4_clock_s(run)) < 0.1
    if version == "1.13-nolockstep":
        assert abs(_camera_minus_px4_clock_s(run)) < 0.1              # and stays there in real time
        assert "real time (PX4 without lockstep)" in run.px4_sim_text()
