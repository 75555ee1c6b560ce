"""Drop vsasfm's estimator + controller into your own 1 kHz robot loop.

Here the "robot" is the Afma6 kinematic model integrated by hand and the "camera" a 30 fps
projection of the 4 target points; replace both by your drivers. A RunLogger records the
run in the simulator's trace format (``vsasfm plot OUT_DIR`` draws it). Run:

    python examples/own_loop.py [OUT_DIR]
"""

from __future__ import annotations

import sys

import numpy as np

from vsasfm import RunLogger
from vsasfm.loop import ServoLoop
from vsasfm.sim.config import load
from vsasfm.sim.scene import build_scene


def main(duration_s: float = 20.0, out_dir: str | None = None) -> float:
    scene = build_scene(load())  # target, desired features s*, start configuration q0
    robot = scene.robot  # Afma6
    # the robust profile (the default): the estimation-aware switch, the joint-limit
    # avoidance and hard limits (law (9) under the robot's limits); profile="paper" and
    # SecondOrderController(Gains(), "three_phase") give [P]'s strategy as printed
    loop = ServoLoop(robot, scene.s_star, z_hat0=0.2, command_period=0.01)
    log = RunLogger(loop, every=10, metadata={"example": "own_loop"})  # 100 Hz rows
    q = scene.q0.copy()
    q_dot = np.zeros(6)  # what the robot currently executes (held 10 ms)
    s0, _, _ = scene.features(robot.camera_pose(q))
    loop.reset(0.0, s0, q)
    for k in range(int(duration_s * 1000) + 1):  # every 1 ms
        t = k / 1000.0
        new_frame = (k * 30) % 1000 < 30  # a 30 fps camera
        s = scene.features(robot.camera_pose(q))[0] if new_frame else None
        out = loop.tick(t, s, q, q_dot)
        if k % 10 == 0:  # the robot accepts velocity commands at 100 Hz
            q_dot = out.q_dot_cmd
        log.record(q, s, q_dot_sent=q_dot)  # buffered: no file I/O in the loop
        q = robot.integrate(q, q_dot, 1e-3)  # your robot moves
    nu = out.diagnostics.nu
    print(f"t={t:.1f}s phase={int(out.phase)} nu={nu:.4f} Z_hat={np.round(1 / out.chi_hat, 3)}")
    if out_dir is not None:
        print(f"logged {len(log)} rows -> {log.save(out_dir)}/  (vsasfm plot {out_dir})")
    return nu


if __name__ == "__main__":
    main(out_dir=sys.argv[1] if len(sys.argv) > 1 else None)
