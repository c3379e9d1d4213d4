"""Camera connect and read have time limits and Ctrl-C always works. The red team's `fly --camera`
on an HTTP camera that sends one byte a second hung for 676 s and ignored two SIGINTs. Here `slungload fly` runs
as its own process against a tiny local server that trickles one byte a second (its answer's status line, or
after the headers its first frame): without a signal it is refused with one line and exit 2 (docs/camera.md: a
source that gives no frame within 5 s); a real SIGINT (os.kill) ends it with exit 130 and "interrupted"
(docs/companion.md), no traceback. Bounds are generous hang limits, not speed claims."""
from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from companion.vision.source import MjpegHttpSource, open_source_async
from schedules import hop

SCHEDULE = hop(north_m=0.6, duration_s=3.0)

#: a hang: far beyond the 5 s open limit plus a loaded machine's start-up of the process
HANG_S = 60.0
HEADERS = b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=f\r\n\r\n"


class _Camera:
    """An HTTP 'camera' on 127.0.0.1: sends ``head`` at once, then ``trickle`` one byte a second (or, with
    ``stall``, nothing more). ``accepted`` is set on the first connection; ``gone`` once the client left."""

    def __init__(self, head: bytes, trickle: bytes = b"", stall: bool = False):
        self.head, self.trickle, self.stall = head, trickle, stall
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}/stream.mjpg"
        self.accepted, self.gone = threading.Event(), threading.Event()
        self._stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        try:
            conn, _ = self.sock.accept()
        except OSError:
            return
        self.accepted.set()
        with conn:
            try:
                conn.sendall(self.head)
                k = 0
                while not self._stop.is_set():
                    if self.stall or not self.trickle:
                        if conn.recv(1) == b"":      # the client closed
                            break
                        continue
                    conn.sendall(self.trickle[k % len(self.trickle):][:1])
                    k += 1
                    self._stop.wait(1.0)
            except OSError:
                pass
        self.gone.set()

    def close(self):
        self._stop.set()
        self.sock.close()


def _fly(tmp_path, url: str) -> subprocess.Popen:
    tmp_path.mkdir(parents=True, exist_ok=True)
    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE)
    return subprocess.Popen([sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect",
                             "udpin://127.0.0.1:0", "--camera", url, "--log", str(tmp_path / "log"), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))


def _finish(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=HANG_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"fly hung for {HANG_S:g} s on a trickling camera: {err}")
    return proc.returncode, err


CASES = {
    "status line": dict(head=b"", trickle=b"HTTP/1.0 200 OK\r\n"),
    "first frame": dict(head=HEADERS, trickle=b"--f\r\nContent-Type: image/jpeg\r\nContent-Length: 100\r\n\r\n"),
}


def test_trickling_camera_is_refused_with_exit_2(tmp_path):
    """Both cases at once (each waits out the 5 s limit)."""
    cams = {case: _Camera(**kw) for case, kw in CASES.items()}
    try:
        procs = {case: _fly(tmp_path / case.replace(" ", "_"), cam.url) for case, cam in cams.items()}
        results = {case: _finish(proc) for case, proc in procs.items()}
    finally:
        for cam in cams.values():
            cam.close()
    for case, (rc, err) in results.items():
        assert rc == 2, (case, err)
        why = "no complete HTTP answer within 5 s" if case == "status line" else "opened but no frame within 5 s"
        assert err.strip() == f"slungload fly: --camera {cams[case].url}: {why}", err
        assert not (tmp_path / case.replace(" ", "_") / "log").exists()     # refused before the link or a log


def test_sigint_on_a_trickling_camera_ends_fly_with_130(tmp_path):
    """A real SIGINT while fly waits for the answer's status line, and while it waits for the first frame."""
    cams = {case: _Camera(**kw) for case, kw in CASES.items()}
    try:
        procs = {case: _fly(tmp_path / case.replace(" ", "_"), cam.url) for case, cam in cams.items()}
        for case, proc in procs.items():
            assert cams[case].accepted.wait(HANG_S), f"fly never connected to the camera ({case})"
        time.sleep(0.5)                             # inside the open: the servers have the connections
        for proc in procs.values():
            os.kill(proc.pid, signal.SIGINT)
        results = {case: _finish(proc) for case, proc in procs.items()}
        for cam in cams.values():
            assert cam.gone.wait(HANG_S)            # and the camera's socket was closed
    finally:
        for cam in cams.values():
            cam.close()
    for case, (rc, err) in results.items():
        assert rc == 130, (case, err)
        assert err.strip() == "interrupted" and "Traceback" not in err, (case, err)


def _jpeg() -> bytes:
    import cv2
    ok, buf = cv2.imencode(".jpg", np.zeros((8, 8), np.uint8))
    assert ok
    return buf.tobytes()


def test_a_stream_that_stops_sending_ends_the_reader_with_a_reason():
    """Read time limit once streaming: one frame, then nothing. Before: the reader thread blocked in recv for
    ever (no failure, the flight never knew why frames stopped); now it ends after the read limit and says so."""
    jpg = _jpeg()
    cam = _Camera(HEADERS + b"--f\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(jpg) + jpg
                  + b"\r\n", stall=True)
    try:
        src = MjpegHttpSource(cam.url).open(timeout_s=0.5)
        assert src.frames_received == 1
        deadline = time.monotonic() + HANG_S
        while src.alive and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not src.alive
        assert src.failure == "ConnectionError: stream stalled: no data for 0.5 s", src.failure
        src.close()
    finally:
        cam.close()


def test_cancelled_open_closes_the_camera_at_once():
    """open_source_async (fly's): a cancellation (Ctrl-C under asyncio.run) shuts the socket down, so the
    worker thread ends long before the open's own 30 s limit (the bound: a hang, half of it)."""
    cam = _Camera(b"", trickle=b"HTTP/1.0 200 OK\r\n")

    async def main():
        task = asyncio.create_task(open_source_async(cam.url, timeout_s=30.0))
        while not cam.accepted.is_set():
            await asyncio.sleep(0.02)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await asyncio.wait_for(task, 15.0)
    try:
        asyncio.run(main())
        assert cam.gone.wait(15.0)
    finally:
        cam.close()
