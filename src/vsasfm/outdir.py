"""Output folders that never lose a user's files (one module for every command that writes).

The discipline, for every command (``run``, ``paper``, ``record``, ``estimate``, ``plot``,
``sweep``, ``study`` and its published page, ``convert``, ``track``, ``export``, and any
command added later; a single file, an ``.mcap`` or a page, by :func:`output_file`):

- **A manifest.** A folder written by vsasfm carries a marker, :data:`MARKER`
  (``.vsasfm.json``), naming its ``kind`` (``"paper"``, ``"run"``, ...), its top-level
  ``entries`` and every ``files`` path (relative, in any subfolder) vsasfm wrote there.
  A rerun replaces exactly those files; any other file, at the top or in a subfolder
  (``figures/my_plot.png``, ``case1/my_note.txt``), is kept.
- **Staging and a swap by rename.** The whole new output is written into a staging folder
  (``.NAME.vsasfm-tmp-*`` beside ``NAME``; inside ``NAME`` when it is a mount point or on
  another file system than its parent) and moved into place only when complete: by one
  ``rename`` (a new or empty folder), by an atomic exchange of the two folders (an earlier
  vsasfm output with no user file in it), or by a journalled merge of renames (a folder
  with user files: ``.vsasfm-commit.json`` lists the moves; a merge cut short by a
  ``SIGKILL`` is finished by the next vsasfm command that opens the folder, see
  :func:`recover`). SIGINT, SIGTERM and SIGHUP are held during the swap, so an interrupt
  lands before it (the old output in place, the staging folder removed) or after it (the
  new output complete, :func:`committed` says so).
- **Nothing left behind.** An exception, Ctrl-C, SIGTERM/SIGHUP (turned into exceptions by
  the command line), a full disk (:class:`~vsasfm.errors.OutputError`, one line) remove the
  staging folder and the parent folders created for it; the debris of a killed process (a
  staging folder, a lock file) is removed by the next command on that folder.
- **One writer.** A lock (``flock`` on ``.NAME.vsasfm-lock``) is held from the check to the
  end; a second writer of the same folder is refused at once with one line.

The rules on what a folder may receive, checked before anything is simulated:

- a path that does not exist (its parents are created), or an empty folder: written;
- a vsasfm output of the same kind: its recorded files are replaced (``existing =
  "replace"``), refused (``"refuse"``, a sweep without ``--resume``) or kept and written into
  (``"keep"``, ``--resume``);
- anything else that is not empty (no marker, or the marker of another kind): refused with a
  one-line :class:`~vsasfm.errors.ConfigError`, unless ``force``: then only the files a
  vsasfm marker records are removed; a file vsasfm did not write is never deleted or
  overwritten (a name clash is refused, before the run when the command names its entries);
- not usable at all: a file, a dangling symbolic link or one to a file, a parent that is a
  file, a folder that cannot be written: refused.

The API for a command that writes a whole output (all it needs)::

    from vsasfm.outdir import output_folder

    with output_folder(args.out, "export", args.force, entries=("data.mcap", "summary.json")
                       ) as stage:
        ...  # validate inputs, compute, then write every file into ``stage`` (a Path)
    # here the output is in place and complete

A command that writes one file (``vsasfm export``) uses :func:`output_file` the same way
(the block writes the file at the path it is given); the file is recorded as vsasfm's in a
sidecar ``.NAME.vsasfm.json`` (its size, time and inode: a file changed since is the
user's), and a file vsasfm did not write is never overwritten.
A command that adds files to an existing output (``vsasfm plot`` adds ``figures/``) uses
:func:`update_folder`; an output that grows in place and resumes (a sweep) uses
:func:`prepare_in_place` inside :func:`locked`. The command line (:func:`vsasfm.cli.main`)
prints "interrupted" only when no output was committed by the command (:func:`committed`).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import fcntl
import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .errors import ConfigError, OutputError

#: The marker file of a vsasfm output folder.
MARKER = ".vsasfm.json"
_TMP_TAG = ".vsasfm-tmp-"
_LOCK_TAG = ".vsasfm-lock"
_JOURNAL = ".vsasfm-commit.json"
#: Errors of the disk rather than of the input (a full disk, a quota, a read-only remount).
_DISK_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO}

_COMMITTED: list[Path] = []  # outputs committed by this process (see committed())


@dataclass
class Target:
    """A checked output folder (see :func:`check_output_folder`)."""

    path: Path  # resolved (a symbolic link to a folder: the folder)
    kind: str
    state: str  # "new" | "empty" | "own" (same kind) | "forced" (force over another)
    owned: list[str] = field(default_factory=list)  # top-level entries of the old output
    foreign: list[str] = field(default_factory=list)  # top-level entries with a user's file
    created_parents: list[Path] = field(default_factory=list)
    owned_files: list[str] = field(default_factory=list)  # files vsasfm wrote (relative)
    foreign_files: list[str] = field(default_factory=list)  # files it did not write
    inside: bool = False  # stage and lock inside the folder (a mount point)


def _internal(name: str) -> bool:
    """Names vsasfm uses for its own bookkeeping (never a result, never a user's file)."""
    return name in (MARKER, _JOURNAL) or _TMP_TAG in name or name.endswith(_LOCK_TAG) \
        or _partial(name) or (name.startswith(".") and name.endswith(MARKER))


def _partial(name: str) -> bool:
    """A marker or journal of vsasfm's being written (left by a killed process)."""
    return name.startswith((f".{MARKER}.", f".{_JOURNAL}.")) and name.endswith(".tmp")


def _clean_rel(e: Any) -> bool:
    return (isinstance(e, str) and bool(e) and not e.startswith("/") and "\\" not in e
            and all(p not in ("", ".", "..") for p in e.split("/")) and not _internal(
                e.split("/")[0]))


def read_marker(path: str | Path) -> dict[str, Any] | None:
    """The marker of ``path`` (``None``: not a vsasfm output, or an unreadable marker).
    ``entries``: top-level names; ``files``: relative paths, or ``None`` in a marker written
    before files were recorded (then everything under ``entries`` counts as vsasfm's)."""
    m = Path(path) / MARKER
    try:
        data = json.loads(m.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("kind"), str):
        return None
    ent = data.get("entries")
    data["entries"] = [e for e in ent if _clean_rel(e) and "/" not in e] \
        if isinstance(ent, list) else []
    fl = data.get("files")
    data["files"] = [f for f in fl if _clean_rel(f)] if isinstance(fl, list) else None
    uf = data.get("user_files")
    data["user_files"] = [f for f in uf if isinstance(f, str)] if isinstance(uf, list) else []
    return data


def _legacy(p: Path) -> tuple[str | None, list[str]]:
    """``(kind, entries)`` of an output written before markers existed (``(None, [])`` if
    it is not one): a sweep, a paper, a run, a recorded sequence, an estimate or a study."""
    if (p / "sweep.json").is_file() and (p / "manifest.json").is_file() and (p / "runs").is_dir():
        return "sweep", ["sweep.json", "manifest.json", "runs", "results.parquet",
                         "results.csv", "report.md", "figures"]
    seq = p / "sequence.toml"
    with contextlib.suppress(OSError):
        if seq.is_file() and "written by vsasfm record" in seq.read_text(errors="replace"):
            return "record", ["sequence.toml", "calibration.yaml", "target.toml", "images.csv",
                              "images", "points.csv", "twists.csv", "joints.csv",
                              "ground_truth.csv", "live_estimates.csv", "config.toml",
                              "summary.json"]
    with contextlib.suppress(OSError):
        if seq.is_file() and "written by vsasfm track" in seq.read_text(errors="replace"):
            return "track", ["sequence.toml", "calibration.yaml", "target.toml", "images.csv",
                             "images", "twists.csv", "tracked.mp4", "estimates.csv",
                             "config.toml", "summary.json"]
    if (p / ".vsasfm-study").is_file():  # a study's published figures folder
        return "study-figures", sorted(n for n in os.listdir(p) if not _internal(n))
    with contextlib.suppress(OSError):
        est = p / "estimates.csv"
        if est.is_file() and est.read_text(errors="replace")[:8] == "t,Z_hat0":
            return "estimate", ["estimates.csv", "summary.json", "figures"]
    with contextlib.suppress(OSError, ValueError, AttributeError):
        if json.loads((p / "study.json").read_text()).get("generator") == "vsasfm study":
            return "study", sorted(n for n in os.listdir(p) if not _internal(n))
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


def _walk(root: Path) -> list[str]:
    """Every file (and symbolic link) below ``root``, relative, vsasfm's bookkeeping
    excluded (empty folders are not files: they are never a user's data to lose)."""
    out: list[str] = []
    for d, dirs, files in os.walk(root):
        rel = os.path.relpath(d, root)
        if rel == ".":
            dirs[:] = [x for x in dirs if not _internal(x)]
            files = [f for f in files if not _internal(f)]
        for x in list(dirs):
            if os.path.islink(os.path.join(d, x)):
                files.append(x)  # a link to a folder is an entry, not walked into
                dirs.remove(x)
        out += [f if rel == "." else f"{rel}/{f}" for f in files]
    return sorted(out)


def _not_empty(arg: str, path: str | Path) -> None:
    """An empty (or blank) path is a mistake, not the current folder (``--out ''``)."""
    if isinstance(path, str) and not path.strip():
        raise ConfigError(f"{arg}: an empty path (allowed: a folder or file path; '.' for "
                          "the current folder)")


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
    if anc is None:
        if not os.access(path, os.W_OK | os.X_OK):
            raise ConfigError(f"{arg}: cannot write in {path} (permission denied)")
    elif not os.access(base, os.W_OK | os.X_OK):
        raise ConfigError(f"{arg}: cannot write in {base} (permission denied)")
    parents = [m for m in missing if m != path]
    return path, list(reversed(parents))


def _inside(p: Path) -> bool:
    """Whether the stage and the lock of ``p`` go inside it: a mount point, a folder on
    another file system than its parent, or a parent vsasfm may not write in."""
    if not p.is_dir():
        return False
    try:
        return (os.path.ismount(p) or os.stat(p).st_dev != os.stat(p.parent).st_dev
                or not os.access(p.parent, os.W_OK | os.X_OK))
    except OSError:
        return True


def check_output_folder(path: str | Path, kind: str, force: bool = False,
                        existing: str = "replace", entries: Iterable[str] = (),
                        arg: str = "--out", force_opt: str | None = "--force") -> Target:
    """Check that ``path`` may receive a vsasfm output of ``kind``; nothing is written.

    ``existing`` says what to do with a vsasfm output of the same kind: ``"replace"``,
    ``"refuse"`` (unless ``force``) or ``"keep"`` (resume). ``entries``: top-level names the
    command will write, checked against files vsasfm did not write. ``arg`` names the
    option in the messages, ``force_opt`` the command's option that sets ``force`` (``None``:
    it has none, the messages do not offer it). Raises :class:`ConfigError` (one line).
    """
    _not_empty(arg, path)
    p, parents = _usable(arg, Path(path))
    if not p.exists():
        return Target(p, kind, "new", created_parents=parents)
    inside = _inside(p)
    names = sorted(n for n in os.listdir(p) if not _internal(n))
    if not names:
        return Target(p, kind, "empty", inside=inside)
    marker = read_marker(p)
    files = _walk(p)
    user: set[str] = set()
    if marker:
        have, recorded = marker["kind"], marker["entries"]
        rec_files = marker["files"]
        user = set(marker["user_files"])
    else:
        have, recorded = _legacy(p)
        rec_files = None
    if rec_files is None:  # everything under a recorded entry is vsasfm's (but a user's)
        top = set(recorded)
        owned_files = [f for f in files if f.split("/")[0] in top and f not in user]
    else:
        rf = set(rec_files)
        owned_files = [f for f in files if f in rf]
    of = set(owned_files)
    foreign_files = [f for f in files if f not in of]
    owned = sorted({f.split("/")[0] for f in owned_files} | (set(recorded) & set(names)))
    foreign = sorted({f.split("/")[0] for f in foreign_files}
                     | {n for n in names if n not in owned and not (p / n).is_dir()})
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
        hint = (f" (or {force_opt} to write into it: vsasfm replaces only its own files)"
                if force_opt else "")
        raise ConfigError(f"{arg}: {p} is {what}; choose a new or empty folder{hint}")
    clash = sorted(set(entries) & set(foreign_files))
    if clash:
        raise ConfigError(f"{arg}: {p / clash[0]} exists and was not written by vsasfm; "
                          f"vsasfm never overwrites it (move it away or choose another "
                          f"folder)")
    return Target(p, kind, state, owned=owned, foreign=foreign, owned_files=owned_files,
                  foreign_files=foreign_files, inside=inside)


def write_marker(folder: Path, kind: str, entries: Iterable[str],
                 files: Iterable[str] | None = None, in_place: bool = False,
                 user_files: Iterable[str] = ()) -> None:
    """Write (atomically) the marker of ``folder``: its ``kind``, top-level ``entries`` and
    the ``files`` vsasfm wrote (default: every file below ``folder`` now). ``in_place``: an
    output that grows in place (a sweep): every file below its ``entries`` is vsasfm's
    except ``user_files`` (a user's files that were there when it started)."""
    from . import __version__

    data: dict[str, Any] = {"kind": kind, "vsasfm": __version__,
                            "written": datetime.now(UTC).isoformat(timespec="seconds")}
    if in_place:
        data["entries"] = sorted(set(entries) - {MARKER})
        data["user_files"] = sorted(set(user_files))
    else:
        fl = sorted(set(_walk(folder) if files is None else files))
        data["entries"] = sorted((set(entries) | {f.split("/")[0] for f in fl}) - {MARKER})
        data["files"] = fl
    tmp = folder / f".{MARKER}.{os.getpid()}.tmp"
    try:
        tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
        os.replace(tmp, folder / MARKER)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def adopt(folder: str | Path, names: Iterable[str] = (), files: Iterable[str] = ()) -> None:
    """Record in the marker of an existing vsasfm output (no marker: nothing is done) the
    files below ``names`` (top-level entries vsasfm just wrote in place) and ``files``
    (relative paths it just wrote)."""
    folder = Path(folder)
    m = read_marker(folder)
    if m is None:
        return
    names = list(names)
    files = list(files)
    if m["files"] is None:
        write_marker(folder, m["kind"], [*m["entries"], *names, *(f.split("/")[0] for f in files)],
                     in_place=True, user_files=m["user_files"])
        return
    new = [f for f in _walk(folder) if f.split("/")[0] in names]
    write_marker(folder, m["kind"], [*m["entries"], *names], [*m["files"], *new, *files])


@contextmanager
def written_in_place(folder: str | Path, arg: str = "--out") -> Iterator[None]:
    """Hold the lock of an existing vsasfm output while files are (re)written in it in
    place, then record the new files in its marker (``vsasfm study --report-only``)."""
    folder = Path(folder)
    with locked(folder, arg):
        before = set(_walk(folder))
        yield
        adopt(folder, files=sorted(set(_walk(folder)) - before))


# ----------------------------------------------------------------------------- the lock
class _Lock:
    """An exclusive ``flock`` on ``path`` (created; removed on release)."""

    def __init__(self, path: Path, what: Path, arg: str) -> None:
        self.path = path
        while True:
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise ConfigError(f"{arg}: cannot write in {path.parent} "
                                  f"({exc.strerror})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                pid = os.pread(fd, 32, 0).decode(errors="replace").strip()
                os.close(fd)
                raise ConfigError(f"{arg}: {what} is being written by another vsasfm process"
                                  f"{f' (pid {pid})' if pid.isdigit() else ''}; wait for it "
                                  "to finish, or choose another folder") from None
            try:
                same = os.fstat(fd).st_ino == os.stat(path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)  # the holder removed it as we opened it: take the new one
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd

    def release(self) -> None:
        if self.fd < 0:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()
        os.close(self.fd)
        self.fd = -1


def _home(p: Path) -> tuple[Path, str]:
    """``(folder, tag)``: where the stage (``.TAG.vsasfm-tmp-*``) and the lock
    (``.TAG.vsasfm-lock``) of the output ``p`` go, beside it: in the nearest existing
    ancestor, ``TAG`` the path below it with ``+`` for ``/`` (so that nothing, not even a
    parent folder, is created before the commit)."""
    anc = p.parent
    while not anc.exists() and anc.parent != anc:
        anc = anc.parent
    return anc, str(p.relative_to(anc)).replace("/", "+")


def _lock_path(t: Target) -> Path:
    if t.inside:
        return t.path / _LOCK_TAG
    d, tag = _home(t.path)
    return d / f".{tag}{_LOCK_TAG}"


def _take_lock(t: Target, arg: str) -> _Lock:
    lk = _Lock(_lock_path(t), t.path, arg)
    try:
        recover(t.path, _locked=True)
    except BaseException:
        lk.release()
        raise
    return lk


@contextmanager
def locked(path: str | Path, arg: str = "--out") -> Iterator[None]:
    """Hold the lock of the output folder ``path`` (refused at once, one line, when another
    vsasfm process holds it); debris of a killed writer is removed first (:func:`recover`).
    The lock of an output written in place (a sweep)."""
    p, parents = _usable(arg, Path(path))
    t = Target(p, "", "new" if not p.exists() else "own", created_parents=parents,
               inside=_inside(p))
    lk = _take_lock(t, arg)
    try:
        yield
    finally:
        lk.release()


# ----------------------------------------------------------------------------- signals
_HELD = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT/SIGTERM/SIGHUP held (delivered after the block) in the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


# ----------------------------------------------------------------------------- commit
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


_RENAME_EXCHANGE = 2
_renameat2: Any = None


def _exchange(a: Path, b: Path) -> bool:
    """Swap two folders atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False if the
    system cannot."""
    global _renameat2
    if _renameat2 is None:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            f = libc.renameat2
            f.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]
            _renameat2 = f
        except (OSError, AttributeError):
            _renameat2 = False
    if not _renameat2:
        return False
    at_fdcwd = -100
    r = _renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE)
    if r == 0:
        return True
    e = ctypes.get_errno()
    if e in (errno.ENOSYS, errno.EINVAL, errno.EXDEV, errno.ENOTSUP):
        return False
    raise OSError(e, os.strerror(e), str(b))


