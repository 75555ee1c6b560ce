"""Running a sweep on ``dask.distributed``: the client, the tasks, progress, and replay.

Resume
~~~~~~
With ``resume=True`` the runs whose JSON exists are skipped (except ``task_error`` ones,
which are retried); an interruption (Ctrl-C, killed driver) loses only the tasks in flight.
"""

from __future__ import annotations

import logging
import os
import re
import signal
import threading
import time
import traceback
import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .._os import usable_cpus
from ..outdir import discard_created, locked, prepare_in_place
from ..sim.config import ConfigError, defaults, merge
from ..sim.simulator import simulate
from ..sim.types import RunResult
from .plan import _batches, plan
from .report import write_report
from .schema import Sweep, load_sweep
from .store import (
    SWEEP_ENTRIES,
    _check_out_dir,
    _done_runs,
    close_session,
    consolidate,
    open_session,
    planned_ids,
    run_record,
    write_run,
)
from .worker import _identity, run_batch


def _error_rows(batch: list[dict[str, Any]], exc: BaseException | None, text: str
                ) -> list[dict[str, Any]]:
    detail = text or (f"{type(exc).__name__}: {exc}" if exc is not None else "task failed")
    rows = []
    for g in batch:
        for spec in g["runs"]:
            if spec.get("reference_only"):
                continue
            row = _identity(spec)
            row.update({"end_reason": "task_error", "end_detail": detail[:2000],
                        "success": False, "fail_reason": "task_error", "error": detail[:2000]})
            rows.append(row)
    return rows


#: Seconds to wait for a scheduler to answer, then for it to have a worker.
CONNECT_TIMEOUT_S = 10.0
WORKER_TIMEOUT_S = 30.0
_ADDRESS_RE = re.compile(r"^(?:(tcp|tls|ws|wss)://)?(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9_.-]+):"
                         r"(\d{1,5})$")


def max_workers() -> int:
    """The most LocalCluster worker processes (``--workers``): 4 per core, at least 8."""
    return max(8, 4 * (os.cpu_count() or 1))


def check_cluster_options(workers: int | None, scheduler: str | None) -> None:
    """``--workers`` and ``--scheduler`` checked before anything is planned or written."""
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) \
                or not 1 <= workers <= max_workers():
            raise ConfigError(f"--workers: {workers!r} is not allowed (allowed: an integer "
                              f">= 1 and <= {max_workers()}, 4 per core)")
    if scheduler is not None:
        if isinstance(scheduler, str) and re.match(r"^inproc://\S+$", scheduler):
            return  # an in-process cluster (tests, notebooks)
        m = _ADDRESS_RE.match(scheduler) if isinstance(scheduler, str) else None
        if m is None or not 1 <= int(m.group(3)) <= 65535:
            raise ConfigError(f"--scheduler: {scheduler!r} is not an address (allowed: "
                              "tcp://HOST:PORT, PORT 1-65535, or inproc://...)")


