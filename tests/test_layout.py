"""The named buffer layouts (vsasfm.core.layout): one declaration gives the size and the
carve; the carve names every field, refuses a buffer of the wrong size, and the fields
partition the buffer (no slot shared by two quantities)."""

from __future__ import annotations

import numpy as np
import pytest

from vsasfm.core import kernels as K
from vsasfm.core import primitive as KP
from vsasfm.core import primitive_run as KR
from vsasfm.core.layout import Layout

LAYOUTS = {
    "ControllerWork": (K.CONTROLLER_WORK, (4, 6)),
    "LoopState": (K.LOOP_STATE, (4, 6)),
    "LoopWork": (K.LOOP_WORK, (5, 7)),
    "LoopOutputBuf": (K.LOOP_OUTPUT, (3, 6)),
    "SimWork": (K.SIM_WORK, (4, 6, 7)),
    "LoopConstants": (K.LOOP_CONSTANTS, (4, 7)),
    "TraceRow": (K.TRACE_ROW, (4, 6)),
    "PrimObserverWork": (KP.OBSERVER_WORK, (3,)),
    "PrimControllerWork": (KP.CONTROLLER_WORK, (2, 6, 4, 6)),
    "PrimLoopState": (KR.LOOP_STATE, (4, 3, 7)),
    "PrimRunWork": (KR.RUN_WORK, (1, 6, 6, 6)),
}


def _leaves(v: tuple) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for f in v:
        out.extend(_leaves(f) if isinstance(f, tuple) else [f])
    return out


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_fields_partition_the_buffer(name: str) -> None:
    """Every float of the buffer belongs to exactly one field (views in declaration order,
    contiguous, none overlapping, nothing left over)."""
    lay, dims = LAYOUTS[name]
    n = lay.size(*dims)
    buf = np.zeros(n)
    v = lay.views(buf, *dims)
    assert type(v).__name__ == name and v._fields == tuple(f.name for f in lay.fields)
    owner = np.zeros(n, dtype=int)
    for a in _leaves(v):
        assert np.shares_memory(a, buf) or a.size == 0
        a[...] = 1.0
        owner += (buf != 0).astype(int)
        buf[...] = 0.0
    np.testing.assert_array_equal(owner, 1)


@pytest.mark.parametrize("name", sorted(LAYOUTS))
def test_compiled_carve_matches_and_checks_size(name: str) -> None:
    lay, dims = LAYOUTS[name]
    n = lay.size(*dims)
    assert lay.jit_size(*dims) == n
    buf = np.arange(float(n))
    cv, pv = lay.jit_carve(buf, *dims), lay.views(buf, *dims)
    for a, b in zip(_leaves(cv), _leaves(pv), strict=True):
        np.testing.assert_array_equal(a, b)
    for bad in (n - 1, n + 1):
        with pytest.raises(ValueError, match="does not have the size"):
            lay.views(np.zeros(bad), *dims)
        with pytest.raises(ValueError, match="does not have the size"):
            lay.jit_carve(np.zeros(bad), *dims)


def test_declaration_refuses_a_repeated_name() -> None:
    with pytest.raises(ValueError, match="repeated"):
        Layout("Bad", "n", [("a", "n", ""), ("a", "2", "")], "bad_size", "carve_bad")


def test_offsets_of_the_constants() -> None:
    """The packed codes ``C_*`` are the offsets of the declaration's fields."""
    lay = K.LOOP_CONSTANTS
    assert K.C_G == 0 and K.C_O == K.G_SIZE
    assert K.C_R == lay.offset("rp") and K.C_VAR == lay.offset("s_star")
    assert K.C_JLRHO1 == K.C_JLK + 2 < K.C_NPOINTS < K.C_NDOF < K.C_R
    with pytest.raises(ValueError, match="variable-size"):
        lay.offset("chi_star")


def test_a_short_state_buffer_is_refused(robot_state: tuple) -> None:
    """``loop_reset_core`` on a state buffer 3 floats short raises instead of writing past
    its end."""
    cst, sm, q = robot_state
    xs = np.zeros(K.LOOP_STATE.size(4, 6) - 3)
    with pytest.raises(ValueError, match="does not have the size"):
        K.loop_reset_core(0.0, sm, q, np.zeros(6), np.eye(6), cst, xs)


def test_constants_packed_for_other_dimensions_are_refused(robot_state: tuple) -> None:
    """A constant block packed for N = 4 read with N = 5 is refused (its size alone would
    be read as another n)."""
    cst, _sm, q = robot_state
    sm5 = np.zeros((5, 2))
    xs = np.zeros(K.LOOP_STATE.size(5, 6))
    with pytest.raises(ValueError, match="another number of points"):
        K.loop_reset_core(0.0, sm5, q, np.zeros(6), np.eye(6), cst, xs)


@pytest.fixture
def robot_state() -> tuple:
    from vsasfm.control import Gains, SecondOrderController
    from vsasfm.core.pack import pack_loop
    from vsasfm.estimation import ActiveSfMObserver
    from vsasfm.robots import Afma6

    robot = Afma6()
    s_star = np.array([[-0.25, -0.25], [0.25, -0.25], [0.25, 0.25], [-0.25, 0.25]])
    cst = pack_loop(SecondOrderController(Gains(), "three_phase"), ActiveSfMObserver(), robot,
                    "observer", "commanded", s_star, None, np.full(4, 5.0))
    return cst, s_star * 1.1, np.array([0.0, -0.1, 0.4, 0.0, 0.15, 0.0])


@pytest.mark.parametrize("dims", [(4, 6), (1, 7), (9, 3)])
def test_trace_row_offsets_name_the_trace_columns(dims: tuple[int, int]) -> None:
    """The trace row's offsets (compiled and Python) are where ``trace_columns`` names each
    field's first column, and the columns cover the row."""
    from vsasfm.core.layout import trace_row_offsets
    from vsasfm.sim.types import trace_columns

    N, n = dims
    cols = trace_columns(N, n)
    off = K.TRACE_ROW.offsets(N, n)
    assert tuple(trace_row_offsets(N, n)) == tuple(off)
    assert len(cols) == K.TRACE_ROW.size(N, n)
    first = {"lam": "lambda", "p": "px", "a": "ax", "q": "q0", "qd": "qd0", "x": "x0",
             "xm": "xm0", "chi": "chi0", "chi_hat": "chi_hat0"}
    for name, o in off._asdict().items():
        assert cols[o] == first.get(name, name)


def test_the_primitive_run_qp_workspace_is_the_qp_s() -> None:
    from vsasfm.core.boxqp import limit_qp_workspace_size

    for n in (1, 6, 7):
        assert KR.RUN_WORK.views(np.zeros(KR.RUN_WORK.size(2, 3, n, n)), 2, 3, n, n) \
            .qp_ws.shape[0] == limit_qp_workspace_size(n)
