"""Fault injection: a user's files are never lost, an output is never half-written.

Every test asserts the same three things after the fault: the user's files are intact, the
output folder holds the old output or the new one complete, and no staging folder (or lock)
is left. The faults: a rerun over a user's files in vsasfm's subfolders, Ctrl-C during a
command and after its commit, SIGKILL at any moment (Hypothesis picks it), a full disk (a
size-limited tmpfs when the test may mount one, else a writer that fails after N bytes),
two writers at once, an empty mount point as ``--out``.

CPU: the light writer (a command whose output is a few small files written slowly) stands
for any command in the signal tests; the real commands run with ideal sensing for 0.3 s.
"""

from __future__ import annotations

import builtins
import contextlib
import errno
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from vsasfm import cli
from vsasfm.errors import ConfigError, OutputError
from vsasfm.outdir import MARKER, locked, output_folder, read_marker, recover

SRC = str(Path(__file__).resolve().parents[1] / "src")
SHORT = ["--set", 'sensing.mode="ideal"', "--set", "run.duration_s=0.3"]


def _debris(out: Path) -> list[str]:
    """vsasfm's bookkeeping left beside or inside ``out`` (staging folders, locks, journals,
    temporary files)."""
    names = [p.name for p in out.parent.iterdir()] + (
        [str(p.relative_to(out)) for p in out.rglob("*")] if out.is_dir() else [])
    return sorted(n for n in names if "vsasfm-tmp" in n or "vsasfm-lock" in n
                  or "vsasfm-commit" in n or n.endswith(".tmp"))


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file() and p.name != MARKER}


# ----------------------------------------------------------------------------- the light writer
#: A command's output written into the stage file by file, slowly (stands for any command):
#: ``figures/a.txt, figures/b.txt, top.txt, sub/c.txt``, each holding its ``tag``.
_WRITER = r"""
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)  # even if the test runs in the background
from pathlib import Path
import vsasfm.cli as cli
from vsasfm.outdir import output_folder

def cmd(args):
    with output_folder(args.out, "run", entries=("figures", "top.txt", "sub")) as st:
        for i, f in enumerate(("figures/a.txt", "figures/b.txt", "top.txt", "sub/c.txt")):
            (st / f).parent.mkdir(parents=True, exist_ok=True)
            (st / f).write_text(sys.argv[2] * 1000)
            time.sleep(0.05)
    print("done", flush=True)
    return 0

cli.cmd_run = cmd
print("start", flush=True)  # the command begins (the interpreter's own start-up is not ours)
try:
    rc = cli.main(["run", "x.toml", "--out", sys.argv[1]])
except KeyboardInterrupt:  # between the print and main's first line: not vsasfm's code yet
    print("vsasfm: interrupted; no output was changed", file=sys.stderr)
    rc = 130
sys.exit(rc)
"""
_NEW = ("figures/a.txt", "figures/b.txt", "top.txt", "sub/c.txt")


