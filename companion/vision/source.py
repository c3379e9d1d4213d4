"""Camera frame sources on the companion: the simulated vehicle's MJPEG stream, or anything ``cv2.VideoCapture`` opens.

This module is I/O (sockets, devices, files), like ``companion/mavlink/``: the
camera is the companion's second input from the vehicle, and it sits next to the
detector it feeds (docs/architecture.md lists it among the companion's I/O
modules). Everything downstream (``marker``, ``pipeline``, the estimators) is
pure and gets ``(t_s, image)`` pairs.

Sources (``open_source(SPEC)``):

* ``http://HOST:PORT/PATH`` -- an MJPEG stream (``multipart/x-mixed-replace``)
  read by :class:`MjpegHttpSource`: ``slungload serve``/``hitl``'s simulated
  camera (``sim_bridge.camera.stream``), mjpg-streamer, IP cameras. A part's
  ``X-Vehicle-Time-Us`` header, when present, is the frame's exposure time on
  the vehicle clock; otherwise the frame is stamped on arrival.
* anything else -- :class:`VideoCaptureSource`, ``cv2.VideoCapture(SPEC)``: a
  device number (``0``) or path (``/dev/video0``), a video file, an RTSP/UDP
  URL or a GStreamer pipeline where the OpenCV build has it. ``cv2:URL``
  forces VideoCapture for an http URL. Frames are stamped on arrival.

"Stamped on arrival" uses the ``clock`` given to :func:`open_source` (the
flight passes its vehicle-clock estimate), so every frame has a time in the
controller's time base. ``FrameSource.process`` (if set) runs on every frame
in the reader thread -- the flight puts the marker detection there, so that a
slow detection never stalls the control loop. Both readers run in a daemon thread and keep at most
``max_queue`` undelivered frames (older ones are dropped and counted: a late
frame is worth less than a fresh one); :meth:`FrameSource.poll` returns those
waiting, oldest first.

A source that cannot be opened, or delivers no frame within ``timeout_s``,
raises :class:`CameraSourceError` with one line saying why -- before the
vehicle is armed. Time limits: the HTTP connect and the whole answer (status line and
headers) within ``timeout_s``, the first frame within the same deadline, and once streaming no
``recv`` waits longer than ``timeout_s`` (a stream that stops sending ends the reader: its
``failure`` says so and the flight falls back). :func:`open_source_async` opens from asyncio so
that a cancellation (Ctrl-C: ``asyncio.run`` cancels the main task) closes the socket at once
instead of waiting for the deadline.
"""
from __future__ import annotations

import asyncio
import collections
import dataclasses
import socket
import threading
import time
import urllib.parse
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from companion.errors import SlungloadError


class CameraSourceError(SlungloadError, RuntimeError):
    """The camera source could not be opened or delivered no frame (message: ``SPEC: reason``)."""


@dataclass(frozen=True)
class CameraFrame:
    """One received frame: exposure (or arrival) time ``t_s`` in the caller's time base, grey image."""

    t_s: float
    index: int
    image: np.ndarray
    received_s: float          # clock() when it arrived
    stamped: bool              # True: t_s is the sender's exposure time stamp
    processed: bool = False    # True: ``FrameSource.process`` ran on it in the reader thread
    result: Any = None         # what it returned (e.g. the marker detection)


