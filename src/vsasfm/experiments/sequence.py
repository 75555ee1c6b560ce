"""Recorded sequences: the data of one experiment, replayed by the standalone depth estimator.

A *sequence* is a folder a user fills from a real experiment (or :func:`record` fills from a
simulated run); :func:`estimate` runs the dot tracker (images) and the standalone
:class:`vsasfm.estimation.DepthEstimator` ([P] Eq. (2) with the loop's between-frames
predictor) on it. The format is described in ``docs/sequences.md``; in short::

    SEQ/
      sequence.toml        manifest (below)
      calibration.yaml     the camera: OpenCV FileStorage YAML/XML or ROS camera_info YAML
      target.toml          [scene] target keys (as in a configuration) + [first_frame] uv_px
      images.csv, images/  t,file  + PNG images           (features.kind = "images")
      points.csv           t,u0,v0,u1,v1,...  pixels       (features.kind = "points")
      twists.csv           t,vx,vy,vz,wx,wy,wz  camera frame (motion.kind = "twists")
      joints.csv           t,q0..,qd0..  + [motion] robot  (motion.kind = "joints")
      ground_truth.csv     t,Z0..  true depths (m), optional
      live_estimates.csv   t,Z_hat0..  the estimates of the run that recorded it (optional)

Times are seconds on one clock. A frame is timestamped at *capture*; it reaches the
estimator ``sequence.latency_s`` later (the first motion sample at or after
``t + latency_s``) and is moved forward over its age (the loop's latency compensation).
Pixels are those of the (distorted) image; they are undistorted with the calibration when
``camera.undistort`` (default true).

Faults (each a :class:`vsasfm.errors.ConfigError`, exit 2, naming the file and the row,
unless documented as a skip): a missing image file (or ``--skip-missing``: the frame is
skipped and listed in the summary); timestamps not strictly increasing; a gap between two
frames longer than ``sequence.max_gap_s`` (default 5 median frame periods) is *not* an
error: the estimator predicts across it and the summary lists it; frames after the end of
the motion file (a twist file shorter than the images) or before its start are skipped and
counted in the summary (``frames_outside_motion``), with a warning on stderr.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..estimation.estimator import DepthEstimator
from ..estimation.observer import ActiveSfMObserver
from ..features.points import FloatArray
from ..sim.config import MIN_DEPTH_M, CfgLike, defaults, merge, read_toml, to_toml, typed
from .io import write_image, write_json, write_text_atomic

__all__ = ["FORMAT", "SequenceError", "check_sequence", "estimate", "read_sequence",
           "record", "record_into", "write_image_index", "write_manifest",
           "write_sequence_files"]

FORMAT = "vsasfm-sequence"
VERSION = 1
_WRITTEN_BY = "vsasfm record"


class SequenceError(ConfigError):
    """A sequence folder that cannot be read (names the file, the field or the row)."""


# ----------------------------------------------------------------------------- CSV helpers
def _write_csv(path: Path, header: list[str], rows: FloatArray, fmt: str = "%.17g") -> None:
    tmp = path.with_name(path.name + ".tmp")
    np.savetxt(tmp, np.asarray(rows, dtype=np.float64).reshape(len(rows), len(header)),
               delimiter=",", header=",".join(header), comments="", fmt=fmt)
    tmp.replace(path)


def _csv_text(path: Path) -> io.StringIO:
    """The text of a CSV file of a sequence (UTF-8; a byte-order mark, as a spreadsheet
    writes, is dropped), or a :class:`SequenceError` naming the file: not UTF-8 text, a NUL
    byte (a binary file)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise SequenceError(f"{path}: cannot read it ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SequenceError(f"{path}: not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
                            f"{exc.start}; allowed: a CSV text file)") from None
    if "\x00" in text:
        raise SequenceError(f"{path}: a NUL byte at offset {text.index(chr(0))} (a binary "
                            "file; allowed: a CSV text file)")
    return io.StringIO(text, newline="")


def _read_csv(path: Path, want: list[str] | None = None, prefix: str = "",
              finite: bool = True) -> tuple[list[str], FloatArray]:
    """``(header, rows)`` of a numeric CSV file; ``finite``: every value must be finite (the
    first non-finite one is named by its line and column)."""
    if not path.is_file():
        raise SequenceError(f"{path}: no such file")
    with _csv_text(path) as fh:
        rd = csv.reader(fh)
        try:
            header = [h.strip() for h in next(rd)]
        except StopIteration:
            raise SequenceError(f"{path}: empty file (expected a header row)") from None
        if want is not None and header[:len(want)] != want:
            raise SequenceError(f"{path}: header {','.join(header)!r}; expected "
                                f"{','.join(want)}{prefix}")
        rows = []
        for i, cells in enumerate(rd, start=2):
            if not cells or all(not c.strip() for c in cells):
                continue
            if len(cells) != len(header):
                raise SequenceError(f"{path}: line {i}: {len(cells)} values, the header has "
                                    f"{len(header)}")
            try:
                rows.append([float(c) for c in cells])
            except ValueError:
                raise SequenceError(f"{path}: line {i}: not a number in {cells!r}") from None
    data = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    if finite and not np.all(np.isfinite(data)):
        r, c = (int(x[0]) for x in np.nonzero(~np.isfinite(data)))
        raise SequenceError(f"{path}: line {_line_of(path, r)}: {header[c]} = "
                            f"{float(data[r, c])!r} (allowed: a finite number)")
    return header, data


def _line_of(path: Path, row: int) -> int:
    """The line number of data row ``row`` (blank lines skipped, as :func:`_read_csv`)."""
    k = -1
    with _csv_text(path) as fh:
        for i, line in enumerate(fh, start=1):
            if i == 1 or not line.strip().strip(","):
                continue
            k += 1
            if k == row:
                return i
    return row + 2


