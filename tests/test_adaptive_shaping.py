"""Adaptive shaping (beyond the thesis): [shaper] adapt = true shapes each maneuver with the in-flight T_d.

Issue acceptance: a schedule shaped for the wrong cable (cable_length_m = 0.7 or 1.3 while the payload hangs on
the default 1.0 m cable; 8 m north at 2 s and back at 20 s, 6 s each). The first maneuver flies with the wrong
T_d and its swing lets the estimator converge; with adapt the residual swing after the second maneuver comes
within 20 % (+0.5 deg) of the same schedule configured with the true 1.0 m.

"Back" is ``position_m = [0, 0, 0]``: a schedule's positions are relative to its start position, not to the
previous maneuver (companion/schedule.py). Until 2026-12-24 these tests flew ``[-8, 0, 0]``, a 16 m traverse
to 8 m south of the start; docs/shaping_trajectory.md keeps that harder flight's table.
"""
import warnings

import pytest

from companion.schedule import ManeuverScheduler, Schedule
from sim_bridge.scenario import Scenario, simulate


def _scenario(kind: str, cable_m: float, adapt: bool) -> Scenario:
    shaper = {"kind": kind, "cable_length_m": cable_m}
    if adapt:
        shaper["adapt"] = True
    base = Scenario.load("sim2")
    sched = {"shaper": shaper, "maneuver": [
        {"start_s": 2.0, "duration_s": 6.0, "position_m": [8.0, 0.0, 0.0]},
        {"start_s": 20.0, "duration_s": 6.0, "position_m": [0.0, 0.0, 0.0]}], "__source__": "<adapt test>"}
    return base.replace(name=f"adapt-{kind}-{cable_m}", duration_s=32.0, schedule=sched,
                        payload_relative_velocity_m_s=(0.0, 0.0, 0.0), quad_velocity_m_s=(0.0, 0.0, 0.0))


def _residual_after_second(res) -> float:
    t, swing = res.history["t_s"], res.history["swing_angle_deg"]
    return float(swing[t > 26.0].max())


@pytest.fixture(scope="module")
def baselines():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {k: _residual_after_second(simulate(_scenario(k, 1.0, False), "C")) for k in ("zv", "2ei")}


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["zv", "2ei"])
@pytest.mark.parametrize("cable_m", [0.7, 1.3])
def test_adapted_second_maneuver_is_as_good_as_the_true_cable(kind, cable_m, baselines):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(_scenario(kind, cable_m, True), "C")
    assert res.metrics["stable"]
    got = _residual_after_second(res)
    assert got <= 1.2 * baselines[kind] + 0.5
    periods = res.metrics["maneuver_swing_periods_s"]
    assert len(periods) == 2 and periods[0] == pytest.approx(2.0 * 3.14159265 * (cable_m / 9.8) ** 0.5, rel=1e-4)
    assert res.metrics["true_swing_period_s"] == pytest.approx(2.0567, abs=1e-3)
    if cable_m == 1.3:      # the wrong design swings enough to be confident before 20 s
        assert res.metrics["swing_estimate_confident"]
        assert periods[1] == pytest.approx(res.metrics["true_swing_period_s"], rel=0.02)


@pytest.mark.slow
def test_without_adapt_the_wrong_cable_stays_wrong(baselines):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(_scenario("2ei", 1.3, False), "C")
    assert _residual_after_second(res) > 2.0 * baselines["2ei"]      # measured: 3.33 deg against 1.09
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
