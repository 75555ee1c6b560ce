"""A compiled solver of the box-constrained least squares behind law (9) under joint limits.

The QP of ``control.limits = "qp"`` (:mod:`vsasfm.control.qp`, where the bounds are derived)
is, with ``a_9`` the acceleration of [P] Eq. (9) and ``J`` its task Jacobian (m x n)::

    min_a  |J (a - a_9)|^2 + eps |a - a_9|^2        s.t.   l <= a <= u

``H = J^T J + eps I`` is positive definite (``eps = eps_rel * max(trace(J^T J) / n, 1e-12)``,
the regularization of :class:`vsasfm.control.qp.LimitQP`), so the minimizer is unique.

Method: the primal active-set method for a strictly convex QP with simple bounds (Nocedal &
Wright, *Numerical Optimization*, 2nd ed., Alg. 16.3, specialized to bounds). A working set
``W`` holds the joints fixed at a bound (``act[j] = -1`` lower, ``+1`` upper, ``0`` free).
Each iteration minimizes over the free joints with the others fixed (a Cholesky solve of
``H_FF``, at most n x n), then either

- steps towards that minimizer until the first free joint meets a bound, which joins ``W``
  (the iterate stays feasible), or
- at the minimizer, checks the multipliers of ``W`` (the gradient ``g = H (a - a_9)``:
  ``g_j >= 0`` at a lower bound, ``g_j <= 0`` at an upper one) and releases the most
  violating joint; none violated: ``a`` is optimal (the KKT conditions hold exactly, up to
  rounding).

Warm start: ``act`` is kept between calls (a tick's active set is mostly the previous
tick's), and the first iterate is ``a_9`` clipped into the box with the joints of ``act`` at
their bounds, a feasible point; from the right working set the solve is one Cholesky and
one multiplier check. The returned point depends only on the final working set (the last
iteration recomputes it from ``W``), so two callers with the same inputs get the same bits
whatever the path. The iteration count is capped (:data:`MAX_ITER_PER_DOF` x n); the result
is inside the box whatever happens.

No import of the other kernels: :mod:`vsasfm.core.kernels` (the fused loop) and
:mod:`vsasfm.core.limitstep` (the Python-facing step) call it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_jit = njit(cache=True, error_model="numpy", nogil=True)

#: the iteration cap per joint (each joint enters and leaves W a few times at most)
MAX_ITER_PER_DOF = 8
#: ``eps`` relative to ``trace(J^T J) / n`` (:class:`vsasfm.control.qp.LimitQP.EPS_REL`)
QP_EPS_REL = 1e-6


@_jit
def boxqp_workspace_size(n):
    """Length of the float workspace :func:`box_lsq_into` takes for ``n`` unknowns."""
    return 2 * n * n + 4 * n


@_jit
def _chol_solve_free(H, free, nf, L, rhs, y):
    """Solve ``H_FF y = rhs`` (``rhs``, ``y`` indexed 0..nf-1 in the order of ``free``) by
    Cholesky into ``L`` (nf x nf, lower). Returns False if ``H_FF`` is not positive
    definite (not reached with ``eps > 0``)."""
    for i in range(nf):
        fi = free[i]
        for j in range(i + 1):
            fj = free[j]
            s = H[fi, fj]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    for i in range(nf):
        s = rhs[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(nf - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, nf):
            s -= L[k, i] * y[k]
        y[i] = s / L[i, i]
    return True


@_jit
def box_lsq_into(J, a_ref, lo, up, eps_rel, act, ws, x):
    """The minimizer ``x`` (n) of ``|J (x - a_ref)|^2 + eps |x - a_ref|^2`` over the box
    ``lo <= x <= up`` (module docstring); ``act`` (n, float: -1, 0, +1) is the working set,
    read as the warm start and left as the final active set; ``ws`` a workspace of
    :func:`boxqp_workspace_size` floats. ``lo <= up`` is required (the box of
    :func:`vsasfm.core.kernels.qp_bounds_into` always is). Returns the number of
    iterations (``> MAX_ITER_PER_DOF * n``: the cap was hit; ``x`` is then the last
    feasible iterate)."""
    m, n = J.shape
    H = ws[:n * n].reshape((n, n))
    L = ws[n * n:2 * n * n].reshape((n, n))
    o = 2 * n * n
    rhs = ws[o:o + n]
    y = ws[o + n:o + 2 * n]
    d = ws[o + 2 * n:o + 3 * n]
    freef = ws[o + 3 * n:o + 4 * n]
    # H = J^T J + eps I
    tr = 0.0
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(m):
                s += J[k, i] * J[k, j]
            H[i, j] = s
            H[j, i] = s
        tr += H[i, i]
    eps = eps_rel * max(tr / n, 1e-12)
    for i in range(n):
        H[i, i] += eps
    # the feasible first iterate: a_ref clipped, the warm working set at its bounds
    for j in range(n):
        if lo[j] >= up[j]:
            act[j] = -1.0  # a fixed joint (lo == up) stays in W
        if act[j] < 0.0:
            x[j] = lo[j]
        elif act[j] > 0.0:
            x[j] = up[j]
        else:
            v = a_ref[j]
            x[j] = lo[j] if v < lo[j] else (up[j] if v > up[j] else v)
    free = np.empty(n, dtype=np.int64)
    cap = MAX_ITER_PER_DOF * n
    it = 0
    while it <= cap:
        it += 1
        nf = 0
        for j in range(n):
            d[j] = x[j] - a_ref[j]
            if act[j] == 0.0:
                free[nf] = j
                nf += 1
        # the minimizer over F with W fixed: H_FF (x_F - a_F) = -H_FW (x_W - a_W)
        if nf > 0:
            for i in range(nf):
                fi = free[i]
                s = 0.0
                for j in range(n):
                    if act[j] != 0.0:
                        s -= H[fi, j] * d[j]
                rhs[i] = s
            if not _chol_solve_free(H, free, nf, L, rhs, y):
                return cap + 1
            # step towards it; the first bound met joins W
            alpha = 1.0
            block = -1
            for i in range(nf):
                j = free[i]
                xs = a_ref[j] + y[i]
                freef[i] = xs
                p = xs - x[j]
                if xs > up[j] and p > 0.0:
                    r = (up[j] - x[j]) / p
                    if r < alpha:
                        alpha = r
                        block = j
                elif xs < lo[j] and p < 0.0:
                    r = (lo[j] - x[j]) / p
                    if r < alpha:
                        alpha = r
                        block = j
            if block >= 0:
                alpha = max(alpha, 0.0)
                for i in range(nf):
                    j = free[i]
                    v = x[j] + alpha * (freef[i] - x[j])
                    x[j] = lo[j] if v < lo[j] else (up[j] if v > up[j] else v)
                if freef[free_index(free, nf, block)] > up[block]:
                    act[block] = 1.0
                    x[block] = up[block]
                else:
                    act[block] = -1.0
                    x[block] = lo[block]
                continue
            for i in range(nf):
                j = free[i]
                v = freef[i]
                x[j] = lo[j] if v < lo[j] else (up[j] if v > up[j] else v)
        # at the minimizer over F: the multipliers of W (the gradient g = H (x - a_ref))
        worst = 0.0
        rel = -1
        gscale = 0.0
        for j in range(n):
            d[j] = x[j] - a_ref[j]
        for j in range(n):
            if act[j] == 0.0 or lo[j] >= up[j]:
                continue
            g = 0.0
            for k in range(n):
                g += H[j, k] * d[k]
            gs = 0.0
            for k in range(n):
                gs += abs(H[j, k] * d[k])
            gscale = gs
            viol = -g if act[j] < 0.0 else g  # > 0: the bound holds the joint back wrongly
            if viol > 1e-13 * gscale and viol > worst:
                worst = viol
                rel = j
        if rel < 0:
            return it
        act[rel] = 0.0
    return it


@_jit
def free_index(free, nf, j):
    """The position of joint ``j`` in ``free[:nf]``."""
    for i in range(nf):
        if free[i] == j:
            return i
    return -1


@_jit
def box_project_into(a, lo, up, x):
    """``x = clip(a, lo, up)``: the same QP with the identity metric (phases 1-2)."""
    for j in range(a.shape[0]):
        v = a[j]
        x[j] = lo[j] if v < lo[j] else (up[j] if v > up[j] else v)


@_jit
def limit_qp_workspace_size(n):
    """Length of the float workspace of :func:`limit_qp_into` (and of the fused loop's QP):
    the working set ``act`` (n, kept between ticks: the warm start), the solution (n) and
    :func:`box_lsq_into`'s workspace."""
    return 2 * n + boxqp_workspace_size(n)


@_jit
def limit_qp_into(a, use_J, J, lo, up, qws):
    """Law (9) under joint limits, one tick (``control.limits = "qp"``): if ``a`` (the
    acceleration the next tick integrates) leaves the box ``lo <= a <= up``, replace it in
    place by the QP's solution, metric ``J^T J + eps I`` when ``use_J`` (phase 3, law (9)),
    else the identity (the clip; phases 1-2, law (10)). ``qws``: a workspace of
    :func:`limit_qp_workspace_size` floats whose first ``n`` hold the warm working set.
    Returns whether a bound was active. The fused loop (:func:`vsasfm.core.kernels.run_ticks`)
    and :class:`vsasfm.loop.ServoLoop` both call it, so they give the same bits."""
    n = a.shape[0]
    inside = True
    for j in range(n):
        if not (a[j] >= lo[j] and a[j] <= up[j]):
            inside = False
            break
    if inside:
        return False
    act = qws[:n]
    x = qws[n:2 * n]
    if use_J:
        box_lsq_into(J, a, lo, up, QP_EPS_REL, act, qws[2 * n:], x)
    else:
        box_project_into(a, lo, up, x)
    for j in range(n):
        a[j] = x[j]
    return True


@_jit
def bench_box_lsq(n_iter, Js, A, Lo, Up, eps_rel, act, ws, x):
    """:func:`box_lsq_into` ``n_iter`` times cycling over K problems; a checksum."""
    K = A.shape[0]
    acc = 0.0
    for it in range(n_iter):
        k = it % K
        box_lsq_into(Js[k], A[k], Lo[k], Up[k], eps_rel, act, ws, x)
        acc += x[0]
    return acc


__all__ = ["MAX_ITER_PER_DOF", "QP_EPS_REL", "bench_box_lsq", "box_lsq_into",
           "box_project_into", "boxqp_workspace_size", "limit_qp_into",
           "limit_qp_workspace_size"]
