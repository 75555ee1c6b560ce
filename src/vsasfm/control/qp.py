"""Law (9) under joint limits: a small QP per tick (``control.limits = "qp"``).

Law (9) on a 6-dof robot with ``2N >= 6`` features has no null space, so nothing can be
added to it to keep the joints inside their limits. :class:`LimitQP` instead replaces its
acceleration ``a_9 = J^+ b`` (``b = -k_v e_dot - k_p e - J_dot q_dot``) by the closest
acceleration, in the task metric, that keeps every joint inside its position, velocity and
acceleration limits::

    min_a  |J (a - a_9)|^2 + eps |a - a_9|^2       s.t.   l <= a <= u        (one box)

For ``J`` of full column rank ``|J a - b|^2 = |J (a - a_9)|^2 + const``: this is "follow
(9) as closely as possible"; where no bound is active the minimizer is ``a_9`` itself
(``eps > 0`` only makes the problem strictly convex for a redundant or rank-deficient
``J``, without moving that minimizer). In phases 1-2 of the three-phase strategy (law (10),
whose null-space terms are not measured by ``J``) the metric is the identity: the closest
joint acceleration.

The bounds, per joint ``j``, with the velocity command ``v`` (the integrator state), the
tick ``dt``, ``d_hi = q_max' - q``, ``d_lo = q - q_min'`` (the limits moved inwards by
``control.qp_margin`` x the range), ``a_max`` and ``v_max`` the robot's limits:

- acceleration: ``|a| <= a_max``;
- velocity: ``|v + dt a| <= v_max``;
- position, a braking (viability) bound: the next velocity must still allow a stop before
  the limit with half the acceleration budget, ``v + dt a <= sqrt(a_max d_hi)`` and
  ``v + dt a >= -sqrt(a_max d_lo)`` (``2 (a_max / 2) d`` under the root); a joint without
  an acceleration limit brakes within one command period instead (``d / T_cmd``).

All the constraints are bounds on ``a`` (one box), so the QP always has a solution;
when the state is already past a braking curve (the box is empty) the acceleration
bounds win and the joint decelerates at ``a_max``.

Solver: :func:`vsasfm.core.boxqp.box_lsq_into`, a compiled primal active-set method for
the box (warm-started from the previous tick's active set), the one the fused loop and
:class:`vsasfm.loop.ServoLoop` run every tick (:func:`vsasfm.core.boxqp.limit_qp_into`),
so hard limits hold in every engine and in a user's loop. ``solver = "proxsuite"`` solves
the same problem with ProxSuite's dense ProxQP (``pip install 'vsasfm[qp]'``), the
reference the compiled solver is tested against (``tests/test_boxqp.py``: to 1e-8 on
random boxes). ``vsasfm bench`` reports both (``qp_step_us``, ``qp_proxsuite_us``,
docs/robust.md).
"""

from __future__ import annotations

import numpy as np

from ..core import boxqp as B
from ..core import kernels as K
from ..features.points import FloatArray


