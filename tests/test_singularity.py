"""The error-norm law (10) near its singularity ``e -> Ker J_hat^T``: the guard of
:func:`vsasfm.core.kernels.norm_singularity` and its hand-over to the classical law (9).

The bound every state must satisfy (derived in the kernel's docstring)::

    |q_ddot| <= (mu_guard + mu_guard_width) |q_ddot_(9)| + |r|,      r of (16)
"""

from __future__ import annotations

import numpy as np
import pytest

import oracle as O
from conftest import ideal_sim_scene, moving_state
from vsasfm.control import laws
from vsasfm.control.controller import SecondOrderController
from vsasfm.control.gains import Gains
from vsasfm.sim.config import load
from vsasfm.sim.scene import build_scene
from vsasfm.sim.simulator import simulate

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

#: The near-goal start: ideal sensing, Z_hat(0) = 0.2 m, nu(0) = 0.35; the guard at its
#: default setting, 2 (explicit here).
ISSUE_START = ["scene.init_translation_m=[0.02, -0.01, -0.15]",
               "scene.init_rotation_deg=[3.0, -3.0, 25.0]", 'run.case="case1"',
               "gains.mu_guard=2.0"]
GUARD = Gains(mu_guard=2.0)


_scene = ideal_sim_scene


def _state(scene, rng):
    """A random state ``(s, chi_hat, q, q_dot)`` near the desired pose, depths 3x wrong."""
    return moving_state(scene, rng, (2.0, 4.0))


def _kernel_target(scene, s, chi, q, qd, eps, rng):
    """``s*`` such that ``e = s - s*`` is in ``Ker J_hat^T`` (``eps = 0``) or ``eps`` from it
    (relative to ``|e| = 0.3``), with ``J_hat = L_s(s, chi_hat) J_C(q)`` at this state."""
    tk = laws.task_kinematics(s, chi, q, qd, scene.robot, scene.s_star)
    U, _, _ = np.linalg.svd(tk.J)
    left_null = U[:, tk.J.shape[1]:]  # m - n = 2 directions with J^T e = 0
    e = left_null @ rng.normal(size=left_null.shape[1])
    e *= 0.3 / np.linalg.norm(e)
    e = e + eps * 0.3 * U[:, :tk.J.shape[1]] @ rng.normal(size=tk.J.shape[1])
    return s - e.reshape(-1, 2)


def _bound(scene, s, chi, q, qd, s_star, g):
    """``(mu_guard + mu_guard_width) |q_ddot_(9)| + |r|`` in phase 1 (NumPy oracle forms)."""
    tk = O.task_kinematics(s, chi, q, qd, scene.robot, s_star)
    lam = O.switching_lambda(tk.nu, g)
    r = O.r_blend(tk, g, lam)
    return (g.mu_guard + g.mu_guard_width) * np.linalg.norm(O.classical_command(tk, g)) \
        + np.linalg.norm(r)


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
def test_error_in_the_kernel_of_J_hat_transpose(robot_name):
    """``J_hat^T e = 0`` exactly: (10) has no direction to regulate ``nu``; the guard hands
    over to (9) at once (``mu = +inf``, ``h = 1``, phase 3), finite and bounded."""
    scene = _scene(robot_name)
    rng = np.random.default_rng(15)
    g = GUARD
    ctrl = SecondOrderController(g)
    for _ in range(10):
        s, chi, q, qd = _state(scene, rng)
        s_star = _kernel_target(scene, s, chi, q, qd, 0.0, rng)
        tk = laws.task_kinematics(s, chi, q, qd, scene.robot, s_star)
        assert np.linalg.norm(tk.J.T @ tk.e) < 1e-12 * np.linalg.norm(tk.J) * tk.nu
        out = ctrl.compute(s, chi, q, qd, scene.robot, s_star, 1)
        assert np.all(np.isfinite(out.q_ddot))
        assert out.diagnostics.handover == 1.0
        assert int(out.phase) == 3
        assert out.diagnostics.mu >= g.mu_guard + g.mu_guard_width
        np.testing.assert_allclose(out.q_ddot, laws.classical_law(tk, g), rtol=0, atol=1e-12)
        assert np.linalg.norm(out.q_ddot) <= _bound(scene, s, chi, q, qd, s_star, g)


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
@pytest.mark.parametrize("eps", [1e-1, 1e-2, 1e-4, 1e-8, 1e-12])
def test_error_arbitrarily_close_to_the_kernel(robot_name, eps):
    """``e`` at relative distance ``eps`` from ``Ker J_hat^T``: without the guard ``|J_nu^+|``
    grows like ``1 / eps``; with it ``q_ddot`` is finite and within the bound."""
    scene = _scene(robot_name)
    rng = np.random.default_rng(int(1 / eps) % 1000 + 3)
    g = GUARD
    ctrl = SecondOrderController(g)
    for _ in range(10):
        s, chi, q, qd = _state(scene, rng)
        s_star = _kernel_target(scene, s, chi, q, qd, eps, rng)
        out = ctrl.compute(s, chi, q, qd, scene.robot, s_star, 1)
        assert np.all(np.isfinite(out.q_ddot))
        bound = _bound(scene, s, chi, q, qd, s_star, g)
        assert np.linalg.norm(out.q_ddot) <= bound * (1.0 + 1e-9)
        if eps <= 1e-4:
            assert out.diagnostics.handover == 1.0


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
@settings(max_examples=150, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), log_eps=st.floats(-12.0, 0.0),
       phase=st.sampled_from([1, 2]))
