"""State estimation: the active-SfM observer of [P] Eq. (2)."""

from .observer import ActiveSfMObserver, ObserverState

__all__ = ["ActiveSfMObserver", "ObserverState"]