def _increasing(path: Path, t: FloatArray) -> None:
    if t.size == 0:
        raise SequenceError(f"{path}: no rows")
    if not np.all(np.isfinite(t)):
        raise SequenceError(f"{path}: non-finite timestamp at line "
                            f"{int(np.flatnonzero(~np.isfinite(t))[0]) + 2}")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = int(bad[0])
        raise SequenceError(f"{path}: timestamps must increase strictly: line {i + 3} has "
                            f"t = {float(t[i + 1])!r} after t = {float(t[i])!r}")


# ----------------------------------------------------------------------------- reading
def _toml(p: Path) -> dict[str, Any]:
    """A TOML file of a sequence, or a :class:`SequenceError` naming it (not readable, not
    UTF-8, not TOML: :func:`vsasfm.sim.config.read_toml`'s checks)."""
    try:
        return read_toml(p, str(p))
    except SequenceError:
        raise
    except ConfigError as exc:
        raise SequenceError(str(exc).replace(f"{p}: {p} is ", f"{p}: ", 1)) from None


def _manifest(seq: Path) -> dict[str, Any]:
    p = seq / "sequence.toml"
    if not p.is_file():
        raise SequenceError(f"{seq}: not a sequence folder (no sequence.toml; see "
                            "docs/sequences.md)")
    m = _toml(p)
    s = m.get("sequence", {})
    if s.get("format") != FORMAT:
        raise SequenceError(f"{p}: sequence.format: expected {FORMAT!r}, got "
                            f"{s.get('format')!r}")
    v = s.get("version", VERSION)
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= VERSION:
        raise SequenceError(f"{p}: sequence.version: {v!r} (allowed: 1 to {VERSION}; a newer "
                            "version is written by a newer vsasfm)")
    for sec in ("camera", "features", "motion", "target"):
        if not isinstance(m.get(sec), dict):
            raise SequenceError(f"{p}: [{sec}]: missing table")
    return m


def _field(m: dict[str, Any], sec: str, key: str, allowed: str, default: Any = None) -> Any:
    v = m.get(sec, {}).get(key, default)
    if v is None:
        raise SequenceError(f"sequence.toml: {sec}.{key}: missing (allowed: {allowed})")
    return v


def _file(seq: Path, m: dict[str, Any], sec: str, key: str, default: str) -> Path:
    v = m.get(sec, {}).get(key, default)
    if not isinstance(v, str) or not v:
        raise SequenceError(f"sequence.toml: {sec}.{key}: expected a file name, got {v!r}")
    p = Path(v).expanduser()
    return p if p.is_absolute() else seq / p


def _check_order(path: Path, uv: FloatArray, P: FloatArray) -> None:
    """``first_frame.uv_px`` must be the target's points in the target's order: for a planar
    target of 4 or more points, the plane-to-image homography through them must keep every
    point on one side of the camera (a wrong order -- two points swapped -- folds the
    polygon, which no camera sees)."""
    N = P.shape[0]
    if N < 4:
        return
    c = P - P.mean(axis=0)
    _, sv, vt = np.linalg.svd(c)
    if sv[2] > 1e-9 * max(sv[0], 1e-300):
        return  # not planar: no homography to check against
    xy = c @ vt[:2].T
    A = []
    for (x, y), (u, v) in zip(xy, uv, strict=True):
        A.append([-x, -y, -1, 0, 0, 0, u * x, u * y, u])
        A.append([0, 0, 0, -x, -y, -1, v * x, v * y, v])
    _, _, vh = np.linalg.svd(np.asarray(A))
    H = vh[-1].reshape(3, 3)
    w = (np.column_stack([xy, np.ones(N)]) @ H.T)[:, 2]
    proj = (np.column_stack([xy, np.ones(N)]) @ H.T)
    spread = float(np.ptp(uv, axis=0).max()) or 1.0
    ok = bool(np.all(w > 0) or np.all(w < 0))
    if ok and N > 4:
        err = np.abs(proj[:, :2] / proj[:, 2:3] - uv).max()
        ok = bool(err < 0.1 * spread)
    if not ok:
        raise SequenceError(f"{path}: first_frame.uv_px: the {N} pixels are not the target's "
                            "points in the target's order (no camera sees the target so: "
                            "two points swapped?); list them in the order of the target's "
                            "points")


def _check_first(path: Path, given: FloatArray, measured: FloatArray) -> None:
    """The first frame's measured points must be where ``first_frame.uv_px`` says, each the
    nearest to its own given pixel (else the dots are identified in another order)."""
    d = np.linalg.norm(given[:, None, :] - measured[None, :, :], axis=2)
    near = np.argmin(d, axis=1)
    sep = np.linalg.norm(given[:, None, :] - given[None, :, :], axis=2)
    sep[np.diag_indices_from(sep)] = np.inf
    tol = 0.5 * float(sep.min()) if given.shape[0] > 1 else np.inf
    bad = [i for i in range(given.shape[0]) if near[i] != i or d[i, i] > tol]
    if bad and given.shape[0] > 1:
        i = bad[0]
        raise SequenceError(f"{path}: first_frame.uv_px: point {i} is given at "
                            f"({given[i, 0]:.1f}, {given[i, 1]:.1f}) px but the first frame "
                            f"has it at ({measured[i, 0]:.1f}, {measured[i, 1]:.1f}) px, "
                            f"nearer to point {int(near[i])}'s (allowed: within "
                            f"{tol:.1f} px, half the smallest distance between the points)")


