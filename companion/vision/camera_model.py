"""The downward camera's model: pinhole intrinsics, distortion, sensor, marker and mount, from a camera TOML.

One file describes one camera (the shipped default is ``companion/data/camera.toml``;
``slungload calibrate camera`` writes the same format from a real camera), and
both sides read it: the renderer in ``sim_bridge.camera.render`` draws frames
with it and the detector in ``companion.vision.marker`` undistorts with it.

Frames. The camera frame ``F_C`` of thesis sec. 5.3 is taken to be OpenCV's
camera frame: ``x_C`` along image columns (pixel ``u`` to the right), ``y_C``
along image rows (pixel ``v`` down), ``z_C`` the optical axis (out of the lens,
downwards for the thesis's mount). ``F_C`` is ``F_Q`` (FRD) rotated by
``phi_c`` about ``z_Q`` (eq. (5.3)), so with ``phi_c = 0`` the image's right
edge points to the quadrotor's nose and its bottom edge to the right arm.
A point ``r_C = (x, y, z)`` with ``z > 0`` has ``tan theta_x = x / z`` and
``tan theta_y = y / z``, the normalised image coordinates of the undistorted
pinhole model ``u = f_x x / z + c_x``, ``v = f_y y / z + c_y``.

Distortion is OpenCV's (Brown-Conrady) five-coefficient model
``[k1, k2, p1, p2, k3]``.

TOML (units in the key names; every table and key optional except as noted)::

    [camera]                       # intrinsics, as written by `slungload calibrate camera`
    width_px = 640
    height_px = 480
    fx_px = 320.0                  # 90 deg horizontal field of view at 640 px
    fy_px = 320.0
    cx_px = 319.5
    cy_px = 239.5
    distortion = [k1, k2, p1, p2, k3]
    rms_reprojection_px = 0.2      # informational (written by the calibration)
    [sensor]                       # used by the simulated camera
    rate_hz = 50.0                 # frames per second (30-60 for a USB camera)
    exposure_s = 0.004             # motion blur integrates over this time
    noise_std_dn = 2.0             # Gaussian read noise [grey levels]
    dropout_probability = 0.0      # probability a frame is lost
    seed = 0
    jpeg_quality = 90              # of the streamed frames
    [marker]
    dictionary = "DICT_4X4_50"     # OpenCV ArUco dictionary
    id = 0
    side_m = 0.12                  # black square, outer edge
    face_side_m = 0.18             # white top face of the payload around it
    [mount]                        # optional: overrides the vehicle file's [camera] table
    offset_from_attachment_m = [0, 0, 0]   # r_Q^{cq1}
    yaw_rad = 0.0                          # phi_c
    [ground]                       # simulated scene
    below_start_m = 3.0            # flat ground this far below the start (`sim`; `serve` has its home)
    texture_seed = 7
    metres_per_texel = 0.02

Loading is the only I/O here (through ``companion.config``: ``load_toml`` and ``Reader``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from companion.config import Reader, data_path, load_toml
from companion.params import CameraParams, VehicleParams

DISTORTION_NAMES = ("k1", "k2", "p1", "p2", "k3")
_TABLES = {
    "camera": {"width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px", "distortion", "rms_reprojection_px"},
    "sensor": {"rate_hz", "exposure_s", "noise_std_dn", "dropout_probability", "seed", "jpeg_quality"},
    "marker": {"dictionary", "id", "side_m", "face_side_m"},
    "mount": {"offset_from_attachment_m", "yaw_rad"},
    "ground": {"below_start_m", "texture_seed", "metres_per_texel"},
}


def default_camera_path() -> Path:
    """Path of the shipped camera file (640 x 480, 90 deg HFOV, thesis mount)."""
    return data_path("camera.toml")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics [px] and OpenCV distortion ``[k1, k2, p1, p2, k3]``."""

    width_px: int = 640
    height_px: int = 480
    fx_px: float = 320.0
    fy_px: float = 320.0
    cx_px: float = 319.5
    cy_px: float = 239.5
    distortion: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def matrix(self) -> np.ndarray:
        """Camera matrix ``K`` (3 x 3)."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.distortion, dtype=np.float64)

    @property
    def horizontal_fov_deg(self) -> float:
        """Full horizontal field of view of the pinhole part [deg]."""
        return math.degrees(2.0 * math.atan(0.5 * self.width_px / self.fx_px))

    def scaled(self, width_px: int, height_px: int) -> "CameraIntrinsics":
        """The same lens at another resolution (pixel-centre convention kept)."""
        sx, sy = width_px / self.width_px, height_px / self.height_px
        return CameraIntrinsics(width_px, height_px, self.fx_px * sx, self.fy_px * sy,
                                (self.cx_px + 0.5) * sx - 0.5, (self.cy_px + 0.5) * sy - 0.5, self.distortion)


@dataclass(frozen=True)
class SensorParams:
    """Frame timing and image quality of the (simulated) camera."""

    rate_hz: float = 50.0
    exposure_s: float = 0.004
    noise_std_dn: float = 2.0
    dropout_probability: float = 0.0
    seed: int = 0
    jpeg_quality: int = 90


@dataclass(frozen=True)
class MarkerParams:
    """The fiducial on the payload's top face (OpenCV ArUco)."""

    dictionary: str = "DICT_4X4_50"
    id: int = 0
    side_m: float = 0.12
    face_side_m: float = 0.18


