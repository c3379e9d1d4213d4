"""Rendered downward camera: grey-level frames of the payload's marker and the ground, as a real camera sees them.

Where ``sim_bridge.camera.angles.CameraModel`` hands over the Pixy's ready-made
``(tan theta_x, tan theta_y)`` (thesis sec. 5.3), this module draws the image
a downward camera would take, for the companion to detect the marker in
(``companion.vision.marker``):

* a pinhole camera with the intrinsics and OpenCV distortion
  ``[k1, k2, p1, p2, k3]`` of a camera file (``companion.vision.camera_model``),
  mounted at ``r_Q^{cq1}`` from the cable mount ``q1`` and yawed by ``phi_c``
  about ``z_Q`` (eqs. (5.2), (5.3));
* the payload's top face (white, ``face_side_m``) carrying an ArUco marker
  (``side_m``), drawn with the payload's true position and attitude: the face
  is the plane through the cable attachment ``p1`` (``r_P^{p1}``) normal to
  ``-z_P``;
* a flat, textured ground (seeded procedural texture with a 1 m grid) in
  perspective;
* motion blur: each layer (ground, payload) is convolved with a line kernel
  along its image-plane displacement during the exposure, computed from the
  quadrotor's and the payload's velocities and the quadrotor's body rate;
* sensor noise (Gaussian, ``noise_std_dn`` grey levels) and dropped frames
  (``dropout_probability``), both from one seeded generator;
* frames at ``k / rate_hz``, each stamped with the vehicle time of the middle
  of its exposure (the state it is rendered from).

Geometry. With ``R_IQ`` the quadrotor's attitude and ``R_QC`` eq. (5.3),
``R_IC = R_IQ R_QC`` and the lens sits at
``r^c = r^q + R_IQ (r_Q^{q1} + r_Q^{cq1})`` (eqs. (5.1), (5.8)). A point
``X`` (NED) is at ``R_IC^T (X - r^c)`` in ``F_C`` (OpenCV's camera frame).
Both scene layers are planes, so each is one homography from its texture to the
ideal (undistorted) image; the distortion is then applied with one ``remap``
through a map precomputed from ``cv2.undistortPoints``. The cable starts at the
lens in the thesis's mount, so it projects to (at most) a line towards the
marker; it is not drawn. A ground above the horizon (camera tilted more than
about 90 deg minus half the field of view) is not handled.

Pure computation on numpy/OpenCV arrays; no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import cv2
import numpy as np

from companion.estimation.geometry import camera_rotation
from companion.frames import quat_to_rotation, skew
from companion.params import VehicleParams
from companion.vision.camera_model import CameraConfig
from companion.vision.marker import R_PAYLOAD_MARKER, marker_object_points

#: texels per ArUco cell of the face texture
_CELL_TEXELS = 10
_FACE_WHITE, _MARK_BLACK = 235, 20


def _get(state: Any, name: str) -> np.ndarray:
    if isinstance(state, Mapping):
        return np.asarray(state[name], dtype=float)
    return np.asarray(getattr(state, name), dtype=float)


def camera_pose(vehicle: VehicleParams, quad_position, quad_quaternion) -> tuple[np.ndarray, np.ndarray]:
    """``(r^c, R_IC)``: lens position (NED) [m] and camera-to-NED rotation, eqs. (5.1)-(5.3), (5.8)."""
    r_iq = quat_to_rotation(np.asarray(quad_quaternion, dtype=float))
    arm = np.asarray(vehicle.cables[0].quad_attachment_m) + np.asarray(vehicle.camera.offset_from_attachment_m)
    return np.asarray(quad_position, dtype=float) + r_iq @ arm, r_iq @ camera_rotation(vehicle.camera.yaw_rad)


def marker_pose(vehicle: VehicleParams, payload_position, payload_quaternion) -> tuple[np.ndarray, np.ndarray]:
    """``(centre, R_IA)``: marker centre (the cable attachment ``p1``, NED) [m] and marker-to-NED rotation."""
    r_ip = quat_to_rotation(np.asarray(payload_quaternion, dtype=float))
    centre = np.asarray(payload_position, dtype=float) + r_ip @ np.asarray(vehicle.cables[0].payload_attachment_m)
    return centre, r_ip @ R_PAYLOAD_MARKER


def face_texture(config: CameraConfig) -> tuple[np.ndarray, float]:
    """The payload's top face: white square with the ArUco marker centred; ``(image, metres per texel)``."""
    m = config.marker
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, m.dictionary))
    cells = dictionary.markerSize + 2
    marker_px = cells * _CELL_TEXELS
    res = m.side_m / marker_px
    face_px = int(round(m.face_side_m / res))
    face_px += (face_px - marker_px) % 2                                   # marker exactly centred
    img = np.full((face_px, face_px), _FACE_WHITE, np.uint8)
    mk = cv2.aruco.generateImageMarker(dictionary, m.id, marker_px, borderBits=1)
    mk = np.where(mk > 127, _FACE_WHITE, _MARK_BLACK).astype(np.uint8)
    o = (face_px - marker_px) // 2
    img[o:o + marker_px, o:o + marker_px] = mk
    return img, res


