"""Camera calibration files: pinhole intrinsics + Brown-Conrady lens distortion.

Two formats are read, the ones calibration tools write:

- **OpenCV** ``FileStorage`` YAML or XML (``cv::calibrateCamera`` samples, ``camera_calibration``
  of OpenCV's tutorials), read with :class:`cv2.FileStorage`: ``image_width``,
  ``image_height``, ``camera_matrix`` (3x3 ``opencv-matrix``) and
  ``distortion_coefficients`` (1x5 / 5x1, or 4 values: ``k3 = 0``);
- **ROS** ``camera_info`` YAML (``camera_calibration_parsers``, written by the ROS camera
  calibrator), read with PyYAML: ``image_width``, ``image_height``,
  ``camera_matrix: {rows: 3, cols: 3, data: [...]}``, ``distortion_model: plumb_bob`` and
  ``distortion_coefficients: {rows: 1, cols: 5, data: [k1, k2, p1, p2, k3]}``; or a
  ``sensor_msgs/CameraInfo`` message as ``ros2 topic echo --once`` prints it (``width``,
  ``height``, ``k``: 9 values, ``d``, ``distortion_model``).

The model is OpenCV's and ROS's ``plumb_bob`` (Brown-Conrady: radial ``k1, k2, k3``,
tangential ``p1, p2``) on normalized coordinates; its one implementation is
:func:`vsasfm.core.kernels.distort_pt` / :func:`~vsasfm.core.kernels.undistort_pt`. Skew and
the fisheye model and the rational terms ``k4..k6`` are not supported (a clear error says
so; ``rational_polynomial`` with ``k4 = k5 = k6 = 0`` is ``plumb_bob``). Every error is a
:class:`vsasfm.errors.ConfigError` naming the file and the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from .intrinsics import CameraIntrinsics, min_focal_px

__all__ = ["CALIBRATION_DIR", "UNDISTORT_CRITERIA", "Calibration", "calibration_path",
           "load_calibration", "undistort_pixels", "write_opencv_yaml"]

#: Folder of the calibration files shipped with vsasfm (``"package:NAME"``).
CALIBRATION_DIR = Path(__file__).resolve().parents[1] / "configs" / "calibration"
_PACKAGE = "package:"

_FIELDS = ("image_width", "image_height", "camera_matrix", "distortion_coefficients")
#: The largest calibration file read (a real one is a few hundred bytes).
MAX_FILE_BYTES = 1 << 20
#: The largest image side (px), as ``sensing.width`` / ``sensing.height``.
MAX_IMAGE_PX = 16_384


@dataclass(frozen=True)
class Calibration:
    """A calibrated camera: ``intrinsics`` and ``dist = (k1, k2, p1, p2, k3)``."""

    intrinsics: CameraIntrinsics
    dist: tuple[float, float, float, float, float]
    source: str = ""
    format: str = ""

    @property
    def distorts(self) -> bool:
        """Whether any coefficient is non-zero (a zero lens is the pinhole camera)."""
        return any(c != 0.0 for c in self.dist)

    @property
    def dist_array(self) -> np.ndarray:
        return np.array(self.dist, dtype=np.float64)


def _err(path: Path, field: str, what: str) -> ConfigError:
    return ConfigError(f"sensing.calibration: {path}: {field}: {what}")


def _camera_matrix(path: Path, M: Any) -> tuple[float, float, float, float]:
    try:
        A = np.asarray(M, dtype=np.float64)
    except (TypeError, ValueError):
        raise _err(path, "camera_matrix", f"expected 9 numbers, got {M!r}") from None
    if A.size != 9:
        raise _err(path, "camera_matrix", f"expected a 3x3 matrix (9 numbers), got "
                                          f"{A.size} values")
    A = A.reshape(3, 3)
    if not np.all(np.isfinite(A)):
        raise _err(path, "camera_matrix", "contains non-finite values")
    if A[0, 1] != 0.0:
        raise _err(path, "camera_matrix", f"skew {A[0, 1]} is not supported (allowed: "
                                          "[[fx, 0, cx], [0, fy, cy], [0, 0, 1]])")
    if A[1, 0] != 0.0 or A[2, 0] != 0.0 or A[2, 1] != 0.0 or A[2, 2] != 1.0:
        raise _err(path, "camera_matrix", "expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
    if not (A[0, 0] > 0.0 and A[1, 1] > 0.0):
        raise _err(path, "camera_matrix", f"focal lengths fx = {A[0, 0]}, fy = {A[1, 1]} "
                                          "must be positive")
    return float(A[0, 0]), float(A[1, 1]), float(A[0, 2]), float(A[1, 2])


def _dist(path: Path, D: Any) -> tuple[float, float, float, float, float]:
    try:
        d = np.asarray(D, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise _err(path, "distortion_coefficients", f"expected numbers, got {D!r}") from None
    if not np.all(np.isfinite(d)):
        raise _err(path, "distortion_coefficients", "contains non-finite values")
    if d.size not in (0, 4, 5, 8, 12, 14) or (d.size > 5 and np.any(d[5:] != 0.0)):
        raise _err(path, "distortion_coefficients",
                   f"{d.size} values {d.tolist()}; allowed: k1, k2, p1, p2[, k3] (4 or 5 "
                   "values; longer OpenCV vectors only with zeros past k3)")
    out = np.zeros(5)
    out[:min(d.size, 5)] = d[:5]
    return tuple(float(x) for x in out)  # type: ignore[return-value]


def _size(path: Path, name: str, v: Any) -> int:
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    if isinstance(v, bool) or not isinstance(v, int) or not 0 < v <= MAX_IMAGE_PX:
        raise _err(path, name, f"{v!r} (allowed: an integer from 1 to {MAX_IMAGE_PX} px, as "
                               f"sensing.width / sensing.height)")
    return v


def _read_opencv(path: Path) -> dict[str, Any]:
    """The fields of an OpenCV FileStorage file; OpenCV's own errors (a truncated XML, a
    YAML syntax error: ``cv2.error``, or the ``SystemError`` its binding raises) become one
    :class:`ConfigError` line naming the file."""
    import cv2

    try:
        return _read_opencv_fields(path)
    except (cv2.error, SystemError) as exc:
        cause = exc.__cause__ or exc.__context__  # the binding's SystemError wraps cv2.error
        lines = [ln.strip() for ln in str(cause or exc).splitlines() if ln.strip()]
        why = next((ln for ln in lines if "error:" in ln), lines[-1] if lines else "")
        why = why.split("error:", 1)[-1].strip() if "error:" in why else why
        raise ConfigError(f"sensing.calibration: {path}: not a readable OpenCV FileStorage "
                          f"file (OpenCV: {why[:160] or type(exc).__name__})") from None


def _read_opencv_fields(path: Path) -> dict[str, Any]:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise ConfigError(f"sensing.calibration: {path}: not a readable OpenCV "
                              "FileStorage file")
        out: dict[str, Any] = {}
        for name in _FIELDS:
            node = fs.getNode(name)
            if node.empty():
                continue
            if node.isInt() or node.isReal():
                out[name] = node.real()
                if node.isInt():
                    out[name] = int(node.real())
            else:
                m = node.mat()
                if m is None:
                    raise _err(path, name, "expected an opencv-matrix")
                out[name] = m
        return out
    finally:
        fs.release()


def _read_ros(path: Path, text: str) -> dict[str, Any]:
    import yaml

    try:  # a closing "---" (as `ros2 topic echo` ends a message) is an empty 2nd document
        docs = [d for d in yaml.safe_load_all(text) if d is not None]
    except yaml.YAMLError as exc:
        raise ConfigError(f"sensing.calibration: {path}: not valid YAML "
                          f"({str(exc).splitlines()[0]})") from None
    if len(docs) > 1:
        raise ConfigError(f"sensing.calibration: {path}: {len(docs)} YAML documents (allowed: "
                          "one camera_info mapping)")
    data = docs[0] if docs else None
    if not isinstance(data, dict):
        raise ConfigError(f"sensing.calibration: {path}: expected a ROS camera_info mapping "
                          f"({', '.join(_FIELDS)}, distortion_model)")
    model = data.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "radtan", "rational_polynomial"):
        raise _err(path, "distortion_model", f"{model!r} is not supported (allowed: "
                                             "'plumb_bob', or 'rational_polynomial' with "
                                             "k4 = k5 = k6 = 0)")
    # rational_polynomial (k1, k2, p1, p2, k3, k4, k5, k6) is plumb_bob when its rational
    # terms are 0, as the bag reader takes it; _dist refuses non-zero ones, naming them
    out: dict[str, Any] = {}
    if not set(_FIELDS) & set(data) and {"width", "height", "k", "d"} <= set(data):
        # a sensor_msgs/CameraInfo message as `ros2 topic echo --once` prints it: the same
        # calibration (k: the camera matrix row-major, d: the plumb_bob coefficients)
        return {"image_width": data["width"], "image_height": data["height"],
                "camera_matrix": data["k"], "distortion_coefficients": data["d"]}
    for name in _FIELDS:
        if name not in data:
            continue
        v = data[name]
        if name in ("camera_matrix", "distortion_coefficients"):
            if not isinstance(v, dict) or "data" not in v:
                raise _err(path, name, "expected a mapping {rows, cols, data: [...]}")
            v = v["data"]
        out[name] = v
    return out


def calibration_path(text: str | Path) -> Path:
    """The file of ``sensing.calibration``: ``"package:NAME"`` is ``CALIBRATION_DIR / NAME``,
    anything else a path (``~`` expanded)."""
    s = str(text)
    if s.startswith(_PACKAGE):
        return CALIBRATION_DIR / s[len(_PACKAGE):]
    return Path(s).expanduser()


def load_calibration(path: str | Path) -> Calibration:
    """The :class:`Calibration` of an OpenCV FileStorage (YAML / XML) or ROS camera_info
    (YAML) file; the format is recognized from the content (a ``%YAML`` directive,
    ``!!opencv-matrix`` tags or XML: OpenCV; otherwise ROS)."""
    p = calibration_path(path)
    if not p.is_file():
        raise ConfigError(f"sensing.calibration: no such file {str(p)!r} (allowed: an OpenCV "
                          "FileStorage YAML/XML or a ROS camera_info YAML file)")
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ConfigError(f"sensing.calibration: {p}: {size} bytes (allowed: at most "
                              f"{MAX_FILE_BYTES} bytes; a calibration file is a few hundred)")
        text = p.read_text(errors="replace")
    except OSError as exc:
        raise ConfigError(f"sensing.calibration: {p}: cannot read it ({exc})") from None
    head = text.lstrip()[:64]
    if head.startswith(("%YAML", "<")) or "opencv-matrix" in text:
        fmt, data = "opencv", _read_opencv(p)
    else:
        fmt, data = "ros", _read_ros(p, text)
    for name in _FIELDS:
        if name not in data:
            raise _err(p, name, f"missing (a {fmt} calibration needs {', '.join(_FIELDS)})")
    W = _size(p, "image_width", data["image_width"])
    H = _size(p, "image_height", data["image_height"])
    fx, fy, cx, cy = _camera_matrix(p, data["camera_matrix"])
    if not (0.0 <= cx <= W and 0.0 <= cy <= H):
        raise _err(p, "camera_matrix", f"principal point (cx, cy) = ({cx:g}, {cy:g}) px is "
                                       f"outside the {W}x{H} image (allowed: 0 <= cx <= "
                                       f"image_width, 0 <= cy <= image_height)")
    if not (fx >= min_focal_px(W, H) and fy >= min_focal_px(W, H)):
        raise _err(p, "camera_matrix", f"focal lengths fx = {fx:g}, fy = {fy:g} px (allowed: "
                                       f"at least {min_focal_px(W, H):g} px, 1/100 of the "
                                       "image size, a field of view under 178 deg; a focal "
                                       "length is in pixels, not mm)")
    if not (fx <= 1e3 * max(W, H) and fy <= 1e3 * max(W, H)):
        raise _err(p, "camera_matrix", f"focal lengths fx = {fx:g}, fy = {fy:g} px (allowed: "
                                       f"at most 1000 times the image size, "
                                       f"{1e3 * max(W, H):g} px)")
    dist = _dist(p, data["distortion_coefficients"])
    return Calibration(CameraIntrinsics(W, H, fx, fy, cx, cy), dist, str(p), fmt)


def write_opencv_yaml(path: str | Path, cal: Calibration) -> None:
    """Write ``cal`` as an OpenCV FileStorage YAML file (what :func:`load_calibration` reads
    back exactly: ``cv2.FileStorage`` writes doubles with 17 significant digits)."""
    import cv2

    K = cal.intrinsics
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("image_width", int(K.width))
        fs.write("image_height", int(K.height))
        fs.write("camera_matrix", K.K)
        fs.write("distortion_coefficients", cal.dist_array.reshape(1, 5))
    finally:
        fs.release()


#: ``cv2.undistortPoints`` to convergence (``COUNT | EPS``, 100, 1e-12): it then agrees with
#: :func:`vsasfm.core.kernels.undistort_pt` to ~1e-14 (its default, 5 fixed-point iterations,
#: leaves ~2e-5, 0.01 px, near the corners of a k1 = -0.28 lens)
UNDISTORT_CRITERIA = (3, 100, 1e-12)


def undistort_pixels(uv: Any, intrinsics: CameraIntrinsics, dc: Any) -> np.ndarray:
    """Normalized undistorted points ``(N, 2)`` of the distorted pixels ``uv`` (N, 2):
    OpenCV's ``cv2.undistortPoints`` iterated to convergence."""
    import cv2

    pts = np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 1, 2)
    out = cv2.undistortPoints(pts, intrinsics.K, np.asarray(dc, dtype=np.float64),
                              criteria=UNDISTORT_CRITERIA)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)
