"""Measured safety cases as tests: the pre-flight gate, --force, in-flight replan check, envelope
breach, the lossy link, the 0.2 m cable, reasons instead of symptoms. `fly` runs as a separate process
against the simulated vehicle over real UDP sockets (as tests/integration/test_fly.py); `hitl` in lockstep."""
from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ports import bound_port  # noqa: E402
from fly_process import LOADED_MACHINE_PARAMS, SCHEDULE, read_until, start_vehicle, warm_vehicle  # noqa: E402
from udp_impair import ImpairmentProxy  # noqa: E402

from companion.cli import main  # noqa: E402

HOP = SCHEDULE                    # the fly-process harness's 2 m short hop

FAST = """
name = "eighty"
[shaper]
kind = "zv"
[[maneuver]]
start_s = 0.5
duration_s = 8.0
position_m = [40.0, 0.0, 0.0]
velocity_m_s = [80.0, 0.0, 0.0]
"""


class _Fly:
    """A `slungload fly` process that bound its own port (port 0): ``proc``, ``port``, the first lines."""

    def __init__(self, proc, port, lines):
        self.proc, self.port, self.lines = proc, port, lines


async def _fly(tmp_path: Path, text: str, *args: str, hold_s: float = 1.0) -> _Fly:
    warm_vehicle()          # the vehicle built after fly's port is known comes up within fly's 10 s heartbeat wait
    sched = tmp_path / "schedule.toml"
    sched.write_text(text)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect", "udpin://127.0.0.1:0",
        "--log", str(tmp_path / "log"), "--no-plots", "--hold-s", f"{hold_s:g}", "--quiet", *args,
        stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, env=env)
    lines: list[str] = []
    assert await read_until(proc, "[local ", lines, 30.0), "".join(lines)
    port = bound_port(lines[-1])
    assert port, lines[-1]
    return _Fly(proc, port, lines)


async def _run(fly: _Fly, vehicle, until_s: float = 60.0, each=None):
    """Let the flight run (vehicle time), calling ``each(vehicle)`` every 5 ms; returns (rc, stderr)."""
    proc = fly.proc
    err_task = asyncio.create_task(proc.stderr.read())
    try:
        while proc.returncode is None and vehicle.time_s < until_s:
            if each is not None:
                each(vehicle)
            await asyncio.sleep(0.005)
        if proc.returncode is None:
            proc.kill()
        rc = await asyncio.wait_for(proc.wait(), 10.0)
        err = "".join(fly.lines) + (await asyncio.wait_for(err_task, 5.0)).decode(errors="replace")
    finally:
        if proc.returncode is None:
            proc.kill()
    await asyncio.sleep(0.3)
    return rc, err


def _modes(vehicle):
    return [m for _, m in vehicle.mode_history]


def test_refused_schedule_never_enters_offboard(tmp_path):
    """An 80 m/s end velocity is refused before OFFBOARD: exit 2, one line naming the maneuver, the limit
    (MPC_XY_VEL_MAX as read from the vehicle: sim_bridge's 1 m/s), the worst value and when; the vehicle
    (checked on its side) never entered OFFBOARD."""
    async def go():
        proc = await _fly(tmp_path, FAST)
        vehicle = await start_vehicle(proc.port)
        try:
            rc, err = await _run(proc, vehicle, 30.0)
            return rc, err, _modes(vehicle), vehicle.autopilot.mode
        finally:
            await vehicle.stop()
    rc, err, modes, mode = asyncio.run(go())
    assert rc == 2, err
    assert "maneuver 1: " in err and "max_horizontal_speed_m_s: 80 m/s > 12 m/s at t = 8.50 s" in err, err
    assert "MPC_XY_VEL_MAX from the vehicle" in err
    assert "OFFBOARD" not in modes and mode == "HOLD", modes
    assert "Traceback" not in err
    m = json.loads((tmp_path / "log" / "metrics.json").read_text())
    assert m["exit_code"] == 2 and m["preflight_ok"] is False and m["preflight_violations"]


