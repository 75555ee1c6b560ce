"""A run's figures drawn by worker processes forked before the simulation.

Why
---
The first ``vsasfm run`` of a fresh clone whose kernels are already compiled (the default
scenario, ideal sensing; 2-core machine) spent, one stage after the other: importing numba
and the kernels 0.8 s, the simulation 1.2 s (most of it numba's first-use typing and loading
the cached kernels, on one core), importing matplotlib 0.7 s and drawing the four figures
1.4 s (PNG). A :class:`FigurePool` forks one process, the *server*, *before* the simulator
is imported: on another core it imports matplotlib (and builds its mathtext parser) while
the caller simulates. Once the run is saved, the server loads it (``trace.csv``, as ``vsasfm
plot`` does: results are data) and forks its helpers (``workers - 1``: they inherit
matplotlib, imported once, and the loaded run); each process takes the next figure not yet
taken until none is left and draws it with
:func:`~vsasfm.experiments.figures.draw_run_figure`, the function the serial
:func:`~vsasfm.experiments.figures.run_figures` calls. (A pool of workers that each import
matplotlib was measured first: the second import, 0.7 s of CPU, competed with the caller's
simulation for the cores of a shared 2-core machine.) Measured (fresh clones, warm kernels,
``benchmarks/bench_first_run.py``'s method, the 2-core machine idle): the whole command
7.2 s before (PNG and PDF drawn after the simulation, the interpreter's teardown), 3.5 s
after (median of 5); while another process kept one core busy, 6.4 s and 5.2 s. (Since the
cached kernels load without numba's registries, :mod:`vsasfm.core.cache`: 2.5 s.)

Guarantees
----------
- The same files as :func:`~vsasfm.experiments.figures.run_figures`: each figure is drawn
  whole by one process, by the same code (a test compares the bytes), and the same notes.
- A figure's exception is raised in the caller, as the serial drawing would raise it (the
  first failing figure in :data:`~vsasfm.experiments.figures.FIGURE_NEEDS` order, with the
  worker's traceback as its cause); a worker that dies (killed, out of memory) is an
  :class:`~vsasfm.errors.OutputError`, never a missing figure.
- Nothing is written once :meth:`FigurePool.run_figures` has returned or raised: it waits
  for every figure, and an interrupt while it waits kills the workers and waits for their
  end before it propagates, so the caller's staging folder (:mod:`vsasfm.outdir`) is
  removed after the last write.
- The workers never outlive the caller: ``PR_SET_PDEATHSIG`` (a ``SIGKILL``-ed ``vsasfm``
  takes the server along, the server its helpers); they ignore Ctrl-C (the caller handles
  it and ends them) and end quietly on SIGTERM and SIGHUP. Make the pool before taking an
  output folder's lock: the workers then hold no lock and no file of the output.
- Serial (the figures drawn in the caller, matplotlib imported there) where forking is not
  safe or useful: not Linux (no ``fork`` or no ``PR_SET_PDEATHSIG``), a single CPU, other
  threads running in the caller (a fork copies their locks), or ``workers=1``.
"""

from __future__ import annotations

import os
import pickle
import signal
import threading
import time
import traceback
from pathlib import Path
from types import TracebackType
from typing import Any

from .._os import libc_prctl, usable_cpus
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
_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
#: How long the caller waits for killed workers to be gone, s
_END_TIMEOUT_S = 5.0


def default_workers() -> int:
    """Worker processes for a run's figures: one per available CPU, at most one a figure."""
    return max(1, min(usable_cpus(), len(FIGURE_NEEDS)))


def can_fork() -> bool:
    """Whether workers may be forked here and now: Linux (``fork`` and
    ``PR_SET_PDEATHSIG``), and no other thread running in this process."""
    return (hasattr(os, "fork") and libc_prctl() is not None
            and threading.active_count() == 1)


