"""The fast path (numba kernels, fused simulator) agrees with the NumPy reference.

Kernels: on seeded random states, every kernel matches its reference function with a
normwise relative difference ``|fast - ref|_inf <= 1e-9 max(1, |ref|_inf)`` (measured
differences are ~1e-15; the observer, the features and the Afma6 closed forms are
evaluated in the reference's order and are typically bit-identical).

Whole runs: the fused simulator and ``simulate(..., run.engine="reference")`` are compared
column by column on 3 s of case 1 and case 2 of the default scenario, with ideal sensing and
with camera sensing (30 fps, 0.25 px noise from the same seeded Generator, 10 ms latency),
with ``|fast - ref| <= 1e-9 max(1, |ref|)`` per sample. The closed loop is stable so
roundoff does not grow much (1e-13 over the full 30 s when this was written), but a chaotic
transient or a threshold crossing (phase switch) could amplify a 1e-16 difference over long
runs, hence the short windows. No timing assertions (``vsasfm bench`` measures speed).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

import vsasfm
from vsasfm import fast
from vsasfm.control.controller import SecondOrderController
from vsasfm.control.gains import Gains
from vsasfm.estimation.observer import ActiveSfMObserver, ObserverState
from vsasfm.fast import kernels as K
from vsasfm.fast.sim import FastRun, eligible, simulate_fast
from vsasfm.features.points import (
    _interaction_matrix,
    _interaction_matrix_dot,
    feature_rates,
)
from vsasfm.robots import Afma6, FreeCamera
from vsasfm.sim.config import load
from vsasfm.sim.scene import build_scene
from vsasfm.sim.simulator import simulate, trace_columns

SCENARIO = Path(vsasfm.__file__).resolve().parent / "configs" / "default.toml"
TOL = 1e-9


def _cfg(*overrides: str) -> dict:
    return load(SCENARIO if SCENARIO.is_file() else None, overrides=list(overrides))


def _close(a, b, tol: float = TOL) -> None:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    assert a.shape == b.shape
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    err = float(np.max(np.abs(a - b))) if a.size else 0.0
    assert err <= tol * scale, f"max difference {err:.3g} > {tol:g} * {scale:.3g}"


def _f64(a) -> np.ndarray:
    return np.array(a, dtype=np.float64, order="C")


# ----------------------------------------------------------------------------- states
@pytest.fixture(scope="module")
def gantry_states():
    """Random gantry states around the default scenario's start (4 points)."""
    cfg = _cfg('sensing.mode="ideal"')
    scene = build_scene(cfg)
    robot = scene.robot
    rng = np.random.default_rng(5)
    out = []
    while len(out) < 40:
        q = scene.q0 + rng.normal(0.0, 0.05, 6)
        s, chi, Z = scene.features(robot.camera_pose(q))
        if np.any(Z < 0.05):
            continue
        chi_hat = chi * rng.uniform(0.4, 2.5, chi.shape)
        out.append((s, chi_hat, q, rng.normal(0.0, 0.08, 6)))
    # the goal itself (nu = 0: the norm task is dropped) and a moving start
    s, chi, _ = scene.features(robot.camera_pose(scene.q_star))
    out.append((scene.s_star.copy(), chi, scene.q_star.copy(), rng.normal(0.0, 0.05, 6)))
    return scene, out


@pytest.fixture(scope="module")
def free_states():
    cfg = _cfg('sensing.mode="ideal"', 'robot.name="free"')
    scene = build_scene(cfg)
    robot = scene.robot
    rng = np.random.default_rng(6)
    out = []
    while len(out) < 30:
        q = scene.q0.copy()
        q[:3] += rng.normal(0.0, 0.05, 3)
        q[3:] += rng.normal(0.0, 0.05, 4)  # not normalized: camera_pose normalizes
        s, chi, Z = scene.features(robot.camera_pose(q))
        if np.any(Z < 0.05):
            continue
        out.append((s, chi * rng.uniform(0.4, 2.5, chi.shape), q, rng.normal(0.0, 0.1, 6)))
    return scene, out


# ----------------------------------------------------------------------------- features
def test_features_kernels_match_reference():
    rng = np.random.default_rng(0)
    for n in (1, 3, 4, 7):
        s = rng.uniform(-0.6, 0.6, (n, 2))
        chi = rng.uniform(0.5, 8.0, n)
        u = rng.normal(0.0, 0.3, 6)
        sd, cd = feature_rates(s, chi, u)
        fsd, fcd = K.feature_rates(_f64(s), _f64(chi), _f64(u))
        _close(fsd, sd)
        _close(fcd, cd)
        _close(K.interaction_matrix(_f64(s), _f64(chi)), _interaction_matrix(s, chi))
        _close(K.interaction_matrix_dot(_f64(s), _f64(chi), fsd, fcd),
               _interaction_matrix_dot(s, chi, sd, cd))


