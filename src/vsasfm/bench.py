"""``vsasfm bench``: time the hot path (medians after warm-up) against the NumPy reference.

Measured quantities (all medians over ``repeat`` repetitions, after a warm-up that also
loads or compiles the numba kernels):

- ``observer_step_us``: one step of [P] Eq. (2) for 4 points (Euler, the default), timed
  as a compiled loop of many calls cycling over 64 random states, divided by the calls
  (no Python call overhead in the figure);
- ``controller_step_us`` per phase 1/2/3: one controller evaluation for 4 points on the
  Afma6 gantry *including* ``L_s``, ``L_s_dot``, ``J_C``, ``J_C_dot`` (phases 1, 2: norm
  law (10) with ``r`` of (16); phase 3: law (9) with the pseudo-inverse), same method;
- ``qp_step_us``: one solve of the QP of ``control.limits = "qp"``
  (:class:`vsasfm.control.qp.LimitQP`, a bound active, the compiled active-set solver of
  :mod:`vsasfm.core.boxqp`) on 200 random gantry states, per Python call; ``qp_solve_us``
  the compiled solve alone; ``qp_check_us``, the same call with no bound active (the
  baseline: what a tick pays when nothing is limited); ``qp_proxsuite_us``, the same calls
  with ProxSuite (the reference solver); ``qp_osqp_us``, the same problems with OSQP;
- ``loop_tick_us``: one full closed-loop tick of the fused simulator (camera pose,
  projection, checks, sensing, observer, predictor, controller, command integration and
  hold, plant integration, trace row), as *total fused-run time / ticks* of the paper's
  case 1 (default scenario, ideal sensing, 30 s); ``loop_tick_single_us`` times single
  ticks (``run_ticks(k, k+1)``) minus the cost of an empty call, median over the run;
  ``loop_tick_camera_us``: the same as ``loop_tick_us`` with camera sensing (30 fps,
  noise, 10 ms latency);
- ``simulate_tick_us``: ``simulate()`` wall time / ticks (adds scene, inverse kinematics,
  trace dictionary);
- ``paper_ideal_s``: wall time of the six runs of ``CASE_SPECS`` (default scenario,
  ``sensing.mode = "ideal"``, 30 s each), simulation only (no metrics, files, figures);
- ``baseline_loop_tick_us``: the same tick in the straightforward NumPy implementation
  which *is* the reference ``simulate()`` (``run.engine = "reference"``): its wall time /
  ticks over the first ``baseline_s`` seconds of case 1; ``speedup`` divides it by the
  fused per-tick time over the same window;
- ``first_run_overhead_s``: in a fresh Python process, the extra wall time of the first
  fast run over a second identical one (numba import + loading the cached kernels), with
  the import and run times beside it;
- ``cli_help_s``: ``vsasfm --help`` wall time in a subprocess (and whether importing
  ``vsasfm.cli`` pulls numba or matplotlib in);
- URDF arms (skipped, with ``urdf_skipped`` saying why, when Pinocchio is not
  installed), all on the gantry URDF (``package:afma6.urdf``, the kinematics of the built-in
  gantry with ``coupl_56 = 0``) so they compare with the figures above:
  ``servo_loop_tick_urdf_us``, the tail of ``ServoLoop.tick`` exactly as
  ``servo_loop_tick_us`` (:func:`_servo_loop_ticks`) but with Pinocchio's ``J_C`` and
  ``J_C_dot`` called by the loop every tick; ``loop_tick_urdf_us``, a run of case 1 on the
  default engine (fused: the robot's kinematics called once per tick, the rest of the tick
  compiled), ideal sensing, 30 s: wall time / ticks; ``loop_tick_urdf_stepped_us``, the same
  run on the stepped engine (the Python schedule); ``urdf_kinematics_us``, the robot's own share of
  a tick (``camera_pose``, ``camera_jacobian``, ``camera_jacobian_dot`` at a new ``q``,
  ``limits_violated``, ``integrate``), median per tick over 64 cycled states.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

#: The speed bars (2-core machine).
BARS = {
    "observer_plus_controller_us": 5.0,
    "loop_tick_us": 10.0,
    "paper_ideal_s": 3.0,
    "first_run_overhead_s": 3.0,
    "cli_help_s": 0.5,
    "loop_tick_urdf_us": 20.0,  # URDF arms
    "qp_step_us": 25.0,  # hard limits in every loop: a QP step with a bound active
}
#: The bars on the tail statistics of ``ServoLoop.tick`` (us), and of the URDF arms (1/50
#: of the 1 ms budget).
TAIL_BARS = (("servo_loop_tick_us", "median", 10.0), ("servo_loop_tick_us", "p99.9", 40.0),
             ("servo_loop_tick_urdf_us", "median", 20.0))

_DEFAULT_SCENARIO = Path(__file__).resolve().parent / "configs" / "default.toml"


def _config(overrides: list[str]) -> dict[str, Any]:
    from .sim.config import load

    path = _DEFAULT_SCENARIO if _DEFAULT_SCENARIO.is_file() else None
    return load(path, overrides=overrides)


def _median_time(fn, repeat: int, clock=time.perf_counter) -> float:
    ts = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        ts.append(clock() - t0)
    return statistics.median(ts)


# ----------------------------------------------------------------------------- kernels
def _random_states(K: int, seed: int = 0) -> dict[str, Any]:
    """K random states of the gantry scene of the default scenario (4 points)."""
    import numpy as np

    from .sim.scene import build_scene

    cfg = _config(['sensing.mode="ideal"'])
    scene = build_scene(cfg)
    robot = scene.robot
    rng = np.random.default_rng(seed)
    N = scene.points_w.shape[0]
    S = np.empty((K, N, 2))
    Chi = np.empty((K, N))
    Q = np.empty((K, 6))
    Qd = np.empty((K, 6))
    for j in range(K):
        while True:
            q = scene.q0 + rng.normal(0.0, 0.03, 6)
            s, chi, Z = scene.features(robot.camera_pose(q))
            if np.all(Z > 0.05):
                break
        S[j] = s
        Chi[j] = chi * rng.uniform(0.5, 2.0, N)
        Q[j] = q
        Qd[j] = rng.normal(0.0, 0.05, 6)
    S_hat = S + rng.normal(0.0, 1e-3, S.shape)
    U = rng.normal(0.0, 0.1, (K, 6))
    return {"scene": scene, "cfg": cfg, "S": S, "Chi": Chi, "Q": Q, "Qd": Qd, "S_hat": S_hat,
            "U": U}


def _bench_kernels(repeat: int, n_iter: int = 20000) -> dict[str, float]:
    import numpy as np

    from .bench_kernels import bench_controller, bench_observer
    from .control.gains import Gains, pack_gains
    from .core import kernels as K
    from .core.pack import pack_observer, pack_robot
    from .estimation.observer import ActiveSfMObserver

    st = _random_states(64)
    scene = st["scene"]
    N = st["S"].shape[1]
    op, h_mode, integ = pack_observer(ActiveSfMObserver())
    rp = pack_robot(scene.robot)
    g = pack_gains(Gains())  # the default controller's block
    s_star = np.ascontiguousarray(scene.s_star, dtype=np.float64)
    s_out = np.empty((N, 2))
    c_out = np.empty(N)
    out: dict[str, float] = {}

    def obs():
        bench_observer(n_iter, st["S_hat"], st["Chi"], st["S"], st["U"], 1e-3, op, h_mode,
                         integ, s_out, c_out)

    obs()  # warm-up (cache load / compilation)
    out["observer_step_us"] = _median_time(obs, repeat) / n_iter * 1e6
    wk = np.zeros(K.CONTROLLER_WORK.size(N, 6))
    qdd = np.empty(6)
    diag = np.empty(K.D_SIZE)
    for phase in (1, 2, 3):
        # strategy "classical" keeps the phase given (no transition), as the reference's
        # SecondOrderController(strategy="classical").compute(..., phase=p) does.
        def ctl(phase=phase):
            bench_controller(n_iter, st["S"], st["Chi"], st["Q"], st["Qd"], s_star, phase,
                               K.STRAT_CLASSICAL, False, g, rp, wk, qdd, diag)

        ctl()
        out[f"controller_step_phase{phase}_us"] = _median_time(ctl, repeat) / n_iter * 1e6
    out["controller_step_us"] = max(out[f"controller_step_phase{p}_us"] for p in (1, 2, 3))
    out["observer_plus_controller_us"] = out["observer_step_us"] + out["controller_step_us"]
    return out


# ----------------------------------------------------------------------------- loop
def _qp_states(K: int, seed: int = 0) -> list[tuple[Any, ...]]:
    """K random states of the QP of ``control.limits = "qp"`` on the gantry: ``(a_law, J,
    q, v)`` with ``a_law`` outside the box (a bound active: the QP is solved)."""
    import numpy as np

    from .robots import Afma6

    rng = np.random.default_rng(seed)
    r = Afma6()
    lo, hi = r.joint_limits()
    out = []  # type: ignore[var-annotated]
    while len(out) < K:
        q = rng.uniform(lo + 0.02 * (hi - lo), hi - 0.02 * (hi - lo))
        v = rng.uniform(-0.9, 0.9, 6) * r.v_max  # type: ignore[operator]
        J = rng.standard_normal((8, 6))
        a = rng.standard_normal(6) * 3.0
        out.append((a, J, q, v))
    return out


def _bench_qp(repeat: int, n_states: int = 200) -> dict[str, Any]:
    """``qp_step_us``: one :meth:`vsasfm.control.qp.LimitQP.solve` with a bound active
    (bounds, the compiled active-set solve of :mod:`vsasfm.core.boxqp`, warm-started from
    the previous call), per Python call, median over ``repeat`` passes of ``n_states``
    random gantry states; ``qp_solve_us``: the compiled solve alone, in a compiled loop
    over the same problems (what the fused loop and ``ServoLoop`` pay); baselines in the
    same run: ``qp_check_us``, the same call where no bound is active (the bounds and the
    check only), ``qp_proxsuite_us``, the same call with ProxSuite's ProxQP (the reference
    solver), and ``qp_osqp_us`` (when installed), OSQP's solve alone."""
    import numpy as np

    from .control.qp import LimitQP
    from .core import boxqp as B
    from .robots import Afma6

    r = Afma6()
    lo, hi = r.joint_limits()
    qp = LimitQP(lo, hi, r.v_max, r.a_max, 1e-3, 1e-2)
    states = _qp_states(n_states)
    x = np.empty(6)

    def solve() -> None:
        for a, J, q, v in states:
            qp.solve(a, J, q, v, x)

    def check() -> None:
        for _a, J, q, v in states:
            qp.solve(np.zeros(6), J, q, v, x)  # 0 is inside every box of these states

    solve()
    check()
    out: dict[str, Any] = {"qp_step_us": _median_time(solve, repeat) / n_states * 1e6,
                           "qp_check_us": _median_time(check, repeat) / n_states * 1e6}
    # the same on the thread's CPU clock: what the calls cost, whatever else shares the cores
    out["qp_step_cpu_us"] = _median_time(solve, repeat, time.thread_time) / n_states * 1e6
    boxes = [tuple(b.copy() for b in qp.bounds(q, v)) for _a, _J, q, v in states]
    Js = np.ascontiguousarray([J for _a, J, _q, _v in states])
    A = np.ascontiguousarray([a for a, _J, _q, _v in states])
    Lo = np.ascontiguousarray([b[0] for b in boxes])
    Up = np.ascontiguousarray([b[1] for b in boxes])
    act = np.zeros(6)
    ws = np.zeros(B.boxqp_workspace_size(6))
    n_it = 20 * n_states

    def solve_compiled() -> None:
        B.bench_box_lsq(n_it, Js, A, Lo, Up, B.QP_EPS_REL, act, ws, x)

    solve_compiled()
    out["qp_solve_us"] = _median_time(solve_compiled, repeat) / n_it * 1e6
    out["qp_solve_cpu_us"] = _median_time(solve_compiled, repeat, time.thread_time) / n_it * 1e6
    try:
        pqp = LimitQP(lo, hi, r.v_max, r.a_max, 1e-3, 1e-2, solver="proxsuite")

        def solve_prox() -> None:
            for a, J, q, v in states:
                pqp.solve(a, J, q, v, x)

        solve_prox()
        out["qp_proxsuite_us"] = _median_time(solve_prox, repeat) / n_states * 1e6
        out["qp_proxsuite_cpu_us"] = (_median_time(solve_prox, repeat, time.thread_time)
                                      / n_states * 1e6)
    except ImportError as exc:  # pragma: no cover - the qp extra is installed in CI
        out["qp_proxsuite_skipped"] = str(exc)
    try:
        import osqp
        import scipy.sparse as sp
    except ImportError:
        return out
    A = sp.identity(6, format="csc")
    # the upper triangle in OSQP's (CSC, column-major) order
    iu = (np.array([i for j in range(6) for i in range(j + 1)]),
          np.array([j for j in range(6) for i in range(j + 1)]))
    probs = []
    for a, J, q, v in states:
        lo_b, up_b = (b.copy() for b in qp.bounds(q, v))
        H = J.T @ J
        H[np.diag_indices(6)] += qp.EPS_REL * np.trace(H) / 6
        probs.append((H, -(H @ a), lo_b, up_b))
    o = osqp.OSQP()
    H0, g0, l0, u0 = probs[0]
    o.setup(P=sp.csc_matrix(np.triu(H0)), q=g0, A=A, l=l0, u=u0, eps_abs=1e-9,
            eps_rel=0.0, verbose=False, polishing=True, max_iter=4000)

    def solve_osqp() -> None:
        for H, g, lo_b, up_b in probs:
            o.update(Px=H[iu], q=g, l=lo_b, u=up_b)
            o.solve(raise_error=False)  # a max_iter stop is measured, not raised

    try:
        solve_osqp()
        out["qp_osqp_us"] = _median_time(solve_osqp, repeat) / n_states * 1e6
    except Exception as exc:  # pragma: no cover - another OSQP API
        out["qp_osqp_skipped"] = str(exc)
    return out


