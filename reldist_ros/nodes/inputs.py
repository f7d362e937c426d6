"""Validation of incoming ROS messages into plain numbers, shared by the nodes.

Every function either returns clean numpy data or raises
:class:`~reldist_ros.core.exceptions.InvalidInput` with a message that names what is wrong,
so a node can log one throttled warning and drop the input. There is no tf2 here: a pose or a
marker in a frame other than the world frame is rejected, never guessed.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.core.config import quaternion_matrix
from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.core.inbox import HOLD_CAPACITY, HOLD_MAX_AHEAD_NS, StampedInbox
from reldist_ros.core.obstacles import MAX_OBSTACLE_RADIUS, ObstacleUpdate

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.intp]

QUATERNION_TOLERANCE = 1e-3  # | |q| - 1 | above this is not a unit quaternion
MAX_MARKERS = 1000  # markers per MarkerArray message beyond which the message is refused
INPUT_DEPTH = 100  # [messages] keep-last queue of the nodes' target and obstacle subscriptions

# visualization_msgs/Marker constants (kept here to avoid importing the message in tests)
MARKER_CUBE = 1
MARKER_SPHERE = 2
MARKER_CYLINDER = 3
MARKER_SPHERE_LIST = 7
MAX_LIST_POINTS = 1000  # points of one SPHERE_LIST beyond which the marker is refused
ACTION_ADD = 0  # ADD and MODIFY share the value 0
ACTION_DELETE = 2
ACTION_DELETEALL = 3


def quaternion_to_matrix(x: float, y: float, z: float, w: float) -> FloatArray:
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w) (:func:`core.config.quaternion_matrix`)."""
    return quaternion_matrix((x, y, z, w))


def check_frame(frame_id: str, world_frame: str, what: str) -> None:
    """Raise unless ``frame_id`` is the world frame."""
    if frame_id != world_frame:
        raise InvalidInput(
            f"{what}: frame_id {frame_id!r} is not the world frame {world_frame!r} "
            "(no tf2 here: not transformed)"
        )


def pose_to_arrays(msg: object, world_frame: str, what: str = "target") -> tuple[FloatArray, FloatArray]:
    """Position (3,) and rotation (3, 3) of a geometry_msgs/PoseStamped."""
    check_frame(msg.header.frame_id, world_frame, what)  # type: ignore[attr-defined]
    pose = msg.pose  # type: ignore[attr-defined]
    p = np.array([pose.position.x, pose.position.y, pose.position.z], dtype=float)
    o = pose.orientation
    quat = np.array([o.x, o.y, o.z, o.w], dtype=float)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(quat))):
        raise InvalidInput(
            f"{what}: pose has non-finite values: position {p.tolist()}, orientation {quat.tolist()}"
        )
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise InvalidInput(f"{what}: orientation {quat.tolist()} is not a unit quaternion (norm {norm:.6f})")
    quat /= norm
    return p, quaternion_to_matrix(*quat)


def markers_to_updates(
    msg: object, world_frame: str, max_markers: int = MAX_MARKERS
) -> tuple[list[ObstacleUpdate], list[str]]:
    """Validated obstacle operations of a visualization_msgs/MarkerArray, and the errors.

    Each marker is judged on its own: a bad marker is reported and skipped, the good ones of
    the same message are kept. A key given twice in one message is refused both times (which
    of them is meant cannot be known). A message with more than ``max_markers`` markers is
    refused whole.
    """
    markers: Sequence[object] = msg.markers  # type: ignore[attr-defined]
    if len(markers) > max_markers:
        return [], [
            f"obstacles: message has {len(markers)} markers, more than the limit {max_markers}; dropped"
        ]
    updates: list[ObstacleUpdate] = []
    errors: list[str] = []
    seen: dict[Hashable, int] = {}
    for m in markers:
        if m.action == ACTION_DELETEALL:  # type: ignore[attr-defined]
            updates.append(ObstacleUpdate("clear"))
            continue
        key = (m.ns, int(m.id))  # type: ignore[attr-defined]
        seen[key] = seen.get(key, 0) + 1
    duplicated = {k for k, n in seen.items() if n > 1}
    for k in duplicated:
        errors.append(f"obstacles: marker key {k} appears more than once in one message; all dropped")
    for m in markers:
        action = m.action  # type: ignore[attr-defined]
        if action == ACTION_DELETEALL:
            continue
        key = (m.ns, int(m.id))  # type: ignore[attr-defined]
        if key in duplicated:
            continue
        if action == ACTION_DELETE:
            updates.append(ObstacleUpdate("delete", key))
            continue
        if action != ACTION_ADD:
            errors.append(f"obstacles: marker {key} has unknown action {action}; dropped")
            continue
        try:
            updates.append(_marker(m, key, world_frame))
        except InvalidInput as exc:
            errors.append(str(exc))
    return updates, errors


