"""What vsasfm reads of a URDF a user brings (self-contained: small URDFs written here and the
shipped ones): the kinematic tree only, the joints locked off the camera chain and at given
values (checked against Pinocchio's full model), a ``.xacro``, limits by joint name,
``package://`` lookup, the MuJoCo plant's supplied inertias and meshes, the configuration
keys' round trip, and the smallest robot object the loop accepts."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

import vsasfm  # noqa: E402
from vsasfm.robots.urdf import KNOWN_AMAX, UrdfError, UrdfRobot  # noqa: E402
from vsasfm.robots.urdf_xml import read_urdf, resolve_package_uri  # noqa: E402
from vsasfm.sim.config import ConfigError, load, to_toml, typed  # noqa: E402

URDF_DIR = Path(vsasfm.__file__).parent / "robots" / "urdf"
HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None
HAS_XACRO = importlib.util.find_spec("xacro") is not None

#: A 3-joint arm with a two-finger hand (one finger mimics the other), a ROS package's
#: extras (transmission, gazebo, ros2_control) and a mesh.
HAND_ARM = """<?xml version="1.0"?>
<robot name="hand_arm">
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="base"/>
  <link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l2"><inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01"
    ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="l3"><inertial><mass value="0.5"/><inertia ixx="0.005" iyy="0.005" izz="0.005"
    ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="package://hand_arm_description/meshes/l3.dae"/>
    </geometry><material name="grey"/></visual></link>
  <link name="tool"/>
  <link name="finger_a"><inertial><mass value="0.01"/><inertia ixx="1e-5" iyy="1e-5"
    izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="finger_b"><inertial><mass value="0.01"/><inertia ixx="1e-5" iyy="1e-5"
    izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" velocity="1.5" effort="10"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.2" rpy="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" velocity="1.5" effort="10"/></joint>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.1 0 0.25" rpy="0 0.2 0.1"/><axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.2" velocity="0.3" effort="10"/></joint>
  <joint name="tool_joint" type="fixed"><parent link="l3"/><child link="tool"/>
    <origin xyz="0 0 0.1" rpy="3.14159 0 0"/></joint>
  <joint name="finger_a_joint" type="prismatic"><parent link="l3"/><child link="finger_a"/>
    <axis xyz="0 1 0"/><limit lower="0.005" upper="0.04" velocity="0.2" effort="5"/></joint>
  <joint name="finger_b_joint" type="prismatic"><parent link="l3"/><child link="finger_b"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.04" velocity="0.2" effort="5"/>
    <mimic joint="finger_a_joint" multiplier="1" offset="0"/></joint>
  <transmission name="j1_trans"><type>transmission_interface/SimpleTransmission</type>
    <joint name="j1"><hardwareInterface>hardware_interface/EffortJointInterface
    </hardwareInterface></joint><actuator name="j1_motor"/></transmission>
  <gazebo reference="l1"><material>Gazebo/Grey</material></gazebo>
  <ros2_control name="hw" type="system"><joint name="j2"><command_interface name="velocity"/>
    </joint></ros2_control>
