"""Shaped stop on a real PX4 v1.17 SITL: `fly` flies the schedule that ends at 2 m/s and
3 m/s^2 against PX4 + px4-sim (tests/support/px4_sitl.py) at setpoint and attitude level, stops it shaped before LAND,
and PX4 lands and disarms. Without shaped stops that vehicle was handed back at speed (8 m/s in hitl). A real SIGINT
mid-traverse at both levels: the shaped stop, then HOLD, and what is left swinging in HOLD from px4-sim's truth."""
from __future__ import annotations

import pytest

from real_px4_flight import PARAMS, SPEED, fly as _fly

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
    assert m["stop_shaper"] == "zvd" and m["stop_start_speed_m_s"] > 1.5       # the ZV schedule's stop: its ZVD
    assert m["handback_speed_m_s"] < 0.3, m["handback_speed_m_s"]
    # the swing at the hand-back instant, so its phase: the ZVD stop is 0.9 s longer than the ZV and hands back nearer
    # a peak (measured at setpoint level: ZV 0.8, 3.7, 2.6 deg; ZVD 4.4, 5.2, 5.3, 5.1, 5.0 deg), while the largest true
    # swing in the 8 s after a hand-back to HOLD is the same for both (ZV 5.0, 5.3; ZVD 5.2, 5.0 deg; px4-sim's truth)
    assert m["handback_swing_deg"] < 6.5, m["handback_swing_deg"]
    console = run.console_text()
    assert "Disarmed by landing" in console and "Failsafe activated" not in console, console[-2000:]
    print(f"{output}: hand-back {m['handback_speed_m_s']:.3f} m/s, tilt {m['handback_tilt_deg']:.2f} deg, "
          f"swing {m['handback_swing_deg']:.2f} deg; stop {m['stop_duration_s']} s "
          f"from {m['stop_start_speed_m_s']} m/s")


#: the largest true swing in the 8 s after the hand-back to HOLD, measured on real PX4 v1.17 at 2x with this traverse
#: and a SIGINT 3-6 s in (docs/shaping_trajectory.md, "On real PX4"): ZV stops (before robust_stop_shaper) 4.6, 7.0, 4.5
#: deg at setpoint level and 5.6, 6.5, 8.3 at attitude level; ZVD stops 1.9, 2.0, 3.1, 1.9 and 2.8-6.6 deg (7 runs,
#: mean 4.7). At setpoint level the bound sits between the two; at attitude level they overlap (Controller C's return to
#: the rest point after the stop sets the residual there) and the bound only guards against a regression: about a
#: third of PX4's HOLD from the same moment (21.8-24.7 deg a second after the vehicle is down to 0.3 m/s).
RESIDUAL_BOUND_DEG = {"setpoint": 4.0, "attitude": 7.5}


def _true_swing_after_handback(run, log, window_s: float = 8.0) -> float:
    """The largest swing [deg] in px4-sim's truth (swing_angle_deg) over ``window_s`` of vehicle time after fly's last
    row (the hand-back to HOLD); history.csv's vehicle_t_s is PX4's time, the truth's t_s px4-sim's (lockstep)."""
    import numpy as np

    import time

    h = np.genfromtxt(log / "history.csv", delimiter=",", names=True)
    t_hb = float(h["vehicle_t_s"][-1])
    deadline = time.monotonic() + 90.0             # PX4 holds on meanwhile; px4-sim flushes its truth every second
    while True:
        d = np.genfromtxt(run.truth_path, delimiter=",", names=True)
        if float(d["t_s"][-1]) >= t_hb + window_s or time.monotonic() > deadline:
            break
        time.sleep(1.0)
    assert float(d["t_s"][-1]) >= t_hb + window_s, (float(d["t_s"][-1]), t_hb)      # the truth covers the window
    win = (d["t_s"] >= t_hb) & (d["t_s"] <= t_hb + window_s)
    return float(np.max(d["swing_angle_deg"][win]))


