"""Ctrl-C once the flight has returned (flight_runner.sigint_handling): while the links close and the report is
written, a Ctrl-C is only noted; the flight's exit code stands and its logs are whole. (Before: the handler went
with the flight, so a Ctrl-C in the teardown was an unhandled KeyboardInterrupt, the process died by SIGINT with
its metrics.json unwritten.)"""
from __future__ import annotations

import asyncio
import json
import os
import signal

import pytest

import companion.mavlink.flight_runner as flight_runner
from sim_bridge.hitl.command import load_target, run_hitl


def test_ctrl_c_during_teardown_and_report_keeps_the_outcome_and_the_logs(monkeypatch, tmp_path, capsys):
    sent = {"teardown": 0, "report": 0}
    real_reap, real_report = flight_runner.cancel_and_reap, flight_runner.write_report

    async def reap_after_a_ctrl_c(task):
        os.kill(os.getpid(), signal.SIGINT)          # the links still open
        sent["teardown"] += 1
        await asyncio.sleep(0.05)
        await real_reap(task)

    def report_after_a_ctrl_c(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)          # inside the synchronous writing
        sent["report"] += 1
        return real_report(*args, **kwargs)

    monkeypatch.setattr(flight_runner, "cancel_and_reap", reap_after_a_ctrl_c)
    monkeypatch.setattr(flight_runner, "write_report", report_after_a_ctrl_c)
    sc, _ = load_target("sim2")
    before = signal.getsignal(signal.SIGINT)
    result, m = asyncio.run(run_hitl(sc.replace(duration_s=4.0), status=False, plots=False, out_dir=tmp_path))
    assert sent == {"teardown": 1, "report": 1}
    assert result.exit_code != 130 and "interrupt" not in result.reason
    written = json.loads((tmp_path / "metrics.json").read_text())
    assert written["exit_code"] == result.exit_code == m["exit_code"]
    assert (tmp_path / "history.csv").stat().st_size > 1000
    err = capsys.readouterr().err
    assert err.count("Ctrl-C after the flight ended: its outcome stands, writing its logs first") == 2, err
    assert "slungload hitl: " in err
    assert signal.getsignal(signal.SIGINT) is before         # the caller's handler back


def test_ctrl_c_during_the_flight_still_interrupts_it(monkeypatch, tmp_path):
    """The same runner, a Ctrl-C while flying: Flight.interrupt (exit 130), the report still written."""
    from companion.mavlink.flight import Flight
    real_run = Flight.run

    async def run_then_ctrl_c(self):
        async def press():
            await asyncio.sleep(1.0)
            os.kill(os.getpid(), signal.SIGINT)
        presser = asyncio.create_task(press())
        try:
            return await real_run(self)
        finally:
            presser.cancel()

    monkeypatch.setattr(Flight, "run", run_then_ctrl_c)
    sc, _ = load_target("sim2")
    result, _ = asyncio.run(run_hitl(sc.replace(duration_s=6.0), status=False, plots=False, out_dir=tmp_path))
    assert result.exit_code == 130, result.reason
    assert json.loads((tmp_path / "metrics.json").read_text())["exit_code"] == 130


def test_outside_the_main_thread_sigint_is_left_to_the_caller():
    """No event-loop signal handler outside the main thread: the block neither installs nor 'restores' one
    (signal.signal would raise there)."""
    import threading
    from types import SimpleNamespace

    before = signal.getsignal(signal.SIGINT)
    errors = []

    def in_thread():
        async def main():
            with flight_runner.sigint_handling(SimpleNamespace(interrupt=lambda: None), "fly") as sigint:
                sigint.flight_over()
        try:
            asyncio.run(main())
        except Exception as exc:          # noqa: BLE001 (reported below)
            errors.append(exc)
    t = threading.Thread(target=in_thread)
    t.start()
    t.join(10.0)
    assert errors == [] and signal.getsignal(signal.SIGINT) is before
