"""Vision layer: intrinsics, synthetic-image dot tracking, MuJoCo rendering, video output.

Tolerances
----------
*Synthetic images* are drawn analytically: each pixel's gray level is the dot/board mix by
its area coverage, computed with 16x16 supersampling (coverage error <= 1/512 per pixel, a
centroid error < 1e-3 px for a 12 px disk). The coverage-weighted centroid must then be
within 0.2 px (the spec) -- it is ~0.003 px; the binary-mask centroid is ~10x worse.

*Rendered images* are compared with the exact area centroid of the projected disk (centre of
the image conic, :func:`projected_disk_centers`), not with the projection of the disk centre:
for an oblique plane they differ by the perspective bias ``~ r^2 * (tilt terms) / Z^2``
(0.3-0.5 px here, asserted to be present). For a fronto-parallel plane the two coincide.
The remaining rendering error comes from MSAA: 4 coverage samples per pixel quantize the
coverage of each edge pixel to 1/4; averaged over the ~300 edge pixels of a 24 px dot this
gives a few hundredths of a pixel (measured max 0.046 px over 20 random poses), so 0.1 px is
the tolerance for every pose; it would catch any half-pixel convention error (0.5 px), a
mirrored axis or a principal-point sign error (>= 5 px here).
"""

from __future__ import annotations

import importlib.util
import math
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from vsasfm.vision.intrinsics import CameraIntrinsics

cv2 = pytest.importorskip("cv2")
pytest.importorskip("scipy")

from vsasfm.vision.tracker import DotTracker, FeatureLostError  # noqa: E402

W, H = 640, 480
SQUARE_UV = np.array([[200.0, 140.0], [440.0, 140.0], [440.0, 340.0], [200.0, 340.0]])


# --------------------------------------------------------------------------- helpers
def draw_disks(centers, radius, width=W, height=H, bg=200.0, fg=30.0, ss=16, noise=0.0,
               rng=None, blur=0.0):
    """Anti-aliased dark disks at sub-pixel ``centers`` by ``ss x ss`` supersampling."""
    img = np.full((height, width), bg, np.float64)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    r = np.broadcast_to(np.asarray(radius, float), (len(centers),))
    for (cu, cvv), rad in zip(centers, r, strict=True):
        x0 = max(int(math.floor(cu - rad - 1)), 0)
        x1 = min(int(math.ceil(cu + rad + 1)) + 1, width)
        y0 = max(int(math.floor(cvv - rad - 1)), 0)
        y1 = min(int(math.ceil(cvv + rad + 1)) + 1, height)
        if x1 <= x0 or y1 <= y0:
            continue
        xs = np.arange(x0, x1)[None, :, None, None] + off[None, None, None, :]
        ys = np.arange(y0, y1)[:, None, None, None] + off[None, None, :, None]
        cov = (((xs - cu) ** 2 + (ys - cvv) ** 2) <= rad * rad).mean(axis=(2, 3))
        img[y0:y1, x0:x1] -= (bg - fg) * cov
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    if noise > 0:
        img = img + (rng or np.random.default_rng(0)).normal(0.0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def rot(axis, a):
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def homog(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def inv(T):
    return homog(T[:3, :3].T, -T[:3, :3].T @ T[:3, 3])


# --------------------------------------------------------------------------- intrinsics
def test_intrinsics_defaults_and_roundtrip():
    K = CameraIntrinsics()
    assert (K.width, K.height) == (640, 480)
    assert K.px == K.py == 600.0 and (K.u0, K.v0) == (319.5, 239.5) and K.is_centered
    assert K.fovy_deg == pytest.approx(math.degrees(2 * math.atan(240 / 600)))
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 640, (50, 2))
    assert np.allclose(K.normalized_to_pixel(K.pixel_to_normalized(uv)), uv)
    assert K.pixel_to_normalized([319.5, 239.5]).tolist() == [[0.0, 0.0]]
    K2 = CameraIntrinsics(px=800, py=780, u0=300, v0=250)
    xy = np.array([[0.1, -0.2]])
    assert np.allclose(K2.normalized_to_pixel(xy), [[380.0, 94.0]])
    assert np.allclose(K2.project([[0.1, -0.2, 1.0]]), [[380.0, 94.0]])
    assert CameraIntrinsics.from_fovy(K.fovy_deg).py == pytest.approx(600.0)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"px": 0.0}, "px"), ({"py": -1.0}, "py"), ({"width": 0}, "width"),
     ({"height": -480}, "height"), ({"u0": float("nan")}, "u0"), ({"width": 640.5}, "width"),
     ({"v0": "a"}, "v0")],
)
def test_intrinsics_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        CameraIntrinsics(**kwargs)


