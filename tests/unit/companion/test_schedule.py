"""Maneuver scheduler, thesis Algorithm 4 (sec. 5.1), and the schedule TOML format."""
import math
import warnings

import numpy as np
import pytest

from companion import schedule as S

TD = 1.4192   # thesis T_d for the 0.5 m cable (sec. 2.3.3)


def sched(maneuvers, kind="zv", **shaper):
    sh = {"kind": kind, **shaper}
    if kind != "none" and "period_s" not in sh and "cable_length_m" not in sh:
        sh["period_s"] = TD
    return S.Schedule.from_dict({"shaper": sh, "maneuver": maneuvers}, source="test.toml")


TWO = [
    {"start_s": 1.0, "duration_s": 5.0, "position_m": [5.0, 0.0, 0.0], "velocity_m_s": [1.0, 0.0, 0.0]},
    {"start_s": 8.0, "duration_s": 4.5, "position_m": [10.0, 2.0, -1.0]},
]


# ---------------------------------------------------------------- file format

def test_example_schedule_loads_and_is_flyable_from_hover():
    """The shipped example (companion/data/example_schedule.toml) parses; it starts from hover
    (first maneuver after t = 0) and ends at rest, with increasing start times."""
    s = S.load_schedule(S.example_schedule_path())
    assert s.shaper.kind == "2ei" and s.shaper.period_s is None
    assert len(s.maneuvers) == 3 and s.maneuvers[0].start_s > 0
    assert s.maneuvers[-1].velocity_m_s == (0.0, 0.0, 0.0)
    assert all(a.start_s < b.start_s for a, b in zip(s.maneuvers, s.maneuvers[1:]))
    assert s.end_time_s == pytest.approx(26.0)
    assert str(S.example_schedule_path()) in s.source


GOOD = """
[shaper]
kind = "ZV"
period_s = 1.4192
[[maneuver]]
start_s = 1.0
duration_s = 5.0
position_m = [1.0, 2.0, 0.0]
[[maneuver]]
start_s = 3.0
duration_s = 5.0
position_m = [0.0, 0.0, 0.0]
velocity_m_s = [1.0, 0.0, 0.0]
"""


@pytest.mark.parametrize("edit, message", [
    (('velocity_m_s = [1.0, 0.0, 0.0]', 'velocity_m_s = [1.0, 0.0]'),
     "maneuver 2: velocity_m_s: expected 3 finite numbers"),
    (('velocity_m_s = [1.0, 0.0, 0.0]', 'velocity_m_s = [1.0, nan, 0.0]'),
     "maneuver 2: velocity_m_s: expected 3 finite numbers"),
    (('position_m = [1.0, 2.0, 0.0]', 'position_m = [1.0, "a", 0.0]'),
     "maneuver 1: position_m: expected 3 finite numbers"),
    (('duration_s = 5.0\nposition_m = [0.0', 'duration_s = -5.0\nposition_m = [0.0'),
     "maneuver 2: duration_s: must be > 0"),
    (('duration_s = 5.0\nposition_m = [1.0', 'duration_s = 0\nposition_m = [1.0'),
     "maneuver 1: duration_s: must be > 0"),
    (('start_s = 3.0', 'start_s = 1.0'), "maneuver 2: start_s: start times must increase"),
    (('start_s = 3.0', 'start_s = 0.5'), "maneuver 2: start_s: start times must increase"),
    (('kind = "ZV"', 'kind = "zvx"'), r"\[shaper\]: kind: unknown shaper 'zvx'"),
    (('duration_s = 5.0\nposition_m = [0.0', 'duraton_s = 5.0\nposition_m = [0.0'),
     "maneuver 2: unknown key"),
    (('period_s = 1.4192', 'periods = 1.4192'), r"\[shaper\]: unknown key\(s\) 'periods'"),
    (('[shaper]', 'nmae = "x"\n[shaper]'), "unknown key\\(s\\) 'nmae'"),
    (('period_s = 1.4192', 'period_s = -1.0'), r"\[shaper\]: period_s: must be > 0"),
    (('position_m = [1.0, 2.0, 0.0]\n', ''), "maneuver 1: position_m: missing"),
    (('[[maneuver]]', '[[maneuvers]]'), "unknown key"),
    (('start_s = 1.0', 'start_s = 1.0 ='), "not valid TOML"),
])
def test_bad_schedule_file_errors_name_file_maneuver_and_field(tmp_path, edit, message):
    """Contract: a bad schedule file gets a ValueError naming the file, the maneuver (1-based) and the field."""
    old, new = edit
    assert old in GOOD
    path = tmp_path / "sched.toml"
    path.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ValueError, match=message) as info:
        S.load_schedule(path)
    assert str(info.value).startswith(f"{path}: ")


