"""Lens distortion: the Brown-Conrady kernels, calibration files, the
distorting lens in the ideal / camera / image sensing modes."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from vsasfm.core import kernels as K
from vsasfm.errors import ConfigError
from vsasfm.sim.config import load
from vsasfm.vision.calibration import CALIBRATION_DIR, load_calibration

HAS_CV2 = importlib.util.find_spec("cv2") is not None
needs_cv2 = pytest.mark.skipif(not HAS_CV2, reason="opencv-python-headless not installed")
WIDE = (-0.28, 0.09, 0.0008, -0.0005, 0.0)  # configs/calibration/wide_lens.*
LENSES = [WIDE, (0.25, -0.1, 0.0, 0.0, 0.02), (-0.35, 0.15, -0.002, 0.001, -0.03),
          (0.0, 0.0, 0.003, -0.004, 0.0)]


def _image_points(n: int = 3000, seed: int = 0) -> np.ndarray:
    """Normalized points over the 640x480, 600 px image (and a bit beyond)."""
    rng = np.random.default_rng(seed)
    return rng.uniform([-0.6, -0.45], [0.6, 0.45], (n, 2))


def _distort(s: np.ndarray, dc) -> np.ndarray:
    out = np.empty_like(s)
    K.distort_points_into(np.ascontiguousarray(s), np.asarray(dc, dtype=np.float64), out)
    return out


def _undistort(sd: np.ndarray, dc) -> tuple[np.ndarray, int]:
    out = np.empty_like(sd)
    bad = K.undistort_points_into(np.ascontiguousarray(sd), np.asarray(dc, dtype=np.float64),
                                  out)
    return out, int(bad)


# ----------------------------------------------------------------------------- kernels
@pytest.mark.parametrize("dc", LENSES)
def test_distort_then_undistort_round_trip(dc) -> None:
    s = _image_points()
    back, bad = _undistort(_distort(s, dc), dc)
    assert bad == 0
    assert np.abs(back - s).max() < 1e-6  # the bar
    assert np.abs(back - s).max() < 1e-12  # Newton to convergence


def test_distortion_oracle_formula() -> None:
    """The kernel against the textbook plumb_bob formula (a readable oracle)."""
    k1, k2, p1, p2, k3 = WIDE
    s = _image_points(200)
    x, y = s[:, 0], s[:, 1]
    r2 = x * x + y * y
    rad = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    ref = np.column_stack([x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x),
                           y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y])
    assert np.abs(_distort(s, WIDE) - ref).max() < 1e-15


@pytest.mark.parametrize("dc", LENSES)
def test_distortion_jacobian_finite_differences(dc) -> None:
    from numba import njit

    @njit
    def jac(x, y, d):
        return K.distort_jacobian_pt(x, y, d)

    dca = np.asarray(dc, dtype=np.float64)
    h = 1e-6
    for x, y in _image_points(50, 1):
        a, b, c, d = jac(x, y, dca)
        fx = (_distort(np.array([[x + h, y]]), dc) - _distort(np.array([[x - h, y]]), dc)) / (2 * h)
        fy = (_distort(np.array([[x, y + h]]), dc) - _distort(np.array([[x, y - h]]), dc)) / (2 * h)
        assert np.allclose([a, c], fx[0], atol=1e-8)
        assert np.allclose([b, d], fy[0], atol=1e-8)


@needs_cv2
@pytest.mark.parametrize("dc", LENSES)
def test_kernels_agree_with_opencv(dc) -> None:
    import cv2

    s = _image_points(2000, 2)
    dca = np.asarray(dc, dtype=np.float64)
    P = np.column_stack([s, np.ones(len(s))])
    proj, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), np.eye(3), dca)
    sd = _distort(s, dc)
    assert np.abs(proj.reshape(-1, 2) - sd).max() < 1e-14
    from vsasfm.vision.calibration import undistort_pixels
    from vsasfm.vision.intrinsics import CameraIntrinsics

    Ki = CameraIntrinsics()
    ref = undistort_pixels(Ki.normalized_to_pixel(sd), Ki, dca)  # cv2.undistortPoints
    mine, _ = _undistort(sd, dc)
    assert np.abs(ref - mine).max() < 1e-10
    # OpenCV's default (5 fixed-point iterations) is visibly worse: why the criteria are set
    crude = cv2.undistortPoints(Ki.normalized_to_pixel(sd).reshape(-1, 1, 2), Ki.K, dca)
    if np.any(dca[:2] != 0.0):
        assert np.abs(crude.reshape(-1, 2) - mine).max() > 1e-9


def test_undistort_reports_points_past_the_fold() -> None:
    # k1 = -0.5: r_d = r (1 - 0.5 r^2) peaks at r = 0.816 (r_d = 0.544); beyond, no inverse
    dc = (-0.5, 0.0, 0.0, 0.0, 0.0)
    out, bad = _undistort(np.array([[0.6, 0.0], [0.3, 0.0]]), dc)
    assert bad == 1 and np.isnan(out[0]).all() and np.isfinite(out[1]).all()
    mask = np.zeros(2, dtype=np.bool_)
    n = K.lens_outside_image_mask(np.array([[0.9, 0.0], [0.1, 0.0]]), np.array(dc), 319.5,
                                  239.5, 600.0, 600.0, 0.0, 640.0, 480.0, mask)
    assert n == 1 and mask.tolist() == [True, False]  # past the fold counts as outside


# ----------------------------------------------------------------------------- files
@needs_cv2
@pytest.mark.parametrize("name", ["wide_lens.yaml", "wide_lens.xml", "wide_lens_ros.yaml"])
def test_shipped_calibrations_parse(name) -> None:
    cal = load_calibration(CALIBRATION_DIR / name)
    assert cal.dist == WIDE
    assert abs(cal.dist[0]) >= 0.2
    Ki = cal.intrinsics
    assert (Ki.width, Ki.height, Ki.px, Ki.py, Ki.u0, Ki.v0) == (640, 480, 600, 600, 319.5, 239.5)
    assert cal.format == ("ros" if "ros" in name else "opencv")
    assert load_calibration(f"package:{name}") == load_calibration(CALIBRATION_DIR / name)


ROS = """image_width: 800
image_height: 600
camera_name: cam
camera_matrix:
  rows: 3
  cols: 3
  data: [700.0, 0.0, 401.0, 0.0, 705.0, 299.0, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.21, 0.04, 0.001, 0.0, 0.002]
