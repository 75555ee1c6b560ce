"""Every fault of a URDF a user brings is one line on stderr, exit 2, nothing written.

Each case edits a copy of the shipped UR5e URDF (or writes a small one) and runs
``vsasfm run`` on it (``vsasfm robot`` where noted); the run stops before the first tick
(the scene or the plant is refused), so no kernel runs here. What is read and works (a
``<transmission>`` block, a mimic finger, a massless kinematic URDF on the MuJoCo plant, a
``.xacro``) is checked in :mod:`tests.test_urdf_reading`.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("pinocchio")

import vsasfm  # noqa: E402
from vsasfm.cli import main  # noqa: E402
from vsasfm.robots.urdf_xml import MAX_LINKS  # noqa: E402

URDF_DIR = Path(vsasfm.__file__).parent / "robots" / "urdf"
UR5E = (URDF_DIR / "ur5e.urdf").read_text()
HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None
SCENARIO = Path(vsasfm.__file__).parent / "configs" / "ur5e.toml"


def chain_urdf(n_links: int) -> str:
    """A serial chain of ``n_links`` links (revolute joints about z, 0.1 m apart)."""
    links = "".join(f'<link name="l{i}"/>' for i in range(n_links))
    joints = "".join(
        f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
        f'<origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>'
        f'<limit lower="-1" upper="1" velocity="1" effort="1"/></joint>'
        for i in range(1, n_links))
    return f'<?xml version="1.0"?><robot name="chain">{links}{joints}</robot>'


def _sub(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


_WRIST3 = '<joint name="wrist_3_joint" type="revolute">'
_MESH = ('<collision><geometry><mesh filename="package://my_arm_description/meshes/'
         'wrist3.stl"/></geometry></collision>')

#: id -> (URDF text, extra --set overrides, the message expected (regex)).
FAULTS: dict[str, tuple[str, list[str], str]] = {
    "too_many_links": (chain_urdf(MAX_LINKS + 1), ['robot.camera_frame="l5"'],
                       rf"robot\.urdf: .* has {MAX_LINKS + 1} links \(allowed: at most "
                       rf"{MAX_LINKS}\)"),
    "two_parents": (_sub(UR5E, "</robot>", '<joint name="extra" type="fixed"><parent '
                         'link="base_link"/><child link="wrist_3_link"/></joint></robot>'),
                    [], r"robot\.urdf: .*link 'wrist_3_link' has two parents \(joints "
                        r"'wrist_3_joint' and 'extra'"),
    "axis_zero": (re.sub(r'(<joint name="elbow_joint"[\s\S]*?<axis xyz=")[^"]*', r"\g<1>0 0 0",
                         UR5E, count=1), [],
                  r"robot\.urdf: .*joint 'elbow_joint' has axis '0 0 0' \(allowed: a nonzero"),
    "velocity_zero": (re.sub(r'(<joint name="elbow_joint"[\s\S]*?velocity=")[^"]*', r"\g<1>0",
                             UR5E, count=1), [],
                      r"robot\.urdf: .*joint 'elbow_joint' has velocity=\"0\" \(a joint that "
                      r"cannot move; allowed: its velocity limit > 0, or lock it"),
    "mimic_on_chain": (_sub(UR5E, _WRIST3, _WRIST3 + '<mimic joint="wrist_2_joint"/>'), [],
                       r"robot\.urdf: .*joint 'wrist_3_joint' mimics 'wrist_2_joint' on the "
                       r"chain to 'camera' .*lock it or 'wrist_2_joint' with "
                       r"robot\.locked_joints"),
    "floating": (_sub(UR5E, _WRIST3, '<joint name="wrist_3_joint" type="floating">'), [],
                 r"robot\.urdf: .*joint 'wrist_3_joint' has type 'floating'; allowed: "),
    "parser_noise": (_sub(UR5E, '<mass value="', '<mass value="heavy'), [],
                     r"robot\.urdf: .*Pinocchio cannot read it \(.*heavy"),
    "home_q_length": (UR5E, ["scene.home_q=[0.0, -1.571, 1.571, -1.571, -1.571, 0.0, 0.0]"],
                      r"scene\.home_q: has 7 values but robot 'urdf:ur5e' has 6 active joints "
                      r"\(shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, "
                      r"wrist_2_joint, wrist_3_joint\)"),
    # a 7th joint (the camera's, about z): the default home (scene.home_q not set) is the
    # middle of the ranges, the UR5e stretched out (singular)
    "home_default_singular": (
        _sub(UR5E, '<joint name="camera_joint" type="fixed">',
             '<joint name="camera_joint" type="revolute"><axis xyz="0 0 1"/>'
             '<limit lower="-1" upper="1" velocity="1" effort="1"/>'),
        ["scene.home_q=[0.0, -0.1, 0.4, 0.0, 0.15, 0.0]"],
        r"scene\.home_q: not set, and the default home \(the middle of the joint ranges, "
        r".*\) is a singular configuration of the camera Jacobian .*allowed: a list of 7 "
        r"joint values \(shoulder_pan_joint, "),
    "locked_unknown": (UR5E, ["robot.locked_joints={gripper = 0.0}"],
                       r"robot\.locked_joints: 'gripper' is not a moving joint of .* "
                       r"\(allowed: shoulder_pan_joint, "),
    "locked_out_of_range": (UR5E, ["robot.locked_joints={wrist_3_joint = 9.0}"],
                            r"robot\.locked_joints: wrist_3_joint = 9.0 is outside its range"),
    "accel_length": (UR5E, ["robot.acceleration_limits=[1.0, 2.0]"],
                     r"robot\.acceleration_limits: 2 values for 6 active joints "
                     r"\(shoulder_pan_joint, "),
    "accel_unknown_joint": (UR5E, ["robot.acceleration_limits={elbow = 3.0}"],
                            r"robot\.acceleration_limits: 'elbow' is not an active joint"),
    "accel_not_positive": (UR5E, ["robot.acceleration_limits={elbow_joint = 0.0}"],
                           r"robot\.acceleration_limits: .*not allowed \(allowed: 'saturate', "
                           r"'off', a list of numbers > 0 or a table"),
}
if HAS_MUJOCO:
    FAULTS.update({
        "mujoco_missing_mesh": (_sub(UR5E, '<link name="wrist_3_link">',
                                     '<link name="wrist_3_link">' + _MESH),
                                ['robot.plant="mujoco"'],
                                r"robot\.urdf: .*link 'wrist_3_link': mesh 'package://"
                                r"my_arm_description/meshes/wrist3\.stl' not found .*"
                                r"robot\.package_dirs, or robot\.meshes = false"),
        "mujoco_negative_mass": (_sub(UR5E, '<mass value="', '<mass value="-'),
                                 ['robot.plant="mujoco"'],
                                 r"robot\.urdf: .*link '\w+' has mass -[\d.]+ \(allowed: a "
                                 r"finite mass >= 0 kg\)"),
    })


def _run(tmp_path: Path, urdf_text: str, overrides: list[str]) -> tuple[int, str, Path]:
    p = tmp_path / "arm.urdf"
    p.write_text(urdf_text)
    out = tmp_path / "out"
    argv = ["run", str(SCENARIO), "--out", str(out), "--set", f'robot.urdf="{p}"',
            "--set", 'sensing.mode="ideal"', "--set", "run.duration_s=0.01"]
    if "chain" in urdf_text[:80]:
        argv += ["--set", "scene.home_q=[0.1, 0.1, 0.1, 0.1, 0.1]"]
    for o in overrides:
        argv += ["--set", o]
    return main(argv), "", out


@pytest.mark.parametrize("case", list(FAULTS))
def test_fault_is_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    text, over, expected = FAULTS[case]
    rc, _, out = _run(tmp_path, text, over)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1, err
    assert re.search(expected, err[0]), err[0]
    assert not out.exists()


def test_parser_noise_is_captured_not_printed(tmp_path):
    """Pinocchio's C++ parser prints its own complaint on file descriptor 2: it is captured
    into the one-line message, nothing else reaches the terminal."""
    p = tmp_path / "arm.urdf"
    p.write_text(FAULTS["parser_noise"][0])
    r = subprocess.run([sys.executable, "-m", "vsasfm.cli", "robot", str(p), "--camera-frame",
                        "camera"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vsasfm: error: URDF: "), r.stderr
    assert "Pinocchio cannot read it" in lines[0] and r.stdout == ""


def test_robot_command_faults(tmp_path, capsys):
    p = tmp_path / "arm.urdf"
    p.write_text(UR5E)
    for argv, expected in (
        ([str(tmp_path / "nope.urdf")], r"URDF: no such file"),
        ([str(p), "--camera-frame", "lens"], r"--camera-frame: 'lens' is not a frame"),
        ([str(p), "--camera-frame", "camera", "--home-q", "0,1"],
         r"--home-q: 2 values for 6 active joints"),
        ([str(p), "--lock", "wrist_3_joint"], r"--lock: expected JOINT=VALUE"),
    ):
        assert main(["robot", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and re.search(expected, err[0]), err
