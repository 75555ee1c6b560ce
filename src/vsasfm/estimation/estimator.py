"""The standalone depth estimator: the active-SfM observer of [P] Eq. (2) with the
between-frames feature predictor of :class:`vsasfm.loop.ServoLoop`, for a camera moved by
any other means (a hand, another controller, a recorded sequence).

Call :meth:`DepthEstimator.update` at the rate the camera twist is known (e.g. 1 kHz from the
robot's joint velocities, or at each IMU/odometry sample) with the measured features when a
frame arrives and ``None`` in between. Between frames the features are predicted with the
model of [P] Eq. (1) on the current estimate, ``s_bar_dot = L_s(s_bar, chi_hat) u``, so the
observer's innovation ``xi = s - s_hat`` does not grow from the frame's staleness (which the
``alpha Omega xi`` term would misread as depth error); all the depth information enters at
the frames. ``predict=False`` holds the last frame instead (the naive alternative, kept to
measure what the predictor buys: ``tests/test_estimator.py``).

The step is the compiled :func:`vsasfm.core.kernels.estimator_step`, built from the same
kernels as the loop's (``estimator_propagate_into``, ``measurement_into``): fed the same
twists and frames, it gives the same estimates as :class:`~vsasfm.loop.ServoLoop`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..core import kernels as K
from ..features.points import FloatArray, as_points, as_twist
from .observer import ActiveSfMObserver


class DepthEstimator:
    """Inverse depths ``chi_hat = 1/Z_hat`` of N points from features and camera twists.

    Parameters
    ----------
    n_points : int
        Number of tracked points N >= 1.
    observer : ActiveSfMObserver
        Gains and discretization of [P] Eq. (2) (default: alpha = 1500, Euler).
    z_hat0 : float or (N,)
        Initial depth estimate (m).
    predict : bool
        Propagate the features between frames with [P] Eq. (1) (default) or hold the last
        frame.
    """

    def __init__(self, n_points: int, observer: ActiveSfMObserver | None = None,
                 z_hat0: float | ArrayLike = 0.2, predict: bool = True) -> None:
        if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) \
                or n_points < 1:
            raise ValueError(f"n_points: must be an integer >= 1, got {n_points!r}")
        self.n_points = N = int(n_points)
        self.observer = observer if observer is not None else ActiveSfMObserver()
        try:
            z0 = np.broadcast_to(np.asarray(z_hat0, dtype=np.float64), (N,))
        except ValueError:
            raise ValueError(f"z_hat0: expected a scalar or {N} depths, got "
                             f"{np.shape(z_hat0)}") from None
        if not np.all(np.isfinite(z0)) or np.any(z0 <= 0):
            raise ValueError("z_hat0: initial depth estimates must be finite and > 0 (m)")
        self.chi_hat0 = 1.0 / z0
        self.predict = bool(predict)
        self._xs = np.zeros(K.LOOP_STATE.size(N, 0))  # the loop's state layout, no joints
        self._st = K.LOOP_STATE.views(self._xs, N, 0)
        self._none = np.zeros((N, 2))
        self._zero6 = np.zeros(6)
        self._started = False

    def reset(self, t: float, s: ArrayLike) -> None:
        """Start at ``t`` with the first frame ``s`` (N, 2): ``s_hat = s_bar = s``."""
        p = as_points(s, "s", self.n_points)
        if not np.isfinite(t):
            raise ValueError(f"t: must be a finite number, got {t!r}")
        st = self._st
        st.s_hat[:] = p
        st.chi_hat[:] = self.chi_hat0
        st.s_bar[:] = p
        st.u_prev[:] = 0.0
        st.t_prev[0] = float(t)
        self._started = True

    def update(self, t: float, s_meas: ArrayLike | None, u: ArrayLike,
               meas_delay: float = 0.0) -> FloatArray:
        """Advance to ``t`` and take the frame ``s_meas`` (or ``None``); returns ``chi_hat``.

        ``u = (v, w)``: the camera twist in the camera frame (m/s, rad/s) from ``t`` on (the
        estimate is propagated to ``t`` with the twist of the previous call). A frame captured
        ``meas_delay`` s before it arrives is moved forward over its age.
        """
        if not self._started:
            if s_meas is None:
                raise ValueError("s_meas: the first update needs a frame")
            self.reset(t, s_meas)
        uu = np.ascontiguousarray(as_twist(u))
        if s_meas is None:
            sm, have = self._none, False
        else:
            sm, have = np.ascontiguousarray(as_points(s_meas, "s_meas", self.n_points)), True
        if not 0.0 <= meas_delay < np.inf:
            raise ValueError(f"meas_delay: must be a finite number >= 0, got {meas_delay!r}")
        op, h_mode, integ = self.observer.packed
        code = K.estimator_step(float(t), have, sm, float(meas_delay), uu, op, h_mode, integ,
                                self.predict, self._xs)
        if code == K.LS_BAD_TIME:
            raise ValueError(f"t: time must not go backwards (t={t}, previous={self.t})")
        if code:
            raise ValueError("s_meas: contains NaN or infinite values")
        return self.chi_hat

    @property
    def t(self) -> float:
        return float(self._st.t_prev[0])

    @property
    def chi_hat(self) -> FloatArray:
        """Inverse depths (1/m), (N,)."""
        return self._st.chi_hat.copy()

    @property
    def depths(self) -> FloatArray:
        """Estimated depths ``Z_hat = 1 / chi_hat`` (m), (N,)."""
        return 1.0 / self.chi_hat

    @property
    def s_bar(self) -> FloatArray:
        """The predicted (or last measured) features (N, 2)."""
        return self._st.s_bar.copy()

    @property
    def s_hat(self) -> FloatArray:
        """The observer's feature estimate (N, 2)."""
        return self._st.s_hat.copy()
