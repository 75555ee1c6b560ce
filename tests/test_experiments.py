"""The paper's claims as regression contracts on the shipped scenarios (ideal sensing)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vsasfm.cli import SCENARIO_DIR
from vsasfm.experiments.metrics import second_order_response, settle_time
from vsasfm.experiments.paper import run_paper
from vsasfm.sim.config import load


def test_second_order_response_solves_the_ode() -> None:
    t = np.linspace(0, 10, 10001)
    for k_p, k_v in ((0.16, 0.8), (0.16, 1.5), (0.5, 0.4)):
        x = second_order_response(t, 1.3, -0.4, k_p, k_v)
        xd = np.gradient(x, t)
        xdd = np.gradient(xd, t)
        res = xdd + k_v * xd + k_p * x
        assert np.max(np.abs(res[5:-5])) < 1e-4
        assert x[0] == pytest.approx(1.3)
        assert xd[1] == pytest.approx(-0.4, abs=1e-2)


def test_settle_time() -> None:
    t = np.arange(6.0)
    assert settle_time(t, np.array([5, 4, 0.1, 2, 0.1, 0.0]), 1.0) == 4.0
    assert settle_time(t, np.array([5, 4, 3, 2, 2, 2.0]), 1.0) is None


@pytest.fixture(scope="module")
def default_ideal() -> dict:
    cfg = load(SCENARIO_DIR / "default.toml", ['sensing.mode="ideal"'], profile="paper")
    return run_paper(cfg, None)


@pytest.mark.slow
def test_claims_default_scenario(default_ideal: dict) -> None:
    claims = {c["id"]: c for c in default_ideal["claims"]}
    for cid in (1, 2, 4, 5, 6):
        assert claims[cid]["holds"] is True, claims[cid]
    runs = default_ideal["runs"]
    assert all(r["end_reason"] == "completed" for r in runs.values())
    assert runs["case1"]["z_settle_s"] < 5.0
    assert runs["case0"]["closed_form_dev"] < 0.02
    assert runs["case1"]["delta_sq_at_switch"] <= 0.02


@pytest.mark.slow
def test_claims_lateral_scenario() -> None:
    cfg = load(SCENARIO_DIR / "lateral.toml", ['sensing.mode="ideal"'], profile="paper")
    top = run_paper(cfg, None, runs=("case0", "case1", "case2"))
    r = top["runs"]
    assert r["case1"]["z_settle_s"] is not None
    assert r["case2"]["z_settle_s"] is None or 2 * r["case1"]["z_settle_s"] <= r["case2"][
        "z_settle_s"]
    assert r["case1"]["nu_match_s"] < (r["case2"]["nu_match_s"] or np.inf)


@pytest.mark.slow
def test_paper_outputs_written(tmp_path: Path) -> None:
    cfg = load(SCENARIO_DIR / "default.toml", ['sensing.mode="ideal"', "run.duration_s=1.0"],
        profile="paper")
    out = tmp_path / "paper"
    run_paper(cfg, out)
    top = json.loads((out / "summary.json").read_text())
    assert set(top["runs"]) == {"case0", "case1", "case2", "case3", "case1_no_phase2",
                                "case1_no_active"}
    for run in top["runs"]:
        header = (out / run / "trace.csv").read_text().splitlines()[0].split(",")
        for col in ("t", "nu", "z_norm", "phase", "lambda", "delta_sq", "sigma2", "px", "py",
                    "pz", "x0", "y3", "chi0", "chi_hat3"):
            assert col in header
        assert (out / run / "summary.json").is_file()
        assert (out / run / "config.toml").is_file()
    for f in ("fig1_lambda", "fig2_nu", "fig3_z", "fig4a_trajectory", "fig4b_features",
              "fig5a_nu_switch", "fig5b_delta"):
        assert (out / "figures" / f"{f}.png").stat().st_size > 1000
        assert (out / "figures" / f"{f}.pdf").is_file()
    assert "claims" in (out / "report.md").read_text()
    assert not (tmp_path / "paper.partial").exists()


@pytest.mark.slow
def test_claim3_phase2_scenario() -> None:
    """Lemma 1.1 / Fig. 5: with phase 2, nu follows (12) after the switch; without, it departs."""
    cfg = load(SCENARIO_DIR / "phase2.toml", ['sensing.mode="ideal"'], profile="paper")
    top = run_paper(cfg, None, runs=("case1", "case1_no_phase2"))
    r = top["runs"]
    assert r["case1"]["phase2_duration_s"] > 1.0
    assert r["case1_no_phase2"]["delta_sq_at_switch"] >= cfg["gains"]["delta_T"]
    assert r["case1"]["nu_dev_after_switch"] < 0.2 * r["case1_no_phase2"]["nu_dev_after_switch"]
    claims = {c["id"]: c for c in top["claims"]}
    assert claims[3]["holds"] is True


@pytest.mark.slow
def test_depth_prior_scenario_case2_converges_but_slower() -> None:
    """With Z_hat(0) = 0.5 m (closer to the true ~0.65 m) case 2 converges too; case 1 stays
    faster, by less than the 2x of claim 1 (reported, not hidden)."""
    cfg = load(SCENARIO_DIR / "depth_prior.toml", ['sensing.mode="ideal"'], profile="paper")
    top = run_paper(cfg, None, runs=("case0", "case1", "case2"))
    r = top["runs"]
    assert r["case2"]["z_settle_s"] is not None
    assert 1.5 * r["case1"]["z_settle_s"] < r["case2"]["z_settle_s"]
