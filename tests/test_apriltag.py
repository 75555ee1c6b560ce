"""AprilTag targets: geometry, configuration, rendering, detection by id, refinement, loss.

Tolerances. Rendered corners are compared with the exact pinhole projections of the tag
corners. The line-fit refinement measures ~0.01 px (median) / < 0.1 px (max) on rendered
frames (``benchmarks/bench_vision.py --target apriltag``); the tests assert 0.2 px
(the spec's median) on every corner, which any half-pixel convention error (0.5 px), a
mirrored texture (a wrong id or no detection) or a corner-order error (tens of px) breaks.
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from vsasfm.sim.config import ConfigError, load, typed
from vsasfm.sim.scene import build_scene, square_points, target_points
from vsasfm.vision.tags import TAG36H11_COUNT, board_spacing, tag_centers, tag_corners

cv2 = pytest.importorskip("cv2")

W, H = 640, 480


def rot(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def camera_at(R: np.ndarray, dist: float, off=(0.0, 0.0)) -> np.ndarray:
    """wMc of a camera ``dist`` from the target origin along its optical axis (R's z)."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R[:, 2] * dist + np.array([off[0], off[1], 0.0])
    return T


# ----------------------------------------------------------------------------- geometry
def test_family_size_is_opencvs() -> None:
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    assert d.bytesList.shape[0] == TAG36H11_COUNT
    assert d.markerSize == 6  # 6 x 6 data cells: 8 x 8 with the black border


def test_one_quarter_metre_tag_is_the_papers_square_bit_for_bit() -> None:
    cfg = load(overrides=['scene.target="apriltag"'], profile="paper")
    P = target_points(typed(cfg).scene)
    assert np.array_equal(P, square_points(0.25))
    assert np.array_equal(build_scene(cfg).s_star, build_scene(load(profile="paper")).s_star)


def test_board_layout_and_point_order() -> None:
    ids = [7, 3, 11, 42, 5]
    size, gap = 0.1, 0.04
    P = tag_corners(ids, size, gap)
    assert P.shape == (20, 3) and np.all(P[:, 2] == 0.0)
    c = tag_centers(5, size, gap)  # 3 columns, 2 rows, row-major, centred
    np.testing.assert_allclose(c, [[-0.14, -0.07], [0.0, -0.07], [0.14, -0.07],
                                   [-0.14, 0.07], [0.0, 0.07]], atol=1e-15)
    for j in range(5):  # tag j: points 4j..4j+3, OpenCV's order TL, TR, BR, BL
        q = P[4 * j:4 * j + 4, :2] - c[j]
        np.testing.assert_allclose(q, 0.05 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]),
                                   atol=1e-15)
    assert board_spacing(0.2, 0.0) == 0.05 and board_spacing(0.2, 0.3) == 0.3


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize(("overrides", "key"), [
    (["scene.tag_ids=[587]"], "scene.tag_ids"),
    (["scene.tag_ids=[-1]"], "scene.tag_ids"),
    (["scene.tag_ids=[3, 4, 3]"], "scene.tag_ids"),
    (["scene.tag_ids=[]"], "scene.tag_ids"),
    (["scene.tag_ids=[1.5]"], "scene.tag_ids"),
    (["scene.tag_size_m=0"], "scene.tag_size_m"),
    (["scene.tag_size_m=-0.1"], "scene.tag_size_m"),
    (["scene.tag_spacing_m=-0.1"], "scene.tag_spacing_m"),
    (["scene.tag_ids=[1, 2]", "scene.tag_spacing_m=0.01"], "scene.tag_spacing_m"),
    (["scene.side_m=0.3"], "scene.side_m"),
])
def test_bad_apriltag_keys_name_the_key(overrides: list[str], key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as e:
        load(overrides=['scene.target="apriltag"', *overrides], profile="paper")
    assert "\n" not in str(e.value)


def test_tag_keys_go_with_the_apriltag_target_only() -> None:
    with pytest.raises(ConfigError, match=r"scene\.tag_ids: goes with scene.target='apriltag'"):
        load(overrides=["scene.tag_ids=[4]"], profile="paper")
    with pytest.raises(ConfigError, match=r"scene\.tag_size_m"):
        load(overrides=["scene.tag_size_m=0.2"], profile="paper")


def test_bad_tag_id_exits_2_in_the_cli(tmp_path, capsys) -> None:
    from vsasfm.cli import main

    rc = main(["paper", "--set", 'scene.target="apriltag"', "--set", "scene.tag_ids=[600]",
               "--out", str(tmp_path / "out")])
    assert rc == 2
    assert "scene.tag_ids" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- refinement
def _draw_quad(corners: np.ndarray, ss: int = 8, bg: float = 220.0, fg: float = 10.0):
    """Anti-aliased dark convex quadrilateral: each pixel's gray level by its area coverage,
    ``ss x ss`` point samples per pixel (pixel ``i`` covers ``[i - 1/2, i + 1/2]``)."""
    img = np.full((H, W), bg)
    x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 1
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 2
    off = (np.arange(ss) + 0.5) / ss - 0.5
    xs = (np.arange(x0, x1)[:, None] + off[None, :]).ravel()
    ys = (np.arange(y0, y1)[:, None] + off[None, :]).ravel()
    X, Y = np.meshgrid(xs, ys)
    inside = np.ones(X.shape, bool)
    x, y = corners[:, 0], corners[:, 1]
    sign = np.sign(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))  # orientation
    for i in range(4):
        (ax, ay), (bx, by) = corners[i], corners[(i + 1) % 4]
        inside &= ((bx - ax) * (Y - ay) - (by - ay) * (X - ax)) * sign >= 0
    cov = inside.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
    img[y0:y1, x0:x1] -= (bg - fg) * cov
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("angle", [0.0, 0.4, 1.9, -2.7])
def test_line_fit_refinement_is_subpixel_on_a_synthetic_quad(angle: float) -> None:
    from vsasfm.vision.apriltag import refine_tag_corners

    c = np.array([[-1, -1], [1, -1], [1.1, 0.9], [-0.9, 1.05]]) * 90.0
    R = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    truth = c @ R.T + [321.3, 238.7]
    img = _draw_quad(truth)
    rough = truth + np.random.default_rng(1).uniform(-0.8, 0.8, truth.shape)
    ref = refine_tag_corners(img, rough)
    err = np.linalg.norm(ref - truth, axis=1)
    assert err.max() < 0.05, err
    assert np.linalg.norm(rough - truth, axis=1).max() > 0.3  # it did move the corners


