"""The compiled run of a primitive target (:mod:`.primitive`): the scene (the exact
features of a sphere, a cylinder or points under the spherical projection seen from a
camera pose, and their image extents for the border test), :func:`run_segment` (the
schedule of the fused engine's :func:`vsasfm.core.fused.run_ticks` on the primitive's
loop) and its trace row."""

from __future__ import annotations

import math

from numba import njit

from . import kernels as K
from .boxqp import limit_qp_into
from .layout import D_SIZE, Layout, declare, trace_row_offsets, trace_row_size  # noqa: F401
from .primitive import (
    KIND_SPHERE,
    KIND_SPOINT,
    OBSERVER_WORK,
    carve_observer_work,  # noqa: F401 - the nested layout's compiled forms (RUN_WORK.obs)
    controller_core,
    excitation_rate_blocks,
    observer_step_into,
    observer_work_size,  # noqa: F401
    predict_into,
    task_vec_into,
)

_jit = njit(cache=True, error_model="numpy", nogil=True)
_jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

#: the loop's state on a primitive, updated in place by :func:`run_segment`
LOOP_STATE = declare(Layout("PrimLoopState", "N mb n", [
    ("s_hat", "N, mb", "the observer's features"),
    ("chi_hat", "N", "the observer's unknowns"),
    ("s_bar", "N, mb", "the predicted features"),
    ("q_dot_cmd", "n", "velocity command"),
    ("q_ddot_prev", "n", "previous joint acceleration"),
    ("u_prev", "6", "previous camera twist"),
    ("last", "N, mb", "the last measurement"),
], "loop_state_size", "carve_loop_state"), globals())

#: the temporaries of :func:`run_segment` (``nq`` joint positions)
RUN_WORK = declare(Layout("PrimRunWork", "N mb n nq", [
    ("wMc", "4, 4", "camera pose"),
    ("pose", "4, 4", "pose scratch"),
    ("kin", "6, 6", "kinematics scratch"),
    ("J_C", "6, n", "camera Jacobian"),
    ("J_C_dot", "6, n", "its derivative"),
    ("s", "N, mb", "the exact features"),
    ("chi", "N", "the exact unknowns"),
    ("img", "N, 4", "each block's image point and half extents"),
    ("q_ddot", "n", "the tick's joint acceleration"),
    ("diag", "D_SIZE", "diagnostics (D_*)"),
    ("q_dot_cmd1", "n", "new velocity command"),
    ("q_dot_law", "n", "joint velocity the law is evaluated on"),
    ("u_now", "6", "camera twist J_C q_dot"),
    ("obs", OBSERVER_WORK, "the observer's scratch", "mb"),
    ("q_new", "nq", "next configuration"),
    ("img_meas", "N, 2", "the last measurement's image points"),
    ("qp_lo", "n", "the QP's lower bounds"),
    ("qp_up", "n", "the QP's upper bounds"),
    # vsasfm.core.boxqp.limit_qp_workspace_size(n), as in vsasfm.core.layout.SIM_WORK
    ("qp_ws", "2 * n * n + 6 * n", "the QP's workspace"),
], "run_work_size", "carve_run_work"), globals())

#: end codes of :func:`run_segment` (beside ``kernels.END_*``): the camera inside the
#: primitive (or a point behind it) reuses ``END_BEHIND``
END_SEGMENT = -1  # the segment reached its last tick (not an end of the run)


# ----------------------------------------------------------------------------- geometry
@_jit_inline
def _to_camera(wMc, X, Y, W):
    """Camera-frame coordinates ``cRw^T (X_w - t)`` of a world point."""
    dx = X - wMc[0, 3]
    dy = Y - wMc[1, 3]
    dz = W - wMc[2, 3]
    return (wMc[0, 0] * dx + wMc[1, 0] * dy + wMc[2, 0] * dz,
            wMc[0, 1] * dx + wMc[1, 1] * dy + wMc[2, 1] * dz,
            wMc[0, 2] * dx + wMc[1, 2] * dy + wMc[2, 2] * dz)


