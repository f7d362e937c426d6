"""PointCloud2 bytes <-> numpy, without ROS: the points of a camera's cloud, a cloud of spheres.

A cloud's layout is given as plain numbers (:class:`CloudLayout`: the fields' names, offsets,
datatypes and counts, width, height, point_step, row_step, endianness), so this module knows
no message class; the node copies them out of a ``sensor_msgs/PointCloud2``.

:func:`xyz_points` reads the FLOAT32 ``x``, ``y``, ``z`` of every point of the common layouts
(what depth_image_proc, RealSense, ZED and Kinect drivers publish): organized (height > 1)
or not; XYZ, XYZRGB, XYZI or any other fields beside them; any ``point_step`` (padding
between points) and any ``row_step`` (padding after a row). Points with a non-finite
coordinate (the NaN of a pixel without depth) are skipped. It reads the bytes in place with
a strided numpy view (no copy of the message) and copies the finite points out.

:func:`sphere_cloud` and :func:`xyz_cloud` write the little-endian bytes of the two clouds this
package publishes: spheres (FLOAT32 ``x, y, z, radius``: what ``obstacle_cloud`` carries and
``nodes/inputs.py cloud_to_spheres`` reads) and a camera's XYZ points (the sim camera).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core.exceptions import InvalidInput

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]

FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
MAX_POINTS = 4_000_000  # points per cloud beyond which a cloud is refused (a 4 MP camera)


@dataclass(frozen=True)
class Field:
    """One sensor_msgs/PointField: name, byte offset in a point, datatype (PointField constant), count."""

    name: str
    offset: int
    datatype: int
    count: int = 1


@dataclass(frozen=True)
class CloudLayout:
    """The layout of a PointCloud2's ``data``: fields, width x height points, their steps [bytes]."""

    fields: tuple[Field, ...]
    width: int
    height: int
    point_step: int
    row_step: int
    is_bigendian: bool = False

    @property
    def num_points(self) -> int:
        """Width x height, NaN points included."""
        return self.width * self.height


XYZ_FIELDS = (Field("x", 0, FLOAT32), Field("y", 4, FLOAT32), Field("z", 8, FLOAT32))
SPHERE_FIELDS = (*XYZ_FIELDS, Field("radius", 12, FLOAT32))


def xyz_points(layout: CloudLayout, data: bytes | memoryview | npt.NDArray[np.uint8]) -> Float32Array:
    """The finite points (n, 3) float32 [m] of a cloud, in its own frame, in row-major order.

    Raises:
        InvalidInput: naming what is wrong: no FLOAT32 x, y, z; big-endian; steps that do not
            hold the fields or a row; fewer bytes than the layout needs; too many points.
    """
    offsets = _xyz_offsets(layout)
    w, h, step, row = layout.width, layout.height, layout.point_step, layout.row_step
    if w <= 0 or h <= 0:
        return np.zeros((0, 3), dtype=np.float32)
    if layout.num_points > MAX_POINTS:
        raise InvalidInput(f"cloud: {w} x {h} points, more than the limit {MAX_POINTS}; dropped")
    if row < w * step:
        raise InvalidInput(f"cloud: row_step {row} is less than width {w} x point_step {step}; dropped")
    buf = np.frombuffer(data, dtype=np.uint8)
    need = (h - 1) * row + w * step
    if buf.shape[0] < need:
        raise InvalidInput(
            f"cloud: {buf.shape[0]} bytes of data, the layout ({w} x {h}, point_step {step}, "
            f"row_step {row}) needs {need}; dropped"
        )
    x0 = offsets[0]
    if offsets == (x0, x0 + 4, x0 + 8):  # x, y, z side by side: one strided view of all three
        view = np.ndarray((h, w, 3), dtype="<f4", buffer=buf, offset=x0, strides=(row, step, 4))
        pts = view.reshape(h * w, 3)  # a copy only where rows are padded
    else:
        pts = np.stack(
            [np.ndarray((h, w), dtype="<f4", buffer=buf, offset=o, strides=(row, step)) for o in offsets],
            axis=-1,
        ).reshape(h * w, 3)
    # A pixel without depth is NaN in z (depth_image_proc writes NaN in all three): test z
    # first, then all three of the points left (a sum of columns: finite exactly when all
    # three are, as NaN and inf propagate; a camera's coordinates cannot overflow it).
    z_ok = np.flatnonzero(np.isfinite(pts[:, 2]))
    sub = pts[z_ok]
    total = sub[:, 0] + sub[:, 1]
    total += sub[:, 2]
    ok = z_ok[np.isfinite(total)]
    return np.ascontiguousarray(pts[ok], dtype=np.float32)


