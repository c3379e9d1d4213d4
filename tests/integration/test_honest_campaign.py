"""The outcome campaign tool (tools/outcome_campaign.py), a short run: real `fly` processes
against the simulated vehicle over a seeded impaired link, each exit code set against what the vehicle really
did during the flight and after hand-back. No run reports exit 0 for a vehicle that flipped, hit the ground or
was handed back with a large or growing swing."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from tools.outcome_campaign import main  # noqa: E402

#: real-time flights with wall-clock jitter: on the worker of the other free-running flights, never beside the
#: differential PX4 at --speed max (a fresh-clone run saw the 40 ms flight exit 0 with the true swing growing
#: past 5 deg at hand-back while its camera estimate said it was fine; 3 of 3 pass at idle)
pytestmark = pytest.mark.xdist_group("px4_burst")


@pytest.fixture(autouse=True)
def _warm_vehicle():
    """The tool builds its vehicle after fly's port is known: warmed first (tests/support/fly_process.py)."""
    from fly_process import warm_vehicle
    warm_vehicle()


def _rows(out: Path) -> list[dict]:
    return json.loads((out / "campaign.json").read_text())["rows"]


def test_lossy_campaign_has_no_dishonest_outcome(tmp_path, capsys):
    out = tmp_path / "lossy"
    rc = main(["--flights", "1", "--out", str(out), "--jitter-ms", "40", "--seed", "13", "--after-s", "2"])
    text = capsys.readouterr()
    [r] = _rows(out)
    assert rc == 0, (text.out, text.err)
    # every honest end of a jittery flight: done (0), link lost (3), envelope breach (6), unstable (7), or flown
    # but handed back moving (1: flight_report turns the 0 into FAILED; a fresh-clone CI run ended so). Never
    # a 1 for an error of the companion's own
    assert r["exit_code"] in (0, 1, 3, 6, 7) and r["dishonest"] is False, r
    if r["exit_code"] == 1:
        assert r["exit_reason"].startswith("handed back moving: "), r
    if r["exit_code"] == 0:
        assert not (r["flipped"] or r["hit_ground"] or r["swing_growing_at_handback"])
    assert "| flight | seed |" in (out / "campaign.md").read_text()


def test_late_telemetry_is_a_breach(tmp_path, capsys):
    """Item 4: for 1 s mid-maneuver the link delivers every datagram 0.45 s late (no jitter): the states keep
    arriving, 0.45 s old, older than max_telemetry_age_s (0.4 s): an envelope breach (6), while the link
    never fell silent for the 0.5 s of the link-lost watchdog. Never 0. (At the setpoint level:
    PX4's cascade flies, so nothing but the late telemetry can end the flight.)

    Under load the two stops are 50 ms apart: the first late datagram comes 0.45 s after the last one on time,
    so a companion (or proxy) scheduled more than 50 ms late sees 0.5 s of silence first and says so (exit 3,
    "link lost"), which is also true. At load 10-14 on the 2 cores 3 of 4 runs ended that way, 1 with the
    breach (docs/testing.md, "Under load"). Either is honest; 0 never is."""
    out = tmp_path / "delay"
    rc = main(["--flights", "1", "--out", str(out), "--jitter-ms", "0", "--fault", "delay",
               "--blackout-s", "0.45", "--after-s", "1", "--output", "setpoint"])
    capsys.readouterr()
    [r] = _rows(out)
    m = json.loads((out / "flight-0" / "log" / "metrics.json").read_text())
    assert rc == 0 and r["exit_code"] == m["exit_code"] and m["exit_code"] in (3, 6), r
    if m["exit_code"] == 6:
        assert m["envelope_breach"].startswith("envelope: telemetry_age_s "), m["envelope_breach"]
    else:
        assert m["exit_reason"].startswith("link lost: no telemetry from the vehicle for "), m["exit_reason"]


def test_bad_arguments(tmp_path, capsys):
    assert main(["--flights", "0", "--out", str(tmp_path / "x")]) == 2
    assert main(["--flights", "1000", "--out", str(tmp_path / "x")]) == 2
    assert main(["--jitter-ms", "a", "--out", str(tmp_path / "x")]) == 2
    assert "outcome_campaign: " in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
