"""px4-sim against hostile or absurd input: saturate, clamp, NAK, and end with a reason, never hang.

Each case was a crash, a hang or a lockstep bypass before: an int16 overflow (``struct.error``) that
killed the connection task at |vz| > 327 m/s, one HIL_ACTUATOR_CONTROLS at ``time_usec = 2^64-1``
that let physics free-run without PX4, SET_MESSAGE_INTERVAL with NaN/inf that dropped PX4's
connection with a traceback, and a failed connection task that left the process waiting for ever.
"""
import io
import math
import threading
import time

import pytest
from px4_peer import MAV_CMD_SET_MESSAGE_INTERVAL, Px4Peer
from pymavlink.dialects.v20 import common as mavlink2

from companion.params import VehicleParams
from sim_bridge.px4_sim import link as px4_sim_link
from sim_bridge.px4_sim.hil_sensors import HilSensorConfig
from sim_bridge.px4_sim.simulator import Px4SimConfig, Px4Simulator, saturate_fields
from px4_sim_server import Running

VEHICLE = VehicleParams.from_toml()


def _sim():
    return Px4Simulator(VEHICLE, Px4SimConfig(sensors=HilSensorConfig(noise=False)))


def test_every_packed_field_saturates_and_is_counted():
    """400 m/s up, 3000 km high: HIL_STATE_QUATERNION and HIL_GPS pack, their int fields at the type's limit."""
    sim = _sim()
    sim.set_message_interval(115, 4000)
    sim.plant.set_state(quad_position=[0.0, 0.0, -3.0e6], quad_velocity=[500.0, -500.0, -400.0])
    mav = mavlink2.MAVLink(io.BytesIO())
    msgs = sim.sensor_messages(mav)            # k = 0: HIL_SENSOR, HIL_GPS and ground truth are all due
    for m in msgs:
        mav.send(m)                            # packs: struct.error here before
    by_type = {m.get_type(): m for m in msgs}
    truth, gps = by_type["HIL_STATE_QUATERNION"], by_type["HIL_GPS"]
    assert (truth.vx, truth.vy, truth.vz) == (32767, -32768, -32768)
    assert truth.alt == 2 ** 31 - 1 and gps.alt == 2 ** 31 - 1
    assert gps.vd == -32768 and gps.vel == 65535
    assert sim.counters["saturated_values"] >= 7
    assert sim.saturations["HIL_STATE_QUATERNION.vz"] == 1 and sim.saturations["HIL_GPS.vd"] == 1


def test_saturate_fields_clamps_floats_and_nan_ints():
    """float32 cannot hold 1e39 (struct's OverflowError before): +-FLT_MAX; NaN in an integer field: 0; counted."""
    counts = {}
    out = saturate_fields("hil_state_quaternion", [2 ** 70, [1, 0, 0, 0], 1e39, -math.inf, math.nan,
                                                   1.0, 2.0, 3.0, math.nan, 0, 0, -5, 70000, 1.4, 0, 0], counts)
    assert out[0] == 2 ** 64 - 1 and out[2] == pytest.approx(3.4028234663852886e38) and out[3] < -3e38
    assert math.isnan(out[4])                      # a NaN float stays NaN (PX4's own "no value")
    assert out[8] == 0 and out[11] == 0 and out[12] == 65535 and out[13] == 1
    assert counts == {"HIL_STATE_QUATERNION.time_usec": 1, "HIL_STATE_QUATERNION.rollspeed": 1,
                      "HIL_STATE_QUATERNION.pitchspeed": 1, "HIL_STATE_QUATERNION.vx": 1,
                      "HIL_STATE_QUATERNION.ind_airspeed": 1, "HIL_STATE_QUATERNION.true_airspeed": 1}


