"""Command-line interface: a thin layer over the library (imports are lazy so --help is fast).

    vsasfm paper [--sensing camera|ideal|image] [--robot gantry|free] [--plant kinematic|mujoco]
                 [--scenario NAME | --config FILE] [--set key=value ...] [--out DIR] [--force]
    vsasfm run (CONFIG.toml | --scenario NAME) [--set key=value ...] [--out DIR] [--force] [--pdf]
    vsasfm run --from-sweep DIR --run ID [--out DIR] [--force] [--pdf]
    vsasfm plot RUN_DIR [--pdf]
    vsasfm bench [--json]
    vsasfm sweep SWEEP.toml [--set table.key=value ...] [--out DIR] [--workers N]
                 [--scheduler ADDRESS] [--resume] [--force]
    vsasfm scenarios
    vsasfm config --list [--markdown]
    vsasfm config (CONFIG.toml | --scenario NAME) [--set key=value ...]
    vsasfm record [CONFIG.toml | --scenario NAME] [--sensing image|camera] [--set ...] --out DIR
                  [--format sequence|rosbag2 [--storage mcap|sqlite3]]
    vsasfm estimate (SEQUENCE | BAG [--image-topic T ...]) [--out DIR] [--every N] [--skip-missing]
    vsasfm convert SRC DST [--storage mcap|sqlite3]   (a sequence folder <-> a ROS bag)
    vsasfm export RUN_DIR [--mcap FILE] [--rrd FILE]  (a run for Foxglove / Rerun)
    vsasfm study NAME [--out DIR] [--reduced] [--workers N] [--no-publish] [--report-only]
    vsasfm node (CONFIG.toml | --scenario NAME) [--set ...] [--duration S]
    vsasfm sim-node (CONFIG.toml | --scenario NAME) [--set ...] [--fault KIND:START[:DUR]]
    vsasfm track (CONFIG.toml | --scenario NAME) (--video FILE | --camera INDEX) --out DIR
    vsasfm robot URDF [--camera-frame NAME] [--home-q Q] [--lock JOINT=VALUE ...]

Output folders: :mod:`vsasfm.outdir` (a foreign non-empty folder is refused, exit 2;
``--force`` replaces only vsasfm's own files). Every bad input is one line on stderr and
exit 2 (:class:`~vsasfm.errors.ConfigError`); Ctrl-C is one line and exit 130.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

EXIT_CONFIG = 2

SCENARIO_DIR = Path(__file__).resolve().parent / "configs"


def _scenario_path(name: str) -> Path:
    p = SCENARIO_DIR / f"{name}.toml"
    if not name or "/" in name or "\\" in name or name.startswith(".") or not p.is_file():
        from .sim.config import ConfigError

        names = sorted(f.stem for f in SCENARIO_DIR.glob("*.toml"))
        raise ConfigError(f"--scenario: unknown scenario {name!r} (allowed: {', '.join(names)})")
    return p


class _Progress:
    """A tqdm bar that appears only for runs longer than a second."""

    def __init__(self, total_runs: int) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total_runs, unit="run", delay=1.0, file=sys.stderr,
                        bar_format="{l_bar}{bar}| {n:.2f}/{total} runs [{elapsed}<{remaining}]")
        self.done = 0.0
        self.current: str | None = None
        self._last = 0.0
        from .core.cache import compile_seconds

        # the ETA leaves the compile out: the bar's clock is moved on by the time compiling
        self._compile_seconds = compile_seconds
        self._t0 = self.bar.start_t
        self._c0 = compile_seconds()

    def __call__(self, name: str, k: int, n: int) -> None:
        if name != self.current:
            if self.current is not None:
                self.done += 1.0
            self.current = name
            self.bar.set_description(name)
        self.bar.n = self.done + (k / n if n else 1.0)
        self.bar.start_t = self._t0 + (self._compile_seconds() - self._c0)
        now = time.monotonic()
        if now - self._last >= 0.25:  # throttle redraws (tqdm's own throttle is bypassed)
            self._last = now
            self.bar.refresh()

    def close(self, ok: bool = True) -> None:
        """Close the bar; ``ok``: show it complete (an error leaves it as it is, or unshown)."""
        if ok:
            self.bar.n = self.bar.total
            self.bar.refresh()
        if self._last:  # drawn by refresh(), which tqdm's close does not count: end its line
            self.bar.last_print_t = self.bar.start_t + self.bar.delay
        self.bar.close()


def _compile_note() -> None:
    """Print the compile note (:mod:`vsasfm.core.cache`) on stderr whenever this command
    compiles a kernel: the first cache miss of the process, with an estimate."""
    from .core import cache

    cache.set_notifier(lambda text: print(text, file=sys.stderr, flush=True))


def _base_config(args: argparse.Namespace, profile: str = "robust") -> dict[str, Any]:
    from .sim.config import load

    over: list[str] = []
    flags = {"sensing": "sensing.mode", "robot": "robot.name", "plant": "robot.plant"}
    sets = list(args.set or [])
    for flag, key in flags.items():
        v = getattr(args, flag, None)
        if not v:
            continue
        for item in sets:  # the same key twice: refused unless they agree
            k, eq, val = item.partition("=")
            if eq and k.strip() == key and val.strip().strip("'\"") != v:
                from .sim.config import ConfigError

                raise ConfigError(f"--{flag} {v} and --set {item} disagree on {key} (allowed: "
                                  "one of them, or both with the same value)")
        over.append(f'{key}="{v}"')
    over += sets
    path = args.config if getattr(args, "config", None) else _scenario_path(args.scenario)
    return load(path, over, profile=profile)


def cmd_paper(args: argparse.Namespace) -> int:
    cfg = _base_config(args, profile="paper")  # [P] as printed, unless a layer names another
    from .experiments.paper import PAPER_RUNS, claim_verdict, run_paper

    out = Path(args.out)
    _compile_note()
    prog = _Progress(len(PAPER_RUNS))
    try:
        top = run_paper(cfg, out, progress=prog, compare_ideal=not args.no_ideal,
                        force=args.force)
    except BaseException:
        prog.close(ok=False)
        raise
    prog.close()
    for name, m in top["runs"].items():
        if m.get("end_reason") not in ("completed", "converged"):
            print(f"{name}: ended early: {_end_text(m)}")
    for c in top["claims"]:
        print(f"claim {c['id']}: {claim_verdict(c):13s} {c['claim']}")
    print(f"results: {out}/  figures: {out}/figures/  report: {out}/report.md")
    return 0


def _end_text(summary: dict[str, Any]) -> str:
    """``joint_limit at 0.95 s (detail)`` of a run summary."""
    t = summary.get("t_end_s")
    detail = summary.get("end_detail") or ""
    return (f"{summary.get('end_reason')} at {_num(t)} s"
            + (f" ({detail})" if detail else ""))


def _num(x: Any) -> str:
    return "n/a" if x is None else f"{x:.3g}" if isinstance(x, float) else str(x)


#: The top-level entries of a ``vsasfm run`` output.
RUN_FILES = ("trace.csv", "summary.json", "config.toml", "figures")


def _run_entries(args: argparse.Namespace, cfg: dict[str, Any] | None = None
                 ) -> tuple[str, ...]:
    """Every name a ``vsasfm run`` writes that a user's file could hold, the figures and the
    viewer files included: a clash is refused before the run, not after it."""
    from .experiments.figures import FIGURE_NEEDS  # (no numba, no matplotlib)

    figs = tuple(f"figures/{fig}.{ext}" for fig in FIGURE_NEEDS for ext in _formats(args))
    extra = (("run.mcap",) if args.mcap else ()) + (("run.rrd",) if args.rrd else ())
    if cfg is not None and cfg["sensing"]["mode"] == "image":
        extra += ("camera.mp4",)
    return (*RUN_FILES, *figs, *extra)


def cmd_run(args: argparse.Namespace) -> int:
    from .outdir import output_folder
    from .sim.config import ConfigError

    if args.from_sweep:
        if args.config is not None or args.scenario is not None or args.set:
            raise ConfigError("--from-sweep: replays the sweep's saved run configuration; "
                              "a CONFIG file or --set cannot be combined with it (allowed: "
                              "--from-sweep DIR --run ID [--out DIR])")
        if args.run is None:
            raise ConfigError("--run: required with --from-sweep (a run_id of the sweep)")
        from .campaign.driver import replay
        from .campaign.store import run_record

        run_record(Path(args.from_sweep), args.run)  # validated before the folder is made
        with _figure_pool() as figs, \
                output_folder(args.out, "run", args.force, entries=_run_entries(args)) as stage:
            _compile_note()
            res = replay(Path(args.from_sweep), args.run, None)
            cfg = res.config
            summary = _write_run(stage, res, cfg, figs, _formats(args), Path(args.out))
            _viewer_files(args, stage)
    else:
        if args.run is not None:
            raise ConfigError("--run: goes with --from-sweep (allowed: CONFIG [--set ...] "
                              "or --from-sweep DIR --run ID)")
        cfg = _run_config(args)
        # the figures' workers are forked before numba is imported (the compile note, the
        # simulator): they import matplotlib while this process simulates
        with _figure_pool() as figs, output_folder(args.out, "run", args.force,
                                                   entries=_run_entries(args, cfg)) as stage:
            from .sim.simulator import simulate

            if args.mcap or args.rrd:  # refused before the run, not after it
                from .viewer.run_data import check_exportable

                check_exportable(cfg, "--mcap" if args.mcap else "--rrd")
            _compile_note()
            # image sensing: the camera's view with the tracking overlay, beside the results
            video = stage / "camera.mp4" if cfg["sensing"]["mode"] == "image" else None
            prog = _Progress(1)
            try:
                res = simulate(cfg, progress=lambda k, n: prog(cfg["run"]["case"], k, n),
                               video_path=video)
            except BaseException:
                prog.close(ok=False)
                raise
            prog.close()
            summary = _write_run(stage, res, cfg, figs, _formats(args), Path(args.out))
            _viewer_files(args, stage)
    out = Path(args.out)
    end = ("" if summary["end_reason"] in ("completed", "converged")
           else f" (ended early: {_end_text(summary)})")
    print(f"{summary['run']}: end_reason={summary['end_reason']}{end} "
          f"nu_final={_num(summary.get('nu_final'))} z_settle_s={_num(summary.get('z_settle_s'))}"
          f"  -> {out}/")
    return 0


def _viewer_files(args: argparse.Namespace, stage: Path) -> None:
    """``--mcap`` / ``--rrd``: the run for a viewer, beside it (docs/viewing.md)."""
    if args.mcap or args.rrd:
        from .viewer.cli import export_run_files

        export_run_files(stage, stage / "run.mcap" if args.mcap else None,
                         stage / "run.rrd" if args.rrd else None, staged=False)


def _run_config(args: argparse.Namespace) -> dict[str, Any]:
    """The configuration of ``CONFIG.toml`` or ``--scenario NAME`` (exactly one), ``--set``."""
    from .sim.config import ConfigError, load

    if args.config is not None and args.scenario is not None:
        raise ConfigError("CONFIG, --scenario: give one of them, not both")
    if args.config is None and args.scenario is None:
        raise ConfigError("CONFIG: a configuration file or --scenario NAME (see `vsasfm "
                          "scenarios`) is required (or --from-sweep DIR --run ID)")
    path = args.config if args.config is not None else _scenario_path(args.scenario)
    return load(path, args.set)


def cmd_config(args: argparse.Namespace) -> int:
    """The configuration reference (``--list``), or a resolved configuration as TOML."""
    if args.list:
        if args.config is not None or args.scenario is not None or args.set:
            from .sim.config import ConfigError

            raise ConfigError("--list: prints the reference of every key; it takes no "
                              "CONFIG, --scenario or --set")
        from .sim.reference import reference_markdown, reference_text

        sys.stdout.write(reference_markdown() if args.markdown else reference_text())
        return 0
    from .sim.config import to_toml

    if args.markdown:
        from .sim.config import ConfigError

        raise ConfigError("--markdown: goes with --list (the reference page); a resolved "
                          "configuration is TOML")
    if args.config is None and args.scenario is None:
        args.scenario = "default"
    sys.stdout.write(to_toml(_run_config(args)))
    return 0


def _figure_pool(parallel: bool = True) -> Any:
    """The processes that draw a run's figures (:mod:`vsasfm.experiments.figure_pool`;
    ``parallel=False``: none, drawn here); made before an output folder's lock is taken."""
    from .experiments.figure_pool import FigurePool

    return FigurePool(None if parallel else 1)


