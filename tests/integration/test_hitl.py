"""`slungload hitl`: the companion against the simulated vehicle over MAVLink bytes on loopback UDP.

Acceptance (thesis sec. 5.3): the camera estimator (eqs. 5.1-5.10) is the same code in ``sim`` and ``hitl``,
so with the same physics the MAVLink path may only add sampling and latency."""
from __future__ import annotations

import asyncio
import dataclasses
import math

import numpy as np
import pytest

from sim_bridge.hitl.command import load_target, run_hitl


@pytest.fixture(scope="module")
def sim_camera_metrics():
    from sim_bridge.sim.scenario import simulate
    cache = {}

    def get(name, controller="C"):
        if (name, controller) not in cache:
            sc, _ = load_target(name)
            cache[name, controller] = simulate(sc.replace(payload_source="camera"), controller)
        return cache[name, controller].metrics
    get.run = lambda name, controller="C": (get(name, controller), cache[name, controller])[1]
    return get


def _wrap_companion_controller(monkeypatch, wrapper):
    """Wrap ``update`` of the controller the companion builds (not the emulated autopilot's)."""
    import companion.control.factory as factory
    orig_make = factory.make_controller

    def make(*a, **kw):
        c = orig_make(*a, **kw)
        c.update = wrapper(c.update)
        return c
    monkeypatch.setattr(factory, "make_controller", make)


def _hitl(name, **kw):
    sc, is_sched = load_target(name)
    return asyncio.run(run_hitl(sc, status=False, is_schedule=is_sched, **kw))


@pytest.mark.parametrize("name", ["sim2", "sim3"])
def test_hitl_actuator_matches_sim_with_camera(name, sim_camera_metrics, tmp_path):
    """Thesis Sims 2 and 3 (sec. 3.4.3) flown by Controller C over MAVLink (lockstep, actuator output)
    agree with `slungload sim NAME --payload-source camera` within 2 deg of max swing and 5 cm of max XY
    error, and the flight's tlog parses with pymavlink and holds heartbeats, commands and telemetry."""
    result, m = _hitl(name, controller="C", output="actuator", out_dir=tmp_path, plots=False)
    ref = sim_camera_metrics(name)
    assert result.exit_code == 0, result.reason
    assert m["stable"] and result.final_mode == "HOLD"
    assert abs(m["max_swing_deg"] - ref["max_swing_deg"]) < 2.0, (m["max_swing_deg"], ref["max_swing_deg"])
    assert abs(m["max_xy_error_m"] - ref["max_xy_error_m"]) < 0.05, (m["max_xy_error_m"], ref["max_xy_error_m"])
    assert m["nonfinite_commands"] == 0 and m["vehicle_setpoints_rejected"] == 0
    if name == "sim2":
        from pymavlink import mavutil
        counts: dict[str, int] = {}
        mlog = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"))
        while True:
            msg = mlog.recv_match()
            if msg is None:
                break
            key = msg.get_type()
            if key == "HEARTBEAT":
                key = f"HEARTBEAT/{msg.get_srcSystem()}"
            counts[key] = counts.get(key, 0) + 1
        assert counts.get("HEARTBEAT/1", 0) >= 5            # the vehicle's
        assert counts.get("HEARTBEAT/245", 0) >= 1          # the companion (1 Hz wall clock)
        assert counts.get("SET_ACTUATOR_CONTROL_TARGET", 0) >= 1000   # 100 Hz over the 10 s flight
        assert counts.get("ODOMETRY", 0) >= 1000 and counts.get("LANDING_TARGET", 0) >= 500
        assert counts.get("COMMAND_LONG", 0) >= 3 and counts.get("COMMAND_ACK", 0) >= 3


