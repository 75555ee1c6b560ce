"""The compiled core against its NumPy oracle (``tests/oracle.py``).

Kernels: on seeded random states every public function (which runs the compiled kernel)
matches the readable NumPy form with ``|core - oracle|_inf <= TOL max(1, |oracle|_inf)``
(measured: ~1e-15; most are bit-identical, the evaluation order being the same).

Whole runs: the fused engine (everything compiled) against the NumPy oracle of the loop
(``LoopOracle``: observer, controller, laws, Afma6 kinematics all in NumPy) run through the
stepped engine's schedule, column by column, to 1e-9 (measured ~1e-14 over 3 s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import oracle as O
import vsasfm
from vsasfm import features as F
from vsasfm.control import laws
from vsasfm.control.controller import SecondOrderController
from vsasfm.control.gains import Gains
from vsasfm.control.switching import SwitchingStrategy, switching_lambda
from vsasfm.core import kernels as K
from vsasfm.estimation.observer import ActiveSfMObserver, ObserverState
from vsasfm.robots import Afma6, FreeCamera
from vsasfm.sim.config import load
from vsasfm.sim.engines.stepped import simulate_stepped
from vsasfm.sim.scene import build_scene
from vsasfm.sim.simulator import engine_for, simulate

SCENARIO = Path(vsasfm.__file__).resolve().parent / "configs" / "default.toml"
TOL = 1e-12


def _cfg(*overrides: str) -> dict:
    return load(SCENARIO, overrides=list(overrides), profile="paper")


def _close(a, b, tol: float = TOL) -> None:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape, (a.shape, b.shape)
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    err = float(np.max(np.abs(a - b))) if a.size else 0.0
    assert err <= tol * scale, f"max difference {err:.3g} > {tol:g} * {scale:.3g}"


def _states(robot_name: str, n_states: int, seed: int, target: list[str] | None = None):
    cfg = _cfg('sensing.mode="ideal"', f'robot.name="{robot_name}"', *(target or []))
    scene = build_scene(cfg)
    robot = scene.robot
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n_states:
        q = scene.q0.copy()
        if robot.nq == 6:
            q = q + rng.normal(0.0, 0.05, 6)
        else:
            q[:3] += rng.normal(0.0, 0.05, 3)
            q[3:] += rng.normal(0.0, 0.05, 4)
        s, chi, Z = scene.features(robot.camera_pose(q))
        if np.any(Z < 0.05):
            continue
        out.append((s, chi * rng.uniform(0.4, 2.5, chi.shape), q, rng.normal(0.0, 0.08, 6)))
    s, chi, _ = scene.features(robot.camera_pose(scene.q_star))
    out.append((scene.s_star.copy(), chi, scene.q_star.copy(), rng.normal(0.0, 0.05, 6)))
    return scene, out


# ----------------------------------------------------------------------------- features
@pytest.mark.parametrize("n", [1, 3, 4, 7])
def test_feature_kernels_match_oracle(n):
    rng = np.random.default_rng(n)
    for _ in range(10):
        s = rng.uniform(-0.6, 0.6, (n, 2))
        chi = rng.uniform(0.5, 8.0, n)
        u = rng.normal(0.0, 0.3, 6)
        sd, cd = F.feature_rates(s, chi, u)
        _close(sd, O._s_dot(s, chi, u))
        _close(cd, O._f_u(s, chi, u))
        _close(F.interaction_matrix(s, chi), O._interaction_matrix(s, chi))
        _close(F.interaction_matrix_dot(s, chi, sd, cd),
               O._interaction_matrix_dot(s, chi, sd, cd))
        _close(F.f_m(s, u[3:]), O._f_m(s, u[3:]))
        _close(F.omega(s, u[:3]), O._omega(s, u[:3]))
        _close(F.jacobian_v(s, u[:3]), O._jacobian_v(s, u[:3]))
        om = O._omega(s, u[:3])
        _close(F.sigma2(s, u[:3]), np.einsum("ij,ij->i", om, om))
        _close(F.jacobian_s(s, u[:3]), 2.0 * om * u[2])
        P = np.column_stack([s * 2.0, np.full(n, 2.0)])
        ps, pc = F.project(P)
        _close(ps, s)
        _close(pc, np.full(n, 0.5))


# ----------------------------------------------------------------------------- robots
def test_afma6_kernels_match_oracle():
    robot = Afma6()
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(robot.q_min, robot.q_max)
        qd = rng.normal(0.0, 0.5, 6)
        _close(robot.fMe(q), O.afma6_fMe(robot, q))
        _close(robot.eJe(q), O.afma6_eJe(robot, q))
        _close(robot.eJe_dot(q, qd), O.afma6_eJe_dot(robot, q, qd))
        _close(robot.camera_pose(q), O.afma6_camera_pose(robot, q))
        _close(robot.camera_jacobian(q), O.afma6_camera_jacobian(robot, q))
        _close(robot.camera_jacobian_dot(q, qd), O.afma6_camera_jacobian_dot(robot, q, qd))
    tool = Afma6(eMc=np.eye(4))
    q = np.array([0.1, -0.2, 0.05, 0.3, 0.9, -0.4])
    _close(tool.camera_pose(q), O.afma6_camera_pose(tool, q))


def test_free_camera_kernels_match_oracle():
    robot = FreeCamera()
    rng = np.random.default_rng(2)
    for scale in (1e-7, 1e-3, 1.0, 5.0):  # both branches of the Rodrigues coefficients
        for _ in range(10):
            q = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 1, 4)])
            qd = rng.normal(0.0, scale, 6)
            _close(robot.camera_pose(q), O.free_camera_pose(q))
            _close(robot.integrate(q, qd, 1e-3), O.free_integrate(q, qd, 1e-3))


# ----------------------------------------------------------------------------- observer
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("h_mode", ["critical", "constant"])
def test_observer_matches_oracle(integrator, h_mode):
    obs = ActiveSfMObserver(integrator=integrator, h_mode=h_mode)
    ora = O.ObserverOracle(integrator=integrator, h_mode=h_mode)
    rng = np.random.default_rng(3)
    for k in range(40):
        n = 4 if k % 2 else 3
        s = rng.uniform(-0.5, 0.5, (n, 2))
        s_hat = s + rng.normal(0.0, 0.01, (n, 2))
        chi_hat = rng.uniform(0.2, 10.0, n)
        u = rng.normal(0.0, 0.2, 6) * (0.0 if k == 0 else 1.0)  # k = 0: v = 0, h = h_min
        dt = 1e-3 if k % 3 else 5e-2  # the large step exercises the chi clipping
        st = ObserverState(s_hat, chi_hat)
        ref = ora.step(O.ObsState(s_hat, chi_hat), s, u, dt)
        got = obs.step(st, s, u, dt)
        _close(got.s_hat, ref.s_hat)
        _close(got.chi_hat, ref.chi_hat)
        _close(obs.gain(s, u[:3]), ora.gain(s, u[:3]))
        sd, cd = obs.vector_field(st, s, u)
        rs, rc = ora._field(s_hat, chi_hat, s, u, ora.gain(s, u[:3]))
        _close(sd, rs)
        _close(cd, rc)


# ----------------------------------------------------------------------------- pinv
def test_pinv_solve_matches_numpy_on_both_paths():
    rng = np.random.default_rng(4)
    cases = [rng.normal(size=(8, 6)) for _ in range(20)]  # full rank: QR path
    for r in (1, 3, 5):  # rank deficient: Jacobi path, singular values dropped
        cases.append(rng.normal(size=(8, r)) @ rng.normal(size=(r, 6)))
    cases += [rng.normal(size=(4, 6)), rng.normal(size=(6, 7)), rng.normal(size=(8, 7)),
              np.zeros((8, 6))]
    A = rng.normal(size=(8, 6))
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    for ratio in (1e-3, 1e-5, 5e-6, 5e-7, 1e-8):  # around the cut-off rcond = 1e-6
        sv2 = sv.copy()
        sv2[-1] = sv2[0] * ratio
        cases.append((U * sv2) @ Vt)
    paths = set()
    for J in cases:
        b = rng.normal(size=J.shape[0])
        x, path = K.pinv_solve(np.ascontiguousarray(J), b, 1e-6)
        paths.add(int(path))
        tol = 1e-8 if np.linalg.cond(J) > 1e5 else 1e-9
        _close(x, np.linalg.pinv(J, rcond=1e-6) @ b, tol)
    assert paths == {0, 1}


# ----------------------------------------------------------------------------- switching
def test_switching_matches_oracle():
    g = Gains()
    for nu in np.concatenate([np.linspace(0.0, 0.3, 301), [1e-12, 10.0, 1e300, np.inf]]):
        assert switching_lambda(float(nu), g) == pytest.approx(O.switching_lambda(nu, g),
                                                               rel=0, abs=1e-15)
    for skip in (False, True):
        sw, so = SwitchingStrategy(g, skip), O.SwitchingOracle(g, skip)
        for ph in (1, 2, 3):
            for nu in (0.05, 0.119, 0.12, 0.5):
                for dsq in (0.0, 0.02, 0.021, 1.0):
                    assert int(sw.next_phase(ph, nu, dsq)) == int(so.next_phase(ph, nu, dsq))


# ----------------------------------------------------------------------------- laws
@pytest.mark.parametrize("robot_name", ["gantry", "free"])
def test_laws_match_oracle(robot_name):
    scene, states = _states(robot_name, 25, 7)
    g = Gains()
    robot = scene.robot
    for s, chi, q, qd in states:
        tk = laws.task_kinematics(s, chi, q, qd, robot, scene.s_star)
        to = O.task_kinematics(s, chi, q, qd, robot, scene.s_star)
        for f in ("u", "e", "e_dot", "L", "L_dot", "J", "J_dot", "J_C", "J_C_dot"):
            _close(getattr(tk, f), getattr(to, f))
        _close(laws.classical_law(tk, g), O.classical_law(to, g), 1e-9)
        for a, b in zip(laws.norm_jacobian(tk, g), O.norm_jacobian(to, g), strict=True):
            _close(a, b)
        r = np.linspace(-1.0, 1.0, robot.n_dof)
        _close(laws.norm_law(tk, g, r), O.norm_law(to, g, r))
        qs, sig = laws.active_term(tk, g)
        qso, sigo = O.active_term(to, g)
        _close(qs, qso)
        assert sig == pytest.approx(sigo, rel=1e-13, abs=1e-300)
        _close(laws.r_blend(tk, g, 0.3), O.r_blend(to, g, 0.3))
        d, dsq = laws.alignment(tk)
        do, dsqo = O.alignment(to)
        _close(d, do)


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
@pytest.mark.parametrize("strategy,skip2", [("classical", False), ("three_phase", False),
                                            ("three_phase", True)])
@pytest.mark.parametrize("target", [[], ['scene.target="points"',
                                         "scene.points_m=[[-0.1,-0.1,0.0],[0.1,-0.1,0.0],"
                                         "[0.12,0.1,0.0],[-0.1,0.1,0.0],[0.0,0.0,0.05],"
                                         "[0.02,-0.05,-0.03]]"]])
def test_controller_matches_oracle(robot_name, strategy, skip2, target):
    scene, states = _states(robot_name, 12, 8, target)
    g = Gains()
    ctrl = SecondOrderController(g, strategy, skip2)
    ora = O.ControllerOracle(g, strategy, skip2)
    for s, chi, q, qd in states:
        for ph in ((3,) if strategy == "classical" else (1, 2, 3)):
            a = ctrl.compute(s, chi, q, qd, scene.robot, scene.s_star, ph)
            b = ora.compute(s, chi, q, qd, scene.robot, scene.s_star, ph)
            assert int(a.phase) == int(b.phase)
            _close(a.q_ddot, b.q_ddot, 1e-9)
            _close(np.array(a.diagnostics), np.array(b.diagnostics))


# ----------------------------------------------------------------------------- whole runs
def _same_runs(a, b, tol: float = 1e-9) -> None:
    assert a.summary["end_reason"] == b.summary["end_reason"]
    assert a.summary["n_ticks"] == b.summary["n_ticks"]
    for c in a.trace:
        x, y = a.trace[c], b.trace[c]
        if x.size == 0:
            continue
        err = np.abs(x - y) / np.maximum(1.0, np.abs(y))
        assert float(np.max(err)) <= tol, c


@pytest.mark.parametrize("mode", ["ideal", "camera"])
@pytest.mark.parametrize("case", ["case1", "case2", "case0", "case3"])
def test_fused_run_matches_numpy_oracle(mode, case):
    cfg = _cfg(f'sensing.mode="{mode}"', f'run.case="{case}"', "run.duration_s=2.0")
    scene = build_scene(cfg)
    assert engine_for(cfg, scene) == "fused"
    fused = simulate(cfg, scene=scene)
    ref = simulate_stepped(cfg, scene=scene, loop=O.loop_from(cfg, scene))
    assert fused.extras["engine"] == "fast"
    _same_runs(fused, ref)


@pytest.mark.slow
def test_phase_switches_match_oracle():
    """Through the 1 -> 2 -> 3 switches (phase2 scenario, ideal sensing)."""
    path = Path(vsasfm.__file__).resolve().parent / "configs" / "phase2.toml"
    cfg = load(path, ['sensing.mode="ideal"', "run.duration_s=16.0"], profile="paper")
    scene = build_scene(cfg)
    fused = simulate(cfg, scene=scene)
    ref = simulate_stepped(cfg, scene=scene, loop=O.loop_from(cfg, scene))
    assert set(np.unique(fused.trace["phase"]).tolist()) == {1.0, 2.0, 3.0}
    _same_runs(fused, ref, 1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("robot_name", ["free", "gantry"])
def test_n_point_run_matches_oracle(robot_name):
    cfg = _cfg('sensing.mode="camera"', f'robot.name="{robot_name}"', "run.duration_s=1.5",
               'scene.target="rectangle"', "scene.size_m=[0.3, 0.2]",
               "scene.init_translation_m=[-0.05, -0.05, -0.1]",
               "scene.init_rotation_deg=[5.0, 5.0, 60.0]")
    scene = build_scene(cfg)
    fused = simulate(cfg, scene=scene)
    ref = simulate_stepped(cfg, scene=scene, loop=O.loop_from(cfg, scene))
    _same_runs(fused, ref)


@pytest.mark.parametrize("overrides,reason", [
    (["sensing.margin_px=150.0"], "feature_out_of_image"),
    (["gains.k_sigma=40.0", "run.duration_s=6.0", 'control.joint_limits="off"',
      "gains.mu_guard=0.0",
      'robot.velocity_limits="off"', 'robot.acceleration_limits="off"'], "joint_limit"),
    (['robot.name="free"', "scene.init_translation_m=[0.0, 0.0, 0.4995]",
      "scene.init_rotation_deg=[0.0, 0.0, 0.0]", "scene.z_hat0_m=0.0005"],
     "point_behind_camera"),
])
def test_engines_agree_on_end_reasons(overrides, reason):
    """The fused and stepped engines end the same runs the same way, at the same tick."""
    cfg = _cfg('sensing.mode="ideal"', *overrides)
    scene = build_scene(cfg)
    a = simulate(cfg, scene=scene)
    b = simulate(load(None, base=cfg, overrides=['run.engine="reference"'],
        profile="paper"), scene=scene)
    assert b.extras["engine"] == "stepped"
    if reason is not None:
        assert a.summary["end_reason"] == reason
    assert a.summary["end_reason"] == b.summary["end_reason"]
    assert a.summary["n_ticks"] == b.summary["n_ticks"]
    _same_runs(a, b, 1e-12)
