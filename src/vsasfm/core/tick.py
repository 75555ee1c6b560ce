"""One tick of :class:`vsasfm.loop.ServoLoop` ([P] Sec. III-IV): the loop constants and
state (layouts of :mod:`vsasfm.core.layout`), the command integration and its limits, the
QP's box, the estimator's propagation, the measurement and :func:`loop_tick_core`; the
standalone depth estimator's step."""

from __future__ import annotations

import math

from .controller import controller_core
from .gathering import excitation_clock, excitation_rate
from .kinematics import camera_jacobian_dot_into, camera_jacobian_into
from .layout import (
    C_ALIM,
    C_DEPTH,
    C_HMODE,
    C_INTEG,
    C_NDOF,
    C_NPOINTS,
    C_SKIP2,
    C_STRATEGY,
    C_VELFB,
    C_VLIM,
    D_ASCALE,
    D_SIZE,
    D_VSCALE,
    DEPTH_OBSERVER,
    DEPTH_TRUE,
    LS_BAD_TIME,
    LS_NONFINITE_CHI,
    LS_NONFINITE_Q,
    LS_NONFINITE_QDD,
    LS_NONFINITE_QDOT,
    LS_NONFINITE_S,
    LS_NONPOSITIVE_CHI,
    LS_OK,
    O_ALPHA,
    PHASE_CLASSICAL,
    PHASE_NORM_ACTIVE,
    R_KIND,
    ROBOT_FREE,
    STRAT_CLASSICAL,
    VELFB_COMMANDED,
    VELFB_MEASURED,
    carve_constants,
    carve_loop,
    carve_output,
    carve_state,
    jit,
    jit_inline,
)
from .observer import observer_step_into
from .point import predict_features_into


@jit
def cst_n_dof(cst, n_points):
    """The number of joint velocities ``n`` the loop constants ``cst`` were packed for
    (``ValueError`` when they were packed for another number of points)."""
    if cst.shape[0] <= C_NDOF or cst[C_NPOINTS] != n_points:
        raise ValueError("cst: the loop constants were packed for another number of points")
    return int(cst[C_NDOF])


@jit
def constants_views(cst, n_points):
    """The named views of the loop constants ``cst``
    (:data:`~vsasfm.core.layout.LOOP_CONSTANTS`); ``ValueError`` when they were packed for
    another number of points or have another size."""
    return carve_constants(cst, n_points, cst_n_dof(cst, n_points))


@jit
def cst_views(cst, n_points):
    """``(g, op, rp, s_star (N, 2), chi_star (N,), chi_hat0 (N,), vmax)`` of the loop
    constants (:func:`constants_views` by position)."""
    c = constants_views(cst, n_points)
    return c.g, c.op, c.rp, c.s_star, c.chi_star, c.chi_hat0, c.vmax


@jit
def limit_views(cst, n_points):
    """``(amax, q_lo, q_hi, jl, lims)`` of the loop constants: the joint acceleration
    limits, the joint position limits (n each), ``jl = (k_jl, rho, rho1)`` of the avoidance
    and ``lims``, the three limit vectors as one 3 x n view."""
    c = constants_views(cst, n_points)
    return c.lims[0], c.lims[1], c.lims[2], c.jl, c.lims


@jit
def given_kinematics_views(wk, n_points, n_dof):
    """``(J_C, J_C_dot)`` of the loop workspace, where a caller writes given kinematics."""
    lw = carve_loop(wk, n_points, n_dof)
    return lw.J_C, lw.J_C_dot


@jit_inline
def velocity_scale(qd, vmax):
    """The factor that brings the joint velocity ``qd`` inside ``|qd_j| <= vmax_j`` by a
    uniform scaling (the direction is kept, ViSP's ``vpRobot::saturateVelocities``):
    ``1 / max_j (|qd_j| / vmax_j)`` when that maximum exceeds 1, else 1."""
    r = 0.0
    for j in range(qd.shape[0]):
        a = abs(qd[j]) / vmax[j]
        if a > r:
            r = a
    return 1.0 / r if r > 1.0 else 1.0


