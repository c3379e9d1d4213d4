"""Downward camera emulation: the Pixy camera of thesis sec. 5.3.

The camera is rigidly mounted on the quadrotor, its lens ``c`` at
``r_Q^{cq1}`` from the cable mount point ``q1`` (which is itself at
``r_Q^{q1}`` from the quadrotor's centre of mass), and its frame ``F_C`` is
``F_Q`` rotated by ``phi_c`` about ``z_Q`` (eq. (5.3)); it looks down ``+z_C``.
The Pixy delivers ``(tan theta_x, tan theta_y)`` of the tracked marker
directly, i.e. ``r_C^{pc} = delta [tan theta_x, tan theta_y, 1]`` (sec. 5.3),
so this model returns exactly those two numbers, computed from the true state
with the payload treated as a point mass at its centre of mass, as the thesis
does. It inverts eqs. (5.2) and (5.8)::

    r_C^{pc} = R_QC^T ( R_IQ^T (r^p - r^q) - r_Q^{q1} - r_Q^{cq1} )

Sampling is on a fixed grid of ``rate_hz`` (the Pixy runs at 50 frames/s);
each frame may be dropped with ``dropout_probability`` and carries zero-mean
Gaussian noise of ``noise_std_tan`` on each tan value (both seeded). A payload
outside the field of view, or not below the lens, gives no sample.

This module is pure computation (no I/O); the vehicle (``sim_bridge.vehicle.vehicle``)
sends its output as LANDING_TARGET and ``sim_bridge.sim.scenario`` feeds it to
``companion.estimation.camera.CameraPayloadEstimator`` in-process.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from companion.estimation.geometry import camera_rotation
from companion.frames import quat_to_rotation
from companion.params import VehicleParams

#: Pixy (CMUcam5) field of view [deg], full angles about F_C's y axis (spanning
#: x_C, "horizontal") and x axis (spanning y_C, "vertical"): 75 x 47 deg.
PIXY_FIELD_OF_VIEW_DEG = (75.0, 47.0)


def _get(state: Any, name: str) -> np.ndarray:
    if isinstance(state, Mapping):
        return np.asarray(state[name], dtype=float)
    return np.asarray(getattr(state, name), dtype=float)


def payload_in_camera_frame(vehicle: VehicleParams, quad_position, quad_quaternion,
                            payload_position) -> np.ndarray:
    """Payload centre of mass relative to the lens, resolved in ``F_C`` [m].

    Inverse of eqs. (5.2) and (5.8):
    ``r_C^{pc} = R_QC^T (R_IQ^T (r^p - r^q) - r_Q^{q1} - r_Q^{cq1})``.

    Parameters
    ----------
    vehicle : VehicleParams
        Camera geometry (``vehicle.camera``) and cable mount ``cables[0].quad_attachment_m``.
    quad_position : array (3,)
        ``r^q`` [m], NED.
    quad_quaternion : array (4,)
        Body-to-NED quaternion ``q^Q`` (w, x, y, z).
    payload_position : array (3,)
        ``r^p`` [m], NED, payload centre of mass.

    Returns
    -------
    numpy.ndarray (3,)
        ``r_C^{pc}`` [m].
    """
    r_iq = quat_to_rotation(np.asarray(quad_quaternion, dtype=float))
    r_qc = camera_rotation(vehicle.camera.yaw_rad)
    rel_q = r_iq.T @ (np.asarray(payload_position, float) - np.asarray(quad_position, float))
    rel_q = rel_q - np.asarray(vehicle.cables[0].quad_attachment_m) - np.asarray(
        vehicle.camera.offset_from_attachment_m)
    return r_qc.T @ rel_q


class CameraModel:
    """Emulated downward Pixy camera returning ``(tan theta_x, tan theta_y)``.

    Parameters
    ----------
    vehicle : VehicleParams
        Geometry: ``camera.offset_from_attachment_m`` (``r_Q^{cq1}``),
        ``camera.yaw_rad`` (``phi_c``), ``cables[0].quad_attachment_m`` (``r_Q^{q1}``).
    rate_hz : float
        Frame rate [Hz]; samples are due at ``t = k / rate_hz`` (k = 0, 1, ...).
    noise_std_tan : float
        Standard deviation of the additive Gaussian noise on each tan value [-].
    dropout_probability : float
        Probability in [0, 1) that a due frame is lost.
    seed : int
        Seed of the noise and dropout generator.
    field_of_view_deg : (float, float) or None
        Full field of view [deg] spanned by ``x_C`` and by ``y_C``; default the
        Pixy's 75 x 47 deg. ``None`` accepts any payload below the lens.
    """

    def __init__(self, vehicle: VehicleParams, rate_hz: float = 50.0, noise_std_tan: float = 0.0,
                 dropout_probability: float = 0.0, seed: int = 0,
                 field_of_view_deg: tuple[float, float] | None = PIXY_FIELD_OF_VIEW_DEG):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive number, got {rate_hz!r}")
        if not (math.isfinite(noise_std_tan) and noise_std_tan >= 0):
            raise ValueError(f"noise_std_tan must be >= 0, got {noise_std_tan!r}")
        if not (0.0 <= dropout_probability < 1.0):
            raise ValueError(f"dropout_probability must be in [0, 1), got {dropout_probability!r}")
        if field_of_view_deg is not None:
            fx, fy = (float(v) for v in field_of_view_deg)
            if not (0 < fx < 180 and 0 < fy < 180):
                raise ValueError(f"field_of_view_deg must be two angles in (0, 180), got {field_of_view_deg!r}")
            self._tan_limits = (math.tan(math.radians(fx / 2)), math.tan(math.radians(fy / 2)))
        else:
            self._tan_limits = None
        self.vehicle = vehicle
        self.rate_hz = float(rate_hz)
        self.noise_std_tan = float(noise_std_tan)
        self.dropout_probability = float(dropout_probability)
        self.field_of_view_deg = field_of_view_deg
        self._rng = np.random.default_rng(seed)
        self._last_frame = -1
        self.frames_due = 0
        self.frames_dropped = 0
        self.frames_out_of_view = 0

    def reset(self) -> None:
        """Forget which frames were taken (the generator keeps its state)."""
        self._last_frame = -1

    def frame_index(self, t_s: float) -> int:
        """Index ``k`` of the latest frame due at or before ``t_s``."""
        return int(math.floor(t_s * self.rate_hz + 1e-9))

    def measure(self, state: Any) -> tuple[float, float] | None:
        """Noise-free ``(tan theta_x, tan theta_y)`` of the true state, or None if out of view.

        ``state`` has (attributes or keys) ``quad_position``, ``quad_quaternion``,
        ``payload_position``. This is the exact geometry, without sampling,
        noise or dropouts.
        """
        r_pc = payload_in_camera_frame(self.vehicle, _get(state, "quad_position"),
                                       _get(state, "quad_quaternion"), _get(state, "payload_position"))
        depth = r_pc[2]
        if not (depth > 0.0):
            return None
        tx, ty = r_pc[0] / depth, r_pc[1] / depth
        if self._tan_limits is not None and (abs(tx) > self._tan_limits[0] or abs(ty) > self._tan_limits[1]):
            return None
        return float(tx), float(ty)

    def observe(self, t_s: float, state: Any) -> tuple[float, float] | None:
        """The camera's output at time ``t_s`` [s], if a frame is due.

        Returns ``(tan theta_x, tan theta_y)`` (sec. 5.3) when a new frame is
        due at or before ``t_s`` and has not been returned yet, was not dropped,
        and sees the payload; otherwise None.
        """
        k = self.frame_index(t_s)
        if k <= self._last_frame:
            return None
        self._last_frame = k
        self.frames_due += 1
        # draw both random numbers for every frame so that the noise sequence
        # does not depend on which frames are out of view
        drop = self._rng.random() < self.dropout_probability
        noise = self._rng.normal(0.0, self.noise_std_tan, 2) if self.noise_std_tan > 0 else (0.0, 0.0)
        if drop:
            self.frames_dropped += 1
            return None
        m = self.measure(state)
        if m is None:
            self.frames_out_of_view += 1
            return None
        return m[0] + float(noise[0]), m[1] + float(noise[1])
