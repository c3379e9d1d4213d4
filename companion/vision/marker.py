"""ArUco marker detection on the payload's top face, undistortion, and the two measurements the estimators use.

For each frame (grey or BGR) the detector finds the payload's marker
(``cv2.aruco.ArucoDetector``, one dictionary and id from the camera file) with
sub-pixel corner refinement, then:

Refinement: ``"apriltag"`` (default; ``CORNER_REFINE_APRILTAG``, edge-line
fits) or ``"subpix"`` (``CORNER_REFINE_SUBPIX``, ``cornerSubPix``). On rendered
frames of the shipped camera the corner-based ``subpix`` pulls the corners of
a small marker inwards (depth from solvePnP up to 5 % long at 1.5 m), the
edge-fit refinement does not (under 1 %); both give the centre's angles to
about 0.2 deg (docs/camera.md).

(a) thesis path (sec. 5.3): the corners are undistorted with the camera's
    calibration (``cv2.undistortPoints``) to normalised coordinates, and the
    marker centre is the intersection of the diagonals (the projective image
    of the square's centre, exact for any view). Its normalised coordinates
    are ``(tan theta_x, tan theta_y)`` in ``F_C`` (OpenCV's camera frame,
    ``companion.vision.camera_model``), the Pixy's output that eqs.
    (5.1)-(5.10) take.
(b) beyond the thesis: ``cv2.solvePnPGeneric`` (``SOLVEPNP_IPPE_SQUARE``) gives
    the marker's full pose in ``F_C``; of the two planar solutions the one
    with the lower reprojection error is taken, and when both fit within a
    pixel the one whose normal faces the lens (a hanging payload's top face
    does). The payload's centre of mass follows from the face pose and
    ``r_P^{p1}``, so depth, cable stretch and payload offset are measured
    instead of assumed.

To keep detection fast, the search starts in a window around the last
detection and falls back to the whole image when the marker is not found there
(cheapest first: half resolution with one adaptive threshold, full resolution
with one, then OpenCV's default three); the sub-pixel pass always runs on a
window around the find at full resolution.

Pure computation on arrays (no I/O).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from companion.vision.camera_model import CameraConfig

#: the marker frame (ArUco: x right, y up on the printed marker, z out of it) in the payload's FRD frame:
#: the marker lies on the top face (normal -z_P) with x along x_P, so R_PA = diag(1, -1, -1)
R_PAYLOAD_MARKER = np.diag([1.0, -1.0, -1.0])


def marker_object_points(side_m: float) -> np.ndarray:
    """The marker's corners in its own frame, in ArUco order (top-left, top-right, bottom-right, bottom-left)."""
    h = side_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def diagonal_intersection(corners: np.ndarray) -> np.ndarray:
    """Intersection of the diagonals (0-2, 1-3) of a quadrilateral: the image of a square's centre."""
    p0, p1, p2, p3 = (np.asarray(c, dtype=float) for c in corners)
    l1 = np.cross([*p0, 1.0], [*p2, 1.0])
    l2 = np.cross([*p1, 1.0], [*p3, 1.0])
    x = np.cross(l1, l2)
    if abs(x[2]) < 1e-15:
        return corners.mean(axis=0)
    return x[:2] / x[2]


@dataclass(frozen=True)
class MarkerDetection:
    """One detected marker.

    ``corners_px``: sub-pixel corners in the (distorted) image, ArUco order;
    ``corners_norm``: the same undistorted to normalised coordinates;
    ``tan_xy``: ``(tan theta_x, tan theta_y)`` of the marker centre (path a);
    ``marker_centre_C_m``, ``rotation_CA``: marker pose in ``F_C`` (path b);
    ``payload_com_C_m``: payload centre of mass in ``F_C`` (path b);
    ``reprojection_px``: RMS reprojection error of the pose.
    """

    t_s: float
    corners_px: np.ndarray
    corners_norm: np.ndarray
    tan_xy: np.ndarray
    marker_centre_C_m: np.ndarray
    rotation_CA: np.ndarray
    payload_com_C_m: np.ndarray
    reprojection_px: float