def test_intrinsics_frozen():
    K = CameraIntrinsics()
    with pytest.raises(AttributeError):
        K.px = 1.0  # type: ignore[misc]


# --------------------------------------------------------------------------- tracker: synthetic
@pytest.mark.parametrize("radius", [6.0, 12.0, 24.0])
def test_detection_subpixel_no_noise(radius):
    rng = np.random.default_rng(int(radius))
    errs_w, errs_b = [], []
    for _ in range(5):
        c = SQUARE_UV + rng.uniform(-3, 3, (4, 2))
        img = draw_disks(c, radius)
        uv_w = DotTracker().initialize(img, c)
        uv_b = DotTracker(weighted=False).initialize(img, c)
        errs_w.append(np.abs(uv_w - c).max())
        errs_b.append(np.abs(uv_b - c).max())
    print(f"\nr={radius:g} px, no noise: weighted max err {max(errs_w):.4f} px, "
          f"binary {max(errs_b):.4f} px")
    assert max(errs_w) <= 0.2
    assert max(errs_w) <= 0.02  # measured ~0.003
    assert max(errs_w) < max(errs_b)  # the intensity-weighted centroid is the better one


@pytest.mark.parametrize("noise", [2.0, 5.0, 10.0])
def test_detection_subpixel_with_noise(noise):
    rng = np.random.default_rng(7)
    errs = []
    for _ in range(10):
        c = SQUARE_UV + rng.uniform(-3, 3, (4, 2))
        img = draw_disks(c, 12.0, noise=noise, rng=rng, blur=0.7)
        errs.append(np.abs(DotTracker().initialize(img, c) - c).ravel())
    e = np.concatenate(errs)
    rms = float(np.sqrt(np.mean(e**2)))
    print(f"\nnoise sigma={noise:g} (contrast 170): rms err {rms:.4f} px, max {e.max():.4f} px")
    assert e.max() < 0.05 * noise + 0.05  # measured rms ~0.004 px per gray level of noise


def test_tracking_moving_dots_subpixel():
    rng = np.random.default_rng(3)
    t = DotTracker()
    c = SQUARE_UV.copy()
    t.initialize(draw_disks(c, 10.0), c)
    vel = np.array([[1.3, -0.7], [0.4, 1.1], [-1.7, 0.3], [0.9, 0.9]])
    worst = 0.0
    for k in range(60):
        c = c + vel * (1 + 0.5 * math.sin(0.2 * k)) + rng.uniform(-0.3, 0.3, (4, 2))
        uv = t.track(draw_disks(c, 10.0 + 0.05 * k))
        worst = max(worst, float(np.abs(uv - c).max()))
    assert t.frame == 60
    assert worst <= 0.02


def test_identification_is_by_geometry_not_detection_order():
    c = SQUARE_UV
    img = draw_disks(c, 12.0)
    # guess: rotated by 25 deg about the image centre, shrunk and shifted by 60 px
    ctr = np.array([320.0, 240.0])
    R = np.array([[math.cos(0.44), -math.sin(0.44)], [math.sin(0.44), math.cos(0.44)]])
    guess = (c - ctr) @ R.T * 0.8 + ctr + [60.0, -40.0]
    uv = DotTracker().initialize(img, guess)
    assert np.abs(uv - c).max() < 0.02
    # same image, points given in another order: rows follow the expected order
    order = [2, 0, 3, 1]
    uv2 = DotTracker().initialize(img, c[order])
    assert np.allclose(uv2, uv[order])