def _target(path: Path) -> tuple[int, FloatArray | None, dict[str, Any]]:
    """``(N, first-frame uv or None, scene keys)`` of a target.toml."""
    if not path.is_file():
        raise SequenceError(f"{path}: no such file (the target description)")
    data = _toml(path)
    scene = data.get("scene")
    if not isinstance(scene, dict):
        raise SequenceError(f"{path}: [scene]: missing (the target keys of a configuration: "
                            "target, side_m / size_m / points_m)")
    try:
        uv_raw = data.get("first_frame", {}).get("uv_px")
        np.asarray(uv_raw, dtype=np.float64) if uv_raw is not None else None
    except (TypeError, ValueError):
        raise SequenceError(f"{path}: first_frame.uv_px: expected [u, v] pixel pairs, got "
                            f"{str(uv_raw)[:60]}") from None
    try:
        cfg = typed(merge(defaults(), {"scene": scene}))
    except ConfigError as exc:
        raise SequenceError(f"{path}: {exc}") from None
    from ..sim.scene import target_points

    N = int(target_points(cfg.scene).shape[0])
    uv = data.get("first_frame", {}).get("uv_px")
    if uv is not None:
        a = np.asarray(uv, dtype=np.float64)
        if a.shape != (N, 2) or not np.all(np.isfinite(a)):
            raise SequenceError(f"{path}: first_frame.uv_px: expected {N} [u, v] pixels (the "
                                f"target's points in the first image), got shape {a.shape}")
        _check_order(path, a, target_points(cfg.scene))
        uv = a
    return N, uv, scene


def read_sequence(seq: str | Path, skip_missing: bool = False) -> dict[str, Any]:
    """Everything :func:`estimate` needs, validated (see the module docstring for faults)."""
    from ..vision.calibration import load_calibration

    seq = Path(seq)
    m = _manifest(seq)
    lat_v = m["sequence"].get("latency_s", 0.0)
    latency = float(lat_v) if isinstance(lat_v, (int, float)) else math.nan
    if not (latency >= 0.0 and math.isfinite(latency)):
        raise SequenceError(f"sequence.toml: sequence.latency_s: {lat_v!r} (allowed: a number "
                            ">= 0, seconds)")
    cal = load_calibration(_file(seq, m, "camera", "calibration", "calibration.yaml"))
    undistort = m["camera"].get("undistort", True)
    if not isinstance(undistort, bool):
        raise SequenceError("sequence.toml: camera.undistort: expected true or false")
    N, uv0, scene = _target(_file(seq, m, "target", "file", "target.toml"))
    out: dict[str, Any] = {"dir": seq, "manifest": m, "latency_s": latency, "calibration": cal,
                           "undistort": undistort, "n_points": N, "first_uv": uv0,
                           "scene": scene, "skipped_missing": []}
    kind = _field(m, "features", "kind", "'images' or 'points'")
    if kind == "images":
        idx = _file(seq, m, "features", "index", "images.csv")
        if not idx.is_file():
            raise SequenceError(f"{idx}: no such file (features.index: t,file)")
        with _csv_text(idx) as fh:
            rd = csv.reader(fh)
            header = [h.strip() for h in next(rd, [])]
            if header[:2] != ["t", "file"]:
                raise SequenceError(f"{idx}: header {','.join(header)!r}; expected t,file")
            ts, files = [], []
            for i, cells in enumerate(rd, start=2):
                if not cells:
                    continue
                try:
                    t = float(cells[0])
                except (ValueError, IndexError):
                    raise SequenceError(f"{idx}: line {i}: bad timestamp {cells!r}") from None
                f = idx.parent / cells[1].strip()
                if not f.is_file():
                    if skip_missing:
                        out["skipped_missing"].append(cells[1].strip())
                        continue
                    raise SequenceError(f"{idx}: line {i}: missing image {cells[1].strip()!r} "
                                        "(use --skip-missing to skip missing frames)")
                ts.append(t)
                files.append(f)
        t_img = np.array(ts, dtype=np.float64)
        _increasing(idx, t_img)
        out.update(kind="images", t_frames=t_img, files=files)
    elif kind == "points":
        pth = _file(seq, m, "features", "points", "points.csv")
        want = ["t"] + [f"{c}{i}" for i in range(N) for c in ("u", "v")]
        _, data = _read_csv(pth, want, f" ({N} points of {seq / 'target.toml'})",
                            finite=False)
        _increasing(pth, data[:, 0])
        if not np.all(np.isfinite(data[:, 1:])):
            r = int(np.flatnonzero(~np.all(np.isfinite(data[:, 1:]), axis=1))[0])
            raise SequenceError(f"{pth}: line {_line_of(pth, r)}: a point is not seen "
                                "(not a finite number)")
        W, H = cal.intrinsics.width, cal.intrinsics.height
        lim = np.tile([W, H], N)
        off = (data[:, 1:] < -lim) | (data[:, 1:] > 2 * lim)
        if np.any(off):
            r, c = (int(x[0]) for x in np.nonzero(off))
            raise SequenceError(f"{pth}: line {_line_of(pth, r)}: {want[c + 1]} = "
                                f"{float(data[r, c + 1])!r} px is not a pixel of the {W}x{H} image "
                                f"of the calibration (allowed: {-W if c % 2 == 0 else -H} to "
                                f"{2 * W if c % 2 == 0 else 2 * H} px: the image and its own "
                                "size around it)")
        out.update(kind="points", t_frames=data[:, 0].copy(),
                   uv=data[:, 1:].reshape(-1, N, 2).copy())
        if uv0 is not None:
            _check_first(_file(seq, m, "target", "file", "target.toml"), uv0, out["uv"][0])
    else:
        raise SequenceError(f"sequence.toml: features.kind: {kind!r} (allowed: 'images', "
                            "'points')")
    mk = _field(m, "motion", "kind", "'twists' or 'joints'")
    if mk == "twists":
        p = _file(seq, m, "motion", "file", "twists.csv")
        _, d = _read_csv(p, ["t", "vx", "vy", "vz", "wx", "wy", "wz"])
        _increasing(p, d[:, 0])
        out.update(t_motion=d[:, 0].copy(), twists=np.ascontiguousarray(d[:, 1:7]))
    elif mk == "joints":
        p = _file(seq, m, "motion", "file", "joints.csv")
        robot = _robot(m, seq)
        n = int(robot.nq)
        want = ["t"] + [f"q{j}" for j in range(n)] + [f"qd{j}" for j in range(robot.n_dof)]
        _, d = _read_csv(p, want, f" (robot {robot.name!r}: nq = {n})")
        _increasing(p, d[:, 0])
        U = np.empty((d.shape[0], 6))
        for k in range(d.shape[0]):
            U[k] = robot.camera_jacobian(d[k, 1:1 + n]) @ d[k, 1 + n:]
        out.update(t_motion=d[:, 0].copy(), twists=U)
    else:
        raise SequenceError(f"sequence.toml: motion.kind: {mk!r} (allowed: 'twists', "
                            "'joints')")
    gp = _file(seq, m, "ground_truth", "file", "ground_truth.csv")
    if gp.is_file():
        _, d = _read_csv(gp, ["t"] + [f"Z{i}" for i in range(N)])
        _increasing(gp, d[:, 0])
        if np.any(d[:, 1:] <= 0.0):
            r = int(np.flatnonzero(np.any(d[:, 1:] <= 0.0, axis=1))[0])
            raise SequenceError(f"{gp}: line {_line_of(gp, r)}: a depth <= 0 (allowed: "
                                "depths > 0 m, the points in front of the camera)")
        out.update(gt_t=d[:, 0].copy(), gt_Z=d[:, 1:].copy())
    lp = _file(seq, m, "live", "file", "live_estimates.csv")
    if lp.is_file():  # the live run's estimates: compared where finite
        _, d = _read_csv(lp, ["t"] + [f"Z_hat{i}" for i in range(N)], finite=False)
        out.update(live_t=d[:, 0].copy(), live_Z=d[:, 1:].copy())
    est = m.get("estimator", {})
    try:
        out["observer"] = ActiveSfMObserver(**{k: est[k] for k in (
            "alpha", "h_mode", "h_min", "h_const", "integrator") if k in est})
    except (TypeError, ValueError) as exc:
        raise SequenceError(f"sequence.toml: [estimator]: {exc}") from None
    out["z_hat0"] = est.get("z_hat0_m", 0.2)
    check_sequence(out)
    return out