@_jit_inline
def _to_camera_dir(wMc, X, Y, W):
    return (wMc[0, 0] * X + wMc[1, 0] * Y + wMc[2, 0] * W,
            wMc[0, 1] * X + wMc[1, 1] * Y + wMc[2, 1] * W,
            wMc[0, 2] * X + wMc[1, 2] * Y + wMc[2, 2] * W)


@_jit
def true_features_into(kind, geo, wMc, s, chi, img):
    """The exact features ``s`` (N, m_b), unknowns ``chi`` (N,) and image extents of the
    primitive ``geo`` (world frame) seen from ``wMc``; returns 0, or 1 when the camera is
    inside the primitive or it is not in front of the image plane (no image).

    ``geo``: sphere ``(centre (3), R)``; spherical points ``(X_i (3) ...)``; cylinder
    ``(point on the axis (3), unit direction (3), R, half length)``. ``img`` (N, 4)
    receives per block an image point ``(x, y)`` (normalized; the ellipse's centre, the
    point, the projection of the axis' middle) and its half extents ``(hx, hy)`` (the
    ellipse's bounding box; 0 for a point and the cylinder), which the image-border test
    reads.
    """
    N = s.shape[0]
    if kind == KIND_SPHERE:
        R = geo[3]
        X, Y, Z = _to_camera(wMc, geo[0], geo[1], geo[2])
        if not Z > R:
            return 1
        s[0, 0] = X / R
        s[0, 1] = Y / R
        s[0, 2] = Z / R
        chi[0] = 1.0 / R
        xc, yc, n20, _n11, n02 = ellipse_of(s[0])
        img[0, 0] = xc
        img[0, 1] = yc
        img[0, 2] = 2.0 * math.sqrt(n20)
        img[0, 3] = 2.0 * math.sqrt(n02)
        return 0
    if kind == KIND_SPOINT:
        for i in range(N):
            X, Y, Z = _to_camera(wMc, geo[3 * i], geo[3 * i + 1], geo[3 * i + 2])
            if not Z > 1e-3:
                return 1
            d = math.sqrt(X * X + Y * Y + Z * Z)
            s[i, 0] = X / d
            s[i, 1] = Y / d
            s[i, 2] = Z / d
            chi[i] = 1.0 / d
            img[i, 0] = X / Z
            img[i, 1] = Y / Z
            img[i, 2] = 0.0
            img[i, 3] = 0.0
        return 0
    R = geo[6]
    Ax, Ay, Az = _to_camera(wMc, geo[0], geo[1], geo[2])
    ax, ay, az = _to_camera_dir(wMc, geo[3], geo[4], geo[5])
    aA = ax * Ax + ay * Ay + az * Az
    px = Ax - aA * ax
    py = Ay - aA * ay
    pz = Az - aA * az
    d = math.sqrt(px * px + py * py + pz * pz)
    if not (d > R and Az > 1e-3):
        return 1
    s[0, 0] = px / R
    s[0, 1] = py / R
    s[0, 2] = pz / R
    s[0, 3] = ax
    s[0, 4] = ay
    s[0, 5] = az
    chi[0] = 1.0 / R
    img[0, 0] = Ax / Az
    img[0, 1] = Ay / Az
    img[0, 2] = 0.0
    img[0, 3] = 0.0
    return 0


