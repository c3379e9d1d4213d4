"""`slungload hitl --autopilot px4-sitl[=LAUNCHER]`: option parsing and the scenario's schedule as `fly` reads it."""
import pytest

from companion.cli import main
from companion.schedule import load_schedule
from sim_bridge.hitl.command import load_target
from sim_bridge.hitl.px4 import parse_autopilot, write_schedule


def test_autopilot_option():
    assert parse_autopilot("sim") == ("sim", None) and parse_autopilot(None) == ("sim", None)
    assert parse_autopilot("px4-sitl") == ("px4-sitl", None)
    assert parse_autopilot("px4-sitl=/opt/px4/px4-sitl") == ("px4-sitl", "/opt/px4/px4-sitl")
    for bad in ("px4", "px4-sitl=", "gazebo=x"):
        with pytest.raises(ValueError):
            parse_autopilot(bad)


def test_bad_autopilot_and_missing_launcher_exit_2_with_one_line(tmp_path, capsys):
    assert main(["hitl", "sim2", "--autopilot", "ardupilot", "--out", str(tmp_path / "a")]) == 2
    assert main(["hitl", "sim2", "--autopilot", f"px4-sitl={tmp_path / 'nothing'}", "--out", str(tmp_path / "b"),
                 "--no-compare"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("slungload hitl: sim2 with")]
    assert len(err) == 2 and "ardupilot" in err[0] and "not an executable file" in err[1]


def test_a_scenarios_schedule_is_written_as_a_schedule_fly_reads(tmp_path):
    """sim2's shaper and maneuver, as the schedule loader reads them back (fly's input)."""
    scenario, is_schedule = load_target("sim2")
    assert not is_schedule
    path = write_schedule(scenario, tmp_path / "schedule.toml")
    sched = load_schedule(path, period_s=scenario.vehicle().swing_period_s, g=9.8)
    assert len(sched.maneuvers) == 1 and sched.end_time_s == pytest.approx(7.0)
    assert list(sched.maneuvers[0].position_m) == [3.0, 7.0, 0.0]
