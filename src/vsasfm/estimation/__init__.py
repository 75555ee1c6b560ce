"""State estimation: the active-SfM observer of [P] Eq. (2) and the standalone depth
estimator (observer + between-frames feature predictor).

The names are imported on first use: importing :mod:`vsasfm.estimation.observer`, as the
configuration does for the observer's defaults, loads no numba."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .estimator import DepthEstimator
    from .observer import ActiveSfMObserver, ObserverState

_LAZY = {"DepthEstimator": "estimator", "ActiveSfMObserver": "observer",
         "ObserverState": "observer"}

__all__ = ["ActiveSfMObserver", "DepthEstimator", "ObserverState"]


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'vsasfm.estimation' has no attribute {name!r}")
    return getattr(importlib.import_module(f"vsasfm.estimation.{mod}"), name)


def __dir__() -> list[str]:
    return sorted(__all__)
