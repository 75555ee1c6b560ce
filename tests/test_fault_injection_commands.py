"""Fault injection on the commands that write a bag, a converted sequence, a tracked sequence or
an exported file (``convert``, ``record --format rosbag2``, ``track``, ``export``): the same
discipline as every other command (:mod:`vsasfm.outdir`), checked the same way as
``tests/test_fault_injection.py`` checks it for the others.

After every fault: the user's files are intact (in any subfolder), the output holds the old
output or the new one complete, no staging folder or lock is left, and the message is one
line. The faults: a rerun over a user's file, Ctrl-C at a moment Hypothesis picks, a full
disk (a size-limited tmpfs when the test may mount one, else a writer that fails after N
bytes), a second writer while one holds the output.

CPU: one small synthetic experiment (``bag_helpers``, 160x120 px, 1 s) and a 10-frame video;
the signal tests run a few examples each.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

pytest.importorskip("cv2")
pytest.importorskip("rosbags")

import bag_helpers as B  # noqa: E402
from test_fault_injection import _debris, _small_disk, _tree  # noqa: E402
from vsasfm.cli import main  # noqa: E402
from vsasfm.outdir import MARKER, locked, output_file, read_marker  # noqa: E402

SRC = str(Path(__file__).resolve().parents[1] / "src")
SIGNAL_SETTINGS = settings(max_examples=4, deadline=None, derandomize=True,
                           phases=[Phase.generate],
                           suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def seqs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two sequence folders of different lengths (``a``: 1 s, ``b``: 1.5 s) and the bag of
    ``a`` written by vsasfm (``bag``)."""
    d = tmp_path_factory.mktemp("cmds")
    a = B.write_folder(B.experiment(1.0), d / "seq_a")
    b = B.write_folder(B.experiment(1.5), d / "seq_b")
    assert main(["convert", str(a), str(d / "ref_a" / "bag")]) == 0
    assert main(["convert", str(b), str(d / "ref_b" / "bag")]) == 0
    return {"dir": d, "a": a, "b": b, "ref_a": d / "ref_a" / "bag", "ref_b": d / "ref_b" / "bag"}


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, lines
    assert "Traceback" not in err
    return lines[0]


def _bag_like(out: Path, ref: Path) -> bool:
    """Whether the bag folder ``out`` holds what vsasfm wrote in ``ref`` (the same name)."""
    t, r = _tree(out), _tree(ref)
    return all(t.get(k) == v for k, v in r.items())


# ----------------------------------------------------------------------------- reruns
def test_convert_rerun_keeps_the_users_files(seqs: dict[str, Path], tmp_path: Path,
                                             capsys) -> None:
    bag = tmp_path / "bag"
    assert main(["convert", str(seqs["a"]), str(bag)]) == 0
    assert read_marker(bag)["kind"] == "bag" and _bag_like(bag, seqs["ref_a"])
    (bag / "notes.txt").write_text("mine")
    (bag / "mine").mkdir()
    (bag / "mine" / "plot.png").write_text("mine too")
    assert main(["convert", str(seqs["b"]), str(bag)]) == 0  # its own bag: replaced
    assert _bag_like(bag, seqs["ref_b"])
    assert (bag / "notes.txt").read_text() == "mine"
    assert (bag / "mine" / "plot.png").read_text() == "mine too"
    assert _debris(bag) == []
    # a bag to a sequence folder, twice: a user's file inside its images/ is kept
    seq = tmp_path / "seq"
    assert main(["convert", str(bag), str(seq)]) == 0
    n_a, n_b = (len(list((seqs[k] / "images").glob("*.png"))) for k in "ab")
    assert len(list((seq / "images").glob("*.png"))) == n_b > n_a
    assert read_marker(seq)["kind"] == "convert"
    (seq / "images" / "my_frame.png").write_text("mine")
    assert main(["convert", str(seqs["ref_a"]), str(seq)]) == 0
    assert (seq / "images" / "my_frame.png").read_text() == "mine"
    assert len(list((seq / "images").glob("0*.png"))) == n_a  # the old frames are gone
    assert _debris(seq) == []
    # a folder vsasfm did not write is refused, naming it, and left as it was
    capsys.readouterr()
    assert main(["convert", str(seqs["a"]), str(seqs["b"])]) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"DST: {seqs['b']} is not empty and not a vsasfm output" in line
    assert "--force" not in line  # convert has no --force: the message does not offer it


