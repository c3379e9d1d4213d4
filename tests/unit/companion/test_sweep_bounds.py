"""Every sweep size is bounded before it starts, deep expressions are refused cleanly, and
--out never overwrites files a sweep did not write. Nothing is simulated here."""
from __future__ import annotations

import pytest

from companion.cli import main


def _spec(tmp_path, grid: str, name="big.toml"):
    p = tmp_path / name
    p.write_text(f"name = 'big'\nbase = 'sim1'\nduration_s = 2.0\n[grid]\n{grid}")
    return p


def _refused(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main(["sweep", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err, err
    assert not out.exists()
    return err


def test_ten_million_cases_refused_before_expanding(tmp_path, capsys):
    """A 10^7-case grid reached 3.2 GB resident in 60 s and a MemoryError traceback; it is refused at once."""
    axes = ["cable_length_m", "payload_mass_kg", "quad_mass_kg", "gains_scale", "model_scale", "td_error_factor",
            "oscillation_gains_scale"]
    grid = "".join(f"{a} = [{', '.join(str(0.5 + 0.01 * i) for i in range(10))}]\n" for a in axes)
    spec = _spec(tmp_path, grid)
    err = _refused(tmp_path, capsys, [str(spec)], "10000000 cases, more than --max-cases 100000")
    assert err.startswith(f"slungload sweep: {spec}: ")
    _refused(tmp_path, capsys, [str(_spec(tmp_path, "cable_length_m = [0.5, 0.6, 0.7]\n", "three.toml")),
                                "--max-cases", "2"], "3 cases, more than --max-cases 2")
    _refused(tmp_path, capsys, [str(spec), "--max-cases", "0"], "--max-cases: must be >= 1")


@pytest.mark.parametrize("grid", ["controller_rate_hz = 1e9\n", "physics_dt_s = 1e-12\n"])
def test_case_that_would_run_for_ever_is_refused(tmp_path, capsys, grid):
    """controller_rate_hz = 1e9 or physics_dt_s = 1e-12 ran a case for ever."""
    _refused(tmp_path, capsys, [str(_spec(tmp_path, grid))], "steps")


@pytest.mark.parametrize("expr", ["-" * 100000 + "1", "(" * 150 + "1" + ")" * 150, "1" + "+1" * 5000])
def test_deep_expressions_refused_cleanly(tmp_path, capsys, expr):
    """Deep expressions gave RecursionError/MemoryError tracebacks; one line, exit 2 now."""
    _refused(tmp_path, capsys, [str(_spec(tmp_path, f"initial_swing_velocity_m_s = '{expr}'\n"))],
             "initial_swing_velocity_m_s")


def test_out_never_overwrites_files_a_sweep_did_not_write(tmp_path, capsys):
    """--out into a folder that holds results.csv, results.parquet, report.md of the user's (no journal) is
    refused; the files are untouched."""
    out = tmp_path / "mine"
    out.mkdir()
    for name in ("results.csv", "results.parquet", "report.md"):
        (out / name).write_text(f"the user's {name}\n")
    spec = _spec(tmp_path, "cable_length_m = [0.5]\n")
    assert main(["sweep", str(spec), "--out", str(out), "--workers", "1", "--dashboard-address", "none"]) == 2
    err = capsys.readouterr().err
    assert "not written by a sweep, not overwritten" in err and "Traceback" not in err
    for name in ("results.csv", "results.parquet", "report.md"):
        assert (out / name).read_text() == f"the user's {name}\n"


def test_case_past_its_time_limit_is_a_timeout_row():
    """A case that runs past the per-case wall-time limit is stopped at its next progress report and
    recorded (status timeout, a message saying where), not run for ever."""
    from sim_bridge.sim.scenario import Scenario
    from sim_bridge.sweep.run import STATUSES, run_case
    row = run_case(Scenario.load("sim1").replace(duration_s=0.5), {"controller": "C"}, time_limit_s=0.0)
    assert row["status"] == "timeout" and "per-case limit is 0 s" in row["message"] and "timeout" in STATUSES
