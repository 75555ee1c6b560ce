"""The paper's experiments ([P] Sec. IV): six runs, metrics, claims, figures, report.

Runs (all from one resolved base configuration, only ``run.case`` changes):
``case0`` (9) with the true chi; ``case1`` the three-phase strategy with the observer;
``case2`` (9) with the observer; ``case3`` (9) with chi_hat = chi*; ``case1_no_phase2``
phase 1 straight to phase 3 (Fig. 5); ``case1_no_active`` case 1 with k_sigma = 0 (separates
what the active term brings from what the norm law alone brings).

Output directory layout: ``DIR/<run>/{trace.csv, summary.json, config.toml}``,
``DIR/summary.json``, ``DIR/config.toml`` (the resolved base configuration),
``DIR/figures/*.png|pdf``, ``DIR/report.md``, and the marker ``DIR/.vsasfm.json`` (kind
``paper``). Everything is written into a hidden temporary sibling and moved to ``DIR`` at the
end (:func:`vsasfm.outdir.output_folder`: a folder that is not a vsasfm paper output is
refused, files vsasfm did not write are never deleted), so an interrupted or failed run
leaves nothing half-written.

The claims are judged by :mod:`vsasfm.experiments.claims` (the rules the study's statements
use too), only on runs that completed: a claim that needs a run that ended early is not
applicable, ``holds = None`` with ``na_reason`` such as ``"case1 ended: joint_limit at 0.95
s"``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..outdir import output_folder
from ..sim.config import to_toml
from ..sim.simulator import build_target_scene, simulate
from ..sim.types import CASE_SPECS, CASES
from .claims import claim_verdict, evaluate_claims
from .io import load_run, save_run, write_json, write_text_atomic
from .metrics import closed_form_deviation, match_time, run_metrics

PAPER_RUNS = CASES  # the six runs of Sec. IV: every case of the registry

#: The top-level entries of a paper output (besides one folder per run).
PAPER_FILES = ("summary.json", "config.toml", "figures", "report.md")
#: The files of each run's folder of a paper output.
RUN_DIR_FILES = ("trace.csv", "summary.json", "config.toml")

def _simulate_runs(
    cfg: dict[str, Any],
    runs: tuple[str, ...],
    scene: Any,
    progress: Callable[[str, int, int], None] | None,
    video_dir: Path | None,
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Simulate ``runs`` on one scene; per-run summaries with metrics and ``nu_match_s``."""
    results = {}
    for name in runs:
        c = copy.deepcopy(cfg)
        c["run"]["case"] = name
        cb = (lambda k, n, _name=name: progress(_name, k, n)) if progress else None
        vp = None if video_dir is None else video_dir / name / "camera.mp4"
        results[name] = simulate(c, name=name, progress=cb, scene=scene, video_path=vp)
    summaries: dict[str, dict[str, Any]] = {}
    gains = cfg["gains"]
    for name, r in results.items():
        s = dict(r.summary)
        s.update(run_metrics(r.trace, gains))
        s["description"] = CASE_SPECS[name].description
        summaries[name] = s
    if "case0" in results and len(results["case0"].trace["t"]):
        ref = results["case0"].trace
        nu0 = float(ref["nu"][0])
        for name in ("case1", "case2", "case3", "case1_no_phase2", "case1_no_active"):
            if name in results:
                tr = results[name].trace
                summaries[name]["nu_match_s"] = match_time(tr["t"], tr["nu"], ref["t"], ref["nu"],
                                                           0.02 * nu0)
        prim = hasattr(scene, "f_star")  # a primitive: its task error e{i}_{j} (goal 0)
        summaries["case0"]["closed_form_dev"] = closed_form_deviation(
            ref, [0.0] * len(scene.task_columns()) if prim else scene.s_star, gains,
            scene.s_star.shape[0], scene.task_columns() if prim else None)
    return results, summaries


