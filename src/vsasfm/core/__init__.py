"""The compiled core: every formula of the 1 kHz loop, once, as numba kernels.

The kernels live in flat files by role (see :mod:`vsasfm.core.kernels`, which re-exports
their public names); the NumPy-facing API (:mod:`vsasfm.features`, :mod:`vsasfm.estimation`,
:mod:`vsasfm.control`, :mod:`vsasfm.robots`, :mod:`vsasfm.loop`) validates its inputs and
calls them; both simulator engines call them too. The readable NumPy forms of the same
formulas live in ``tests/oracle.py`` as test oracles only.

:mod:`vsasfm.core.pack` turns the frozen parameter objects (gains, observer, robot) into
the packed vectors the kernels take.

Compiled kernels are cached on disk by content (:mod:`vsasfm.core.cache`: one folder per
hash of the core's sources, shared by every checkout and environment of the same source on
a machine); a kernel is compiled (or loaded) the first time it is called, so importing
compiles nothing.
"""

from __future__ import annotations

# first: the cache locator is installed before any kernel is decorated
from .cache import NUMBA_CACHE_DIR, source_hash

# isort: split
from . import kernels as kernels

__all__ = ["NUMBA_CACHE_DIR", "kernels", "source_hash"]
