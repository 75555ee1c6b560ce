"""Where the compiled kernels are cached, keyed by content, and the note when compiling.

Why a locator of our own
------------------------
numba caches a kernel (``cache=True``) in a folder named after the *path* of its source
directory and stamps it with a hash of its own source file only. Two consequences: every
clone and every virtual environment on one machine compiles everything again (a new path),
and a kernel that calls a kernel of another file keeps a stale copy of the callee after an
edit of that file. Both are avoided here: :class:`ContentLocator` stores every kernel of
:mod:`vsasfm.core` in one folder named after a hash of the *content* of all the core's files
that define kernels (:func:`source_hash`), with that hash as the source stamp. Any edit of
any of them moves to a new folder (nothing stale); two checkouts of the same source share one folder
(nothing compiled twice). The path is nowhere in the key.

The folder is ``<base>/<hash>``: ``<base>`` is ``VSASFM_NUMBA_BASE`` or ``NUMBA_CACHE_DIR``
if the user set one, else ``$XDG_CACHE_HOME/vsasfm/numba`` (``~/.cache/vsasfm/numba``), else
a per-user folder of the system temporary directory; no writable base: no disk cache (the
kernels still run, compiled in memory).

Faster inlining
---------------
The loop's composite steps are inlined at numba's IR level (``inline="always"``): numba
copies a callee's IR at every call site it inlines, block by block, each block with its own
deep copy of the callee's whole variable scope (every variable and its location), a cost of
(blocks x variables) per inlined call, most of the compile time of the fused run (the
cProfile of a cold ``vsasfm run``: 63 % in ``copy.deepcopy`` under
``InlineWorker.inline_ir``). While a kernel of vsasfm compiles, :func:`_scope_copy` stands
in for that deep copy of a scope: a new scope with its own containers (the inliner redefines
names in the copy, never in the original) sharing the variables themselves, which numba
never mutates (it replaces them). The compiled code is the same (the paper's runs replay
bit-identical); only the time to compile changes: a cold ``vsasfm run`` compiled in 154 s
of CPU instead of 241 s (with the rarely-run branches called instead of inlined, 117 s).
Installed only while a kernel of vsasfm compiles, and only if numba's ``Scope`` is the one
it was written for (else numba's own copy runs).

Loading without numba's registries
----------------------------------
Before it loads any cached kernel, numba refreshes its whole target context: it imports and
installs every lowering and typing registry it has (NumPy's ufuncs, random generators,
typed containers, jitclasses, ...), 0.6-0.8 s of a command's first kernel call on the 2-core
machine, a quarter of a second clone's whole ``vsasfm run``. A loaded kernel needs none of
them: its object code leaves undefined only the NRT's functions, numba's C helpers, libm and
the Python C API (``nm -u`` on the cached object code of every kernel), which numba's
context defines when it is made, but for the NRT. :func:`_load_overload` therefore loads
the kernels of :class:`ContentLocator` with the NRT initialized instead of the context
refreshed; any compile still refreshes it whole (numba's compiler does so when it starts),
and every other function keeps numba's own loading. Installed only if numba's
``Cache.load_overload`` is the one it was written for (:data:`LIGHT_LOAD`).
``tests/test_cache_load.py`` runs cached kernels in fresh interpreters: no refresh, the
traces of numba's own loading, and every undefined symbol of the cache resolved.

The compile note
----------------
numba announces a compilation (an event ``numba:compile``) only on a cache miss. The
listener installed here turns the first miss of a process into one note (through
:func:`set_notifier`: the CLI prints it on stderr; the library logs it on the ``vsasfm``
logger) with an estimate of how long, and keeps the total time spent compiling
(:func:`compile_seconds`), which the progress bar leaves out of its ETA.
"""

from __future__ import annotations

import copy
import hashlib
import logging
import os
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

from numba.core import config as numba_config
from numba.core import event
from numba.core import ir as numba_ir
from numba.core.caching import Cache, CompileResultCacheImpl, _CacheLocator
from numba.core.runtime import rtsys

_CORE_DIR = Path(__file__).resolve().parent
#: kernels outside the core cached the same way (the benchmark kernels of ``vsasfm bench``)
_EXTRA = (_CORE_DIR.parent / "bench_kernels.py",)
#: files of the core that define no kernel (their edits compile nothing again)
_NO_KERNELS = ("__init__.py", "cache.py", "kernels.py", "pack.py")

#: measured compile time of the kernels a first command uses, s: ``vsasfm run`` (default
#: scenario, ideal sensing: the fused engine's multi-rate run with the loop tick inlined, the
#: box QP, the layouts' carves), a fresh clone with an empty cache: 110 s wall at a load of
#: 1.2-1.7 on the 2-core machine (117 s of CPU; 241 s before the scope copy and the
#: rarely-run branches called, not inlined). Scaled by the load in :func:`compile_estimate_s`
COMPILE_QUIET_S = 110.0


