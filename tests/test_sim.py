"""Simulator: configuration validation, schedule, determinism, faults."""

from __future__ import annotations

import numpy as np
import pytest

from vsasfm.sim.config import ConfigError, load, parse_override
from vsasfm.sim.scene import build_scene
from vsasfm.sim.sensing import CameraSensor
from vsasfm.sim.simulator import simulate
from vsasfm.vision.intrinsics import CameraIntrinsics


@pytest.mark.parametrize(
    "override, key",
    [
        ("run.bogus=1", "run.bogus"),
        ("nosuch.key=1", "nosuch"),
        ("run.duration_s=-1", "run.duration_s"),
        ('run.duration_s="long"', "run.duration_s"),
        ('run.case="case9"', "run.case"),
        ('robot.name="ur5"', "robot.name"),
        ("gains.nu_T=0.5", "gains.nu_T"),
        ("gains.k_p=0", "gains.k_p"),
        ("gains.k_sigma=-1", "gains.k_sigma"),
        ("run.command_hz=300", "run.command_hz"),
        ("scene.init_translation_m=[1, 2]", "scene.init_translation_m"),
        ('sensing.mode="lidar"', "sensing.mode"),
    ],
)
def test_bad_config_names_the_key(override: str, key: str) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load(overrides=[override], profile="paper")


def test_allowed_values_are_listed() -> None:
    with pytest.raises(ConfigError, match="'case0'"):
        load(overrides=['run.case="x"'], profile="paper")


def test_parse_override_types() -> None:
    assert parse_override("gains.k_p=0.2") == ("gains", "k_p", 0.2)
    assert parse_override("sensing.mode=ideal") == ("sensing", "mode", "ideal")
    assert parse_override("scene.init_translation_m=[0,0,0.1]")[2] == [0, 0, 0.1]


def test_unreachable_initial_pose_is_a_config_error() -> None:
    cfg = load(overrides=["scene.init_translation_m=[0, 0, 0.6]"], profile="paper")
    with pytest.raises(ConfigError, match="scene"):
        build_scene(cfg)


def test_camera_schedule_is_exact_integer_ticks() -> None:
    rng = np.random.default_rng(0)
    cam = CameraSensor(CameraIntrinsics(), 1000, 30.0, 0.0, 0, rng)
    ticks = [cam.capture_tick(k) for k in range(301)]
    assert ticks[:4] == [0, 34, 67, 100]
    assert ticks[300] == 10000  # 10 s later, exactly, no drift
    assert all(b - a in (33, 34) for a, b in zip(ticks, ticks[1:], strict=False))


def _short(case: str, mode: str = "camera", **kw: str) -> dict:
    over = [f'run.case="{case}"', "run.duration_s=0.6", f'sensing.mode="{mode}"']
    over += [f"{k}={v}" for k, v in kw.items()]
    return load(overrides=over, profile="paper")


def test_same_seed_bit_identical() -> None:
    a = simulate(_short("case1", **{"sensing.noise_px": "0.5"}))
    b = simulate(_short("case1", **{"sensing.noise_px": "0.5"}))
    for c in a.trace:
        np.testing.assert_array_equal(a.trace[c], b.trace[c])
    c2 = simulate(_short("case1", **{"sensing.noise_px": "0.5", "run.seed": "7"}))
    assert not np.array_equal(a.trace["xm0"], c2.trace["xm0"])


def test_zero_order_hold_of_commands() -> None:
    r = simulate(_short("case1", "ideal"))
    qd = r.trace["qd0"]
    # the applied command only changes on 100 Hz ticks
    changes = np.nonzero(np.diff(qd) != 0)[0] + 1
    assert len(changes) > 0
    assert np.all(changes % 10 == 0)


def test_feature_leaving_the_image_ends_the_run_cleanly() -> None:
    cfg = _short("case0", "ideal", **{"sensing.margin_px": "300"})
    r = simulate(cfg)
    assert r.summary["end_reason"] == "feature_out_of_image"
    assert r.summary["n_ticks"] == 0


def test_joint_limit_ends_the_run_cleanly() -> None:
    # an unstable gain setting driven into the joint limits: without the avoidance, the
    # guard of (10) and the gantry's velocity/acceleration limits, which would otherwise
    # slow it down or hand it over
    cfg = load(overrides=['run.case="case1"', "run.duration_s=10", 'sensing.mode="ideal"',
                          "gains.k_sigma=3.0", "gains.k_d1=3.0", 'control.joint_limits="off"',
                          "gains.mu_guard=0.0",
                          'robot.velocity_limits="off"', 'robot.acceleration_limits="off"'],
                              profile="paper")
    r = simulate(cfg)
    assert r.summary["end_reason"] == "joint_limit"
    assert np.all(np.isfinite(r.trace["nu"]))
