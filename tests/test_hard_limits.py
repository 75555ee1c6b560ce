"""Hard joint limits in every loop: law (9) under the joint limits (the QP of
``control.limits = "qp"``, compiled) in :class:`vsasfm.loop.ServoLoop`, hence in the
stepped engine, against the fused loop bit for bit on a run that reaches a bound."""

from __future__ import annotations

import numpy as np
import pytest

from vsasfm.control import SecondOrderController
from vsasfm.loop import ServoLoop
from vsasfm.robots import Afma6, FreeCamera
from vsasfm.sim.config import load
from vsasfm.sim.simulator import simulate

#: the gantry's vertical joint lowered to -0.1 m (range [-0.50, 0.46]): the retreat of the
#: camera along its optical axis that (10) makes from the default start (rotated 110 deg
#: about it) then runs into the joint's lower limit, which the QP holds
LOW_HOME = ['scene.home_q=[0.0, -0.1, -0.1, 0.0, 0.15, 0.0]', 'control.limits="qp"']


@pytest.mark.slow
@pytest.mark.parametrize("case", ["case0", "case1"])
def test_servo_loop_qp_matches_the_fused_loop_bit_for_bit(case: str) -> None:
    over = [*LOW_HOME, f'run.case="{case}"', "run.duration_s=5.0", 'sensing.mode="camera"']
    fused = simulate(load(None, over, profile="paper"))
    stepped = simulate(load(None, [*over, 'run.engine="reference"'], profile="paper"))
    assert fused.extras["engine"] == "fast" and stepped.extras["engine"] == "stepped"
    assert fused.extras["qp_active_ticks"] > 100  # a bound was active for a while
    assert stepped.extras["qp_active_ticks"] == fused.extras["qp_active_ticks"]
    assert fused.summary["end_reason"] == stepped.summary["end_reason"] == "completed"
    for k, a in fused.trace.items():
        np.testing.assert_array_equal(np.asarray(a), np.asarray(stepped.trace[k]), err_msg=k)
    # without the QP the same run ends at the joint limit
    off = simulate(load(None, [*over, 'control.limits="none"'], profile="paper"))
    assert off.summary["end_reason"] == "joint_limit"


def test_servo_loop_profiles_set_the_hard_limits() -> None:
    s_star = np.array([[-0.25, -0.25], [0.25, -0.25], [0.25, 0.25], [-0.25, 0.25]])
    rob = ServoLoop(Afma6(), s_star)
    assert rob.profile == "robust" and rob.hard_limits
    assert rob.controller.switch.enabled
    pap = ServoLoop(Afma6(), s_star, profile="paper")
    assert not pap.hard_limits and not pap.controller.switch.enabled
    # the free camera has no joint limits: nothing to hold
    assert not ServoLoop(FreeCamera(), s_star).hard_limits
    # an explicit choice wins over the profile
    assert ServoLoop(Afma6(), s_star, SecondOrderController(), hard_limits=False).hard_limits \
        is False
    with pytest.raises(ValueError, match="profile"):
        ServoLoop(Afma6(), s_star, profile="fast")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="limit_margin"):
        ServoLoop(Afma6(), s_star, limit_margin=0.7)