def run_paper(
    cfg: dict[str, Any],
    out_dir: Path | None,
    progress: Callable[[str, int, int], None] | None = None,
    figures: bool = True,
    runs: tuple[str, ...] = PAPER_RUNS,
    compare_ideal: bool = False,
    force: bool = False,
) -> dict[str, Any]:
    """Simulate the runs, evaluate the claims, write results (if ``out_dir``) and figures.

    ``out_dir`` is checked before anything is simulated (:func:`vsasfm.outdir.output_folder`,
    ``force`` as there); a :class:`~vsasfm.errors.ConfigError` if it cannot be used.

    With ``compare_ideal`` (and a sensing mode other than ``ideal``) the same runs are also
    simulated with ideal sensing on the kinematic plant, and their metrics are put beside
    (``summary.json["ideal_reference"]``, a table in ``report.md``).
    """
    if out_dir is None:
        return _run_paper(cfg, None, progress, figures, runs, compare_ideal)
    run_files = tuple(f"{r}/{f}" for r in runs for f in RUN_DIR_FILES)  # a clash: before
    with output_folder(out_dir, "paper", force,
                       entries=(*runs, *PAPER_FILES, *run_files)) as stage:
        return _run_paper(cfg, stage, progress, figures, runs, compare_ideal)


def _run_paper(cfg: dict[str, Any], stage: Path | None,
               progress: Callable[[str, int, int], None] | None, figures: bool,
               runs: tuple[str, ...], compare_ideal: bool) -> dict[str, Any]:
    """:func:`run_paper` writing (if ``stage``) into the folder ``stage``."""
    scene = build_target_scene(cfg)
    video_dir = stage if stage is not None and cfg["sensing"]["mode"] == "image" else None
    results, summaries = _simulate_runs(cfg, runs, scene, progress, video_dir)
    nu0 = (float(results["case0"].trace["nu"][0])
           if "case0" in results and len(results["case0"].trace["t"]) else None)
    ideal = None
    if compare_ideal and (cfg["sensing"]["mode"] != "ideal"
                          or cfg["robot"]["plant"] != "kinematic"):
        ci = copy.deepcopy(cfg)
        ci["sensing"]["mode"] = "ideal"
        ci["robot"]["plant"] = "kinematic"
        _, ideal = _simulate_runs(ci, runs, scene, None, None)
    claims = evaluate_claims(summaries, cfg)
    top = {"runs": summaries, "claims": claims, "nu0": nu0,
           "s_star": scene.s_star.tolist(), "q0": scene.q0.tolist(),
           "sensing": cfg["sensing"]["mode"], "robot": cfg["robot"]["name"],
           "plant": cfg["robot"]["plant"]}
    if ideal is not None:
        top["ideal_reference"] = ideal
        top["claims_ideal"] = evaluate_claims(ideal, {**cfg, "sensing": {**cfg["sensing"],
                                                                       "mode": "ideal"}})
    if stage is not None:
        write_outputs(stage, results, top, cfg, figures)
    return top


def write_outputs(out: Path, results: dict[str, Any], top: dict[str, Any], cfg: dict[str, Any],
                  figures: bool) -> None:
    """Write the paper's results into the folder ``out`` (a stage of :func:`run_paper`)."""
    out = Path(out)
    log_every = cfg["run"]["control_hz"] // cfg["run"]["log_hz"]
    for name, r in results.items():
        save_run(out / name, r.trace, top["runs"][name], r.config, log_every)
    write_json(out / "summary.json", top)
    write_text_atomic(out / "config.toml", to_toml(cfg))
    if figures and all(len(r.trace["t"]) >= 2 for r in results.values()):
        make_figures(out)  # (a run that ended at its first tick has nothing to draw)
    write_text_atomic(out / "report.md", render_report(top, cfg))


def make_figures(out_dir: Path, fig_dir: Path | None = None,
                 notes: list[str] | None = None) -> list[Path]:
    """Figures from a saved paper directory (``vsasfm plot DIR``), into ``out_dir/figures``
    (or ``fig_dir``)."""
    import json
    import tomllib

    from .figures import finite_rows, paper_figures

    out_dir = Path(out_dir)
    top = json.loads((out_dir / "summary.json").read_text())
    cfg = tomllib.loads((out_dir / "config.toml").read_text())
    traces, sums = {}, {}
    for name in top["runs"]:
        if (out_dir / name).is_dir():
            traces[name], sums[name], _ = load_run(out_dir / name)
            traces[name] = finite_rows(traces[name], str(out_dir / name / "trace.csv"), notes)
    return paper_figures(out_dir, traces, sums, cfg, top.get("s_star"), fig_dir)


