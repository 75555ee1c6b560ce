"""Videos and snapshots of the camera image with tracking overlays.

- :func:`draw_overlay` -- BGR frame from a grayscale camera image: tracked dots (green
  crosses + index), desired positions (magenta circles), the line from each dot to its
  desired position, lost dots (red), and lines of text (phase, time, errors).
- :class:`VideoWriter` -- streams frames to an MP4 (H.264 through imageio-ffmpeg, whose
  wheel ships the ffmpeg binary) or collects them into a GIF (Pillow); keeps the frames
  asked for as PNG snapshots.
- :func:`write_video`, :func:`save_png` -- one-shot helpers.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["VideoWriter", "draw_outlined_text", "draw_overlay", "save_png", "write_video"]

U8Image = NDArray[np.uint8]

TRACKED_BGR = (60, 220, 60)
DESIRED_BGR = (230, 60, 230)
LOST_BGR = (40, 40, 240)
TEXT_BGR = (255, 255, 255)


def _to_bgr(image: ArrayLike) -> U8Image:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)  # type: ignore[return-value]
    if img.ndim == 3 and img.shape[2] == 3:
        return img.copy()
    raise ValueError(f"image must be (H, W) or (H, W, 3), got {img.shape}")


def _pt(p: ArrayLike, shift: int = 4) -> tuple[int, int]:
    """Sub-pixel point for cv2 drawing (fixed point with ``shift`` fractional bits)."""
    q = np.asarray(p, dtype=np.float64)
    s = 1 << shift
    return int(round(q[0] * s)), int(round(q[1] * s))


def draw_overlay(image: ArrayLike, tracked_uv: ArrayLike | None = None,
                 desired_uv: ArrayLike | None = None, text: str | Sequence[str] | None = None,
                 lost: Iterable[int] = (), *, marker: int = 8) -> U8Image:
    """Annotated BGR copy of ``image``.

    Parameters
    ----------
    image : (H, W) or (H, W, 3) uint8 (a 3-channel image is taken as BGR)
    tracked_uv, desired_uv : (N, 2) pixels, optional (rows with NaN are skipped)
    text : str or list of str, optional
        Lines written at the top-left (e.g. ``"phase 1  t=2.30 s  |e|=0.042"``).
    lost : indices of dots to draw in red (e.g. after a :class:`FeatureLostError`).
    marker : half size of the markers in pixels.
    """
    out = _to_bgr(image)
    lost_set = set(int(i) for i in lost)
    sh = 4
    ms = marker << sh
    tr = None if tracked_uv is None else np.asarray(tracked_uv, dtype=np.float64).reshape(-1, 2)
    de = None if desired_uv is None else np.asarray(desired_uv, dtype=np.float64).reshape(-1, 2)
    if de is not None:
        for p in de:
            if np.all(np.isfinite(p)):
                cv2.circle(out, _pt(p, sh), ms, DESIRED_BGR, 1, cv2.LINE_AA, sh)
    if tr is not None and de is not None and len(tr) == len(de):
        for p, q in zip(tr, de, strict=True):
            if np.all(np.isfinite(p)) and np.all(np.isfinite(q)):
                cv2.line(out, _pt(p, sh), _pt(q, sh), DESIRED_BGR, 1, cv2.LINE_AA, sh)
    if tr is not None:
        for i, p in enumerate(tr):
            if not np.all(np.isfinite(p)):
                continue
            col = LOST_BGR if i in lost_set else TRACKED_BGR
            x, y = _pt(p, sh)
            cv2.line(out, (x - ms, y), (x + ms, y), col, 1, cv2.LINE_AA, sh)
            cv2.line(out, (x, y - ms), (x, y + ms), col, 1, cv2.LINE_AA, sh)
            cv2.putText(out, str(i), (int(p[0]) + marker + 2, int(p[1]) - marker - 2),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1, cv2.LINE_AA)
    if text:
        lines = [text] if isinstance(text, str) else list(text)
        for k, line in enumerate(lines):
            draw_outlined_text(out, line, (8, 20 + 18 * k))
    return out


#: Offsets of the outline copies of :func:`draw_outlined_text` (the 8 neighbours).
_OUTLINE_OFFSETS = tuple((dx, dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dx or dy)


def draw_outlined_text(img: U8Image, text: str, org: tuple[int, int], scale: float = 0.5,
                       color: tuple[int, int, int] = TEXT_BGR) -> None:
    """White (``color``) text with a 1 px black outline, in place, anchored at ``org``.

    The outline is the same thickness-1 text drawn at the 8 one-pixel offsets, not one
    thicker stroke: in OpenCV 5 the glyph advance grows with the thickness (the width of
    ``"frame 150 t=4.97s"`` at scale 0.5 is 260 px with thickness 1, 272 px with 3), so a
    thick outline drawn at the same origin drifts away from the text along the line (the
    garbled overlay of the camera videos).
    """
    font = cv2.FONT_HERSHEY_SIMPLEX
    for dx, dy in _OUTLINE_OFFSETS:
        cv2.putText(img, text, (org[0] + dx, org[1] + dy), font, scale, (0, 0, 0), 1,
                    cv2.LINE_AA)
    cv2.putText(img, text, org, font, scale, color, 1, cv2.LINE_AA)


def save_png(path: str | os.PathLike[str], image: ArrayLike) -> Path:
    """Write a grayscale or BGR image as PNG (parent folders created)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    img = np.asarray(image)
    if img.dtype != np.uint8:
        img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if not cv2.imwrite(str(p), img):
        raise OSError(f"cannot write {p}")
    return p


