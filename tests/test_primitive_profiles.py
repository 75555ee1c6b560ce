"""Primitives from the commands as a user types them: the per-target defaults
(:mod:`vsasfm.sim.target_defaults`) and the robust profile on spheres and cylinders (the
estimation-aware switch's hold of phase 1, the QP of law (9) under the joint limits)."""

from __future__ import annotations

import numpy as np
import pytest

from vsasfm.cli import SCENARIO_DIR
from vsasfm.core import kernels as K
from vsasfm.core import primitive as KP
from vsasfm.sim.config import load, schema_defaults, to_toml
from vsasfm.sim.simulator import simulate
from vsasfm.sim.target_defaults import TARGET_DEFAULTS


def _cfg(*over, profile="paper", path=None):
    return load(path, list(over), profile=profile)


@pytest.mark.parametrize("target", ["sphere", "cylinder"])
def test_a_primitive_target_brings_its_own_start_and_gains(target):
    """``scene.target`` alone selects the target's row; a key the user sets wins; the point
    targets keep the schema's values; the written config.toml loads back to the same."""
    cfg = _cfg(f'scene.target="{target}"')
    for (sec, key), v in TARGET_DEFAULTS[target].items():
        assert cfg[sec][key] == v, (sec, key)
    mine = _cfg(f'scene.target="{target}"', "observer.alpha=1500.0",
                'active.strategy="paper"')
    assert mine["observer"]["alpha"] == 1500.0 and mine["active"]["strategy"] == "paper"
    # the same key set in an earlier layer (another value than the default) stays as set
    early = load(None, ["observer.alpha=3000.0"], profile="paper")
    later = load(None, [f'scene.target="{target}"'], base=early, profile="paper")
    assert later["observer"]["alpha"] == 3000.0
    # the shipped scenario (default.toml: the schema's start) then the target
    paper = _cfg(f'scene.target="{target}"', path=SCENARIO_DIR / "default.toml")
    assert paper["scene"]["init_rotation_deg"] == cfg["scene"]["init_rotation_deg"]
    # a later layer that names the robust profile keeps the target's values (and the
    # profile's own keys change)
    rob = load(None, ['run.profile="robust"'], base=cfg, profile="paper")
    for (sec, key), v in TARGET_DEFAULTS[target].items():
        assert rob[sec][key] == v, (sec, key)
    assert rob["control"]["limits"] == "qp"
    both = _cfg('run.profile="robust"', f'scene.target="{target}"')
    assert both == rob
    # back to a point target: the schema's values again
    back = load(None, ['scene.target="square"'], base=cfg, profile="paper")
    sd = schema_defaults()
    for sec, key in TARGET_DEFAULTS[target]:
        assert back[sec][key] == sd[sec][key], (sec, key)
    # recorded: the resolved values round-trip through the run's config.toml
    import tomllib

    again = load(None, [], base=tomllib.loads(to_toml(cfg)), profile="paper")
    for sec, key in TARGET_DEFAULTS[target]:
        assert again[sec][key] == cfg[sec][key]


def test_points_and_the_shipped_primitive_scenarios_are_unchanged():
    sd = schema_defaults()
    sq = _cfg(path=SCENARIO_DIR / "default.toml")
    for row in TARGET_DEFAULTS.values():
        for sec, key in row:
            assert sq[sec][key] == sd[sec][key]
    cyl = _cfg(path=SCENARIO_DIR / "primitive_cylinder.toml")
    assert cyl["scene"]["init_rotation_deg"] == [10.0, 10.0, 110.0]  # set by the scenario
    assert cyl["robot"]["name"] == "free"