def test_refinement_rejects_a_tiny_tag() -> None:
    from vsasfm.vision.apriltag import refine_tag_corners

    truth = np.array([[300, 200], [305, 200], [305, 205], [300, 205]], float)
    with pytest.raises(ValueError, match="too small"):
        refine_tag_corners(_draw_quad(truth), truth)


# ----------------------------------------------------------------------------- rendered
def _backend_ok() -> bool:
    if importlib.util.find_spec("mujoco") is None:
        return False
    from vsasfm.vision.render import RenderBackendError, TargetRenderer

    try:
        TargetRenderer().close()
    except RenderBackendError:
        return False
    return True


needs_render = pytest.mark.skipif(not _backend_ok(), reason="no mujoco / offscreen GL")


def _tag_renderer(ids, size=0.25, spacing=0.0, tpc=32):
    from vsasfm.vision.apriltag import tag_textures
    from vsasfm.vision.render import TargetRenderer

    sp = board_spacing(size, spacing)
    return TargetRenderer(points_o=tag_corners(ids, size, sp),
                          patches=tag_textures(ids, size, sp, tpc))


POSES = [  # (rotation about the optical axis, tilt y, tilt x, distance): > 90 deg included
    (0.0, 0.0, 0.0, 0.5), (math.radians(110), 0.2, -0.1, 0.6), (math.pi, 0.0, 0.3, 0.55),
    (math.radians(-135), -0.3, 0.2, 0.65), (math.radians(60), 0.35, 0.0, 0.7),
]


