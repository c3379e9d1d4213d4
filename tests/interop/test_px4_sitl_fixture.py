"""The real-PX4 fixture's own rules (tests/support/px4_sitl.py, sim_bridge/px4_sim/sitl_runner.py), without a PX4."""
from types import SimpleNamespace

import pytest

import px4_sitl
from sim_bridge.px4_sim import sitl_runner as runner


def _item(marked: bool):
    return SimpleNamespace(get_closest_marker=lambda name: object() if marked and name == "real_px4" else None)


def _skipped():
    return SimpleNamespace(failed=False, skipped=True, passed=False, outcome="skipped", sections=[],
                           longrepr=("tests/x.py", 3, "Skipped: " + px4_sitl.SKIP_REASON))


def test_a_skipped_real_px4_test_fails_where_a_launcher_exists(monkeypatch, tmp_path):
    launcher = tmp_path / "px4-sitl"
    launcher.write_text("#!/bin/sh\n")
    launcher.chmod(0o755)
    monkeypatch.setenv(runner.LAUNCHER_ENV, str(launcher))
    rep = _skipped()
    px4_sitl.annotate_report(_item(True), rep)
    assert rep.outcome == "failed" and str(launcher) in rep.longrepr and "skipped although" in rep.longrepr
    rep = _skipped()
    px4_sitl.annotate_report(_item(False), rep)                  # not a real-PX4 test: its skip stands
    assert rep.outcome == "skipped"


def test_without_a_launcher_the_skip_stands_with_one_reason_line(monkeypatch):
    monkeypatch.delenv(runner.LAUNCHER_ENV, raising=False)
    monkeypatch.setattr(runner, "DEFAULT_LAUNCHER", runner.Path("no") / "such" / "px4-sitl")
    assert runner.find_launcher() is None
    with pytest.raises(pytest.skip.Exception) as exc:
        px4_sitl.launcher_or_skip()
    assert "\n" not in str(exc.value) and runner.LAUNCHER_ENV in str(exc.value)
    rep = _skipped()
    px4_sitl.annotate_report(_item(True), rep)
    assert rep.outcome == "skipped"


def test_a_named_launcher_that_is_not_executable_is_an_error(monkeypatch, tmp_path):
    monkeypatch.setenv(runner.LAUNCHER_ENV, str(tmp_path / "missing"))
    with pytest.raises(FileNotFoundError):
        runner.find_launcher()


def test_a_failing_test_report_carries_the_running_px4s_output(monkeypatch):
    run = SimpleNamespace(version="1.17", claim=SimpleNamespace(instance=7),
                          failure_report=lambda: "PX4 console tail\nULog: /x/log.ulg")
    monkeypatch.setattr(px4_sitl, "ACTIVE", [run])
    rep = SimpleNamespace(failed=True, skipped=False, sections=[])
    px4_sitl.annotate_report(_item(True), rep)
    assert rep.sections == [("real PX4 SITL 1.17 instance 7", "PX4 console tail\nULog: /x/log.ulg")]


def test_outcomes_are_counted_for_ci():
    counts = {}
    for when, outcome in (("setup", "passed"), ("call", "passed"), ("teardown", "passed"), ("setup", "skipped"),
                          ("call", "failed")):
        px4_sitl.record_outcome(counts, SimpleNamespace(keywords={"real_px4": 1}, when=when, outcome=outcome,
                                                        passed=outcome == "passed"))
    px4_sitl.record_outcome(counts, SimpleNamespace(keywords={}, when="call", outcome="passed", passed=True))
    assert counts == {"passed": 1, "skipped": 1, "failed": 1}


def test_an_instance_is_claimed_once_and_released(monkeypatch, tmp_path):
    """Two claims never get the same instance (lock file per instance); releasing frees it again."""
    monkeypatch.setattr(runner, "LOCK_PATH", str(tmp_path / "lock-{n}"))
    a = runner.claim_instance(range(1, 10), timeout_s=0)
    b = runner.claim_instance(range(1, 10), timeout_s=0)
    try:
        assert a.instance != b.instance
        assert all(runner.port_free(k, p) for k, p in runner.instance_ports(a.instance).values())
        assert 20000 + 100 * a.instance <= a.payload_port < 20100 + 100 * a.instance
    finally:
        b.release()
    with pytest.raises(runner.Px4SitlError):
        runner.claim_instance([a.instance], timeout_s=0)           # still held by a
    a.release()
    c = runner.claim_instance([a.instance], timeout_s=0)
    c.release()



def test_px4_is_started_without_realtime_scheduling_where_this_process_could_grant_it():
    """PX4 SITL started by root runs its threads under SCHED_FIFO up to priority 99; the runner drops
    CAP_SYS_NICE for the launcher (setpriv) so that PX4 at --speed max shares the machine."""
    import shutil

    from sim_bridge.px4_sim.sitl_runner import _has_cap_sys_nice, without_realtime_scheduling
    cmd = ["px4-sitl", "-i", "3"]
    wrapped = without_realtime_scheduling(cmd)
    if _has_cap_sys_nice() and shutil.which("setpriv"):
        assert wrapped[0].endswith("setpriv") and wrapped[-3:] == cmd and "-sys_nice" in wrapped
        # the capability is really gone for the command: its CapEff lacks bit 23
        import subprocess
        out = subprocess.run(wrapped[:-3] + ["grep", "CapEff", "/proc/self/status"], capture_output=True,
                             text=True, check=True).stdout
        assert not int(out.split()[1], 16) >> 23 & 1, out
    else:
        assert wrapped == cmd
