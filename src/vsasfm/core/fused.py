"""The fused multi-rate simulation (kinematic plant): the trace row written by both engines,
the exact measurement and :func:`run_ticks`, the whole run in one compiled loop."""

from __future__ import annotations

import math

from .boxqp import limit_qp_into
from .kinematics import camera_jacobian_call, camera_pose_into, integrate_into, outside_limits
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
    D_VSCALE,
    END_BEHIND,
    END_COMPLETED,
    END_CONVERGED,
    END_JOINT_LIMIT,
    END_NONE,
    END_NONFINITE_CHI,
    END_NONFINITE_Q,
    END_NONFINITE_QDD,
    END_NONFINITE_QDOT,
    END_NONFINITE_S,
    END_OUT_OF_IMAGE,
    END_VELOCITY_LIMIT,
    FC_DT,
    FC_HLIM,
    FC_K1,
    FC_MARGIN,
    FC_PX,
    FC_PY,
    FC_QPMARGIN,
    FC_STOPNU,
    FC_TCMD,
    FC_U0,
    FC_V0,
    FC_WLIM,
    FC_ZMIN,
    IC_CMD_EVERY,
    IC_HZ,
    IC_LAT,
    IC_LENS,
    IC_LENS_MEAS,
    IC_MODE,
    IC_NOISE,
    IC_NTICKS,
    IC_QP,
    IC_VSTRICT,
    LENS_MEAS_NONE,
    LENS_MEAS_UNDISTORTED,
    LENS_SIZE,
    LS_NONFINITE_Q,
    LS_NONFINITE_QDD,
    LS_NONFINITE_QDOT,
    LS_NONFINITE_S,
    LS_OK,
    MODE_IDEAL,
    PHASE_CLASSICAL,
    R_KIND,
    ROBOT_FREE,
    SI_NEXT_DELIVER,
    SI_NEXT_FRAME,
    SI_QP,
    carve_sim,
    carve_state,
    jit,
    jit_inline,
    trace_row_offsets,
)
from .lens import lens_measure, lens_outside_image
from .point import outside_image, project_into
from .tick import (
    constants_views,
    loop_reset_core,
    loop_tick_core,
    qp_bounds_into,
)


@jit_inline
def trace_row_into(row, t, s, s_star, chi, chi_hat, diag, wMc, q, qd, last_meas):
    """One row of the trace (the layout :data:`~vsasfm.core.layout.TRACE_ROW`, whose
    fields name the columns of ``vsasfm.sim.types.trace_columns``), written by both engines;
    returns ``nu = |s - s*|`` of the true features ``s``."""
    N = s.shape[0]
    n = qd.shape[0]
    nq = q.shape[0]
    o = trace_row_offsets(N, n)
    ee = 0.0
    zz = 0.0
    for i in range(N):
        ex = s[i, 0] - s_star[i, 0]
        ey = s[i, 1] - s_star[i, 1]
        ee += ex * ex + ey * ey
        zi = chi[i] - chi_hat[i]
        zz += zi * zi
    nu = math.sqrt(ee)
    row[o.t] = t
    row[o.nu] = nu
    row[o.nu_meas] = diag[D_NU]
    row[o.nu_dot] = diag[D_NU_DOT]
    row[o.z_norm] = math.sqrt(zz)
    row[o.phase] = diag[D_PHASE]
    row[o.lam] = diag[D_LAM]
    row[o.delta_sq] = diag[D_DELTA_SQ]
    row[o.sigma2] = diag[D_SIGMA2]
    for c in range(3):
        row[o.p + c] = wMc[c, 3]
        row[o.a + c] = wMc[c, 2]
    if nq == n:
        for j in range(n):
            row[o.q + j] = q[j]
    else:  # the free camera: its position, then zeros
        for j in range(n):
            row[o.q + j] = q[j] if j < 3 else 0.0
    for j in range(n):
        row[o.qd + j] = qd[j]
    for i in range(N):
        row[o.x + 2 * i] = s[i, 0]
        row[o.x + 2 * i + 1] = s[i, 1]
        row[o.xm + 2 * i] = last_meas[i, 0]
        row[o.xm + 2 * i + 1] = last_meas[i, 1]
        row[o.chi + i] = chi[i]
        row[o.chi_hat + i] = chi_hat[i]
    row[o.sing_rho] = diag[D_RHO]
    row[o.sing_mu] = diag[D_MU]
    row[o.handover] = diag[D_HANDOVER]
    row[o.vel_scale] = diag[D_VSCALE]
    row[o.acc_scale] = diag[D_ASCALE]
    row[o.jl_weight] = diag[D_JLW]
    row[o.excitation] = diag[D_EXCITE]
    row[o.gather] = diag[D_GATHER]
    return nu