def check_sequence(sq: dict[str, Any]) -> None:
    """The checks of an in-memory sequence (from :func:`read_sequence` or another reader)
    that do not depend on its files: the initial depth guess, the latency against the
    motion's span, finite twists and times. A :class:`SequenceError` naming the key."""
    z0 = sq.get("z_hat0", 0.2)
    if isinstance(z0, bool) or not isinstance(z0, (int, float)) or not (
            math.isfinite(z0) and MIN_DEPTH_M <= z0 <= 1e6):
        raise SequenceError(f"sequence.toml: estimator.z_hat0_m: {z0!r} (allowed: a number "
                            f"> 0, at least {MIN_DEPTH_M:g}, and <= 1e6, metres: the initial "
                            "depth guess)")
    sq["z_hat0"] = float(z0)
    tm, U = np.asarray(sq["t_motion"]), np.asarray(sq["twists"])
    if tm.size == 0 or not np.all(np.isfinite(tm)) or not np.all(np.isfinite(U)):
        raise SequenceError(f"{sq.get('dir', 'sequence')}: the motion has non-finite times "
                            "or twists (allowed: finite numbers)")
    lat = float(sq.get("latency_s", 0.0))
    span = float(tm[-1] - tm[0])
    if lat > 0.0 and lat >= span:
        raise SequenceError(f"sequence.toml: sequence.latency_s: {lat!r} s is not shorter "
                            f"than the motion ({span:.6g} s): no frame would reach the "
                            "estimator (allowed: a latency < the motion's span)")


def _robot(m: dict[str, Any], seq: Path) -> Any:
    from ..robots import make_robot

    mo = m["motion"]
    name = mo.get("robot")
    if name in ("gantry", "afma6"):
        return make_robot("gantry")
    if name == "urdf":
        path, frame = mo.get("urdf"), mo.get("camera_frame")
        if not path or not frame:
            raise SequenceError("sequence.toml: motion.urdf and motion.camera_frame: required "
                                "by motion.robot = 'urdf'")
        if not isinstance(path, str) or not isinstance(frame, str):
            raise SequenceError("sequence.toml: motion.urdf and motion.camera_frame: expected "
                                "strings (a URDF file, relative to the sequence folder, or "
                                "package:NAME; a frame name)")
        if not path.startswith("package:"):  # relative to the sequence folder, as every file
            up = Path(path).expanduser()
            path = str(up if up.is_absolute() else seq / up)
        try:
            return make_robot("urdf", urdf_path=path, camera_frame=frame)
        except ImportError as exc:
            raise SequenceError(f"sequence.toml: motion.robot = 'urdf' needs Pinocchio "
                                f"({exc})") from None
        except ValueError as exc:  # the URDF's own errors (the file, the frame)
            key = {"camera_frame": "motion.camera_frame"}.get(getattr(exc, "arg", ""),
                                                              "motion.urdf")
            raise SequenceError(f"sequence.toml: {key}: {exc}") from None
    raise SequenceError(f"sequence.toml: motion.robot: {name!r} (allowed: 'gantry', 'urdf' "
                        "with motion.urdf and motion.camera_frame) for motion.kind = 'joints'")


