"""The second-order controllers of [P] Sec. III as small frozen objects.

:class:`SecondOrderController` evaluates, for one instant, the acceleration command of

- ``strategy = "classical"``: law (9) for the whole run (cases 0, 2, 3 of [P] Sec. IV);
- ``strategy = "three_phase"``: the switching strategy of Sec. III-C (case 1):
  phase 1 and 2 apply the norm law (10) with ``r`` of (16) (``lambda(nu) ~ 1`` in phase 1,
  so ``r ~ (11)``; ``lambda(nu) ~ 0`` in phase 2, so ``r ~ (15)``), phase 3 applies (9).
  With ``skip_phase2`` phase 1 uses ``r`` of (11) alone and switches straight to (9) at
  ``nu_T`` (the magenta case of Fig. 5, "without the action of vector r in (15)").

The phase is evolving state: it goes in and comes back out (never stored here).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from ..features.points import FloatArray, _omega
from ..robots.base import Robot
from .gains import Gains
from .laws import (
    active_term,
    alignment,
    classical_law,
    norm_law,
    r_align,
    task_kinematics,
)
from .switching import Phase, SwitchingStrategy, switching_lambda

Strategy = Literal["classical", "three_phase"]


@dataclass(frozen=True)
class Diagnostics:
    """Per-tick diagnostics: ``nu``, ``nu_dot``, ``delta^T delta``, ``sigma^2``, ``lambda``."""

    nu: float
    nu_dot: float
    delta_sq: float
    sigma2: float
    lam: float
    phase: int


@dataclass(frozen=True)
class ControlOutput:
    q_ddot: FloatArray
    phase: Phase
    diagnostics: Diagnostics


@dataclass(frozen=True)
class SecondOrderController:
    """Acceleration-level IBVS controller ([P] Eq. (9), (10), (16), Sec. III-C).

    Parameters
    ----------
    gains : Gains
        Gains and thresholds (defaults: [P] Sec. IV).
    strategy : {"classical", "three_phase"}
    skip_phase2 : bool
        Go from phase 1 straight to phase 3 (Fig. 5, magenta).
    """

    gains: Gains = field(default_factory=Gains)
    strategy: Strategy = "three_phase"
    skip_phase2: bool = False

    def __post_init__(self) -> None:
        if self.strategy not in ("classical", "three_phase"):
            raise ValueError(
                f"strategy: must be 'classical' or 'three_phase', got {self.strategy!r}"
            )

    @property
    def switching(self) -> SwitchingStrategy:
        return SwitchingStrategy(self.gains, self.skip_phase2)

    def initial_phase(self) -> Phase:
        return Phase.CLASSICAL if self.strategy == "classical" else Phase.NORM_ACTIVE

    def compute(
        self,
        s: ArrayLike,
        chi_hat: ArrayLike,
        q: ArrayLike,
        q_dot: ArrayLike,
        robot: Robot,
        s_star: ArrayLike,
        phase: Phase | int | None = None,
    ) -> ControlOutput:
        """Phase transition then ``q_ddot`` for ``(s, chi_hat, q, q_dot)``.

        ``phase`` is the phase of the previous tick (``None``: :meth:`initial_phase`).
        """
        g = self.gains
        try:
            ph = self.initial_phase() if phase is None else Phase(int(phase))
        except (TypeError, ValueError):
            raise ValueError(f"phase: must be a Phase (1, 2 or 3) or None, got {phase!r}") from None
        tk = task_kinematics(s, chi_hat, q, q_dot, robot, s_star)
        nu = tk.nu
        nu_dot = float(tk.e @ tk.e_dot) / nu if nu > g.eps_nu else 0.0
        delta, delta_sq = alignment(tk)
        if self.strategy == "three_phase":
            ph = self.switching.next_phase(ph, nu, delta_sq)
        lam = switching_lambda(nu, g)
        if ph == Phase.CLASSICAL:
            q_ddot = classical_law(tk, g)
            om = _omega(tk.s, tk.u[:3])
            sig2 = float(np.einsum("ij,ij->", om, om))
        else:
            qs, sig2 = active_term(tk, g)
            r_act = qs - g.k_d1 * tk.q_dot
            if self.skip_phase2:
                lam_eff = 1.0
                r = r_act
            else:
                lam_eff = lam
                r = lam * r_act + (1.0 - lam) * r_align(tk, g, delta)
            q_ddot = norm_law(tk, g, r)
            lam = lam_eff
        if not np.all(np.isfinite(q_ddot)):
            raise FloatingPointError("controller produced a non-finite q_ddot")
        return ControlOutput(q_ddot, ph, Diagnostics(nu, nu_dot, delta_sq, sig2, lam, int(ph)))


__all__ = [
    "ControlOutput",
    "Diagnostics",
    "SecondOrderController",
]
