"""Spheres, cylinders and spherical points in closed loop: the paper's cases on the shipped
scenarios (ideal sensing), the configuration's errors, camera sensing."""

from __future__ import annotations

import numpy as np
import pytest

from vsasfm.cli import SCENARIO_DIR
from vsasfm.errors import ConfigError
from vsasfm.experiments.metrics import closed_form_deviation, run_metrics
from vsasfm.sim.config import load
from vsasfm.sim.simulator import simulate


def _run(scenario, case, *over):
    cfg = load(SCENARIO_DIR / f"primitive_{scenario}.toml",
               ['sensing.mode="ideal"', f'run.case="{case}"', *over])
    r = simulate(cfg, name=case)
    return r, run_metrics(r.trace, cfg["gains"])


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sphere", "cylinder"])
def test_case1_converges_and_the_active_term_speeds_the_estimation(scenario):
    """Case 1: nu below 1 % of nu(0) within 30 s, chi_hat within 1 % of 1/R; against
    k_sigma = 0 (case1_no_active) the active term raises sigma^2 and z settles sooner."""
    r1, m1 = _run(scenario, "case1")
    r0, m0 = _run(scenario, "case1_no_active")
    assert r1.summary["end_reason"] == "completed"
    assert m1["nu_settle_1pct_s"] is not None and m1["nu_settle_1pct_s"] < 30.0
    assert r1.summary["chi_rel_err_final"] < 0.01
    assert m1["sigma2_mean_0_5s"] > 1.25 * m0["sigma2_mean_0_5s"]
    assert m1["z_settle_s"] < m0["z_settle_s"]


@pytest.mark.slow
def test_sphere_case0_follows_the_closed_form_and_case3_is_case0():
    """Case 0 (the true chi) on the sphere follows (13) on the features; chi is constant
    (1/R), so case 3 (chi_hat = chi*) is case 0."""
    r0, _ = _run("sphere", "case0", "run.duration_s=8.0")
    r3, _ = _run("sphere", "case3", "run.duration_s=8.0")
    sc = r0.extras["scene"]
    cfg = load(SCENARIO_DIR / "primitive_sphere.toml")
    assert closed_form_deviation(r0.trace, sc.f_star, cfg["gains"], 1,
                                 sc.feature_columns()) < 0.02
    np.testing.assert_allclose(r3.trace["nu"], r0.trace["nu"], rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["sphere", "cylinder"])
def test_cases_2_and_3_on_each_primitive(scenario):
    """Case 2 (law (9) on the estimate from the start) converges on a primitive, with its
    ``z`` settling later than case 1's (claim 1's ratio, 2x); case 3 (``chi_hat = chi*``)
    is case 0 on both, whose unknown ``1/R`` is constant (the sphere's: above)."""
    r2, m2 = _run(scenario, "case2")
    _r1, m1 = _run(scenario, "case1", "run.duration_s=8.0")
    assert r2.summary["end_reason"] == "completed"
    assert m2["nu_settle_1pct_s"] is not None and m2["nu_settle_1pct_s"] < 30.0
    assert r2.summary["chi_rel_err_final"] < 0.01
    assert m2["z_settle_s"] > 2.0 * m1["z_settle_s"]
    if scenario == "cylinder":
        r3, _ = _run(scenario, "case3", "run.duration_s=8.0")
        r0, _ = _run(scenario, "case0", "run.duration_s=8.0")
        np.testing.assert_allclose(r3.trace["nu"], r0.trace["nu"], rtol=0, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["cylinder", "spherical_points"])
def test_case0_follows_the_closed_form_on_the_task_chart(scenario):
    """Case 0 follows (13) on the task error ``e = B^T (s - s*)`` of the features' chart
    (the cylinder's 4 coordinates, 2 per spherical point), which the trace's ``nu`` is the
    norm of."""
    r0, _ = _run(scenario, "case0", "run.duration_s=8.0")
    sc = r0.extras["scene"]
    cfg = load(SCENARIO_DIR / f"primitive_{scenario}.toml")
    cols = sc.task_columns()
    assert len(cols) == {"cylinder": 4, "spherical_points": 8}[scenario]
    assert closed_form_deviation(r0.trace, [0.0] * len(cols), cfg["gains"], 1, cols) < 0.02
    s0 = np.array([[r0.trace[f"s0_{k}"][0] for k in range(sc.f_star.shape[1])]])
    if scenario == "cylinder":
        assert np.linalg.norm(sc.task_error(s0)) == pytest.approx(r0.trace["nu"][0], rel=1e-12)


def test_spherical_points_run_and_match_the_planar_scene():
    """The square under the spherical projection: the same poses, features on the unit
    sphere, a short run that starts, moves and estimates."""
    cfg = load(SCENARIO_DIR / "primitive_spherical_points.toml",
               ['sensing.mode="ideal"', "run.duration_s=0.5"])
    r = simulate(cfg)
    assert r.summary["end_reason"] == "completed"
    s = np.stack([r.trace[f"s0_{k}"] for k in range(3)], axis=1)
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 1.0, atol=1e-12)
    x0 = r.trace["x0"][0]
    assert x0 == pytest.approx(s[0, 0] / s[0, 2], abs=1e-12)
    assert r.trace["z_norm"][-1] < r.trace["z_norm"][0]


def test_sphere_camera_sensing_runs():
    """Camera sensing of the sphere: frames at 30 fps, latency, 0.25 px on 32 contour points
    through a fitted conic; the estimate moves towards 1/R."""
    cfg = load(SCENARIO_DIR / "primitive_sphere.toml", ["run.duration_s=2.0"])
    r = simulate(cfg)
    assert r.summary["end_reason"] == "completed"
    assert r.trace["z_norm"][-1] < 0.5 * r.trace["z_norm"][0]
    err = np.hypot(r.trace["xm0"] - r.trace["x0"], r.trace["ym0"] - r.trace["y0"])
    assert np.nanmax(err[r.trace["t"] > 0.1]) * 600.0 < 3.0  # px: noise + latency


@pytest.mark.parametrize("over, key", [
    (['scene.projection="spherical"', 'sensing.mode="image"'], "sensing.mode"),
    (['scene.target="cylinder"', 'robot.plant="mujoco"'], "robot.plant"),
    (['scene.target="sphere"', 'scene.projection="planar"'], "scene.projection"),
    (['scene.target="square"', "scene.radius_m=0.2"], "scene.radius_m"),
    (['scene.target="sphere"', "scene.axis_length_m=0.2"], "scene.axis_length_m"),
    (['scene.target="sphere"', 'active.strategy="constant_speed"'], "active.strategy"),
    (['scene.target="sphere"', "scene.radius_m=0.6"], "scene.target"),
])
def test_bad_primitive_configurations_name_the_key(over, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        simulate(load(None, over + ["run.duration_s=0.01"], profile="paper"))


@pytest.mark.slow
def test_cli_run_writes_a_sphere_run(tmp_path):
    """`vsasfm run --scenario primitive_sphere` writes its trace, summary and figures (the
    desired image points of Fig. 4b: the ellipse's centre)."""
    import json

    from vsasfm import cli

    out = tmp_path / "o"
    assert cli.main(["run", "--scenario", "primitive_sphere", "--set", "run.duration_s=0.2",
                     "--set", 'sensing.mode="ideal"', "--out", str(out)]) == 0
    summ = json.loads((out / "summary.json").read_text())
    assert summ["feature_kind"] == "sphere"
    np.testing.assert_allclose(summ["s_star"], [[0.0, 0.0]], atol=1e-12)
    assert (out / "figures" / "fig3_z.png").is_file()