@pytest.mark.xdist_group("px4_burst")     # free-running at 4x: not beside a PX4 at --speed max
def test_force_flies_a_refused_schedule_loudly(tmp_path):
    """--force flies the refused schedule (the vehicle enters OFFBOARD), warning about each failing
    maneuver; the envelope monitor still ends it (the vehicle cannot follow 80 m/s: it tilts past
    45 deg or falls 5 m behind) in HOLD."""
    async def go():
        proc = await _fly(tmp_path, FAST, "--force", "--clock", "vehicle")
        vehicle = await start_vehicle(proc.port, speed=4.0, params=LOADED_MACHINE_PARAMS)
        try:
            rc, err = await _run(proc, vehicle, 60.0)
            return rc, err, _modes(vehicle), vehicle.autopilot.mode
        finally:
            await vehicle.stop()
    rc, err, modes, mode = asyncio.run(go())
    assert "OFFBOARD" in modes, err
    assert "--force" in err and "fails the pre-flight check" in err
    # which limit goes first (tracking error or tilt) depends on the vehicle's timing; both are breaches
    assert rc == 6 and ("envelope: tracking_error_m" in err or "envelope: tilt_deg" in err), err
    assert mode == "HOLD"


def test_replan_failure_holds_and_exits_5(tmp_path):
    """Algorithm 4 replans maneuver 2 from the measured state: a gust (the plant pushed to 2 m/s
    north just before maneuver 2 is due) makes that plan start above MPC_XY_VEL_MAX (set to 1 m/s here), which
    the pre-flight check (perfect tracking) could not see. The replan is not flown: position held, exit 5."""
    text = HOP + "[[maneuver]]\nstart_s = 5.0\nduration_s = 4.0\nposition_m = [3.0, 0.0, 0.0]\n"
    state = {"t_off": None}

    def gust(vehicle):
        if state["t_off"] is None and "OFFBOARD" in _modes(vehicle):
            state["t_off"] = next(t for t, m in vehicle.mode_history if m == "OFFBOARD")
        if state["t_off"] is not None and 4.8 <= vehicle.time_s - state["t_off"] <= 5.2:
            vehicle.plant.set_state(quad_velocity=[2.0, 0.0, 0.0], payload_velocity=[2.0, 0.0, 0.0])

    async def go():
        proc = await _fly(tmp_path, text, "--clock", "vehicle")
        vehicle = await start_vehicle(proc.port, params={"MPC_XY_VEL_MAX": 1.0})
        try:
            rc, err = await _run(proc, vehicle, 40.0, gust)
            return rc, err, vehicle.autopilot.mode
        finally:
            await vehicle.stop()
    rc, err, mode = asyncio.run(go())
    assert rc == 5, err
    assert "replan of maneuver 2" in err and "max_horizontal_speed_m_s" in err, err
    assert mode == "HOLD"
    m = json.loads((tmp_path / "log" / "metrics.json").read_text())
    assert m["exit_code"] == 5 and m["replans"] == 2


def test_envelope_breach_in_hitl_holds_and_exits_6(tmp_path):
    """A [limits] swing limit of 2 deg on a maneuver that swings the payload more: the monitor stops the
    schedule, commands HOLD and ends with 6 and 'envelope: swing_deg ... > 2 deg at t = ... s'."""
    f = tmp_path / "swing.toml"
    f.write_text('[shaper]\nkind = "none"\n[limits]\nmax_swing_deg = 2.0\n[[maneuver]]\nstart_s = 0.5\n'
                 'duration_s = 3.0\nposition_m = [4.0, 0.0, 0.0]\n')
    rc = main(["hitl", str(f), "--out", str(tmp_path / "o"), "--quiet", "--no-plots", "--no-compare"])
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert rc == 6, m["exit_reason"]
    assert m["exit_reason"].startswith("envelope: swing_deg ") and "> 2 deg at t = " in m["exit_reason"]
    assert m["vehicle_final_mode"] == "HOLD"


#: the lossy link: 5 % loss, 5 % duplicates and 35-50 ms of jitter, both directions; seeds 13 and 18
#: at 40 ms are the two of 68 flights that exited 0 with a growing swing (2.6 -> 11.5, 5.6 -> 14.2 deg)
LOSSY_CASES = ((0.040, 13), (0.040, 18), (0.035, 5), (0.050, 1))


def _end_of_swing(log_dir: Path) -> tuple[float, float]:
    """Max swing (the plant's, as logged) in the last second and in the second before."""
    from companion.flightlog import read_history_csv
    h = read_history_csv(log_dir / "history.csv")
    t, sw = np.asarray(h["t_s"], float), np.asarray(h["swing_angle_deg"], float)
    last = sw[t >= t[-1] - 1.0]
    before = sw[(t >= t[-1] - 2.0) & (t < t[-1] - 1.0)]
    return float(np.nanmax(last)), float(np.nanmax(before)) if before.size else 0.0


