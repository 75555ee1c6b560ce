"""What a user brings of their own robot world, tried as a new user would: URDFs with xacro
left in them, no links, a wheel without limits off the camera chain, a mimic joint whose
master is locked; ``vsasfm robot`` with a non-finite home or a joint locked twice; a focal
length given in mm; an initial pose unreachable from a singular home. And the kinematics of
the arms of ``example-robot-data`` against Pinocchio's own model of the unreduced file.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from conftest import example_robot_data_dir  # noqa: E402
from vsasfm.errors import ConfigError  # noqa: E402
from vsasfm.geometry import pose_from_tu  # noqa: E402
from vsasfm.robots.describe import cmd_robot, default_camera_frame, describe  # noqa: E402
from vsasfm.robots.urdf import UrdfRobot  # noqa: E402
from vsasfm.robots.urdf_xml import UrdfError, plan_locks, read_urdf  # noqa: E402
from vsasfm.sim.config import load  # noqa: E402
from vsasfm.sim.scene import build_scene  # noqa: E402
from vsasfm.vision.calibration import load_calibration  # noqa: E402

_LIM = '<limit lower="-3" upper="3" velocity="2" effort="10"/>'
_ORIGINS = ("0 0 0.3", "0 0.1 0.2", "0.4 0 0", "0.3 0 0", "0 0.1 0", "0 0 0.1")
_AXES = ("0 0 1", "0 1 0", "0 1 0", "0 0 1", "0 1 0", "0 0 1")


def _arm(extra: str = "", head: str = '<robot name="arm">', j2: str = "") -> str:
    """A 6-joint arm base -> l1 ... l6 -> tool0, ``extra`` appended inside ``<robot>``."""
    names = ["base"] + [f"l{i}" for i in range(1, 7)]
    s = head + "".join(f'<link name="{n}"/>' for n in [*names, "tool0"])
    for i in range(6):
        s += (f'<joint name="j{i + 1}" type="revolute"><parent link="{names[i]}"/>'
              f'<child link="{names[i + 1]}"/><origin xyz="{_ORIGINS[i]}"/>'
              f'<axis xyz="{_AXES[i]}"/>{_LIM}{j2 if i == 1 else ""}</joint>')
    s += ('<joint name="tip" type="fixed"><parent link="l6"/><child link="tool0"/>'
          '<origin xyz="0 0 0.1"/></joint>')
    return s + extra + "</robot>"


def _write(tmp_path: Path, text: str, name: str = "arm.urdf") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ---------------------------------------------------------------------------- reading
def test_a_file_without_links_says_so_not_a_cycle(tmp_path):
    p = _write(tmp_path, '<robot name="x" xmlns:xacro="http://wiki.ros.org/xacro"></robot>')
    with pytest.raises(UrdfError, match=r"has no <link> \(allowed: a URDF describing a robot"):
        read_urdf(p)


@pytest.mark.parametrize("text, what", [
    (_arm('<xacro:arm_macro prefix="x"/>',
          head='<robot name="arm" xmlns:xacro="http://wiki.ros.org/xacro">'),
     r"unexpanded xacro \(<xacro:arm_macro>\)"),
    (_arm(head='<robot name="a" xmlns:xacro="http://www.ros.org/wiki/xacro">'
               '<xacro:property name="L" value="0.3"/>'),
     r"unexpanded xacro \(<xacro:property>\)"),
    (_arm().replace('xyz="0.4 0 0"', 'xyz="${L} 0 0"'),
     r"unexpanded xacro expression \(<origin xyz='\$\{L\} 0 0'>\)"),
], ids=["macro", "property", "expression"])
def test_xacro_left_in_a_urdf_is_refused_saying_how_to_expand_it(tmp_path, text, what):
    """A macro call would have been dropped silently (its links missing from the arm)."""
    p = _write(tmp_path, text)
    with pytest.raises(UrdfError, match=what + r": expand it first: xacro arm\.urdf > "
                                               r"arm_expanded\.urdf, or name it arm\.urdf"
                                               r"\.xacro"):
        read_urdf(p)


def test_an_exported_urdf_keeping_the_xacro_namespace_reads(tmp_path):
    p = _write(tmp_path, _arm(head='<robot name="arm" xmlns:xacro="http://wiki.ros.org/xacro">'))
    assert len(read_urdf(p).joints) == 7


def test_a_joint_without_usable_limits_off_the_chain_is_locked(tmp_path):
    """A wheel declared revolute without lower/upper (URDF: both 0) refused the whole file
    (centauro of example-robot-data); off the camera chain it is locked like any joint
    there, on the chain it is still refused, naming it."""
    wheel = ('<link name="wheel"/><joint name="wheel_joint" type="revolute"><parent '
             'link="base"/><child link="wheel"/><limit velocity="5" effort="1"/></joint>'
             '<link name="w2"/><joint name="w2_joint" type="prismatic"><parent link="base"/>'
             '<child link="w2"/></joint>')
    p = _write(tmp_path, _arm(wheel))
    r = UrdfRobot(p, "tool0")
    assert r.joint_names == tuple(f"j{i}" for i in range(1, 7))
    assert r.locked_joints["wheel_joint"] == 0.0 and r.locked_joints["w2_joint"] == 0.0
    with pytest.raises(UrdfError, match=r"joint 'wheel_joint' has limits \[0\.0, 0\.0\] .*on "
                                        r"the chain to 'wheel'"):
        UrdfRobot(p, "wheel")
    with pytest.raises(UrdfError, match=r"joint 'w2_joint' \(prismatic\) has no <limit>"):
        UrdfRobot(p, "w2")
    assert default_camera_frame(p) == "tool0"


def test_a_mimic_of_a_missing_joint_off_the_chain_is_locked(tmp_path):
    """alex_psyonic_hands of example-robot-data: a finger mimics 'index_q1', a joint the file
    does not have (Pinocchio ignores it); the whole file was refused for it."""
    finger = ('<link name="f1"/><joint name="fj" type="revolute"><parent link="l6"/><child '
              f'link="f1"/>{_LIM}<mimic joint="index_q1" multiplier="1.05"/></joint>')
    p = _write(tmp_path, _arm(finger))
    assert UrdfRobot(p, "tool0").locked_joints == {"fj": 0.0}
    with pytest.raises(UrdfError, match=r"joint 'fj' mimics 'index_q1', which is not a joint "
                                        r"of the file; it is on the chain to 'f1'"):
        UrdfRobot(p, "f1")


def test_a_mimic_joint_on_the_chain_follows_its_locked_master(tmp_path):
    """The refusal says "lock it or its master": locking the master locks the mimic at
    multiplier x master + offset (it refused before), and the pose is Pinocchio's with both
    joints at those values."""
    p = _write(tmp_path, _arm(j2='<mimic joint="j1" multiplier="-2" offset="0.1"/>'))
    with pytest.raises(UrdfError, match=r"joint 'j2' mimics 'j1' on the chain"):
        UrdfRobot(p, "tool0")
    r = UrdfRobot(p, "tool0", locked_joints={"j1": 0.3})
    assert r.joint_names == ("j3", "j4", "j5", "j6")
    assert r.locked_joints["j2"] == pytest.approx(-2 * 0.3 + 0.1)
    assert "mimics 'j1'" in r.lock_reasons["j2"]
    full = pin.buildModelFromUrdf(str(p))
    d = full.createData()
    q = np.array([0.4, -0.2, 0.7, 0.1])
    qf = np.concatenate([[0.3, -0.5], q])
    pin.framesForwardKinematics(full, d, qf)
    fid = full.getFrameId("tool0", pin.FrameType.BODY)
    np.testing.assert_allclose(r.camera_pose(q), d.oMf[fid].homogeneous, atol=1e-12)
    # an active master: still refused
    with pytest.raises(UrdfError, match=r"mimics 'j1' on the chain"):
        plan_locks(read_urdf(p), "tool0", {"j3": 0.0})


def test_the_default_camera_frame_passes_over_a_chain_that_cannot_be_driven(tmp_path):
    """The tip of the longest chain was a finger on a mimic joint (romeo of
    example-robot-data): ``vsasfm robot`` then refused the file it was asked to describe."""
    fingers = ('<link name="f1"/><link name="f2"/><link name="f3"/>'
               f'<joint name="fj1" type="revolute"><parent link="l6"/><child link="f1"/>{_LIM}'
               '</joint><joint name="fj2" type="revolute"><parent link="f1"/><child link="f2"/>'
               f'{_LIM}<mimic joint="fj1"/></joint><joint name="fj3" type="revolute"><parent '
               f'link="f2"/><child link="f3"/>{_LIM}</joint>')
    p = _write(tmp_path, _arm(fingers).replace('name="tool0"', 'name="wrist_end"')
               .replace('link="tool0"', 'link="wrist_end"'))
    assert default_camera_frame(p) == "f1"  # f2, f3 (8 and 9 joints) hang on the mimic fj2
    assert "camera frame: f1" in describe(p)


# ---------------------------------------------------------------------------- vsasfm robot
def _args(urdf: Path, *, home_q: str | None = None, lock: tuple[str, ...] = ()):
    return argparse.Namespace(urdf=str(urdf), camera_frame="tool0", home_q=home_q,
                              lock=list(lock))


def test_robot_command_refuses_a_non_finite_home_and_a_joint_locked_twice(tmp_path):
    """``--home-q 0,0,0,0,0,nan`` was a LinAlgError traceback (SVD of a NaN Jacobian);
    ``--lock j1=1 --lock j1=2`` kept the last value silently."""
    p = _write(tmp_path, _arm())
    with pytest.raises(ConfigError, match=r"--home-q: .* has a non-finite value \(allowed: 6 "
                                          r"finite joint values"):
        cmd_robot(_args(p, home_q="0,1,1,1,1,nan"))
    with pytest.raises(ConfigError, match=r"--home-q: joint\(s\) outside their limits \(j6 = 9 "
                                          r"not in \[-3, 3\]\)"):
        cmd_robot(_args(p, home_q="0,1,1,1,1,9"))
    with pytest.raises(ConfigError, match=r"--lock: 'j1' is given twice"):
        cmd_robot(_args(p, lock=("j1=1", "j1=2")))
    # three joints: not "near singular: choose another scene.home_q" (no home would do)
    assert describe(p, "l3").rstrip().endswith("(near singular at any home: 3 active joints, "
                                               "fewer than the 6 that move the camera in every "
                                               "direction)")


# ---------------------------------------------------------------------------- the camera
def test_a_focal_length_in_mm_is_refused(tmp_path):
    """fx = 3.6 (the lens's focal length in mm, not px) or 1e-9: accepted before; the run
    then ended at its first ticks in a numerical fault (a NaN command) or ran a 178 deg
    camera. Both the calibration file and ``sensing.px / py`` need >= 1/100 of the image."""
    cal = tmp_path / "cam.yaml"
    cal.write_text("image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                   "  data: [3.6, 0.0, 319.5, 0.0, 3.6, 239.5, 0.0, 0.0, 1.0]\n"
                   "distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n"
                   "  cols: 5\n  data: [0.0, 0.0, 0.0, 0.0, 0.0]\n")
    with pytest.raises(ConfigError, match=r"camera_matrix: focal lengths fx = 3\.6, fy = 3\.6 "
                                          r"px \(allowed: at least 6\.4 px"):
        load_calibration(cal)
    cal.write_text(cal.read_text().replace("3.6", "6.4"))
    assert load_calibration(cal).intrinsics.px == 6.4
    for key in ("px", "py"):
        with pytest.raises(ConfigError, match=rf"sensing\.{key}: 3\.6 px is too short a focal "
                                              r"length for the 640x480 image \(allowed: at "
                                              r"least 6\.4 px"):
            load(None, [f"sensing.{key}=3.6"])
        # below 1 px whatever the image: the key's own bound answers first
        with pytest.raises(ConfigError, match=rf"sensing\.{key}: 1e-09 is not allowed "
                                              r"\(allowed: >= 1\)"):
            load(None, [f"sensing.{key}=1e-9"])
    load(None, ["sensing.px=6.4", "sensing.width=320", "sensing.u0=160"])


# ---------------------------------------------------------------------------- the scene
def test_an_unreachable_start_from_a_singular_home_says_the_home_is_singular():
    """The UR5e stretched out (all zeros: a home a user may well type): the IK cannot reach
    the start; the error said only "dls_ik did not converge", and named 'the urdf'."""
    cfg = load(None, ['robot.name="urdf"', 'robot.urdf="package:ur5e.urdf"',
                      'robot.camera_frame="camera"', "scene.home_q=[0, 0, 0, 0, 0, 0]",
                      "scene.init_translation_m=[-0.05, 0.05, -0.15]"])
    with pytest.raises(ConfigError, match=r"not reachable by the robot 'urdf:.*'.*; the home "
                                          r"configuration \[0\. 0\. 0\. 0\. 0\. 0\.\] is "
                                          r"singular \(J_C singular values"):
        build_scene(cfg)


# ---------------------------------------------------------------------------- Pinocchio oracle
ERD = example_robot_data_dir()

#: URDF, camera frame, more joints locked: arms alone, arms on a humanoid / mobile base /
#: quadruped (most joints locked off the chain), continuous joints (Kinova), locks on the
#: chain and of a prismatic torso.
ORACLE = [
    ("panda_description/urdf/panda.urdf", "panda_hand_tcp", {"panda_joint7": 0.785}),
    ("panda_description/urdf/panda.urdf", "panda_leftfinger", {"panda_finger_joint1": 0.02}),
    ("ur_description/urdf/ur10_robot.urdf", "tool0", {}),
    ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", {"j2s6s200_joint_1": 2.5}),
    ("so_arm_description/urdf/so100.urdf", "jaw", {}),
    ("tiago_description/robots/tiago.urdf", "arm_tool_link", {"torso_lift_joint": 0.2}),
    ("pr2_description/urdf/pr2.urdf", "r_gripper_tool_frame", {"r_forearm_roll_joint": 1.3}),
    ("anymal_b_simple_description/robots/anymal-kinova.urdf", "j2s6s200_end_effector", {}),
    ("talos_data/robots/talos_full_v2.urdf", "gripper_right_base_link", {}),
    ("centauro_description/urdf/centauro.urdf", "arm1_8", {}),
]


@pytest.mark.skipif(ERD is None, reason="example-robot-data not installed")
@pytest.mark.parametrize("urdf, frame, locked", ORACLE, ids=[f"{Path(u).stem}:{f}"
                                                             for u, f, _ in ORACLE])
def test_camera_pose_and_jacobian_match_pinocchio_on_the_unreduced_file(urdf, frame, locked):
    """At 10 random configurations, with a hand-eye ``eMc``: ``camera_pose`` and ``J_C`` of
    the reduced arm (joints off the chain locked, ``locked`` folded into the origins) are
    those of Pinocchio's model of the whole file with every joint at its value, to 1e-12."""
    assert ERD is not None
    E = pose_from_tu([0.01, -0.02, 0.05], np.radians([10.0, -20.0, 90.0]))
    r = UrdfRobot(ERD / urdf, frame, eMc=E, locked_joints=locked)
    full = pin.buildModelFromUrdf(str(ERD / urdf))
    d = full.createData()
    fid = (full.getFrameId(frame, pin.FrameType.BODY)
           if full.existFrame(frame, pin.FrameType.BODY) else full.getFrameId(frame))
    Xe = pin.SE3(E[:3, :3].copy(), E[:3, 3].copy())
    cols = [full.joints[full.getJointId(n)].idx_v for n in r.joint_names]
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = r.random_q(rng)
        qf = pin.neutral(full)
        for name, val in [*r.locked_joints.items(), *zip(r.joint_names, q, strict=True)]:
            jm = full.joints[full.getJointId(name)]
            if jm.nq == 2:
                qf[jm.idx_q:jm.idx_q + 2] = (math.cos(val), math.sin(val))
            else:
                qf[jm.idx_q] = val
        pin.framesForwardKinematics(full, d, qf)
        pin.computeJointJacobians(full, d, qf)
        np.testing.assert_allclose(r.camera_pose(q), (d.oMf[fid] * Xe).homogeneous, atol=1e-12)
        J = Xe.inverse().action @ pin.getFrameJacobian(full, d, fid, pin.LOCAL)
        np.testing.assert_allclose(r.camera_jacobian(q), J[:, cols], atol=1e-12)


def test_ik_failure_says_where_it_stopped(tmp_path):
    """A start only reachable across a joint limit: the message names the joint the
    clipping held (it said "unreachable, or only across a joint limit" alone)."""
    from vsasfm.robots.ik import dls_ik

    r = UrdfRobot(_write(tmp_path, _arm()), "tool0")
    q_goal = np.array([3.4, 1.0, 1.0, 1.0, 1.0, 1.0])  # j1 past its limit, 3
    target = r.camera_pose(q_goal)
    with pytest.raises(ValueError, match=r"only across a joint limit; stopped with joint\(s\) "
                                         r"\['j1'\] at their limits"):
        dls_ik(r, target, np.array([2.9, 1.0, 1.0, 1.0, 1.0, 1.0]), max_iter=100)
    # two joints cannot reach a pose off their 2-dimensional set: said as such, not as a
    # "singular configuration" with sigma_min / sigma_max = 1
    r2 = UrdfRobot(_write(tmp_path, _arm(), "arm2.urdf"), "l2")
    target = r2.camera_pose(np.array([0.1, 0.2])) @ pose_from_tu([0.05, 0.0, 0.0], [0.0] * 3)
    with pytest.raises(ValueError, match=r"the robot has 2 joint\(s\) driving the camera, fewer "
                                         r"than the 6 a pose needs\)$"):
        dls_ik(r2, target, np.array([0.1, 0.2]), max_iter=50)


def test_numpy_scalars_are_numbers_for_locks_and_acceleration_limits(tmp_path):
    """Values taken from a float32 / int array were refused as "expected a finite number,
    got np.float32(0.1)" (only Python's int and float, and float64 by inheritance, passed)."""
    p = _write(tmp_path, _arm())
    r = UrdfRobot(p, "tool0", locked_joints={"j1": np.float32(0.25)},
                  acceleration_limits={"j2": np.float32(3.0), "j3": np.int64(4)})
    assert r.locked_joints["j1"] == 0.25
    assert list(r.acceleration_limits()[:2]) == [3.0, 4.0]
    with pytest.raises(UrdfError, match=r"locked_joints: j1: expected a finite number"):
        UrdfRobot(p, "tool0", locked_joints={"j1": np.bool_(True)})


def test_a_folder_or_an_unknown_shipped_name_says_what_is_allowed(tmp_path):
    with pytest.raises(UrdfError, match=r"is a folder \(allowed: a \.urdf or \.xacro file\)"):
        UrdfRobot(tmp_path, "tool0")
    with pytest.raises(UrdfError, match=r"no such file .*nope\.urdf' \(allowed: a path, or a "
                                        r"shipped URDF: package:afma6\.urdf, .*package:ur5e"):
        UrdfRobot("package:nope.urdf", "tool0")


def test_a_camera_info_message_echoed_by_ros2_is_a_calibration(tmp_path):
    """``ros2 topic echo --once /camera_info > cam.yaml``: the message's fields (width,
    height, k, d) and its closing ``---``; it was "image_width: missing" / "not valid YAML
    (expected a single document in the stream)"."""
    msg = ("header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: camera\nheight: 480\n"
           "width: 640\ndistortion_model: plumb_bob\nd:\n- -0.28\n- 0.09\n- 0.0008\n"
           "- -0.0005\n- 0.0\nk:\n- 600.0\n- 0.0\n- 319.5\n- 0.0\n- 600.0\n- 239.5\n- 0.0\n"
           "- 0.0\n- 1.0\nr: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n"
           "p: [600.0, 0.0, 319.5, 0.0, 0.0, 600.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0]\n"
           "binning_x: 0\nbinning_y: 0\n---\n")
    p = tmp_path / "cam.yaml"
    p.write_text(msg)
    ship = load_calibration("package:wide_lens_ros.yaml")
    cal = load_calibration(p)
    assert cal.intrinsics == ship.intrinsics and cal.dist == ship.dist
    p.write_text(msg.replace("plumb_bob", "equidistant"))
    with pytest.raises(ConfigError, match=r"distortion_model: 'equidistant' is not supported"):
        load_calibration(p)
    # rational_polynomial without its rational terms is plumb_bob (as a bag's camera_info)
    p.write_text(msg.replace("plumb_bob", "rational_polynomial")
                 .replace("- 0.0\nk:", "- 0.0\n- 0.0\n- 0.0\n- 0.0\nk:"))
    assert load_calibration(p).dist == ship.dist
    p.write_text(msg.replace("plumb_bob", "rational_polynomial")
                 .replace("- 0.0\nk:", "- 0.0\n- 0.1\n- 0.0\n- 0.0\nk:"))
    with pytest.raises(ConfigError, match=r"distortion_coefficients: 8 values .*only with "
                                          r"zeros past k3"):
        load_calibration(p)
    p.write_text(msg + msg)
    with pytest.raises(ConfigError, match=r"2 YAML documents \(allowed: one camera_info"):
        load_calibration(p)


def test_a_given_singular_home_is_said_once_not_refused(caplog):
    """The UR5e with its wrist axes aligned (wrist_2 = 0) at the goal: the run is the user's
    choice and may converge, but a start at the goal left the image in 0.8 s with nothing
    pointing at the singularity; it is now said on the vsasfm logger, once."""
    over = ['robot.name="urdf"', 'robot.urdf="package:ur5e.urdf"', 'robot.camera_frame="camera"',
            "scene.home_q=[0.0, -1.571, 1.571, -1.571, 0.0, 0.0]",
            "scene.init_translation_m=[-0.05, 0.05, -0.15]", "scene.init_rotation_deg=[5, 5, 60]"]
    with caplog.at_level("WARNING", logger="vsasfm"):
        build_scene(load(None, over))
        build_scene(load(None, over))
    said = [r.getMessage() for r in caplog.records if "near a singular" in r.getMessage()]
    assert len(said) == 1 and said[0].startswith("vsasfm: scene.home_q: [ 0.    -1.571")
    caplog.clear()
    with caplog.at_level("WARNING", logger="vsasfm"):  # the ordinary home: nothing said
        build_scene(load(None, [*over[:3], "scene.home_q=[0.0, -1.571, 1.571, -1.571, -1.571, "
                                           "0.0]"]))
    assert not [r for r in caplog.records if "singular" in r.getMessage()]


# ---------------------------------------------------------------------------- a user's robot
class _Failing:
    """The 7-dof test robot whose pose or ``J_C`` turns NaN once the telescope joint has
    moved 1 mm (a user's kinematics library failing mid-run)."""

    def __init__(self, what: str) -> None:
        from robot7 import TelescopicAfma6

        self._r, self._what = TelescopicAfma6(), what
        self.name, self.n_dof, self.nq = "failing", 7, 7
        self.armed = False  # the scene's inverse kinematics first, with good kinematics

    def __getattr__(self, name):
        return getattr(self._r, name)

    def _bad(self, q) -> bool:
        return self.armed and abs(float(q[6]) - self.q6) > 1e-3

    def camera_pose(self, q):
        M = self._r.camera_pose(q)
        if self._what == "pose" and self._bad(q):
            M[0, 0] = np.nan  # only the rotation: the projected depths stay finite
        return M

    def camera_jacobian(self, q):
        J = self._r.camera_jacobian(q)
        if self._what == "jacobian" and self._bad(q):
            J[2, 3] = np.nan
        return J


@pytest.mark.parametrize("engine", ["fast", "reference"])
@pytest.mark.parametrize("what", ["pose", "jacobian"])
def test_a_robot_whose_kinematics_turn_nan_ends_the_run_without_nan_rows(what, engine):
    """The run ended numerical_fault, but the fused engine's trace kept the rows logged
    before the kernel saw the fault (NaN features for up to a frame period), its detail
    blamed "s"; the stepped engine logged NaN features until the next frame."""
    from vsasfm.sim.simulator import simulate

    cfg = load(None, ["run.duration_s=1.5", f'run.engine="{engine}"',
                      "scene.init_translation_m=[0.0, 0.0, -0.03]",
                      "scene.init_rotation_deg=[0.0, 0.0, 10.0]", 'sensing.mode="camera"'])
    robot = _Failing(what)
    scene = build_scene(cfg, robot=robot)
    robot.q6, robot.armed = float(scene.q0[6]), True
    r = simulate(cfg, scene=scene)
    assert r.summary["end_reason"] == "numerical_fault"
    named = {("pose", "fast"): "the robot's camera_pose(q) is not finite at q = ",
             ("pose", "reference"): "the robot's camera_pose(q) is not finite at q = ",
             ("jacobian", "fast"): "the robot's camera_jacobian(q) is not finite at q = ",
             ("jacobian", "reference"): "J_C: contains NaN or infinite values"}
    assert named[what, engine] in r.summary["end_detail"]
    assert len(r.trace["t"]) > 10
    assert all(np.all(np.isfinite(v)) for v in r.trace.values())


def test_a_mistyped_camera_frame_of_a_large_robot_gets_the_closest_names(tmp_path):
    """A humanoid's 119 frames made a 2800-character line; past 40 frames the message gives
    the closest names and where to list the rest."""
    many = "".join(f'<link name="x{i}"/><joint name="xj{i}" type="fixed"><parent link="base"/>'
                   f'<child link="x{i}"/></joint>' for i in range(40))
    p = _write(tmp_path, _arm(many))
    with pytest.raises(UrdfError, match=r"'tool9' is not a frame of .* \(closest: tool0[,;].* "
                                        r"frames, listed by vsasfm robot arm\.urdf\)$"):
        UrdfRobot(p, "tool9")
    with pytest.raises(UrdfError, match=r"\(frames: base, j1, "):
        UrdfRobot(_write(tmp_path, _arm(), "small.urdf"), "tool9")


def test_no_default_home_for_fewer_than_six_joints_says_why():
    """Two joints of the Panda locked: the middle of the other ranges was refused as "a
    singular configuration" with every singular value near 1."""
    cfg = load(None, ['robot.name="urdf"', 'robot.urdf="package:panda.urdf"',
                      'robot.camera_frame="camera"',
                      "robot.locked_joints={panda_joint1 = 0.0, panda_joint2 = -0.785}"])
    with pytest.raises(ConfigError, match=r"scene\.home_q: not set, and the robot has 5 active "
                                          r"joint\(s\) \(panda_joint3, .*fewer than the 6 that "
                                          r"move a camera in every direction"):
        build_scene(cfg)


def test_a_target_too_far_to_be_seen_says_how_large_it_is_in_the_image():
    """The 0.25 m square 100 m away (2 px wide) was refused as "singular ... allowed: a target
    whose points are not collinear", which it is."""
    with pytest.raises(ConfigError, match=r"scene\.side_m: the interaction matrix at the "
                                          r"desired pose is singular .*; the target spans 2\.12 "
                                          r"px of the image there\); allowed: .*large enough in "
                                          r"the image at scene\.z_star_m"):
        build_scene(load(None, ["scene.z_star_m=100"]))
