"""The simulated camera as a network camera: rendered frames served as an MJPEG stream over HTTP on loopback.

Wire format (what a companion or any MJPEG client reads; ``cv2.VideoCapture``
with OpenCV's FFmpeg backend opens it as a URL):

``GET /stream.mjpg`` (any path) answers::

    HTTP/1.0 200 OK
    Content-Type: multipart/x-mixed-replace; boundary=slungloadframe

followed by one part per frame::

    --slungloadframe
    Content-Type: image/jpeg
    Content-Length: N
    X-Vehicle-Time-Us: T        # vehicle time of the middle of the exposure [us]
    X-Frame-Index: K            # k of the frame clock t = k / rate_hz

    <N bytes of JPEG>

The time header follows mjpg-streamer's ``X-Timestamp`` idea with the vehicle's
clock (the one MAVLink's ``time_boot_ms``/``time_usec`` carry), so the
companion's reader (``companion.vision.source.MjpegHttpSource``) stamps each
frame with its exposure time. A client that falls behind loses frames (a
camera does not wait): when more than ``max_buffer_bytes`` are queued for a
client, new frames are skipped for it and counted.

:func:`attach_image_camera` renders frames on a ``SimVehicle``'s camera clock
(``sim_bridge.camera.render.RenderedCamera``; the ground is the vehicle's home
plane, NED z = 0) and publishes them.
"""
from __future__ import annotations

import asyncio
from typing import Any

import cv2
import numpy as np

BOUNDARY = "slungloadframe"
TIME_HEADER = "X-Vehicle-Time-Us"
INDEX_HEADER = "X-Frame-Index"


def encode_part(jpeg: bytes, t_s: float, index: int) -> bytes:
    """One multipart part (boundary line, headers, JPEG, CRLF)."""
    head = (f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
            f"{TIME_HEADER}: {int(round(t_s * 1e6))}\r\n{INDEX_HEADER}: {int(index)}\r\n\r\n")
    return head.encode("ascii") + jpeg + b"\r\n"


