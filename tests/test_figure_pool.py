"""A run's figures: PNG by default (``--pdf`` adds PDF), drawn by worker processes
(:mod:`vsasfm.experiments.figure_pool`) with the same bytes and notes as the serial drawing;
a failing figure or a dying worker is an error and leaves the output as it was; the workers
never outlive the caller or an interrupt; the command line ends without the teardown but
with the atexit handlers and flushed streams.

CPU: one short run (ideal sensing, 0.3 s simulated), then the figures drawn a few times."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from vsasfm import cli
from vsasfm._os import libc_prctl
from vsasfm.errors import OutputError
from vsasfm.experiments import figure_pool, figures
from vsasfm.experiments.figure_pool import FigurePool, _alive, can_fork
from vsasfm.outdir import MARKER

SRC = str(Path(__file__).resolve().parents[1] / "src")
SHORT = ["--set", 'sensing.mode="ideal"', "--set", "run.duration_s=0.3"]
FIGS = ("fig2_nu", "fig3_z", "fig4a_trajectory", "fig4b_features")
#: (the platform and the CPUs only: a thread another test left is the fixture ``here``'s)
parallel_only = pytest.mark.skipif(
    not (hasattr(os, "fork") and libc_prctl() is not None)
    or figure_pool.default_workers() < 2, reason="worker processes need Linux and 2 CPUs")


def _end_progress_thread() -> None:
    """End the tqdm monitor thread an earlier run in this process left: a pool forks only a
    process with no other thread (else it draws serially, which another test checks)."""
    from tqdm import tqdm

    if tqdm.monitor is not None:
        tqdm.monitor.exit()


@pytest.fixture(autouse=True)
def _no_progress_thread() -> None:
    _end_progress_thread()


@pytest.fixture
def here(request: pytest.FixtureRequest) -> bool:
    """Whether the test runs in this process. A pool forks only a process with no other
    thread, and earlier tests of a whole suite (in the same pytest process or xdist worker)
    can leave threads behind (a DDS participant's, a Dask cluster's). Then the test runs on
    its own in a fresh interpreter, which must pass, and ``here`` is False: its body returns
    at once."""
    _end_progress_thread()
    if threading.active_count() == 1 or os.environ.get("VSASFM_POOL_TEST_FRESH") == "1":
        return True
    env = dict(os.environ, VSASFM_POOL_TEST_FRESH="1",
               PYTHONPATH=os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")]))
    r = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        request.node.nodeid], cwd=Path(__file__).resolve().parents[1],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and " passed" in r.stdout, r.stdout[-4000:] + r.stderr[-2000:]
    return False


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(argv)
    return rc, out.getvalue(), err.getvalue()


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*"))
            if p.is_file() and p.name != MARKER}


def _debris(d: Path) -> list[str]:
    names = [p.name for p in d.parent.iterdir()] + [str(p) for p in d.rglob("*")]
    return [n for n in names if "vsasfm-tmp" in n or "vsasfm-lock" in n or n.endswith(".tmp")]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A ``vsasfm run`` output (its figures PNG only: the default)."""
    out = tmp_path_factory.mktemp("pool") / "run"
    rc, _, err = _cli(["run", "--scenario", "default", *SHORT, "--out", str(out)])
    assert rc == 0, err
    return out


def test_run_writes_png_only_and_pdf_on_request(run_dir: Path, tmp_path: Path) -> None:
    assert sorted(p.name for p in (run_dir / "figures").iterdir()) == [f"{f}.png" for f in FIGS]
    png = _tree(run_dir / "figures")
    d = tmp_path / "run"
    rc, _, err = _cli(["run", "--scenario", "default", *SHORT, "--out", str(d), "--pdf"])
    assert rc == 0, err
    names = sorted(p.name for p in (d / "figures").iterdir())
    assert names == sorted([f"{f}.png" for f in FIGS] + [f"{f}.pdf" for f in FIGS])
    assert {k: v for k, v in _tree(d / "figures").items() if k.endswith(".png")} == png
    assert (d / "figures" / "fig2_nu.pdf").read_bytes().startswith(b"%PDF")
    assert (d / "trace.csv").read_bytes() == (run_dir / "trace.csv").read_bytes()
    # plot without --pdf: the figures vsasfm drew are replaced by the PNGs alone (a user's
    # file in figures/ is kept)
    (d / "figures" / "mine.txt").write_text("mine")
    rc, out, err = _cli(["plot", str(d)])
    assert rc == 0, err
    assert "4 files written" in out
    assert sorted(p.name for p in (d / "figures").iterdir()) == sorted(
        [f"{f}.png" for f in FIGS] + ["mine.txt"])
    assert {k: v for k, v in _tree(d / "figures").items() if k.endswith(".png")} == png
    rc, out, err = _cli(["plot", str(d), "--pdf"])
    assert rc == 0 and "8 files written" in out, err


