"""``stable`` is judged on every run from the whole history (companion/metrics.py,
docs/schedule.md "Stable"); a run too short to judge is ``stable: None`` and never exits 0."""
from __future__ import annotations

import numpy as np
import pytest

from companion.exitcodes import ExitCode, with_stability
from companion.metrics import MIN_JUDGE_S, SWING_END_LIMIT_DEG, compute_metrics

RATE_HZ = 100.0


def _history(duration_s: float, swing_fn, speed_m_s: float = 0.0):
    t = np.arange(0.0, duration_s, 1.0 / RATE_HZ)
    n = len(t)
    return {"t_s": t, "swing_angle_deg": swing_fn(t), "quad_x_m": np.zeros(n), "quad_y_m": np.zeros(n),
            "quad_vx_m_s": np.full(n, speed_m_s), "quad_vy_m_s": np.zeros(n), "quad_vz_m_s": np.zeros(n),
            "quad_qw": np.ones(n), "quad_qx": np.zeros(n), "quad_qy": np.zeros(n), "quad_qz": np.zeros(n)}


def _pendulum(amplitude):
    """|theta| of a 1 m pendulum (period 2.0 s) whose amplitude follows ``amplitude(t)``."""
    return lambda t: np.abs(amplitude(t) * np.sin(np.pi * t))


@pytest.mark.parametrize("hold_s", [2.0, 4.0])
def test_growing_swing_over_the_hold_is_not_stable(hold_s):
    """A swing growing from 10 to 75 deg over a 2 s or 4 s hold was once stable=True (the rule
    needed 4.0 s after the last maneuver). The maneuver ends at 3 s."""
    end = 3.0
    h = _history(end + hold_s, _pendulum(lambda t: np.interp(t, [0, end, end + hold_s], [5.0, 10.0, 75.0])))
    m = compute_metrics(h, controller="C", scenario="grow", maneuver_end_s=end, duration_s=end + hold_s - 0.01,
                        details=True)
    assert m["stable"] is False, m["stable_reason"]
    assert with_stability(ExitCode.OK, m["stable"]) == ExitCode.UNSTABLE


def test_large_swing_cut_before_4s_is_not_stable():
    """Sim 1 on a 0.2 m cable cut at 3.9 s: swing 69 deg and still 55 deg in the final second
    was once stable. A swing that large at the end is not stable, decaying or not."""
    h = _history(3.9, lambda t: np.abs((69.4 - 4.0 * t) * np.sin(2 * np.pi * t / 0.9)))
    m = compute_metrics(h, controller="C", scenario="sim1-0.2m", maneuver_end_s=0.0, details=True)
    assert m["stable"] is False and str(SWING_END_LIMIT_DEG).rstrip("0").rstrip(".") in m["stable_reason"]


def test_lossy_link_growth_in_the_last_second_is_not_stable():
    """A lossy-link fly run once ended (exit 0) with the swing growing 2.6 -> 11.5 deg within the last
    second of a 2 s hold."""
    end = 4.5
    h = _history(end + 2.0, _pendulum(lambda t: np.interp(t, [0, end, end + 1.0, end + 2.0], [1, 2.6, 2.6, 11.5])))
    m = compute_metrics(h, controller="C", scenario="lossy", maneuver_end_s=end)
    assert m["stable"] is False, m


def test_decaying_swing_is_stable_with_a_2s_hold():
    """The default 2 s hold is long enough to judge: a decaying residual swing is stable."""
    end = 4.5
    h = _history(end + 2.0, _pendulum(lambda t: 8.0 * np.exp(-0.4 * np.maximum(t - end, 0.0))))
    m = compute_metrics(h, controller="C", scenario="decay", maneuver_end_s=end, details=True)
    assert m["stable"] is True, m["stable_reason"]


def test_small_constant_swing_is_stable():
    """A small residual swing (below the growth floor) that neither grows nor decays is stable."""
    h = _history(6.0, _pendulum(lambda t: np.full_like(t, 2.0)))
    assert compute_metrics(h, controller="C", scenario="small", maneuver_end_s=2.0)["stable"] is True


def test_too_short_to_judge_is_none_and_not_0():
    """Fewer than MIN_JUDGE_S after the last maneuver: stable None (not judged), never exit 0."""
    end = 4.5
    h = _history(end + 0.5 * MIN_JUDGE_S, _pendulum(lambda t: np.full_like(t, 8.0)))
    m = compute_metrics(h, controller="C", scenario="short", maneuver_end_s=end, details=True)
    assert m["stable"] is None and "needed to judge" in m["stable_reason"]
    # judged by its end only: a swing within 5 deg in its last second is stable
    h1 = _history(end + 0.5 * MIN_JUDGE_S, _pendulum(lambda t: np.full_like(t, 1.0)))
    assert compute_metrics(h1, controller="C", scenario="short", maneuver_end_s=end)["stable"] is True
    assert with_stability(ExitCode.OK, m["stable"]) == ExitCode.UNSTABLE
    # ... unless something at any time already says False: a flip is judged however short the run
    h["quad_qx"] = np.where(h["t_s"] > 4.6, 1.0, 0.0)
    h["quad_qw"] = np.where(h["t_s"] > 4.6, 0.0, 1.0)
    assert compute_metrics(h, controller="C", scenario="short", maneuver_end_s=end)["stable"] is False


def test_handback_state_is_reported():
    """Item 3: the speed, tilt and swing at hand-back (the last row) are in the metrics."""
    h = _history(6.0, lambda t: np.full_like(t, 4.0), speed_m_s=8.0)
    h["quad_qx"] = np.full_like(h["t_s"], np.sin(np.radians(10.0) / 2))
    h["quad_qw"] = np.full_like(h["t_s"], np.cos(np.radians(10.0) / 2))
    m = compute_metrics(h, controller="C", scenario="moving", maneuver_end_s=2.0, details=True)
    assert m["handback_speed_m_s"] == pytest.approx(8.0)
    assert m["handback_tilt_deg"] == pytest.approx(10.0)
    assert m["handback_swing_deg"] == pytest.approx(4.0)


def test_scenario_cut_mid_maneuver_is_judged_by_the_rules_at_any_time():
    """A sim/hitl scenario shorter than its schedule (e.g. sim2 cut at 2 s, Controller C's deliberate 18 deg
    reference swing) has no end to judge; a flip during it is still unstable."""
    h = _history(2.0, _pendulum(lambda t: np.full_like(t, 18.0)))
    m = compute_metrics(h, controller="C", scenario="cut", maneuver_end_s=7.0, details=True)
    assert m["stable"] is True and "mid-maneuver" in m["stable_reason"]
    h["quad_qx"] = np.where(h["t_s"] > 1.5, 1.0, 0.0)
    h["quad_qw"] = np.where(h["t_s"] > 1.5, 0.0, 1.0)
    assert compute_metrics(h, controller="C", scenario="cut", maneuver_end_s=7.0)["stable"] is False
