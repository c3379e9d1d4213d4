"""Never a moving vehicle handed back as done, in `slungload hitl`: a thesis scenario whose window ends with the
vehicle moving (Sim 2 flies on at [-3, 0, 0] m/s, eq. (2.30)) is brought to rest by the companion's shaped stop before
the hand-back; the thesis's metrics stay those of the window; a vehicle handed back moving (no stop flown, or the stop
refused) is not exit 0.

Lockstep flights of a few seconds each (the default `slungload hitl` itself is in tests/integration/test_hitl.py)."""
from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from companion.exitcodes import ExitCode
from companion.metrics import HANDBACK_AT_REST_SPEED_M_S
from sim_bridge.hitl.command import load_target, run_hitl

#: docs/companion.md's table, `hitl sim2` (Controller C, actuator, lockstep): residual swing [deg]
README_RESIDUAL_DEG = 0.66


def _sim2(**changes):
    sc, _ = load_target("sim2")
    return sc.replace(**changes) if changes else sc


def test_without_the_stop_sim2_is_handed_back_moving_and_not_0():
    """shaped_stop=False: the vehicle is handed back at Sim 2's end velocity (3 m/s), which PX4's HOLD brakes as
    hard as its limits allow: exit 1 (FAILED), the speed named; the metrics of the window stay the thesis's run."""
    result, m = asyncio.run(run_hitl(_sim2(duration_s=8.0), status=False, plots=False, shaped_stop=False))
    assert result.exit_code == ExitCode.FAILED and m["exit_code"] == 1, result.reason
    assert "handed back moving" in result.reason and "no shaped stop flown" in result.reason
    assert m["handback_speed_m_s"] == pytest.approx(3.0, abs=0.1) and m["handback_at_rest"] is False
    assert m["stop_mode"] is None and m["completed"] is True        # flown to its end, but not brought to rest
    assert m["vehicle_final_mode"] == "HOLD"


def test_refused_stop_is_not_0():
    """A 13.5 m fence from the start: Sim 2's u-turn (13.05 m at most) fits in it, the stop from 3 m/s at
    9.8 m does not (the shortest shaped stop runs 6.3 m further out): the gates refuse it, the position is held,
    exit 1 naming the refusal; the vehicle was handed back at 3 m/s (reported)."""
    sc = _sim2()
    sc = sc.replace(schedule=dataclasses.replace(sc.schedule, limits=(("max_distance_from_start_m", 13.5),)))
    result, m = asyncio.run(run_hitl(sc, status=False, plots=False))
    assert result.exit_code == ExitCode.FAILED, result.reason
    assert "shaped stop refused" in result.reason and "max_distance_from_start_m" in m["stop_refused"]
    assert m["handback_speed_m_s"] > 2.5 and m["handback_at_rest"] is False
    # the window was flown to its end as the thesis flies it (the fence never touched it)
    assert m["sim_time_s"] == pytest.approx(10.0) and m["residual_swing_deg"] == pytest.approx(README_RESIDUAL_DEG,
                                                                                               abs=0.01)


def _flight_history(v_end_m_s: float):
    """A synthetic 100 Hz flight: the thesis window to 10 s (0.8 deg of swing after the maneuver), a stop from
    3 m/s from 10.3 s to 14.3 s (9 deg of swing), then 2 s at rest (0.4 deg), ending at ``v_end_m_s``."""
    t = np.round(np.arange(0.0, 16.3 + 1e-9, 0.01), 6)
    n = len(t)
    vx = np.where(t < 10.3, -3.0, np.where(t < 14.3, -3.0 * (14.3 - t) / 4.0, 0.0))
    vx[-1] = v_end_m_s
    x = np.concatenate([[0.0], np.cumsum(vx[:-1] * 0.01)])
    swing = np.where(t < 7.0, 15.0 * np.abs(np.sin(t)), np.where(t <= 10.0, 0.8, np.where(t < 14.3, 9.0, 0.4)))
    z = np.zeros(n)
    h = {"t_s": t, "swing_angle_deg": swing, "swing_angle_est_deg": swing, "quad_x_m": x, "quad_y_m": z,
         "ref_x_m": x, "ref_y_m": z, "xy_error_m": z + 0.05, "f_oscil_0_N": z, "f_oscil_1_N": z, "f_oscil_2_N": z,
         "saturated": z, "quad_qw": z + 1.0, "quad_qx": z, "quad_qy": z, "quad_qz": z, "camera_ok": z + 1.0,
         "quad_vx_m_s": vx, "quad_vy_m_s": z, "quad_vz_m_s": z}
    return h


@pytest.mark.parametrize("v_end", [0.05, 1.0])
def test_metrics_over_the_window_and_the_rest_rule(v_end):
    """flight_metrics(window_end_s=10): the keys of `slungload sim` over the window only (the stop's 9 deg is
    not the thesis's residual), the stop measured apart, the hand-back state of the last row; handed back above
    HANDBACK_AT_REST_SPEED_M_S, an exit 0 becomes 1."""
    from companion.mavlink.flight_config import FlightResult
    from companion.mavlink.flight_report import flight_metrics
    from companion.params import VehicleParams

    counters = {"controller": "C", "stop_mode": "shaped", "stop_reason": "end of the thesis window, vehicle moving",
                "stop_start_s": 10.3, "stop_duration_s": 4.0}
    result = FlightResult(0, "done", _flight_history(v_end), {}, {}, counters)
    m = flight_metrics(result, VehicleParams.from_toml(None), scenario="sim2", maneuver_end_s=7.0, duration_s=10.0,
                       window_end_s=10.0)
    assert m["residual_swing_deg"] == pytest.approx(0.8) and m["sim_time_s"] == pytest.approx(10.0)
    assert m["thesis_window_end_s"] == 10.0 and m["flight_time_s"] == pytest.approx(16.3)
    assert m["stop_peak_swing_deg"] == pytest.approx(9.0) and m["stop_residual_swing_deg"] == pytest.approx(0.4)
    assert m["stop_distance_m"] == pytest.approx(6.0, abs=0.05)          # 3 m/s braked linearly over 4 s
    assert m["handback_speed_m_s"] == pytest.approx(v_end) and m["handback_swing_deg"] == pytest.approx(0.4)
    if v_end <= HANDBACK_AT_REST_SPEED_M_S:
        assert m["exit_code"] == 0 and m["handback_at_rest"] is True and m["stable"] is True
    else:
        assert m["exit_code"] == 1 and m["handback_at_rest"] is False and "handed back moving" in m["exit_reason"]
