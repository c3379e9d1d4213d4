"""``slungload px4-sim`` end to end (a real process, a scripted PX4 on TCP, the tlog read by pymavlink), the
payload camera reaching the companion's VehicleLink on its own link (``fly --payload-link``), and
``--export-params``."""
import asyncio
import math
import re
import subprocess
import sys
import threading

import numpy as np
import pytest
from px4_peer import Px4Peer
from pymavlink import mavutil

from companion.cli import main
from companion.mavlink.link import VehicleLink
from companion.mavlink.transport import open_link
from companion.params import VehicleParams
from sim_bridge.px4_sim.hil_sensors import HilSensorConfig
from sim_bridge.px4_sim.simulator import Px4SimConfig, Px4Simulator
from sim_bridge.px4_sim.link import Px4SimServer
from sim_bridge.px4_sim.params_file import hover_output, thrust_model_factor

VEHICLE = VehicleParams.from_toml()


def test_px4_sim_process_serves_a_px4_until_duration_and_writes_a_tlog(tmp_path):
    """The command listens (port 0), PX4 connects and flies 1 s in lockstep, exit 0; mavlogdump-readable tlog."""
    tlog = tmp_path / "sim.tlog"
    proc = subprocess.Popen([sys.executable, "-m", "companion.cli", "px4-sim", "--listen", "tcpin://127.0.0.1:0",
                             "--speed", "max", "--duration-s", "1", "--payload-link", "none", "--tlog", str(tlog)],
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()
        port = int(re.search(r"tcp port (\d+)", line).group(1))
        peer = Px4Peer(port)
        peer.boot()
        n = peer.fly(300, timeout_s=5.0)
        assert proc.wait(30) == 0
        assert n == 250                                     # 1 s at 250 Hz, then the simulator ended
        peer.close()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stderr.close()
    log = mavutil.mavlink_connection(str(tlog))
    seen = {}
    while True:
        m = log.recv_match()
        if m is None:
            break
        seen[m.get_type()] = seen.get(m.get_type(), 0) + 1
    assert seen["HIL_SENSOR"] == 250 and seen["HIL_GPS"] == 10
    assert seen["HIL_ACTUATOR_CONTROLS"] >= 249 and seen["HEARTBEAT"] >= 2


def test_bad_options_exit_2_with_one_line(capsys):
    assert main(["px4-sim", "--listen", "udpin://0.0.0.0:4560"]) == 2
    assert main(["px4-sim", "--speed", "0"]) == 2
    assert main(["px4-sim", "--mag-field", "3,63"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(e.startswith("slungload px4-sim: ") for e in err)


def test_export_params_is_a_qgc_params_file_matching_the_vehicle(tmp_path):
    """Tab-separated 'vehicle component name value type'; PX4's thrust model maps MPC_THR_HOVER to the true hover output."""
    path = tmp_path / "pelican.params"
    assert main(["px4-sim", "--export-params", str(path)]) == 0
    rows = {}
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            continue
        sysid, compid, name, value, ptype = line.split("\t")
        assert (sysid, compid) == ("1", "1") and ptype in ("6", "9")
        rows[name] = float(value) if ptype == "9" else int(value)
    assert [rows[f"PWM_MAIN_FUNC{i}"] for i in range(1, 5)] == [101, 102, 103, 104]
    assert rows["CA_ROTOR_COUNT"] == 4
    # PX4 SITL has neither (its simulated PWM is always 1000-2000 us; HIL_ACT_* are HITL builds')
    assert not [n for n in rows if n.startswith(("PWM_MAIN_MIN", "PWM_MAIN_MAX", "HIL_ACT_"))]
    f, t = rows["THR_MDL_FAC"], rows["MPC_THR_HOVER"]
    assert f == pytest.approx(thrust_model_factor(VEHICLE), rel=1e-6) and 0.1 < t < 0.8
    u = (-(1 - f) + math.sqrt((1 - f) ** 2 + 4 * f * t)) / (2 * f)      # PX4: solve f u^2 + (1-f) u = t
    assert u == pytest.approx(hover_output(VEHICLE), abs=1e-6)
    assert rows["CA_ROTOR0_KM"] > 0 and rows["CA_ROTOR2_KM"] < 0       # motors 0, 1 CCW; 2, 3 CW
    assert rows["CA_ROTOR0_PX"] > 0 and rows["CA_ROTOR0_PY"] > 0       # motor 0 front-right


def _params(path):
    return {line.split("\t")[2]: line.split("\t")[3] for line in path.read_text().splitlines()
            if not line.startswith("#")}


def test_export_params_per_target_and_px4_version(tmp_path):
    """HITL adds the flight controller's pulse range and HIL_ACT_FUNCn; v1.13 (mixers) has no CA_*/PWM_MAIN_FUNCn
    but needs COM_RC_IN_MODE 4 and COM_RCL_EXCEPT 7 for a companion-only setup."""
    hitl, v113 = tmp_path / "hitl.params", tmp_path / "v113.params"
    assert main(["px4-sim", "--export-params", str(hitl), "--target", "hitl"]) == 0
    assert main(["px4-sim", "--export-params", str(v113), "--px4-version", "1.13"]) == 0
    h, o = _params(hitl), _params(v113)
    assert [h[f"PWM_MAIN_MIN{i}"] for i in range(1, 5)] == ["1000"] * 4 and h["PWM_MAIN_MAX4"] == "2000"
    assert [h[f"HIL_ACT_FUNC{i}"] for i in range(1, 5)] == ["101", "102", "103", "104"]
    assert o["COM_RC_IN_MODE"] == "4" and o["COM_RCL_EXCEPT"] == "7"
    assert not [n for n in o if n.startswith(("CA_", "PWM_MAIN_FUNC", "HIL_ACT_"))]


def test_payload_camera_reaches_the_companion_stamped_in_px4s_clock():
    """LANDING_TARGET on the payload link arrives in VehicleLink (fly --payload-link wiring), time = HIL_SENSOR's."""
    loop = asyncio.new_event_loop()
    sim = Px4Simulator(VEHICLE, Px4SimConfig(sensors=HilSensorConfig(noise=False)))

    async def setup():
        companion_side = await open_link("udpin://127.0.0.1:0", source_system=245, source_component=191,
                                         queue_size=0)
        unused = await open_link("udpin://127.0.0.1:0", source_system=245, source_component=191, queue_size=0)
        vlink = VehicleLink(unused)
        companion_side.add_listener(vlink.camera_message)           # as fly_cmd wires --payload-link
        port = companion_side.local_address[1]
        sim_side = await open_link(f"udpout://127.0.0.1:{port}", source_system=1, source_component=100)
        server = Px4SimServer(sim, "127.0.0.1", 0, speed=None, payload_link=sim_side)
        await server.start()
        return vlink, server, (companion_side, unused, sim_side)

    vlink, server, links = loop.run_until_complete(setup())
    thread = threading.Thread(target=loop.run_forever, daemon=True)
    thread.start()
    try:
        samples = []
        vlink.on_camera(samples.append)
        peer = Px4Peer(server.port)
        peer.boot()
        peer.fly(260)
        peer.next_sensor()
        peer.drain(0.3)
        times = {m.time_usec for m in peer.sensors}
        assert len(samples) >= 10                                    # 50 Hz for ~1 s
        assert all(round(s.t_s * 1e6) in times for s in samples)     # PX4's clock
        assert np.abs([[s.tan_x, s.tan_y] for s in samples]).max() < 1e-6   # payload straight below
        peer.close()
    finally:
        async def close():
            await server.close()
            for link in links:
                link.close()
        asyncio.run_coroutine_threadsafe(close(), loop).result(5)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(5)
        loop.close()


def test_hitl_over_a_serial_line_in_real_time():
    """HITL: px4-sim on a serial device (a pty here), PX4's side answering; sensors flow, controls arm the motors."""
    import os
    import tty

    from pymavlink.dialects.v20 import common as mavlink2

    from companion.mavlink.transport import open_link as _open
    from sim_bridge.px4_sim.link import run_realtime

    master, slave = os.openpty()
    tty.setraw(master)
    sim = Px4Simulator(VEHICLE, Px4SimConfig(sensors=HilSensorConfig(noise=False)))
    px4 = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    px4.robust_parsing = True
    got = []
    u = hover_output(VEHICLE)

    async def flight_controller():
        loop = asyncio.get_running_loop()

        def readable():
            for m in px4.parse_buffer(os.read(master, 4096)) or []:
                if m.get_type() == "HIL_SENSOR":
                    got.append(m)
                    os.write(master, px4.hil_actuator_controls_encode(m.time_usec, [u] * 4 + [0.0] * 12,
                                                                      1 | 128, 0).pack(px4))
        loop.add_reader(master, readable)

    async def main():
        link = await _open(f"serial://{os.ttyname(slave)}:921600", source_system=1, source_component=51,
                           queue_size=0)
        await flight_controller()
        try:
            return await run_realtime(sim, link, duration_s=0.4)
        finally:
            asyncio.get_running_loop().remove_reader(master)
            link.close()

    try:
        counters = asyncio.run(main())
    finally:
        os.close(master)
        os.close(slave)
    assert counters["sensor_messages"] == 100 and len(got) >= 90
    assert np.all(np.diff([m.time_usec for m in got]) == 4000)
    assert sim.armed and sim.counters["actuator_messages"] >= 90
    assert sim.rpm_cmd == pytest.approx([sim.rpm_cmd[0]] * 4) and sim.rpm_cmd[0] > VEHICLE.rpm_min


def test_fly_refuses_a_bad_payload_link(tmp_path, capsys):
    """fly --payload-link with an unusable URL: one line naming the option, exit 2."""
    from companion.config import data_path
    code = main(["fly", str(data_path("example_schedule.toml")), "--connect", "udpin://127.0.0.1:0",
                 "--payload-link", "bogus://x", "--log", str(tmp_path), "--no-plots", "--quiet"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("slungload fly: cannot open --payload-link bogus://x")