</robot>
"""


@pytest.fixture
def hand_arm(tmp_path) -> Path:
    p = tmp_path / "hand_arm_description" / "urdf" / "hand_arm.urdf"
    p.parent.mkdir(parents=True)
    p.write_text(HAND_ARM)
    return p


def _full_model_pose(path: Path, q_full: dict[str, float], frame: str) -> np.ndarray:
    m = pin.buildModelFromUrdf(str(path))
    d = m.createData()
    q = pin.neutral(m)
    for name, v in q_full.items():
        q[m.joints[m.getJointId(name)].idx_q] = v
    pin.framesForwardKinematics(m, d, q)
    return d.oMf[m.getFrameId(frame)].homogeneous


def test_only_the_tree_counts_and_the_hand_is_locked(hand_arm):
    """Transmission, gazebo and ros2_control blocks do not count; the fingers are off the
    chain to the tool: locked at their neutral (0 clipped into the range: finger_a at its
    lower limit 0.005; the mimic finger at multiplier x that + offset)."""
    r = UrdfRobot(hand_arm, "tool")
    assert r.joint_names == ("j1", "j2", "j3") and r.n_dof == r.nq == 3
    assert r.locked_joints == {"finger_a_joint": 0.005, "finger_b_joint": 0.005}
    assert r.lock_reasons["finger_a_joint"] == "does not move the camera frame"
    assert "mimics 'finger_a_joint'" in r.lock_reasons["finger_b_joint"]
    assert r.joint_report()["active_joints"] == ["j1", "j2", "j3"]
    np.testing.assert_array_equal(r.velocity_limits(), [1.5, 1.5, 0.3])
    q = np.array([0.4, -0.7, 0.05])
    ref = _full_model_pose(hand_arm, {"j1": 0.4, "j2": -0.7, "j3": 0.05}, "tool")
    np.testing.assert_allclose(r.camera_pose(q), ref, atol=1e-12)
    # a camera on a finger: the finger's joint is on the chain and active
    rf = UrdfRobot(hand_arm, "finger_a")
    assert rf.joint_names == ("j1", "j2", "j3", "finger_a_joint")


@pytest.mark.parametrize("locked", [{"j2": 0.6}, {"j3": 0.15}, {"j1": -1.2, "j3": -0.05}])
def test_locked_joints_fold_into_the_origin_exactly(hand_arm, locked):
    """robot.locked_joints at nonzero values (a revolute, a prismatic): pose and Jacobian
    equal the full model's with those joints at the values."""
    r = UrdfRobot(hand_arm, "tool", locked_joints=locked)
    assert set(r.joint_names) == {"j1", "j2", "j3"} - set(locked)
    full = {"j1": 0.3, "j2": -0.4, "j3": 0.1} | locked
    q = np.array([full[j] for j in r.joint_names])
    np.testing.assert_allclose(r.camera_pose(q), _full_model_pose(hand_arm, full, "tool"),
                               atol=1e-12)
    h = 1e-6
    J = r.camera_jacobian(q)
    for i in range(r.n_dof):
        dq = np.zeros(r.n_dof)
        dq[i] = h
        from vsasfm.geometry import pose_inv, se3_log

        tw = se3_log(pose_inv(r.camera_pose(q - dq)) @ r.camera_pose(q + dq)) / (2 * h)
        np.testing.assert_allclose(J[:, i], tw, atol=1e-7)


def test_lock_errors(hand_arm):
    with pytest.raises(UrdfError, match=r"locked_joints: 'nope' is not a moving joint"):
        UrdfRobot(hand_arm, "tool", locked_joints={"nope": 0.0})
    with pytest.raises(UrdfError, match=r"locked_joints: j3 = 0.5 is outside its range"):
        UrdfRobot(hand_arm, "tool", locked_joints={"j3": 0.5})
    with pytest.raises(UrdfError, match=r"camera_frame: no moving joint .* is left unlocked"):
        UrdfRobot(hand_arm, "l1", locked_joints={"j1": 0.0})


def test_acceleration_limits_by_joint_name(hand_arm):
    r = UrdfRobot(hand_arm, "tool")
    np.testing.assert_array_equal(r.acceleration_limits(), [10.0, 10.0, 2.0])
    assert r.acceleration_source[2] == "generic default (2 m/s^2)"
    r = UrdfRobot(hand_arm, "tool", acceleration_limits={"j2": 4.0})
    np.testing.assert_array_equal(r.acceleration_limits(), [10.0, 4.0, 2.0])
    assert r.acceleration_source == ("generic default (10 rad/s^2)", "given",
                                     "generic default (2 m/s^2)")
    r = UrdfRobot(hand_arm, "tool", acceleration_limits=[1.0, 2.0, 3.0])
    np.testing.assert_array_equal(r.acceleration_limits(), [1.0, 2.0, 3.0])
    # the Panda's datasheet values follow the joint names, not the file name
    panda = UrdfRobot(URDF_DIR / "panda.urdf", "camera")
    np.testing.assert_array_equal(panda.acceleration_limits(),
                                  [KNOWN_AMAX[f"panda_joint{i}"] for i in range(1, 8)])
    renamed = hand_arm.with_name("panda.urdf")
    renamed.write_text(hand_arm.read_text())
    assert UrdfRobot(renamed, "tool").acceleration_source[0].startswith("generic")


@pytest.mark.skipif(not HAS_XACRO, reason="xacro (pip install xacro) not installed")
def test_xacro_is_expanded(tmp_path, hand_arm):
    x = tmp_path / "arm.urdf.xacro"
    x.write_text("""<?xml version="1.0"?>
<robot name="xarm" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:property name="L" value="0.25"/>
  <xacro:macro name="seg" params="i parent axis">
    <link name="s${i}"/>
    <joint name="q${i}" type="revolute"><parent link="${parent}"/><child link="s${i}"/>
      <origin xyz="0 0 ${L}"/><axis xyz="${axis}"/>
      <limit lower="-2" upper="2" velocity="1" effort="1"/></joint>
  </xacro:macro>
  <link name="base"/>
  <xacro:seg i="1" parent="base" axis="0 0 1"/>
  <xacro:seg i="2" parent="s1" axis="0 1 0"/>
</robot>""")
    r = UrdfRobot(x, "s2")
    assert r.joint_names == ("q1", "q2")
    np.testing.assert_allclose(r.camera_pose(np.zeros(2))[:3, 3], [0.0, 0.0, 0.5])
    bad = tmp_path / "bad.xacro"
    bad.write_text('<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="b">'
                   '<xacro:include filename="$(find nowhere_description)/x.xacro"/></robot>')
    with pytest.raises(UrdfError, match=r"urdf_path: .*xacro cannot expand it .*expand it in "
                                         r"its ROS workspace: xacro bad.xacro > bad"):
        UrdfRobot(bad, "b")


