"""The commands that only read or print the configuration load no numba.

``vsasfm --help``, ``vsasfm scenarios``, ``vsasfm config --list`` and the validation of a
configuration (``vsasfm config``) answer in well under a second: they import neither the
compiled core nor numba (importing numba alone costs about 0.4 s). Each command runs in a
fresh interpreter that reports, as it exits, whether numba was imported.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = str(Path(__file__).resolve().parents[1] / "src")

#: Runs ``vsasfm ARGS`` in-process, then prints on its last stderr line the heavy modules
#: imported (whatever the exit: a usage error and --help leave through SystemExit).
_WRAPPER = """
import atexit, sys
atexit.register(lambda: sys.stderr.write(
    "\\nLOADED=" + ",".join(m for m in ("numba", "llvmlite", "vsasfm.core") if m in sys.modules)
    + "\\n"))
from vsasfm.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _run(args: list[str]) -> tuple[int, str, list[str]]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, "-c", _WRAPPER, *args], capture_output=True, text=True,
                       env=env, timeout=120)
    last = r.stderr.rstrip().splitlines()[-1]
    assert last.startswith("LOADED="), r.stderr
    loaded = [m for m in last[len("LOADED="):].split(",") if m]
    return r.returncode, r.stdout, loaded


@pytest.mark.parametrize("args, code, says", [
    (["--help"], 0, "scenarios"),
    (["scenarios"], 0, "default"),
    (["config", "--list"], 0, "gains.k_p"),
    (["config", "--list", "--markdown"], 0, "gains.k_p"),
    (["config", "--scenario", "default"], 0, "[gains]"),
    (["config", "--scenario", "panda", "--set", "active.strategy=\"normalized\""], 0,
     "normalized"),
])
def test_command_loads_no_numba(args: list[str], code: int, says: str) -> None:
    rc, out, loaded = _run(args)
    assert rc == code
    assert says in out
    assert loaded == []


def test_configuration_error_loads_no_numba() -> None:
    rc, out, loaded = _run(["config", "--scenario", "default", "--set", "gains.k_p=-1"])
    assert rc == 2 and out == ""
    assert loaded == []
