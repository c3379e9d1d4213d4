"""The one flight runner of ``fly`` and ``hitl`` (companion/mavlink/flight_runner.py): its exit-code mapping
(companion/exitcodes.py: 2 refused input, 130 Ctrl-C), its SIGINT handling (the shaped stop, then HOLD, are
the flight's; the runner installs them only while the flight runs), its report of a flight that flew nothing,
and the rule that a flight's defaults are written once, in FlightConfig (``--help`` still shows them)."""
from __future__ import annotations

import argparse
import asyncio
import dataclasses
import os
import signal
import threading
from pathlib import Path

import pytest

from companion.exitcodes import ExitCode
from companion.mavlink import fly_cmd
from companion.mavlink.flight_config import FlightConfig, FlightResult, flight_default, stop_default
from companion.mavlink.flight_runner import FlightReport, command_exit_code, sigint_handling, write_report
from companion.params import VehicleParams



def _fly_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="slungload fly")
    fly_cmd.add_arguments(p)
    return p


def test_fly_without_options_flies_flight_configs_defaults():
    args = _fly_parser().parse_args(["s.toml"])
    vehicle = VehicleParams.from_toml(None)
    ours, theirs = fly_cmd.flight_config(args, vehicle), FlightConfig(vehicle=vehicle)
    for f in dataclasses.fields(FlightConfig):
        assert getattr(ours, f.name) == getattr(theirs, f.name), f.name
    assert args.stop == stop_default() == "shaped"


def test_fly_and_hitl_options_read_their_defaults_from_flight_config(monkeypatch):
    """One place: a changed FlightConfig default is the option's default, and what --help shows."""
    from sim_bridge.hitl import command as hitl
    fields = FlightConfig.__dataclass_fields__
    monkeypatch.setattr(fields["rate_hz"], "default", 250.0)
    monkeypatch.setattr(fields["controller"], "default", "D")
    monkeypatch.setattr(fields["shaped_stop"], "default", False)
    p = _fly_parser()
    args = p.parse_args(["s.toml"])
    assert (args.rate_hz, args.controller, args.stop) == (250.0, "D", "hold")
    assert "(default: 250.0)" in p.format_help()
    h = argparse.ArgumentParser(prog="slungload hitl")
    hitl.add_arguments(h)
    hargs = h.parse_args([])
    assert (hargs.controller, hargs.stop) == ("D", "hold")


def test_hitl_options_default_to_flight_configs():
    from sim_bridge.hitl.command import HitlOptions
    o = HitlOptions()
    for ours, field in (("controller", "controller"), ("status", "status"), ("force", "force"),
                        ("measurement", "camera_measurement"), ("estimator", "camera_estimator"),
                        ("arm", "arm"), ("land", "land"), ("shaped_stop", "shaped_stop")):
        assert getattr(o, ours) == flight_default(field), ours
    with pytest.raises(TypeError):            # run_hitl's keywords are HitlOptions' fields, no others
        dataclasses.replace(o, no_such_option=1)


def test_a_flight_default_that_is_not_there_is_an_error():
    with pytest.raises(KeyError):
        flight_default("vehicle")


def test_exit_codes_of_a_command(capsys):
    """Refused input is 2 with one line naming the command; Ctrl-C outside a flight is 130."""
    def refuse():
        raise ValueError("s.toml: no such file")

    def interrupt():
        raise KeyboardInterrupt

    assert command_exit_code("fly", refuse, refused=(ValueError,)) == ExitCode.BAD_INPUT == 2
    assert capsys.readouterr().err.splitlines() == ["slungload fly: s.toml: no such file"]
    assert command_exit_code("fly", interrupt) == ExitCode.INTERRUPTED == 130
    assert capsys.readouterr().err.splitlines() == ["interrupted"]
    assert command_exit_code("hitl", interrupt, say_interrupted=False) == 130
    assert capsys.readouterr().err == ""
    assert command_exit_code("fly", lambda: 7) == 7
    with pytest.raises(ValueError):           # not refused: not swallowed
        command_exit_code("fly", refuse)


class _Flight:
    def __init__(self):
        self.interrupts = 0

    def interrupt(self):
        self.interrupts += 1


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals: main thread")
def test_sigint_is_the_flights_while_it_runs_and_the_callers_after():
    """Each SIGINT while the flight runs is Flight.interrupt (the first a shaped stop, the second HOLD:
    flight_stop); afterwards Python's own handler is back (a Ctrl-C then ends the command: 130)."""
    flight = _Flight()

    async def fly():
        with sigint_handling(flight):
            for _ in range(2):
                os.kill(os.getpid(), signal.SIGINT)
                await asyncio.sleep(0.05)

    asyncio.run(fly())
    assert flight.interrupts == 2
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_report_of_a_flight_that_flew_nothing(tmp_path):
    """The link lost before the first row: the exit code stands, every metric undefined, the side's own
    metrics merged; with a log directory metrics.json is written, without one nothing is."""
    vehicle = VehicleParams.from_toml(None)
    result = FlightResult(int(ExitCode.LINK_LOST), "link lost", {}, {}, {}, {"controller": "C"})
    report = FlightReport(None, vehicle, scenario="hop", maneuver_end_s=3.0, duration_s=5.0,
                          figures_after_failure=False)
    m = write_report(result, report, {"wall_time_s": 1.5})
    assert (m["exit_code"], m["exit_name"], m["exit_reason"]) == (3, "LINK_LOST", "link lost")
    assert m["completed"] is False and m["wall_time_s"] == 1.5 and m["max_swing_deg"] is None
    assert list(tmp_path.iterdir()) == []
    m2 = write_report(result, dataclasses.replace(report, log_dir=tmp_path), {"wall_time_s": 1.5})
    assert (tmp_path / "metrics.json").exists() and m2["exit_code"] == 3
    assert not list(tmp_path.glob("*.png"))
