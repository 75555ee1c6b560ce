"""The switching function lambda(nu) (Fig. 1) and the three-phase strategy ([P] Sec. III-C)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from ..core import kernels as K
from .gains import Gains


class Phase(IntEnum):
    """Phases of [P] Sec. III-C (and the estimation-aware switch's gathering phase 0)."""

    GATHER = 0  # not in the paper: the estimation-aware switch gathers information first
    NORM_ACTIVE = 1  # (10) with r of (16) ~ (11): active SfM in the null space of nu
    ALIGN = 2  # (10) with r of (16) ~ (15): align e_dot with e
    CLASSICAL = 3  # (9) until completion


#: ``PHASES[k]`` is ``Phase(k)``: no enum construction per tick.
PHASES: tuple[Phase, ...] = (Phase.GATHER, Phase.NORM_ACTIVE, Phase.ALIGN, Phase.CLASSICAL)


def switching_lambda(nu: float, gains: Gains) -> float:
    """``lambda(nu)`` of Fig. 1: a sigmoid with ``lambda(nu_T) ~ 0``, ``lambda(nu_bar_T) ~ 1``.

    The paper shows the shape but not the formula; we use the function of Marey &
    Chaumette 2010 ([P] ref. [4])::

        lambda(nu) = 1 / (1 + exp(-a (nu - nu_T) / (nu_bar_T - nu_T) + a / 2)),  a = 12

    so ``lambda(nu_T) = 1/(1 + e^6) = 0.0025`` and ``lambda(nu_bar_T) = 0.9975``.
    The exponent is clipped so that no overflow occurs for any ``nu`` (also ``+inf``).

    Raises ``ValueError`` if ``nu`` is NaN or negative (``nu = |e|``).
    """
    if math.isnan(nu) or nu < 0.0:
        raise ValueError(f"nu: must be a number >= 0 (an error norm), got {nu!r}")
    return float(K.switching_lambda(float(nu), gains.packed))


@dataclass(frozen=True)
class SwitchingStrategy:
    """Explicit state machine of the three phases; the phase is state passed in and out.

    Transitions (never back):

    - 1 -> 2 when ``nu < nu_T`` (or 1 -> 3 when ``skip_phase2``: the magenta case of Fig. 5);
    - 2 -> 3 when ``delta^T delta <= delta_T``.
    """

    gains: Gains
    skip_phase2: bool = False

    def next_phase(self, phase: Phase, nu: float, delta_sq: float) -> Phase:
        """Phase after this tick given ``nu = |e|`` and ``delta^T delta``.

        Raises ``ValueError`` on NaN or negative ``nu`` / ``delta_sq``: a NaN compares false
        and would silently freeze the phase.
        """
        if math.isnan(nu) or nu < 0.0:
            raise ValueError(f"nu: must be a number >= 0, got {nu!r}")
        if math.isnan(delta_sq) or delta_sq < 0.0:
            raise ValueError(f"delta_sq: must be a number >= 0, got {delta_sq!r}")
        return PHASES[int(K.next_phase(int(phase), float(nu), float(delta_sq),
                                         self.gains.packed, self.skip_phase2))]