def _xyz_offsets(layout: CloudLayout) -> tuple[int, int, int]:
    """The byte offsets of FLOAT32 x, y, z, checked against point_step and endianness."""
    if layout.is_bigendian:
        raise InvalidInput("cloud: big-endian clouds are not supported; dropped")
    fields = {f.name: f for f in layout.fields}
    bad = [
        n for n in ("x", "y", "z") if n not in fields or fields[n].datatype != FLOAT32 or fields[n].count != 1
    ]
    if bad:
        have = [(f.name, f.datatype) for f in layout.fields]
        raise InvalidInput(
            f"cloud: needs FLOAT32 (7) fields x, y, z; missing or not float32: {bad} "
            f"(fields: {have}); dropped"
        )
    offsets = (fields["x"].offset, fields["y"].offset, fields["z"].offset)
    if min(offsets) < 0 or max(offsets) + 4 > layout.point_step:
        raise InvalidInput(
            f"cloud: x, y, z at offsets {list(offsets)} do not fit in point_step {layout.point_step}; dropped"
        )
    return offsets


def sphere_cloud(centres: npt.ArrayLike, radii: npt.ArrayLike) -> tuple[CloudLayout, bytes]:
    """The layout and bytes of a cloud of spheres: FLOAT32 x, y, z, radius [m], one point each."""
    c = np.asarray(centres, dtype=np.float32).reshape(-1, 3)
    r = np.asarray(radii, dtype=np.float32).reshape(-1, 1)
    if c.shape[0] != r.shape[0]:
        raise InvalidInput(f"sphere_cloud: {c.shape[0]} centres but {r.shape[0]} radii")
    data = np.ascontiguousarray(np.hstack([c, r]), dtype="<f4").tobytes()
    return CloudLayout(SPHERE_FIELDS, c.shape[0], 1, 16, 16 * c.shape[0]), data


def xyz_cloud(points: npt.ArrayLike) -> tuple[CloudLayout, bytes]:
    """The layout and bytes of an XYZ FLOAT32 cloud; ``points`` (h, w, 3) is organized, (n, 3) not."""
    p = np.asarray(points, dtype="<f4")
    if p.ndim == 2:
        p = p.reshape(1, -1, 3)
    if p.ndim != 3 or p.shape[2] != 3:
        raise InvalidInput(f"xyz_cloud: points must be (h, w, 3) or (n, 3), got {p.shape}")
    h, w = p.shape[:2]
    return CloudLayout(XYZ_FIELDS, w, h, 12, 12 * w), np.ascontiguousarray(p).tobytes()


def layout_of(
    fields: Sequence[tuple[str, int, int, int]],
    width: int,
    height: int,
    point_step: int,
    row_step: int,
    is_bigendian: bool,
) -> CloudLayout:
    """A :class:`CloudLayout` from (name, offset, datatype, count) tuples and the message's numbers."""
    return CloudLayout(
        tuple(Field(str(n), int(o), int(d), int(c)) for n, o, d, c in fields),
        int(width),
        int(height),
        int(point_step),
        int(row_step),
        bool(is_bigendian),
    )
