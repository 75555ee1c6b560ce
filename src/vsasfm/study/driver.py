"""``vsasfm study NAME``: validate, run, write the data, the figures and the page, publish.

Output folder rules (:func:`vsasfm.outdir.output_folder`, kind ``study``): the study is
staged and swapped into ``OUT`` when complete, so an interrupted study leaves the old ``OUT``
(or nothing) and no debris; an existing ``OUT`` is replaced only if vsasfm wrote it (a
user's files in it are kept), an existing page only if its first line is the generator's
marker, an existing figures folder only if it holds the marker file. Everything is checked
before the first run. If the runs complete but the page cannot be generated (a template
naming a value the data do not have), the data are put in ``OUT`` all the same and the
error says how to finish with ``--report-only --out OUT``.

Publishing (a full study whose file sets ``study.page``; not with ``--reduced``, whose
numbers are not findings): the page, with its figure links rewritten, and the figures it
links are copied to the project's ``docs`` (paths in the study file).
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..experiments.io import write_trace_csv
from .analysis import followups
from .report import (
    FIG_MARKER,
    PAGE_MARKER,
    _write_text,
    analyze,
    load_output,
    page_text,
    write_report,
    write_rows,
)
from .runner import execute, plan_study, run_group
from .spec import Study, find_study, load_study

GENERATOR = "vsasfm study"


def _ours(d: Path) -> bool:
    sj = d / "study.json"
    if not sj.is_file():
        return False
    try:
        return json.loads(sj.read_text()).get("generator") == GENERATOR
    except (OSError, ValueError):
        return False


def check_out(out: Path) -> None:
    """``out`` may be written: new, empty, or a study output
    (:func:`vsasfm.outdir.check_output_folder`)."""
    from ..outdir import check_output_folder

    check_output_folder(out, "study", force_opt=None)


#: The output kind of a study's published figures folder (:mod:`vsasfm.outdir`).
FIGURES_KIND = "study-figures"


def _page_of(study: Study) -> Callable[[Path], bool]:
    """Whether a page is one ``vsasfm study NAME`` generated (its first line: the marker):
    a page published before its sidecar, or checked out of a repository."""
    head = PAGE_MARKER.format(name=study.name)

    def ours(p: Path) -> bool:
        with open(p, encoding="utf-8", errors="replace") as fh:
            return fh.readline().rstrip("\n") == head
    return ours


def check_publish(study: Study) -> None:
    """The page and figures folder of ``study`` may be (over)written: the page is new or
    one vsasfm generated (:func:`vsasfm.outdir.check_output_file`), the figures folder new,
    empty or one vsasfm wrote (:func:`vsasfm.outdir.check_output_folder`; a user's file
    in it is kept). Nothing is written."""
    from ..outdir import check_output_file, check_output_folder

    if study.page is not None:
        check_output_file(study.page, "study.page", _page_of(study))
    if study.figures is not None:
        check_output_folder(study.figures, FIGURES_KIND, arg="study.figures",
                            force_opt=None)


def publish(study: Study, out: Path) -> list[Path]:
    """Copy the page of a finished study directory and its figures to ``study.page`` /
    ``study.figures`` (checked by :func:`check_publish`), each staged and swapped into
    place complete (:func:`vsasfm.outdir.output_folder`, :func:`vsasfm.outdir.output_file`):
    a file vsasfm did not write is never overwritten."""
    from ..outdir import output_file, output_folder

    if study.page is None:
        return []
    check_publish(study)
    st, meta, rows, traces = load_output(out)
    written = []
    fig_src = out / "figures"
    page_dir = study.page.parent
    figs = sorted(p.stem for p in fig_src.glob("*.png"))
    if study.figures is not None:
        with output_folder(study.figures, FIGURES_KIND, arg="study.figures",
                           force_opt=None) as stage:
            for name in figs:
                shutil.copy2(fig_src / f"{name}.png", stage / f"{name}.png")
            (stage / FIG_MARKER).write_text(f"written by vsasfm study {study.name}\n")
        written.append(study.figures)
        prefix = os.path.relpath(study.figures, page_dir)
    else:
        prefix = os.path.relpath(fig_src, page_dir)
    values = json.loads((out / "data" / "values.json").read_text())
    tables = json.loads((out / "data" / "tables.json").read_text())
    lines = json.loads((out / "data" / "statements.json").read_text())
    undrawn = json.loads((out / "data" / "undrawn.json").read_text())
    tpl = (out / "template.md.in").read_text()
    with output_file(study.page, "study.page", _page_of(study)) as tmp:
        tmp.write_text(page_text(st, tpl, values, tables, figs, meta.get("skipped", {}),
                                 lines, prefix, undrawn))
    written.append(study.page)
    return written


def _trace_runs(study: Study, groups: list[list[dict[str, Any]]],
                rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Re-run the groups the analyses draw (:func:`~vsasfm.study.analysis.followups`)
    keeping their traces; the rows of these re-runs (with ``"trace"``)."""
    out = []
    for part in study.running_parts():
        prow = [r for r in rows if r["part"] == part.name]
        for start, pose, point in followups(part, prow):
            for g in groups:
                s0 = g[0]
                if (s0["part"], s0["start"], s0["pose_index"], s0["point"]) == (
                        part.name, start, pose, point):
                    out += [r for r in run_group([{**s, "keep_trace": True} for s in g],
                                                 study.success_nu_ratio) if "trace" in r]
                    break
    return out


