"""Cost of :meth:`vsasfm.RunLogger.record` per tick, against the tick it logs; prints JSON.

    python3 benchmarks/bench_logger.py [--ticks 5000] [--repeats 5]

The loop of ``examples/own_loop.py`` (case 1 on the gantry, 30 fps features, 100 Hz
commands); each tick times ``ServoLoop.tick(..., reuse=True)`` and then ``record`` (without
ground truth, then with ground truth and the world pose). Medians per repeat, the median over
repeats, and the ratio record / tick measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "src"))

from vsasfm import RunLogger, ServoLoop  # noqa: E402
from vsasfm.control import Gains, SecondOrderController  # noqa: E402
from vsasfm.sim.config import load  # noqa: E402
from vsasfm.sim.scene import build_scene  # noqa: E402


def one(ticks: int, truth: bool) -> tuple[float, float]:
    scene = build_scene(load())
    robot = scene.robot
    loop = ServoLoop(robot, scene.s_star, SecondOrderController(Gains(), "three_phase"))
    log = RunLogger(loop, every=1, ground_truth=truth, world_pose=truth, capacity=ticks + 2)
    q, qd = scene.q0.copy(), np.zeros(6)
    t_tick, t_rec = [], []
    for k in range(ticks):
        wMc = robot.camera_pose(q)
        s, chi, _ = scene.features(wMc)
        sm = s if (k * 30) % 1000 < 30 else None
        t0 = time.perf_counter()
        out = loop.tick(k * 1e-3, sm, q, qd, reuse=True)
        t1 = time.perf_counter()
        log.record(q, sm, s_true=s, chi_true=chi, wMc=wMc, q_dot_sent=qd)
        t2 = time.perf_counter()
        t_tick.append(t1 - t0)
        t_rec.append(t2 - t1)
        if k % 10 == 0:
            qd = out.q_dot_cmd.copy()
        q = robot.integrate(q, qd, 1e-3)
    return 1e6 * float(np.median(t_tick)), 1e6 * float(np.median(t_rec))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ticks", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    one(200, True)  # warm-up: load the compiled kernels
    out: dict = {"ticks": a.ticks, "repeats": a.repeats}
    for truth in (False, True):
        r = [one(a.ticks, truth) for _ in range(a.repeats)]
        tick = float(np.median([x[0] for x in r]))
        rec = float(np.median([x[1] for x in r]))
        key = "truth" if truth else "no_truth"
        out[f"tick_us_{key}"] = tick
        out[f"record_us_{key}"] = rec
        out[f"record_over_tick_{key}"] = rec / tick
    out["loadavg_1min"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