# ----------------------------------------------------------------------------- robots
def test_afma6_kernels_match_reference():
    robot = Afma6()
    rp = fast.pack_robot(robot)
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.uniform(robot.q_min, robot.q_max)
        qd = rng.normal(0.0, 0.5, 6)
        _close(K.camera_pose(q, rp), robot.camera_pose(q))
        _close(K.camera_jacobian(q, rp), robot.camera_jacobian(q))
        _close(K.camera_jacobian_dot(q, qd, rp), robot.camera_jacobian_dot(q, qd))


def test_afma6_identity_tool_matches_reference():
    robot = Afma6(eMc=np.eye(4))
    rp = fast.pack_robot(robot)
    q = np.array([0.1, -0.2, 0.05, 0.3, 0.9, -0.4])
    qd = np.array([0.1, 0.0, -0.1, 0.2, -0.3, 0.4])
    _close(K.camera_pose(q, rp), robot.camera_pose(q))
    _close(K.camera_jacobian_dot(q, qd, rp), robot.camera_jacobian_dot(q, qd))


def test_free_camera_kernels_match_reference():
    robot = FreeCamera()
    rp = fast.pack_robot(robot)
    rng = np.random.default_rng(2)
    for scale in (1e-7, 1e-3, 1.0, 5.0):  # both branches of the Rodrigues coefficients
        for _ in range(10):
            q = np.concatenate([rng.normal(0, 1, 3), rng.normal(0, 1, 4)])
            qd = rng.normal(0.0, scale, 6)
            _close(K.camera_pose(q, rp), robot.camera_pose(q))
            out = np.empty(7)
            K.free_integrate_into(q, qd, 1e-3, out)
            _close(out, robot.integrate(q, qd, 1e-3))
    q = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    _close(K.camera_jacobian(q, rp), np.eye(6))
    _close(K.camera_jacobian_dot(q, np.ones(6), rp), np.zeros((6, 6)))


# ----------------------------------------------------------------------------- observer
@pytest.mark.parametrize("integrator", ["euler", "rk4"])
@pytest.mark.parametrize("h_mode", ["critical", "constant"])
def test_observer_step_matches_reference(integrator, h_mode):
    obs = ActiveSfMObserver(integrator=integrator, h_mode=h_mode)
    op, hm, it = fast.pack_observer(obs)
    rng = np.random.default_rng(3)
    for k in range(40):
        n = 4 if k % 2 else 3
        s = rng.uniform(-0.5, 0.5, (n, 2))
        s_hat = s + rng.normal(0.0, 0.01, (n, 2))
        chi_hat = rng.uniform(0.2, 10.0, n)
        u = rng.normal(0.0, 0.2, 6) * (0.0 if k == 0 else 1.0)  # k = 0: v = 0, h = h_min
        dt = 1e-3 if k % 3 else 5e-2  # the large step exercises the chi clipping
        ref = obs.step(ObserverState(s_hat, chi_hat), s, u, dt)
        fs, fc = K.observer_step(_f64(s_hat), _f64(chi_hat), _f64(s), _f64(u), dt, op, hm, it)
        _close(fs, ref.s_hat)
        _close(fc, ref.chi_hat)


# ----------------------------------------------------------------------------- pinv
def test_pinv_solve_matches_numpy():
    rng = np.random.default_rng(4)
    cases = []
    for _ in range(20):
        cases.append(rng.normal(size=(8, 6)))  # full rank: QR path
    for r in (1, 3, 5):  # rank deficient: Jacobi path, singular values dropped
        cases.append(rng.normal(size=(8, r)) @ rng.normal(size=(r, 6)))
    cases.append(rng.normal(size=(4, 6)))  # m < n
    cases.append(np.zeros((8, 6)))
    A = rng.normal(size=(8, 6))
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    for ratio in (1e-3, 1e-5, 5e-6, 5e-7, 1e-8):  # around the cut-off rcond = 1e-6
        sv2 = sv.copy()
        sv2[-1] = sv2[0] * ratio
        cases.append((U * sv2) @ Vt)
    paths = set()
    for J in cases:
        b = rng.normal(size=J.shape[0])
        x, path = K.pinv_solve(_f64(J), _f64(b), 1e-6)
        paths.add(int(path))
        ref = np.linalg.pinv(J, rcond=1e-6) @ b
        _close(x, ref, 1e-8 if np.linalg.cond(J) > 1e5 else TOL)
    assert paths == {0, 1}


