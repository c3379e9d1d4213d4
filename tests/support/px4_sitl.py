"""The real-PX4 test fixture: PX4 SITL with ``slungload px4-sim --speed max`` as its simulator, one instance per use.

Where PX4 comes from
    The launcher ``px4-sitl`` named by the environment variable ``SLUNGLOAD_PX4_SITL``, else
    ``../shared/px4-sitl/px4-sitl`` beside the repository (:func:`sim_bridge.px4_sim.sitl_runner.find_launcher`).
    Without one every test using these fixtures is skipped with one reason line. With one they must
    run: a ``real_px4``-marked test that is skipped anyway is reported as a failure
    (:func:`annotate_report`, called from tests/conftest.py), and ``.ci/run`` fails when no real-PX4
    test passed (:func:`record_outcome` keeps the counts in pytest's cache, key :data:`CACHE_KEY`).

Fixtures (registered in tests/conftest.py; mark the test module ``pytestmark = pytest.mark.real_px4``)
    ``px4_sitl``          a fresh PX4 v1.17 + px4-sim for the test, ready for takeoff.
    ``px4_sitl_factory``  ``start(version="1.17", params=None, vehicle=None, px4_sim_args=(), speed="max")``
                          -> a started run; every run it started is stopped after the test. ``version``:
                          ``1.17``, ``1.13`` or ``1.13-nolockstep`` (the launcher's ``-V``); ``params``:
                          extra PX4 parameters ``{NAME: value}`` over those of ``px4-sim --export-params``.
    ``px4_sitl_module``   one PX4 v1.17 shared by the tests of a module (per xdist worker); use it only
                          where each test leaves the vehicle landed and disarmed.

A run (:class:`sim_bridge.px4_sim.sitl_runner.Px4SitlRun`) exposes
    ``instance``          PX4 instance N (1..9: TCP 4560+N, UDP 14540+N, 14580+N, 18570+N, ... all free,
                          claimed with a lock file /tmp/slungload-px4-sitl-N.lock for as long as it runs)
    ``offboard_url``      ``udpin://0.0.0.0:14540+N``, for ``slungload fly --connect`` and MAVSDK
    ``payload_link_url``  ``udpin://0.0.0.0:PORT``, for ``fly --payload-link`` (px4-sim's camera goes there)
    ``workdir``           PX4's working directory (``ulog_paths()``: its ULog files under ``log/``)
    ``console_path``      PX4's console output (``console_text()``); ``px4_sim_log_path`` (``px4_sim_text()``)
    ``params_path``       the ``.params`` file PX4 booted with
    ``shell(cmd, *args)`` PX4's shell command ``bin/px4-CMD --instance N ARGS`` -> CompletedProcess;
                          ``param(NAME)`` -> PX4's value as text, None if PX4 has no such parameter
    ``failure_report()``  the ULog paths, px4-sim's log tail and PX4's console events; added to the report
                          of every failing test while the run is alive
    ``ready_wall_s``      wall seconds from start to PX4's readiness
Teardown: SIGTERM to the launcher, SIGINT to px4-sim, SIGKILL to their process groups after 5 s.
"""
from __future__ import annotations

import pytest

from sim_bridge.px4_sim.sitl_runner import DEFAULT_LAUNCHER, LAUNCHER_ENV, Px4SitlRun, find_launcher

#: where the real-PX4 outcome counts go in pytest's cache (read by .ci/run)
CACHE_KEY = "slungload/real_px4"
SKIP_REASON = (f"real PX4 SITL: no launcher (set ${LAUNCHER_ENV} or provide {DEFAULT_LAUNCHER} "
               "beside the repository)")

#: runs alive in this process (their output goes into the report of a failing test)
ACTIVE: list[Px4SitlRun] = []


def launcher_or_skip():
    """The launcher, or skip the test with one reason line."""
    path = find_launcher()
    if path is None:
        pytest.skip(SKIP_REASON)
    return path