def _marker(m: object, key: Hashable, world_frame: str) -> ObstacleUpdate:
    """The upsert of one ADD marker: SPHERE, CUBE, CYLINDER or SPHERE_LIST (InvalidInput otherwise).

    An ellipsoidal SPHERE (unequal scale) or an elliptic CYLINDER (scale.x != scale.y) is
    *enclosed* (the sphere of the largest diameter, the cylinder of the larger diameter),
    never dropped, with a warning in the update's ``warning`` (the session returns it).
    """
    warnings: list[str] = []
    kind = m.type  # type: ignore[attr-defined]
    if kind not in (MARKER_SPHERE, MARKER_CUBE, MARKER_CYLINDER, MARKER_SPHERE_LIST):
        raise InvalidInput(
            f"obstacles: marker {key} has type {kind}; supported are SPHERE (2), CUBE (1), CYLINDER (3) "
            "and SPHERE_LIST (7); dropped"
        )
    check_frame(m.header.frame_id, world_frame, f"obstacles: marker {key}")  # type: ignore[attr-defined]
    p = m.pose.position  # type: ignore[attr-defined]
    centre = (float(p.x), float(p.y), float(p.z))
    if not all(math.isfinite(c) for c in centre):
        raise InvalidInput(f"obstacles: marker {key} has a non-finite position {centre}; dropped")
    sc = m.scale  # type: ignore[attr-defined]
    scale = (float(sc.x), float(sc.y), float(sc.z))
    lt = m.lifetime  # type: ignore[attr-defined]
    lifetime = max(0.0, float(lt.sec) + 1e-9 * float(lt.nanosec))
    if kind == MARKER_SPHERE:
        radius = _radius(key, scale, warnings, "SPHERE")
        return ObstacleUpdate("upsert", key, centre, radius, lifetime, warning="".join(warnings))
    quat = _orientation(m, key)
    if kind == MARKER_SPHERE_LIST:
        radius = _radius(key, scale, warnings, "SPHERE_LIST")
        given: Sequence[Any] = m.points  # type: ignore[attr-defined]
        pts: FloatArray = np.array([[q.x, q.y, q.z] for q in given], dtype=np.float64).reshape(-1, 3)
        if pts.shape[0] > MAX_LIST_POINTS:
            raise InvalidInput(
                f"obstacles: SPHERE_LIST {key} has {pts.shape[0]} points, over {MAX_LIST_POINTS}"
            )
        if not np.all(np.isfinite(pts)):
            raise InvalidInput(f"obstacles: SPHERE_LIST {key} has non-finite points; dropped")
        world = pts @ quaternion_to_matrix(*quat).T + np.array(centre)  # the points are in the marker's pose
        return ObstacleUpdate(
            "upsert", key, centre, radius, lifetime, shape="sphere_list",
            points=tuple((float(a), float(b), float(c)) for a, b, c in world.tolist()),
            warning="".join(warnings),
        )  # fmt: skip
    size = scale
    if kind == MARKER_CYLINDER and scale[0] != scale[1]:
        size = (max(scale[0], scale[1]),) * 2 + (scale[2],)
        warnings.append(
            f"obstacles: CYLINDER {key} has scale.x={scale[0]} != scale.y={scale[1]} (an elliptic "
            f"cylinder): enclosed by the cylinder of diameter {size[0]}"
        )
    if not all(math.isfinite(v) and 0.0 < v <= 2 * MAX_OBSTACLE_RADIUS for v in size):
        raise InvalidInput(
            f"obstacles: marker {key} has scale {scale}; need 0 < each <= {2 * MAX_OBSTACLE_RADIUS} m; "
            "dropped"
        )
    shape = "box" if kind == MARKER_CUBE else "cylinder"
    return ObstacleUpdate(
        "upsert",
        key,
        centre,
        0.0,
        lifetime,
        shape=shape,
        orientation=quat,
        size=size,
        warning="".join(warnings),
    )


