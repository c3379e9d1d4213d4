"""px4-sim's TCP server (``Px4SimServer``) on an event loop in a background thread, for tests that play PX4."""
from __future__ import annotations

import asyncio
import threading
import time

from sim_bridge.px4_sim.link import Px4SimServer
from sim_bridge.px4_sim.simulator import Px4Simulator


class Running:
    """A Px4SimServer on an event loop in a background thread (port 0)."""

    def __init__(self, sim: Px4Simulator, **kw):
        self.sim = sim
        self.loop = asyncio.new_event_loop()
        self.server = Px4SimServer(sim, "127.0.0.1", 0, speed=None, **kw)
        self.port = self.loop.run_until_complete(self.server.start())
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def wait(self, predicate, timeout_s=10.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.01)
        return False

    def close(self):
        asyncio.run_coroutine_threadsafe(self.server.close(), self.loop).result(5)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)
        self.loop.close()