def test_property_q_ddot_never_exceeds_the_bound(robot_name, seed, log_eps, phase):
    """Random states near the kernel (also inside the hand-over band ``0 < h < 1``): the
    compiled controller equals its NumPy oracle, and ``|q_ddot|`` never exceeds the bound."""
    scene = _scene(robot_name)
    rng = np.random.default_rng(seed)
    g = GUARD
    s, chi, q, qd = _state(scene, rng)
    s_star = _kernel_target(scene, s, chi, q, qd, 10.0 ** log_eps, rng)
    out = SecondOrderController(g).compute(s, chi, q, qd, scene.robot, s_star, phase)
    ref = O.ControllerOracle(g).compute(s, chi, q, qd, scene.robot, s_star, phase)
    assert np.all(np.isfinite(out.q_ddot))
    assert int(out.phase) == int(ref.phase)
    scale = max(1.0, float(np.max(np.abs(ref.q_ddot))))
    assert float(np.max(np.abs(out.q_ddot - ref.q_ddot))) <= 1e-8 * scale
    assert np.linalg.norm(out.q_ddot) <= _bound(scene, s, chi, q, qd, s_star, g) * (1 + 1e-9)


def test_hand_over_is_continuous_and_exact_outside_the_band():
    """``h = 0`` for ``mu <= mu_guard`` (the paper's (10) bit for bit), ``C^1`` smoothstep
    inside the band, ``h = 1`` above it."""
    g = GUARD
    J = np.eye(8, 6)
    Jnu = np.zeros(6)
    Jnu[0] = 1.0
    qe = np.zeros(6)
    qe[1] = 1.0
    from vsasfm.core import kernels as K
    hs = []
    for mu in np.linspace(0.0, 6.0, 601):
        rho, mu_k, h = K.norm_singularity(Jnu, J, -mu, qe, g.packed)
        assert mu_k == pytest.approx(mu, abs=1e-14)
        assert rho == pytest.approx(1.0 / np.sqrt(6.0))
        hs.append(h)
        if mu <= g.mu_guard:
            assert h == 0.0
        if mu >= g.mu_guard + g.mu_guard_width:
            assert h == 1.0
    assert np.max(np.abs(np.diff(hs))) < 0.02  # no jump
    # on the kernel: mu = +inf (reported capped), h = 1
    _, mu_k, h = K.norm_singularity(np.zeros(6), J, -0.1, qe, g.packed)
    assert (mu_k, h) == (K.MU_CAP, 1.0)
    # b = 0: nothing asked of the norm task, no hand-over
    assert K.norm_singularity(np.zeros(6), J, 0.0, qe, g.packed)[2] == 0.0