def _bench_loop(repeat: int, baseline_s: float, oracle: Any = None) -> dict[str, float]:
    from .sim.engines.fused import FastRun
    from .sim.scene import build_scene
    from .sim.simulator import simulate
    from .sim.types import CASE_SPECS

    out: dict[str, float] = {}
    cfg = _config(['sensing.mode="ideal"', 'run.case="case1"'])
    scene = build_scene(cfg)
    FastRun(cfg, scene).advance(10)  # warm-up

    def fused(c: dict[str, Any]) -> tuple[float, int]:
        ts = []
        n = 0
        for _ in range(repeat):
            fr = FastRun(c, scene)
            t0 = time.perf_counter()
            n = fr.advance(fr.n_ticks + 1)
            ts.append(time.perf_counter() - t0)
        return statistics.median(ts), n

    t, n = fused(cfg)
    out["loop_tick_us"] = t / n * 1e6
    out["loop_ticks"] = n
    cam = _config(['sensing.mode="camera"', 'run.case="case1"'])
    t, n = fused(cam)
    out["loop_tick_camera_us"] = t / n * 1e6
    # single ticks: run_ticks(k, k+1) minus an empty call run_ticks(k, k)
    fr = FastRun(cfg, scene)
    one: list[float] = []
    empty: list[float] = []
    pc = time.perf_counter
    while not fr.done:
        t0 = pc()
        fr.advance(0)
        t1 = pc()
        fr.advance(1)
        t2 = pc()
        empty.append(t1 - t0)
        one.append(t2 - t1)
    out["loop_tick_single_us"] = (statistics.median(one) - statistics.median(empty)) * 1e6
    out["loop_call_overhead_us"] = statistics.median(empty) * 1e6
    # simulate() per tick (Python setup included)
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = simulate(cfg, scene=scene)
        ts.append(time.perf_counter() - t0)
    out["simulate_tick_us"] = statistics.median(ts) / r.summary["n_ticks"] * 1e6

    # the paper's six runs, ideal sensing, simulation only
    def paper() -> None:
        sc = build_scene(cfg)
        for case in CASE_SPECS:
            c = {k: dict(v) for k, v in cfg.items()}
            c["run"]["case"] = case
            simulate(c, name=case, scene=sc)

    out["paper_ideal_s"] = _median_time(paper, repeat)
    # baselines over the first baseline_s seconds: the stepped engine (Python schedule around
    # the compiled ServoLoop) and, when given (``benchmarks/bench_oracle.py`` passes the
    # repository's tests/oracle.py: production never imports the tests), the NumPy oracle
    # loop (the straightforward NumPy implementation vsasfm had before the core)
    short = {k: dict(v) for k, v in cfg.items()}
    short["run"]["duration_s"] = baseline_s
    ref = {k: dict(v) for k, v in short.items()}
    ref["run"]["engine"] = "reference"
    ts = []
    for _ in range(max(1, min(repeat, 3))):
        t0 = time.perf_counter()
        rr = simulate(ref, scene=scene)
        ts.append(time.perf_counter() - t0)
    out["stepped_loop_tick_us"] = statistics.median(ts) / rr.summary["n_ticks"] * 1e6
    t, n = fused(short)
    out["loop_tick_same_window_us"] = t / n * 1e6
    if oracle is not None:
        from .sim.engines.stepped import simulate_stepped

        ts = []
        for _ in range(max(1, min(repeat, 3))):
            loop = oracle.loop_from(short, scene)
            t0 = time.perf_counter()
            rr = simulate_stepped(short, scene=scene, loop=loop)
            ts.append(time.perf_counter() - t0)
        out["baseline_loop_tick_us"] = statistics.median(ts) / rr.summary["n_ticks"] * 1e6
        out["baseline"] = "NumPy oracle loop (tests/oracle.py) on the stepped schedule"  # type: ignore[assignment]
    else:
        out["baseline_loop_tick_us"] = out["stepped_loop_tick_us"]
        out["baseline"] = "stepped engine (the NumPy oracle: benchmarks/bench_oracle.py)"  # type: ignore[assignment]
    out["speedup"] = out["baseline_loop_tick_us"] / out["loop_tick_same_window_us"]
    out["baseline_s"] = baseline_s
    return out


