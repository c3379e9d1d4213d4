"""From camera frames to the controller's payload measurement: detector + estimator + stale-data policy.

``ImagePayloadSource`` is the image-based counterpart of
``companion.estimation.camera.CameraPayloadSource`` (which it wraps): each
frame goes through ``MarkerDetector`` (undistortion, sub-pixel corners), then
into the estimator along one of two paths,

* ``measurement="angles"``: the marker centre's ``(tan theta_x, tan theta_y)``
  into eqs. (5.1)-(5.10) (the thesis's path: depth from the taut cable; the
  marker centre is on the line from the mount to the centre of mass when the
  payload hangs along its cable and the lens is at the mount, as in the
  thesis's geometry),
* ``measurement="pnp"``: the payload's centre of mass from the marker's 3-D
  pose (``cv2.solvePnP``), no depth assumption,

and the estimator is the thesis's finite difference + low-pass filter
(``estimator="thesis"``) or the pendulum Kalman filter (``"kalman"``). Short
gaps are predicted (Kalman) or held (thesis) for ``max_stale_s``; after that
the swing-free fallback of ``CameraPayloadSource`` applies (dropout, as for
the angle camera).

It keeps the statistics the run metrics report: frames, detections, the
camera-to-controller latency of each frame (time of the first controller
tick that used it minus its exposure time stamp, in the caller's time base).

Pure computation (no I/O).
"""
from __future__ import annotations

import collections
import math

import numpy as np

from companion.estimation.camera import CameraPayloadSource
from companion.params import VehicleParams
from companion.vision.camera_model import CameraConfig
from companion.vision.marker import MarkerDetection, MarkerDetector
from companion.vision.options import DEFAULT_ESTIMATOR, DEFAULT_MEASUREMENT

MEASUREMENTS = ("angles", "pnp")