def test_hitl_mpc_d_matches_sim_with_camera(sim_camera_metrics):
    """Controller D (the MPC of ch. 4) flown by the companion over MAVLink (lockstep, actuator output) on
    Sim 5 agrees with `slungload sim sim5 --controller D --payload-source camera`: within 2 deg of max
    swing and 5 cm of max XY error (the bound of docs/companion.md), and, tick by tick on the 100 Hz control grid,
    the same swing angle and XY error to 0.01 deg / 1 mm: the MPC gets the scheduler's trajectory over
    its horizon as in ``sim``, so the MAVLink path only samples. (The max XY error differs by ~8 mm
    because ``sim`` records Sim 5 at 200 Hz, between control ticks, where the hitl log has no rows.)"""
    result, m = _hitl("sim5", controller="D", output="actuator", plots=False)
    run = sim_camera_metrics.run("sim5", "D")
    ref = run.metrics
    assert result.exit_code == 0, result.reason
    assert m["stable"] and m["controller"] == "D"
    assert abs(m["max_swing_deg"] - ref["max_swing_deg"]) < 2.0, (m["max_swing_deg"], ref["max_swing_deg"])
    assert abs(m["max_xy_error_m"] - ref["max_xy_error_m"]) < 0.05, (m["max_xy_error_m"], ref["max_xy_error_m"])
    h, g = run.history, result.history
    idx = np.searchsorted(h["t_s"], g["t_s"] - 1e-9)
    keep = idx < len(h["t_s"])
    idx, rows = idx[keep], np.flatnonzero(keep)
    assert np.max(np.abs(h["t_s"][idx] - g["t_s"][rows])) < 1e-6       # the same instants
    d_swing = np.abs(h["swing_angle_deg"][idx] - g["swing_angle_deg"][rows])
    d_xy = np.abs(h["xy_error_m"][idx] - g["xy_error_m"][rows])
    assert d_swing.max() < 0.01 and d_xy.max() < 1e-3, (d_swing.max(), d_xy.max())


@pytest.mark.parametrize("output", ["setpoint", "attitude"])
def test_setpoint_and_attitude_outputs_complete_sim2(output):
    """--output setpoint (PX4's position loop tracks the shaped reference) and --output attitude
    (Controller C's oscillation/position stages on the companion) fly thesis Sim 2 with residual
    swing below 3 deg."""
    result, m = _hitl("sim2", controller="C", output=output, plots=False)
    assert result.exit_code == 0, result.reason
    assert m["stable"]
    assert m["residual_swing_deg"] < 3.0, m["residual_swing_deg"]


#: hitl's own "this machine cannot run both sides that fast" bounds (sim_bridge/hitl/command.py, ``_report``): the
#: vehicle below 0.9 of the speed asked for, or the companion skipping more than 5 % of its control ticks
KEPT_UP_REAL_TIME_FRACTION = 0.9
KEPT_UP_SKIPPED_FRACTION = 0.05


@pytest.mark.xdist_group("px4_burst")     # free-running real time: not beside the differential PX4 at --speed max
def test_hitl_at_speed_over_udp_sockets():
    """A free-running vehicle at real time (not lockstep) flown over real UDP datagrams: the companion
    ticks on the vehicle's clock, once per state (a tick that woke to a later state is that later tick:
    companion.mavlink.clocks.RateLoop), and, when it got the CPU to keep up, damps Sim 2's swing; the bytes
    went through the sockets (transport counters) whatever the load.

    Margins: both sides in this one process cost about 0.4 CPU-s per vehicle second, so 1x needs ~0.4 of a
    core. It ran at 2x before and 3 test workers on 2 cores starved it (exit 6, 53.9 deg). At 1x it passed 5
    of 5 with three busy loops beside it (load about 5). At load 10-15 on the 2 cores (other engineers'
    suites plus two busy loops; docs/testing.md, "Under load") it is not a flight the machine can fly: the
    vehicle ran at 0.42-0.99x, the companion skipped 291-661 of its ticks and, with its commands late,
    Controller C tipped the vehicle past the envelope (exit 6 at 48.6 and 52.5 deg, once exit 4 when the
    emulated PX4 terminated the flight at 63 deg of roll). So the claim is split where it holds: a companion
    that kept up (hitl's own warning bounds above) flies it, exit 0, stable, residual below 3 deg against
    0.66 deg measured; one that did not must end honestly (a stop with its reason, never a 0 over an
    unstable flight). The physics of this flight at full rate is asserted in lockstep by the tests above."""
    from companion.exitcodes import ExitCode
    result, m = _hitl("sim2", controller="C", output="actuator", speed=1.0, plots=False)
    assert m["hitl_speed"] == 1.0 and m["vehicle_clock_overruns"] >= 0 and m["hitl_real_time_factor"] > 0
    # one control tick (one command, one history row) per vehicle state, except a tick that went ahead after
    # the clock's stall time without a newer state
    vt = np.asarray(result.history["vehicle_t_s"] if len(result.history.get("t_s", ())) else (), dtype=float)
    repeats = int(np.sum(np.diff(vt) <= 0.0)) if vt.size > 1 else 0
    assert repeats <= m.get("loop_clock_stalls", 0), (repeats, m.get("loop_clock_stalls"))
    ticks, skipped = m["loop_ticks"], m["loop_overruns"]
    # starved: the vehicle fell behind real time, the companion skipped ticks, or this one process did not run
    # for the link watchdog's 0.5 s (in one process the vehicle falls silent only then: exit 3 or 8)
    starved = (m["hitl_real_time_factor"] < KEPT_UP_REAL_TIME_FRACTION * 1.0
               or skipped > KEPT_UP_SKIPPED_FRACTION * (ticks + skipped)
               or result.exit_code in (ExitCode.LINK_LOST, ExitCode.COMPANION_STALLED))
    print(f"hitl at 1x: exit {result.exit_code} ({result.reason}), real-time factor "
          f"{m['hitl_real_time_factor']:.2f}, ticks {ticks}, skipped {skipped}, repeats {repeats}, residual swing "
          f"{m.get('residual_swing_deg')}, starved {starved}")
    if not starved:
        assert result.exit_code == 0, result.reason
        assert m["residual_swing_deg"] < 3.0, m["residual_swing_deg"]
    if result.exit_code == 0:           # flown: through the sockets, and never a 0 over a flight that was not stable
        assert m["stable"] is True and m["handback_at_rest"] is True, (m["stable"], m.get("stable_reason"))
        assert m["link_transport_rx_bytes"] > 100_000 and m["link_transport_tx_bytes"] > 10_000
        assert m["link_rx_lost"] == 0
    else:                               # starved: an honest stop, with its reason
        assert result.exit_code in (ExitCode.FAILED, ExitCode.LINK_LOST, ExitCode.MODE_LOST, ExitCode.ENVELOPE_BREACH,
                                    ExitCode.UNSTABLE, ExitCode.COMPANION_STALLED), (result.exit_code, result.reason)
        assert result.reason and result.reason != "done", result.reason


