"""--video: MP4 files (cv2.VideoWriter, read back with cv2.VideoCapture) of the camera view with the detection
overlay (one video frame per camera frame) and of the third-person view (25 frames/s of the run)."""
from __future__ import annotations

import cv2

from companion.cli import main


def test_sim_video_writes_camera_and_scene_mp4(tmp_path):
    out = tmp_path / "run"
    assert main(["sim", "sim2", "--payload-source", "image", "--duration", "1.0", "--video", "--no-plots",
                 "--out", str(out)]) == 0
    cam = cv2.VideoCapture(str(out / "camera.mp4"))
    scene = cv2.VideoCapture(str(out / "scene.mp4"))
    try:
        assert cam.get(cv2.CAP_PROP_FRAME_COUNT) == 51           # 50 frames/s, t = 0 .. 1 s
        assert scene.get(cv2.CAP_PROP_FRAME_COUNT) == 26         # 25 frames/s
        ok, frame = cam.read()
        assert ok and frame.shape == (480, 640, 3)
        ok, frame = scene.read()
        assert ok and frame.shape == (480, 640, 3)
    finally:
        cam.release()
        scene.release()
    assert not list(out.glob("*.tmp.mp4"))
