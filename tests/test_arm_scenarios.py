"""The shipped arm scenarios: the Panda (7 dof) and the UR5e (6 dof) from their
URDFs, on the kinematic and the MuJoCo plant, with projected and rendered features."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import vsasfm
from vsasfm.sim.config import load
from vsasfm.sim.scene import build_scene
from vsasfm.sim.simulator import engine_for, simulate

pytest.importorskip("pinocchio")
CONFIGS = Path(vsasfm.__file__).resolve().parent / "configs"


def _cfg(arm: str, *overrides: str) -> dict:
    return load(CONFIGS / f"{arm}.toml", overrides=list(overrides), profile="paper")


@pytest.mark.slow
@pytest.mark.parametrize("arm,n", [("panda", 7), ("ur5e", 6)])
def test_case1_estimates_the_depths_case2_does_not(arm, n):
    """The paper's behaviour on the arm: case 1's depth error falls by > 1000x and nu by
    > 20x in 15 s, case 2's depth error grows (Z_hat(0) = 0.2 m against ~0.65 m)."""
    c1 = simulate(_cfg(arm, 'sensing.mode="ideal"', "run.duration_s=15.0"))
    c2 = simulate(_cfg(arm, 'sensing.mode="ideal"', "run.duration_s=15.0", 'run.case="case2"'))
    assert c1.summary["end_reason"] == c2.summary["end_reason"] == "completed"
    assert len([c for c in c1.trace if c.startswith("qd")]) == n
    t1, t2 = c1.trace, c2.trace
    assert t1["z_norm"][-1] < 1e-3 * t1["z_norm"][0]
    assert t1["nu"][-1] < 0.05 * t1["nu"][0]
    assert t2["z_norm"][-1] > t2["z_norm"][0]


def test_panda_redundancy_is_used_by_the_null_space():
    """On the 7-dof Panda the norm law's null space is 6-dimensional: the joint motion of
    case 1 in phase 1 has a component in the null space of the task Jacobian (self-motion
    driven by r of (16): the active term and the damping)."""
    cfg = _cfg("panda", 'sensing.mode="ideal"', "run.duration_s=3.0")
    scene = build_scene(cfg)
    assert engine_for(cfg, scene) == "fused"  # Pinocchio called per tick, the rest compiled
    r = simulate(cfg, scene=scene)
    tr = r.trace
    k = 1500  # phase 1
    assert tr["phase"][k] == 1.0
    q = np.array([tr[f"q{j}"][k] for j in range(7)])
    qd = np.array([tr[f"qd{j}"][k] for j in range(7)])
    J = scene.robot.camera_jacobian(q)  # 6 x 7: one-dimensional kernel
    _, sv, Vt = np.linalg.svd(J)
    null = Vt[-1]
    assert abs(float(null @ qd)) > 1e-4 * np.linalg.norm(qd)


@pytest.mark.parametrize("arm", ["panda", "ur5e"])
def test_mujoco_plant_follows_the_kinematic_plant(arm):
    a = simulate(_cfg(arm, 'sensing.mode="ideal"', "run.duration_s=2.0"))
    b = simulate(_cfg(arm, 'sensing.mode="ideal"', "run.duration_s=2.0",
                      'robot.plant="mujoco"'))
    assert b.summary["end_reason"] == "completed"
    pos = max(float(np.max(np.abs(a.trace[c] - b.trace[c]))) for c in ("px", "py", "pz"))
    ax = max(float(np.max(np.abs(a.trace[c] - b.trace[c]))) for c in ("ax", "ay", "az"))
    assert pos < 1e-4 and ax < 1e-3  # 0.1 mm, ~1 mrad


@pytest.mark.slow
@pytest.mark.parametrize("arm", ["panda", "ur5e"])
def test_image_sensing_on_the_arm(arm):
    from vsasfm.vision.backend import choose_backend

    try:
        choose_backend()
    except Exception:
        pytest.skip("no offscreen OpenGL backend (see src/vsasfm/vision/README_backend.txt)")
    r = simulate(_cfg(arm, 'sensing.mode="image"', "run.duration_s=1.0"))
    assert r.summary["end_reason"] == "completed"
    assert r.summary["tracker_err_max_px"] < 0.2


def test_norm_law_property_12_on_the_seven_dof_arm():
    """[P] (12) on the Panda: (10) imposes nu_ddot = -k_v nu_dot - k_p nu whatever r (7-d,
    a 6-d null space), and the closed loop with the true depths follows the closed form."""
    from vsasfm.control import laws
    from vsasfm.control.controller import SecondOrderController
    from vsasfm.control.gains import Gains
    from vsasfm.loop import ServoLoop

    g = Gains()
    cfg = _cfg("panda", 'sensing.mode="ideal"')
    scene = build_scene(cfg)
    robot = scene.robot
    rng = np.random.default_rng(3)
    s, chi, _ = scene.features(robot.camera_pose(scene.q0))
    for _ in range(5):
        qd = rng.normal(0.0, 0.05, 7)
        tk = laws.task_kinematics(s, chi, scene.q0, qd, robot, scene.s_star)
        nu, nu_dot, J_nu, J_nu_dot = laws.norm_jacobian(tk, g)
        for r in (rng.normal(size=7) * 10, laws.r_blend(tk, g, 0.4)):
            qdd = laws.norm_law(tk, g, r)
            assert float(J_nu @ qdd + J_nu_dot @ qd) == pytest.approx(
                -g.k_v * nu_dot - g.k_p * nu, rel=1e-9, abs=1e-12)
    # closed loop, phase 1 only (nu_T tiny), true depths, the command applied every tick
    gl = Gains(nu_T=1e-6, nu_bar_T=2e-6)
    loop = ServoLoop(robot, scene.s_star, SecondOrderController(gl, "three_phase"),
                     depth_source="true", profile="paper")
    q, qd = scene.q0.copy(), np.zeros(7)
    s, chi, _ = scene.features(robot.camera_pose(q))
    loop.reset(0.0, s, q)
    t_end, dt = 3.0, 1e-3
    nus = []
    for k in range(int(t_end / dt) + 1):
        s, chi, _ = scene.features(robot.camera_pose(q))
        out = loop.tick(k * dt, s, q, qd, chi_true=chi)
        nus.append(out.diagnostics.nu)
        qd = out.q_dot_cmd
        q = robot.integrate(q, qd, dt)
    t = np.arange(len(nus)) * dt
    nu0 = nus[0]
    closed = nu0 * (1.0 + 0.4 * t) * np.exp(-0.4 * t)  # k_p = 0.16, k_v = 0.8, nu_dot(0) = 0
    np.testing.assert_allclose(nus, closed, atol=2e-3 * nu0)
