"""The command line and the configuration as a user runs them, mistakes included: each test
is an input that once gave a traceback, a silent wrong result or a stuck output folder."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from vsasfm.cli import main
from vsasfm.errors import ConfigError
from vsasfm.experiments.metrics import run_metrics, settle_time
from vsasfm.sim.config import load, merge, to_toml, typed

TINY = ["--set", "run.duration_s=0.05", "--set", 'sensing.mode="ideal"']


def _err(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


# ----------------------------------------------------------------------------- --set
def test_set_tolerates_spaces_around_the_dot(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "--set", " run . duration_s = 2"]) == 0
    assert "duration_s = 2.0" in capsys.readouterr().out


@pytest.mark.parametrize("item", ["..=0", ".duration_s=1", "run.=1", " . =1"])
def test_set_without_a_section_or_key_names_the_form(
        capsys: pytest.CaptureFixture[str], item: str) -> None:
    assert main(["config", "--set", item]) == 2
    err = _err(capsys)
    assert "expected section.key=value" in err and "unknown section" not in err


def test_overrides_given_as_one_string_are_refused_clearly() -> None:
    with pytest.raises(ConfigError, match=r"overrides: expected a list"):
        load(overrides='run.case="case0"')  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"expected a 'section.key=value' string"):
        load(overrides=[None])  # type: ignore[list-item]
    with pytest.raises(ConfigError, match=r"^path: expected a configuration file path"):
        load({"run": {"duration_s": 1.0}})  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- values
def test_duration_shorter_than_one_tick_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    for d in ("1e-9", "0.0005"):
        assert main(["config", "--set", f"run.duration_s={d}",
                     "--set", 'sensing.mode="ideal"']) == 2
        assert "run.duration_s" in _err(capsys)
    assert main(["config", "--set", "run.duration_s=0.001", "--set",
                 'sensing.mode="ideal"']) == 0  # exactly one tick


@pytest.mark.parametrize("item, key", [
    ("scene.z_hat0_m=1e-300", "scene.z_hat0_m"),  # chi_hat = 1e300: |z| was inf at t = 0
    ("sensing.px=1e-300", "sensing.px"),  # every point a normalized 1e300: a NaN at once
    ("sensing.py=0.5", "sensing.py"),
    ("sensing.noise_px=1e300", "sensing.noise_px"),  # a numerical fault at the first frame
    ("sensing.image_noise=300", "sensing.image_noise"),
])
def test_degenerate_camera_and_prior_refused(capsys: pytest.CaptureFixture[str], item: str,
                                             key: str) -> None:
    assert main(["config", "--set", item]) == 2
    assert key in _err(capsys)


def test_tiny_sphere_radius_refused() -> None:
    with pytest.raises(ConfigError, match=r"scene.radius_m"):
        load(None, ['scene.target="sphere"', "scene.radius_m=1e-300"])


def test_settle_time_of_an_infinite_start_is_undefined() -> None:
    t = np.linspace(0.0, 1.0, 5)
    assert settle_time(t, np.array([np.inf, 3.0, 2.0, 1.0, 0.0]), np.inf) is None
    tr = {"t": t, "nu": np.ones(5), "z_norm": np.array([np.inf, 172.0, 172.0, 172.0, 172.0]),
          "phase": np.ones(5), "sigma2": np.zeros(5), "delta_sq": np.zeros(5)}
    assert run_metrics(tr, {"k_p": 1.0, "k_v": 1.0})["z_settle_s"] is None  # not 0.0


@pytest.mark.parametrize("text", ["a\nb", 'q"\\x', "\x07\x7f\t\r\b\f", "é"])
def test_strings_with_control_characters_read_back(text: str) -> None:
    cfg = merge(load(), {"node": {"twist_frame": text}})
    back = tomllib.loads(to_toml(cfg))
    assert back["node"]["twist_frame"] == text
    assert merge(load(), back) == cfg


def test_a_run_with_a_line_break_in_a_string_writes_a_readable_config(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "o"
    assert main(["run", "--scenario", "default", *TINY, "--set",
                 'node.twist_frame="cam\\nera"', "--out", str(out)]) == 0
    _err(capsys)
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["node"]["twist_frame"] == "cam\nera"


def test_a_string_that_utf8_cannot_hold_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    bad = b"\xff".decode("utf-8", "surrogateescape")  # a Latin-1 byte on the command line
    assert main(["config", "--set", f"node.twist_frame={bad}"]) == 2
    assert "node.twist_frame" in _err(capsys)
    with pytest.raises(ConfigError, match=r"robot.package_dirs: .* not UTF-8"):
        merge(load(), {"robot": {"package_dirs": [bad]}})


def test_numpy_values_from_the_python_api_are_taken() -> None:
    c = typed(load())
    r = c.replace(run={"control_hz": np.int64(500), "command_hz": np.int32(100),
                       "log_hz": np.int64(100)},
                  scene={"init_translation_m": np.array([0.0, 0.0, -0.1])},
                  gains={"k_p": np.float32(2.0)})
    assert r.run.control_hz == 500 and type(r.run.control_hz) is int
    assert r.scene.init_translation_m == (0.0, 0.0, -0.1)
    assert type(r.gains.k_p) is float
    assert "control_hz = 500" in to_toml(r.to_dict())  # not "np.int64(500)"


def test_a_partial_mapping_given_to_simulate_names_the_missing_key() -> None:
    from vsasfm.sim.simulator import simulate

    with pytest.raises(ConfigError, match=r"^run.case: missing from the configuration"):
        simulate({"run": {"duration_s": 1.0}})


# ----------------------------------------------------------------------------- commands
def test_scenario_is_a_shipped_name_not_a_path(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "mine.toml"
    f.write_text("[run]\nduration_s = 1.0\n")
    for name in (str(tmp_path / "mine"), "../configs/default", ".hidden", ""):
        assert main(["config", "--scenario", name]) == 2
        assert "--scenario: unknown scenario" in _err(capsys)


def test_record_refuses_a_file_and_a_scenario_together(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "mine.toml"
    f.write_text("[run]\nduration_s = 0.5\n")
    out = tmp_path / "seq"
    assert main(["record", str(f), "--scenario", "lateral", "--out", str(out)]) == 2
    assert "CONFIG, --scenario: give one of them" in _err(capsys)
    assert not out.exists()


def test_run_notes_name_the_output_not_the_staging_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from vsasfm import cli
    from vsasfm.sim.simulator import simulate

    cfg = load(None, ["run.duration_s=0.05", 'sensing.mode="ideal"'])
    res = simulate(cfg)
    res.trace["z_norm"][10] = np.nan  # a logged row a figure cannot draw: a note names it
    stage = tmp_path / ".o.vsasfm-tmp-x"
    stage.mkdir()
    cli._write_run(stage, res, cfg, None, ("png",), tmp_path / "o")
    out = capsys.readouterr().out
    assert "note:" in out and str(tmp_path / "o" / "trace.csv") in out
    assert "vsasfm-tmp" not in out


# ----------------------------------------------------------------------------- folders
def _run(out: Path, *extra: str) -> int:
    return main(["run", "--scenario", "default", *TINY, "--out", str(out), *extra])


def test_plot_refuses_a_users_file_named_figures_before_drawing(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r"
    assert _run(out) == 0
    for p in (out / "figures").iterdir():
        p.unlink()
    (out / "figures").rmdir()
    (out / "figures").write_text("the user's notes")
    capsys.readouterr()
    assert main(["plot", str(out)]) == 2
    assert "figures is a file or link that vsasfm did not write" in _err(capsys)
    assert (out / "figures").read_text() == "the user's notes"
    assert not (out / ".vsasfm-commit.json").exists()  # no merge left half-done
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no staging debris
    assert main(["plot", str(out)]) == 2  # the same answer, not a stuck journal


def test_force_over_a_users_folder_where_a_file_goes_is_not_half_merged(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "u"
    (out / "trace.csv").mkdir(parents=True)
    (out / "trace.csv" / "mine.txt").write_text("the user's")
    assert _run(out, "--force") == 2
    err = _err(capsys)
    assert "trace.csv is a folder where vsasfm writes a file" in err
    assert sorted(p.name for p in out.iterdir()) == ["trace.csv"]  # untouched, no journal
    assert (out / "trace.csv" / "mine.txt").read_text() == "the user's"
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("u-vsasfm-")]
    assert len(kept) == 1 and (kept[0] / "trace.csv").is_file()  # the results, whole
    assert json.loads((kept[0] / "summary.json").read_text())["end_reason"] == "completed"


def test_a_users_figure_or_viewer_file_is_refused_before_the_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "u"
    (out / "figures").mkdir(parents=True)
    (out / "figures" / "fig2_nu.png").write_text("the user's plot")
    assert _run(out, "--force") == 2
    assert "figures/fig2_nu.png exists and was not written by vsasfm" in _err(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["u"]  # no results folder beside
    own = tmp_path / "own"
    assert _run(own) == 0
    (own / "run.mcap").write_text("the user's")
    capsys.readouterr()
    assert _run(own, "--mcap") == 2
    assert "run.mcap exists and was not written by vsasfm" in _err(capsys)
    assert (own / "run.mcap").read_text() == "the user's"


def test_paper_refuses_a_users_file_in_a_run_folder_before_simulating(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "p"
    (out / "case1").mkdir(parents=True)
    (out / "case1" / "trace.csv").write_text("the user's")
    assert main(["paper", "--sensing", "ideal", "--out", str(out), "--force"]) == 2
    assert "case1/trace.csv exists and was not written by vsasfm" in _err(capsys)


@pytest.mark.parametrize("args", [
    ["run", "--scenario", "default", "--out", ""],
    ["sweep", "x.toml", "--out", " "],
    ["record", "--out="],
    ["export", "r", "--mcap", ""],
])
def test_an_empty_output_path_is_not_the_current_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        args: list[str]) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.txt").write_text("the user's")
    assert main(args) == 2
    assert "an empty path" in _err(capsys)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.txt"]


@pytest.mark.parametrize("args, key", [
    (["config", "--markdown", "--scenario", "default"], "--markdown: goes with --list"),
    (["record", "--storage", "sqlite3", "--out", "s"], "--storage sqlite3: the storage of a "
                                                       "bag; goes with --format rosbag2"),
])
def test_an_option_that_would_be_ignored_is_refused(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        args: list[str], key: str) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    assert key in _err(capsys)
    assert list(tmp_path.iterdir()) == []


def test_a_sweep_files_relative_urdf_is_next_to_the_sweep_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from vsasfm.campaign.schema import load_sweep
    from vsasfm.robots.urdf import __file__ as urdf_py

    d = tmp_path / "lab"
    d.mkdir()
    urdf = Path(urdf_py).parent / "urdf" / "ur5e.urdf"
    (d / "myarm.urdf").write_text(urdf.read_text())
    (d / "sw.toml").write_text(
        '[sweep]\nname = "arm"\nn_runs = 1\ncases = ["case1"]\n[base]\n'
        'robot.name = "urdf"\nrobot.urdf = "myarm.urdf"\nrobot.camera_frame = "camera"\n'
        "scene.home_q = [0.0, -1.571, 1.571, -1.571, -1.571, 0.0]\n")
    monkeypatch.chdir(tmp_path)  # not the sweep file's folder
    sw = load_sweep(d / "sw.toml")
    assert sw.base_config["robot"]["urdf"] == str((d / "myarm.urdf").resolve())


def test_runlogger_save_never_overwrites_a_users_file(tmp_path: Path) -> None:
    from vsasfm import RunLogger, ServoLoop
    from vsasfm.robots import Afma6

    s_star = np.array([[-0.25, -0.25], [0.25, -0.25], [0.25, 0.25], [-0.25, 0.25]])
    q = np.array([0.0, -0.1, 0.4, 0.0, 0.15, 0.0])
    loop = ServoLoop(Afma6(), s_star, z_hat0=0.2)
    log = RunLogger(loop, every=1)
    loop.reset(0.0, s_star * 1.1, q)
    for k in range(1, 6):
        loop.tick(k * 1e-3, s_star * 1.05, q, np.zeros(6))
        log.record(q, s_star * 1.05)
    out = tmp_path / "robot_run"
    out.mkdir()
    (out / "summary.json").write_text("the user's")
    (out / "notes.txt").write_text("kept")
    with pytest.raises(ConfigError, match=r"^run_dir: .*summary.json exists and was not "
                                          r"written by vsasfm"):
        log.save(out)
    assert (out / "summary.json").read_text() == "the user's"
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "summary.json"]
    (out / "summary.json").unlink()
    log.save(out)
    log.save(out)  # its own files: replaced
    assert (out / "notes.txt").read_text() == "kept"
    assert json.loads((out / "summary.json").read_text())["end_reason"] == "completed"
    assert main(["plot", str(out)]) == 0


# ----------------------------------------------------------------------------- sequences
@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from vsasfm.experiments.sequence import record

    d = tmp_path_factory.mktemp("qa_seq") / "s"
    record(load(None, ["sensing.mode=camera", "run.duration_s=0.3"]), d)
    return d


def _tampered(seq: Path, tmp_path: Path, name: str, data: bytes, append: bool = True) -> Path:
    import shutil

    d = tmp_path / "t"
    shutil.copytree(seq, d)
    f = d / name
    f.write_bytes((f.read_bytes() if append else b"") + data)
    return d


@pytest.mark.parametrize("name, data, msg", [
    ("points.csv", b"0.5,\xff\xfe,1\n", r"points.csv: not UTF-8 text \(byte 0xff"),
    ("twists.csv", b"0.5,1\x00,1\n", r"twists.csv: a NUL byte"),
    ("sequence.toml", b"\n# caf\xe9\n", r"sequence.toml: not UTF-8 text"),
    ("target.toml", b"\n# \xff\n", r"target.toml: not UTF-8 text"),
])
def test_a_sequence_file_that_is_not_text_is_one_line(
        seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, data: bytes,
        msg: str) -> None:
    import re

    d = _tampered(seq, tmp_path, name, data)
    assert main(["estimate", str(d), "--out", str(tmp_path / "e")]) == 2
    assert re.search(msg, _err(capsys))
    assert not (tmp_path / "e").exists()


def test_a_csv_saved_by_a_spreadsheet_with_a_bom_is_read(
        seq: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = _tampered(seq, tmp_path, "points.csv", b"\xef\xbb\xbf" + (seq / "points.csv")
                  .read_bytes(), append=False)
    assert main(["estimate", str(d), "--out", str(tmp_path / "e")]) == 0
    _err(capsys)


def test_sequence_messages_show_plain_numbers(seq: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    lines = (seq / "twists.csv").read_text().splitlines()
    lines.insert(5, lines[5])
    d = _tampered(seq, tmp_path, "twists.csv", ("\n".join(lines) + "\n").encode(),
                  append=False)
    assert main(["estimate", str(d), "--out", str(tmp_path / "e")]) == 2
    err = _err(capsys)
    assert "timestamps must increase strictly" in err and "np.float64" not in err


def test_a_sequence_depth_prior_below_1_um_is_refused(seq: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    d = _tampered(seq, tmp_path, "sequence.toml", b"")
    m = d / "sequence.toml"
    m.write_text(m.read_text().replace("z_hat0_m = 0.2", "z_hat0_m = 1e-300"))
    assert main(["estimate", str(d), "--out", str(tmp_path / "e")]) == 2
    assert "estimator.z_hat0_m: 1e-300" in _err(capsys)


# ----------------------------------------------------------------------------- study
def test_a_study_files_report_error_hint_is_a_command_that_works(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "lab"
    d.mkdir()
    (d / "t.md.in").write_text("k_sigma: {{ nosuch }}\n")
    (d / "s.toml").write_text(
        '[study]\nname = "mine"\ndescription = "x"\ntemplate = "t.md.in"\n'
        "[reduced]\nn_runs = 1\nduration_s = 0.05\nmax_values = 1\n"
        '[[part]]\nname = "d"\nkind = "decomposition"\ncases = ["case0", "case1"]\n'
        '[part.base]\nsensing.mode = "ideal"\n[part.dims]\n"gains.k_sigma" = [0.85, 2.5]\n')
    out = tmp_path / "o"
    assert main(["study", str(d / "s.toml"), "--reduced", "--out", str(out)]) == 2
    err = _err(capsys)
    hint = err.split("then: vsasfm ")[1].rstrip(")\n").split()
    assert hint[:2] == ["study", str(d / "s.toml")] and "--reduced" in hint  # not "mine"
    (d / "t.md.in").write_text("the page\n")
    assert main(hint + ["--no-publish"]) == 0
    assert "the page" in (out / "mine.md").read_text()


def test_a_recording_holds_only_the_frames_the_loop_received(seq: Path, tmp_path: Path) -> None:
    from vsasfm.experiments.sequence import estimate

    msgs: list[str] = []
    s = estimate(seq, tmp_path / "e", warn=msgs.append)
    assert msgs == []  # was: "1 frame(s) outside the motion file's time span ... skipped"
    assert s["frames_used"] == s["frames"]


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from vsasfm import __version__

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"vsasfm {__version__}"


@pytest.mark.parametrize("text, what", [
    ('[sweep]\nname = "x"\nn_runs = 1\ncases = ["case1"]\n', "a sweep file"),
    ('[study]\nname = "x"\n', "a study file"),
    ('[sequence]\nformat = "vsasfm-sequence"\n', "a sequence's manifest"),
])
def test_another_commands_file_given_as_a_configuration_says_which(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, what: str) -> None:
    f = tmp_path / "f.toml"
    f.write_text(text)
    assert main(["config", str(f)]) == 2
    assert f"is {what}" in _err(capsys)


def test_a_folder_given_as_a_file_is_called_a_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", str(tmp_path)]) == 2
    assert "is a folder (allowed: a TOML file)" in _err(capsys)
    assert main(["sweep", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "sweep: " in (e := _err(capsys)) and "is a folder" in e


def test_study_workers_are_bounded_as_a_sweeps(capsys: pytest.CaptureFixture[str]) -> None:
    from vsasfm.campaign.driver import max_workers

    assert main(["study", "findings", "--reduced", "--workers",
                 str(max_workers() + 1)]) == 2  # was: that many processes spawned
    assert "--workers" in _err(capsys)


def test_a_toml_file_with_a_byte_order_mark_is_read(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "notepad.toml"
    f.write_bytes(b"\xef\xbb\xbf[run]\r\nduration_s = 0.5\r\n")  # "UTF-8 with BOM", CRLF
    assert main(["config", str(f)]) == 0
    assert "duration_s = 0.5" in capsys.readouterr().out


def test_a_study_file_that_is_not_utf8_is_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "s.toml"
    f.write_bytes(b'[study]\nname = "x"\n# caf\xe9\n')
    assert main(["study", str(f)]) == 2
    assert "study: " in (e := _err(capsys)) and "is not UTF-8 text" in e


def test_a_closed_pipe_on_stdout_ends_quietly() -> None:
    """``vsasfm scenarios | head -1``: the reader goes away; no BrokenPipeError traceback."""
    import os
    import subprocess
    import sys

    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "vsasfm.cli", "scenarios"], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout is not None and p.stderr is not None
    p.stdout.close()  # before the command writes
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 141 and err == ""


def test_a_signal_wrapped_by_python_is_still_the_interrupt(monkeypatch, capsys) -> None:
    """SIGTERM while a module's class body runs (numpy's, imported by the command: seen under
    a heavy load) reaches ``main`` as RuntimeError("Error calling __set_name__ ...") caused by
    the interrupt: the one line and 143, not a traceback; another RuntimeError is a bug and
    propagates."""
    import vsasfm.cli as cli

    def wrapped(argv):
        try:
            raise cli._Terminated(15)
        except cli._Terminated as exc:
            raise RuntimeError("Error calling __set_name__ on 'cached_property'") from exc

    monkeypatch.setattr(cli, "_dispatch", wrapped)
    assert cli.main(["scenarios"]) == 143
    assert "terminated (signal 15); no output was changed" in capsys.readouterr().err

    def bug(argv):
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "_dispatch", bug)
    with pytest.raises(RuntimeError, match="a bug"):
        cli.main(["scenarios"])