def _alive(pid: int) -> bool:
    """Whether the process ``pid`` runs (a zombie, ended but not yet reaped, does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[-1].split()[:1] != ["Z"]


# ----------------------------------------------------------------------------- in a worker
def _become_worker(parent: int) -> None:
    """In a freshly forked worker: die with ``parent``, leave the signals to the caller."""
    prctl = libc_prctl()
    if prctl is None or prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) != 0 \
            or os.getppid() != parent:  # (the parent already gone before the prctl)
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)


def _warm_up() -> None:
    """Import matplotlib (with its 3-D toolkit and fonts: 0.7 s) and build its mathtext
    parser (once per process, 0.06 s), while the caller simulates. (A throwaway figure drawn
    here as well was measured: it cost as much as a figure and saved the real ones less.)
    A failure is left to the real figure to report."""
    try:
        from matplotlib import mathtext
        from matplotlib.figure import Figure  # noqa: F401 - the import is the point

        mathtext.MathTextParser("agg").parse("$\\nu$", dpi=130)
    except Exception:  # noqa: BLE001 - only a warm-up: the real figure raises it
        pass


def _outcome_of(exc: BaseException) -> tuple[str, Any, str]:
    """``("error", the exception (or a stand-in when it does not pickle), its traceback)``."""
    tb = "".join(traceback.format_exception(exc))
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 - any exception that cannot cross a pipe
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    return ("error", exc, tb)


def _take(tasks: int, data: RunData, fdir: Path, formats: tuple[str, ...],
          report: Any) -> None:
    """Draw the figures named by the bytes read from the pipe ``tasks`` (one byte a figure:
    a read of one byte is atomic, so each figure goes to one process) until it is empty;
    ``report(i, outcome)`` after each."""
    figs = list(FIGURE_NEEDS)
    while True:
        b = os.read(tasks, 1)
        if not b:
            return
        notes: list[str] = []
        try:
            paths = draw_run_figure(data, figs[b[0]], fdir, notes, formats)
            out: tuple[Any, ...] = ("ok", notes, paths)
        except BaseException as exc:  # noqa: BLE001 - sent to the caller, raised there
            out = _outcome_of(exc)
        report(b[0], out)


def _job(conn: Any, job: tuple[Path, Path, tuple[str, ...], int]) -> tuple[Any, ...]:
    """In the server: one run's figures, with ``n - 1`` helpers forked now; the reply."""
    run_dir, fdir, formats, n = job
    load_notes: list[str] = []
    try:
        data = load_run_data(run_dir, load_notes)
    except BaseException as exc:  # noqa: BLE001 - raised in the caller
        return _outcome_of(exc)
    if data is None:
        return ("ok", load_notes, [("ok", [], [])] * len(FIGURE_NEEDS))
    r, w = os.pipe()
    os.write(w, bytes(range(len(FIGURE_NEEDS))))
    os.close(w)
    helpers: list[tuple[int, int]] = []  # (pid, read end of its results)
    me = os.getpid()
    try:
        for _ in range(n - 1):
            rr, rw = os.pipe()
            try:
                pid = os.fork()
            except OSError:  # no process to spare: the others draw its figures
                os.close(rr)
                os.close(rw)
                break
            if pid == 0:  # a helper
                try:
                    conn.close()  # (the caller sees the server's end when it dies)
                    os.close(rr)
                    _become_worker(me)
                    with os.fdopen(rw, "wb") as res:
                        def send(i: int, out: Any, res: Any = res) -> None:
                            pickle.dump((i, out), res)
                            res.flush()

                        _take(r, data, fdir, formats, send)
                finally:
                    os._exit(0)
            os.close(rw)
            helpers.append((pid, rr))
        conn.send(("pids", [p for p, _ in helpers]))
        results: dict[int, tuple[Any, ...]] = {}
        _take(r, data, fdir, formats, results.__setitem__)
        for pid, rr in helpers:
            with os.fdopen(rr, "rb") as got:
                while True:
                    try:
                        i, out = pickle.load(got)
                    except Exception:  # noqa: BLE001 - the end, or a helper killed mid-message
                        break
                    results[i] = out
            os.waitpid(pid, 0)
    finally:
        os.close(r)
    return ("ok", load_notes, [results.get(i) for i in range(len(FIGURE_NEEDS))])


def _serve(conn: Any, parent: int) -> None:
    """The server: import matplotlib, then draw each job's figures until told to stop."""
    _become_worker(parent)
    _warm_up()
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        conn.send(_job(conn, job))


class _RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker (the cause of the one raised)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _raise(out: tuple[Any, ...]) -> None:
    _, exc, tb = out
    raise exc from _RemoteTraceback(f"\n\"\"\"\n{tb}\"\"\"")