class MjpegServer:
    """Serves published frames to every connected HTTP client (asyncio, loopback by default).

    Counters: ``frames_published``, ``clients_served``, ``frames_skipped`` (slow clients),
    ``client_errors`` (by kind in ``errors``).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, jpeg_quality: int = 90,
                 max_buffer_bytes: int = 2_000_000):
        self.host, self.port = host, int(port)
        self.jpeg_quality = int(jpeg_quality)
        self.max_buffer_bytes = int(max_buffer_bytes)
        self._server: asyncio.AbstractServer | None = None
        self._clients: list[asyncio.StreamWriter] = []
        self._handlers: set[asyncio.Task] = set()
        self.frames_published = 0
        self.clients_served = 0
        self.frames_skipped = 0
        self.errors: dict[str, int] = {}

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/stream.mjpg"

    async def start(self) -> None:
        self._server = await asyncio.start_server(self._handle, self.host, self.port)
        self.port = self._server.sockets[0].getsockname()[1]

    async def stop(self) -> None:
        """Close every client and wait for their handlers to end (none is left for the loop to cancel)."""
        if self._server is not None:
            self._server.close()
        for w in list(self._clients):
            w.close()
        self._clients.clear()
        if self._handlers:
            done, pending = await asyncio.wait(set(self._handlers), timeout=2.0)
            for t in pending:
                t.cancel()
                self._count("handler_cancelled")
            if pending:
                await asyncio.wait(pending, timeout=1.0)
        if self._server is not None:
            await self._server.wait_closed()
            self._server = None

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        self._handlers.add(task)
        try:
            await self._serve(reader, writer)
        finally:
            self._handlers.discard(task)

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            request = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 5.0)
        except (asyncio.TimeoutError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, ConnectionError) as exc:
            self._count(type(exc).__name__)
            writer.close()
            return
        if not request.startswith(b"GET "):
            writer.write(b"HTTP/1.0 405 Method Not Allowed\r\nContent-Length: 0\r\n\r\n")
            writer.close()
            return
        writer.write((f"HTTP/1.0 200 OK\r\nServer: slungload-sim-camera\r\nCache-Control: no-cache\r\n"
                      f"Connection: close\r\n"
                      f"Content-Type: multipart/x-mixed-replace; boundary={BOUNDARY}\r\n\r\n").encode("ascii"))
        self._clients.append(writer)
        self.clients_served += 1
        try:
            await reader.read()            # until the client goes away
        except ConnectionError as exc:
            self._count(type(exc).__name__)
        finally:
            if writer in self._clients:
                self._clients.remove(writer)
            writer.close()

    def _count(self, kind: str) -> None:
        self.errors[kind] = self.errors.get(kind, 0) + 1

    def encode(self, image: np.ndarray, t_s: float, index: int) -> bytes | None:
        """The multipart part of one frame (JPEG-encoded; thread-safe, no I/O)."""
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            return None
        return encode_part(buf.tobytes(), t_s, index)

    def publish(self, image: np.ndarray, t_s: float, index: int) -> None:
        """JPEG-encode ``image`` once and queue it to every client (no waiting)."""
        if not self._clients:
            self.frames_published += 1
            return
        self.publish_part(self.encode(image, t_s, index))

    def publish_part(self, part: bytes | None) -> None:
        """Queue an encoded part (:meth:`encode`) to every client; event-loop thread only."""
        self.frames_published += 1
        if part is None:
            self._count("encode_failed")
            return
        for w in list(self._clients):
            if w.is_closing():
                self._clients.remove(w)
                continue
            if w.transport.get_write_buffer_size() > self.max_buffer_bytes:
                self.frames_skipped += 1
                continue
            w.write(part)


def attach_image_camera(sim: Any, config, server: MjpegServer, seed: int | None = None, threaded: bool = False):
    """Render frames on ``sim``'s camera clock and publish them on ``server``; returns the ``RenderedCamera``.

    ``sim`` is a ``sim_bridge.vehicle.vehicle.SimVehicle``; frames are rendered from its true plant state
    after each tick while it is airborne, with the ground at its home (NED z = 0).

    ``threaded``: render and JPEG-encode in a worker thread (OpenCV releases the GIL), so that a
    real-time vehicle keeps its tick rate on a busy computer; a frame due while the previous one is
    still being drawn is dropped (``cam.frames_busy``), as a camera that cannot keep its frame rate
    drops frames. Without it (lockstep runs) each frame is drawn inside the tick that exposes it.
    """
    from sim_bridge.camera.render import RenderedCamera

    cam = RenderedCamera(sim.vehicle, config, ground_down_m=0.0, seed=seed)
    cam.frames_busy = 0
    if not threaded:
        def on_tick(vehicle) -> None:
            if vehicle.autopilot.landed:
                return
            frame = cam.observe(vehicle.time_s, vehicle.plant.state)
            if frame is not None:
                server.publish(frame.image, frame.t_s, frame.index)

        sim.add_tick_hook(on_tick)
        return cam

    import concurrent.futures

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="sim-camera")
    busy = {"future": None}
    loop = asyncio.get_running_loop()

    def draw(t_s, state, k):
        frame = cam.renderer.render(t_s, state, index=k)
        part = server.encode(frame.image, frame.t_s, frame.index)
        loop.call_soon_threadsafe(server.publish_part, part)

    def on_tick_threaded(vehicle) -> None:
        if vehicle.autopilot.landed:
            return
        k = cam.due(vehicle.time_s)
        if k is None:
            return
        fut = busy["future"]
        if fut is not None and not fut.done():
            cam.frames_busy += 1                                     # still drawing the last one: lost
            return
        if fut is not None and fut.exception() is not None:
            server._count(f"render_{type(fut.exception()).__name__}")
        busy["future"] = pool.submit(draw, vehicle.time_s, vehicle.plant.state, k)

    sim.add_tick_hook(on_tick_threaded)
    cam.executor = pool
    return cam
