"""Differential harness: one client scenario against ``serve`` and against real PX4 SITL, compared as traces.

A scenario is ``async def scenario(d: Driver)``: it sends MAVLink (pymavlink messages through
``companion.mavlink.transport``) and waits in *vehicle* time (``await d.wait(s)``), so the same script
runs against

* ``serve`` -- an in-process :class:`sim_bridge.vehicle.vehicle.SimVehicle` in lockstep (``wait`` advances it),
  booted as PX4 SITL boots (on the ground, disarmed), ready at once;
* PX4 SITL on ``slungload px4-sim --speed max`` (lockstep with its simulator; ``wait`` pumps the link
  until PX4's ``time_boot_ms`` has advanced by that much), after "Ready for takeoff!".

While waiting the driver sends a ground-station HEARTBEAT at 1 Hz (unless ``d.gcs_heartbeat`` is False) and the scenario's setpoint stream
(``d.stream = callable``) at 20 Hz, both in vehicle time, and records a :class:`Trace`:
COMMAND_ACK results, the mode and arming sequence (HEARTBEAT), EXTENDED_SYS_STATE landed states,
MISSION_ITEM_REACHED, STATUSTEXT, the parameters read (PARAM_VALUE), and the trajectory
(LOCAL_POSITION_NED position relative to the scenario start and velocity, ATTITUDE tilt).

:func:`compare` lists the differences between two traces; a test fails on every difference that
``docs/sim_bridge.md``'s table "Differences from PX4 SITL" does not list with its reason.
"""
from __future__ import annotations

import asyncio
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from companion.mavlink import px4_modes
from companion.mavlink.transport import open_link

M = mavlink2
DOCS = Path(__file__).resolve().parents[3] / "docs" / "sim_bridge.md"
STREAM_PERIOD_S = 0.05
HEARTBEAT_PERIOD_S = 1.0


@dataclass
class Trace:
    acks: list = field(default_factory=list)          # (command, result)
    modes: list = field(default_factory=list)         # mode names, consecutive duplicates dropped
    armed: list = field(default_factory=list)         # armed states, consecutive duplicates dropped
    landed: list = field(default_factory=list)        # MAV_LANDED_STATE, consecutive duplicates dropped
    reached: list = field(default_factory=list)       # MISSION_ITEM_REACHED seq
    texts: list = field(default_factory=list)         # (severity, text)
    params: dict = field(default_factory=dict)        # name -> value (last PARAM_VALUE)
    track: list = field(default_factory=list)         # (t_s, n, e, d, tilt_deg, vn, ve, vd) from the scenario start

    def add(self, seq: list, value) -> None:
        if not seq or seq[-1] != value:
            seq.append(value)


