"""The flight sequence's hook points and error accounting (companion.mavlink.flight, .tasks)."""
from __future__ import annotations

import asyncio

import pytest

from companion.mavlink import flight as fl
from companion.mavlink.flight_config import EXIT_FAILED, FlightAbort
from companion.mavlink.tasks import ErrorCounts, cancel_and_reap
from sim_bridge.hitl_cmd import load_target, run_hitl


def _with_flight_hook(monkeypatch, hook):
    orig = fl.Flight.__init__

    def init(self, *a, **kw):
        orig(self, *a, **kw)
        hook(self)
    monkeypatch.setattr(fl.Flight, "__init__", init)


def _hitl(duration_s=2.0):
    sc, _ = load_target("sim2")
    return asyncio.run(run_hitl(sc.replace(duration_s=duration_s), status=False, plots=False))


def test_a_monitor_ends_the_flight_with_its_exit_code(monkeypatch):
    """A per-tick monitor raising FlightAbort stops the schedule, holds, hands OFFBOARD back to HOLD
    and the flight exits with the monitor's code (the hook a flight-envelope monitor uses)."""
    seen = []

    def envelope(flight, tel, t_flight):
        seen.append(t_flight)
        if t_flight > 0.5:
            raise FlightAbort(5, "envelope exceeded (test)")
    _with_flight_hook(monkeypatch, lambda f: f.monitors.append(envelope))
    result, m = _hitl()
    assert result.exit_code == 5 and "envelope" in result.reason
    assert m["vehicle_final_mode"] == "HOLD"
    assert 0.5 < seen[-1] < 0.6                 # no monitor call after the abort
    assert result.history["t_s"][-1] < 2.0


def test_a_preflight_check_refuses_before_anything_is_commanded(monkeypatch):
    def refuse(flight, tel):
        raise FlightAbort(EXIT_FAILED, "pre-flight check failed (test)")
    _with_flight_hook(monkeypatch, lambda f: f.preflight_checks.append(refuse))
    result, m = _hitl()
    assert result.exit_code == 1 and "pre-flight" in result.reason
    assert m["commands_sent"] == 0 and m["vehicle_final_mode"] == "HOLD"


def test_cancel_and_reap_finishes_every_task():
    async def main():
        async def forever():
            while True:
                try:
                    await asyncio.sleep(1)
                except asyncio.CancelledError:
                    pass                      # swallows the first cancellation (as gh-86296 can)
                    await asyncio.sleep(0)
                    raise

        async def fails():
            raise ValueError("x")
        tasks = [asyncio.create_task(forever()), asyncio.create_task(fails())]
        await asyncio.sleep(0.01)
        await cancel_and_reap(*tasks, None)
        return tasks
    tasks = asyncio.run(main())
    assert all(t.done() for t in tasks)


def test_error_counts_by_kind():
    e = ErrorCounts()
    assert e.as_metrics() == {"errors_total": 0} and e.summary() == ""
    e.record("telemetry", ValueError("bad"))
    e.record("telemetry", ValueError("bad"))
    e.record("camera", KeyError("k"))
    assert e.as_metrics() == {"errors_total": 3, "errors_camera_KeyError": 1, "errors_telemetry_ValueError": 2}
    assert e.summary() == "err 3"


def test_a_telemetry_handler_error_is_counted_not_swallowed():
    from companion.mavlink.link import VehicleLink

    class _Transport:
        mav = None
        address = "test"

        def add_listener(self, fn):
            pass

    class _Broken:
        def get_type(self):
            raise RuntimeError("malformed")

        def get_srcSystem(self):
            return 1

    vl = VehicleLink(_Transport())
    vl._on_message(_Broken())
    assert vl.errors.as_metrics()["errors_telemetry_RuntimeError"] == 1
