"""AprilTag 36h11 board geometry, numpy only (the scene and the configuration use it without
OpenCV): the tag ids, the board grid and the target points. The conventions are those of
:mod:`vsasfm.vision.apriltag` (its module docstring): a tag's *size* is its black border
square, outer edge to outer edge; tag ``k`` of the list gives the points ``4k .. 4k + 3``
in OpenCV's corner order; ``k`` tags are laid out row-major on a centred grid of
``ceil(sqrt(k))`` columns, ``size + spacing`` apart.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["TAG36H11_COUNT", "TAG_CELLS", "board_spacing", "check_tag_ids", "tag_centers",
           "tag_corners"]

FloatArray = NDArray[np.float64]

#: Number of tags of the AprilTag 36h11 family (ids ``0 .. 586``), as in OpenCV's
#: ``DICT_APRILTAG_36h11`` (``tests/test_apriltag.py`` checks it against cv2).
TAG36H11_COUNT = 587
#: Cells across a tag, black border included (6 x 6 data cells + a 1-cell border).
TAG_CELLS = 8
#: Corner offsets of a tag of size 1 in OpenCV's order (top-left, top-right, bottom-right,
#: bottom-left of the marker image; x right, y down).
_CORNERS_UNIT = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])


def check_tag_ids(ids: Sequence[int]) -> list[int]:
    """The ids as ints; ``ValueError`` unless non-empty, distinct, in ``0 .. 586``."""
    out = [int(i) for i in ids]
    if not out:
        raise ValueError("tag ids: at least one tag id is needed")
    for i in out:
        if not 0 <= i < TAG36H11_COUNT:
            raise ValueError(f"tag id {i} is not in the AprilTag 36h11 family "
                             f"(ids 0 to {TAG36H11_COUNT - 1})")
    if len(set(out)) != len(out):
        raise ValueError(f"tag ids must be distinct, got {out}")
    return out


def board_spacing(size: float, spacing: float) -> float:
    """The gap between neighbouring tags: ``spacing``, or ``size / 4`` (2 cells, the
    smallest gap that leaves each tag a 1-cell white quiet zone) when ``spacing`` is 0."""
    return float(spacing) if spacing > 0.0 else 0.25 * float(size)


def tag_centers(n: int, size: float, spacing: float) -> FloatArray:
    """Centres ``(n, 2)`` of ``n`` tags on the board grid (module docstring)."""
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    pitch = float(size) + float(spacing)
    j = np.arange(n)
    x = (j % cols - 0.5 * (cols - 1)) * pitch
    y = (j // cols - 0.5 * (rows - 1)) * pitch
    return np.column_stack([x, y])


def tag_corners(ids: Sequence[int], size: float, spacing: float) -> FloatArray:
    """The ``(4 k, 3)`` target points of a board of ``k`` tags (module docstring)."""
    ids = check_tag_ids(ids)
    if not size > 0.0:
        raise ValueError(f"tag size must be positive, got {size}")
    c = tag_centers(len(ids), size, spacing)
    xy = (c[:, None, :] + float(size) * _CORNERS_UNIT[None, :, :]).reshape(-1, 2)
    return np.column_stack([xy, np.zeros(xy.shape[0])])


