"""Named flat-buffer layouts, each declared once: its size, its carve and its size check.

The 1 kHz step allocates nothing: its state, constants and temporaries are views of flat
float64 buffers. A :class:`Layout` is the one declaration of such a buffer -- its fields in
order, each with a shape written in the layout's dimensions (``N`` points, ``n`` joint
velocities, ``nq`` joint positions) -- and gives

- ``size(*dims)``, the number of floats (compiled, and :meth:`Layout.size` in Python);
- ``carve(buf, *dims)``, a namedtuple of views of ``buf``, one per field, by name (compiled:
  numba compiles namedtuples; :meth:`Layout.views` in Python, which compiles nothing);
  it refuses a buffer of the wrong size (``ValueError``) instead of writing past its end;
- the offsets of the fields that precede every variable-size field (:meth:`Layout.offset`),
  for the packed constants read by index;
- with ``offsets_name``, ``offsets(*dims)``: a namedtuple of every field's offset (compiled;
  :meth:`Layout.offsets` in Python), for a row written element by element, such as the
  trace row (:data:`TRACE_ROW`), where views per element would cost more than the writes.

Every field holds one quantity (no slot carries two); a field may be a layout itself (the
loop's workspace holds the controller's). The compiled forms are generated from the
declaration (Python source, ``exec``) and cached like every kernel of :mod:`vsasfm.core`
(:mod:`vsasfm.core.cache`: the cache key is the content of this file).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

#: a kernel: compiled once, cached on disk, no fast-math, NumPy's error model
jit = njit(cache=True, error_model="numpy", nogil=True)
#: the composite steps, inlined at numba's IR level into their callers (the fused loop, the
#: Python-facing tick): passing the tuples of workspace views to a separate function costs
#: a reference-count update per array per call, about half the fused tick
jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")


@dataclass(frozen=True)
class Field:
    """One field: ``shape``, a tuple of expressions in the layout's dimensions, or a
    :class:`Layout` carved with the arguments ``args``."""

    name: str
    shape: tuple[str, ...] | Layout
    doc: str
    args: str = ""


class Layout:
    """One buffer layout (see the module's docstring).

    ``fields``: ``(name, shape, doc)`` with ``shape`` a string such as ``"N, 2"``, ``"n"``,
    ``"6"`` (one float: ``"1"``), or ``(name, layout, doc, args)`` for a nested layout
    carved with ``args`` (expressions in this layout's dimensions).
    """

    def __init__(self, name: str, dims: str, fields: list[tuple[Any, ...]],
                 size_name: str, carve_name: str, doc: str = "",
                 offsets_name: str = "") -> None:
        self.name = name
        self.dims = tuple(dims.split())
        self.fields = tuple(
            Field(f[0], f[1], f[2], f[3]) if isinstance(f[1], Layout)
            else Field(f[0], tuple(x.strip() for x in f[1].split(",")), f[2])
            for f in fields)
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ValueError(f"{name}: a field name is repeated")
        self.size_name = size_name
        self.carve_name = carve_name
        self.tuple = namedtuple(name, names)  # type: ignore[misc]
        self.tuple.__module__ = __name__
        self.tuple.__doc__ = doc or f"Views of the {name} buffer."
        self.offsets_name = offsets_name
        self.offsets_tuple: Any = None
        if offsets_name:
            self.offsets_tuple = namedtuple(name + "Offsets", names)  # type: ignore[misc]
            self.offsets_tuple.__module__ = __name__
            self.offsets_tuple.__doc__ = f"Offsets of the fields of the {name} buffer."
        self._py: dict[str, Any] = {}
        self._ns: dict[str, Any] = {}
        self.jit_size: Any = None
        self.jit_carve: Any = None

    # ------------------------------------------------------------------ source
    def _count(self, f: Field) -> str:
        if isinstance(f.shape, Layout):
            return f"{f.shape.size_name}({f.args})"
        return " * ".join(f"({x})" for x in f.shape)

    def source(self) -> str:
        """The Python source of ``size`` and ``carve`` (compiled as it is)."""
        dims = ", ".join(self.dims)
        total = " + ".join(self._count(f) for f in self.fields) or "0"
        lines = [f"def {self.size_name}({dims}):",
                 f"    return {total}",
                 "",
                 "",
                 f"def {self.carve_name}(buf, {dims}):",
                 f"    if buf.shape[0] != {self.size_name}({dims}):",
                 f"        raise ValueError('{self.carve_name}: the buffer does not have the "
                 f"size of {self.name} for these dimensions')",
                 "    o = 0"]
        for f in self.fields:
            k = self._count(f)
            if isinstance(f.shape, Layout):
                lines.append(f"    {f.name} = {f.shape.carve_name}(buf[o:o + {k}], {f.args})")
            elif len(f.shape) == 1:
                lines.append(f"    {f.name} = buf[o:o + {k}]")
            else:
                lines.append(f"    {f.name} = buf[o:o + {k}].reshape(({', '.join(f.shape)}))")
            lines.append(f"    o += {k}")
        lines.append(f"    return {self.name}({', '.join(f.name for f in self.fields)})")
        if self.offsets_name:
            lines += ["", "", f"def {self.offsets_name}({dims}):", "    o = 0"]
            for f in self.fields:
                lines += [f"    {f.name} = o", f"    o += {self._count(f)}"]
            lines.append(f"    return {self.name}Offsets({', '.join(f.name for f in self.fields)})")
        return "\n".join(lines) + "\n"

    # ------------------------------------------------------------------ Python forms
    def size(self, *dims: int) -> int:
        """Floats of the buffer for these dimensions (Python, compiles nothing)."""
        return int(self._py[self.size_name](*dims))

    def views(self, buf: np.ndarray, *dims: int) -> Any:
        """The named views of ``buf`` (Python, compiles nothing); ``ValueError`` for a
        buffer of the wrong size."""
        return self._py[self.carve_name](buf, *dims)

    def offsets(self, *dims: int) -> Any:
        """The offset of every field for these dimensions (Python, compiles nothing)."""
        return self._py[self.offsets_name](*dims)

    def offset(self, name: str) -> int:
        """Offset of the field ``name``, which only fixed-size fields precede."""
        o = 0
        for f in self.fields:
            if f.name == name:
                return o
            fixed = not isinstance(f.shape, Layout) and not any(
                d in x.replace("*", " ").split() for x in f.shape for d in self.dims)
            if not fixed:
                raise ValueError(f"{self.name}.{name}: preceded by a variable-size field")
            o += int(np.prod([eval(x, self._ns) for x in f.shape]))
        raise KeyError(name)


def declare(layout: Layout, namespace: dict[str, Any]) -> Layout:
    """Build ``layout``'s compiled and Python forms into ``namespace`` (a module's globals:
    the namedtuple under the layout's name, the compiled size and carve under their
    names)."""
    namespace[layout.name] = layout.tuple
    # the namedtuples pickle by reference (numba's cache keys): where they are declared
    layout.tuple.__module__ = namespace.get("__name__", __name__)
    if layout.offsets_tuple is not None:
        layout.offsets_tuple.__module__ = layout.tuple.__module__
    if layout.offsets_name:
        namespace[layout.name + "Offsets"] = layout.offsets_tuple
    layout._ns = namespace
    code = compile(layout.source(), __file__, "exec")
    py_ns: dict[str, Any] = dict(namespace)
    for f in layout.fields:  # the nested layouts' Python forms
        if isinstance(f.shape, Layout):
            py_ns.update(f.shape._py)
    exec(code, py_ns)
    names = [layout.size_name, layout.carve_name]
    names += [layout.offsets_name] if layout.offsets_name else []
    for k in names:
        layout._py[k] = py_ns[k]
    exec(code, namespace)
    layout.jit_size = namespace[layout.size_name] = jit(namespace[layout.size_name])
    layout.jit_carve = namespace[layout.carve_name] = jit(namespace[layout.carve_name])
    if layout.offsets_name:
        namespace[layout.offsets_name] = jit(namespace[layout.offsets_name])
    return layout


# ----------------------------------------------------------------------------- packed codes

_jit = njit(cache=True, error_model="numpy", nogil=True)
#: the composite steps, inlined at numba's IR level into their callers (the fused loop, the
#: Python-facing tick): passing the tuples of workspace views to a separate function costs
#: a reference-count update per array per call, about half the fused tick
_jit_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")

#: robot kinds: compiled closed forms (Afma6, free camera) or kinematics given per tick
ROBOT_AFMA6, ROBOT_FREE, ROBOT_GIVEN = 0, 1, 2
R_KIND, R_COUPL, R_LONG, R_CVE, R_EMC, R_QMIN, R_QMAX, R_SIZE = 0, 1, 2, 3, 39, 55, 61, 67

(G_KP, G_KV, G_KD1, G_KD2, G_KSIGMA, G_NUT, G_NUBART, G_DELTAT, G_STEEP, G_EPSNORM,
 G_EPSNU, G_RCOND, G_MUG, G_MUGW, G_ASTRAT, G_SPEED, G_SPEEDK, G_EAW, G_EAMIN, G_EAFADE,
 G_MULATCH, G_EANU, G_XLO, G_XHI, G_YLO, G_YHI, G_VISM, G_TURN, G_CBW, G_FADET, G_ESPEED,
 G_EARATE, G_SIZE) = range(33)
#: active strategies (``active.strategy``, ``g[G_ASTRAT]``): [P] (8); the normalized
#: gradient; the constant translational speed of Spica & Robuffo Giordano (CDC 2013)
ACTIVE_PAPER, ACTIVE_NORMALIZED, ACTIVE_CONSTANT_SPEED = 0, 1, 2

O_ALPHA, O_HMIN, O_HCONST, O_CHIMIN, O_CHIMAX, O_SIZE = range(6)

H_CRITICAL, H_CONSTANT = 0, 1
INT_EULER, INT_RK4 = 0, 1
STRAT_CLASSICAL, STRAT_THREE_PHASE = 0, 1
PHASE_NORM_ACTIVE, PHASE_ALIGN, PHASE_CLASSICAL = 1, 2, 3
#: the estimation-aware switch's information-gathering phase (not in the paper), before 1
PHASE_GATHER = 0
DEPTH_OBSERVER, DEPTH_TRUE, DEPTH_DESIRED = 0, 1, 2
VELFB_COMMANDED, VELFB_MEASURED = 0, 1

#: diagnostics vector written by the controller (the singularity guard of (10) last:
#: ``rho``, ``mu`` and the hand-over weight ``h`` of :func:`norm_singularity`)
(D_NU, D_NU_DOT, D_DELTA_SQ, D_SIGMA2, D_LAM, D_PHASE, D_RHO, D_MU, D_HANDOVER,
 D_VSCALE, D_ASCALE, D_JLW, D_EXCITE, D_GATHER, D_SIZE) = range(15)

#: loop status codes (0: tick accepted)
(LS_OK, LS_NONFINITE_S, LS_NONFINITE_CHI, LS_NONFINITE_QDOT, LS_NONFINITE_QDD,
 LS_NONPOSITIVE_CHI, LS_NONFINITE_Q, LS_BAD_TIME) = range(8)

# fused simulation: integer configuration ``ic``
#: (``IC_LENS``: the camera's lens distorts, the image check is on the distorted pixels;
#: ``IC_LENS_MEAS``: the measurements go through the lens, ``LENS_MEAS_*``; ``IC_QP``: law (9)
#: under joint limits by a QP, control.limits = "qp")
(IC_CMD_EVERY, IC_HZ, IC_NTICKS, IC_LAT, IC_MODE, IC_NOISE, IC_VSTRICT, IC_LENS, IC_LENS_MEAS,
 IC_QP, IC_SIZE) = range(11)
# fused simulation: float configuration ``fc``
#: (``FC_K1`` ...: the lens's Brown-Conrady coefficients ``k1, k2, p1, p2, k3``, ``LENS_*``)
(FC_ZMIN, FC_MARGIN, FC_WLIM, FC_HLIM, FC_U0, FC_V0, FC_PX, FC_PY, FC_STOPNU, FC_DT,
 FC_K1, FC_K2, FC_P1, FC_P2, FC_K3, FC_QPMARGIN, FC_TCMD, FC_SIZE) = range(18)
# fused simulation: evolving integer state ``st_i`` (``SI_QP``: the ticks the QP was active)
SI_NEXT_FRAME, SI_NEXT_DELIVER, SI_QP, SI_SIZE = range(4)

MODE_IDEAL, MODE_CAMERA = 0, 1
#: what a distorting lens does to the measurements: nothing (no lens, or the image engine,
#: whose sensor applies it), distorted (no correction), distorted then undistorted
LENS_MEAS_NONE, LENS_MEAS_DISTORTED, LENS_MEAS_UNDISTORTED = 0, 1, 2
#: Brown-Conrady coefficients ``dc`` in OpenCV's order
LENS_K1, LENS_K2, LENS_P1, LENS_P2, LENS_K3, LENS_SIZE = range(6)
#: Newton iterations of :func:`undistort_pt` at most (it converges in 3-6 inside the image)
LENS_NEWTON_MAX = 30

# end codes returned by run_ticks
(END_NONE, END_COMPLETED, END_CONVERGED, END_BEHIND, END_OUT_OF_IMAGE, END_JOINT_LIMIT,
 END_NONFINITE_QDD, END_NONFINITE_Q, END_NONFINITE_S, END_NONFINITE_CHI,
 END_NONFINITE_QDOT, END_VELOCITY_LIMIT) = range(12)


# ----------------------------------------------------------------------------- the layouts
#: the temporaries of :func:`vsasfm.core.controller.controller_core` (m = 2N features, n
#: joint velocities): each holds one quantity of one tick
CONTROLLER_WORK = declare(Layout("ControllerWork", "N n", [
    ("L", "2 * N, 6", "interaction matrix L_s on chi_hat"),
    ("L_dot", "2 * N, 6", "its time derivative"),
    ("J", "2 * N, n", "task Jacobian L_s J_C"),
    ("J_dot", "2 * N, n", "its time derivative"),
    ("qr_a", "2 * N, n", "QR factor scratch of the pseudo-inverse of (9)"),
    ("e", "2 * N", "error s - s*"),
    ("e_dot", "2 * N", "its rate"),
    ("delta", "2 * N", "alignment delta = P_e e_dot"),
    ("qr_rhs", "2 * N", "right-hand side of the pseudo-inverse (9) (and its scratch)"),
    ("qr_b", "2 * N", "QR vector scratch"),
    ("qr_v", "2 * N", "QR vector scratch"),
    ("chi_hat_dot", "N", "model rate of the estimate"),
    ("u", "6", "camera twist J_C q_dot"),
    ("r", "n", "secondary term r of (10)"),
    ("J_nu", "n", "norm Jacobian"),
    ("J_nu_dot", "n", "its time derivative"),
    ("A", "n", "active term's gradient scratch"),
    ("eJ", "n", "e_dot^T J + e^T J_dot"),
    ("tmp", "n", "vector scratch"),
    ("q_classical", "n", "the command of (9) (the guard's, and the gathering's secondary)"),
    ("q_secondary", "n", "the gathering law's secondary command"),
    ("q_gather", "n", "the gathering law's command"),
    ("P", "n, n", "projector P_nu of (10)"),
    ("R_inv", "n, n", "inverse triangular factor scratch"),
    ("V", "n, n", "Jacobi SVD scratch"),
    ("gather_T", "5, n", "the gathering law's task Jacobian"),
    ("gather_b", "5", "its right-hand side"),
    ("gather_qa", "5, n", "its QR factor scratch"),
    ("gather_qb", "5", "its QR vector scratch"),
    ("gather_qv", "5", "its QR vector scratch"),
    ("chol", "6, 6", "its Cholesky factor"),
], "controller_workspace_size", "carve_controller"), globals())

#: the evolving state of :class:`vsasfm.loop.ServoLoop` (its ``state_vector``)
LOOP_STATE = declare(Layout("LoopState", "N n", [
    ("s_hat", "N, 2", "observer's feature estimate"),
    ("chi_hat", "N", "observer's inverse depths"),
    ("s_bar", "N, 2", "feature predictor"),
    ("q_dot_cmd", "n", "velocity command"),
    ("q_ddot_prev", "n", "previous tick's acceleration"),
    ("u_prev", "6", "previous tick's camera twist"),
    ("t_prev", "1", "time of the previous tick"),
    ("phase", "1", "phase of Fig. 1 (0: gathering)"),
    ("started", "1", "1 once reset"),
    ("excitation", "1", "accumulated e-folds of the observer error (excitation_rate)"),
], "loop_state_size", "carve_state"), globals())

#: the temporaries of one loop tick: the new state built before it is committed
LOOP_WORK = declare(Layout("LoopWork", "N n", [
    ("ctrl", CONTROLLER_WORK, "the controller's temporaries", "N, n"),
    ("s_hat1", "N, 2", "new s_hat"),
    ("chi_hat1", "N", "new chi_hat"),
    ("s_bar1", "N, 2", "new s_bar"),
    ("q_dot_cmd1", "n", "new velocity command"),
    ("q_dot_law", "n", "joint velocity the law is evaluated on"),
    ("u_now", "6", "camera twist J_C q_dot"),
    ("J_C", "6, n", "camera Jacobian (computed, or written by the caller)"),
    ("J_C_dot", "6, n", "its derivative along q_dot_law"),
    ("q_ddot", "n", "the tick's joint acceleration"),
    ("kin", "6, 6", "kinematics scratch"),
    ("diag", "D_SIZE", "diagnostics (D_*)"),
], "loop_workspace_size", "carve_loop"), globals())

#: what :func:`vsasfm.core.tick.loop_tick` returns to :meth:`vsasfm.loop.ServoLoop.tick`
LOOP_OUTPUT = declare(Layout("LoopOutputBuf", "N n", [
    ("q_ddot", "n", "joint acceleration"),
    ("q_dot_cmd", "n", "velocity command"),
    ("chi_hat", "N", "inverse depths"),
    ("s_bar", "N, 2", "predicted features"),
    ("diag", "D_SIZE", "diagnostics (D_*)"),
], "loop_output_size", "carve_output"), globals())

#: one row of the trace, as both engines write it (:func:`vsasfm.core.fused.trace_row_into`;
#: a primitive's row (:func:`vsasfm.core.primitive_run.trace_row_into`) starts with it):
#: :func:`vsasfm.sim.types.trace_columns` names its columns from these fields, in this order
TRACE_ROW = declare(Layout("TraceRow", "N n", [
    ("t", "1", "time, s"),
    ("nu", "1", "|s - s*| of the true features"),
    ("nu_meas", "1", "nu as the controller saw it"),
    ("nu_dot", "1", "its rate as the controller saw it"),
    ("z_norm", "1", "|chi - chi_hat|"),
    ("phase", "1", "the controller's phase"),
    ("lam", "1", "lambda of Fig. 1"),
    ("delta_sq", "1", "delta^T delta of (15)"),
    ("sigma2", "1", "sigma^2 of (4)"),
    ("p", "3", "camera position in the world frame, m"),
    ("a", "3", "camera optical axis in the world frame"),
    ("q", "n", "configuration (the free camera: its position, then zeros)"),
    ("qd", "n", "applied velocity command"),
    ("x", "N, 2", "true features"),
    ("xm", "N, 2", "last measurement"),
    ("chi", "N", "true inverse depths"),
    ("chi_hat", "N", "estimated inverse depths"),
    ("sing_rho", "1", "the guard of (10): rho"),
    ("sing_mu", "1", "the guard of (10): mu"),
    ("handover", "1", "the guard of (10): the weight of (9)"),
    ("vel_scale", "1", "scaling into the velocity limits"),
    ("acc_scale", "1", "scaling into the acceleration limits"),
    ("jl_weight", "1", "largest weight of the joint-limit avoidance"),
    ("excitation", "1", "the estimation-aware switch's excitation"),
    ("gather", "1", "its gathering weight"),
], "trace_row_size", "carve_trace_row", offsets_name="trace_row_offsets"), globals())

#: the workspace of the fused run (:func:`vsasfm.core.fused.run_ticks`)
SIM_WORK = declare(Layout("SimWork", "N n nq", [
    ("loop", LOOP_WORK, "the loop tick's temporaries", "N, n"),
    ("wMc", "4, 4", "camera pose (computed, or written by the caller)"),
    ("pose", "4, 4", "pose scratch"),
    ("P", "N, 3", "points in the camera frame"),
    ("chi", "N", "true inverse depths"),
    ("s", "N, 2", "true features"),
    ("meas", "N, 2", "the tick's measurement"),
    ("zeros_n", "n", "zero joint velocity"),
    ("q_new", "nq", "next configuration"),
    ("qp_lo", "n", "the QP's lower bounds"),
    ("qp_up", "n", "the QP's upper bounds"),
    # vsasfm.core.boxqp.limit_qp_workspace_size(n) (tests/test_boxqp.py checks the two agree)
    ("qp_ws", "2 * n * n + 6 * n", "the QP's workspace (warm working set first)"),
], "sim_workspace_size", "carve_sim"), globals())

#: the loop constants ``cst`` (built by :func:`vsasfm.core.pack.pack_loop`): gains,
#: observer, codes, the dimensions it was packed for, robot, then s*, chi*, chi_hat0, the
#: joint velocity limits (used when ``velocity_limits != 0``) and ``lims``: the joint
#: acceleration limits (used when ``acceleration_limits != 0``), ``q_min``, ``q_max`` (read
#: by the joint-limit avoidance, :func:`vsasfm.core.terms.joint_limit_term_into`, whose gain
#: and thresholds are ``jl = (k_jl, rho, rho1)``; ``k_jl = 0``: no avoidance)
LOOP_CONSTANTS = declare(Layout("LoopConstants", "N n", [
    ("g", "G_SIZE", "gains (G_*)"),
    ("op", "O_SIZE", "observer (O_*)"),
    ("strategy", "1", "STRAT_*"),
    ("skip2", "1", "1: phase 2 skipped"),
    ("h_mode", "1", "H_*"),
    ("integrator", "1", "INT_*"),
    ("depth", "1", "DEPTH_*"),
    ("velocity_feedback", "1", "VELFB_*"),
    ("velocity_limits", "1", "1: the velocity limits apply"),
    ("acceleration_limits", "1", "1: the acceleration limits apply"),
    ("jl", "3", "joint-limit avoidance (k_jl, rho, rho1)"),
    ("n_points", "1", "N this block was packed for"),
    ("n_dof", "1", "n this block was packed for"),
    ("rp", "R_SIZE", "robot (R_*)"),
    ("s_star", "N, 2", "desired features"),
    ("chi_star", "N", "desired inverse depths"),
    ("chi_hat0", "N", "initial estimate"),
    ("vmax", "n", "joint velocity limits"),
    ("lims", "3, n", "joint acceleration limits, q_min, q_max"),
], "loop_constants_size", "carve_constants"), globals())

C_G = LOOP_CONSTANTS.offset("g")
C_O = LOOP_CONSTANTS.offset("op")
C_STRATEGY = LOOP_CONSTANTS.offset("strategy")
C_SKIP2 = LOOP_CONSTANTS.offset("skip2")
C_HMODE = LOOP_CONSTANTS.offset("h_mode")
C_INTEG = LOOP_CONSTANTS.offset("integrator")
C_DEPTH = LOOP_CONSTANTS.offset("depth")
C_VELFB = LOOP_CONSTANTS.offset("velocity_feedback")
C_VLIM = LOOP_CONSTANTS.offset("velocity_limits")
C_ALIM = LOOP_CONSTANTS.offset("acceleration_limits")
C_JLK = LOOP_CONSTANTS.offset("jl")
C_JLRHO = C_JLK + 1
C_JLRHO1 = C_JLK + 2
C_NPOINTS = LOOP_CONSTANTS.offset("n_points")
C_NDOF = LOOP_CONSTANTS.offset("n_dof")
C_R = LOOP_CONSTANTS.offset("rp")
C_VAR = LOOP_CONSTANTS.offset("s_star")