@needs_render
def test_rendered_tag_corners_by_id_and_corner_index_at_several_poses() -> None:
    from vsasfm.vision.apriltag import TagTracker

    with _tag_renderer([0]) as r:
        for rz, ry, rx, dist in POSES:
            wMc = camera_at(rot("z", rz) @ rot("y", ry) @ rot("x", rx), dist)
            img = r.render(wMc)
            uv = TagTracker([0]).initialize(img)
            exact = r.project_centers(wMc)
            err = np.linalg.norm(uv - exact, axis=1)
            assert err.max() < 0.2, (rz, err)
        # rotated by 180 deg about the optical axis: point 0 (the marker's top-left) is now
        # at the bottom-right of the image -- the order follows the id's corners, not the
        # image's geometry
        wMc = camera_at(rot("z", math.pi), 0.5)
        uv = TagTracker([0]).initialize(r.render(wMc))
        assert uv[0, 0] > 320 and uv[0, 1] > 240
        assert uv[2, 0] < 320 and uv[2, 1] < 240


@needs_render
def test_rendered_board_of_several_tags() -> None:
    from vsasfm.vision.apriltag import TagTracker

    ids = [7, 3, 11, 42, 5]
    with _tag_renderer(ids, size=0.08) as r:
        wMc = camera_at(rot("z", 2.0) @ rot("y", 0.25), 0.6)
        uv = TagTracker(ids).initialize(r.render(wMc))
        assert uv.shape == (20, 2)
        err = np.linalg.norm(uv - r.project_centers(wMc), axis=1)
        assert err.max() < 0.2, err
        # a tracker for other ids of the board sees only those, in its own order
        tr = TagTracker([42, 7])
        uv2 = tr.initialize(r.render(wMc))
        np.testing.assert_allclose(uv2, np.vstack([uv[12:16], uv[0:4]]), atol=1e-9)


@needs_render
def test_tracking_uses_the_predicted_crop_and_falls_back_to_the_full_frame() -> None:
    from vsasfm.vision.apriltag import TagLostError, TagTracker

    with _tag_renderer([0]) as r:
        tr = TagTracker([0])
        poses = [camera_at(rot("z", 0.02 * k), 0.55, (0.002 * k, 0.0)) for k in range(6)]
        tr.initialize(r.render(poses[0]))
        for T in poses[1:]:
            uv = tr.track(r.render(T))
            assert np.linalg.norm(uv - r.project_centers(T), axis=1).max() < 0.2
        assert tr.full_frame_searches == 0 and tr.frame == 5
        jump = camera_at(rot("z", 0.1), 0.55, (0.14, 0.0))  # ~150 px: out of the crop
        uv = tr.track(r.render(jump))
        assert tr.full_frame_searches == 1
        assert np.linalg.norm(uv - r.project_centers(jump), axis=1).max() < 0.2
        blank = np.full((H, W), 200, np.uint8)
        with pytest.raises(TagLostError, match=r"tag 0 \(points 0-3\) lost at frame 7: not "
                                               r"detected"):
            tr.track(blank)
        assert tr.frame == 6  # the state stays at the last good frame


def test_tag_tracker_rejects_bad_ids() -> None:
    from vsasfm.vision.apriltag import TagTracker

    with pytest.raises(ValueError, match="36h11"):
        TagTracker([587])
    with pytest.raises(ValueError, match="distinct"):
        TagTracker([1, 1])


# ----------------------------------------------------------------------------- closed loop
def _img_cfg(dur: float, *extra: str) -> dict:
    return load(overrides=['scene.target="apriltag"', 'sensing.mode="image"', 'run.case="case0"',
                           f"run.duration_s={dur}", *extra], profile="paper")