@pytest.mark.parametrize("n_drawn", [3, 5, 0])
def test_wrong_number_of_dots_at_init(n_drawn):
    pts = np.vstack([SQUARE_UV, [[320.0, 240.0]]])[:n_drawn]
    img = draw_disks(pts, 12.0) if n_drawn else np.full((H, W), 200, np.uint8)
    with pytest.raises(ValueError, match=rf"expected 4 dots.*detected {n_drawn}"):
        DotTracker().initialize(img, SQUARE_UV)


def test_merged_dots_at_init_rejected():
    c = SQUARE_UV.copy()
    c[1] = c[0] + [20.0, 0.0]  # overlapping disks of radius 12: one non-circular blob
    with pytest.raises(ValueError, match="detected 3"):
        DotTracker().initialize(draw_disks(c, 12.0), SQUARE_UV)


def test_bad_expected_uv_shape():
    with pytest.raises(ValueError, match="expected_uv"):
        DotTracker().initialize(draw_disks(SQUARE_UV, 12.0), SQUARE_UV[:3])


def test_track_before_init_raises():
    with pytest.raises(RuntimeError, match="initialize"):
        DotTracker().track(np.zeros((H, W), np.uint8))


def test_lost_dot_leaving_image():
    t = DotTracker()
    c = SQUARE_UV.copy()
    t.initialize(draw_disks(c, 12.0), c)
    with pytest.raises(FeatureLostError) as ei:
        for _ in range(100):
            c[2, 0] += 6.0  # dot 2 drifts right, out of the 640 px wide image
            t.track(draw_disks(c, 12.0))
    err = ei.value
    assert err.index == 2 and "left the image" in err.reason
    assert err.frame == t.frame + 1  # state kept at the last good frame
    assert c[2, 0] + 12.0 >= W - 1  # not before it reached the border
    e2 = pickle.loads(pickle.dumps(err))
    assert (e2.index, e2.frame, e2.reason) == (err.index, err.frame, err.reason)
    assert "dot 2 lost at frame" in str(err)


def test_lost_dot_vanishing():
    t = DotTracker()
    c = SQUARE_UV.copy()
    t.initialize(draw_disks(c, 12.0), c)
    t.track(draw_disks(c, 12.0))
    with pytest.raises(FeatureLostError) as ei:
        t.track(draw_disks(c[[0, 1, 3]], 12.0))  # dot 2 occluded
    assert ei.value.index == 2 and ei.value.frame == 2
    assert "not found" in ei.value.reason


def test_lost_dot_jump_outside_window():
    t = DotTracker(search_margin=10.0)
    c = SQUARE_UV.copy()
    t.initialize(draw_disks(c, 12.0), c)
    c2 = c.copy()
    c2[0] += [60.0, 50.0]  # a jump far beyond the search window
    with pytest.raises(FeatureLostError) as ei:
        t.track(draw_disks(c2, 12.0))
    assert ei.value.index == 0


def test_lost_dots_merging():
    t = DotTracker()
    c = SQUARE_UV.copy()
    t.initialize(draw_disks(c, 12.0), c)
    with pytest.raises(FeatureLostError) as ei:
        for _ in range(60):
            c[1, 0] -= 5.0  # dot 1 slides onto dot 0
            t.track(draw_disks(c, 12.0))
    assert ei.value.index in (0, 1)
    assert any(w in ei.value.reason for w in ("merged", "shape", "area"))
    assert np.hypot(*(c[1] - c[0])) < 2 * 12.0 + 6.0  # raised when they touch, not before


def test_tracking_a_drifting_square():
    """The tracker follows 4 disks drifting 0.58 px per frame over 20 frames (its speed is
    measured by benchmarks/bench_tracker.py, not asserted here)."""
    c = SQUARE_UV.copy()
    imgs = [draw_disks(c + [0.5 * k, 0.3 * k], 24.0) for k in range(21)]
    t = DotTracker()
    t.initialize(imgs[0], c)
    for k, im in enumerate(imgs[1:], start=1):
        got = t.track(im)
        assert np.max(np.abs(got - (c + [0.5 * k, 0.3 * k]))) < 0.05


