"""A run as MCAP for Foxglove: ``vsasfm run --mcap`` and ``vsasfm export``, read back with the
``mcap`` reader (channels, schemas, message counts, first and last stamps, contents)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("foxglove")
pytest.importorskip("mcap")
pytest.importorskip("cv2")

from vsasfm.cli import main  # noqa: E402

SMALL_IMAGE = ['sensing.mode="image"', "run.duration_s=1.0", "sensing.width=320",
               "sensing.height=240", "sensing.px=300", "sensing.py=300", "sensing.u0=159.5",
               "sensing.v0=119.5"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("viewer") / "run"
    argv = ["run", "--scenario", "default", "--out", str(d), "--mcap"]
    for s in SMALL_IMAGE:
        argv += ["--set", s]
    assert main(argv) == 0
    return d


def _summary(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        chans = {ch.topic: (s.schemas[ch.schema_id].name, ch.message_encoding,
                            s.statistics.channel_message_counts[cid])
                 for cid, ch in s.channels.items()}
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        series = []
        for _, ch, m in r.iter_messages():
            first.setdefault(ch.topic, m.log_time)
            last[ch.topic] = m.log_time
            if ch.topic == "/vsasfm/series":
                series.append(json.loads(m.data))
    return chans, first, last, series


@pytest.mark.slow
def test_run_mcap_channels_counts_stamps(run_dir):
    from vsasfm.experiments.io import read_trace_csv

    tr = read_trace_csv(run_dir / "trace.csv")
    chans, first, last, series = _summary(run_dir / "run.mcap")
    assert chans["/camera/image"][0] == "foxglove.CompressedImage"
    assert chans["/camera/features"][0] == "foxglove.ImageAnnotations"
    assert chans["/tf"][0] == "foxglove.FrameTransforms"
    assert chans["/camera/calibration"][0] == "foxglove.CameraCalibration"
    assert chans["/vsasfm/series"][:2] == ("vsasfm.Series", "json")
    n = tr["t"].size
    assert chans["/vsasfm/series"][2] == n == chans["/tf"][2] == chans["/camera/features"][2]
    assert chans["/camera/image"][2] == 31  # 1 s at 30 fps, frames 0..30
    assert chans["/camera/calibration"][2] == 31
    assert chans["/vsasfm/summary"][2] == 1
    assert first["/vsasfm/series"] == 0 and last["/vsasfm/series"] == round(tr["t"][-1] * 1e9)
    assert first["/camera/image"] == 0 and last["/camera/image"] == 1_000_000_000
    # the series carry the trace
    assert np.allclose([m["nu"] for m in series], tr["nu"])
    assert np.allclose([m["Z_hat"][2] for m in series], 1.0 / tr["chi_hat2"])
    assert len(series[0]["q"]) == 6 and len(series[0]["e"]) == 8


def test_export_writes_a_new_file_and_refuses_to_overwrite(run_dir, tmp_path, capsys):
    out = tmp_path / "again.mcap"
    assert main(["export", str(run_dir), "--mcap", str(out)]) == 0
    a = _summary(out)[0]
    b = _summary(run_dir / "run.mcap")[0]
    assert a == b
    assert main(["export", str(run_dir), "--mcap", str(out)]) == 0  # its own: replaced
    assert _summary(out)[0] == b
    mine = tmp_path / "mine.mcap"
    mine.write_text("a user's file")
    capsys.readouterr()
    assert main(["export", str(run_dir), "--mcap", str(mine)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--mcap: {mine} exists and was not written by vsasfm" in err[0]
    assert mine.read_text() == "a user's file"
    assert main(["export", str(tmp_path), "--mcap", str(tmp_path / "x.mcap")]) == 2
    assert not (tmp_path / "x.mcap").exists()


def test_export_rrd(run_dir, tmp_path):
    """The Rerun recording (the rerun extra): written, entities and frames reported."""
    pytest.importorskip("rerun")
    from vsasfm.viewer.rerun import export_rrd

    out = tmp_path / "run.rrd"
    r = export_rrd(run_dir, out)
    assert out.read_bytes()[:4] in (b"RRF2", b"RRF3", b"RRF1")  # the .rrd file header
    assert r["frames"] == 31
    for e in ("world/camera", "world/camera/image", "world/camera/image/features",
              "series/nu", "series/Z_hat/3", "series/q/5"):
        assert e in r["entities"]
    from vsasfm.errors import ConfigError

    export_rrd(run_dir, out)  # its own export: replaced
    mine = tmp_path / "mine.rrd"
    mine.write_bytes(b"a user's recording")
    with pytest.raises(ConfigError, match="exists and was not written by vsasfm"):
        export_rrd(run_dir, mine)
    assert mine.read_bytes() == b"a user's recording"


@pytest.mark.slow
def test_run_without_images(tmp_path):
    """A camera-sensing run (points, no images): every channel but /camera/image."""
    d = tmp_path / "run"
    assert main(["run", "--scenario", "default", "--set", "run.duration_s=0.5", "--out",
                 str(d), "--mcap"]) == 0
    chans, first, last, series = _summary(d / "run.mcap")
    assert "/camera/image" not in chans
    assert chans["/camera/calibration"][2] == 1
    assert chans["/vsasfm/series"][2] == chans["/tf"][2] == len(series) == 51
    assert last["/tf"] == 500_000_000