def test_lossy_link_never_exits_0_with_a_growing_or_large_swing(tmp_path):
    """(This test once ran at 100 ms of jitter, which hid the class.) At 35-50 ms of jitter Controller C sometimes
    keeps the loop and sometimes loses it; whatever happens, a flight that exits 0 ends with the swing below 10 deg in
    the last second and not growing (at most 1.25x the second before, or below 5 deg). A loss of control is 6 (breach)
    or 7 (unstable), never 0 (3 if the loaded machine starved the link). Four seeded flights, one after the other
    (real time: the jitter is wall clock; two at once starved the vehicles of CPU), default hold (2 s after the
    maneuver)."""
    async def one(jitter_s, seed):
        d = tmp_path / f"j{int(jitter_s * 1000)}-s{seed}"
        d.mkdir()
        proc = await _fly(d, HOP, "--output", "motors", hold_s=2.0)     # serve takes group 0 as motors
        proxy = await ImpairmentProxy.start(proc.port, loss=0.05, duplicate=0.05, jitter_s=jitter_s, seed=seed)
        vehicle = await start_vehicle(proxy.vehicle_port)
        try:
            rc, err = await _run(proc, vehicle, 40.0)
            return rc, err, vehicle.autopilot.mode, dict(proxy.counts), d / "log"
        finally:
            await vehicle.stop()
            proxy.close()

    async def go():
        return [await one(j, s) for j, s in LOSSY_CASES]
    for (jitter_s, seed), (rc, err, mode, counts, log) in zip(LOSSY_CASES, asyncio.run(go())):
        assert counts["dropped"] > 0 and counts["duplicated"] > 0
        assert rc in (0, 1, 3, 6, 7), (jitter_s, seed, err)
        assert mode == "HOLD" and "Traceback" not in err, (jitter_s, seed, err)
        m = json.loads((log / "metrics.json").read_text())
        assert m["exit_code"] == rc
        if rc == 1:     # FAILED, honestly: the jittered loop handed the vehicle back still moving (0.302 m/s seen)
            assert m["exit_reason"].startswith("handed back moving"), m["exit_reason"]
        if rc == 0:
            last, before = _end_of_swing(log)
            assert last < 10.0 and (last <= 1.25 * before or last < 5.0), (jitter_s, seed, last, before, err)
            assert m["stable"] is True


def test_short_cable_run_is_not_stable(tmp_path):
    """Thesis Table 3.3: Controller C on a 0.2 m cable (Sim. 1 disturbance, 0.5 v^2 = g l0) is unstable;
    hitl's swing stays near 69 deg to the end: not stable, exit 7 (UNSTABLE)."""
    f = tmp_path / "cable02.toml"
    f.write_text((Path(__file__).parents[2] / "sim_bridge" / "scenarios" / "sim1.toml").read_text()
                 .replace("duration_s = 15.0", "duration_s = 8.0")
                 .replace("[vehicle]\n", "[vehicle]\ncable_length_m = 0.2\n")
                 .replace("payload_relative_velocity_m_s = [4.0, 0.0, 0.0]",
                          "payload_relative_velocity_m_s = [1.98, 0.0, 0.0]"))
    rc = main(["hitl", str(f), "--out", str(tmp_path / "o"), "--quiet", "--no-plots", "--no-compare"])
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["stable"] is False and m["residual_swing_deg"] > 30.0
    assert rc == 7, m["exit_reason"]


def test_stalled_companion_says_so(tmp_path):
    """A fly process stopped (SIGSTOP) for 1.5 s and resumed: the companion's own clock jumped, so it says
    it stalled (exit 8), instead of blaming the link (3). (subprocess.Popen: asyncio's child watcher
    misreads a stopped child.)"""
    import subprocess

    sched = tmp_path / "schedule.toml"
    sched.write_text(HOP)
    err_path = tmp_path / "stderr.txt"

    async def go():
        with open(err_path, "wb") as err_file:
            proc = subprocess.Popen(
                [sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect", "udpin://127.0.0.1:0",
                 "--log", str(tmp_path / "log"), "--no-plots", "--hold-s", "1.0", "--quiet"],
                stdout=subprocess.DEVNULL, stderr=err_file, env=dict(os.environ, PYTHONUNBUFFERED="1"))
        port = None
        deadline = time.monotonic() + 30.0
        while port is None and time.monotonic() < deadline and proc.poll() is None:
            port = bound_port(err_path.read_text(errors="replace"))
            await asyncio.sleep(0.02)
        assert port, err_path.read_text(errors="replace")
        vehicle = await start_vehicle(port)
        stopped = None
        try:
            while proc.poll() is None and vehicle.time_s < 40.0:
                if stopped is None and "OFFBOARD" in _modes(vehicle):
                    stopped = time.monotonic()
                    proc.send_signal(signal.SIGSTOP)
                elif stopped and stopped > 0 and time.monotonic() - stopped > 1.5:
                    stopped = -1
                    proc.send_signal(signal.SIGCONT)
                await asyncio.sleep(0.005)
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
            await vehicle.stop()
        return proc.wait(10)
    rc = asyncio.run(go())
    err = err_path.read_text()
    assert rc == 8, err
    assert "companion stalled" in err and "link lost" not in err