# ----------------------------------------------------------------------------- switching
def test_switching_lambda_and_phase_machine():
    g = Gains()
    gp = fast.pack_gains(g)
    from vsasfm.control.switching import SwitchingStrategy, switching_lambda

    for nu in np.linspace(0.0, 0.5, 101).tolist() + [1e6, float("inf")]:
        assert K.switching_lambda(nu, gp) == switching_lambda(nu, g)
    for skip in (False, True):
        sw = SwitchingStrategy(g, skip)
        for ph in (1, 2, 3):
            for nu in (0.05, 0.119, 0.12, 0.3):
                for dsq in (0.01, 0.02, 0.03):
                    assert K.next_phase(ph, nu, dsq, gp, skip) == int(sw.next_phase(ph, nu, dsq))


# ----------------------------------------------------------------------------- controller
def _check_controller(scene, states, robot, strategy, skip2, phases, k_sigma=0.85):
    gains = Gains(k_sigma=k_sigma)
    ctrl = SecondOrderController(gains, strategy, skip2)
    g = fast.pack_gains(gains)
    rp = fast.pack_robot(robot)
    strat, sk = fast.strategy_code(ctrl)
    s_star = _f64(scene.s_star)
    seen = set()
    for s, chi_hat, q, qd in states:
        for phase in phases:
            ref = ctrl.compute(s, chi_hat, q, qd, robot, scene.s_star, phase)
            qdd, ph, diag = K.controller_step(_f64(s), _f64(chi_hat), _f64(q), _f64(qd), s_star,
                                              phase, strat, sk, g, rp)
            assert ph == int(ref.phase)
            seen.add(int(ph))
            _close(qdd, ref.q_ddot)
            d = ref.diagnostics
            _close(diag[:5], [d.nu, d.nu_dot, d.delta_sq, d.sigma2, d.lam])
            assert diag[K.D_PHASE] == d.phase
    return seen


@pytest.mark.parametrize("phase", [1, 2, 3])
def test_controller_phases_gantry(gantry_states, phase):
    """Each law evaluated in a given phase (strategy "classical" keeps the phase given)."""
    scene, states = gantry_states
    assert _check_controller(scene, states, scene.robot, "classical", False, [phase]) == {phase}


def test_controller_three_phase_transitions_gantry(gantry_states):
    scene, states = gantry_states
    seen = _check_controller(scene, states, scene.robot, "three_phase", False, [1, 2, 3])
    assert seen == {1, 2, 3}
    _check_controller(scene, states, scene.robot, "three_phase", True, [1, 3])
    _check_controller(scene, states, scene.robot, "three_phase", False, [1, 2], k_sigma=0.0)


@pytest.mark.parametrize("phase", [1, 2, 3])
def test_controller_phases_free_camera(free_states, phase):
    scene, states = free_states
    assert _check_controller(scene, states, scene.robot, "classical", False, [phase]) == {phase}


# ----------------------------------------------------------------------------- whole runs
def _reference(cfg: dict):
    c = copy.deepcopy(cfg)
    c["run"]["engine"] = "reference"
    r = simulate(c)
    assert "engine" not in r.extras
    return r


def _compare_runs(rf, rr, tol: float = TOL) -> None:
    assert list(rf.trace) == list(rr.trace)
    assert rf.summary.keys() == rr.summary.keys()
    for key, ref in rr.summary.items():
        if isinstance(ref, float) and np.isnan(ref):  # nu0 of a run without rows
            assert np.isnan(rf.summary[key]), key
        elif isinstance(ref, float):
            # a float summary (nu0, t_end_s) may differ in the last bit: the kernel's sums
            # and sqrt are compiled (FMA contraction, other order) where NumPy's are not
            assert rf.summary[key] == pytest.approx(ref, rel=1e-12, abs=1e-15), key
        else:
            assert rf.summary[key] == ref, key
    for c in rr.trace:
        a, b = rf.trace[c], rr.trace[c]
        assert a.shape == b.shape, c
        if c == "phase":
            np.testing.assert_array_equal(a, b)
            continue
        err = np.abs(a - b)
        bad = err > tol * np.maximum(1.0, np.abs(b))
        assert not np.any(bad), f"column {c}: max difference {err.max():.3g}"


@pytest.mark.parametrize("mode", ["ideal", "camera"])
@pytest.mark.parametrize("case", ["case1", "case2"])
def test_run_matches_reference(mode, case):
    cfg = _cfg(f'sensing.mode="{mode}"', f'run.case="{case}"', "run.duration_s=3.0")
    assert cfg["run"]["engine"] == "fast"
    rf = simulate(cfg)
    assert rf.extras.get("engine") == "fast"
    rr = _reference(cfg)
    assert rf.summary["end_reason"] == "completed"
    _compare_runs(rf, rr)