def _tail(ts: Any) -> dict[str, float]:
    import numpy as np

    a = np.asarray(ts, dtype=np.float64)
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "p99.9": float(np.percentile(a, 99.9)), "max": float(a.max()), "n": int(a.size)}


def _servo_loop_ticks(loop: Any, scene: Any, n_ticks: int, reuse: bool) -> list[float]:
    """Per-call wall time (us) of ``loop.tick`` over a closed-loop run of case 1 on the
    gantry: features at 30 fps (``None`` between frames), the command held at 100 Hz,
    the plant and the projections outside the timed region."""
    import numpy as np

    robot = scene.robot
    q = scene.q0.copy()
    qd = np.zeros(robot.n_dof)
    s, _, _ = scene.features(robot.camera_pose(q))
    loop.reset(0.0, s, q)
    pc = time.perf_counter_ns
    ts = []
    frame = 1
    for k in range(1, n_ticks + 1):
        t = k * 1e-3
        meas = None
        if k * 30 >= frame * 1000:  # the 30 fps capture schedule
            s, _, _ = scene.features(robot.camera_pose(q))
            meas = s
            frame += 1
        t0 = pc()
        out = loop.tick(t, meas, q, qd, reuse=reuse) if reuse is not None else \
            loop.tick(t, meas, q, qd)
        t1 = pc()
        ts.append((t1 - t0) * 1e-3)
        if k % 10 == 0:
            qd = np.array(out.q_dot_cmd)
        q = robot.integrate(q, qd, 1e-3)
    return ts