class ImagePayloadSource:
    """Payload state for the controller from camera images (see the module docstring).

    Parameters
    ----------
    vehicle : VehicleParams
    camera : CameraConfig
        The camera's calibration and marker (its ``[mount]``, if any, replaces the vehicle's).
    measurement : {"angles", "pnp"}
    estimator : {"thesis", "kalman"}
    max_stale_s : float
        Prediction/hold horizon before the fallback [s].
    velocity_filter_tau_s : float
        Thesis estimator's low-pass time constant [s] (0.125 s in the thesis).
    refinement : str, optional
        Corner refinement of ``MarkerDetector``; default ``"subpix"`` for angles, ``"apriltag"`` for pnp.
    kalman_options : dict
        Extra options of ``PendulumKalmanEstimator``.
    """

    def __init__(self, vehicle: VehicleParams, camera: CameraConfig, measurement: str = DEFAULT_MEASUREMENT,
                 estimator: str = DEFAULT_ESTIMATOR, max_stale_s: float = 0.5, velocity_filter_tau_s: float = 0.125,
                 refinement: str | None = None, **kalman_options):
        if measurement not in MEASUREMENTS:
            raise ValueError(f"measurement must be one of {MEASUREMENTS}, got {measurement!r}")
        self.vehicle = camera.vehicle_with_mount(vehicle)
        self.camera = camera
        self.measurement_kind = measurement
        # corner refinement: cornerSubPix gives the best centre angles, the edge fits the best pose (marker.py)
        refinement = refinement or ("subpix" if measurement == "angles" else "apriltag")
        self.detector = MarkerDetector(camera, payload_attachment_m=self.vehicle.cables[0].payload_attachment_m,
                                       refinement=refinement)
        self.payload = CameraPayloadSource(self.vehicle, velocity_filter_tau_s=velocity_filter_tau_s,
                                           max_stale_s=max_stale_s, estimator=estimator, **kalman_options)
        self.frames = 0
        self.detections = 0
        self.rejected = 0              # detections whose time stamp went backwards
        self.latencies_s: list[float] = []
        self._pending_t: float | None = None
        self.last_detection: MarkerDetection | None = None
        # the vehicle's states of the last controller ticks: a frame is combined with the state of its
        # exposure time (eqs. (5.8)-(5.9) rotate the camera vector with the attitude *then*), not with the
        # state at the tick it arrives at -- with 50 ms of camera latency on a rotating vehicle that is
        # degrees of swing
        self._states: collections.deque = collections.deque(maxlen=64)

    @property
    def estimator(self):
        return self.payload.estimator

    @property
    def events(self):
        return self.payload.events

    def clock_stats(self) -> dict:
        return self.payload.clock_stats()

    @property
    def fallback_ticks(self) -> int:
        return self.payload.fallback_ticks

    @property
    def detection_rate(self) -> float | None:
        return self.detections / self.frames if self.frames else None

    def frame(self, t_s: float, image: np.ndarray, quad_position, quad_velocity, quad_quaternion,
              quad_body_rate, state_t_s: float | None = None) -> MarkerDetection | None:
        """Process one frame exposed at ``t_s`` with the vehicle's state estimate; ``state_t_s`` is the time of
        that state (None: it is the state at ``t_s``). A recorded state nearer to ``t_s`` is used instead."""
        return self.detected(t_s, self.detect(image, t_s), quad_position, quad_velocity, quad_quaternion,
                             quad_body_rate, state_t_s)

    def detect(self, image: np.ndarray, t_s: float) -> MarkerDetection | None:
        """The marker detection of one frame (pure; may run in another thread than the rest, one at a time)."""
        return self.detector.detect(image, t_s)

    def detected(self, t_s: float, det: MarkerDetection | None, quad_position, quad_velocity, quad_quaternion,
                 quad_body_rate, state_t_s: float | None = None) -> MarkerDetection | None:
        """Feed a frame's detection (or None: marker not found) exposed at ``t_s`` to the estimator
        (``state_t_s`` as for :meth:`frame`)."""
        self.frames += 1
        q = self._state_at(t_s, (quad_position, quad_velocity, quad_quaternion, quad_body_rate), state_t_s)
        self.last_detection = det
        if det is None:
            return None
        last = self.payload.estimator.last_sample_t_s
        if (last is not None and t_s < last) or not self.payload.accept_time(t_s):
            self.rejected += 1      # behind the last sample, or from the future of the vehicle's clock
            return None
        self.detections += 1
        if self.measurement_kind == "angles":
            self.payload.camera_sample(t_s, float(det.tan_xy[0]), float(det.tan_xy[1]), *q)
        else:
            self.payload.relative_sample(t_s, det.payload_com_C_m, *q)
        self._pending_t = float(t_s)
        return det

    def measurement(self, t_s: float, quad_position, quad_velocity, quad_quaternion, quad_body_rate,
                    controller_output=None, reference=None) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(r^p, v^p, from_camera)`` for the controller tick at ``t_s`` (see ``CameraPayloadSource``)."""
        if self._pending_t is not None:
            self.latencies_s.append(max(0.0, t_s - self._pending_t))
            self._pending_t = None
        if not self._states or t_s > self._states[-1][0]:
            self._states.append((float(t_s), quad_position, quad_velocity, quad_quaternion, quad_body_rate))
        return self.payload.measurement(t_s, quad_position, quad_velocity, quad_quaternion, quad_body_rate,
                                        controller_output, reference)

    def begin_stats(self) -> None:
        """Start the statistics afresh (e.g. at the flight's t = 0: pre-flight frames do not count)."""
        self.frames = self.detections = self.rejected = 0
        self.latencies_s = []
        self._frozen_stats = None

    def end_stats(self) -> None:
        """Freeze the statistics (e.g. at the end of the flown schedule; later frames do not count)."""
        if getattr(self, "_frozen_stats", None) is None:
            self._frozen_stats = self.stats()

    def _state_at(self, t_s: float, given, given_t_s: float | None):
        """The vehicle state nearest in time to ``t_s``: ``given`` (at ``given_t_s``; None = at ``t_s``)
        or one recorded at an earlier controller tick."""
        if given_t_s is None:
            return given
        best, err = given, abs(given_t_s - t_s)
        for st in reversed(self._states):
            e = abs(st[0] - t_s)
            if e < err:
                best, err = tuple(st[1:]), e
            elif st[0] < t_s:
                break
        return best

    def stats(self) -> dict:
        """Flat metrics: ``camera_frames``, ``camera_detections``, ``camera_detection_rate``,
        ``camera_latency_mean_ms``, ``camera_latency_p99_ms``, ``camera_latency_max_ms``."""
        if getattr(self, "_frozen_stats", None) is not None:
            return dict(self._frozen_stats)
        lat = np.asarray(self.latencies_s, dtype=float) * 1e3
        return {"camera_frames": self.frames, "camera_detections": self.detections,
                "camera_detection_rate": self.detection_rate,
                "camera_latency_mean_ms": float(lat.mean()) if lat.size else None,
                "camera_latency_p99_ms": float(np.percentile(lat, 99)) if lat.size else None,
                "camera_latency_max_ms": float(lat.max()) if lat.size else None,
                "camera_measurement": self.measurement_kind, "camera_estimator": self.payload.estimator_name,
                "camera_rejected": self.rejected, **self.payload.clock_stats()}


def swing_angle_deg(d: np.ndarray) -> float:
    """Angle of the vector ``d`` (mount to payload, NED) from the downward vertical [deg]."""
    n = float(np.linalg.norm(d))
    return math.degrees(math.acos(max(-1.0, min(1.0, float(d[2]) / n)))) if n > 0 else math.nan