def _prune(root: Path, rels: Iterable[str]) -> None:
    """Remove the folders of ``rels`` below ``root`` that are now empty (deepest first)."""
    dirs = {str(Path(r).parent) for r in rels} - {"."}
    alld = set()
    for d in dirs:
        q = Path(d)
        while str(q) != ".":
            alld.add(str(q))
            q = q.parent
    for d in sorted(alld, key=lambda s: -s.count("/")):
        with contextlib.suppress(OSError):
            (root / d).rmdir()


def _merge(out: Path, journal: dict[str, Any]) -> None:
    """Carry out (or finish) a journalled merge; idempotent (see :func:`recover`)."""
    stage = Path(journal["stage"])
    trash = out / journal["trash"]
    new = set(journal["new"])
    for f in journal["old"]:
        src = out / f
        if not (src.exists() or src.is_symlink()):
            continue
        if f in new and not (stage / f).exists() and not (stage / f).is_symlink():
            continue  # already the new file
        (trash / f).parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, trash / f)
    for f in journal["new"]:
        src = stage / f
        if src.exists() or src.is_symlink():
            (out / f).parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, out / f)
    m = stage / MARKER
    if m.is_file():
        os.replace(m, out / MARKER)
    _prune(out, journal["old"])
    shutil.rmtree(trash, ignore_errors=True)
    shutil.rmtree(stage, ignore_errors=True)
    (out / _JOURNAL).unlink(missing_ok=True)