def _noise_baseline(n: int, target_us: float) -> list[float]:
    """The machine's own tail: per-sample wall time of a fixed NumPy workload whose median
    is about ``target_us`` (calibrated), timed exactly like the tick, in the same run."""
    import numpy as np

    x, y, z = np.zeros(6), np.ones(6), np.empty(6)
    pc = time.perf_counter_ns
    reps = 10
    t0 = pc()
    for _ in range(2000):
        np.add(x, y, out=z)
    per = (pc() - t0) * 1e-3 / 2000
    reps = max(1, int(round(target_us / max(per, 1e-3))))
    ts = []
    for _ in range(n):
        t0 = pc()
        for _ in range(reps):
            np.add(x, y, out=z)
        ts.append((pc() - t0) * 1e-3)
    return ts


def _bench_servo_loop(n_ticks: int = 30000, oracle: Any = None) -> dict[str, Any]:
    import gc

    from .sim.engines.setup import make_loop
    from .sim.scene import build_scene

    cfg = _config(['sensing.mode="camera"', 'run.case="case1"'])
    scene = build_scene(cfg)
    out: dict[str, Any] = {}
    _servo_loop_ticks(make_loop(cfg, scene), scene, 200, True)  # warm-up (cache load)
    gc.collect()
    res = _tail(_servo_loop_ticks(make_loop(cfg, scene), scene, n_ticks, True))
    out["servo_loop_tick_us"] = res
    out["servo_loop_tick_copy_us"] = _tail(_servo_loop_ticks(make_loop(cfg, scene), scene,
                                                             n_ticks, False))
    out["machine_noise_us"] = _tail(_noise_baseline(n_ticks, res["median"]))
    if oracle is not None:
        n_o = min(n_ticks, 3000)
        ora = _tail(_servo_loop_ticks(oracle.loop_from(cfg, scene), scene, n_o, None))  # type: ignore[arg-type]
        out["baseline_servo_loop_tick_us"] = ora
        out["servo_loop_speedup"] = ora["median"] / res["median"]
    return out


