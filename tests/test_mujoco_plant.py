"""MuJoCo physics plant of the Afma6 gantry (:mod:`vsasfm.sim.plants.mujoco`).

``mujoco`` is not imported here directly: :mod:`vsasfm.sim.plants.mujoco` selects the
OpenGL backend (``MUJOCO_GL``) before its first import, which the rendering tests of the
same pytest process rely on.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from vsasfm.geometry import so3_log
from vsasfm.robots.afma6 import Afma6
from vsasfm.sim.plants import KinematicPlant

if importlib.util.find_spec("mujoco") is None:
    pytest.skip("mujoco is not installed (pip install 'vsasfm[vision]')",
                allow_module_level=True)

from vsasfm.sim.plants.mujoco import GantryDynamics, MujocoGantryPlant  # noqa: E402

DT = 1e-3  # control tick of the simulator (1 kHz)
CMD_EVERY = 10  # commands at 100 Hz, held in between


@pytest.fixture(scope="module")
def robot() -> Afma6:
    return Afma6()


def rot_err(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.linalg.norm(so3_log(Ra.T @ Rb)))


# ----------------------------------------------------------------------- kinematics
def test_forward_kinematics_matches_afma6(robot):
    plant = MujocoGantryPlant(robot, robot.default_q())
    rng = np.random.default_rng(7)
    qs = list(rng.uniform(robot.q_min, robot.q_max, size=(300, 6)))
    qs += [robot.q_min.copy(), robot.q_max.copy(), np.zeros(6)]
    worst_c = worst_e = worst_q = 0.0
    for q in qs:
        plant.set_configuration(q)  # qpos (with q5_eff = q5 - c q4), mj_kinematics
        worst_c = max(worst_c, np.abs(plant.camera_pose() - robot.camera_pose(q)).max())
        worst_e = max(worst_e, np.abs(plant.end_effector_pose() - robot.fMe(q)).max())
        worst_q = max(worst_q, np.abs(plant.q - q).max())
    assert worst_c < 1e-9 and worst_e < 1e-9  # measured ~1e-15
    assert worst_q < 1e-12


def test_model_structure(robot):
    plant = MujocoGantryPlant(robot, robot.default_q())
    m = plant.model
    assert (m.nq, m.nv, m.nu, m.na) == (6, 6, 12, 6)
    assert np.all(m.jnt_limited == 1)
    np.testing.assert_allclose(m.jnt_range[:5], np.c_[robot.q_min, robot.q_max][:5])
    # the hinge is q5_eff: its range covers q5 - c q4 over the whole q4 range
    c = robot.coupl_56
    assert m.jnt_range[5, 0] <= robot.q_min[5] - c * robot.q_max[4] + 1e-12
    assert m.jnt_range[5, 1] >= robot.q_max[5] - c * robot.q_min[4] - 1e-12
    np.testing.assert_allclose(m.opt.gravity, [0.0, 0.0, 9.81])  # +z_f is down
    assert plant.substeps(DT) == round(DT / m.opt.timestep) >= 1
    # critically damped PI loops: kv^2 = 4 ki M with M = ki / omega_n^2
    w = plant.dyn.servo_bandwidth
    np.testing.assert_allclose(plant.kv**2, 4.0 * plant.ki * plant.ki / w**2)
    assert m.body_mass[1:].sum() == pytest.approx(sum(plant.dyn.masses))


# ----------------------------------------------------------------------- tracking
def _smooth_commands(n_ticks: int) -> np.ndarray:
    """100 Hz samples (held over 10 ticks) of sinusoids starting at rest: 3 cm/s, 5 deg/s."""
    amp = np.array([0.03, 0.03, 0.03, *np.radians([5.0, 5.0, 5.0])])
    freq = np.array([0.4, 0.7, 0.5, 0.6, 0.3, 0.8])
    t = (np.arange(n_ticks) // CMD_EVERY) * CMD_EVERY * DT
    return amp * np.sin(2.0 * np.pi * freq * t[:, None]), amp, amp * 2.0 * np.pi * freq


def test_same_commands_same_camera_poses(robot):
    """MuJoCo vs kinematic plant, same 100 Hz piecewise-constant commands, 2 s.

    Tolerance from the servo model: the set point ``q_ref`` integrates the command exactly
    as the kinematic plant does, and the PI loop (``M e'' + (kv + d) e' + ki e = M v' + d
    v``, ``e = q_ref - q``) tracks a smooth command with ``e ~ (M a + d v) / ki`` =
    ``a / omega_n^2 + d v / ki``: for X (a = 0.075 m/s^2, v = 3 cm/s, d = 200 N s/m,
    ki = 9.3e5 N/m) 7.5 + 6.5 = 14 um; for A (a = 0.33 rad/s^2, d = 1 N m s/rad,
    ki = 1072 N m/rad) 33 + 81 = 114 urad. The Euler
    discretization adds up to ``v h`` (15 um at h = 0.5 ms). Joint errors must stay below
    1.5 x that bound, and the camera pose error below 1.5 x the bound mapped through the
    camera Jacobian (``|J_C| e_bound``: 0.20 mm, 0.50 mrad). Measured: joint errors
    0.3-0.55 x the bound, camera 31 um / 0.079 mrad. (A pure-P velocity loop would lag by
    ``v M / kv = v / (2 omega_n)`` = 150 um at 3 cm/s; the integral action removes that.)
    """
    q0 = np.array([0.05, 0.1, 0.02, 0.3, 0.4, -0.2])
    mj = MujocoGantryPlant(robot, q0)
    kin = KinematicPlant(robot, q0)
    n = 2000
    cmds, v_max, a_max = _smooth_commands(n)
    dyn = mj.dyn
    M = mj.ki / dyn.servo_bandwidth**2
    e_model = (M * a_max + np.asarray(dyn.damping) * v_max) / mj.ki
    e_bound = e_model + v_max * mj.model.opt.timestep
    err_q = np.zeros(6)
    err_p = err_r = 0.0
    tol_p = tol_r = 0.0
    err_ref = 0.0
    for k in range(n):
        if k % CMD_EVERY == 0:
            mj.command(cmds[k])
            kin.command(cmds[k])
        q_m = mj.step(DT)
        q_k = kin.step(DT)
        err_ref = max(err_ref, np.abs(mj.q_ref - q_k).max())
        err_q = np.maximum(err_q, np.abs(q_m - q_k))
        A, B = mj.camera_pose(), robot.camera_pose(q_k)
        err_p = max(err_p, float(np.linalg.norm(A[:3, 3] - B[:3, 3])))
        err_r = max(err_r, rot_err(A[:3, :3], B[:3, :3]))
        # camera twist (camera frame) for joint errors e_bound: |J| e_bound
        dv = np.abs(robot.camera_jacobian(q_k)) @ e_bound
        tol_p = max(tol_p, 1.5 * float(np.linalg.norm(dv[:3])))
        tol_r = max(tol_r, 1.5 * float(np.linalg.norm(dv[3:])))
    assert mj.fault == ""
    assert err_ref < 1e-12  # the set points are the kinematic plant's configuration
    assert np.all(err_q < 1.5 * e_bound), (err_q, e_bound)
    assert err_p < tol_p and err_r < tol_r, (err_p, tol_p, err_r, tol_r)
    assert tol_p < 3e-4 and tol_r < 1e-3  # sub-mm, sub-mrad
    assert np.all(np.abs(mj.joint_forces) < np.asarray(dyn.force_limit))  # no saturation


def test_gravity_sag_without_compensation(robot):
    """Without the drives' gravity feed-forward the integral action holds the load with
    the static error ``m g / ki`` on Z (0.8 mm) and the B wrist torque over ``ki_B``."""
    plant = MujocoGantryPlant(robot, robot.default_q(), GantryDynamics(gravity_compensation=False))
    for _ in range(500):
        q = plant.step(DT)
    m_z = sum(plant.dyn.masses[2:])  # the Z column and the wrist below it
    sag = m_z * 9.81 / plant.ki[2]
    assert q[2] == pytest.approx(sag, rel=0.02)
    assert abs(plant.q_vel).max() < 1e-4
    comp = MujocoGantryPlant(robot, robot.default_q())
    for _ in range(500):
        q = comp.step(DT)
    assert abs(q).max() < 1e-9  # exact compensation: the robot does not move
    assert comp.joint_forces[2] == pytest.approx(-m_z * 9.81, rel=1e-6)  # the drive holds it


def test_force_limits_and_saturation(robot):
    plant = MujocoGantryPlant(robot, robot.default_q())
    plant.command([1.0, 0.0, 0.0, 0.0, 0.0, 2.0])  # a brutal step: 1 m/s, 2 rad/s
    f_max = np.zeros(6)
    for _ in range(400):
        q = plant.step(DT)
        f_max = np.maximum(f_max, np.abs(plant.joint_forces))
    lim = np.asarray(plant.dyn.force_limit)
    assert f_max[0] == pytest.approx(lim[0])  # saturated, and clamped at the peak force
    assert np.all(f_max <= lim * (1 + 1e-9))
    assert plant.fault == "" and np.all(np.isfinite(q))
    np.testing.assert_allclose(plant.q_vel[[0, 5]], [1.0, 2.0], rtol=1e-3)


def test_end_stop_is_reported_as_joint_limit(robot):
    plant = MujocoGantryPlant(robot, robot.default_q())
    plant.command([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])  # down into the Z end stop
    crossed = None
    for k in range(3000):
        q = plant.step(DT)
        if crossed is None and robot.limits_violated(q):
            crossed = k
    assert crossed is not None and robot.limits_violated(q) == [2]
    assert robot.q_max[2] < q[2] < robot.q_max[2] + 5e-3  # stopped by the end stop


def test_interface_errors_and_faults(robot, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warnings to ./MUJOCO_LOG.TXT
    plant = MujocoGantryPlant(robot, robot.default_q())
    with pytest.raises(ValueError, match="multiple"):
        plant.step(1.3e-4)
    with pytest.raises(ValueError, match="shape"):
        plant.command(np.zeros(5))
    with pytest.raises(TypeError, match="Afma6"):
        MujocoGantryPlant(object(), np.zeros(6))  # type: ignore[arg-type]
    plant.command([np.nan, 0, 0, 0, 0, 0])
    assert np.all(np.isnan(plant.step(DT))) and "non-finite" in plant.fault
    plant.reset()
    plant.data.ctrl[0] = np.inf  # bypassing command(): MuJoCo's own check
    assert np.all(np.isnan(plant.step(DT))) and "BADCTRL" in plant.fault
    plant.reset()
    assert plant.fault == "" and np.array_equal(plant.q, robot.default_q())
    # the held command and its q5_eff conversion
    plant.command([0.0, 0.0, 0.0, 0.0, 0.1, 0.0])
    assert plant.data.ctrl[5] == pytest.approx(-robot.coupl_56 * 0.1)
    np.testing.assert_array_equal(plant.q_dot, [0.0, 0.0, 0.0, 0.0, 0.1, 0.0])


# ----------------------------------------------------------------------- closed loop
@pytest.mark.slow
def test_closed_loop_case0_matches_kinematic_plant():
    from vsasfm.sim.config import load
    from vsasfm.sim.scene import build_scene
    from vsasfm.sim.simulator import make_plant, simulate

    base = ['sensing.mode="ideal"', 'run.case="case0"', "run.duration_s=3"]
    cfg_mj = load(overrides=['robot.plant="mujoco"', *base], profile="paper")
    assert isinstance(make_plant(cfg_mj, build_scene(cfg_mj)), MujocoGantryPlant)
    r_mj = simulate(cfg_mj)
    r_kin = simulate(load(overrides=['robot.plant="kinematic"', *base], profile="paper"))
    nu_mj, nu_kin = r_mj.trace["nu"], r_kin.trace["nu"]
    assert r_mj.summary["end_reason"] == "completed" == r_kin.summary["end_reason"]
    assert nu_mj.shape == nu_kin.shape
    assert nu_mj[-1] < 0.75 * nu_mj[0]  # nu decreases (1.06 -> 0.70 in 3 s)
    assert np.all(np.diff(nu_mj[::100]) < 0.0)
    # measured: |nu_mj - nu_kin| <= 9e-5, i.e. 0.01 %; require a few %
    assert np.abs(nu_mj - nu_kin).max() < 0.02 * nu_kin[-1]
    q_mj = np.array([r_mj.trace[f"q{j}"] for j in range(6)])
    q_kin = np.array([r_kin.trace[f"q{j}"] for j in range(6)])
    assert np.abs(q_mj - q_kin).max() < 1e-3  # measured 1.8e-4 (m / rad)