#: the one build whose PX4 runs on the wall clock (no lockstep): px4-sim is then the real world's physics and
#: must not fall behind it
WALL_CLOCK_VERSIONS = ("1.13-nolockstep",)
#: px4-sim's SCHED_FIFO priority there: above ``fly --realtime-priority 40`` (the companion), below PX4's own
#: FIFO threads (up to 99, as the runner starts v1.13)
WORLD_PRIORITY = 50


def world_in_real_time(run: Px4SitlRun, priority: int = WORLD_PRIORITY) -> str:
    """Give every thread of ``run``'s px4-sim SCHED_FIFO ``priority`` (threads it starts later inherit it).

    Without lockstep PX4 and the companion run FIFO threads on the wall clock (the runner, ``fly
    --realtime-priority``); px4-sim, the physics they fly, was the one ordinary process among them, competing
    with every other job of a loaded machine: the world a flight controller flies does not pause. (Not shown
    to be the cause of the one upset measured without it, a tilt from 12 to 48 deg within half a second at
    load 15 with the companion on time: 1 of 5 runs without, 0 of 3 with, too few to tell; docs/testing.md, "Under load".)
    Returns what was obtained (``"SCHED_FIFO 50"``) or why not (a user without CAP_SYS_NICE: unchanged)."""
    import os
    if run.sim is None or not hasattr(os, "sched_setscheduler"):
        return "not available"
    try:
        for tid in os.listdir(f"/proc/{run.sim.pid}/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, ValueError) as exc:
        return f"not permitted: {exc}"
    return f"SCHED_FIFO {int(priority)}"


def start_run(folder, version: str = "1.17", **kwargs) -> Px4SitlRun:
    """Start PX4 SITL + px4-sim in ``folder`` and wait until PX4 is ready (see the module docstring); a PX4 on
    the wall clock gets its px4-sim in real time (:func:`world_in_real_time`)."""
    run = Px4SitlRun(folder, launcher=launcher_or_skip(), version=version, **kwargs)
    ACTIVE.append(run)
    try:
        run.start()
    except BaseException:
        ACTIVE.remove(run)
        raise
    if version in WALL_CLOCK_VERSIONS:
        run.world_priority = world_in_real_time(run)
    return run


def stop_run(run: Px4SitlRun) -> None:
    run.stop()
    if run in ACTIVE:
        ACTIVE.remove(run)


@pytest.fixture
def px4_sitl_factory(tmp_path):
    runs = []

    def start(version: str = "1.17", **kwargs) -> Px4SitlRun:
        run = start_run(tmp_path / f"px4-{len(runs) + 1}", version, **kwargs)
        runs.append(run)
        return run

    yield start
    for run in runs:
        stop_run(run)


@pytest.fixture
def px4_sitl(px4_sitl_factory) -> Px4SitlRun:
    return px4_sitl_factory()


@pytest.fixture(scope="module")
def px4_sitl_module(tmp_path_factory):
    run = start_run(tmp_path_factory.mktemp("px4-module"))
    yield run
    stop_run(run)


# ---------------------------------------------------------------------------------- report hooks
def annotate_report(item, report) -> None:
    """PX4's output in a failing test's report; a skipped ``real_px4`` test is a failure where a launcher exists."""
    if report.failed:
        for run in list(ACTIVE):
            report.sections.append((f"real PX4 SITL {run.version} instance {run.claim.instance if run.claim else '?'}",
                                    run.failure_report()))
    elif report.skipped and item.get_closest_marker("real_px4") is not None:
        try:
            launcher = find_launcher()
        except FileNotFoundError as exc:
            launcher = exc
        if launcher is not None:
            reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
            report.outcome = "failed"
            report.longrepr = f"real-PX4 test skipped although the launcher exists ({launcher}): {reason}"


def record_outcome(counts: dict, report) -> None:
    """Count the outcomes of ``real_px4`` tests (call phase, or a setup that did not pass)."""
    if "real_px4" not in report.keywords:
        return
    if report.when == "call" or (report.when == "setup" and not report.passed):
        counts[report.outcome] = counts.get(report.outcome, 0) + 1