def recover(path: str | Path, _locked: bool = False) -> None:
    """Finish what a killed vsasfm process left in the output folder ``path``: a journalled
    merge is completed (its new output was complete: only renames were left), staging
    folders are removed. Every command calls it under the lock of the folder it writes; a
    reader may call it too (it takes the lock, and does nothing if another process holds
    it)."""
    p = Path(os.path.abspath(path))
    if not _locked:
        try:
            with locked(p):
                return
        except ConfigError:
            return
    with _signals_held():
        j = p / _JOURNAL
        if j.is_file():
            try:
                journal = json.loads(j.read_text())
                _merge(p, journal)
            except (OSError, ValueError, KeyError, TypeError):
                pass
        home, tag = _home(p)
        for d, pre in ((home, f".{tag}{_TMP_TAG}"), (p.parent, f".{p.name}{_TMP_TAG}"),
                       (p, _TMP_TAG)):
            if not d.is_dir():
                continue
            try:
                names = os.listdir(d)
            except OSError:
                continue
            for n in names:
                if n.startswith(pre) or (d == p and _partial(n)):
                    _remove(d / n)


def _commit(stage: Path, t: Target, files: list[str] | None = None,
            keep: Iterable[str] = (), replace: Iterable[str] | None = None) -> Path:
    """Move the complete ``stage`` into ``t.path`` (see the module docstring); returns where
    the output is (``t.path``, or a visible sibling when a user's file clashed).

    ``files``: the relative files of the stage (default: all); ``keep``: files of the old
    output that stay recorded (:func:`update_folder`); ``replace``: the old files to replace
    (default: every file the old output recorded)."""
    new = _walk(stage) if files is None else files
    keep = [f for f in keep if f not in set(new)]
    old = list(t.owned_files if replace is None else replace)
    if t.path.exists():  # what is there now (the check was made before the run)
        now = set(_walk(t.path))
        own = set(t.owned_files)
        foreign = sorted(f for f in now if f not in own)
    else:
        foreign = []
    clash = sorted(set(new) & set(foreign))
    shape = [] if clash else _shape_clash(t.path, new, set(old))
    if clash or shape:
        dest = t.path.with_name(f"{t.path.name}-vsasfm-{datetime.now():%Y%m%d-%H%M%S}")
        write_marker(stage, t.kind, [], new)
        os.rename(stage, dest)
        what = ("exists and was not written by vsasfm" if clash else
                "is a file or link where vsasfm writes a folder" if shape[0][1] else
                "is a folder where vsasfm writes a file")
        raise ConfigError(f"--out: {t.path / (clash or [shape[0][0]])[0]} {what}; not "
                          f"overwritten: the results are in {dest}")
    write_marker(stage, t.kind, [], [*new, *keep])
    with _signals_held():
        if not t.inside and (t.state == "new" or not t.path.exists()):
            made = []
            try:
                for d in t.created_parents:  # the parents of a new folder: only now
                    if not d.exists():
                        d.mkdir()
                        made.append(d)
                os.rename(stage, t.path)
            except BaseException:
                _remove_created_parents(made)
                raise
            return t.path
        if not t.inside and not foreign and not keep:
            if t.state == "empty" or not any(True for _ in os.scandir(t.path)):
                try:
                    os.rename(stage, t.path)  # replaces an empty folder atomically
                    return t.path
                except OSError as exc:
                    if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.EBUSY):
                        raise
            elif _exchange(stage, t.path):
                shutil.rmtree(stage, ignore_errors=True)  # now the old output
                return t.path
        trash = f"{_TMP_TAG}old-{os.getpid()}"
        journal = {"stage": str(stage), "trash": trash, "old": old, "new": new}
        jt = t.path / f".{_JOURNAL}.tmp"
        try:
            jt.write_text(json.dumps(journal) + "\n")
            os.replace(jt, t.path / _JOURNAL)
        except BaseException:
            jt.unlink(missing_ok=True)
            raise
        try:
            _merge(t.path, journal)
        except Exception:  # only renames are left: once more, then the next command's turn
            try:
                _merge(t.path, journal)
            except Exception as exc:
                raise OutputError(f"--out: the new output of {t.path} could not be moved in "
                                  f"whole ({exc}); the next vsasfm command on it finishes the "
                                  f"move ({_JOURNAL})") from None
    return t.path


