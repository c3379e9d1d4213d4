"""Adaptive shaping over MAVLink (hitl): the companion estimates T_d from the camera's LANDING_TARGET angles
(eqs. 5.1-5.10) and shapes the second maneuver for the closed-loop swing mode of that pendulum
(companion/closed_loop_mode.py); acceptance as in test_adaptive_shaping.py (8 m north at 2 s and back to the
start at 20 s, ``position_m = [0, 0, 0]``): within 20 % (+0.5 deg) of the schedule planned with the closed-loop
mode of the true cable.

Measured (lockstep, Controller C, --output actuator): planned with the true cable's closed-loop mode
(1.970 s): ZV 1.047, 2EI 0.898 deg; planned for 0.7 / 1.3 m with adapt: ZV 1.075 / 1.069, 2EI 0.910 / 0.908 deg.
docs/shaping_trajectory.md has the table, the 16 m traverse and the setpoint level.
"""
import asyncio

import pytest

from companion.pendulum import point_mass_period

from sim_bridge.hitl.command import load_target, run_hitl

SCHEDULE = """
[shaper]
kind = "{kind}"
{period}
{adapt}

[[maneuver]]
start_s = 2.0
duration_s = 6.0
position_m = [8.0, 0.0, 0.0]

[[maneuver]]
start_s = 20.0
duration_s = 6.0
position_m = [0.0, 0.0, 0.0]
"""


def _fly(tmp_path, kind, cable, adapt, period_s=None):
    path = tmp_path / f"{kind}_{cable}_{adapt}.toml"
    period = f"period_s = {float(period_s)!r}" if period_s is not None else f"cable_length_m = {cable}"
    path.write_text(SCHEDULE.format(kind=kind, period=period, adapt="adapt = true" if adapt else ""))
    sc, is_sched = load_target(str(path), hold_s=6.0)
    result, metrics = asyncio.run(run_hitl(sc, status=False, plots=False, is_schedule=is_sched))
    t, swing = result.history["t_s"], result.history["swing_angle_deg"]
    return result, metrics, float(swing[t > 26.0].max()), sc.vehicle().gravity_m_s2


@pytest.mark.slow
@pytest.mark.parametrize("kind, cable", [("zv", 1.3), ("2ei", 0.7)])
def test_hitl_adapted_maneuver_matches_the_true_closed_loop_plan(kind, cable, tmp_path):
    """One planning error per shaper here, the long cable for ZV and the short for 2EI (each case is two ~30 s
    lockstep flights: suite time); tests/unit/companion/test_adaptive_shaping.py runs all four in sim and
    docs/shaping_trajectory.md's table has all four in hitl."""
    from companion.closed_loop_mode import ClosedLoopPredictor, closed_loop_mode
    from companion.params import VehicleParams

    v = VehicleParams.from_toml(None)
    _, _, baseline, _ = _fly(tmp_path, kind, 1.0, False, period_s=closed_loop_mode(v, "C").period_s)
    predictor = ClosedLoopPredictor(v, "C")
    for cable in (cable,):
        result, metrics, adapted, g = _fly(tmp_path, kind, cable, True)
        assert result.exit_code == 0, (cable, result.reason)
        assert adapted <= 1.2 * baseline + 0.5, (cable, adapted, baseline)       # the acceptance bound
        periods, pendulum = metrics["maneuver_swing_periods_s"], metrics["maneuver_pendulum_periods_s"]
        assert metrics["shaping_target"] == "closed_loop" and metrics["swing_estimate_confident"]
        assert periods[0] == pytest.approx(predictor.shaper_period_s(point_mass_period(cable, g)), abs=1e-3)
        assert pendulum[1] == pytest.approx(metrics["true_swing_period_s"], rel=0.02)  # the estimate
        assert periods[1] == pytest.approx(predictor.shaper_period_s(pendulum[1]), abs=2e-3)
