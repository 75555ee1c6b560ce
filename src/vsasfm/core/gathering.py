"""The estimation-aware switch (not in the paper): the excitation the observer received,
its clock, the gathering weight, the visibility weight and the information-gathering law."""

from __future__ import annotations

import math

from .laws import add_null_space_into
from .layout import (
    G_CBW,
    G_EAFADE,
    G_EAMIN,
    G_EARATE,
    G_EAW,
    G_EPSNORM,
    G_ESPEED,
    G_FADET,
    G_RCOND,
    G_SPEEDK,
    G_TURN,
    G_VISM,
    G_XHI,
    G_XLO,
    G_YHI,
    G_YLO,
    jit,
    jit_inline,
)
from .linalg import _min_norm_chol_into, pinv_solve_ws
from .terms import sigma2_of


@jit_inline
def excitation_rate(s, u, alpha):
    """The rate of the estimation-aware switch's excitation measure, ``alpha sigma^2 / N``
    (1/s): for one point the observer error obeys ``z_dot = -alpha sigma_i^2 z + ...``
    ([P] Sec. II, CDC 2013 Sec. III), so ``alpha int sigma_i^2 dt`` counts the e-folds by
    which the estimation error has been reduced; the sum over the points divided by ``N``
    is their mean."""
    return alpha * sigma2_of(s, u) / s.shape[0]


@jit_inline
def excitation_clock(rate, excite, g):
    """The rate at which the estimation-aware switch's excitation measure advances: the
    observer's :func:`excitation_rate` until it reaches ``switching.excitation_efolds``
    (``n_min``), then, during the fade (up to ``n_min (1 + excitation_fade)``), at least
    ``n_min excitation_fade / switching.fade_time_s``, so that the fade of
    :func:`gather_weight` ends within ``fade_time_s`` seconds: the fade itself slows the
    exploration, and a measure driven only by the excitation could then stall half-way
    (the two laws blended for good). Switch off: the rate unchanged."""
    if g[G_EAW] != 0.0 and g[G_EAMIN] <= excite < g[G_EAMIN] * (1.0 + g[G_EAFADE]):
        rmin = g[G_EAMIN] * g[G_EAFADE] / g[G_FADET]
        if rate < rmin:
            return rmin
    return rate


@jit_inline
def gather_weight(excite, g):
    """The estimation-aware switch (``switching.estimation_aware``, not in the paper): the
    weight ``w`` of the information-gathering phase, from the accumulated excitation
    ``excite`` (e-folds, :func:`excitation_rate`). ``w = 1`` while ``excite <
    switching.excitation_efolds`` (``n_min``), then a smoothstep down to ``w = 0`` at
    ``n_min (1 + switching.excitation_fade)`` (within ``switching.fade_time_s``,
    :func:`excitation_clock`); always 0 when the switch is off. While ``w > 0`` the
    controller does not leave phase 1 (far from the goal: the paper's law, the active term
    on) and, once ``nu <= switching.explore_nu``, enters the gathering phase 0
    (:func:`gather_law_into`), which it leaves, faded out by ``w``, when ``w = 0``."""
    if g[G_EAW] == 0.0:
        return 0.0
    x = (excite - g[G_EAMIN]) / (g[G_EAMIN] * g[G_EAFADE])
    if not x > 0.0:
        return 1.0
    if x >= 1.0:
        return 0.0
    return 1.0 - x * x * (3.0 - 2.0 * x)


@jit_inline
def gather_needed(s, u, g):
    """Whether the estimation-aware switch's gathering phase may start (with ``w = 1`` and
    ``nu <= switching.explore_nu``): always when ``f = switching.explore_rate_fraction`` is
    0; otherwise only while the task's own motion excites the observer at less than ``f``
    times the gathering circle's nominal rate, ``sigma^2 / N < f V^2`` (``V =
    switching.explore_speed_mps``: the circle's ``sigma^2 = N V^2``, so ``alpha`` cancels
    from the comparison of :func:`excitation_rate`'s). Where law (10) with the active term
    of phase 1 already excites more than the circle would (a start that comes from farther
    than ``explore_nu`` and crosses it at speed), phase 1 is held instead of replaced: the
    circle, which holds the centroid and leaves the task to the remaining freedom, would
    slow both the task and the estimate."""
    f = g[G_EARATE]
    if not f > 0.0:
        return True
    return sigma2_of(s, u) < f * g[G_ESPEED] * g[G_ESPEED] * s.shape[0]