def _formats(args: argparse.Namespace) -> tuple[str, ...]:
    """The files of each figure of a run: PNG, and PDF with ``--pdf``."""
    return ("png", "pdf") if getattr(args, "pdf", False) else ("png",)


def _write_run(stage: Path, res: Any, cfg: dict[str, Any], figs: Any = None,
               formats: tuple[str, ...] = ("png",), shown: Path | None = None
               ) -> dict[str, Any]:
    """Write one run (trace, summary, config, figures) into ``stage``; its summary.
    ``figs``: the :class:`~vsasfm.experiments.figure_pool.FigurePool` that draws the figures
    (``None``: drawn here); ``shown``: the folder the notes name (the output, where the
    staged files will be), instead of the staging folder."""
    from .experiments.io import save_run
    from .experiments.metrics import run_metrics
    from .sim.simulator import build_target_scene

    summary = dict(res.summary)
    summary.update(run_metrics(res.trace, cfg["gains"]))
    summary["s_star"] = build_target_scene(cfg).s_star.tolist()  # Fig. 4b's desired features
    save_run(stage, res.trace, summary, cfg, cfg["run"]["control_hz"] // cfg["run"]["log_hz"])
    if len(res.trace["t"]) >= 2:  # a run that ended at its first tick has nothing to draw
        from .experiments.figures import run_figures

        notes: list[str] = []
        if figs is None:
            run_figures(stage, notes, formats=formats)
        else:
            figs.run_figures(stage, notes, formats=formats)
        if shown is not None:
            notes = [n.replace(str(stage), str(shown)) for n in notes]
        _print_notes(notes)
    return summary


def cmd_plot(args: argparse.Namespace) -> int:
    from .experiments.io import check_results_folder
    from .outdir import update_folder
    from .sim.config import ConfigError

    d = Path(args.run_dir)
    kind = check_results_folder(d)
    notes: list[str] = []
    # staged: the figures are swapped in only when all are drawn (a failure changes nothing)
    with _figure_pool(kind != "paper") as figs, \
            update_folder(d, ("paper", "run"), "figures", kind=kind) as stage:
        try:
            if kind == "paper":
                from .experiments.paper import make_figures

                paths = make_figures(d, stage / "figures", notes)
            else:
                paths = figs.run_figures(d, notes, stage / "figures", _formats(args))
        except KeyError as exc:  # a trace without a column a figure needs
            raise ConfigError(f"run_dir: {d}: a trace lacks the column {exc.args[0]!r} "
                              "that a figure needs") from None
    _print_notes(notes)
    print(f"{len(paths)} files written to {d / 'figures'}")
    return 0


def _print_notes(notes: list[str]) -> None:
    """What a figure could not show, once, one line each."""
    for n in dict.fromkeys(notes):
        print(f"note: {n}")


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import main as bench_main

    return bench_main(json_out=args.json)


def cmd_sweep(args: argparse.Namespace) -> int:
    from .campaign.driver import run_sweep
    from .campaign.schema import with_overrides

    spec: Any = with_overrides(args.sweep, args.set) if args.set else args.sweep
    _compile_note()
    try:
        run_sweep(spec, Path(args.out), workers=args.workers, scheduler=args.scheduler,
                  resume=args.resume, progress=True, force=args.force)
    except KeyboardInterrupt:  # a sweep grows in place: what is done is kept
        n = _sweep_runs_done(Path(args.out))
        if not n:
            raise
        print(f"vsasfm: interrupted; the {n} runs done are kept in {args.out} (--resume "
              "continues the sweep)", file=sys.stderr)
        return 130
    except OSError as exc:
        if not _disk_full(exc):
            raise
        n = _sweep_runs_done(Path(args.out))
        print(f"vsasfm: error: cannot write the sweep's output in {args.out}: no space left "
              f"on the device ({_one_line(exc)}); the {n} runs done are kept (free space, then "
              "--resume continues the sweep)", file=sys.stderr)
        return 1
    print(f"results: {args.out}/  report: {args.out}/report.md")
    return 0


def _sweep_runs_done(out: Path) -> int:
    """The runs a sweep folder holds (each run's record, ``runs/*.json``)."""
    runs = out / "runs"
    return sum(1 for _ in runs.glob("*.json")) if runs.is_dir() else 0


def _disk_full(exc: OSError) -> bool:
    """A full disk or quota, also from a writer library that keeps only the text of the
    errno (pyarrow: ``Error writing bytes to file. Detail: [errno 28] ...``)."""
    import errno

    codes = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
    return exc.errno in codes or any(f"[errno {c}]" in str(exc) for c in codes)


def cmd_scenarios(args: argparse.Namespace) -> int:
    import tomllib

    for f in sorted(SCENARIO_DIR.glob("*.toml")):
        meta = tomllib.loads(f.read_text()).get("meta", {})
        print(f"{f.stem:12s} {meta.get('description', '')}")
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from .experiments.sequence import record

    given = [n for n, v in (("CONFIG", args.config_file), ("--config", args.config),
                            ("--scenario", args.scenario)) if v is not None]
    if len(given) > 1:
        from .sim.config import ConfigError

        raise ConfigError(f"{', '.join(given)}: give one of them, not both (the file or the "
                          "shipped scenario)")
    if args.storage is not None and args.format != "rosbag2":
        from .sim.config import ConfigError

        raise ConfigError(f"--storage {args.storage}: the storage of a bag; goes with "
                          "--format rosbag2 (a sequence folder has none)")
    args.config = args.config_file or args.config
    if args.scenario is None:
        args.scenario = "default"
    cfg = _base_config(args)
    prog = _Progress(1)
    try:
        if args.format == "rosbag2":  # the same run as a ROS 2 bag (docs/bags.md)
            from .bags.convert import record_bag

            summ = record_bag(cfg, Path(args.out), args.storage or "mcap",
                              progress=lambda k, n: prog(cfg["run"]["case"], k, n))
        else:
            summ = record(cfg, Path(args.out),
                          progress=lambda k, n: prog(cfg["run"]["case"], k, n))
    except BaseException:  # an interrupt or an error: the bar as it was, not complete
        prog.close(ok=False)
        raise
    prog.close()
    what = "rosbag2 bag" if args.format == "rosbag2" else "sequence"
    print(f"{summ['run']}: end_reason={summ['end_reason']}  {what} -> {args.out}/")
    return 0


def cmd_estimate(args: argparse.Namespace) -> int:
    from .experiments.sequence import estimate

    if args.every < 1:
        from .sim.config import ConfigError

        raise ConfigError(f"--every: {args.every} (allowed: an integer >= 1)")
    from .bags.cli import check_no_bag_options, estimate_bag, is_bag

    if is_bag(args.sequence):  # a ROS bag (docs/bags.md)
        s = estimate_bag(args)
    else:
        check_no_bag_options(args, "SEQUENCE")
        s = estimate(Path(args.sequence), Path(args.out), every=args.every,
                     skip_missing=args.skip_missing)
    z = ", ".join(f"{v:.4f}" for v in s["Z_hat_end"])
    extra = ""
    if "rel_err_end_vs_truth_max" in s:
        extra += f"  |Z_hat/Z - 1| at the end <= {s['rel_err_end_vs_truth_max']:.2%}"
    if s.get("rel_err_vs_live_max") is not None:
        extra += f"  vs the live run <= {s['rel_err_vs_live_max']:.2e}"
    print(f"{s['frames_used']} frames: Z_hat(t={s['t_end']:.3f}s) = [{z}] m{extra}"
          f"  -> {args.out}/")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from .campaign.driver import max_workers
    from .study.driver import report_only, run_study
    from .study.spec import find_study, load_study

    if args.workers is not None and not 1 <= args.workers <= max_workers():
        from .sim.config import ConfigError

        raise ConfigError(f"--workers: {args.workers} is not allowed (allowed: an integer >= 1 "
                          f"and <= {max_workers()}, 4 per core, as a sweep's)")
    if args.report_only:
        study = load_study(find_study(args.name), reduced=args.reduced)
        out = Path(args.out) if args.out else Path("out") / "study" / (
            study.name + ("_reduced" if args.reduced else ""))
        res = report_only(out, study, publish_page=not args.no_publish)
    else:
        from tqdm import tqdm

        bar = tqdm(total=0, unit="run", desc=f"study {args.name}", file=sys.stderr,
                   delay=1.0)

        drawn = [False]

        def prog(k: int, n: int) -> None:
            bar.total = n
            bar.n = k
            bar.refresh()
            drawn[0] = True

        try:
            res = run_study(args.name, args.out, reduced=args.reduced,
                            workers=args.workers or 1, progress=prog,
                            publish_page=not args.no_publish)
        finally:
            if drawn[0]:  # drawn by refresh(), which tqdm's close does not count: end its line
                bar.last_print_t = bar.start_t + bar.delay
            bar.close()
        print(f"{res['n_runs']} runs in {res['wall_s']:.0f} s")
    print(f"data: {res['out']}/data/  figures: {res['out']}/figures/  page: {res['page']}")
    for p in res["published"]:
        print(f"published: {p}")
    return 130 if res.get("interrupted") else 0  # Ctrl-C while publishing (one line said)


_FORCE_HELP = ("write into a non-empty folder that is not a vsasfm output of this kind (or "
               "replace a sweep): only vsasfm's own files are replaced, never a user's")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vsasfm",
        description="IBVS coupled with active structure from motion (Spica, Robuffo Giordano, "
                    "Chaumette, ICRA 2014): simulate, reproduce the paper, benchmark, sweep.")
    from . import __version__

    p.add_argument("--version", action="version", version=f"vsasfm {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    pp = sub.add_parser("paper", help="run the paper's experiments (Sec. IV) and draw Fig. 1-5",
                        description="Runs case0-3, case1_no_phase2 and case1_no_active on one "
                                    "scenario and writes traces, summaries, figures, report.md.")
    pp.add_argument("--sensing", choices=["camera", "ideal", "image"], default=None,
                    help="camera (default): projected features at 30 fps with pixel noise and "
                         "latency; ideal: exact features every tick; image: rendered images "
                         "tracked with OpenCV (needs the vision extra)")
    pp.add_argument("--robot", choices=["gantry", "free"], default=None,
                    help="gantry (default): the Afma6 6-dof gantry; free: a free-flying camera")
    pp.add_argument("--plant", choices=["kinematic", "mujoco"], default=None,
                    help="kinematic (default): ideal velocity tracking; mujoco: physics plant")
    g = pp.add_mutually_exclusive_group()
    g.add_argument("--scenario", default="default",
                   help="a shipped scenario (see `vsasfm scenarios`), default: default")
    g.add_argument("--config", type=Path, default=None, help="a scenario/config TOML file")
    pp.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="override a configuration key, e.g. --set gains.k_sigma=0.5")
    pp.add_argument("--out", default="out/paper", help="output directory (default: out/paper)")
    pp.add_argument("--force", action="store_true", help=_FORCE_HELP)
    pp.add_argument("--no-ideal", action="store_true",
                    help="do not also simulate the runs with ideal sensing for comparison "
                         "(done by default when --sensing is not ideal or --plant is mujoco)")
    pp.set_defaults(func=cmd_paper)

    pr = sub.add_parser("run", help="run one configuration (or replay one run of a sweep)")
    pr.add_argument("config", nargs="?", type=Path, help="configuration TOML file")
    pr.add_argument("--scenario", default=None,
                    help="a shipped scenario instead of a file (see `vsasfm scenarios`)")
    pr.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key")
    pr.add_argument("--from-sweep", type=Path, default=None, help="a sweep output directory")
    pr.add_argument("--run", default=None, help="run_id to replay (with --from-sweep)")
    pr.add_argument("--out", default="out/run", help="output directory (default: out/run)")
    pr.add_argument("--force", action="store_true", help=_FORCE_HELP)
    pr.add_argument("--mcap", action="store_true", help="also write run.mcap, the run for "
                    "Foxglove (needs the viewer extra; docs/viewing.md)")
    pr.add_argument("--rrd", action="store_true", help="also write run.rrd, the run for "
                    "Rerun (needs the rerun extra)")
    pr.add_argument("--pdf", action="store_true", help="also write each figure as PDF "
                    "(default: PNG only)")
    pr.set_defaults(func=cmd_run)

    pl = sub.add_parser("plot", help="draw figures from saved results (no re-simulation)")
    pl.add_argument("run_dir", help="a `vsasfm paper` or `vsasfm run` output directory")
    pl.add_argument("--pdf", action="store_true", help="a run's figures also as PDF "
                    "(default: PNG only; a paper's figures are always PNG and PDF)")
    pl.set_defaults(func=cmd_plot)

    pb = sub.add_parser("bench", help="time the hot path (medians) against a NumPy baseline")
    pb.add_argument("--json", action="store_true", help="machine-readable output")
    pb.set_defaults(func=cmd_bench)

    ps = sub.add_parser("sweep", help="Monte Carlo / parameter sweep on Dask")
    ps.add_argument("sweep", type=Path, help="sweep TOML file")
    ps.add_argument("--out", default="out/sweep", help="output directory")
    ps.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: "
                    "one per core)")
    ps.add_argument("--scheduler", default=None, help="tcp://HOST:PORT of an existing cluster")
    ps.add_argument("--resume", action="store_true", help="skip runs already done")
    ps.add_argument("--set", action="append", metavar="TABLE.KEY=VALUE",
                    help="override a key of the sweep file, e.g. --set sweep.n_runs=50, "
                         "--set base.sensing.noise_px=0.5, --set grid.gains.k_sigma=[0.5,1]")
    ps.add_argument("--force", action="store_true", help=_FORCE_HELP)
    ps.set_defaults(func=cmd_sweep)

    pc = sub.add_parser("scenarios", help="list the shipped scenarios")
    pc.set_defaults(func=cmd_scenarios)

    pg = sub.add_parser("config", help="the configuration reference (--list), or a resolved "
                                       "configuration as TOML",
                        description="--list: every configuration key with its type, default, "
                                    "unit, allowed values and description (the documentation "
                                    "site's reference page is generated from the same "
                                    "schema). Without --list: the resolved configuration of "
                                    "CONFIG or --scenario (default: default) with --set.")
    pg.add_argument("config", nargs="?", type=Path, help="configuration TOML file")
    pg.add_argument("--scenario", default=None, help="a shipped scenario")
    pg.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key")
    pg.add_argument("--list", action="store_true", help="print the reference of every key")
    pg.add_argument("--markdown", action="store_true",
                    help="with --list: as the Markdown page of the documentation site")
    pg.set_defaults(func=cmd_config)
    prc = sub.add_parser("record", help="simulate a run and write it as a recorded sequence",
                         description="Writes the images (sensing.mode = image) or the "
                                     "measured pixels (camera), the camera twists, the "
                                     "calibration, the target and the ground truth in the "
                                     "sequence format of docs/sequences.md.")
    prc.add_argument("config_file", nargs="?", type=Path, default=None,
                     help="configuration TOML file (or --scenario)")
    grc = prc.add_mutually_exclusive_group()
    grc.add_argument("--scenario", default=None, help="a shipped scenario (default: "
                     "default)")
    grc.add_argument("--config", type=Path, default=None, help=argparse.SUPPRESS)
    prc.add_argument("--sensing", choices=["camera", "image"], default=None,
                     help="image: rendered PNG images; camera: a points CSV")
    prc.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key")
    prc.add_argument("--out", required=True, help="the sequence folder (new or empty)")
    prc.add_argument("--format", choices=["sequence", "rosbag2"], default="sequence",
                     help="sequence (default): the folder of docs/sequences.md; rosbag2: a "
                          "ROS 2 bag (--out a new path; needs --sensing image)")
    prc.add_argument("--storage", choices=["mcap", "sqlite3"], default=None,
                     help="the bag's storage with --format rosbag2 (default mcap)")
    prc.set_defaults(func=cmd_record)

    pe = sub.add_parser("estimate", help="run the tracker and the depth estimator on a "
                        "recorded sequence", description="Writes estimates.csv, summary.json "
                        "and figures/depths.png (docs/sequences.md).")
    pe.add_argument("sequence", help="a sequence folder (sequence.toml) or a ROS bag")
    pe.add_argument("--out", default="out/estimate", help="output directory (default: "
                    "out/estimate)")
    pe.add_argument("--every", type=int, default=10, help="write every N-th motion sample "
                    "(default 10)")
    pe.add_argument("--skip-missing", action="store_true", help="skip frames whose image "
                    "file is missing instead of failing")
    from .bags.cli import add_bag_options, add_convert_parser

    add_bag_options(pe)
    pe.set_defaults(func=cmd_estimate)
    add_convert_parser(sub)
    from .viewer.cli import add_export_parser

    add_export_parser(sub)

    pst = sub.add_parser("study", help="run a study and generate its page (docs/findings.md)",
                         description="Runs the study file configs/studies/NAME.toml (or a "
                                     ".toml path), writes its data, figures and page into "
                                     "--out, and publishes the page to the file's study.page "
                                     "(a full study only).")
    pst.add_argument("name", help="a study name (configs/studies/NAME.toml) or a .toml path; "
                     "`findings` generates docs/findings.md")
    pst.add_argument("--out", default=None, help="output folder (default: out/study/NAME, "
                     "out/study/NAME_reduced with --reduced)")
    pst.add_argument("--reduced", action="store_true", help="the reduced form (the study "
                     "file's [reduced]: few starts, short runs; nothing is published)")
    pst.add_argument("--workers", type=int, default=None, help="processes (default: 1)")
    pst.add_argument("--no-publish", action="store_true", help="do not copy the page and its "
                     "figures to the study file's study.page / study.figures")
    pst.add_argument("--report-only", action="store_true", help="regenerate the figures and "
                     "the page from the data already in --out (no simulation)")
    pst.set_defaults(func=cmd_study)
    from .ros2.commands import add_parsers, add_track_parser  # node, sim-node, track

    add_parsers(sub, _run_config)
    add_track_parser(sub, _run_config)

    prb = sub.add_parser("robot", help="what vsasfm makes of a URDF arm: chain, active and "
                         "locked joints, limits, frames, manipulability at home")
    prb.add_argument("urdf", help="URDF (or .xacro) file, or package:NAME.urdf (shipped)")
    prb.add_argument("--camera-frame", default=None, help="link or frame carrying the camera "
                     "(default: a link named like the tool end: tcp, tool0, flange, ...; else "
                     "the tip of the longest chain)")
    prb.add_argument("--home-q", default=None, help="home configuration, comma-separated "
                     "(default: the middle of the joint ranges)")
    prb.add_argument("--lock", action="append", default=[], metavar="JOINT=VALUE",
                     help="lock a joint at a value (m, rad); repeatable")
    prb.set_defaults(func=lambda a: __import__("vsasfm.robots.describe",
                                               fromlist=["cmd_robot"]).cmd_robot(a))
    return p


