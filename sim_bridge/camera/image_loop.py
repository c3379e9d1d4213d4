"""In-process image loop of ``slungload sim --payload-source image``: render, detect, estimate, score against truth.

Each controller tick ``measure(t, state, ...)`` asks the rendered camera
(``sim_bridge.camera.render.RenderedCamera``) for the frame due at ``t``; the
companion's ``ImagePayloadSource`` (``companion.vision.pipeline``) detects the
marker and updates its estimator; the measurement dict for the controller
gets the estimated payload. The true state the frame was drawn from scores
the detection (angles of the marker centre, its 3-D position from
``solvePnP``, the payload's centre of mass) and the estimate (position,
velocity, swing angle) at every tick; :meth:`ImageLoop.stats` turns them into
flat metrics (keys documented in ``docs/camera.md``).
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from companion.control.interface import Measurement

from companion.frames import quat_to_rotation
from companion.params import VehicleParams
from companion.vision.camera_model import CameraConfig
from companion.vision.pipeline import ImagePayloadSource, swing_angle_deg
from sim_bridge.camera.render import RenderedCamera

_QUAD = ("quad_position", "quad_velocity", "quad_quaternion", "quad_body_rate")


def _rms(values) -> float | None:
    a = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(a * a))) if a.size else None


def _max(values) -> float | None:
    a = np.asarray(values, dtype=float)
    return float(a.max()) if a.size else None


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


class ImageLoop:
    """Rendered camera plus the companion's image pipeline, with truth bookkeeping.

    Parameters
    ----------
    vehicle : VehicleParams
        The true vehicle (the plant's).
    ground_down_m : float, optional
        NED down coordinate of the ground; default ``start_down_m`` plus the camera
        file's ``[ground] below_start_m``.
    start_down_m : float
        Down coordinate of the start position [m].
    camera_file : path, optional
        Camera TOML (default: the shipped ``companion/data/camera.toml``).
    camera : CameraConfig, optional
        Instead of ``camera_file``.
    measurement, estimator : str
        Of ``ImagePayloadSource``.
    seed : int, optional
        Frame noise and dropout seed (default the camera file's).
    estimator_options : mapping, optional
        ``max_stale_s``, ``velocity_filter_tau_s`` and the Kalman filter's options.
    on_frame : callable, optional
        ``on_frame(frame, detection)`` for each rendered frame (e.g. a video writer).
    """

    def __init__(self, vehicle: VehicleParams, ground_down_m: float | None = None, start_down_m: float = 0.0,
                 camera_file=None, camera: CameraConfig | None = None, measurement: str = "angles",
                 estimator: str = "thesis", seed: int | None = None, estimator_options: Mapping | None = None,
                 on_frame=None):
        cfg = camera if camera is not None else CameraConfig.from_toml(camera_file)
        ground = float(ground_down_m) if ground_down_m is not None else float(start_down_m) + cfg.ground.below_start_m
        self.config = cfg
        self.camera = RenderedCamera(vehicle, cfg, ground, seed)
        self.source = ImagePayloadSource(vehicle, cfg, measurement=measurement, estimator=estimator,
                                         **dict(estimator_options or {}))
        self.vehicle = self.source.vehicle
        self.mount_m = np.asarray(self.vehicle.cables[0].quad_attachment_m, dtype=float)
        self.on_frame = on_frame
        self.visible_frames = 0
        self.angle_err_deg: list[float] = []
        self.pnp_err_m: list[float] = []
        self.pnp_err_rel: list[float] = []
        self.com_err_m: list[float] = []
        self.est_pos_err_m: list[float] = []
        self.est_vel_err_m_s: list[float] = []
        self.est_swing_err_deg: list[float] = []

    def measure(self, t: float, state: Any, last_out=None, last_sample=None) -> Measurement:
        m = {k: np.array(getattr(state, k) if not isinstance(state, Mapping) else state[k], dtype=float)
             for k in _QUAD}
        q = tuple(m[k] for k in _QUAD)
        frame = self.camera.observe(t, state)
        if frame is not None:
            det = self.source.frame(frame.t_s, frame.image, *q)
            tr = frame.truth
            self.visible_frames += bool(tr["marker_visible"])
            if det is not None:
                c_true = tr["marker_centre_C_m"]
                self.angle_err_deg.append(_angle_deg(np.array([det.tan_xy[0], det.tan_xy[1], 1.0]), c_true))
                e = float(np.linalg.norm(det.marker_centre_C_m - c_true))
                self.pnp_err_m.append(e)
                self.pnp_err_rel.append(e / float(np.linalg.norm(c_true)))
                self.com_err_m.append(float(np.linalg.norm(det.payload_com_C_m - tr["payload_com_C_m"])))
            if self.on_frame is not None:
                self.on_frame(frame, det)
        pos, vel, ok = self.source.measurement(t, *q, controller_output=last_out, reference=last_sample)
        if ok:
            p_true = np.asarray(getattr(state, "payload_position"), dtype=float)
            v_true = np.asarray(getattr(state, "payload_velocity"), dtype=float)
            r_q1 = q[0] + quat_to_rotation(q[2]) @ self.mount_m
            self.est_pos_err_m.append(float(np.linalg.norm(pos - p_true)))
            self.est_vel_err_m_s.append(float(np.linalg.norm(vel - v_true)))
            self.est_swing_err_deg.append(swing_angle_deg(pos - r_q1) - swing_angle_deg(p_true - r_q1))
        return Measurement(*q, payload_position=pos, payload_velocity=vel)

    def stats(self) -> dict:
        """Metrics of the image path (see ``docs/camera.md``)."""
        s = self.source.stats()
        cam = self.camera
        rendered = cam.frames_due - cam.frames_dropped
        s.update({
            "camera_frames_due": cam.frames_due, "camera_frames_dropped": cam.frames_dropped,
            "camera_marker_visible_fraction": self.visible_frames / rendered if rendered else None,
            "camera_angle_error_rms_deg": _rms(self.angle_err_deg),
            "camera_angle_error_max_deg": _max(self.angle_err_deg),
            "camera_pnp_error_rms_m": _rms(self.pnp_err_m),
            "camera_pnp_error_rms_pct_of_distance": (None if not self.pnp_err_rel
                                                     else 100.0 * _rms(self.pnp_err_rel)),
            "camera_com_error_rms_m": _rms(self.com_err_m),
            "payload_estimate_error_rms_m": _rms(self.est_pos_err_m),
            "payload_estimate_error_max_m": _max(self.est_pos_err_m),
            "payload_velocity_estimate_error_rms_m_s": _rms(self.est_vel_err_m_s),
            "swing_estimate_error_rms_deg": _rms(self.est_swing_err_deg),
            "camera_fallback_ticks": self.source.fallback_ticks,
            "camera_events": [f"{t:.3f} {e}" for t, e in self.source.events],
        })
        return s