@needs_render
def test_closed_loop_on_tag_corners_matches_the_dots_geometry() -> None:
    from vsasfm.sim.simulator import simulate

    r = simulate(_img_cfg(1.0))
    s = r.summary
    assert s["end_reason"] == "completed" and s["frames"] == 31
    assert s["corner_err_median_px"] < 0.2 and s["centroid_err_max_px"] < 1.0
    assert s["full_frame_searches"] == 0
    assert np.all(np.isfinite(r.trace["nu"]))


@needs_render
def test_lost_tag_ends_the_run_with_feature_lost(monkeypatch) -> None:
    from vsasfm.sim.simulator import simulate
    from vsasfm.vision import render

    orig = render.TargetRenderer.render
    calls = {"n": 0}

    def occluding(self, wMc):  # type: ignore[no-untyped-def]
        img = orig(self, wMc)
        calls["n"] += 1
        if calls["n"] > 6:  # from frame 6 on, the tag is covered
            img[100:380, 150:500] = 200
        return img

    monkeypatch.setattr(render.TargetRenderer, "render", occluding)
    r = simulate(_img_cfg(1.0))
    assert r.summary["end_reason"] == "feature_lost"
    assert "frame 6" in r.summary["end_detail"] and "tag 0" in r.summary["end_detail"]
    assert 150 < r.summary["n_ticks"] < 250  # frame 6 is captured at tick 200
    assert np.all(np.isfinite(r.trace["nu"]))


@needs_render
def test_no_tag_in_the_first_image_is_a_sensing_error(monkeypatch) -> None:
    from vsasfm.sim.simulator import SensingError, simulate
    from vsasfm.vision import render

    monkeypatch.setattr(render.TargetRenderer, "render",
                        lambda self, wMc: np.full((H, W), 200, dtype=np.uint8))
    with pytest.raises(SensingError, match=r"first frame.*tag 0.*; the shortest tag side "
                                           r"there is [0-9.]+ px, [0-9.]+ px per cell "
                                           r"\(allowed: scene\.tag_size_m"):
        simulate(_img_cfg(0.3))


def test_resolved_tag_config_round_trips_through_toml() -> None:
    import tomllib

    from vsasfm.sim.config import defaults, merge, to_toml

    cfg = load(overrides=['scene.target="apriltag"', "scene.tag_ids=[9, 2, 30]",
                          "scene.tag_size_m=0.08", "scene.tag_spacing_m=0.03"], profile="paper")
    back = merge(defaults("paper"), tomllib.loads(to_toml(cfg)))
    assert back == cfg
    assert back["scene"]["tag_ids"] == [9, 2, 30]
    assert all(type(i) is int for i in back["scene"]["tag_ids"])
    assert typed(back).scene.tag_ids == (9, 2, 30)
    np.testing.assert_array_equal(target_points(typed(back).scene),
                                  tag_corners([9, 2, 30], 0.08, 0.03))


@pytest.mark.slow
@needs_render
def test_fast_image_engine_matches_the_stepped_engine_on_tags() -> None:
    from vsasfm.sim.simulator import simulate

    fast = simulate(_img_cfg(0.5, 'run.case="case1"'))
    ref = simulate(_img_cfg(0.5, 'run.case="case1"', 'run.engine="reference"'))
    assert fast.extras.get("engine") == "fast+image"
    for c in ref.trace:
        np.testing.assert_allclose(fast.trace[c], ref.trace[c], rtol=1e-9, atol=1e-9)
    assert fast.summary["corner_err_median_px"] == ref.summary["corner_err_median_px"]


@needs_render
def test_paper_report_has_the_tag_corner_table(tmp_path) -> None:
    from vsasfm.experiments.paper import run_paper

    run_paper(_img_cfg(0.3), tmp_path / "p", runs=("case0",), figures=False)
    rep = (tmp_path / "p" / "report.md").read_text()
    assert "## Detected tag corners vs their exact projections (px)" in rep
    assert "Tracked centroids" not in rep
    assert (tmp_path / "p" / "case0" / "camera.mp4").is_file()
