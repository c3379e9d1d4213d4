"""Differential tests: each scenario of tests/support/differential/scenarios.py on ``serve`` and on real
PX4 SITL (one PX4 v1.17 on px4-sim per module), traces compared by tests/support/differential/harness.py.

A difference fails unless docs/sim_bridge.md's table "Differences from PX4 SITL" lists it with its
reason. The serve runs are in-process lockstep; PX4 runs in lockstep with ``px4-sim --speed max``.
"""
from __future__ import annotations

import asyncio
import sys
from pathlib import Path

import pytest

from differential.harness import (  # noqa: E402
    compare, documented_differences, run_on_px4, run_on_serve, track_summary, undocumented,
)
from differential.scenarios import SCENARIOS  # noqa: E402

#: one xdist worker (group px4_burst) for this module and the real-time flights (test_fly.py, test_safety_flight.py,
#: test_real_px4_fly.py's v1.13 no-lockstep flight): PX4
#: at --speed max here takes a core for 3 minutes, and a real-time flight beside it loses its deadlines
pytestmark = [pytest.mark.real_px4, pytest.mark.xdist_group("px4_burst")]


@pytest.fixture(scope="module")
def px4_differential(tmp_path_factory):
    """One PX4 v1.17 on px4-sim for the module, unpaced: the scenarios are not a ``fly --clock vehicle``
    companion, so px4-sim's companion pacing (tests/support/px4_sitl.py's default) would only slow it down."""
    from px4_sitl import start_run, stop_run
    run = start_run(tmp_path_factory.mktemp("px4-differential"), pace_companion=False)
    yield run
    stop_run(run)


@pytest.mark.parametrize("name, scenario, opts", SCENARIOS, ids=[s[0] for s in SCENARIOS])
def test_serve_behaves_like_px4(name, scenario, opts, px4_differential):
    with px4_differential.paused():         # landed and disarmed: not spinning lockstep at --speed max meanwhile
        serve = asyncio.run(run_on_serve(scenario))
    px4 = asyncio.run(run_on_px4(scenario, px4_differential))
    diffs = compare(name, serve, px4, **opts)
    missing = undocumented(diffs, documented_differences())
    assert not missing, ("undocumented differences from PX4:\n" + "\n".join(missing)
                         + "\nserve track: " + track_summary(serve) + "\nPX4 track:   " + track_summary(px4)
                         + f"\nserve texts: {serve.texts}\nPX4 texts: {px4.texts}")


def test_documented_differences_table_is_read():
    """The table exists (header row under its heading) and every row it lists gives a reason; it may be empty."""
    from differential.harness import DOCS
    section = DOCS.read_text(encoding="utf-8").split("## Differences from PX4 SITL", 1)
    assert len(section) == 2 and "| scenario | field | reason |" in section[1].split("\n## ", 1)[0], \
        "docs/sim_bridge.md has no 'Differences from PX4 SITL' table"
    table = documented_differences()
    assert all(reason.strip() for reason in table.values())