def _radius(key: Hashable, scale: tuple[float, float, float], warnings: list[str], what: str) -> float:
    """The radius of a SPHERE (or a SPHERE_LIST's spheres): an ellipsoid is enclosed, with a warning."""
    diameter = scale[0]
    if not (scale[0] == scale[1] == scale[2]) and all(math.isfinite(v) and v > 0 for v in scale):
        diameter = max(scale)
        warnings.append(
            f"obstacles: {what} {key} has unequal scale {scale} (an ellipsoid): enclosed by the sphere "
            f"of diameter {diameter}"
        )
    radius = 0.5 * diameter
    if not (math.isfinite(radius) and 0.0 < radius <= MAX_OBSTACLE_RADIUS):
        raise InvalidInput(
            f"obstacles: marker {key} has diameter scale.x={diameter}; need 0 < diameter <= "
            f"{2 * MAX_OBSTACLE_RADIUS} m; dropped"
        )
    return radius


def _orientation(m: object, key: Hashable) -> tuple[float, float, float, float]:
    """The marker's unit quaternion (x, y, z, w); all zeros (unset) is the identity, as RViz takes it."""
    o = m.pose.orientation  # type: ignore[attr-defined]
    quat = np.array([o.x, o.y, o.z, o.w], dtype=float)
    if not np.all(np.isfinite(quat)):
        raise InvalidInput(f"obstacles: marker {key} has a non-finite orientation {quat.tolist()}; dropped")
    norm = float(np.linalg.norm(quat))
    if norm == 0.0:
        return (0.0, 0.0, 0.0, 1.0)
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise InvalidInput(
            f"obstacles: marker {key} orientation {quat.tolist()} is not a unit quaternion; dropped"
        )
    x, y, z, w = (quat / norm).tolist()
    return (x, y, z, w)


class JointStateMapper:
    """Turns sensor_msgs/JointState into q (command order), checking names and values."""

    def __init__(self, controlled: Sequence[str], known: Sequence[str]) -> None:
        """``controlled`` joints (command order) must all be present; ``known`` may be."""
        self.controlled = tuple(controlled)
        self.known = frozenset(known) | frozenset(controlled)
        self._cache: dict[tuple[str, ...], npt.NDArray[np.intp]] = {}

    def positions(
        self, names: Sequence[str], values: npt.ArrayLike, what: str = "joint_states"
    ) -> FloatArray:
        """Q (nv,) in command order from a message's ``name`` and ``position`` arrays."""
        key = tuple(names)
        index = self._cache.get(key)
        if index is None:
            index = self._index(key, what)
            if len(self._cache) < 64:
                self._cache[key] = index
        q = np.asarray(values, dtype=float)
        if q.shape != (len(key),):
            raise InvalidInput(f"{what}: {len(key)} names but {q.size} positions; dropped")
        q = q[index]
        # (q @ q is finite when every value is, unless they are huge: then the elementwise test)
        if not math.isfinite(float(q @ q)) and not np.all(np.isfinite(q)):
            raise InvalidInput(f"{what}: non-finite positions {q.tolist()}; dropped")
        return q

    def _index(self, names: tuple[str, ...], what: str) -> npt.NDArray[np.intp]:
        unknown = sorted(set(names) - self.known)
        if unknown:
            raise InvalidInput(f"{what}: unknown joint names {unknown}; dropped")
        if len(set(names)) != len(names):
            raise InvalidInput(f"{what}: duplicate joint names in {list(names)}; dropped")
        missing = [j for j in self.controlled if j not in names]
        if missing:
            raise InvalidInput(f"{what}: missing joints {missing}; dropped")
        return np.array([names.index(j) for j in self.controlled], dtype=np.intp)