def _writer(out: Path, tag: str) -> subprocess.Popen[str]:
    env = {**os.environ, "PYTHONPATH": SRC}
    return subprocess.Popen([sys.executable, "-c", _WRITER, str(out), tag], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _old_output(out: Path) -> None:
    """An output of the light writer (tag "old") with the user's files in its subfolders."""
    p = _writer(out, "old")
    assert p.wait(timeout=60) == 0, p.stderr.read()
    (out / "figures" / "my_plot.png").write_text("mine")
    (out / "notes.txt").write_text("mine too")


def _check_after(out: Path) -> str:
    """``"old"`` or ``"new"``: the output in place, asserting it is whole and the user's
    files intact, no debris."""
    assert (out / "figures" / "my_plot.png").read_text() == "mine"
    assert (out / "notes.txt").read_text() == "mine too"
    tags = {(out / f).read_text()[:3] for f in _NEW}
    assert len(tags) == 1, f"a mixed output: {tags}"
    assert {len((out / f).read_text()) for f in _NEW} == {3000}
    assert read_marker(out)["kind"] == "run"
    assert _debris(out) == []
    return tags.pop()


@settings(max_examples=8, deadline=None, derandomize=True, phases=[Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(delay=st.floats(0.0, 0.5), sig=st.sampled_from([signal.SIGINT, signal.SIGTERM,
                                                       signal.SIGKILL]))
@pytest.mark.slow
def test_a_signal_at_any_moment_leaves_the_old_output_or_the_new_one(
        tmp_path_factory: pytest.TempPathFactory, delay: float, sig: int) -> None:
    out = tmp_path_factory.mktemp("sig") / "out"
    _old_output(out)
    p = _writer(out, "new")
    assert p.stdout is not None and p.stdout.readline() == "start\n"
    time.sleep(delay)
    p.send_signal(sig)
    rc = p.wait(timeout=60)
    err = p.stderr.read()
    if sig == signal.SIGKILL:
        recover(out)  # what the next vsasfm command on this folder does first
    state = _check_after(out)
    assert "Traceback" not in err
    if rc == 0:  # finished before the signal, or the signal came after the commit
        assert state == "new"
        assert "interrupted" not in err and "terminated" not in err
    elif sig != signal.SIGKILL:
        assert state == "old" and rc == 128 + sig
        assert len(err.strip().splitlines()) == 1 and "no output was changed" in err


@pytest.mark.slow
def test_two_writers_at_once_one_is_refused_at_once(tmp_path: Path) -> None:
    out = tmp_path / "out"
    _old_output(out)
    a, b = _writer(out, "aaa"), _writer(out, "bbb")
    ra, rb = a.wait(timeout=60), b.wait(timeout=60)
    errs = [a.stderr.read(), b.stderr.read()]
    assert sorted([ra, rb]) in ([0, 0], [0, 2])  # (0, 0): one started after the other ended
    for r, e in zip((ra, rb), errs, strict=True):
        if r == 2:
            assert "being written by another vsasfm process" in e
            assert len(e.strip().splitlines()) == 1
    assert _check_after(out) in ("aaa", "bbb")
    with locked(out):  # held: a command is refused with one line, exit 2
        p = _writer(out, "ccc")
        assert p.wait(timeout=60) == 2
        assert "being written by another vsasfm process" in p.stderr.read()
    assert _check_after(out) in ("aaa", "bbb")


# ----------------------------------------------------------------------------- a full disk
@contextlib.contextmanager
def _small_disk(tmp_path: Path, size_kb: int) -> Iterator[Path]:
    """A size-limited tmpfs when this process may mount one (root in a container), else a
    folder where every write fails once ``size_kb`` KiB have been written (ENOSPC)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    ok = os.geteuid() == 0 and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size_kb}k", "tmpfs", str(mnt)],
        capture_output=True).returncode == 0
    if ok:
        try:
            yield mnt
        finally:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)
        return
    budget = [size_kb * 1024]
    real_open = builtins.open

    class _Full:
        def __init__(self, fh: object, path: str) -> None:
            self._fh, self._path = fh, path

        def write(self, data: object) -> int:
            n = len(data)  # type: ignore[arg-type]
            budget[0] -= n
            if budget[0] < 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), self._path)
            return self._fh.write(data)  # type: ignore[attr-defined]

        def __getattr__(self, k: str) -> object:
            return getattr(self._fh, k)

        def __enter__(self) -> _Full:
            return self

        def __exit__(self, *a: object) -> None:
            self._fh.close()  # type: ignore[attr-defined]

    def fake_open(file: object, mode: str = "r", *a: object, **k: object) -> object:
        fh = real_open(file, mode, *a, **k)  # type: ignore[call-overload]
        if any(c in mode for c in "wax") and str(file).startswith(str(mnt)):
            return _Full(fh, str(file))
        return fh

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(builtins, "open", fake_open)
        yield mnt


def test_full_disk_leaves_the_old_output_and_no_debris(tmp_path: Path) -> None:
    with _small_disk(tmp_path, 64) as disk:
        out = disk / "out"
        with output_folder(out, "run") as st:
            (st / "a.txt").write_text("old")
        with pytest.raises(OutputError, match="nothing was changed there"):
            with output_folder(out, "run") as st:
                with open(st / "big.bin", "w") as fh:
                    for _ in range(200):
                        fh.write("x" * 1024)
        assert (out / "a.txt").read_text() == "old" and _debris(out) == []


def test_full_disk_run_is_one_line_and_keeps_the_old_output(tmp_path: Path, capsys) -> None:
    with _small_disk(tmp_path, 96) as disk:
        out = disk / "run"
        rc = cli.main(["run", "--scenario", "default", *SHORT, "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 1 and "vsasfm: error:" in err and "Traceback" not in err
        assert not out.exists() and _debris(out) == []
        assert [p.name for p in disk.iterdir()] == []


# ----------------------------------------------------------------------------- real commands
@pytest.mark.slow
def test_run_rerun_keeps_a_users_file_in_figures(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", "default", *SHORT, "--out", str(out)]) == 0
    (out / "figures" / "my_plot.png").write_text("mine")
    old_trace = (out / "trace.csv").read_bytes()
    assert cli.main(["run", "--scenario", "default", *SHORT, "--set", "run.duration_s=0.4",
                     "--out", str(out)]) == 0
    assert (out / "figures" / "my_plot.png").read_text() == "mine"
    assert (out / "trace.csv").read_bytes() != old_trace
    assert "figures/my_plot.png" not in read_marker(out)["files"]
    assert _debris(out) == []
    # Ctrl-C after the commit: the output is complete, so it is not "interrupted"
    with pytest.MonkeyPatch.context() as mp:
        def late(*a: object) -> str:
            raise KeyboardInterrupt
        mp.setattr(cli, "_num", late)
        capsys.readouterr()
        rc = cli.main(["run", "--scenario", "default", *SHORT, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 0 and "output complete" in err and "interrupted" not in err
    # Ctrl-C before it: the old output stays, "interrupted"
    before = _tree(out)
    with pytest.MonkeyPatch.context() as mp:
        import vsasfm.experiments.io as eio

        def boom(*a: object, **k: object) -> None:
            raise KeyboardInterrupt
        mp.setattr(eio, "write_json", boom)
        rc = cli.main(["run", "--scenario", "default", *SHORT, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 130 and "interrupted; no output was changed" in err
    assert _tree(out) == before and _debris(out) == []


@pytest.mark.slow
def test_empty_mount_point_as_out(tmp_path: Path, capsys, monkeypatch) -> None:
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    mounted = os.geteuid() == 0 and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mnt)],
        capture_output=True).returncode == 0
    if not mounted:  # a folder that is its own file system: as the module sees a mount point
        import vsasfm.outdir as od

        monkeypatch.setattr(od, "_inside", lambda p: Path(p) == mnt)
    try:
        rc = cli.main(["run", "--scenario", "default", *SHORT, "--out", str(mnt)])
        assert rc == 0, capsys.readouterr().err
        assert (mnt / "trace.csv").is_file() and read_marker(mnt)["kind"] == "run"
        assert _debris(mnt) == []
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _record(out: Path, *extra: str) -> int:
    return cli.main(["record", "--sensing", "camera", "--set", "run.duration_s=0.3", *extra,
                     "--out", str(out)])


def test_record_interrupted_or_repeated_never_mixes_sequences(tmp_path: Path, capsys,
                                                               monkeypatch) -> None:
    import vsasfm.vision.calibration as cal

    seq = tmp_path / "seq"
    assert _record(seq) == 0
    old = _tree(seq)

    def boom(*a: object, **k: object) -> None:
        raise KeyboardInterrupt
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cal, "write_opencv_yaml", boom)
        assert _record(seq, "--set", "run.duration_s=0.5") == 130
        assert _tree(seq) == old and _debris(seq) == []  # the old sequence, whole
        assert _record(tmp_path / "new") == 130
        assert not (tmp_path / "new").exists() and _debris(tmp_path / "new") == []
    assert _record(tmp_path / "new") == 0  # the retry is not blocked
    # a re-recording replaces every file of the old one (frames of an image recording too)
    (seq / "images").mkdir()
    (seq / "images" / "000999.png").write_bytes(b"old frame")
    (seq / "images.csv").write_text("t,file\n")
    m = json.loads((seq / MARKER).read_text())
    m["files"] += ["images/000999.png", "images.csv"]
    (seq / MARKER).write_text(json.dumps(m))
    (seq / "my_notes.txt").write_text("mine")
    assert _record(seq) == 0
    assert not (seq / "images.csv").exists() and not (seq / "images").exists()
    assert (seq / "my_notes.txt").read_text() == "mine"
    capsys.readouterr()


@pytest.mark.slow
def test_plot_on_nan_rows_changes_nothing_or_everything(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    assert cli.main(["run", "--scenario", "default", *SHORT, "--out", str(out)]) == 0
    lines = (out / "trace.csv").read_text().splitlines()
    n = len(lines[0].split(","))
    for i in range(len(lines) // 2, len(lines)):
        lines[i] = ",".join(["nan"] * n)
    (out / "trace.csv").write_text("\n".join(lines) + "\n")
    (out / "figures" / "my_plot.png").write_text("mine")
    before = _tree(out / "figures")
    capsys.readouterr()
    rc = cli.main(["plot", str(out)])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    after = _tree(out / "figures")
    assert after["my_plot.png"] == b"mine" and _debris(out) == []
    if rc == 0:
        assert all(after[k] != v for k, v in before.items() if k != "my_plot.png")
    else:
        assert rc == 2 and after == before and len(err.strip().splitlines()) == 1


def test_a_full_disk_in_the_middle_of_a_staged_plot_changes_nothing(tmp_path: Path,
                                                                    monkeypatch) -> None:
    from vsasfm.outdir import update_folder

    out = tmp_path / "o"
    with output_folder(out, "run") as st:
        (st / "figures").mkdir()
        (st / "figures" / "f1.png").write_text("old1")
        (st / "trace.csv").write_text("t\n")
    (out / "figures" / "mine.png").write_text("mine")
    with pytest.raises(OutputError):
        with update_folder(out, ("run",), "figures") as st:
            (st / "figures").mkdir()
            (st / "figures" / "f1.png").write_text("new1")
            raise OSError(errno.ENOSPC, "No space left on device", str(st / "figures/f2.png"))
    assert _tree(out) == {"figures/f1.png": b"old1", "figures/mine.png": b"mine",
                          "trace.csv": b"t\n"} and _debris(out) == []
    with update_folder(out, ("run",), "figures") as st:
        (st / "figures").mkdir()
        (st / "figures" / "f2.png").write_text("new2")
    assert _tree(out) == {"figures/f2.png": b"new2", "figures/mine.png": b"mine",
                          "trace.csv": b"t\n"}


_KILL_MID_COMMIT = r"""
import os, signal, sys
from pathlib import Path
import vsasfm.outdir as od

real, n = os.replace, [0]
def dying(a, b):
    n[0] += 1
    if n[0] == int(sys.argv[2]):  # SIGKILL in the middle of the swap's renames
        os.kill(os.getpid(), signal.SIGKILL)
    real(a, b)
os.replace = dying
with od.output_folder(sys.argv[1], "run") as st:
    for f in ("a.txt", "sub/b.txt", "c.txt"):
        (st / f).parent.mkdir(exist_ok=True)
        (st / f).write_text("new")
"""


@pytest.mark.parametrize("at", [1, 2, 3, 4, 5, 6, 7])
def test_sigkill_in_the_middle_of_the_swap(tmp_path: Path, at: int) -> None:
    """A folder with a user's file is swapped in by a journalled merge of renames; a
    SIGKILL between any two of them: the next command on the folder finishes the merge (or
    finds the old output untouched)."""
    out = tmp_path / "o"
    with output_folder(out, "run") as st:
        for f in ("a.txt", "sub/b.txt", "d.txt"):
            (st / f).parent.mkdir(exist_ok=True)
            (st / f).write_text("old")
    (out / "sub" / "mine.txt").write_text("mine")
    env = {**os.environ, "PYTHONPATH": SRC}
    p = subprocess.run([sys.executable, "-c", _KILL_MID_COMMIT, str(out), str(at)], env=env,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode in (0, -signal.SIGKILL), p.stderr
    recover(out)
    assert (out / "sub" / "mine.txt").read_text() == "mine"
    tree = _tree(out)
    del tree["sub/mine.txt"]
    assert tree in ({"a.txt": b"old", "sub/b.txt": b"old", "d.txt": b"old"},
                    {"a.txt": b"new", "sub/b.txt": b"new", "c.txt": b"new"}), tree
    assert set(read_marker(out)["files"]) == set(tree)
    assert _debris(out) == []


def test_lock_refuses_a_second_writer_in_process(tmp_path: Path) -> None:
    out = tmp_path / "o"
    with locked(out):
        with pytest.raises(ConfigError, match="being written by another vsasfm process"):
            with output_folder(out, "run"):
                pass
    assert not out.exists() and _debris(out) == []


def test_a_crash_into_a_new_nested_folder_creates_no_parent(tmp_path: Path) -> None:
    """A process that dies during the run (a segfault in a parser, SIGKILL) into a new
    ``a/b/out``: no parent folder was made (they are made only at the commit); the next
    command on it removes the staging folder and the lock."""
    out = tmp_path / "a" / "b" / "out"
    code = ("import os, signal, sys\nfrom vsasfm.outdir import output_folder\n"
            "with output_folder(sys.argv[1], 'run') as st:\n"
            "    (st / 'x.txt').write_text('x')\n"
            "    os.kill(os.getpid(), signal.SIGSEGV)\n")
    env = {**os.environ, "PYTHONPATH": SRC}
    p = subprocess.run([sys.executable, "-c", code, str(out)], env=env, capture_output=True,
                       timeout=60)
    assert p.returncode == -signal.SIGSEGV
    assert not (tmp_path / "a").exists()
    recover(out)
    assert list(tmp_path.iterdir()) == []
    with output_folder(out, "run") as st:  # and the retry is not blocked
        (st / "x.txt").write_text("x")
    assert (out / "x.txt").is_file() and _debris(out) == []


def test_a_full_disk_in_a_sweep_says_the_runs_done_are_kept(tmp_path: Path, capsys,
                                                            monkeypatch) -> None:
    """A writer library that keeps only the errno's text (pyarrow's ``Error writing bytes to
    file. Detail: [errno 28] ...``) is a full disk too: one line that says the finished runs
    stay and ``--resume`` continues."""
    import vsasfm.campaign.driver as driver

    out = tmp_path / "sw"

    def full(spec: object, out_dir: Path, **k: object) -> None:
        (Path(out_dir) / "runs").mkdir(parents=True)
        for i in range(3):
            (Path(out_dir) / "runs" / f"r{i}.json").write_text("{}")
        raise OSError("Error writing bytes to file. Detail: [errno 28] No space left on device")

    monkeypatch.setattr(driver, "run_sweep", full)
    rc = cli.main(["sweep", str(Path(__file__).parents[1] / "configs" / "sweeps" / "wide.toml"),
                   "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and "Traceback" not in err and err.count("\n") == 1, err
    assert "the 3 runs done are kept" in err and "--resume" in err
