"""Videos of a run (``--video`` of ``sim``, ``hitl``, ``fly``): the camera view with the detection overlay,
and a third-person 3-D view of quadrotor, cable, payload and the reference path, as MP4 (cv2.VideoWriter).

Drawing is pure (arrays in, BGR images out); :class:`Mp4Writer` is the only I/O, a log writer like
``companion/plots.py``. The third-person view is drawn from a run's history columns (``t_s``,
``quad_{x,y,z}_m``, ``quad_q{w,x,y,z}``, ``payload_{x,y,z}_m``, ``ref_{x,y,z}_m``: the same names in
``sim``, ``hitl`` and ``fly`` logs), so ``fly`` makes it from its own log.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping

import cv2
import numpy as np

from companion.frames import quat_to_rotation


class Mp4Writer:
    """``cv2.VideoWriter`` (mp4v) that writes to ``PATH.tmp.mp4`` and renames on :meth:`close` (no half files)."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = self.path.with_name(self.path.stem + ".tmp.mp4")
        self.size = (int(size[0]), int(size[1]))
        self._w = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), self.size)
        if not self._w.isOpened():
            raise OSError(f"{self.path}: cv2.VideoWriter cannot write MP4 (mp4v) here")
        self.frames = 0

    def write(self, bgr: np.ndarray) -> None:
        if bgr.ndim == 2:
            bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
        if (bgr.shape[1], bgr.shape[0]) != self.size:
            bgr = cv2.resize(bgr, self.size, interpolation=cv2.INTER_AREA)
        self._w.write(bgr)
        self.frames += 1

    def close(self) -> Path | None:
        self._w.release()
        if self.frames == 0:
            self._tmp.unlink(missing_ok=True)
            return None
        self._tmp.replace(self.path)
        return self.path