# ----------------------------------------------------------------------------- estimate
def _measure_frames(sq: dict[str, Any]) -> FloatArray:
    """Normalized (undistorted if ``camera.undistort``) features of every frame (F, N, 2)."""
    from ..vision.calibration import undistort_pixels

    cal = sq["calibration"]
    K = cal.intrinsics
    N = sq["n_points"]
    if sq["kind"] == "images":
        import cv2

        from ..vision.tracker import DotTracker, FeatureLostError

        uv_all = np.empty((len(sq["files"]), N, 2))
        tags = sq["scene"].get("target") == "apriltag"
        tr: Any
        if tags:  # AprilTag corners: identified by tag id and corner index, no first_uv
            from ..vision.apriltag import TagTracker

            tr = TagTracker(list(sq["scene"].get("tag_ids", [0])))
        else:
            tr = DotTracker(N)
        for f, path in enumerate(sq["files"]):
            img = (path.image if hasattr(path, "image")  # a frame held in memory (a bag)
                   else cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))
            if img is None:
                raise SequenceError(f"{path}: not a readable image")
            if img.shape[:2] != (K.height, K.width):  # the intrinsics are pixels of that size
                raise SequenceError(f"{path}: frame {f}: a {img.shape[1]}x{img.shape[0]} "
                                    f"image, the calibration is for {K.width}x{K.height} "
                                    "(allowed: a calibration of the images' own size)")
            try:
                if f == 0 and tags:
                    uv_all[f] = tr.initialize(img)
                elif f == 0:
                    if sq["first_uv"] is None:
                        raise SequenceError("target.toml: first_frame.uv_px: required with "
                                            "images (where the target's points are in the "
                                            "first image, in the target's order)")
                    uv_all[f] = tr.initialize(img, sq["first_uv"])
                else:
                    uv_all[f] = tr.track(img)
            except FeatureLostError as exc:
                what = "a tag" if tags else "a dot"
                raise SequenceError(f"{path}: frame {f}: {what} is lost ({exc})") from None
            except ValueError as exc:
                raise SequenceError(f"{path}: frame {f}: cannot identify the {N} dots "
                                    f"({exc})") from None
    else:
        uv_all = sq["uv"]
    s = np.empty_like(uv_all)
    for f in range(uv_all.shape[0]):
        if cal.distorts and sq["undistort"]:
            s[f] = undistort_pixels(uv_all[f], K, cal.dist_array)
        else:
            s[f] = K.pixel_to_normalized(uv_all[f])
    return s


#: The top-level entries of an estimate output.
ESTIMATE_FILES = ("estimates.csv", "summary.json", "figures")


def estimate(seq: str | Path | dict[str, Any], out: str | Path, every: int = 10,
             skip_missing: bool = False, figure: bool = True,
             warn: Callable[[str], None] | None = None, force: bool = False) -> dict[str, Any]:
    """Run the tracker and the standalone estimator on a sequence; write ``estimates.csv``
    (``t``, ``Z_hat_i``, ``chi_hat_i`` at every ``every``-th motion sample and the last),
    ``summary.json`` and ``figures/depths.png`` into ``out`` (:func:`vsasfm.outdir.
    output_folder`: staged, swapped in complete). Returns the summary. An estimate that
    turns non-finite (data the estimator cannot follow) is an error naming the time."""
    from ..outdir import check_output_folder, output_folder

    warn = warn if warn is not None else (lambda msg: print(f"vsasfm: warning: {msg}",
                                                             file=sys.stderr))
    check_output_folder(out, "estimate", force, entries=ESTIMATE_FILES,
                        force_opt=None)  # before reading
    if isinstance(seq, dict):  # an in-memory sequence (another reader's)
        sq = seq
        check_sequence(sq)
    else:
        sq = read_sequence(seq, skip_missing)
    N = sq["n_points"]
    tm, U = sq["t_motion"], sq["twists"]
    tf = sq["t_frames"]
    lat = sq["latency_s"]
    inside = (tf >= tm[0] - 1e-9) & (tf + lat <= tm[-1] + 1e-9)
    n_out = int(np.count_nonzero(~inside))
    if n_out:
        warn(f"{n_out} frame(s) outside the motion file's time span "
             f"[{tm[0]:.6g}, {tm[-1]:.6g}] s skipped (e.g. a twist file shorter than the images)")
    if not np.any(inside):
        raise SequenceError(f"{sq['dir']}: no frame inside the motion file's time span "
                            f"[{tm[0]:.6g}, {tm[-1]:.6g}] s")
    s_all = _measure_frames(sq)
    keep = np.flatnonzero(inside)
    if keep.size < 2:
        warn("one frame inside the motion file's time span: the estimate is the depth prior "
             "carried along by the motion, no later frame corrects it (allowed: 2 frames or "
             "more for an estimate)")
    tf_k, s_k = tf[keep], s_all[keep]
    dtf = np.diff(tf_k)
    gap_v = sq["manifest"]["sequence"].get(
        "max_gap_s", 5.0 * float(np.median(dtf)) if dtf.size else math.inf)
    if isinstance(gap_v, bool) or not isinstance(gap_v, (int, float)) or not gap_v > 0:
        raise SequenceError(f"sequence.toml: sequence.max_gap_s: {gap_v!r} (allowed: a number "
                            "> 0, seconds)")
    max_gap = float(gap_v)
    gaps = [[float(tf_k[i]), float(tf_k[i + 1])] for i in np.flatnonzero(dtf > max_gap)]
    if gaps:
        warn(f"{len(gaps)} gap(s) between frames longer than {max_gap:.4g} s: the estimator "
             f"predicts across them (first: {gaps[0][0]:.6g} -> {gaps[0][1]:.6g} s)")
    est = DepthEstimator(N, sq["observer"], z_hat0=sq["z_hat0"])
    # the first motion sample at or after each frame's arrival
    arrive = np.searchsorted(tm, tf_k + lat - 1e-9, side="left")
    nxt = 0
    rows = []
    k_first = int(np.searchsorted(tm, tf_k[0] - 1e-9, side="left"))
    last = tm.shape[0] - 1
    for k in range(k_first, tm.shape[0]):
        sm, delay = None, 0.0
        if k == k_first:  # start on the first frame (the loop starts on the first capture)
            sm = s_k[0]
        while nxt < keep.size and arrive[nxt] <= k:
            sm, delay = s_k[nxt], max(0.0, float(tm[k] - tf_k[nxt]))
            nxt += 1
        chi = est.update(float(tm[k]), sm, U[k], meas_delay=delay)
        if (k - k_first) % every == 0 or k == last:
            rows.append(np.concatenate([[tm[k]], 1.0 / chi, chi]))
    R = np.array(rows)
    bad = ~np.all(np.isfinite(R), axis=1)
    if np.any(bad):
        t_bad = float(R[int(np.flatnonzero(bad)[0]), 0])
        raise SequenceError(f"{sq['dir']}: the depth estimate is not finite from t = "
                            f"{t_bad:.6g} s (the frames and the motion disagree: check the "
                            "pixels, the twists, their units and the calibration)")
    with output_folder(out, "estimate", force, entries=ESTIMATE_FILES,
                       force_opt=None) as stage:
        return _write_estimate(stage, R, N, sq, tf, keep, n_out, gaps, max_gap, lat, figure)