def _cli_name(study: Study) -> str:
    """What ``vsasfm study`` takes to find ``study`` again: its name, or its file's path when
    the name does not lead to that file (a study file outside the study folders)."""
    if study.path is None:
        return study.name
    try:
        if find_study(study.name).resolve() == Path(study.path).resolve():
            return study.name
    except ConfigError:
        pass
    return str(study.path)


def run_study(name_or_path: str | Path, out: str | Path | None = None, reduced: bool = False,
              workers: int = 1, progress: Callable[[int, int], None] | None = None,
              publish_page: bool = True, log: Callable[[str], None] | None = None
              ) -> dict[str, Any]:
    """Run a study (see the module docstring); returns ``{"out", "page", "published",
    "n_runs", "skipped", "wall_s"}``."""
    say = log or (lambda s: print(s, file=sys.stderr))
    path = find_study(str(name_or_path))
    study = load_study(path, reduced=reduced)
    out_dir = Path(out) if out is not None else Path("out") / "study" / (
        study.name + ("_reduced" if reduced else ""))
    check_out(out_dir)
    do_publish = publish_page and not reduced and study.page is not None
    if do_publish:
        check_publish(study)
    skipped = {p.name: p.skipped for p in study.parts if p.skipped}
    for n, why in skipped.items():
        say(f"vsasfm study: part {n!r} skipped: it {why}")
    t0 = time.perf_counter()
    groups = plan_study(study)
    from ..outdir import output_folder

    report_error: ConfigError | None = None
    with output_folder(out_dir, "study", force_opt=None) as stage:
        (stage / "data").mkdir(parents=True)
        meta = {"generator": GENERATOR, "name": study.name, "reduced": reduced,
                "study_file": str(path), "spec": study.spec, "skipped": skipped,
                "created": datetime.now(UTC).isoformat(timespec="seconds")}
        _write_text(stage / "study.json", json.dumps(meta, indent=1) + "\n")
        rows = execute(groups, study.success_nu_ratio, workers, progress)
        traced = [r for r in rows if "trace" in r] + _trace_runs(study, groups, rows)
        (stage / "traces").mkdir()
        for r in traced:
            write_trace_csv(stage / "traces" / f"{r['run_id']}.csv", r["trace"])
        write_rows(stage / "data" / "runs.csv", rows)
        if study.template is not None:
            shutil.copy2(study.template, stage / "template.md.in")
        meta.update({"n_runs": len(rows), "wall_s": time.perf_counter() - t0})
        _write_text(stage / "study.json", json.dumps(meta, indent=1) + "\n")
        try:
            write_report(stage)
        except ConfigError as exc:  # the data are complete: keep them for --report-only
            report_error = exc
    if report_error is not None:
        raise ConfigError(f"{report_error} -- the runs' data are in {out_dir} (fix the "
                          f"template or analysis, then: vsasfm study {_cli_name(study)} "
                          f"--report-only{' --reduced' if study.reduced else ''} "
                          f"--out {out_dir})") from None
    published, stopped = _publish(study, out_dir, say) if do_publish else ([], False)
    return {"out": out_dir, "page": out_dir / f"{study.name}.md", "published": published,
            "interrupted": stopped,
            "n_runs": len(rows), "skipped": skipped, "wall_s": time.perf_counter() - t0}


def report_only(out: str | Path, study: Study | None = None,
                publish_page: bool = False) -> dict[str, Any]:
    """Regenerate the figures and the page of a finished study directory from its data
    (with ``study``, the study loaded from its file: its current template, and publishing to
    its ``study.page``)."""
    out = Path(out)
    if not _ours(out):
        why = ("its study.json is damaged or not vsasfm's" if (out / "study.json").is_file()
               else "no study.json")
        raise ConfigError(f"--out: {out} is not a `vsasfm study` output folder ({why})")
    if study is not None:
        saved, _, _, _ = load_output(out)
        if saved.name != study.name or saved.reduced != study.reduced:
            raise ConfigError(f"--out: {out} holds study {saved.name!r} (reduced: "
                              f"{saved.reduced}), not {study.name!r} (reduced: {study.reduced})")
    from ..outdir import written_in_place

    with written_in_place(out):
        if study is not None and study.template is not None:
            shutil.copy2(study.template, out / "template.md.in")
        page = write_report(out)
    published: list[Path] = []
    stopped = False
    if publish_page and study is not None and not study.reduced and study.page is not None:
        published, stopped = _publish(study, out, lambda m: print(m, file=sys.stderr))
    return {"out": out, "page": page, "published": published, "interrupted": stopped}


def _publish(study: Study, out: Path, say: Callable[[str], None]) -> tuple[list[Path], bool]:
    """:func:`publish`; Ctrl-C during it (the study's own output already complete in
    ``out``) is said in one line: ``(published, interrupted)``."""
    try:
        return publish(study, out), False
    except KeyboardInterrupt:
        say(f"vsasfm: interrupted while publishing; the study is complete in {out}, its page "
            f"{study.page} was not (re)written (vsasfm study {study.name} --report-only "
            f"--out {out} publishes it)")
        return [], True


__all__ = ["analyze", "check_out", "check_publish", "publish", "report_only", "run_study"]
