"""Shaped stops in `fly` and `hitl` (companion/mavlink/flight_stop.py) on serve's emulated PX4: the end of a
schedule that ends moving, Ctrl-C (a second one holds at once), an envelope breach with on_breach = "STOP", a
refused replan; each brings the vehicle to rest before HOLD instead of handing it back at speed."""
from __future__ import annotations

import asyncio
import json
import signal
import sys
import types

import numpy as np
import pytest

# real-time flights: on the worker that flies PX4 (one heavy flight at a time; a starved companion saw a
# 0.4 s telemetry gap, exit 6, in a loaded .ci/run)
pytestmark = pytest.mark.xdist_group("px4_flights")

from fly_process import read_until, start_vehicle  # noqa: E402  (the fly-process harness)

MOVING_END = ('[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 4.0\nposition_m = [4.0, 0.0, 0.0]\n'
              'velocity_m_s = [2.0, 0.0, 0.0]\nacceleration_m_s2 = [3.0, 0.0, 0.0]\n')
TRAVERSE = '[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 8.0\nposition_m = [14.0, 0.0, 0.0]\n'
#: fly runs in real time against serve: a gentler traverse (peak 2.4 m/s) that PX4's cascade tracks at setpoint level
FLY_TRAVERSE = '[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 8.0\nposition_m = [10.0, 0.0, 0.0]\n'


def _hitl(tmp_path, text: str, output: str, name: str):
    from companion.cli import main

    f = tmp_path / f"{name}.toml"
    f.write_text(text)
    out = tmp_path / f"o-{name}-{output}"
    rc = main(["hitl", str(f), "--out", str(out), "--quiet", "--no-plots", "--no-compare", "--output", output])
    return rc, json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("output", ["setpoint", "attitude", "actuator"])
def test_schedule_ending_moving_is_stopped_before_hold(tmp_path, output):
    """The flight that ends at 2 m/s and 3 m/s^2 (once handed back at 8 m/s): now the shaped stop brings it to
    rest first at every output level; hand-back speed, tilt and swing are near zero and the run is stable."""
    rc, m = _hitl(tmp_path, MOVING_END, output, "moving")
    assert rc == 0 and m["exit_code"] == 0, m.get("exit_reason")
    assert m["stop_mode"] == "shaped" and m["stop_reason"] == "end of a schedule ending moving"
    assert m["stop_shaper"] == "zvd" and m["stop_start_speed_m_s"] > 1.5    # the ZV schedule's robust stop
    # shaped for the swing mode of the loop that flies it: Controller C's closed loop (1.969 s) where the companion
    # closes it, the pendulum's 2.056 s (eq. (3.20)) where PX4's cascade does
    assert m["stop_period_s"] == pytest.approx(2.056 if output == "setpoint" else 1.969, abs=0.002)
    assert m["handback_speed_m_s"] < 0.2 and m["handback_tilt_deg"] < 3.0 and m["handback_swing_deg"] < 3.0
    assert m["stable"] is True


@pytest.mark.slow
def test_breach_stop_brings_the_vehicle_to_rest(tmp_path):
    """on_breach = "STOP": a swing limit of 8 deg breached mid-traverse (a swing, the vehicle controllable) stops
    shaped, then HOLD; exit 6 with the breach named, handed back at rest."""
    text = TRAVERSE + '[limits]\nmax_swing_deg = 8.0\non_breach = "STOP"\n'
    rc, m = _hitl(tmp_path, text, "actuator", "breach")
    assert rc == 6 and "swing_deg" in m["exit_reason"] and "shaped stop flown" in m["exit_reason"]
    assert m["stop_mode"] == "shaped" and m["stop_reason"] == "breach"
    assert m["handback_speed_m_s"] < 0.3, m["handback_speed_m_s"]


def _fly_with_sigints(run_dir, n_sigints: int, output: str):
    from ports import bound_port
    import os

    async def main():
        sched = run_dir / "traverse.toml"
        sched.write_text(FLY_TRAVERSE)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect", "udpin://127.0.0.1:0",
            "--output", output, "--log", str(run_dir / "log"), "--no-plots", "--hold-s", "1.0",
            stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, env=env)
        lines: list[str] = []
        assert await read_until(proc, "[local ", lines, 30.0), "".join(lines)
        vehicle = await start_vehicle(bound_port(lines[-1]))
        try:
            assert await read_until(proc, "OFFBOARD", lines, 30.0), "".join(lines)
            for _ in range(6000):                    # mid-traverse, by the vehicle's state (not the wall clock)
                if float(vehicle.plant.state.quad_position[0]) > 3.0:
                    break
                await asyncio.sleep(0.01)
            speed = float(np.hypot(*vehicle.plant.state.quad_velocity[:2]))
            for _ in range(n_sigints):
                proc.send_signal(signal.SIGINT)
                await asyncio.sleep(0.2)
            rc = await asyncio.wait_for(proc.wait(), 60.0)
            rest = (await proc.stderr.read()).decode(errors="replace")
            mode = vehicle.autopilot.mode
        finally:
            if proc.returncode is None:
                proc.kill()
            await vehicle.stop()
        return rc, speed, mode, "".join(lines) + rest
    rc, speed, mode, err = asyncio.run(main())
    return rc, speed, mode, json.loads((run_dir / "log" / "metrics.json").read_text()), err