def _one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (a TOML or OS message may carry line breaks)."""
    return " ".join(str(exc).split())


class _Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised as an interrupt so that every output is cleaned up."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _on_signal(signum: int, frame: Any) -> None:
    raise _Terminated(signum)


def _stdout_is_a_pipe() -> bool:
    import stat

    try:
        return stat.S_ISFIFO(os.fstat(sys.stdout.fileno()).st_mode)
    except (OSError, ValueError, AttributeError):
        return False


def _interrupted(exc: KeyboardInterrupt, done: list[Path]) -> int:
    """The line and exit code of an interrupt (``done``: the outputs committed since the
    command started)."""
    import signal

    if done:  # the interrupt came after the output was in place: it is complete
        print(f"vsasfm: output complete in {done[-1]} (the interrupt came after it was "
              "written)", file=sys.stderr)
        return 0
    what = (f"terminated (signal {exc.signum})" if isinstance(exc, _Terminated)
            else "interrupted")
    print(f"vsasfm: {what}; no output was changed", file=sys.stderr)
    return 128 + int(exc.signum if isinstance(exc, _Terminated) else signal.SIGINT)


def main(argv: list[str] | None = None) -> int:
    import signal

    from .outdir import committed

    n0 = len(committed())
    old: dict[signal.Signals, Any] = {}
    try:
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, signal.SIGHUP):
                old[sig] = signal.signal(sig, _on_signal)
        return _dispatch(argv)
    except BrokenPipeError:
        if not _stdout_is_a_pipe():
            raise
        # the reader of the output went away (`vsasfm scenarios | head -1`): end quietly, as
        # a command killed by SIGPIPE (the rest of the output has nowhere to go)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 128 + int(signal.SIGPIPE)
    except KeyboardInterrupt as exc:
        return _interrupted(exc, committed()[n0:])
    except Exception as exc:
        # an interrupt raised where Python wraps it (a class body's __set_name__ during an
        # import: RuntimeError from the interrupt) is still the interrupt
        cause: BaseException | None = exc.__cause__
        while cause is not None and not isinstance(cause, KeyboardInterrupt):
            cause = cause.__cause__
        if cause is None:
            raise
        return _interrupted(cause, committed()[n0:])
    finally:
        for sig, h in old.items():  # a caller's own handlers back (main called in-process)
            signal.signal(sig, h)


#: The options that name a folder or file to write (argparse makes '' the current folder).
_PATH_OPTIONS = ("--out", "--mcap", "--rrd")


def _no_empty_paths(argv: list[str]) -> None:
    """``--out ''`` (an unset shell variable) is refused, not taken as the current folder."""
    for i, a in enumerate(argv):
        name, eq, val = a.partition("=")
        if name in _PATH_OPTIONS:
            v = val if eq else (argv[i + 1] if i + 1 < len(argv) else None)
            if v is not None and not v.strip():
                from .sim.config import ConfigError

                raise ConfigError(f"{name}: an empty path (allowed: a folder or file path; "
                                  "'.' for the current folder)")


def _dispatch(argv: list[str] | None) -> int:
    """Parse ``argv`` and run the command; a known failure is one line and its exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    from .errors import OutputError
    from .sim.config import ConfigError

    try:
        _no_empty_paths(sys.argv[1:] if argv is None else argv)
        return int(args.func(args))
    except ConfigError as exc:
        print(f"vsasfm: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_CONFIG
    except OutputError as exc:
        print(f"vsasfm: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except Exception as exc:  # known run-time failures get one line, not a traceback
        name = type(exc).__name__
        if name in ("SensingError", "RenderBackendError"):
            print(f"vsasfm: error: {_one_line(exc)}", file=sys.stderr)
            return 1
        import errno

        if isinstance(exc, OSError) and (_disk_full(exc) or exc.errno == errno.EROFS):
            print(f"vsasfm: error: cannot write {exc.filename or 'the output'}: "
                  f"{exc.strerror}", file=sys.stderr)
            return 1
        raise


#: the commands whose process ends without the interpreter's teardown (short commands, where
#: it is a large share of the time); the others (the ROS 2 nodes, sweeps, recordings, which
#: hold sockets, a cluster or devices) end the ordinary way
FAST_EXIT = ("run", "plot", "paper", "config", "scenarios")


def entry() -> None:
    """The ``vsasfm`` command (the console script, ``python -m vsasfm.cli``): :func:`main`,
    then, for the commands of :data:`FAST_EXIT`, the process ends at once
    (:func:`vsasfm._exit.exit_now`: no interpreter teardown)."""
    code = main()
    if len(sys.argv) > 1 and sys.argv[1] in FAST_EXIT:
        from ._exit import exit_now

        exit_now(code)
    sys.exit(code)


if __name__ == "__main__":
    entry()