class VideoWriter:
    """Stream annotated frames to ``path`` (``.mp4`` or ``.gif``).

    Parameters
    ----------
    path : output file; the extension selects the format.
    fps : frames per second (the camera of [P] runs at 30).
    snapshot_frames : frame indices to also save as PNG ``<stem>_<index>.png`` next to the
        video (``-1`` = the last frame, written at :meth:`close`).
    quality : MP4 quality 0..10 (imageio-ffmpeg's scale, 10 = best).

    Use as a context manager; :meth:`add` takes either a ready BGR frame or a grayscale image
    plus the overlay arguments of :func:`draw_overlay`.
    """

    def __init__(self, path: str | os.PathLike[str], fps: float = 30.0,
                 snapshot_frames: Iterable[int] = (), quality: float = 7.0) -> None:
        self.path = Path(path)
        self.fps = float(fps)
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        ext = self.path.suffix.lower()
        if ext not in (".mp4", ".gif"):
            raise ValueError(f"unsupported video extension {ext!r} (use .mp4 or .gif)")
        self.format = ext[1:]
        self.snapshot_frames = set(int(i) for i in snapshot_frames)
        self.snapshots: list[Path] = []
        self.quality = float(quality)
        self.n_frames = 0
        self._writer = None
        self._gif: list[U8Image] = []
        self._last: U8Image | None = None
        self._shape: tuple[int, ...] | None = None
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def _open_mp4(self) -> None:
        import imageio.v2 as iio

        self._writer = iio.get_writer(str(self.path), format="FFMPEG", mode="I", fps=self.fps,  # type: ignore[assignment]
                                      codec="libx264", quality=self.quality,
                                      pixelformat="yuv420p", macro_block_size=16,
                                      ffmpeg_log_level="error")

    def add(self, image: ArrayLike, tracked_uv: ArrayLike | None = None,
            desired_uv: ArrayLike | None = None, text: str | Sequence[str] | None = None,
            lost: Iterable[int] = ()) -> U8Image:
        """Append one frame (annotated if any overlay argument is given); returns it (BGR)."""
        if tracked_uv is None and desired_uv is None and not text and not lost:
            frame = _to_bgr(image)
        else:
            frame = draw_overlay(image, tracked_uv, desired_uv, text, lost)
        if self._shape is None:
            self._shape = frame.shape
        elif frame.shape != self._shape:
            raise ValueError(f"frame {self.n_frames} has shape {frame.shape}, "
                             f"expected {self._shape}")
        rgb = frame[:, :, ::-1]
        if self.format == "mp4":
            if self._writer is None:
                self._open_mp4()
            assert self._writer is not None
            self._writer.append_data(np.ascontiguousarray(rgb))
        else:
            self._gif.append(np.ascontiguousarray(rgb))
        if self.n_frames in self.snapshot_frames:
            self.snapshots.append(save_png(self._snap_path(self.n_frames), frame))
        self._last = frame
        self.n_frames += 1
        return frame

    def _snap_path(self, index: int) -> Path:
        return self.path.with_name(f"{self.path.stem}_{index:05d}.png")

    def close(self) -> Path:
        """Finish the file; returns its path."""
        if self._last is not None and -1 in self.snapshot_frames:
            self.snapshots.append(save_png(self._snap_path(self.n_frames - 1), self._last))
            self.snapshot_frames.discard(-1)
        if self.format == "mp4" and self._writer is not None:
            self._writer.close()
            self._writer = None
        elif self.format == "gif" and self._gif:
            from PIL import Image

            ims = [Image.fromarray(f) for f in self._gif]
            ims[0].save(self.path, save_all=True, append_images=ims[1:], loop=0,
                        duration=max(int(round(1000.0 / self.fps)), 10), optimize=False)
            self._gif = []
        return self.path

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_video(path: str | os.PathLike[str], frames: Iterable[ArrayLike], fps: float = 30.0,
                *, tracked_uv: Sequence[ArrayLike | None] | None = None,
                desired_uv: ArrayLike | None = None, texts: Sequence[str | None] | None = None,
                snapshot_frames: Iterable[int] = ()) -> Path:
    """Write ``frames`` (gray or BGR) to an MP4/GIF with optional per-frame overlays.

    ``tracked_uv[k]`` and ``texts[k]`` go with frame ``k``; ``desired_uv`` is constant.
    """
    with VideoWriter(path, fps=fps, snapshot_frames=snapshot_frames) as vw:
        for k, f in enumerate(frames):
            tr = None if tracked_uv is None else tracked_uv[k]
            tx = None if texts is None else texts[k]
            vw.add(f, tr, desired_uv, tx)
    return vw.path
