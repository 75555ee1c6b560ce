"""What runs on a Dask worker: one run, one batch of groups, the success criterion.

Success
~~~~~~~
``success`` is true iff the run ended ``completed`` or ``converged`` (so no point behind
the camera, no feature out of the image or lost, joint limits respected, no numerical
fault), ``nu``, ``z_norm`` and the camera position are finite over the whole trace, and
``nu_final < success_nu_ratio * nu0``. ``fail_reason`` is empty on success, else the end
reason, ``"non_finite"`` or ``"not_converged"``.

``nu_match_s`` (cases other than ``case0``, when ``case0`` is in the sweep) is the first
time after which ``|nu - nu_case0| < 0.02 nu0`` holds until the end, against ``case0`` of
the same pose and grid point, computed inside the task (a group's cases share a batch);
``None`` unless both runs ended ``completed``/``converged``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..sim.simulator import simulate

#: End reasons a successful run may have.
OK_END = ("completed", "converged")


def success_of(end_reason: str, finite: bool, nu0: float | None, nu_final: float | None,
               ratio: float) -> tuple[bool, str]:
    """``(success, fail_reason)`` of a run (criterion in the module docstring)."""
    if end_reason not in OK_END:
        return False, end_reason
    if not finite:
        return False, "non_finite"
    if nu0 is None or nu_final is None or not nu0 > 0 or not nu_final < ratio * nu0:
        return False, "not_converged"
    return True, ""


def _identity(spec: Mapping[str, Any]) -> dict[str, Any]:
    t, r = spec["init_translation_m"], spec["init_rotation_deg"]
    row = {"run_id": spec["run_id"], "pose_index": spec["pose_index"],
           "grid_index": spec["grid_index"], "case": spec["case"], "seed": spec["seed"],
           "n_redraws": spec["n_redraws"]}
    row.update(spec["grid"])
    row.setdefault("profile", spec.get("config", {}).get("run", {}).get("profile", ""))
    row.update({"init_tx_m": t[0], "init_ty_m": t[1], "init_tz_m": t[2],
                "init_rx_deg": r[0], "init_ry_deg": r[1], "init_rz_deg": r[2]})
    return row


def run_one(spec: Mapping[str, Any], ratio: float) -> tuple[dict[str, Any], Any, Any]:
    """Simulate one run; ``(row, t, nu)`` (``t``, ``nu``: the reference for nu_match_s)."""
    from ..experiments.metrics import run_metrics

    cfg = spec["config"]
    t0 = time.perf_counter()
    res = simulate(cfg, name=spec["run_id"])
    wall = time.perf_counter() - t0
    tr = res.trace
    m = run_metrics(tr, cfg["gains"])
    sm = res.summary
    finite = bool(all(np.all(np.isfinite(tr[c])) for c in ("nu", "z_norm", "px", "py", "pz")))
    nu0 = sm["nu0"] if math.isfinite(sm["nu0"]) else None
    ok, why = success_of(sm["end_reason"], finite, nu0, m.get("nu_final"), ratio)
    row = _identity(spec)
    row.update({"end_reason": sm["end_reason"], "end_detail": sm["end_detail"],
                "t_end_s": sm["t_end_s"], "nu0": nu0})
    row.update({k: v for k, v in sm.items() if k.startswith("singular_")})  # guard of (10)
    row.update(m)
    row.update({"nu_match_s": None, "success": ok, "fail_reason": why, "wall_s": wall,
                "error": ""})
    return row, tr["t"], tr["nu"]


def run_batch(groups: list[dict[str, Any]], ratio: float) -> list[dict[str, Any]]:
    """Dask task: the runs of whole groups, ``case0`` first; one row per run.

    ``nu_match_s`` of a case is :func:`~vsasfm.experiments.metrics.match_time` against the
    ``case0`` run of the same pose and grid point (tolerance ``0.02 nu0``); it is ``None``
    unless both runs ended ``completed``/``converged`` (a run stopped by a fault has no
    meaningful match), or when the run outlasts its reference. Runs flagged
    ``reference_only`` (a ``case0`` re-run on resume) give their trace but no row.
    Exceptions propagate: Dask retries the task, then the driver records ``task_error``.
    """
    from ..experiments.metrics import match_time

    rows = []
    for group in groups:
        ref = None
        for spec in group["runs"]:
            row, t, nu = run_one(spec, ratio)
            if spec["case"] == "case0":
                ref = (t, nu) if row["end_reason"] in OK_END else None
            elif (ref is not None and row["nu0"] is not None
                  and row["end_reason"] in OK_END):
                row["nu_match_s"] = match_time(t, nu, ref[0], ref[1], 0.02 * row["nu0"])
            if not spec.get("reference_only", False):
                rows.append(row)
    return rows
