"""Benchmark kernels of ``vsasfm bench`` (not part of the loop): a kernel called many times
in a compiled loop over stored states."""

from __future__ import annotations

import math

import numpy as np

from .core.controller import controller_core
from .core.kinematics import camera_jacobian_dot_into, camera_jacobian_into
from .core.layout import R_KIND, ROBOT_FREE, carve_controller, jit
from .core.observer import observer_step_into


@jit
def bench_observer(n_iter, S_hat, Chi_hat, S, U, dt, op, h_mode, integrator, s_out, c_out):
    """Call :func:`observer_step_into` ``n_iter`` times cycling over K states; a checksum."""
    K = S.shape[0]
    acc = 0.0
    for it in range(n_iter):
        j = it % K
        observer_step_into(S_hat[j], Chi_hat[j], S[j], U[j], dt, op, h_mode, integrator,
                           s_out, c_out)
        acc += c_out[0]
    return acc


@jit
def bench_controller(n_iter, S, Chi, Q, Qd, s_star, phase, strategy, skip2, g, rp, wk, qdd,
                     diag):
    """:func:`controller_core` with ``J_C(q)``, ``J_C_dot(q, q_dot)``, ``n_iter`` times
    cycling over K states; a checksum."""
    K = S.shape[0]
    n = Qd.shape[1]
    ws = carve_controller(wk, S.shape[1], n)
    kin = np.empty((6, 6))
    JC = np.empty((6, n))
    JCd = np.empty((6, n))
    jl = np.zeros(3)  # no joint-limit avoidance
    lims = np.full((3, n), np.inf)
    acc = 0.0
    for it in range(n_iter):
        j = it % K
        camera_jacobian_into(Q[j], rp, kin, JC)
        camera_jacobian_dot_into(Q[j], Qd[j], rp, kin, JCd)
        controller_core(S[j], Chi[j], Qd[j], s_star, phase, strategy, skip2, g, JC, JCd,
                        rp[R_KIND] == ROBOT_FREE, ws, qdd, diag, Q[j], jl, lims, math.inf)
        acc += qdd[0]
    return acc
