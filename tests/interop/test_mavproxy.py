"""MAVProxy (a ground station nobody here wrote) against a plain ``slungload serve``.

MAVProxy is started as users start it (``mavproxy.py --master=udpin:...``) and
driven through its stdin like a person at its prompt; the test reads what it
prints. Claims: MAVProxy sees the vehicle (system 1 component 1), its mode,
arm state, parameters and position; its ``arm throttle``, ``takeoff`` and mode
changes are ACCEPTED and show up in the vehicle's HEARTBEAT.

MAVProxy 1.8.75's ``mode NAME`` fails inside MAVProxy for every PX4 vehicle
before anything is sent (it hands pymavlink's ``px4_map`` tuple to
``command_long_send``: "required argument is not a float"); its own generic
command sender ``long DO_SET_MODE <base> <main> <sub>`` is what works, and the
mode list (``mode`` without argument) comes from the vehicle's PX4 identity.
PX4 reads NAV_TAKEOFF's altitude as AMSL, so ``takeoff`` is given home + 5 m.

No timed assertions: every wait is for a line MAVProxy prints, with a generous
limit that only ends a hung run.
"""
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

from ports import serve_bound_port
from sim_bridge.vehicle.vehicle import DEFAULT_HOME

MAVPROXY = shutil.which("mavproxy.py") or os.path.join(os.path.dirname(sys.executable), "mavproxy.py")
WAIT_S = 60.0     # upper bound for one expected line (a hung run), not a speed claim



class Console:
    """MAVProxy's stdin/stdout as a person at the prompt uses them."""

    def __init__(self, argv, cwd):
        self.proc = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, bufsize=1)
        self.lines: queue.Queue[str] = queue.Queue()
        self.transcript: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def send(self, command: str) -> None:
        self.transcript.append(">>> " + command)
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = WAIT_S) -> re.Match:
        rx = re.compile(pattern)
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            self.transcript.append(line)
            m = rx.search(line)
            if m:
                return m
        raise AssertionError(f"MAVProxy never printed /{pattern}/; transcript:\n" + "\n".join(self.transcript[-60:]))

    def close(self):
        # MAVProxy's "exit" leaves its module threads running for ~10 s; nothing here depends on how it
        # ends, so a short grace, then SIGTERM, then SIGKILL
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(timeout=1.0)
            except (subprocess.TimeoutExpired, BrokenPipeError, OSError):
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()


@pytest.fixture
def served(tmp_path):
    """A plain ``slungload serve`` listening on a port it bound itself, and a MAVProxy connected to it."""
    if not os.path.exists(MAVPROXY):
        pytest.fail("MAVProxy is not installed: pip install -e '.[test]'")
    # serve binds port 0 itself and prints it; MAVProxy connects out to it (its heartbeat gives serve the peer)
    serve = subprocess.Popen([sys.executable, "-m", "companion.cli", "serve", "--listen",
                              "udpin://127.0.0.1:0", "--no-gcs", "--status-interval", "0", "--ready-delay-s", "0"],
                             cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    port = serve_bound_port(serve)
    console = Console([sys.executable, MAVPROXY, f"--master=udpout:127.0.0.1:{port}",
                       "--default-modules=param,mode,arm,cmdlong,misc,wp,fence,rally,log",
                       "--state-basedir", str(tmp_path)], cwd=tmp_path)
    try:
        yield console
    finally:
        console.close()
        serve.send_signal(signal.SIGINT)
        try:
            out, _ = serve.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            serve.kill()
            out, _ = serve.communicate()
        assert serve.returncode == 0, out


def test_mavproxy_sees_the_vehicle_and_flies_it(served):
    c = served
    c.expect(r"Detected vehicle 1:1")
    n = int(c.expect(r"Received (\d+) parameters").group(1))
    assert n >= 10
    # parameters by name, with the value the vehicle holds
    c.send("param show MPC_LAND_SPEED")
    assert float(c.expect(r"MPC_LAND_SPEED\s+([-\d.]+)").group(1)) == pytest.approx(0.7)
    c.send("param set MPC_LAND_SPEED 0.8")            # MAVProxy queues the PARAM_SET and sends it soon
    for _ in range(20):
        c.send("param fetch MPC_LAND_SPEED")           # read back: MAVProxy prints "NAME = value"
        value = float(c.expect(r"MPC_LAND_SPEED = ([-\d.]+)").group(1))
        if value == pytest.approx(0.8):
            break
        time.sleep(0.2)                                # pacing the prompt, not a measured time
    assert value == pytest.approx(0.8)
    # PX4's modes, as MAVProxy knows them for a PX4 autopilot, and the vehicle's current one
    c.send("mode")
    modes = c.expect(r"Available modes:\s+(.*)").group(1)
    assert "LOITER" in modes and "TAKEOFF" in modes and "LAND" in modes
    # position: at home (the vehicle starts at home: on the ground or above it)
    c.send("status GLOBAL_POSITION_INT")
    m = c.expect(r"GLOBAL_POSITION_INT \{.*lat : (-?\d+), lon : (-?\d+), alt : (-?\d+), relative_alt : (-?\d+)")
    lat, lon, alt_mm, rel_mm = (int(x) for x in m.groups())
    assert lat == pytest.approx(DEFAULT_HOME[0] * 1e7, abs=20) and lon == pytest.approx(DEFAULT_HOME[1] * 1e7, abs=20)
    assert alt_mm - rel_mm == pytest.approx(DEFAULT_HOME[2] * 1000, abs=5)
    # arm throttle -> ACCEPTED and HEARTBEAT armed
    c.send("arm throttle")
    c.expect(r"COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
    for _ in range(50):       # the HEARTBEAT MAVProxy shows may predate the ACK (1 Hz stream): ask again
        c.send("status HEARTBEAT")
        base = int(c.expect(r"HEARTBEAT \{.*base_mode : (\d+)").group(1))
        if base & 128:
            break
        time.sleep(0.2)                                # pacing the prompt, not a measured time
    assert base & 128                                  # MAV_MODE_FLAG_SAFETY_ARMED
    # takeoff: PX4's altitude is AMSL -> home + 5 m; the vehicle ends at least 4.5 m up
    c.send(f"takeoff {DEFAULT_HOME[2] + 5.0:.1f}")
    c.expect(r"COMMAND_ACK: NAV_TAKEOFF: ACCEPTED")
    for _ in range(60):
        c.send("status GLOBAL_POSITION_INT")
        rel = int(c.expect(r"GLOBAL_POSITION_INT \{.*relative_alt : (-?\d+)").group(1))
        if rel >= 4500:
            break
        time.sleep(0.5)                                # pacing the prompt, not a measured time
    assert rel >= 4500
    # mode changes through MAVProxy's command sender: LAND (4/6), then HOLD (AUTO.LOITER 4/3)
    c.send("long DO_SET_MODE 1 4 6")
    c.expect(r"COMMAND_ACK: DO_SET_MODE: ACCEPTED")
    c.expect(r"Mode LAND")
    c.send("long DO_SET_MODE 1 4 3")
    c.expect(r"COMMAND_ACK: DO_SET_MODE: ACCEPTED")
    c.expect(r"Mode LOITER")