def _shape_clash(out: Path, new: Iterable[str], old: set[str]) -> list[tuple[str, bool]]:
    """Where the new files cannot be moved into ``out`` by renames: ``(path, True)`` for a
    parent folder of a new file that is a file or a symbolic link there (not an old file
    of vsasfm's, which is moved away first), ``(path, False)`` for a new file that is a
    folder there. Found before the merge: a merge cut short by them could never finish."""
    bad: list[tuple[str, bool]] = []
    for f in new:
        parts = f.split("/")
        for i in range(1, len(parts)):
            pre = "/".join(parts[:i])
            q = out / pre
            if (q.is_symlink() or (q.exists() and not q.is_dir())) and pre not in old:
                bad.append((pre, True))
                break
        else:
            q = out / f
            if q.is_dir() and not q.is_symlink():
                bad.append((f, False))
    return sorted(bad)


def _disk_error(exc: OSError, t: Target, stage: Path) -> OutputError:
    fn = str(exc.filename or "")
    where = Path(fn).name if fn else ""
    return OutputError(f"{'--out' if not fn else where}: cannot write the output of "
                       f"{t.path}: {exc.strerror or exc}; nothing was changed there "
                       f"(free some space or choose another folder)")


@contextmanager
def _staged(t: Target, arg: str) -> Iterator[tuple[Path, _Lock]]:
    lk = _take_lock(t, arg)
    try:
        if t.inside:
            base, prefix = t.path, _TMP_TAG
        else:
            base, tag = _home(t.path)
            prefix = f".{tag}{_TMP_TAG}"
        stage = Path(tempfile.mkdtemp(prefix=prefix, dir=base))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(stage, 0o777 & ~umask)  # as a folder made by mkdir (mkdtemp makes 0700)
    except OSError as exc:
        lk.release()
        raise ConfigError(f"{arg}: cannot write in {base} ({exc.strerror})") from None
    except BaseException:
        lk.release()
        raise
    try:
        yield stage, lk
    except BaseException as exc:
        j = t.path / _JOURNAL
        mine = False
        if j.is_file():  # a merge of this stage was under way: keep it for recover()
            try:
                mine = Path(json.loads(j.read_text())["stage"]) == stage
            except (OSError, ValueError, KeyError, TypeError):
                mine = False
        if mine:
            lk.release()
            raise
        with _signals_held():
            shutil.rmtree(stage, ignore_errors=True)
            lk.release()
        if isinstance(exc, OSError) and (exc.errno in _DISK_ERRNOS or str(
                exc.filename or "").startswith(str(stage))):
            raise _disk_error(exc, t, stage) from None
        raise
    lk.release()


