"""PointCloud2 messages of the layouts and bytes of :mod:`reldist_ros.perception.cloud`."""

from __future__ import annotations

from typing import Any

from sensor_msgs.msg import PointCloud2, PointField

from reldist_ros.perception.cloud import CloudLayout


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
