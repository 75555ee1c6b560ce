"""Active strategies (``active.strategy``) and the estimation-aware switch:
:func:`vsasfm.core.kernels.active_r_into` and its three strategies, and
:func:`vsasfm.core.kernels.gather_weight`.

Each strategy promises a sign and a magnitude of ``d/dt sigma^2`` under its own
acceleration (``A q_ddot + b``, [P] Eq. (7)); the constant-speed strategy promises
``d|v|/dt = -k_s (|v| - V)``; every strategy enters (10) through ``P_nu`` so that the
error norm obeys (12) exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from conftest import ideal_sim_scene, moving_state
from vsasfm.control.controller import SecondOrderController
from vsasfm.control.gains import (
    ActiveTerm,
    EstimationAwareSwitch,
    Gains,
    ImageBounds,
    pack_gains,
)
from vsasfm.control.laws import task_inputs, task_kinematics
from vsasfm.core import kernels as K
from vsasfm.sim.config import ConfigError, load
from vsasfm.sim.simulator import simulate

STRATEGIES = ["paper", "normalized", "constant_speed"]


_scene = ideal_sim_scene


def _state(scene, rng):
    """A random moving state near the desired pose: ``(s, chi, q, q_dot)``."""
    return moving_state(scene, rng, (0.5, 2.0))


def _terms(scene, s, chi, q, qd):
    p, ps, c, qdv, JC, JCd = task_inputs(s, chi, q, qd, scene.robot, scene.s_star)
    tk = task_kinematics(s, chi, q, qd, scene.robot, scene.s_star)
    return p, c, qdv, JC, JCd, tk


def _gradient(p, u, ed, JC, JCd, qd):
    A = np.zeros(qd.shape[0])
    sig2, b, AA = K.sigma2_gradient_into(p, u, ed, JC, JCd, qd, A)
    return sig2, A, b


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
def test_paper_and_normalized_climb_sigma2_as_promised(robot_name):
    """(8): ``d sigma^2/dt = k_sigma |A|^2``; normalized: ``k_sigma |A|`` (the climbing part
    of magnitude ``k_sigma`` exactly) -- both > 0 whenever the camera translates."""
    scene = _scene(robot_name)
    rng = np.random.default_rng(14)
    g = Gains(k_sigma=0.7).packed
    for _ in range(20):
        s, chi, q, qd = _state(scene, rng)
        p, c, qdv, JC, JCd, tk = _terms(scene, s, chi, q, qd)
        _, A, b = _gradient(p, tk.u, tk.e_dot, JC, JCd, qdv)
        na = np.linalg.norm(A)
        out = np.zeros_like(qdv)
        K.active_term_into(p, tk.u, tk.e_dot, JC, JCd, qdv, g, np.zeros_like(qdv), out)
        assert A @ out + b == pytest.approx(0.7 * na**2, rel=1e-9)
        K.active_normalized_into(p, tk.u, tk.e_dot, JC, JCd, qdv, g, np.zeros_like(qdv), out)
        assert A @ out + b == pytest.approx(0.7 * na, rel=1e-9)
        assert 0.7 * na > 0.0
        climb = out + A * (b / na**2)  # the part along A^T
        assert np.linalg.norm(climb) == pytest.approx(0.7, rel=1e-9)


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
def test_constant_speed_regulates_the_speed_and_turns_towards_sigma2(robot_name):
    """``v_dot = J_C,v q_ddot + J_C_dot,v q_dot``: ``v_hat . v_dot = -k_s (|v| - V)`` and
    ``J_v . v_dot = -k_s (|v| - V) J_v . v_hat + k_sigma |v| |J_v,perp|^2 / |J_v|`` (>= 0
    at ``|v| = V``: sigma^2 does not decrease through ``v``); the rotation is damped."""
    scene = _scene(robot_name)
    rng = np.random.default_rng(15)
    gains = Gains(k_sigma=0.9, speed_mps=0.04, speed_gain=3.0)
    g = pack_gains(gains, ActiveTerm("constant_speed"))
    n = scene.robot.n_dof
    for _ in range(20):
        s, chi, q, qd = _state(scene, rng)
        p, c, qdv, JC, JCd, tk = _terms(scene, s, chi, q, qd)
        out = np.zeros(n)
        m = 2 * p.shape[0]
        K.active_constant_speed_into(p, tk.u, tk.e_dot, JC, JCd, qdv, g, np.zeros((m, n)),
                                     np.zeros(m), np.zeros(m), np.zeros(m), np.zeros((n, n)),
                                     np.zeros((n, n)), np.zeros(n), np.zeros(n), out)
        udot = JC @ out + JCd @ qdv
        v, w = tk.u[:3], tk.u[3:]
        sv = np.linalg.norm(v)
        vh = v / sv
        assert vh @ udot[:3] == pytest.approx(-3.0 * (sv - 0.04), rel=1e-9, abs=1e-12)
        _, jv0, jv1, jv2, _ = K.sigma2_terms(p, tk.u, tk.e_dot)
        jv = np.array([jv0, jv1, jv2])
        jp = jv - (jv @ vh) * vh
        expect = -3.0 * (sv - 0.04) * (jv @ vh) + 0.9 * sv * (jp @ jp) / np.linalg.norm(jv)
        assert jv @ udot[:3] == pytest.approx(expect, rel=1e-8, abs=1e-12)
        np.testing.assert_allclose(udot[3:], -gains.k_d1 * w, rtol=1e-9, atol=1e-12)


def test_constant_speed_holds_the_speed_while_active():
    """The strategy alone on the free camera (``q_ddot = r``, features moving with the
    camera, fixed depths), integrated to 1e-11: from ``|v(0)| = V`` the speed stays at
    ``V`` to 1e-6 for 5 s while the direction turns, and ``sigma^2`` rises."""
    scene = _scene("free")
    V = 0.03
    g = pack_gains(Gains(k_sigma=1.5, speed_mps=V), ActiveTerm("constant_speed"))
    N = scene.s_star.shape[0]
    chi = scene.chi_star.copy()
    m, n = 2 * N, 6
    JC = np.eye(6)
    JCd = np.zeros((6, 6))
    ws = (np.zeros((m, n)), np.zeros(m), np.zeros(m), np.zeros(m), np.zeros((n, n)),
          np.zeros((n, n)), np.zeros(n), np.zeros(n))

    def rhs(_t, y):
        s = np.ascontiguousarray(y[:m].reshape(N, 2))
        u = np.ascontiguousarray(y[m:])
        ed = np.empty(m)
        cd = np.empty(N)
        K.feature_rates_into(s, chi, u, ed.reshape(N, 2), cd)
        out = np.zeros(6)
        K.active_constant_speed_into(s, u, ed, JC, JCd, u, g, *ws, out)
        return np.concatenate([ed, out])

    v0 = np.array([V, 0.0, 0.0])  # along x: not the most informative direction
    y0 = np.concatenate([scene.s_star.ravel(), v0, np.zeros(3)])
    sol = solve_ivp(rhs, (0.0, 5.0), y0, rtol=1e-11, atol=1e-13, dense_output=False,
                    t_eval=np.linspace(0.0, 5.0, 201))
    assert sol.success
    speed = np.linalg.norm(sol.y[m:m + 3], axis=0)
    assert np.max(np.abs(speed - V)) < 1e-6
    direction = sol.y[m:m + 3, -1] / V
    assert abs(direction[0]) < 0.999  # it turned
    sig = [K.sigma2_of(np.ascontiguousarray(sol.y[:m, k].reshape(N, 2)), sol.y[m:, k])
           for k in (0, -1)]
    assert sig[1] > sig[0]


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("ea", [False, True])
def test_every_strategy_keeps_12_exact(robot_name, strategy, ea):
    """Phase 1 with any strategy (and with the estimation-aware switch holding phase 1, its
    gathering phase not entered): the command satisfies ``J_nu q_ddot = -k_v nu_dot - k_p nu
    - J_nu_dot q_dot`` ([P] (12)). The guard of (10) off (``mu_guard = 0``: some of these
    random states are near ``Ker J^T``, where it would blend (9) in; tested on its own in
    ``tests/test_singularity.py``)."""
    scene = _scene(robot_name)
    rng = np.random.default_rng(12)
    gains = Gains(explore_nu=1e-3, mu_guard=0.0)
    ctrl = SecondOrderController(gains, active=ActiveTerm(strategy),
                                 switch=EstimationAwareSwitch(enabled=ea))
    checked = 0
    for _ in range(10):
        s, chi, q, qd = _state(scene, rng)
        tk = task_kinematics(s, chi, q, qd, scene.robot, scene.s_star)
        nu = tk.nu
        Jnu = tk.e @ tk.J / nu
        nu_dot = Jnu @ qd
        Jnud = (tk.e_dot @ tk.J + tk.e @ tk.J_dot) / nu - nu_dot * Jnu / nu
        b = -gains.k_v * nu_dot - gains.k_p * nu - Jnud @ qd
        out = ctrl.compute(s, chi, q, qd, scene.robot, scene.s_star, 1, excitation=0.0)
        if ea:
            assert int(out.phase) == 1  # gathering holds phase 1
        elif int(out.phase) == 3:
            continue  # (9): no norm task
        checked += 1
        assert Jnu @ out.q_ddot == pytest.approx(b, rel=1e-9, abs=1e-12)
    assert checked >= 5


def _circle_accel(u, g):
    """The gathering law's translational acceleration (a readable form of its docstring)."""
    vx, vy, vz = u[:3]
    sv = np.hypot(vx, vy)
    rad = -g.speed_gain * (sv - g.explore_speed_mps) / sv
    return np.array([rad * vx - g.explore_turn_rate * vy, rad * vy + g.explore_turn_rate * vx,
                     -g.speed_gain * vz])