@contextmanager
def output_folder(path: str | Path, kind: str, force: bool = False,
                  entries: Iterable[str] = (), arg: str = "--out",
                  force_opt: str | None = "--force") -> Iterator[Path]:
    """Check ``path`` (:func:`check_output_folder`), take its lock, yield an empty staging
    folder to write the whole output into, and swap it into place when the block completes.

    On an exception (Ctrl-C, SIGTERM turned into an exception, a full disk: an
    :class:`~vsasfm.errors.OutputError`) the staging folder, the parent folders created for
    it and the lock are removed, and ``path`` is left as it was.
    """
    t = check_output_folder(path, kind, force, "replace", entries, arg, force_opt)
    with _staged(t, arg) as (stage, _lk):
        yield stage
        try:
            t2 = check_output_folder(t.path, kind, True, "replace", (), arg) \
                if t.path.exists() else t
            t2.created_parents, t2.inside = t.created_parents, t.inside
            if t2.state == "forced" and t.state in ("new", "empty"):
                t2.owned_files = []  # appeared meanwhile: none of it is ours
            _commit(stage, t2)
        except OSError as exc:
            if exc.errno in _DISK_ERRNOS:
                raise _disk_error(exc, t, stage) from None
            raise
        _COMMITTED.append(t.path)


@contextmanager
def update_folder(path: str | Path, kinds: Iterable[str], under: str,
                  arg: str = "run_dir", kind: str | None = None) -> Iterator[Path]:
    """Add (or replace) the files below ``under`` (e.g. ``"figures"``) of an existing output
    ``path`` of one of ``kinds`` (``vsasfm plot``): yields a staging folder; write the new
    files into ``stage / under``. On success the old files vsasfm wrote below ``under`` are
    replaced by the new ones (a user's files there are kept), the rest of the output is not
    touched; on any error nothing in ``path`` changes. A folder vsasfm did not write (a
    user's logged run) gets a marker of ``kind`` that records only the new files."""
    p = Path(os.path.abspath(path))
    m = read_marker(p)
    new_kind = kind or ""
    kind = m["kind"] if m else (_legacy(p)[0] or "")
    t = check_output_folder(p, kind, force=True, arg=arg) if m or kind else Target(
        p, "", "forced", foreign_files=_walk(p), inside=_inside(p))
    if kinds and t.kind and t.kind not in kinds:
        raise ConfigError(f"{arg}: {p} is a vsasfm {t.kind} output (allowed: "
                          f"{', '.join(kinds)})")
    pre = under.rstrip("/") + "/"
    q = p / under.rstrip("/")
    if (q.is_symlink() or (q.exists() and not q.is_dir())) \
            and under.rstrip("/") not in t.owned_files:  # before anything is drawn
        raise ConfigError(f"{arg}: {q} is a file or link that vsasfm did not write, where its "
                          f"{under.rstrip('/')} folder goes; not overwritten (move it away)")
    with _staged(t, arg) as (stage, _lk):
        yield stage
        now = check_output_folder(p, t.kind or "unknown", True, "replace", (), arg) \
            if t.kind else t
        old_under = [f for f in now.owned_files if f.startswith(pre)]
        keep = [f for f in now.owned_files if not f.startswith(pre)]
        now.inside = True  # never a whole swap: the rest of the output stays
        if t.kind:
            _commit(stage, now, keep=keep, replace=old_under)
        else:  # no marker (a folder of a user's logged run): write the files, no marker
            new = _walk(stage)
            clash = sorted(set(new) & set(_walk(p)))
            if clash:
                raise ConfigError(f"{arg}: {p / clash[0]} exists and was not written by "
                                  "vsasfm; not overwritten")
            with _signals_held():
                for f in new:
                    (p / f).parent.mkdir(parents=True, exist_ok=True)
                    os.replace(stage / f, p / f)
                shutil.rmtree(stage, ignore_errors=True)
                if new_kind:  # the next plot replaces these (and only these)
                    write_marker(p, new_kind, [], new)
        _COMMITTED.append(p)