@jit_inline
def visibility_weight(s, g):
    """The visibility weight of the gathering law's exploration speed in ``[0, 1]``: 1 while
    every point is at least ``2 m`` from the image border, a smoothstep to 0 within ``m =
    switching.visibility_margin_px`` of it (normalized: ``g[G_VISM]``; the border ``[x_lo,
    x_hi] x [y_lo, y_hi]`` in normalized coordinates); 1 when ``m = 0``. The gathering law
    holds the centroid, but the pattern still deforms as the camera circles (perspective):
    the margin slows the circle before a point is lost."""
    m = g[G_VISM]
    if not m > 0.0:
        return 1.0
    d = math.inf
    for i in range(s.shape[0]):
        di = min(s[i, 0] - g[G_XLO], g[G_XHI] - s[i, 0], s[i, 1] - g[G_YLO],
                 g[G_YHI] - s[i, 1])
        if di < d:
            d = di
    y = (d - m) / m
    if not y > 0.0:
        return 0.0
    return 1.0 if y >= 1.0 else y * y * (3.0 - 2.0 * y)


@jit
def gather_law_into(s, e, ed, qd, J, Jd, JC, JCd, u, g, vis, T, b, QA, qb, qv, Rinv, V, rn,
                    tmp, out, M):
    """The estimation-aware switch's information-gathering law into ``out`` (n); not in the
    paper (``switching.estimation_aware``, near the goal while the observer gathers).

    Why not (10) with an exploration in its null space: while ``chi_hat`` is wrong, the null
    space of the estimated ``J_nu`` is not the true one, the exploration leaks into the true
    task, and (10) itself is driven towards its singularity ``Ker J_hat^T``; both
    end runs near the goal before the estimate has converged. This law instead regulates a
    small task whose Jacobian stays well conditioned whatever ``chi_hat``, and spends the
    rest of the freedom on a bounded, informative translation:

    - the image centroid ``g = (1/N) sum_i s_i`` towards ``g* = (1/N) sum_i s*_i`` at the
      second order, ``J_g q_ddot = -2 w_c g_dot - w_c^2 (g - g*) - J_g_dot q_dot`` (critically
      damped at ``w_c = switching.centroid_bandwidth``, rad/s; faster than (9)'s gains,
      because the feedback must absorb the leak of the exploration through wrong depths), with
      ``J_g`` the mean of the rows of ``J = L_s J_C`` (its rotational block,
      ``[[xy, -(1+x^2), y], [1+y^2, -xy, -x]]`` averaged, does not depend on the depths
      and has rank 2: the points stay around ``g*`` however wrong ``chi_hat`` is, their
      drift corrected by feedback instead of leaking);
    - the translational acceleration of the camera ``J_C,v q_ddot = a_v - J_C_dot,v
      q_dot``, a circle in the camera's image plane at the speed ``V``
      (``switching.explore_speed_mps`` times the visibility weight ``vis`` of
      :func:`visibility_weight`) turning at
      ``omega_e = switching.explore_turn_rate`` (rad/s)::

          a_xy = -k_s (|v_xy| - V) v_xy / |v_xy| + omega_e (-v_y, v_x),   a_z = -k_s v_z

      (``k_s = active.speed_gain``): ``d|v_xy|/dt = -k_s (|v_xy| - V)``, the direction turns
      at ``omega_e``, the camera keeps its distance, and the excursion is bounded by the
      circle's radius ``V / omega_e``. ``sigma^2 = sum_i |x_i v_z - v_x|^2 + |y_i v_z -
      v_y|^2 = N V^2`` on it ([P] Sec. IV, ``v_z = 0``): the observer error contracts at
      ``alpha V^2`` e-folds per second (:func:`excitation_rate`), independently of the
      direction; from rest (``|v_xy| <= sqrt(eps_norm)``) the push ``k_s V`` along ``x``;
    - the remaining freedom (for n = 6 one rotation, about the optical axis mostly) given to
      the caller's secondary command ``rn``, ``(I - T^+ T) rn`` (the controller passes the
      classical law (9) with the joint-limit avoidance). ``T``'s null space is also the
      null space of the true task: its translational rows are exact kinematics and its
      centroid rows' rotational block does not depend on the depths, so ``rn`` never moves
      the true centroid.

    The two tasks stack into the 5 x n ``T = [J_g; J_C,v]`` (rank 5 wherever ``J_C`` has
    full rank), solved at minimum norm through the Cholesky factor of ``T T^T``
    (:func:`_min_norm_chol_into`; the pseudo-inverse of :func:`pinv_solve_ws` where ``T``
    loses rank). ``M`` (6 x 6) is scratch for the factor; ``T`` (5 x n),
    ``b`` (5), ``QA`` (at least 5 x n), ``qb``, ``qv`` (at least 5), ``Rinv``, ``V`` (n x n),
    ``tmp`` (n) are scratch; ``e``, ``ed``, ``J``, ``Jd`` as in
    :func:`controller_core`.
    """
    m, n = J.shape
    N = m // 2
    gx = 0.0
    gy = 0.0
    gdx = 0.0
    gdy = 0.0
    hx = 0.0
    hy = 0.0
    for i in range(N):
        gx += e[2 * i]
        gy += e[2 * i + 1]
        gdx += ed[2 * i]
        gdy += ed[2 * i + 1]
        for j in range(n):
            hx += Jd[2 * i, j] * qd[j]
            hy += Jd[2 * i + 1, j] * qd[j]
    kp = g[G_CBW] * g[G_CBW]
    kv = 2.0 * g[G_CBW]
    b[0] = (-kv * gdx - kp * gx - hx) / N
    b[1] = (-kv * gdy - kp * gy - hy) / N
    # T after b: T may share memory with Jd (the caller's scratch)
    for j in range(n):
        a0 = 0.0
        a1 = 0.0
        for i in range(N):
            a0 += J[2 * i, j]
            a1 += J[2 * i + 1, j]
        T[0, j] = a0 / N
        T[1, j] = a1 / N
        T[2, j] = JC[0, j]
        T[3, j] = JC[1, j]
        T[4, j] = JC[2, j]
    vx = u[0]
    vy = u[1]
    vset = g[G_ESPEED] * vis
    ks = g[G_SPEEDK]
    sv = math.sqrt(vx * vx + vy * vy)
    if sv > math.sqrt(g[G_EPSNORM]):
        rad = -ks * (sv - vset) / sv
        ax = rad * vx - g[G_TURN] * vy
        ay = rad * vy + g[G_TURN] * vx
    else:
        ax = ks * vset
        ay = 0.0
    b[2] = ax
    b[3] = ay
    b[4] = -ks * u[2]
    for i in range(3):
        acc = 0.0
        for j in range(n):
            acc += JCd[i, j] * qd[j]
        b[2 + i] -= acc
    # T^+ = T^T (T T^T)^-1 by a Cholesky factor of the 5 x 5 T T^T (T has full row rank
    # wherever J_C has: then this is the pseudo-inverse exactly, 20x cheaper than the SVD);
    # the pseudo-inverse of pinv_solve_ws where the factor is not certified
    if _min_norm_chol_into(T, b, g[G_RCOND], M, out):
        for i in range(5):
            acc = 0.0
            for j in range(n):
                acc += T[i, j] * rn[j]
            b[i] = acc
        _min_norm_chol_into(T, b, -1.0, M, tmp)  # M already factored
        for j in range(n):
            out[j] += rn[j] - tmp[j]
    else:
        pinv_solve_ws(T, b, g[G_RCOND], QA, qb, qv, Rinv, V, out)
        add_null_space_into(T, rn, g[G_RCOND], QA, b, qb, qv, Rinv, V, tmp, out)