_PC2_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32


def cloud_to_spheres(
    msg: object, world_frame: str, max_points: int = 100_000
) -> tuple[IndexArray, FloatArray, FloatArray]:
    """Indices (n,) of the points kept, centres (n, 3) [m] and radii (n,) [m] of a PointCloud2 of spheres.

    The cloud needs FLOAT32 fields ``x``, ``y``, ``z`` and ``radius`` (a perception pipeline's
    obstacle output: one point per sphere). Parsed with numpy straight from the message's
    bytes: a 500-sphere cloud costs microseconds, where a 500-marker MarkerArray costs rclpy
    tens of milliseconds to deserialise. Points with non-finite values or a radius outside
    (0, MAX_OBSTACLE_RADIUS] are dropped (their indices are missing from the first array).
    """
    check_frame(msg.header.frame_id, world_frame, "obstacle_cloud")  # type: ignore[attr-defined]
    fields = {f.name: f for f in msg.fields}  # type: ignore[attr-defined]
    missing = [n for n in ("x", "y", "z", "radius") if n not in fields or fields[n].datatype != _PC2_FLOAT32]
    if missing:
        raise InvalidInput(
            f"obstacle_cloud: needs FLOAT32 fields x, y, z, radius; missing or not float32: {missing}"
        )
    n = int(msg.width) * int(msg.height)  # type: ignore[attr-defined]
    step = int(msg.point_step)  # type: ignore[attr-defined]
    if n > max_points:
        raise InvalidInput(f"obstacle_cloud: {n} points, more than the limit {max_points}; dropped")
    if msg.is_bigendian:  # type: ignore[attr-defined]
        raise InvalidInput("obstacle_cloud: big-endian clouds are not supported; dropped")
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8)  # type: ignore[attr-defined]
    if step < 16 or data.shape[0] < n * step:
        raise InvalidInput(
            f"obstacle_cloud: {data.shape[0]} bytes cannot hold {n} points of {step} bytes; dropped"
        )
    dtype = np.dtype(
        {
            "names": ["x", "y", "z", "radius"],
            "formats": ["<f4"] * 4,
            "offsets": [int(fields[k].offset) for k in ("x", "y", "z", "radius")],
            "itemsize": step,
        }
    )
    pts = np.frombuffer(data[: n * step].tobytes(), dtype=dtype, count=n)
    centres = np.stack([pts["x"], pts["y"], pts["z"]], axis=1).astype(float)
    radii = pts["radius"].astype(float)
    ok = (
        np.all(np.isfinite(centres), axis=1)
        & np.isfinite(radii)
        & (radii > 0)
        & (radii <= MAX_OBSTACLE_RADIUS)
    )
    return np.flatnonzero(ok), centres[ok], radii[ok]


def stamp_ns(header: object) -> int:
    """[ns] of a std_msgs/Header's stamp."""
    stamp = header.stamp  # type: ignore[attr-defined]
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_stamp_ns(msg: object) -> int:
    """[ns] the header stamp of a stamped message (PoseStamped, PointCloud2, JointState, ...)."""
    return stamp_ns(msg.header)  # type: ignore[attr-defined]


def markers_stamp_ns(msg: object) -> int:
    """[ns] the latest header stamp of a MarkerArray's markers (0 if it has none)."""
    return max((stamp_ns(m.header) for m in msg.markers), default=0)  # type: ignore[attr-defined]


__all__ = ["HOLD_CAPACITY", "HOLD_MAX_AHEAD_NS", "StampedInbox"]  # re-exported from core.inbox