def camera_overlay(image: np.ndarray, detection=None, t_s: float | None = None) -> np.ndarray:
    """The camera frame (BGR) with the detected marker's outline, corners, centre and its tan angles."""
    bgr = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    if detection is not None:
        c = detection.corners_px.astype(np.float32)
        cv2.polylines(bgr, [np.round(c * 16).astype(np.int32)], True, (0, 255, 0), 1, cv2.LINE_AA, shift=4)
        cv2.circle(bgr, tuple(int(v) for v in np.round(c[0])), 3, (0, 0, 255), -1)       # ArUco corner 0
        # the centre: the undistorted diagonals' intersection, drawn where the lens puts it
        ctr = c.mean(axis=0)
        cv2.drawMarker(bgr, (int(round(ctr[0])), int(round(ctr[1]))), (0, 255, 255), cv2.MARKER_CROSS, 12, 1)
        tx, ty = (float(v) for v in detection.tan_xy)
        d = float(np.linalg.norm(detection.marker_centre_C_m))
        cv2.putText(bgr, f"tan x {tx:+.3f}  tan y {ty:+.3f}  pnp {d:.3f} m", (8, bgr.shape[0] - 10),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 0), 1, cv2.LINE_AA)
    else:
        cv2.putText(bgr, "marker not found", (8, bgr.shape[0] - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 0, 255), 1, cv2.LINE_AA)
    if t_s is not None:
        cv2.putText(bgr, f"t = {t_s:6.2f} s", (8, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return bgr


class SceneView:
    """A third-person chase view (NED world, pinhole projection) of one vehicle state.

    The eye follows the quadrotor at ``offset_m`` (NED, default behind-left and above) and looks at the
    middle of quadrotor and payload; the ground grid (1 m) lies at ``ground_down_m``.
    """

    def __init__(self, size: tuple[int, int] = (640, 480), focal_px: float = 520.0,
                 offset_m=(-2.6, -1.8, -1.4), ground_down_m: float = 2.0, arm_m: float = 0.1414,
                 mount_m=(0.0, 0.0, 0.15), payload_half_m: float = 0.06):
        self.size = size
        self.f = float(focal_px)
        self.offset = np.asarray(offset_m, dtype=float)
        self.ground = float(ground_down_m)
        self.arm = float(arm_m)
        self.mount = np.asarray(mount_m, dtype=float)
        self.half = float(payload_half_m)

    def _camera(self, eye: np.ndarray, target: np.ndarray):
        fwd = target - eye
        fwd /= np.linalg.norm(fwd)
        up = np.array([0.0, 0.0, -1.0])
        right = np.cross(fwd, up)
        right /= np.linalg.norm(right)
        down = np.cross(fwd, right)
        return np.vstack([right, down, fwd])          # rows: camera axes in NED

    def _project(self, pts: np.ndarray):
        pc = (self._R @ (np.atleast_2d(pts) - self._eye).T).T
        w, h = self.size
        ok = pc[:, 2] > 0.1
        uv = np.full((len(pc), 2), np.nan)
        uv[ok] = self.f * pc[ok, :2] / pc[ok, 2:3] + [w / 2.0, h / 2.0]
        return uv, ok

    def _line(self, img, a, b, color, thick=1):
        uv, ok = self._project(np.vstack([a, b]))
        if ok.all() and np.all(np.abs(uv) < 1e5):
            cv2.line(img, tuple(int(v) for v in uv[0]), tuple(int(v) for v in uv[1]), color, thick, cv2.LINE_AA)

    def _polyline(self, img, pts, color, thick=1):
        uv, ok = self._project(pts)
        seg = []
        for p, good in zip(uv, ok):
            if good and np.all(np.abs(p) < 1e5):
                seg.append(p)
            elif len(seg) > 1:
                cv2.polylines(img, [np.round(np.array(seg)).astype(np.int32)], False, color, thick, cv2.LINE_AA)
                seg = []
            else:
                seg = []
        if len(seg) > 1:
            cv2.polylines(img, [np.round(np.array(seg)).astype(np.int32)], False, color, thick, cv2.LINE_AA)

    def frame(self, t_s: float, quad_position, quad_quaternion, payload_position, ref_path=None,
              ref_now=None, trail=None, swing_deg: float | None = None) -> np.ndarray:
        """One BGR image of the scene at ``t_s``."""
        w, h = self.size
        img = np.full((h, w, 3), (235, 225, 215), np.uint8)
        rq = np.asarray(quad_position, dtype=float)
        rp = np.asarray(payload_position, dtype=float)
        self._eye = rq + self.offset
        self._R = self._camera(self._eye, 0.5 * (rq + rp))
        # ground grid around the vehicle
        c = np.floor(rq[:2])
        for k in range(-8, 9):
            self._line(img, [c[0] + k, c[1] - 8, self.ground], [c[0] + k, c[1] + 8, self.ground], (190, 180, 170))
            self._line(img, [c[0] - 8, c[1] + k, self.ground], [c[0] + 8, c[1] + k, self.ground], (190, 180, 170))
        if ref_path is not None and len(ref_path) > 1:
            self._polyline(img, np.asarray(ref_path, dtype=float), (60, 160, 60), 2)
        if trail is not None and len(trail) > 1:
            self._polyline(img, np.asarray(trail, dtype=float), (200, 120, 40), 1)
            shadow = np.asarray(trail, dtype=float).copy()
            shadow[:, 2] = self.ground
            self._polyline(img, shadow, (170, 160, 150), 1)
        if ref_now is not None:
            uv, ok = self._project(np.asarray(ref_now, dtype=float))
            if ok[0]:
                cv2.drawMarker(img, tuple(int(v) for v in uv[0]), (0, 140, 0), cv2.MARKER_TILTED_CROSS, 14, 2)
        r = quat_to_rotation(np.asarray(quad_quaternion, dtype=float))
        a = self.arm * math.sqrt(2.0)
        rotors = [rq + r @ np.array([a * math.cos(phi), a * math.sin(phi), 0.0])
                  for phi in (math.pi / 4, 3 * math.pi / 4, 5 * math.pi / 4, 7 * math.pi / 4)]
        self._line(img, rotors[0], rotors[2], (40, 40, 40), 3)
        self._line(img, rotors[1], rotors[3], (40, 40, 40), 3)
        for k, p in enumerate(rotors):
            uv, ok = self._project(np.vstack([p, p + r @ np.array([0.08, 0.0, 0.0])]))
            if ok.all():
                rad = max(2, int(np.linalg.norm(uv[1] - uv[0])))
                cv2.circle(img, tuple(int(v) for v in uv[0]), rad, (0, 0, 200) if k in (0, 3) else (90, 90, 90), 1,
                           cv2.LINE_AA)
        mount = rq + r @ self.mount
        self._line(img, mount, rp, (30, 30, 30), 1)
        hb = self.half
        box = [rp + np.array(v) for v in ((-hb, -hb, -hb), (hb, -hb, -hb), (hb, hb, -hb), (-hb, hb, -hb))]
        uv, ok = self._project(np.array(box))
        if ok.all():
            cv2.fillConvexPoly(img, np.round(uv).astype(np.int32), (40, 90, 200), cv2.LINE_AA)
        label = f"t = {t_s:6.2f} s"
        if swing_deg is not None and math.isfinite(swing_deg):
            label += f"   swing {swing_deg:5.1f} deg"
        cv2.putText(img, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (20, 20, 20), 1, cv2.LINE_AA)
        return img


def write_scene_video(history: Mapping[str, np.ndarray], path: str | Path, fps: float = 25.0,
                      size: tuple[int, int] = (640, 480), mount_m=(0.0, 0.0, 0.15), arm_m: float = 0.1414,
                      trail_s: float = 3.0) -> Path | None:
    """``path`` (MP4): the third-person view of a run's history at ``fps``; None if the history is empty."""
    t = np.asarray(history.get("t_s", ()), dtype=float)
    if t.size < 2:
        return None
    col = lambda name: np.asarray(history[name], dtype=float)
    quad = np.column_stack([col(f"quad_{a}_m") for a in "xyz"])
    quat = np.column_stack([col(f"quad_q{a}") for a in "wxyz"])
    pay = np.column_stack([col(f"payload_{a}_m") for a in "xyz"])
    if "payload_est_x_m" in history:        # flight logs: the estimate where the true payload is unknown
        est = np.column_stack([col(f"payload_est_{a}_m") for a in "xyz"])
        pay = np.where(np.isfinite(pay), pay, est)
    ref = (np.column_stack([col(f"ref_{a}_m") for a in "xyz"]) if "ref_x_m" in history else None)
    swing = col("swing_angle_deg") if "swing_angle_deg" in history else np.full(t.size, np.nan)
    ground = float(np.nanmax(pay[:, 2])) + 0.5 if np.isfinite(pay[:, 2]).any() else 2.0
    view = SceneView(size=size, ground_down_m=ground, arm_m=arm_m, mount_m=mount_m)
    writer = Mp4Writer(path, fps, size)
    try:
        for tf in np.arange(t[0], t[-1] + 1e-9, 1.0 / fps):
            i = min(int(np.searchsorted(t, tf)), t.size - 1)
            if not (np.all(np.isfinite(quad[i])) and np.all(np.isfinite(quat[i])) and np.all(np.isfinite(pay[i]))):
                continue
            j0 = int(np.searchsorted(t, tf - trail_s))
            writer.write(view.frame(t[i], quad[i], quat[i], pay[i], ref_path=ref, ref_now=None if ref is None else ref[i],
                                    trail=quad[j0:i + 1:5], swing_deg=swing[i]))
    finally:
        out = writer.close()
    return out


class CameraVideo:
    """Collects camera frames with their detections into an MP4 at the camera's rate (``add`` per frame)."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]):
        self.writer = Mp4Writer(path, fps, size)

    def add(self, image: np.ndarray, detection=None, t_s: float | None = None) -> None:
        self.writer.write(camera_overlay(image, detection, t_s))

    def close(self) -> Path | None:
        return self.writer.close()