def _write_estimate(outd: Path, R: FloatArray, N: int, sq: dict[str, Any], tf: FloatArray,
                    keep: Any, n_out: int, gaps: list[list[float]], max_gap: float,
                    lat: float, figure: bool) -> dict[str, Any]:
    _write_csv(outd / "estimates.csv", ["t"] + [f"Z_hat{i}" for i in range(N)]
               + [f"chi_hat{i}" for i in range(N)], R, fmt="%.12g")
    summ: dict[str, Any] = {
        "sequence": str(sq["dir"]), "n_points": N, "features": sq["kind"],
        "frames": int(tf.size), "frames_used": int(keep.size),
        "frames_outside_motion": n_out, "frames_missing_skipped": sq["skipped_missing"],
        "gaps": gaps, "max_gap_s": max_gap, "latency_s": lat,
        "undistort": bool(sq["undistort"] and sq["calibration"].distorts),
        "t_end": float(R[-1, 0]), "Z_hat_end": R[-1, 1:1 + N].tolist(),
    }
    if "gt_t" in sq:
        Zt = np.array([np.interp(R[-1, 0], sq["gt_t"], sq["gt_Z"][:, i]) for i in range(N)])
        summ["Z_true_end"] = Zt.tolist()
        summ["rel_err_end_vs_truth"] = (np.abs(R[-1, 1:1 + N] / Zt - 1.0)).tolist()
        summ["rel_err_end_vs_truth_max"] = float(np.max(summ["rel_err_end_vs_truth"]))
    if "live_t" in sq:
        common = np.intersect1d(np.round(R[:, 0], 9), np.round(sq["live_t"], 9))
        ia = np.searchsorted(np.round(R[:, 0], 9), common)
        ib = np.searchsorted(np.round(sq["live_t"], 9), common)
        rel = np.abs(R[ia, 1:1 + N] / sq["live_Z"][ib] - 1.0)
        rel = rel[np.all(np.isfinite(rel), axis=1)]  # where the live run's were finite
        summ["rel_err_vs_live_max"] = float(rel.max()) if rel.size else None
        summ["rel_err_vs_live_end"] = rel[-1].tolist() if rel.size else None
        summ["compared_samples"] = int(common.size)
    write_json(outd / "summary.json", summ)
    if figure:
        _figure(outd, R, N, sq)
    return summ


def _figure(outd: Path, R: FloatArray, N: int, sq: dict[str, Any]) -> Path:
    from matplotlib.figure import Figure  # no pyplot: the caller's backend is left alone

    (outd / "figures").mkdir(exist_ok=True)
    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    for i in range(N):
        line, = ax.plot(R[:, 0], R[:, 1 + i], label=f"$\\hat Z_{i}$")
        if "gt_t" in sq:
            ax.plot(sq["gt_t"], sq["gt_Z"][:, i], "--", color=line.get_color(), lw=1,
                    label=f"$Z_{i}$ (truth)" if i == 0 else None)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("depth (m)")
    ax.set_title(f"vsasfm estimate: {Path(sq['dir']).name}")
    ax.grid(alpha=0.3)
    ax.legend(ncol=2, fontsize=8)
    p = outd / "figures" / "depths.png"
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    return p


# ----------------------------------------------------------------------------- record
#: The top-level entries of a recorded sequence.
RECORD_FILES = ("sequence.toml", "calibration.yaml", "target.toml", "images.csv", "images",
                "points.csv", "twists.csv", "joints.csv", "ground_truth.csv",
                "live_estimates.csv", "config.toml", "summary.json")


