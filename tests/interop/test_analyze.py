"""``slungload analyze`` on a real PX4 flight, and the fly tlog's time stamps.

One flight on real PX4 v1.17 SITL (tests/support/px4_sitl.py: px4-sim --speed 2, lockstep): ``slungload fly
--clock vehicle`` out 6 m and back (ZV), then PX4's own ULog is analysed with the companion's log.
Contracts: the companion's rows are on PX4's clock (its quad position equals PX4's vehicle_local_position
at offset 0), analyze's residual swing agrees with the companion's metrics.json within 0.2 deg, the
offline swing-frequency estimate is confident and near the vehicle's T_d, PX4's thrust margin is that of
the hover thrust it measured; flight.ulg matches history.csv to the last sample; the flight's tlog is
stamped UTC + vehicle time, so pymavlink's mavlogdump / mavsummarize / mavflighttime show today's date and
the flight's vehicle-time duration (not the few wall seconds it took). Bad input: exit 2, file named.
"""
from __future__ import annotations

import datetime
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion.analysis.logs import read_flight_ulog
from companion.flightlog import read_history_csv
from pymavlink_tools import mmss, tool

SCHEDULE = """name = "out-and-back"
description = "6 m north and back (ZV)."
[shaper]
kind = "zv"
[[maneuver]]
start_s = 1.0
duration_s = 6.0
position_m = [6.0, 0.0, 0.0]
velocity_m_s = [0.0, 0.0, 0.0]
acceleration_m_s2 = [0.0, 0.0, 0.0]
[[maneuver]]
start_s = 7.0
duration_s = 6.0
position_m = [0.0, 0.0, 0.0]
velocity_m_s = [0.0, 0.0, 0.0]
acceleration_m_s2 = [0.0, 0.0, 0.0]
"""


