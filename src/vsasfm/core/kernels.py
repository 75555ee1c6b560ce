"""The public kernel names of :mod:`vsasfm.core`, re-exported from the files that define them.

This module only re-exports (importing it compiles nothing: a kernel is compiled, or loaded
from the cache, at its first call). The kernels live in flat files by role:

=====================================  =================================================
file                                   what
=====================================  =================================================
:mod:`~vsasfm.core.layout`             packed codes (``G_*``, ``O_*``, ``R_*``, ``D_*``,
                                       ``C_*`` ...) and the named buffer layouts
:mod:`~vsasfm.core.point`              one-point formulas, ``L_s``, (1), (4), projection
:mod:`~vsasfm.core.lens`               Brown-Conrady distortion and its inverse
:mod:`~vsasfm.core.kinematics`         Afma6 / free-camera ``wMc``, ``J_C``, ``J_C_dot``
:mod:`~vsasfm.core.observer`           [P] Eq. (2), Euler / RK4
:mod:`~vsasfm.core.linalg`             ``J^+ rhs`` (QR with certificate, Jacobi SVD)
:mod:`~vsasfm.core.task`               ``e, e_dot, L, L_dot, J, J_dot`` on ``chi_hat``
:mod:`~vsasfm.core.laws`               [P] Eq. (9), (10) and the guard of (10)
:mod:`~vsasfm.core.terms`              ``r`` of (10): (8) and variants, (15), joint limits
:mod:`~vsasfm.core.gathering`          the estimation-aware switch's gathering law
:mod:`~vsasfm.core.controller`         Fig. 1's switching, the controller of Sec. III-C
:mod:`~vsasfm.core.tick`               one tick of :class:`vsasfm.loop.ServoLoop`
:mod:`~vsasfm.core.fused`              the fused multi-rate simulation :func:`run_ticks`
:mod:`~vsasfm.core.primitive`          spheres, cylinders, spherical points: the loop
:mod:`~vsasfm.core.primitive_run`      their scene and compiled run
=====================================  =================================================

Written as scalar loops (``@njit(cache=True)``, no fast-math), in a fixed evaluation order,
so that every caller -- the NumPy-facing API, :class:`vsasfm.loop.ServoLoop`, the stepped
and the fused simulator engines, the campaigns -- gets bit-identical results for the same
inputs. The readable NumPy forms of the same formulas are test oracles (``tests/oracle.py``;
``tests/test_core.py`` checks every kernel against them to 1e-12 and whole runs to 1e-9).

Conventions: arrays are float64, C-contiguous; outputs are preallocated and passed in
(``*_into``); temporaries are named views of flat workspaces (:mod:`vsasfm.core.layout`),
so that nothing allocates in the loop. Parameters travel as packed vectors built by
:mod:`vsasfm.core.pack`. Sizes are general: N >= 1 points (m = 2N features), n joint
velocities; ``J_C`` is 6 x n.
"""

from __future__ import annotations