@_jit_inline
def ellipse_of(s):
    """The planar image of the sphere ``s = P0 / R`` (requires ``s_z > 1``): its centre
    ``(x_c, y_c)`` and normalized centred moments ``n20, n11, n02`` (``mu_ij / area``).

    The tangent cone: ``p = (x, y, 1)`` sees the sphere iff ``(p . s)^2 >= |p|^2 (|s|^2 - 1)``,
    the conic ``p^T Q p >= 0``, ``Q = s s^T - k I``, ``k = |s|^2 - 1``. With ``A = S S^T - k I_2``
    (``S = (s_x, s_y)``, negative definite when ``s_z > 1``), ``b = s_z S``, ``c = s_z^2 - k``:
    centre ``x_c = -A^-1 b``, the ellipse ``(x - x_c)^T M (x - x_c) <= 1`` with ``M = -A /
    kappa``, ``kappa = c - x_c^T A x_c``, and the moments ``N = M^-1 / 4``.
    """
    sx = s[0]
    sy = s[1]
    sz = s[2]
    k = sx * sx + sy * sy + sz * sz - 1.0
    a11 = sx * sx - k
    a12 = sx * sy
    a22 = sy * sy - k
    det = a11 * a22 - a12 * a12
    bx = sz * sx
    by = sz * sy
    xc = -(a22 * bx - a12 * by) / det
    yc = -(-a12 * bx + a11 * by) / det
    kappa = sz * sz - k - (a11 * xc * xc + 2.0 * a12 * xc * yc + a22 * yc * yc)
    # N = M^-1 / 4 = -kappa A^-1 / 4
    f = -kappa / (4.0 * det)
    return xc, yc, f * a22, -f * a12, f * a11


@_jit_inline
def outside_image_blocks(img, u0, v0, px, py, margin, wlim, hlim):
    """Whether some block's image (its point, or the ellipse's bounding box) leaves the
    image (:func:`vsasfm.core.kernels.outside_image` on its extreme pixels)."""
    for i in range(img.shape[0]):
        x = img[i, 0]
        y = img[i, 1]
        hx = img[i, 2]
        hy = img[i, 3]
        if (K.outside_image(x - hx, y - hy, u0, v0, px, py, margin, wlim, hlim)
                or K.outside_image(x + hx, y + hy, u0, v0, px, py, margin, wlim, hlim)):
            return True
    return False


# ----------------------------------------------------------------------------- the run
#: integer parameters ``ip`` of :func:`run_segment`
#: (``P_QP``: ``control.limits = "qp"``)
(P_KIND, P_STRATEGY, P_SKIP2, P_HMODE, P_INTEG, P_DEPTH, P_VELFB, P_VLIM, P_ALIM, P_CMD_EVERY,
 P_NTICKS, P_IDEAL, P_QP, P_SIZE) = range(14)
#: float parameters ``fp`` (``FP_QPMARGIN``: ``control.qp_margin``; ``FP_TCMD``: the
#: command period, s)
(FP_DT, FP_U0, FP_V0, FP_PX, FP_PY, FP_MARGIN, FP_WLIM, FP_HLIM, FP_STOPNU, FP_QPMARGIN,
 FP_TCMD, FP_SIZE) = range(12)
#: the slots of the scalar state ``sc`` of :func:`run_segment`
SC_TPREV, SC_PHASE, SC_STARTED, SC_EXCITE, SC_QP, SC_SIZE = range(6)