@jit_inline
def scale_into_limits(x, lim):
    """Scale ``x`` in place uniformly into ``|x_j| <= lim_j`` (:func:`velocity_scale`: the
    direction kept); returns the factor (1: inside). The velocity command and the
    acceleration of the loop both go through it."""
    k = velocity_scale(x, lim)
    if k < 1.0:
        for j in range(x.shape[0]):
            x[j] = x[j] * k
    return k


@jit_inline
def qp_bounds_into(q, v, q_lo, q_hi, vmax, amax, margin, dt, t_cmd, lo, up):
    """The box ``lo <= q_ddot <= up`` of the QP of ``control.limits = "qp"``
    (:mod:`vsasfm.control.qp`, where the bounds are derived) at the configuration ``q`` and
    the velocity command ``v``: acceleration ``|a| <= amax``, velocity ``|v + dt a| <=
    vmax``, braking ``v + dt a <= sqrt(amax d_hi)``, ``>= -sqrt(amax d_lo)`` (``d``: the
    distance to the limits moved inwards by ``margin`` x the range; without an acceleration
    limit, ``d / t_cmd``). Infinite limits give ``-+QP_BIG``. An empty box (the state past
    a braking curve) becomes the acceleration limit that brakes."""
    for j in range(v.shape[0]):
        am = amax[j]
        la = -am if math.isfinite(am) else -QP_BIG
        ua = -la
        vm = vmax[j]
        lv = (-vm - v[j]) / dt if math.isfinite(vm) else -QP_BIG
        uv = (vm - v[j]) / dt if math.isfinite(vm) else QP_BIG
        a0 = q_lo[j]
        b0 = q_hi[j]
        if math.isfinite(a0) and math.isfinite(b0):
            w = b0 - a0
            d_hi = b0 - margin * w - q[j]
            d_lo = q[j] - (a0 + margin * w)
            d_hi = d_hi if d_hi > 0.0 else 0.0
            d_lo = d_lo if d_lo > 0.0 else 0.0
            if math.isfinite(am):
                cap_hi = math.sqrt(am * d_hi)
                cap_lo = math.sqrt(am * d_lo)
            else:
                cap_hi = d_hi / t_cmd
                cap_lo = d_lo / t_cmd
            upp = (cap_hi - v[j]) / dt
            lpp = (-cap_lo - v[j]) / dt
        else:
            upp = QP_BIG
            lpp = -QP_BIG
        uu = uv if uv < upp else upp
        ll = lv if lv > lpp else lpp
        hi_ = uu if uu < ua else ua
        lo_ = ll if ll > la else la
        if lo_ > hi_:  # past a braking curve: brake at the acceleration limit
            if uu < la:
                lo_ = la
                hi_ = la
            else:
                lo_ = ua
                hi_ = ua
        lo[j] = lo_
        up[j] = hi_


#: the bound standing for "none" in :func:`qp_bounds_into` (ProxQP takes finite bounds)
QP_BIG = 1e9


@jit
def qp_bounds(q, v, q_lo, q_hi, vmax, amax, margin, dt, t_cmd, lo, up):
    """:func:`qp_bounds_into` for Python callers (:class:`vsasfm.control.qp.LimitQP`)."""
    qp_bounds_into(q, v, q_lo, q_hi, vmax, amax, margin, dt, t_cmd, lo, up)


@jit_inline
def inside_box(a, lo, up):
    """Whether ``lo <= a <= up`` for every component."""
    for j in range(a.shape[0]):
        if not (a[j] >= lo[j] and a[j] <= up[j]):
            return False
    return True


@jit
def loop_reset_core(t, sm, q, qd0, JC, cst, xs):
    """:meth:`ServoLoop.reset`: ``s_hat = s_bar = s(0)`` (so ``xi(0) = 0``),
    ``chi_hat = chi_hat0``, the initial phase, ``q_dot_cmd = q_dot(0)``, ``u = J_C q_dot(0)``.
    """
    N = sm.shape[0]
    n = qd0.shape[0]
    st = carve_state(xs, N, n)
    chi_hat0 = constants_views(cst, N).chi_hat0
    for i in range(N):
        st.s_hat[i, 0] = sm[i, 0]
        st.s_hat[i, 1] = sm[i, 1]
        st.s_bar[i, 0] = sm[i, 0]
        st.s_bar[i, 1] = sm[i, 1]
        st.chi_hat[i] = chi_hat0[i]
    for j in range(n):
        st.q_dot_cmd[j] = qd0[j]
        st.q_ddot_prev[j] = 0.0
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += JC[i, j] * qd0[j]
        st.u_prev[i] = acc
    st.t_prev[0] = t
    st.phase[0] = (PHASE_CLASSICAL if cst[C_STRATEGY] == STRAT_CLASSICAL
                   else PHASE_NORM_ACTIVE)
    st.started[0] = 1.0
    st.excitation[0] = 0.0