def test_package_uri_lookup(tmp_path, monkeypatch, hand_arm):
    """package:// in robot.package_dirs, ROS_PACKAGE_PATH, AMENT_PREFIX_PATH's share
    folders, then the folders above the URDF."""
    uri = "package://hand_arm_description/meshes/l3.stl"
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    assert resolve_package_uri(uri, hand_arm) is None
    above = hand_arm.parents[1] / "meshes" / "l3.stl"
    above.parent.mkdir()
    above.write_text("solid x\nendsolid x\n")
    assert resolve_package_uri(uri, hand_arm) == above  # the URDF's own package folder
    ament = tmp_path / "install" / "share" / "hand_arm_description" / "meshes" / "l3.stl"
    ament.parent.mkdir(parents=True)
    ament.write_text("x")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    assert resolve_package_uri(uri, hand_arm) == ament
    ros = tmp_path / "ws" / "src" / "hand_arm_description" / "meshes" / "l3.stl"
    ros.parent.mkdir(parents=True)
    ros.write_text("x")
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "ws" / "src"))
    assert resolve_package_uri(uri, hand_arm) == ros
    mine = tmp_path / "mine" / "meshes" / "l3.stl"
    mine.parent.mkdir(parents=True)
    mine.write_text("x")
    # a folder that is not the package and does not hold it: the next place is taken
    assert resolve_package_uri(uri, hand_arm, [tmp_path / "mine"]) == ros
    pkg = tmp_path / "dirs" / "hand_arm_description"
    pkg.parent.mkdir()
    (tmp_path / "mine").rename(pkg)  # a package_dirs entry that is the package itself
    assert resolve_package_uri(uri, hand_arm, [pkg]) == pkg / "meshes" / "l3.stl"
    assert resolve_package_uri(uri, hand_arm, [pkg.parent]) == pkg / "meshes" / "l3.stl"


def test_read_limits_and_structure(tmp_path):
    """A chain of 10 000 links is refused before Pinocchio's parser sees it (it crashes the
    process); joints naming unknown links, cycles."""
    from test_urdf_faults import chain_urdf

    p = tmp_path / "long.urdf"
    p.write_text(chain_urdf(10_000))
    with pytest.raises(UrdfError, match=r"has 10000 links \(allowed: at most 1000\)"):
        UrdfRobot(p, "l9999")
    p.write_text(chain_urdf(4).replace('<child link="l3"/>', '<child link="l9"/>'))
    with pytest.raises(UrdfError, match=r"joint 'j3': its child link 'l9' is not a <link>"):
        read_urdf(p)
    p.write_text(chain_urdf(3).replace("</robot>", '<joint name="back" type="fixed"><parent '
                                       'link="l2"/><child link="l0"/></joint></robot>'))
    with pytest.raises(UrdfError, match=r"no root link \(a cycle\)"):
        read_urdf(p)


def test_config_keys_round_trip(tmp_path):
    over = ['robot.name="urdf"', 'robot.urdf="package:panda.urdf"', 'robot.camera_frame="camera"',
            "robot.locked_joints={panda_joint7 = 0.785}",
            "robot.acceleration_limits={panda_joint1 = 5.0}",
            f'robot.package_dirs=["{tmp_path}"]', "robot.meshes=false"]
    cfg = load(None, over)
    again = tmp_path / "c.toml"
    again.write_text(to_toml(cfg))
    assert load(again) == cfg
    c = typed(cfg)
    assert c.robot.locked_joints == {"panda_joint7": 0.785}
    assert c.robot.package_dirs == (str(tmp_path),)
    for bad, match in (
        (['robot.locked_joints={a = "x"}'], r"robot\.locked_joints\.a: expected a number"),
        (["robot.acceleration_limits=[1.0, -2.0]"], r"robot\.acceleration_limits: .*not "
                                                    r"allowed"),
        (['robot.acceleration_limits="fast"'], r"robot\.acceleration_limits: .*not allowed"),
        (["robot.package_dirs=[1]"], r"robot\.package_dirs: expected a list of at most 64 "
                                     r"non-empty strings"),
    ):
        with pytest.raises(ConfigError, match=match):
            load(None, over[:3] + bad)
    for key, val in (("locked_joints", "{a = 1.0}"), ("acceleration_limits", "[1.0]"),
                     ("package_dirs", '["x"]'), ("meshes", "false")):
        with pytest.raises(ConfigError, match=rf"robot\.{key}: .*robot\.name='urdf'"):
            load(None, [f"robot.{key}={val}"])


