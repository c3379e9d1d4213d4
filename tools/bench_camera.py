"""Camera speed (and accuracy) figures: rendering, marker detection, JPEG transport, on one core.

Frames are the shipped camera's (640 x 480, 90 deg, distortion, noise, motion blur) of a swinging
payload 1.2 m below the lens. OpenCV runs with one thread (``cv2.setNumThreads(1)``) and rates are per
second of this process's CPU time, i.e. on one core, whatever else runs on the machine.

* render: ``CameraRenderer.render`` per frame;
* detect (tracked): ``MarkerDetector.detect`` when the marker was found in the previous frame
  (window search), for both corner refinements;
* detect (full search): the whole image every frame (no window), the cost of (re)acquisition;
* JPEG: encode (vehicle) + decode (companion) of one frame;
* accuracy vs distance: over random poses, the marker centre ray error [deg] (thesis path) and the
  solvePnP 3-D position error [% of distance], by distance.
"""
from __future__ import annotations

import math
import time

import numpy as np


def _states(n: int, depth_m: float = 1.2, seed: int = 0):
    from companion.frames import euler_to_quat

    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        t = k / 50.0
        sw = 0.25 * math.sin(2 * math.pi * t / 2.1)
        out.append({"quad_position": np.array([6.0 * t, 0.0, 0.0]), "quad_velocity": np.array([6.0, 0.0, 0.0]),
                    "quad_quaternion": euler_to_quat(0.05 * math.sin(t), -0.1, 0.2 * t),
                    "quad_body_rate": np.array([0.05, 0.0, 0.2]),
                    "payload_position": np.array([6.0 * t + depth_m * math.sin(sw), 0.02, 0.15 + depth_m * math.cos(sw)]),
                    "payload_velocity": np.array([6.0 + 0.7 * math.cos(2 * math.pi * t / 2.1), 0.0, 0.0]),
                    "payload_quaternion": euler_to_quat(*rng.uniform(-0.1, 0.1, 2), 0.2 * t)})
    return out


def _rate(fn, items, min_s: float) -> float:
    """Calls per second of CPU time of this process (one OpenCV thread: one core), so that the figure is
    the cost on one core even when other processes share the machine (wall-clock rates then are lower)."""
    n, t0, w0 = 0, time.process_time(), time.perf_counter()
    while True:
        for it in items:
            fn(it)
            n += 1
        el = time.process_time() - t0
        if el >= min_s or time.perf_counter() - w0 > 20 * min_s:
            return n / max(el, 1e-9)


def run(quick: bool = False) -> list[dict]:
    import cv2

    from companion.params import VehicleParams
    from companion.vision.camera_model import CameraConfig
    from companion.vision.marker import MarkerDetector
    from sim_bridge.camera.render import CameraRenderer

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        v, c = VehicleParams.from_toml(), CameraConfig.from_toml()
        r = CameraRenderer(v, c, ground_down_m=3.0, seed=0)
        states = _states(20 if quick else 100)
        min_s = 0.3 if quick else 1.5
        rows = []
        fps = _rate(lambda s: r.render(0.0, s), states, min_s)
        rows.append({"name": "camera render 640x480 (one core)", "value": fps, "unit": "frames/s",
                     "note": "ground + marker face + blur + distortion + noise"})
        frames = [r.render(0.0, s).image for s in states]
        for ref in ("subpix", "apriltag"):
            det = MarkerDetector(c, v.cables[0].payload_attachment_m, roi=True, refinement=ref)
            fps = _rate(lambda im: det.detect(im), frames, min_s)
            rows.append({"name": f"marker detect, tracked window ({ref})", "value": fps, "unit": "frames/s",
                         "note": f"found {det.detections}/{det.frames}"})
            det = MarkerDetector(c, v.cables[0].payload_attachment_m, roi=False, refinement=ref)
            fps = _rate(lambda im: det.detect(im), frames[: max(5, len(frames) // 4)], min_s)
            rows.append({"name": f"marker detect, full-image search ({ref})", "value": fps, "unit": "frames/s",
                         "note": f"found {det.detections}/{det.frames}"})
        q = [cv2.IMWRITE_JPEG_QUALITY, c.sensor.jpeg_quality]

        def jpeg(im):
            ok, buf = cv2.imencode(".jpg", im, q)
            cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        fps = _rate(jpeg, frames[:10], min_s)
        rows.append({"name": "JPEG encode + decode 640x480", "value": 1e3 / fps, "unit": "ms/frame"})
        # accuracy vs distance (random poses, tilted payload, hovering vehicle)
        from companion.frames import euler_to_quat
        rng = np.random.default_rng(1)
        n = 8 if quick else 40
        for depth in (0.6, 1.0, 1.5, 2.0, 3.0):
            for ref in ("subpix", "apriltag"):
                det = MarkerDetector(c, v.cables[0].payload_attachment_m, roi=False, refinement=ref)
                ang, pos, found = [], [], 0
                for _ in range(n):
                    s = {"quad_position": np.zeros(3), "quad_velocity": np.zeros(3),
                         "quad_quaternion": euler_to_quat(*rng.uniform(-0.1, 0.1, 2), rng.uniform(-3, 3)),
                         "quad_body_rate": np.zeros(3),
                         "payload_position": np.array([*(rng.uniform(-0.3, 0.3, 2) * depth), 0.2 + depth]),
                         "payload_velocity": np.zeros(3),
                         "payload_quaternion": euler_to_quat(*rng.uniform(-0.2, 0.2, 2), rng.uniform(-3, 3))}
                    f = r.render(0.0, s)
                    m = det.detect(f.image)
                    if m is None:
                        continue
                    found += 1
                    tc = f.truth["marker_centre_C_m"]
                    ray = np.array([m.tan_xy[0], m.tan_xy[1], 1.0])
                    ang.append(math.degrees(math.acos(min(1.0, ray @ tc / np.linalg.norm(ray) / np.linalg.norm(tc)))))
                    pos.append(100 * np.linalg.norm(m.marker_centre_C_m - tc) / np.linalg.norm(tc))
                note = f"{ref}, found {found}/{n}"
                if ang:
                    rows.append({"name": f"accuracy at {depth:g} m: centre ray error RMS", "unit": "deg",
                                 "value": float(np.sqrt(np.mean(np.square(ang)))), "note": note})
                    rows.append({"name": f"accuracy at {depth:g} m: solvePnP position error RMS", "unit": "% dist",
                                 "value": float(np.sqrt(np.mean(np.square(pos)))), "note": note})
        return rows
    finally:
        cv2.setNumThreads(threads)
