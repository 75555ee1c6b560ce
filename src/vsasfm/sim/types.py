"""Shared names of the simulation, in a leaf module: the run result, the trace schema, the
registry of cases and the end reasons. Engines, experiments, campaigns and the command line
read them from here (the dispatcher :mod:`vsasfm.sim.simulator` imports the engines, so it
cannot be where they meet).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Minimal depth (m) below which a point counts as behind the camera.
Z_MIN = 1e-3

#: End reasons of a run (``summary["end_reason"]``).
END_REASONS = ("completed", "converged", "point_behind_camera", "feature_out_of_image",
               "joint_limit", "velocity_limit", "numerical_fault", "feature_lost")


@dataclass(frozen=True)
class CaseSpec:
    """One controller/depth combination of [P] Sec. IV."""

    strategy: str
    depth_source: str
    skip_phase2: bool = False
    k_sigma_zero: bool = False
    description: str = ""


#: The registry of cases: every other place (config schema, experiments, campaigns, CLI)
#: reads it.
CASE_SPECS: dict[str, CaseSpec] = {
    "case0": CaseSpec("classical", "true", description="law (9) with the true chi"),
    "case1": CaseSpec("three_phase", "observer",
                      description="three-phase strategy with the observer"),
    "case2": CaseSpec("classical", "observer", description="law (9) with the observer"),
    "case3": CaseSpec("classical", "desired", description="law (9) with chi_hat = chi*"),
    "case1_no_phase2": CaseSpec("three_phase", "observer", skip_phase2=True,
                                description="phase 1 straight to phase 3 (Fig. 5)"),
    "case1_no_active": CaseSpec("three_phase", "observer", k_sigma_zero=True,
                                description="three-phase strategy with k_sigma = 0"),
}

#: The names of the cases, in the paper's order (the six runs of ``vsasfm paper``).
CASES: tuple[str, ...] = tuple(CASE_SPECS)


@dataclass
class RunResult:
    """Trace (full control rate, labelled columns), summary and resolved configuration."""

    name: str
    trace: dict[str, FloatArray]
    summary: dict[str, Any]
    config: dict[str, dict[str, Any]]
    extras: dict[str, Any] = field(default_factory=dict)

    def column_names(self) -> list[str]:
        return list(self.trace)


def trace_columns(n_points: int, n_dof: int) -> list[str]:
    """The trace schema (one row per control tick), in the order the engines write it:

    ``t`` (s); ``nu`` = |s - s*| of the true features; ``nu_meas``, ``nu_dot`` as the
    controller saw them; ``z_norm`` = |chi - chi_hat|; ``phase`` (0: the estimation-aware
    switch's gathering phase, 1, 2, 3); ``lambda``;
    ``delta_sq`` = delta^T delta; ``sigma2``; the camera position ``px, py, pz`` (m) and
    optical axis ``ax, ay, az`` in the world frame; ``q0..`` (joint-space robots; the free
    camera logs its position and zeros); ``qd0..`` the applied velocity command; the true
    features ``x_i, y_i``; the last measurement ``xm_i, ym_i``; ``chi_i``; ``chi_hat_i``;
    the singularity guard of (10) (:func:`vsasfm.core.kernels.norm_singularity`, 0 where (10)
    is not evaluated): ``sing_rho`` = |J^T e| / (|J|_F nu), ``sing_mu`` = |J_nu^+ b| /
    |q_ddot_(9)| and ``handover``, the weight of (9) in the command; ``vel_scale``, the
    uniform scaling of the command to the joint velocity limits (1: none); ``acc_scale``,
    that of ``q_ddot`` to the joint acceleration limits (1: none); ``jl_weight``, the largest
    weight of the joint-limit avoidance (0: no joint in its zone); ``excitation``, the
    accumulated e-folds ``alpha int sigma^2 dt / N`` of the estimation-aware switch, and
    ``gather``, its gathering weight (:func:`vsasfm.core.kernels.gather_weight`; 0 when off).
    """
    from ..core.layout import TRACE_ROW  # the compiled core, only when a trace is named

    return row_columns(TRACE_ROW, n_points, n_dof)


#: column names of the fields of :data:`~vsasfm.core.layout.TRACE_ROW` that are not their
#: field's name (with an index)
_FIELD_COLUMNS = {"lam": ["lambda"], "p": ["px", "py", "pz"], "a": ["ax", "ay", "az"]}


def row_columns(layout: Any, n_points: int, n_dof: int) -> list[str]:
    """The column names of a trace row declared by ``layout`` (dimensions ``N n``): a
    one-float field keeps its name; ``n`` and ``N`` fields get an index (``q0``, ``chi1``);
    ``N, 2`` fields ``x`` / ``xm`` are the pairs ``x0, y0, ...`` / ``xm0, ym0, ...``."""
    cols: list[str] = []
    for f in layout.fields:
        shape = tuple(f.shape)
        if f.name in _FIELD_COLUMNS:
            cols += _FIELD_COLUMNS[f.name]
        elif shape == ("1",):
            cols.append(f.name)
        elif shape == ("n",):
            cols += [f"{f.name}{j}" for j in range(n_dof)]
        elif shape == ("N",):
            cols += [f"{f.name}{i}" for i in range(n_points)]
        elif shape == ("N", "2") and f.name.startswith("x"):
            for i in range(n_points):
                cols += [f"{f.name}{i}", f"y{f.name[1:]}{i}"]
        else:
            raise ValueError(f"{layout.name}.{f.name}: no column naming for shape {shape}")
    if len(cols) != layout.size(n_points, n_dof):
        raise ValueError(f"{layout.name}: {len(cols)} column names for "
                         f"{layout.size(n_points, n_dof)} floats")
    return cols


#: The trace columns of the singularity guard, last in :func:`trace_columns`.
SINGULAR_COLUMNS = ["sing_rho", "sing_mu", "handover"]


def singular_summary(trace: dict[str, FloatArray]) -> dict[str, Any]:
    """The singularity guard of (10) over a full-rate trace (every engine's summary):

    ``singular_switches``: ticks where the hand-over completed (phase 3 entered with
    ``handover = 1``; 0 or 1 per run); ``singular_t_s``: the first time the hand-over began
    (``handover > 0``), ``None`` if never; ``singular_handover_s``: the time with ``handover >
    0``; ``singular_mu_max``: the largest ``mu`` (the closest approach to the singularity,
    in units of the hand-over thresholds ``gains.mu_guard``, ``mu_guard_width``);
    ``singular_rho_min``: the smallest ``rho`` where (10) was evaluated (``None`` if never).
    """
    if len(trace["t"]) == 0:
        return {"singular_switches": 0, "singular_t_s": None, "singular_handover_s": 0.0,
                "singular_mu_max": None, "singular_rho_min": None}
    t = trace["t"]
    h = trace["handover"]
    on = h > 0.0
    norm = trace["phase"] < 3.0
    norm |= on  # the tick that completes the hand-over already reports phase 3
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    return {
        "singular_switches": int(np.count_nonzero((trace["phase"] == 3.0) & (h >= 1.0))),
        "singular_t_s": float(t[np.argmax(on)]) if on.any() else None,
        "singular_handover_s": float(np.count_nonzero(on) * dt),
        "singular_mu_max": float(np.max(trace["sing_mu"])),
        "singular_rho_min": float(np.min(trace["sing_rho"][norm])) if norm.any() else None,
    }


def velocity_summary(trace: dict[str, FloatArray]) -> dict[str, Any]:
    """The command's scaling to the joint velocity limits (``vel_scale`` < 1, ViSP's
    ``saturateVelocities``): ``velocity_saturations`` (ticks scaled) and
    ``velocity_scale_min``; the same for the acceleration limits
    (``acceleration_saturations``, ``acceleration_scale_min``); ``joint_limit_avoidance_s``,
    the time some joint was inside its avoidance zone."""
    v = trace.get("vel_scale")
    if v is None or len(v) == 0:
        return {"velocity_saturations": 0, "velocity_scale_min": 1.0,
                "acceleration_saturations": 0, "acceleration_scale_min": 1.0,
                "joint_limit_avoidance_s": 0.0}
    out = {"velocity_saturations": int(np.count_nonzero(v < 1.0)),
           "velocity_scale_min": float(np.min(v))}
    a = trace.get("acc_scale")
    w = trace.get("jl_weight")
    dt = float(trace["t"][1] - trace["t"][0]) if len(trace["t"]) > 1 else 0.0
    out["acceleration_saturations"] = 0 if a is None else int(np.count_nonzero(a < 1.0))
    out["acceleration_scale_min"] = 1.0 if a is None else float(np.min(a))
    out["joint_limit_avoidance_s"] = 0.0 if w is None else float(np.count_nonzero(w > 0.0) * dt)
    return out


def summary_of(name: str, case: str, z_hat0_m: float, trace: dict[str, FloatArray],
               end_reason: str, end_detail: str, chi_hat0: FloatArray,
               **extra: Any) -> dict[str, Any]:
    """The summary every engine writes (the same keys, whatever the engine)."""
    n_rows = len(trace["t"])
    return {
        "run": name,
        "case": case,
        "end_reason": end_reason,
        "end_detail": end_detail,
        "t_end_s": float(trace["t"][-1]) if n_rows else 0.0,
        "n_ticks": n_rows,
        # a trace without ground truth (a real robot's, RunLogger): the measured error
        "nu0": float(trace["nu" if "nu" in trace else "nu_meas"][0]) if n_rows else float("nan"),
        "z_hat0_m": z_hat0_m,
        "chi_hat0": np.asarray(chi_hat0).tolist(),
        **singular_summary(trace),
        **velocity_summary(trace),
        **extra,
    }


__all__ = ["CASES", "CASE_SPECS", "END_REASONS", "SINGULAR_COLUMNS", "Z_MIN", "CaseSpec",
           "RunResult", "singular_summary", "summary_of", "trace_columns"]