@jit_inline
def integrate_command_into(dt, qd_cmd, qdd_prev, cst, vmax, out):
    """The velocity command at ``t_prev + dt``: ``q_dot_cmd + dt q_ddot_prev`` (explicit
    Euler of the acceleration of (9)/(10)), scaled uniformly into the robot's joint velocity
    limits when it has them (:func:`velocity_scale`, applied to the integrator state itself:
    no wind-up); returns the scale (1: not limited)."""
    n = qd_cmd.shape[0]
    for j in range(n):
        out[j] = qd_cmd[j] + dt * qdd_prev[j] if dt > 0.0 else qd_cmd[j]
    return scale_into_limits(out, vmax) if cst[C_VLIM] != 0.0 else 1.0


@jit
def law_velocity_into(t, qd_meas, cst, xs, out):
    """The joint velocity the law is evaluated on at time ``t``: the integrated command
    (:func:`integrate_command_into`, ``velocity_feedback = "commanded"``) or the measured
    ``q_dot``. ``J_C_dot`` is evaluated along it."""
    n = qd_meas.shape[0]
    N = int(cst[C_NPOINTS])
    st = carve_state(xs, N, n)
    if cst[C_VELFB] == VELFB_MEASURED:
        for j in range(n):
            out[j] = qd_meas[j]
    else:
        integrate_command_into(t - st.t_prev[0], st.q_dot_cmd, st.q_ddot_prev, cst,
                               constants_views(cst, N).vmax, out)


@jit_inline
def estimator_propagate_into(dt, s_hat, chi_hat, s_bar, u, op, h_mode, integ, s_hat1, chi_hat1,
                             s_bar1):
    """The depth estimator between two instants ``dt`` apart, the twist ``u`` held: the
    observer (2) on the predicted features ``s_bar``, then the predictor
    ``s_bar1 = s_bar + dt L_s(s_bar, chi_hat1) u`` (see :mod:`vsasfm.loop` for why).
    In-place use (outputs aliasing inputs) is allowed."""
    observer_step_into(s_hat, chi_hat, s_bar, u, dt, op, h_mode, integ, s_hat1, chi_hat1)
    predict_features_into(s_bar, chi_hat1, u, dt, s_bar1)


@jit_inline
def measurement_into(sm, delay, chi_hat, u, s_bar):
    """A measurement ``sm`` captured ``delay`` s ago resets the predictor: ``s_bar = sm``,
    first moved forward over its age with ``L_s(sm, chi_hat) u`` when ``delay > 0``."""
    if delay > 0.0:
        predict_features_into(sm, chi_hat, u, delay, s_bar)
    else:
        for i in range(sm.shape[0]):
            s_bar[i, 0] = sm[i, 0]
            s_bar[i, 1] = sm[i, 1]


