"""Log a :class:`~vsasfm.loop.ServoLoop` running on a real robot, in the simulator's format.

:class:`RunLogger` records the loop's output after each tick (or every ``every``-th tick) into
a preallocated buffer (no file I/O, no allocation per tick but the buffer's rare doubling)
and :meth:`RunLogger.save` writes a run folder that ``vsasfm plot`` and
:func:`vsasfm.experiments.io.load_run` read like a simulated run's:

- ``trace.csv``: the columns of :func:`vsasfm.sim.types.trace_columns`, with the same names
  and in the same order, minus those the loop cannot know: without ground truth
  (``ground_truth=False``) no ``nu`` (the true features' error), ``z_norm``, ``x_i, y_i``,
  ``chi_i``; without the camera's world pose (``world_pose=False``) no ``px..az``. The row
  itself is the simulator's: :func:`vsasfm.core.kernels.trace_row` (the one production
  form of the trace row);
- ``summary.json``: :func:`vsasfm.sim.types.summary_of` and
  :func:`vsasfm.experiments.metrics.run_metrics` over the logged rows (metrics that need a
  missing column are left out), plus ``s_star`` and ``writer = "RunLogger"``;
- ``config.toml``: the sections of the configuration schema the loop knows (``[gains]``,
  ``[observer]``, ``[run]`` with the case that matches the loop, ``[sensing]`` with the
  intrinsics if given): the same format as a simulated run's, partial;
- ``metadata.json``: what else is known (columns, rates, the vsasfm version, the user's own
  ``metadata``).

The format is described in ``docs/formats.md``. Importing this module does not import the
simulator (``vsasfm.sim.simulator``, the engines, the scene, the plants): only the leaf
modules of the trace schema and the configuration schema.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..core import kernels as K
from ..features.points import FloatArray
from ..loop import ServoLoop
from ..sim.config import SCHEMA, to_toml
from ..sim.types import CASE_SPECS, END_REASONS, summary_of, trace_columns
from .io import write_json, write_text_atomic, write_trace_csv
from .metrics import run_metrics

#: The trace columns that need ground truth (the true features and depths).
TRUTH_COLUMNS = ("nu", "z_norm")
#: The trace columns of the camera's pose in the world frame.
POSE_COLUMNS = ("px", "py", "pz", "ax", "ay", "az")
#: The files :meth:`RunLogger.save` writes.
LOGGED_FILES = ("trace.csv", "summary.json", "config.toml", "metadata.json")
#: The intrinsics keys of ``[sensing]`` a logger may record (for figures in pixels).
INTRINSICS = ("width", "height", "px", "py", "u0", "v0")


def _arr(x: ArrayLike, shape: tuple[int, ...], name: str) -> FloatArray:
    """``x`` as a C-contiguous float64 array of ``shape`` (no copy when it already is one)."""
    if (type(x) is np.ndarray and x.shape == shape and x.dtype == np.float64
            and x.flags.c_contiguous):
        return x
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    return a


def logged_columns(n_points: int, n_dof: int, ground_truth: bool,
                   world_pose: bool) -> list[str]:
    """The columns a :class:`RunLogger` writes: :func:`~vsasfm.sim.types.trace_columns` minus
    the ground-truth columns (``nu``, ``z_norm``, ``x_i, y_i``, ``chi_i``) without
    ``ground_truth`` and the pose columns (``px..az``) without ``world_pose``."""
    drop: set[str] = set()
    if not ground_truth:
        drop.update(TRUTH_COLUMNS)
        for i in range(n_points):
            drop.update((f"x{i}", f"y{i}", f"chi{i}"))
    if not world_pose:
        drop.update(POSE_COLUMNS)
    return [c for c in trace_columns(n_points, n_dof) if c not in drop]


def case_of(loop: ServoLoop) -> str:
    """The case of :data:`~vsasfm.sim.types.CASE_SPECS` the loop's settings match, else ``""``."""
    c = loop.controller
    for name, spec in CASE_SPECS.items():
        if (spec.strategy == c.strategy and spec.depth_source == loop.depth_source
                and spec.skip_phase2 == c.skip_phase2
                and spec.k_sigma_zero == (c.gains.k_sigma == 0.0)):
            return name
    return ""