def test_a_replayed_sweep_run_writes_png_and_pdf_on_request(tmp_path: Path) -> None:
    import json

    from vsasfm.sim.config import load

    cfg = load(Path(cli.SCENARIO_DIR / "default.toml"), SHORT[1::2])
    sweep = tmp_path / "sweep"
    (sweep / "runs").mkdir(parents=True)
    (sweep / "sweep.json").write_text("{}")
    (sweep / "runs" / "r1.json").write_text(json.dumps({"config": cfg}))
    for extra, exts in (([], {"png"}), (["--pdf"], {"png", "pdf"})):
        out = tmp_path / f"replay{len(extra)}"
        rc, _, err = _cli(["run", "--from-sweep", str(sweep), "--run", "r1", "--out",
                           str(out), *extra])
        assert rc == 0, err
        assert {p.suffix[1:] for p in (out / "figures").iterdir()} == exts
        assert len(list((out / "figures").iterdir())) == 4 * len(exts)


def _variant(src: Path, dst: Path) -> Path:
    """A copy of the run ``src`` whose trace has no ground truth (no ``z_norm``), no world
    pose and one row with a NaN: notes of three kinds."""
    import shutil

    from vsasfm.experiments.io import read_trace_csv, write_trace_csv

    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("figures", MARKER))
    tr = read_trace_csv(dst / "trace.csv")
    for c in ("z_norm", "px", "py", "pz", "ax", "ay", "az"):
        tr.pop(c)
    tr["nu"][5] = np.nan
    write_trace_csv(dst / "trace.csv", tr)
    return dst


@parallel_only
def test_workers_and_serial_draw_the_same_files_and_notes(run_dir: Path,
                                                          tmp_path: Path, here: bool) -> None:
    if not here:
        return  # it ran in a fresh interpreter (the fixture)
    for d in (run_dir, _variant(run_dir, tmp_path / "variant")):
        notes_s: list[str] = []
        paths_s = figures.run_figures(d, notes_s, tmp_path / "serial")
        with FigurePool(2) as pool:
            assert pool.parallel and len(pool.pids) == 1  # the server (helpers: per job)
            notes_p: list[str] = []
            paths_p = pool.run_figures(d, notes_p, tmp_path / "workers")
        assert [p.name for p in paths_p] == [p.name for p in paths_s] and paths_s
        assert notes_p == notes_s
        assert _tree(tmp_path / "workers") == _tree(tmp_path / "serial")  # the same bytes
        for sub in ("serial", "workers"):
            for p in (tmp_path / sub).iterdir():
                p.unlink()
    assert len(notes_s) == 3 and "non-finite" in notes_s[0]  # the variant's notes
    assert [p.name for p in paths_s] == ["fig2_nu.png", "fig4b_features.png"]


def test_formats_are_checked(run_dir: Path, tmp_path: Path) -> None:
    for bad in ((), ("svg",), ("png", "jpg")):
        with pytest.raises(ValueError, match="formats"):
            FigurePool(1).run_figures(run_dir, None, tmp_path / "f", bad)
    assert not (tmp_path / "f").exists()


def _kill_in_worker(*a: object, **k: object) -> list[Path]:
    if os.getpid() == PYTEST_PID:  # never the test process itself
        raise AssertionError("drawn in the caller, not in a worker")
    os.kill(os.getpid(), signal.SIGKILL)
    return []


PYTEST_PID = os.getpid()


@parallel_only
def test_a_failing_figure_is_raised_and_plot_changes_nothing(
        run_dir: Path, monkeypatch: pytest.MonkeyPatch, here: bool) -> None:
    if not here:
        return  # it ran in a fresh interpreter (the fixture)
    before = _tree(run_dir)

    def boom(*a: object, **k: object) -> list[Path]:
        raise RuntimeError(f"boom in {os.getpid()}")

    monkeypatch.setattr(figures, "fig3_z", boom)  # forked with the workers
    with pytest.raises(RuntimeError, match="boom") as exc:
        _cli(["plot", str(run_dir)])
    assert str(PYTEST_PID) not in str(exc.value)  # raised in a worker, re-raised here
    assert _tree(run_dir) == before and _debris(run_dir) == []


