"""``vsasfm track`` on a recorded MP4: the live estimates equal ``vsasfm estimate``'s on the
same frames (the sequence track writes), and approach the true depths.

The video is made here: the default scene's target (four dots) seen by a camera that starts
at the scene's initial pose and sweeps sideways and back (known twists), drawn
with anti-aliased disks and encoded as MP4 (mp4v) by OpenCV."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from vsasfm.cli import main  # noqa: E402
from vsasfm.sim.config import load  # noqa: E402

FPS = 30.0
N_FRAMES = 90
A = np.array([0.2, -0.08, 0.0])  # camera-frame velocity amplitude (m/s)
W = np.pi  # rad/s: v(t) = A cos(W t), a sideways sweep of +-A/W


def _offset(t: float) -> np.ndarray:
    return A * np.sin(W * t) / W  # the integral of the twist


def _true_depths(t: float) -> np.ndarray:
    from vsasfm.sim.scene import build_scene

    sc = build_scene(load(None, []))
    M = sc.robot.camera_pose(sc.q0)
    M[:3, 3] += M[:3, :3] @ _offset(t)
    return sc.features(M)[2]


def _make_video(tmp: Path) -> tuple[Path, Path, np.ndarray]:
    from vsasfm.sim.scene import build_scene, intrinsics_of

    cfg = load(None, [])
    sc = build_scene(cfg)
    K = intrinsics_of(cfg)
    wMc0 = sc.robot.camera_pose(sc.q0)
    vw = cv2.VideoWriter(str(tmp / "run.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), FPS,
                         (K.width, K.height))
    Z = []
    for f in range(N_FRAMES):
        M = wMc0.copy()
        M[:3, 3] += wMc0[:3, :3] @ _offset(f / FPS)
        s, _, z = sc.features(M)
        Z.append(z)
        uv = K.normalized_to_pixel(s)
        img = np.full((K.height, K.width, 3), 210, np.uint8)
        for u, v in uv:
            cv2.circle(img, (int(round(u * 16)), int(round(v * 16))), 10 * 16, (25, 25, 25),
                       -1, lineType=cv2.LINE_AA, shift=4)
        vw.write(img)
    vw.release()
    t = np.arange(0, int(N_FRAMES / FPS * 1000) + 60) / 1000.0
    with open(tmp / "twists.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "vx", "vy", "vz", "wx", "wy", "wz"])
        for ti in t:
            w.writerow([repr(float(ti)), *(A * np.cos(W * ti)).tolist(), 0.0, 0.0, 0.0])
    return tmp / "run.mp4", tmp / "twists.csv", np.array(Z)


def _csv(p: Path) -> np.ndarray:
    return np.loadtxt(p, delimiter=",", skiprows=1)


@pytest.mark.slow
def test_track_video_gives_the_estimates_of_estimate(tmp_path, capsys):
    video, tw, Z = _make_video(tmp_path)
    out = tmp_path / "tracked"
    assert main(["track", "--scenario", "default", "--video", str(video), "--twists", str(tw),
                 "--every", "5", "--out", str(out)]) == 0
    assert f"{N_FRAMES} frames tracked" in capsys.readouterr().out
    for f in ("sequence.toml", "images.csv", "calibration.yaml", "target.toml", "twists.csv",
              "estimates.csv", "summary.json", "tracked.mp4"):
        assert (out / f).is_file(), f
    assert len(list((out / "images").glob("*.png"))) == N_FRAMES
    est = tmp_path / "est"
    assert main(["estimate", str(out), "--every", "5", "--out", str(est)]) == 0
    live, replay = _csv(out / "estimates.csv"), _csv(est / "estimates.csv")
    assert live.shape == replay.shape and live.shape[0] > 100
    np.testing.assert_allclose(live, replay, rtol=1e-9, atol=0)  # the same estimates
    z_end = live[-1, 1:5]
    t_last = (N_FRAMES - 1) / FPS
    np.testing.assert_allclose(z_end, _true_depths(live[-1, 0]), rtol=0.03)  # near the truth
    assert live[-1, 0] >= t_last
    # a second run into the same folder replaces track's own files
    assert main(["track", "--scenario", "default", "--video", str(video), "--max-frames",
                 "5", "--out", str(out)]) == 0


def test_track_errors_are_one_line(tmp_path, capsys):
    assert main(["track", "--scenario", "default", "--video", str(tmp_path / "none.mp4"),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--video: no such file" in err[0]
    assert main(["track", "--scenario", "default", "--camera", "57",
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--camera: camera 57 cannot be opened" in err[0]
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("a user's file")
    video = tmp_path / "v.mp4"
    video.write_bytes(b"")
    assert main(["track", "--scenario", "default", "--video", str(video),
                 "--out", str(tmp_path / "mine")]) == 2
    assert "is not empty and not a vsasfm output" in capsys.readouterr().err
    assert (tmp_path / "mine" / "notes.txt").read_text() == "a user's file"
