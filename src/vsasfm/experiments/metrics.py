"""Metrics of a run, computed from its trace (data in, numbers out).

- ``z_settle_s``: first time after which ``|z| = |chi - chi_hat|`` stays below 5 % of
  ``|z(0)|`` (``None`` if never);
- ``t_phase2_s``, ``t_phase3_s``: first times in phase >= 2 and in phase 3 (three-phase runs);
- ``nu_overshoot_after_switch``: ``max(nu(t) - nu(t_sw))`` for ``t > t_sw`` (0 if nu never
  rises again), ``t_sw`` the switch to the classical law (9);
- ``nu_dev_after_switch``: ``max |nu(t) - nu_12(t)|`` after the switch, ``nu_12`` the solution
  of [P] Eq. (12) from ``(nu, nu_dot)`` at the switch (the property of Lemma 1.1);
- ``nu_match_s``: first time after which ``|nu - nu_ref| < 0.02 nu(0)`` (reference: case 0);
- ``closed_form_dev``: ``max_t |e(t) - e_cf(t)| / |e(0)|`` with ``e_cf`` the solution of
  [P] Eq. (13) from ``(e(0), e_dot(0))`` (case 0 in ideal sensing).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..features.points import FloatArray


def second_order_response(
    t: FloatArray, x0: FloatArray | float, xd0: FloatArray | float, k_p: float, k_v: float
) -> FloatArray:
    """Solution of ``x_ddot + k_v x_dot + k_p x = 0`` from ``(x0, xd0)`` at ``t = 0``.

    Closed form through the state-transition matrix ``Phi`` of [P] App. (Lemma 1.1):
    ``x(t) = Phi_11(t) x0 + Phi_12(t) xd0``, for the under-, critically and over-damped cases.
    ``t`` is (T,), ``x0``/``xd0`` scalars or (m,) vectors; returns (T,) or (T, m).
    """
    t = np.asarray(t, dtype=np.float64)[:, None]
    x0 = np.atleast_1d(np.asarray(x0, dtype=np.float64))[None, :]
    xd0 = np.atleast_1d(np.asarray(xd0, dtype=np.float64))[None, :]
    disc = k_v * k_v - 4.0 * k_p
    a = 0.5 * k_v
    if abs(disc) <= 1e-12 * max(1.0, k_v * k_v):
        ex = np.exp(-a * t)
        phi11 = (1.0 + a * t) * ex
        phi12 = t * ex
    elif disc > 0:
        r = 0.5 * math.sqrt(disc)
        l1, l2 = -a + r, -a - r
        e1, e2 = np.exp(l1 * t), np.exp(l2 * t)
        phi11 = (l1 * e2 - l2 * e1) / (l1 - l2)
        phi12 = (e1 - e2) / (l1 - l2)
    else:
        w = 0.5 * math.sqrt(-disc)
        ex = np.exp(-a * t)
        phi11 = ex * (np.cos(w * t) + a / w * np.sin(w * t))
        phi12 = ex * np.sin(w * t) / w
    out = phi11 * x0 + phi12 * xd0
    return out[:, 0] if out.shape[1] == 1 else out


def settle_time(t: FloatArray, x: FloatArray, threshold: float) -> float | None:
    """First time after which ``x <= threshold`` holds until the end (``None`` if never, or
    if ``threshold`` is not finite: a signal that starts infinite has no settling time)."""
    if len(x) == 0 or not np.isfinite(threshold):
        return None
    above = np.nonzero(~(x <= threshold))[0]
    if len(above) == 0:
        return float(t[0])
    last = above[-1]
    if last + 1 >= len(x):
        return None
    return float(t[last + 1])


def derivative(t: FloatArray, x: FloatArray, k: int) -> float:
    """Central-difference derivative of a sampled signal at index ``k``."""
    if len(x) < 2:
        return 0.0
    lo, hi = max(k - 1, 0), min(k + 1, len(x) - 1)
    return float((x[hi] - x[lo]) / (t[hi] - t[lo]))


def run_metrics(trace: dict[str, FloatArray], gains: dict[str, float]) -> dict[str, Any]:
    """Per-run metrics (see module docstring) from a full-rate trace.

    A trace without ground truth (a :class:`~vsasfm.experiments.logger.RunLogger` run on a
    real robot) has no ``z_norm``: the ``z_*`` metrics are left out; and no ``nu``: the
    ``nu_*`` metrics are those of ``nu_meas``, the error the controller saw.
    """
    t = trace["t"]
    nu = trace["nu"] if "nu" in trace else trace["nu_meas"]
    z = trace.get("z_norm")
    ph = trace["phase"]
    m: dict[str, Any] = {}
    if len(t) == 0:
        return {"z_settle_s": None, "t_phase2_s": None, "t_phase3_s": None, "nu_final": None}
    if z is not None:
        m["z0_norm"] = float(z[0])
        m["z_final"] = float(z[-1])
        m["z_settle_s"] = settle_time(t, z, 0.05 * z[0])
    m["nu_final"] = float(nu[-1])
    m["nu_settle_1pct_s"] = settle_time(t, nu, 0.01 * nu[0])
    m["sigma2_max"] = float(np.nanmax(trace["sigma2"]))
    m["sigma2_mean_0_5s"] = float(np.nanmean(trace["sigma2"][t <= 5.0]))
    three_phase = bool(ph[0] <= 1)  # phase 0: the estimation-aware switch gathering
    i2 = np.nonzero(ph >= 2)[0]
    i3 = np.nonzero(ph >= 3)[0]
    m["t_phase2_s"] = float(t[i2[0]]) if three_phase and len(i2) else None
    m["t_phase3_s"] = float(t[i3[0]]) if three_phase and len(i3) else None
    m["phase2_duration_s"] = (m["t_phase3_s"] - m["t_phase2_s"]
                              if m["t_phase2_s"] is not None and m["t_phase3_s"] is not None
                              else None)
    if three_phase and len(i3):
        k = int(i3[0])
        nu_sw = float(nu[k])
        nud_sw = derivative(t, nu, k)
        after = nu[k:]
        m["nu_at_switch"] = nu_sw
        m["delta_sq_at_switch"] = float(trace["delta_sq"][k])
        m["nu_overshoot_after_switch"] = float(max(0.0, np.max(after - nu_sw)))
        nu12 = second_order_response(t[k:] - t[k], nu_sw, nud_sw, gains["k_p"], gains["k_v"])
        m["nu_dev_after_switch"] = float(np.max(np.abs(after - nu12)))
        # rise after the switch relative to the monotone (12) prediction
        m["nu_rise_after_switch"] = float(max(0.0, np.max(np.diff(after)) if len(after) > 1
                                              else 0.0))
    else:
        m["nu_at_switch"] = None
        m["delta_sq_at_switch"] = None
        m["nu_overshoot_after_switch"] = None
        m["nu_dev_after_switch"] = None
    return m


def closed_form_deviation(
    trace: dict[str, FloatArray], s_star: ArrayLike, gains: dict[str, float], n_points: int,
    columns: list[str] | None = None,
) -> float | None:
    """``max_t |e(t) - e_cf(t)| / |e(0)|``, ``e_cf`` solving [P] Eq. (13) from the trace's start.

    ``columns``: the trace columns of the features (default: ``x_i, y_i`` of ``n_points``
    points; a sphere's or a cylinder's ``s{i}_{k}``), in the order of ``s_star`` flattened."""
    t = trace["t"]
    if len(t) < 3:
        return None
    cols = columns or [f"{c}{i}" for i in range(n_points) for c in ("x", "y")]
    E = np.stack([trace[c] for c in cols], axis=1)
    E = E - np.asarray(s_star).reshape(-1)[None, :]
    e0 = E[0]
    ed0 = (E[1] - E[0]) / (t[1] - t[0])
    ecf = second_order_response(t - t[0], e0, ed0, gains["k_p"], gains["k_v"])
    return float(np.max(np.linalg.norm(E - ecf, axis=1)) / np.linalg.norm(e0))


def match_time(t: FloatArray, nu: FloatArray, t_ref: FloatArray, nu_ref: FloatArray,
               tol: float) -> float | None:
    """First time after which ``|nu - nu_ref| < tol`` (``nu_ref`` interpolated on ``t``)."""
    n = min(len(t), len(t_ref))
    if n == 0:
        return None
    ref = np.interp(t[:n], t_ref, nu_ref)
    return settle_time(t[:n], np.abs(nu[:n] - ref), tol) if n == len(t) else None


def _straightness(X: FloatArray, Y: FloatArray) -> float | None:
    """``max distance from the chord / chord length`` of a planar path (``None`` if it has
    fewer than 3 samples or a chord shorter than 1e-9)."""
    if len(X) < 3:
        return None
    d = np.array([X[-1] - X[0], Y[-1] - Y[0]])
    L = float(np.hypot(*d))
    if L < 1e-9:
        return None
    off = np.abs((X - X[0]) * d[1] - (Y - Y[0]) * d[0]) / L
    return float(np.max(off) / L)


def motion_metrics(trace: dict[str, FloatArray], n_points: int) -> dict[str, Any]:
    """What the camera's motion costs and looks like, from a trace (the study's metrics):

    - ``path_length_m``: length of the camera's path (sum of ``|Delta p|``);
    - ``peak_speed_mps``: largest translational speed ``|Delta p| / Delta t``;
    - ``sigma2_integral``: ``int sigma^2 dt`` over the run (the excitation the observer got);
    - ``nu_peak_ratio``: ``max nu / nu(0)`` (the initial overshoot of nu, Fig. 2);
    - ``phase1_planarity``: smallest / largest singular value of the camera positions in
      phase 1 (0: a planar path, Fig. 4a's "almost planar spiral");
    - ``phase1_turn_deg``: the angle the phase-1 path turns about its centroid in its best
      plane (a spiral turns by more than 360 deg);
    - ``phase1_straightness``, ``phase3_straightness``: the largest, over the points, of a
      feature path's largest distance from its chord over the chord's length, in phase 1 and
      in phase 3 (0: a straight line, Fig. 4b).

    The ``phase*`` entries are ``None`` for runs without the three-phase strategy or phase.
    """
    t = trace["t"]
    out: dict[str, Any] = {"path_length_m": None, "peak_speed_mps": None,
                           "sigma2_integral": None, "nu_peak_ratio": None,
                           "phase1_planarity": None, "phase1_turn_deg": None,
                           "phase1_straightness": None, "phase3_straightness": None}
    if len(t) < 2:
        return out
    P = np.stack([trace["px"], trace["py"], trace["pz"]], axis=1)
    step = np.linalg.norm(np.diff(P, axis=0), axis=1)
    out["path_length_m"] = float(np.sum(step))
    out["peak_speed_mps"] = float(np.max(step / np.diff(t)))
    out["sigma2_integral"] = float(np.trapezoid(trace["sigma2"], t))
    nu = trace["nu"]
    out["nu_peak_ratio"] = float(np.max(nu) / nu[0]) if nu[0] > 0 else None
    ph = trace["phase"]
    if ph[0] != 1:
        return out
    p1 = ph == 1
    if np.count_nonzero(p1) >= 3:
        C = P[p1] - P[p1].mean(axis=0)
        _, sv, vt = np.linalg.svd(C, full_matrices=False)
        if sv[0] > 0:
            out["phase1_planarity"] = float(sv[2] / sv[0])
            a = np.unwrap(np.arctan2(C @ vt[1], C @ vt[0]))
            out["phase1_turn_deg"] = float(np.degrees(abs(a[-1] - a[0])))
    for name, mask in (("phase1_straightness", p1), ("phase3_straightness", ph == 3)):
        vals = [_straightness(trace[f"x{i}"][mask], trace[f"y{i}"][mask])
                for i in range(n_points)]
        ok = [v for v in vals if v is not None]
        out[name] = float(max(ok)) if ok else None
    return out