@_jit
def run_segment(k0, k1, have0, meas, delay0, ip, fp, g, op, rp, geo, s_star, chi_star,
                vmax, amax, jl, lims, q_lo, q_hi, q, qd_app, st, sc, ws, tw, buf):
    """Ticks ``k0 <= k < k1`` of a primitive's run (kinematic plant; the schedule of
    :func:`vsasfm.core.kernels.run_ticks`): the camera pose and the exact features, the
    fault checks, the measurement (ideal sensing: the exact features every tick; otherwise
    ``meas`` at the first tick when ``have0``, captured ``delay0`` s earlier: the caller
    delivers frames between segments), the tick of the loop (observer (2) and predictor from
    the previous tick, the command integrated, the controller, the acceleration limits),
    the 100 Hz zero-order hold of the command, the trace row ``buf[k]`` and the plant step.

    With ``control.limits = "qp"`` (``ip[P_QP]``, not on the free camera) the acceleration
    the next tick integrates is kept inside the QP's box after each plant step, as in
    :func:`vsasfm.core.kernels.run_ticks` (:func:`vsasfm.core.kernels.qp_bounds_into`,
    :func:`vsasfm.core.boxqp.limit_qp_into` on the task's ``J``).

    State (updated in place): ``q``, ``qd_app``; ``st`` (:data:`LOOP_STATE`); ``sc``
    (``SC_*``: ``t_prev``, the phase, started, the estimation-aware switch's excitation, the
    ticks the QP was active); ``ws`` (:data:`~vsasfm.core.primitive.CONTROLLER_WORK`) and
    ``tw`` (:data:`RUN_WORK`) are the named views of their buffers. Returns ``(k_end, code)``:
    ``END_SEGMENT`` when ``k1`` was reached, else a ``kernels.END_*`` code.
    """
    kind = ip[P_KIND]
    s_hat = st.s_hat
    chi_hat = st.chi_hat
    s_bar = st.s_bar
    qd_cmd = st.q_dot_cmd
    qdd_prev = st.q_ddot_prev
    u_prev = st.u_prev
    last = st.last
    wMc = tw.wMc
    M44 = tw.pose
    T66 = tw.kin
    JC = tw.J_C
    JCd = tw.J_C_dot
    s = tw.s
    chi = tw.chi
    img = tw.img
    qdd = tw.q_ddot
    diag = tw.diag
    qd1 = tw.q_dot_cmd1
    qlaw = tw.q_dot_law
    unow = tw.u_now
    ow = tw.obs
    qnew = tw.q_new
    imgm = tw.img_meas
    N, mb = s.shape
    n = qd_app.shape[0]
    nq = q.shape[0]
    is_free = rp[K.R_KIND] == K.ROBOT_FREE
    dt = fp[FP_DT]
    for k in range(k0, k1):
        t = k * dt
        K.camera_pose_into(q, rp, M44, wMc)
        if true_features_into(kind, geo, wMc, s, chi, img) != 0:
            return k, K.END_BEHIND
        if outside_image_blocks(img, fp[FP_U0], fp[FP_V0], fp[FP_PX], fp[FP_PY],
                                fp[FP_MARGIN], fp[FP_WLIM], fp[FP_HLIM]):
            return k, K.END_OUT_OF_IMAGE
        have = False
        delay = 0.0
        if ip[P_IDEAL] != 0:
            for i in range(N):
                for c in range(mb):
                    meas[i, c] = s[i, c]
            have = True
        elif k == k0 and have0:
            have = True
            delay = delay0
        K.camera_jacobian_into(q, rp, T66, JC)
        if sc[2] == 0.0:  # reset: s_hat = s_bar = s(0), chi_hat = chi_hat(0)
            for i in range(N):
                for c in range(mb):
                    s_hat[i, c] = meas[i, c]
                    s_bar[i, c] = meas[i, c]
            for j in range(n):
                qd_cmd[j] = qd_app[j]
                qdd_prev[j] = 0.0
            for i in range(6):
                acc = 0.0
                for j in range(n):
                    acc += JC[i, j] * qd_app[j]
                u_prev[i] = acc
            sc[SC_TPREV] = t
            sc[SC_PHASE] = (K.PHASE_CLASSICAL if ip[P_STRATEGY] == K.STRAT_CLASSICAL
                            else K.PHASE_NORM_ACTIVE)
            sc[SC_STARTED] = 1.0
            sc[SC_EXCITE] = 0.0
        dtt = t - sc[SC_TPREV]
        excite = sc[SC_EXCITE]
        # 1. the observer (2) on the predicted features, then the predictor, over dtt
        if dtt > 0.0:
            # the excitation the observer received since the previous tick
            excite += dtt * K.excitation_clock(
                excitation_rate_blocks(kind, s_bar, u_prev, op[K.O_ALPHA], ow.omega), excite, g)
            observer_step_into(kind, s_hat, chi_hat, s_bar, u_prev, dtt, op, ip[P_HMODE],
                               ip[P_INTEG], ow)
            predict_into(kind, s_bar, chi_hat, u_prev, dtt, ow.omega, ow.f_m)
        vscale = _integrate(dtt, qd_cmd, qdd_prev, ip[P_VLIM] != 0, vmax, qd1)
        for i in range(6):
            acc = 0.0
            for j in range(n):
                acc += JC[i, j] * qd_app[j]
            unow[i] = acc
        # 2. a measurement resets the predictor (moved over its age first)
        if have:
            for i in range(N):
                for c in range(mb):
                    s_bar[i, c] = meas[i, c]
            if delay > 0.0:
                predict_into(kind, s_bar, chi_hat, unow, delay, ow.omega, ow.f_m)
            for i in range(N):
                for c in range(mb):
                    last[i, c] = meas[i, c]
        depth = ip[P_DEPTH]
        chi_ctrl = chi_hat if depth == K.DEPTH_OBSERVER else (
            chi if depth == K.DEPTH_TRUE else chi_star)
        for j in range(n):
            qlaw[j] = qd1[j] if ip[P_VELFB] == K.VELFB_COMMANDED else qd_app[j]
        for i in range(N):
            if not math.isfinite(chi_ctrl[i]) or not chi_ctrl[i] > 0.0:
                return k, K.END_NONFINITE_CHI
            for c in range(mb):
                if not math.isfinite(s_bar[i, c]):
                    return k, K.END_NONFINITE_S
        K.camera_jacobian_dot_into(q, qlaw, rp, T66, JCd)
        # 3. the controller
        ph = controller_core(kind, s_bar, chi_ctrl, qlaw, s_star, int(sc[SC_PHASE]),
                             ip[P_STRATEGY], ip[P_SKIP2] != 0, g, JC, JCd, is_free, ws, qdd,
                             diag, q, jl, lims, excite)
        for j in range(n):
            if not math.isfinite(qdd[j]):
                return k, K.END_NONFINITE_QDD
        diag[K.D_VSCALE] = vscale
        diag[K.D_ASCALE] = K.scale_into_limits(qdd, amax) if ip[P_ALIM] != 0 else 1.0
        for j in range(n):
            qd_cmd[j] = qd1[j]
            qdd_prev[j] = qdd[j]
        for i in range(6):
            u_prev[i] = unow[i]
        sc[SC_TPREV] = t
        sc[SC_PHASE] = ph
        sc[SC_EXCITE] = excite
        if k % ip[P_CMD_EVERY] == 0:
            for j in range(n):
                qd_app[j] = qd_cmd[j]
        nu = trace_row_into(buf[k], t, kind, s, s_star, chi, chi_hat, diag, wMc, q, qd_app,
                            last, img, imgm, ws.basis)
        if fp[FP_STOPNU] > 0.0 and nu < fp[FP_STOPNU] and k > 0:
            return k + 1, K.END_CONVERGED
        if k == ip[P_NTICKS]:
            return k + 1, K.END_COMPLETED
        K.integrate_into(q, qd_app, dt, rp, qnew)
        for j in range(nq):
            q[j] = qnew[j]
            if not math.isfinite(q[j]):
                return k + 1, K.END_NONFINITE_Q
        if not is_free and K.outside_limits(q, q_lo, q_hi):
            return k + 1, K.END_JOINT_LIMIT
        if ip[P_QP] != 0 and not is_free:
            # control.limits = "qp": the acceleration the next tick integrates kept inside
            # the QP's box (the fused loop's step, on the primitive's task J)
            K.qp_bounds_into(q, qd_cmd, lims[1], lims[2], vmax, lims[0], fp[FP_QPMARGIN], dt,
                             fp[FP_TCMD], tw.qp_lo, tw.qp_up)
            if limit_qp_into(qdd_prev, diag[K.D_PHASE] == K.PHASE_CLASSICAL, ws.J, tw.qp_lo,
                             tw.qp_up, tw.qp_ws):
                sc[SC_QP] += 1.0
    return k1, END_SEGMENT