@pytest.mark.slow
@pytest.mark.parametrize("output", ["setpoint", "motors"])
def test_ctrl_c_stops_shaped_then_holds(run_dir, output):
    """A first Ctrl-C mid-traverse (> 1.5 m/s): the shaped stop is flown, then HOLD; exit 130 (interrupted), handed
    back at rest with little swing, short of the traverse's end."""
    rc, speed, mode, m, err = _fly_with_sigints(run_dir, 1, output)
    assert rc == 130, err
    assert speed > 1.5 and mode == "HOLD"
    assert m["stop_mode"] == "shaped" and m["stop_reason"] == "interrupt", err
    # PX4's cascade (setpoint) does not damp the swing the stop leaves; Controller C (motors) does
    swing_bound = 8.0 if output == "setpoint" else 4.0
    assert m["handback_speed_m_s"] < 0.3 and m["handback_swing_deg"] < swing_bound, (m["handback_speed_m_s"],
                                                                                      m["handback_swing_deg"])
    assert "shaped stop flown" in m["exit_reason"]


@pytest.mark.slow
def test_second_ctrl_c_holds_at_once(run_dir):
    """Two Ctrl-C 0.2 s apart: the second one holds where the vehicle is, at once (handed back still moving)."""
    rc, speed, mode, m, err = _fly_with_sigints(run_dir, 2, "motors")
    assert rc == 130, err
    assert "position held" in m["exit_reason"] and mode == "HOLD"
    assert m["handback_speed_m_s"] > 0.5                 # no time to stop: HOLD brakes it from here


def test_refused_replan_and_refused_stop_logic():
    """The stop paths without a vehicle: a replan refusal asks for a stop that ends with exit 5 once at rest; a stop
    the gates refuse holds at once; a breach of an uncontrollable limit (tilt) is not stopped shaped."""
    from companion.envelope import Breach, Envelope
    from companion.mavlink.flight_stop import FlightStopper
    from companion.params import VehicleParams
    from companion.schedule import ManeuverScheduler, Schedule

    v = VehicleParams.from_toml(None)
    sched = Schedule.from_dict({"shaper": {"kind": "zv"}, "maneuver": [
        {"start_s": 0.0, "duration_s": 8.0, "position_m": [14.0, 0.0, 0.0]}]})
    aborted = []
    f = types.SimpleNamespace(
        config=types.SimpleNamespace(vehicle=v, shaped_stop=True, hold_s=1.0, check_start_velocity_m_s=None,
                                     plan_from_measured_acceleration=False),
        scheduler=ManeuverScheduler(sched, period_s=v.swing_period_s, g=v.gravity_m_s2), t_flight0=0.0,
        abort_cause=None, frozen=False, sched_out=None, start_position=np.array([0.0, 0.0, -10.0]), end_s=10.0,
        guard=types.SimpleNamespace(envelope=Envelope.from_vehicle(v)), phase="fly",
        event=lambda text: None, abort=lambda code, reason: aborted.append((code, reason)))
    f.scheduler.start(f.start_position)
    tel = types.SimpleNamespace(position=np.array([5.0, 0.0, -10.0]), velocity=np.array([3.0, 0.0, 0.0]))
    s = FlightStopper(f)
    assert s.request(5, "replan refused", "replan")
    s.tick(4.0, tel)
    assert s.active and s.plan.start_speed_m_s == pytest.approx(3.0) and not aborted
    ref, smp, _ = s.reference(4.0, 0.0)
    np.testing.assert_allclose(smp.velocity, [3.0, 0.0, 0.0], atol=1e-9)
    s.tick(s.plan.end_s + 0.5, tel)
    assert not aborted                        # held at rest SETTLE_S before the hand-back
    s.tick(s.plan.end_s + 1.01, tel)
    assert aborted == [(5, "replan refused")]
    # uncontrollable breach: no shaped stop
    s2 = FlightStopper(f)
    assert not s2.on_breach(Breach("tilt_deg", 50.0, 45.0, 1.0, "deg"))
    # the gates refuse every stop (a 6 m fence at 5 m, moving out at 3 m/s): hold at once with the reason
    f.guard.envelope = Envelope.from_vehicle(v).tightened({"max_distance_from_start_m": 6.0})
    aborted.clear()
    s3 = FlightStopper(f)
    s3.asynchronous = False                   # plan in this thread (the flight's loop plans in a worker thread)
    assert s3.request(130, "interrupted", "interrupt")
    s3.tick(4.0, tel)
    assert not s3.active and aborted and aborted[0][0] == 130 and "shaped stop refused" in aborted[0][1]


def test_stop_hold_flag_brings_back_the_check_that_refuses_a_schedule_ending_moving(tmp_path):
    """`hitl --stop hold` (FlightConfig.shaped_stop = False): no stop follows, so the pre-flight check refuses a
    schedule ending moving as before shaped stops (exit 2 BAD_INPUT, nothing flown, the maneuver named)."""
    from companion.cli import main

    f = tmp_path / "moving.toml"
    f.write_text(MOVING_END)
    out = tmp_path / "o-hold"
    rc = main(["hitl", str(f), "--out", str(out), "--quiet", "--no-plots", "--no-compare", "--stop", "hold"])
    m = json.loads((out / "metrics.json").read_text())
    assert rc == 2 and m["exit_code"] == 2
    assert "maneuver 1 (the last) ends moving" in m["exit_reason"] and "nothing flown" in m["exit_reason"]
    assert m["stop_mode"] is None
