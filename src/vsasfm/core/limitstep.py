"""Hard joint limits for :class:`vsasfm.loop.ServoLoop`: the QP of ``control.limits = "qp"``
called from Python once per tick, compiled.

The fused loop (:func:`vsasfm.core.kernels.run_ticks`) keeps the acceleration the next tick
integrates inside the box of :func:`vsasfm.core.kernels.qp_bounds_into` at the end of each
tick, after the plant step; a :class:`~vsasfm.loop.ServoLoop` learns the new ``q`` only at
the next :meth:`~vsasfm.loop.ServoLoop.tick`, so it does the same there, before the
integration: the same bounds, the same solver (:func:`vsasfm.core.boxqp.limit_qp_into`),
on the same state, hence the same bits. When no bound is near the cost is the bound
computation and one comparison per joint.
"""

from __future__ import annotations

import math

from .boxqp import limit_qp_into
from .layout import (
    D_PHASE,
    PHASE_CLASSICAL,
    carve_loop,
    carve_state,
    jit,
    loop_workspace_size,
)
from .tick import constants_views, qp_bounds_into


@jit
def loop_limit_step(q, cst, xs, wk, n_points, margin, dt, t_cmd, box, qws):
    """Keep the loop's committed acceleration (``q_ddot_prev`` of the state ``xs``) inside
    the QP's box at the configuration ``q`` and the velocity command of the state; ``box``
    (2 x n) receives the bounds, ``qws`` is the QP's workspace (the warm working set).
    Returns 1 when a bound was active, 0 when not, -1 when ``q`` is not finite (nothing
    changed: the tick's own checks report it)."""
    n = box.shape[1]
    for j in range(q.shape[0]):
        if not math.isfinite(q[j]):
            return -1
    st = carve_state(xs, n_points, n)
    c = constants_views(cst, n_points)
    lo = box[0]
    up = box[1]
    qp_bounds_into(q, st.q_dot_cmd, c.lims[1], c.lims[2], c.vmax, c.lims[0], margin, dt,
                   t_cmd, lo, up)
    lw = carve_loop(wk[:loop_workspace_size(n_points, n)], n_points, n)
    if limit_qp_into(st.q_ddot_prev, lw.diag[D_PHASE] == PHASE_CLASSICAL, lw.ctrl.J, lo, up,
                     qws):
        return 1
    return 0


__all__ = ["loop_limit_step"]