def test_window_end_tick_stepped_over_is_not_a_flight_stopped_early():
    """Sim 2's 10 s window on a free-running vehicle: the companion ticks on the newest state, and a state
    burst (the vehicle catching up on a loaded machine) can step over the 10.00 s tick (rows at 9.99 s and
    10.01 s). The flight flew on (its shaped stop to 15 s): the window's metrics are those of its rows up
    to 10 s, and the run is not "stopped at 9.99 s of 10 s" (that once failed this module's at-speed test
    with a flight that had flown to its end)."""
    from companion.mavlink.flight_config import FlightResult
    from companion.mavlink.flight_report import flight_metrics
    from companion.params import VehicleParams
    t = np.round(np.arange(0.0, 15.0 + 1e-9, 0.01), 6)
    t = t[np.abs(t - 10.0) > 1e-9]                       # the 10.00 s state never was the newest at a tick
    n = len(t)
    swing = 10.0 * np.exp(-t / 2.0) * np.abs(np.cos(2 * np.pi * t / 2.0))     # damped, 0.07 deg at 10 s
    hist = {"t_s": t, "vehicle_t_s": t + 3.0, "swing_angle_deg": swing, "swing_angle_est_deg": swing,
            "quad_x_m": np.zeros(n), "quad_y_m": np.zeros(n), "ref_x_m": np.zeros(n), "ref_y_m": np.zeros(n),
            "xy_error_m": np.zeros(n), "quad_qw": np.ones(n), "quad_qx": np.zeros(n), "quad_qy": np.zeros(n),
            "quad_qz": np.zeros(n), "quad_vx_m_s": np.zeros(n), "quad_vy_m_s": np.zeros(n),
            "quad_vz_m_s": np.zeros(n), "camera_ok": np.ones(n), "saturated": np.zeros(n)}
    result = FlightResult(exit_code=0, reason="done", history=hist, jitter={}, link={}, counters={"controller": "C"})
    m = flight_metrics(result, VehicleParams.from_toml(None), scenario="sim2", maneuver_end_s=7.0, duration_s=10.0,
                       window_end_s=10.0)
    assert m["sim_time_s"] == pytest.approx(9.99) and m["thesis_window_end_s"] == 10.0
    assert m["stable"] is True, m["stable_reason"]
    assert m["exit_code"] == 0, m["exit_reason"]


def test_nonfinite_command_is_never_sent(monkeypatch):
    """Safety (sec. 5.1): a controller output that is not finite is not sent; the last finite command is
    repeated (counted), and the vehicle never sees a rejected or non-finite setpoint."""
    calls = {"n": 0}

    def flaky(orig):
        def update(t, meas, ref):
            out = orig(t, meas, ref)
            calls["n"] += 1
            if calls["n"] % 50 == 0:
                out = dataclasses.replace(out, rpm=np.full(4, math.nan))
            return out
        return update

    _wrap_companion_controller(monkeypatch, flaky)
    sc, _ = load_target("sim2")
    result, m = asyncio.run(run_hitl(sc.replace(duration_s=2.0), status=False, plots=False))
    assert result.exit_code == 0
    assert m["nonfinite_commands"] >= 3
    assert m["vehicle_setpoints_rejected"] == 0
    assert m["link_transport_refused_nonfinite"] == 0


