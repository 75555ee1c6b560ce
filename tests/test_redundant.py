"""Any number of joints: a 7-dof robot (the gantry with a telescopic camera mount, a user's
own class whose kinematics are not compiled) on the default engine; the enlarged null space
of (10) and the null space that (9)'s J^+ leaves; kinematics given to ``tick``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import oracle as O
import vsasfm
from robot7 import TelescopicAfma6
from vsasfm.control import laws
from vsasfm.control.controller import SecondOrderController
from vsasfm.control.gains import Gains
from vsasfm.geometry import pose_inv, se3_log
from vsasfm.loop import ServoLoop
from vsasfm.sim.config import load
from vsasfm.sim.engines.setup import make_loop
from vsasfm.sim.scene import build_scene
from vsasfm.sim.simulator import engine_for, simulate

SCENARIO = Path(vsasfm.__file__).resolve().parent / "configs" / "default.toml"


def _cfg(*overrides: str) -> dict:
    return load(SCENARIO, overrides=['sensing.mode="ideal"', *overrides], profile="paper")


def test_telescopic_robot_jacobians_central_differences():
    robot = TelescopicAfma6()
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(10):
        q = robot.default_q() + rng.normal(0.0, 0.2, 7)
        qd = rng.normal(0.0, 0.5, 7)
        M = robot.camera_pose(q)
        J = robot.camera_jacobian(q)
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            tw = (se3_log(pose_inv(robot.camera_pose(q - dq)) @ robot.camera_pose(q + dq))
                  / (2 * h))
            np.testing.assert_allclose(J[:, j], tw, atol=1e-7)
        Jd = (robot.camera_jacobian(q + h * qd) - robot.camera_jacobian(q - h * qd)) / (2 * h)
        np.testing.assert_allclose(robot.camera_jacobian_dot(q, qd), Jd, atol=1e-7)
        assert M.shape == (4, 4)


@pytest.fixture(scope="module")
def scene7():
    cfg = _cfg()
    return cfg, build_scene(cfg, robot=TelescopicAfma6())


@pytest.mark.slow
def test_seven_dof_three_phase_converges_on_default_engine(scene7):
    cfg, scene = scene7
    assert engine_for(cfg, scene) == "fused"  # a Python robot: its kinematics per tick
    r = simulate(cfg, scene=scene)
    tr = r.trace
    assert r.summary["end_reason"] == "completed"
    assert {1.0, 3.0} <= set(np.unique(tr["phase"]).tolist())
    assert tr["nu"][-1] < 0.01 * tr["nu"][0]
    assert tr["z_norm"][-1] < 0.05 * tr["z_norm"][0]
    # the telescope joint moved: the redundancy is used
    assert np.ptp(tr["q6"]) > 1e-3


def test_enlarged_null_space_of_the_norm_law(scene7):
    _, scene = scene7
    robot = scene.robot
    g = Gains()
    rng = np.random.default_rng(1)
    s, chi, _ = scene.features(robot.camera_pose(scene.q0))
    for _ in range(10):
        qd = rng.normal(0.0, 0.05, 7)
        tk = laws.task_kinematics(s, chi, scene.q0, qd, robot, scene.s_star)
        assert tk.J.shape == (8, 7)
        _, _, J_nu, _ = laws.norm_jacobian(tk, g)
        _, P = laws.norm_pinv_projector(J_nu, g)
        assert np.linalg.matrix_rank(P, tol=1e-9) == 6  # n - 1
        r = rng.normal(0.0, 1.0, 7)
        assert abs(float(J_nu @ P @ r)) < 1e-12 * max(1.0, np.abs(r).max())
        # (10) imposes nu_ddot whatever r: J_nu q_ddot is independent of r
        a = laws.norm_law(tk, g, r)
        b = laws.norm_law(tk, g, np.zeros(7))
        assert abs(float(J_nu @ (a - b))) < 1e-10


def test_classical_law_null_space_on_a_redundant_task():
    """3 points (m = 6) on 7 dof: (9)'s J^+ leaves a 1-d null space, where the controller
    damps the self-motion; the task acceleration is untouched."""
    cfg = _cfg('scene.target="points"',
               "scene.points_m=[[-0.12,-0.1,0.0],[0.13,-0.08,0.0],[0.01,0.14,0.0]]",
               "scene.init_translation_m=[-0.05,-0.05,-0.1]",
               "scene.init_rotation_deg=[5.0,5.0,30.0]")
    scene = build_scene(cfg, robot=TelescopicAfma6())
    robot = scene.robot
    g = Gains()
    ctrl = SecondOrderController(g, "classical")
    rng = np.random.default_rng(2)
    s, chi, _ = scene.features(robot.camera_pose(scene.q0))
    for _ in range(10):
        qd = rng.normal(0.0, 0.05, 7)
        tk = laws.task_kinematics(s, chi, scene.q0, qd, robot, scene.s_star)
        assert tk.J.shape == (6, 7)
        out = ctrl.compute(s, chi, scene.q0, qd, robot, scene.s_star)
        plain = laws.classical_law(tk, g)
        Jp = np.linalg.pinv(tk.J, rcond=g.pinv_rcond)
        expect = plain + (np.eye(7) - Jp @ tk.J) @ (-g.k_d1 * qd)
        np.testing.assert_allclose(out.q_ddot, expect, atol=1e-9)
        np.testing.assert_allclose(tk.J @ (out.q_ddot - plain), 0.0, atol=1e-9)
        # first_order_law (5) with r: the same null-space projection
        v = laws.first_order_law(s, chi, scene.q0, robot, scene.s_star, 0.5, r=qd)
        v0 = laws.first_order_law(s, chi, scene.q0, robot, scene.s_star, 0.5)
        np.testing.assert_allclose(tk.J @ (v - v0), 0.0, atol=1e-9)
        assert np.linalg.norm(v - v0) > 1e-6


def test_tick_with_given_kinematics_equals_the_robot_model():
    cfg = _cfg('sensing.mode="camera"')
    scene = build_scene(cfg)
    robot = scene.robot
    a = make_loop(cfg, scene)
    b = make_loop(cfg, scene)
    q = scene.q0.copy()
    qd = np.zeros(6)
    s, chi, _ = scene.features(robot.camera_pose(q))
    a.reset(0.0, s, q)
    b.reset(0.0, s, q)
    for k in range(1, 400):
        t = k * 1e-3
        s, chi, _ = scene.features(robot.camera_pose(q))
        meas = s if k % 33 == 0 else None
        oa = a.tick(t, meas, q, qd)
        JC = robot.camera_jacobian(q)
        JCd = robot.camera_jacobian_dot(q, b.law_velocity(t, qd))
        ob = b.tick(t, meas, q, qd, J_C=JC, J_C_dot=JCd)
        np.testing.assert_array_equal(oa.q_ddot, ob.q_ddot)
        np.testing.assert_array_equal(oa.chi_hat, ob.chi_hat)
        assert oa.diagnostics == ob.diagnostics
        if k % 10 == 0:
            qd = oa.q_dot_cmd
        q = robot.integrate(q, qd, 1e-3)
    with pytest.raises(ValueError, match="J_C"):
        b.tick(1.0, None, q, qd, J_C=np.zeros((6, 5)), J_C_dot=np.zeros((6, 5)))
    with pytest.raises(ValueError, match="J_C, J_C_dot"):
        b.tick(1.0, None, q, qd, J_C=np.zeros((6, 6)))


def test_user_robot_class_on_default_engine_equals_compiled_robot():
    """The Afma6 with NumPy kinematics (a user's class) runs the stepped engine with the
    compiled loop and gives the fused engine's run."""
    cfg = _cfg('sensing.mode="camera"', "run.duration_s=2.0")
    scene = build_scene(cfg)
    user = build_scene(cfg, robot=O.OracleAfma6(scene.robot))
    assert engine_for(cfg, user) == "fused"  # its kinematics called per tick
    a = simulate(cfg, scene=scene)
    b = simulate(cfg, scene=user)
    assert b.extras["engine"] == "fast+kinematics"
    c = simulate(load(None, base=cfg, overrides=['run.engine="reference"'],
        profile="paper"), scene=user)
    assert c.extras["engine"] == "stepped"
    for col in a.trace:
        np.testing.assert_array_equal(c.trace[col], b.trace[col])
    for c in a.trace:
        np.testing.assert_allclose(b.trace[c], a.trace[c], rtol=1e-9, atol=1e-9)


def test_servo_loop_rejects_a_bad_robot():
    class NoDof:
        name = "bad"
        n_dof = 0
        nq = 6

    with pytest.raises(ValueError, match="robot.n_dof"):
        ServoLoop(NoDof(), np.zeros((4, 2)), profile="paper")