class MarkerDetector:
    """Finds the payload's marker in frames of one camera.

    Parameters
    ----------
    config : CameraConfig
        Intrinsics, distortion and marker (dictionary, id, side).
    payload_attachment_m : array (3,)
        ``r_P^{p1}``: the marker centre (cable attachment on the top face)
        relative to the payload's centre of mass, in ``F_P`` [m].
    roi : bool
        Search near the last detection first.

    Counters: ``frames``, ``detections``, ``roi_detections``, ``full_searches``.
    """

    REFINEMENTS = {"apriltag": "CORNER_REFINE_APRILTAG", "subpix": "CORNER_REFINE_SUBPIX",
                   "contour": "CORNER_REFINE_CONTOUR"}

    def __init__(self, config: CameraConfig, payload_attachment_m=(0.0, 0.0, 0.0), roi: bool = True,
                 refinement: str = "apriltag"):
        self.config = config
        intr = config.intrinsics
        self.size = (intr.width_px, intr.height_px)
        self.K = intr.matrix
        self.dist = intr.dist_coeffs
        self.marker_id = config.marker.id
        self.object_points = marker_object_points(config.marker.side_m)
        self.com_in_marker_m = R_PAYLOAD_MARKER.T @ (-np.asarray(payload_attachment_m, dtype=float))
        if refinement not in self.REFINEMENTS:
            raise ValueError(f"refinement must be one of {sorted(self.REFINEMENTS)}, got {refinement!r}")
        self.refinement = refinement
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.marker.dictionary))
        fine = cv2.aruco.DetectorParameters()
        fine.cornerRefinementMethod = getattr(cv2.aruco, self.REFINEMENTS[refinement])
        fine.cornerRefinementWinSize = 4
        fine.cornerRefinementMaxIterations = 30
        fine.cornerRefinementMinAccuracy = 0.01
        quick = cv2.aruco.DetectorParameters()
        quick.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        quick.adaptiveThreshWinSizeMin = quick.adaptiveThreshWinSizeMax = 15    # one threshold pass
        thorough = cv2.aruco.DetectorParameters()
        thorough.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        self._detector = cv2.aruco.ArucoDetector(dictionary, fine)      # sub-pixel, run on a window
        # whole-image search, cheapest first: half resolution with one threshold, full resolution with
        # one threshold, then OpenCV's default three thresholds
        self._searches = (("half", cv2.aruco.ArucoDetector(dictionary, quick)),
                          ("full", cv2.aruco.ArucoDetector(dictionary, quick)),
                          ("full", cv2.aruco.ArucoDetector(dictionary, thorough)))
        self.use_roi = bool(roi)
        self._last_box: tuple[int, int, int, int] | None = None
        self.frames = 0
        self.detections = 0
        self.roi_detections = 0
        self.full_searches = 0

    def reset(self) -> None:
        self._last_box = None

    def _find(self, grey: np.ndarray, x0: int = 0, y0: int = 0, detector=None) -> np.ndarray | None:
        corners, ids, _ = (detector or self._detector).detectMarkers(grey)
        if ids is None:
            return None
        for c, i in zip(corners, ids.ravel()):
            if int(i) == self.marker_id:
                return c.reshape(4, 2).astype(np.float64) + [x0, y0]
        return None

    def find_corners(self, image: np.ndarray) -> np.ndarray | None:
        """Sub-pixel corners (4, 2) of the marker in the image, or None."""
        grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        h, w = grey.shape[:2]
        corners = None
        if self.use_roi and self._last_box is not None:
            x0, y0, x1, y1 = self._last_box
            corners = self._find(np.ascontiguousarray(grey[y0:y1, x0:x1]), x0, y0)
            if corners is not None:
                self.roi_detections += 1
        if corners is None:
            # whole image without refinement, then the sub-pixel pass on a window around the find
            self.full_searches += 1
            half = None
            for scale, detector in self._searches:
                if scale == "half":
                    half = cv2.pyrDown(grey) if half is None else half
                    rough = self._find(half, detector=detector)
                    rough = None if rough is None else 2.0 * rough + 0.5
                else:
                    rough = self._find(grey, detector=detector)
                if rough is None:
                    continue
                x0, y0, x1, y1 = self._box(rough, w, h)
                corners = self._find(np.ascontiguousarray(grey[y0:y1, x0:x1]), x0, y0)
                if corners is not None:
                    break
            if corners is None:
                self._last_box = None
                return None
        self._last_box = self._box(corners, w, h)
        return corners

    @staticmethod
    def _box(corners: np.ndarray, w: int, h: int) -> tuple[int, int, int, int]:
        size = float(np.max(np.ptp(corners, axis=0)))
        pad = max(24.0, 1.0 * size)
        return (max(0, int(corners[:, 0].min() - pad)), max(0, int(corners[:, 1].min() - pad)),
                min(w, int(corners[:, 0].max() + pad) + 1), min(h, int(corners[:, 1].max() + pad) + 1))

    def measure(self, corners_px: np.ndarray, t_s: float = math.nan) -> MarkerDetection:
        """Both measurements (paths a and b) from the marker's image corners."""
        corners_px = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
        norm = cv2.undistortPoints(corners_px.reshape(-1, 1, 2), self.K, self.dist,
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)).reshape(4, 2)
        tan_xy = diagonal_intersection(norm)
        rvec, tvec, err = self._pose(corners_px)
        r_ca, _ = cv2.Rodrigues(rvec)
        t = tvec.reshape(3)
        return MarkerDetection(t_s=float(t_s), corners_px=corners_px, corners_norm=norm, tan_xy=tan_xy,
                               marker_centre_C_m=t, rotation_CA=r_ca, payload_com_C_m=t + r_ca @ self.com_in_marker_m,
                               reprojection_px=err)

    def _pose(self, corners_px: np.ndarray):
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(self.object_points, corners_px.reshape(-1, 1, 2), self.K, self.dist,
                                                    flags=cv2.SOLVEPNP_IPPE_SQUARE)
        errs = np.asarray(errs, dtype=float).ravel() if errs is not None else np.zeros(n)
        best = int(np.argmin(errs[:n]))
        if n > 1:
            # near-ambiguous planar pose: prefer the face normal that looks back at the lens
            ok = [i for i in range(n) if errs[i] < errs[best] + 1.0]
            def facing(i):
                r, _ = cv2.Rodrigues(rvecs[i])
                t = tvecs[i].reshape(3)
                return float(r[:, 2] @ (-t / np.linalg.norm(t)))
            best = max(ok, key=facing)
        return rvecs[best], tvecs[best], float(errs[best])

    def detect(self, image: np.ndarray, t_s: float = math.nan) -> MarkerDetection | None:
        """Detect the marker in ``image`` (taken at ``t_s``); None if it is not seen."""
        self.frames += 1
        corners = self.find_corners(image)
        if corners is None:
            return None
        self.detections += 1
        return self.measure(corners, t_s)