def _controller(kind_cfg, excite):
    """One controller evaluation at the goal's neighbourhood (nu < nu_T) of the sphere."""
    from vsasfm.core.pack import pack_loop
    from vsasfm.estimation.observer import ActiveSfMObserver
    from vsasfm.sim.config import typed
    from vsasfm.sim.engines.primitive import build_primitive_scene, controller_workspace
    from vsasfm.sim.engines.setup import avoidance_of, make_controller
    from vsasfm.sim.types import CASE_SPECS

    cfg = typed(kind_cfg)
    sc = build_primitive_scene(cfg)
    spec = CASE_SPECS["case1"]
    ob = cfg.observer
    cst = pack_loop(make_controller(cfg, spec),
                    ActiveSfMObserver(alpha=ob.alpha, h_mode=ob.h_mode, h_min=ob.h_min,
                                      h_const=ob.h_const, integrator=ob.integrator),
                    sc.robot, spec.depth_source, cfg.run.velocity_feedback, np.zeros((1, 2)),
                    None, np.ones(1), True, True, avoidance_of(cfg))
    g, _op, rp, *_ = K.cst_views(cst, 1)
    _amax, _lo, _hi, jl, lims = K.limit_views(cst, 1)
    s = sc.f_star + np.array([[0.01, 0.0, 0.0]])  # nu = 0.01 < nu_T
    n = sc.robot.n_dof
    JC = np.ascontiguousarray(sc.robot.camera_jacobian(sc.q_star))
    ws = controller_workspace(sc.basis, n)
    qdd, diag = np.zeros(n), np.zeros(K.D_SIZE)
    ph = KP.controller_eval(sc.kind, s, sc.chi_star.copy(), np.zeros(n), sc.f_star,
                            K.PHASE_NORM_ACTIVE, int(cst[K.C_STRATEGY]), False, g, JC,
                            np.zeros_like(JC), False, ws, sc.q_star.copy(), jl, lims, qdd,
                            diag, excite)
    del rp
    return ph, diag


def test_the_estimation_aware_switch_holds_phase_1_on_a_primitive():
    """Near the goal (nu < nu_T): the paper's switching leaves phase 1; with the switch and
    less excitation than switching.excitation_efolds it stays; past the fade it leaves."""
    paper = _cfg('scene.target="sphere"')
    # off by default on a primitive (sim.target_defaults: without the gathering law the hold
    # stalls law (10) near the goal); the robust profile's value when asked for
    assert not _cfg('scene.target="sphere"', profile="robust")["switching"]["estimation_aware"]
    robust = _cfg('scene.target="sphere"', "switching.estimation_aware=true", profile="robust")
    ph, _ = _controller(paper, 0.0)
    assert ph != K.PHASE_NORM_ACTIVE
    ph, diag = _controller(robust, 0.0)
    assert ph == K.PHASE_NORM_ACTIVE and diag[K.D_GATHER] == 1.0
    n_min = robust["switching"]["excitation_efolds"]
    ph, diag = _controller(robust, 1.01 * n_min * (1.0 + robust["switching"]["excitation_fade"]))
    assert ph != K.PHASE_NORM_ACTIVE and diag[K.D_GATHER] == 0.0


def test_the_qp_keeps_the_gantry_inside_its_limits_on_a_cylinder():
    """The cylinder from the points' start (110 deg about the optical axis) on the gantry:
    the paper's profile ends at joint 4's limit (the axis' short way); the QP of law (9)
    holds every joint inside its limits (active on many ticks) and the run goes on."""
    over = ['scene.target="cylinder"', "scene.init_rotation_deg=[10.0, 10.0, 110.0]",
            'sensing.mode="ideal"', 'run.case="case1"', "run.duration_s=7.0"]
    rp = simulate(_cfg(*over))
    assert rp.summary["end_reason"] == "joint_limit"
    rr = simulate(_cfg(*over, profile="robust"))
    assert rr.summary["end_reason"] == "completed"
    assert rr.extras["qp_active_ticks"] > 100
    lo, hi = rr.extras["scene"].robot.q_min, rr.extras["scene"].robot.q_max
    q = np.stack([rr.trace[f"q{j}"] for j in range(6)], axis=1)
    assert np.all(q >= lo) and np.all(q <= hi)


@pytest.mark.slow
@pytest.mark.parametrize("target", ["sphere", "cylinder"])
def test_the_robust_profile_converges_on_a_primitive(target):
    """`vsasfm run --set scene.target=...` as typed (the robust profile, camera sensing,
    the gantry, the target's defaults): nu below 1 % of nu(0) within 30 s and chi_hat
    within 1 % of 1/R, no joint limit reached."""
    from vsasfm.experiments.metrics import run_metrics

    cfg = _cfg(f'scene.target="{target}"', 'run.case="case1"', profile="robust",
               path=SCENARIO_DIR / "default.toml")
    r = simulate(cfg)
    m = run_metrics(r.trace, cfg["gains"])
    assert r.summary["end_reason"] == "completed"
    assert m["nu_settle_1pct_s"] is not None and m["nu_settle_1pct_s"] < 30.0
    assert r.summary["chi_rel_err_final"] < 0.01