def test_hitl_command_line(tmp_path, capsys):
    """`slungload hitl --out DIR` (the README's main job: sim2, Controller C, actuator) writes the tlog, history,
    metrics and the comparison with `slungload sim` (same metrics keys).

    Never a moving vehicle handed back as done: Sim 2's window ends at 3 m/s (the thesis flies on at the end velocity,
    eq. (2.30)); the companion then flies its shaped stop and holds at rest before HOLD: handed back below the at-rest
    bound with the true payload hanging still, exit 0. The thesis's figures (docs/companion.md: 19.85 deg max swing,
    0.66 deg residual, 0.117 m max XY error) are those of the 10 s window, unchanged by the stop after it."""
    import json
    from companion.cli import main
    from companion.flightlog import read_history_csv
    from companion.mavlink.flight_stop import WINDOW_END
    from companion.metrics import HANDBACK_AT_REST_SPEED_M_S, compute_metrics
    rc = main(["hitl", "--out", str(tmp_path), "--quiet", "--no-plots"])
    assert rc == 0
    for f in ("flight.tlog", "history.csv", "metrics.json", "comparison.json"):
        assert (tmp_path / f).exists(), f
    comp = json.loads((tmp_path / "comparison.json").read_text())
    assert set(comp["sim_camera"]) <= set(comp["hitl"])
    assert comp["delta_max_swing_deg"] < 2.0 and comp["delta_max_xy_error_m"] < 0.05
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["exit_code"] == 0 and m["stable"] is True and m["final_mode"] == "HOLD"
    # the thesis window, as documented
    assert m["thesis_window_end_s"] == 10.0 and m["sim_time_s"] == pytest.approx(10.0)
    assert m["max_swing_deg"] == pytest.approx(19.85, abs=0.01) and m["residual_swing_deg"] == pytest.approx(0.66, abs=0.01)
    assert m["max_xy_error_m"] == pytest.approx(0.117, abs=0.001)
    # the stop after it: from 3 m/s, shaped with the schedule's 2EI, to rest; the payload (true, DEBUG_VECT) still
    assert m["stop_reason"] == WINDOW_END and m["stop_shaper"] == "2ei" and m["stop_start_s"] >= 10.0
    assert m["stop_start_speed_m_s"] == pytest.approx(3.0, abs=0.1)
    assert m["handback_speed_m_s"] < 0.1 < HANDBACK_AT_REST_SPEED_M_S and m["handback_at_rest"] is True
    assert m["handback_swing_deg"] < 1.0 and m["stop_residual_swing_deg"] < 3.0 and m["stop_peak_tilt_deg"] < 15.0
    assert m["flight_time_s"] > m["stop_start_s"] + m["stop_duration_s"] + 1.9     # held at rest before HOLD
    # the window's keys are compute_metrics of the history's rows up to 10 s (the rows after it are the stop's)
    h = read_history_csv(tmp_path / "history.csv")
    keep = h["t_s"] <= 10.0 + 1e-6
    assert h["t_s"][-1] > 15.0
    w = compute_metrics({k: np.asarray(h[k])[keep] for k in h}, controller="C", scenario="sim2", maneuver_end_s=7.0,
                        duration_s=10.0)
    for k in ("max_swing_deg", "residual_swing_deg", "max_xy_error_m", "rms_xy_error_m", "time_to_damp_1deg_s"):
        assert m[k] == pytest.approx(w[k], rel=1e-6), k
    out = capsys.readouterr().out
    assert "metrics above over the thesis window (0-10 s); then shaped stop 2ei" in out


def test_control_task_failure_stops_the_flight(monkeypatch):
    """A crash inside the control task ends the flight with a non-zero exit and hands back to HOLD
    instead of leaving the vehicle in OFFBOARD with a dead setpoint stream."""
    calls = {"n": 0}

    def crashing(orig):
        def update(t, meas, ref):
            calls["n"] += 1
            if calls["n"] > 300:
                raise RuntimeError("boom")
            return orig(t, meas, ref)
        return update

    _wrap_companion_controller(monkeypatch, crashing)
    sc, _ = load_target("sim2")
    result, m = asyncio.run(run_hitl(sc.replace(duration_s=5.0), status=False, plots=False))
    assert result.exit_code == 1 and "boom" in result.reason
    assert m["vehicle_final_mode"] == "HOLD"
