"""The active structure-from-motion observer, [P] Eq. (2), for N point features.

Continuous-time vector field (per point i, m = 2, p = 1)::

    s_hat_dot_i   = f_m(s_i, w) + Omega_i(s_i, v)^T chi_hat_i + H_i xi_i
    chi_hat_dot_i = f_u(s_i, chi_hat_i, u) + alpha Omega_i(s_i, v) xi_i
    xi_i = s_i - s_hat_i,   z_i = chi_i - chi_hat_i

``Omega`` is block diagonal over the points, so the N estimators are decoupled.

Choice of H (the paper gives alpha = 1500 but not H)
-----------------------------------------------------
Linearizing the error dynamics and projecting ``xi_i`` on the unit direction
``n_i = Omega_i^T / sigma_i`` gives ``d/dt xi_n = sigma_i z_i - h xi_n``,
``d/dt z_i = -alpha sigma_i xi_n``, i.e. the characteristic polynomial
``l^2 + h l + alpha sigma_i^2``. We pick ``H_i = h_i I_2`` with::

    h_i = max(h_min, 2 sqrt(alpha) sigma_i)           (h_mode = "critical", default)

which makes the (xi_n, z_i) pair critically damped whenever the camera translates enough
(rate ``sqrt(alpha) sigma_i``: faster with a more informative motion, which is what the
active term maximizes), and keeps a floor ``h_min`` so that ``xi`` still decays when
``v = 0`` (no information: then ``Omega = 0``, ``chi_hat`` is only propagated by ``f_u``
and ``z`` cannot shrink). ``h_mode = "constant"`` uses ``H = h_const I`` instead.
The gain is evaluated on the current ``(s, v)`` and held within a step.

Guarding
--------
``chi_hat`` is projected on ``[chi_min, chi_max]`` after each step (depth between
``1/chi_max`` and ``1/chi_min``), so a transient never puts an estimated point behind
the camera or produces an infinite depth; NaN inputs raise ``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

# the compiled core is imported where it is called: importing this module (as the
# configuration does for the observer's defaults) loads no numba
from ..features.points import (
    FloatArray,
    as_inverse_depths,
    as_points,
    as_twist,
)

Integrator = Literal["euler", "rk4"]
HMode = Literal["critical", "constant"]


@dataclass(frozen=True)
class ObserverState:
    """Evolving state of the observer: ``s_hat`` (N, 2) and ``chi_hat`` (N,)."""

    s_hat: FloatArray
    chi_hat: FloatArray

    @property
    def n_points(self) -> int:
        return int(self.chi_hat.shape[0])


@dataclass(frozen=True)
class ActiveSfMObserver:
    """Gains of [P] Eq. (2) and its discretization.

    Parameters
    ----------
    alpha : float
        Gain ``alpha > 0`` of the 3D-structure update (paper: 1500).
    h_mode : {"critical", "constant"}
        How ``H`` is chosen (see the module docstring).
    h_min : float
        Floor of the ``critical`` gain (1/s).
    h_const : float
        ``H = h_const I`` when ``h_mode == "constant"`` (1/s).
    integrator : {"euler", "rk4"}
        Discretization used by :meth:`step`.
    chi_min, chi_max : float
        Feasible range of inverse depths (1/m) onto which ``chi_hat`` is projected.
    """

    alpha: float = 1500.0
    h_mode: HMode = "critical"
    h_min: float = 2.0
    h_const: float = 10.0
    integrator: Integrator = "euler"
    chi_min: float = 0.01
    chi_max: float = 100.0

    def __post_init__(self) -> None:
        for name in ("alpha", "h_min", "h_const", "chi_min", "chi_max"):
            val = getattr(self, name)
            if not np.isfinite(val) or val <= 0.0:
                raise ValueError(f"{name}: must be a finite number > 0, got {val!r}")
        if self.h_mode not in ("critical", "constant"):
            raise ValueError(f"h_mode: must be 'critical' or 'constant', got {self.h_mode!r}")
        if self.integrator not in ("euler", "rk4"):
            raise ValueError(f"integrator: must be 'euler' or 'rk4', got {self.integrator!r}")
        if self.chi_min >= self.chi_max:
            raise ValueError("chi_min: must be < chi_max")
        from ..core.pack import pack_observer

        object.__setattr__(self, "_packed", pack_observer(self))

    @property
    def packed(self) -> tuple[FloatArray, int, int]:
        """``(op, h_mode, integrator)`` packed for the kernels."""
        return self._packed  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ construction
    def init(self, s: FloatArray, chi_hat0: FloatArray) -> ObserverState:
        """Initial state: ``s_hat(0) = s(0)`` (so ``xi(0) = 0``) and ``chi_hat(0)``."""
        p = as_points(s)
        c = as_inverse_depths(chi_hat0, p.shape[0], "chi_hat0")
        return ObserverState(p.copy(), c.copy())

    # ------------------------------------------------------------------ the vector field
    def gain(self, s: FloatArray, v: FloatArray) -> FloatArray:
        """Per-point scalar gains ``h_i`` with ``H_i = h_i I_2`` (N,)."""
        p = np.ascontiguousarray(as_points(s))
        vv = np.asarray(v, dtype=np.float64)
        op, h_mode, _ = self.packed
        from ..core import kernels as K

        out = np.empty(p.shape[0])
        for i in range(p.shape[0]):
            omx, omy = K.omega_pt(p[i, 0], p[i, 1], vv[0], vv[1], vv[2])
            out[i] = K.observer_gain_pt(omx, omy, op, h_mode)
        return out

    def vector_field(
        self, state: ObserverState, s: FloatArray, u: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """``(s_hat_dot (N, 2), chi_hat_dot (N,))`` of [P] Eq. (2)
        (:func:`vsasfm.core.kernels.observer_field_into`).

        ``s`` is the measured feature vector (N, 2), ``u = (v, w)`` the camera twist in the
        camera frame. ``H`` is evaluated on ``(s, v)``.
        """
        p = np.ascontiguousarray(as_points(s, "s", state.n_points))
        uu = np.ascontiguousarray(as_twist(u))
        op, h_mode, _ = self.packed
        sd, cd = np.empty_like(p), np.empty(p.shape[0])
        from ..core import kernels as K

        K.observer_field_into(np.ascontiguousarray(state.s_hat),
                              np.ascontiguousarray(state.chi_hat), p, uu, op, h_mode, sd, cd)
        return sd, cd

    # ------------------------------------------------------------------ discretization
    def step(self, state: ObserverState, s: FloatArray, u: FloatArray, dt: float) -> ObserverState:
        """Advance the observer by ``dt`` with ``(s, u)`` held over the step
        (:func:`vsasfm.core.kernels.observer_step_into`).

        ``integrator = "euler"``: explicit Euler; ``"rk4"``: classical Runge-Kutta 4 on the
        vector field with the inputs frozen (zero-order hold). The result is projected on
        ``[chi_min, chi_max]``.
        """
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt: must be a finite number > 0, got {dt!r}")
        p = np.ascontiguousarray(as_points(s, "s", state.n_points))
        uu = np.ascontiguousarray(as_twist(u))
        op, h_mode, integ = self.packed
        s1, c1 = np.empty_like(p), np.empty(p.shape[0])
        from ..core import kernels as K

        K.observer_step_into(np.ascontiguousarray(state.s_hat, dtype=np.float64),
                             np.ascontiguousarray(state.chi_hat, dtype=np.float64), p, uu,
                             float(dt), op, h_mode, integ, s1, c1)
        return ObserverState(s1, c1)