@pytest.mark.parametrize("robot_name", ["gantry", "free"])
def test_gathering_law_meets_its_two_tasks(robot_name):
    """Phase 0 (the estimation-aware switch near the goal, not yet excited): the command
    gives the image centroid the critically damped acceleration ``-2 w_c g_dot - w_c^2 (g -
    g*)`` and the camera the circle's translational acceleration, exactly (both predicted
    with the controller's own J, J_dot, J_C, J_C_dot); the secondary command (9) only moves
    the rest."""
    scene = _scene(robot_name)
    rng = np.random.default_rng(5)
    gains = Gains()
    ctrl = SecondOrderController(gains, switch=EstimationAwareSwitch(enabled=True))
    N = scene.s_star.shape[0]
    for _ in range(8):
        s, chi, q, qd = _state(scene, rng)
        p, c, qdv, JC, JCd, tk = _terms(scene, s, chi, q, qd)
        out = ctrl.compute(s, chi, q, qd, scene.robot, scene.s_star, 1, excitation=0.0)
        assert int(out.phase) == 0 and out.diagnostics.lam == 1.0
        acc = tk.J @ out.q_ddot + tk.J_dot @ qd  # predicted e_ddot
        g_dd = acc.reshape(N, 2).mean(axis=0)
        g_e = tk.e.reshape(N, 2).mean(axis=0)
        g_d = tk.e_dot.reshape(N, 2).mean(axis=0)
        wc = gains.centroid_bandwidth
        np.testing.assert_allclose(g_dd, -2.0 * wc * g_d - wc * wc * g_e, rtol=1e-8,
                                   atol=1e-10)
        a = JC @ out.q_ddot + JCd @ qd
        np.testing.assert_allclose(a[:3], _circle_accel(JC @ qd, gains), rtol=1e-8,
                                   atol=1e-10)
        # the same two tasks without the secondary command: the command differs (it is live)
        qmin = np.linalg.pinv(np.vstack([tk.J.reshape(N, 2, -1).mean(axis=0), JC[:3]]))
        assert np.linalg.norm(out.q_ddot - qmin @ np.concatenate(
            [-2.0 * wc * g_d - wc * wc * g_e - (tk.J_dot @ qd).reshape(N, 2).mean(axis=0),
             _circle_accel(JC @ qd, gains) - (JCd @ qd)[:3]])) > 1e-6


