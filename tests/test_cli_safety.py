"""Safety at the command line: output folders are checked before simulating,
every bad input is one line and exit 2 with nothing written, a start that ends at tick 0 is
a clean end, claims are judged only on completed runs."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from vsasfm.cli import main
from vsasfm.experiments.paper import evaluate_claims
from vsasfm.sim import simulator
from vsasfm.sim.config import load

TINY = '[run]\ncase = "case1"\nduration_s = 0.05\n[sensing]\nmode = "ideal"\n'


def _err_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any simulation fails the test: the checks must come first."""
    def boom(*a: object, **k: object) -> None:
        raise AssertionError("simulated before the output folder was checked")

    monkeypatch.setattr(simulator, "simulate", boom)
    monkeypatch.setattr("vsasfm.experiments.paper.simulate", boom)


# ----------------------------------------------------------------------------- folders
def test_paper_refuses_a_users_folder_before_simulating(tmp_path: Path, no_simulation: None,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    assert main(["paper", "--out", str(tmp_path), "--sensing", "ideal"]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and "not a vsasfm output" in err[0]
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"]
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "x").write_text("1")
    assert main(["paper", "--out", str(sub / ".."), "--sensing", "ideal"]) == 2
    assert (tmp_path / "notes.txt").read_text() == "mine" and (sub / "x").is_file()


@pytest.mark.parametrize("cmd", ["run", "paper"])
def test_out_is_a_file_refused_before_simulating(tmp_path: Path, no_simulation: None,
                                                  capsys: pytest.CaptureFixture[str],
                                                  cmd: str) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(TINY)
    f = tmp_path / "file"
    f.write_text("x")
    args = ["run", str(cfg)] if cmd == "run" else ["paper", "--config", str(cfg)]
    assert main([*args, "--out", str(f)]) == 2
    assert "is a file" in _err_lines(capsys)[0]
    assert f.read_text() == "x" and sorted(os.listdir(tmp_path)) == ["c.toml", "file"]


@pytest.mark.slow
def test_run_into_paper_folder_refused_then_forced(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(TINY)
    paper = tmp_path / "paper"
    assert main(["paper", "--config", str(cfg), "--out", str(paper)]) == 0
    summary = (paper / "summary.json").read_text()
    (paper / "my_notes.md").write_text("mine")
    capsys.readouterr()
    assert main(["run", str(cfg), "--out", str(paper)]) == 2
    assert "is a vsasfm paper output, not a run output" in _err_lines(capsys)[0]
    assert (paper / "summary.json").read_text() == summary
    assert main(["run", str(cfg), "--out", str(paper), "--force"]) == 0
    assert (paper / "my_notes.md").read_text() == "mine"
    assert not (paper / "case1").exists() and (paper / "trace.csv").is_file()
    # running the same kind again replaces vsasfm's files without --force
    assert main(["run", str(cfg), "--out", str(paper)]) == 0
    assert (paper / "my_notes.md").read_text() == "mine"


# ----------------------------------------------------------------------------- bad input
BAD_FILES = [
    (b"\xff\xfe\x00\x01binary", "not UTF-8"),
    ("[run]\nduration_s = 0.1\n# caf\u00e9\n".encode("latin-1"), "not UTF-8"),
    (b"[run\nduration_s = 1\n", "not valid TOML"),
    (b"[run]\nduration_s = \"long\"\n", "run.duration_s: expected a number"),
    (b"[run]\nduration_s = " + b"9" * 400 + b"\n", "run.duration_s: .*too large"),
    (b"[run]\ncontrol_hz = " + b"9" * 40 + b"\n", "run.control_hz: .*too large"),
    (b"[run]\nduration_s = nan\n", "run.duration_s: expected a finite"),
    (b"[run]\nduration_s = 1e9\n", "run.duration_s: .*ticks"),
    (b"[run]\ncontrol_hz = 1000000000\n", "run.control_hz: .*<= 100000"),
    (b"[sensing]\nfps = 1e-9\n", "sensing.fps"),
    (b"[sensing]\nlatency_ms = 1e12\n", "sensing.latency_ms"),
    (b"[sensing]\nwidth = 1000000000\n", "sensing.width"),
    (b"[scene]\ntarget = \"points\"\npoints_m = " + b"[[0.0, 0.0, 0.0]," * 65 + b"]" * 2,
     "not valid TOML|scene.points_m"),
    (b"run = 3\n", "run: expected a table"),
]


@pytest.mark.parametrize("data, msg", BAD_FILES)
def test_bad_config_file_one_line_exit_2(tmp_path: Path, no_simulation: None,
                                          capsys: pytest.CaptureFixture[str],
                                          data: bytes, msg: str) -> None:
    import re

    cfg = tmp_path / "c.toml"
    cfg.write_bytes(data)
    out = tmp_path / "out"
    assert main(["run", str(cfg), "--out", str(out)]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and re.search(msg, err[0]), err
    assert sorted(os.listdir(tmp_path)) == ["c.toml"]


@pytest.mark.parametrize("setting, msg", [
    ("run.duration_s=inf", "finite"),
    ("run.seed=" + "9" * 30, "run.seed: .*too large"),
    ("sensing.fps=0", "sensing.fps"),
    ("gains.k_p=[[[", "gains.k_p: expected a number"),
    ("nodot=1", "expected section.key=value"),
])
def test_bad_set_one_line_exit_2(tmp_path: Path, no_simulation: None,
                                 capsys: pytest.CaptureFixture[str], setting: str,
                                 msg: str) -> None:
    import re

    assert main(["paper", "--out", str(tmp_path / "o"), "--set", setting]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and re.search(msg, err[0]), err
    assert list(tmp_path.iterdir()) == []


def test_from_sweep_refuses_config_and_set(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(TINY)
    assert main(["run", str(cfg), "--from-sweep", str(tmp_path), "--run", "x"]) == 2
    assert "cannot be combined" in _err_lines(capsys)[0]
    assert main(["run", "--set", "run.seed=1", "--from-sweep", str(tmp_path),
                 "--run", "x"]) == 2
    assert "cannot be combined" in _err_lines(capsys)[0]
    assert main(["run", "--from-sweep", str(tmp_path), "--run", "x", "--out",
                 str(tmp_path / "o")]) == 2
    assert "not a sweep output folder" in _err_lines(capsys)[0]
    assert sorted(os.listdir(tmp_path)) == ["c.toml"]


# ----------------------------------------------------------------------------- tick 0
def test_start_ending_at_tick_0_is_a_clean_end(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text(TINY)
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--set", "sensing.margin_px=1000", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "end_reason=feature_out_of_image" in text and "ended early" in text
    assert json.loads((out / "summary.json").read_text())["n_ticks"] <= 1
    paper = tmp_path / "paper"
    assert main(["paper", "--config", str(cfg), "--set", "sensing.margin_px=1000",
                 "--out", str(paper)]) == 0
    text = capsys.readouterr().out
    assert "case0: ended early: feature_out_of_image" in text
    assert "claim 1: n/a (case1 ended: feature_out_of_image at 0 s" in text
    assert "n/a (case1 ended: feature_out_of_image" in (paper / "report.md").read_text()


# ----------------------------------------------------------------------------- claims
def _summaries(end1: str = "completed") -> dict[str, dict[str, object]]:
    ok = {"end_reason": "completed", "t_end_s": 30.0, "z_settle_s": 5.0, "nu_match_s": 4.0,
          "delta_sq_at_switch": 0.01, "nu_dev_after_switch": 0.1, "closed_form_dev": 0.001}
    s = {c: dict(ok) for c in ("case0", "case1", "case2", "case3", "case1_no_phase2",
                               "case1_no_active")}
    s["case1"].update(end_reason=end1, t_end_s=0.95, z_settle_s=0.5, nu_match_s=1.0,
                      nu_dev_after_switch=0.01)
    s["case2"]["z_settle_s"] = 10.0
    return s


def test_claims_need_completed_runs() -> None:
    cfg = load(None, ['sensing.mode="ideal"'], profile="paper")
    done = {c["id"]: c for c in evaluate_claims(_summaries(), cfg)}
    assert done[1]["holds"] is True and done[7]["holds"] is True
    cut = {c["id"]: c for c in evaluate_claims(_summaries("joint_limit"), cfg)}
    for i in (1, 2, 3, 4, 6, 7):  # every claim measured on case 1
        assert cut[i]["holds"] is None
        assert cut[i]["na_reason"] == "case1 ended: joint_limit at 0.95 s"
    assert cut[5]["holds"] is True and "na_reason" not in cut[5]  # case 0 alone


# ----------------------------------------------------------------------------- plot
def _run_dir(tmp_path: Path) -> Path:
    cfg = tmp_path / "c.toml"
    cfg.write_text(TINY)
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("damage, msg", [
    (lambda d: (d / "summary.json").write_text("{torn"), "summary.json is damaged"),
    (lambda d: (d / "config.toml").write_bytes(b"\xff\xfe"), "config.toml is damaged"),
    (lambda d: (d / "trace.csv").write_text("t,nu\n1,2,3\nx\n"), "trace.csv is damaged"),
    (lambda d: (d / "trace.csv").write_text("t,nu\n"), "row"),
    (lambda d: (d / "trace.csv").unlink(), "missing trace.csv"),
])
def test_plot_damaged_folder_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                      damage, msg: str) -> None:
    d = _run_dir(tmp_path)
    damage(d)
    capsys.readouterr()
    assert main(["plot", str(d)]) == 2
    err = _err_lines(capsys)
    assert len(err) == 1 and msg in err[0], err


def test_plot_missing_or_empty_folder(tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(tmp_path / "nope")]) == 2
    assert "no such folder" in _err_lines(capsys)[0]
    assert main(["plot", str(tmp_path)]) == 2
    assert "missing" in _err_lines(capsys)[0]
    assert list(tmp_path.iterdir()) == []


def test_plot_a_sparse_trace_draws_what_it_supports(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """A trace with only ``t, nu, phase`` (a user's own log): the figures the data support,
    one note per figure that cannot be drawn, exit 0, no traceback."""
    d = _run_dir(tmp_path)
    (d / "trace.csv").write_text("t,nu,phase\n0,1,1\n0.01,1,1\n")
    capsys.readouterr()
    assert main(["plot", str(d)]) == 0
    out = capsys.readouterr().out
    assert "note:" in out and "Traceback" not in out
