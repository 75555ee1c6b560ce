"""Inputs validated at the boundary: one line naming the file or the key that is the cause
(calibration files, sequences, study grids, configuration keys), never a traceback, a NaN
result or a message blaming another key."""

from __future__ import annotations

import json
import re
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vsasfm import cli
from vsasfm.errors import ConfigError
from vsasfm.experiments.sequence import SequenceError, estimate, record
from vsasfm.sim.config import load
from vsasfm.vision.calibration import CALIBRATION_DIR, MAX_FILE_BYTES, load_calibration

DEFAULT = Path(__file__).parents[1] / "src/vsasfm/configs/default.toml"
XML = (CALIBRATION_DIR / "wide_lens.xml").read_text()


# ----------------------------------------------------------------------------- calibration
@pytest.mark.parametrize("name, text, msg", [
    ("trunc.xml", XML[: len(XML) // 2], "not a readable OpenCV FileStorage file .OpenCV: .*"
                                        "Parsing error"),
    ("syntax.yaml", "%YAML:1.0\n---\nimage_width: 640\ncamera_matrix: !!opencv-matrix\n"
                    "  rows: 3\n  cols: [3\n", "not a readable OpenCV FileStorage file"),
    ("ros.yaml", "image_width: 640\ncamera_matrix: {rows: 3, data: [1, 2\n", "not valid YAML"),
    ("wide.xml", re.sub(r"<image_width>\s*\d+", "<image_width>100000", XML),
     "image_width: 100000 .allowed: an integer from 1 to 16384 px"),
    ("cx.xml", re.sub(r"(<camera_matrix[^>]*>.*?<data>\s*\S+\s+\S+\s+)(\S+)", r"\g<1>1e9",
                      XML, flags=re.S), "principal point .* outside the"),
])
def test_a_bad_calibration_file_is_one_line(tmp_path: Path, name: str, text: str,
                                            msg: str) -> None:
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(ConfigError, match=f"sensing.calibration: {re.escape(str(p))}: .*{msg}"):
        load_calibration(p)


def test_a_huge_calibration_file_is_refused_unread(tmp_path: Path) -> None:
    p = tmp_path / "big.yaml"
    with open(p, "wb") as fh:  # sparse: nothing is written, the size is what is checked
        fh.truncate(100 * MAX_FILE_BYTES)
    with pytest.raises(ConfigError, match="104857600 bytes .allowed: at most 1048576"):
        load_calibration(p)


def test_a_lens_that_throws_the_target_out_of_the_image_is_blamed(tmp_path: Path) -> None:
    from vsasfm.sim.scene import build_scene

    p = tmp_path / "k1.xml"
    p.write_text(re.sub(r"(<distortion_coefficients[^>]*>.*?<data>\s*)(\S+)", r"\g<1>1e6",
                        XML, flags=re.S))
    cfg = load(DEFAULT, ['sensing.mode="ideal"', f'sensing.calibration="{p}"'])
    with pytest.raises(ConfigError, match="^sensing.calibration: the lens of .* k1, k2, p1, "
                                          "p2, k3 = 1e[+]06"):
        build_scene(cfg)


# ----------------------------------------------------------------------------- config keys
@pytest.mark.parametrize("sets, msg", [
    (["sensing.u0=1e9"], "^sensing.u0: 1e[+]09 px is outside the image"),
    (["sensing.v0=-5"], "^sensing.v0: -5 px is outside the image"),
    (['robot.name="urdf"', 'robot.urdf="package:ur5e.urdf"', 'robot.camera_frame="camera"',
      "robot.eMc=[1e300, 0, 0, 0, 0, 0]"], "^robot.eMc: .*allowed: a translation within"),
    (['sensing.mode="camera"', "sensing.latency_ms=5000", "run.duration_s=0.3"],
     "^sensing.latency_ms: 5000 ms is longer than run.duration_s = 0.3 s"),
])
def test_the_key_at_fault_is_named(sets: list[str], msg: str) -> None:
    with pytest.raises(ConfigError, match=msg):
        load(DEFAULT, sets)


def test_a_flag_and_a_set_of_the_same_key_must_agree(tmp_path: Path, capsys) -> None:
    out = tmp_path / "p"
    rc = cli.main(["paper", "--sensing", "ideal", "--set", 'sensing.mode="camera"', "--out",
                   str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and not out.exists()
    assert "--sensing ideal and --set sensing.mode=\"camera\" disagree on sensing.mode" in err
    # the same value twice is fine (checked without running: the configuration command)
    assert cli._base_config(cli.build_parser().parse_args(
        ["paper", "--sensing", "ideal", "--set", "sensing.mode='ideal'"]))["sensing"][
            "mode"] == "ideal"


# ----------------------------------------------------------------------------- study grids
def test_a_study_grid_is_capped_like_a_sweep() -> None:
    from vsasfm.study.spec import load_study

    spec = {"study": {"name": "big"},
            "part": [{"name": "p", "kind": "decomposition", "cases": ["case1"],
                      "dims": {"gains.k_sigma": [0.5 + i * 1e-3 for i in range(400)],
                               "scene.z_star_m": [0.2 + i * 1e-4 for i in range(400)]}}]}
    with pytest.raises(ConfigError, match=r"^part.p.dims: 400 x 400 grid points x 1 cases x 1 "
                                          r"starts = 160000 runs \(allowed: at most 100000"):
        load_study(spec)


# ----------------------------------------------------------------------------- sequences
@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("seq") / "cam"
    record(load(DEFAULT, ['sensing.mode="camera"', "run.duration_s=0.5"]), d)
    return d


def _variant(seq: Path, tmp: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    d = tmp / "v"
    shutil.copytree(seq, d)
    edit(d)
    return d


def _sub(path: Path, pat: str, rep: str) -> None:
    path.write_text(re.sub(pat, rep, path.read_text()))


def _csv_cell(path: Path, line: int, col: int, value: str) -> None:
    L = path.read_text().splitlines()
    c = L[line - 1].split(",")
    c[col] = value
    L[line - 1] = ",".join(c)
    path.write_text("\n".join(L) + "\n")


def _swap_uv(d: Path) -> None:
    t = (d / "target.toml").read_text()
    uv = tomllib.loads(t)["first_frame"]["uv_px"]
    uv[0], uv[1] = uv[1], uv[0]
    (d / "target.toml").write_text(t.split("[first_frame]")[0] + "[first_frame]\nuv_px = "
                                   + json.dumps(uv) + "\n")


@pytest.mark.parametrize("edit, msg", [
    (lambda d: _csv_cell(d / "twists.csv", 6, 1, "nan"), r"twists.csv: line 6: vx = nan "
                                                         r"\(allowed: a finite number\)"),
    (lambda d: _sub(d / "sequence.toml", r"z_hat0_m = .*", "z_hat0_m = 0.0"),
     r"estimator.z_hat0_m: 0.0 \(allowed: a number > 0"),
    (lambda d: _csv_cell(d / "points.csv", 4, 1, "1e30"), r"points.csv: line 4: u0 = 1e\+30 px "
                                                          r"is not a pixel of the 640x480 image"),
    (_swap_uv, r"first_frame.uv_px: the 4 pixels are not the target's points in the target's "
               r"order"),
    (lambda d: _sub(d / "sequence.toml", r"version = 1", "version = 99"),
     r"sequence.version: 99 \(allowed: 1 to 1"),
    (lambda d: _sub(d / "sequence.toml", r"latency_s = .*", "latency_s = 5.0"),
     r"sequence.latency_s: 5.0 s is not shorter than the motion"),
    (lambda d: _csv_cell(d / "ground_truth.csv", 3, 1, "-0.5"), r"ground_truth.csv: line 3: a "
                                                                r"depth <= 0"),
])
def test_a_bad_sequence_is_one_line_naming_the_file(seq: Path, tmp_path: Path, edit,
                                                    msg: str) -> None:
    d = _variant(seq, tmp_path, edit)
    with pytest.raises(SequenceError, match=msg):
        estimate(d, tmp_path / "e", figure=False, warn=lambda m: None)
    assert not (tmp_path / "e").exists()


def test_first_frame_pixels_far_from_the_points_are_refused(seq: Path, tmp_path: Path) -> None:
    def shift(d: Path) -> None:  # in order, but a point given where another one is
        t = (d / "target.toml").read_text()
        uv = np.array(tomllib.loads(t)["first_frame"]["uv_px"])
        uv[0] = uv[0] + 0.9 * (uv[1] - uv[0])
        (d / "target.toml").write_text(t.split("[first_frame]")[0] + "[first_frame]\nuv_px = "
                                       + json.dumps(uv.tolist()) + "\n")
    d = _variant(seq, tmp_path, shift)
    with pytest.raises(SequenceError, match="first_frame.uv_px: point 0 is given at"):
        estimate(d, tmp_path / "e", figure=False, warn=lambda m: None)


def test_a_relative_urdf_of_a_joints_sequence_is_the_sequence_folders(
        seq: Path, tmp_path: Path, monkeypatch) -> None:
    pytest.importorskip("pinocchio")
    urdf = Path(__file__).parents[1] / "src/vsasfm/robots/urdf/ur5e.urdf"

    def joints(d: Path) -> None:
        shutil.copy(urdf, d / "arm.urdf")
        _sub(d / "sequence.toml", r'\[motion\]\nkind = "twists"\nfile = "twists.csv"',
             '[motion]\nkind = "joints"\nfile = "joints.csv"\nrobot = "urdf"\n'
             'urdf = "arm.urdf"\ncamera_frame = "camera"')
        t = np.loadtxt(d / "twists.csv", delimiter=",", skiprows=1)[:, 0]
        q = np.tile([0.0, -1.2, 1.5, -1.9, -1.57, 0.0], (t.size, 1))
        np.savetxt(d / "joints.csv", np.column_stack([t, q, np.zeros_like(q)]), delimiter=",",
                   comments="", fmt="%.10g", header="t," + ",".join(
                       [f"q{j}" for j in range(6)] + [f"qd{j}" for j in range(6)]))
    d = _variant(seq, tmp_path, joints)
    monkeypatch.chdir(tmp_path)  # not the sequence folder
    s = estimate(d, tmp_path / "e", figure=False, warn=lambda m: None)
    assert s["frames_used"] > 0 and all(np.isfinite(s["Z_hat_end"]))
