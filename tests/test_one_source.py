"""One source per fact: the configuration's defaults of the gains, the observer and the
joint-limit avoidance are the library's dataclasses' own, key by key; the Python-facing
``r_active`` is the compiled controller's for every active strategy; ``Gains`` holds gains
only (the controller's other choices are their own objects, packed into the same block)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vsasfm.control.gains import (
    ACTIVE_STRATEGY_NAMES,
    ActiveTerm,
    EstimationAwareSwitch,
    Gains,
    ImageBounds,
    pack_gains,
)
from vsasfm.control.limits import JointLimitAvoidance
from vsasfm.estimation.observer import ActiveSfMObserver
from vsasfm.sim.config import SCHEMA, defaults
from vsasfm.sim.engines.setup import avoidance_of, make_controller, make_gains, make_loop
from vsasfm.sim.scene import build_scene
from vsasfm.sim.types import CASE_SPECS

#: every configuration key whose default is a library default: (section, key) -> (object,
#: attribute)
DERIVED = {
    **{("gains", f): (Gains, f) for f in (
        "k_p", "k_v", "k_d1", "k_d2", "k_sigma", "nu_T", "nu_bar_T", "delta_T", "mu_guard",
        "mu_guard_width", "mu_guard_latch")},
    ("active", "strategy"): (ActiveTerm, "strategy"),
    ("active", "speed_mps"): (Gains, "speed_mps"),
    ("active", "speed_gain"): (Gains, "speed_gain"),
    ("switching", "estimation_aware"): (EstimationAwareSwitch, "enabled"),
    **{("switching", f): (Gains, f) for f in (
        "excitation_efolds", "excitation_fade", "fade_time_s", "explore_nu",
        "explore_speed_mps", "explore_turn_rate", "centroid_bandwidth")},
    ("control", "jl_rho"): (JointLimitAvoidance, "rho"),
    ("control", "jl_rho1"): (JointLimitAvoidance, "rho1"),
    ("control", "k_jl"): (JointLimitAvoidance, "k_jl"),
    **{("observer", f): (ActiveSfMObserver, f) for f in (
        "alpha", "h_mode", "h_min", "h_const", "integrator")},
}


@pytest.mark.parametrize("sec_key", sorted(DERIVED), ids=lambda k: ".".join(k))
def test_schema_default_is_the_library_default(sec_key: tuple[str, str]) -> None:
    cls, attr = DERIVED[sec_key]
    sec, key = sec_key
    assert SCHEMA[sec][key].default == getattr(cls(), attr)


def test_every_gains_section_key_is_derived() -> None:
    """No key of the gains, observer or active sections keeps a default of its own."""
    for sec in ("gains", "observer", "active"):
        for key in SCHEMA[sec]:
            assert (sec, key) in DERIVED, f"{sec}.{key}"


def test_default_configuration_builds_the_default_objects() -> None:
    """The objects the simulator builds from the default configuration are the library's
    defaults in every field the configuration sets (the paper profile: the schema's column;
    the robust profile's differences are tests/test_profiles.py's)."""
    cfg = defaults(profile="paper")
    g = make_gains(cfg, CASE_SPECS["case1"])
    ref = Gains()
    for f in dataclasses.fields(Gains):
        assert getattr(g, f.name) == getattr(ref, f.name), f.name
    ctl = make_controller(cfg, CASE_SPECS["case1"])
    assert ctl.active == ActiveTerm() and ctl.switch == EstimationAwareSwitch()
    assert ctl.image != ImageBounds()  # the camera's image, not the default (no border)
    assert avoidance_of(cfg) == JointLimitAvoidance()
    loop = make_loop(cfg, build_scene(cfg))
    for f in dataclasses.fields(ActiveSfMObserver):
        assert getattr(loop.observer, f.name) == getattr(ActiveSfMObserver(), f.name), f.name


@pytest.mark.parametrize("strategy", ["paper", "normalized", "constant_speed"])
def test_r_active_is_the_kernels_per_strategy(strategy: str) -> None:
    """``control.laws.r_active`` is the ``r`` of (11) that the compiled controller uses, for
    every ``active.strategy`` (the constant-speed strategy's command differs from (8))."""
    from vsasfm.control import laws
    from vsasfm.core import kernels as K
    from vsasfm.robots import Afma6

    rng = np.random.default_rng(3)
    robot = Afma6()
    q = np.array([0.0, -0.1, 0.4, 0.0, 0.15, 0.0]) + rng.normal(0, 0.02, 6)
    s = rng.normal(0, 0.1, (4, 2))
    tk = laws.task_kinematics(s, np.full(4, 2.0), q, rng.normal(0, 0.05, 6), robot,
                              np.zeros((4, 2)))
    gains = Gains()
    r = laws.r_active(tk, gains, ActiveTerm(strategy))
    out = np.empty(6)
    K.active_r(tk.s, tk.u, tk.e_dot, tk.J_C, tk.J_C_dot, tk.q_dot,
               pack_gains(gains, ActiveTerm(strategy)), out)
    np.testing.assert_array_equal(r, out)
    qs, _ = laws.active_term(tk, gains)  # (8) as printed
    paper = qs - gains.k_d1 * tk.q_dot
    if strategy == "paper":
        np.testing.assert_allclose(r, paper, rtol=1e-12, atol=1e-12)
    else:  # the strategy is honoured, not silently (8)
        assert np.max(np.abs(r - paper)) > 1e-6


def test_gains_hold_numbers_only() -> None:
    """Every field of ``Gains`` is a number; the strategy names, the switch and the image
    bounds are the controller's other objects, packed by one function."""
    assert all(f.type in ("float", float) for f in dataclasses.fields(Gains))
    from vsasfm.core.pack import ACTIVE_STRATEGIES

    assert tuple(ACTIVE_STRATEGIES) == ACTIVE_STRATEGY_NAMES  # the kernel codes of each name
    ctl = make_controller(defaults(profile="robust"), CASE_SPECS["case1"])
    np.testing.assert_array_equal(
        ctl.packed, pack_gains(ctl.gains, ctl.active, ctl.switch, ctl.image))
    with pytest.raises(ValueError, match="active_strategy: must be one of 'paper'"):
        ActiveTerm("fast")
    with pytest.raises(ValueError, match="estimation_aware: must be true or false"):
        EstimationAwareSwitch(1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="image_bounds: must have x_lo < x_hi"):
        ImageBounds(0.5, -0.5, -0.4, 0.4)