def test_excitation_clock_ends_the_fade_in_time():
    g = pack_gains(Gains(excitation_efolds=4.0, excitation_fade=0.5, fade_time_s=2.0),
                   switch=EstimationAwareSwitch(enabled=True))
    assert K.excitation_clock(0.3, 3.9, g) == 0.3  # before the target: the observer's rate
    assert K.excitation_clock(0.3, 4.0, g) == 1.0  # the fade: at least 4 x 0.5 / 2 per s
    assert K.excitation_clock(5.0, 5.0, g) == 5.0  # faster excitation: kept
    assert K.excitation_clock(0.3, 6.0, g) == 0.3  # after the fade: the observer's rate
    assert K.excitation_clock(0.3, 5.0, Gains().packed) == 0.3  # switch off


def test_strategies_change_the_null_space_motion_only():
    """Different strategies give different commands (the option is live) with the same
    norm-task component."""
    scene = _scene("gantry")
    rng = np.random.default_rng(3)
    s, chi, q, qd = _state(scene, rng)
    outs = [SecondOrderController(active=ActiveTerm(st)).compute(
        s, chi, q, qd, scene.robot, scene.s_star, 1).q_ddot for st in STRATEGIES]
    assert np.linalg.norm(outs[0] - outs[1]) > 1e-6
    assert np.linalg.norm(outs[0] - outs[2]) > 1e-6


