"""Recorded sequences: vsasfm record -> vsasfm estimate, and the faults of a
sequence (missing image, non-increasing or gapped timestamps, a short twist file)."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from vsasfm.errors import ConfigError
from vsasfm.experiments.sequence import SequenceError, estimate, record
from vsasfm.sim.config import load

pytestmark = pytest.mark.skipif(importlib.util.find_spec("cv2") is None,
                                reason="opencv-python-headless not installed")
DEFAULT = Path(__file__).parents[1] / "src/vsasfm/configs/default.toml"
WIDE_KEY = "sensing.calibration=package:wide_lens.yaml"


def _vision_ok() -> bool:
    if importlib.util.find_spec("mujoco") is None:
        return False
    from vsasfm.vision.backend import choose_backend

    try:
        choose_backend()
    except Exception:
        return False
    return True


@pytest.fixture(scope="module")
def camera_seq(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("seq") / "cam"
    record(load(DEFAULT, ["sensing.mode=camera", "run.duration_s=12", WIDE_KEY],
        profile="paper"), d)
    return d


@pytest.fixture(scope="module")
def image_seq(tmp_path_factory) -> Path:
    if not _vision_ok():
        pytest.skip("no vision extra / GL backend")
    d = tmp_path_factory.mktemp("seq") / "img"
    record(load(DEFAULT, ["sensing.mode=image", "run.duration_s=1", WIDE_KEY], profile="paper"), d)
    return d


def _quiet(msgs: list[str]):
    return msgs.append


def test_record_writes_the_documented_files(camera_seq) -> None:
    for f in ("sequence.toml", "calibration.yaml", "target.toml", "points.csv", "twists.csv",
              "joints.csv", "ground_truth.csv", "live_estimates.csv", "config.toml",
              "summary.json"):
        assert (camera_seq / f).is_file(), f
    head = (camera_seq / "points.csv").read_text().splitlines()[0]
    assert head == "t,u0,v0,u1,v1,u2,v2,u3,v3"
    assert (camera_seq / "twists.csv").read_text().startswith("t,vx,vy,vz,wx,wy,wz\n")


def test_camera_round_trip_matches_live_and_truth(camera_seq, tmp_path) -> None:
    msgs: list[str] = []
    s = estimate(camera_seq, tmp_path / "e", warn=_quiet(msgs))
    assert s["rel_err_vs_live_max"] < 1e-2  # the bar: within 1 % of the live run
    assert max(s["rel_err_vs_live_end"]) < 1e-6
    assert s["rel_err_end_vs_truth_max"] < 2e-2  # within 2 % of the truth at the end
    assert s["compared_samples"] > 1000
    assert (tmp_path / "e" / "estimates.csv").is_file()
    assert (tmp_path / "e" / "figures" / "depths.png").stat().st_size > 5000
    assert json.loads((tmp_path / "e" / "summary.json").read_text())["frames_used"] > 300


def test_joint_states_give_the_same_estimates(camera_seq, tmp_path) -> None:
    seq = tmp_path / "j"
    shutil.copytree(camera_seq, seq)
    m = (seq / "sequence.toml").read_text()
    m = m.replace('kind = "twists"\nfile = "twists.csv"',
                  'kind = "joints"\nfile = "joints.csv"\nrobot = "gantry"')
    (seq / "sequence.toml").write_text(m)
    (seq / "twists.csv").unlink()
    a = estimate(camera_seq, tmp_path / "a", warn=_quiet([]))
    b = estimate(seq, tmp_path / "b", warn=_quiet([]))
    assert np.allclose(a["Z_hat_end"], b["Z_hat_end"], rtol=1e-12)


def test_image_round_trip(image_seq, tmp_path) -> None:
    assert (image_seq / "images" / "000000.png").is_file()
    s = estimate(image_seq, tmp_path / "e", warn=_quiet([]))
    assert s["features"] == "images" and s["frames_used"] == 30
    assert s["rel_err_vs_live_max"] < 1e-2


@pytest.mark.slow
def test_apriltag_image_round_trip(tmp_path) -> None:
    """An AprilTag sequence: the corners identified by tag id and corner index (target.toml
    carries the tag keys, no first-frame pixels needed), estimates as the live run's."""
    if not _vision_ok():
        pytest.skip("no vision extra / GL backend")
    d = tmp_path / "tag"
    record(load(DEFAULT, ["sensing.mode=image", "run.duration_s=1", 'scene.target="apriltag"',
                          "scene.tag_ids=[5]"], profile="paper"), d)
    tt = (d / "target.toml").read_text()
    assert 'target = "apriltag"' in tt and "tag_ids = [5]" in tt
    tt = tt.split("[first_frame]")[0]  # not needed by the tag tracker
    (d / "target.toml").write_text(tt)
    s = estimate(d, tmp_path / "e", warn=_quiet([]))
    assert s["features"] == "images" and s["frames_used"] == 30
    assert s["rel_err_vs_live_max"] < 1e-2


def test_missing_image_is_an_error_or_a_documented_skip(image_seq, tmp_path) -> None:
    seq = tmp_path / "s"
    shutil.copytree(image_seq, seq)
    (seq / "images" / "000012.png").unlink()
    with pytest.raises(SequenceError, match=r"images\.csv: line 14: missing image "
                                            r"'images/000012\.png'"):
        estimate(seq, tmp_path / "e", warn=_quiet([]))
    assert not (tmp_path / "e").exists()  # nothing half-written
    s = estimate(seq, tmp_path / "e", skip_missing=True, warn=_quiet([]))
    assert s["frames_missing_skipped"] == ["images/000012.png"]
    assert s["frames_used"] == 29


