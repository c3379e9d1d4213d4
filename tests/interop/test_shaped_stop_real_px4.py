"""Shaped stop on a real PX4 v1.17 SITL: `fly` flies the schedule that ends at 2 m/s and
3 m/s^2 against PX4 + px4-sim (tests/support/px4_sitl.py) at setpoint and attitude level, stops it shaped before LAND,
and PX4 lands and disarms. Without shaped stops that vehicle was handed back at speed (8 m/s in hitl)."""
from __future__ import annotations

import pytest

from test_real_px4_fly import PARAMS, SPEED, _fly, _start

pytestmark = [pytest.mark.real_px4, pytest.mark.xdist_group("px4_flights")]

MOVING_END = ('[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 4.0\nposition_m = [4.0, 0.0, 0.0]\n'
              'velocity_m_s = [2.0, 0.0, 0.0]\nacceleration_m_s2 = [3.0, 0.0, 0.0]\n')


@pytest.mark.parametrize("output", ["setpoint", "attitude"])
def test_schedule_ending_moving_is_stopped_on_px4(px4_sitl_factory, tmp_path, output):
    schedule = tmp_path / "moving.toml"
    schedule.write_text(MOVING_END)
    # 4 m takeoff: from PX4's default 2.5 m the attitude-level start dips to the 2 m height floor
    # (measured: "quad_height_m 2 m < 2 m at t = 1.08 s", exit 6); the stop, not the floor, is under test
    run = px4_sitl_factory(version="1.17", params={**PARAMS, "MIS_TAKEOFF_ALT": 4.0}, speed=SPEED)
    r, m = _fly(run, schedule, tmp_path / "log", "--output", output)
    assert r.returncode == 0, r.stderr[-3000:]
    assert m["stop_mode"] == "shaped" and m["stop_reason"] == "end of a schedule ending moving", m.get("stop_refused")
    assert m["stop_start_speed_m_s"] > 1.5
    assert m["handback_speed_m_s"] < 0.3, m["handback_speed_m_s"]
    assert m["handback_swing_deg"] < 5.0, m["handback_swing_deg"]
    console = run.console_text()
    assert "Disarmed by landing" in console and "Failsafe activated" not in console, console[-2000:]
    print(f"{output}: hand-back {m['handback_speed_m_s']:.3f} m/s, tilt {m['handback_tilt_deg']:.2f} deg, "
          f"swing {m['handback_swing_deg']:.2f} deg; stop {m['stop_duration_s']} s "
          f"from {m['stop_start_speed_m_s']} m/s")


def test_ctrl_c_mid_traverse_stops_shaped_on_px4(px4_sitl_factory, tmp_path):
    """A real SIGINT to `fly` mid-traverse (setpoint level, PX4 at 2x): the shaped stop is flown, then HOLD;
    exit 130 and the vehicle handed back at rest, PX4 without a failsafe."""
    import json
    import signal
    import subprocess
    import sys
    import time

    import re

    schedule = tmp_path / "traverse.toml"
    schedule.write_text('[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 8.0\n'
                        'position_m = [10.0, 0.0, 0.0]\n')
    run = _start(px4_sitl_factory, speed="2")
    log = tmp_path / "log"
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "fly", str(schedule), "--connect", run.offboard_url,
                             "--payload-link", run.payload_link_url, "--arm", "--clock", "vehicle", "--no-plots",
                             "--log", str(log), "--output", "setpoint"],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True)
    lines = []
    try:
        deadline = time.monotonic() + 300.0
        while time.monotonic() < deadline:          # the status line says where the schedule is
            line = proc.stderr.readline()
            if not line:
                break
            lines.append(line)
            # the status line comes once a wall second: at 2x real time about every 2 s of flight, so the
            # first one between 3 and 6 s (the traverse's fast middle) triggers the Ctrl-C
            t_flight = re.search(r"t=\s*([0-9.]+)s maneuver 1/1", line)
            if t_flight and 3.0 <= float(t_flight.group(1)) <= 6.0:
                break
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=120.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    err = "".join(lines) + (rest or "")
    m = json.loads((log / "metrics.json").read_text())
    assert proc.returncode == 130, err[-3000:]
    assert m["stop_mode"] == "shaped" and m["stop_reason"] == "interrupt", err[-3000:]
    assert m["stop_start_speed_m_s"] > 1.0
    assert m["handback_speed_m_s"] < 0.3, m["handback_speed_m_s"]
    assert "Failsafe activated" not in run.console_text()
    print(f"Ctrl-C on PX4: stop {m['stop_duration_s']} s from {m['stop_start_speed_m_s']} m/s, hand-back "
          f"{m['handback_speed_m_s']:.3f} m/s, swing {m['handback_swing_deg']:.2f} deg")
