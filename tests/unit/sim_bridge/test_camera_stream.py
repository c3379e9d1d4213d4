"""The simulated camera as a network camera: MJPEG over HTTP on loopback, read by the companion's reader (with
the vehicle-time stamps) and by OpenCV's own cv2.VideoCapture (FFmpeg), a client nobody here wrote."""
from __future__ import annotations

import asyncio
import threading
import time

import cv2
import numpy as np
import pytest

from companion.params import VehicleParams
from companion.vision.camera_model import CameraConfig
from companion.vision.marker import MarkerDetector
from companion.vision.source import CameraSourceError, open_source
from sim_bridge.camera.render import CameraRenderer
from sim_bridge.camera.stream import MjpegServer


@pytest.fixture
def streaming():
    """An MjpegServer on port 0 in its own event-loop thread, publishing rendered frames at ~100 Hz wall."""
    v, c = VehicleParams.from_toml(), CameraConfig.from_toml()
    r = CameraRenderer(v, c, 3.0, seed=1)
    state = {"quad_position": np.zeros(3), "quad_velocity": np.zeros(3), "quad_quaternion": [1.0, 0, 0, 0],
             "quad_body_rate": np.zeros(3), "payload_position": np.array([0.1, -0.05, 1.2]),
             "payload_velocity": np.zeros(3), "payload_quaternion": [1.0, 0, 0, 0]}
    image = r.render(0.0, state).image
    loop = asyncio.new_event_loop()
    server = MjpegServer(port=0)
    stop = threading.Event()

    def run():
        asyncio.set_event_loop(loop)
        loop.run_until_complete(server.start())

        async def pump():
            k = 0
            while not stop.is_set():
                server.publish(image, k * 0.02, k)         # vehicle time of frame k at 50 Hz
                k += 1
                await asyncio.sleep(0.01)
            await server.stop()
        loop.run_until_complete(pump())

    th = threading.Thread(target=run, daemon=True)
    th.start()
    for _ in range(200):
        if server.port:
            break
        time.sleep(0.01)
    yield server, image, c, v
    stop.set()
    th.join(5)


def test_companion_reader_gets_frames_with_vehicle_time(streaming):
    """Each frame arrives with its X-Vehicle-Time-Us stamp (k * 20 ms), in order, and the marker is found in it."""
    server, image, c, v = streaming
    src = open_source(server.url, timeout_s=5.0)
    frames = []
    deadline = time.monotonic() + 5.0
    while len(frames) < 5 and time.monotonic() < deadline:
        frames += src.poll()
        time.sleep(0.01)
    src.close()
    assert len(frames) >= 5
    assert all(f.stamped for f in frames)
    idx = [f.index for f in frames]
    assert idx == sorted(idx)
    for f in frames:
        assert f.t_s == pytest.approx(f.index * 0.02, abs=1e-6)
    det = MarkerDetector(c, v.cables[0].payload_attachment_m).detect(frames[-1].image)
    assert det is not None


def test_opencv_videocapture_opens_the_stream(streaming):
    """OpenCV's FFmpeg backend reads the stream as a URL: the decoded frame is the published image (JPEG q90)."""
    server, image, _, _ = streaming
    cap = cv2.VideoCapture(server.url, cv2.CAP_FFMPEG)
    try:
        assert cap.isOpened()
        ok, frame = cap.read()
    finally:
        cap.release()
    assert ok and frame.shape[:2] == image.shape
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
    assert np.mean(np.abs(grey.astype(float) - image.astype(float))) < 3.0


def test_source_that_cannot_open_is_refused(tmp_path):
    """Refused with one line naming the source: nothing listening, a missing device/file, a non-MJPEG answer."""
    s = __import__("socket").socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(CameraSourceError, match=rf"http://127.0.0.1:{port}/stream.mjpg: cannot connect"):
        open_source(f"http://127.0.0.1:{port}/stream.mjpg", timeout_s=1.0)
    missing = tmp_path / "nothing.mp4"
    with pytest.raises(CameraSourceError, match="cv2.VideoCapture cannot open it"):
        open_source(str(missing), timeout_s=1.0)


def test_trickling_http_camera_is_refused_at_the_deadline():
    """An HTTP camera sending one byte a second once held `fly --camera` for 676 s (the socket timeout
    bounds one recv, not the answer). The whole answer is due within the open timeout; the open is refused
    with one line. (The 60 s join is only a hang guard; the refusal itself comes at the 1.5 s deadline.)"""
    import socket as _socket
    import threading

    srv = _socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    stop = threading.Event()

    def trickle():
        conn, _ = srv.accept()
        conn.recv(1024)
        try:
            for b in b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=x\r\nX-Pad: " + b"a" * 1000:
                if stop.wait(0.5):
                    break
                conn.sendall(bytes([b]))
        except OSError:
            pass
        finally:
            conn.close()
    t = threading.Thread(target=trickle, daemon=True)
    t.start()
    result = {}

    def opener():
        try:
            open_source(f"http://127.0.0.1:{port}/stream.mjpg", timeout_s=1.5)
        except CameraSourceError as exc:
            result["error"] = str(exc)
    o = threading.Thread(target=opener, daemon=True)
    o.start()
    o.join(60.0)
    stop.set()
    srv.close()
    assert not o.is_alive(), "open_source still blocked on a trickling server"
    assert result.get("error", "").endswith("no complete HTTP answer within 1.5 s"), result