def test_export_replaces_its_own_file_and_never_a_users(tmp_path: Path, capsys) -> None:
    pytest.importorskip("foxglove")
    run = tmp_path / "run"
    assert main(["run", "--scenario", "default", "--set", 'sensing.mode="ideal"', "--set",
                 "run.duration_s=0.3", "--out", str(run)]) == 0
    out = tmp_path / "views" / "run.mcap"  # a new folder too
    assert main(["export", str(run), "--mcap", str(out)]) == 0
    first = out.read_bytes()
    assert main(["export", str(run), "--mcap", str(out)]) == 0
    assert out.read_bytes()[:8] == first[:8] and _debris(out) == []
    out.write_bytes(b"edited by the user")  # now the user's: never overwritten
    capsys.readouterr()
    assert main(["export", str(run), "--mcap", str(out)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"--mcap: {out} exists and was not written by vsasfm" in line
    assert out.read_bytes() == b"edited by the user"
    assert main(["export", str(run), "--mcap", str(tmp_path / "x.mcap"), "--rrd",
                 str(tmp_path / "x.mcap")]) == 2
    assert "the same file" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "views"]


def _video(tmp: Path) -> Path:
    from test_track import _make_video

    return _make_video(tmp)[0]


def test_track_rerun_keeps_the_users_files(tmp_path: Path) -> None:
    video = _video(tmp_path)
    out = tmp_path / "tracked"
    argv = ["track", "--scenario", "default", "--video", str(video), "--out", str(out)]
    assert main([*argv, "--max-frames", "6"]) == 0
    assert read_marker(out)["kind"] == "track"
    (out / "images" / "my_frame.png").write_text("mine")
    (out / "my_notes.txt").write_text("mine too")
    assert main([*argv, "--max-frames", "4"]) == 0
    assert (out / "images" / "my_frame.png").read_text() == "mine"
    assert (out / "my_notes.txt").read_text() == "mine too"
    assert sorted(p.name for p in (out / "images").iterdir()) == [
        "000000.png", "000001.png", "000002.png", "000003.png", "my_frame.png"]
    assert (out / "images.csv").read_text().count("\n") == 5
    assert _debris(out) == []


# ----------------------------------------------------------------------------- Ctrl-C
def _interrupt(argv: list[str], delay: float) -> tuple[int, str]:
    env = {**os.environ, "PYTHONPATH": SRC}
    # Ctrl-C acted on even when this test runs with SIGINT ignored (a background job); an
    # interrupt before main's first line (the import) is not vsasfm's code yet
    code = ("import signal, sys\nsignal.signal(signal.SIGINT, signal.default_int_handler)\n"
            "print('start', flush=True)\ntry:\n"
            "    from vsasfm.cli import main\n    rc = main(sys.argv[1:])\n"
            "except KeyboardInterrupt:\n"
            "    print('vsasfm: interrupted; no output was changed', file=sys.stderr)\n"
            "    rc = 130\nsys.exit(rc)\n")
    p = subprocess.Popen([sys.executable, "-c", code, *argv], env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout is not None and p.stdout.readline() == "start\n"
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    return p.returncode, err


def _check_interrupt(rc: int, err: str, old: bool) -> None:
    assert "Traceback" not in err
    if rc == 130:
        assert old, "interrupted, but the old output is not in place"
        assert "no output was changed" in _one_line(err)
    else:
        # -SIGINT: the signal landed after main returned, while the interpreter shut down
        # (it restores the default action there): the new output is complete, nothing said
        assert rc in (0, -signal.SIGINT) and not old and "interrupted" not in err


@pytest.mark.slow
@SIGNAL_SETTINGS
@given(delay=st.floats(0.0, 2.5))
def test_ctrl_c_during_convert_leaves_the_old_bag_or_the_new_one(
        seqs: dict[str, Path], tmp_path_factory: pytest.TempPathFactory, delay: float) -> None:
    bag = tmp_path_factory.mktemp("sig") / "bag"
    assert main(["convert", str(seqs["a"]), str(bag)]) == 0
    (bag / "notes.txt").write_text("mine")
    old = _tree(bag)
    rc, err = _interrupt(["convert", str(seqs["b"]), str(bag)], delay)
    now = _tree(bag)
    assert now["notes.txt"] == b"mine"
    assert now == old or _bag_like(bag, seqs["ref_b"]), "a mixed bag"
    _check_interrupt(rc, err, now == old)
    assert _debris(bag) == []


@pytest.mark.slow
@SIGNAL_SETTINGS
@given(delay=st.floats(0.0, 3.0))
def test_ctrl_c_during_export_leaves_the_old_file_or_the_new_one(
        tmp_path_factory: pytest.TempPathFactory, delay: float) -> None:
    pytest.importorskip("foxglove")
    d = tmp_path_factory.mktemp("sigx")
    run = d / "run"
    assert main(["run", "--scenario", "default", "--set", 'sensing.mode="ideal"', "--set",
                 "run.duration_s=0.3", "--out", str(run)]) == 0
    out = d / "run.mcap"
    with output_file(out, "--mcap") as tmp:  # an old export (vsasfm's) to replace
        tmp.write_bytes(b"old export")
    rc, err = _interrupt(["export", str(run), "--mcap", str(out)], delay)
    data = out.read_bytes()
    assert data == b"old export" or data[:5] == b"\x89MCAP"
    _check_interrupt(rc, err, data == b"old export")
    assert _debris(out) == [] and sorted(p.name for p in d.iterdir()) == [
        f".run.mcap{MARKER}", "run", "run.mcap"]


@pytest.mark.slow
@SIGNAL_SETTINGS
@given(delay=st.floats(0.0, 3.0))
def test_ctrl_c_during_track_leaves_the_old_sequence_or_a_whole_new_one(
        tmp_path_factory: pytest.TempPathFactory, delay: float) -> None:
    d = tmp_path_factory.mktemp("sigt")
    video = _video(d)
    out = d / "tracked"
    argv = ["track", "--scenario", "default", "--video", str(video), "--out", str(out)]
    assert main([*argv, "--max-frames", "3"]) == 0
    (out / "images" / "my_frame.png").write_text("mine")
    old = _tree(out)
    rc, err = _interrupt([*argv, "--max-frames", "12"], delay)
    now = _tree(out)
    assert now["images/my_frame.png"] == b"mine"
    rows = (out / "images.csv").read_text().splitlines()[1:]
    frames = sorted(k for k in now if k.startswith("images/0"))
    assert frames == sorted(r.split(",")[1] for r in rows), "a mixed sequence"
    # Ctrl-C during the capture ends it and what was tracked is written (exit 0, complete,
    # with one warning line that says so)
    if rc == 0 and "interrupted: writing what was tracked" in err:
        assert now != old and err.count("\n") == 1 and "Traceback" not in err
    else:
        _check_interrupt(rc, err, now == old)
    assert _debris(out) == []


# ----------------------------------------------------------------------------- a full disk
def _size_kb(d: Path) -> int:
    return sum(p.stat().st_size for p in d.rglob("*") if p.is_file()) // 1024 + 1


def test_a_full_disk_during_convert_is_one_line_and_leaves_nothing(
        seqs: dict[str, Path], tmp_path: Path, capsys) -> None:
    kb_a, kb_b = _size_kb(seqs["ref_a"]), _size_kb(seqs["ref_b"])
    (tmp_path / "d1").mkdir()
    (tmp_path / "d2").mkdir()
    with _small_disk(tmp_path / "d1", kb_b // 2) as disk:  # a new bag that does not fit
        capsys.readouterr()
        assert main(["convert", str(seqs["b"]), str(disk / "bag")]) == 1
        line = _one_line(capsys.readouterr().err)
        assert "vsasfm: error:" in line and "nothing was changed there" in line
        assert list(disk.iterdir()) == []  # no bag, no staging folder, no lock
    with _small_disk(tmp_path / "d2", kb_a + kb_b // 2 + 8) as disk:  # the old one fits
        bag = disk / "bag"
        assert main(["convert", str(seqs["a"]), str(bag)]) == 0
        (bag / "notes.txt").write_text("mine")
        old = _tree(bag)
        capsys.readouterr()
        assert main(["convert", str(seqs["b"]), str(bag)]) == 1  # the new one does not
        assert "nothing was changed there" in _one_line(capsys.readouterr().err)
        assert _tree(bag) == old and _debris(bag) == []
        assert sorted(p.name for p in disk.iterdir()) == ["bag"]


def test_a_full_disk_during_export_is_one_line_and_leaves_nothing(tmp_path: Path,
                                                                  capsys) -> None:
    pytest.importorskip("foxglove")
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16k", "tmpfs",
                                            str(mnt)], capture_output=True).returncode:
        pytest.skip("a size-limited tmpfs cannot be mounted here (the MCAP writer is native)")
    try:
        run = tmp_path / "run"
        assert main(["run", "--scenario", "default", "--set", 'sensing.mode="ideal"', "--set",
                     "run.duration_s=0.3", "--out", str(run)]) == 0
        capsys.readouterr()
        assert main(["export", str(run), "--mcap", str(mnt / "run.mcap")]) == 1
        line = _one_line(capsys.readouterr().err)
        assert "vsasfm: error:" in line and "nothing was changed there" in line
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


# ----------------------------------------------------------------------------- two writers
def test_a_second_writer_is_refused_at_once(seqs: dict[str, Path], tmp_path: Path,
                                            capsys) -> None:
    bag = tmp_path / "bag"
    with locked(bag):
        assert main(["convert", str(seqs["a"]), str(bag)]) == 2
        assert "being written by another vsasfm process" in _one_line(capsys.readouterr().err)
    assert not bag.exists()
    seq = tmp_path / "seq"
    with locked(seq):
        assert main(["convert", str(seqs["ref_a"]), str(seq)]) == 2
        assert "being written by another vsasfm process" in _one_line(capsys.readouterr().err)
    out = tmp_path / "run.mcap"
    with output_file(out, "--mcap") as tmp:  # an export under way
        tmp.write_bytes(b"x")
        assert main(["export", str(tmp_path), "--mcap", str(out)]) == 2
        assert "being written by another vsasfm process" in _one_line(capsys.readouterr().err)
    assert out.read_bytes() == b"x" and _debris(out) == []


def test_ctrl_c_between_two_exports_says_which_file_was_written(tmp_path: Path, capsys,
                                                                monkeypatch) -> None:
    pytest.importorskip("foxglove")
    import vsasfm.viewer.rerun as vr

    run = tmp_path / "run"
    assert main(["run", "--scenario", "default", "--set", 'sensing.mode="ideal"', "--set",
                 "run.duration_s=0.3", "--out", str(run)]) == 0

    def interrupted(*a: object, **k: object) -> None:
        raise KeyboardInterrupt
    monkeypatch.setattr(vr, "export_rrd", interrupted)
    capsys.readouterr()
    a, b = tmp_path / "a.mcap", tmp_path / "b.rrd"
    assert main(["export", str(run), "--mcap", str(a), "--rrd", str(b)]) == 130
    line = _one_line(capsys.readouterr().err)
    assert line == f"vsasfm: interrupted; {a} written, {b} not (left as it was)"
    assert a.read_bytes()[:5] == b"\x89MCAP" and not b.exists() and _debris(b) == []