# ----------------------------------------------------------------------------- one file
def _sidecar(p: Path) -> Path:
    """The record of a single file vsasfm wrote: ``.NAME.vsasfm.json`` beside it."""
    return p.with_name(f".{p.name}{MARKER}")


def _stat_of(p: Path) -> list[int]:
    st = os.stat(p)
    return [st.st_size, st.st_mtime_ns, st.st_ino]


def file_is_ours(path: str | Path, legacy: Callable[[Path], bool] | None = None) -> bool:
    """Whether the file ``path`` is one vsasfm wrote and nobody changed since: its sidecar
    (``.NAME.vsasfm.json``) records its size, modification time and inode (a file a user
    edited or copied over it is the user's), or ``legacy(path)`` recognizes an older
    vsasfm file by its content."""
    p = Path(path)
    try:
        data = json.loads(_sidecar(p).read_text(encoding="utf-8"))
        if isinstance(data, dict) and data.get("file") == p.name and _stat_of(p) in data.get(
                "stats", []):
            return True
    except (OSError, ValueError, TypeError):
        pass
    if legacy is None:
        return False
    try:
        return bool(legacy(p))
    except (OSError, ValueError):
        return False


def check_output_file(path: str | Path, arg: str = "--out",
                      legacy: Callable[[Path], bool] | None = None) -> Target:
    """Check that the file ``path`` may be written: a new path (missing parents are created
    at the end), or a file vsasfm wrote (:func:`file_is_ours`). A file vsasfm did not
    write, a folder, a symbolic link: refused with one line (:class:`ConfigError`)."""
    _not_empty(arg, path)
    p = Path(os.path.abspath(path))
    if p.is_symlink():
        raise ConfigError(f"{arg}: {p} is a symbolic link; vsasfm never writes through one "
                          "(allowed: a new file path, or a file vsasfm wrote)")
    if p.is_dir():
        raise ConfigError(f"{arg}: {p} is a folder (allowed: a file path)")
    if p.exists() and not file_is_ours(p, legacy):
        raise ConfigError(f"{arg}: {p} exists and was not written by vsasfm; vsasfm never "
                          "overwrites it (move it away or choose another path)")
    parent, parents = _usable(arg, p.parent)
    return Target(parent / p.name, "file", "new", created_parents=(
        [*parents, parent] if not parent.exists() else []))