def record(cfg: CfgLike, out: str | Path, progress: Callable[[int, int], None] | None = None,
           force: bool = False) -> dict[str, Any]:
    """Simulate ``cfg`` and write it as a sequence into ``out`` (see the module docstring).

    ``sensing.mode = "image"``: the rendered images (PNG, lossless) + ``images.csv``;
    ``"camera"``: the measured pixels of every frame (``points.csv``: distorted + pixel
    noise, as a camera with that lens measures them; the fused engine); ``"ideal"`` has no
    frames and is refused. Also written: ``twists.csv`` (the camera twist the loop's observer
    used at every tick, ``J_C(q) q_dot``), ``joints.csv`` (gantry: ``q``, ``q_dot`` at every
    tick), ``ground_truth.csv`` and ``live_estimates.csv`` (at ``run.log_hz``), the
    calibration (OpenCV YAML), ``target.toml``, ``config.toml`` (the resolved run) and the
    run's ``summary.json``. Returns the run's summary.

    The sequence is staged and swapped into ``out`` complete (:func:`vsasfm.outdir.
    output_folder`): an interrupted recording leaves the old sequence (or nothing), and a
    re-recording replaces every file of the old one (no stale frames).
    """
    from ..outdir import output_folder

    cfg = typed(cfg)
    _record_mode(cfg)
    with output_folder(out, "record", force, entries=RECORD_FILES, force_opt=None) as outd:
        return record_into(outd, cfg, progress)


def _record_mode(cfg: Any) -> str:
    mode = str(cfg.sensing.mode)
    if mode not in ("image", "camera"):
        raise ConfigError(f"sensing.mode: {mode!r} has no camera frames to record (allowed for "
                          "vsasfm record: 'image', 'camera')")
    return mode