def test_gather_weight():
    g = pack_gains(Gains(excitation_efolds=4.0, excitation_fade=0.5),
                   switch=EstimationAwareSwitch(enabled=True))
    assert K.gather_weight(0.0, g) == 1.0
    assert K.gather_weight(4.0, g) == 1.0
    assert K.gather_weight(6.0, g) == 0.0
    ws = [K.gather_weight(x, g) for x in np.linspace(4.0, 6.0, 201)]
    assert np.all(np.diff(ws) <= 0.0) and np.max(np.abs(np.diff(ws))) < 0.02
    assert K.gather_weight(0.0, Gains().packed) == 0.0  # off by default


def test_gather_needed_compares_the_excitation_rate_with_the_circle():
    """The gathering phase starts (with ``switching.explore_rate_fraction = f > 0``) only
    while ``sigma^2 / N < f V^2``: with ``v_z = 0``, ``sigma^2 / N = |v_xy|^2``."""
    g = pack_gains(Gains(explore_speed_mps=0.04, explore_rate_fraction=0.5),
                   switch=EstimationAwareSwitch(enabled=True))
    s = np.array([[0.1, -0.05], [-0.1, 0.08], [0.02, 0.1], [-0.03, -0.1]])
    u = np.zeros(6)
    assert K.gather_needed(s, u, g)  # at rest
    u[0] = 0.5 * 0.04  # |v|^2 = 0.25 V^2 < 0.5 V^2
    assert K.gather_needed(s, u, g)
    u[0] = 0.04  # the circle's own speed: |v|^2 = V^2 > 0.5 V^2
    assert not K.gather_needed(s, u, g)
    # f = 0: always
    assert K.gather_needed(s, u, pack_gains(Gains(), switch=EstimationAwareSwitch(enabled=True)))


def test_config_keys_and_errors():
    cfg = load(None, ['active.strategy="constant_speed"', "active.speed_mps=0.02",
                      "switching.estimation_aware=true"], profile="paper")
    assert cfg["active"]["strategy"] == "constant_speed"
    assert cfg["switching"]["estimation_aware"] is True
    with pytest.raises(ConfigError, match="active.strategy.*'paper', 'normalized'"):
        load(None, ['active.strategy="fastest"'], profile="paper")
    with pytest.raises(ConfigError, match="switching.estimation_aware: expected true or false"):
        load(None, ["switching.estimation_aware=1"], profile="paper")
    with pytest.raises(ConfigError, match="active.speed_mps"):
        load(None, ["active.speed_mps=0.0"], profile="paper")


