"""The paper's runs through a distorting lens: metrics with and without the
correction against the distortion-free run, and the record -> estimate round trip.

    PYTHONPATH=src MUJOCO_GL=egl nice python3 benchmarks/bench_lens.py [--image] [--out F.json]
    PYTHONPATH=src MUJOCO_GL=egl python3 benchmarks/bench_lens.py --figure docs/image/lens.png

For each paper scenario (camera sensing; with ``--image`` also image sensing on ``default``)
the six runs of ``vsasfm paper`` are simulated three times: the pinhole camera (no
calibration), the wide lens of ``configs/calibration/wide_lens.yaml`` (k1 = -0.28) with
``sensing.undistort = true``, and the same lens with ``sensing.undistort = false``. Reported:
per metric, the largest relative difference to the pinhole run over the runs (metrics that
are ``None`` in both are skipped; a metric ``None`` in one only is reported as such), and
whether the paper's claims hold. Then ``vsasfm record`` + ``vsasfm estimate`` on the
``default`` scenario (camera sensing, 30 s): the estimates against the live run and the
truth at the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("z_settle_s", "nu_settle_1pct_s", "t_phase2_s", "t_phase3_s", "phase2_duration_s",
           "nu_match_s", "sigma2_max", "sigma2_mean_0_5s", "z0_norm")
LENS = "sensing.calibration=package:wide_lens.yaml"
VARIANTS = {"pinhole": [], "lens_corrected": [LENS],
            "lens_uncorrected": [LENS, "sensing.undistort=false"]}


def paper_metrics(scenario: str, mode: str, over: list[str]) -> dict:
    from vsasfm.experiments.paper import run_paper
    from vsasfm.sim.config import load

    cfg = load(ROOT / f"src/vsasfm/configs/{scenario}.toml", [f"sensing.mode={mode}"] + over)
    return run_paper(cfg, None, figures=False)


def compare(ref: dict, other: dict) -> dict:
    out: dict = {"max_rel": {}, "none_mismatch": [], "claims_hold": None, "end_reasons": {}}
    for run, s in other["runs"].items():
        r = ref["runs"][run]
        out["end_reasons"][run] = s["end_reason"]
        for m in METRICS:
            a, b = r.get(m), s.get(m)
            if a is None and b is None:
                continue
            if a is None or b is None:
                out["none_mismatch"].append(f"{run}.{m}: {a} vs {b}")
                continue
            rel = abs(b - a) / abs(a) if a != 0 else abs(b - a)
            out["max_rel"][m] = max(out["max_rel"].get(m, 0.0), rel)
    out["worst"] = max(out["max_rel"].values()) if out["max_rel"] else None
    out["claims_hold"] = [c["holds"] for c in other["claims"]]
    out["claims_ref"] = [c["holds"] for c in ref["claims"]]
    return out


def figure(path: Path) -> None:
    """The first frame of the default scenario: pinhole | wide lens | undistorted back."""
    import cv2
    import numpy as np

    from vsasfm.sim.config import load
    from vsasfm.sim.scene import build_scene, intrinsics_of, lens_of
    from vsasfm.vision.render import TargetRenderer

    cfg = load(ROOT / "src/vsasfm/configs/default.toml", [LENS])
    sc = build_scene(cfg)
    Ki = intrinsics_of(cfg)
    dc, _ = lens_of(cfg)
    wMc = sc.robot.camera_pose(sc.q0)
    imgs = []
    for d in (None, dc):
        with TargetRenderer(Ki, sc.wMo, points_o=sc.points_o, distortion=d) as r:
            imgs.append(r.render(wMc))
    m1, m2 = cv2.initUndistortRectifyMap(Ki.K, dc, None, Ki.K, (Ki.width, Ki.height),
                                         cv2.CV_32FC1)
    imgs.append(cv2.remap(imgs[1], m1, m2, cv2.INTER_LINEAR))
    out = []
    for img, label in zip(imgs, ("pinhole", "k1 = -0.28 (rendered)", "undistorted (OpenCV)"),
                          strict=True):
        c = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        cv2.putText(c, label, (12, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 4,
                    cv2.LINE_AA)
        cv2.putText(c, label, (12, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2,
                    cv2.LINE_AA)
        out.append(c)
        out.append(np.full((Ki.height, 6, 3), 255, np.uint8))
    cv2.imwrite(str(path), np.hstack(out[:-1]))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--figure", type=Path, default=None, help="only write the example frame")
    ap.add_argument("--image", action="store_true", help="also image sensing on default")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--scenarios", default="default,lateral,phase2,depth_prior")
    args = ap.parse_args()
    if args.figure is not None:
        figure(args.figure)
        return 0
    res: dict = {"camera": {}, "image": {}}
    jobs = [("camera", s) for s in args.scenarios.split(",")]
    if args.image:
        jobs.append(("image", "default"))
    for mode, sc in jobs:
        t0 = time.time()
        tops = {v: paper_metrics(sc, mode, o) for v, o in VARIANTS.items()}
        res[mode][sc] = {v: compare(tops["pinhole"], tops[v])
                         for v in ("lens_corrected", "lens_uncorrected")}
        for v in ("lens_corrected", "lens_uncorrected"):
            c = res[mode][sc][v]
            print(f"{mode:6s} {sc:12s} {v:17s} worst {c['worst']:.4%} claims {c['claims_hold']}"
                  f" (pinhole {c['claims_ref']}) {json.dumps(c['max_rel'])}"
                  f" none-mismatch {c['none_mismatch']}", flush=True)
        print(f"  ({time.time() - t0:.0f} s)", file=sys.stderr)
    # record -> estimate
    from vsasfm.experiments.sequence import estimate, record
    from vsasfm.sim.config import load

    with tempfile.TemporaryDirectory() as tmp:
        for mode, dur in (("camera", 30.0), ("image", 30.0) if args.image else ("", 0)):
            if not mode:
                continue
            cfg = load(ROOT / "src/vsasfm/configs/default.toml",
                       [f"sensing.mode={mode}", f"run.duration_s={dur}", LENS])
            seq = Path(tmp) / f"seq_{mode}"
            record(cfg, seq)
            s = estimate(seq, Path(tmp) / f"est_{mode}", warn=lambda m: None)
            res[f"estimate_{mode}"] = {k: s[k] for k in (
                "frames_used", "rel_err_vs_live_max", "rel_err_vs_live_end",
                "rel_err_end_vs_truth_max", "Z_hat_end", "Z_true_end")}
            print(f"estimate {mode}: vs live max {s['rel_err_vs_live_max']:.3e}, vs truth at "
                  f"the end {s['rel_err_end_vs_truth_max']:.3%}", flush=True)
    if args.out:
        args.out.write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
