"""What vsasfm asks of the operating system in more than one place: the CPUs this process
may run on, and libc's ``prctl`` (Linux)."""

from __future__ import annotations

import os
import sys
from typing import Any


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask; the machine's count where the
    system has no such mask)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def libc_prctl() -> Any:
    """libc's ``prctl`` (``None``: not Linux, or no libc to call)."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
