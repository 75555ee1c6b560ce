"""``vsasfm node`` in real time: image -> command latency, 1 kHz tick jitter, command rate.

The node runs in this process (so that its probes see every tick and every frame) against a
``vsasfm sim-node`` process (rendered 640x480 images at 30 fps, joint states at 250 Hz) on a
DDS domain of its own, loopback only. Measured over ``--seconds`` (default 30) of servoing:

- image -> command: from the image's arrival in the node (the sample taken from DDS) to
  (a) the end of the loop tick that used it (its command computed: decode + track + tick) and
  (b) the publication of that command, which waits for the next slot of the
  ``node.command_hz`` schedule (up to 10 ms at 100 Hz by design);
- the tick lateness: how late each 1 kHz tick started after its deadline (p50/p99/max);
- the command rate held: commands published per second of wall time;
- the machine-noise baseline, measured in the same run: a bare Python thread sleeping to the
  same 1 kHz deadlines for the same duration, alone (nothing else in this process), so that
  the node's jitter can be told apart from the machine's.

Bars (docs): latency p99 <= 5 ms, 100 Hz within 1 %, no tick later than 2 ms on a quiet
machine. The load average is printed with the results: the machine this was written on is
shared (7 concurrent sessions), and the scheduler's noise shows in the baseline.

    PYTHONPATH=src python3 benchmarks/bench_node.py [--seconds 30] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

SRC = Path(__file__).resolve().parents[1] / "src"


def _pct(a: list[float]) -> dict[str, float]:
    x = np.asarray(a) * 1e3
    if x.size == 0:
        return {"n": 0}
    return {"n": int(x.size), "p50_ms": float(np.percentile(x, 50)),
            "p99_ms": float(np.percentile(x, 99)), "max_ms": float(x.max())}


def baseline(seconds: float, hz: int = 1000) -> dict[str, float]:
    """Lateness of a bare thread sleeping to ``hz`` deadlines (the machine's noise)."""
    late: list[float] = []

    def run() -> None:
        dt = 1.0 / hz
        t0 = time.monotonic()
        k = 0
        while True:
            d = t0 + k * dt
            now = time.monotonic()
            if now < d:
                time.sleep(d - now)
                now = time.monotonic()
            late.append(now - d)
            k += 1
            if now - t0 > seconds:
                return

    th = threading.Thread(target=run)
    th.start()
    th.join()
    return _pct(late)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    sys.path.insert(0, str(SRC))
    from vsasfm.ros2.dds import LOOPBACK_URI

    os.environ["CYCLONEDDS_URI"] = LOOPBACK_URI
    from vsasfm.ros2.node import ServoNode
    from vsasfm.sim.config import load

    domain = random.Random(time.time_ns()).randrange(20, 230)
    # timeouts of 1 s: a stall of the shared machine must not stop the node mid-measurement
    sets = [f"node.domain_id={domain}", 'sensing.mode="image"', "run.duration_s=1000",
            "node.image_timeout_s=1.0", "node.joint_timeout_s=1.0"]
    cfg = load(None, sets)
    load0 = os.getloadavg()
    base = baseline(a.seconds)
    lat_c: list[float] = []
    lat_p: list[float] = []
    late: list[float] = []
    rec = {"on": False}

    def on_latency(recv: float, computed: float, published: float) -> None:
        if rec["on"]:
            lat_c.append(computed - recv)
            lat_p.append(published - recv)

    def on_tick(x: float) -> None:
        if rec["on"]:
            late.append(x)

    node = ServoNode(cfg, latency_probe=on_latency, tick_probe=on_tick,
                     log=lambda m: print(f"node: {m}", file=sys.stderr))
    env = dict(os.environ, PYTHONPATH=str(SRC), MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    args = [sys.executable, "-m", "vsasfm.cli", "sim-node", "--scenario", "default"]
    for s in sets:
        args += ["--set", s]
    sim = subprocess.Popen(args, env=env, stderr=subprocess.DEVNULL)
    node.start()
    try:
        t_end = time.time() + 300
        while node.state_text()[0] != 0 and time.time() < t_end:
            time.sleep(0.1)
        if node.state_text()[0] != 0:
            print(f"the node did not start servoing: {node.state_text()[1]}", file=sys.stderr)
            return 1
        time.sleep(0.5)
        c0, f0 = node.stats.commands, node.stats.frames
        b0, k0 = node.stats.busy_s, node.stats.ticks
        t0 = time.monotonic()
        rec["on"] = True
        time.sleep(a.seconds)
        rec["on"] = False
        el = time.monotonic() - t0
        n_cmd, n_frames = node.stats.commands - c0, node.stats.frames - f0
        cost_us = (node.stats.busy_s - b0) / max(1, node.stats.ticks - k0) * 1e6
        stopped = node.fault
    finally:
        node.stop()
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
    load1 = os.getloadavg()
    ticks = _pct(late)
    res = {
        "seconds": el, "frames": n_frames, "fps": n_frames / el,
        "latency_to_command_computed": _pct(lat_c),
        "latency_to_command_published": _pct(lat_p),
        "tick_lateness": ticks, "ticks_over_2ms": int(np.count_nonzero(np.asarray(late) > 2e-3)),
        "ticks_per_s": len(late) / el, "tick_cost_mean_us": cost_us,
        "command_rate_hz": n_cmd / el,
        "command_rate_error": abs(n_cmd / el - cfg["node"]["command_hz"])
        / cfg["node"]["command_hz"],
        "baseline_tick_lateness": base,
        "loadavg_before": load0, "loadavg_after": load1, "cpus": os.cpu_count(),
        "stopped": stopped,
    }
    lc, lp, b = res["latency_to_command_computed"], res["latency_to_command_published"], base
    print(f"load average {load0[0]:.1f} -> {load1[0]:.1f} on {os.cpu_count()} cores "
          "(a shared machine)")
    print(f"frames {n_frames} in {el:.1f} s ({res['fps']:.1f} fps); the node stayed "
          f"{'up, servoing' if stopped is None else 'up, stopped: ' + stopped}")
    print(f"image -> command computed : p50 {lc['p50_ms']:.2f}  p99 {lc['p99_ms']:.2f}  "
          f"max {lc['max_ms']:.2f} ms   (bar p99 <= 5 ms)")
    print(f"image -> command published: p50 {lp['p50_ms']:.2f}  p99 {lp['p99_ms']:.2f}  "
          f"max {lp['max_ms']:.2f} ms   (includes the wait for the 100 Hz slot)")
    print(f"1 kHz tick lateness       : p50 {ticks['p50_ms']:.3f}  p99 {ticks['p99_ms']:.3f}  "
          f"max {ticks['max_ms']:.3f} ms, {res['ticks_over_2ms']} ticks > 2 ms of "
          f"{ticks['n']} ({res['ticks_per_s']:.1f} ticks/s, {cost_us:.0f} us of work per tick)")
    print(f"  baseline (bare thread)  : p50 {b['p50_ms']:.3f}  p99 {b['p99_ms']:.3f}  "
          f"max {b['max_ms']:.3f} ms")
    print(f"command rate              : {res['command_rate_hz']:.2f} Hz "
          f"({res['command_rate_error']:.2%} off {cfg['node']['command_hz']} Hz; bar 1 %)")
    if a.json is not None:
        a.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
