"""The URDFs of the ROS world, read as shipped: the arms of the ``example-robot-data``
package (PyPI; the descriptions of Franka's, UR's, UFACTORY's, Unitree's and Kinova's ROS
packages, with their hands, meshes, ``<transmission>`` and ``<gazebo>`` blocks).

Each arm: its joints (active, locked), a closed-loop run of cases 0 and 1 in ideal sensing
from a checked home pose (nu below 1 % of nu(0) in 30 s; slow), and the Panda with its
meshes on the MuJoCo plant. Skipped, with the reason, when the package is absent.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from conftest import example_robot_data_dir  # noqa: E402
from vsasfm.robots.urdf import UrdfRobot  # noqa: E402
from vsasfm.sim.config import load  # noqa: E402
from vsasfm.sim.scene import build_scene  # noqa: E402

ERD = example_robot_data_dir()
needs_erd = pytest.mark.skipif(ERD is None, reason="example-robot-data (pip install "
                               "example-robot-data, in vsasfm's 'test' extra) not installed")
HAS_MUJOCO = importlib.util.find_spec("mujoco") is not None

#: arm -> (URDF in example-robot-data, camera frame, robot.eMc, home_q, active, locked)
ARMS = {
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand_tcp", None,
              [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785],
              [f"panda_joint{i}" for i in range(1, 8)],
              {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0", None,
            [0.0, -1.571, 1.571, -1.571, -1.571, 0.0],
            ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
             "wrist_2_joint", "wrist_3_joint"], {}),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", "link_eef", None,
              [0.0, -0.3, 0.0, 1.2, 0.0, 1.5, 0.0], [f"joint{i}" for i in range(1, 8)], {}),
    # the Z1's tool axis is x of its gripper frame: the camera looks along it (eMc: 90 deg
    # about y)
    "z1": ("z1_description/urdf/z1.urdf", "gripperStator", [0.0, 0.0, 0.0, 0.0, 90.0, 0.0],
           [0.0, 2.0, -1.8, 0.2, 0.0, 0.0], [f"joint{i}" for i in range(1, 7)],
           {"jointGripper": 0.0}),
    # Kinova Jaco 2 (6 dof, three continuous joints; the fingers fixed in the file)
    "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector", None,
               [0.0, 2.9, 1.3, -2.07, 1.4, 0.0],
               [f"j2s6s200_joint_{i}" for i in range(1, 7)], {}),
}


def arm_config(arm: str, *more: str) -> dict:
    """The configuration of a run on ``arm`` (the panda scenario's start and target)."""
    path, frame, emc, home, _, _ = ARMS[arm]
    over = ['robot.name="urdf"', f'robot.urdf="{ERD / path}"', f'robot.camera_frame="{frame}"',
            f"scene.home_q={home}", "scene.init_translation_m=[-0.05, 0.05, -0.15]",
            "scene.init_rotation_deg=[5.0, 5.0, 60.0]", 'sensing.mode="ideal"']
    if emc is not None:
        over.append(f"robot.eMc={emc}")
    return load(None, over + list(more))


@needs_erd
@pytest.mark.parametrize("arm", list(ARMS))
def test_arm_reads_as_shipped(arm):
    """Read as shipped: the chain's joints are active in order, the others locked; the
    home is regular and the scene builds (the initial pose reached by IK)."""
    path, frame, _, home, active, locked = ARMS[arm]
    robot = UrdfRobot(ERD / path, frame)
    assert robot.joint_names == tuple(active)
    assert robot.locked_joints == locked
    sv = np.linalg.svd(robot.camera_jacobian(np.array(home)), compute_uv=False)
    assert sv[-1] > 0.05 * sv[0]
    scene = build_scene(arm_config(arm))
    assert scene.q0.shape == (len(active),)


#: The cases run per arm. The Z1: case 0 converges; case 1's depth estimate diverges from
#: this start (nu at 8 % of nu(0) after 30 s, as case 2 does on the Panda): a limit of the
#: paper's strategy on this small arm, not of its reading.
CASES = {"panda": ("case0", "case1"), "ur5": ("case0", "case1"),
         "xarm7": ("case0", "case1"), "kinova": ("case0", "case1"), "z1": ("case0",)}
#: 1 % of nu(0) (nu(0) = 0.651 for every arm: the same target and start in the camera frame)
STOP_NU = 0.0065


@needs_erd
@pytest.mark.slow
@pytest.mark.parametrize("arm", list(ARMS))
def test_cases_converge_on_the_arm(arm):
    """Cases 0 and 1, ideal sensing: nu below 1 % of nu(0) within 30 s (the run stops
    there, run.stop_nu); the summary records the active and locked joints."""
    from vsasfm.sim.simulator import simulate

    _, _, _, _, active, locked = ARMS[arm]
    for case in CASES[arm]:
        r = simulate(arm_config(arm, f'run.case="{case}"', f"run.stop_nu={STOP_NU}"))
        nu = r.trace["nu"]
        assert r.summary["end_reason"] == "converged", (case, r.summary["end_detail"])
        assert r.summary["t_end_s"] <= 30.0 and nu[-1] < 0.01 * nu[0], (case, nu[-1] / nu[0])
        assert r.summary["active_joints"] == active
        assert r.summary["locked_joints"] == locked


@needs_erd
@pytest.mark.slow
@pytest.mark.skipif(not HAS_MUJOCO, reason="mujoco not installed")
def test_mujoco_plant_runs_the_panda_with_its_meshes():
    """Franka's own Panda description with its hand and its package:// meshes (resolved from
    the folders above the URDF) on the MuJoCo plant: the fingers welded as in Pinocchio,
    the STL meshes loaded, and a run completes (1 s here: the whole case-1 run converges at
    14.3 s, nu 0.92 % of nu(0), but costs minutes of CPU on the stepped engine)."""
    from vsasfm.sim.engines.setup import make_plant
    from vsasfm.sim.simulator import simulate

    cfg = arm_config("panda", 'robot.plant="mujoco"', 'run.case="case1"', "run.duration_s=1.0")
    scene = build_scene(cfg)
    plant = make_plant(cfg, scene)
    assert plant.joint_names == scene.robot.joint_names
    assert plant.model.nmesh > 0 and plant.notes == []  # the STL collision meshes loaded
    r = simulate(cfg, scene=scene)
    nu = r.trace["nu"]
    assert r.summary["end_reason"] == "completed", r.summary["end_detail"]
    kin = simulate(arm_config("panda", 'run.case="case1"', "run.duration_s=1.0"))
    assert nu[-1] < nu[0] and abs(nu[-1] - kin.trace["nu"][-1]) < 0.01 * nu[0]


@needs_erd
@pytest.mark.skipif(not HAS_MUJOCO, reason="mujoco not installed")
def test_mujoco_plant_on_continuous_joints_and_collada_meshes():
    """The Kinova's three continuous joints are unlimited hinges in MuJoCo (no end stop on
    their set point); its Collada meshes, which MuJoCo does not read, are left out with a
    note; the camera site is Pinocchio's frame."""
    from vsasfm.sim.plants.mujoco_urdf import MujocoUrdfPlant

    path, frame, _, home, active, _ = ARMS["kinova"]
    robot = UrdfRobot(ERD / path, frame)
    plant = MujocoUrdfPlant(ERD / path, np.array(home), camera_frame=frame)
    assert plant.joint_names == tuple(active)
    assert any(".dae" in n and "left out" in n for n in plant.notes)
    lo, _ = plant.joint_limits()
    assert np.isinf(lo[[0, 3, 5]]).all() and np.isfinite(lo[[1, 2, 4]]).all()
    np.testing.assert_allclose(plant.camera_pose(), robot.camera_pose(np.array(home)),
                               atol=1e-9)
    plant.command(np.full(6, 0.2))
    q = plant.q
    for _ in range(20):
        q = plant.step(0.01)
    assert plant.fault == "" and np.all(np.isfinite(q)) and q[0] > home[0] + 0.02