@_jit_inline
def _integrate(dt, qd_cmd, qdd_prev, vlim, vmax, out):
    """``q_dot_cmd + dt q_ddot_prev``, scaled into the velocity limits (as
    :func:`vsasfm.core.kernels.integrate_command_into`)."""
    for j in range(qd_cmd.shape[0]):
        out[j] = qd_cmd[j] + dt * qdd_prev[j] if dt > 0.0 else qd_cmd[j]
    return K.scale_into_limits(out, vmax) if vlim else 1.0


@_jit_inline
def image_points_into(kind, sm, imgm):
    """The image point of each block of the features ``sm`` (as :func:`true_features_into`
    writes for the exact ones): the ellipse's centre, the point ``(s_x / s_z, s_y / s_z)``,
    the projection of the axis' foot ``h``."""
    for i in range(sm.shape[0]):
        if kind == KIND_SPHERE:
            if sm[i, 2] > 1.0:
                xc, yc, _a, _b, _c = ellipse_of(sm[i])
            else:
                xc = math.nan
                yc = math.nan
        else:
            xc = sm[i, 0] / sm[i, 2] if sm[i, 2] != 0.0 else math.nan
            yc = sm[i, 1] / sm[i, 2] if sm[i, 2] != 0.0 else math.nan
        imgm[i, 0] = xc
        imgm[i, 1] = yc