"""


def test_ros_camera_info_fields(tmp_path) -> None:
    p = tmp_path / "cam.yaml"
    p.write_text(ROS)
    cal = load_calibration(p)
    assert cal.intrinsics.width == 800 and cal.intrinsics.py == 705.0
    assert cal.intrinsics.u0 == 401.0 and cal.dist == (-0.21, 0.04, 0.001, 0.0, 0.002)


@pytest.mark.parametrize("edit, field", [
    (lambda t: t.replace("image_width: 800\n", ""), "image_width"),
    (lambda t: t.replace("distortion_model: plumb_bob", "distortion_model: equidistant"),
     "distortion_model"),
    (lambda t: t.replace("[700.0, 0.0, 401.0", "[700.0, 1.5, 401.0"), "camera_matrix"),
    (lambda t: t.replace("data: [-0.21, 0.04, 0.001, 0.0, 0.002]", "data: [-0.21, 0.04, 1]"),
     "distortion_coefficients"),
    (lambda t: t.split("distortion_coefficients:")[0], "distortion_coefficients"),
    (lambda t: t.replace("image_height: 600", "image_height: -4"), "image_height"),
    (lambda t: t.replace("data: [700.0, 0.0, 401.0, 0.0, 705.0, 299.0, 0.0, 0.0, 1.0]",
                         "data: [700.0, 0.0, 401.0]"), "camera_matrix"),
])
def test_bad_or_missing_ros_fields_are_named(tmp_path, edit, field) -> None:
    p = tmp_path / "cam.yaml"
    p.write_text(edit(ROS))
    with pytest.raises(ConfigError, match=rf"sensing\.calibration: .*cam\.yaml: {field}"):
        load_calibration(p)


@needs_cv2
@pytest.mark.parametrize("ext", ["yaml", "xml"])
@pytest.mark.parametrize("drop", ["camera_matrix", "distortion_coefficients", "image_width"])
def test_bad_or_missing_opencv_fields_are_named(tmp_path, ext, drop) -> None:
    import cv2

    p = tmp_path / f"cam.{ext}"
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
    vals = {"image_width": 640, "image_height": 480,
            "camera_matrix": np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
            "distortion_coefficients": np.array([[-0.3, 0.1, 0, 0, 0]])}
    for k, v in vals.items():
        if k != drop:
            fs.write(k, v)
    fs.release()
    with pytest.raises(ConfigError, match=rf"cam\.{ext}: {drop}: missing"):
        load_calibration(p)


@needs_cv2
def test_opencv_eight_coefficients_only_with_zeros(tmp_path) -> None:
    import cv2

    def write(d):
        p = tmp_path / "c.yaml"
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", 640)
        fs.write("image_height", 480)
        fs.write("camera_matrix", np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]))
        fs.write("distortion_coefficients", np.array([d], dtype=np.float64))
        fs.release()
        return p

    assert load_calibration(write([-0.3, 0.1, 0, 0])).dist == (-0.3, 0.1, 0.0, 0.0, 0.0)
    assert load_calibration(write([-0.3, 0.1, 0, 0, 0.01, 0, 0, 0])).dist[4] == 0.01
    with pytest.raises(ConfigError, match="distortion_coefficients: 8 values"):
        load_calibration(write([-0.3, 0.1, 0, 0, 0.01, 0.2, 0, 0]))


def test_missing_file_is_named(tmp_path) -> None:
    with pytest.raises(ConfigError, match="sensing.calibration: no such file"):
        load_calibration(tmp_path / "nope.yaml")


# ----------------------------------------------------------------------------- config
@needs_cv2
def test_config_keys_and_relative_path(tmp_path) -> None:
    (tmp_path / "cam.yaml").write_text(ROS.replace("image_width: 800", "image_width: 640")
                                       .replace("image_height: 600", "image_height: 480"))
    (tmp_path / "run.toml").write_text('[sensing]\ncalibration = "cam.yaml"\nundistort = false\n')
    cfg = load(tmp_path / "run.toml", profile="paper")
    assert cfg["sensing"]["calibration"] == str((tmp_path / "cam.yaml").resolve())
    assert cfg["sensing"]["undistort"] is False
    from vsasfm.sim.scene import intrinsics_of, lens_of

    assert intrinsics_of(cfg).px == 700.0
    dc, und = lens_of(cfg)
    assert und is False and dc[0] == -0.21
    with pytest.raises(ConfigError, match="sensing.undistort: expected true or false"):
        load(overrides=["sensing.undistort=1"], profile="paper")
    with pytest.raises(ConfigError, match="sensing.undistort: goes with sensing.calibration"):
        load(overrides=["sensing.undistort=false"], profile="paper")
    bad = load(tmp_path / "run.toml", ["sensing.px=650"], profile="paper")
    with pytest.raises(ConfigError, match="sensing.px: 650.0 disagrees with 700.0"):
        intrinsics_of(bad)
    assert lens_of(load(profile="paper")) is None


def test_cli_bad_calibration_exits_2(tmp_path, capsys) -> None:
    from vsasfm.cli import main

    p = tmp_path / "cam.yaml"
    p.write_text(ROS.replace("distortion_model: plumb_bob", "distortion_model: fisheye"))
    rc = main(["run", str(Path(__file__).parents[1] / "src/vsasfm/configs/default.toml"),
               "--set", f"sensing.calibration='{p}'", "--set", "run.duration_s=0.01",
               "--out", str(tmp_path / "o")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "distortion_model" in err and "plumb_bob" in err
    assert not (tmp_path / "o").exists()  # nothing half-written


# ----------------------------------------------------------------------------- sensing
def _run(mode: str, over: list[str], engine: str = "fast", dur: float = 2.0):
    from vsasfm.sim.simulator import simulate

    return simulate(load(Path(__file__).parents[1] / "src/vsasfm/configs/default.toml",
                         [f"sensing.mode={mode}", f"run.engine={engine}",
                          f"run.duration_s={dur}"] + over, profile="paper"))


WIDE_KEY = "sensing.calibration=package:wide_lens.yaml"


@needs_cv2
@pytest.mark.parametrize("mode", ["camera", "ideal"])
def test_lens_fused_equals_stepped(mode) -> None:
    for over in ([WIDE_KEY], [WIDE_KEY, "sensing.undistort=false"]):
        a = _run(mode, over, "fast", 1.0).trace
        b = _run(mode, over, "reference", 1.0).trace
        assert max(np.nanmax(np.abs(a[c] - b[c])) for c in a) < 1e-12


@needs_cv2
def test_zero_distortion_calibration_is_the_pinhole_run(tmp_path) -> None:
    p = tmp_path / "zero.yaml"
    p.write_text(ROS.replace("image_width: 800", "image_width: 640")
                 .replace("image_height: 600", "image_height: 480")
                 .replace("700.0, 0.0, 401.0, 0.0, 705.0, 299.0",
                          "600.0, 0.0, 319.5, 0.0, 600.0, 239.5")
                 .replace("[-0.21, 0.04, 0.001, 0.0, 0.002]", "[0.0, 0.0, 0.0, 0.0, 0.0]"))
    a = _run("camera", [f"sensing.calibration='{p}'"], dur=1.0).trace
    b = _run("camera", [], dur=1.0).trace
    assert all(np.array_equal(a[c], b[c], equal_nan=True) for c in a)


@needs_cv2
def test_camera_lens_corrected_matches_pinhole_uncorrected_drifts() -> None:
    base = _run("camera", [], dur=4.0).trace
    on = _run("camera", [WIDE_KEY], dur=4.0).trace
    off = _run("camera", [WIDE_KEY, "sensing.undistort=false"], dur=4.0).trace
    d_on = np.abs(on["nu"] - base["nu"]).max()
    d_off = np.abs(off["nu"] - base["nu"]).max()
    assert d_on < 1e-3  # noise drawn in the distorted image: same stream, ~1e-4 apart
    assert d_off > 10 * d_on
    # the measured features of the corrected run are the pinhole ones (+ noise)
    assert np.abs(on["xm0"] - base["xm0"]).max() < 1e-3


@needs_cv2
def test_out_of_image_uses_the_distorted_pixels() -> None:
    from vsasfm.sim.engines.setup import FeatureChecks
    from vsasfm.sim.scene import build_scene

    cfg = load(overrides=[WIDE_KEY], profile="paper")
    chk = FeatureChecks(cfg, build_scene(cfg))
    # (0.56, 0): pinhole pixel 655.5 (outside); distorted: 0.56 (1 - 0.28 * 0.31 + ...) ~ 0.52
    s = np.array([[0.56, 0.0], [0.0, 0.0]])
    assert chk.outside(s) == []
    chk0 = FeatureChecks(load(profile="paper"), build_scene(load(profile="paper")))
    assert chk0.outside(s) == [0]


# ----------------------------------------------------------------------------- images
def _vision_ok() -> bool:
    if importlib.util.find_spec("mujoco") is None or not HAS_CV2:
        return False
    from vsasfm.vision.backend import choose_backend

    try:
        choose_backend()
    except Exception:
        return False
    return True


needs_render = pytest.mark.skipif(not _vision_ok(), reason="no vision extra / GL backend")


@needs_render
def test_distorted_render_puts_the_dots_where_the_lens_does() -> None:
    from vsasfm.geometry import pose
    from vsasfm.vision.intrinsics import CameraIntrinsics
    from vsasfm.vision.render import TargetRenderer
    from vsasfm.vision.tracker import DotTracker

    Ki = CameraIntrinsics()
    wMo = pose(np.eye(3), [0.0, 0.0, 0.5])
    wMc = pose(np.eye(3), [0.03, 0.01, 0.08])  # dots towards the corners
    with TargetRenderer(Ki, wMo, distortion=WIDE) as r:
        assert r.render_intrinsics.width > Ki.width  # a barrel lens sees more
        img = r.render(wMc)
        assert img.shape == (480, 640)
        s = Ki.pixel_to_normalized(r.project_centers(wMc))
        want = Ki.normalized_to_pixel(_distort(s, WIDE))
    uv = DotTracker(4).initialize(img, want)
    # the centroid of a distorted disk is not the distorted centre: a fraction of a pixel
    assert np.abs(uv - want).max() < 0.6
    pin = Ki.normalized_to_pixel(s)
    assert np.abs(pin - want).max() > 10  # the lens moved them a lot


@pytest.mark.slow
@needs_render
def test_image_sensing_through_the_lens() -> None:
    base = _run("image", ["sensing.noise_px=0"], dur=1.0)
    on = _run("image", [WIDE_KEY], dur=1.0)
    off = _run("image", [WIDE_KEY, "sensing.undistort=false"], dur=1.0)
    assert on.summary["end_reason"] == "completed"
    assert on.summary["centroid_err_mean_px"] < 0.3
    assert off.summary["centroid_err_mean_px"] > 2.0
    assert np.abs(on.trace["nu"] - base.trace["nu"]).max() < 2e-3


@needs_render
def test_opencv_undistorts_the_distorted_render_back_to_the_pinhole_render() -> None:
    """The renderer's lens against OpenCV's independent inverse (initUndistortRectifyMap)."""
    import cv2

    from vsasfm.geometry import pose
    from vsasfm.vision.intrinsics import CameraIntrinsics
    from vsasfm.vision.render import TargetRenderer

    Ki = CameraIntrinsics()
    wMo = pose(np.eye(3), [0.0, 0.0, 0.5])
    wMc = pose(np.eye(3), [0.02, 0.01, 0.02])
    with TargetRenderer(Ki, wMo) as r0, TargetRenderer(Ki, wMo, distortion=WIDE) as r1:
        pin = r0.render(wMc).astype(np.float64)
        dist = r1.render(wMc)
    m1, m2 = cv2.initUndistortRectifyMap(Ki.K, np.array(WIDE), None, Ki.K, (640, 480),
                                         cv2.CV_32FC1)
    back = cv2.remap(dist, m1, m2, cv2.INTER_LINEAR).astype(np.float64)
    inner = (slice(40, 440), slice(40, 600))
    diff = np.abs(back[inner] - pin[inner])
    assert diff.mean() < 0.5  # grey levels (0.16 measured; the wrong lens sign: 6)
    assert np.abs(dist.astype(np.float64)[inner] - pin[inner]).mean() > 3 * diff.mean()