@parallel_only
def test_a_worker_that_dies_is_one_line_and_nothing_is_written(
        run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, here: bool) -> None:
    if not here:
        return  # it ran in a fresh interpreter (the fixture)
    before = _tree(run_dir)
    monkeypatch.setattr(figures, "fig4a_trajectory", _kill_in_worker)
    rc, _, err = _cli(["plot", str(run_dir)])
    assert rc == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vsasfm: error: figures: "), err
    assert "ended abruptly" in lines[0] and "left as it was" in lines[0]
    assert _tree(run_dir) == before and _debris(run_dir) == []
    out = tmp_path / "new"  # a run: no output folder at all
    rc, _, err = _cli(["run", "--scenario", "default", *SHORT, "--out", str(out)])
    assert rc == 1 and "ended abruptly" in err
    assert not out.exists() and _debris(out) == []
    _end_progress_thread()
    with FigurePool(2) as pool, pytest.raises(OutputError, match="ended abruptly"):
        pool.run_figures(run_dir, None, tmp_path / "f")


@parallel_only
def test_an_interrupt_ends_the_workers_before_it_propagates(
        run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, here: bool) -> None:
    if not here:
        return  # it ran in a fresh interpreter (the fixture)
    def slow(data: object, fig: str, fdir: Path, notes: list[str],
             formats: tuple[str, ...]) -> list[Path]:
        fdir.mkdir(parents=True, exist_ok=True)
        (fdir / f"{fig}.started").write_text("")
        time.sleep(1.0)
        (fdir / f"{fig}.late").write_text("written after the interrupt")
        return []

    monkeypatch.setattr(figure_pool, "draw_run_figure", slow)

    old = signal.getsignal(signal.SIGALRM)
    try:
        seen: list[int] = []

        def interrupt_when_drawing(signum: int, frame: object) -> None:  # once
            if not seen and len(pool.pids) == 2 and len(list(
                    (tmp_path / "f").glob("*.started"))) == 2:
                seen[:] = pool.pids
                raise KeyboardInterrupt

        signal.signal(signal.SIGALRM, interrupt_when_drawing)
        with FigurePool(2) as pool:
            signal.setitimer(signal.ITIMER_REAL, 0.05, 0.05)
            with pytest.raises(KeyboardInterrupt):
                pool.run_figures(run_dir, None, tmp_path / "f")
            assert not pool.parallel
        pids = seen
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert len(pids) == 2 and not any(_alive(p) for p in pids)
    time.sleep(1.5)
    assert not list((tmp_path / "f").glob("*.late"))


_KILLED_WHILE_DRAWING = r"""
import os, signal, sys, time
from pathlib import Path
from vsasfm.experiments import figure_pool as fp

started = Path(sys.argv[2])

def slow(data, fig, fdir, notes, formats):
    (started / str(os.getpid())).write_text(fig)
    time.sleep(60)
    return []

fp.draw_run_figure = slow
pool = fp.FigurePool(2)

def check(signum, frame):  # both workers drawing: tell their pids, then be SIGKILLed
    if len(pool.pids) == 2 and len(list(started.iterdir())) == 2:
        print(*pool.pids, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)

signal.signal(signal.SIGALRM, check)
signal.setitimer(signal.ITIMER_REAL, 0.05, 0.05)
pool.run_figures(Path(sys.argv[1]), None, started.parent / "f")
"""


@parallel_only
def test_the_workers_die_with_a_killed_caller(run_dir: Path, tmp_path: Path) -> None:
    (tmp_path / "started").mkdir()
    r = subprocess.run([sys.executable, "-c", _KILLED_WHILE_DRAWING, str(run_dir),
                        str(tmp_path / "started")], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": SRC}, timeout=120)
    assert r.returncode == -signal.SIGKILL, r.stderr
    pids = [int(x) for x in r.stdout.split()]
    assert len(pids) == 2  # the server and its helper
    t0 = time.monotonic()
    while any(_alive(p) for p in pids) and time.monotonic() - t0 < 10:
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids)


def test_serial_where_forking_is_unsafe(monkeypatch: pytest.MonkeyPatch) -> None:
    assert not FigurePool(1).parallel and FigurePool(1).pids == []
    with monkeypatch.context() as m:
        m.setattr(os, "fork", lambda: (_ for _ in ()).throw(OSError(11, "no process")))
        with FigurePool(2) as pool:
            assert not pool.parallel  # no process to spare: serial, no error
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert not can_fork()
        with FigurePool(2) as pool:
            assert not pool.parallel  # another thread runs: no fork
    finally:
        stop.set()
        t.join()


@pytest.mark.parametrize("thread", [False, True])
def test_the_command_ends_with_its_handlers_run_and_its_output_flushed(thread: bool) -> None:
    code = ("import atexit, sys, threading, time\nfrom vsasfm._exit import exit_now\n"
            "atexit.register(lambda: print('handler ran', flush=False))\n"
            "print('out', end='')\nprint('err', end='', file=sys.stderr)\n"
            + ("threading.Thread(target=time.sleep, args=(0.2,)).start()\n" if thread else "")
            + "exit_now(3)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": SRC}, timeout=60)
    assert r.returncode == 3
    assert r.stdout == "outhandler ran\n" and r.stderr == "err"
