"""Pre-flight check (companion/preflight.py) and `slungload check` (companion/check_cmd.py).

Each absurd-but-well-formed schedule is refused with one line per failing maneuver
naming the limit, the worst value and when; the shipped example and thesis Sims 2, 3, 5, 6
(sec. 3.4.3, 4.3) pass."""
import math

import pytest

from companion.cli import main
from companion.envelope import Envelope
from companion.params import VehicleParams
from companion.preflight import check_schedule
from companion.schedule import Schedule, example_schedule_path

V = VehicleParams.from_toml(None)
ENV = Envelope.from_vehicle(V)


def _sched(**m):
    man = {"start_s": 2.0, "duration_s": 8.0, "position_m": [0.0, 0.0, 0.0], **m}
    return Schedule.from_dict({"shaper": {"kind": "2ei"}, "maneuver": [man]}, source="s.toml")


def _check(s, start=(0.0, 0.0, -10.0), v0=(0.0, 0.0, 0.0), env=ENV):
    return check_schedule(s, env, period_s=V.swing_period_s, g=V.gravity_m_s2, start_position=start,
                          start_velocity=v0, end_s=s.end_time_s + 2.0)


@pytest.mark.parametrize("maneuver, limits", [
    ({"position_m": [40.0, 0.0, 0.0], "velocity_m_s": [80.0, 0.0, 0.0]}, {"max_horizontal_speed_m_s"}),
    ({"position_m": [0.0, 0.0, -500.0]}, {"max_climb_speed_m_s", "thrust_max_m_s2"}),
    ({"position_m": [1e9, 0.0, 0.0]}, {"max_distance_from_start_m", "max_horizontal_speed_m_s"}),
    ({"position_m": [0.0, 0.0, 40.0]}, {"min_quad_height_m", "min_payload_height_m"}),
])
def test_absurd_schedules_are_refused(maneuver, limits):
    r = _check(_sched(**maneuver))
    assert not r.ok
    assert limits <= {v.limit for v in r.violations}
    lines = r.lines()
    assert len(lines) == 1 and lines[0].startswith("s.toml: maneuver 1: ")
    assert all(f"at t = " in line for line in lines)


def test_worst_value_and_time_are_the_planned_ones():
    """40 m below the start from 10 m: the quadrotor ends 30 m under the ground at the maneuver's end."""
    r = _check(_sched(position_m=[0.0, 0.0, 40.0]))
    v = {x.limit: x for x in r.violations}
    assert v["min_quad_height_m"].value == pytest.approx(-30.0, abs=1e-6)
    assert v["min_quad_height_m"].t_s == pytest.approx(10.0, abs=0.011)
    assert v["min_payload_height_m"].value == pytest.approx(-31.2, abs=1e-6)


def test_payload_floor_is_below_the_quadrotor_floor():
    """Descending to 2.5 m keeps the quadrotor above its 2 m floor, but the payload (1.2 m below) goes
    under its 0.5 m floor... only when the floor is raised: 1.3 m > 0.5 m passes, a [limits] 2 m does not."""
    s = _sched(position_m=[0.0, 0.0, 7.5], duration_s=12.0)
    assert _check(s).ok
    tight = ENV.tightened({"min_payload_height_m": 2.0}, "s.toml")
    r = _check(s, env=tight)
    assert [v.limit for v in r.violations] == ["min_payload_height_m"]
    assert r.violations[0].value == pytest.approx(1.3, abs=1e-6)


def test_example_and_thesis_sims_pass():
    from sim_bridge.sim.scenario import Scenario
    from companion.schedule import load_schedule
    s = load_schedule(example_schedule_path(), V.swing_period_s)
    assert _check(s).ok
    for name in ("sim2", "sim3", "sim5", "sim6"):
        sc = Scenario.load(name)
        veh = sc.vehicle()
        s = sc.schedule
        r = check_schedule(s, Envelope.from_vehicle(veh), period_s=veh.swing_period_s, g=veh.gravity_m_s2,
                           start_position=(0, 0, -10), start_velocity=sc.quad_velocity_m_s, end_s=sc.duration_s)
        assert r.ok, r.lines()


def test_later_maneuvers_start_from_the_nominal_state():
    """Maneuver 2 is planned from maneuver 1's reference at its start (perfect tracking): an
    interruption at speed; the planned reference is continuous in position and velocity."""
    s = Schedule.from_dict({"shaper": {"kind": "2ei"}, "maneuver": [
        {"start_s": 1.0, "duration_s": 8.0, "position_m": [20.0, 0, 0], "velocity_m_s": [3.0, 0, 0]},
        {"start_s": 6.0, "duration_s": 8.0, "position_m": [30.0, 0, 0]}]}, source="s.toml")
    r = _check(s)
    assert r.ok
    import numpy as np
    v = r.planned["velocity"]
    assert np.max(np.abs(np.diff(v[:, 0]))) < 0.05          # no jump at the interruption (0.01 s steps)


