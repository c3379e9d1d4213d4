"""A scripted PX4 for the PX4-simulator tests, written from PX4's ``simulator_mavlink`` behaviour.

PX4-Autopilot ``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``:
PX4 is the TCP client (``connect`` to port 4560, retried until accepted), sends
a HEARTBEAT (autopilot 12 = PX4, base_mode bit 128 when armed) from its sender
thread before anything else, asks for HIL_STATE_QUATERNION with
MAV_CMD_SET_MESSAGE_INTERVAL (param1 115, param2 5000 us), sets its clock to
each HIL_SENSOR's ``time_usec`` and answers with HIL_ACTUATOR_CONTROLS stamped
with that clock (``mode`` 1 | 128 when armed, ``flags`` 1 = lockstep, controls
all zero while disarmed). The TCP connection and MAVLink framing are
pymavlink's own (``mavutil`` tcp client), not code of this project.
"""
from __future__ import annotations

import math
import socket
import time

from pymavlink import mavutil

HIL_STATE_QUATERNION_ID = 115
MAV_CMD_SET_MESSAGE_INTERVAL = 511


class Px4Peer:
    """The PX4 side of the link: clock from time_usec, one actuator answer per HIL_SENSOR."""

    def __init__(self, port: int, host: str = "127.0.0.1"):
        deadline = time.monotonic() + 10.0
        while True:   # PX4 retries connect() until the simulator accepts
            try:
                self.conn = mavutil.mavlink_connection(f"tcp:{host}:{port}", source_system=1, source_component=1)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.01)
        self.clock_us = 0
        self.sensors: list = []
        self.gps: list = []
        self.truth: list = []
        self.acks: list = []
        self.heartbeats: list = []
        self.last_sensor = None

    def boot(self, armed: bool = False) -> None:
        """PX4's first messages: HEARTBEAT, then the ground-truth request."""
        m = self.conn.mav
        m.heartbeat_send(2, 12, 128 if armed else 0, 0, 3)
        m.command_long_send(0, 0, MAV_CMD_SET_MESSAGE_INTERVAL, 0, HIL_STATE_QUATERNION_ID, 5000, 0, 0, 0, 0, 0)

    def next_sensor(self, timeout_s: float = 10.0):
        """Read until the next HIL_SENSOR (recording everything else); None on timeout or close."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.5))
            if msg is None:
                if self.simulator_closed():
                    return None
                continue
            t = msg.get_type()
            if t == "HIL_SENSOR":
                self.clock_us = msg.time_usec          # px4_clock_settime(CLOCK_MONOTONIC, time_usec)
                self.sensors.append(msg)
                self.last_sensor = msg
                return msg
            if t == "HIL_GPS":
                self.gps.append(msg)
            elif t == "HIL_STATE_QUATERNION":
                self.truth.append(msg)
            elif t == "COMMAND_ACK":
                self.acks.append(msg)
            elif t == "HEARTBEAT":
                self.heartbeats.append(msg)

    def simulator_closed(self) -> bool:
        """True once the simulator closed the TCP connection (EOF)."""
        try:
            return self.conn.port.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return True

    def drain(self, timeout_s: float = 0.2) -> None:
        """Record what follows the last HIL_SENSOR in its batch (GPS, ground truth), without answering."""
        assert self.next_sensor(timeout_s) is None, "a HIL_SENSOR came without an answer (lockstep broken)"

    def answer(self, controls=(0.0, 0.0, 0.0, 0.0), armed: bool = False) -> None:
        """HIL_ACTUATOR_CONTROLS for the current clock (actuator_controls_from_outputs)."""
        c = [0.0] * 16
        if armed:
            for i, v in enumerate(controls):
                c[i] = v
        self.conn.mav.hil_actuator_controls_send(self.clock_us, c, 1 | (128 if armed else 0), 1)

    def fly(self, n: int, controls=(0.0, 0.0, 0.0, 0.0), armed: bool = False, timeout_s: float = 10.0) -> int:
        """Answer ``n`` HIL_SENSORs; ``controls`` may be a callable of the sensor message. Returns answers sent."""
        sent = 0
        for _ in range(n):
            msg = self.next_sensor(timeout_s)
            if msg is None:
                break
            self.answer(controls(msg) if callable(controls) else controls, armed)
            sent += 1
        return sent

    def send_nan_controls(self) -> None:
        c = [math.nan] * 16
        self.conn.mav.hil_actuator_controls_send(self.clock_us, c, 1 | 128, 1)

    def close(self) -> None:
        self.conn.close()
