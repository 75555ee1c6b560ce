"""The paper's claims ([P] Sec. IV) judged once: the rules that compare measured metrics.

Two outputs judge the paper's claims, from the same rules written here:

- ``vsasfm paper`` (:func:`evaluate_claims`): the seven claims on its six runs, ``holds``
  True / False / None in ``summary.json`` and ``report.md``;
- ``vsasfm study`` (:func:`vsasfm.study.analysis.statements`): the statements of Sec. IV on
  a study's data (its ``claims`` part is the same six runs), with the verdicts of the
  findings page; the statements that compare two runs' times and the closed-form response
  use the rules below.

A time that is ``None`` (``z_settle_s``, ``nu_match_s``) means *never within the run*: it is
later than any measured time.

"Case 3 reaches case 0's behaviour only at the end of the motion" (the paper's claim 6, the
study's S7) is :func:`reaches_only_at_end`: it holds when case 1 matches case 0 and case 3
strictly later (or never); it does not when case 3 matches first or at the same time; and it
cannot be judged when neither matches within the run (before, the paper's report counted
that as holding, the study's page as not reproduced).

Claims are judged only on runs that completed: a claim that needs a run that ended early
(``end_reason`` other than ``completed``/``converged``) is not applicable, ``holds = None``
with ``na_reason`` such as ``"case1 ended: joint_limit at 0.95 s"`` (:data:`CLAIM_RUNS`).
"""

from __future__ import annotations

from typing import Any

#: The runs each claim is measured on (a claim needing a run that ended early is n/a).
CLAIM_RUNS: dict[int, tuple[str, ...]] = {
    1: ("case1", "case2"), 2: ("case0", "case1", "case2"), 3: ("case1", "case1_no_phase2"),
    4: ("case1",), 5: ("case0",), 6: ("case0", "case1", "case2", "case3"),
    7: ("case1", "case1_no_active")}

#: End reasons of a run that completed (others: the run ended early on a fault).
COMPLETED = ("completed", "converged")

#: ``z_settle_s`` of case 1 at least this many times smaller than case 2's: "converges
#: significantly faster" (Fig. 3).
FASTER_FACTOR = 2.0

#: ``max_t |e - e_cf| / |e(0)|`` below which case 0 follows the closed form of (13): with
#: ideal sensing (``vsasfm paper``), with camera sensing (30 fps, noise, latency: the study).
CLOSED_FORM_TOL_IDEAL = 0.02
CLOSED_FORM_TOL_CAMERA = 0.05


def _time(t: Any) -> float:
    """A measured time; ``None`` (never within the run) is later than any."""
    return float("inf") if t is None else float(t)


def settles_faster(z_fast: Any, z_slow: Any, factor: float = FASTER_FACTOR) -> bool:
    """``z_fast`` settles, at least ``factor`` times sooner than ``z_slow`` (which may never
    settle)."""
    return z_fast is not None and factor * _time(z_fast) <= _time(z_slow)


def matches_earlier(m_early: Any, m_late: Any) -> bool:
    """``m_early`` is a time (the run's nu matched case 0's) strictly before ``m_late``
    (which may be never)."""
    return m_early is not None and _time(m_early) < _time(m_late)


def reaches_only_at_end(m1: Any, m3: Any) -> bool | None:
    """Claim 6 / S7 on the times case 1 and case 3 match case 0 (``None``: never): case 1
    first (:func:`matches_earlier`); ``None`` when neither matches within the run."""
    if m1 is None and m3 is None:
        return None
    return matches_earlier(m1, m3)


#: why claim 6 / S7 cannot be judged when neither run matches case 0
NEITHER_MATCHES = "neither case 1 nor case 3 matches case 0 within the run"


def follows_closed_form(dev: Any, tol: float) -> bool:
    """The largest relative deviation from the closed form ``dev`` is measured and below
    ``tol``."""
    return dev is not None and dev < tol


