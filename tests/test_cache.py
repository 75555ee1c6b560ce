"""The compile cache and the faster inlining of vsasfm.core.cache: the scope copy keeps the
original scope untouched, is installed only while a kernel of vsasfm compiles, and the
compiled result is the one numba's own copy gives."""

from __future__ import annotations

import copy

import numba
import numpy as np
from numba.core import event
from numba.core import ir as numba_ir

from vsasfm.core import cache


def test_the_scope_copy_leaves_the_original_scope_alone() -> None:
    assert cache._FAST_COPY, "numba's Scope changed: the faster copy is not installed"
    loc = numba_ir.Loc("probe", 1)
    s = numba_ir.Scope(None, loc)
    s.define("a", loc)
    s.redefine("a", loc)
    c = cache._scope_copy(s, {})
    c.redefine("a", loc)
    c.redefine("b", loc)
    assert sorted(s.localvars._con) == ["a", "a.1"]
    assert sorted(c.localvars._con) == ["a", "a.1", "a.2", "b"]
    assert dict(s.redefined) == {"a": 1} and dict(c.redefined) == {"a": 2}
    assert s.var_redefinitions["a"] == {"a.1"}


def _probe_pair() -> tuple[object, object]:
    """The same kernel twice, one seen as vsasfm's (its module), with an inlined callee."""
    src = (
        "def callee(x, y):\n"
        "    acc = 0.0\n"
        "    for i in range(x.shape[0]):\n"
        "        if x[i] > y:\n"
        "            acc += x[i] * y\n"
        "        else:\n"
        "            acc -= x[i]\n"
        "    return acc\n"
        "def outer(x, y):\n"
        "    return callee(x, y) + callee(x, 2.0 * y)\n")
    out = []
    for mod in ("vsasfm._cache_probe", "elsewhere_probe"):
        ns: dict[str, object] = {"__name__": mod}
        exec(compile(src, f"<{mod}>", "exec"), ns)
        ns["callee"] = numba.njit(inline="always")(ns["callee"])
        out.append(numba.njit(ns["outer"]))
    return out[0], out[1]


def test_installed_only_while_a_kernel_of_vsasfm_compiles() -> None:
    seen: list[bool] = []

    class Probe(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            seen.append(numba_ir.Scope.__dict__.get("__deepcopy__") is cache._scope_copy)

        def on_end(self, ev: event.Event) -> None:
            pass

    ours, theirs = _probe_pair()
    probe = Probe()
    event.register("numba:compile", probe)
    try:
        x = np.linspace(-1.0, 2.0, 17)
        a = ours(x, 0.3)
        b = theirs(x, 0.3)
    finally:
        event.unregister("numba:compile", probe)
    assert a == b  # the same compiled arithmetic
    assert seen and seen[0] is True and seen[-1] is False
    assert "__deepcopy__" not in numba_ir.Scope.__dict__


def test_deepcopy_of_an_ir_block_with_the_faster_copy() -> None:
    """A block copied under the faster copy holds new statements on a new scope."""
    ours, _ = _probe_pair()
    func_ir = numba.core.compiler.run_frontend(ours.py_func)
    blk = next(iter(func_ir.blocks.values()))
    cache._fast_copy(True)
    try:
        new = copy.deepcopy(blk)
    finally:
        cache._fast_copy(False)
    assert new is not blk and new.scope is not blk.scope
    assert [str(s) for s in new.body] == [str(s) for s in blk.body]
    assert new.scope.localvars._con.keys() == blk.scope.localvars._con.keys()


def test_a_kernel_that_cannot_be_cached_is_a_warning_not_a_crash() -> None:
    """numba warns, naming the source file, about a compiled result it cannot cache (dynamic
    globals, lifted loops); with the content-keyed locator that warning must still work."""
    import warnings
    from types import SimpleNamespace

    from numba.core.caching import CompileResultCacheImpl
    from numba.core.errors import NumbaWarning

    from vsasfm.core import point

    if cache.NUMBA_CACHE_DIR is None:
        import pytest

        pytest.skip("no writable cache folder")
    impl = CompileResultCacheImpl(point.project_into.py_func)
    assert isinstance(impl.locator, cache.ContentLocator)
    cres = SimpleNamespace(lifted=(), library=SimpleNamespace(has_dynamic_globals=True),
                           fndesc=SimpleNamespace(qualname="vsasfm.core.point.project_into"))
    with warnings.catch_warnings(record=True) as got:
        warnings.simplefilter("always")
        assert impl.check_cachable(cres) is False
    assert any(issubclass(w.category, NumbaWarning) and "project_into" in str(w.message)
               and w.filename.endswith("point.py") for w in got)


def test_kernels_of_another_optimization_level_are_cached_apart(tmp_path) -> None:
    """NUMBA_OPT=1 and NUMBA_BOUNDSCHECK=1 give their own cache folders: numba's cache key
    does not include them, so sharing one folder would serve their code to a default run."""
    import os
    import subprocess
    import sys

    def folder(**env: str) -> str:
        e = {k: v for k, v in os.environ.items() if k not in ("NUMBA_OPT", "NUMBA_BOUNDSCHECK")}
        e.update(env, VSASFM_NUMBA_BASE=str(tmp_path))
        return subprocess.run(
            [sys.executable, "-c", "from vsasfm.core import cache; print(cache.NUMBA_CACHE_DIR)"],
            env=e, capture_output=True, text=True, check=True).stdout.strip()

    default, opt1, bc = folder(), folder(NUMBA_OPT="1"), folder(NUMBA_BOUNDSCHECK="1")
    assert len({default, opt1, bc}) == 3
    assert opt1 == default + "-opt1" and bc == default + "-boundscheck"
