"""The controller of [P] Sec. III-C: the switching of Fig. 1 (``lambda``, the phases) and
:func:`controller_core`, which composes the task, the laws, the secondary terms and the
gathering phase."""

from __future__ import annotations

import math

import numpy as np

from .gathering import gather_law_into, gather_needed, gather_weight, visibility_weight
from .laws import (
    classical_command_into,
    guard_handover_into,
    norm_jacobian_into,
    norm_law_into,
    norm_singularity,
    norm_task_rhs,
)
from .layout import (
    D_ASCALE,
    D_DELTA_SQ,
    D_EXCITE,
    D_GATHER,
    D_HANDOVER,
    D_JLW,
    D_LAM,
    D_MU,
    D_NU,
    D_NU_DOT,
    D_PHASE,
    D_RHO,
    D_SIGMA2,
    D_SIZE,
    D_VSCALE,
    G_DELTAT,
    G_EANU,
    G_EPSNU,
    G_KD2,
    G_MUG,
    G_NUBART,
    G_NUT,
    G_STEEP,
    PHASE_ALIGN,
    PHASE_CLASSICAL,
    PHASE_GATHER,
    PHASE_NORM_ACTIVE,
    STRAT_THREE_PHASE,
    carve_controller,
    controller_workspace_size,
    jit,
    jit_inline,
)
from .task import alignment_into, error_products, task_kinematics_into
from .terms import active_r_into, joint_limit_term_into, r_align_into, sigma2_of


@jit_inline
def switching_lambda(nu, g):
    """``lambda(nu)`` of Fig. 1 (Marey & Chaumette sigmoid, exponent clipped to +-700)."""
    a = g[G_STEEP]
    arg = -a * (nu - g[G_NUT]) / (g[G_NUBART] - g[G_NUT]) + 0.5 * a
    if -700.0 > arg:
        arg = -700.0
    if 700.0 < arg:
        arg = 700.0
    return 1.0 / (1.0 + math.exp(arg))


@jit_inline
def next_phase(phase, nu, delta_sq, g, skip2):
    """Phase machine of [P] Sec. III-C: 1 -> 2 (or 3) at ``nu < nu_T``, 2 -> 3 at ``delta_T``."""
    if phase == PHASE_NORM_ACTIVE and nu < g[G_NUT]:
        phase = PHASE_CLASSICAL if skip2 else PHASE_ALIGN
    if phase == PHASE_ALIGN and delta_sq <= g[G_DELTAT]:
        phase = PHASE_CLASSICAL
    return phase


