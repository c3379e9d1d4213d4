"""Speed of the simulated vehicle (``sim_bridge.vehicle.vehicle.SimVehicle``) with one MAVLink link.

Rows (measured, never asserted):

* ``lockstep_rtf_default_rates``: vehicle seconds per wall second in lockstep
  (``advance``), 100 Hz ticks (plant, emulated PX4 holding HOLD, camera) with
  the default telemetry rates of ``DEFAULT_RATES_HZ`` and the 50 Hz camera sent
  as real UDP datagrams to a local socket that reads them.
* ``lockstep_rtf_hitl_rates``: the same with the state messages at 100 Hz, as
  the companion requests them (``companion.mavlink.link.telemetry_rates``).
* ``speed8_achieved``: vehicle seconds per wall second when running free at
  ``--speed 8`` (the real-time loop; ``overruns`` counts backlogs it dropped).
* ``tick_wall_us``: wall time per lockstep tick at the default rates.
"""
from __future__ import annotations

import asyncio
import time


class _Sink:
    """A UDP socket that reads every waiting datagram whenever it is readable (the receiving side)."""

    def __init__(self):
        import socket
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.datagrams = 0
        self.bytes = 0
        asyncio.get_running_loop().add_reader(self.sock.fileno(), self._drain)

    def _drain(self):
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            self.datagrams += 1
            self.bytes += len(data)

    def close(self):
        asyncio.get_running_loop().remove_reader(self.sock.fileno())
        self.sock.close()


async def _open_sink():
    sink = _Sink()
    return sink, sink, sink.port


async def _lockstep(seconds: float, rates: dict | None) -> dict:
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig
    transport, sink, port = await _open_sink()
    v = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{port}",), lockstep=True, rates_hz=rates))
    await v.start()
    try:
        await v.advance(0.2)                         # warm-up (numba, first sends)
        await asyncio.sleep(0.05)
        sink._drain()
        t0, w0, d0, s0 = v.time_s, time.perf_counter(), sink.datagrams, v.links[0].stats.tx_messages
        await v.advance(seconds)
        wall = time.perf_counter() - w0
        await asyncio.sleep(0.05)
        sink._drain()
        sim = v.time_s - t0
        ticks = int(round(sim / v.dt))
        return {"rtf": sim / wall, "tick_us": wall / max(ticks, 1) * 1e6,
                "msgs_per_sim_s": (v.links[0].stats.tx_messages - s0) / sim,
                "received_fraction": (sink.datagrams - d0) / max(v.links[0].stats.tx_messages - s0, 1)}
    finally:
        await v.stop()
        transport.close()


async def _free(speed: float, wall_s: float) -> dict:
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig
    transport, sink, port = await _open_sink()
    v = SimVehicle(config=VehicleConfig(links=(f"udpout://127.0.0.1:{port}",), speed=speed))
    await v.start()
    try:
        await asyncio.sleep(0.3)
        t0, w0 = v.time_s, time.perf_counter()
        await asyncio.sleep(wall_s)
        wall = time.perf_counter() - w0
        return {"achieved": (v.time_s - t0) / wall, "overruns": v.counters.overruns}
    finally:
        await v.stop()
        transport.close()


def run(quick: bool = False) -> list[dict]:
    """Benchmark rows ``{name, value, unit, note}``."""
    from companion.mavlink.link import telemetry_rates
    from pymavlink.dialects.v20 import common as mavlink2
    from sim_bridge.vehicle.vehicle import DEFAULT_RATES_HZ

    seconds = 3.0 if quick else 15.0
    wall = 2.0 if quick else 6.0
    d = asyncio.run(_lockstep(seconds, None))
    hitl = {}
    for mid, hz in telemetry_rates(100.0).items():
        cls = mavlink2.mavlink_map.get(mid)
        if cls is not None and cls.msgname in DEFAULT_RATES_HZ:
            hitl[cls.msgname] = hz
    h = asyncio.run(_lockstep(seconds, hitl))
    f = asyncio.run(_free(8.0, wall))
    return [
        {"name": "lockstep_rtf_default_rates", "value": round(d["rtf"], 2), "unit": "x real time",
         "note": f"100 Hz ticks, one UDP link, default telemetry ({d['msgs_per_sim_s']:.0f} msg/s of vehicle time, "
                 f"{100 * d['received_fraction']:.0f}% read by the receiver), {seconds:g} s simulated"},
        {"name": "tick_wall_us", "value": round(d["tick_us"], 1), "unit": "us/tick",
         "note": "lockstep, default telemetry rates"},
        {"name": "lockstep_rtf_hitl_rates", "value": round(h["rtf"], 2), "unit": "x real time",
         "note": f"state messages at 100 Hz as the companion requests ({h['msgs_per_sim_s']:.0f} msg/s, "
                 f"{100 * h['received_fraction']:.0f}% read)"},
        {"name": "speed8_achieved", "value": round(f["achieved"], 2), "unit": "x real time",
         "note": f"--speed 8 free-running for {wall:g} s wall, default rates, {f['overruns']} overruns"},
    ]


if __name__ == "__main__":
    for row in run(quick=True):
        print(f"{row['name']:28s} {row['value']:>10} {row['unit']:12s} {row['note']}")
