"""The command line: help, bad configuration (exit 2, nothing written), run and plot."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from vsasfm.cli import main


def test_help_lists_commands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("paper", "run", "plot", "bench", "sweep"):
        assert cmd in out


def test_paper_help_explains_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["paper", "--help"])
    out = capsys.readouterr().out
    assert "--sensing" in out and "ideal" in out and "--robot" in out


@pytest.mark.parametrize("args, key", [
    (["--set", "gains.nu_T=0.2"], "gains.nu_T"),
    (["--set", "run.nope=1"], "run.nope"),
    (["--scenario", "nosuch"], "--scenario"),
])
def test_bad_config_exit_2_nothing_written(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                           args: list[str], key: str) -> None:
    out = tmp_path / "o"
    rc = main(["paper", "--out", str(out), *args])
    assert rc == 2
    assert key in capsys.readouterr().err
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_run_then_plot(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[run]\ncase = "case1"\nduration_s = 0.5\n[sensing]\nmode = "ideal"\n')
    out = tmp_path / "run"
    assert main(["run", str(cfg), "--out", str(out), "--set", "run.seed=3"]) == 0
    assert (out / "trace.csv").is_file() and (out / "summary.json").is_file()
    (out / "figures").rename(tmp_path / "old_figures")
    assert main(["plot", str(out)]) == 0
    assert (out / "figures" / "fig2_nu.png").is_file()


def test_module_entry_point_exit_code(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "vsasfm.cli", "run", str(tmp_path / "missing.toml"),
                        "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "config" in r.stderr
