"""`slungload fly --camera SOURCE`: a camera source that cannot be opened is refused before anything is sent;
an end-to-end flight (fly as its own process, real time) that opens `serve`'s MJPEG camera stream, detects the
marker in its frames and logs the payload estimate. The closed loop through pixels is asserted in lockstep
(tests/integration/test_camera_hitl.py): in real time on a busy machine the camera's latency is whatever the CPU allows
(docs/camera.md), so this test flies --output setpoint (PX4's controllers track the shaped trajectory)."""
from __future__ import annotations

import asyncio
import json
import os
import sys

import pytest

from companion.cli import main
from schedules import hop

#: gentle: PX4's own cascade (setpoint output) does not damp the swing
SCHEDULE = hop(north_m=0.6, duration_s=3.0, name="short-hop")



def test_camera_that_cannot_open_is_refused_before_flight(tmp_path, capsys):
    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE)
    log = tmp_path / "log"
    rc = main(["fly", str(sched), "--connect", "udpin://127.0.0.1:0", "--camera",
               str(tmp_path / "no_such_camera.mp4"), "--log", str(log), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--camera" in err and "no_such_camera.mp4" in err and "cannot open" in err and "Traceback" not in err
    assert not log.exists()          # refused before the link was opened or a log written


@pytest.mark.slow
def test_fly_on_the_detected_marker_of_the_camera_stream(tmp_path):
    from companion.vision.camera_model import CameraConfig
    from sim_bridge.camera.stream import MjpegServer, attach_image_camera
    from sim_bridge.vehicle.vehicle import SimVehicle, VehicleConfig

    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE)

    async def run():
        vehicle = SimVehicle(config=VehicleConfig(links=("udpin://127.0.0.1:0",), speed=1.0, altitude_m=4.0,
                                                  start="air"))  # the thesis start: hovering
        server = MjpegServer()
        await server.start()
        await vehicle.start()
        port = vehicle.links[0].local_address[1]          # bound by the vehicle itself; fly connects out
        attach_image_camera(vehicle, CameraConfig.from_toml(), server, threaded=True)
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "companion.cli", "fly", str(sched), "--connect", f"udpout://127.0.0.1:{port}",
            "--output", "setpoint", "--clock", "vehicle", "--camera", server.url,
            "--estimator", "kalman", "--log", str(tmp_path / "log"), "--no-plots", "--hold-s", "1.0", "--quiet", "--video",
            stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, env=env)
        try:
            _, err = await asyncio.wait_for(proc.communicate(), 90.0)
        finally:
            if proc.returncode is None:
                proc.kill()
            await vehicle.stop()
            await server.stop()
        return proc.returncode, err.decode(errors="replace")

    rc, err = asyncio.run(run())
    assert rc == 0, err
    m = json.loads((tmp_path / "log" / "metrics.json").read_text())
    assert m["camera_frames"] >= 20 and m["camera_detection_rate"] >= 0.95, m
    assert m["camera_source"].startswith("http://127.0.0.1:")
    assert m["max_swing_est_deg"] is not None and abs(m["max_swing_est_deg"] - m["max_swing_deg"]) < 3.0, m
    assert m["stable"]
    import cv2
    for name in ("camera.mp4", "scene.mp4"):       # --video: the camera view and the view from the log
        cap = cv2.VideoCapture(str(tmp_path / "log" / name))
        assert cap.get(cv2.CAP_PROP_FRAME_COUNT) >= 20, name
        cap.release()