# --------------------------------------------------------------------------- rendering
@pytest.fixture(scope="module")
def render_mod():
    # do not `import mujoco` here: vsasfm.vision.render must set MUJOCO_GL before it is
    if importlib.util.find_spec("mujoco") is None:
        pytest.skip("mujoco is not installed (pip install 'vsasfm[vision]')")
    from vsasfm.vision import render

    return render


@pytest.fixture(scope="module")
def renderer(render_mod):
    try:
        r = render_mod.TargetRenderer()
    except render_mod.RenderBackendError as exc:  # pragma: no cover - depends on machine
        pytest.skip(f"no offscreen OpenGL backend on this machine: {exc}")
    yield r
    r.close()


DESIRED_WMC = inv(homog(np.eye(3), [0.0, 0.0, 0.5]))  # target frame = world


def _measure(renderer, wMc, **kw):
    img = renderer.render(wMc)
    assert img.shape == (H, W) and img.dtype == np.uint8
    uv = DotTracker(**kw).initialize(img, renderer.project_centers(wMc))
    return img, uv


def test_render_fronto_parallel_matches_projection(renderer):
    img, uv = _measure(renderer, DESIRED_WMC)
    proj = renderer.project_centers(DESIRED_WMC)
    # desired pose: dots at +-0.125/0.5*600 = +-150 px around the centre, in target order
    assert np.allclose(proj, [[169.5, 89.5], [469.5, 89.5], [469.5, 389.5], [169.5, 389.5]])
    assert np.allclose(renderer.expected_centroids(DESIRED_WMC), proj, atol=1e-9)
    print(f"\nfronto-parallel render vs projection: max err {np.abs(uv - proj).max():.4f} px")
    assert np.abs(uv - proj).max() <= 0.1
    # the image: light board, dark dots, darker background wall outside the board
    assert img[240, 320] > 180 and img[90, 170] < 40


def test_render_shifted_pose_axes(renderer):
    # camera displaced by +x_w, -y_w and farther: the image of the target moves left / down
    wMc = inv(homog(np.eye(3), [-0.05, 0.03, 0.6]))
    _, uv = _measure(renderer, wMc)
    exp = renderer.expected_centroids(wMc)
    assert np.allclose(exp, renderer.project_centers(wMc), atol=1e-9)
    assert exp[:, 0].mean() < 319.5 - 40 and exp[:, 1].mean() > 239.5 + 20
    assert np.abs(uv - exp).max() <= 0.1


@pytest.mark.parametrize("ay, ax, dist", [(0.5, -0.35, 0.6), (-0.6, 0.2, 0.55),
                                          (0.3, 0.45, 0.7)])
def test_render_oblique_vs_conic_centre(renderer, ay, ax, dist):
    R = rot("y", ay) @ rot("x", ax) @ rot("z", 0.3)
    wMc = homog(R, -R[:, 2] * dist)  # looks at the target centre from an oblique direction
    _, uv = _measure(renderer, wMc)
    exp = renderer.expected_centroids(wMc)
    bias = np.abs(renderer.project_centers(wMc) - exp).max()
    err = np.abs(uv - exp).max()
    print(f"\noblique ({ay}, {ax}): err vs conic centre {err:.4f} px, "
          f"perspective bias of the centre projection {bias:.3f} px")
    assert bias > 0.15  # the bias is real: the centre projection is the wrong reference
    assert err <= 0.1


def test_render_general_intrinsics(render_mod):
    # non-square pixels and an off-centre principal point -> MJCF intrinsic attributes path
    K = CameraIntrinsics(px=640.0, py=610.0, u0=305.25, v0=251.75)
    try:
        r = render_mod.TargetRenderer(K)
    except render_mod.RenderBackendError as exc:  # pragma: no cover
        pytest.skip(f"no offscreen OpenGL backend: {exc}")
    with r:
        for wMc in (DESIRED_WMC, inv(homog(rot("y", 0.3) @ rot("x", -0.2), [0.04, -0.02,
                                                                          0.55]))):
            _, uv = _measure(r, wMc)
            assert np.abs(uv - r.expected_centroids(wMc)).max() <= 0.1


