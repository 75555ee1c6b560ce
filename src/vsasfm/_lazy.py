"""Names of a package imported on first use (PEP 562), so that importing one light module
of the package (the configuration's defaults) loads nothing heavy (numba)."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_getattr(package: str, table: dict[str, str]) -> Callable[[str], Any]:
    """The module ``__getattr__`` of ``package``: the name ``n`` from its submodule
    ``table[n]``, imported then; ``AttributeError`` for a name not in ``table``."""

    def __getattr__(name: str) -> Any:
        mod = table.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{mod}"), name)

    return __getattr__
