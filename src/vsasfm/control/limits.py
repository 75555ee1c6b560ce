"""Joint-limit avoidance parameters (the term is
:func:`vsasfm.core.kernels.joint_limit_term_into`)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class JointLimitAvoidance:
    """Gain and thresholds of the joint-limit avoidance in the null space of (10).

    Parameters
    ----------
    k_jl : float
        Stiffness (1/s^2): acceleration per metre (prismatic) or radian (revolute) of
        penetration into a joint's zone, at full strength.
    rho : float
        Activation: the term switches on at ``rho (q_max - q_min)`` from a limit (ViSP's
        ``rho``), ``0 < rho < 0.5`` (the two zones of a joint must not overlap).
    rho1 : float
        Full strength from ``rho1 (q_max - q_min)`` from the limit on, ``0 <= rho1 < rho``
        (the smooth switch ``S`` goes from 0 to 1 between the two).
    """

    k_jl: float = 100.0
    rho: float = 0.05
    rho1: float = 0.025

    def __post_init__(self) -> None:
        for name in ("k_jl", "rho", "rho1"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{name}: must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not self.k_jl > 0.0:
            raise ValueError(f"k_jl: must be > 0, got {self.k_jl!r}")
        if not 0.0 < self.rho < 0.5:
            raise ValueError(f"rho: must be in (0, 0.5) (a fraction of the joint range from "
                             f"each limit), got {self.rho!r}")
        if not 0.0 <= self.rho1 < self.rho:
            raise ValueError(f"rho1: must be in [0, rho = {self.rho}) (full strength nearer "
                             f"the limit than the activation), got {self.rho1!r}")


__all__ = ["JointLimitAvoidance"]