def _make_client(workers: int | None, scheduler: str | None) -> tuple[Any, Any, int]:
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"--scheduler: no scheduler answered at {scheduler} within "
                              f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__})") from None
        try:
            client.wait_for_workers(1, timeout=WORKER_TIMEOUT_S)
        except (OSError, TimeoutError) as exc:
            client.close()
            raise ConfigError(f"--scheduler: the scheduler at {scheduler} has no worker "
                              f"(waited {WORKER_TIMEOUT_S:g} s; start one with `dask worker "
                              f"{scheduler}`)") from exc
        return client, None, len(client.scheduler_info().get("workers", {}))
    n = workers or usable_cpus()
    with _sigint_ignored():  # the worker processes inherit it: Ctrl-C reaches the driver only
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
    return Client(cluster), cluster, n


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while the worker processes start (in the main thread only): they keep
    the disposition, so Ctrl-C interrupts the driver, which stops them, instead of printing
    each worker's KeyboardInterrupt traceback. (A Ctrl-C during those few seconds of start-up
    is ignored: an ignored signal is what a child process inherits across ``exec``.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def run_sweep(
    path_or_dict: str | Path | Mapping[str, Any],
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    progress: bool = True,
    report: bool = True,
    force: bool = False,
) -> Any:
    """Run a sweep into ``out_dir`` and return its results as a :class:`pandas.DataFrame`.

    The sweep, the cluster options and ``out_dir`` (:func:`vsasfm.outdir.check_output_folder`:
    a new or empty folder, or with ``resume`` a sweep output whose stored sweep, manifest
    and run records are sound; ``force`` replaces a sweep output, or writes into a foreign
    folder keeping its files) are checked, the sweep planned (pose draws) and the cluster
    reached before anything is written; a start that fails before its first run leaves no
    folder behind. Tasks (batches of whole pose/grid groups) run on an embedded
    ``LocalCluster`` (``workers`` processes, default one per core, one thread each) or on
    the cluster at ``scheduler`` (``"tcp://host:port"``; ``workers`` is then ignored and the
    workers need ``vsasfm`` installed). Each finished task's runs are written to
    ``out_dir/runs/<run_id>.json`` at once (atomic), then consolidated into
    ``results.parquet`` and, with ``report``, ``report.md`` + ``figures/``.
    """
    sweep = load_sweep(path_or_dict)
    check_cluster_options(workers, scheduler)
    with locked(out_dir):  # one writer at a time; a killed writer's debris removed
        return _run_sweep(sweep, Path(out_dir), workers, scheduler, resume, progress, report,
                          force)


def _run_sweep(sweep: Sweep, out_dir: Path, workers: int | None, scheduler: str | None,
               resume: bool, progress: bool, report: bool, force: bool) -> Any:
    target = _check_out_dir(Path(out_dir), sweep, resume, force)
    the_plan = plan(sweep)
    out = target.path

    runs_dir = out / "runs"
    done = (_done_runs(runs_dir, planned_ids(sweep)) if resume and target.state == "own"
            else {})
    n_done = sum(1 for e in done.values() if e != "task_error")
    todo_groups = []
    for g in the_plan.groups:
        missing = [r for r in g["runs"] if done.get(r["run_id"], "task_error") == "task_error"]
        if not missing:
            continue
        runs = []
        need_ref = any(r["case"] != "case0" for r in missing)
        missing_ids = {r["run_id"] for r in missing}
        for r in g["runs"]:
            if r["run_id"] in missing_ids:
                runs.append(r)
            elif r["case"] == "case0" and need_ref:
                runs.append({**r, "reference_only": True})
        todo_groups.append({**g, "runs": runs})
    n_todo = sum(1 for g in todo_groups for r in g["runs"] if not r.get("reference_only"))

    client = _make_client(workers, scheduler) if todo_groups else None
    try:
        prepare_in_place(out, "sweep", SWEEP_ENTRIES, force, resume)
        manifest, session = open_session(out, sweep, the_plan.redraws, n_done, n_todo,
                                         scheduler)
    except BaseException:
        _close_client(client)
        discard_created(target)
        raise
    specs = {r["run_id"]: r for r in the_plan.runs()}
    t_start = time.perf_counter()
    try:
        if todo_groups:
            _execute(sweep, todo_groups, specs, runs_dir, client, progress, session, n_done)  # type: ignore[arg-type]
        session["status"] = "finished"
    except BaseException as exc:
        session["status"] = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
        if not any(runs_dir.glob("*.json")):
            discard_created(target)  # no run recorded: nothing to keep, a retry starts afresh
            raise
        try:
            close_session(out, manifest, session, time.perf_counter() - t_start)
            consolidate(out, sweep)
        except OSError:
            pass  # (a full disk): the run records are kept; a --resume consolidates them
        raise
    close_session(out, manifest, session, time.perf_counter() - t_start)
    df = consolidate(out, sweep)
    if report:
        write_report(out, df)
    return df


