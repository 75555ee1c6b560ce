"""``vsasfm node`` in real time: image -> command latency, 1 kHz tick lateness, command rate.

The node runs in this process (so that its probes see every tick and every frame; its
camera process is a child, as in ``vsasfm node``) against a ``vsasfm sim-node`` process
(rendered 640x480 images at 30 fps, joint states at 125 Hz) on a DDS domain of its own,
loopback only. Measured over ``--seconds`` (default 30) of servoing:

- image -> command: from the image's arrival in the node (the instant the camera process's
  DDS wait set woke with the sample, before it was taken and deserialized) to the first
  command published that used its features: (a) the end of the loop tick that used them
  (take + decode + track + hand-over over the pipe + the tick; the tick thread wakes for
  the features and ticks at once, or, for features that arrive within 0.3 ms of the next
  1 kHz deadline, at that deadline) and (b) the write of that command (the tick that
  first uses a frame publishes the next command slot at once; every slot of the 100 Hz
  schedule still carries one command);
- the tick lateness: how late each 1 kHz tick of the clock started after its absolute
  deadline (the ticks run at once for a frame, between two of them, have no deadline;
  they are counted as ``frame_ticks``);
- the command rate held: commands published per second of wall time;
- the machine-noise baseline, measured at the same time: a bare loop in a process of its
  own sleeping to the same 1 kHz deadlines by the same scheme as the node's tick (sleep to
  just before, then spin: :func:`vsasfm.ros2.clock.sleep_until`), doing nothing else, so
  that the node's lateness can be told apart from the machine's.

Bars (docs): latency p99 <= 5 ms, 100 Hz within 1 %, no tick later than 2 ms on a quiet
machine. The load average (``os.getloadavg``, as ``uptime`` prints it) is printed before and
after: the machine this was written on is shared, and the scheduler's noise shows in the
baseline.

    PYTHONPATH=src python3 benchmarks/bench_node.py [--seconds 30] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import random
import signal
import subprocess
import sys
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


def _baseline_run(t_start: float, seconds: float, hz: int, rt_priority: int, conn) -> None:
    sys.path.insert(0, str(SRC))
    from vsasfm.ros2.clock import fine_timer, realtime, sleep_until  # standard library

    fine_timer()
    realtime(rt_priority)

    late: list[float] = []
    dt = 1.0 / hz
    # started late (a loaded machine): from the next deadline, not a burst of missed ones
    k = max(0, int((time.monotonic() - t_start) / dt) + 1)
    while True:
        d = t_start + k * dt
        now = sleep_until(d)
        late.append(now - d)
        k += 1
        if now - t_start > seconds:
            break
    conn.send(late)
    conn.close()


def start_baseline(t_start: float, seconds: float, hz: int = 1000, rt_priority: int = 0):
    """The machine-noise baseline (see the module docstring) in a process of its own, from
    ``t_start`` (``time.monotonic()``) for ``seconds``; ``.result()`` gives its lateness."""
    ctx = mp.get_context("spawn")
    rd, wr = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_baseline_run, args=(t_start, seconds, hz, rt_priority, wr),
                    daemon=True)
    p.start()

    class _B:
        def result(self) -> list[float]:
            out = rd.recv() if rd.poll(seconds + 60) else []
            p.join(timeout=5)
            return out

    return _B()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a configuration override for the node and the sim-node")
    ap.add_argument("--rt-priority", type=int, default=20, help="node.rt_priority (and "
                    "the baseline's): SCHED_FIFO priority of the tick thread, 0 = normal; "
                    "default: the node's default")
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
    if a.rt_priority is not None:
        sets.append(f"node.rt_priority={a.rt_priority}")
    sets += a.set
    cfg = load(None, sets)
    a.rt_priority = int(cfg["node"]["rt_priority"])
    lat_t: list[float] = []
    lat_c: list[float] = []
    lat_p: list[float] = []
    late: list[float] = []
    rec = {"on": False}

    def on_latency(recv: float, sent: float, computed: float, published: float) -> None:
        if rec["on"]:
            lat_t.append(sent - recv)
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
        # the baseline runs over the same window as the node's measurement
        t0 = time.monotonic() + 2.0
        base_proc = start_baseline(t0, a.seconds, rt_priority=a.rt_priority)
        time.sleep(max(0.0, t0 - time.monotonic()))
        load0 = os.getloadavg()
        c0, f0 = node.stats.commands, node.stats.frames
        b0, k0, p0 = node.stats.busy_s, node.stats.ticks, node.stats.pulled
        x0 = node.stats.frame_ticks
        rec["on"] = True
        time.sleep(a.seconds)
        rec["on"] = False
        el = time.monotonic() - t0
        load1 = os.getloadavg()
        n_cmd, n_frames = node.stats.commands - c0, node.stats.frames - f0
        n_pulled = node.stats.pulled - p0
        n_xticks = node.stats.frame_ticks - x0
        base_late = base_proc.result()
        cost_us = (node.stats.busy_s - b0) / max(1, node.stats.ticks - k0) * 1e6
        stopped = node.fault
    finally:
        node.stop()
        sim.send_signal(signal.SIGINT)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            sim.kill()
    ticks = _pct(late)
    base = _pct(base_late)
    res = {
        "seconds": el, "frames": n_frames, "fps": n_frames / el,
        "latency_to_features_sent": _pct(lat_t),
        "latency_to_command_computed": _pct(lat_c),
        "latency_to_command_published": _pct(lat_p),
        "tick_lateness": ticks, "ticks_over_2ms": int(np.count_nonzero(np.asarray(late) > 2e-3)),
        "ticks_per_s": len(late) / el, "tick_cost_mean_us": cost_us,
        "command_rate_hz": n_cmd / el,
        "command_rate_error": abs(n_cmd / el - cfg["node"]["command_hz"])
        / cfg["node"]["command_hz"],
        "commands_on_frame": n_pulled, "frame_ticks": n_xticks,
        "baseline_tick_lateness": base,
        "baseline_ticks_over_2ms": int(np.count_nonzero(np.asarray(base_late) > 2e-3)),
        "rt_priority": a.rt_priority,
        "loadavg_before": load0, "loadavg_after": load1, "cpus": os.cpu_count(),
        "stopped": stopped,
    }
    lc, lp, b = res["latency_to_command_computed"], res["latency_to_command_published"], base
    print(f"load average (1 min) {load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} cores "
          "(a shared machine); tick thread "
          + (f"SCHED_FIFO {a.rt_priority}" if a.rt_priority else "at normal priority"))
    print(f"frames {n_frames} in {el:.1f} s ({res['fps']:.1f} fps); the node stayed "
          f"{'up, servoing' if stopped is None else 'up, stopped: ' + stopped}")
    lt = res["latency_to_features_sent"]
    print(f"image -> features sent    : p50 {lt['p50_ms']:.2f}  p99 {lt['p99_ms']:.2f}  "
          f"max {lt['max_ms']:.2f} ms   (the camera process: take, decode, track)")
    print(f"image -> command computed : p50 {lc['p50_ms']:.2f}  p99 {lc['p99_ms']:.2f}  "
          f"max {lc['max_ms']:.2f} ms")
    print(f"image -> command published: p50 {lp['p50_ms']:.2f}  p99 {lp['p99_ms']:.2f}  "
          f"max {lp['max_ms']:.2f} ms   (bar p99 <= 5 ms; {lp['n']} frames, {n_pulled} "
          "commands sent early by the tick that first used a frame)")
    print(f"1 kHz tick lateness       : p50 {ticks['p50_ms']:.3f}  p99 {ticks['p99_ms']:.3f}  "
          f"max {ticks['max_ms']:.3f} ms, {res['ticks_over_2ms']} ticks > 2 ms of "
          f"{ticks['n']} ({res['ticks_per_s']:.1f} ticks/s, {cost_us:.0f} us of work per tick; "
          f"{n_xticks} more ticks run at once for a frame)")
    print(f"  baseline (bare process) : p50 {b['p50_ms']:.3f}  p99 {b['p99_ms']:.3f}  "
          f"max {b['max_ms']:.3f} ms, {res['baseline_ticks_over_2ms']} ticks > 2 ms of "
          f"{b['n']}")
    print(f"command rate              : {res['command_rate_hz']:.2f} Hz "
          f"({res['command_rate_error']:.2%} off {cfg['node']['command_hz']} Hz; bar 1 %)")
    if a.json is not None:
        a.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
