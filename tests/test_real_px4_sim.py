"""px4-sim's contracts checked against the real PX4 SITL binary (tests/px4_sitl.py: PX4 v1.17 in lockstep).

What PX4 itself says is the judge: its console, its parameter shell (``bin/px4-param``), its uORB
topics (``bin/px4-listener``) and MAVLink clients nobody here wrote.
"""
from __future__ import annotations

import re

import pytest

pytestmark = pytest.mark.real_px4


def _exported(run) -> dict[str, str]:
    rows = {}
    for line in run.params_path.read_text().splitlines():
        if not line.startswith("#"):
            _, _, name, value, _ = line.split("\t")
            rows[name] = value
    return rows


def test_px4_boots_ready_with_every_exported_parameter_known_and_no_stale_sensor(px4_sitl):
    """PX4 reaches "Ready for takeoff!" on px4-sim; every parameter --export-params wrote exists in PX4 and holds
    the exported value; PX4 reports no parameter missing and no sensor failure."""
    run = px4_sitl
    console = run.console_text()
    assert "Simulator connected on TCP port" in console and "Ready for takeoff!" in console
    exported = _exported(run)
    assert exported, "nothing exported"
    missing = [n for n in exported if re.search(rf"Parameter {n} not found", console)]
    assert not missing, f"PX4 has no {missing}"
    for name, value in exported.items():
        got = run.param(name)
        assert got is not None, f"{name}: PX4 shows no such parameter"
        assert float(got) == pytest.approx(float(value), rel=1e-3, abs=1e-3), name
    assert "STALE" not in console and "failed" not in console.lower().replace("failed (22)", "")