def _rewrite_points(seq: Path, fn) -> None:
    p = seq / "points.csv"
    lines = p.read_text().splitlines()
    p.write_text("\n".join(fn(lines)) + "\n")


def test_non_increasing_timestamps_are_an_error(camera_seq, tmp_path) -> None:
    seq = tmp_path / "s"
    shutil.copytree(camera_seq, seq)

    def swap(lines):
        lines[5], lines[6] = lines[6], lines[5]
        return lines

    _rewrite_points(seq, swap)
    with pytest.raises(SequenceError, match=r"points\.csv: timestamps must increase strictly: "
                                            r"line 7"):
        estimate(seq, tmp_path / "e", warn=_quiet([]))


def test_a_gap_in_the_frames_is_reported(camera_seq, tmp_path) -> None:
    seq = tmp_path / "s"
    shutil.copytree(camera_seq, seq)
    _rewrite_points(seq, lambda lines: lines[:100] + lines[130:])  # 1 s without frames
    msgs: list[str] = []
    s = estimate(seq, tmp_path / "e", warn=_quiet(msgs))
    assert len(s["gaps"]) == 1 and s["gaps"][0][1] - s["gaps"][0][0] > 0.9
    assert any("gap" in m for m in msgs)
    assert s["rel_err_end_vs_truth_max"] < 2e-2  # the estimator predicts across it


def test_a_short_twist_file_skips_the_frames_after_it(camera_seq, tmp_path) -> None:
    seq = tmp_path / "s"
    shutil.copytree(camera_seq, seq)
    p = seq / "twists.csv"
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines[:6001]) + "\n")  # 6 s of 12
    msgs: list[str] = []
    s = estimate(seq, tmp_path / "e", warn=_quiet(msgs))
    assert s["frames_outside_motion"] > 150
    assert s["t_end"] == pytest.approx(5.999)
    assert any("outside the motion file" in m for m in msgs)


def test_bad_sequences_are_named(tmp_path, camera_seq) -> None:
    with pytest.raises(SequenceError, match="not a sequence folder"):
        estimate(tmp_path, tmp_path / "e")
    seq = tmp_path / "s"
    shutil.copytree(camera_seq, seq)
    (seq / "target.toml").write_text('[scene]\ntarget = "square"\nside_m = -1.0\n')
    with pytest.raises(SequenceError, match=r"target\.toml: scene\.side_m"):
        estimate(seq, tmp_path / "e")
    shutil.copy(camera_seq / "target.toml", seq / "target.toml")
    (seq / "calibration.yaml").unlink()
    with pytest.raises(ConfigError, match="sensing.calibration: no such file"):
        estimate(seq, tmp_path / "e")


def test_estimate_refuses_a_foreign_output_folder(camera_seq, tmp_path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    with pytest.raises(ConfigError, match="--out: .* not empty and not a vsasfm output"):
        estimate(camera_seq, out, warn=_quiet([]))
    assert (out / "summary.json").read_text() == "{}"
    estimate(camera_seq, tmp_path / "e", figure=False, warn=_quiet([]))
    estimate(camera_seq, tmp_path / "e", figure=False, warn=_quiet([]))  # its own: replaced


def test_record_refuses_a_foreign_folder_and_ideal_sensing(tmp_path) -> None:
    (tmp_path / "mine.txt").write_text("user data")
    with pytest.raises(ConfigError, match="--out: .* not empty and not a vsasfm output"):
        record(load(DEFAULT, ["run.duration_s=0.1"], profile="paper"), tmp_path)
    assert (tmp_path / "mine.txt").read_text() == "user data"
    with pytest.raises(ConfigError, match="sensing.mode: 'ideal' has no camera frames"):
        record(load(DEFAULT, ["sensing.mode=ideal", "run.duration_s=0.1"],
            profile="paper"), tmp_path / "n")


def test_cli_record_and_estimate(tmp_path, capsys) -> None:
    from vsasfm.cli import main

    seq = tmp_path / "seq"
    assert main(["record", "--scenario", "default", "--sensing", "camera", "--set",
                 "run.duration_s=2", "--out", str(seq)]) == 0
    assert main(["estimate", str(seq), "--out", str(tmp_path / "e")]) == 0
    assert "vs the live run" in capsys.readouterr().out
    assert main(["estimate", str(tmp_path / "nothing"), "--out", str(tmp_path / "e2")]) == 2


def test_a_single_frame_is_warned_about(camera_seq, tmp_path) -> None:
    """One frame (the points file cut to its first row): the estimate is the prior carried
    by the motion, which a summary alone does not tell from an estimate; a warning says so.
    Two frames or more: no such warning."""
    seq = tmp_path / "s"
    shutil.copytree(camera_seq, seq)
    _rewrite_points(seq, lambda lines: lines[:2])
    msgs: list[str] = []
    s = estimate(seq, tmp_path / "e", warn=_quiet(msgs))
    assert s["frames_used"] == 1
    assert any("one frame inside" in m and "2 frames or more" in m for m in msgs)
    msgs.clear()
    estimate(camera_seq, tmp_path / "f", warn=_quiet(msgs))
    assert not any("one frame inside" in m for m in msgs)