def test_good_file_parses_with_defaults(tmp_path):
    """Velocity/acceleration default to zero (end at rest); kind is case-insensitive; vtol 0.05, zeta 0."""
    path = tmp_path / "sched.toml"
    path.write_text(GOOD)
    s = S.load_schedule(path)
    assert s.shaper == S.ShaperSpec("zv", 1.4192, None, 0.05, 0.0)
    assert s.maneuvers[0].velocity_m_s == (0.0, 0.0, 0.0)
    assert s.maneuvers[1].velocity_m_s == (1.0, 0.0, 0.0)
    assert s.maneuvers[0].end_s == 6.0


def test_missing_file_and_empty_schedule_are_value_errors(tmp_path):
    """Contract: unreadable file or no maneuvers -> ValueError with the file name."""
    with pytest.raises(ValueError, match="nope.toml: cannot read"):
        S.load_schedule(tmp_path / "nope.toml")
    p = tmp_path / "empty.toml"
    p.write_text('[shaper]\nkind = "none"\n')
    with pytest.raises(ValueError, match="empty.toml: no \\[\\[maneuver\\]\\]"):
        S.load_schedule(p)


# ---------------------------------------------------------------- shaper period

def test_shaper_period_file_wins_then_cable_length_then_caller():
    """T_d from the file's period_s, else eq. (2.56) from cable_length_m, else the caller's (eq. (3.20)) value."""
    m = [TWO[0]]
    assert S.ManeuverScheduler(sched(m, period_s=1.1354), period_s=2.0).period_s == 1.1354
    sc = S.ManeuverScheduler(sched(m, cable_length_m=0.5), period_s=2.0, g=9.80)
    assert sc.period_s == pytest.approx(2 * math.pi * math.sqrt(0.5 / 9.80), rel=1e-12)
    sh = S.Schedule.from_dict({"shaper": {"kind": "2ei"}, "maneuver": m}, "x.toml")
    assert S.ManeuverScheduler(sh, period_s=1.5).shaper.duration == pytest.approx(2.25)
    with pytest.raises(ValueError, match="period_s"):
        S.ManeuverScheduler(sh)
    assert S.ManeuverScheduler(sched(m, kind="none")).shaper is None


