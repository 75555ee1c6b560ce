"""Output folders that never lose a user's files (one module for every command that writes).

A folder written by vsasfm carries a marker, :data:`MARKER` (``.vsasfm.json``), naming its
``kind`` (``"paper"``, ``"run"``, ``"sweep"``, ``"study"``, ``"record"``, ...) and the
top-level ``entries`` vsasfm wrote there. The rules, checked before anything is simulated:

- a path that does not exist (its parents are created), or an empty folder: written;
- a vsasfm output of the same kind: its recorded entries are replaced (``existing =
  "replace"``, e.g. ``vsasfm paper`` run again into the same folder), refused (``"refuse"``,
  a sweep without ``--resume``) or kept and written into (``"keep"``, ``--resume``); any
  other file a user put there is kept;
- anything else that is not empty (no marker, or the marker of another kind): refused with a
  one-line :class:`~vsasfm.errors.ConfigError`, unless ``force``: then only the entries a
  vsasfm marker records are removed, and a file vsasfm did not write is never deleted or
  overwritten (a name clash is refused, before the run when the command names its entries);
- not usable at all: a file, a dangling symbolic link or one to a file, a parent that is a
  file, a folder that cannot be written: refused.

Whole outputs are written into a hidden temporary sibling (``.NAME.vsasfm-tmp-*``) and moved
into place when complete (:func:`output_folder`); an error or an interrupt removes the
sibling (and the parents it created), so a failed start leaves nothing behind. Outputs that
grow in place and resume (sweeps) use :func:`prepare_in_place` and :func:`discard_created`.

Usage::

    with output_folder(out, "paper", force) as tmp:
        ...  # simulate, then write files into tmp
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .errors import ConfigError

#: The marker file of a vsasfm output folder.
MARKER = ".vsasfm.json"
_TMP_TAG = ".vsasfm-tmp-"


@dataclass
class Target:
    """A checked output folder (see :func:`check_output_folder`)."""

    path: Path  # resolved (a symbolic link to a folder: the folder)
    kind: str
    state: str  # "new" | "empty" | "own" (same kind) | "forced" (force over another)
    owned: list[str] = field(default_factory=list)  # entries of the old marker present
    foreign: list[str] = field(default_factory=list)  # entries vsasfm did not write
    created_parents: list[Path] = field(default_factory=list)


def read_marker(path: str | Path) -> dict[str, Any] | None:
    """The marker of ``path`` (``None``: not a vsasfm output, or an unreadable marker)."""
    m = Path(path) / MARKER
    try:
        data = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("kind"), str):
        return None
    ent = data.get("entries")
    data["entries"] = [e for e in ent if isinstance(e, str) and e and "/" not in e
                       and e not in (".", "..", MARKER)] if isinstance(ent, list) else []
    return data


def _legacy(p: Path) -> tuple[str | None, list[str]]:
    """``(kind, entries)`` of an output written before markers existed (``(None, [])`` if
    it is not one): a sweep (``sweep.json`` beside ``manifest.json`` and ``runs/``, so a
    long sweep can still be resumed), a paper (``summary.json`` with ``runs`` and
    ``claims``, ``config.toml``) or a run (``trace.csv``, ``config.toml`` and a
    ``summary.json`` with an ``end_reason``)."""
    if (p / "sweep.json").is_file() and (p / "manifest.json").is_file() and (p / "runs").is_dir():
        return "sweep", ["sweep.json", "manifest.json", "runs", "results.parquet",
                         "results.csv", "report.md", "figures"]
    try:
        top = json.loads((p / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None, []
    if not isinstance(top, dict) or not (p / "config.toml").is_file():
        return None, []
    if isinstance(top.get("runs"), dict) and "claims" in top:
        runs = [r for r in top["runs"] if isinstance(r, str) and "/" not in r
                and r not in (".", "..") and (p / r).is_dir()]
        return "paper", ["summary.json", "config.toml", "report.md", "figures", *runs]
    if "end_reason" in top and (p / "trace.csv").is_file():
        return "run", ["trace.csv", "summary.json", "config.toml", "figures"]
    return None, []


def _usable(arg: str, path: Path) -> tuple[Path, list[Path]]:
    """``(resolved path, parents to create)`` or a :class:`ConfigError`; writes nothing."""
    if path.is_symlink():
        real = path.resolve()
        if not real.exists():
            raise ConfigError(f"{arg}: {path} is a symbolic link to {real}, which does not "
                              "exist (allowed: a new or empty folder, or a vsasfm output)")
        if not real.is_dir():
            raise ConfigError(f"{arg}: {path} is a symbolic link to a file ({real}); "
                              "allowed: a folder")
        path = real
    else:
        path = Path(os.path.abspath(path))
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{arg}: {path} is a file, not a folder (allowed: a new or empty "
                          "folder, or a vsasfm output)")
    if path.parent == path:
        raise ConfigError(f"{arg}: {path} is the root of the file system (allowed: a folder "
                          "below it)")
    missing: list[Path] = []
    anc = path if not path.exists() else None
    while anc is not None and not anc.exists():
        missing.append(anc)
        anc = anc.parent
    base = path if anc is None else anc
    if not base.is_dir():
        raise ConfigError(f"{arg}: cannot create {path}: {base} is a file")
    writable = path.parent if anc is None else base
    if not os.access(writable, os.W_OK | os.X_OK):
        raise ConfigError(f"{arg}: cannot write in {writable} (permission denied)")
    if anc is None and not os.access(path, os.W_OK | os.X_OK):
        raise ConfigError(f"{arg}: cannot write in {path} (permission denied)")
    parents = [m for m in missing if m != path]
    return path, list(reversed(parents))


def check_output_folder(path: str | Path, kind: str, force: bool = False,
                        existing: str = "replace", entries: Iterable[str] = (),
                        arg: str = "--out") -> Target:
    """Check that ``path`` may receive a vsasfm output of ``kind``; nothing is written.

    ``existing`` says what to do with a vsasfm output of the same kind: ``"replace"``,
    ``"refuse"`` (unless ``force``) or ``"keep"`` (resume). ``entries``: top-level names the
    command will write, checked against files vsasfm did not write. ``arg`` names the
    option in the messages. Raises :class:`ConfigError` (one line).
    """
    p, parents = _usable(arg, Path(path))
    if not p.exists():
        return Target(p, kind, "new", created_parents=parents)
    names = sorted(os.listdir(p))
    if not names:
        return Target(p, kind, "empty")
    marker = read_marker(p)
    have, recorded = (marker["kind"], marker["entries"]) if marker else _legacy(p)
    owned = [n for n in names if n in recorded]
    foreign = [n for n in names if n not in recorded and n != MARKER
               and _TMP_TAG not in n]
    if have == kind:
        if existing == "refuse" and not force:
            raise ConfigError(f"{arg}: {p} already holds a vsasfm {kind} output (allowed: "
                              f"--resume to continue it, --force to replace it, or another "
                              f"folder)")
        state = "own"
    elif force:
        state = "forced"
    else:
        what = (f"a vsasfm {have} output, not a {kind} output" if have
                else f"not empty and not a vsasfm output ({len(names)} entries, e.g. "
                     f"{names[0]!r})")
        raise ConfigError(f"{arg}: {p} is {what}; choose a new or empty folder (or --force "
                          f"to write into it: vsasfm replaces only its own files)")
    clash = sorted(set(entries) & set(foreign))
    if clash:
        raise ConfigError(f"{arg}: {p / clash[0]} exists and was not written by vsasfm; "
                          f"vsasfm never overwrites it (move it away or choose another "
                          f"folder)")
    return Target(p, kind, state, owned=owned, foreign=foreign)


def write_marker(folder: Path, kind: str, entries: Iterable[str]) -> None:
    """Write (atomically) the marker of ``folder``."""
    from . import __version__

    data = {"kind": kind, "vsasfm": __version__,
            "written": datetime.now(UTC).isoformat(timespec="seconds"),
            "entries": sorted(set(entries) - {MARKER})}
    tmp = folder / f".{MARKER}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, folder / MARKER)


def adopt(folder: str | Path, names: Iterable[str]) -> None:
    """Record ``names`` (top-level entries vsasfm just wrote, e.g. ``figures`` by ``vsasfm
    plot``) in the marker of an existing vsasfm output (no marker: nothing is done)."""
    folder = Path(folder)
    m = read_marker(folder)
    if m is not None:
        write_marker(folder, m["kind"], [*m["entries"], *names])


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    else:
        p.unlink(missing_ok=True)


def _remove_created_parents(parents: list[Path]) -> None:
    for d in reversed(parents):
        try:
            d.rmdir()
        except OSError:
            break


def _commit(stage: Path, t: Target) -> None:
    """Move the complete ``stage`` into ``t.path`` (see the module docstring)."""
    new = sorted(n for n in os.listdir(stage) if n != MARKER)
    if t.state in ("new", "empty"):
        write_marker(stage, t.kind, new)
        if t.state == "empty":
            try:
                t.path.rmdir()
            except OSError as exc:  # something appeared meanwhile: keep it, keep ours
                raise ConfigError(f"--out: {t.path} is no longer empty; the results are "
                                  f"in {stage}") from exc
        stage.rename(t.path)
        return
    names = set(os.listdir(t.path))
    foreign = sorted(n for n in names if n not in t.owned and n != MARKER
                     and _TMP_TAG not in n)
    clash = sorted(set(new) & set(foreign))
    if clash:
        raise ConfigError(f"--out: {t.path / clash[0]} exists and was not written by vsasfm; "
                          f"not overwritten: the results are in {stage}")
    if not foreign:  # only vsasfm's own files: swap the folders whole
        write_marker(stage, t.kind, new)
        old = Path(tempfile.mkdtemp(prefix=f".{t.path.name}{_TMP_TAG}old-", dir=t.path.parent))
        os.rmdir(old)
        t.path.rename(old)
        stage.rename(t.path)
        shutil.rmtree(old, ignore_errors=True)
        return
    for n in t.owned:
        _remove(t.path / n)
    for n in new:
        os.replace(stage / n, t.path / n)
    write_marker(t.path, t.kind, new)
    shutil.rmtree(stage, ignore_errors=True)


@contextmanager
def output_folder(path: str | Path, kind: str, force: bool = False,
                  entries: Iterable[str] = (), arg: str = "--out") -> Iterator[Path]:
    """Check ``path`` (:func:`check_output_folder`), yield an empty temporary sibling to
    write the whole output into, and move it into place when the block completes.

    On an exception (or Ctrl-C) the sibling, and the parent folders created for it, are
    removed, and ``path`` is left as it was.
    """
    t = check_output_folder(path, kind, force, "replace", entries, arg)
    for d in t.created_parents:
        d.mkdir(exist_ok=True)
    try:
        stage = Path(tempfile.mkdtemp(prefix=f".{t.path.name}{_TMP_TAG}", dir=t.path.parent))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(stage, 0o777 & ~umask)  # as a folder made by mkdir (mkdtemp makes 0700)
    except OSError as exc:
        _remove_created_parents(t.created_parents)
        raise ConfigError(f"{arg}: cannot write in {t.path.parent} ({exc.strerror})") from None
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        _remove_created_parents(t.created_parents)
        raise
    _commit(stage, t)  # a clash found only now keeps the stage (its message names it)


def prepare_in_place(path: str | Path, kind: str, entries: Iterable[str], force: bool = False,
                     resume: bool = False, arg: str = "--out") -> Target:
    """Make ``path`` ready for an output written in place (a sweep): checked as in
    :func:`check_output_folder` (a same-kind output is kept with ``resume``, refused
    without it unless ``force``, which removes its recorded entries), created with its
    marker (recording ``entries``, the names it may write). Returns the :class:`Target`
    (its ``state`` says whether the folder was new or empty: :func:`discard_created`)."""
    entries = list(entries)
    t = check_output_folder(path, kind, force, "keep" if resume else "refuse", entries, arg)
    if t.state in ("own", "forced") and not (resume and t.state == "own"):
        for n in t.owned:
            _remove(t.path / n)
    t.path.mkdir(parents=True, exist_ok=True)
    m = read_marker(t.path)
    keep = m["entries"] if (m and m["kind"] == kind) else []
    write_marker(t.path, kind, [*keep, *entries])
    return t


def discard_created(t: Target) -> None:
    """Undo :func:`prepare_in_place` of a folder that was new or empty (a start that failed
    before anything was worth keeping): its recorded entries and marker are removed, then
    the folder and created parents if empty. Nothing else is touched."""
    if t.state not in ("new", "empty"):
        return
    m = read_marker(t.path)
    for n in (m["entries"] if m else []):
        _remove(t.path / n)
    (t.path / MARKER).unlink(missing_ok=True)
    if t.state == "empty":
        return  # it was an empty folder: it stays one
    try:
        t.path.rmdir()
    except OSError:
        return
    _remove_created_parents(t.created_parents)


__all__ = ["MARKER", "Target", "adopt", "check_output_folder", "discard_created",
           "output_folder", "prepare_in_place", "read_marker", "write_marker"]