def source_hash() -> str:
    """Hash (16 hex digits) of the content of the files that define kernels: those of
    :mod:`vsasfm.core` (but the re-exports, the packing and this file) and the benchmark
    kernels."""
    h = hashlib.sha256()
    core = [p for p in sorted(_CORE_DIR.glob("*.py")) if p.name not in _NO_KERNELS]
    for p in [*core, *(e for e in _EXTRA if e.is_file())]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _writable_dir(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def _cache_dir(key: str) -> str | None:
    user = os.environ.get("VSASFM_NUMBA_BASE") or os.environ.get("NUMBA_CACHE_DIR")
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    bases = [Path(user)] if user else []
    bases += [Path(xdg) / "vsasfm" / "numba", Path(tempfile.gettempdir()) / f"vsasfm-numba-{uid}"]
    for base in bases:
        cand = base / key
        if _writable_dir(cand):
            return str(cand)
    return None


SOURCE_HASH = source_hash()
#: the folder of the compiled kernels of this source (``None``: no writable place); kernels
#: compiled with bounds checking (``NUMBA_BOUNDSCHECK=1``, the core's tests in CI) or at
#: another LLVM optimization level than numba's default 3 (``NUMBA_OPT``) apart, since
#: numba's cache key tells neither from the others (a benchmark would time them silently)
_BOUNDSCHECK = bool(getattr(numba_config, "BOUNDSCHECK", None))
_OPT = int(getattr(numba_config, "OPT", 3))
NUMBA_CACHE_DIR = _cache_dir(SOURCE_HASH + ("-boundscheck" if _BOUNDSCHECK else "")
                             + ("" if _OPT == 3 else f"-opt{_OPT}"))


class ContentLocator(_CacheLocator):
    """numba cache locator of the kernels of :mod:`vsasfm.core`: the folder
    :data:`NUMBA_CACHE_DIR` (keyed by content), the stamp :data:`SOURCE_HASH`; any other
    function is left to numba's own locators."""

    def __init__(self, py_func: Callable[..., object], py_file: str) -> None:
        self._lineno = py_func.__code__.co_firstlineno
        # numba names the source file in its warning about a kernel it cannot cache
        self._py_file = py_file

    def get_cache_path(self) -> str:
        assert NUMBA_CACHE_DIR is not None
        return NUMBA_CACHE_DIR

    def get_source_stamp(self) -> str:
        return SOURCE_HASH

    def get_disambiguator(self) -> str:
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func: Callable[..., object],
                      py_file: str) -> ContentLocator | None:
        if NUMBA_CACHE_DIR is None:
            return None
        try:
            f = Path(py_file).resolve()
            if f.parent != _CORE_DIR and f not in _EXTRA:
                return None
        except OSError:
            return None
        self = cls(py_func, py_file)
        try:
            self.ensure_cache_path()
        except OSError:
            return None
        return self


if ContentLocator not in CompileResultCacheImpl._locator_classes:
    CompileResultCacheImpl._locator_classes = [ContentLocator,
                                               *CompileResultCacheImpl._locator_classes]


# ----------------------------------------------------------------------------- loading
_numba_load_overload = Cache.load_overload


def _load_overload(self: Any, sig: Any, target_context: Any) -> Any:
    """``Cache.load_overload`` for the kernels of :class:`ContentLocator`: the NRT
    initialized instead of the target context refreshed (see the module's docstring);
    numba's own for any other function."""
    if not isinstance(getattr(self._impl, "locator", None), ContentLocator):
        return _numba_load_overload(self, sig, target_context)
    rtsys.initialize(target_context)
    with self._guard_against_spurious_io_errors():
        return self._load_overload(sig, target_context)


def _light_load_applies() -> bool:
    """Whether numba's ``Cache.load_overload`` is the one :func:`_load_overload` was
    written for: refresh the target context, then load in the guard against spurious I/O
    errors."""
    code = getattr(_numba_load_overload, "__code__", None)
    return (code is not None and code.co_names == ("refresh", "_guard_against_spurious_io_errors",
                                                    "_load_overload")
            and hasattr(Cache, "_guard_against_spurious_io_errors")
            and hasattr(Cache, "_load_overload") and hasattr(rtsys, "initialize"))


LIGHT_LOAD = _light_load_applies()
if LIGHT_LOAD:
    Cache.load_overload = _load_overload  # type: ignore[method-assign]


# ----------------------------------------------------------------------------- inlining
_SCOPE_FIELDS = {"parent", "localvars", "loc", "redefined", "var_redefinitions"}