@jit_inline
def loop_tick_core(t, have, sm, delay, q, qd_meas, chi_true, given, cst, cv, st, lw):
    """One tick of :class:`vsasfm.loop.ServoLoop` ([P] Sec. III-IV); returns a ``LS_*`` code.

    1. observer (2) and feature predictor from the previous tick to ``t`` with the previous
       twist; explicit Euler of the velocity command ``q_dot_cmd += dt q_ddot_prev``;
    2. a measurement ``sm`` (``have``) resets the predictor; one captured ``delay`` s ago is
       first moved forward over its age with ``L_s(s, chi_hat) u`` (latency compensation);
    3. the controller on ``(s_bar, chi, q_dot_law)``: ``chi`` from the observer, the true
       ``chi_true`` or ``chi*`` (``cst[C_DEPTH]``), with the joint-limit avoidance on ``q``;
    4. the joint acceleration limits (``cst[C_ALIM]``): ``q_ddot`` scaled uniformly into
       them (:func:`velocity_scale`), the scale in ``diag[D_ASCALE]``.

    ``J_C(q)`` and ``J_C_dot(q, q_dot_law)`` are computed from the packed robot, or, with
    ``given``, read from the loop workspace where the caller wrote them (kinematics from
    another library or a Python robot). The new state is built in temporaries and committed
    only when the tick is accepted (code ``LS_OK``), so a rejected tick changes nothing.
    ``cv``, ``st``, ``lw``: the named views of :func:`constants_views`,
    :func:`~vsasfm.core.layout.carve_state` and :func:`~vsasfm.core.layout.carve_loop`,
    carved once by the caller.
    """
    N = sm.shape[0]
    n = qd_meas.shape[0]
    g = cv.g
    op = cv.op
    rp = cv.rp
    s_star = cv.s_star
    chi_star = cv.chi_star
    vmax = cv.vmax
    s_hat = st.s_hat
    chi_hat = st.chi_hat
    s_bar = st.s_bar
    qd_cmd = st.q_dot_cmd
    qdd_prev = st.q_ddot_prev
    u_prev = st.u_prev
    s_hat1 = lw.s_hat1
    chi_hat1 = lw.chi_hat1
    s_bar1 = lw.s_bar1
    qd_cmd1 = lw.q_dot_cmd1
    qd_law = lw.q_dot_law
    u_now = lw.u_now
    JC = lw.J_C
    JCd = lw.J_C_dot
    qdd = lw.q_ddot
    diag = lw.diag
    for j in range(n):
        if not math.isfinite(qd_meas[j]):
            return LS_NONFINITE_QDOT
    for j in range(q.shape[0]):
        if not math.isfinite(q[j]):
            return LS_NONFINITE_Q
    dt = t - st.t_prev[0]
    if not (dt >= 0.0 and math.isfinite(t)):
        return LS_BAD_TIME
    for i in range(N):
        s_hat1[i, 0] = s_hat[i, 0]
        s_hat1[i, 1] = s_hat[i, 1]
        chi_hat1[i] = chi_hat[i]
        s_bar1[i, 0] = s_bar[i, 0]
        s_bar1[i, 1] = s_bar[i, 1]
    if dt > 0.0:
        estimator_propagate_into(dt, s_hat, chi_hat, s_bar, u_prev, op, int(cst[C_HMODE]),
                                 int(cst[C_INTEG]), s_hat1, chi_hat1, s_bar1)
    vscale = integrate_command_into(dt, qd_cmd, qdd_prev, cst, vmax, qd_cmd1)
    if not given:
        camera_jacobian_into(q, rp, lw.kin, JC)
    for i in range(6):
        acc = 0.0
        for j in range(n):
            acc += JC[i, j] * qd_meas[j]
        u_now[i] = acc
    if have:
        measurement_into(sm, delay, chi_hat1, u_now, s_bar1)
    depth = int(cst[C_DEPTH])
    if depth == DEPTH_OBSERVER:
        chi_ctrl = chi_hat1
    elif depth == DEPTH_TRUE:
        chi_ctrl = chi_true
    else:
        chi_ctrl = chi_star
    for j in range(n):
        qd_law[j] = qd_cmd1[j] if cst[C_VELFB] == VELFB_COMMANDED else qd_meas[j]
    for i in range(N):
        if not (math.isfinite(s_bar1[i, 0]) and math.isfinite(s_bar1[i, 1])):
            return LS_NONFINITE_S
    for i in range(N):
        if not math.isfinite(chi_ctrl[i]):
            return LS_NONFINITE_CHI
        if not chi_ctrl[i] > 0.0:
            return LS_NONPOSITIVE_CHI
    for j in range(n):
        if not math.isfinite(qd_law[j]):
            return LS_NONFINITE_QDOT
    if not given:
        camera_jacobian_dot_into(q, qd_law, rp, lw.kin, JCd)
    lims = cv.lims
    amax = lims[0]
    jl = cv.jl
    excite = st.excitation[0]
    if dt > 0.0:  # the excitation the observer received since the previous tick
        excite += dt * excitation_clock(excitation_rate(s_bar, u_prev, op[O_ALPHA]), excite, g)
    ph = controller_core(s_bar1, chi_ctrl, qd_law, s_star, int(st.phase[0]),
                         int(cst[C_STRATEGY]), cst[C_SKIP2] != 0.0, g, JC, JCd,
                         rp[R_KIND] == ROBOT_FREE, lw.ctrl, qdd,
                         diag, q, jl, lims, excite)
    for j in range(n):
        if not math.isfinite(qdd[j]):
            return LS_NONFINITE_QDD
    diag[D_VSCALE] = vscale
    # the joint acceleration limits: the same uniform scaling as the velocity's (the
    # direction of q_ddot kept), on the acceleration that the next tick integrates
    ascale = scale_into_limits(qdd, amax) if cst[C_ALIM] != 0.0 else 1.0
    diag[D_ASCALE] = ascale
    # commit
    for i in range(N):
        s_hat[i, 0] = s_hat1[i, 0]
        s_hat[i, 1] = s_hat1[i, 1]
        chi_hat[i] = chi_hat1[i]
        s_bar[i, 0] = s_bar1[i, 0]
        s_bar[i, 1] = s_bar1[i, 1]
    for j in range(n):
        qd_cmd[j] = qd_cmd1[j]
        qdd_prev[j] = qdd[j]
    for i in range(6):
        u_prev[i] = u_now[i]
    st.t_prev[0] = t
    st.phase[0] = ph
    st.excitation[0] = excite
    return LS_OK


