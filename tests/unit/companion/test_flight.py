"""The flight sequence's hook points and error accounting (companion.mavlink.flight, .tasks)."""
from __future__ import annotations

import asyncio

import pytest

from companion.mavlink import flight as fl
from companion.mavlink.flight_config import EXIT_FAILED, FlightAbort
from companion.mavlink.tasks import ErrorCounts, cancel_and_reap
from sim_bridge.hitl.command import load_target, run_hitl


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


# ------------------------------------------------------------------ what the vehicle is, whether it is ready
def test_px4_version_and_the_output_levels_it_takes():
    """AUTOPILOT_VERSION.flight_sw_version as PX4 packs it; actuator/motors refused on PX4 >= 1.14 (naming
    --output attitude and why) and on a vehicle without the SET_ACTUATOR_TARGET capability; v1.13 takes them."""
    from companion.mavlink import autopilot as ap
    v117, v113 = 0x01110040, 0x010D03FF               # measured: PX4 v1.17.0-alpha1 SITL, v1.13.3
    assert ap.px4_version(v117) == (1, 17, 0, 64) and ap.version_text(v117) == "1.17.0-alpha"
    assert ap.version_text(v113) == "1.13.3" and ap.version_text(None) == "unknown"
    for out in ("actuator", "motors"):
        why = ap.output_refusal(out, v117, 0xE8FF)
        assert why and "removed in v1.14" in why and "--output attitude" in why and "1.17" in why
        assert ap.output_refusal(out, v113, 0xE4FF) is None
        assert "capability" in ap.output_refusal(out, v113, 0xE4FF & ~ap.CAPABILITY_SET_ACTUATOR_TARGET)
    assert ap.output_refusal("attitude", v117) is None and ap.output_refusal("setpoint", v117) is None
    assert ap.sends_statustext_to_gcs_only(v113) and not ap.sends_statustext_to_gcs_only(v117)
    assert not ap.sends_statustext_to_gcs_only(None)


def test_readiness_names_what_is_missing_in_px4s_order():
    """Boot state, pre-arm bit (once the vehicle reports it, or on PX4 >= 1.14), home, GPS 3D fix."""
    import numpy as np
    from pymavlink.dialects.v20 import common as c
    from companion.mavlink.autopilot import readiness_missing
    from companion.mavlink.link import Telemetry
    tel = Telemetry(system_status=c.MAV_STATE_UNINIT, gps_fix_type=1)
    miss = readiness_missing(tel)
    assert [m.split(" (")[0] for m in miss] == ["system status past boot", "home position", "GPS 3D fix"]
    tel.flight_sw_version = 0x01110040
    assert any("pre-arm" in m for m in readiness_missing(tel))
    tel.system_status, tel.gps_fix_type, tel.prearm_ok = c.MAV_STATE_STANDBY, 3, True
    tel.home_position_local = np.zeros(3)
    assert readiness_missing(tel) == []


def test_positions_are_measured_from_home_and_setpoints_sent_back_in_the_vehicles_frame():
    """With the frame origin at home's z, LOCAL_POSITION_NED / ODOMETRY z are shifted by it and a setpoint
    position is shifted back (PX4's EKF origin sat 0.9-1.2 m off the ground)."""
    import numpy as np
    from pymavlink.dialects.v20 import common as c
    from companion.mavlink.link import VehicleLink

    class _Link:
        mav = c.MAVLink(None, srcSystem=1, srcComponent=1)
        address = "test"

    vl = VehicleLink(_Link(), target_system=1, target_component=1)
    mav = c.MAVLink(None, srcSystem=1, srcComponent=1)

    def feed(m):
        vl.handle(c.MAVLink(None, srcSystem=1, srcComponent=1).decode(bytearray(m.pack(mav))))

    feed(mav.home_position_encode(0, 0, 0, 0.0, 0.0, 0.95, [1, 0, 0, 0], 0, 0, 0))
    assert vl.telemetry.has_home and vl.telemetry.home_position_local[2] == np.float32(0.95)
    vl.frame_origin_z_m = float(vl.telemetry.home_position_local[2])
    feed(mav.local_position_ned_encode(1000, 1.0, 2.0, -1.55, 0.0, 0.0, 0.0))
    assert vl.telemetry.position[2] == pytest.approx(-1.55 - 0.95, abs=1e-6)      # 2.5 m above home
    assert vl.to_vehicle_frame([0.0, 0.0, -2.5])[2] == pytest.approx(-2.5 + 0.95, abs=1e-6)


