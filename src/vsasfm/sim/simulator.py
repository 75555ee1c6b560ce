"""The dispatcher: :func:`simulate` runs one resolved configuration on the right engine.

Engines (:mod:`vsasfm.sim.engines`), all built on the same compiled step
(:func:`vsasfm.core.kernels.loop_tick_core`):

- ``fused`` (:mod:`~vsasfm.sim.engines.fused`): the whole multi-rate run in one compiled loop,
  for the kinematic plant and ideal or camera sensing; a robot whose kinematics are not
  compiled (a URDF arm, a user's class with ``nq == n_dof``) is called once per tick for
  its pose, ``J_C`` and ``J_C_dot`` and the rest of the tick stays compiled;
- ``fused_image`` (:mod:`~vsasfm.sim.engines.fused_image`): the fused loop between frames and
  rendered, tracked images at the frames (image sensing, kinematic plant);
- ``stepped`` (:mod:`~vsasfm.sim.engines.stepped`): the same schedule tick by tick in Python
  around :class:`vsasfm.loop.ServoLoop`; everything else (the MuJoCo plant, a user's robot
  class), and every run with ``run.engine = "reference"``.

``run.engine = "fast"`` (the default) picks the fastest engine that covers the configuration.
The two kinds of engines give the same traces (``tests/test_core.py``).

Schedule (integer ticks ``k``, ``t = k / control_hz``; no float clock accumulates), faults and
end reasons: see :mod:`vsasfm.sim.engines.stepped` and :mod:`vsasfm.sim.types`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..errors import FeatureLost, SensingError
from .config import CfgLike, load, typed
from .engines.primitive import build_primitive_scene, is_primitive, simulate_primitive
from .engines.setup import (
    intrinsics_of,
    make_controller,
    make_gains,
    make_loop,
    make_plant,
    make_sensor,
)
from .engines.stepped import simulate_stepped
from .scene import Scene, build_scene
from .types import CASE_SPECS, Z_MIN, CaseSpec, RunResult, trace_columns


def engine_for(cfg: CfgLike, scene: Scene) -> str:
    """``"fused"``, ``"fused_image"`` or ``"stepped"``: the engine :func:`simulate` uses."""
    cfg = typed(cfg)
    from ..core import kernels as K
    from ..core.pack import robot_kind

    if cfg.run.engine != "fast" or cfg.robot.plant != "kinematic":
        return "stepped"
    given = robot_kind(scene.robot) == K.ROBOT_GIVEN
    if given and int(scene.robot.nq) != int(scene.robot.n_dof):
        return "stepped"  # its own integration (not q + q_dot dt): the Python plant
    if cfg.sensing.mode in ("ideal", "camera"):
        return "fused"
    return "stepped" if given else "fused_image"


def simulate(
    cfg: CfgLike | None = None,
    name: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    scene: Scene | None = None,
    video_path: Any = None,
    frame_hook: Callable[[int, int, Any], None] | None = None,
) -> RunResult:
    """Run one closed-loop simulation of a resolved configuration (see module docstring).

    ``scene`` may carry a user's own robot (``build_scene(cfg, robot=...)``).
    ``frame_hook(frame, capture_tick, image)``: called with every rendered image (image
    sensing; :func:`vsasfm.experiments.sequence.record` writes them).
    """
    cfg = typed(load() if cfg is None else cfg)
    if is_primitive(cfg):  # a sphere, a cylinder, spherical points: their own engine
        return simulate_primitive(cfg, name=name, progress=progress, scene=scene)  # type: ignore[arg-type]
    scene = build_scene(cfg) if scene is None else scene
    engine = engine_for(cfg, scene)
    if engine == "fused":
        from .engines.fused import simulate_fast

        res = simulate_fast(cfg, name=name, progress=progress, scene=scene)
    elif engine == "fused_image":
        from .engines.fused_image import simulate_image_fast

        res = simulate_image_fast(cfg, name=name, progress=progress, scene=scene,
                                  video_path=video_path, frame_hook=frame_hook)
    else:
        res = simulate_stepped(cfg, name=name, progress=progress, scene=scene,
                               video_path=video_path, frame_hook=frame_hook)
    report = getattr(scene.robot, "joint_report", None)  # a URDF arm: active/locked joints
    if callable(report):
        res.summary.update(report())
    return res


def build_target_scene(cfg: CfgLike) -> Any:
    """The scene of a configuration: :func:`vsasfm.sim.scene.build_scene` for the point
    targets, :func:`vsasfm.sim.engines.primitive.build_primitive_scene` for the others."""
    return build_primitive_scene(cfg) if is_primitive(cfg) else build_scene(cfg)


__all__ = ["CASE_SPECS", "Z_MIN", "CaseSpec", "FeatureLost", "RunResult", "SensingError",
           "build_target_scene", "engine_for", "intrinsics_of", "make_controller", "make_gains",
           "make_loop", "make_plant", "make_sensor", "simulate", "trace_columns"]