def test_defaults_are_the_paper():
    cfg = load(None, [], profile="paper")
    assert cfg["active"]["strategy"] == "paper"
    assert cfg["switching"]["estimation_aware"] is False


# ----------------------------------------------------------------------------- whole runs
#: the near-goal start (nu(0) = 0.35, Z_hat(0) = 0.2 m, true depths about 0.65 m)
NEAR = ["scene.init_translation_m=[0.02, -0.01, -0.15]",
        "scene.init_rotation_deg=[3.0, -3.0, 25.0]", 'run.case="case1"', "gains.mu_guard=2.0"]
EA = ["switching.estimation_aware=true"]


def test_estimation_aware_switch_converges_near_the_goal():
    """Camera sensing, gantry: the paper's switch (with the singularity guard) ends at
    2.7-4.6 % of nu(0) with ||z|| stalled near 2.7 (the active term is blended out on a wrong
    estimate); with the estimation-aware switch it gathers about 8 e-folds of excitation,
    then converges: nu_final < 1 % of nu(0), ||z|| below 1."""
    paper = simulate(load(None, ['sensing.mode="camera"', *NEAR], profile="paper")).trace
    aware = simulate(load(None, ['sensing.mode="camera"', *NEAR, *EA], profile="paper")).trace
    assert paper["nu"][-1] > 0.02 * paper["nu"][0]
    assert paper["z_norm"][-1] > 2.0
    assert aware["nu"][-1] < 0.01 * aware["nu"][0]
    assert aware["z_norm"][-1] < 1.0
    assert aware["excitation"][-1] > 2.0 * paper["excitation"][-1]
    assert np.max(aware["nu"]) <= aware["nu"][0] * (1.0 + 1e-9)  # no excursion of nu


def test_constant_speed_is_live_on_the_default_scenario():
    """The default scenario with constant_speed (|v| = 5 cm/s): finite, and a different
    sigma^2 from the paper's (the strategy is live)."""
    a = simulate(load(None, ['sensing.mode="ideal"', "run.duration_s=3.0"], profile="paper")).trace
    b = simulate(load(None, ['sensing.mode="ideal"', "run.duration_s=3.0",
                             'active.strategy="constant_speed"'], profile="paper")).trace
    assert np.all(np.isfinite(b["nu"]))
    k = min(len(a["t"]), len(b["t"]))
    assert np.max(np.abs(a["sigma2"][:k] - b["sigma2"][:k])) > 1e-6


def test_estimation_aware_switch_leaves_the_default_scenario_unchanged():
    """Far from the goal the task's own motion gathers the excitation (12 e-folds by 3.1 s,
    while nu > 0.75 = 1.25 explore_nu): the exploration never acts and the trace is the
    paper's bit for bit (camera sensing, 5 s)."""
    base = ['sensing.mode="camera"', "run.duration_s=5.0"]
    a = simulate(load(None, base, profile="paper")).trace
    b = simulate(load(None, [*base, "switching.estimation_aware=true"], profile="paper")).trace
    assert np.all(b["gather"][b["t"] > 3.2] == 0.0) and b["gather"][0] == 1.0
    for c in a:
        if c not in ("excitation", "gather"):
            np.testing.assert_array_equal(a[c], b[c], err_msg=c)
    np.testing.assert_array_equal(a["excitation"], b["excitation"])


def test_visibility_weight_of_the_margin():
    g = pack_gains(Gains(visibility_margin=0.05), switch=EstimationAwareSwitch(enabled=True),
                   image=ImageBounds(-0.5, 0.5, -0.4, 0.4))
    s = np.array([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]])
    assert K.visibility_weight(s, g) == 1.0
    s2 = s.copy()
    s2[0, 0] = 0.46  # 0.04 from the border: within the margin
    assert K.visibility_weight(s2, g) == 0.0
    s2[0, 0] = 0.425  # 0.075: inside the fade band (0.05 .. 0.1)
    assert 0.0 < K.visibility_weight(s2, g) < 1.0
    assert K.visibility_weight(s2, Gains().packed) == 1.0  # no margin by default