# ----------------------------------------------------------------------------- URDF arms
#: The gantry URDF scenario of the URDF figures (the default scenario otherwise).
URDF_OVERRIDES = ('robot.name="urdf"', 'robot.urdf="package:afma6.urdf"',
                  'robot.camera_frame="camera"', 'run.case="case1"')


def _bench_urdf(repeat: int, n_ticks: int = 30000) -> dict[str, Any]:
    """The URDF figures (module docstring); ``{"urdf_skipped": why}`` without Pinocchio."""
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        return {"urdf_skipped": "pinocchio not installed (pip install 'vsasfm[robots]')"}
    import gc

    import numpy as np

    from .sim.engines.setup import make_loop
    from .sim.engines.stepped import simulate_stepped
    from .sim.scene import build_scene
    from .sim.simulator import simulate

    out: dict[str, Any] = {}
    cfg = _config([*URDF_OVERRIDES, 'sensing.mode="camera"'])
    scene = build_scene(cfg)
    _servo_loop_ticks(make_loop(cfg, scene), scene, 200, True)  # warm-up
    gc.collect()
    out["servo_loop_tick_urdf_us"] = _tail(_servo_loop_ticks(make_loop(cfg, scene), scene,
                                                             n_ticks, True))
    ideal = _config([*URDF_OVERRIDES, 'sensing.mode="ideal"'])
    sc = build_scene(ideal)
    simulate(_with_duration(ideal, 0.2), scene=sc)  # warm-up
    ts = []
    n = 1
    for _ in range(max(1, min(repeat, 3))):
        t0 = time.perf_counter()
        r = simulate(ideal, scene=sc)  # the default engine: fused, Pinocchio per tick
        ts.append(time.perf_counter() - t0)
        n = r.summary["n_ticks"]
    out["loop_tick_urdf_us"] = statistics.median(ts) / n * 1e6
    out["loop_urdf_end_reason"] = r.summary["end_reason"]
    # the same run on the stepped engine (the Python schedule around ServoLoop)
    ts = []
    for _ in range(max(1, min(repeat, 3))):
        t0 = time.perf_counter()
        r = simulate_stepped(ideal, scene=sc)
        ts.append(time.perf_counter() - t0)
    out["loop_tick_urdf_stepped_us"] = statistics.median(ts) / r.summary["n_ticks"] * 1e6
    robot = sc.robot
    rng = np.random.default_rng(0)
    Q = [sc.q0 + rng.normal(0.0, 0.02, robot.n_dof) for _ in range(64)]
    QD = [rng.normal(0.0, 0.05, robot.n_dof) for _ in range(64)]

    def kin() -> None:
        for q, qd in zip(Q, QD, strict=True):
            robot.camera_pose(q)
            robot.camera_jacobian(q)
            robot.camera_jacobian_dot(q, qd)
            robot.limits_violated(q)
            robot.integrate(q, qd, 1e-3)

    kin()
    reps = 100
    out["urdf_kinematics_us"] = _median_time(lambda: [kin() for _ in range(reps)],  # type: ignore[func-returns-value]
                                             repeat) / (reps * 64) * 1e6
    return out


