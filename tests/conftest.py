"""Shared fixtures and helpers: a run directory, and the port a program bound itself.

Ports: every program binds port 0 itself and the test reads the bound port back (``slungload fly``
and ``slungload serve`` print ``[local HOST:PORT]``, ``open_link`` and ``SimVehicle.links`` have
``local_address``); the other side then connects to it. A client that can only listen on a port it
is given (MAVSDK's ``udpin://``, MAVProxy's ``udpin:``) is made the connecting side instead
(``udpout://``): its own heartbeat tells the listener where to reply. So no test reserves a port,
closes it and hands the number on (the bind-close-reuse race: another process may take the port
in between).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


def pytest_configure(config) -> None:
    """Before any worker starts (the controller process, or the only one with ``-n 0``): compile the
    numba kernels' on-disk cache once (tools/warm_kernels.py, ~16 s in a fresh checkout, 2 s warm).
    Without it a fresh checkout compiles them in every worker and every ``fly``/``px4-sim``/``serve``
    process of the suite's first minute at once, and the real-time flights beside them starve."""
    if hasattr(config, "workerinput") or config.option.collectonly:
        return
    if os.environ.get("SLUNGLOAD_WARM_KERNELS") == "0":     # tools/mutation.py: one module's tests per mutant
        return
    tool = Path(__file__).resolve().parent.parent / "tools" / "warm_kernels.py"
    r = subprocess.run([sys.executable, str(tool)], capture_output=True, text=True, timeout=600)
    if r.returncode != 0:       # the tests that need the kernels then fail with the reason themselves
        print(f"tools/warm_kernels.py exited {r.returncode}: {r.stderr[-500:]}")


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto``: the usable cores plus one (3 on the 2-core reference machine), at most 8.

    The extra worker fills the time the real-time tests spend waiting on their vehicles; no test
    asserts a duration, so a busier machine makes the suite slower, not wrong."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    return min(cores + 1, 8)


@pytest.fixture
def run_dir(tmp_path) -> Path:
    """An empty directory for a command's outputs (logs, history.csv, metrics.json, plots)."""
    d = tmp_path / "run"
    d.mkdir()
    return d


def pytest_collection_modifyitems(config, items) -> None:
    """Every test under tests/interop/ carries the ``interop`` marker (``-m "not interop"`` runs the rest)."""
    interop = Path(__file__).resolve().parent / "interop"
    for item in items:
        if Path(str(item.fspath)).resolve().is_relative_to(interop):
            item.add_marker(pytest.mark.interop)


# ---------------------------------------------------------------------------------- real PX4 SITL
#: tests/support holds the helpers every test imports by module name (ports, fly_process, px4_sitl, ...)
sys.path.insert(0, str(Path(__file__).resolve().parent / "support"))

from px4_sitl import (CACHE_KEY, annotate_report, px4_sitl, px4_sitl_factory,  # noqa: E402,F401  (fixtures)
                      px4_sitl_module, record_outcome)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """PX4's console, px4-sim's log and the ULog path in a failing real-PX4 test's report (tests/support/px4_sitl.py)."""
    outcome = yield
    annotate_report(item, outcome.get_result())


_REAL_PX4_COUNTS: dict = {}


def pytest_runtest_logreport(report):
    record_outcome(_REAL_PX4_COUNTS, report)


def pytest_sessionfinish(session):
    """The controller (not an xdist worker) keeps the real-PX4 outcome counts for .ci/run's check."""
    if not hasattr(session.config, "workerinput") and getattr(session.config, "cache", None) is not None:
        session.config.cache.set(CACHE_KEY, dict(_REAL_PX4_COUNTS))
