"""Loading the cached kernels without numba's registries (``vsasfm.core.cache``).

numba refreshes its whole target context before it loads a cached kernel; the kernels of
vsasfm are loaded with the NRT initialized instead. These tests check, in fresh interpreters
(the state under test is a process's first use of numba), that a run whose kernels are all
cached refreshes nothing and gives the trace numba's own loading gives, and that every
symbol the cached object code leaves undefined is known to the JIT linker once the NRT is
initialized (a symbol only a registry registers would abort the process at load).
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from vsasfm.core import cache

pytestmark = pytest.mark.skipif(not cache.LIGHT_LOAD or cache.NUMBA_CACHE_DIR is None,
                                reason="numba's loading is not the one the light load replaces, "
                                       "or no writable cache folder")

#: a short default run (fused engine, ideal sensing) and one of the primitives' engine, in
#: a fresh interpreter; prints the target context's refreshes and a digest of the traces
_RUN = r"""
import hashlib, json, sys
from numba.core import base
from vsasfm.core import cache
if sys.argv[1] == "numba":
    cache.Cache.load_overload = cache._numba_load_overload
calls = []
_refresh = base.BaseContext.refresh
def refresh(self):
    calls.append(1)
    _refresh(self)
base.BaseContext.refresh = refresh
from pathlib import Path
import vsasfm
from vsasfm.sim.config import load
from vsasfm.sim.simulator import simulate
sphere = Path(vsasfm.__file__).parent / "configs" / "primitive_sphere.toml"
h = hashlib.sha256()
for path, over in ((None, ['sensing.mode="ideal"', "run.duration_s=2.0"]),
                   (sphere, ['sensing.mode="ideal"', "run.duration_s=1.0"])):
    res = simulate(load(path, overrides=over))
    for k in sorted(res.trace):
        h.update(k.encode())
        h.update(res.trace[k].tobytes())
print(json.dumps({"refreshes": len(calls), "digest": h.hexdigest()}))
"""


def _run(mode: str) -> dict[str, object]:
    out = subprocess.run([sys.executable, "-c", _RUN, mode], capture_output=True, text=True,
                         timeout=900, env=dict(os.environ))
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_run_of_cached_kernels_refreshes_nothing_and_matches_numbas_own_loading() -> None:
    first = _run("light")  # (compiles what is not cached yet: that refreshes, as numba does)
    light = _run("light")
    numba_own = _run("numba")
    assert light["refreshes"] == 0
    assert numba_own["refreshes"] > 0  # numba's loading refreshes before every load
    assert light["digest"] == first["digest"] == numba_own["digest"]


def _undefined_symbols(elf: bytes) -> set[str]:
    """The undefined symbols of an ELF64 little-endian relocatable object (its .symtab)."""
    assert elf[:4] == b"\x7fELF" and elf[4] == 2 and elf[5] == 1, "not an ELF64 LE object"
    shoff, = struct.unpack_from("<Q", elf, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", elf, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", elf, shoff + i * shentsize)
                for i in range(shnum)]
    names: set[str] = set()
    for sh in sections:
        if sh[1] != 2:  # SHT_SYMTAB
            continue
        strtab = sections[sh[6]]  # sh_link: its string table
        for off in range(sh[4], sh[4] + sh[5], sh[9]):  # sh_offset, sh_size, sh_entsize
            st_name, st_info, _, st_shndx = struct.unpack_from("<IBBH", elf, off)
            if st_shndx == 0 and st_name and (st_info >> 4) in (1, 2):  # UND, GLOBAL/WEAK
                start = strtab[4] + st_name
                names.add(elf[start:elf.index(b"\0", start)].decode())
    return names


def _objects(obj: object, depth: int = 0):
    if isinstance(obj, bytes) and obj[:4] == b"\x7fELF":
        yield obj
    elif isinstance(obj, (tuple, list)) and depth < 8:
        for x in obj:
            yield from _objects(x, depth + 1)
    elif isinstance(obj, dict) and depth < 8:
        for x in obj.values():
            yield from _objects(x, depth + 1)


_SYMBOLS = r"""
import json, sys
import llvmlite.binding as ll
from numba.core.registry import cpu_target
from numba.core.runtime import rtsys
import vsasfm.core  # noqa: F401 - what a command imports before its first kernel
rtsys.initialize(cpu_target.target_context)  # all the light load does
names = json.loads(sys.stdin.read())
print(json.dumps(sorted(n for n in names if not ll.address_of_symbol(n))))
"""


def test_cached_object_code_needs_only_what_the_nrt_and_numbas_helpers_define() -> None:
    """Every undefined symbol of every cached kernel of this source resolves in a fresh
    interpreter where only the NRT was initialized (the light load's state)."""
    import pickle

    _run("light")  # the kernels of a run are in the cache (compiled now if they were not)
    files = sorted(Path(str(cache.NUMBA_CACHE_DIR)).glob("*.nbc"))
    assert files, "no cached kernel"
    needed: set[str] = set()
    n_obj = 0
    for f in files:
        try:
            payload = pickle.loads(f.read_bytes())
        except Exception:  # noqa: BLE001 - a file being written by another process
            continue
        for elf in _objects(payload):
            n_obj += 1
            needed |= _undefined_symbols(elf)
    assert n_obj > 0 and "NRT_MemInfo_call_dtor" in needed
    out = subprocess.run([sys.executable, "-c", _SYMBOLS], input=json.dumps(sorted(needed)),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads(out.stdout) == [], "symbols the light load leaves unresolved"


def test_undefined_symbols_of_an_elf_object() -> None:
    """The ELF reader on an object compiled here: it finds the symbol the code calls."""
    import llvmlite.binding as ll

    ll.initialize_native_target()
    ll.initialize_native_asmprinter()
    mod = ll.parse_assembly("declare double @vsasfm_probe(double)\n"
                            "define double @f(double %x) {\n"
                            "  %y = call double @vsasfm_probe(double %x)\n  ret double %y\n}\n")
    tm = ll.Target.from_default_triple().create_target_machine(reloc="pic", codemodel="default")
    und = _undefined_symbols(tm.emit_object(mod))
    assert "vsasfm_probe" in und and "f" not in und