def _with_duration(cfg: Any, duration_s: float) -> dict[str, Any]:
    """A copy of the nested configuration ``cfg`` with ``run.duration_s`` changed."""
    c = {k: dict(v) for k, v in cfg.items()}
    c["run"]["duration_s"] = duration_s
    return c


# ----------------------------------------------------------------------------- processes
_FRESH = r"""
import json, time
t0 = time.perf_counter()
from vsasfm.sim.config import load
from vsasfm.sim.simulator import simulate
t1 = time.perf_counter()
cfg = load({path!r}, overrides=['sensing.mode="ideal"', 'run.duration_s=1.0'])
r = simulate(cfg)
t2 = time.perf_counter()
r = simulate(cfg)
t3 = time.perf_counter()
assert r.extras.get("engine") == "fast"
print(json.dumps({{"import_s": t1 - t0, "first_run_s": t2 - t1, "warm_run_s": t3 - t2}}))
"""


def _bench_processes(repeat: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    path = str(_DEFAULT_SCENARIO) if _DEFAULT_SCENARIO.is_file() else None
    code = _FRESH.format(path=path)
    rows = []
    walls = []
    for _ in range(max(1, min(repeat, 3))):
        t0 = time.perf_counter()
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True)
        walls.append(time.perf_counter() - t0)
        rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
    for key in ("import_s", "first_run_s", "warm_run_s"):
        out[f"fresh_{key}"] = statistics.median(r[key] for r in rows)
    out["first_run_overhead_s"] = statistics.median(r["first_run_s"] - r["warm_run_s"]
                                                    for r in rows)
    out["fresh_process_wall_s"] = statistics.median(walls)
    exe = shutil.which("vsasfm")
    cmd = [exe, "--help"] if exe else [sys.executable, "-m", "vsasfm.cli", "--help"]
    helps = []
    ok = True
    for _ in range(max(3, repeat)):
        t0 = time.perf_counter()
        res = subprocess.run(cmd, capture_output=True, text=True)
        helps.append(time.perf_counter() - t0)
        ok = ok and res.returncode == 0
    out["cli_help_s"] = statistics.median(helps)
    out["cli_help_ok"] = ok
    t = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        t.append(time.perf_counter() - t0)
    out["python_startup_s"] = statistics.median(t)
    res = subprocess.run(
        [sys.executable, "-c", "import sys, vsasfm.cli; "
         "print(int('numba' in sys.modules), int('matplotlib' in sys.modules))"],
        capture_output=True, text=True)
    if res.returncode == 0:
        nb, mpl = res.stdout.split()
        out["cli_imports_numba"] = bool(int(nb))
        out["cli_imports_matplotlib"] = bool(int(mpl))
    return out