@pytest.mark.slow
def test_phase_switches_match_reference():
    """Case 1 through its switch (1 -> 2 -> 3 within one tick at 9.75 s in the default
    scenario: delta^T delta is already below delta_T when nu crosses nu_T)."""
    cfg = _cfg('sensing.mode="camera"', 'run.case="case1"', "run.duration_s=10.5")
    rf = simulate(cfg)
    _compare_runs(rf, _reference(cfg))
    assert set(np.unique(rf.trace["phase"]).tolist()) == {1.0, 3.0}


@pytest.mark.parametrize("overrides", [
    ['run.case="case0"'],
    ['run.case="case3"'],
    ['run.case="case1_no_phase2"'],
    ['run.case="case1_no_active"'],
    ['observer.integrator="rk4"', 'observer.h_mode="constant"'],
    ['run.velocity_feedback="measured"', "sensing.latency_ms=0.0"],
    ['sensing.noise_px=0.0', "sensing.fps=25.0", "sensing.latency_ms=33.0"],
    ['robot.name="free"'],
    ['robot.name="free"', 'sensing.mode="ideal"'],
])
def test_variants_match_reference(overrides):
    cfg = _cfg(*overrides, "run.duration_s=1.0")
    _compare_runs(simulate(cfg), _reference(cfg))


@pytest.mark.parametrize("overrides, reason", [
    (["sensing.margin_px=150.0"], "feature_out_of_image"),
    (["gains.k_p=4.0", "gains.k_v=1.0"], "joint_limit"),
    (["gains.k_p=9.0", "gains.k_v=0.5", 'run.case="case3"'], "feature_out_of_image"),
    (['robot.name="free"', "gains.k_sigma=60.0", "gains.k_d1=5.0"], "feature_out_of_image"),
    (['robot.name="free"', "scene.init_translation_m=[0.0, 0.0, 0.4995]",
      "scene.init_rotation_deg=[0.0, 0.0, 0.0]"], "point_behind_camera"),
    (["run.stop_nu=1.0"], "converged"),
])
def test_end_reasons_match_reference(overrides, reason):
    cfg = _cfg(*overrides, "run.duration_s=1.5")
    rf = simulate(cfg)
    rr = _reference(cfg)
    assert rr.summary["end_reason"] == reason
    # these runs are driven to a fault, several of them by unstable gains: velocities grow by
    # orders of magnitude and so does the roundoff of either implementation (measured up to
    # 3e-6 relative on delta_sq ~ 600 just before a joint limit); same end, same tick count
    _compare_runs(rf, rr, tol=1e-5)


# ----------------------------------------------------------------------------- plumbing
def test_dispatch_and_eligibility():
    cfg = _cfg('sensing.mode="ideal"', "run.duration_s=0.05")
    assert eligible(cfg)
    assert simulate(cfg).extras.get("engine") == "fast"
    c = copy.deepcopy(cfg)
    c["sensing"]["mode"] = "image"
    assert not eligible(c)
    c = copy.deepcopy(cfg)
    c["robot"]["plant"] = "mujoco"
    assert not eligible(c)
    with pytest.raises(ValueError):
        FastRun(c)
    c = copy.deepcopy(cfg)
    del c["run"]["engine"]  # a configuration from before the key existed: fast
    assert simulate(c).extras.get("engine") == "fast"


def test_split_run_equals_one_call_and_progress():
    cfg = _cfg('sensing.mode="camera"', "run.duration_s=2.5")
    one = simulate_fast(cfg)
    fr = FastRun(cfg)
    while not fr.done:
        fr.advance(337)
    split = fr.result()
    for c in one.trace:
        np.testing.assert_array_equal(one.trace[c], split.trace[c])
    calls = []
    r = simulate(cfg, progress=lambda k, n: calls.append((k, n)))
    assert calls[0] == (0, 2500) and calls[-1] == (2500, 2500)
    assert [k for k, _ in calls[:-1]] == [0, 1000, 2000]
    assert r.column_names() == trace_columns(4, 6)


def test_numba_cache_dir_fallback(monkeypatch, tmp_path):
    import numba

    import vsasfm.fast as vf

    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    monkeypatch.setenv("NUMBA_CACHE_DIR", "placeholder")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    real = vf._writable_dir
    monkeypatch.setattr(vf, "_writable_dir",
                        lambda p: False if p.name == "__pycache__" else real(p))
    chosen = vf._ensure_numba_cache_dir()
    assert chosen == str(tmp_path / "vsasfm" / "numba")
    assert numba.config.CACHE_DIR == chosen
    monkeypatch.setenv("NUMBA_CACHE_DIR", "/somewhere/else")
    assert vf._ensure_numba_cache_dir() == "/somewhere/else"