@dataclass(frozen=True)
class GroundParams:
    """The simulated ground under the vehicle: a flat textured plane."""

    below_start_m: float = 3.0      # `slungload sim`: ground below the start position; the vehicle uses home
    texture_seed: int = 7
    metres_per_texel: float = 0.02


@dataclass(frozen=True)
class CameraConfig:
    """Everything a camera file says (see the module docstring)."""

    intrinsics: CameraIntrinsics = field(default_factory=CameraIntrinsics)
    sensor: SensorParams = field(default_factory=SensorParams)
    marker: MarkerParams = field(default_factory=MarkerParams)
    ground: GroundParams = field(default_factory=GroundParams)
    mount: CameraParams | None = None          # None: the vehicle file's [camera] geometry
    rms_reprojection_px: float | None = None
    source: str = "<camera>"

    def vehicle_with_mount(self, vehicle: VehicleParams) -> VehicleParams:
        """``vehicle`` with this file's ``[mount]`` (if any) as its camera geometry."""
        return vehicle if self.mount is None else vehicle.replace(camera=self.mount)

    @classmethod
    def from_toml(cls, path: str | Path | None = None) -> "CameraConfig":
        """Load a camera file; ``None`` loads the shipped default."""
        path = Path(path) if path is not None else default_camera_path()
        return cls.from_dict(load_toml(path, "camera file"), source=str(path))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<camera>") -> "CameraConfig":
        """Build and validate; errors read ``FILE: [table] key: message``."""
        r = Reader(data, source)
        unknown = sorted(set(data) - set(_TABLES))
        if unknown:
            raise ValueError(f"{source}: unknown table(s) {unknown}; known: {sorted(_TABLES)}")
        for name, keys in _TABLES.items():
            r.section(name, allowed=keys)
        d = CameraIntrinsics()
        width = r.integer("camera", "width_px", d.width_px, minimum=16)
        height = r.integer("camera", "height_px", d.height_px, minimum=16)
        dist = r.raw("camera", "distortion", list(d.distortion))
        if (not isinstance(dist, (list, tuple)) or len(dist) not in (4, 5)
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in dist)):
            raise r.error("camera", "distortion", f"expected [k1, k2, p1, p2, k3] (5 finite numbers), got {dist!r}")
        dist = tuple(float(c) for c in dist) + ((0.0,) if len(dist) == 4 else ())
        intr = CameraIntrinsics(
            width_px=width, height_px=height,
            fx_px=r.positive("camera", "fx_px", d.fx_px * width / d.width_px),
            fy_px=r.positive("camera", "fy_px", d.fy_px * width / d.width_px),
            cx_px=r.number("camera", "cx_px", (width - 1) / 2.0),
            cy_px=r.number("camera", "cy_px", (height - 1) / 2.0),
            distortion=dist)
        for key, val, size in (("cx_px", intr.cx_px, width), ("cy_px", intr.cy_px, height)):
            if not 0.0 <= val <= size - 1:
                raise r.error("camera", key, f"must lie inside the image (0 .. {size - 1}), got {val}")
        rms = r.nonnegative("camera", "rms_reprojection_px", None)
        s = SensorParams()
        rate = r.positive("sensor", "rate_hz", s.rate_hz)
        drop = r.nonnegative("sensor", "dropout_probability", s.dropout_probability)
        if drop >= 1.0:
            raise r.error("sensor", "dropout_probability", f"must be in [0, 1), got {drop}")
        quality = r.integer("sensor", "jpeg_quality", s.jpeg_quality, minimum=1)
        if quality > 100:
            raise r.error("sensor", "jpeg_quality", f"must be in 1 .. 100, got {quality}")
        sensor = SensorParams(rate_hz=rate, exposure_s=r.nonnegative("sensor", "exposure_s", s.exposure_s),
                              noise_std_dn=r.nonnegative("sensor", "noise_std_dn", s.noise_std_dn),
                              dropout_probability=drop, seed=r.integer("sensor", "seed", s.seed, minimum=0),
                              jpeg_quality=quality)
        if sensor.exposure_s >= 1.0 / rate:
            raise r.error("sensor", "exposure_s", f"must be shorter than the frame interval 1 / rate_hz = "
                                                  f"{1.0 / rate:g} s, got {sensor.exposure_s}")
        m = MarkerParams()
        dictionary = r.string("marker", "dictionary", m.dictionary)
        if not dictionary.startswith("DICT_") or not _known_dictionary(dictionary):
            raise r.error("marker", "dictionary", f"not an OpenCV ArUco dictionary: {dictionary!r}")
        marker = MarkerParams(dictionary=dictionary, id=r.integer("marker", "id", m.id, minimum=0),
                              side_m=r.positive("marker", "side_m", m.side_m),
                              face_side_m=r.positive("marker", "face_side_m", m.face_side_m))
        if marker.face_side_m < marker.side_m:
            raise r.error("marker", "face_side_m", f"must be >= side_m ({marker.side_m}), got {marker.face_side_m}")
        g = GroundParams()
        ground = GroundParams(below_start_m=r.positive("ground", "below_start_m", g.below_start_m),
                              texture_seed=r.integer("ground", "texture_seed", g.texture_seed, minimum=0),
                              metres_per_texel=r.positive("ground", "metres_per_texel", g.metres_per_texel))
        mount = None
        if "mount" in data:
            mount = CameraParams(offset_from_attachment_m=r.vec3("mount", "offset_from_attachment_m", (0.0, 0.0, 0.0)),
                                 yaw_rad=r.number("mount", "yaw_rad", 0.0))
        return cls(intrinsics=intr, sensor=sensor, marker=marker, ground=ground, mount=mount,
                   rms_reprojection_px=rms, source=source)


def _known_dictionary(name: str) -> bool:
    import cv2

    return isinstance(getattr(cv2.aruco, name, None), int)


def intrinsics_toml(intr: CameraIntrinsics, rms_reprojection_px: float | None = None, comment: str = "") -> str:
    """The ``[camera]`` table of a camera file for ``intr`` (what ``calibrate camera`` writes)."""
    lines = [f"# {line}" for line in comment.splitlines()] if comment else []
    lines += ["[camera]",
              f"width_px = {intr.width_px}",
              f"height_px = {intr.height_px}",
              f"fx_px = {intr.fx_px!r}",
              f"fy_px = {intr.fy_px!r}",
              f"cx_px = {intr.cx_px!r}",
              f"cy_px = {intr.cy_px!r}",
              "distortion = [" + ", ".join(repr(float(c)) for c in intr.distortion) + "]   # k1, k2, p1, p2, k3"]
    if rms_reprojection_px is not None:
        lines.append(f"rms_reprojection_px = {float(rms_reprojection_px)!r}")
    return "\n".join(lines) + "\n"
