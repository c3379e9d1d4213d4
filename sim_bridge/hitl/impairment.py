"""A small seeded UDP impairment proxy: loss, duplication and jitter (hence reordering), blackouts and delays.

Used by the tests (``tests/support/udp_impair.py`` re-exports it) and by ``tools/outcome_campaign.py``.

    vehicle --udpout--> [proxy.vehicle_port] ==impaired==> companion (udpin port)
    vehicle <---------- [same socket]        <=impaired==  [companion-side socket] <-- companion replies

Every datagram, in both directions, is dropped with probability ``loss``, else sent after a
delay uniform in ``[0, jitter_s]`` (so later datagrams may overtake it), and with probability
``duplicate`` sent a second time after its own random delay. One ``numpy.random.Generator``
seeded with ``seed`` decides everything, so a run is reproducible up to the event loop's timing.
"""
from __future__ import annotations

import asyncio

import numpy as np


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_datagram):
        self.on_datagram = on_datagram
        self.transport = None

    def connection_made(self, transport):
        self.transport = transport

    def datagram_received(self, data, addr):
        self.on_datagram(data, addr)


class ImpairmentProxy:
    """Start with ``await ImpairmentProxy.start(companion_port, ...)``; the vehicle sends to ``vehicle_port``."""

    def __init__(self, companion_port: int, loss: float, duplicate: float, jitter_s: float, seed: int):
        self.companion_addr = ("127.0.0.1", int(companion_port))
        self.loss, self.duplicate, self.jitter_s = float(loss), float(duplicate), float(jitter_s)
        self.rng = np.random.default_rng(seed)
        self.vehicle_addr = None
        self.counts = {"forwarded": 0, "dropped": 0, "duplicated": 0}
        self._vehicle_side = self._companion_side = None
        self._blackout_until = -1.0
        self._delay_until, self._delay_s = -1.0, 0.0

    @classmethod
    async def start(cls, companion_port: int, loss: float = 0.05, duplicate: float = 0.05,
                    jitter_s: float = 0.05, seed: int = 1) -> "ImpairmentProxy":
        self = cls(companion_port, loss, duplicate, jitter_s, seed)
        loop = asyncio.get_running_loop()
        _, self._vehicle_side = await loop.create_datagram_endpoint(
            lambda: _Side(self._from_vehicle), local_addr=("127.0.0.1", 0))
        _, self._companion_side = await loop.create_datagram_endpoint(
            lambda: _Side(self._from_companion), local_addr=("127.0.0.1", 0))
        return self

    @property
    def vehicle_port(self) -> int:
        return self._vehicle_side.transport.get_extra_info("sockname")[1]

    def blackout(self, duration_s: float) -> None:
        """Drop every datagram, both directions, for ``duration_s`` from now (a link outage)."""
        self._blackout_until = asyncio.get_running_loop().time() + float(duration_s)

    def delay(self, extra_s: float, window_s: float) -> None:
        """For ``window_s`` from now, deliver every datagram (both directions) ``extra_s`` late (a congested
        link's buffer): the telemetry keeps coming, ``extra_s`` old."""
        loop = asyncio.get_running_loop()
        self._delay_until, self._delay_s = loop.time() + float(window_s), float(extra_s)

    def _impair(self, send, data: bytes) -> None:
        loop = asyncio.get_running_loop()
        if loop.time() < self._blackout_until:
            self.counts["dropped"] += 1
            return
        if loop.time() < self._delay_until:
            self.counts["delayed"] = self.counts.get("delayed", 0) + 1
            loop.call_later(self._delay_s, send, data)
            return
        if self.rng.random() < self.loss:
            self.counts["dropped"] += 1
            return
        copies = 2 if self.rng.random() < self.duplicate else 1
        if copies == 2:
            self.counts["duplicated"] += 1
        for _ in range(copies):
            loop.call_later(float(self.rng.uniform(0.0, self.jitter_s)), send, data)
        self.counts["forwarded"] += 1

    def _from_vehicle(self, data, addr):
        self.vehicle_addr = addr
        self._impair(lambda d: self._send(self._companion_side, d, self.companion_addr), data)

    def _from_companion(self, data, addr):
        if self.vehicle_addr is not None:
            self._impair(lambda d: self._send(self._vehicle_side, d, self.vehicle_addr), data)

    @staticmethod
    def _send(side, data, addr):
        if side.transport is not None and not side.transport.is_closing():
            side.transport.sendto(data, addr)

    def close(self) -> None:
        for side in (self._vehicle_side, self._companion_side):
            if side is not None and side.transport is not None:
                side.transport.close()
