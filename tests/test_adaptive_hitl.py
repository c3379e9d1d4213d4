"""Adaptive shaping over MAVLink (hitl): the companion estimates T_d from the camera's LANDING_TARGET angles
(eqs. 5.1-5.10) and shapes the second maneuver with it; issue acceptance as in test_adaptive_shaping.py
(8 m north at 2 s and back to the start at 20 s, ``position_m = [0, 0, 0]``).

Measured (lockstep, Controller C): residual after the 2nd maneuver, planned for 1.0 m: ZV 1.14, 2EI 1.02 deg
(bounds 1.87, 1.73); planned for 1.3 m: ZV 3.09 -> 1.33, 2EI 6.16 -> 1.60 deg with adapt; planned for 0.7 m
with adapt: ZV 1.33, 2EI 1.60 deg. The estimate is 2.063-2.070 s (truth, eq. (3.20), 2.057 s).
docs/shaping_trajectory.md has the table, and the harder 16 m traverse these tests flew before.
"""
import asyncio

import pytest

from companion.pendulum import point_mass_period

from sim_bridge.hitl_cmd import load_target, run_hitl

SCHEDULE = """
[shaper]
kind = "{kind}"
cable_length_m = {cable}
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


def _fly(tmp_path, kind, cable, adapt):
    path = tmp_path / f"{kind}_{cable}_{adapt}.toml"
    path.write_text(SCHEDULE.format(kind=kind, cable=cable, adapt="adapt = true" if adapt else ""))
    sc, is_sched = load_target(str(path), hold_s=6.0)
    result, metrics = asyncio.run(run_hitl(sc, status=False, plots=False, is_schedule=is_sched))
    t, swing = result.history["t_s"], result.history["swing_angle_deg"]
    return result, metrics, float(swing[t > 26.0].max()), sc.vehicle().gravity_m_s2


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["zv", "2ei"])
def test_hitl_adapted_maneuver_matches_the_true_cable(kind, tmp_path):
    _, _, baseline, _ = _fly(tmp_path, kind, 1.0, False)
    for cable in (1.3, 0.7):
        result, metrics, adapted, g = _fly(tmp_path, kind, cable, True)
        assert result.exit_code == 0, (cable, result.reason)
        assert adapted <= 1.2 * baseline + 0.5, (cable, adapted, baseline)       # the bound
        periods = metrics["maneuver_swing_periods_s"]
        assert len(periods) == 2 and periods[0] == pytest.approx(point_mass_period(cable, g), abs=1e-4)
        assert metrics["swing_estimate_confident"]
        assert periods[1] == pytest.approx(metrics["true_swing_period_s"], rel=0.02)  # shaped with the estimate
