"""Measurement error of the sphere's ellipse and the cylinder's limb lines on rendered frames.

Renders the shipped ``sphere`` and ``cylinder`` scenarios (MuJoCo, 640 x 480) from
``n`` camera poses along the geodesic from the initial to the desired pose, each moved by a
seeded random offset (2 cm, 3 deg), measures the ellipse by image moments and the limbs by
edge-fitted lines (:mod:`vsasfm.vision.primitives`) and prints the median and max errors
against the exact projections (px and rad). Usage: ``python examples/primitive_image_errors.py
[n]``.
"""

from __future__ import annotations

import sys

import numpy as np

from vsasfm.cli import SCENARIO_DIR
from vsasfm.features import cylinder as FC
from vsasfm.features import sphere as FS
from vsasfm.geometry import pose_from_tu, se3_exp, se3_log
from vsasfm.sim.config import load, typed
from vsasfm.sim.engines.primitive import build_primitive_scene
from vsasfm.sim.scene import intrinsics_of
from vsasfm.vision.primitives import PrimitiveRenderer, line_errors, measure_ellipse, measure_limbs


def poses(sc, n, rng):
    d = se3_log(np.linalg.inv(sc.wMc0) @ sc.wMc_star)
    for k in range(n):
        M = sc.wMc0 @ se3_exp(d * k / max(n - 1, 1))
        yield M @ pose_from_tu(rng.normal(scale=0.02, size=3),
                               np.radians(rng.normal(scale=3.0, size=3)))


def semi_axes_px(e, K):
    """The ellipse's semi-axes (px) from its normalized centred moments."""
    N = np.array([[e[2] * K.px ** 2, e[3] * K.px * K.py], [e[3] * K.px * K.py, e[4] * K.py ** 2]])
    return 2.0 * np.sqrt(np.linalg.eigvalsh(N))


def main(n: int = 40) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for name in ("sphere", "cylinder"):
        cfg = typed(load(SCENARIO_DIR / f"primitive_{name}.toml"))
        sc = build_primitive_scene(cfg)
        K = intrinsics_of(cfg)
        rng = np.random.default_rng(0)
        errs: dict[str, list[float]] = {}
        with PrimitiveRenderer(K, sc.wMo, name, cfg.scene.radius_m,
                               cfg.scene.axis_length_m) as rd:
            for M in poses(sc, n, rng):
                seen = sc.features(M)
                if seen is None:
                    continue
                s = seen[0][0]
                if name == "sphere":
                    m = measure_ellipse(rd.render(M), K)
                    if m is None:
                        continue
                    ex = FS.ellipse(s)
                    errs.setdefault("centre_px", []).append(
                        float(np.hypot((m[0] - ex[0]) * K.px, (m[1] - ex[1]) * K.py)))
                    errs.setdefault("semi_axes_px", []).append(
                        float(np.abs(semi_axes_px(m, K) - semi_axes_px(ex, K)).max()))
                    sm = FS.features_from_ellipse(*m)
                    errs.setdefault("s_direction_rad", []).append(float(np.arccos(np.clip(
                        sm @ s / np.linalg.norm(sm) / np.linalg.norm(s), -1, 1))))
                    errs.setdefault("s_norm_rel", []).append(
                        float(abs(np.linalg.norm(sm) / np.linalg.norm(s) - 1.0)))
                else:
                    exact = FC.limb_lines(s)
                    pred = exact + rng.normal(scale=[0.003, 0.003, 0.003, 0.003])
                    m = measure_limbs(rd.render(M), K, pred)
                    if m is None:
                        continue
                    for j in (0, 2):
                        a, o = line_errors(m[j:j + 2], exact[j:j + 2], K)
                        errs.setdefault("line_angle_rad", []).append(a)
                        errs.setdefault("line_offset_px", []).append(o)
        out[name] = {"frames": float(len(next(iter(errs.values()), [])))}
        for k, v in errs.items():
            out[name][f"{k}_median"] = float(np.median(v))
            out[name][f"{k}_max"] = float(np.max(v))
    return out


if __name__ == "__main__":
    res = main(int(sys.argv[1]) if len(sys.argv) > 1 else 40)
    for name, d in res.items():
        print(name, ", ".join(f"{k} = {v:.4g}" for k, v in d.items()))
