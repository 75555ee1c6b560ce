"""A run's figures drawn by worker processes forked before the simulation.

Why
---
The first ``vsasfm run`` of a fresh clone whose kernels are already compiled (the default
scenario, ideal sensing; 2-core machine) spent, one stage after the other: importing numba
and the kernels 0.8 s, the simulation 1.2 s (most of it numba's first-use typing and loading
the cached kernels, on one core), importing matplotlib 0.7 s and drawing the four figures
1.4 s (PNG). A :class:`FigurePool` forks its workers *before* the simulator is imported: on
the other core(s) they import matplotlib (and build its mathtext parser) while the caller
simulates, one worker at a time on a 2-core machine (at most one per core the caller leaves:
two importing at once would take the caller's core from it); once the run is saved, they
draw its figures, one task a figure, the first free worker taking the next figure. A worker
reads the saved folder (``trace.csv``, as ``vsasfm plot`` does: results are data) and draws
each figure with :func:`~vsasfm.experiments.figures.draw_run_figure`, the function the
serial :func:`~vsasfm.experiments.figures.run_figures` calls.

Guarantees
----------
- The same files as :func:`~vsasfm.experiments.figures.run_figures`: each figure is drawn
  whole by one process, by the same code (a test compares the bytes), and the same notes.
- A figure's exception is raised in the caller, as the serial drawing would raise it (the
  first failing figure in :data:`~vsasfm.experiments.figures.FIGURE_NEEDS` order); a worker
  that dies (killed, out of memory) is an :class:`~vsasfm.errors.OutputError`, never a
  missing figure.
- Nothing is written once :meth:`FigurePool.run_figures` has returned or raised: it waits
  for every task, and an interrupt while it waits ends the workers before it propagates, so
  the caller's staging folder (:mod:`vsasfm.outdir`) is removed after the last write.
- The workers never outlive the caller: ``PR_SET_PDEATHSIG`` (a ``SIGKILL``-ed ``vsasfm``
  takes them along); they ignore Ctrl-C (the caller handles it and ends them) and end
  quietly on SIGTERM and SIGHUP. Fork the pool before taking an output folder's lock: a
  worker then holds no lock and no file of the output.
- Serial (the figures drawn in the caller, matplotlib imported there) where forking is not
  safe or useful: not Linux (no ``fork`` or no ``PR_SET_PDEATHSIG``), a single CPU, other
  threads running in the caller (a fork copies their locks), or ``workers=1``.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from concurrent.futures import Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from types import TracebackType
from typing import Any

from ..errors import OutputError
from .figures import (
    FIGURE_NEEDS,
    RUN_FORMATS,
    RunData,
    check_formats,
    draw_run_figure,
    load_run_data,
    run_figures,
)

#: The signals a worker must not take as the caller's (blocked across the fork, then set).
_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: How long a worker waits for its turn to import (a worker killed while importing never
#: gives it back: the others then go on after this), s
_GATE_TIMEOUT_S = 5.0
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def default_workers() -> int:
    """Worker processes for a run's figures: one per available CPU, at most one a figure."""
    return max(1, min(_cpus(), len(FIGURE_NEEDS)))


def _prctl() -> Any:
    """libc's ``prctl`` (``None``: not Linux, or no libc to call)."""
    if not sys.platform.startswith("linux"):
        return None
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def can_fork() -> bool:
    """Whether workers may be forked here and now: Linux (``fork`` and
    ``PR_SET_PDEATHSIG``), and no other thread running in this process."""
    return (hasattr(os, "fork") and _prctl() is not None
            and threading.active_count() == 1)


def _worker_init(parent: int, gate: Any) -> None:
    """In a worker: die with the caller, leave its signals to it, then import matplotlib
    when ``gate`` (a semaphore: as many as the cores the caller leaves) lets it."""
    prctl = _prctl()
    if prctl is None or prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0 \
            or os.getppid() != parent:  # (the caller already gone before the prctl)
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
    turn = gate.acquire(timeout=_GATE_TIMEOUT_S)
    try:
        _warm_up()
    finally:
        if turn:
            gate.release()


def _warm_up() -> None:
    """Import matplotlib (with its 3-D toolkit and fonts: 0.7 s) and build its mathtext
    parser (once per process, 0.06 s), while the caller simulates. (A throwaway figure drawn
    here as well was measured: it cost as much as a figure and saved the real figures less.)
    A failure is left to the real figure to report."""
    try:
        from matplotlib import mathtext
        from matplotlib.figure import Figure  # noqa: F401 - the import is the point

        mathtext.MathTextParser("agg").parse("$\\nu$", dpi=130)
    except Exception:  # noqa: BLE001 - only a warm-up: the real figure raises it
        pass