def _close_client(client: Any) -> None:
    if client is None:
        return
    c, cluster, _ = client
    c.close()
    if cluster is not None:
        cluster.close()


def _execute(sweep: Sweep, groups: list[dict[str, Any]], specs: dict[str, dict[str, Any]],
             runs_dir: Path, made: tuple[Any, Any, int], progress: bool,
             session: dict[str, Any], n_done: int) -> None:
    from distributed import as_completed
    from tqdm import tqdm

    batches = _batches(groups, sweep.batch_size, len(sweep.cases))
    client, cluster, n_workers = made
    session["workers"] = n_workers
    tag = uuid.uuid4().hex[:8]
    bar = tqdm(total=sweep.n_total, initial=n_done, unit="run", desc=sweep.name,
               disable=not progress, smoothing=0.05, dynamic_ncols=True)
    futures: dict[Any, list[dict[str, Any]]] = {}
    n_fail = 0
    try:
        for b, batch in enumerate(batches):
            fut = client.submit(run_batch, batch, sweep.success_nu_ratio,
                                retries=sweep.retries, pure=False,
                                key=f"vsasfm-{sweep.name}-{tag}-{b:06d}")
            futures[fut] = batch
        for fut in as_completed(list(futures)):
            batch = futures.pop(fut)
            if fut.status == "finished":
                rows = fut.result()
            else:
                exc = fut.exception() if fut.status == "error" else None
                tb = fut.traceback() if fut.status == "error" else None
                text = (f"{type(exc).__name__}: {exc}\n"
                        + "".join(traceback.format_tb(tb))[-1500:]) if exc is not None else ""
                rows = _error_rows(batch, exc, text or f"task {fut.status}")
                session["task_errors"] += 1
            for row in rows:
                write_run(runs_dir, row, specs[row["run_id"]]["config"])
                n_fail += 0 if row.get("success") else 1
            session["executed"] += len(rows)
            bar.update(len(rows))
            bar.set_postfix(fail=n_fail, refresh=False)
            del fut
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        bar.close()
        client.close()
        if cluster is not None:
            cluster.close()


def replay(out_dir: str | Path, run_id: str, dest: str | Path | None = None) -> RunResult:
    """Re-run one run of a sweep alone, from its saved resolved configuration.

    Returns the :class:`RunResult`; ``extras`` holds the recomputed ``metrics``, the saved
    ``row`` and ``matches_sweep`` (the recomputed end reason and ``nu_final`` equal the saved
    ones). With ``dest``, the run is also written there by
    :func:`vsasfm.experiments.io.save_run` (trace, summary, config), as a ``run`` output
    folder (:func:`vsasfm.outdir.output_folder`: a foreign folder is refused).
    """
    from ..experiments.metrics import run_metrics

    rec = run_record(out_dir, run_id)
    if dest is not None:
        from ..outdir import check_output_folder

        check_output_folder(dest, "run", arg="dest")  # before simulating
    cfg = merge(defaults(), rec["config"])
    res = simulate(cfg, name=run_id)
    m = run_metrics(res.trace, cfg["gains"])
    same = (res.summary["end_reason"] == rec.get("end_reason")
            and _same_float(m.get("nu_final"), rec.get("nu_final")))
    res.extras.update({"metrics": m, "row": {k: v for k, v in rec.items() if k != "config"},
                       "matches_sweep": bool(same)})
    if dest is not None:
        from ..experiments.io import save_run
        from ..outdir import output_folder

        summary = {**res.summary, "metrics": m, "sweep_dir": str(out_dir), "run_id": run_id}
        with output_folder(dest, "run", arg="dest") as stage:
            save_run(stage, res.trace, summary, cfg,
                     cfg["run"]["control_hz"] // cfg["run"]["log_hz"])
    return res


def _same_float(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(abs(float(a) - float(b)) <= 1e-12 * max(1.0, abs(float(b))))