def test_mode_loss_reports_the_vehicles_reason(tmp_path):
    """The vehicle leaving OFFBOARD (a pilot switching to HOLD from a ground station, here the vehicle's
    own command handler) ends the flight with 4, printing the new mode and the vehicle's STATUSTEXT."""
    async def go():
        proc = await _fly(tmp_path, HOP)
        vehicle = await start_vehicle(proc.port)
        state = {"done": False, "t": None}

        def each(v):
            if state["t"] is None and "OFFBOARD" in _modes(v):
                state["t"] = v.time_s
            if state["t"] is not None and not state["done"] and v.time_s - state["t"] > 1.5:
                state["done"] = True
                v.statustext(4, "Pilot took over: HOLD")
                v.autopilot.request_mode("HOLD", v.time_s, v.plant.state)
                v.mode_history.append((v.time_s, v.autopilot.mode))
        try:
            rc, err = await _run(proc, vehicle, 40.0, each)
            return rc, err
        finally:
            await vehicle.stop()
    rc, err = asyncio.run(go())
    assert rc == 4, err
    assert "vehicle left OFFBOARD for HOLD" in err and "Pilot took over: HOLD" in err


def test_flight_summary_and_no_early_camera_warning(tmp_path, capsys):
    """Every flight ends with a summary (XY error, swing, link loss, replans, envelope margins, exit reason),
    metrics.json carries the same; no 'no camera frame' warning before the first frame is due."""
    rc = main(["hitl", "sim2", "--out", str(tmp_path / "o"), "--no-plots", "--no-compare"])
    captured = capsys.readouterr()
    text = captured.out + captured.err
    assert rc == 0, text
    assert "summary: exit 0 (OK)" in text and "envelope margins" in text and "replans 1" in text
    assert "no camera frame" not in text
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    for key in ("replans", "envelope_margin_swing_deg", "envelope_margin_tracking_error_m", "link_loss_fraction",
                "exit_reason", "preflight_ok"):
        assert key in m, key
    assert m["preflight_ok"] is True and np.isfinite(m["envelope_margin_swing_deg"])


def test_example_and_sims_pass_and_exit_0(tmp_path):
    """The shipped example schedule and thesis Sims 1 and 4 pass the pre-flight check and the envelope and
    exit 0 in hitl (Sims 2 and 3: tests/integration/test_hitl.py; the check of Sims 2, 3, 5, 6: tests/unit/companion/test_check.py)."""
    from companion.schedule import example_schedule_path
    for target in ("sim1", "sim4", str(example_schedule_path())):
        out = tmp_path / Path(target).stem
        rc = main(["hitl", target, "--out", str(out), "--quiet", "--no-plots", "--no-compare"])
        m = json.loads((out / "metrics.json").read_text())
        assert rc == 0, (target, m["exit_reason"], m.get("preflight_violations"))
        assert m["stable"] is True and m["envelope_breach"] is None


BAD_FILES = {
    "short.toml": '[shaper]\nkind = "2ei"\n[[maneuver]]\nstart_s = 2.0\nduration_s = 2.0\nposition_m = [5.0, 0.0, 0.0]\n',
    "deep.toml": "a = " + "[" * 3000 + "]" * 3000 + "\n",
    "binary.toml": b"\x7fELF\x02\x01\x01\x00\x00\x00\xd0\xff\xfe",
}


def test_no_schedule_file_gives_a_traceback_in_any_command(tmp_path, capsys):
    """Item 8: a maneuver shorter than its shaper, a deeply nested TOML, a binary file: every command
    (check, fly, hitl) prints one line naming the file and exits 2."""
    for name, content in BAD_FILES.items():
        f = tmp_path / name
        (f.write_bytes if isinstance(content, bytes) else f.write_text)(content)
        for argv in (["check", str(f), "--no-plots"],
                     ["fly", str(f), "--connect", "udpin://127.0.0.1:0", "--log", str(tmp_path / "log")],
                     ["hitl", str(f), "--out", str(tmp_path / "o"), "--quiet"]):
            rc = main(argv)
            err = capsys.readouterr().err
            assert rc == 2, (argv, err)
            lines = [line for line in err.splitlines() if str(f) in line]
            assert len(lines) == 1 and "Traceback" not in err, (argv, err)
