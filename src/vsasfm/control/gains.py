"""Gains and thresholds of the second-order controllers ([P] Sec. III-B, III-C, IV)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class Gains:
    """Controller gains and thresholds (numbers only); defaults are the values of [P]
    Sec. IV. The controller's choices that are not gains are their own objects:
    :class:`ActiveTerm` (which active term), :class:`EstimationAwareSwitch` (on or off) and
    :class:`ImageBounds` (where the image is).

    Parameters
    ----------
    k_p, k_v : float
        Proportional and derivative gains of (9) and (10): ``e_ddot + k_v e_dot + k_p e = 0``.
    k_d1 : float
        Null-space damping of (11) (1/s).
    k_d2 : float
        Gain of the alignment term (15).
    k_sigma : float
        Gain of the active term (8); ``0`` disables the active optimization.
    nu_T, nu_bar_T : float
        Switching values of lambda(nu) (Fig. 1); phase 1 -> 2 at ``nu = nu_T``.
    delta_T : float
        Phase 2 -> 3 when ``delta^T delta <= delta_T``.
    lambda_steepness : float
        Steepness ``a`` of the sigmoid ``lambda(nu) = 1/(1 + exp(-a (nu - nu_T)/(nu_bar_T -
        nu_T) + a/2))`` (Marey & Chaumette 2010 use ``a = 12``).
    eps_norm : float
        Regularization threshold on ``|J_nu|^2 = e^T J J^T e / nu^2`` and on
        ``|J_v J_C|^2`` below which the rank-one pseudo-inverses are damped.
    eps_nu : float
        Below this error norm the norm task is dropped (its gradient is undefined at e = 0).
    pinv_rcond : float
        Relative singular-value cut-off of the pseudo-inverse of ``J`` in (9) (ViSP: 1e-6).
    mu_guard, mu_guard_width : float
        The guard of (10) near its singularity (``e -> Ker J^T``; not in the paper, see
        :func:`vsasfm.core.kernels.norm_singularity`): with ``mu = |J_nu^+ b| / |q_ddot_(9)|``
        the ratio of the accelerations that (10) and (9) ask in the same state, (10) is
        handed over smoothly to (9) while ``mu`` goes from ``mu_guard`` to ``mu_guard +
        mu_guard_width``, then phase 3. The paper's runs keep ``mu <= 1.33``; a start that
        ends in a numerical fault without the guard passes 2 about 0.2 s before its
        command escapes. ``|q_ddot| <= (mu_guard + mu_guard_width) |q_ddot_(9)| + |r|``.
        On by default (``mu_guard = 2``): the paper's runs never reach ``mu = 2`` and are
        unchanged; ``mu_guard = 0`` disables the guard (the paper's strategy as printed,
        which can escape near ``Ker J^T``). One known start is worse with it (a 4-point
        non-coplanar target that converges without it leaves the image after the hand-over;
        with the estimation-aware switch it converges), ``docs/near_goal.md``.
    mu_guard_latch : float
        Where the hand-over latches phase 3: at ``mu >= mu_guard_latch`` with the command
        already (9) (``h = 1``); ``0`` (the default): at the end of the band, ``mu_guard +
        mu_guard_width``. A larger value keeps the hand-over reversible in between: the
        command is (9) while ``h = 1`` and returns to the blend, then to (10), as ``mu``
        falls (a value above ``1e12`` never latches).
    speed_mps, speed_gain : float
        ``constant_speed`` (:class:`ActiveTerm`): the set translational speed (m/s) and the
        gain (1/s) of its first-order regulation ``d|v|/dt = -speed_gain (|v| - speed_mps)``.
    excitation_efolds, excitation_fade : float
        The thresholds of the estimation-aware switch (:class:`EstimationAwareSwitch`):
        phase 1 and the active term are held until the observer has received
        ``excitation_efolds`` e-folds of excitation (``alpha int sigma^2 dt / N``), faded out
        over a further ``excitation_fade`` fraction of it
        (:func:`vsasfm.core.kernels.gather_weight`).
    explore_nu, visibility_margin, explore_turn_rate : float
        Where its gathering phase starts (:func:`vsasfm.core.kernels.gather_law_into`):
        ``nu <= explore_nu`` with the excitation still below ``excitation_efolds``; its
        exploration circles at ``explore_speed_mps``, turning at
        ``explore_turn_rate`` (rad/s), slowed as a point comes within ``2 visibility_margin``
        (normalized image units; 0: no margin) of the image's border (:class:`ImageBounds`,
        :func:`vsasfm.core.kernels.visibility_weight`).
    centroid_bandwidth, explore_speed_mps : float
        The gathering law's centroid regulation, critically damped at this bandwidth (rad/s),
        and the speed of its circle (m/s).
    fade_time_s : float
        The fade of the gathering weight ends within this time once ``excitation_efolds``
        is reached (:func:`vsasfm.core.kernels.excitation_clock`).
    explore_rate_fraction : float
        The gathering phase starts only while the excitation rate of the task's own motion
        is below this fraction of the gathering circle's nominal rate
        (:func:`vsasfm.core.kernels.gather_needed`); 0: whatever the rate.
    """

    k_p: float = 0.16
    k_v: float = 0.8
    k_d1: float = 27.0
    k_d2: float = 10.0
    k_sigma: float = 0.85
    nu_T: float = 0.12
    nu_bar_T: float = 0.14
    delta_T: float = 0.02
    lambda_steepness: float = 12.0
    eps_norm: float = 1e-10
    eps_nu: float = 1e-9
    pinv_rcond: float = 1e-6
    mu_guard: float = 2.0
    mu_guard_width: float = 2.0
    mu_guard_latch: float = 0.0
    speed_mps: float = 0.05
    speed_gain: float = 2.0
    excitation_efolds: float = 8.0
    excitation_fade: float = 0.5
    explore_nu: float = 0.8
    visibility_margin: float = 0.0
    explore_turn_rate: float = 1.0
    centroid_bandwidth: float = 6.0
    explore_speed_mps: float = 0.04
    fade_time_s: float = 2.0
    explore_rate_fraction: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            val = getattr(self, f.name)
            if isinstance(val, bool) or not isinstance(val, (int, float, np.integer, np.floating)):
                raise ValueError(f"{f.name}: must be a finite number, got {val!r}")
            if not np.isfinite(val):
                raise ValueError(f"{f.name}: must be a finite number, got {val!r}")
            object.__setattr__(self, f.name, float(val))  # numpy scalars -> Python floats
            val = float(val)
            if f.name in ("k_sigma", "mu_guard", "mu_guard_latch", "visibility_margin",
                          "explore_rate_fraction"):
                if val < 0.0:
                    raise ValueError(f"{f.name}: must be >= 0, got {val!r}")
            elif val <= 0.0:
                raise ValueError(f"{f.name}: must be > 0, got {val!r}")
        if self.nu_T >= self.nu_bar_T:
            raise ValueError(
                f"nu_T: must be < nu_bar_T (got nu_T={self.nu_T}, nu_bar_T={self.nu_bar_T})"
            )

    @property
    def packed(self) -> np.ndarray:
        """The gains packed for the kernels with the default choices (the paper's active
        term, no estimation-aware switch, no image bounds): what the laws of
        :mod:`vsasfm.control.laws` that read gains only take. A controller packs its own
        choices (:attr:`vsasfm.control.SecondOrderController.packed`)."""
        p = self.__dict__.get("_packed")
        if p is None:
            p = pack_gains(self)
            object.__setattr__(self, "_packed", p)
        return p


#: The names of ``active.strategy`` (the kernel codes: :data:`vsasfm.core.pack.ACTIVE_STRATEGIES`).
ACTIVE_STRATEGY_NAMES = ("paper", "normalized", "constant_speed")


@dataclass(frozen=True)
class ActiveTerm:
    """Which active term is in ``r`` of (11) (``active.strategy``; its gains, ``k_sigma``,
    ``speed_mps`` and ``speed_gain``, are :class:`Gains`').

    ``strategy``: ``"paper"`` (8) as printed; ``"normalized"`` the normalized gradient
    (``k_sigma`` an acceleration magnitude); ``"constant_speed"`` the constant speed of CDC
    2013 (``|v|`` held at ``speed_mps``, ``k_sigma`` the turn rate of its direction, 1/s).
    See :func:`vsasfm.core.kernels.active_r_into`.
    """

    strategy: str = "paper"

    def __post_init__(self) -> None:
        if self.strategy not in ACTIVE_STRATEGY_NAMES:
            raise ValueError(f"active_strategy: must be one of "
                             f"{', '.join(map(repr, ACTIVE_STRATEGY_NAMES))}, got "
                             f"{self.strategy!r}")


@dataclass(frozen=True)
class EstimationAwareSwitch:
    """The estimation-aware switch (``switching.estimation_aware``, not in the paper; off by
    default): phase 1 and the active term are held until the observer has received enough
    excitation (its thresholds are :class:`Gains`': ``excitation_efolds``,
    ``excitation_fade``, ``explore_nu``, ...; :func:`vsasfm.core.kernels.gather_weight`)."""

    enabled: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, (bool, np.bool_)):
            raise ValueError(f"estimation_aware: must be true or false, got "
                             f"{self.enabled!r}")
        object.__setattr__(self, "enabled", bool(self.enabled))


@dataclass(frozen=True)
class ImageBounds:
    """Where the image is, in normalized coordinates: ``x_lo <= x <= x_hi``, ``y_lo <= y <=
    y_hi`` (the gathering law slows as a point comes near the border,
    :func:`vsasfm.core.kernels.visibility_weight`). The default: no border."""

    x_lo: float = -1e6
    x_hi: float = 1e6
    y_lo: float = -1e6
    y_hi: float = 1e6

    @classmethod
    def of_image(cls, width: float, height: float, px: float, py: float, u0: float,
                 v0: float) -> ImageBounds:
        """The bounds of a ``width x height`` image (pixel centres 0 to ``width - 1``) of a
        camera of intrinsics ``(px, py, u0, v0)``."""
        return cls((0.0 - u0) / px, (width - 1.0 - u0) / px, (0.0 - v0) / py,
                   (height - 1.0 - v0) / py)

    def __post_init__(self) -> None:
        for name in ("x_lo", "x_hi", "y_lo", "y_hi"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not np.isfinite(v):
                raise ValueError(f"image_bounds.{name}: must be a finite number, got {v!r}")
            object.__setattr__(self, name, float(v))
        if not (self.x_lo < self.x_hi and self.y_lo < self.y_hi):
            raise ValueError(f"image_bounds: must have x_lo < x_hi and y_lo < y_hi, got {self}")

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x_lo, self.x_hi, self.y_lo, self.y_hi)


def pack_gains(gains: Gains, active: ActiveTerm | None = None,
               switch: EstimationAwareSwitch | None = None,
               image: ImageBounds | None = None) -> np.ndarray:
    """The packed gains block ``g`` of the kernels (:func:`vsasfm.core.pack.pack_gains`):
    ``gains`` with the choices ``active``, ``switch`` and ``image`` (``None``: the
    default of each)."""
    from ..core.pack import pack_gains as pack

    return pack(gains, active if active is not None else ActiveTerm(),
                switch if switch is not None else EstimationAwareSwitch(),
                image if image is not None else ImageBounds())


__all__ = ["ACTIVE_STRATEGY_NAMES", "ActiveTerm", "EstimationAwareSwitch", "Gains", "ImageBounds",
           "pack_gains"]