@contextmanager
def output_file(path: str | Path, arg: str = "--out",
                legacy: Callable[[Path], bool] | None = None) -> Iterator[Path]:
    """The single-file form of :func:`output_folder` (an ``.mcap``, an ``.rrd``, a page):
    ``path`` is checked (:func:`check_output_file`) and locked, the block writes the file
    at the path it is given (in a staging folder beside ``path``), and the complete file is
    renamed into place (its sidecar records it as vsasfm's). On any exception, a signal
    or a full disk nothing at ``path`` changes and no staging folder is left."""
    t = check_output_file(path, arg, legacy)
    with _staged(t, arg) as (stage, _lk):
        tmp = stage / t.path.name
        yield tmp
        if not tmp.is_file():
            raise OutputError(f"{arg}: {t.path}: nothing was written")
        if (t.path.exists() or t.path.is_symlink()) and not file_is_ours(t.path, legacy):
            raise ConfigError(f"{arg}: {t.path} appeared meanwhile and was not written by "
                              "vsasfm; not overwritten (move it away and run again)")
        old = [_stat_of(t.path)] if t.path.is_file() else []
        with _signals_held():
            try:
                for d in t.created_parents:  # the parents of a new file: only now
                    d.mkdir(exist_ok=True)
                new = _stat_of(tmp)  # a rename keeps size, time and inode
                _write_sidecar(t.path, [new, *old])  # the old file or the new one: ours
                os.replace(tmp, t.path)
                _write_sidecar(t.path, [new])
                shutil.rmtree(stage, ignore_errors=True)  # empty now
            except OSError as exc:
                if exc.errno in _DISK_ERRNOS:
                    raise _disk_error(exc, t, stage) from None
                raise
        _COMMITTED.append(t.path)