def test_check_command(tmp_path, capsys):
    bad = tmp_path / "climb.toml"
    bad.write_text('[shaper]\nkind = "2ei"\n[[maneuver]]\nstart_s = 2.0\nduration_s = 8.0\n'
                   'position_m = [0.0, 0.0, -500.0]\n')
    assert main(["check", str(bad), "--out", str(tmp_path / "o")]) == 2
    out = capsys.readouterr().out
    assert f"{bad}: maneuver 1: " in out and "max_climb_speed_m_s: 141.1 m/s > 3 m/s at t = 6.00 s" in out
    assert (tmp_path / "o" / "planned_trajectory.png").stat().st_size > 1000
    assert main(["check", str(example_schedule_path()), "--no-plots"]) == 0
    assert "pass the pre-flight check" in capsys.readouterr().out
    # PX4 parameters other than the defaults (as read from the vehicle): the 3 m/s example fails at 1 m/s
    assert main(["check", str(example_schedule_path()), "--no-plots", "--param", "MPC_XY_VEL_MAX=1"]) == 2
    assert "max_horizontal_speed_m_s" in capsys.readouterr().out
    loose = tmp_path / "loose.toml"
    loose.write_text(bad.read_text().replace("-500.0", "-5.0") + "[limits]\nmax_tilt_deg = 60\n")
    assert main(["check", str(loose), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert f"{loose}: [limits] max_tilt_deg: 60 is looser than 45" in err and "Traceback" not in err


MOVING_END = ('[shaper]\nkind = "zv"\n[[maneuver]]\nstart_s = 0.5\nduration_s = 4.0\nposition_m = [4.0, 0.0, 0.0]\n'
              'velocity_m_s = [2.0, 0.0, 0.0]\nacceleration_m_s2 = [3.0, 0.0, 0.0]\n')


def test_schedule_ending_moving_is_refused(tmp_path, capsys):
    """A schedule whose last maneuver ends at 2 m/s and 3 m/s^2 once passed `check` (and fly/hitl
    handed the vehicle back at 8 m/s). `check` refuses it with one line naming the file and the last maneuver
    (fly and hitl now stop it shaped, companion.shaped_stop)."""
    f = tmp_path / "moving.toml"
    f.write_text(MOVING_END)
    assert main(["check", str(f), "--no-plots"]) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if str(f) in line]
    assert len(lines) == 1 and "ends moving" in lines[0] and "maneuver 1 (the last)" in lines[0], err
    # fly/hitl fly it with a shaped stop before HOLD: tests/integration/test_shaped_stop_flight.py
    # ending at rest after a maneuver at speed passes
    f.write_text(MOVING_END + '[[maneuver]]\nstart_s = 5.0\nduration_s = 6.0\nposition_m = [14.0, 0.0, 0.0]\n')
    assert main(["check", str(f), "--no-plots"]) == 0, capsys.readouterr()


def test_shaped_stop_seam_lets_a_moving_end_through():
    """The seam for the shaped stop (companion.shaped_stop): a caller that brings the vehicle to rest itself passes
    shaped_stop=True and the moving end is not a problem."""
    from companion.schedule import end_motion_problem
    s = Schedule.from_dict({"shaper": {"kind": "zv"}, "maneuver": [
        {"start_s": 0.5, "duration_s": 4.0, "position_m": [4.0, 0, 0], "velocity_m_s": [2.0, 0, 0]}]},
        source="s.toml")
    assert "ends moving" in end_motion_problem(s)
    assert end_motion_problem(s, shaped_stop=True) is None


@pytest.mark.parametrize("maneuver, what", [
    ("start_s = 1e9\nduration_s = 4.0", "start_s: must be <= 3600"),
    ("start_s = 0.5\nduration_s = 1e7", "duration_s: must be <= 3600"),
    ("start_s = 0.5\nduration_s = 1e5", "duration_s: must be <= 3600"),
    ("start_s = 3000.0\nduration_s = 3000.0", "after the longest schedule"),
])
def test_absurd_times_are_refused_before_planning(tmp_path, capsys, maneuver, what):
    """start_s = 1e9 or duration_s of 1e5-1e7 once made check and fly's pre-flight check die with
    ArrayMemoryError (check on 1e7 was killed by the OOM killer; fly left metrics.json with exit_code null).
    They are refused on load, one line naming the file, exit 2, in check and fly."""
    import json
    f = tmp_path / "long.toml"
    f.write_text(f'[shaper]\nkind = "zv"\n[[maneuver]]\n{maneuver}\nposition_m = [2.0, 0.0, 0.0]\n')
    for argv in (["check", str(f), "--no-plots"],
                 ["fly", str(f), "--connect", "udpin://127.0.0.1:0", "--log", str(tmp_path / "log")]):
        rc = main(argv)
        err = capsys.readouterr().err
        lines = [line for line in err.splitlines() if str(f) in line]
        assert rc == 2 and len(lines) == 1 and what in lines[0] and "Traceback" not in err, (argv, err)
    mj = tmp_path / "log" / "metrics.json"
    assert not mj.exists() or json.loads(mj.read_text())["exit_code"] == 2
    assert main(["check", str(example_schedule_path()), "--no-plots", "--hold-s", "1e9"]) == 2
    assert "--hold-s at most" in capsys.readouterr().err