def record_into(outd: Path, cfg: CfgLike, progress: Callable[[int, int], None] | None = None
                ) -> dict[str, Any]:
    """Simulate ``cfg`` and write its sequence into the folder ``outd`` as it is (no output
    discipline: ``outd`` is a stage, :func:`record` and ``vsasfm record --format rosbag2``
    give it); returns the run's summary."""
    from ..core import kernels as K
    from ..sim.scene import build_scene, calibration_of
    from ..vision.calibration import Calibration, write_opencv_yaml

    cfg = typed(cfg)
    mode = _record_mode(cfg)
    scene = build_scene(cfg)
    robot = scene.robot
    cal = calibration_of(cfg)
    from ..sim.scene import intrinsics_of

    Ki = intrinsics_of(cfg)
    if cal is None:
        cal = Calibration(Ki, (0.0, 0.0, 0.0, 0.0, 0.0))
    hz = int(cfg.run.control_hz)
    latency_s = round(cfg.sensing.latency_ms * 1e-3 * hz) / hz
    frames: list[tuple[float, str]] = []
    if mode == "image":

        from ..sim.simulator import simulate

        (outd / "images").mkdir(exist_ok=True)

        def hook(frame: int, tick: int, img: Any) -> None:
            name = f"images/{frame:06d}.png"
            write_image(outd / name, img)
            frames.append((tick / hz, name))

        res = simulate(cfg, progress=progress, scene=scene, frame_hook=hook)
        late = [f for f in frames if not _arrives(f[0], res, latency_s, hz)]
        for _, name in late:  # rendered, never reached the loop: not part of the sequence
            (outd / name).unlink()
        frames = frames[:len(frames) - len(late)]
    else:
        from ..sim.engines.fused import FastRun, eligible

        if cfg.run.engine != "fast" or not eligible(cfg, robot):
            raise ConfigError("vsasfm record with sensing.mode = 'camera' needs the fused "
                              "engine (run.engine = 'fast', robot.plant = 'kinematic')")
        fr = FastRun(cfg, scene)
        fr.advance(fr.n_ticks + 1)
        res = fr.result()
        nf = int(fr.st_i[K.SI_NEXT_FRAME])
        meas = fr.fb[:nf]  # what the loop received: undistorted if sensing.undistort
        uv = np.empty_like(meas)
        lens_undistorted = int(fr.ic[K.IC_LENS_MEAS]) == K.LENS_MEAS_UNDISTORTED
        for f in range(nf):
            m = meas[f]
            if lens_undistorted:  # back to the distorted image the camera measured
                md = np.empty_like(m)
                K.distort_points_into(np.ascontiguousarray(m), cal.dist_array, md)
                m = md
            uv[f] = Ki.normalized_to_pixel(m)
        t_cap = fr.capture_ticks[:nf] / hz
        nf = int(np.count_nonzero(_arrives(t_cap, res, latency_s, hz)))
        t_cap, uv = t_cap[:nf], uv[:nf]  # (a frame captured at the end never arrived)
        N = uv.shape[1]
        _write_csv(outd / "points.csv",
                   ["t"] + [f"{c}{i}" for i in range(N) for c in ("u", "v")],
                   np.column_stack([t_cap, uv.reshape(nf, -1)]))
    tr = res.trace
    N = scene.points_w.shape[0]
    n = robot.n_dof
    T = tr["t"]
    Q = np.column_stack([tr[f"q{j}"] for j in range(n)])
    QD = np.column_stack([tr[f"qd{j}"] for j in range(n)])
    # the velocity measured at tick k is the one applied since tick k-1 (the trace logs the
    # command applied from k on); the twist is J_C(q_k) times it: what the observer used
    QDm = np.vstack([np.zeros((1, n)), QD[:-1]])
    free = robot.name == "free"
    U = np.empty((T.size, 6))
    for k in range(T.size):
        U[k] = QDm[k] if free else robot.camera_jacobian(Q[k]) @ QDm[k]
    _write_csv(outd / "twists.csv", ["t", "vx", "vy", "vz", "wx", "wy", "wz"],
               np.column_stack([T, U]))
    motion = {"kind": "twists", "file": "twists.csv"}
    if cfg.robot.name == "gantry":
        _write_csv(outd / "joints.csv", ["t"] + [f"q{j}" for j in range(n)]
                   + [f"qd{j}" for j in range(n)], np.column_stack([T, Q, QDm]))
    every = max(1, hz // int(cfg.run.log_hz))
    idx = np.arange(0, T.size, every)
    if idx.size and idx[-1] != T.size - 1:
        idx = np.append(idx, T.size - 1)
    chi = np.column_stack([tr[f"chi{i}"] for i in range(N)])
    chih = np.column_stack([tr[f"chi_hat{i}"] for i in range(N)])
    _write_csv(outd / "ground_truth.csv", ["t"] + [f"Z{i}" for i in range(N)],
               np.column_stack([T[idx], 1.0 / chi[idx]]))
    _write_csv(outd / "live_estimates.csv", ["t"] + [f"Z_hat{i}" for i in range(N)],
               np.column_stack([T[idx], 1.0 / chih[idx]]))
    if mode == "image":
        write_image_index(outd, frames)
    write_opencv_yaml(outd / "calibration.yaml", cal)
    # where the target's points are in the first image (identifies the dots)
    s0, _, _ = scene.features(robot.camera_pose(scene.q0))
    sd0 = np.empty_like(s0)
    K.distort_points_into(np.ascontiguousarray(s0), cal.dist_array, sd0)
    tables: dict[str, dict[str, Any]] = {
        "sequence": {"description": f"simulated run {res.summary.get('run', cfg.run.case)}, "
                                    f"sensing.mode = {mode}",
                     "latency_s": latency_s},
        "features": ({"kind": "images", "index": "images.csv"} if mode == "image"
                     else {"kind": "points", "points": "points.csv"}),
        "motion": motion, "ground_truth": {"file": "ground_truth.csv"},
        "live": {"file": "live_estimates.csv"}}
    write_sequence_files(outd, cfg, Ki.normalized_to_pixel(sd0), tables, _WRITTEN_BY,
                         "(simulated)", "approximate pixels")
    from ..sim.scene import camera_as_used  # the intrinsics and the lens actually used

    write_text_atomic(outd / "config.toml", to_toml(camera_as_used(cfg.to_dict())))
    write_json(outd / "summary.json", res.summary)
    return res.summary


def _arrives(t_cap: Any, res: Any, latency_s: float, hz: int) -> Any:
    """Whether a frame captured at ``t_cap`` reached the loop before the run ended (its
    capture time + the latency within the trace): the frames a sequence holds, so that
    ``vsasfm estimate`` uses every frame of a recording."""
    return np.asarray(t_cap) + latency_s <= float(res.trace["t"][-1]) + 0.5 / hz


# ----------------------------------------------------------------------------- writing
def write_image_index(outd: Path, frames: list[tuple[float, str]]) -> None:
    """``outd/images.csv``: ``t,file`` of every frame (capture time, path below ``outd``)."""
    write_text_atomic(outd / "images.csv",
                      "t,file\n" + "".join(f"{float(t)!r},{name}\n" for t, name in frames))


def write_manifest(outd: Path, tables: dict[str, dict[str, Any]], written_by: str,
                   origin: str) -> None:
    """Write ``outd/sequence.toml`` (the one writer of every vsasfm-written sequence:
    ``record``, ``track``, ``convert``): ``[sequence]`` with the format, version and
    ``written_by``, then ``tables`` (``[sequence]`` keys merged), the camera's table
    defaulting to ``calibration.yaml`` and ``target`` to ``target.toml``. ``origin``: the
    header comment's end (where the data came from)."""
    man: dict[str, dict[str, Any]] = {
        "sequence": {"format": FORMAT, "version": VERSION, "written_by": written_by,
                     **tables.get("sequence", {})},
        "camera": {"calibration": "calibration.yaml", **tables.get("camera", {})},
        "target": {"file": "target.toml"}}
    man.update((k, v) for k, v in tables.items() if k not in ("sequence", "camera"))
    write_text_atomic(outd / "sequence.toml", f"# A vsasfm sequence (docs/sequences.md), "
                      f"written by {written_by} {origin}.\n" + to_toml(man))


def write_sequence_files(outd: Path, cfg: CfgLike, uv_first: FloatArray,
                         tables: dict[str, dict[str, Any]], written_by: str, origin: str,
                         uv_what: str) -> None:
    """``target.toml`` (the target keys of ``cfg``'s ``[scene]`` and ``[first_frame] uv_px``,
    the pixels ``uv_first`` of its points in the first image, ``uv_what`` in its comment) and
    ``sequence.toml`` (:func:`write_manifest`; the camera's ``undistort`` and the
    ``[estimator]`` from ``cfg``) of a sequence made from a configuration (``record``,
    ``track``)."""
    from ..sim.config import TAG_KEYS, TARGET_KEYS

    cfg = typed(cfg)
    sc = cfg.to_dict()["scene"]
    keys = {"target": sc["target"]}
    gk = TARGET_KEYS.get(sc["target"], "side_m")
    keys[gk] = sc[gk]
    if sc["target"] == "apriltag":
        keys.update({k: sc[k] for k in TAG_KEYS})
    write_text_atomic(outd / "target.toml", to_toml({"scene": keys}) + (
        f"\n[first_frame]\n# {uv_what} of the target's points in the first image, in the "
        "target's order\nuv_px = [" + ", ".join(f"[{u:.3f}, {v:.3f}]" for u, v in uv_first)
        + "]\n"))
    ob = cfg.observer
    write_manifest(outd, {
        **tables, "camera": {"undistort": bool(cfg.sensing.undistort)},
        "estimator": {"alpha": ob.alpha, "h_mode": ob.h_mode, "h_min": ob.h_min,
                      "h_const": ob.h_const, "integrator": ob.integrator,
                      "z_hat0_m": cfg.scene.z_hat0_m}}, written_by, origin)
