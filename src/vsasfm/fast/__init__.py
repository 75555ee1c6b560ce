"""Fast path: numba kernels of the 1 kHz loop and a fused closed-loop simulator.

The readable NumPy implementation (:mod:`vsasfm.features`, :mod:`vsasfm.estimation`,
:mod:`vsasfm.control`, :mod:`vsasfm.loop`, :mod:`vsasfm.sim.simulator`) is the reference;
this package computes the same quantities (bit-identical where the reference does not go
through BLAS/LAPACK, to roundoff elsewhere; see ``tests/test_fast.py``):

- :mod:`vsasfm.fast.kernels`: ``@njit(cache=True)`` kernels on packed parameters;
- :mod:`vsasfm.fast.sim`: :func:`~vsasfm.fast.sim.simulate_fast`, one whole run of the
  kinematic plant with ``ideal`` or ``camera`` sensing in one compiled loop, returning the
  same :class:`~vsasfm.sim.simulator.RunResult` as the reference. ``simulate()`` dispatches
  to it when ``run.engine = "fast"`` (the default) and the configuration is eligible.

This package imports numba (about 0.5 s). Import it lazily (inside functions) from code
that must start fast, such as the command line.

Numba cache
-----------
Compiled kernels are cached on disk (``cache=True``) in ``__pycache__`` next to the sources.
When that directory is not writable (read-only site-packages) and ``NUMBA_CACHE_DIR`` is not
set, it is pointed at ``$XDG_CACHE_HOME/vsasfm/numba`` (``~/.cache/vsasfm/numba``) or, failing
that, at a per-user directory under the system temporary directory, before numba is
imported.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np


def _writable_dir(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def _ensure_numba_cache_dir() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` if the in-tree cache is not writable; return the choice."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    if _writable_dir(Path(__file__).resolve().parent / "__pycache__"):
        return None
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    for cand in (Path(xdg) / "vsasfm" / "numba",
                 Path(tempfile.gettempdir()) / f"vsasfm-numba-{uid}"):
        if _writable_dir(cand):
            os.environ["NUMBA_CACHE_DIR"] = str(cand)
            if "numba" in sys.modules:  # already imported: numba reads config.CACHE_DIR
                import numba

                numba.config.CACHE_DIR = str(cand)
            return str(cand)
    return None


NUMBA_CACHE_DIR = _ensure_numba_cache_dir()

from . import kernels as kernels  # noqa: E402  (after the cache directory is settled)

K = kernels


def pack_robot(robot) -> np.ndarray:
    """Packed robot vector ``rp`` (:data:`kernels.R_SIZE`) of an Afma6 or a FreeCamera."""
    rp = np.zeros(K.R_SIZE)
    if robot.name == "free":
        rp[K.R_KIND] = K.ROBOT_FREE
        return rp
    if robot.name != "afma6":
        raise ValueError(f"robot {robot.name!r}: the fast path knows 'afma6' and 'free'")
    rp[K.R_KIND] = K.ROBOT_AFMA6
    rp[K.R_COUPL] = robot.coupl_56
    rp[K.R_LONG] = robot.long_56
    rp[K.R_CVE:K.R_CVE + 36] = np.asarray(robot.cVe(), dtype=np.float64).ravel()
    rp[K.R_EMC:K.R_EMC + 16] = np.asarray(robot.eMc, dtype=np.float64).ravel()
    rp[K.R_QMIN:K.R_QMIN + 6] = robot.q_min
    rp[K.R_QMAX:K.R_QMAX + 6] = robot.q_max
    return rp


def pack_gains(gains) -> np.ndarray:
    """Packed gains ``g`` (:data:`kernels.G_SIZE`) of a :class:`~vsasfm.control.gains.Gains`."""
    g = np.empty(K.G_SIZE)
    g[K.G_KP] = gains.k_p
    g[K.G_KV] = gains.k_v
    g[K.G_KD1] = gains.k_d1
    g[K.G_KD2] = gains.k_d2
    g[K.G_KSIGMA] = gains.k_sigma
    g[K.G_NUT] = gains.nu_T
    g[K.G_NUBART] = gains.nu_bar_T
    g[K.G_DELTAT] = gains.delta_T
    g[K.G_STEEP] = gains.lambda_steepness
    g[K.G_EPSNORM] = gains.eps_norm
    g[K.G_EPSNU] = gains.eps_nu
    g[K.G_RCOND] = gains.pinv_rcond
    return g


def pack_observer(observer) -> tuple[np.ndarray, int, int]:
    """``(op, h_mode, integrator)`` of an :class:`~vsasfm.estimation.observer.ActiveSfMObserver`."""
    op = np.empty(K.O_SIZE)
    op[K.O_ALPHA] = observer.alpha
    op[K.O_HMIN] = observer.h_min
    op[K.O_HCONST] = observer.h_const
    op[K.O_CHIMIN] = observer.chi_min
    op[K.O_CHIMAX] = observer.chi_max
    h_mode = K.H_CONSTANT if observer.h_mode == "constant" else K.H_CRITICAL
    integ = K.INT_RK4 if observer.integrator == "rk4" else K.INT_EULER
    return op, h_mode, integ


def strategy_code(controller) -> tuple[int, bool]:
    """``(strategy, skip_phase2)`` codes of a :class:`SecondOrderController`."""
    strat = K.STRAT_CLASSICAL if controller.strategy == "classical" else K.STRAT_THREE_PHASE
    return strat, bool(controller.skip_phase2)


__all__ = ["NUMBA_CACHE_DIR", "kernels", "pack_gains", "pack_observer", "pack_robot",
           "strategy_code"]