def test_a_vehicle_out_of_control_keeps_its_connection():
    """Over TCP: ground truth at 400 m/s arrives saturated and lockstep goes on (the connection died before)."""
    sim = _sim()
    run = Running(sim)
    try:
        peer = Px4Peer(run.port)
        peer.boot()
        assert peer.fly(3) == 3
        sim.plant.set_state(quad_position=[0.0, 0.0, -5000.0], quad_velocity=[0.0, 0.0, -400.0])
        assert peer.fly(60) == 60                        # 60 more samples answered: the server is alive
        assert peer.truth and min(m.vz for m in peer.truth) == -32768
        assert run.server.counters["disconnects"] == 0 and sim.counters["saturated_values"] > 0
        peer.close()
    finally:
        run.close()


def test_an_actuator_time_from_the_future_does_not_switch_lockstep_off():
    """One HIL_ACTUATOR_CONTROLS at time_usec 2^64-1 answers the current sample only; then physics waits again."""
    sim = _sim()
    run = Running(sim, lockstep_timeout_s=30.0)
    try:
        peer = Px4Peer(run.port)
        peer.boot()
        assert peer.fly(5) == 5
        assert peer.next_sensor(5.0) is not None          # sample 6 (unanswered)
        peer.conn.mav.hil_actuator_controls_send(2 ** 64 - 1, [0.0] * 16, 1, 1)
        seen = 0
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            if peer.next_sensor(max(0.01, deadline - time.monotonic())) is not None:
                seen += 1
        assert seen == 1, f"{seen} samples without an answer (lockstep off)"   # sample 7, then it waits
        assert run.server.counters["future_actuator_times"] == 1
        peer.close()
    finally:
        run.close()


def test_bad_set_message_interval_is_denied_and_the_connection_stays():
    """NaN message id, infinite or negative interval: COMMAND_ACK MAV_RESULT_DENIED; sensors keep flowing."""
    sim = _sim()
    run = Running(sim)
    try:
        peer = Px4Peer(run.port)
        peer.boot()
        assert peer.fly(3) == 3
        for mid, interval in ((math.nan, 5000.0), (115.0, math.inf), (115.0, -7.0), (115.5, 5000.0)):
            peer.conn.mav.command_long_send(0, 0, MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, interval, 0, 0, 0, 0, 0)
            assert peer.fly(3) == 3
        assert peer.fly(20) == 20
        results = [a.result for a in peer.acks]
        assert results[0] == mavlink2.MAV_RESULT_ACCEPTED                       # PX4's own request at boot
        assert results[1:] == [mavlink2.MAV_RESULT_DENIED] * 4
        assert run.server.counters["disconnects"] == 0 and sim.counters["denied_commands"] == 4
        peer.close()
    finally:
        run.close()


def test_a_failing_connection_task_ends_px4_sim_with_a_reason_and_exit_1(monkeypatch, capsys):
    """An error inside the connection task: `slungload px4-sim` prints why and exits 1 (it waited for ever before)."""
    from companion.cli import main

    servers = []
    start = px4_sim_link.Px4SimServer.start

    async def recording_start(self):
        port = await start(self)
        servers.append(self)
        return port

    def broken(self, mav):
        raise RuntimeError("sensor model exploded")

    monkeypatch.setattr(px4_sim_link.Px4SimServer, "start", recording_start)
    monkeypatch.setattr(Px4Simulator, "sensor_messages", broken)
    result = {}
    t = threading.Thread(target=lambda: result.setdefault(
        "code", main(["px4-sim", "--listen", "tcpin://127.0.0.1:0", "--payload-link", "none", "--quiet"])),
        daemon=True)
    t.start()
    deadline = time.monotonic() + 20.0
    while not servers and time.monotonic() < deadline:
        time.sleep(0.01)
    assert servers, "px4-sim did not listen"
    peer = Px4Peer(servers[0].port)
    peer.boot()
    t.join(20.0)
    peer.close()
    assert not t.is_alive(), "px4-sim still running after its connection task failed"
    assert result["code"] == 1
    err = capsys.readouterr().err
    assert "connection task failed: RuntimeError: sensor model exploded" in err and "Traceback" not in err