# ----------------------------------------------------------------------------- entry points
def run_bench(json_out: bool = False, repeat: int = 5, baseline_s: float = 2.0,
              processes: bool = True, oracle: Any = None) -> dict[str, Any]:
    """Run the benchmark, print a table (or JSON with ``json_out``), return the numbers.

    Parameters
    ----------
    json_out : bool
        Print one JSON object instead of the table.
    repeat : int
        Repetitions of every timing (medians are reported).
    baseline_s : float
        Simulated seconds of the NumPy reference run used as the baseline.
    processes : bool
        Also time a fresh process and ``vsasfm --help`` (subprocesses).
    oracle : module, optional
        The NumPy oracle (``tests/oracle.py`` of a checkout, ``loop_from(cfg, scene)``) as the
        baseline of the loop ticks; ``None``: the stepped engine is the baseline.
        ``benchmarks/bench_oracle.py`` passes it (production never imports the tests).
    """
    import os
    import platform

    repeat = max(1, int(repeat))
    res: dict[str, Any] = {}
    res.update(_bench_kernels(repeat))
    res.update(_bench_qp(repeat))
    res.update(_bench_loop(repeat, baseline_s, oracle))
    res.update(_bench_servo_loop(oracle=oracle))
    res.update(_bench_urdf(repeat))
    if processes:
        res.update(_bench_processes(repeat))
    res["bars"] = {k: {"value": res[k], "bar": v, "ok": bool(res[k] <= v)}
                   for k, v in BARS.items() if k in res}
    for k, stat, v in TAIL_BARS:
        if k in res:
            val = res[k][stat]
            res["bars"][f"{k}.{stat}"] = {"value": val, "bar": v, "ok": bool(val <= v)}
    import numba
    import numpy

    res["machine"] = {"cpus": os.cpu_count(), "python": platform.python_version(),
                      "numpy": numpy.__version__, "numba": numba.__version__,
                      "repeat": repeat, "baseline": res.get("baseline", "")}
    if json_out:
        print(json.dumps(res, indent=2))
    else:
        print(format_table(res))
    return res


