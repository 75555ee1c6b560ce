"""Output folders (vsasfm.outdir): never delete or overwrite what vsasfm did
not write; refuse foreign folders before simulating; stage and move into place; --force
replaces only vsasfm's own files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from vsasfm.errors import ConfigError
from vsasfm.outdir import (
    MARKER,
    check_output_folder,
    discard_created,
    output_folder,
    prepare_in_place,
    read_marker,
)


def _write(stage: Path, names: dict[str, str]) -> None:
    for n, text in names.items():
        (stage / n).parent.mkdir(parents=True, exist_ok=True)
        (stage / n).write_text(text)


def test_new_folder_is_staged_then_moved_with_its_marker(tmp_path: Path) -> None:
    out = tmp_path / "a" / "b" / "out"
    with output_folder(out, "run") as stage:
        # beside it, in the nearest folder that exists: no parent is made before the commit
        assert stage.parent == tmp_path and not (tmp_path / "a").exists()
        _write(stage, {"summary.json": "{}", "figures/f.png": "x"})
    m = read_marker(out)
    assert m is not None and m["kind"] == "run" and m["entries"] == ["figures", "summary.json"]
    assert sorted(os.listdir(out.parent)) == ["out"]  # no stage left behind
    assert sorted(os.listdir(tmp_path)) == ["a"]
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # as mkdir makes it, not 0700


def test_failure_leaves_nothing_and_removes_created_parents(tmp_path: Path) -> None:
    out = tmp_path / "new" / "deeper" / "out"
    with pytest.raises(RuntimeError), output_folder(out, "paper") as stage:
        _write(stage, {"summary.json": "{}"})
        raise RuntimeError("simulation failed")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(KeyboardInterrupt), output_folder(tmp_path / "o", "paper"):
        raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_foreign_folder_refused_before_anything(tmp_path: Path) -> None:
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "mine.txt").write_text("precious")
    entered = False
    with pytest.raises(ConfigError, match="not empty and not a vsasfm output"):
        with output_folder(notes, "paper"):
            entered = True
    assert not entered and sorted(os.listdir(tmp_path)) == ["notes"]
    assert sorted(os.listdir(notes)) == ["mine.txt"]


def test_same_kind_replaced_keeping_user_files(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with output_folder(out, "paper") as st:
        _write(st, {"summary.json": "1", "case1/trace.csv": "1"})
    (out / "my_notes.md").write_text("keep me")
    with output_folder(out, "paper") as st:
        _write(st, {"summary.json": "2", "report.md": "2"})
    assert (out / "my_notes.md").read_text() == "keep me"
    assert (out / "summary.json").read_text() == "2"
    assert not (out / "case1").exists()  # vsasfm's own old entry: replaced
    assert read_marker(out)["entries"] == ["report.md", "summary.json"]
    # without user files the folder is swapped whole
    (out / "my_notes.md").unlink()
    with output_folder(out, "paper") as st:
        _write(st, {"summary.json": "3"})
    assert sorted(os.listdir(out)) == [MARKER, "summary.json"]


def test_other_kind_refused_force_replaces_only_vsasfm_files(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with output_folder(out, "paper") as st:
        _write(st, {"summary.json": "paper", "case1/x": "1"})
    (out / "notes.txt").write_text("user")
    with pytest.raises(ConfigError, match="is a vsasfm paper output, not a run output"):
        check_output_folder(out, "run")
    with output_folder(out, "run", force=True) as st:
        _write(st, {"summary.json": "run", "trace.csv": "1"})
    assert (out / "notes.txt").read_text() == "user"
    assert (out / "summary.json").read_text() == "run" and not (out / "case1").exists()
    assert read_marker(out)["kind"] == "run"


def test_force_never_overwrites_a_user_file(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("the user's")
    with pytest.raises(ConfigError, match="was not written by vsasfm"):
        check_output_folder(out, "run", force=True, entries=["summary.json"])
    # a clash found only at the end keeps both the user's file and the results
    with pytest.raises(ConfigError, match="the results are in"):
        with output_folder(out, "run", force=True) as st:
            _write(st, {"summary.json": "ours"})
    assert (out / "summary.json").read_text() == "the user's"
    left = [p for p in tmp_path.iterdir() if p.name != "out"]
    assert len(left) == 1 and (left[0] / "summary.json").read_text() == "ours"


@pytest.mark.parametrize("make, msg", [
    (lambda p: p.write_text("x"), "is a file"),
    (lambda p: p.symlink_to(p.parent / "nowhere"), "does not exist"),
    (lambda p: ((p.parent / "f").write_text("x"), p.symlink_to(p.parent / "f")),
     "symbolic link to a file"),
])
def test_unusable_paths_refused(tmp_path: Path, make, msg: str) -> None:
    p = tmp_path / "out"
    make(p)
    before = sorted(os.listdir(tmp_path))
    with pytest.raises(ConfigError, match=msg):
        with output_folder(p, "run"):
            pass
    assert sorted(os.listdir(tmp_path)) == before


def test_parent_is_a_file_and_symlink_to_folder(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        check_output_folder(tmp_path / "f" / "out", "run")
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real)
    with output_folder(tmp_path / "link", "run") as st:
        _write(st, {"a": "1"})
    assert (tmp_path / "link").is_symlink() and (real / "a").is_file()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere")
def test_read_only_parent_refused(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(ConfigError, match="permission denied"):
            check_output_folder(ro / "out", "run")
    finally:
        ro.chmod(0o700)


def test_in_place_sweep_folder_and_discard(tmp_path: Path) -> None:
    out = tmp_path / "x" / "sweep"
    t = prepare_in_place(out, "sweep", ["sweep.json", "runs"])
    (out / "sweep.json").write_text("{}")
    (out / "runs").mkdir()
    assert read_marker(out)["kind"] == "sweep"
    with pytest.raises(ConfigError, match="already holds a vsasfm sweep"):
        prepare_in_place(out, "sweep", ["sweep.json", "runs"])
    assert prepare_in_place(out, "sweep", ["sweep.json"], resume=True).state == "own"
    discard_created(t)  # a start that failed: nothing left, created parents too
    assert list(tmp_path.iterdir()) == []
    # an empty folder of the user's stays (empty)
    e = tmp_path / "e"
    e.mkdir()
    t = prepare_in_place(e, "sweep", ["sweep.json"])
    discard_created(t)
    assert e.is_dir() and list(e.iterdir()) == []


def test_damaged_marker_is_not_a_vsasfm_output(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / MARKER).write_text("{not json")
    (out / "x").write_text("1")
    assert read_marker(out) is None
    with pytest.raises(ConfigError, match="not a vsasfm output"):
        check_output_folder(out, "run")
    (out / MARKER).write_text(json.dumps({"kind": "run", "entries": ["../x", "x"]}))
    assert read_marker(out)["entries"] == ["x"]


def test_outputs_from_before_markers_are_recognized(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    for f, text in {"trace.csv": "t,nu\n", "config.toml": "", "notes.txt": "mine",
                    "summary.json": json.dumps({"end_reason": "completed"})}.items():
        (run / f).write_text(text)
    t = check_output_folder(run, "run")
    assert t.state == "own" and "notes.txt" in t.foreign and "trace.csv" in t.owned
    with output_folder(run, "run") as st:
        _write(st, {"trace.csv": "new"})
    assert (run / "notes.txt").read_text() == "mine" and not (run / "summary.json").exists()
    paper = tmp_path / "paper"
    (paper / "case1").mkdir(parents=True)
    (paper / "config.toml").write_text("")
    (paper / "summary.json").write_text(json.dumps({"runs": {"case1": {}}, "claims": []}))
    assert check_output_folder(paper, "paper").owned == ["case1", "config.toml",
                                                          "summary.json"]
    with pytest.raises(ConfigError, match="vsasfm paper output, not a run output"):
        check_output_folder(paper, "run")


def test_output_file_replaces_its_own_file_and_never_a_users(tmp_path: Path) -> None:
    from vsasfm.errors import OutputError
    from vsasfm.outdir import output_file

    f = tmp_path / "new" / "x.bin"  # its parent is made at the rename
    with output_file(f) as tmp:
        assert not (tmp_path / "new").exists()
        tmp.write_bytes(b"one")
    with output_file(f) as tmp:  # vsasfm's: replaced
        tmp.write_bytes(b"two")
    assert f.read_bytes() == b"two"
    assert sorted(p.name for p in f.parent.iterdir()) == [".x.bin.vsasfm.json", "x.bin"]
    f.write_bytes(b"edited")  # changed since: the user's now
    with pytest.raises(ConfigError, match="exists and was not written by vsasfm"):
        with output_file(f):
            pass
    assert f.read_bytes() == b"edited"
    (tmp_path / "link").symlink_to(f)
    with pytest.raises(ConfigError, match="symbolic link"):
        with output_file(tmp_path / "link"):
            pass
    with pytest.raises(ConfigError, match="is a folder"):
        with output_file(tmp_path / "new"):
            pass
    y = tmp_path / "y.bin"
    with pytest.raises(RuntimeError):  # a failing writer: nothing at y, nothing beside it
        with output_file(y) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("the writer failed")
    with pytest.raises(OutputError, match="nothing was written"):
        with output_file(y):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "new"]
