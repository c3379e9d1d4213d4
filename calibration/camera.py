"""``slungload calibrate camera IMAGES... --pattern chessboard --size 9x6 --square-mm S --out DIR``.

Pinhole intrinsics and OpenCV distortion ``[k1, k2, p1, p2, k3]`` of the
downward camera from views of a chessboard: ``cv2.findChessboardCorners``,
``cv2.cornerSubPix``, ``cv2.calibrateCameraExtended`` (or of a ChArUco board,
``--pattern charuco --size SQUARESxSQUARES --marker-mm M``: ``cv2.aruco.CharucoDetector``,
views with at least 8 interpolated corners; partly visible boards count). Writes

* ``DIR/camera.toml``: the ``[camera]`` table of a camera file
  (``companion.vision.camera_model``), read by the detector and by the
  simulated camera alike, so the simulation can fly with a real camera's
  calibration;
* ``DIR/camera.json``: ``width_px``, ``height_px``, ``fx_px``, ``fy_px``,
  ``cx_px``, ``cy_px``, ``distortion`` ([k1, k2, p1, p2, k3]),
  ``rms_reprojection_px``, plus the views used and skipped, per-view errors
  and the standard deviations of the intrinsics;
* ``DIR/corners.png``: a mosaic of the views with their detected corners.

Refused (exit 2, one line naming the images, nothing written): unreadable
images or images of different sizes; fewer than ``--min-views`` views with the
whole pattern (the images without it are named); an RMS reprojection error
above ``--max-rms-px`` (the worst views are named); a degenerate set whose
focal length is not determined to ``--max-focal-std-pct`` (e.g. all views
parallel to the image plane).

The argument parser (``add_camera_parser``) is added to ``slungload
calibrate`` by ``calibration/cli.py``; OpenCV is imported when the command runs.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from companion.errors import SlungloadError

EXIT_BAD_INPUT = 2


class CameraCalibrationError(SlungloadError, ValueError):
    """A refused calibration (the message names the images)."""


def parse_size(text: str) -> tuple[int, int]:
    """``"9x6"`` -> (9, 6): inner corners per row and per column."""
    try:
        a, b = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise CameraCalibrationError(f"--size must be COLSxROWS of inner corners, e.g. 9x6, got {text!r}") from None
    if a < 2 or b < 2:
        raise CameraCalibrationError(f"--size needs at least 2x2 inner corners, got {text!r}")
    return a, b


def board_points(size: tuple[int, int], square_m: float) -> np.ndarray:
    """Object points of the inner corners, row by row, on z = 0 [m] (OpenCV's corner order)."""
    cols, rows = size
    g = np.zeros((rows * cols, 3), np.float32)
    g[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_m
    return g


@dataclass
class CameraCalibration:
    """Result of :func:`calibrate_views`."""

    width_px: int
    height_px: int
    matrix: np.ndarray
    distortion: np.ndarray
    rms_reprojection_px: float
    used: list[str]
    skipped: list[str]
    per_view_rms_px: list[float]
    std_intrinsics: np.ndarray
    corners: dict = field(default_factory=dict)       # name -> (N, 2) corners

    def as_dict(self) -> dict:
        k = self.matrix
        return {"width_px": self.width_px, "height_px": self.height_px,
                "fx_px": float(k[0, 0]), "fy_px": float(k[1, 1]), "cx_px": float(k[0, 2]), "cy_px": float(k[1, 2]),
                "distortion": [float(v) for v in self.distortion[:5]],
                "rms_reprojection_px": float(self.rms_reprojection_px),
                "views_used": list(self.used), "views_without_pattern": list(self.skipped),
                "per_view_rms_px": dict(zip(self.used, (float(v) for v in self.per_view_rms_px))),
                "std_fx_px": float(self.std_intrinsics[0]), "std_fy_px": float(self.std_intrinsics[1]),
                "std_cx_px": float(self.std_intrinsics[2]), "std_cy_px": float(self.std_intrinsics[3]),
                "horizontal_fov_deg": math.degrees(2 * math.atan(0.5 * self.width_px / float(k[0, 0])))}


def _names(names, limit: int = 6) -> str:
    names = list(names)
    s = ", ".join(names[:limit])
    return s + (f" and {len(names) - limit} more" if len(names) > limit else "")


def find_corners(grey: np.ndarray, size: tuple[int, int]) -> np.ndarray | None:
    """Chessboard inner corners refined to sub-pixel (``cornerSubPix``), or None if the pattern is not found whole."""
    import cv2

    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    ok, corners = cv2.findChessboardCorners(grey, size, flags=flags)
    if not ok or corners is None:
        return None
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    corners = cv2.cornerSubPix(grey, corners, (5, 5), (-1, -1), crit)
    return corners.reshape(-1, 2)


class ChessboardPattern:
    """A chessboard of ``size`` = (cols, rows) inner corners and ``square_m`` squares."""

    name = "chessboard"

    def __init__(self, size: tuple[int, int], square_m: float):
        self.size, self.square_m = size, square_m
        self._obj = board_points(size, square_m)

    def describe(self) -> str:
        return f"{self.size[0]}x{self.size[1]} chessboard"

    def find(self, grey: np.ndarray):
        """``(object points, image points)`` of a view, or None when the whole pattern is not found."""
        c = find_corners(grey, self.size)
        return None if c is None else (self._obj, c.astype(np.float32))

    def draw(self, bgr: np.ndarray, img_pts: np.ndarray) -> None:
        import cv2
        cv2.drawChessboardCorners(bgr, self.size, img_pts.reshape(-1, 1, 2).astype(np.float32), True)


class CharucoPattern:
    """A ChArUco board of ``size`` = (cols, rows) squares, ``square_m`` squares, ``marker_m`` markers of
    ``dictionary`` (``cv2.aruco.CharucoDetector``; a view needs ``min_corners`` interpolated corners)."""

    name = "charuco"

    def __init__(self, size: tuple[int, int], square_m: float, marker_m: float, dictionary: str = "DICT_4X4_50",
                 min_corners: int = 8):
        import cv2
        if not 0 < marker_m < square_m:
            raise CameraCalibrationError(f"--marker-mm must be > 0 and smaller than --square-mm, got "
                                         f"{marker_m * 1000:g} mm for {square_m * 1000:g} mm squares")
        d = getattr(cv2.aruco, dictionary, None)
        if not isinstance(d, int):
            raise CameraCalibrationError(f"--dictionary: not an OpenCV ArUco dictionary: {dictionary!r}")
        self.size, self.square_m = size, square_m
        self.board = cv2.aruco.CharucoBoard(size, square_m, marker_m, cv2.aruco.getPredefinedDictionary(d))
        self._det = cv2.aruco.CharucoDetector(self.board)
        self.min_corners = int(min_corners)

    def describe(self) -> str:
        return f"{self.size[0]}x{self.size[1]}-square ChArUco board"

    def find(self, grey: np.ndarray):
        corners, ids, _, _ = self._det.detectBoard(grey)
        if ids is None or len(ids) < self.min_corners:
            return None
        obj, img = self.board.matchImagePoints(corners, ids)
        return obj.reshape(-1, 3).astype(np.float32), img.reshape(-1, 2).astype(np.float32)

    def draw(self, bgr: np.ndarray, img_pts: np.ndarray) -> None:
        import cv2
        for p in img_pts.reshape(-1, 2):
            cv2.circle(bgr, (int(round(p[0])), int(round(p[1]))), 4, (0, 0, 255), 1, cv2.LINE_AA)


def calibrate_views(views: list[tuple[str, np.ndarray]], size: tuple[int, int], square_m: float, *,
                    min_views: int = 5, max_rms_px: float = 1.0, max_focal_std_pct: float = 2.0,
                    pattern=None) -> CameraCalibration:
    """Calibrate from ``(name, grey image)`` views; raises :class:`CameraCalibrationError` when refused.

    ``pattern``: a :class:`ChessboardPattern` (default, from ``size`` and ``square_m``) or :class:`CharucoPattern`.
    """
    import cv2

    pattern = pattern or ChessboardPattern(size, square_m)

    if not views:
        raise CameraCalibrationError("no images given")
    shapes = {v.shape[:2] for _, v in views}
    if len(shapes) > 1:
        first = views[0][1].shape[:2]
        odd = [n for n, v in views if v.shape[:2] != first]
        raise CameraCalibrationError(f"images differ in size ({views[0][0]} is {first[1]}x{first[0]}): {_names(odd)}")
    h, w = views[0][1].shape[:2]
    used, skipped, img_pts, obj, corners = [], [], [], [], {}
    for name, grey in views:
        found = pattern.find(grey)
        if found is None:
            skipped.append(name)
            continue
        used.append(name)
        obj.append(found[0])
        img_pts.append(found[1].reshape(-1, 1, 2))
        corners[name] = found[1]
    if len(used) < min_views:
        msg = (f"{len(used)} of {len(views)} images show the {pattern.describe()}, "
               f"--min-views is {min_views}")
        if skipped:
            msg += f"; no pattern found in: {_names(skipped)}"
        raise CameraCalibrationError(msg)
    rms, k, dist, _, _, std_int, _, per_view = cv2.calibrateCameraExtended(
        obj, img_pts, (w, h), None, None, flags=0,
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12))
    per_view = [float(v) for v in np.asarray(per_view).ravel()]
    std_int = np.asarray(std_int).ravel()
    if not (math.isfinite(rms) and rms <= max_rms_px):
        worst = [used[i] for i in np.argsort(per_view)[::-1][:3]]
        raise CameraCalibrationError(f"RMS reprojection error {rms:.3f} px exceeds --max-rms-px {max_rms_px:g}; "
                                     f"worst views: {_names(worst)}")
    fx_std_pct = 100.0 * max(std_int[0] / k[0, 0], std_int[1] / k[1, 1])
    if not (math.isfinite(fx_std_pct) and fx_std_pct <= max_focal_std_pct):
        raise CameraCalibrationError(f"degenerate views: the focal length is only known to {fx_std_pct:.1f} % "
                                     f"(> {max_focal_std_pct:g} %); tilt the board in more views "
                                     f"(used: {_names(used)})")
    return CameraCalibration(width_px=w, height_px=h, matrix=k, distortion=np.asarray(dist).ravel(),
                             rms_reprojection_px=float(rms), used=used, skipped=skipped, per_view_rms_px=per_view,
                             std_intrinsics=std_int, corners=corners)


def corners_mosaic(views: dict, result: CameraCalibration, pattern, max_views: int = 12) -> np.ndarray:
    """A BGR mosaic of up to ``max_views`` views with their detected corners drawn."""
    import cv2

    names = result.used[:max_views]
    n = len(names)
    cols = min(4, n)
    rows = int(math.ceil(n / cols))
    tw = 320
    th = int(round(tw * result.height_px / result.width_px))
    mosaic = np.zeros((rows * th, cols * tw, 3), np.uint8)
    for i, name in enumerate(names):
        img = cv2.cvtColor(views[name], cv2.COLOR_GRAY2BGR)
        pattern.draw(img, result.corners[name])
        img = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
        cv2.putText(img, Path(name).name[:40], (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1)
        r, c = divmod(i, cols)
        mosaic[r * th:(r + 1) * th, c * tw:(c + 1) * tw] = img
    return mosaic


# -- command --------------------------------------------------------------------------------------
def add_camera_parser(sub) -> argparse.ArgumentParser:
    """The ``camera`` sub-subcommand of ``slungload calibrate``."""
    c = sub.add_parser("camera", help="camera intrinsics and distortion from chessboard images (OpenCV)",
                       description="Pinhole intrinsics and distortion [k1, k2, p1, p2, k3] from views of a "
                                   "chessboard: findChessboardCorners + cornerSubPix + calibrateCamera. Writes "
                                   "DIR/camera.toml (read by the detector and the simulated camera), "
                                   "DIR/camera.json and DIR/corners.png. Refused sets exit 2, nothing written.")
    c.add_argument("images", nargs="+", metavar="IMAGE", help="calibration images (PNG, JPEG, ...)")
    c.add_argument("--pattern", choices=("chessboard", "charuco"), default="chessboard", help="calibration target")
    c.add_argument("--size", required=True, metavar="COLSxROWS",
                   help="chessboard: inner corners, e.g. 9x6; charuco: squares, e.g. 7x5")
    c.add_argument("--square-mm", type=float, required=True, metavar="S", help="square side [mm]")
    c.add_argument("--marker-mm", type=float, metavar="M", help="charuco: marker side [mm]")
    c.add_argument("--dictionary", default="DICT_4X4_50", help="charuco: ArUco dictionary (default %(default)s)")
    c.add_argument("--out", required=True, metavar="DIR", help="output directory")
    c.add_argument("--min-views", type=int, default=5, metavar="N",
                   help="refuse with fewer views showing the whole pattern (default 5)")
    c.add_argument("--max-rms-px", type=float, default=1.0, metavar="PX",
                   help="refuse an RMS reprojection error above this (default 1.0 px)")
    c.add_argument("--max-focal-std-pct", type=float, default=2.0, metavar="PCT",
                   help="refuse when the focal length's standard deviation exceeds this (default 2 %%)")
    return c


#: the largest calibration image taken (pixels of one image, and its longest side), read from the
#: file's header before anything is decoded; more is refused (a 60000 x 60000 PNG header, say)
MAX_IMAGE_PIXELS = 64_000_000
MAX_IMAGE_SIDE_PX = 16384
#: the most views one calibration takes
MAX_VIEWS = 500


def image_header_size(path) -> tuple[int, int] | None:
    """``(width, height)`` from a PNG, JPEG or BMP file's header (no decoding), None if not one of those."""
    import struct

    with open(path, "rb") as fh:
        head = fh.read(32)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
            w, h = struct.unpack(">II", head[16:24])
            return int(w), int(h)
        if head[:2] == b"BM" and len(head) >= 26:
            w, h = struct.unpack("<ii", head[18:26])
            return abs(int(w)), abs(int(h))
        if head[:2] == b"\xff\xd8":                     # JPEG: walk the markers to a start of frame
            fh.seek(2)
            for _ in range(1000):
                b = fh.read(2)
                if len(b) < 2 or b[0] != 0xFF:
                    return None
                marker = b[1]
                if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                    continue
                seg = fh.read(2)
                if len(seg) < 2:
                    return None
                length = struct.unpack(">H", seg)[0]
                if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                    sof = fh.read(5)
                    if len(sof) < 5:
                        return None
                    h, w = struct.unpack(">HH", sof[1:5])
                    return int(w), int(h)
                fh.seek(length - 2, 1)
    return None


def _check_image_size(p) -> str | None:
    """Why image ``p`` is refused before decoding (its header claims too many pixels), or None."""
    try:
        wh = image_header_size(p)
    except OSError:
        return None                 # unreadable: cv2 says so below
    if wh is None:
        return None
    w, h = wh
    if w > MAX_IMAGE_SIDE_PX or h > MAX_IMAGE_SIDE_PX or w * h > MAX_IMAGE_PIXELS:
        return f"{p}: {w}x{h} pixels (header), more than {MAX_IMAGE_SIDE_PX} per side or {MAX_IMAGE_PIXELS} in all"
    return None


def _read_images(paths) -> list[tuple[str, np.ndarray]]:
    import cv2

    if len(paths) > MAX_VIEWS:
        raise CameraCalibrationError(f"{len(paths)} images, at most {MAX_VIEWS}")
    for p in paths:
        big = _check_image_size(p) if Path(p).is_file() else None
        if big:
            raise CameraCalibrationError(f"image too large: {big}; refused before decoding")
    views, bad = [], []
    for p in paths:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE) if Path(p).is_file() else None
        if img is None:
            bad.append(str(p))
        else:
            views.append((str(p), img))
    if bad:
        raise CameraCalibrationError(f"cannot read image(s): {_names(bad)}")
    return views


def run(args: argparse.Namespace) -> int:
    """``slungload calibrate camera``: 0 written, 2 refused (one line, nothing written), 1 write failed."""
    import cv2

    from companion.flightlog import write_json
    from companion.vision.camera_model import CameraIntrinsics, intrinsics_toml

    try:
        size = parse_size(args.size)
        if not (args.square_mm > 0 and math.isfinite(args.square_mm)):
            raise CameraCalibrationError(f"--square-mm must be > 0, got {args.square_mm}")
        if not 3 <= args.min_views <= MAX_VIEWS:     # calibrateCamera needs views; 0 gave a cv2 traceback
            raise CameraCalibrationError(f"--min-views must be between 3 and {MAX_VIEWS}, got {args.min_views}")
        if args.pattern == "charuco":
            if args.marker_mm is None:
                raise CameraCalibrationError("--pattern charuco needs --marker-mm")
            pattern = CharucoPattern(size, args.square_mm / 1000.0, args.marker_mm / 1000.0, args.dictionary)
        else:
            pattern = ChessboardPattern(size, args.square_mm / 1000.0)
        views = _read_images(args.images)
        result = calibrate_views(views, size, args.square_mm / 1000.0, min_views=args.min_views,
                                 max_rms_px=args.max_rms_px, max_focal_std_pct=args.max_focal_std_pct,
                                 pattern=pattern)
    except CameraCalibrationError as exc:
        print(f"slungload calibrate camera: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    d = result.as_dict()
    intr = CameraIntrinsics(width_px=d["width_px"], height_px=d["height_px"], fx_px=d["fx_px"], fy_px=d["fy_px"],
                            cx_px=d["cx_px"], cy_px=d["cy_px"], distortion=tuple(d["distortion"]))
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        mosaic = corners_mosaic(dict(views), result, pattern)
        tmp = out / ".corners.png.tmp.png"
        if not cv2.imwrite(str(tmp), mosaic):
            raise OSError(f"cannot write {tmp}")
        comment = (f"slungload calibrate camera: {len(result.used)} views of a {pattern.describe()}, "
                   f"{args.square_mm:g} mm squares; RMS reprojection {result.rms_reprojection_px:.3f} px")
        text = intrinsics_toml(intr, result.rms_reprojection_px, comment)
        ttmp = out / ".camera.toml.tmp"
        ttmp.write_text(text)
        write_json(out / "camera.json", {**d, "pattern": args.pattern, "size": f"{size[0]}x{size[1]}",
                                         "square_mm": args.square_mm})
        ttmp.replace(out / "camera.toml")
        tmp.replace(out / "corners.png")
    except OSError as exc:
        print(f"slungload calibrate camera: error: {getattr(exc, 'filename', None) or out}: "
              f"{exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"camera {d['width_px']}x{d['height_px']}: fx {d['fx_px']:.2f} px, fy {d['fy_px']:.2f} px, "
          f"cx {d['cx_px']:.2f} px, cy {d['cy_px']:.2f} px, distortion "
          f"[{', '.join(f'{v:.4g}' for v in d['distortion'])}], RMS {d['rms_reprojection_px']:.3f} px "
          f"from {len(result.used)} views")
    if result.skipped:
        print(f"no pattern found in (skipped): {_names(result.skipped)}", file=sys.stderr)
    print(f"wrote {out / 'camera.toml'}, {out / 'camera.json'}, {out / 'corners.png'}", file=sys.stderr)
    return 0
