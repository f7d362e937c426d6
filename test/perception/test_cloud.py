"""PointCloud2 bytes <-> numpy (perception/cloud.py) against clouds built field by field.

Each common layout (XYZ, XYZRGB, XYZI, padded points, padded rows, organized with NaN
pixels, fields in another order) is packed here with struct, one point at a time, and must
read back as exactly its finite points, in row-major order; bad layouts raise InvalidInput
naming what is wrong. The sphere and XYZ writers read back through the same reader and
through nodes/inputs.py cloud_to_spheres (the controller's and the sim's reader).
"""

from __future__ import annotations

import struct
from types import SimpleNamespace

import numpy as np
import pytest

from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.perception.cloud import (
    FLOAT32,
    CloudLayout,
    Field,
    sphere_cloud,
    xyz_cloud,
    xyz_points,
)

UINT8, FLOAT64 = 2, 8


def pack(
    points: np.ndarray, fields: list[Field], point_step: int, row_pad: int = 0
) -> tuple[CloudLayout, bytes]:
    """Points (h, w, 3) packed one by one with struct: x y z at their offsets, other fields filled."""
    h, w = points.shape[:2]
    row_step = w * point_step + row_pad
    buf = bytearray(b"\xab" * (h * row_step))  # padding bytes that are not zero
    at = {f.name: f for f in fields}
    for r in range(h):
        for c in range(w):
            base = r * row_step + c * point_step
            for i, name in enumerate("xyz"):
                struct.pack_into("<f", buf, base + at[name].offset, float(points[r, c, i]))
            if "rgb" in at:
                struct.pack_into("<I", buf, base + at["rgb"].offset, 0x00FF8040)
            if "intensity" in at:
                struct.pack_into("<f", buf, base + at["intensity"].offset, 0.5)
    return CloudLayout(tuple(fields), w, h, point_step, row_step), bytes(buf)


XYZ = [Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32)]
LAYOUTS = {
    "xyz": (XYZ, 12, 0),
    "xyz padded to 16 (PCL's PointXYZ)": (XYZ, 16, 0),
    "xyzrgb (PCL's PointXYZRGB: rgb at 16, step 32)": ([*XYZ, Field("rgb", 16, FLOAT32)], 32, 0),
    "xyzi": ([*XYZ, Field("intensity", 12, FLOAT32)], 16, 0),
    "rgb first, xyz after": (
        [Field("rgb", 0, FLOAT32), Field("x", 4, FLOAT32), Field("y", 8, FLOAT32), Field("z", 12, FLOAT32)],
        16,
        0,
    ),
    "xyz apart (z before y)": (
        [Field("x", 0, FLOAT32), Field("z", 4, FLOAT32), Field("y", 12, FLOAT32)],
        20,
        0,
    ),
    "rows padded": (XYZ, 12, 20),
}


@pytest.mark.parametrize("name", list(LAYOUTS))
@pytest.mark.parametrize("organized", [True, False])
def test_every_layout_reads_back_its_finite_points_in_order(name: str, organized: bool) -> None:
    fields, step, row_pad = LAYOUTS[name]
    rng = np.random.default_rng(len(name))
    h, w = (6, 9) if organized else (1, 40)
    pts = rng.uniform(-3, 3, (h, w, 3)).astype(np.float32)
    nan = rng.random((h, w)) < 0.3  # pixels without depth: NaN in one or all coordinates
    pts[nan, rng.integers(0, 3, nan.sum())] = np.nan
    pts[0, 0] = np.nan
    if organized:
        pts[1, 1, 2] = np.inf
    layout, data = pack(pts, fields, step, row_pad if organized else 0)
    got = xyz_points(layout, data)
    flat = pts.reshape(-1, 3)
    want = flat[np.all(np.isfinite(flat), axis=1)]
    assert got.dtype == np.float32 and got.shape == want.shape
    assert np.array_equal(got, want)
    assert np.array_equal(xyz_points(layout, memoryview(data)), want)  # and from a memoryview / array


def test_an_all_nan_cloud_and_an_empty_cloud_give_no_points() -> None:
    layout, data = pack(np.full((2, 3, 3), np.nan, dtype=np.float32), XYZ, 12)
    assert xyz_points(layout, data).shape == (0, 3)
    assert xyz_points(CloudLayout(tuple(XYZ), 0, 0, 12, 0), b"").shape == (0, 3)


@pytest.mark.parametrize(
    "layout, data, text",
    [
        (CloudLayout((Field("x", 0, FLOAT32), Field("y", 4, FLOAT32)), 1, 1, 12, 12), bytes(12), "z"),
        (CloudLayout((*XYZ[:2], Field("z", 8, FLOAT64)), 1, 1, 16, 16), bytes(16), "not float32"),
        (CloudLayout((*XYZ[:2], Field("z", 8, UINT8)), 1, 1, 12, 12), bytes(12), "not float32"),
        (CloudLayout(tuple(XYZ), 1, 1, 12, 12, is_bigendian=True), bytes(12), "big-endian"),
        (CloudLayout(tuple(XYZ), 2, 2, 12, 24), bytes(47), "47 bytes"),
        (CloudLayout(tuple(XYZ), 4, 1, 8, 32), bytes(32), "do not fit in point_step 8"),
        (CloudLayout(tuple(XYZ), 4, 2, 12, 40), bytes(80), "row_step 40 is less than"),
        (CloudLayout(tuple(XYZ), 5000, 1000, 12, 60000), bytes(12), "more than the limit"),
    ],
)
def test_bad_layouts_are_refused_naming_what(layout: CloudLayout, data: bytes, text: str) -> None:
    with pytest.raises(InvalidInput, match=text):
        xyz_points(layout, data)


def msg_of(layout: CloudLayout, data: bytes, frame: str = "world") -> SimpleNamespace:
    """A stand-in for sensor_msgs/PointCloud2 as cloud_to_spheres reads it."""
    return SimpleNamespace(
        header=SimpleNamespace(frame_id=frame),
        fields=[
            SimpleNamespace(name=f.name, offset=f.offset, datatype=f.datatype, count=f.count)
            for f in layout.fields
        ],
        width=layout.width,
        height=layout.height,
        point_step=layout.point_step,
        row_step=layout.row_step,
        is_bigendian=layout.is_bigendian,
        data=data,
    )


def test_the_sphere_cloud_is_what_the_controller_reads() -> None:
    from reldist_ros.nodes.inputs import cloud_to_spheres

    rng = np.random.default_rng(3)
    centres, radii = rng.uniform(-1, 1, (25, 3)), rng.uniform(0.01, 0.2, 25)
    layout, data = sphere_cloud(centres, radii)
    index, c, r = cloud_to_spheres(msg_of(layout, data), "world")
    assert index.tolist() == list(range(25))
    assert np.allclose(c, centres, atol=1e-6) and np.allclose(r, radii, atol=1e-7)
    empty_layout, empty = sphere_cloud(np.zeros((0, 3)), np.zeros(0))
    assert cloud_to_spheres(msg_of(empty_layout, empty), "world")[0].size == 0


def test_the_xyz_writer_reads_back_organized_and_not() -> None:
    pts = np.arange(2 * 3 * 3, dtype=np.float32).reshape(2, 3, 3)
    pts[1, 2] = np.nan
    layout, data = xyz_cloud(pts)
    assert (layout.height, layout.width, layout.point_step, layout.row_step) == (2, 3, 12, 36)
    assert np.array_equal(xyz_points(layout, data), pts.reshape(-1, 3)[:5])
    layout, data = xyz_cloud(pts.reshape(-1, 3)[:5])
    assert (layout.height, layout.width) == (1, 5)