def _write_sidecar(f: Path, stats: list[list[int]]) -> None:
    """Write the sidecar of ``f`` atomically (its temporary is debris :func:`recover` of
    ``f`` removes)."""
    tmp = f.with_name(f".{f.name}{_TMP_TAG}side-{os.getpid()}")
    data = {"file": f.name, "kind": "file", "stats": stats}
    try:
        tmp.write_text(json.dumps(data) + "\n", encoding="utf-8")
        os.replace(tmp, _sidecar(f))
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def committed() -> list[Path]:
    """The outputs this process has put in place (complete) so far."""
    return list(_COMMITTED)


def prepare_in_place(path: str | Path, kind: str, entries: Iterable[str], force: bool = False,
                     resume: bool = False, arg: str = "--out") -> Target:
    """Make ``path`` ready for an output written in place (a sweep; call it inside
    :func:`locked`): checked as in :func:`check_output_folder` (a same-kind output is kept
    with ``resume``, refused without it unless ``force``, which removes its recorded files),
    created with its marker (recording ``entries``, the names it may write). Returns the
    :class:`Target` (its ``state`` says whether the folder was new or empty:
    :func:`discard_created`)."""
    entries = list(entries)
    t = check_output_folder(path, kind, force, "keep" if resume else "refuse", entries, arg)
    if t.state in ("own", "forced") and not (resume and t.state == "own"):
        for f in t.owned_files:
            (t.path / f).unlink(missing_ok=True)
        _prune(t.path, t.owned_files)
    t.path.mkdir(parents=True, exist_ok=True)
    m = read_marker(t.path)
    keep = m["entries"] if (m and m["kind"] == kind) else []
    write_marker(t.path, kind, [*keep, *entries], in_place=True, user_files=t.foreign_files)
    return t


def discard_created(t: Target) -> None:
    """Undo :func:`prepare_in_place` of a folder that was new or empty (a start that failed
    before anything was worth keeping): its recorded files and marker are removed, then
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


__all__ = ["MARKER", "Target", "adopt", "check_output_file", "check_output_folder", "committed",
           "discard_created", "file_is_ours", "locked", "output_file", "output_folder",
           "prepare_in_place", "read_marker", "recover", "update_folder", "write_marker",
           "written_in_place"]
