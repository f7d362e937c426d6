"""PointCloud2 to and from the layouts and bytes of :mod:`reldist_ros.perception.cloud` (perception, camera).

:func:`cloud_message` builds a message to publish. :func:`decode_cloud` reads a message's
CDR bytes (a ``raw=True`` subscription) without rclpy's deserialisation, which copies a
640 x 480 cloud's 3.7 MB into an ``array.array`` (6.5 ms here): the header, the layout and a
zero-copy view of ``data``. Layout (offsets from the payload, after the 4-byte encapsulation
header; XCDR1, little endian, each primitive aligned to its size): ``int32 sec, uint32
nanosec, string frame_id, uint32 height, width, sequence<PointField> fields`` (``string name,
uint32 offset, uint8 datatype, uint32 count``), ``bool is_bigendian, uint32 point_step,
row_step, sequence<uint8> data, bool is_dense``; a string is a uint32 length counting its
NUL, then the bytes and the NUL. test_perception_node checks it against rclpy's encoding.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

from sensor_msgs.msg import PointCloud2, PointField

from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.perception.cloud import CloudLayout, Field

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
MAX_FIELDS = 1000  # fields per point beyond which a message is corrupt


@dataclass(frozen=True)
class CloudView:
    """A PointCloud2's header, layout and data (a read-only view into the message's bytes)."""

    stamp_ns: int
    frame_id: str
    layout: CloudLayout
    data: memoryview


def cloud_message(
    layout: CloudLayout, data: bytes, stamp: Any, frame_id: str, dense: bool = True
) -> PointCloud2:
    """A PointCloud2 of ``layout`` holding ``data``, stamped ``stamp`` in ``frame_id`` (dense: no NaN)."""
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.height, msg.width = layout.height, layout.width
    msg.fields = [
        PointField(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count) for f in layout.fields
    ]
    msg.is_bigendian = False
    msg.point_step, msg.row_step = layout.point_step, layout.row_step
    msg.data = data
    msg.is_dense = dense
    return msg


class _Reader:
    """Reads CDR primitives from a payload, aligning each to its size."""

    def __init__(self, buf: memoryview) -> None:
        self.p = buf[4:]
        self.at = 0

    def align(self, n: int) -> None:
        self.at += -self.at % n

    def u32(self) -> int:
        self.align(4)
        if self.at + 4 > len(self.p):
            raise InvalidInput("cloud: the message ends early (not a PointCloud2?); dropped")
        (v,) = _U32.unpack_from(self.p, self.at)
        self.at += 4
        return int(v)

    def u8(self) -> int:
        if self.at >= len(self.p):
            raise InvalidInput("cloud: the message ends early (not a PointCloud2?); dropped")
        v = self.p[self.at]
        self.at += 1
        return int(v)

    def bytes(self, n: int) -> memoryview:
        if n < 0 or self.at + n > len(self.p):
            raise InvalidInput(f"cloud: a field of {n} bytes runs past the message's end; dropped")
        out = self.p[self.at : self.at + n]
        self.at += n
        return out

    def string(self) -> str:
        n = self.u32()
        raw = self.bytes(n)
        return bytes(raw[: max(0, n - 1)]).decode(errors="replace")


def decode_cloud(data: bytes | memoryview) -> CloudView:
    """The header, layout and data of a PointCloud2's CDR bytes; InvalidInput if they are not one."""
    buf = memoryview(data).cast("B") if isinstance(data, memoryview) else memoryview(data)
    if len(buf) < 4 + 8 or bytes(buf[:2]) != b"\x00\x01":
        raise InvalidInput("cloud: not a little-endian CDR message; dropped")
    r = _Reader(buf)
    sec, nsec = _STAMP.unpack_from(r.p, 0)
    r.at = 8
    frame_id = r.string()
    height, width = r.u32(), r.u32()
    n_fields = r.u32()
    if n_fields > MAX_FIELDS:
        raise InvalidInput(f"cloud: {n_fields} fields per point; dropped")
    fields = []
    for _ in range(n_fields):
        name = r.string()
        offset = r.u32()
        datatype = r.u8()
        fields.append(Field(name, offset, datatype, r.u32()))
    big = bool(r.u8())
    point_step, row_step = r.u32(), r.u32()
    payload = r.bytes(r.u32())
    layout = CloudLayout(tuple(fields), width, height, point_step, row_step, big)
    return CloudView(int(sec) * 1_000_000_000 + int(nsec), frame_id, layout, payload)
