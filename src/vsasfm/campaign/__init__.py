"""Monte Carlo campaigns and parameter sweeps of the simulator on Dask.

- :mod:`vsasfm.campaign.sweep`: the sweep file (schema, validation), the deterministic plan
  (pose draws, run ids, seeds), batch execution on ``dask.distributed`` with per-run atomic
  results, resume and replay;
- :mod:`vsasfm.campaign.report`: ``report.md`` and ``figures/*.png`` of a sweep directory.

Only the execution needs the ``campaign`` extra (``dask[distributed]``, ``pandas``,
``pyarrow``); loading and planning a sweep work with the core dependencies.
"""

from __future__ import annotations

from .sweep import (
    SWEEP_SCHEMA,
    Sweep,
    load_sweep,
    plan,
    replay,
    run_sweep,
)

__all__ = ["SWEEP_SCHEMA", "Sweep", "load_sweep", "plan", "replay", "run_sweep"]