# ----------------------------------------------------------------------------- the caller
class FigurePool:
    """Worker processes that draw a run's figures (see the module's docstring); a context
    manager: the server is forked when it is made, and the workers are gone when its block
    ends.

    ``workers``: how many processes draw (default :func:`default_workers`); fewer than 2,
    or forking not safe here (:func:`can_fork`): none, :meth:`run_figures` draws in this
    process.
    """

    def __init__(self, workers: int | None = None) -> None:
        self._n = default_workers() if workers is None else int(workers)
        self._server: Any = None
        self._conn: Any = None
        self._helpers: list[int] = []
        if self._n < 2 or not can_fork():
            return
        import multiprocessing

        ctx = multiprocessing.get_context("fork")
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        try:
            self._conn, theirs = ctx.Pipe()
            self._server = ctx.Process(target=_serve, args=(theirs, os.getpid()),
                                       name="vsasfm-figures", daemon=True)
            self._server.start()
            theirs.close()
        except OSError:  # no process to spare (a limit on processes, on memory): serial
            self._end(kill=True)
        except BaseException:
            self._end(kill=True)
            raise
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)

    @property
    def parallel(self) -> bool:
        """Whether the figures are drawn by worker processes (else in this process)."""
        return self._server is not None

    @property
    def pids(self) -> list[int]:
        """The process ids of the workers now: the server (none when serial), and its
        helpers while they draw."""
        return [] if self._server is None else [self._server.pid, *self._helpers]

    def __enter__(self) -> FigurePool:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._end(kill=et is not None)

    def _end(self, kill: bool) -> None:
        """End the workers: the server is told to stop (``kill``: every worker is killed at
        once, e.g. on an interrupt); every worker is gone when this returns."""
        server, conn, helpers = self._server, self._conn, self._helpers
        self._server, self._conn, self._helpers = None, None, []
        if server is None or server.pid is None:  # (never started)
            if conn is not None:
                conn.close()
            return
        if not kill:
            try:
                conn.send(None)
                server.join(_END_TIMEOUT_S)
            except OSError:
                pass
            kill = server.is_alive()
        if kill:
            for pid in [server.pid, *helpers]:
                try:
                    os.kill(pid, signal.SIGKILL)
                except (ProcessLookupError, TypeError):
                    pass
            server.join()
            t0 = time.monotonic()  # the helpers, the server's children, are reaped by init
            while any(_alive(p) for p in helpers) and time.monotonic() - t0 < _END_TIMEOUT_S:
                time.sleep(0.005)
        conn.close()

    def run_figures(self, run_dir: Path, notes: list[str] | None = None,
                    fig_dir: Path | None = None,
                    formats: tuple[str, ...] = RUN_FORMATS) -> list[Path]:
        """:func:`~vsasfm.experiments.figures.run_figures` (same arguments, files, notes and
        exceptions), the figures drawn by the workers. Every worker has finished drawing
        when this returns or raises."""
        formats = check_formats(formats)
        if self._server is None:
            return run_figures(run_dir, notes, fig_dir, formats)
        run_dir = Path(run_dir)
        fdir = run_dir / "figures" if fig_dir is None else Path(fig_dir)
        notes = [] if notes is None else notes
        try:
            self._conn.send((run_dir, fdir, formats, self._n))
            reply = self._conn.recv()
            if reply[0] == "pids":
                self._helpers = list(reply[1])
                reply = self._conn.recv()
            self._helpers = []
        except (EOFError, OSError):
            self._end(kill=True)
            raise OutputError(f"figures: the process drawing the figures of {run_dir} ended "
                              "abruptly (killed, or out of memory?); the output is left as "
                              "it was") from None
        except BaseException:  # an interrupt: no worker writes once it propagates
            self._end(kill=True)
            raise
        if reply[0] == "error":
            _raise(reply)
        _, load_notes, outcomes = reply
        notes += load_notes
        paths: list[Path] = []
        for fig, out in zip(FIGURE_NEEDS, outcomes, strict=True):
            if out is None:
                raise OutputError(f"figures: a worker process drawing the figures of "
                                  f"{run_dir} ended abruptly (killed, or out of memory?) "
                                  f"before {fig} was drawn; the output is left as it was")
            if out[0] == "error":
                _raise(out)
            notes += out[1]
            paths += out[2]
        return paths
