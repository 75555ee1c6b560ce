"""Draw what a run's MCAP file holds at one instant, read back from the file itself.

    python3 examples/mcap_snapshot.py RUN.mcap OUT.png [--t 1.5]

Left: the ``/camera/image`` frame nearest ``t`` with the ``/camera/features`` annotations of
that time (measured features: green circles; desired ``s*``: red dots), as Foxglove's Image
panel overlays them. Right: ``nu`` and ``Z_hat_i`` against the true ``Z_i`` from
``/vsasfm/series``, as a Plot panel would. Everything is decoded from the MCAP file with
the ``mcap`` reader; the protobuf messages with the small wire-format reader below (no
protobuf package needed), its field numbers taken from the schemas embedded in the file.
This is a picture of the file's content, not a screenshot of Foxglove.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
from pathlib import Path

import numpy as np


def _varint(b: bytes, i: int) -> tuple[int, int]:
    r = s = 0
    while True:
        c = b[i]
        i += 1
        r |= (c & 0x7F) << s
        s += 7
        if c < 0x80:
            return r, i


def pb_fields(b: bytes) -> dict[int, list]:
    """Protobuf wire format: field number -> its values (varints, doubles, bytes, floats)."""
    out: dict[int, list] = {}
    i = 0
    while i < len(b):
        key, i = _varint(b, i)
        num, wt = key >> 3, key & 7
        v: object
        if wt == 0:
            v, i = _varint(b, i)
        elif wt == 1:
            v = struct.unpack_from("<d", b, i)[0]
            i += 8
        elif wt == 2:
            n, i = _varint(b, i)
            v = bytes(b[i:i + n])
            i += n
        elif wt == 5:
            v = struct.unpack_from("<f", b, i)[0]
            i += 4
        else:
            raise ValueError(f"wire type {wt}")
        out.setdefault(num, []).append(v)
    return out


def field_numbers(descriptor_set: bytes) -> dict[str, dict[str, int]]:
    """``{message: {field: number}}`` of a protobuf FileDescriptorSet (an MCAP schema)."""
    res = {}
    for f in pb_fields(descriptor_set).get(1, []):
        for m in pb_fields(f).get(4, []):
            md = pb_fields(m)
            res[md[1][0].decode()] = {pb_fields(x)[1][0].decode(): pb_fields(x)[3][0]
                                      for x in md.get(2, [])}
    return res


def _point(b: bytes, P: dict[str, int]) -> tuple[float, float]:
    d = pb_fields(b)
    return d.get(P["x"], [0.0])[0], d.get(P["y"], [0.0])[0]


def main(argv: list[str] | None = None) -> int:
    import cv2
    from matplotlib.figure import Figure
    from mcap.reader import make_reader

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mcap", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--t", type=float, default=1.5, help="the instant (s)")
    a = ap.parse_args(argv)
    t_ns = int(a.t * 1e9)
    img = ann = None
    series = []
    with open(a.mcap, "rb") as f:
        rd = make_reader(f)
        nums = {}
        for sc in rd.get_summary().schemas.values():
            if sc.encoding == "protobuf":
                nums.update(field_numbers(sc.data))
        for _, ch, m in rd.iter_messages():
            if ch.topic == "/vsasfm/series":
                series.append(json.loads(m.data))
            elif ch.topic == "/camera/image" and (img is None or m.log_time <= t_ns):
                img = pb_fields(m.data)[nums["CompressedImage"]["data"]][0]
            elif ch.topic == "/camera/features" and (ann is None or m.log_time <= t_ns):
                ann = pb_fields(m.data)
    if img is None or ann is None:
        print("no /camera/image or /camera/features in the file", file=sys.stderr)
        return 2
    frame = cv2.imdecode(np.frombuffer(img, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    A, C, PA, P = (nums["ImageAnnotations"], nums["CircleAnnotation"],
                   nums["PointsAnnotation"], nums["Point2"])
    circles = [_point(pb_fields(c)[C["position"]][0], P) for c in ann.get(A["circles"], [])]
    stars = [_point(p, P) for pa in ann.get(A["points"], [])
             for p in pb_fields(pa).get(PA["points"], [])]
    fig = Figure(figsize=(11, 4))
    ax = fig.add_subplot(1, 2, 1)
    ax.imshow(frame)
    if circles:
        ax.scatter(*zip(*circles, strict=True), s=120, facecolors="none", edgecolors="lime",
                   linewidths=1.5, label="measured (/camera/features)")
    if stars:
        ax.scatter(*zip(*stars, strict=True), s=25, c="red", label="desired s*")
    ax.set_title(f"/camera/image + /camera/features at t = {a.t:g} s")
    ax.legend(loc="lower right", fontsize=7)
    ax.axis("off")
    bx = fig.add_subplot(1, 2, 2)
    t = np.array([m["t"] for m in series])
    for i in range(len(series[0]["Z_hat"])):
        line, = bx.plot(t, [m["Z_hat"][i] for m in series], label=f"Z_hat[{i}]")
        bx.plot(t, [m["Z"][i] for m in series], "--", color=line.get_color(), lw=0.8)
    bx.plot(t, [m["nu"] for m in series], "k", lw=1, label="nu")
    bx.axvline(a.t, color="grey", lw=0.8)
    bx.set_xlabel("t (s)")
    bx.set_title("/vsasfm/series: Z_hat (solid), Z (dashed), nu")
    top = max(max(v for v in m["Z"] + m["Z_hat"] + [m["nu"]] if v is not None)
              for m in series)
    bx.set_ylim(0, 1.05 * top)
    bx.grid(alpha=0.3)
    bx.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(a.out, dpi=90)
    print(f"{a.out}: frame and annotations at t = {a.t:g} s, {len(series)} series rows")
    return 0


if __name__ == "__main__":
    sys.exit(main())