def evaluate_claims(s: dict[str, dict[str, Any]], cfg: dict[str, Any]) -> list[dict[str, Any]]:
    """The paper's claims as checks on the measured summaries of ``vsasfm paper``'s runs."""
    inf = float("inf")

    def val(run: str, key: str) -> Any:
        return s.get(run, {}).get(key)

    def num(x: Any) -> float:
        return inf if x is None else float(x)

    out: list[dict[str, Any]] = []
    z1, z2 = val("case1", "z_settle_s"), val("case2", "z_settle_s")
    out.append({
        "id": 1, "claim": "case 1's z converges faster than case 2's (z_settle_s >= 2x smaller)",
        "measured": f"z_settle_s case1={z1}, case2={z2} (None: never within the run)"
                    + (f", ratio {num(z2) / num(z1):.2f}" if z1 and z2 else ""),
        "holds": settles_faster(z1, z2)})
    m1, m2, m3 = val("case1", "nu_match_s"), val("case2", "nu_match_s"), val("case3", "nu_match_s")
    if m1 is not None and m2 is not None and m1 == 0.0 and m2 == 0.0:
        holds2: Any = None
        note2 = " (both stay within the tolerance from the start: no difference to measure)"
    else:
        holds2 = matches_earlier(m1, m2)
        note2 = ""
    out.append({
        "id": 2, "claim": "case 1's nu matches case 0 earlier than case 2's",
        "measured": f"nu_match_s case1={m1}, case2={m2}{note2}",
        "holds": holds2})
    d_T = cfg["gains"]["delta_T"]
    dur = val("case1", "phase2_duration_s")
    dev1, dev0 = val("case1", "nu_dev_after_switch"), val("case1_no_phase2", "nu_dev_after_switch")
    ov1, ov0 = (val("case1", "nu_overshoot_after_switch"),
                val("case1_no_phase2", "nu_overshoot_after_switch"))
    d2_nop2 = val("case1_no_phase2", "delta_sq_at_switch")
    if d2_nop2 is not None and d2_nop2 < d_T:
        holds3: Any = None
        note = (f"delta^T delta was already {d2_nop2:.3g} < delta_T = {d_T} when nu reached nu_T:"
                " phase 2 lasts no time in this scenario, the claim cannot be tested here "
                "(see the 'phase2' scenario)")
    else:
        holds3 = (dev1 is not None and dev0 is not None and num(dev1) < 0.5 * num(dev0))
        note = ""
    out.append({
        "id": 3, "claim": "phase 2 removes the departure of nu from (12) after the switch (Fig. 5)",
        "measured": (f"phase 2 lasted {dur} s; nu_dev_after_switch with phase 2={dev1}, "
                     f"without={dev0}; overshoot with={ov1}, without={ov0}; delta^T delta at the "
                     f"switch without phase 2={d2_nop2}. {note}"),
        "holds": holds3})
    d2 = val("case1", "delta_sq_at_switch")
    out.append({
        "id": 4, "claim": "delta^T delta <= delta_T when phase 3 starts",
        "measured": f"delta^T delta at the switch = {d2} (delta_T = {d_T})",
        "holds": d2 is not None and d2 <= d_T + 1e-12})
    cf = val("case0", "closed_form_dev")
    out.append({
        "id": 5, "claim": "case 0 follows e_ddot + k_v e_dot + k_p e = 0 (closed form)",
        "measured": f"max |e - e_cf| / |e(0)| = {cf} (sensing: {cfg['sensing']['mode']})",
        "holds": (follows_closed_form(cf, CLOSED_FORM_TOL_IDEAL)
                  if cfg["sensing"]["mode"] == "ideal" else None)})
    out.append({
        "id": 6, "claim": "case 3 reaches case 0's behaviour only at the end of the motion",
        "measured": f"nu_match_s case3={m3} vs case1={m1}, case2={m2}",
        "holds": reaches_only_at_end(m1, m3)})
    if out[-1]["holds"] is None:
        out[-1]["na_reason"] = NEITHER_MATCHES
    za = val("case1_no_active", "z_settle_s")
    out.append({
        "id": 7, "claim": "the active term (k_sigma > 0) speeds up z beyond the norm law alone",
        "measured": f"z_settle_s case1={z1}, case1_no_active (k_sigma=0)={za}; mean sigma^2 over"
                    f" 0-5 s: {val('case1', 'sigma2_mean_0_5s')} vs "
                    f"{val('case1_no_active', 'sigma2_mean_0_5s')}",
        "holds": z1 is not None and num(z1) < num(za)})
    for c in out:
        why = ended_early(s, CLAIM_RUNS[c["id"]])
        if why:
            c["holds"] = None
            c["na_reason"] = why
    return out


def ended_early(s: dict[str, dict[str, Any]], runs: tuple[str, ...]) -> str:
    """``"case1 ended: joint_limit at 0.95 s"`` for the runs of ``runs`` (present in ``s``)
    that did not complete, ``"; "``-joined; ``""`` if all completed."""
    out = []
    for r in runs:
        m = s.get(r)
        if m is not None and m.get("end_reason") not in COMPLETED:
            t = m.get("t_end_s")
            at = f" at {t:.3g} s" if isinstance(t, (int, float)) else ""
            out.append(f"{r} ended: {m.get('end_reason')}{at}")
    return "; ".join(out)


def claim_verdict(c: dict[str, Any], words: tuple[str, str] = ("holds", "DOES NOT HOLD")) -> str:
    """The verdict of a claim: ``words[0]``, ``words[1]``, ``"n/a"`` or ``"n/a (why)"``."""
    if c["holds"] is None:
        return f"n/a ({c['na_reason']})" if c.get("na_reason") else "n/a"
    return words[0] if c["holds"] else words[1]


__all__ = ["CLAIM_RUNS", "CLOSED_FORM_TOL_CAMERA", "CLOSED_FORM_TOL_IDEAL", "COMPLETED",
           "FASTER_FACTOR", "claim_verdict", "ended_early", "evaluate_claims",
           "follows_closed_form", "matches_earlier", "settles_faster"]