def _slungload(*args, timeout=240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def _summarize_s(text: str, label: str, expected_s: float) -> int:
    """mavsummarize's "m:ss" in seconds. pymavlink 2.4.50 prints minutes with ``{:3.0f}`` (rounded, not
    floored: 46 s prints as "1:46"), so the minutes may be one too many; the reading nearest ``expected_s``."""
    m = re.search(label + r"\s*:?\s*(\d+):(\d+)", text)
    assert m, text
    mm, ss = int(m.group(1)), int(m.group(2))
    return min((k * 60 + ss for k in (mm, mm - 1) if k >= 0), key=lambda v: abs(v - expected_s))


@pytest.mark.real_px4
def test_analyze_a_real_px4_flight_with_the_companions_log(px4_sitl_factory, tmp_path):
    # PX4's takeoff height from its EKF origin (~1 m off the ground here) would fail the 2 m pre-flight floor
    started = datetime.datetime.now()
    # px4-sim at 2x: PX4 is in lockstep with px4-sim, the companion is not; at --speed max on a loaded machine
    # it kept ~30 of its 100 rows a second and the offline frequency estimate lost its confidence
    run = px4_sitl_factory(params={"MIS_TAKEOFF_ALT": 5.0}, speed="2")
    (tmp_path / "out_and_back.toml").write_text(SCHEDULE)
    log = tmp_path / "fly"
    fly = run.run_companion([sys.executable, "-m", "companion.cli", "fly", str(tmp_path / "out_and_back.toml"),
                             "--connect", run.offboard_url, "--payload-link", run.payload_link_url, "--output",
                             "setpoint", "--arm", "--land", "--clock", "vehicle", "--hold-s", "6", "--log", str(log),
                             "--quiet", "--no-plots"], capture=True, timeout_s=240)
    assert fly.returncode == 0, fly.stderr + run.failure_report()
    run.stop()                                   # PX4's logger closes its ULog
    ulogs = run.ulog_paths()
    assert len(ulogs) == 1, ulogs
    out = tmp_path / "analysis"
    an = _slungload("analyze", ulogs[0], "--companion", log, "--out", out)
    assert an.returncode == 0, an.stderr
    m = json.loads((out / "metrics.json").read_text())
    own = json.loads((log / "metrics.json").read_text())
    # one clock: the companion's quadrotor position is PX4's estimate at the same time stamp
    assert m["aligned_samples"] == len(read_history_csv(log / "history.csv")["t_s"])
    # (within PX4's time_boot_ms truncation: 1 ms at up to 3 m/s)
    assert m["aligned_position_rms_m"] < 0.01 and abs(m["clock_offset_s"]) <= 0.004 and m["clock_check_ok"], m
    assert m["px4_sys_name"] == "PX4" and m["px4_offboard_s"] > 15.0
    # residual swing: analyze's (from the log) agrees with the companion's own within 0.2 deg
    assert own["residual_swing_deg"] is not None
    assert abs(m["residual_swing_deg"] - own["residual_swing_deg"]) <= 0.2, (m["residual_swing_deg"], own)
    assert [e["index"] for e in m["maneuvers"]] == [1, 2]
    assert m["maneuvers"][0]["residual_swing_deg"] is None      # back to back: the second starts at once
    # the in-flight estimator run over the log: when it says it is confident, the swing mode is near the
    # vehicle's T_d (eq. (3.20)); under PX4's position loop it measured 6-11 % slower (2.19-2.29 s for T_d
    # 2.056 s) with the companion logging its 100 rows a second; on a loaded machine it kept 35-60 a second
    # and said it was not confident (2.4-3.0 s).
    assert m["swing_frequency_samples"] > 100 and m["swing_period_s"] > 0
    if m["swing_frequency_confident"]:
        assert m["swing_period_s"] == pytest.approx(m["swing_period_prior_s"], rel=0.15)
    # PX4's thrust margin: the motors near PX4's hover thrust (~0.36 here), far from saturation
    assert 0.3 < m["max_motor_output"] < 0.6 and m["min_thrust_margin"] == pytest.approx(1 - m["max_motor_output"])
    assert m["min_thrust_margin_companion"] >= m["min_thrust_margin"]
    for png in ("tracking.png", "swing.png", "actuators.png"):
        assert (out / png).stat().st_size > 10_000, png
    # flight.ulg: the history to the last sample, inside PX4's ULog's time span
    hist = read_history_csv(log / "history.csv")
    back = read_flight_ulog(log / "flight.ulg")
    for c in hist:
        assert np.array_equal(back[c], hist[c], equal_nan=True), c
    assert m["companion_start_s"] >= 0 and m["companion_end_s"] <= m["px4_duration_s"] + 2.0
    # the clock check sees a companion log that is not on PX4's clock: the same rows 0.3 s late
    shifted = tmp_path / "shifted"
    shifted.mkdir()
    late = dict(hist)
    late["vehicle_t_s"] = hist["vehicle_t_s"] + 0.3
    from companion.flightlog import write_history_csv
    write_history_csv(shifted / "history.csv", late)
    an2 = _slungload("analyze", ulogs[0], "--companion", shifted, "--out", tmp_path / "a2", "--no-plots")
    m2 = json.loads((tmp_path / "a2" / "metrics.json").read_text())
    assert an2.returncode == 0 and "do not line up" in an2.stderr, an2.stderr
    # (within 10 ms: PX4's logger writes fewer samples on a loaded machine; -0.296 s seen under load)
    assert m2["clock_offset_s"] == pytest.approx(-0.3, abs=0.01) and not m2["clock_check_ok"]
    # the tlog: UTC base + vehicle time, so pymavlink's tools see the flight's vehicle-time duration and today
    tlog = log / "flight.tlog"
    dump = subprocess.run(tool("mavlogdump.py") + ["--types", "ATTITUDE", str(tlog)], capture_output=True,
                          text=True, timeout=120)
    lines = [ln for ln in dump.stdout.splitlines() if "ATTITUDE" in ln]
    stamp = [datetime.datetime.strptime(ln.split(": ", 1)[0], "%Y-%m-%d %H:%M:%S.%f") for ln in lines]
    boot = [float(re.search(r"time_boot_ms : (\d+)", ln).group(1)) * 1e-3 for ln in lines]
    assert started < stamp[0] < datetime.datetime.now()        # a UTC date of this flight, not 1970
    # from the companion's first vehicle state on (the vehicle's first heartbeat: frames before it, under a
    # second of vehicle time, carry the wall clock), each stamp is the UTC base plus the frame's own boot time
    k = next(i for i, b in enumerate(boot) if b >= boot[0] + 1.5)
    for i in range(k, len(lines), max(1, len(lines) // 40)):
        assert abs((stamp[i] - stamp[k]).total_seconds() - (boot[i] - boot[k])) < 0.05, lines[i]
    first, last = stamp[0], stamp[-1]
    # mavsummarize skips only MAV_TYPE_GCS heartbeats: the companion's own (MAV_TYPE_ONBOARD_CONTROLLER,
    # MAV_AUTOPILOT_INVALID = 8) would split the vehicle's autonomous time; keep the vehicle's
    summ = subprocess.run(tool("mavsummarize.py") + ["--condition", "HEARTBEAT.autopilot != 8", str(tlog)],
                          capture_output=True, text=True, timeout=120)
    span = boot[-1] - boot[0]
    assert abs(_summarize_s(summ.stdout, r"Total time \(mm:ss\)", span) - span) <= 1.5, summ.stdout
    # real PX4's HEARTBEAT base_mode has GUIDED/AUTO in OFFBOARD, AUTO.TAKEOFF and AUTO.LAND: more than the schedule
    assert _summarize_s(summ.stdout, r"Autonomous time \(mm:ss\)", 20) >= 13, summ.stdout
    assert f"Log started at about {first:%Y-%m-%d}" in summ.stdout, summ.stdout
    # moving faster than 0.5 m/s: the two 6 m legs, seconds of vehicle time (a wall-stamped log of this
    # --speed max flight would squeeze them into a fraction)
    ft = subprocess.run(tool("mavflighttime.py") + ["--groundspeed", "0.5", str(tlog)], capture_output=True,
                        text=True, timeout=120)
    assert 4 <= mmss(ft.stdout, "Total time in air") <= span, ft.stdout


def test_analyze_bad_input_exits_2_naming_the_file(tmp_path):
    cases = {tmp_path / "missing.ulg": "no such file"}
    (tmp_path / "not.ulg").write_text("t_s,quad_x_m\n0,0\n")
    cases[tmp_path / "not.ulg"] = "not a ULog file"
    (tmp_path / "cut.ulg").write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8) + b"\x28\x00B" + bytes(40))
    cases[tmp_path / "cut.ulg"] = "without data"
    (tmp_path / "garbage.ulg").write_bytes(b"ULog\x01\x12\x35\x01" + bytes(8) + bytes(range(256)) * 8)
    cases[tmp_path / "garbage.ulg"] = "ULog"
    for path, why in cases.items():
        r = _slungload("analyze", path, "--out", tmp_path / "out", timeout=60)
        assert r.returncode == 2, (path, r.stdout, r.stderr)
        assert str(path) in r.stderr and why in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_analyze_refuses_a_companion_dir_without_a_log_and_explains_itself(tmp_path):
    from companion.ulog import write_flight_ulog
    # a valid ULog (ours) that has no vehicle_local_position: not a PX4 flight log
    (tmp_path / "h.csv").write_text("t_s,vehicle_t_s,quad_x_m\n0,1,0\n0.01,1.01,0\n")
    write_flight_ulog(tmp_path / "flight.ulg", tmp_path / "h.csv")
    r = _slungload("analyze", tmp_path / "flight.ulg", "--out", tmp_path / "o", timeout=60)
    assert r.returncode == 2 and "vehicle_local_position" in r.stderr, r.stderr
    (tmp_path / "empty").mkdir()
    r = _slungload("analyze", tmp_path / "flight.ulg", "--companion", tmp_path / "empty", timeout=60)
    assert r.returncode == 2 and str(tmp_path / "flight.ulg") in r.stderr, r.stderr
    h = _slungload("analyze", "--help", timeout=60)
    assert h.returncode == 0
    for word in ("PX4", "--companion", "residual swing", "thrust margin", "exit codes", "metrics.json"):
        assert word in h.stdout, word
