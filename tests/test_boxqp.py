"""The compiled box-constrained least squares of law (9) under joint limits
(:mod:`vsasfm.core.boxqp`) against ProxSuite's ProxQP, and its optimality conditions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vsasfm.core import boxqp as B

proxsuite = pytest.importorskip("proxsuite")


def _proxqp(J: np.ndarray, a: np.ndarray, lo: np.ndarray, up: np.ndarray) -> np.ndarray:
    n = a.shape[0]
    H = J.T @ J
    H[np.diag_indices(n)] += B.QP_EPS_REL * max(np.trace(H) / n, 1e-12)
    qp = proxsuite.proxqp.dense.QP(n, 0, 0, True)
    qp.settings.eps_abs = 1e-13
    qp.settings.eps_rel = 0.0
    qp.settings.max_iter = 100_000
    qp.settings.verbose = False
    qp.init(H, -(H @ a), None, None, None, None, None, lo, up)
    qp.solve()
    return np.clip(qp.results.x, lo, up)


@st.composite
def problems(draw: st.DrawFn) -> tuple[np.ndarray, ...]:
    seed = draw(st.integers(0, 2**32 - 1))
    n = draw(st.integers(1, 7))
    m = draw(st.integers(max(n, 2), 12))
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((m, n)) * draw(st.floats(0.05, 20.0))
    a = rng.standard_normal(n) * draw(st.floats(0.1, 50.0))
    lo = rng.uniform(-5.0, 1.0, n)
    up = lo + rng.uniform(0.0, 6.0, n)
    fixed = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    up[np.array(fixed)] = lo[np.array(fixed)]  # joints with lo == up (a braking box)
    warm = rng.integers(-1, 2, n).astype(np.float64)  # any warm start
    return J, a, lo, up, warm


@settings(max_examples=150, deadline=None)
@given(problems())
def test_matches_proxsuite_on_random_boxes(p: tuple[np.ndarray, ...]) -> None:
    J, a, lo, up, warm = p
    n = a.shape[0]
    x = np.zeros(n)
    it = B.box_lsq_into(J, a, lo, up, B.QP_EPS_REL, warm.copy(), np.zeros(
        B.boxqp_workspace_size(n)), x)
    assert it <= B.MAX_ITER_PER_DOF * n
    assert np.all(x >= lo) and np.all(x <= up)
    ref = _proxqp(J, a, lo, up)
    assert np.max(np.abs(x - ref)) <= 1e-8 * max(1.0, float(np.max(np.abs(ref))))


@settings(max_examples=100, deadline=None)
@given(problems())
def test_kkt_and_warm_start_independence(p: tuple[np.ndarray, ...]) -> None:
    """The solution satisfies the KKT conditions, and the same bits come out whatever the
    warm start (the answer is recomputed from the final working set)."""
    J, a, lo, up, warm = p
    n = a.shape[0]
    ws = np.zeros(B.boxqp_workspace_size(n))
    x_cold, x_warm = np.zeros(n), np.zeros(n)
    act = np.zeros(n)
    B.box_lsq_into(J, a, lo, up, B.QP_EPS_REL, act, ws, x_cold)
    B.box_lsq_into(J, a, lo, up, B.QP_EPS_REL, warm.copy(), ws, x_warm)
    np.testing.assert_allclose(x_warm, x_cold, rtol=0, atol=1e-12 * (1 + np.abs(x_cold).max()))
    H = J.T @ J
    H[np.diag_indices(n)] += B.QP_EPS_REL * max(np.trace(H) / n, 1e-12)
    g = H @ (x_cold - a)
    tol = 1e-9 * (1.0 + np.abs(H).max() * (1.0 + np.abs(x_cold - a).max()))
    free = (x_cold > lo) & (x_cold < up)
    assert np.all(np.abs(g[free]) <= tol)
    at_lo = (x_cold == lo) & (lo < up)
    at_up = (x_cold == up) & (lo < up)
    assert np.all(g[at_lo] >= -tol) and np.all(g[at_up] <= tol)


def test_inside_box_is_untouched_and_identity_metric_clips() -> None:
    n = 6
    qws = np.zeros(B.limit_qp_workspace_size(n))
    J = np.random.default_rng(0).standard_normal((8, n))
    lo, up = -np.ones(n), np.ones(n)
    a = np.linspace(-0.9, 0.9, n)
    a0 = a.copy()
    assert not B.limit_qp_into(a, True, J, lo, up, qws)
    assert np.array_equal(a, a0)
    a = np.linspace(-3.0, 3.0, n)
    assert B.limit_qp_into(a, False, J, lo, up, qws)
    np.testing.assert_array_equal(a, np.clip(np.linspace(-3.0, 3.0, n), -1, 1))
    a = np.linspace(-3.0, 3.0, n)
    assert B.limit_qp_into(a, True, J, lo, up, qws)
    np.testing.assert_allclose(a, _proxqp(J, np.linspace(-3.0, 3.0, n), lo, up), atol=1e-9)


def test_the_fused_workspace_holds_the_qp_workspace() -> None:
    """The fused run's ``qp_ws`` field (vsasfm.core.layout.SIM_WORK) is the size the solver
    asks for, for every number of joints."""
    from vsasfm.core.boxqp import limit_qp_workspace_size
    from vsasfm.core.layout import SIM_WORK

    for n in range(1, 10):
        buf = np.zeros(SIM_WORK.size(4, n, n))
        assert SIM_WORK.views(buf, 4, n, n).qp_ws.shape == (limit_qp_workspace_size(n),)
