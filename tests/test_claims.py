"""The paper's claims are judged once: ``vsasfm paper``'s claims and the study's statements
give the same verdict wherever they compare the same two runs (rules of
:mod:`vsasfm.experiments.claims`)."""

from __future__ import annotations

import itertools

from vsasfm.experiments.claims import evaluate_claims
from vsasfm.study.analysis import REPRODUCED, statements

TIMES = (None, 0.5, 2.0, 4.0, 9.0)


def _both(case: dict[str, dict[str, float | None]]) -> tuple[dict, dict]:
    runs = {c: {"end_reason": "completed", **case.get(c, {})} for c in (
        "case0", "case1", "case2", "case3", "case1_no_phase2", "case1_no_active")}
    cfg = {"gains": {"delta_T": 0.02}, "sensing": {"mode": "ideal"}}
    claims = {c["id"]: c for c in evaluate_claims(runs, cfg)}
    values = {f"claims.{c}.{k}": v for c, m in runs.items() for k, v in m.items()}
    return claims, {s["id"]: s for s in statements(values, {"claims": "claims"})}


def test_settling_faster_is_one_rule() -> None:
    for z1, z2 in itertools.product(TIMES, TIMES):
        claims, st = _both({"case1": {"z_settle_s": z1}, "case2": {"z_settle_s": z2}})
        # the study counts case 2 settling: a case 2 that never settles is its map's question
        assert (st["S2"]["verdict"] == REPRODUCED) == (claims[1]["holds"] and z2 is not None)


def test_matching_earlier_is_one_rule() -> None:
    for m1, m2 in itertools.product(TIMES, TIMES):
        claims, st = _both({"case1": {"nu_match_s": m1}, "case2": {"nu_match_s": m2}})
        assert (st["S5"]["verdict"] == REPRODUCED) == bool(claims[2]["holds"])


def test_closed_form_is_one_rule() -> None:
    for cf in (None, 0.001, 0.019, 0.03, 0.2):
        claims, st = _both({"case0": {"closed_form_dev": cf}})
        assert claims[5]["holds"] == (cf is not None and cf < 0.02)
        assert (st["S13"]["verdict"] == REPRODUCED) == (cf is not None and cf < 0.05)


def test_case3_only_at_the_end_is_one_rule() -> None:
    """Claim 6 and S7: case 1 matches case 0 strictly before case 3 (or case 3 never);
    neither matching decides nothing (n/a, "not decided by these runs")."""
    from vsasfm.study.analysis import NOT, UNJUDGED

    for m1, m3 in itertools.product(TIMES, TIMES):
        claims, st = _both({"case1": {"nu_match_s": m1}, "case3": {"nu_match_s": m3}})
        holds, verdict = claims[6]["holds"], st["S7"]["verdict"]
        if m1 is None and m3 is None:
            assert holds is None and "neither" in claims[6]["na_reason"]
            assert verdict == UNJUDGED
        else:
            expect = m1 is not None and (m3 is None or m1 < m3)
            assert holds is expect
            assert verdict == (REPRODUCED if expect else NOT)