class Driver:
    """What a scenario uses: ``send``, ``command``, ``wait``, ``wait_until``, ``stream``, ``trace``."""

    def __init__(self, link, target_system: int):
        self.link = link
        self.mav = link.mav
        self.sys = target_system
        self.trace = Trace()
        self.stream = None
        self.gcs_heartbeat = True        # False: the ground station falls silent (datalink-loss scenarios)
        self.t_s = None                  # vehicle time of the newest message [s]
        self.t0_s = None
        self._origin = None
        self.altitude_amsl_m = float("nan")
        self.lat_lon_e7 = (0, 0)         # the vehicle's own global position (GLOBAL_POSITION_INT) [1e-7 deg]
        self._tilt = 0.0
        self.yaw_rad = 0.0               # the vehicle's heading (ATTITUDE)
        self.battery_pct = -1            # BATTERY_STATUS battery_remaining [%]
        self._next_hb = self._next_sp = -math.inf
        self._upload = None
        self.mission_acks: list = []

    async def upload(self, items, mission_type: int = 0, timeout_s: float = 10.0) -> int | None:
        """Upload a plan (items: (frame, command, p1, p2, p3, p4, x, y, z)); the MISSION_ACK result."""
        self._upload = (list(items), mission_type)
        n = len(self.mission_acks)
        self.send(self.mav.mission_count_encode(self.sys, 1, len(items), mission_type))
        await self.wait_until(lambda d: len(d.mission_acks) > n, timeout_s)
        self.trace.acks.append(("MISSION_ACK", self.mission_acks[-1] if len(self.mission_acks) > n else None))
        return self.trace.acks[-1][1]

    # ------------------------------------------------------------------ sending
    def send(self, msg) -> None:
        self.link.send(msg, allow_nonfinite=True)

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(self.sys, 1, command, 0, *p))

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0) -> None:
        self.send(self.mav.command_int_encode(self.sys, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z))

    def set_mode(self, name: str) -> None:
        main, sub = px4_modes.mode_from_name(name)
        self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def position_setpoint(self, x, y, z, mask=0b0000_1101_1111_1000, frame=M.MAV_FRAME_LOCAL_NED,
                          vx=0.0, vy=0.0, vz=0.0, yaw=0.0, yaw_rate=0.0):
        """A SET_POSITION_TARGET_LOCAL_NED builder; positions relative to the scenario's origin (PX4's
        local origin sits at its EKF origin, not at home)."""
        o = self._origin if self._origin is not None else np.zeros(3)
        return lambda: self.mav.set_position_target_local_ned_encode(
            0, self.sys, 1, frame, mask, x + o[0], y + o[1], z + o[2], vx, vy, vz, 0, 0, 0, yaw, yaw_rate)

    def param_set(self, name: str, value: float, param_type: int = M.MAV_PARAM_TYPE_REAL32) -> None:
        """PARAM_SET; an integer type goes as its bytes in the float field (PX4's byte-wise encoding)."""
        wire = float(value)
        if param_type == M.MAV_PARAM_TYPE_INT32:
            import struct
            wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        self.send(self.mav.param_set_encode(self.sys, 1, name.encode(), wire, param_type))

    def attitude_setpoint(self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float,
                          body_rates=None):
        """A SET_ATTITUDE_TARGET builder: an attitude (NED, FRD body) and thrust, or with ``body_rates``
        (rad/s) the rates alone (attitude ignored, type_mask bit 7)."""
        from companion.frames import euler_to_quat
        q = [float(v) for v in euler_to_quat(roll_rad, pitch_rad, yaw_rad)]
        if body_rates is None:
            mask, rates = 0b0000_0111, (0.0, 0.0, 0.0)
        else:
            mask, rates = 0b1000_0000, tuple(float(r) for r in body_rates)
        return lambda: self.mav.set_attitude_target_encode(0, self.sys, 1, mask, q, *rates, thrust)

    def param_read(self, name: str) -> None:
        self.send(self.mav.param_request_read_encode(self.sys, 1, name.encode(), -1))

    # ------------------------------------------------------------------ time
    def _handle(self, msg) -> None:
        t = msg.get_type()
        if msg.get_srcSystem() != self.sys:
            return
        if hasattr(msg, "time_boot_ms"):
            self.t_s = msg.time_boot_ms * 1e-3
        tr = self.trace
        if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
            main, sub = px4_modes.decode_custom_mode(msg.custom_mode)
            tr.add(tr.modes, px4_modes.mode_name(main, sub))
            tr.add(tr.armed, bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED))
        elif t == "COMMAND_ACK":       # PX4 ACKs DO_SET_MODE twice: consecutive duplicates are one answer
            tr.add(tr.acks, (msg.command, msg.result))
        elif t == "EXTENDED_SYS_STATE":
            tr.add(tr.landed, msg.landed_state)
        elif t == "MISSION_ITEM_REACHED":
            tr.add(tr.reached, msg.seq)
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and self._upload is not None:
            items, mtype = self._upload
            if msg.mission_type == mtype and msg.seq < len(items):
                f, cmd, p1, p2, p3, p4, x, y, z = items[msg.seq]
                self.send(self.mav.mission_item_int_encode(self.sys, 1, msg.seq, f, cmd, 0, 1, p1, p2, p3, p4,
                                                           x, y, z, mtype))
        elif t == "MISSION_ACK" and self._upload is not None:
            self.mission_acks.append(msg.type)
            self._upload = None
        elif t == "STATUSTEXT":
            tr.texts.append((msg.severity, msg.text))
        elif t == "PARAM_VALUE":
            tr.params[msg.param_id] = msg.param_value
        elif t == "ATTITUDE":
            self._tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(msg.roll) * math.cos(msg.pitch)))))
            self.yaw_rad = msg.yaw
        elif t == "BATTERY_STATUS":
            self.battery_pct = msg.battery_remaining
        elif t == "GLOBAL_POSITION_INT":
            self.altitude_amsl_m = msg.alt * 1e-3        # the vehicle's own AMSL estimate
            self.lat_lon_e7 = (msg.lat, msg.lon)
        elif t == "LOCAL_POSITION_NED":
            p = np.array([msg.x, msg.y, msg.z])
            if self._origin is None:
                self._origin = p
            if self.t0_s is not None:
                r = p - self._origin
                tr.track.append((self.t_s - self.t0_s, r[0], r[1], r[2], self._tilt, msg.vx, msg.vy, msg.vz))

    def _pump(self) -> None:
        while (m := self.link.recv_nowait()) is not None:
            self._handle(m)
        if self.t_s is None:
            return
        if self.gcs_heartbeat and self.t_s >= self._next_hb:
            self.send(self.mav.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            self._next_hb = self.t_s + HEARTBEAT_PERIOD_S
        if self.stream is not None and self.t_s >= self._next_sp:
            self.send(self.stream())
            self._next_sp = self.t_s + STREAM_PERIOD_S

    async def _step(self) -> None:
        raise NotImplementedError

    async def wait(self, seconds: float) -> None:
        """Let ``seconds`` of vehicle time pass (pumping messages, heartbeat and stream)."""
        end = self.t_s + seconds
        while self.t_s < end:
            await self._step()
            self._pump()

    async def wait_until(self, predicate, timeout_s: float) -> bool:
        end = self.t_s + timeout_s
        while self.t_s < end:
            await self._step()
            self._pump()
            if predicate(self):
                return True
        return False

    @property
    def mode(self) -> str:
        return self.trace.modes[-1] if self.trace.modes else ""

    @property
    def position(self) -> np.ndarray:
        return np.array(self.trace.track[-1][1:4]) if self.trace.track else np.zeros(3)

    async def begin(self) -> None:
        """Wait for the vehicle's clock and position, then start the trace clock."""
        for _ in range(100000):
            await self._step()
            self._pump()
            if self.t_s is not None and self._origin is not None and self.trace.modes:
                break
        if self.mode != "HOLD":              # a shared PX4 keeps the mode of the previous scenario
            self.set_mode("HOLD")
            await self.wait_until(lambda d: d.mode == "HOLD", 3.0)
            await self.wait(0.2)
        self._origin = None
        await self.wait(0.1)
        self.t0_s = self.t_s
        self.trace = Trace(modes=list(self.trace.modes[-1:]), armed=list(self.trace.armed[-1:]),
                           landed=list(self.trace.landed[-1:]))


class ServeDriver(Driver):
    def __init__(self, link, vehicle):
        super().__init__(link, vehicle.config.system_id)
        self.vehicle = vehicle

    async def _step(self) -> None:
        await self.vehicle.advance(0.02)


class Px4Driver(Driver):
    async def _step(self) -> None:
        await asyncio.sleep(0.0005)


async def run_on_serve(scenario) -> Trace:
    """Run ``scenario`` against an in-process lockstep ``serve`` (booted like PX4 SITL, ready at once)."""
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig
    client = await open_link("udpin://127.0.0.1:0", source_system=255, source_component=190)
    v = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{client.local_address[1]}",), lockstep=True))
    await v.start()
    try:
        d = ServeDriver(client, v)
        await d.begin()
        await scenario(d)
        return d.trace
    finally:
        await v.stop()
        client.close()


async def run_on_px4(scenario, run) -> Trace:
    """Run ``scenario`` against a ready PX4 SITL run (tests/support/px4_sitl.py)."""
    client = await open_link(run.offboard_url.replace("0.0.0.0", "127.0.0.1"), source_system=255,
                             source_component=190)
    try:
        d = Px4Driver(client, run.instance + 1)
        await d.begin()
        await scenario(d)
        return d.trace
    finally:
        client.close()


# -------------------------------------------------------------------- comparison
@dataclass(frozen=True)
class Tolerance:
    position_m: float = 1.0
    tilt_deg: float = 8.0
    velocity_m_s: float = 1.0


def _at(track, t):
    for row in track:
        if row[0] >= t:
            return row
    return track[-1] if track else None


def compare(name: str, serve: Trace, px4: Trace, fields=("acks", "modes", "armed", "landed", "reached"),
            params=(), samples_s=(), tol: Tolerance = Tolerance(), param_tol: float = 1e-9,
            param_rel: float = 1e-6) -> list[str]:
    """Differences as ``"SCENARIO FIELD: serve X, PX4 Y"`` lines (empty: the traces agree)."""
    out = []
    for f in fields:
        a, b = getattr(serve, f), getattr(px4, f)
        if a != b:
            out.append(f"{name} {f}: serve {a}, PX4 {b}")
    for p in params:
        a, b = serve.params.get(p), px4.params.get(p)
        if a is None or b is None or not math.isclose(a, b, rel_tol=param_rel, abs_tol=param_tol):
            out.append(f"{name} param {p}: serve {a}, PX4 {b}")
    for t in samples_s:
        a, b = _at(serve.track, t), _at(px4.track, t)
        if a is None or b is None:
            out.append(f"{name} track@{t}: missing")
            continue
        if np.linalg.norm(np.subtract(a[1:4], b[1:4])) > tol.position_m:
            out.append(f"{name} position@{t}: serve {np.round(a[1:4], 2).tolist()}, PX4 {np.round(b[1:4], 2).tolist()}")
        if abs(a[4] - b[4]) > tol.tilt_deg:
            out.append(f"{name} tilt@{t}: serve {a[4]:.1f}, PX4 {b[4]:.1f}")
        if np.linalg.norm(np.subtract(a[5:8], b[5:8])) > tol.velocity_m_s:
            out.append(f"{name} velocity@{t}: serve {np.round(a[5:8], 2).tolist()}, PX4 {np.round(b[5:8], 2).tolist()}")
    return out


def documented_differences(path: Path = DOCS) -> dict[tuple[str, str], str]:
    """(scenario, field) -> reason, from the table under "Differences from PX4 SITL" in docs/sim_bridge.md."""
    text = path.read_text(encoding="utf-8")
    part = text.split("## Differences from PX4 SITL", 1)
    table = {}
    if len(part) == 2:
        for line in part[1].splitlines():
            m = re.match(r"\|\s*`?([\w-]+)`?\s*\|\s*`?([\w@.\s-]+?)`?\s*\|\s*(.+?)\s*\|\s*$", line)
            if m and m.group(1) not in ("scenario",) and not set(m.group(1)) <= {"-"}:
                table[(m.group(1), m.group(2).strip())] = m.group(3)
            if line.startswith("## "):
                break
    return table


def undocumented(diffs: list[str], table: dict) -> list[str]:
    """The differences whose (scenario, field) the docs' table does not list."""
    out = []
    for d in diffs:
        scen, rest = d.split(" ", 1)
        fieldname = rest.split(":", 1)[0]
        key = fieldname.split("@")[0]
        if (scen, fieldname) not in table and (scen, key) not in table:
            out.append(d)
    return out


def track_summary(trace: Trace, every_s: float = 1.0) -> str:
    """t:(n, e, d, tilt) once a second, for failure messages and the docs' tables."""
    out, nxt = [], 0.0
    for t, n, e, dd, tilt, *_ in trace.track:
        if t >= nxt:
            out.append(f"{t:.0f}:({n:.2f},{e:.2f},{dd:.2f},{tilt:.0f})")
            nxt += every_s
    return " ".join(out)