@pytest.mark.parametrize("output", ["setpoint", "attitude"])
def test_ctrl_c_mid_traverse_stops_shaped_on_px4(px4_sitl_factory, tmp_path, output):
    """A real SIGINT to `fly` mid-traverse (PX4 at 2x): the shaped stop is flown (the ZV schedule's stop as the ZVD of
    the same mode, companion.shaped_stop.robust_stop_shaper), then HOLD; exit 130, the vehicle handed back at rest, PX4
    without a failsafe, and what is left swinging in PX4's HOLD (px4-sim's truth) below the bound between the ZV and
    the ZVD stops' measured residuals (RESIDUAL_BOUND_DEG)."""
    import json
    import signal
    import subprocess
    import sys
    import time

    import re

    schedule = tmp_path / "traverse.toml"
    schedule.write_text('[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 8.0\n'
                        'position_m = [10.0, 0.0, 0.0]\n')
    # 4 m takeoff as above: the attitude-level start must not dip to the 2 m floor
    run = px4_sitl_factory(version="1.17", params={**PARAMS, "MIS_TAKEOFF_ALT": 4.0}, speed="2")
    log = tmp_path / "log"
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "fly", str(schedule), "--connect", run.offboard_url,
                             "--payload-link", run.payload_link_url, "--arm", "--clock", "vehicle", "--no-plots",
                             "--log", str(log), "--output", output],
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
    assert m["stop_shaper"] == "zvd", m["stop_shaper"]
    assert m["stop_start_speed_m_s"] > 1.0
    assert m["handback_speed_m_s"] < 0.3, m["handback_speed_m_s"]
    assert "Failsafe activated" not in run.console_text()
    residual = _true_swing_after_handback(run, log)
    print(f"Ctrl-C on PX4 ({output}): stop {m['stop_duration_s']} s from {m['stop_start_speed_m_s']} m/s, hand-back "
          f"{m['handback_speed_m_s']:.3f} m/s, swing {m['handback_swing_deg']:.2f} deg; true swing in HOLD's first 8 s "
          f"{residual:.2f} deg")
    assert residual < RESIDUAL_BOUND_DEG[output], residual


#: a 14 m ZV traverse in 8 s whose swing passes 5 deg about 1.5 s in on PX4 (measured 5.03-5.13 deg at t = 1.52-1.73 s,
#: setpoint and attitude level): an envelope breach while the vehicle is controllable
BREACH = ('[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 8.0\nposition_m = [14.0, 0.0, 0.0]\n'
          '[limits]\nmax_swing_deg = 5.0\non_breach = "STOP"\n')


def test_envelope_breach_is_stopped_shaped_on_px4(px4_sitl_factory, tmp_path):
    """on_breach = "STOP" on real PX4 at both output levels, one boot as a user would fly it (the second flight
    starts from the HOLD the first handed back to): the swing limit breached mid-traverse, the shaped stop flown
    from the measured state, then HOLD; exit 6 naming the breach and the stop, handed back at rest; PX4 raised no
    failsafe. (The breach does not land: the vehicle is handed back to HOLD, as PX4's own geofence HOLD.)"""
    schedule = tmp_path / "breach.toml"
    schedule.write_text(BREACH)
    run = px4_sitl_factory(version="1.17", params={**PARAMS, "MIS_TAKEOFF_ALT": 4.0}, speed=SPEED)
    for output in ("setpoint", "attitude"):
        r, m = _fly(run, schedule, tmp_path / f"log-{output}", "--output", output)
        assert r.returncode == 6, r.stderr[-3000:]
        assert m["exit_reason"].startswith("envelope: swing_deg ") and "shaped stop flown" in m["exit_reason"], m
        assert m["stop_mode"] == "shaped" and m["stop_reason"] == "breach", m.get("stop_refused")
        assert m["handback_speed_m_s"] < 0.3, m["handback_speed_m_s"]
        assert m["handback_swing_deg"] < 6.5, m["handback_swing_deg"]
        print(f"{output}: {m['exit_reason']}; hand-back {m['handback_speed_m_s']:.3f} m/s, "
              f"swing {m['handback_swing_deg']:.2f} deg; stop {m['stop_duration_s']} s, {m.get('stop_distance_m')} m")
    console = run.console_text()
    assert "Failsafe activated" not in console, console[-2000:]