def test_arming_is_retried_while_temporarily_rejected_and_refused_after_the_timeout():
    """PX4 answers TEMPORARILY_REJECTED while its checks settle: fly re-sends the arm command each second
    until it is accepted; past ``ready_timeout_s`` it gives up (exit 1) naming the vehicle's reason; any
    other refusal is not retried."""
    import types
    from pymavlink.dialects.v20 import common as c
    from companion.mavlink import flight_prepare as fp
    from companion.mavlink.link import CommandError

    class _Clock:                       # a vehicle clock running fast: each look at it is 0.1 s later
        t = 0.0

        def now(self):
            self.t += 0.1
            return self.t

    def make(results, timeout_s=5.0):
        clock = _Clock()

        async def arm(_on=True):
            clock.t += 0.5
            r = results.pop(0)
            if r != c.MAV_RESULT_ACCEPTED:
                vl.statustexts.append("Arming denied: ekf2 missing data")
                raise CommandError("MAV_CMD_COMPONENT_ARM_DISARM refused by the vehicle", r, 400)
        vl = types.SimpleNamespace(arm=arm, statustexts=[])
        flight = types.SimpleNamespace(vlink=vl, clock=clock, log=lambda text: None, ready_t0=(0.0, float("inf")),
                                       config=types.SimpleNamespace(ready_timeout_s=timeout_s))
        return flight

    T, A, D = c.MAV_RESULT_TEMPORARILY_REJECTED, c.MAV_RESULT_ACCEPTED, c.MAV_RESULT_DENIED
    results = [T, T, A]
    asyncio.run(fp.arm_when_accepted(make(results)))
    assert results == []                                     # three attempts, the third accepted
    with pytest.raises(FlightAbort) as exc:
        asyncio.run(fp.arm_when_accepted(make([T] * 50, timeout_s=2.0)))
    assert exc.value.code == EXIT_FAILED and "TEMPORARILY_REJECTED" in exc.value.reason
    assert "ekf2 missing data" in exc.value.reason
    denied = [D, A]
    with pytest.raises(CommandError, match="ekf2 missing data"):
        asyncio.run(fp.arm_when_accepted(make(denied)))
    assert denied == [A]                                     # not retried


def test_output_level_and_cascade_are_string_enums_that_equal_their_names():
    """FlightConfig.output becomes an OutputLevel and the emulated PX4's cascade a Cascade: typed, yet equal to
    (and formatted, and JSON-encoded as) the strings users' scripts and metrics.json use."""
    import json

    from companion.mavlink.flight_config import OUTPUTS, FlightConfig, OutputLevel
    from companion.params import VehicleParams
    from sim_bridge.vehicle.autopilot import CASCADES, Cascade

    cfg = FlightConfig(vehicle=VehicleParams.from_toml(), output="attitude")
    assert cfg.output is OutputLevel.ATTITUDE and cfg.output == "attitude" and f"{cfg.output}" == "attitude"
    assert json.dumps({"output": cfg.output}) == '{"output": "attitude"}'
    assert FlightConfig(vehicle=VehicleParams.from_toml()).output is OutputLevel.SETPOINT
    assert OUTPUTS == ("setpoint", "attitude", "actuator", "motors") and CASCADES == ("px4", "thesis")
    assert Cascade("thesis") is Cascade.THESIS and Cascade.PX4 == "px4"
    with pytest.raises(ValueError, match="--output must be one of setpoint, attitude, actuator, motors"):
        FlightConfig(vehicle=VehicleParams.from_toml(), output="thrust")
