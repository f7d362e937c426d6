"""Static scenes: ``config/scenes/<name>.yaml``, obstacles that never expire (issue #20).

A scene file lists boxes, cylinders and spheres with their poses in the world frame::

    frame: world                       # optional; the world frame the poses are in
    obstacles:
      - {name: top, type: box, position: [0.55, 0.0, 0.19], size: [0.5, 0.8, 0.04]}
      - {name: leg, type: cylinder, position: [0.35, 0.35, 0.085], size: [0.04, 0.04, 0.17],
         orientation: [0.0, 0.0, 0.0, 1.0]}  # (x, y, z, w), optional
      - {name: lamp, type: sphere, position: [0.2, 0.5, 0.6], radius: 0.1}

``size`` is a Marker's scale: a box's edges x, y, z; a cylinder's diameter (x = y) and height
z, along its local z axis. The controller's session and the sim load the scene named by their
``scene`` parameter at start (:func:`load_scene`, by name or path) and add it as static shapes
(:func:`add_scene`): they take part in every edge and row like any shape, never expire, and
stay through a DELETEALL.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from reldist_ros.core.config import quaternion_matrix, share_dir
from reldist_ros.core.exceptions import ConfigError, InvalidInput
from reldist_ros.core.shapes import KIND_NAMES, SPHERE, half_extents

SCENE_NS = "scene"  # the obstacle keys of a scene: (SCENE_NS, name)


@dataclass(frozen=True)
class SceneObject:
    """One obstacle of a scene, validated."""

    name: str
    kind: str  # "box", "cylinder" or "sphere"
    position: tuple[float, float, float]  # [m] world frame
    orientation: tuple[float, float, float, float]  # (x, y, z, w)
    size: tuple[float, float, float]  # [m] marker scale (a sphere: its diameter three times)

    @property
    def key(self) -> tuple[str, str]:
        """The obstacle key of this object."""
        return (SCENE_NS, self.name)

    @property
    def half(self) -> tuple[float, float, float]:
        """Half extents as core/shapes.py takes them."""
        h = half_extents(KIND_NAMES[self.kind], self.size)
        return (float(h[0]), float(h[1]), float(h[2]))


def scene_path(name: str) -> Path:
    """The file of scene ``name``: a path to a YAML file, or ``config/scenes/<name>.yaml`` installed."""
    path = Path(name).expanduser()
    if path.suffix in (".yaml", ".yml") or path.is_file():
        if not path.is_file():
            raise ConfigError(f"scene file {name!r} does not exist")
        return path
    folder = share_dir() / "config" / "scenes"
    path = folder / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []
        raise ConfigError(f"unknown scene {name!r}: installed scenes are {known or '(none)'}")
    return path


def load_scene(name: str) -> tuple[SceneObject, ...]:
    """The objects of scene ``name`` (by name or path; "" = none); ConfigError naming what is wrong."""
    if not name:
        return ()
    path = scene_path(name)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"scene {path}: not YAML ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("obstacles"), list):
        raise ConfigError(f"scene {path}: needs a list 'obstacles'")
    objects = tuple(_object(path, i, o) for i, o in enumerate(data["obstacles"]))
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise ConfigError(
            f"scene {path}: obstacle names given twice: {sorted({n for n in names if names.count(n) > 1})}"
        )
    return objects


def _object(path: Path, i: int, o: Any) -> SceneObject:
    where = f"scene {path}, obstacle {i}"
    if not isinstance(o, dict):
        raise ConfigError(f"{where}: must be a mapping")
    unknown = set(o) - {"name", "type", "position", "orientation", "size", "radius"}
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)}")
    kind = o.get("type")
    if kind not in KIND_NAMES:
        raise ConfigError(f"{where}: type {kind!r} is not one of {sorted(KIND_NAMES)}")
    name = str(o.get("name", f"{kind}_{i}"))
    try:
        position = _numbers(o.get("position"), 3, "position")
        orientation = _numbers(o.get("orientation", [0.0, 0.0, 0.0, 1.0]), 4, "orientation")
        norm = float(np.linalg.norm(orientation))
        if abs(norm - 1.0) > 1e-3:
            raise InvalidInput(f"orientation {list(orientation)} is not a unit quaternion (x, y, z, w)")
        orientation = tuple(float(v) / norm for v in orientation)
        size: tuple[float, ...]
        if KIND_NAMES[kind] == SPHERE:
            if "radius" not in o:
                raise InvalidInput("a sphere needs 'radius'")
            size = (2.0 * float(o["radius"]),) * 3
        else:
            size = _numbers(o.get("size"), 3, "size")
            if KIND_NAMES[kind] != KIND_NAMES["box"] and size[0] != size[1]:
                raise InvalidInput(
                    f"a cylinder's size x and y (its diameter) must be equal, got {list(size)}"
                )
        obj = SceneObject(name, kind, position, orientation, size)  # type: ignore[arg-type]
        _ = obj.half  # checks the size
    except (InvalidInput, TypeError, ValueError) as exc:
        raise ConfigError(f"{where} ({name!r}): {exc}") from None
    return obj


def _numbers(value: Any, n: int, what: str) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise InvalidInput(f"{what} must be a list of {n} numbers, got {value!r}")
    out = tuple(float(v) for v in value)
    if not all(np.isfinite(out)):
        raise InvalidInput(f"{what} must be finite, got {list(out)}")
    return out


def add_scene(space: Any, objects: tuple[SceneObject, ...]) -> None:
    """Add ``objects`` to ``space`` (a RelativeDistanceSpace) as static shapes."""
    for o in objects:
        space.shapes.upsert(
            o.key, KIND_NAMES[o.kind], o.position, quaternion_matrix(o.orientation), o.half, space.w_safe,
            static=True,
        )  # fmt: skip
