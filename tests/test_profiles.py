"""Profiles (:mod:`vsasfm.sim.profiles`): the two columns of defaults, how a layer that
names a profile switches the keys left at the defaults, and who defaults to which."""

from __future__ import annotations

import pytest

from vsasfm.sim import profiles as P
from vsasfm.sim.config import SCHEMA, ConfigError, defaults, load, merge
from vsasfm.sim.reference import reference_rows, reference_text


def test_both_columns_of_defaults() -> None:
    rob, pap = defaults("robust"), defaults("paper")
    assert rob["run"]["profile"] == "robust" and pap["run"]["profile"] == "paper"
    assert defaults() == rob  # the default profile
    # the paper profile is the schema's values, key for key
    for sec, keys in SCHEMA.items():
        for k, key in keys.items():
            if (sec, k) != ("run", "profile"):
                assert pap[sec][k] == key.default, f"{sec}.{k}"
    # the robust profile differs exactly by its declared table
    diff = {(s, k) for s in rob for k in rob[s] if rob[s][k] != pap[s][k]}
    assert diff == set(P.PROFILES["robust"]) | {("run", "profile")}
    assert rob["switching"]["estimation_aware"] is True and rob["control"]["limits"] == "qp"
    assert rob["switching"]["visibility_margin_px"] == 15.0
    assert rob["switching"]["explore_rate_fraction"] == 0.5
    assert pap["switching"]["explore_rate_fraction"] == 0.0
    assert (rob["gains"]["k_p"], rob["gains"]["k_v"]) == (0.25, 1.0)
    assert (pap["gains"]["k_p"], pap["gains"]["k_v"]) == (0.16, 0.8)  # [P]'s
    assert pap["switching"]["estimation_aware"] is False and pap["control"]["limits"] == "none"
    # what every profile keeps on: the singularity guard and the joint-limit avoidance
    for cfg in (rob, pap):
        assert cfg["gains"]["mu_guard"] == 2.0 and cfg["control"]["joint_limits"] == "avoid"


def test_config_list_shows_both_columns() -> None:
    rows = {(r["section"], r["key"]): r for r in reference_rows()}
    r = rows[("control", "limits")]
    assert (r["default_robust"], r["default_paper"]) == ('"qp"', '"none"')
    r = rows[("switching", "estimation_aware")]
    assert (r["default_robust"], r["default_paper"]) == ("true", "false")
    assert 'control.limits  (string, default (robust) "qp", default (paper) "none"' in \
        reference_text()


def test_a_layer_naming_a_profile_switches_the_keys_left_at_defaults() -> None:
    cfg = merge(defaults("robust"), {"run": {"profile": "paper"}})
    assert cfg == defaults("paper")
    back = merge(cfg, {"run": {"profile": "robust"}})
    assert back == defaults("robust")
    # a key the same layer sets stays as set; one set before to a non-default value too
    cfg = merge(defaults("robust"), {"run": {"profile": "paper"},
                                     "control": {"limits": "qp"}})
    assert cfg["control"]["limits"] == "qp" and cfg["switching"]["estimation_aware"] is False
    cfg = merge(merge(defaults("paper"), {"switching": {"estimation_aware": True}}),
                {"run": {"profile": "robust"}})
    assert cfg["switching"]["estimation_aware"] is True and cfg["control"]["limits"] == "qp"


def test_load_profile_argument_and_layers() -> None:
    assert load(None, [])["run"]["profile"] == "robust"
    assert load(None, [], profile="paper") == defaults("paper")
    cfg = load(None, ['run.profile="robust"'], profile="paper")
    assert cfg == defaults("robust")


def test_bad_profile_is_a_one_line_error() -> None:
    with pytest.raises(ConfigError, match=r"run.profile.*'robust', 'paper'"):
        load(None, ['run.profile="fast"'])
    with pytest.raises(ConfigError, match="run.profile: unknown profile"):
        defaults("fast")


def test_cli_paper_uses_the_paper_profile_and_run_the_robust_one() -> None:
    import argparse

    from vsasfm import cli

    ns = argparse.Namespace(sensing=None, robot=None, plant=None, set=[], config=None,
                            scenario="default")
    assert cli._base_config(ns, profile="paper")["run"]["profile"] == "paper"
    assert cli._base_config(ns)["run"]["profile"] == "robust"
    ns.set = ['run.profile="robust"']
    assert cli._base_config(ns, profile="paper")["run"]["profile"] == "robust"


def test_findings_study_runs_the_paper_profile() -> None:
    from vsasfm.study import spec

    assert spec.STUDY_PROFILE == "paper"


SIX = [[-0.12, -0.12, 0.02], [0.12, -0.12, -0.03], [0.12, 0.12, 0.04],
       [-0.12, 0.12, -0.05], [0.0, -0.06, 0.0], [-0.06, 0.03, 0.0]]
#: the own-target how-to's start, and a start near the goal (both 6 non-coplanar points)
STARTS = {"howto": ([-0.05, -0.05, -0.1], [5.0, 5.0, 60.0]),
          "near_goal": ([0.02, -0.01, -0.15], [3.0, -3.0, 25.0])}


@pytest.mark.slow
@pytest.mark.parametrize("start", sorted(STARTS))
def test_the_six_point_starts_converge_with_the_robust_profile(start: str) -> None:
    """The how-to's 6 points leave the image with the paper's strategy, the start near the
    goal ends above 1 % of nu(0); the robust profile converges both (docs/robust.md)."""
    import numpy as np

    from vsasfm.sim.simulator import simulate

    t, r = STARTS[start]
    over = ['scene.target="points"', f"scene.points_m={SIX}", 'run.case="case1"',
            f"scene.init_translation_m={t}", f"scene.init_rotation_deg={r}",
            'sensing.mode="ideal"']
    rob = simulate(load(None, over))
    nu = np.asarray(rob.trace["nu"])
    assert rob.summary["end_reason"] == "completed"
    assert nu[-1] < 0.005 * nu[0] and np.nanmax(nu) <= 1.001 * nu[0]
    pap = simulate(load(None, over, profile="paper"))
    if start == "howto":
        assert pap.summary["end_reason"] == "feature_out_of_image"
    else:
        nu_p = np.asarray(pap.trace["nu"])
        assert pap.summary["end_reason"] == "completed" and nu_p[-1] > 0.01 * nu_p[0]


def test_config_toml_records_the_profile_and_the_camera_used(tmp_path) -> None:
    """``config.toml`` beside a result: the profile, the calibration file's intrinsics and
    its distortion (``[meta]``, ignored when loaded back: the same configuration)."""
    import tomllib

    from vsasfm.sim.config import to_toml
    from vsasfm.sim.scene import camera_as_used
    from vsasfm.vision.calibration import load_calibration

    cfg = load(None, ['sensing.calibration="package:wide_lens.yaml"'])
    text = to_toml(camera_as_used(cfg))
    back = tomllib.loads(text)
    cal = load_calibration("package:wide_lens.yaml")
    assert back["run"]["profile"] == "robust"
    assert back["meta"]["distortion_k1_k2_p1_p2_k3"] == [float(x) for x in cal.dist_array]
    for k in ("width", "height", "px", "py", "u0", "v0"):
        assert back["sensing"][k] == getattr(cal.intrinsics, k)
    f = tmp_path / "config.toml"
    f.write_text(text)
    assert load(f) == cfg  # loads back the same configuration
    plain = load(None, [], profile="paper")
    assert tomllib.loads(to_toml(camera_as_used(plain))) == plain