@_jit_inline
def trace_row_into(row, t, kind, s, s_star, chi, chi_hat, diag, wMc, q, qd, last, img, imgm,
                   B):
    """One trace row (:func:`vsasfm.sim.engines.primitive.trace_columns`: the fields of
    :data:`~vsasfm.core.layout.TRACE_ROW`, then the true features and the true task error);
    returns ``nu``, the norm of the true task error ``B^T (s - s*)``."""
    N, mb = s.shape
    mt = B.shape[2]
    n = qd.shape[0]
    nq = q.shape[0]
    ee = 0.0
    zz = 0.0
    oe = row.shape[0] - N * mt
    for i in range(N):
        task_vec_into(B[i], s[i], s_star[i], row, oe + i * mt)
        for j in range(mt):
            ex = row[oe + i * mt + j]
            ee += ex * ex
        zi = chi[i] - chi_hat[i]
        zz += zi * zi
    nu = math.sqrt(ee)
    o = trace_row_offsets(N, n)
    row[o.t] = t
    row[o.nu] = nu
    row[o.nu_meas] = diag[K.D_NU]
    row[o.nu_dot] = diag[K.D_NU_DOT]
    row[o.z_norm] = math.sqrt(zz)
    row[o.phase] = diag[K.D_PHASE]
    row[o.lam] = diag[K.D_LAM]
    row[o.delta_sq] = diag[K.D_DELTA_SQ]
    row[o.sigma2] = diag[K.D_SIGMA2]
    for c in range(3):
        row[o.p + c] = wMc[c, 3]
        row[o.a + c] = wMc[c, 2]
    for j in range(n):
        row[o.q + j] = q[j] if (nq == n or j < 3) else 0.0
    for j in range(n):
        row[o.qd + j] = qd[j]
    image_points_into(kind, last, imgm)
    for i in range(N):
        row[o.x + 2 * i] = img[i, 0]
        row[o.x + 2 * i + 1] = img[i, 1]
        row[o.xm + 2 * i] = imgm[i, 0]
        row[o.xm + 2 * i + 1] = imgm[i, 1]
    for i in range(N):
        row[o.chi + i] = chi[i]
        row[o.chi_hat + i] = chi_hat[i]
    row[o.sing_rho] = diag[K.D_RHO]
    row[o.sing_mu] = diag[K.D_MU]
    row[o.handover] = diag[K.D_HANDOVER]
    row[o.vel_scale] = diag[K.D_VSCALE]
    row[o.acc_scale] = diag[K.D_ASCALE]
    row[o.jl_weight] = diag[K.D_JLW]
    row[o.excitation] = diag[K.D_EXCITE]
    row[o.gather] = diag[K.D_GATHER]
    os_ = trace_row_size(N, n)  # then the true features (and the task error, last)
    for i in range(N):
        for c in range(mb):
            row[os_ + i * mb + c] = s[i, c]
    return nu