class RunLogger:
    """Records a :class:`~vsasfm.loop.ServoLoop`'s ticks and saves them as a run folder.

    Parameters
    ----------
    loop : ServoLoop
        The loop to log; :meth:`record` reads its last output (``reuse=True`` ticks too).
    every : int
        Keep every ``every``-th recorded tick (1: all; 10 on a 1 kHz loop: 100 Hz, the
        simulator's default ``run.log_hz``). The last tick is always kept.
    ground_truth : bool
        :meth:`record` is given the true features and inverse depths (a simulation, a motion
        capture, a calibrated target): the trace gets ``nu``, ``z_norm``, ``x_i, y_i``,
        ``chi_i`` and ``vsasfm plot`` draws Fig. 3.
    world_pose : bool
        :meth:`record` is given the camera pose ``wMc`` (4x4, world frame): the trace gets
        ``px..az`` and ``vsasfm plot`` draws Fig. 4a.
    intrinsics : dict, optional
        ``width, height, px, py, u0, v0`` of the camera (pixels, as ``[sensing]``): Fig. 4b is
        then drawn in pixels.
    name : str
        The run's name (``summary["run"]``); default: the matching case, else ``"run"``.
    metadata : dict, optional
        Anything JSON-serializable to keep beside the run (robot, operator, target, ...).
    capacity : int
        Rows preallocated (the buffer doubles when full).

    Examples
    --------
    >>> log = RunLogger(loop, every=10)                          # doctest: +SKIP
    >>> while running:                                           # doctest: +SKIP
    ...     out = loop.tick(t, s, q, q_dot, reuse=True)
    ...     log.record(q, s)
    >>> log.save("out/robot_run_1")                              # doctest: +SKIP
    """

    def __init__(self, loop: ServoLoop, every: int = 1, ground_truth: bool = False,
                 world_pose: bool = False, intrinsics: dict[str, float] | None = None,
                 name: str = "", metadata: dict[str, Any] | None = None,
                 capacity: int = 4096) -> None:
        if not isinstance(loop, ServoLoop):
            raise TypeError(f"loop: expected a ServoLoop, got {type(loop).__name__}")
        if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
            raise ValueError(f"every: must be an integer >= 1, got {every!r}")
        if intrinsics is not None:
            bad = sorted(set(intrinsics) - set(INTRINSICS))
            if bad:
                raise ValueError(f"intrinsics: unknown key(s) {', '.join(bad)} (allowed: "
                                 f"{', '.join(INTRINSICS)})")
        self.loop = loop
        self.every = int(every)
        self.ground_truth = bool(ground_truth)
        self.world_pose = bool(world_pose)
        self.intrinsics = None if intrinsics is None else {k: float(v) for k, v in
                                                            intrinsics.items()}
        self.case = case_of(loop)
        self.name = name or self.case or "run"
        self.metadata = dict(metadata or {})
        self._N, self._n = loop.n_points, int(loop.robot.n_dof)
        self._all = trace_columns(self._N, self._n)
        self.columns = logged_columns(self._N, self._n, self.ground_truth, self.world_pose)
        self._keep = np.array([self._all.index(c) for c in self.columns], dtype=np.intp)
        self._buf = np.zeros((max(int(capacity), 2), len(self._all)))
        self._rows = 0  # rows kept
        self._calls = 0  # ticks recorded
        self._pending = False  # the last recorded tick sits in _buf[_rows], not kept yet
        self._last_meas = np.zeros((self._N, 2))
        self._have_meas = False
        self._eye = np.eye(4)
        self._s_star = loop.s_star
        self._view = loop.last_output  # the loop's output views (fixed for its lifetime)
        self._nq = int(loop.robot.nq)

    def __len__(self) -> int:
        """The number of rows :meth:`save` would write."""
        return self._rows + int(self._pending)

    def record(self, q: ArrayLike, s_meas: ArrayLike | None = None, *,
               s_true: ArrayLike | None = None, chi_true: ArrayLike | None = None,
               wMc: ArrayLike | None = None, q_dot_sent: ArrayLike | None = None) -> None:
        """Record the loop's last tick (call right after :meth:`ServoLoop.tick`).

        ``q`` is the configuration passed to the tick, ``s_meas`` the measurement passed to
        it (``None`` between frames: the last one is kept, as the simulator's ``xm_i``);
        ``s_true`` (N, 2) and ``chi_true`` (N,) are required with ``ground_truth``, ``wMc``
        (4, 4) with ``world_pose``. ``q_dot_sent`` is the velocity command the robot is
        executing (the last one sent, e.g. at 100 Hz; the trace's ``qd_j``, as the
        simulator's), by default this tick's integrated command. The time, the estimate and
        the diagnostics are the loop's.
        """
        v = self._view
        if s_meas is not None:
            self._last_meas[...] = _arr(s_meas, (self._N, 2), "s_meas")
            self._have_meas = True
        elif not self._have_meas:
            self._last_meas[...] = v.s_bar
            self._have_meas = True
        if self.ground_truth:
            if s_true is None or chi_true is None:
                raise ValueError("s_true, chi_true: required every record with "
                                 "ground_truth=True")
            s = _arr(s_true, (self._N, 2), "s_true")
            chi = _arr(chi_true, (self._N,), "chi_true")
        else:
            s, chi = v.s_bar, v.chi_hat  # placeholders: their columns are not written
        if self.world_pose:
            if wMc is None:
                raise ValueError("wMc: required every record with world_pose=True")
            pose = _arr(wMc, (4, 4), "wMc")
        else:
            pose = self._eye
        qv = _arr(q, (self._nq,), "q")
        qd = v.q_dot_cmd if q_dot_sent is None else _arr(q_dot_sent, (self._n,), "q_dot_sent")
        if self._rows + 1 >= self._buf.shape[0]:
            self._buf = np.concatenate([self._buf, np.zeros_like(self._buf)])
        K.trace_row(self._buf[self._rows], self.loop.t, s, self._s_star, chi, v.chi_hat,
                    v.diag_vector, pose, qv, qd, self._last_meas)
        keep = self._calls % self.every == 0
        self._calls += 1
        if keep:
            self._rows += 1
        self._pending = not keep

    def trace(self) -> dict[str, FloatArray]:
        """The logged columns (copies), as ``trace.csv`` holds them."""
        data = self._buf[:len(self)][:, self._keep]
        return {c: data[:, j].copy() for j, c in enumerate(self.columns)}

    def summary(self, end_reason: str = "completed", end_detail: str = "") -> dict[str, Any]:
        """The run's summary (the keys of a simulated run's, those that the logged columns
        support)."""
        if end_reason not in END_REASONS:
            raise ValueError(f"end_reason: {end_reason!r} is not one of "
                             f"{', '.join(END_REASONS)}")
        tr = self.trace()
        loop = self.loop
        z_hat0 = float(np.mean(1.0 / loop.chi_hat0))
        s = summary_of(self.name, self.case, z_hat0, tr, end_reason, end_detail,
                       loop.chi_hat0)
        gains = {k: float(v) for k, v in asdict(loop.controller.gains).items()
                 if isinstance(v, (int, float)) and not isinstance(v, bool)}
        s.update(run_metrics(tr, gains))
        s["s_star"] = self._s_star.tolist()
        s["writer"] = "RunLogger"
        return s

    def config(self) -> dict[str, dict[str, Any]]:
        """The configuration sections the loop knows, in the schema's names (partial)."""
        loop = self.loop
        ctl = loop.controller
        g = asdict(ctl.gains)
        ob = asdict(loop.observer)
        cfg: dict[str, dict[str, Any]] = {
            "run": {"case": self.case} if self.case else {},
            "gains": {k: g[k] for k in SCHEMA["gains"] if k in g},
            # the active term and the switch: the controller's choices and their gains
            "active": {"strategy": ctl.active.strategy, "speed_mps": g["speed_mps"],
                       "speed_gain": g["speed_gain"]},
            "switching": {"estimation_aware": ctl.switch.enabled,
                          "excitation_efolds": g["excitation_efolds"],
                          "excitation_fade": g["excitation_fade"],
                          "explore_nu": g["explore_nu"]},
            "observer": {k: ob[k] for k in SCHEMA["observer"] if k in ob},
        }
        if self.intrinsics:
            cfg["sensing"] = {k: (int(v) if SCHEMA["sensing"][k].type is int else v)
                              for k, v in self.intrinsics.items()}
        return {k: v for k, v in cfg.items() if v}

    def save(self, run_dir: str | Path, end_reason: str = "completed",
             end_detail: str = "") -> Path:
        """Write ``trace.csv``, ``summary.json``, ``config.toml`` and ``metadata.json`` into
        ``run_dir`` (created; the files vsasfm wrote there before are replaced, nothing else
        is touched; a file of one of these names that vsasfm did not write is refused with a
        :class:`~vsasfm.errors.ConfigError`, before anything is written: the output folder
        rules of :mod:`vsasfm.outdir`, as a run's). ``end_reason`` is one of
        :data:`~vsasfm.sim.types.END_REASONS`."""
        from ..outdir import output_folder

        summary = self.summary(end_reason, end_detail)
        with output_folder(run_dir, "run", True, entries=LOGGED_FILES, arg="run_dir",
                           force_opt=None) as stage:
            self._write(stage, summary)
        return Path(run_dir)

    def _write(self, out: Path, summary: dict[str, Any]) -> None:
        from .. import __version__

        write_trace_csv(out / "trace.csv", self.trace())
        write_json(out / "summary.json", summary)
        write_text_atomic(out / "config.toml", to_toml(self.config()))
        write_json(out / "metadata.json", {
            "writer": "vsasfm.RunLogger", "vsasfm_version": __version__, "name": self.name,
            "case": self.case, "n_points": self._N, "n_dof": self._n,
            "every": self.every, "ground_truth": self.ground_truth,
            "world_pose": self.world_pose, "columns": self.columns,
            "s_star": self._s_star.tolist(), "intrinsics": self.intrinsics,
            "depth_source": self.loop.depth_source,
            "strategy": self.loop.controller.strategy, "user": self.metadata})


__all__ = ["POSE_COLUMNS", "TRUTH_COLUMNS", "RunLogger", "case_of", "logged_columns"]