@jit
def trace_row(row, t, s, s_star, chi, chi_hat, diag, wMc, q, qd, last_meas):
    """:func:`trace_row_into` for the stepped engine (a Python-called entry point)."""
    return trace_row_into(row, t, s, s_star, chi, chi_hat, diag, wMc, q, qd, last_meas)


@jit
def fused_given_views(wk, n_points, n_dof, nq):
    """``(wMc (4x4), J_C, J_C_dot (6 x n))``: where the caller of :func:`run_ticks` with
    ``given`` writes the kinematics of the current tick (views of the workspace)."""
    sw = carve_sim(wk, n_points, n_dof, nq)
    return sw.wMc, sw.loop.J_C, sw.loop.J_C_dot


@jit_inline
def exact_measurement_into(s, lens_meas, dc, undist, meas):
    """The measurement of the exact features ``s`` (ideal sensing, and the first tick of a
    run with latency): ``s`` itself, or ``s`` through the lens
    (:func:`~vsasfm.core.lens.lens_measure`, no noise) when the measurements go through one."""
    if lens_meas != LENS_MEAS_NONE:
        lens_measure(s, s, False, dc, undist, meas)
    else:
        for i in range(s.shape[0]):
            meas[i, 0] = s[i, 0]
            meas[i, 1] = s[i, 1]


