"""Image sensing in the closed loop: rendered images, tracked dots, feature loss."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from vsasfm.sim.config import load
from vsasfm.sim.simulator import simulate

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None or importlib.util.find_spec("cv2") is None,
    reason="vision extra (mujoco, opencv-python-headless) not installed",
)


def _backend_ok() -> bool:
    from vsasfm.vision.backend import choose_backend

    try:
        choose_backend()
    except Exception:
        return False
    return True


@pytest.fixture(scope="module", autouse=True)
def _need_backend() -> None:
    if not _backend_ok():
        pytest.skip("no offscreen OpenGL backend (see src/vsasfm/vision/README_backend.txt)")


def _cfg(case: str, mode: str, dur: float = 4.0) -> dict:
    return load(overrides=[f'run.case="{case}"', f'sensing.mode="{mode}"', f"run.duration_s={dur}",
                           "sensing.noise_px=0.0"], profile="paper")


@pytest.mark.slow
def test_image_in_the_loop_converges_like_projected_features(tmp_path) -> None:
    img = simulate(_cfg("case1", "image"), video_path=tmp_path / "cam.mp4")
    cam = simulate(_cfg("case1", "camera"))
    assert img.summary["end_reason"] == "completed"
    nu_i, nu_c = img.trace["nu"], cam.trace["nu"]
    assert nu_i[-1] < 0.85 * nu_i[0]
    # tracking errors are sub-pixel: the closed loops stay close
    assert np.max(np.abs(nu_i - nu_c)) < 0.02
    assert img.summary["centroid_err_mean_px"] < 0.3
    assert img.summary["frames"] == 121
    assert (tmp_path / "cam.mp4").stat().st_size > 10_000
    assert (tmp_path / "cam_00000.png").is_file()


def test_lost_dot_ends_the_run_with_feature_lost(monkeypatch) -> None:
    from vsasfm.vision import render

    orig = render.TargetRenderer.render
    calls = {"n": 0}

    def occluding(self, wMc):  # type: ignore[no-untyped-def]
        img = orig(self, wMc)
        calls["n"] += 1
        if calls["n"] > 10:  # from frame 10 on, the target is hidden
            img = np.full_like(img, 200)
        return img

    monkeypatch.setattr(render.TargetRenderer, "render", occluding)
    r = simulate(_cfg("case0", "image", 2.0))
    assert r.summary["end_reason"] == "feature_lost"
    assert "frame 10" in r.summary["end_detail"]
    n = r.summary["n_ticks"]
    assert 300 < n < 400  # frame 10 is captured at tick 334
    assert np.all(np.isfinite(r.trace["nu"]))


@pytest.mark.slow
def test_fast_image_path_matches_reference() -> None:
    fast = simulate(_cfg("case1", "image", 1.0))
    ref = simulate(load(overrides=['run.case="case1"', 'sensing.mode="image"', "run.duration_s=1.0",
                                   "sensing.noise_px=0.0", 'run.engine="reference"'],
                                       profile="paper"))
    assert fast.extras.get("engine") == "fast+image"
    for c in ref.trace:
        np.testing.assert_allclose(fast.trace[c], ref.trace[c], rtol=1e-9, atol=1e-9)
    assert fast.summary["tracker_err_max_px"] < 0.2


def test_no_dots_in_the_first_image_is_a_clear_error(monkeypatch) -> None:
    from vsasfm.sim.simulator import SensingError
    from vsasfm.vision import render

    monkeypatch.setattr(render.TargetRenderer, "render",
                        lambda self, wMc: np.full((480, 640), 200, dtype=np.uint8))
    with pytest.raises(SensingError, match="first frame"):
        simulate(_cfg("case0", "image", 0.5))


@pytest.mark.slow
def test_cli_run_with_image_sensing_writes_the_camera_video(tmp_path) -> None:
    pytest.importorskip("imageio_ffmpeg")
    from vsasfm.cli import SCENARIO_DIR, main

    out = tmp_path / "run"
    rc = main(["run", str(SCENARIO_DIR / "default.toml"), "--set", 'sensing.mode="image"',
               "--set", "run.duration_s=0.5", "--out", str(out)])
    assert rc == 0
    assert (out / "summary.json").is_file()
    video = out / "camera.mp4"
    assert video.is_file() and video.stat().st_size > 10_000
    import imageio.v2 as iio

    rd = iio.get_reader(str(video))
    assert rd.count_frames() == 16  # frames 0..15 of 0.5 s at 30 fps
    rd.close()
    assert (out / "camera_00000.png").is_file()
