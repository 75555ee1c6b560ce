"""The end of a ``vsasfm`` command's process (:func:`exit_now`)."""

from __future__ import annotations

import atexit
import os
import sys
import threading


def exit_now(code: int) -> None:
    """End the process with ``code`` without the interpreter's teardown, which frees every
    object of every module one by one: 0.55-0.8 s measured after a ``vsasfm run`` (numba's
    and LLVM's objects, matplotlib's), a fifth of the command once the kernels are compiled.
    What the teardown does that matters is done first: the ``atexit`` handlers (logging's
    flush, multiprocessing's), then stdout and stderr flushed. The ordinary exit when
    something else could still need the teardown: another thread that is not a daemon,
    CPython's ``atexit._run_exitfuncs`` missing, or stdout or stderr failing to flush (a
    closed pipe: the ordinary exit reports it)."""
    run_handlers = getattr(atexit, "_run_exitfuncs", None)
    others = [t for t in threading.enumerate()
              if t is not threading.main_thread() and not t.daemon]
    if run_handlers is None or others:
        sys.exit(code)
    run_handlers()
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):
        sys.exit(code)
    os._exit(code)