#: The run a worker has loaded: (its folder and trace stamp, its data, the loading notes).
_LOADED: dict[tuple[str, tuple[int, int, int]], tuple[RunData | None, list[str]]] = {}


def _draw_task(run_dir: Path, fig: str, fdir: Path,
               formats: tuple[str, ...]) -> tuple[list[str], list[str], list[Path]]:
    """In a worker: draw ``fig`` of the saved run ``run_dir`` into ``fdir``; ``(the notes of
    loading the run, the figure's notes, its files)``. The run is loaded once per worker."""
    st = os.stat(Path(run_dir) / "trace.csv")
    key = (str(run_dir), (st.st_ino, st.st_size, st.st_mtime_ns))
    if key not in _LOADED:
        load_notes: list[str] = []
        data = load_run_data(run_dir, load_notes)
        _LOADED.clear()
        _LOADED[key] = (data, load_notes)
    data, load_notes = _LOADED[key]
    notes: list[str] = []
    paths = [] if data is None else draw_run_figure(data, fig, fdir, notes, formats)
    return list(load_notes), notes, paths


class FigurePool:
    """Worker processes that draw a run's figures (see the module's docstring); a context
    manager: the workers are forked when it is made and gone when its block ends.

    ``workers``: how many (default :func:`default_workers`); fewer than 2, or forking not
    safe here (:func:`can_fork`): no worker, :meth:`run_figures` draws in this process.
    """

    def __init__(self, workers: int | None = None) -> None:
        n = default_workers() if workers is None else int(workers)
        self._ex: ProcessPoolExecutor | None = None
        if n < 2 or not can_fork():
            return
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        gate = ctx.Semaphore(max(1, _cpus() - 1))
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        try:
            self._ex = ProcessPoolExecutor(n, ctx, initializer=_worker_init,
                                           initargs=(os.getpid(), gate))
            self._ex.submit(int)  # forks every worker now, before any other thread starts
        except BaseException:
            self._end(kill=True)
            raise
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    @property
    def parallel(self) -> bool:
        """Whether the figures are drawn by worker processes (else in this process)."""
        return self._ex is not None

    @property
    def pids(self) -> list[int]:
        """The process ids of the workers (none when serial)."""
        return [] if self._ex is None else list(getattr(self._ex, "_processes", None) or ())

    def __enter__(self) -> FigurePool:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._end(kill=et is not None)

    def _end(self, kill: bool) -> None:
        """End the workers: let them finish (``kill``: at once, e.g. on an interrupt, when
        their figures are of no use); every worker has exited when this returns."""
        ex, self._ex = self._ex, None
        if ex is None:
            return
        if kill:
            for pid in list(getattr(ex, "_processes", None) or ()):  # (3.14: kill_workers)
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        ex.shutdown(wait=True, cancel_futures=True)

    def run_figures(self, run_dir: Path, notes: list[str] | None = None,
                    fig_dir: Path | None = None,
                    formats: tuple[str, ...] = RUN_FORMATS) -> list[Path]:
        """:func:`~vsasfm.experiments.figures.run_figures` (same arguments, files, notes and
        exceptions), one figure a task for the workers. Every task has ended when this
        returns or raises."""
        formats = check_formats(formats)
        if self._ex is None:
            return run_figures(run_dir, notes, fig_dir, formats)
        run_dir = Path(run_dir)
        fdir = run_dir / "figures" if fig_dir is None else Path(fig_dir)
        notes = [] if notes is None else notes
        futs: list[Future[tuple[list[str], list[str], list[Path]]]] = []
        try:
            futs = [self._ex.submit(_draw_task, run_dir, fig, fdir, formats)
                    for fig in FIGURE_NEEDS]
            wait(futs)
        except BaseException:  # an interrupt: no worker writes once it propagates
            self._end(kill=True)
            raise
        paths: list[Path] = []
        for i, (fig, fut) in enumerate(zip(FIGURE_NEEDS, futs, strict=True)):
            try:
                load_notes, fig_notes, fig_paths = fut.result()
            except BrokenProcessPool:
                self._end(kill=True)
                raise OutputError(f"figures: a worker process drawing the figures of "
                                  f"{run_dir} ended abruptly (killed, or out of memory?) "
                                  f"before {fig} was drawn; the output is left as it was"
                                  ) from None
            if i == 0:
                notes += load_notes
            notes += fig_notes
            paths += fig_paths
        return paths
