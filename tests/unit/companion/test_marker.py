"""Marker geometry of companion.vision.marker on exact projections (no rendering): the ArUco square, the
diagonals' intersection, the centre ray (thesis path, sec. 5.3), solvePnP's pose and the payload's centre of
mass, each for rotations of the marker about each axis and combined, and for offsets along x and y.

Corners are projected with ``cv2.projectPoints`` through the shipped camera's intrinsics and distortion, so
the measurement must undo the distortion (pixels to normalised coordinates) to get the geometry back.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from companion.vision.camera_model import CameraConfig
from companion.vision.marker import R_PAYLOAD_MARKER, MarkerDetector, diagonal_intersection, marker_object_points

#: a marker lying face up under a downward camera: x_A = x_C, y_A = -y_C, z_A (out of the face) = -z_C
FACE_UP = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def config():
    return CameraConfig.from_toml()


def _rot(axis: int, angle: float) -> np.ndarray:
    r, _ = cv2.Rodrigues(np.eye(3)[axis] * angle)
    return r


def _corners(config, r_ca, t):
    obj = marker_object_points(config.marker.side_m)
    rvec, _ = cv2.Rodrigues(r_ca)
    px, _ = cv2.projectPoints(obj, rvec, np.asarray(t, dtype=float), config.intrinsics.matrix,
                              config.intrinsics.dist_coeffs)
    return px.reshape(4, 2)


def test_marker_object_points_are_the_aruco_square_in_its_plane():
    """Side s, centred on the marker's origin, in z = 0, in ArUco order with y up on the printed marker:
    top-left (-x, +y), top-right, bottom-right, bottom-left."""
    s = 0.12
    p = marker_object_points(s)
    np.testing.assert_array_equal(p[:, 2], 0.0)
    np.testing.assert_allclose(p.mean(axis=0), 0.0, atol=1e-15)
    np.testing.assert_allclose(np.sign(p[:, :2]), [[-1, 1], [1, 1], [1, -1], [-1, -1]])
    np.testing.assert_allclose(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1), s, rtol=1e-15)


def test_payload_marker_rotation_is_proper_and_puts_the_face_up():
    """R_PA: the marker lies on the top face (z_A = -z_P, up in FRD) with x_A = x_P; a proper rotation."""
    assert np.linalg.det(R_PAYLOAD_MARKER) == pytest.approx(1.0)
    np.testing.assert_allclose(R_PAYLOAD_MARKER.T @ R_PAYLOAD_MARKER, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(R_PAYLOAD_MARKER @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0])
    np.testing.assert_allclose(R_PAYLOAD_MARKER @ [1.0, 0.0, 0.0], [1.0, 0.0, 0.0])


def test_diagonal_intersection_is_the_image_of_the_centre_under_any_homography():
    """A square seen in perspective (a random homography): the diagonals meet at the image of its centre,
    wherever the quadrilateral lies (not only with a corner at the origin) and at any scale, from 1e-7 to
    1e3 across (the construction is scale-free; only parallel diagonals fall back to the mean)."""
    rng = np.random.default_rng(8)
    sq = np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])
    for _ in range(50):
        h = np.eye(3) + rng.normal(0.0, 0.15, (3, 3))
        h[:2, 2] += rng.uniform(-3, 3, 2)
        pts = np.c_[sq, np.ones(4)] @ h.T
        quad = pts[:, :2] / pts[:, 2:]
        centre = h[:2, 2] / h[2, 2]
        np.testing.assert_allclose(diagonal_intersection(quad), centre, rtol=1e-9, atol=1e-12)
        for scale in (1e-7, 1e-3, 1e3):      # scale-free: only parallel diagonals are degenerate
            np.testing.assert_allclose(diagonal_intersection(scale * quad), scale * centre, rtol=1e-7, atol=0.0)
    # degenerate (a diagonal of zero length): the mean of the corners
    flat = np.array([[1.0, 2.0], [3.0, 2.0], [1.0, 2.0], [5.0, 6.0]])
    np.testing.assert_allclose(diagonal_intersection(flat), flat.mean(axis=0))


POSES = {
    "face up on the axis": (np.eye(3), (0.0, 0.0, 1.2)),
    "rolled about x": (_rot(0, 0.35), (0.05, -0.04, 1.1)),
    "pitched about y": (_rot(1, -0.35), (-0.06, 0.03, 1.0)),
    "yawed about z": (_rot(2, 1.1), (0.1, 0.08, 1.3)),
    "combined": (_rot(2, -2.4) @ _rot(1, 0.25) @ _rot(0, -0.3), (-0.2, 0.15, 0.9)),
    "off to +x": (_rot(0, 0.3), (0.35, 0.0, 1.0)),
    "off to +y": (_rot(1, 0.3), (0.0, 0.35, 1.0)),
}


@pytest.mark.parametrize("name", list(POSES))
def test_measure_recovers_ray_pose_and_payload_centre_of_mass(config, name):
    """From the distorted pixel corners: the centre ray (tan theta_x, tan theta_y) = (x / z, y / z) of the
    marker centre, its position and rotation R_CA, and the payload CoM r = t + R_CP (-r_P^{p1}) with
    R_CP = R_CA R_PA^T, for an attachment offset in all three axes."""
    tilt, t = POSES[name]
    r_ca = tilt @ FACE_UP
    att = np.array([0.03, -0.02, -0.05])
    det = MarkerDetector(config, att)
    m = det.measure(_corners(config, r_ca, t), t_s=2.5)
    t = np.asarray(t)
    assert m.t_s == 2.5
    np.testing.assert_allclose(m.tan_xy, t[:2] / t[2], atol=1e-7)
    np.testing.assert_allclose(m.marker_centre_C_m, t, atol=1e-6)
    np.testing.assert_allclose(m.rotation_CA, r_ca, atol=1e-6)
    # the payload's own axes in F_C: x_P = x_A, y_P = -y_A, z_P = -z_A
    x_p, y_p, z_p = r_ca[:, 0], -r_ca[:, 1], -r_ca[:, 2]
    com = t - (att[0] * x_p + att[1] * y_p + att[2] * z_p)
    np.testing.assert_allclose(m.payload_com_C_m, com, atol=1e-6)
    assert m.reprojection_px < 1e-3


def test_measure_signs_and_units_of_the_centre_ray(config):
    """A marker 10 deg off the optical axis towards +x_C sits right of the principal point (u > c_x) and has
    tan theta_x = tan(10 deg) ~ 0.176 (a tangent of radians, not degrees); towards +y_C it is below (v > c_y)."""
    det = MarkerDetector(config)
    intr = config.intrinsics
    for axis, px_axis, centre in ((0, 0, intr.cx_px), (1, 1, intr.cy_px)):
        for sign in (1.0, -1.0):
            t = np.array([0.0, 0.0, 1.0])
            t[axis] = sign * math.tan(math.radians(10.0))
            m = det.measure(_corners(config, FACE_UP, t))
            assert np.sign(m.corners_px[:, px_axis].mean() - centre) == sign
            assert m.tan_xy[axis] == pytest.approx(sign * 0.17632698, abs=1e-6)
            assert m.tan_xy[1 - axis] == pytest.approx(0.0, abs=1e-9)


def test_hanging_payload_centre_of_mass_is_below_the_marker(config):
    """The shipped attachment r_P^{p1} = (0, 0, -0.05): the marker on the top face is 5 cm above the payload's
    CoM, so seen from above the CoM is 5 cm deeper along the face normal; without an attachment offset
    (the default) the CoM is the marker centre."""
    t = np.array([0.02, -0.03, 1.0])
    tilt = _rot(0, 0.2)
    corners = _corners(config, tilt @ FACE_UP, t)
    m = MarkerDetector(config, (0.0, 0.0, -0.05)).measure(corners)
    np.testing.assert_allclose(m.payload_com_C_m - m.marker_centre_C_m, 0.05 * tilt[:, 2], atol=1e-6)
    assert m.payload_com_C_m[2] > m.marker_centre_C_m[2] + 0.045
    m0 = MarkerDetector(config).measure(corners)
    np.testing.assert_allclose(m0.payload_com_C_m, m0.marker_centre_C_m, atol=1e-12)


@pytest.mark.parametrize("tilt", [0.0, 0.02, 0.05])
def test_near_frontal_pose_takes_the_face_that_looks_at_the_lens(config, tilt):
    """Seen nearly face on, the two planar solutions fit the corners alike; the one whose normal faces the
    lens (z_A towards the camera: a hanging payload's top face) is taken."""
    det = MarkerDetector(config)
    r_ca = _rot(0, tilt) @ FACE_UP
    t = np.array([0.01, 0.02, 1.5])
    m = det.measure(_corners(config, r_ca, t))
    assert m.rotation_CA[:, 2] @ (-t / np.linalg.norm(t)) > 0.99
    np.testing.assert_allclose(m.rotation_CA, r_ca, atol=1e-5)


def test_whole_image_search_is_cheapest_first_and_tracking_searches_a_window(config, monkeypatch):
    """A clearly visible marker is found by the half-resolution pass alone, its corners mapped back to full
    resolution (pyrDown's pixel (i, j) is (2 i + 0.5, 2 j + 0.5)) to place the sub-pixel window, so no
    full-resolution whole-image pass runs; the next frame is searched in a window around the last find
    (smaller than the image, containing the marker), and the corners are the true ones."""
    from companion.params import VehicleParams
    from companion.frames import euler_to_quat
    from sim_bridge.camera.render import CameraRenderer

    real = cv2.aruco.ArucoDetector
    shapes: list[tuple[int, int]] = []

    class Counting:
        def __init__(self, dictionary, params):
            self._d = real(dictionary, params)

        def detectMarkers(self, image):
            shapes.append(image.shape[:2])
            return self._d.detectMarkers(image)

    monkeypatch.setattr(cv2.aruco, "ArucoDetector", Counting)
    v = VehicleParams.from_toml()
    det = MarkerDetector(config, v.cables[0].payload_attachment_m)
    state = {"quad_position": np.zeros(3), "quad_velocity": np.zeros(3), "quad_quaternion": euler_to_quat(0, 0, 0.4),
             "quad_body_rate": np.zeros(3), "payload_position": np.array([0.2, -0.15, 1.25]),
             "payload_velocity": np.zeros(3), "payload_quaternion": euler_to_quat(0.1, -0.05, 0.7)}
    frame = CameraRenderer(v, config, ground_down_m=3.0, seed=3).render(0.0, state)
    h, w = frame.image.shape[:2]
    m = det.detect(frame.image)
    assert m is not None
    np.testing.assert_allclose(m.corners_px, frame.truth["marker_corners_px"], atol=1.5)
    assert shapes[0] == ((h + 1) // 2, (w + 1) // 2)           # the half-resolution pass first
    assert len(shapes) == 2 and shapes[1][0] < h and shapes[1][1] < w    # then only the sub-pixel window
    assert det.full_searches == 1 and det.roi_detections == 0
    shapes.clear()
    m2 = det.detect(frame.image)
    assert len(shapes) == 1 and shapes[0][0] < h / 2 and shapes[0][1] < w / 2
    assert det.roi_detections == 1 and det.full_searches == 1
    np.testing.assert_allclose(m2.corners_px, m.corners_px, atol=1e-9)


def test_undistortion_is_iterated_to_round_off_even_near_the_image_corner(config):
    """The thesis path's angles are the undistorted corners: OpenCV's default 5 iterations leave ~1e-5 px
    there, the detector iterates to round-off, so distorting its normalised corners again through the
    camera model gives the pixel corners back to 5e-12 px, also for a marker near the image's corner."""
    det = MarkerDetector(config)
    intr = config.intrinsics
    for t in ((0.6, 0.45, 0.8), (-0.55, 0.4, 0.8), (0.05, -0.02, 1.0)):
        corners = _corners(config, _rot(1, 0.2) @ FACE_UP, t)
        m = det.measure(corners)
        back, _ = cv2.projectPoints(np.c_[m.corners_norm, np.ones(4)], np.zeros(3), np.zeros(3), intr.matrix,
                                    intr.dist_coeffs)
        assert np.max(np.abs(back.reshape(4, 2) - corners)) < 5e-12