def _fmt(x: Any) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def render_report(top: dict[str, Any], cfg: dict[str, Any]) -> str:
    s = top["runs"]
    lines = ["# vsasfm: [P] Sec. IV reproduced in simulation", "",
             f"Robot: `{top['robot']}` (plant `{top.get('plant', 'kinematic')}`), sensing: "
             f"`{top['sensing']}`, nu(0) = {_fmt(top['nu0'])}, "
             f"Z_hat(0) = {cfg['scene']['z_hat0_m']} m, gains of [P] Sec. IV unless the resolved "
             "configuration (`config.toml`) says otherwise.", "",
             "## The paper's claims beside what was measured", "",
             "| # | claim | measured | holds |", "|---|---|---|---|"]
    for c in top["claims"]:
        h = claim_verdict(c, ("yes", "**no**"))
        lines.append(f"| {c['id']} | {c['claim']} | {c['measured']} | {h} |")
    keys = ["end_reason", "t_end_s", "nu_final", "z_settle_s", "nu_match_s", "t_phase2_s",
            "t_phase3_s", "delta_sq_at_switch", "nu_overshoot_after_switch",
            "nu_dev_after_switch", "sigma2_mean_0_5s"]
    lines += ["", "## Per-run metrics", "", "| run | " + " | ".join(keys) + " |",
              "|---" * (len(keys) + 1) + "|"]
    for name, m in s.items():
        lines.append(f"| {name} | " + " | ".join(_fmt(m.get(k)) for k in keys) + " |")
    if "ideal_reference" in top:
        ideal = top["ideal_reference"]
        cmp_keys = ["end_reason", "z_settle_s", "nu_match_s", "t_phase3_s", "nu_final",
                    "nu_dev_after_switch"]
        lines += ["", f"## `{top['sensing']}` sensing / `{top.get('plant', 'kinematic')}` plant "
                  "beside ideal sensing (kinematic plant)", "",
                  "| run | " + " | ".join(f"{k} ({top['sensing']} / ideal)" for k in cmp_keys)
                  + " |", "|---" * (len(cmp_keys) + 1) + "|"]
        for name, m in s.items():
            mi = ideal.get(name, {})
            lines.append(f"| {name} | " + " | ".join(
                f"{_fmt(m.get(k))} / {_fmt(mi.get(k))}" for k in cmp_keys) + " |")
        lines += ["", "Claims with ideal sensing: " + ", ".join(
            f"{c['id']}: {claim_verdict(c, ('yes', 'no'))}"
            for c in top["claims_ideal"])]
    if any(m.get("corner_err_median_px") is not None for m in s.values()):
        lines += ["", "## Detected tag corners vs their exact projections (px)", "",
                  "AprilTag corners (detected by id and corner index, refined by line fits) "
                  "against the pinhole projections of the tag corners, over every frame.", "",
                  "| run | frames | median | mean | max | full-frame searches |",
                  "|---|---|---|---|---|---|"]
        for name, m in s.items():
            lines.append(f"| {name} | {_fmt(m.get('frames'))} | "
                         f"{_fmt(m.get('corner_err_median_px'))} | "
                         f"{_fmt(m.get('centroid_err_mean_px'))} | "
                         f"{_fmt(m.get('centroid_err_max_px'))} | "
                         f"{_fmt(m.get('full_frame_searches'))} |")
    elif any(m.get("centroid_err_mean_px") is not None for m in s.values()):
        lines += ["", "## Tracked centroids vs exact projections of the dot centres (px)", "",
                  "Against the projection of each dot's centre (what the loop takes as truth: "
                  "the perspective bias of a disk's centroid is included) and against the exact "
                  "centroid of the projected disk (the tracker's own error).", "",
                  "| run | frames | vs centre: mean | max | vs disk centroid: mean | max |",
                  "|---|---|---|---|---|---|"]
        for name, m in s.items():
            lines.append(f"| {name} | {_fmt(m.get('frames'))} | "
                         f"{_fmt(m.get('centroid_err_mean_px'))} | "
                         f"{_fmt(m.get('centroid_err_max_px'))} | "
                         f"{_fmt(m.get('tracker_err_mean_px'))} | "
                         f"{_fmt(m.get('tracker_err_max_px'))} |")
    lines += ["", "Definitions: see `vsasfm.experiments.metrics`. Figures: `figures/`.", ""]
    for f in ("fig1_lambda", "fig2_nu", "fig3_z", "fig4a_trajectory", "fig4b_features",
              "fig5a_nu_switch", "fig5b_delta", "fig5c_departure"):
        lines.append(f"![{f}](figures/{f}.png)")
    return "\n".join(lines) + "\n"