def test_render_target_pose_and_noise(render_mod):
    wMo = homog(rot("z", 0.7) @ rot("x", 0.2), [0.3, -0.2, 1.0])
    wMc = wMo @ inv(homog(rot("y", 0.1), [0.02, 0.0, 0.55]))
    try:
        r = render_mod.TargetRenderer(target_wMo=wMo, noise_std=4.0, blur_sigma=0.8, rng=5)
    except render_mod.RenderBackendError as exc:  # pragma: no cover
        pytest.skip(f"no offscreen OpenGL backend: {exc}")
    with r:
        a = r.render(wMc)
        b = r.render(wMc)
        assert not np.array_equal(a, b)  # fresh noise every frame
        _, uv = _measure(r, wMc)
        err = np.abs(uv - r.expected_centroids(wMc)).max()
        print(f"\nrender, noise 4 + blur 0.8: err vs conic centre {err:.4f} px")
        assert err <= 0.15
        flat = r.render(wMc).astype(float)[220:260, 300:340]
        assert 2.5 < flat.std() < 5.5  # ~ noise_std on the uniform board
        r2 = render_mod.TargetRenderer(target_wMo=wMo, noise_std=4.0, blur_sigma=0.8, rng=5)
        with r2:
            assert np.array_equal(r2.render(wMc), a)  # seeded -> reproducible


def test_render_and_track_sequence(renderer):
    def pose(k):
        s = k / 40.0
        R = rot("y", 0.25 * math.sin(3 * s)) @ rot("x", 0.2 * math.sin(2 * s))
        return homog(R, -R[:, 2] * (0.5 + 0.1 * s) + [0.02 * s, -0.01 * s, 0.0])

    t = DotTracker()
    t.initialize(renderer.render(pose(0)), renderer.project_centers(pose(0)))
    worst = 0.0
    for k in range(1, 41):
        uv = t.track(renderer.render(pose(k)))
        worst = max(worst, float(np.abs(uv - renderer.expected_centroids(pose(k))).max()))
    assert worst <= 0.1


def test_render_dot_leaves_image(renderer):
    t = DotTracker()
    t.initialize(renderer.render(DESIRED_WMC), renderer.project_centers(DESIRED_WMC))
    with pytest.raises(FeatureLostError) as ei:
        for k in range(1, 80):  # target moves along +x_c (camera along -x): image slides right
            t.track(renderer.render(inv(homog(np.eye(3), [0.004 * k, 0.0, 0.5]))))
    assert ei.value.index in (1, 2) and "left the image" in ei.value.reason


def test_render_input_validation(render_mod, renderer):
    with pytest.raises(ValueError, match="wMc"):
        renderer.render(np.eye(3))
    with pytest.raises(ValueError, match="dot_radius"):
        render_mod.TargetRenderer(dot_radius=0.0)


def test_backend_selection_respects_user_value(render_mod, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "OSMesa")
    assert render_mod.select_gl_backend() == "osmesa"
    assert "libosmesa6" in render_mod.APT_PACKAGES["osmesa"]
    assert render_mod.GL_BACKEND in ("egl", "osmesa", "glfw", "glx", "")


def _run_child(code):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    src = os.path.join(os.path.dirname(__file__), os.pardir, "src")
    env["PYTHONPATH"] = os.pathsep.join([os.path.abspath(src), env.get("PYTHONPATH", "")])
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr
    return res.stdout.split()


HEADLESS = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


@pytest.mark.slow
@pytest.mark.skipif(not HEADLESS, reason="with a display, GLFW may legitimately work")
def test_mujoco_imported_first_still_renders(render_mod, renderer):
    # e.g. a MuJoCo physics plant imported before the vision layer, MUJOCO_GL unset
    out = _run_child(
        "import mujoco, numpy as np\n"
        "from vsasfm.vision import render\n"
        "r = render.TargetRenderer()\n"
        "T = np.eye(4); T[2, 3] = -0.5\n"
        "print(render.GL_BACKEND, int(r.render(T)[240, 320] > 150))\n")
    assert out[0] in ("egl", "osmesa") and out[1] == "1"


