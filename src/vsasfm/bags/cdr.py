"""Direct CDR decoding of the two high-rate messages, ``JointState`` and ``TwistStamped``.

A 30 s bag holds 30 000 joint states; ``rosbags``' generic deserializer builds a message
object (and its header, and its stamp) for each, ~0.2 ms apiece on this 2-core machine:
most of the reading time. These decoders read the fields the estimate needs straight from
the little-endian CDR bytes (``struct``), several times faster; a message
in another encoding (big-endian CDR, ROS 1) returns ``None`` and the caller falls back to
``rosbags``. The layout (OMG CDR as ROS 2 writes it): a 4-byte encapsulation header
(``00 01``: little-endian), then every primitive aligned to its size relative to the start
of the payload; a string is a ``uint32`` length (with its NUL) and the bytes; a sequence a
``uint32`` count and its elements. ``tests/test_bags.py`` checks both decoders against
``rosbags``' deserializer.
"""

from __future__ import annotations

import struct

__all__ = ["JointStateDecoder", "joint_state_le", "twist_stamped_le"]

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_SIX = struct.Struct("<6d")


def _header(b: memoryview) -> tuple[int, int]:
    """``(stamp_ns, offset after the header)`` of a CDR payload starting with a Header."""
    sec, nsec = _STAMP.unpack_from(b, 0)
    (n,) = _U32.unpack_from(b, 8)
    return sec * 1_000_000_000 + nsec, 12 + n


_F64: dict[int, struct.Struct] = {}


def _f64_seq(b: memoryview, off: int) -> tuple[tuple[float, ...], int]:
    off = (off + 3) & ~3
    (n,) = _U32.unpack_from(b, off)
    off += 4
    if n:
        off = (off + 7) & ~7
    st = _F64.get(n)
    if st is None:
        st = _F64[n] = struct.Struct(f"<{n}d")
    return st.unpack_from(b, off), off + 8 * n


class JointStateDecoder:
    """``decode(raw) -> (stamp_ns, names, position, velocity)`` of CDR
    ``sensor_msgs/msg/JointState`` messages (``None``: not little-endian CDR); the same
    ``names`` list object is returned while the names do not change. The name list
    of a publisher rarely changes: its bytes are compared with the previous message's and
    parsed only when they differ."""

    def __init__(self) -> None:
        self._names_raw = b""
        self._names: list[str] = []

    def decode(self, raw: bytes | memoryview) -> tuple[int, list[str], tuple[float, ...],
                                                       tuple[float, ...]] | None:
        if len(raw) < 16 or bytes(raw[:2]) != b"\x00\x01":
            return None
        b = memoryview(raw)[4:]
        stamp, off = _header(b)
        start = off = (off + 3) & ~3
        prev = self._names_raw
        if prev and bytes(b[off:off + len(prev)]) == prev:
            off += len(prev)
        else:
            (n,) = _U32.unpack_from(b, off)
            off += 4
            names = []
            for _ in range(n):
                off = (off + 3) & ~3
                (ln,) = _U32.unpack_from(b, off)
                off += 4
                names.append(bytes(b[off:off + ln - 1]).decode())
                off += ln
            # the region starts 4-aligned: its inner padding is the same in every message
            self._names_raw = bytes(b[start:off])
            self._names = names
        pos, off = _f64_seq(b, off)
        vel, off = _f64_seq(b, off)
        return stamp, self._names, pos, vel


def joint_state_le(raw: bytes | memoryview) -> tuple[int, list[str], tuple[float, ...],
                                                     tuple[float, ...]] | None:
    """``(stamp_ns, names, position, velocity)`` of one CDR ``sensor_msgs/msg/JointState``;
    ``None`` when it is not little-endian CDR."""
    return JointStateDecoder().decode(raw)


def twist_stamped_le(raw: bytes | memoryview) -> tuple[int, tuple[float, ...]] | None:
    """``(stamp_ns, (vx, vy, vz, wx, wy, wz))`` of a CDR ``geometry_msgs/msg/TwistStamped``;
    ``None`` when it is not little-endian CDR."""
    if len(raw) < 16 or bytes(raw[:2]) != b"\x00\x01":
        return None
    b = memoryview(raw)[4:]
    stamp, off = _header(b)
    off = (off + 7) & ~7
    return stamp, _SIX.unpack_from(b, off)
