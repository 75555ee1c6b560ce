"""Running a study: the plan of its runs, their execution (a process pool), the data written.

Runs
~~~~
Every point of a part's dimensions is run for each of the part's cases from the part's base
start (``start = "base"``, pose index 0, ``run.seed = 0``) and, with ``[part.starts]``, from
``n_runs`` starts drawn around it exactly as a sweep draws them
(:func:`vsasfm.campaign.plan.plan`: same seeds, same redraw rule; ``start = "starts"``). A
base start the gantry cannot reach (or whose features are outside the image) gives rows with
``end_reason = "infeasible"`` and no metrics: a map shows where the start does not exist.

A row holds the run's identity, the values of the dimensions, every metric of
:func:`vsasfm.experiments.metrics.run_metrics` and
:func:`~vsasfm.experiments.metrics.motion_metrics`, ``nu_match_s`` against ``case0`` of
the same start and point (when the part runs ``case0``) and ``success`` (the sweep's
criterion, :func:`vsasfm.campaign.worker.success_of`).

Traces
~~~~~~
Parts with ``traces = true`` keep the base-start traces (at ``run.log_hz``) with four
derived columns per point ``i`` (``u = J_C(q) q_dot`` the camera twist): ``fu_hat{i}`` =
f_u(s, chi_hat, u) and ``fu{i}`` = f_u(s, chi, u), the unmeasured part of [P] Eq. (1)-(2)
(:func:`vsasfm.core.kernels.f_u_pt`); ``zrate{i}`` = v_z (chi + chi_hat) + (y w_x - x w_y),
the rate at which the model part alone grows ``z_i = chi_i - chi_hat_i``
(``f_u(chi) - f_u(chi_hat) = zrate z``); ``obsrate{i}`` = alpha sigma_i^2 ([P] Eq. (4)),
the rate at which the observer's correction shrinks it.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from ..campaign.plan import plan, pose_infeasibility
from ..campaign.schema import load_sweep
from ..campaign.worker import OK_END, success_of
from ..experiments.io import decimate
from ..experiments.metrics import match_time, motion_metrics, run_metrics
from ..sim.config import merge
from .spec import Part, Study

#: Run-level columns every row has (before the dimensions and the metrics).
ID_COLUMNS = ("part", "start", "pose_index", "point", "case", "run_id", "seed",
              "init_tx_m", "init_ty_m", "init_tz_m", "init_rx_deg", "init_ry_deg",
              "init_rz_deg")


def _spec(part: Part, start: str, pose: int, g: int, point: dict[str, Any], case: str,
          cfg: dict[str, Any], keep: bool) -> dict[str, Any]:
    return {"part": part.name, "start": start, "pose_index": pose, "point": g, "case": case,
            "run_id": f"{part.name}_{start}_p{pose:04d}_g{g:03d}_{case}",
            "seed": cfg["run"]["seed"], "dims": dict(point), "config": cfg,
            "keep_trace": keep}


def plan_study(study: Study) -> list[list[dict[str, Any]]]:
    """The groups of runs (one start and point, all cases, ``case0`` first) of every running
    part, deterministically."""
    groups: list[list[dict[str, Any]]] = []
    for part in study.running_parts():
        order = sorted(part.cases, key=lambda c: (c != "case0", part.cases.index(c)))
        for g, point in enumerate(part.points()):
            pcfg = part.config_at(point)
            why = pose_infeasibility(merge(pcfg, {"run": {"seed": 0}}))
            grp = []
            for case in order:
                cfg = merge(pcfg, {"run": {"case": case, "seed": 0}})
                sp = _spec(part, "base", 0, g, point, case, cfg, part.traces)
                sp["infeasible"] = why
                grp.append(sp)
            groups.append(grp)
            if part.starts is None:
                continue
            base = copy.deepcopy(pcfg)
            base["run"].pop("case")
            base["run"].pop("seed")
            sw = load_sweep({"sweep": {"name": f"{study.name}-{part.name}",
                                       "n_runs": part.starts["n_runs"],
                                       "seed": part.starts["seed"], "cases": list(order),
                                       "success_nu_ratio": study.success_nu_ratio},
                             "base": base, "domain": part.starts["domain"]})
            for pg in plan(sw).groups:
                groups.append([_spec(part, "starts", r["pose_index"], g, point, r["case"],
                                     r["config"], False) for r in pg["runs"]])
    return groups


def derived_columns(trace: dict[str, Any], cfg: dict[str, Any]) -> dict[str, Any]:
    """``fu_hat{i}``, ``fu{i}``, ``zrate{i}``, ``obsrate{i}`` of a trace (module docstring)."""
    from ..core.kernels import f_u_pt, omega_pt
    from ..robots import FreeCamera
    from ..sim.scene import build_scene

    robot = build_scene(cfg).robot
    n = sum(1 for k in trace if k.startswith("chi_hat"))
    nq = sum(1 for k in trace if k.startswith("qd"))
    Qd = np.stack([trace[f"qd{j}"] for j in range(nq)], axis=1)
    if isinstance(robot, FreeCamera):  # J_C = I; the trace holds its position only
        U = Qd.copy()
    else:
        Q = np.stack([trace[f"q{j}"] for j in range(nq)], axis=1)
        U = np.stack([robot.camera_jacobian(q) @ qd for q, qd in zip(Q, Qd, strict=True)])
    alpha = float(cfg["observer"]["alpha"])
    out: dict[str, Any] = {}
    for i in range(n):
        x, y = trace[f"x{i}"], trace[f"y{i}"]
        c, ch = trace[f"chi{i}"], trace[f"chi_hat{i}"]
        fu_hat, fu, rate, obs = (np.empty(len(x)) for _ in range(4))
        for k in range(len(x)):
            vx, vy, vz, wx, wy = U[k, 0], U[k, 1], U[k, 2], U[k, 3], U[k, 4]
            fu_hat[k] = f_u_pt(x[k], y[k], ch[k], vz, wx, wy)
            fu[k] = f_u_pt(x[k], y[k], c[k], vz, wx, wy)
            rate[k] = vz * (c[k] + ch[k]) + (y[k] * wx - x[k] * wy)
            ox, oy = omega_pt(x[k], y[k], vx, vy, vz)
            obs[k] = alpha * (ox * ox + oy * oy)
        out[f"fu_hat{i}"], out[f"fu{i}"] = fu_hat, fu
        out[f"zrate{i}"], out[f"obsrate{i}"] = rate, obs
    return out


def run_group(group: list[dict[str, Any]], ratio: float) -> list[dict[str, Any]]:
    """One group (``case0`` first): a row per run, ``"trace"`` in the rows that keep it."""
    from ..sim.simulator import simulate

    rows = []
    ref = None
    for sp in group:
        row: dict[str, Any] = {k: sp[k] for k in ("part", "start", "pose_index", "point",
                                                  "case", "run_id", "seed")}
        cfg = sp["config"]
        t0, r0 = cfg["scene"]["init_translation_m"], cfg["scene"]["init_rotation_deg"]
        row.update({"init_tx_m": t0[0], "init_ty_m": t0[1], "init_tz_m": t0[2],
                    "init_rx_deg": r0[0], "init_ry_deg": r0[1], "init_rz_deg": r0[2]})
        row.update(sp["dims"])
        if sp.get("infeasible"):
            row.update({"end_reason": "infeasible", "end_detail": sp["infeasible"],
                        "success": False, "fail_reason": "infeasible"})
            rows.append(row)
            continue
        t_start = time.perf_counter()
        res = simulate(cfg, name=sp["run_id"])
        tr = res.trace
        n_pts = sum(1 for k in tr if k.startswith("chi_hat"))
        m = run_metrics(tr, cfg["gains"])
        m.update(motion_metrics(tr, n_pts))
        sm = res.summary
        finite = bool(all(np.all(np.isfinite(tr[c])) for c in ("nu", "z_norm", "px", "py",
                                                                 "pz")))
        nu0 = sm["nu0"] if math.isfinite(sm["nu0"]) else None
        ok, why = success_of(sm["end_reason"], finite, nu0, m.get("nu_final"), ratio)
        row.update({"end_reason": sm["end_reason"], "end_detail": sm["end_detail"],
                    "t_end_s": sm["t_end_s"], "nu0": nu0})
        row.update(m)
        row.update({"nu_match_s": None, "success": ok, "fail_reason": why,
                    "wall_s": time.perf_counter() - t_start})
        if sp["case"] == "case0":
            ref = (tr["t"], tr["nu"]) if sm["end_reason"] in OK_END else None
        elif ref is not None and nu0 is not None and sm["end_reason"] in OK_END:
            row["nu_match_s"] = match_time(tr["t"], tr["nu"], ref[0], ref[1], 0.02 * nu0)
        if sp["keep_trace"]:
            every = cfg["run"]["control_hz"] // cfg["run"]["log_hz"]
            dec = decimate(tr, every)
            dec.update(derived_columns(dec, cfg))
            row["trace"] = dec
            row["config"] = cfg
        rows.append(row)
    return rows


def _run_batch(groups: list[list[dict[str, Any]]], ratio: float) -> list[dict[str, Any]]:
    return [r for g in groups for r in run_group(g, ratio)]


def execute(groups: list[list[dict[str, Any]]], ratio: float, workers: int,
            progress: Callable[[int, int], None] | None = None) -> list[dict[str, Any]]:
    """Run every group (``workers`` processes; 1: in this process); rows in plan order."""
    n_total = sum(len(g) for g in groups)
    done = 0
    if workers <= 1:
        rows = []
        for g in groups:
            rows += run_group(g, ratio)
            done += len(g)
            if progress:
                progress(done, n_total)
        return rows
    import multiprocessing as mp

    per = max(1, 12 // max(1, len(groups[0]) if groups else 1))
    batches = [groups[k:k + per] for k in range(0, len(groups), per)]
    out: dict[int, list[dict[str, Any]]] = {}
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        futs = {ex.submit(_run_batch, b, ratio): i for i, b in enumerate(batches)}
        for f in as_completed(futs):
            i = futs[f]
            out[i] = f.result()
            done += sum(len(g) for g in batches[i])
            if progress:
                progress(done, n_total)
    return [r for i in range(len(batches)) for r in out[i]]