def test_the_smallest_robot_with_kinematics_given_to_tick():
    """An object with ``name`` and ``n_dof`` only: the loop runs when ``J_C`` and
    ``J_C_dot`` are passed to every tick (no joint_limits, no nq, no camera_jacobian)."""
    from vsasfm.loop import ServoLoop

    class Bare:
        name = "bare"
        n_dof = 6

    s_star = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])
    loop = ServoLoop(Bare(), s_star, z_hat0=0.5)
    J = np.eye(6)
    s = s_star * 1.2
    out = None
    for k in range(5):
        out = loop.tick(k * 1e-3, s, np.zeros(6), np.zeros(6), J_C=J, J_C_dot=np.zeros((6, 6)))
    assert out is not None and np.all(np.isfinite(out.q_ddot)) and np.any(out.q_ddot != 0.0)
    with pytest.raises(AttributeError):  # without J_C, the robot's own model is needed
        ServoLoop(Bare(), s_star).tick(0.0, s, np.zeros(6), np.zeros(6))


@pytest.mark.skipif(not HAS_MUJOCO, reason="mujoco not installed")
def test_mujoco_plant_supplies_inertias_and_drops_what_it_cannot_read(hand_arm, caplog):
    """The shipped Afma6 URDF is kinematic only (massless links): each moving link gets a
    minimal inertia, with a note; a Collada mesh is left out with a note; meshes=False
    drops them all; the locked fingers are welded as in Pinocchio."""
    from vsasfm.sim.plants.mujoco_urdf import MIN_MASS, MujocoUrdfPlant

    plant = MujocoUrdfPlant(URDF_DIR / "afma6.urdf", np.zeros(6))
    assert any("link_x" in n and "minimal" in n for n in plant.notes)
    assert np.all(plant.model.body_mass[plant.model.jnt_bodyid] >= MIN_MASS)
    plant.command(np.full(6, 0.05))
    q = plant.step(0.01)
    assert np.all(np.isfinite(q)) and plant.fault == ""
    stl = hand_arm.parents[1] / "meshes" / "l3.dae"
    stl.parent.mkdir()
    stl.write_text("<COLLADA/>")
    text = hand_arm.read_text().replace("<visual>", "<collision>").replace(
        "</visual>", "</collision>").replace('<material name="grey"/></collision>',
                                             "</collision>")
    hand_arm.write_text(text)
    r = UrdfRobot(hand_arm, "tool")
    p = MujocoUrdfPlant(hand_arm, np.zeros(3), camera_frame="tool")
    assert p.joint_names == r.joint_names
    assert any(".dae" in n for n in p.notes)
    q = np.array([0.3, -0.2, 0.05])
    p2 = MujocoUrdfPlant(hand_arm, q, camera_frame="tool", meshes=False)
    assert not any(".dae" in n for n in p2.notes)
    np.testing.assert_allclose(p2.camera_pose(), r.camera_pose(q), atol=1e-9)


def test_robot_command_prints_the_chain_joints_and_manipulability(hand_arm, capsys):
    from vsasfm.cli import main

    assert main(["robot", str(hand_arm)]) == 0
    out = capsys.readouterr().out
    assert "camera frame: tool (default" in out  # a tool-named link, not a finger
    assert "chain: base -> j1 (revolute) -> j2 (revolute) -> j3 (prismatic) -> tool_joint" in out
    assert "active joints (3, the order of q and scene.home_q)" in out
    assert "locked joints (2):" in out and "finger_b_joint = 0.005" in out
    assert "generic default (2 m/s^2)" in out and "manipulability" in out
    assert main(["robot", str(hand_arm), "--camera-frame", "tool", "--home-q", "0,0",
                 "--lock", "j3=0.1"]) == 0
    out = capsys.readouterr().out
    assert "j3 = 0.1  (robot.locked_joints)" in out
    assert "near singular" in out  # 2 joints cannot move the camera freely