def test_short_maneuver_warns_or_fails_at_construction():
    """Sec. 2.3: T_U <= T_S still works but is aggressive -> a warning naming the maneuver; a maneuver
    not longer than the shaper (T_U <= 0) cannot be planned -> ValueError before flight, not at its trigger."""
    with pytest.raises(ValueError, match="test.toml: maneuver 1: duration_s"):
        S.ManeuverScheduler(sched([{"start_s": 0.0, "duration_s": 2.0, "position_m": [1.0, 0.0, 0.0]}],
                                  kind="2ei"))
    m = [{"start_s": 0.0, "duration_s": 3.0, "position_m": [1.0, 0.0, 0.0]}]
    with pytest.warns(UserWarning, match="maneuver 1"):
        S.ManeuverScheduler(sched(m, kind="2ei"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        S.ManeuverScheduler(sched([dict(m[0], duration_s=4.3)], kind="2ei"))   # 4.3 s > 2 T_S = 4.258 s


# ---------------------------------------------------------------- Algorithm 4

def test_holds_start_position_before_first_maneuver():
    """Algorithm 4: t_global < T_start^1 -> r^dq = r_start, v = a = jerk = snap = 0, whatever is measured."""
    sc = S.ManeuverScheduler(sched(TWO))
    r0 = np.array([1.0, -2.0, -3.0])
    sc.start(r0)
    for t in (0.0, 0.3, 0.999):
        out = sc.reference(t, position=r0 + 0.4, velocity=[1.0, 2.0, 3.0], acceleration=[1.0, 1.0, 1.0])
        assert np.array_equal(out.sample.position, r0)
        for f in ("velocity", "acceleration", "jerk", "snap"):
            assert np.array_equal(getattr(out.sample, f), np.zeros(3))
        assert out.maneuver_index == 0 and not out.maneuvering and not out.new_maneuver
        assert out.trajectory is None and out.n_maneuvers == 2
        assert out.t_maneuver_s == pytest.approx(t - 1.0)


def test_plans_from_measured_state_when_triggered():
    """Algorithm 4: the maneuver is planned from the latest measured state: the shaped trajectory's
    t = 0 equals the measured position, velocity and acceleration (1e-9); its end is r_start + position_m."""
    sc = S.ManeuverScheduler(sched(TWO, kind="2ei"))
    r0 = np.array([1.0, -2.0, -3.0])
    sc.start(r0)
    p, v, a = r0 + [0.1, -0.05, 0.02], np.array([0.2, 0.1, -0.1]), np.array([0.3, -0.2, 0.1])
    out = sc.reference(1.004, p, v, a)
    assert out.new_maneuver and out.maneuver_index == 1 and out.maneuvering
    assert out.t_maneuver_s == pytest.approx(0.004)           # clock starts at T_start (Algorithm 4)
    s0 = out.trajectory.sample(0.0)
    for got, want in ((s0.position, p), (s0.velocity, v), (s0.acceleration, a)):
        assert np.allclose(got, want, atol=1e-9, rtol=0)
    assert np.allclose(out.sample.position, out.trajectory.sample(0.004).position, atol=1e-15)
    se = out.trajectory.sample(5.0)
    assert np.allclose(se.position, r0 + [5.0, 0.0, 0.0], atol=1e-9)
    assert np.allclose(se.velocity, [1.0, 0.0, 0.0], atol=1e-9)
    assert np.allclose(se.acceleration, 0.0, atol=1e-9)
    nxt = sc.reference(1.5, p + 5, v + 5, a + 5)   # measurement ignored between triggers
    assert not nxt.new_maneuver and nxt.trajectory is out.trajectory
    assert np.allclose(nxt.sample.position, out.trajectory.sample(0.5).position, atol=1e-15)


def test_unmeasured_acceleration_uses_the_current_reference():
    """Documented choice: acceleration=None -> the acceleration of the reference in force at the trigger
    (zero while holding; the interrupted trajectory's otherwise), keeping a^dq continuous."""
    m = [{"start_s": 0.0, "duration_s": 4.0, "position_m": [5.0, 0.0, 0.0]},
         {"start_s": 1.5, "duration_s": 4.0, "position_m": [0.0, 5.0, 0.0]}]
    sc = S.ManeuverScheduler(sched(m))
    sc.start([0.0, 0.0, 0.0])
    out = sc.reference(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], None)
    assert np.allclose(out.trajectory.sample(0.0).acceleration, 0.0, atol=1e-12)
    before = out.trajectory.sample(1.5)
    out2 = sc.reference(1.5, before.position, before.velocity, None)
    assert out2.new_maneuver and out2.maneuver_index == 2
    assert np.allclose(out2.trajectory.sample(0.0).acceleration, before.acceleration, atol=1e-9)
    assert np.allclose(out2.sample.acceleration, before.acceleration, atol=1e-9)
    assert np.linalg.norm(before.acceleration) > 0.5   # a real interruption, mid-acceleration


def test_interruption_by_the_next_maneuver():
    """Algorithm 4 / sec. 5.1: T_start^2 - T_start^1 < T_F^1 interrupts maneuver 1; maneuver 2 is planned
    from the state measured then and its t_eval counts from T_start^2."""
    m = [{"start_s": 0.0, "duration_s": 6.0, "position_m": [10.0, 0.0, 0.0]},
         {"start_s": 3.0, "duration_s": 5.0, "position_m": [10.0, 10.0, 0.0]}]
    sc = S.ManeuverScheduler(sched(m, kind="zvd"))
    sc.start(np.zeros(3))
    first = sc.reference(0.0, np.zeros(3), np.zeros(3), np.zeros(3))
    mid = sc.reference(2.99, np.zeros(3), np.zeros(3))
    assert mid.maneuver_index == 1 and mid.maneuvering and mid.t_maneuver_s < 6.0
    meas = first.trajectory.sample(3.01)
    p = meas.position + [0.05, -0.02, 0.0]       # imperfect tracking
    out = sc.reference(3.01, p, meas.velocity, meas.acceleration)
    assert out.new_maneuver and out.maneuver_index == 2 and out.trajectory is not first.trajectory
    assert out.t_maneuver_s == pytest.approx(0.01)
    assert np.allclose(out.trajectory.sample(0.0).position, p, atol=1e-9)
    assert np.allclose(out.trajectory.sample(5.0).position, [10.0, 10.0, 0.0], atol=1e-9)


def test_gap_between_maneuvers_keeps_the_extension():
    """Sec. 5.1 / eq. (2.30): in a gap the last trajectory's constant-acceleration extension keeps
    supplying the reference; a maneuver ending at velocity v keeps flying at v."""
    sc = S.ManeuverScheduler(sched(TWO))
    sc.start(np.zeros(3))
    sc.reference(1.0, np.zeros(3), np.zeros(3), np.zeros(3))
    for t in (6.001, 6.5, 7.9):
        out = sc.reference(t, None, None)
        assert out.maneuver_index == 1 and not out.maneuvering and not out.new_maneuver
        assert np.allclose(out.sample.position, [5.0 + (t - 6.0), 0.0, 0.0], atol=1e-9)
        assert np.allclose(out.sample.velocity, [1.0, 0.0, 0.0], atol=1e-9)
        assert np.allclose(out.sample.acceleration, 0.0, atol=1e-9)
    assert not sc.finished(12.4) and sc.finished(12.6) and sc.end_time_s == 12.5


def test_reference_is_continuous_when_a_maneuver_ends():
    """The reference (position, velocity, acceleration) is continuous across a maneuver's end T_F."""
    sc = S.ManeuverScheduler(sched(TWO, kind="2ei"))
    sc.start(np.zeros(3))
    sc.reference(1.0, np.zeros(3), np.zeros(3), np.zeros(3))
    eps = 1e-7
    a = sc.reference(6.0 - eps).sample
    at_end = sc.reference(6.0)
    b = sc.reference(6.0 + eps).sample
    assert np.allclose(a.position, b.position, atol=1e-6)
    assert np.allclose(a.velocity, b.velocity, atol=1e-5)
    assert np.allclose(a.acceleration, b.acceleration, atol=1e-4)
    assert at_end.maneuvering and not sc.reference(6.0 + 1e-6).maneuvering


def test_nonzero_end_acceleration_keeps_maneuvering():
    """SchedulerOutput.maneuvering stays True after a maneuver that ends accelerating (the extension
    of eq. (2.30) keeps accelerating)."""
    m = [{"start_s": 0.0, "duration_s": 3.0, "position_m": [2.0, 0.0, 0.0],
          "velocity_m_s": [1.0, 0.0, 0.0], "acceleration_m_s2": [0.2, 0.0, 0.0]}]
    sc = S.ManeuverScheduler(sched(m))
    sc.start(np.zeros(3))
    sc.reference(0.0, np.zeros(3), np.zeros(3), np.zeros(3))
    out = sc.reference(10.0)
    assert out.maneuvering
    assert np.allclose(out.sample.velocity, [1.0 + 0.2 * 7.0, 0, 0], atol=1e-9)


def test_several_maneuvers_due_at_once_plan_only_the_latest():
    """A pause in the calls spanning several start times plans the latest due maneuver."""
    m = [{"start_s": 1.0, "duration_s": 4.0, "position_m": [1.0, 0.0, 0.0]},
         {"start_s": 2.0, "duration_s": 4.0, "position_m": [2.0, 0.0, 0.0]},
         {"start_s": 3.0, "duration_s": 4.0, "position_m": [3.0, 0.0, 0.0]}]
    sc = S.ManeuverScheduler(sched(m))
    sc.start(np.zeros(3))
    out = sc.reference(2.5, np.zeros(3), np.zeros(3), np.zeros(3))
    assert out.maneuver_index == 2 and out.new_maneuver
    assert np.allclose(out.trajectory.sample(4.0).position, [2.0, 0.0, 0.0], atol=1e-9)


def test_nonfinite_measurement_falls_back_to_the_reference():
    """Sensor dropout at a trigger: the missing quantities come from the reference in force, and the
    output names them."""
    sc = S.ManeuverScheduler(sched(TWO))
    r0 = np.array([0.0, 0.0, -2.0])
    sc.start(r0)
    out = sc.reference(1.0, [np.nan, 0.0, 0.0], [0.0, 0.0, 0.0], [np.inf, 0, 0])
    assert out.measurement_fallback == ("position", "acceleration")
    assert np.allclose(out.trajectory.sample(0.0).position, r0, atol=1e-12)


def test_perfect_tracking_flies_the_example_schedule_to_its_end_states():
    """Closed loop with perfect tracking (measured state = reference in force): maneuver k+1, which starts
    as maneuver k ends, is planned from exactly maneuver k's end state r_start + position_m, velocity,
    acceleration; the last one ends at rest at r_start + its position_m."""
    s = S.load_schedule(S.example_schedule_path())
    sc = S.ManeuverScheduler(s, period_s=2.0)
    r0 = np.array([3.0, -1.0, -1.5])
    sc.start(r0)
    dt = 0.01
    traj, t_start = None, 0.0
    starts = []
    for k in range(int(round(28.0 / dt)) + 1):
        t = k * dt
        if traj is None:
            meas = (r0, np.zeros(3), np.zeros(3))
        else:
            x = traj.sample(t - t_start)
            meas = (x.position, x.velocity, x.acceleration)
        out = sc.reference(t, *meas)
        if out.new_maneuver:
            starts.append((out.maneuver_index, out.trajectory.sample(0.0)))
            traj, t_start = out.trajectory, s.maneuvers[out.maneuver_index - 1].start_s
    assert [i for i, _ in starts] == [1, 2, 3]
    for (i, x0) in starts[1:]:
        prev = s.maneuvers[i - 2]
        assert np.allclose(x0.position, r0 + prev.position_m, atol=1e-9)
        assert np.allclose(x0.velocity, prev.velocity_m_s, atol=1e-9)
        assert np.allclose(x0.acceleration, prev.acceleration_m_s2, atol=1e-9)
    assert np.allclose(out.sample.position, r0 + s.maneuvers[-1].position_m, atol=1e-9)
    assert np.allclose(out.sample.velocity, 0.0, atol=1e-9) and sc.finished(28.0)


def test_contract_errors():
    """Contract: reference() before start(), time going backwards, bad start position -> clear errors."""
    sc = S.ManeuverScheduler(sched(TWO))
    with pytest.raises(RuntimeError, match="start"):
        sc.reference(0.0)
    with pytest.raises(ValueError, match="start_position"):
        sc.start([0.0, np.nan, 0.0])
    sc.start(np.zeros(3))
    sc.reference(2.0, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="t_global"):
        sc.reference(1.0)


# ---------------------------------------------------------------- one loader

SHAPED = '[shaper]\nkind = "2ei"\n[[maneuver]]\nstart_s = 2.0\nduration_s = DUR\nposition_m = [5.0, 0.0, 0.0]\n'


@pytest.mark.parametrize("content, message", [
    (SHAPED.replace("DUR", "2.0"), r"maneuver 1: duration_s: 2.0 s must exceed the 2ei shaper duration"),
    ("a = " + "[" * 3000 + "]" * 3000 + "\n", "nested 3000 deep"),
    (b"\x7fELF\x02\x01\x01\x00\x00\x00\xd0\xff", "not a text \\(UTF-8\\) TOML file"),
    (SHAPED.replace("DUR", "8.0") + "[limits]\nmax_tilt_deg = -3\n", r"\[limits\]: max_tilt_deg: must be >= 0"),
    (SHAPED.replace("DUR", "8.0") + "[limits]\nmax_tilt = 3\n", r"\[limits\]: unknown key\(s\) 'max_tilt'"),
    (SHAPED.replace("DUR", "8.0") + '[limits]\non_breach = "crash"\n', r"on_breach: expected one of HOLD, LAND"),
])
def test_every_bad_file_is_one_line_naming_the_file(tmp_path, content, message):
    """Every schedule failure is a one-line ValueError starting with the file name (no RecursionError,
    no UnicodeDecodeError, no error only the scheduler would find)."""
    f = tmp_path / "bad.toml"
    (f.write_bytes if isinstance(content, bytes) else f.write_text)(content)
    with pytest.raises(ValueError, match=message) as exc:
        S.load_schedule(f, period_s=2.056)
    msg = str(exc.value)
    assert msg.startswith(f"{f}: ") and "\n" not in msg


def test_limits_table_is_kept():
    s = S.Schedule.from_dict({"shaper": {"kind": "none"}, "limits": {"max_tilt_deg": 30, "on_breach": "land"},
                              "maneuver": [{"start_s": 0.0, "duration_s": 3.0, "position_m": [1, 0, 0]}]})
    assert s.limits_dict == {"max_tilt_deg": 30.0, "on_breach": "LAND"}


def test_validator_rejects_a_replan_and_keeps_the_old_plan():
    """A replan that fails the validator raises ReplanRejected and is not adopted."""
    calls = []

    def validator(index, traj, t_start, t_until, r_start):
        calls.append((index, t_start, t_until))
        return ["max_tilt_deg: too much"] if index == 2 else []

    sch = S.ManeuverScheduler(sched(TWO), validator=validator)
    sch.start([0.0, 0.0, 0.0])
    out = sch.reference(1.0, [0, 0, 0], [0, 0, 0])
    assert out.maneuver_index == 1 and calls == [(1, 1.0, 8.0)]
    with pytest.raises(S.ReplanRejected, match="replan of maneuver 2 at t = 8.00 s failed the check: max_tilt"):
        sch.reference(8.0, [5, 0, 0], [1, 0, 0])
    assert calls[-1] == (2, 8.0, None)


def test_a_schedule_written_as_tables_reads_back_equal():
    """``Schedule.to_dict`` (what hitl writes for fly, what a sweep edits) is ``from_dict``'s input: every shipped
    schedule and scenario schedule round-trips, limits and shaper options included."""
    from companion.schedule import Schedule, example_schedule_path, load_schedule
    s = load_schedule(example_schedule_path())
    assert Schedule.from_dict(s.to_dict(), source=s.source) == s
    rich = Schedule.from_dict({"name": "n", "description": "d",
                               "shaper": {"kind": "si", "vtol": 0.1, "cable_length_range_m": [0.7, 1.3]},
                               "maneuver": [{"start_s": 1.0, "duration_s": 6.0, "position_m": [3.0, -1.0, 0.5],
                                             "velocity_m_s": [0.5, 0.0, 0.0]}],
                               "limits": {"max_tilt_deg": 20.0, "on_breach": "STOP"}}, source="rich")
    d = rich.to_dict()
    assert Schedule.from_dict(d, source="rich") == rich
    assert d["shaper"] == {"kind": "si", "vtol": 0.1, "cable_length_range_m": [0.7, 1.3]}
    assert d["limits"] == {"max_tilt_deg": 20.0, "on_breach": "STOP"}