def format_table(res: dict[str, Any]) -> str:
    rows = [
        ("observer_step_us", "observer step, 4 points (Euler)", "us"),
        ("controller_step_phase1_us", "controller phase 1 (10)+(16), incl. L, L_dot, J_C, J_C_dot",
         "us"),
        ("controller_step_phase2_us", "controller phase 2 (10)+(16)", "us"),
        ("controller_step_phase3_us", "controller phase 3 (9) with J^+", "us"),
        ("observer_plus_controller_us", "observer + controller (worst phase)", "us"),
        ("qp_step_us", "QP of control.limits='qp', a bound active (compiled, per call)",
         "us"),
        ("qp_solve_us", "the compiled active-set solve alone (in the loops)", "us"),
        ("qp_check_us", "the same call, no bound active (bounds + check)", "us"),
        ("qp_proxsuite_us", "the same calls with ProxSuite's ProxQP", "us"),
        ("qp_step_cpu_us", "qp_step_us on the thread's CPU clock", "us"),
        ("qp_proxsuite_cpu_us", "qp_proxsuite_us on the thread's CPU clock", "us"),
        ("qp_osqp_us", "the same QPs with OSQP (solve only)", "us"),
        ("loop_tick_us", "fused loop tick (case 1, ideal, 30 s run / ticks)", "us"),
        ("loop_tick_single_us", "fused loop tick, single-tick calls - empty call", "us"),
        ("loop_tick_camera_us", "fused loop tick (case 1, camera sensing)", "us"),
        ("simulate_tick_us", "simulate() incl. setup / ticks", "us"),
        ("paper_ideal_s", "six paper runs, ideal sensing, 30 s each", "s"),
        ("stepped_loop_tick_us", "stepped engine (Python schedule) / ticks", "us"),
        ("baseline_loop_tick_us", "NumPy oracle loop (pre-core baseline) / ticks", "us"),
        ("loop_tick_same_window_us", "fused tick over the same window", "us"),
        ("speedup", "baseline / fused tick", "x"),
        ("servo_loop_speedup", "NumPy oracle ServoLoop.tick / ServoLoop.tick (medians)", "x"),
        ("loop_tick_urdf_us", "loop tick, gantry URDF (Pinocchio per tick), case 1, ideal", "us"),
        ("loop_tick_urdf_stepped_us", "the same run on the stepped engine",
         "us"),
        ("urdf_kinematics_us", "URDF robot's share of a tick (pose, J_C, J_C_dot, limits)",
         "us"),
        ("first_run_overhead_s", "fresh process: first run - second run", "s"),
        ("fresh_import_s", "fresh process: import vsasfm.sim.simulator", "s"),
        ("fresh_first_run_s", "fresh process: first 1 s run (numba import + cache)", "s"),
        ("cli_help_s", "vsasfm --help", "s"),
        ("python_startup_s", "python -c pass", "s"),
    ]
    bars = res.get("bars", {})
    lines = [f"{'quantity':<62} {'median':>10}  {'bar':>8}  ok"]
    for key, label, unit in rows:
        if key not in res:
            continue
        v = res[key]
        b = bars.get(key)
        bar = f"<= {b['bar']:g}" if b else ""
        ok = ("yes" if b["ok"] else "NO") if b else ""
        val = f"{v:.2f}{unit}" if unit != "x" else f"{v:.0f}x"
        lines.append(f"{label:<62} {val:>10}  {bar:>8}  {ok}")
    for key, label in (("servo_loop_tick_us", "ServoLoop.tick, reuse=True (30 fps, None between)"),
                       ("servo_loop_tick_copy_us", "ServoLoop.tick, fresh output arrays"),
                       ("baseline_servo_loop_tick_us", "NumPy oracle ServoLoop.tick"),
                       ("servo_loop_tick_urdf_us", "ServoLoop.tick, gantry URDF (Pinocchio)"),
                       ("machine_noise_us", "machine noise: fixed NumPy work, same median")):
        if key in res:
            r = res[key]
            lines.append(f"{label:<62} median {r['median']:.2f} p99 {r['p99']:.2f} "
                         f"p99.9 {r['p99.9']:.2f} max {r['max']:.1f} us (n={r['n']})")
    for k, v in bars.items():
        if "." in k:
            lines.append(f"bar {k} <= {v['bar']:g}: {v['value']:.2f} "
                         f"{'yes' if v['ok'] else 'NO'}")
    for k in ("cli_imports_numba", "cli_imports_matplotlib", "urdf_skipped"):
        if k in res:
            lines.append(f"{k}: {res[k]}")
    return "\n".join(lines)


def main(json_out: bool = False, repeat: int = 5) -> int:
    """CLI entry (``vsasfm bench [--json]``); returns 0 (missed bars are reported, not failed:
    timings depend on the machine and its load)."""
    run_bench(json_out=json_out, repeat=repeat)
    return 0
