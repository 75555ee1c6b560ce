"""A ``vsasfm run`` folder as the arrays a viewer draws (read once, for every exporter).

The camera pose is the robot's forward kinematics of the logged joints (``q``); the free
camera logs only its position and optical axis, so its frame is built from the axis with the
world's ``z`` as up (its roll about the axis is not logged). Pixels are those of the
(distorted) image: the normalized features through the run's lens and intrinsics.
"""

from __future__ import annotations

import errno
import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError

__all__ = ["RunView", "check_exportable", "export_file", "load_run_view"]


@dataclass(frozen=True)
class RunView:
    """The data of one run folder, at the trace's rows (``t``) unless noted."""

    run_dir: Path
    summary: dict[str, Any]
    trace: dict[str, np.ndarray]
    t: np.ndarray            # (T,) s
    poses: np.ndarray        # (T, 4, 4) wMc
    wMo: np.ndarray          # (4, 4) the target's frame
    intrinsics: Any          # CameraIntrinsics
    dist: np.ndarray         # (5,) plumb_bob
    s: np.ndarray            # (T, N, 2) true normalized features
    s_star: np.ndarray       # (N, 2)
    uv_meas: np.ndarray      # (T, N, 2) measured features, pixels (NaN: none)
    uv_star: np.ndarray      # (N, 2) desired features, pixels
    chi: np.ndarray          # (T, N) true inverse depths
    chi_hat: np.ndarray      # (T, N)
    q: np.ndarray            # (T, n)
    qd: np.ndarray           # (T, n) commanded joint velocities
    video: Path | None       # camera.mp4 of an image run
    fps: float
    control_hz: int

    def capture_time(self, k: int) -> float:
        """Capture time of frame ``k``: tick ``ceil(k control_hz / fps)`` (the sensor's)."""
        r = Fraction(k * self.control_hz) / Fraction(self.fps).limit_denominator(10_000)
        return float(-((-r.numerator) // r.denominator)) / self.control_hz

    def frames(self) -> Iterator[tuple[float, np.ndarray]]:
        """``(capture time, RGB frame)`` of every frame of ``camera.mp4`` (none without)."""
        if self.video is None:
            return
        import imageio.v2 as iio

        def unreadable(exc: BaseException) -> ConfigError:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            return ConfigError(f"RUN_DIR: {self.video}: cannot be read, truncated or corrupt "
                               f"({first or type(exc).__name__}); nothing was exported")

        try:
            rd = iio.get_reader(str(self.video), format="FFMPEG")
        except (OSError, ValueError, RuntimeError) as exc:
            raise unreadable(exc) from None
        try:
            it = enumerate(rd.iter_data())
            while True:
                try:
                    k, frame = next(it)
                except StopIteration:
                    return
                except (OSError, ValueError, RuntimeError) as exc:
                    raise unreadable(exc) from None
                yield self.capture_time(k), np.asarray(frame)
        finally:
            rd.close()


@contextmanager
def export_file(out: str | Path, opt: str, staged: bool = True) -> Iterator[Path]:
    """The path an exporter writes ``out`` at (the one staging tail of every exporter):
    with ``staged``, through :func:`vsasfm.outdir.output_file` (checked and locked first,
    written in a staging folder, renamed into place complete; a file vsasfm did not write
    is never overwritten; on any failure or signal nothing at ``out`` changes); without,
    ``out`` itself (a path inside an output that is itself being staged: ``vsasfm run
    --mcap``)."""
    if not staged:
        with _writer_errors(Path(out), opt):
            yield Path(out)
        return
    from ..outdir import output_file

    with output_file(out, opt) as tmp, _writer_errors(tmp, opt):
        yield tmp


@contextmanager
def _writer_errors(path: Path, opt: str) -> Iterator[None]:
    """A writer library's failure (the Foxglove SDK and Rerun raise a plain ``RuntimeError``
    on a full disk) as the :class:`OSError` of ``path`` it is: the output is not written
    (:mod:`vsasfm.outdir` makes it one line, nothing changed)."""
    try:
        yield
    except RuntimeError as exc:
        if type(exc) is not RuntimeError:  # vsasfm's own (OutputError, SensingError...)
            raise
        raise OSError(errno.EIO, f"the {opt.lstrip('-')} writer failed ({exc})",
                      str(path)) from None


def _rot_from_axis(z: np.ndarray) -> np.ndarray:
    z = z / np.linalg.norm(z)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def check_exportable(cfg: Any, what: str) -> None:
    """A :class:`ConfigError` (``what`` begins it) for a configuration the viewers cannot
    draw: a run of the primitive engine (a sphere, a cylinder, spherical points)."""
    from ..sim.config import typed
    from ..sim.engines.primitive import is_primitive

    if is_primitive(cfg):
        sc = typed(cfg).scene
        kind = (f"scene.target = {sc.target!r}" if sc.target in ("sphere", "cylinder")
                else "scene.projection = 'spherical'")
        raise ConfigError(f"{what} of the primitive engine ({kind}): the viewers draw point "
                          "targets under the perspective projection only; spheres, cylinders "
                          "and spherical points are not exported yet (docs/viewing.md)")


def load_run_view(run_dir: str | Path) -> RunView:
    """The :class:`RunView` of a ``vsasfm run`` folder (checked as ``vsasfm plot`` does)."""
    from ..core import kernels as K
    from ..experiments.io import check_results_folder, read_trace_csv
    from ..outdir import read_marker
    from ..sim.config import load, typed
    from ..sim.scene import build_scene, calibration_of, intrinsics_of

    run_dir = Path(run_dir)
    m = read_marker(run_dir) if run_dir.is_dir() else None
    if m is not None and m["kind"] not in ("run", "paper"):  # (plot's wording: "figures")
        raise ConfigError(f"RUN_DIR: {run_dir} is a vsasfm {m['kind']} output: nothing to "
                          "export (allowed: a `vsasfm run` output folder)")
    if check_results_folder(run_dir) != "run":
        raise ConfigError(f"RUN_DIR: {run_dir} is a paper folder (allowed: a `vsasfm run` "
                          "output folder; export one of its runs, e.g. RUN_DIR/case1)")
    try:  # the keys a run written by an older vsasfm does not have: their defaults
        cfg = typed(load(run_dir / "config.toml"))
    except ConfigError as exc:
        raise ConfigError(f"RUN_DIR: {run_dir / 'config.toml'}: {exc}") from None
    check_exportable(cfg, f"RUN_DIR: {run_dir} is a run")
    summary = json.loads((run_dir / "summary.json").read_text())
    tr = read_trace_csv(run_dir / "trace.csv")
    scene = build_scene(cfg)
    robot = scene.robot
    Ki = intrinsics_of(cfg)
    cal = calibration_of(cfg)
    dist = cal.dist_array if cal is not None else np.zeros(5)
    N = scene.points_w.shape[0]
    n = robot.n_dof
    t = tr["t"]
    T = t.size
    need = ([f"{a}{i}" for a in ("x", "y", "chi", "chi_hat") for i in range(N)]
            + [f"{a}{j}" for a in ("q", "qd") for j in range(n)]
            + ["nu", "nu_meas", "z_norm", "sigma2", "lambda", "phase"]
            + (["px", "py", "pz", "ax", "ay", "az"] if robot.name == "free" else []))
    missing = [c for c in need if c not in tr]
    if missing:
        raise ConfigError(f"RUN_DIR: {run_dir / 'trace.csv'} has no column(s) "
                          f"{', '.join(map(repr, missing[:8]))}"
                          f"{' ...' if len(missing) > 8 else ''} (allowed: the trace of the "
                          f"run its config.toml describes: {N} points, robot "
                          f"{robot.name!r} with {n} joints)")

    def col(fmt: str, m: int) -> np.ndarray:
        return np.column_stack([tr[fmt.format(i)] for i in range(m)]) if m else np.zeros((T, 0))

    def pixels(s: np.ndarray) -> np.ndarray:
        out = np.full_like(s, np.nan)
        for k in range(s.shape[0]):
            if np.all(np.isfinite(s[k])):
                sd = np.empty_like(s[k])
                K.distort_points_into(np.ascontiguousarray(s[k]), dist, sd)
                out[k] = Ki.normalized_to_pixel(sd)
        return out

    s = np.stack([col("x{}", N), col("y{}", N)], axis=2)
    sm = (np.stack([col("xm{}", N), col("ym{}", N)], axis=2)
          if all(f"xm{i}" in tr for i in range(N)) else s)
    q = col("q{}", n)
    poses = np.empty((T, 4, 4))
    for k in range(T):
        if robot.name != "free":
            poses[k] = robot.camera_pose(q[k, :robot.nq])
        else:
            M = np.eye(4)
            M[:3, 3] = [tr["px"][k], tr["py"][k], tr["pz"][k]]
            M[:3, :3] = _rot_from_axis(np.array([tr["ax"][k], tr["ay"][k], tr["az"][k]]))
            poses[k] = M
    video = run_dir / "camera.mp4"
    s_star = np.ascontiguousarray(scene.s_star, dtype=np.float64)
    return RunView(run_dir=run_dir, summary=summary, trace=tr, t=t, poses=poses,
                   wMo=np.asarray(scene.wMo), intrinsics=Ki, dist=dist, s=s, s_star=s_star,
                   uv_meas=pixels(sm), uv_star=pixels(s_star[None])[0], chi=col("chi{}", N),
                   chi_hat=col("chi_hat{}", N), q=q, qd=col("qd{}", n),
                   video=video if video.is_file() else None, fps=float(cfg.sensing.fps),
                   control_hz=int(cfg.run.control_hz))