def ground_texture(seed: int, size_px: int = 2048, metres_per_texel: float = 0.02) -> np.ndarray:
    """A seeded procedural ground: multi-scale noise (grass/gravel-like) with darker lines every metre."""
    rng = np.random.default_rng(seed)
    acc = np.zeros((size_px, size_px), np.float32)
    for scale, weight in ((64, 40.0), (16, 25.0), (4, 15.0), (1, 8.0)):
        n = max(2, size_px // scale)
        small = rng.normal(0.0, 1.0, (n, n)).astype(np.float32)
        acc += weight * cv2.resize(small, (size_px, size_px), interpolation=cv2.INTER_CUBIC)
    img = 120.0 + acc
    step = max(1, int(round(1.0 / metres_per_texel)))
    width = max(1, int(round(0.03 / metres_per_texel)))
    for k in range(0, size_px, step):
        img[:, k:k + width] -= 45.0
        img[k:k + width, :] -= 45.0
    return np.clip(img, 5, 215).astype(np.uint8)


def _line_kernel(d: np.ndarray) -> np.ndarray | None:
    """Normalised line kernel along the image displacement ``d`` [px] (None if under half a pixel)."""
    length = float(math.hypot(d[0], d[1]))
    if length < 0.5:
        return None
    r = int(math.ceil(length / 2.0))
    k = np.zeros((2 * r + 1, 2 * r + 1), np.float32)
    n = max(2, int(math.ceil(length * 4)))
    for s in np.linspace(-0.5, 0.5, n):
        x, y = r + s * d[0], r + s * d[1]
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx, fy = x - x0, y - y0
        for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
            if 0 <= x0 + dx <= 2 * r and 0 <= y0 + dy <= 2 * r:
                k[y0 + dy, x0 + dx] += w
    return k / k.sum()


@dataclass
class Frame:
    """One camera frame: the image and, for evaluation only, the truth it was rendered from."""

    index: int
    t_s: float                                  # vehicle time of the middle of the exposure [s]
    image: np.ndarray                           # uint8, height x width, grey
    truth: dict = field(default_factory=dict)   # see CameraRenderer.render


class CameraRenderer:
    """Draws frames of the scene from the true vehicle state.

    Parameters
    ----------
    vehicle : VehicleParams
        Geometry: cable mount ``r_Q^{q1}``, payload attachment ``r_P^{p1}``
        (the face plane), camera mount (``vehicle.camera``, or the camera
        file's ``[mount]``).
    config : CameraConfig
        Intrinsics, distortion, sensor, marker, ground texture.
    ground_down_m : float
        NED down coordinate of the ground plane [m].
    seed : int, optional
        Seed of the noise generator (default the camera file's ``[sensor] seed``).
    """

    def __init__(self, vehicle: VehicleParams, config: CameraConfig, ground_down_m: float, seed: int | None = None):
        self.vehicle = config.vehicle_with_mount(vehicle)
        self.config = config
        self.ground_down_m = float(ground_down_m)
        intr = config.intrinsics
        self.size = (intr.width_px, intr.height_px)
        self.K = intr.matrix
        self.dist = intr.dist_coeffs
        self.rng = np.random.default_rng(config.sensor.seed if seed is None else seed)
        face, res = face_texture(config)
        # a pyramid of the face texture (area-averaged), so that each frame samples a level with about
        # one texel per image pixel instead of aliasing a fine texture (a mip-map)
        self._face_levels = []
        while True:
            n = face.shape[0]
            c = (0.5 - n / 2.0) * res
            a = np.array([[res, 0.0, c], [0.0, -res, -c], [0.0, 0.0, 1.0]])
            self._face_levels.append((face, np.full(face.shape, 255, np.uint8), a, res))
            if n < 24:
                break
            n2 = n // 2
            res = res * n / n2
            face = cv2.resize(face, (n2, n2), interpolation=cv2.INTER_AREA)
        g = config.ground
        # the ground texture and its area-averaged halvings (a mip-map against aliasing at altitude)
        tex, res = ground_texture(g.texture_seed, 2048, g.metres_per_texel), g.metres_per_texel
        self._ground_levels = []
        while True:
            tg = tex.shape[0]
            cg = (0.5 - tg / 2.0) * res
            self._ground_levels.append((tex, np.array([[0.0, -res, -cg], [res, 0.0, cg],
                                                       [0.0, 0.0, self.ground_down_m]]), res))
            if tg <= 256:
                break
            tex, res = cv2.resize(tex, (tg // 2, tg // 2), interpolation=cv2.INTER_AREA), res * 2.0
        self._object_points = marker_object_points(config.marker.side_m)
        self._build_distortion_map()
        self._build_noise_bank()

    # -- set-up ------------------------------------------------------------------
    def _build_distortion_map(self) -> None:
        w, h = self.size
        if not np.any(self.dist):
            self._maps = None
            self.K_canvas = self.K.copy()
            self.canvas_size = (w, h)
            return
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
        norm = cv2.undistortPoints(pts, self.K, self.dist, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS,
                                                                     40, 1e-10)).reshape(-1, 2)
        iu = self.K[0, 0] * norm[:, 0] + self.K[0, 2]
        iv = self.K[1, 1] * norm[:, 1] + self.K[1, 2]
        ox = max(0.0, -float(iu.min())) + 2.0
        oy = max(0.0, -float(iv.min())) + 2.0
        cw = int(math.ceil(float(iu.max()) + ox + 2.0))
        ch = int(math.ceil(float(iv.max()) + oy + 2.0))
        self.K_canvas = self.K.copy()
        self.K_canvas[0, 2] += ox
        self.K_canvas[1, 2] += oy
        self.canvas_size = (cw, ch)
        mx = (iu + ox).reshape(h, w).astype(np.float32)
        my = (iv + oy).reshape(h, w).astype(np.float32)
        self._maps = cv2.convertMaps(mx, my, cv2.CV_16SC2)

    def _build_noise_bank(self, n: int = 8, margin: int = 32) -> None:
        w, h = self.size
        sigma = self.config.sensor.noise_std_dn
        self._noise_margin = margin
        if sigma <= 0:
            self._noise = None
            return
        self._noise = np.rint(self.rng.normal(0.0, sigma, (n, h + margin, w + margin))).astype(np.int16)

    # -- geometry ----------------------------------------------------------------------
    def _scene(self, quad_position, quad_quaternion, payload_position, payload_quaternion):
        r_c, r_ic = camera_pose(self.vehicle, quad_position, quad_quaternion)
        centre, r_ia = marker_pose(self.vehicle, payload_position, payload_quaternion)
        r_ca = r_ic.T @ r_ia
        t_ca = r_ic.T @ (centre - r_c)
        return r_c, r_ic, r_ca, t_ca

    def _ideal_px(self, p_c: np.ndarray) -> np.ndarray | None:
        if p_c[2] <= 1e-6:
            return None
        q = self.K_canvas @ p_c
        return q[:2] / q[2]

    def _displacements(self, state, r_c, r_ic, t_ca) -> tuple[np.ndarray, np.ndarray]:
        """Image-plane motion [px] of the marker centre and of the ground at the optical axis over the exposure."""
        T = self.config.sensor.exposure_s
        zero = np.zeros(2)
        if T <= 0:
            return zero, zero
        vq = _get(state, "quad_velocity")
        wq = _get(state, "quad_body_rate")
        vp = _get(state, "payload_velocity")
        r_iq = r_ic @ camera_rotation(self.vehicle.camera.yaw_rad).T
        arm = np.asarray(self.vehicle.cables[0].quad_attachment_m) + np.asarray(
            self.vehicle.camera.offset_from_attachment_m)
        v_lens = vq + r_iq @ (skew(wq) @ arm)
        w_c = camera_rotation(self.vehicle.camera.yaw_rad).T @ wq          # camera rate in F_C
        out = []
        # ground point on the optical axis (if the axis hits the ground)
        axis = r_ic[:, 2]
        targets = [(t_ca, r_ic @ t_ca + r_c, vp)]
        if axis[2] > 1e-3 and self.ground_down_m > r_c[2]:
            s = (self.ground_down_m - r_c[2]) / axis[2]
            targets.append((np.array([0.0, 0.0, s]), r_c + s * axis, np.zeros(3)))
        for p_c, _, v_point in targets:
            # d/dt of R_IC^T (X - r^c) = -w_c x p_c + R_IC^T (v_X - v_lens)
            pdot = -np.cross(w_c, p_c) + r_ic.T @ (v_point - v_lens)
            a = self._ideal_px(p_c - 0.5 * T * pdot)
            b = self._ideal_px(p_c + 0.5 * T * pdot)
            out.append(zero if a is None or b is None else b - a)
        if len(out) == 1:
            out.append(zero)
        return out[0], out[1]

    # -- drawing ---------------------------------------------------------------------------
    def render(self, t_s: float, state: Any, index: int = 0) -> Frame:
        """Draw the frame exposed around ``t_s`` from ``state`` (no dropout here).

        ``state`` has (keys or attributes) ``quad_position``, ``quad_velocity``,
        ``quad_quaternion``, ``quad_body_rate``, ``payload_position``,
        ``payload_velocity``, ``payload_quaternion``. ``Frame.truth`` holds
        ``marker_centre_C_m`` (3,), ``payload_com_C_m`` (3,), ``marker_corners_px``
        (4, 2, distorted image), ``marker_visible`` (all corners in the image and
        in front of the lens), ``blur_marker_px``, ``blur_ground_px`` (2,).
        """
        r_c, r_ic, r_ca, t_ca = self._scene(_get(state, "quad_position"), _get(state, "quad_quaternion"),
                                            _get(state, "payload_position"), _get(state, "payload_quaternion"))
        d_marker, d_ground = self._displacements(state, r_c, r_ic, t_ca)
        cw, ch = self.canvas_size
        # ground: homography texture -> ideal canvas, from the level with about one texel per pixel
        footprint_m = max(self.ground_down_m - float(r_c[2]), 0.1) / self.K[0, 0]
        level = 0
        while level + 1 < len(self._ground_levels) and self._ground_levels[level + 1][2] <= footprint_m:
            level += 1
        ground_tex, ground_m, _ = self._ground_levels[level]
        h_g = self.K_canvas @ r_ic.T @ (ground_m - np.outer(r_c, [0.0, 0.0, 1.0]))
        canvas = cv2.warpPerspective(ground_tex, h_g, (cw, ch), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_WRAP)
        kg = _line_kernel(d_ground)
        if kg is not None:
            canvas = cv2.filter2D(canvas, -1, kg, borderType=cv2.BORDER_REPLICATE)
        # payload face: pick the pyramid level with about one texel per pixel at the face's distance
        pose = np.column_stack([r_ca[:, 0], r_ca[:, 1], t_ca])
        px_per_m = self.K[0, 0] / max(float(t_ca[2]), 1e-3)
        level = 0
        while (level + 1 < len(self._face_levels)
               and self._face_levels[level + 1][3] * px_per_m <= 1.0):
            level += 1
        face_tex, mask_tex, face_a, _ = self._face_levels[level]
        h_f = self.K_canvas @ pose @ face_a
        n = face_tex.shape[0]
        corners_tex = np.array([[-0.5, -0.5, 1.0], [n - 0.5, -0.5, 1.0], [n - 0.5, n - 0.5, 1.0], [-0.5, n - 0.5, 1.0]])
        face_c = pose @ face_a @ corners_tex.T
        if np.all(face_c[2] > 0.02):
            proj = (self.K_canvas @ face_c)
            proj = proj[:2] / proj[2]
            pad = int(math.ceil(max(abs(d_marker[0]), abs(d_marker[1])))) + 2
            x0 = max(0, int(math.floor(proj[0].min())) - pad)
            y0 = max(0, int(math.floor(proj[1].min())) - pad)
            x1 = min(cw, int(math.ceil(proj[0].max())) + pad + 1)
            y1 = min(ch, int(math.ceil(proj[1].max())) + pad + 1)
            if x1 - x0 > 1 and y1 - y0 > 1:
                shift = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ h_f
                roi = (x1 - x0, y1 - y0)
                face = cv2.warpPerspective(face_tex, shift, roi, flags=cv2.INTER_LINEAR,
                                           borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(np.float32)
                mask = cv2.warpPerspective(mask_tex, shift, roi, flags=cv2.INTER_LINEAR,
                                           borderMode=cv2.BORDER_CONSTANT, borderValue=0).astype(np.float32)
                km = _line_kernel(d_marker)
                if km is not None:
                    face = cv2.filter2D(face, -1, km, borderType=cv2.BORDER_CONSTANT)
                    mask = cv2.filter2D(mask, -1, km, borderType=cv2.BORDER_CONSTANT)
                bg = canvas[y0:y1, x0:x1].astype(np.float32)
                # face was premultiplied by the mask (zero outside): out = face + (1 - alpha) bg
                canvas[y0:y1, x0:x1] = np.clip(face + bg * (1.0 - mask / 255.0) + 0.5, 0, 255).astype(np.uint8)
        img = canvas if self._maps is None else cv2.remap(canvas, self._maps[0], self._maps[1], cv2.INTER_LINEAR)
        if self._noise is not None:
            m = self._noise_margin
            k = int(self.rng.integers(self._noise.shape[0]))
            ox, oy = (int(v) for v in self.rng.integers(0, m, 2))
            w, h = self.size
            img = np.clip(img.astype(np.int16) + self._noise[k, oy:oy + h, ox:ox + w], 0, 255).astype(np.uint8)
        # truth
        corners_c = (r_ca @ self._object_points.T).T + t_ca
        rvec, _ = cv2.Rodrigues(r_ca)
        px, _ = cv2.projectPoints(self._object_points, rvec, t_ca, self.K, self.dist)
        px = px.reshape(4, 2)
        w, h = self.size
        visible = bool(np.all(corners_c[:, 2] > 0.02) and np.all((px >= 0) & (px <= [w - 1, h - 1])))
        com_c = r_ic.T @ (_get(state, "payload_position") - r_c)
        return Frame(index=index, t_s=float(t_s), image=img,
                     truth={"marker_centre_C_m": t_ca, "payload_com_C_m": com_c, "marker_rotation_CA": r_ca,
                            "marker_corners_px": px, "marker_visible": visible,
                            "blur_marker_px": d_marker, "blur_ground_px": d_ground})


class RenderedCamera:
    """The rendered camera on its frame clock: frames due at ``k / rate_hz``, some dropped.

    ``observe(t_s, state)`` returns the :class:`Frame` due at or before ``t_s``
    (not yet returned), or None when no frame is due or it was dropped
    (``[sensor] dropout_probability``, seeded). Counters: ``frames_due``,
    ``frames_dropped``.
    """

    def __init__(self, vehicle: VehicleParams, config: CameraConfig, ground_down_m: float, seed: int | None = None):
        self.renderer = CameraRenderer(vehicle, config, ground_down_m, seed)
        self.rate_hz = config.sensor.rate_hz
        self.dropout_probability = config.sensor.dropout_probability
        self._drop_rng = np.random.default_rng((config.sensor.seed if seed is None else seed) + 7919)
        self._last_frame = -1
        self.frames_due = 0
        self.frames_dropped = 0

    def frame_index(self, t_s: float) -> int:
        return int(math.floor(t_s * self.rate_hz + 1e-9))

    def reset(self) -> None:
        self._last_frame = -1

    def due(self, t_s: float) -> int | None:
        """Index ``k`` of a new frame due at ``t_s`` that is not dropped, else None (clock and dropouts)."""
        k = self.frame_index(t_s)
        if k <= self._last_frame:
            return None
        self._last_frame = k
        self.frames_due += 1
        if self._drop_rng.random() < self.dropout_probability:
            self.frames_dropped += 1
            return None
        return k

    def observe(self, t_s: float, state: Any) -> Frame | None:
        k = self.due(t_s)
        return None if k is None else self.renderer.render(t_s, state, index=k)


# -- calibration targets --------------------------------------------------------------------------
def chessboard_texture(size: tuple[int, int], square_px: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A chessboard with ``size`` = (cols, rows) inner corners and a one-square white margin.

    Returns ``(image, A)`` with ``A`` mapping texel centres ``(j, i, 1)`` to board coordinates in squares
    ``(x, y, 1)``, origin at the first inner corner (OpenCV's ``findChessboardCorners`` order: x along a row).
    """
    cols, rows = size
    nx, ny = cols + 1 + 2, rows + 1 + 2
    img = np.full((ny * square_px, nx * square_px), 235, np.uint8)
    for r in range(rows + 1):
        for c in range(cols + 1):
            if (r + c) % 2 == 0:
                y0, x0 = (r + 1) * square_px, (c + 1) * square_px
                img[y0:y0 + square_px, x0:x0 + square_px] = 20
    s = 1.0 / square_px
    a = np.array([[s, 0.0, 0.5 * s - 2.0], [0.0, s, 0.5 * s - 2.0], [0.0, 0.0, 1.0]])
    return img, a


def render_target(renderer: CameraRenderer, texture: np.ndarray, texel_to_plane_m: np.ndarray, r_ct: np.ndarray,
                  t_ct: np.ndarray, background: int = 128) -> np.ndarray:
    """A planar target (texture; ``texel_to_plane_m`` maps texel centres to plane metres) at pose ``(R, t)``
    in ``F_C``, drawn with the renderer's intrinsics, distortion and noise over a uniform background."""
    cw, ch = renderer.canvas_size
    h = renderer.K_canvas @ np.column_stack([r_ct[:, 0], r_ct[:, 1], t_ct]) @ texel_to_plane_m
    canvas = cv2.warpPerspective(texture, h, (cw, ch), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                 borderValue=int(background))
    img = canvas if renderer._maps is None else cv2.remap(canvas, renderer._maps[0], renderer._maps[1],
                                                         cv2.INTER_LINEAR)
    if renderer._noise is not None:
        m = renderer._noise_margin
        k = int(renderer.rng.integers(renderer._noise.shape[0]))
        ox, oy = (int(v) for v in renderer.rng.integers(0, m, 2))
        w, hh = renderer.size
        img = np.clip(img.astype(np.int16) + renderer._noise[k, oy:oy + hh, ox:ox + w], 0, 255).astype(np.uint8)
    return img


def charuco_texture(board, square_px: int = 40, margin_squares: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A ``cv2.aruco.CharucoBoard`` image with a white margin; ``(image, A)`` with ``A`` mapping texel centres to
    board coordinates in squares, origin at the board's corner (``board.getChessboardCorners()`` / square)."""
    cols, rows = board.getChessboardSize()
    img = board.generateImage((cols * square_px, rows * square_px), marginSize=0)
    m = margin_squares * square_px
    img = cv2.copyMakeBorder(img, m, m, m, m, cv2.BORDER_CONSTANT, value=255)
    img = np.where(img > 127, 235, 20).astype(np.uint8)
    s = 1.0 / square_px
    a = np.array([[s, 0.0, (0.5 - m) * s], [0.0, s, (0.5 - m) * s], [0.0, 0.0, 1.0]])
    return img, a


def board_views(vehicle: VehicleParams, config: CameraConfig, texture: np.ndarray, texel_to_board_m: np.ndarray,
                centre_m: np.ndarray, width_m: float, n_views: int, seed: int = 0,
                tilt_max_rad: float = 0.6) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``n_views`` synthetic images of a planar calibration board (``texture``) seen by the camera of ``config``.

    Each view places the board (``width_m`` wide, centred at ``centre_m`` of its own frame) at a random distance
    (filling 35-60 % of the image width), position across the field of view and tilt up to ``tilt_max_rad``;
    returns ``(image, R_CT, t_CT)`` per view.
    """
    rng = np.random.default_rng(seed)
    rend = CameraRenderer(vehicle, config, ground_down_m=10.0, seed=seed)
    intr = config.intrinsics
    views = []
    while len(views) < n_views:
        dist = intr.fx_px * width_m / (rng.uniform(0.35, 0.6) * intr.width_px)
        ax, ay = rng.uniform(-0.6, 0.6, 2) * 0.5 * np.array([intr.width_px / intr.fx_px, intr.height_px / intr.fy_px])
        c_pos = np.array([ax * dist, ay * dist, dist])
        rx, ry = rng.uniform(-tilt_max_rad, tilt_max_rad, 2)
        rz = rng.uniform(-0.3, 0.3)
        r_ct, _ = cv2.Rodrigues(np.array([rx, ry, rz]))
        t_ct = c_pos - r_ct @ np.asarray(centre_m, dtype=float)
        views.append((render_target(rend, texture, texel_to_board_m, r_ct, t_ct), r_ct, t_ct))
    return views


def chessboard_views(vehicle: VehicleParams, config: CameraConfig, size: tuple[int, int], square_m: float,
                     n_views: int, seed: int = 0, tilt_max_rad: float = 0.6) -> list[tuple[np.ndarray, np.ndarray,
                                                                                          np.ndarray]]:
    """``n_views`` synthetic calibration images of a chessboard (``size`` inner corners) (:func:`board_views`)."""
    tex, a = chessboard_texture(size)
    cols, rows = size
    centre = np.array([(cols - 1) / 2.0 * square_m, (rows - 1) / 2.0 * square_m, 0.0])
    return board_views(vehicle, config, tex, np.diag([square_m, square_m, 1.0]) @ a, centre,
                       (cols + 1) * square_m, n_views, seed, tilt_max_rad)


def charuco_views(vehicle: VehicleParams, config: CameraConfig, board, n_views: int, seed: int = 0,
                  tilt_max_rad: float = 0.6) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``n_views`` synthetic calibration images of a ``cv2.aruco.CharucoBoard`` (:func:`board_views`)."""
    tex, a = charuco_texture(board)
    cols, rows = board.getChessboardSize()
    sq = board.getSquareLength()
    return board_views(vehicle, config, tex, np.diag([sq, sq, 1.0]) @ a, np.array([cols * sq / 2, rows * sq / 2, 0.0]),
                       cols * sq, n_views, seed, tilt_max_rad)