# ----------------------------------------------------------------------------- whole runs
@pytest.mark.parametrize("robot_name", ["gantry", "free"])
@pytest.mark.parametrize("mode", ["ideal", "camera"])
def test_issue_start_completes_without_blowing_up(robot_name, mode):
    """The near-goal start (without the guard: a numerical fault at 2.42 s on the gantry,
    the points out of the image at 2.36 s on the free camera) completes the 30 s run: one
    hand-over about 2 s in, the command bounded (|q_dot| < 0.1 rad/s or m/s), nu decreasing."""
    cfg = load(None, [f'robot.name="{robot_name}"', f'sensing.mode="{mode}"', *ISSUE_START],
        profile="paper")
    r = simulate(cfg)
    sm, tr = r.summary, r.trace
    assert sm["end_reason"] == "completed", sm["end_detail"]
    assert sm["singular_switches"] == 1
    assert 1.5 < sm["singular_t_s"] < 2.5
    assert sm["singular_mu_max"] <= cfg["gains"]["mu_guard"] + cfg["gains"]["mu_guard_width"] + 1
    qd = np.stack([tr[f"qd{j}"] for j in range(6)], axis=1)
    assert np.max(np.abs(qd)) < 0.1
    assert tr["nu"][-1] < 0.05 * tr["nu"][0]


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
@pytest.mark.parametrize("mode", ["ideal", "camera"])
def test_issue_start_converges_within_30_s(robot_name, mode):
    """The near-goal criterion, nu_final < 1 % of nu(0) in 30 s, with the estimation-aware
    switch. The paper's switch with the guard cannot: after the hand-over (9)
    runs on depths still ~40 % wrong and ends at 2.7-4.6 % of nu(0)."""
    cfg = load(None, [f'robot.name="{robot_name}"', f'sensing.mode="{mode}"', *ISSUE_START,
                      "switching.estimation_aware=true"], profile="paper")
    tr = simulate(cfg).trace
    assert tr["nu"][-1] < 0.01 * tr["nu"][0]
    paper = simulate(load(None, [f'robot.name="{robot_name}"', f'sensing.mode="{mode}"',
                                 *ISSUE_START], profile="paper")).trace
    assert paper["nu"][-1] > 0.02 * paper["nu"][0]


def test_engines_agree_on_the_hand_over():
    """Fused and stepped engines: the same trace (guard columns too) and summary counts."""
    cfg = load(None, ['sensing.mode="camera"', "run.duration_s=4.0", *ISSUE_START], profile="paper")
    scene = build_scene(cfg)
    a = simulate(cfg, scene=scene)
    b = simulate(load(None, base=cfg, overrides=['run.engine="reference"'],
        profile="paper"), scene=scene)
    assert (a.extras["engine"], b.extras["engine"]) == ("fast", "stepped")
    for c in ("sing_rho", "sing_mu", "handover", "phase", "nu"):
        np.testing.assert_allclose(a.trace[c], b.trace[c], rtol=1e-12, atol=1e-12)
    keys = [k for k in a.summary if k.startswith("singular")]
    assert len(keys) == 5
    assert {k: a.summary[k] for k in keys} == pytest.approx({k: b.summary[k] for k in keys})
    assert a.summary["singular_switches"] == 1


def test_paper_run_never_hands_over():
    """The default scenario (case 1): the guard stays exactly inactive (``h = 0``)."""
    cfg = load(None, ['sensing.mode="camera"', "run.duration_s=12.0", "gains.mu_guard=2.0"],
        profile="paper")
    sm = simulate(cfg).summary
    assert sm["singular_switches"] == 0 and sm["singular_t_s"] is None
    assert sm["singular_mu_max"] < cfg["gains"]["mu_guard"]


def test_the_guard_is_on_by_default_and_can_be_switched_off():
    """The guard is on by default (``mu_guard = 2``); ``mu_guard = 0``: (10) as printed in the
    paper, no hand-over, no guard columns."""
    assert load(profile="paper")["gains"]["mu_guard"] == 2.0 and Gains().mu_guard == 2.0
    cfg = load(None, ['sensing.mode="ideal"', "run.duration_s=3.0", *ISSUE_START[:3],
                      "gains.mu_guard=0.0"], profile="paper")
    tr = simulate(cfg).trace
    assert np.all(tr["handover"] == 0.0) and np.all(tr["sing_mu"] == 0.0)
