"""One default output layout (runs/COMMAND-TARGET-..., never overwritten), readable output
files, one spelling per option (the old one a hidden alias)."""
from __future__ import annotations

import argparse
import os

from companion.flightlog import new_file_mode, write_history_csv, write_json
from companion.run_dir import default_run_dir, run_dir


def test_rerun_gets_a_new_numbered_folder(tmp_path):
    first = default_run_dir("hitl", "sim2", "C", "actuator", root=tmp_path)
    assert first == tmp_path / "hitl-sim2-C-actuator"
    first.mkdir()
    second = default_run_dir("hitl", "sim2", "C", "actuator", root=tmp_path)
    assert second.name == "hitl-sim2-C-actuator-2"
    second.mkdir()
    assert default_run_dir("hitl", "sim2", "C", "actuator", root=tmp_path).name == "hitl-sim2-C-actuator-3"
    assert run_dir(tmp_path / "mine", "hitl", "sim2") == tmp_path / "mine"      # explicit: as given


def test_outputs_are_written_with_the_umask_mode_not_0600(tmp_path):
    old = os.umask(0o022)
    try:
        assert new_file_mode() == 0o644
        j = write_json(tmp_path / "metrics.json", {"a": 1.0})
        h = write_history_csv(tmp_path / "history.csv", {"t_s": [0.0, 0.01]})
        assert j.stat().st_mode & 0o777 == 0o644 and h.stat().st_mode & 0o777 == 0o644
        os.umask(0o077)
        assert write_json(tmp_path / "private.json", {}).stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


def test_rate_hz_everywhere_with_the_old_rate_as_hidden_alias():
    from sim_bridge.sim import command as scenario_cmd
    from sim_bridge.vehicle import command as serve_cmd
    for mod, default in ((scenario_cmd, None), (serve_cmd, 100.0)):
        p = argparse.ArgumentParser()
        mod.add_arguments(p)
        extra = ["sim1"] if mod is scenario_cmd else []
        assert p.parse_args(extra).rate_hz == default
        assert p.parse_args(extra + ["--rate-hz", "250"]).rate_hz == 250.0
        assert p.parse_args(extra + ["--rate", "250"]).rate_hz == 250.0
        assert "--rate " not in p.format_help() and "--rate-hz" in p.format_help()
