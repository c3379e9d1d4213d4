"""Adaptive shaping (beyond the thesis): [shaper] adapt = true shapes each maneuver with the in-flight T_d.

Issue acceptance: a schedule shaped for the wrong cable (cable_length_m = 0.7 or 1.3 while the payload hangs on
the default 1.0 m cable; 8 m north at 2 s and back at 20 s, 6 s each). The first maneuver flies with the wrong
T_d and its swing lets the estimator converge; with adapt the residual swing after the second maneuver comes
within 20 % (+0.5 deg) of the same schedule planned with the closed-loop swing mode of the true cable
(adapt aims at the mode Controller C's loop excites, companion/closed_loop_mode.py).

"Back" is ``position_m = [0, 0, 0]``: a schedule's positions are relative to its start position, not to the
previous maneuver (companion/schedule.py). Until 2026-12-24 these tests flew ``[-8, 0, 0]``, a 16 m traverse
to 8 m south of the start; docs/shaping_trajectory.md keeps that harder flight's table.
"""
import functools
import warnings

import pytest

from companion.closed_loop_mode import ClosedLoopPredictor, closed_loop_mode
from companion.pendulum import point_mass_period
from companion.schedule import ManeuverScheduler, Schedule
from sim_bridge.sim.scenario import Scenario, simulate


def _scenario(kind: str, cable_m: float | None, adapt: bool, back_m: float = 0.0, period_s=None) -> Scenario:
    shaper = {"kind": kind}
    if period_s is not None:
        shaper["period_s"] = period_s
    else:
        shaper["cable_length_m"] = cable_m
    if adapt:
        shaper["adapt"] = True
    base = Scenario.load("sim2")
    sched = {"shaper": shaper, "maneuver": [
        {"start_s": 2.0, "duration_s": 6.0, "position_m": [8.0, 0.0, 0.0]},
        {"start_s": 20.0, "duration_s": 6.0, "position_m": [back_m, 0.0, 0.0]}]}
    sched = Schedule.from_dict(sched, source="<adapt test>")
    return base.replace(name=f"adapt-{kind}-{cable_m}", duration_s=32.0, schedule=sched, stop={"mode": "none"},
                        payload_relative_velocity_m_s=(0.0, 0.0, 0.0), quad_velocity_m_s=(0.0, 0.0, 0.0))


def _residual_after_second(res) -> float:
    t, swing = res.history["t_s"], res.history["swing_angle_deg"]
    return float(swing[t > 26.0].max())


@functools.lru_cache(maxsize=None)
def _true_closed_loop_plan(kind: str, back_m: float) -> float:
    """The reference: the same schedule planned with the closed-loop mode of the true cable (shaper at the
    predicted mode of Controller C, its swing prediction at the true pendulum, eq. (3.20))."""
    v = Scenario.load("sim2").vehicle()
    t_cl = closed_loop_mode(v, "C").period_s
    opts = {"swing_period_s": v.swing_period_s, "pendulum_length_m": v.pendulum_length_m}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _residual_after_second(simulate(_scenario(kind, None, False, back_m, period_s=t_cl), "C",
                                               controller_options=opts))