@jit_inline
def controller_core(s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free, ws,
                    qdd, diag, q, jl, lims, excite):
    """The controller of [P] Sec. III-C on ``(s, chi_hat, q_dot)`` given ``J_C``, ``J_C_dot``.

    Phase transition (three-phase strategy only), then law (9) in phase 3, or law (10) with
    ``r`` of (16) (or of (11) alone with ``skip2``, Fig. 5's magenta case) in phases 1-2.
    With ``n > m`` (a redundant robot) (9) also damps the self-motion through its null
    space, ``(I - J^+ J)(-k_d1 q_dot)`` (the paper's n <= m makes this term vanish).

    With ``gains.mu_guard > 0`` (2 by default; 0: the paper's strategy as printed), in phases 1-2
    the guard of :func:`norm_singularity` hands (10) over to (9) as (10)
    approaches ``Ker J^T``: ``q_ddot = (1 - h) q_ddot_(10) + h q_ddot_(9)``, and phase 3
    from the tick where ``h = 1`` (a departure from the paper, which only switches at
    ``nu_T`` / ``delta_T``; ``h = 0``, the paper's law exactly, wherever ``mu <= mu_guard``).

    ``r`` of (11) comes from the chosen active strategy (``g[G_ASTRAT]``,
    :func:`active_r_into`). With the estimation-aware switch (``g[G_EAW]``, not in the
    paper), ``excite`` (the accumulated excitation, :func:`excitation_rate`) holds phase 1
    while the gathering weight ``w`` of :func:`gather_weight` is positive; from phase 1 with
    ``w = 1`` and ``nu <= switching.explore_nu`` the controller enters the gathering phase
    ``PHASE_GATHER = 0``: the command is the gathering law's (:func:`gather_law_into`, its
    secondary command (9) with the joint-limit avoidance), blended with (10) as ``q_ddot =
    w q_gather + (1 - w) q_ddot_(10)`` while ``w`` fades, and phase 1 again (the paper's
    switching) once ``w = 0``; the guard of (10) does not latch phase 3 in phase 0
    (``lambda`` reported as ``max(lambda, w)``). Switch off: ``w = 0``, ``excite`` unused.

    In phases 1-2, ``r`` also receives the joint-limit avoidance of
    :func:`joint_limit_term_into` (configuration ``q``, ``jl = (k_jl, rho, rho1)``, limits
    ``lims = (a_max, q_min, q_max)``, 3 x n; ``k_jl = 0``: none).

    Writes ``q_ddot`` into ``qdd`` and ``(nu, nu_dot, delta^T delta, sigma^2, lambda, phase,
    rho, mu, h)`` (then the avoidance's largest weight, ``excite`` and ``w`` at ``D_JLW``,
    ``D_EXCITE``, ``D_GATHER``) into ``diag`` (``rho = mu = h = 0`` where the guard is not
    evaluated: phase 3, the classical strategy, the guard disabled); returns the phase.
    ``ws``: the named temporaries of :data:`~vsasfm.core.layout.CONTROLLER_WORK`.
    """
    n = qd.shape[0]
    L = ws.L
    Ld = ws.L_dot
    J = ws.J
    Jd = ws.J_dot
    QA = ws.qr_a
    chid = ws.chi_hat_dot
    u = ws.u
    P = ws.P
    Rinv = ws.R_inv
    V = ws.V
    e = ws.e
    ed = ws.e_dot
    delta = ws.delta
    rhs = ws.qr_rhs
    qb = ws.qr_b
    qv = ws.qr_v
    r = ws.r
    Jnu = ws.J_nu
    Jnud = ws.J_nu_dot
    eJ = ws.eJ
    tmp = ws.tmp
    qe = ws.q_classical
    qsec = ws.q_secondary
    qg = ws.q_gather
    task_kinematics_into(s, chi, qd, s_star, JC, JCd, is_free, L, Ld, J, Jd, e, ed, chid, u)
    ee, eed = error_products(e, ed)
    nu = math.sqrt(ee)
    nu_dot = eed / nu if nu > g[G_EPSNU] else 0.0
    dsq = alignment_into(e, ed, ee, eed, delta)
    ph = phase_in
    w = gather_weight(excite, g) if strategy == STRAT_THREE_PHASE else 0.0
    if strategy == STRAT_THREE_PHASE:
        if ph == PHASE_GATHER:
            if not w > 0.0:
                ph = PHASE_NORM_ACTIVE  # the fade is over: the paper's strategy resumes
        elif (ph == PHASE_NORM_ACTIVE and w >= 1.0 and nu <= g[G_EANU]
              and gather_needed(s, u, g)):
            ph = PHASE_GATHER  # near the goal, not yet excited: gather first
        if not (w > 0.0 and ph <= PHASE_NORM_ACTIVE):
            ph = next_phase(ph, nu, dsq, g, skip2)
    lam = switching_lambda(nu, g)
    rho = 0.0
    mu = 0.0
    h = 0.0
    jlw = 0.0
    wx = 0.0
    if ph == PHASE_CLASSICAL:
        classical_command_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp, qdd)
        sig2 = sigma2_of(s, u)
    else:
        wx = w if ph == PHASE_GATHER else 0.0
        sig2 = 0.0
        have_qe = False  # (9)'s command already in q_classical (the guard's), for phase 0
        if wx < 1.0:
            sig2 = active_r_into(s, u, ed, JC, JCd, qd, g, ws, r)  # r of (11)
            if skip2:
                lam_eff = 1.0
            else:
                lam_eff = lam
                r_align_into(J, delta, g[G_KD2], tmp)
                for j in range(n):
                    r[j] = lam * r[j] + (1.0 - lam) * tmp[j]  # r of (16)
            jlw = joint_limit_term_into(q, qd, jl, lims, r)  # + joint-limit avoidance
            nu_dot_n = norm_jacobian_into(e, ed, J, Jd, qd, nu, g, Jnu, Jnud, eJ)
            norm_law_into(Jnu, Jnud, qd, nu, nu_dot_n, r, g, P, qdd)
            lam = lam_eff
            if g[G_MUG] > 0.0:
                # the guard of (10) near its singularity (norm_singularity): qe = (9)
                classical_command_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp,
                                       qe)
                have_qe = True
                rho, mu, h = norm_singularity(Jnu, J,
                                              norm_task_rhs(Jnud, qd, nu, nu_dot_n, g), qe, g)
                if guard_handover_into(h, mu, g, qe, qdd) and ph != PHASE_GATHER:
                    ph = PHASE_CLASSICAL  # the hand-over is complete: (9) until the end
        if wx > 0.0:
            # the estimation-aware switch's gathering phase (gather_law_into), faded out by
            # the weight wx = w; its secondary command: (9) (+ joint-limit avoidance)
            if wx >= 1.0:
                sig2 = sigma2_of(s, u)
            if have_qe:
                for j in range(n):
                    qsec[j] = qe[j]
            else:
                classical_command_into(J, Jd, e, ed, qd, g, QA, rhs, qb, qv, Rinv, V, r, tmp,
                                       qsec)
            jlw = joint_limit_term_into(q, qd, jl, lims, qsec)
            gather_law_into(s, e, ed, qd, J, Jd, JC, JCd, u, g, visibility_weight(s, g),
                            ws.gather_T, ws.gather_b, ws.gather_qa, ws.gather_qb, ws.gather_qv,
                            Rinv, V, qsec, tmp, qg, ws.chol)
            if wx >= 1.0:
                for j in range(n):
                    qdd[j] = qg[j]
            else:
                for j in range(n):
                    qdd[j] = (1.0 - wx) * qdd[j] + wx * qg[j]
            if wx > lam:
                lam = wx
    diag[D_NU] = nu
    diag[D_NU_DOT] = nu_dot
    diag[D_DELTA_SQ] = dsq
    diag[D_SIGMA2] = sig2
    diag[D_LAM] = lam
    diag[D_PHASE] = ph
    diag[D_RHO] = rho
    diag[D_MU] = mu
    diag[D_HANDOVER] = h
    diag[D_JLW] = jlw
    diag[D_EXCITE] = excite
    diag[D_GATHER] = w
    return ph


@jit
def controller_eval(s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free, q, jl,
                    lims, excite=0.0):
    """Allocating form of :func:`controller_core`: ``(q_ddot, phase, diag)`` (``excite``:
    the accumulated excitation of the estimation-aware switch; unused when it is off)."""
    n = qd.shape[0]
    wk = np.empty(controller_workspace_size(s.shape[0], n))
    ws = carve_controller(wk, s.shape[0], n)
    qdd = np.empty(n)
    diag = np.empty(D_SIZE)
    ph = controller_core(s, chi, qd, s_star, phase_in, strategy, skip2, g, JC, JCd, is_free,
                         ws, qdd, diag, q, jl, lims, excite)
    diag[D_VSCALE] = 1.0  # the controller alone does not integrate a command
    diag[D_ASCALE] = 1.0  # nor limit its acceleration
    return qdd, ph, diag
