"""Joint velocity limits: the command is scaled uniformly (ViSP's saturateVelocities) and
counted, or the run ends with ``velocity_limit`` under strict limits; both engines agree."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from vsasfm.core import kernels as K
from vsasfm.robots import Afma6
from vsasfm.sim.config import ConfigError, load
from vsasfm.sim.scene import build_scene
from vsasfm.sim.simulator import engine_for, simulate

V_MAX = np.array([0.02, 0.02, 0.02, 0.05, 0.05, 0.05])


@dataclass(frozen=True, eq=False)
class LimitedAfma6(Afma6):
    """The gantry with velocity limits, homed at ``scene.home_q`` like the built-in one."""

    default_q = None  # type: ignore[assignment]


class PythonLimitedAfma6:
    """The same robot as a user's class (kinematics not compiled: the stepped engine)."""

    name = "afma6-python"
    n_dof = 6
    nq = 6

    def __init__(self, base):
        self.b = base

    def camera_pose(self, q):
        return self.b.camera_pose(q)

    def camera_jacobian(self, q):
        return self.b.camera_jacobian(q)

    def camera_jacobian_dot(self, q, qd):
        return self.b.camera_jacobian_dot(q, qd)

    def integrate(self, q, qd, dt):
        return self.b.integrate(q, qd, dt)

    def joint_limits(self):
        return self.b.joint_limits()

    def limits_violated(self, q):
        return self.b.limits_violated(q)

    def velocity_limits(self):
        return self.b.velocity_limits()


def test_velocity_scale_keeps_the_direction():
    vmax = np.array([1.0, 2.0, 0.5])
    for qd in (np.array([0.5, 1.0, 0.1]), np.array([3.0, -1.0, 0.25]),
               np.array([0.0, -8.0, 0.1])):
        f = K.velocity_scale(qd, vmax)
        out = f * qd
        assert np.all(np.abs(out) <= vmax + 1e-15)
        if np.any(np.abs(qd) > vmax):
            assert f < 1.0 and np.isclose(np.max(np.abs(out) / vmax), 1.0)
        else:
            assert f == 1.0


def _cfg(*extra):
    return load(None, ['sensing.mode="camera"', "run.duration_s=4.0", *extra], profile="paper")


def test_saturated_run_respects_the_limits_on_both_engines():
    cfg = _cfg()
    robot = LimitedAfma6(v_max=V_MAX)
    scene = build_scene(cfg, robot=robot)
    assert engine_for(cfg, scene) == "fused"
    a = simulate(cfg, scene=scene)
    user = build_scene(cfg, robot=PythonLimitedAfma6(robot))
    assert engine_for(cfg, user) == "fused"
    b = simulate(cfg, scene=user)
    assert a.summary["end_reason"] == "completed"
    assert a.summary["velocity_saturations"] > 0
    assert a.summary["velocity_scale_min"] < 1.0
    qd = np.stack([a.trace[f"qd{j}"] for j in range(6)], axis=1)
    assert np.all(np.abs(qd) <= V_MAX * (1 + 1e-12))
    # The engines agree to ~1e-15 until the command first reaches a limit; riding the
    # limits (the scale is a max over joints: continuous, not smooth) amplifies that
    # roundoff (measured: 4e-8 after 0.3 s, 1e-6 at 4 s), so the saturated part is
    # compared on its outcome.
    k0 = int(np.argmax(a.trace["vel_scale"] < 1.0))
    assert k0 > 100
    for c in a.trace:
        np.testing.assert_allclose(b.trace[c][:k0], a.trace[c][:k0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.trace["nu"], a.trace["nu"], rtol=1e-4)
    assert abs(a.summary["velocity_saturations"] - b.summary["velocity_saturations"]) \
        <= 0.02 * a.summary["velocity_saturations"]


def test_strict_limits_end_the_run_on_both_engines():
    cfg = _cfg('robot.velocity_limits="strict"')
    robot = LimitedAfma6(v_max=V_MAX)
    a = simulate(cfg, scene=build_scene(cfg, robot=robot))
    b = simulate(cfg, scene=build_scene(cfg, robot=PythonLimitedAfma6(robot)))
    for r in (a, b):
        assert r.summary["end_reason"] == "velocity_limit"
        assert "velocity limit" in r.summary["end_detail"]
        assert np.all(r.trace["vel_scale"] == 1.0)  # nothing scaled was ever applied
    assert a.summary["n_ticks"] == b.summary["n_ticks"]


def test_no_limits_no_scaling():
    r = simulate(_cfg("run.duration_s=1.0"))
    assert np.all(r.trace["vel_scale"] == 1.0)
    assert r.summary["velocity_saturations"] == 0


def test_bad_limits():
    with pytest.raises(ValueError, match="v_max"):
        Afma6(v_max=[0.1, 0.1, 0.1, 0.1, 0.1, 0.0])
    with pytest.raises(ConfigError, match="robot.velocity_limits"):
        load(None, ['robot.velocity_limits="loose"'], profile="paper")