@jit
def run_ticks(k0, k1, ic, fc, cst, points_w, cap_ticks, noise, fb, q, qd_app, xs, last_meas,
              st_i, wk, buf, given, q_lo, q_hi):
    """Ticks ``k0 <= k < k1`` of the multi-rate simulation (kinematic plant, ideal or camera
    sensing); the stepped engine (:mod:`vsasfm.sim.engines.stepped`) runs the
    same schedule in Python.

    Per tick: camera pose and exact projections, the behind-camera and out-of-image checks,
    sensing (camera frames at ``cap_ticks``, offsets ``noise`` drawn beforehand, delivered
    ``ic[IC_LAT]`` ticks later), the :class:`vsasfm.loop.ServoLoop` tick
    (:func:`loop_tick_core`), the 100 Hz zero-order hold of the command, the trace row
    ``buf[k]``, the end checks, the plant step and the joint-limit check.

    ``given``: the robot's kinematics are not compiled; the caller runs one tick per call
    and writes the camera pose ``wMc(q)`` and ``J_C(q)``, ``J_C_dot(q, q_dot_law)`` into
    the workspace first (:func:`fused_given_views`: ``SimWork.wMc``, ``LoopWork.J_C``,
    ``LoopWork.J_C_dot``). Joint limits: ``q_lo <= q <= q_hi``
    (``-inf``/``inf`` for none); joint-space robots integrate ``q + q_dot dt``.

    The evolving state (``q`` ... ``st_i``) is updated in place, so a run may be split into
    calls. Returns ``(k_end, code)``: ``code == END_NONE`` when ``k1`` was reached, else an
    ``END_*`` code with ``k_end`` the number of valid rows of ``buf``.
    """
    N = points_w.shape[0]
    n = qd_app.shape[0]
    nq = q.shape[0]
    cv = constants_views(cst, N)
    rp = cv.rp
    s_star = cv.s_star
    is_free = rp[R_KIND] == ROBOT_FREE
    cmd_every = ic[IC_CMD_EVERY]
    hz = ic[IC_HZ]
    n_ticks = ic[IC_NTICKS]
    lat = ic[IC_LAT]
    mode = ic[IC_MODE]
    has_noise = ic[IC_NOISE] != 0
    vstrict = ic[IC_VSTRICT] != 0
    F = cap_ticks.shape[0]
    zmin = fc[FC_ZMIN]
    margin = fc[FC_MARGIN]
    wlim = fc[FC_WLIM]
    hlim = fc[FC_HLIM]
    u0 = fc[FC_U0]
    v0 = fc[FC_V0]
    px = fc[FC_PX]
    py = fc[FC_PY]
    stop_nu = fc[FC_STOPNU]
    dt = fc[FC_DT]
    lens = ic[IC_LENS] != 0
    lens_meas = ic[IC_LENS_MEAS]
    dc = fc[FC_K1:FC_K1 + LENS_SIZE]
    undist = lens_meas == LENS_MEAS_UNDISTORTED
    sw = carve_sim(wk, N, n, nq)
    lw = sw.loop
    JC = lw.J_C
    diag = lw.diag
    wMc = sw.wMc
    M44 = sw.pose
    P = sw.P
    chi = sw.chi
    s = sw.s
    meas = sw.meas
    zeros_n = sw.zeros_n
    q_new = sw.q_new
    qp_lo = sw.qp_lo
    qp_up = sw.qp_up
    qp_on = ic[IC_QP] != 0
    lims = cv.lims
    for j in range(n):
        zeros_n[j] = 0.0
    st = carve_state(xs, N, n)
    chi_hat = st.chi_hat
    qd_cmd = st.q_dot_cmd
    qdd_prev = st.q_ddot_prev
    for k in range(k0, k1):
        t = k / hz
        # ---- true features (Scene.features) and the image checks
        if not given:
            camera_pose_into(q, rp, M44, wMc)
        if project_into(points_w, wMc, P, s, chi) <= zmin:
            return k, END_BEHIND
        for i in range(N):
            if lens:
                if lens_outside_image(s[i, 0], s[i, 1], dc, u0, v0, px, py, margin, wlim,
                                      hlim):
                    return k, END_OUT_OF_IMAGE
            elif outside_image(s[i, 0], s[i, 1], u0, v0, px, py, margin, wlim, hlim):
                return k, END_OUT_OF_IMAGE
        # ---- sensing
        have = False
        delay = 0.0
        got = -1
        if mode == MODE_IDEAL:
            exact_measurement_into(s, lens_meas, dc, undist, meas)
            have = True
        else:
            nf = st_i[SI_NEXT_FRAME]
            while nf < F and cap_ticks[nf] <= k:
                if lens_meas != LENS_MEAS_NONE:
                    lens_measure(s, noise[nf], has_noise, dc, undist, fb[nf])
                    nf += 1
                    continue
                for i in range(N):
                    if has_noise:
                        fb[nf, i, 0] = s[i, 0] + noise[nf, i, 0]
                        fb[nf, i, 1] = s[i, 1] + noise[nf, i, 1]
                    else:
                        fb[nf, i, 0] = s[i, 0]
                        fb[nf, i, 1] = s[i, 1]
                nf += 1
            st_i[SI_NEXT_FRAME] = nf
            nd = st_i[SI_NEXT_DELIVER]
            while nd < nf and cap_ticks[nd] + lat <= k:
                got = nd
                nd += 1
            st_i[SI_NEXT_DELIVER] = nd
            if got >= 0:
                for i in range(N):
                    meas[i, 0] = fb[got, i, 0]
                    meas[i, 1] = fb[got, i, 1]
                have = True
                delay = lat / hz
        if k == 0 and not have:
            # the run starts once the first frame is available: with latency, the loop is
            # initialized on the exact features of the first capture
            exact_measurement_into(s, lens_meas, dc, undist, meas)
            have = True
            delay = 0.0
        # ---- ServoLoop.tick
        if st.started[0] == 0.0:
            if not given:
                camera_jacobian_call(q, rp, lw.kin, JC)
            loop_reset_core(t, meas, q, zeros_n, JC, cst, xs)
        code = loop_tick_core(t, have, meas, delay, q, qd_app, chi, given, cst, cv, st, lw)
        if code != LS_OK:
            if code == LS_NONFINITE_S:
                return k, END_NONFINITE_S
            if code == LS_NONFINITE_QDD:
                return k, END_NONFINITE_QDD
            if code == LS_NONFINITE_QDOT:
                return k, END_NONFINITE_QDOT
            if code == LS_NONFINITE_Q:
                return k, END_NONFINITE_Q
            return k, END_NONFINITE_CHI
        if vstrict and diag[D_VSCALE] < 1.0:
            return k, END_VELOCITY_LIMIT  # strict limits: the command would exceed them
        if have:
            for i in range(N):
                last_meas[i, 0] = meas[i, 0]
                last_meas[i, 1] = meas[i, 1]
        if k % cmd_every == 0:
            for j in range(n):
                qd_app[j] = qd_cmd[j]
        # ---- trace row (vsasfm.sim.types.trace_columns)
        nu = trace_row_into(buf[k], t, s, s_star, chi, chi_hat, diag, wMc, q, qd_app,
                            last_meas)
        if stop_nu > 0.0 and nu < stop_nu and k > 0:
            return k + 1, END_CONVERGED
        if k == n_ticks:
            return k + 1, END_COMPLETED
        # ---- plant step (KinematicPlant) and limits
        integrate_into(q, qd_app, dt, rp, q_new)
        for j in range(nq):
            q[j] = q_new[j]
        for j in range(nq):
            if not math.isfinite(q[j]):
                return k + 1, END_NONFINITE_Q
        if not is_free and outside_limits(q, q_lo, q_hi):
            return k + 1, END_JOINT_LIMIT
        if qp_on:
            # control.limits = "qp": the acceleration the next tick integrates kept inside
            # the QP's box, compiled (vsasfm.core.boxqp; st_i[SI_QP] counts those ticks)
            qp_bounds_into(q, qd_cmd, lims[1], lims[2], cv.vmax, lims[0], fc[FC_QPMARGIN], dt,
                           fc[FC_TCMD], qp_lo, qp_up)
            if limit_qp_into(qdd_prev, diag[D_PHASE] == PHASE_CLASSICAL, lw.ctrl.J, qp_lo,
                             qp_up, sw.qp_ws):
                st_i[SI_QP] += 1
    return k1, END_NONE