def _scope_copy(self: Any, memo: dict[int, Any]) -> Any:
    """A copy of a numba IR ``Scope`` for ``copy.deepcopy``: new containers, the same
    (immutable) variables; see the module's docstring."""
    new = numba_ir.Scope.__new__(numba_ir.Scope)
    memo[id(self)] = new
    new.parent = copy.deepcopy(self.parent, memo)
    new.localvars = numba_ir.VarMap()
    new.localvars._con = dict(self.localvars._con)
    new.loc = self.loc
    new.redefined = defaultdict(int, self.redefined)
    new.var_redefinitions = defaultdict(set, {k: set(v)
                                              for k, v in self.var_redefinitions.items()})
    return new


def _scope_copy_applies() -> bool:
    """Whether numba's ``Scope`` is the one :func:`_scope_copy` was written for."""
    try:
        probe = numba_ir.Scope(None, numba_ir.Loc("vsasfm", 0))
    except Exception:  # noqa: BLE001 - another numba: leave its copy alone
        return False
    return (set(vars(probe)) == _SCOPE_FIELDS and isinstance(probe.localvars, numba_ir.VarMap)
            and hasattr(probe.localvars, "_con")
            and "__deepcopy__" not in numba_ir.Scope.__dict__)


_FAST_COPY = _scope_copy_applies()
def _fast_copy(on: bool) -> None:
    """Install (``on``) or remove the faster scope copy."""
    if not _FAST_COPY:
        return
    if on:
        numba_ir.Scope.__deepcopy__ = _scope_copy  # type: ignore[attr-defined]
    elif numba_ir.Scope.__dict__.get("__deepcopy__") is _scope_copy:
        del numba_ir.Scope.__deepcopy__  # type: ignore[attr-defined]


# ----------------------------------------------------------------------------- the note
_log = logging.getLogger("vsasfm")


def compile_estimate_s() -> float:
    """The expected compile time of a first command, s: :data:`COMPILE_QUIET_S` times the
    load per core (at least 1)."""
    try:
        load = os.getloadavg()[0] / (os.cpu_count() or 1)
    except OSError:
        load = 1.0
    return COMPILE_QUIET_S * max(1.0, load + 0.5)


def note_text() -> str:
    """The compile note: what happens, roughly how long, and that it happens once."""
    est = compile_estimate_s()
    when = f"about {est:.0f} s" if est < 90 else f"about {est / 60:.0f} min"
    load = ""
    try:
        la = os.getloadavg()[0]
        if la > (os.cpu_count() or 1):
            load = f" at the current load {la:.1f}"
    except OSError:
        pass
    return (f"vsasfm: compiling the kernels this command uses ({when}{load}; once per "
            "machine, cached for every later run)")


def _log_note(text: str) -> None:
    _log.info(text)


_notifier: Callable[[str], None] = _log_note
_lock = threading.Lock()
_noted = False
_depth = 0
_t_start = 0.0
_total = 0.0


def set_notifier(fn: Callable[[str], None] | None) -> None:
    """Where the compile note goes (``None``: the ``vsasfm`` logger, the default)."""
    global _notifier
    _notifier = fn if fn is not None else _log_note


def compile_seconds() -> float:
    """Seconds this process has spent compiling kernels (a compilation under way counted
    up to now)."""
    with _lock:
        return _total + (time.perf_counter() - _t_start if _depth else 0.0)


_ours = 0  # compilations of vsasfm's kernels under way (the fast scope copy is on)


def _is_ours(ev: event.Event) -> bool:
    disp = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
    mod = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
    return mod.startswith("vsasfm.")


class _CompileListener(event.Listener):
    def on_start(self, ev: event.Event) -> None:
        global _depth, _t_start, _noted, _ours
        ours = _is_ours(ev)
        note = False
        with _lock:
            if _depth == 0:
                _t_start = time.perf_counter()
            _depth += 1
            if ours:
                _ours += 1
                if _ours == 1:
                    _fast_copy(True)
            if not _noted and ours:
                _noted = note = True
        if note:
            _notifier(note_text())

    def on_end(self, ev: event.Event) -> None:
        global _depth, _total, _ours
        ours = _is_ours(ev)
        with _lock:
            _depth -= 1
            if _depth == 0:
                _total += time.perf_counter() - _t_start
            if ours:
                _ours -= 1
                if _ours == 0:
                    _fast_copy(False)


event.register("numba:compile", _CompileListener())

if NUMBA_CACHE_DIR is not None:  # worker processes settle on the same base
    os.environ.setdefault("VSASFM_NUMBA_BASE", str(Path(NUMBA_CACHE_DIR).parent))
