"""Acceptance: every command README.md and docs/*.md show runs as written and exits 0.

The commands are extracted by ``tools.check_docs`` (fenced ``bash`` blocks and inline
```slungload ...``` spans) and run with ``bash -c`` in a fresh copy of the source tree, on the
shipped sample files. Synopses and bare command names get ``--help``; a command that runs until
stopped (``serve``) is stopped with SIGINT after a few seconds and must exit 0; the ones that take
minutes are run by ``python -m tools.check_docs --all``; the ones that need a PX4 build or a board
are listed with the reason in ``tools.check_docs.SKIP``. Nothing is skipped silently: an extracted
command the tables do not know is run.

The documented commands use the documented ports (fly on udp 14540, serve sending from 14580 and
18570): they are run as written, so a machine with PX4 SITL or a ground station on those ports
fails here with the port named in the message (the rest of the suite binds port 0).
"""
from __future__ import annotations

import pytest

from tools import check_docs

# the documented ports are fixed: under pytest-xdist these tests share one worker, one at a time
pytestmark = pytest.mark.xdist_group("documented_ports")

COMMANDS = check_docs.commands()
SUITE = [c for c in COMMANDS if c.kind in ("run", "bounded", "help")]


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    return check_docs.fresh_tree(tmp_path_factory.mktemp("docs") / "slungload")


def test_every_skip_and_long_entry_is_still_in_the_docs():
    """The tables of tools/check_docs.py name only commands the docs show (no stale reasons)."""
    texts = {e[1] for e in check_docs.extract()}
    stale = [t for t in (*check_docs.SKIP, *check_docs.LONG, *check_docs.BOUNDED, *check_docs.MENTIONS)
             if t not in texts]
    assert not stale, stale
    assert all(c.reason for c in COMMANDS if c.kind in ("skip", "long")), "a skip without a reason"


def test_calibration_commands_are_concrete_and_run():
    """README's calibration block names the shipped samples: it is run, not only --help'ed."""
    run = {c.text for c in SUITE if c.kind == "run"}
    assert "slungload calibrate propeller stand_export.csv --out cal/" in run
    assert "slungload calibrate esc strobe.csv --out cal/ --update my_vehicle.toml" in run


@pytest.mark.parametrize("cmd", SUITE, ids=[f"{c.source}:{c.bash}"[:90] for c in SUITE])
def test_documented_command_exits_0(cmd, tree):
    ok, what = check_docs.run_command(cmd, tree)
    assert ok, f"{cmd.source}: `{cmd.bash}` ({cmd.kind}): {what}"


def test_skipped_commands_are_listed_with_reasons():
    """Shown in the test report (-ra): what the suite does not run here, and why."""
    for c in COMMANDS:
        if c.kind in ("skip", "long"):
            print(f"not run here: {c.text} [{c.source}]: {c.reason}")
