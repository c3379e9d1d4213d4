"""`slungload hitl --autopilot px4-sitl`: px4-sim, a real PX4 v1.17 SITL and the companion (`fly`) in one command.

The shipped example schedule at attitude level with Controller C, as a user with PX4 runs it: PX4 boots
on the ground on px4-sim (lockstep, --speed max), the companion waits for PX4's readiness, arms, takes
off, flies the three maneuvers with the payload camera over px4-sim's payload link, lands and disarms.
Judged: hitl's exit 0 (fly's), its report line, metrics.json (max XY error <= 0.3 m,
the camera used), and PX4's own console and ULog.
"""
import json
from pathlib import Path

import pytest
from px4_sitl import launcher_or_skip

from companion.cli import main

pytestmark = [pytest.mark.real_px4, pytest.mark.xdist_group("px4_flights")]

EXAMPLE = Path(__file__).resolve().parents[2] / "companion" / "data" / "example_schedule.toml"


def test_hitl_flies_the_example_through_real_px4_sitl(tmp_path, capsys):
    launcher_or_skip()
    out = tmp_path / "hitl"
    code = main(["hitl", str(EXAMPLE), "--autopilot", "px4-sitl", "--output", "attitude", "--controller", "C",
                 "--out", str(out), "--no-plots", "--quiet"])
    captured = capsys.readouterr()
    console = (out / "px4-sitl" / "px4-console.log").read_text(errors="replace")
    assert code == 0, captured.err[-3000:] + "\n--- PX4 console ---\n" + console[-3000:]
    line = next(x for x in captured.out.splitlines() if x.startswith("hitl  "))
    assert "C/attitude" in line and "stable = True" in line
    m = json.loads((out / "metrics.json").read_text())
    assert m["exit_code"] == 0 and m["max_xy_error_m"] <= 0.3
    assert m["camera_fallback_fraction"] < 0.05                       # flown on px4-sim's camera
    assert m["px4_ulog"] and Path(m["px4_ulog"][0]).stat().st_size > 0
    assert "Disarmed by landing" in console and "STALE" not in console
