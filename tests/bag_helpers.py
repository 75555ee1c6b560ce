"""Small synthetic experiments for the bag tests (no simulator: seconds of CPU, not minutes).

A gantry (the Afma6 model) moves its joints sinusoidally in front of four dots; the test
renders the dots (anti-aliased dark disks on a light background, small images), and writes
the experiment as a sequence folder (the reference route) and, with other writers, as bags.
The truth (the depths of the dots) is exact.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vsasfm.bags.joints import AFMA6_JOINT_NAMES
from vsasfm.robots import make_robot

W, H, F = 160, 120, 150.0  # image size and focal length (px)
FPS, MOTION_HZ, DURATION = 30.0, 500.0, 3.0
SIDE = 0.25

TARGET_TOML = """[scene]
target = "square"
side_m = 0.25

[first_frame]
uv_px = {uv}
"""


def experiment(duration: float = DURATION) -> dict[str, Any]:
    """Joint trajectory, camera poses, twists, frame times, pixels and depths."""
    robot = make_robot("gantry")
    q0 = np.array([0.0, 0.0, 0.0, 0.2, 0.9, 0.1])
    amp = np.array([0.08, 0.06, 0.02, 0.05, 0.04, 0.05])
    om = 2 * np.pi * np.array([0.35, 0.45, 0.3, 0.4, 0.33, 0.5])
    tm = np.arange(int(round(duration * MOTION_HZ)) + 1) / MOTION_HZ

    def q_of(t: np.ndarray) -> np.ndarray:
        return q0 + amp * np.sin(np.outer(t, om))

    def qd_of(t: np.ndarray) -> np.ndarray:
        return amp * om * np.cos(np.outer(t, om))

    Q, QD = q_of(tm), qd_of(tm)
    U = np.array([robot.camera_jacobian(q) @ qd for q, qd in zip(Q, QD, strict=True)])
    # the dots: a square 0.6 m in front of the camera at t = 0
    M0 = robot.camera_pose(q0)
    h = SIDE / 2
    Pc = np.array([[-h, -h, 0.6], [h, -h, 0.62], [h, h, 0.64], [-h, h, 0.6]])
    Pw = (M0[:3, :3] @ Pc.T).T + M0[:3, 3]
    tf = np.arange(int(duration * FPS) + 1) / FPS
    uv = np.empty((tf.size, 4, 2))
    Zf = np.empty((tf.size, 4))
    for k, t in enumerate(tf):
        M = robot.camera_pose(q_of(np.array([t]))[0])
        P = (M[:3, :3].T @ (Pw - M[:3, 3]).T).T
        Zf[k] = P[:, 2]
        uv[k] = np.column_stack([F * P[:, 0] / P[:, 2] + (W - 1) / 2,
                                 F * P[:, 1] / P[:, 2] + (H - 1) / 2])
    Zm = np.empty((tm.size, 4))
    for k in range(tm.size):
        M = robot.camera_pose(Q[k])
        Zm[k] = (M[:3, :3].T @ (Pw - M[:3, 3]).T).T[:, 2]
    return {"robot": robot, "tm": tm, "Q": Q, "QD": QD, "U": U, "tf": tf, "uv": uv,
            "Zf": Zf, "Zm": Zm}


def render(uv: np.ndarray, radius: float = 5.0) -> np.ndarray:
    """Dark anti-aliased disks at the pixels ``uv`` (N, 2) on a light grey image (H, W)."""
    import cv2

    img = np.full((H, W), 220, np.uint8)
    s = 16
    for u, v in uv:
        cv2.circle(img, (int(round(u * s)), int(round(v * s))), int(radius * s), 30, -1,
                   cv2.LINE_AA, shift=4)
    return img


def calibration_yaml() -> str:
    """A ROS camera_info YAML of the pinhole camera."""
    return (f"image_width: {W}\nimage_height: {H}\ncamera_name: test\n"
            f"camera_matrix: {{rows: 3, cols: 3, data: [{F}, 0, {(W - 1) / 2}, 0, {F}, "
            f"{(H - 1) / 2}, 0, 0, 1]}}\ndistortion_model: plumb_bob\n"
            "distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}\n")


def target_toml(ex: dict[str, Any]) -> str:
    uv = "[" + ", ".join(f"[{u:.3f}, {v:.3f}]" for u, v in ex["uv"][0]) + "]"
    return TARGET_TOML.format(uv=uv)


def write_folder(ex: dict[str, Any], seq: Path) -> Path:
    """The experiment as a sequence folder (docs/sequences.md)."""
    import cv2

    seq.mkdir(parents=True)
    (seq / "images").mkdir()
    rows = ["t,file"]
    for k, t in enumerate(ex["tf"]):
        name = f"images/{k:04d}.png"
        cv2.imwrite(str(seq / name), render(ex["uv"][k]))
        rows.append(f"{float(t)!r},{name}")
    (seq / "images.csv").write_text("\n".join(rows) + "\n")

    def csv(name: str, header: list[str], data: np.ndarray) -> None:
        np.savetxt(seq / name, data, delimiter=",", header=",".join(header), comments="",
                   fmt="%.17g")

    csv("twists.csv", ["t", "vx", "vy", "vz", "wx", "wy", "wz"],
        np.column_stack([ex["tm"], ex["U"]]))
    csv("joints.csv", ["t"] + [f"q{j}" for j in range(6)] + [f"qd{j}" for j in range(6)],
        np.column_stack([ex["tm"], ex["Q"], ex["QD"]]))
    csv("ground_truth.csv", ["t", "Z0", "Z1", "Z2", "Z3"],
        np.column_stack([ex["tm"][::10], ex["Zm"][::10]]))
    (seq / "calibration.yaml").write_text(calibration_yaml())
    (seq / "target.toml").write_text(target_toml(ex))
    (seq / "sequence.toml").write_text(
        '[sequence]\nformat = "vsasfm-sequence"\nversion = 1\nlatency_s = 0.0\n\n'
        '[camera]\ncalibration = "calibration.yaml"\n\n[features]\nkind = "images"\n'
        'index = "images.csv"\n\n[motion]\nkind = "joints"\nfile = "joints.csv"\n'
        'robot = "gantry"\n\n[target]\nfile = "target.toml"\n\n[ground_truth]\n'
        'file = "ground_truth.csv"\n')
    return seq


def joint_order(shuffled: bool) -> tuple[list[str], list[int]]:
    """Joint names as a foreign publisher lists them: shuffled, with two extra joints; and
    the column of each message entry in q (-1: an extra joint)."""
    names = list(AFMA6_JOINT_NAMES)
    if not shuffled:
        return names, list(range(6))
    order = [3, "gripper", 0, 5, 1, "rail", 4, 2]
    return ([names[i] if isinstance(i, int) else f"extra_{i}" for i in order],
            [i if isinstance(i, int) else -1 for i in order])