@pytest.mark.slow
@pytest.mark.parametrize("kind,back_m", [("zv", 0.0), ("2ei", 0.0), ("2ei", -8.0)])   # 8 m back; 16 m south
def test_adapted_second_maneuver_is_as_good_as_the_true_closed_loop_plan(kind, back_m):
    """Acceptance in sim: planned for 0.7 m and 1.3 m with adapt, the residual after the second maneuver
    is within 20 % (+0.5 deg) of the schedule planned with the closed-loop mode of the true cable. Measured
    (docs/shaping_trajectory.md): 8 m ZV 0.905 -> 0.937 / 0.925, 2EI 0.820 -> 0.819 / 0.818; 16 m 2EI 1.536 ->
    1.534 / 1.534 deg (16 m ZV, 1.693 -> 1.768 / 1.741, is in the docs' table, not in the suite)."""
    baseline = _true_closed_loop_plan(kind, back_m)
    v = Scenario.load("sim2").vehicle()
    predictor = ClosedLoopPredictor(v, "C")
    for cable_m in (0.7, 1.3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = simulate(_scenario(kind, cable_m, True, back_m), "C")
        assert res.metrics["stable"] is not False
        got = _residual_after_second(res)
        assert got <= 1.2 * baseline + 0.5, (cable_m, got, baseline)
        m = res.metrics
        periods, pendulum = m["maneuver_swing_periods_s"], m["maneuver_pendulum_periods_s"]
        prior = point_mass_period(cable_m, 9.8)
        assert m["shaping_target"] == "closed_loop" and m["swing_estimate_confident"]
        # the first maneuver: the closed-loop mode of the configured cable; the second: of the estimate
        assert periods[0] == pytest.approx(predictor.shaper_period_s(prior), abs=1e-3)
        assert pendulum[1] == pytest.approx(m["true_swing_period_s"], rel=0.02)      # the swing prediction's T_d
        assert periods[1] == pytest.approx(predictor.shaper_period_s(pendulum[1]), abs=2e-3)
        assert periods[1] < pendulum[1]                  # the closed loop swings faster than the pendulum


@pytest.mark.slow
def test_pendulum_target_still_available_and_worse_on_the_16_m_traverse():
    """adapt_target="pendulum" shapes the second maneuver for the estimated pendulum itself (the behaviour
    before the closed-loop mode): on the 16 m traverse 2EI from 1.3 m leaves more than the closed-loop target."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pend = simulate(_scenario("2ei", 1.3, True, -8.0), "C", adapt_target="pendulum")
    assert "shaping_target" not in pend.metrics
    assert pend.metrics["maneuver_swing_periods_s"][1] == pytest.approx(pend.metrics["true_swing_period_s"], rel=0.02)
    assert _residual_after_second(pend) > 1.3 * _true_closed_loop_plan("2ei", -8.0)


@pytest.mark.slow
def test_without_adapt_the_wrong_cable_stays_wrong():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(_scenario("2ei", 1.3, False), "C")
    assert _residual_after_second(res) > 2.0 * _true_closed_loop_plan("2ei", 0.0)   # measured: 3.33 against 0.82
    assert "maneuver_swing_periods_s" not in res.metrics


def test_scheduler_uses_the_estimate_only_for_maneuvers_planned_after_it():
    sched = Schedule.from_dict({"shaper": {"kind": "zv", "period_s": 2.0, "adapt": True}, "maneuver": [
        {"start_s": 0.0, "duration_s": 4.0, "position_m": [1.0, 0.0, 0.0]},
        {"start_s": 5.0, "duration_s": 4.0, "position_m": [0.0, 0.0, 0.0]}]})
    s = ManeuverScheduler(sched)
    s.start([0.0, 0.0, 0.0])
    s.reference(0.0)
    s.set_swing_period(1.5)
    s.reference(1.0)
    assert s.maneuver_periods_s == [2.0]          # the first keeps its plan
    s.reference(5.0)
    assert s.maneuver_periods_s == [2.0, 1.5]


@pytest.mark.parametrize("bad,match", [
    ({"kind": "zv", "period_s": 2.0, "adapt": "yes"}, "adapt: expected true or false"),
    ({"kind": "none", "adapt": True}, "no shaper to adapt"),
    ({"kind": "si", "frequency_range_hz": [0.4, 0.6], "adapt": True}, "covers a range already"),
    ({"kind": "si"}, "needs exactly one of"),
    ({"kind": "zv", "period_s": 2.0, "frequency_range_hz": [0.4, 0.6]}, "only kind = 'si' takes a range"),
    ({"kind": "si", "cable_length_range_m": [1.3, 0.7]}, "low < high"),
])
def test_bad_shaper_tables_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        Schedule.from_dict({"shaper": bad, "maneuver": [{"start_s": 0.0, "duration_s": 6.0,
                                                          "position_m": [1.0, 0.0, 0.0]}]}, source="s.toml")


def test_si_schedule_covers_a_cable_length_range():
    """kind = "si" with cable_length_range_m = [0.7, 1.3] (+-30 %): Algorithms 1, 2 and 4 fly it."""
    sched = Schedule.from_dict({"shaper": {"kind": "si", "cable_length_range_m": [0.7, 1.3]}, "maneuver": [
        {"start_s": 0.0, "duration_s": 6.0, "position_m": [8.0, 0.0, 0.0]}]})
    s = ManeuverScheduler(sched, g=9.8)
    assert s.shaper.kind == "si"
    s.start([0.0, 0.0, 0.0])
    out = s.reference(6.0)
    assert out.sample.position[0] == pytest.approx(8.0, abs=1e-9)