class FrameSource:
    """Base: a reader thread filling a bounded queue. Counters: ``frames_received``, ``frames_dropped``,
    ``errors`` (by kind)."""

    def __init__(self, spec: str, clock: Callable[[], float] | None = None, max_queue: int = 4):
        self.spec = str(spec)
        self.clock = clock or time.monotonic
        self._queue: collections.deque[CameraFrame] = collections.deque()
        self._max_queue = int(max_queue)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._first = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames_received = 0
        self.frames_dropped = 0
        self.errors: dict[str, int] = {}
        self.failure: str | None = None
        #: optional ``process(image, t_s)`` run on each frame in the reader thread (e.g. marker detection,
        #: so that the control loop only takes the result); its exceptions are counted, not raised
        self.process: Callable[[np.ndarray, float], Any] | None = None

    # -- subclass API ----------------------------------------------------------------
    def _connect(self, timeout_s: float) -> None:       # raise CameraSourceError
        raise NotImplementedError

    def _run(self) -> None:                              # reader loop, calls self._push
        raise NotImplementedError

    # -- common ------------------------------------------------------------------------
    def _count(self, kind: str) -> None:
        self.errors[kind] = self.errors.get(kind, 0) + 1

    def _push(self, frame: CameraFrame) -> None:
        proc = self.process
        if proc is not None:
            try:
                frame = dataclasses.replace(frame, processed=True, result=proc(frame.image, frame.t_s))
            except Exception as exc:          # counted by kind; the frame goes on unprocessed
                self._count(f"process_{type(exc).__name__}")
        with self._lock:
            self._queue.append(frame)
            while len(self._queue) > self._max_queue:
                self._queue.popleft()
                self.frames_dropped += 1
        self.frames_received += 1
        self._first.set()

    def _thread_main(self) -> None:
        try:
            self._run()
        except Exception as exc:          # reported through .failure and the error counter
            self.failure = f"{type(exc).__name__}: {exc}"
            self._count(type(exc).__name__)
        finally:
            self._first.set()

    def open(self, timeout_s: float = 5.0) -> "FrameSource":
        """Connect and wait for the first frame, both within ``timeout_s`` in all (a server that trickles
        one byte a second is cut off at the deadline); raises :class:`CameraSourceError`."""
        deadline = time.monotonic() + timeout_s
        self._connect(timeout_s)
        self._thread = threading.Thread(target=self._thread_main, name=f"camera {self.spec}", daemon=True)
        self._thread.start()
        # short waits: the main thread stays responsive (a Ctrl-C is taken between them)
        while not self._first.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
            if time.monotonic() >= deadline:
                break
        if not self._first.is_set() or self.frames_received == 0:
            # the reason before closing: the close itself ends the reader ("stream ended")
            why = self.failure or f"no frame within {timeout_s:g} s"
            self.close()
            raise CameraSourceError(f"{self.spec}: opened but {why}")
        return self

    def poll(self) -> list[CameraFrame]:
        """Frames received since the last poll, oldest first."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def close(self) -> None:
        self._stop.set()

    def stats(self) -> dict:
        return {"camera_source": self.spec, "camera_frames_received": self.frames_received,
                "camera_frames_dropped_in_queue": self.frames_dropped,
                "camera_source_errors": dict(self.errors), "camera_source_failure": self.failure}


class MjpegHttpSource(FrameSource):
    """``multipart/x-mixed-replace`` JPEG stream over HTTP (see the module docstring)."""

    def _connect(self, timeout_s: float) -> None:
        u = urllib.parse.urlsplit(self.spec)
        if u.scheme != "http" or not u.hostname:
            raise CameraSourceError(f"{self.spec}: not an http://HOST:PORT/PATH URL")
        try:
            self._sock = socket.create_connection((u.hostname, u.port or 80), timeout=timeout_s)
        except OSError as exc:
            raise CameraSourceError(f"{self.spec}: cannot connect: {exc.strerror or exc}") from None
        path = (u.path or "/") + (f"?{u.query}" if u.query else "")
        # the whole answer (status line and headers) within timeout_s: the socket timeout bounds one recv
        # only, so a server sending a byte a second would hold us for ever; at the deadline the socket is
        # shut down, which ends the blocked read
        cut = threading.Event()

        def cut_off():
            cut.set()
            try:
                self._sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        timer = threading.Timer(max(0.0, timeout_s), cut_off)
        timer.daemon = True
        timer.start()
        try:
            self._sock.sendall(f"GET {path} HTTP/1.0\r\nHost: {u.hostname}\r\nUser-Agent: slungload\r\n\r\n"
                               .encode())
            self._file = self._sock.makefile("rb")
            status = self._file.readline(1024).decode("latin-1").strip()
            headers = self._headers()
        except (OSError, ConnectionError) as exc:
            self._sock.close()
            if cut.is_set():
                raise CameraSourceError(f"{self.spec}: no complete HTTP answer within {timeout_s:g} s") from None
            raise CameraSourceError(f"{self.spec}: no HTTP answer: {exc}") from None
        finally:
            timer.cancel()
        if cut.is_set():
            self._sock.close()
            raise CameraSourceError(f"{self.spec}: no complete HTTP answer within {timeout_s:g} s")
        parts = status.split()
        if len(parts) < 2 or parts[1] != "200":
            self._sock.close()
            raise CameraSourceError(f"{self.spec}: HTTP answer {status!r}, expected 200")
        ctype = headers.get("content-type", "")
        if "multipart/x-mixed-replace" not in ctype.lower() or "boundary=" not in ctype:
            self._sock.close()
            raise CameraSourceError(f"{self.spec}: not an MJPEG stream (Content-Type {ctype!r})")
        self._boundary = ctype.split("boundary=", 1)[1].split(";")[0].strip().strip('"')
        if self._boundary.startswith("--"):
            self._boundary = self._boundary[2:]
        # streaming: no single read waits longer than the open's time limit (a stalled stream ends the reader)
        self._read_timeout_s = max(float(timeout_s), 0.1)
        self._sock.settimeout(self._read_timeout_s)

    def _headers(self) -> dict[str, str]:
        out = {}
        while True:
            line = self._file.readline(4096)
            if not line:
                raise ConnectionError("stream ended")
            line = line.decode("latin-1").strip()
            if not line:
                return out
            if ":" in line:
                k, v = line.split(":", 1)
                out[k.strip().lower()] = v.strip()

    def _run(self) -> None:
        import cv2

        marker = f"--{self._boundary}"
        try:
            self._stream(cv2, marker)
        except TimeoutError:           # socket.timeout: nothing for a whole read time limit
            raise ConnectionError(f"stream stalled: no data for {self._read_timeout_s:g} s") from None
        finally:
            try:
                self._sock.close()
            except OSError as exc:
                self._count(type(exc).__name__)

    def _stream(self, cv2, marker: str) -> None:
        while not self._stop.is_set():
            line = self._file.readline(4096)
            if not line:
                raise ConnectionError("stream ended")
            if line.decode("latin-1").strip() != marker:
                continue
            h = self._headers()
            n = int(h.get("content-length", "-1"))
            if n <= 0:
                self._count("part_without_length")
                continue
            data = self._file.read(n)
            if len(data) != n:
                raise ConnectionError("stream ended inside a frame")
            arrival = self.clock()
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
            if img is None:
                self._count("jpeg_decode_failed")
                continue
            stamp = h.get("x-vehicle-time-us")
            t = int(stamp) * 1e-6 if stamp is not None else arrival
            self._push(CameraFrame(t_s=t, index=int(h.get("x-frame-index", self.frames_received)), image=img,
                                   received_s=arrival, stamped=stamp is not None))

    def close(self) -> None:
        super().close()
        sock = getattr(self, "_sock", None)
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                self._count("shutdown_on_closed_socket")
            sock.close()


class VideoCaptureSource(FrameSource):
    """``cv2.VideoCapture(SPEC)``: a device, file or URL; frames stamped on arrival."""

    def _connect(self, timeout_s: float) -> None:
        import cv2

        spec = self.spec[4:] if self.spec.startswith("cv2:") else self.spec
        target = int(spec) if spec.isdigit() else spec
        self._cap = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraSourceError(f"{self.spec}: cv2.VideoCapture cannot open it")

    def _run(self) -> None:
        import cv2

        k = 0
        try:
            while not self._stop.is_set():
                ok, img = self._cap.read()
                if not ok or img is None:
                    raise ConnectionError("no more frames")
                grey = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
                t = self.clock()
                self._push(CameraFrame(t_s=t, index=k, image=grey, received_s=t, stamped=False))
                k += 1
        finally:
            self._cap.release()


def _source(spec: str, clock, max_queue: int) -> FrameSource:
    spec = str(spec)
    cls = MjpegHttpSource if spec.startswith("http://") else VideoCaptureSource
    return cls(spec, clock=clock, max_queue=max_queue)


def open_source(spec: str, clock: Callable[[], float] | None = None, timeout_s: float = 5.0,
                max_queue: int = 4) -> FrameSource:
    """Open a camera source (see the module docstring) and wait for its first frame."""
    return _source(spec, clock, max_queue).open(timeout_s)


async def open_source_async(spec: str, clock: Callable[[], float] | None = None, timeout_s: float = 5.0,
                            max_queue: int = 4) -> FrameSource:
    """:func:`open_source` in a worker thread, from asyncio. Cancelled (Ctrl-C under ``asyncio.run``), the
    source is closed at once (its socket shut down: the worker's blocked read returns), so the process
    does not wait for the open's deadline (``asyncio.run`` joins the worker before it returns)."""
    src = _source(spec, clock, max_queue)
    fut = asyncio.get_running_loop().run_in_executor(None, src.open, timeout_s)
    try:
        return await asyncio.shield(fut)
    except asyncio.CancelledError:
        src.close()
        try:      # the worker ends quickly now (bounded anyway by the open's own deadline)
            await asyncio.wait_for(asyncio.shield(fut), timeout_s + 1.0)
        except BaseException:          # its CameraSourceError (or a second cancellation): we are cancelled
            pass
        raise
