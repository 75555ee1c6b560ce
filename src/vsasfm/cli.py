"""Command-line interface: a thin layer over the library (imports are lazy so --help is fast).

    vsasfm paper [--sensing camera|ideal|image] [--robot gantry|free] [--plant kinematic|mujoco]
                 [--scenario NAME | --config FILE] [--set key=value ...] [--out DIR] [--force]
    vsasfm run CONFIG.toml [--set key=value ...] [--out DIR] [--force]
    vsasfm run --from-sweep DIR --run ID [--out DIR] [--force]
    vsasfm plot RUN_DIR
    vsasfm bench [--json]
    vsasfm sweep SWEEP.toml [--out DIR] [--workers N] [--scheduler ADDRESS] [--resume] [--force]
    vsasfm scenarios

Output folders: :mod:`vsasfm.outdir` (a foreign non-empty folder is refused, exit 2;
``--force`` replaces only vsasfm's own files). Every bad input is one line on stderr and
exit 2 (:class:`~vsasfm.errors.ConfigError`); Ctrl-C is one line and exit 130.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

EXIT_CONFIG = 2

SCENARIO_DIR = Path(__file__).resolve().parent / "configs"


def _scenario_path(name: str) -> Path:
    p = SCENARIO_DIR / f"{name}.toml"
    if not p.is_file():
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

    def __call__(self, name: str, k: int, n: int) -> None:
        if name != self.current:
            if self.current is not None:
                self.done += 1.0
            self.current = name
            self.bar.set_description(name)
        self.bar.n = self.done + (k / n if n else 1.0)
        now = time.monotonic()
        if now - self._last >= 0.25:  # throttle redraws (tqdm's own throttle is bypassed)
            self._last = now
            self.bar.refresh()

    def close(self, ok: bool = True) -> None:
        """Close the bar; ``ok``: show it complete (an error leaves it as it is, or unshown)."""
        if ok:
            self.bar.n = self.bar.total
            self.bar.refresh()
        self.bar.close()


def _base_config(args: argparse.Namespace) -> dict[str, Any]:
    from .sim.config import load

    over: list[str] = []
    if getattr(args, "sensing", None):
        over.append(f'sensing.mode="{args.sensing}"')
    if getattr(args, "robot", None):
        over.append(f'robot.name="{args.robot}"')
    if getattr(args, "plant", None):
        over.append(f'robot.plant="{args.plant}"')
    over += list(args.set or [])
    path = args.config if getattr(args, "config", None) else _scenario_path(args.scenario)
    return load(path, over)


def cmd_paper(args: argparse.Namespace) -> int:
    cfg = _base_config(args)
    from .experiments.paper import PAPER_RUNS, claim_verdict, run_paper

    out = Path(args.out)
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


def cmd_run(args: argparse.Namespace) -> int:
    from .outdir import output_folder
    from .sim.config import ConfigError

    if args.from_sweep:
        if args.config is not None or args.set:
            raise ConfigError("--from-sweep: replays the sweep's saved run configuration; "
                              "a CONFIG file or --set cannot be combined with it (allowed: "
                              "--from-sweep DIR --run ID [--out DIR])")
        if args.run is None:
            raise ConfigError("--run: required with --from-sweep (a run_id of the sweep)")
        from .campaign.driver import replay
        from .campaign.store import run_record

        run_record(Path(args.from_sweep), args.run)  # validated before the folder is made
        with output_folder(args.out, "run", args.force, entries=RUN_FILES) as stage:
            res = replay(Path(args.from_sweep), args.run, None)
            cfg = res.config
            summary = _write_run(stage, res, cfg)
    else:
        if args.config is None:
            raise ConfigError("CONFIG: a configuration file (or --from-sweep DIR --run ID) "
                              "is required")
        if args.run is not None:
            raise ConfigError("--run: goes with --from-sweep (allowed: CONFIG [--set ...] "
                              "or --from-sweep DIR --run ID)")
        from .sim.config import load
        from .sim.simulator import simulate

        cfg = load(args.config, args.set)
        with output_folder(args.out, "run", args.force, entries=RUN_FILES) as stage:
            prog = _Progress(1)
            try:
                res = simulate(cfg, progress=lambda k, n: prog(cfg["run"]["case"], k, n))
            except BaseException:
                prog.close(ok=False)
                raise
            prog.close()
            summary = _write_run(stage, res, cfg)
    out = Path(args.out)
    end = ("" if summary["end_reason"] in ("completed", "converged")
           else f" (ended early: {_end_text(summary)})")
    print(f"{summary['run']}: end_reason={summary['end_reason']}{end} "
          f"nu_final={_num(summary.get('nu_final'))} z_settle_s={_num(summary.get('z_settle_s'))}"
          f"  -> {out}/")
    return 0


def _write_run(stage: Path, res: Any, cfg: dict[str, Any]) -> dict[str, Any]:
    """Write one run (trace, summary, config, figures) into ``stage``; its summary."""
    from .experiments.io import save_run
    from .experiments.metrics import run_metrics

    summary = dict(res.summary)
    summary.update(run_metrics(res.trace, cfg["gains"]))
    save_run(stage, res.trace, summary, cfg, cfg["run"]["control_hz"] // cfg["run"]["log_hz"])
    if len(res.trace["t"]) >= 2:  # a run that ended at its first tick has nothing to draw
        from .experiments.figures import run_figures

        run_figures(stage)
    return summary


def cmd_plot(args: argparse.Namespace) -> int:
    from .experiments.io import check_results_folder
    from .outdir import adopt
    from .sim.config import ConfigError

    d = Path(args.run_dir)
    kind = check_results_folder(d)
    try:
        if kind == "paper":
            from .experiments.paper import make_figures

            paths = make_figures(d)
        else:
            from .experiments.figures import run_figures

            paths = run_figures(d)
    except KeyError as exc:  # a trace without a column a figure needs
        raise ConfigError(f"run_dir: {d}: a trace lacks the column {exc.args[0]!r} that a "
                          "figure needs") from None
    adopt(d, ["figures"])
    print(f"{len(paths)} files written to {d / 'figures'}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import main as bench_main

    return bench_main(json_out=args.json)


def cmd_sweep(args: argparse.Namespace) -> int:
    from .campaign.driver import run_sweep

    run_sweep(args.sweep, Path(args.out), workers=args.workers, scheduler=args.scheduler,
              resume=args.resume, progress=True, force=args.force)
    print(f"results: {args.out}/  report: {args.out}/report.md")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    import tomllib

    for f in sorted(SCENARIO_DIR.glob("*.toml")):
        meta = tomllib.loads(f.read_text()).get("meta", {})
        print(f"{f.stem:12s} {meta.get('description', '')}")
    return 0


_FORCE_HELP = ("write into a non-empty folder that is not a vsasfm output of this kind (or "
               "replace a sweep): only vsasfm's own files are replaced, never a user's")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="vsasfm",
        description="IBVS coupled with active structure from motion (Spica, Robuffo Giordano, "
                    "Chaumette, ICRA 2014): simulate, reproduce the paper, benchmark, sweep.")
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
    pr.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a key")
    pr.add_argument("--from-sweep", type=Path, default=None, help="a sweep output directory")
    pr.add_argument("--run", default=None, help="run_id to replay (with --from-sweep)")
    pr.add_argument("--out", default="out/run", help="output directory (default: out/run)")
    pr.add_argument("--force", action="store_true", help=_FORCE_HELP)
    pr.set_defaults(func=cmd_run)

    pl = sub.add_parser("plot", help="draw figures from saved results (no re-simulation)")
    pl.add_argument("run_dir", help="a `vsasfm paper` or `vsasfm run` output directory")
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
    ps.add_argument("--force", action="store_true", help=_FORCE_HELP)
    ps.set_defaults(func=cmd_sweep)

    pc = sub.add_parser("scenarios", help="list the shipped scenarios")
    pc.set_defaults(func=cmd_scenarios)
    return p


def _one_line(exc: BaseException) -> str:
    """The message of ``exc`` on one line (a TOML or OS message may carry line breaks)."""
    return " ".join(str(exc).split())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .sim.config import ConfigError

    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"vsasfm: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_CONFIG
    except Exception as exc:  # known run-time failures get one line, not a traceback
        name = type(exc).__name__
        if name in ("SensingError", "RenderBackendError"):
            print(f"vsasfm: error: {_one_line(exc)}", file=sys.stderr)
            return 1
        raise
    except KeyboardInterrupt:
        print("vsasfm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
