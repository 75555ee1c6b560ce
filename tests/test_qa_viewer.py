"""``vsasfm export`` of run folders a user damaged or edited: one line, exit 2, no file
written (never a traceback), and no NaN in the MCAP file."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("mcap")
pytest.importorskip("cv2")

from vsasfm.cli import main  # noqa: E402


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A short run without images (0.5 s; no rendering, no video)."""
    d = tmp_path_factory.mktemp("qa_viewer") / "run"
    assert main(["run", "--scenario", "default", "--set", "run.duration_s=0.5", "--out",
                 str(d)]) == 0
    return d


def _copy(run_dir: Path, tmp_path: Path, name: str) -> Path:
    p = tmp_path / name
    shutil.copytree(run_dir, p)
    return p


def _fails(capsys, run: Path, out: Path, *needles: str) -> None:
    assert main(["export", str(run), "--mcap", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}")]


def test_trace_without_a_column_of_the_config(run_dir, tmp_path, capsys):
    """A trace.csv without the joints' columns (edited, or of another run than config.toml):
    a KeyError traceback ('q0')."""
    run = _copy(run_dir, tmp_path, "no_q0")
    lines = (run / "trace.csv").read_text().splitlines()
    j = lines[0].split(",").index("q0")
    (run / "trace.csv").write_text("\n".join(
        ",".join(x for i, x in enumerate(ln.split(",")) if i != j) for ln in lines) + "\n")
    _fails(capsys, run, tmp_path / "no_q0.mcap", "trace.csv has no column(s) 'q0'",
           "6 joints")


@pytest.mark.parametrize("content", [b"", b"\x00garbage" * 100, "truncated"])
def test_unreadable_camera_video(run_dir, tmp_path, capsys, content):
    """camera.mp4 empty, garbage, or cut short (a recording interrupted before its index):
    an OSError traceback with ffmpeg's whole build configuration."""
    pytest.importorskip("imageio_ffmpeg")
    run = _copy(run_dir, tmp_path, "bad_video")
    if content == "truncated":
        import cv2
        import numpy as np

        vw = cv2.VideoWriter(str(run / "camera.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0,
                             (64, 48))
        for k in range(10):
            vw.write(np.full((48, 64, 3), 10 * k, np.uint8))
        vw.release()
        data = (run / "camera.mp4").read_bytes()
        (run / "camera.mp4").write_bytes(data[: len(data) // 2])
    else:
        (run / "camera.mp4").write_bytes(content)
    _fails(capsys, run, tmp_path / "bad_video.mcap", "camera.mp4: cannot be read",
           "truncated or corrupt")


def test_non_finite_pose_row_has_no_transform(run_dir, tmp_path):
    """A trace row whose joints are NaN: its /tf message is left out (it carried NaN)."""
    from mcap.reader import make_reader

    run = _copy(run_dir, tmp_path, "nan_row")
    lines = (run / "trace.csv").read_text().splitlines()
    head = lines[0].split(",")
    row = lines[5].split(",")
    for i, c in enumerate(head):
        if c.startswith("q") and c[1:].isdigit():
            row[i] = "nan"
    lines[5] = ",".join(row)
    (run / "trace.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "nan_row.mcap"
    assert main(["export", str(run), "--mcap", str(out)]) == 0
    with open(out, "rb") as f:
        s = make_reader(f).get_summary()
    counts = {ch.topic: s.statistics.channel_message_counts[cid]
              for cid, ch in s.channels.items()}
    assert counts["/tf"] == counts["/vsasfm/series"] - 1 == len(lines) - 2


def test_another_kind_of_vsasfm_output(tmp_path, capsys):
    """An estimate (or record, bag, convert) output given as RUN_DIR: the line said it "has
    no such figures" (the wording of ``vsasfm plot``) and allowed a paper folder, which
    export refuses next."""
    est = tmp_path / "est"
    est.mkdir()
    (est / "summary.json").write_text("{}")
    (est / ".vsasfm.json").write_text('{"kind": "estimate", "entries": ["summary.json"]}')
    _fails(capsys, est, tmp_path / "est.mcap", "is a vsasfm estimate output",
           "nothing to export", "a `vsasfm run` output folder")


def test_a_run_of_the_primitive_engine(run_dir, tmp_path, capsys):
    """A sphere run (its config.toml: the primitive_sphere scenario's, resolved; no engine
    run needed to read it): the line was "scene.target: 'sphere' has no points (it runs on
    the primitive engine: vsasfm run / vsasfm paper)", which the user had just run; it now
    says what export does not draw."""
    run = _copy(run_dir, tmp_path, "sphere")
    assert main(["config", "--scenario", "primitive_sphere"]) == 0
    (run / "config.toml").write_text(capsys.readouterr().out)
    _fails(capsys, run, tmp_path / "sphere.mcap", "primitive engine",
           "scene.target = 'sphere'", "not exported yet")
    # inside `vsasfm run --mcap` (the run's stage): the option is named, not the stage
    from vsasfm.errors import ConfigError
    from vsasfm.viewer.cli import export_run_files

    with pytest.raises(ConfigError, match=r"^--mcap / --rrd: this is a run of the primitive"):
        export_run_files(run, run / "run.mcap", run / "run.rrd", staged=False)
    assert not (run / "run.mcap").exists()


def test_run_with_a_viewer_file_of_the_primitive_engine_is_refused_before_the_run(
        tmp_path, capsys, monkeypatch):
    """``vsasfm run --scenario primitive_sphere --mcap``: refused (exit 2, the option named)
    before anything is simulated or written; the refusal came after the run, which was lost."""
    import vsasfm.sim.simulator as simulator

    def no_run(*a, **k):
        raise AssertionError("simulated before the refusal")

    monkeypatch.setattr(simulator, "simulate", no_run)
    out = tmp_path / "out"
    for opt in ("--mcap", "--rrd"):
        assert main(["run", "--scenario", "primitive_sphere", opt, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"{opt} of the primitive engine" in err and "not exported yet" in err
        assert not out.exists()