class LimitQP:
    """The QP of the module docstring for one robot.

    Parameters
    ----------
    q_lo, q_hi : (n,) joint limits (``-inf``/``inf``: none).
    v_max, a_max : (n,) or None, velocity and acceleration limits (``inf``/None: none).
    dt : the control period (s); ``t_cmd`` the command period (s, the zero-order hold).
    margin : fraction of each range by which the position bounds are moved inwards.
    """

    #: the regularization ``eps`` relative to ``trace(J^T J) / n``
    EPS_REL = 1e-6
    #: ProxQP's iteration cap (``solver = "proxsuite"``; a badly conditioned tick otherwise
    #: ran 3e5 iterations); the
    #: result is clipped into the box whatever the solver's status
    MAX_ITER = 200

    def __init__(self, q_lo: FloatArray, q_hi: FloatArray, v_max: FloatArray | None,
                 a_max: FloatArray | None, dt: float, t_cmd: float,
                 margin: float = 0.01, solver: str = "active_set") -> None:
        if solver not in ("active_set", "proxsuite"):
            raise ValueError(f"solver: must be 'active_set' or 'proxsuite', got {solver!r}")
        self.solver = solver
        self.q_lo = np.array(q_lo, dtype=np.float64)
        self.q_hi = np.array(q_hi, dtype=np.float64)
        n = self.q_lo.shape[0]
        self.n = n
        self.margin = float(margin)
        self.v_max = np.full(n, np.inf) if v_max is None else np.asarray(v_max, np.float64)
        self.a_max = np.full(n, np.inf) if a_max is None else np.asarray(a_max, np.float64)
        self.dt = float(dt)
        self.t_cmd = float(t_cmd)
        self._qp = None
        if solver == "proxsuite":
            try:
                import proxsuite
            except ImportError as exc:  # pragma: no cover - the extra is installed in CI
                raise ImportError("solver = 'proxsuite' needs ProxSuite: pip install "
                                  "'vsasfm[qp]' (PyPI package proxsuite)") from exc
            qp = proxsuite.proxqp.dense.QP(n, 0, 0, True)
            qp.settings.eps_abs = 1e-9
            qp.settings.eps_rel = 0.0
            qp.settings.max_iter = self.MAX_ITER
            qp.settings.verbose = False
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
            self._qp = qp
        self._init = False
        self._qws = np.zeros(B.limit_qp_workspace_size(n))
        self._J0 = np.zeros((1, n))  # stands for "no J" (the identity metric)
        self.l = np.empty(n)
        self.u = np.empty(n)
        self.active = 0  # ticks where a bound moved the solution

    def bounds(self, q: FloatArray, v: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The box ``(l, u)`` on the joint acceleration at ``(q, v)`` (module docstring;
        computed by :func:`vsasfm.core.kernels.qp_bounds_into`, the fused engine's check)."""
        K.qp_bounds(np.ascontiguousarray(q, dtype=np.float64),
                    np.ascontiguousarray(v, dtype=np.float64), self.q_lo, self.q_hi,
                    self.v_max, self.a_max, self.margin, self.dt, self.t_cmd, self.l, self.u)
        return self.l, self.u

    def solve(self, a_law: FloatArray, J: FloatArray | None, q: FloatArray, v: FloatArray,
              out: FloatArray) -> bool:
        """The constrained acceleration into ``out`` (n); ``J``: the task Jacobian of (9)
        (metric ``J^T J + eps I``) or ``None`` (identity metric). Returns whether a bound
        moved it away from ``a_law``."""
        lo, u = self.bounds(q, v)
        if self._qp is None:  # the compiled solver (the loops' own)
            out[:] = a_law
            Jm = self._J0 if J is None else np.ascontiguousarray(J, dtype=np.float64)
            hit = B.limit_qp_into(out, J is not None, Jm, lo, u, self._qws)
            self.active += int(hit)
            return bool(hit)
        if np.all(a_law >= lo) and np.all(a_law <= u):
            out[:] = a_law  # no bound active: (9) itself
            return False
        if J is None:
            np.clip(a_law, lo, u, out=out)  # the identity metric: the box projection
            self.active += 1
            return True
        H = J.T @ J
        eps = self.EPS_REL * max(float(np.trace(H)) / self.n, 1e-12)
        H[np.diag_indices(self.n)] += eps
        g = -(H @ a_law)
        qp = self._qp
        if not self._init:
            qp.init(H, g, None, None, None, None, None, lo, u)
            self._init = True
        else:
            qp.update(H=H, g=g, l_box=lo, u_box=u)
        qp.solve()
        x = qp.results.x
        if not np.all(np.isfinite(x)):
            np.clip(a_law, lo, u, out=out)
        else:
            np.clip(x, lo, u, out=out)  # the solver's tolerance: exactly inside the box
        self.active += 1
        return True


__all__ = ["LimitQP"]
