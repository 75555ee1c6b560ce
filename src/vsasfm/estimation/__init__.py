"""State estimation: the active-SfM observer of [P] Eq. (2) and the standalone depth
estimator (observer + between-frames feature predictor).

The names are imported on first use: importing :mod:`vsasfm.estimation.observer`, as the
configuration does for the observer's defaults, loads no numba."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_getattr

if TYPE_CHECKING:
    from .estimator import DepthEstimator
    from .observer import ActiveSfMObserver, ObserverState

_LAZY = {"DepthEstimator": "estimator", "ActiveSfMObserver": "observer",
         "ObserverState": "observer"}

__all__ = ["ActiveSfMObserver", "DepthEstimator", "ObserverState"]


__getattr__ = lazy_getattr(__name__, _LAZY)


def __dir__() -> list[str]:
    return sorted(__all__)
