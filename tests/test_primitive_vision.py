"""Rendered spheres and cylinders: the ellipse measured by moments and the limbs by edges
against their exact projections (the median and max over the frames are in
``docs/features.md``, measured by ``examples/primitive_image_errors.py``)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from vsasfm.cli import SCENARIO_DIR
from vsasfm.features import cylinder as FC
from vsasfm.features import sphere as FS
from vsasfm.geometry import pose_from_tu
from vsasfm.sim.config import load, typed
from vsasfm.sim.engines.primitive import build_primitive_scene
from vsasfm.sim.scene import intrinsics_of
from vsasfm.sim.simulator import simulate

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None or importlib.util.find_spec("cv2") is None,
    reason="vision extra (mujoco, opencv-python-headless) not installed",
)


@pytest.fixture(scope="module", autouse=True)
def _need_backend() -> None:
    from vsasfm.vision.backend import choose_backend

    try:
        choose_backend()
    except Exception:
        pytest.skip("no offscreen OpenGL backend (see src/vsasfm/vision/README_backend.txt)")


def _setup(name):
    cfg = typed(load(SCENARIO_DIR / f"primitive_{name}.toml"))
    return cfg, build_primitive_scene(cfg), intrinsics_of(cfg)


POSES = [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.03, -0.02, -0.1), (4.0, -3.0, 30.0)),
         ((-0.05, 0.04, -0.15), (-6.0, 5.0, 100.0))]


def test_sphere_ellipse_by_moments():
    from vsasfm.vision.primitives import PrimitiveRenderer, measure_ellipse

    cfg, sc, K = _setup("sphere")
    with PrimitiveRenderer(K, sc.wMo, "sphere", cfg.scene.radius_m) as rd:
        for t, r in POSES:
            M = sc.wMc_star @ pose_from_tu(t, np.radians(r))
            s = sc.features(M)[0][0]
            m = measure_ellipse(rd.render(M), K)
            ex = FS.ellipse(s)
            assert np.hypot((m[0] - ex[0]) * K.px, (m[1] - ex[1]) * K.py) < 0.1  # px
            sm = FS.features_from_ellipse(*m)
            assert abs(np.linalg.norm(sm) / np.linalg.norm(s) - 1.0) < 0.004
            assert np.arccos(min(1.0, sm @ s / np.linalg.norm(sm) / np.linalg.norm(s))) < 3e-4


def test_cylinder_limbs_by_edges():
    from vsasfm.vision.primitives import PrimitiveRenderer, line_errors, measure_limbs

    cfg, sc, K = _setup("cylinder")
    rng = np.random.default_rng(0)
    with PrimitiveRenderer(K, sc.wMo, "cylinder", cfg.scene.radius_m,
                           cfg.scene.axis_length_m) as rd:
        for t, r in POSES:
            M = sc.wMc_star @ pose_from_tu(t, np.radians(r))
            s = sc.features(M)[0][0]
            exact = FC.limb_lines(s)
            m = measure_limbs(rd.render(M), K, exact + rng.normal(scale=0.003, size=4))
            for j in (0, 2):
                ang, off = line_errors(m[j:j + 2], exact[j:j + 2], K)
                assert ang < 2e-3 and off < 0.3
            np.testing.assert_allclose(FC.features_from_lines(m, s), s, atol=0.02 * np.abs(
                s).max())


@pytest.mark.slow
def test_sphere_image_sensing_in_the_loop():
    """Rendered and measured at 30 fps in the loop: the estimate converges towards 1/R."""
    cfg = load(SCENARIO_DIR / "primitive_sphere.toml",
               ['sensing.mode="image"', "run.duration_s=2.0"])
    r = simulate(cfg)
    assert r.summary["end_reason"] == "completed"
    assert r.trace["z_norm"][-1] < 0.3 * r.trace["z_norm"][0]