# isort: skip_file
# ruff: noqa: F401
from .controller import (
    controller_core, controller_eval, next_phase, switching_lambda,
)
from .fused import (
    exact_measurement_into, run_ticks, trace_row, trace_row_into,
)
from .gathering import (
    excitation_clock, excitation_rate, gather_law_into, gather_needed, gather_weight,
    visibility_weight,
)
from .kinematics import (
    afma6_eJe_dot_into, afma6_eJe_into, afma6_fMe_into, afma6_trig, camera_jacobian,
    camera_jacobian_call, camera_jacobian_dot, camera_jacobian_dot_into, camera_jacobian_into,
    camera_pose,
    camera_pose_into, free_camera_pose_into, free_integrate_into, integrate_into,
    joint_state_fault, outside_limits,
)
from .laws import (
    MU_CAP, add_null_space_into, classical_command_into, classical_law_into, guard_handover_into,
    norm_jacobian_into, norm_law_into, norm_projector_into, norm_singularity, norm_task_rhs,
)
from .layout import (
    ACTIVE_CONSTANT_SPEED, ACTIVE_NORMALIZED, ACTIVE_PAPER, C_ALIM, C_DEPTH, C_G, C_HMODE, C_INTEG,
    C_JLK, C_JLRHO, C_JLRHO1, C_NDOF, C_NPOINTS, C_O, C_R, C_SKIP2, C_STRATEGY, C_VAR, C_VELFB,
    C_VLIM, CONTROLLER_WORK, D_ASCALE, D_DELTA_SQ, D_EXCITE, D_GATHER, D_HANDOVER, D_JLW, D_LAM,
    D_MU, D_NU, D_NU_DOT, D_PHASE, D_RHO, D_SIGMA2, D_SIZE, D_VSCALE, DEPTH_DESIRED,
    DEPTH_OBSERVER, DEPTH_TRUE, END_BEHIND, END_COMPLETED, END_CONVERGED, END_JOINT_LIMIT,
    END_NONE, END_NONFINITE_CHI, END_NONFINITE_Q, END_NONFINITE_QDD, END_NONFINITE_QDOT,
    END_NONFINITE_S, END_OUT_OF_IMAGE, END_VELOCITY_LIMIT, FC_DT, FC_HLIM, FC_K1, FC_K2, FC_K3,
    FC_MARGIN, FC_P1, FC_P2, FC_PX, FC_PY, FC_QPMARGIN, FC_SIZE, FC_STOPNU, FC_TCMD, FC_U0, FC_V0,
    FC_WLIM, FC_ZMIN, G_ASTRAT, G_CBW, G_DELTAT, G_EAFADE, G_EAMIN, G_EANU, G_EARATE, G_EAW,
    G_EPSNORM,
    G_EPSNU, G_ESPEED, G_FADET, G_KD1, G_KD2, G_KP, G_KSIGMA, G_KV, G_MUG, G_MUGW, G_MULATCH,
    G_NUBART, G_NUT, G_RCOND, G_SIZE, G_SPEED, G_SPEEDK, G_STEEP, G_TURN, G_VISM, G_XHI, G_XLO,
    G_YHI, G_YLO, H_CONSTANT, H_CRITICAL, IC_CMD_EVERY, IC_HZ, IC_LAT, IC_LENS, IC_LENS_MEAS,
    IC_MODE, IC_NOISE, IC_NTICKS, IC_QP, IC_SIZE, IC_VSTRICT, INT_EULER, INT_RK4, LENS_K1, LENS_K2,
    LENS_K3, LENS_MEAS_DISTORTED, LENS_MEAS_NONE, LENS_MEAS_UNDISTORTED, LENS_NEWTON_MAX, LENS_P1,
    LENS_P2, LENS_SIZE, LOOP_CONSTANTS, LOOP_OUTPUT, LOOP_STATE, LOOP_WORK, LS_BAD_TIME,
    LS_NONFINITE_CHI, LS_NONFINITE_Q, LS_NONFINITE_QDD, LS_NONFINITE_QDOT, LS_NONFINITE_S,
    LS_NONPOSITIVE_CHI, LS_OK, MODE_CAMERA, MODE_IDEAL, O_ALPHA, O_CHIMAX, O_CHIMIN, O_HCONST,
    O_HMIN, O_SIZE, PHASE_ALIGN, PHASE_CLASSICAL, PHASE_GATHER, PHASE_NORM_ACTIVE, R_COUPL, R_CVE,
    R_EMC, R_KIND, R_LONG, R_QMAX, R_QMIN, R_SIZE, ROBOT_AFMA6, ROBOT_FREE, ROBOT_GIVEN,
    SI_NEXT_DELIVER, SI_NEXT_FRAME, SI_QP, SI_SIZE, SIM_WORK, STRAT_CLASSICAL, STRAT_THREE_PHASE,
    VELFB_COMMANDED, VELFB_MEASURED, ControllerWork, Layout, LoopConstants, LoopOutputBuf,
    LoopState, LoopWork, SimWork, TRACE_ROW, TraceRow, carve_constants, carve_controller,
    carve_loop, carve_output,
    carve_sim, carve_state, controller_workspace_size, jit, jit_inline, loop_constants_size,
    loop_output_size, loop_state_size, loop_workspace_size, sim_workspace_size,
    carve_trace_row, trace_row_offsets, trace_row_size,
)
from .lens import (
    distort_jacobian_pt, distort_points_into, distort_pt, lens_measure, lens_measure_into,
    lens_outside_image, lens_outside_image_mask, undistort_points_into, undistort_pt,
)
from .linalg import (
    _min_norm_chol_into, pinv_solve, pinv_solve_ws,
)
from .observer import (
    observer_field_into, observer_field_pt, observer_gain_pt, observer_step_into,
)
from .point import (
    f_m_pt, f_u_pt, feature_rates_into, interaction_dot_rows_pt, interaction_matrix_dot_into,
    interaction_matrix_into, interaction_rows_pt, omega_pt, outside_image, outside_image_mask,
    predict_features_into, project_into, s_dot_pt, sfm_terms_into, sigma2_grads_pt,
)
from .task import (
    alignment_into, camera_twist_into, error_products, task_jacobians_into,
    task_kinematics_into,
)
from .terms import (
    active_constant_speed_into, active_normalized_into, active_r, active_r_into, active_term_into,
    climb_into, joint_gradient_into, joint_limit_term_into, r_align_into, sigma2_gradient_into,
    sigma2_of, sigma2_terms, top_direction,
)
from .tick import (
    QP_BIG, constants_views, cst_views, estimator_propagate_into, given_kinematics_views,
    limit_views, estimator_step, inside_box, integrate_command_into,
    law_velocity_into, loop_reset_core, loop_tick, loop_tick_core, measurement_into, qp_bounds,
    qp_bounds_into, scale_into_limits, velocity_scale,
)