@jit
def loop_tick(t, have, sm, delay, q, qd_meas, chi_true, given, cst, xs, wk, out):
    """:func:`loop_tick_core` on flat arrays, for :meth:`ServoLoop.tick`; on ``LS_OK`` the
    output vector ``out`` receives ``q_ddot, q_dot_cmd, chi_hat, s_bar, diag``."""
    N = sm.shape[0]
    n = qd_meas.shape[0]
    lw = carve_loop(wk, N, n)
    code = loop_tick_core(t, have, sm, delay, q, qd_meas, chi_true, given, cst,
                          constants_views(cst, N), carve_state(xs, N, n), lw)
    if code != LS_OK:
        return code
    ov = carve_output(out, N, n)
    for j in range(n):
        ov.q_ddot[j] = lw.q_ddot[j]
        ov.q_dot_cmd[j] = lw.q_dot_cmd1[j]
    for i in range(N):
        ov.chi_hat[i] = lw.chi_hat1[i]
        ov.s_bar[i, 0] = lw.s_bar1[i, 0]
        ov.s_bar[i, 1] = lw.s_bar1[i, 1]
    for k in range(D_SIZE):
        ov.diag[k] = lw.diag[k]
    return code


@jit
def estimator_step(t, have, sm, delay, u, op, h_mode, integ, predict, xs):
    """One update of the standalone depth estimator (:class:`vsasfm.estimation.DepthEstimator`):
    :func:`estimator_propagate_into` from the previous call with the previous twist, then the
    measurement, exactly as :func:`loop_tick_core` does; ``u`` is the camera twist from ``t``
    on. Without ``predict`` the features are held between frames (the observer alone).
    ``xs``: the loop state of :func:`carve_state` with no joints (``n = 0``).
    Returns ``LS_OK``, or ``LS_BAD_TIME`` / ``LS_NONFINITE_S`` (state unchanged)."""
    N = sm.shape[0]
    st = carve_state(xs, N, 0)
    s_hat = st.s_hat
    chi_hat = st.chi_hat
    s_bar = st.s_bar
    u_prev = st.u_prev
    dt = t - st.t_prev[0]
    if not (dt >= 0.0 and math.isfinite(t)):
        return LS_BAD_TIME
    for i in range(6):
        if not math.isfinite(u[i]):
            return LS_NONFINITE_QDOT
    if have:
        for i in range(N):
            if not (math.isfinite(sm[i, 0]) and math.isfinite(sm[i, 1])):
                return LS_NONFINITE_S
    if dt > 0.0:
        if predict:
            estimator_propagate_into(dt, s_hat, chi_hat, s_bar, u_prev, op, h_mode, integ,
                                     s_hat, chi_hat, s_bar)
        else:
            observer_step_into(s_hat, chi_hat, s_bar, u_prev, dt, op, h_mode, integ, s_hat,
                               chi_hat)
    if have:
        measurement_into(sm, delay, chi_hat, u, s_bar)
    for i in range(6):
        u_prev[i] = u[i]
    st.t_prev[0] = t
    return LS_OK