def test_no_active_term_is_the_same_norm_law_for_every_strategy() -> None:
    """``case1_no_active`` (k_sigma = 0) is the norm law alone whichever ``active.strategy``:
    the baseline every strategy is compared with is one run (constant_speed would otherwise
    still hold |v| at active.speed_mps)."""
    from vsasfm.cli import SCENARIO_DIR

    traces = {}
    for strat in ("paper", "normalized", "constant_speed"):
        cfg = load(SCENARIO_DIR / "default.toml", ['run.case="case1_no_active"',
                                                   "run.duration_s=1.5", "sensing.mode=ideal",
                                                   f'active.strategy="{strat}"'], profile="paper")
        traces[strat] = simulate(cfg).trace
    for strat in ("normalized", "constant_speed"):
        for c in ("nu", "z_norm", "px", "py", "pz"):
            np.testing.assert_array_equal(traces[strat][c], traces["paper"][c], err_msg=c)
    # and with k_sigma > 0 the strategies differ (the test can fail)
    cfg = load(SCENARIO_DIR / "default.toml", ["run.duration_s=1.5", "sensing.mode=ideal",
                                               'active.strategy="constant_speed"'], profile="paper")
    assert not np.array_equal(simulate(cfg).trace["pz"], traces["paper"]["pz"])


@pytest.mark.slow
def test_estimation_aware_switch_on_a_redundant_urdf_arm():
    """The gathering phase on the Panda (7 dof, URDF, Pinocchio per tick: the 5-row task
    leaves a 2-D null space): from the near-goal start the paper's switch leaves the
    image; with the estimation-aware switch the run gathers in phase 0, hands over without
    the guard, and converges (nu_final < 1 % of nu(0))."""
    pytest.importorskip("pinocchio")
    from vsasfm.cli import SCENARIO_DIR

    start = ["scene.init_translation_m=[0.02, -0.01, -0.15]",
             "scene.init_rotation_deg=[3.0, -3.0, 25.0]"]
    path = SCENARIO_DIR / "panda.toml"
    paper = simulate(load(path, start, profile="paper")).summary
    assert paper["end_reason"] == "feature_out_of_image"
    r = simulate(load(path, [*start, "switching.estimation_aware=true"], profile="paper"))
    assert r.summary["end_reason"] == "completed" and r.summary["singular_switches"] == 0
    assert np.any(r.trace["phase"] == 0.0)
    assert r.trace["nu"][-1] < 0.01 * r.trace["nu"][0]


def test_min_norm_cholesky_is_the_pseudo_inverse():
    """The gathering law's solve: ``T^T (T T^T)^-1 b`` equals ``pinv(T) b`` where T has full
    row rank (and reuses its factor); refused (False) where T loses rank."""
    rng = np.random.default_rng(9)
    for n in (5, 6, 7):
        T = rng.normal(size=(5, n))
        b = rng.normal(size=5)
        M = np.zeros((6, 6))
        x = np.zeros(n)
        assert K._min_norm_chol_into(T, b, 1e-6, M, x)
        np.testing.assert_allclose(x, np.linalg.pinv(T) @ b, rtol=1e-10, atol=1e-12)
        b2 = rng.normal(size=5)
        x2 = np.zeros(n)
        assert K._min_norm_chol_into(T, b2, -1.0, M, x2)  # the factor kept in M
        np.testing.assert_allclose(x2, np.linalg.pinv(T) @ b2, rtol=1e-10, atol=1e-12)
    T = rng.normal(size=(5, 6))
    T[4] = T[0] + 1e-9 * T[1]  # (nearly) rank deficient
    x = np.full(6, 7.0)
    assert not K._min_norm_chol_into(T, rng.normal(size=5), 1e-6, np.zeros((6, 6)), x)
    assert np.all(x == 7.0)
