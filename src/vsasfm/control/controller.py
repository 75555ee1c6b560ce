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
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ..core import kernels as K
from ..core.pack import robot_kind, strategy_code
from ..errors import NumericalFault
from ..features.points import FloatArray
from ..robots.base import Robot
from .gains import ActiveTerm, EstimationAwareSwitch, Gains, ImageBounds, pack_gains
from .laws import task_inputs
from .switching import PHASES, Phase, SwitchingStrategy

Strategy = Literal["classical", "three_phase"]
#: ``(k_jl, rho, rho1)`` with ``k_jl = 0``: the controller alone runs no joint-limit
#: avoidance (the loop does, :class:`vsasfm.loop.ServoLoop`)
_NO_AVOIDANCE = np.zeros(3)


class Diagnostics(NamedTuple):
    """Per-tick diagnostics: ``nu``, ``nu_dot``, ``delta^T delta``, ``sigma^2``, ``lambda``,
    the phase, and the singularity guard of (10) (:func:`vsasfm.core.kernels.norm_singularity`):
    ``rho = |J^T e| / (|J|_F nu)``, ``mu = |J_nu^+ b| / |q_ddot_(9)|`` and the hand-over
    weight ``handover`` of (9) (all 0 where (10) is not evaluated)."""

    nu: float
    nu_dot: float
    delta_sq: float
    sigma2: float
    lam: float
    phase: int
    rho: float
    mu: float
    handover: float
    vel_scale: float = 1.0  # the loop's uniform scaling of the command to the velocity limits
    acc_scale: float = 1.0  # the loop's uniform scaling of q_ddot to the acceleration limits
    jl_weight: float = 0.0  # largest weight of the joint-limit avoidance (0: no joint near)
    #: the estimation-aware switch: accumulated excitation (e-folds) and gathering weight
    excitation: float = 0.0
    gather: float = 0.0

    @classmethod
    def from_vector(cls, d: FloatArray) -> Diagnostics:
        """From the kernels' diagnostics vector (offsets ``D_*``)."""
        return cls(float(d[K.D_NU]), float(d[K.D_NU_DOT]), float(d[K.D_DELTA_SQ]),
                   float(d[K.D_SIGMA2]), float(d[K.D_LAM]), int(d[K.D_PHASE]),
                   float(d[K.D_RHO]), float(d[K.D_MU]), float(d[K.D_HANDOVER]),
                   float(d[K.D_VSCALE]), float(d[K.D_ASCALE]), float(d[K.D_JLW]),
                   float(d[K.D_EXCITE]), float(d[K.D_GATHER]))


class ControlOutput(NamedTuple):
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
    active : ActiveTerm
        Which active term is in ``r`` of (11) (default: (8) as printed).
    switch : EstimationAwareSwitch
        The estimation-aware switch (not in the paper; default: off).
    image : ImageBounds
        Where the image is, for the gathering law of the switch (default: no border).

    Notes
    -----
    The evaluation is the compiled :func:`vsasfm.core.kernels.controller_core` (the same
    step :class:`vsasfm.loop.ServoLoop` and the simulator run). For a redundant robot
    (``n > 2N``) law (9) also damps the self-motion in the null space of ``J``:
    ``(I - J^+ J)(-k_d1 q_dot)``, which vanishes for the paper's ``n <= 2N``.
    """

    gains: Gains = field(default_factory=Gains)
    strategy: Strategy = "three_phase"
    skip_phase2: bool = False
    active: ActiveTerm = field(default_factory=ActiveTerm)
    switch: EstimationAwareSwitch = field(default_factory=EstimationAwareSwitch)
    image: ImageBounds = field(default_factory=ImageBounds)

    def __post_init__(self) -> None:
        if self.strategy not in ("classical", "three_phase"):
            raise ValueError(
                f"strategy: must be 'classical' or 'three_phase', got {self.strategy!r}"
            )
        for name, cls in (("gains", Gains), ("active", ActiveTerm),
                          ("switch", EstimationAwareSwitch), ("image", ImageBounds)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"{name}: must be a vsasfm.control.gains.{cls.__name__}, got "
                                 f"{getattr(self, name)!r}")
        object.__setattr__(self, "_packed",
                           pack_gains(self.gains, self.active, self.switch, self.image))

    @property
    def packed(self) -> np.ndarray:
        """The gains block of the kernels: the gains with this controller's active term,
        switch and image bounds (:func:`vsasfm.core.pack.pack_gains`)."""
        return self._packed  # type: ignore[attr-defined]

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
        excitation: float = 0.0,
    ) -> ControlOutput:
        """Phase transition then ``q_ddot`` for ``(s, chi_hat, q, q_dot)``.

        ``phase`` is the phase of the previous tick (``None``: :meth:`initial_phase`);
        ``excitation``: the accumulated excitation (e-folds) seen by the estimation-aware
        switch (``switch``; unused when it is off, the default).
        """
        try:
            ph = self.initial_phase() if phase is None else Phase(int(phase))
        except (TypeError, ValueError):
            raise ValueError(f"phase: must be a Phase (1, 2 or 3) or None, got {phase!r}") from None
        p, ps, c, qd, JC, JCd = task_inputs(s, chi_hat, q, q_dot, robot, s_star)
        strat, skip2 = strategy_code(self)
        n = qd.shape[0]
        qdd, ph_out, diag = K.controller_eval(p, c, qd, ps, int(ph), strat, skip2,
                                              self.packed, JC, JCd,
                                              robot_kind(robot) == K.ROBOT_FREE, qd,
                                              _NO_AVOIDANCE, np.full((3, n), np.inf),
                                              float(excitation))
        if not np.all(np.isfinite(qdd)):
            raise NumericalFault("controller produced a non-finite q_ddot")
        d = Diagnostics.from_vector(diag)
        return ControlOutput(qdd, PHASES[int(ph_out)], d)


__all__ = [
    "ControlOutput",
    "Diagnostics",
    "SecondOrderController",
]