@pytest.mark.skipif(not HEADLESS, reason="with a display, GLFW may legitimately work")
def test_mujoco_and_pyopengl_imported_first_gives_clear_error(render_mod):
    out = _run_child(
        "import mujoco, OpenGL\n"
        "from vsasfm.vision.render import TargetRenderer, RenderBackendError\n"
        "for _ in range(2):\n"  # the second attempt must not touch GL (it could abort)
        "    try:\n"
        "        TargetRenderer()\n"
        "    except RenderBackendError as e:\n"
        "        print('RBE', 'MUJOCO_GL' in str(e) and 'apt-get install' in str(e))\n")
    assert out == ["RBE", "True", "RBE", "True"]


# --------------------------------------------------------------------------- video
def test_video_mp4_gif_png(tmp_path):
    pytest.importorskip("imageio")
    pytest.importorskip("imageio_ffmpeg")
    from vsasfm.vision.video import VideoWriter, draw_overlay, write_video

    frames = [draw_disks(SQUARE_UV + [2.0 * k, 0.0], 12.0) for k in range(8)]
    ov = draw_overlay(frames[0], SQUARE_UV, SQUARE_UV + 5, "phase 1  t=0.00 s", lost=[2])
    assert ov.shape == (H, W, 3) and ov.dtype == np.uint8
    assert not np.array_equal(ov[:, :, 0], ov[:, :, 1])  # coloured overlays were drawn
    mp4 = tmp_path / "out" / "run.mp4"
    with VideoWriter(mp4, fps=30, snapshot_frames=[0, 3, -1]) as vw:
        for k, f in enumerate(frames):
            vw.add(f, SQUARE_UV + [2.0 * k, 0.0], SQUARE_UV, f"phase {1 + k // 4}")
    assert mp4.stat().st_size > 1000 and vw.n_frames == 8
    assert [p.name for p in vw.snapshots] == ["run_00000.png", "run_00003.png",
                                              "run_00007.png"]
    png = cv2.imread(str(vw.snapshots[1]))
    assert png.shape == (H, W, 3)
    import imageio.v2 as iio

    rd = iio.get_reader(str(mp4))
    assert rd.count_frames() == 8 and rd.get_meta_data()["fps"] == pytest.approx(30)
    rd.close()
    gif = write_video(tmp_path / "run.gif", frames[:4], fps=10,
                      tracked_uv=[SQUARE_UV] * 4, texts=["a", "b", "c", "d"])
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 4 and im.size == (W, H)
    with pytest.raises(ValueError, match="extension"):
        VideoWriter(tmp_path / "x.avi")


def test_overlay_text_outline_is_anchored_with_the_text():
    """The black outline surrounds the white text along the whole line (it used to be a
    thicker stroke whose wider glyph advance drifted ~12 px to the right over a line)."""
    from vsasfm.vision.video import draw_overlay

    line = "frame 150  t=4.97s phase 1 nu=0.498"
    ov = draw_overlay(np.full((H, W), 90, dtype=np.uint8), text=[line])
    band = ov[:40].astype(int).sum(axis=2)
    white_cols = np.flatnonzero((band > 600).any(axis=0))
    black_cols = np.flatnonzero((band < 60).any(axis=0))
    assert white_cols.size > 100 and black_cols.size > 100
    # the outline extends the text by ~1 px on each side, nowhere further
    assert abs(black_cols.max() - white_cols.max()) <= 2
    assert abs(black_cols.min() - white_cols.min()) <= 2
    # and every white text pixel has outline pixels next to it (no outline shifted away)
    white = band > 600
    dark = (band < 60).astype(np.uint8)
    near = cv2.dilate(dark, np.ones((5, 5), np.uint8)) > 0
    assert near[white].mean() > 0.95
