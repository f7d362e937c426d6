"""Robots as data: load a robot file (``robots/<robot>.yaml``) into frozen, validated specs.

Two kinds of file, kept apart so that neither can be mistaken for the other:

* ``robots/<robot>.yaml``, the robot description: one ``robot`` section (below);
* ``config/<robot>.yaml``, a ROS 2 parameter file (``/**/<node>: ros__parameters:``) with the
  robot's parameter values for the nodes (``reldist_controller``, ``reldist_sim``): what
  ``--params-file`` takes, and the defaults a node started with ``-p robot:=<robot>`` uses.
  :func:`load_robot` attaches them to the spec (``controller``, ``sim``).

Which robot (:func:`find_robot`; the ``robot`` parameter, every ``--robot``):

* a bare name (``lwr``): ``<name>.yaml`` in the folders of ``RELDIST_ROS_ROBOT_PATH``
  (``:``-separated, searched first, like ``ROS_PACKAGE_PATH``), then this package's robots/;
* a path: anything containing a ``/`` or ending in ``.yaml`` (``/abs/panda.yaml``,
  ``./panda.yaml``, ``panda.yaml``; relative to the working directory);
* a URI (``package://<pkg>/robots/panda.yaml``, any scheme of :func:`resolve_uri`).

Its parameter file (:func:`robot_params_file`): ``<stem>.params.yaml`` beside the robot file,
else, in a package laid out as this one (``robots/`` beside ``config/``), ``config/<stem>.yaml``;
or given explicitly (``load_robot(robot, params=...)``; for a node, ROS's own ``--params-file``,
whose values override these defaults). Its ``robot:`` entry must name the same robot: the
robot file's ``name``, its stem, or a path or URI of the same file.

The robot section (see ``robots/lwr.yaml`` for a commented example):

``robot``
    ``urdf`` (a URI, see :func:`resolve_uri`), ``joints`` (the controlled joints, in command
    order), ``locked_joints`` (name: value; every other joint of the URDF is locked at 0),
    ``home`` (rad, one per controlled joint), ``points`` (virtual points: ``name``, ``frame``,
    ``offset`` [m] in that frame, ``radius`` [m]; a point with a radius > 0 is a collision
    sphere), ``targets`` (the poses that come in on topics), ``goals`` (goal edges),
    ``link_edges`` (``none``, ``all`` or a list of point-name pairs), ``report``
    (which goal the tip error and the orientation offset are measured on), ``joint_limits``
    (core/limits.py) and, optionally, ``self_collision``: groups of points (names, or prefixes
    ending in ``*``) whose collision spheres must keep clear of every other group's (Baxter's
    two arms).

Only ``yaml.safe_load`` is used; every value is checked here (and the URDF-dependent ones in
core/robot.py), so that a bad file fails at start-up with a message that names the file, the
field and the value, never in the control loop. Unknown keys are errors too (a misspelt
``joint_limit:`` would otherwise drop the limits without a word).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from reldist_ros.core.exceptions import ConfigError, UnknownRobot
from reldist_ros.core.limits import JointLimitSpec, load_joint_limits_file, merged_limits, parse_joint_limits

PACKAGE = "reldist_ros"
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class PointSpec:
    """A virtual point p_j attached to a robot frame (Sec. II)."""

    name: str
    frame: str
    offset: tuple[float, float, float]  # [m], in the frame
    radius: float  # [m], collision sphere radius; 0 = not a collision point


@dataclass(frozen=True)
class TargetSpec:
    """A pose that arrives on a topic (geometry_msgs/PoseStamped in the world frame)."""

    name: str
    topic: str
    position: tuple[float, float, float]  # [m] initial position, world frame
    orientation: tuple[float, float, float, float]  # initial quaternion (x, y, z, w)


@dataclass(frozen=True)
class GoalSpec:
    """A goal edge between robot point ``point`` and a goal vertex (Eq. 5-6).

    The goal vertex is either ``target`` (a TargetSpec name) displaced by ``offset`` [m]
    expressed in the target frame, or ``attach`` (another robot point name): a robot-robot
    goal edge whose both ends move with the robot (Baxter's bottle tip above the cup).
    """

    name: str
    point: str
    target: str | None
    attach: str | None
    offset: tuple[float, float, float]
    weight: float  # w_jl
    k: float  # [1/m] growth constant of psi = 1 - exp(-k d)
    desired: float  # phi*_goal (0 for reaching)


@dataclass(frozen=True)
class ReportSpec:
    """Which goals the tip error and the orientation offset are measured on."""

    tip_goal: str
    axis_goal: str | None  # goal whose point and the tip point define the tool axis


@dataclass(frozen=True)
class RobotSpec:
    """Everything that describes one robot; built by :func:`load_robot`."""

    name: str
    urdf: Path
    joints: tuple[str, ...]
    locked_joints: dict[str, float]
    home: tuple[float, ...]
    points: tuple[PointSpec, ...]
    targets: tuple[TargetSpec, ...]
    goals: tuple[GoalSpec, ...]
    link_edges: tuple[tuple[str, str], ...]
    report: ReportSpec
    controller: dict[str, Any] = field(default_factory=dict)  # config/<robot>.yaml, reldist_controller
    sim: dict[str, Any] = field(default_factory=dict)  # config/<robot>.yaml, reldist_sim
    source: Path | None = None  # the YAML file it came from
    # Groups of point names; the collision points of different groups must not meet.
    self_collision: tuple[tuple[str, ...], ...] = ()
    # Per-joint acceleration and jerk limits (and lowered velocity limits), by joint name:
    # the robot file's ``joint_limits:`` (MoveIt's joint_limits.yaml layout; core/limits.py).
    joint_limits: dict[str, JointLimitSpec] = field(default_factory=dict)

    def point_index(self, name: str) -> int:
        """Index of the point called ``name`` (raises ConfigError listing the valid names)."""
        for i, p in enumerate(self.points):
            if p.name == name:
                return i
        raise ConfigError(
            f"{self.name}: no virtual point {name!r}; points are {[p.name for p in self.points]}"
        )

    def target(self, name: str) -> TargetSpec:
        """The target called ``name``."""
        for t in self.targets:
            if t.name == name:
                return t
        raise ConfigError(f"{self.name}: no target {name!r}; targets are {[t.name for t in self.targets]}")


def quaternion_matrix(quaternion: tuple[float, float, float, float] | npt.ArrayLike) -> FloatArray:
    """Rotation matrix (3, 3) of a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in np.asarray(quaternion, dtype=float).reshape(4))
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


ROBOT_PATH_ENV = "RELDIST_ROS_ROBOT_PATH"  # folders of robot files, searched before robots/
ROBOT_FILE_SUFFIXES = (".yaml", ".yml")
PARAMS_SUFFIX = ".params.yaml"  # <stem>.params.yaml beside a robot file: its parameter file
URI_SCHEMES = ("package://", "pybullet_data://", "example-robot-data://", "file://")


def share_dir() -> Path:
    """The share directory that belongs to the running code.

    Code imported from a source checkout uses that checkout's robots/, config/ and urdf/; code imported
    from an install prefix finds its share directory through the ament index, exactly as
    ``ros2 run`` finds the executables. (More robot folders: ``RELDIST_ROS_ROBOT_PATH``,
    :func:`robot_path`.)
    """
    source = Path(__file__).resolve().parents[2]
    if (source / "package.xml").is_file() and (source / "robots").is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE))
    except (ImportError, LookupError, OSError, ValueError) as exc:
        raise ConfigError(
            f"cannot find the {PACKAGE} share directory ({exc}): source install/setup.bash "
            "(or scripts/env.sh) so that the ament index lists it"
        ) from None


def resolve_uri(uri: str, base: Path | None = None, where: str = "file") -> Path:
    """Turn a robot-file URI into an existing path.

    Schemes: ``package://<pkg>/<path>`` (the package's share dir: this package's is the running
    code's, :func:`share_dir`; any other's through the ament index, example-robot-data's also
    without it, :func:`package_share`), ``pybullet_data://<path>`` (pybullet_data),
    ``example-robot-data://<path>`` (example-robot-data's share dir, e.g.
    ``robots/baxter_description/urdf/baxter.urdf``), ``file://<absolute path>``, or a plain file
    path (relative to ``base``, the robot file's folder, when given). ``where`` names the field
    in the error (ConfigError: the URI and the path it resolved to, or why it did not resolve).
    """
    if uri.startswith("package://"):
        package, _, rest = uri[len("package://") :].partition("/")
        if not package or not rest:
            raise ConfigError(f"{where}: {uri!r} is not package://<package>/<path>")
        try:
            path = package_share(package) / rest
        except ConfigError as exc:
            raise ConfigError(f"{where}: {uri!r} does not resolve: {exc}") from None
    elif uri.startswith("pybullet_data://"):
        import pybullet_data

        path = Path(pybullet_data.getDataPath()) / uri[len("pybullet_data://") :]
    elif uri.startswith("example-robot-data://"):
        try:
            path = example_robot_data_share() / uri[len("example-robot-data://") :]
        except ConfigError as exc:
            raise ConfigError(f"{where}: {uri!r} does not resolve: {exc}") from None
    elif uri.startswith("file://"):
        path = Path(uri[len("file://") :])
    elif "://" in uri:
        raise ConfigError(
            f"{where}: {uri!r} has an unknown scheme; use one of {list(URI_SCHEMES)} or a file path"
        )
    else:
        path = Path(uri).expanduser()
        if base is not None and not path.is_absolute():
            path = base / path
    if not path.is_file():
        raise ConfigError(f"{where}: {uri!r} resolves to {path}, which does not exist")
    return path


def package_share(package: str) -> Path:
    """The share directory of ROS package ``package``, as ``package://<package>/`` means it.

    This package's is the running code's (:func:`share_dir`: a source checkout's own files);
    any other comes from the ament index (``AMENT_PREFIX_PATH``), as
    ``get_package_share_directory`` finds it. example-robot-data installed from PyPI is not in
    the ament index unless its cmeel prefix is on ``AMENT_PREFIX_PATH``: then its cmeel share.
    Raises ConfigError naming the package.
    """
    if package == PACKAGE:
        return share_dir()
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package))
    except ImportError:
        reason = "ament_index_python is not installed"
    except (LookupError, ValueError, OSError):
        reason = "it is not in the ament index (AMENT_PREFIX_PATH): source its workspace's setup.bash"
    if package == "example-robot-data":
        return example_robot_data_share()
    raise ConfigError(f"package {package!r} not found: {reason}")


def example_robot_data_share() -> Path:
    """example-robot-data's share directory (site-packages/cmeel.prefix/share/example-robot-data)."""
    for entry in sys.path:
        candidate = Path(entry) / "cmeel.prefix" / "share" / "example-robot-data"
        if (candidate / "robots").is_dir():
            return candidate
    raise ConfigError("example-robot-data is not installed (pip install example-robot-data)")


def robot_path() -> tuple[Path, ...]:
    """The folders a bare robot name is looked up in, first first.

    ``RELDIST_ROS_ROBOT_PATH`` (folders separated by ``:``; empty entries skipped), then this
    package's robots/. A robot found earlier shadows one of the same name later (an overlay).
    """
    extra = [Path(p).expanduser() for p in os.environ.get(ROBOT_PATH_ENV, "").split(os.pathsep) if p]
    return (*extra, share_dir() / "robots")


def is_robot_path(robot: str) -> bool:
    """Whether ``robot`` names a file (a path or a URI) rather than a robot by name."""
    return "/" in robot or os.sep in robot or robot.endswith(ROBOT_FILE_SUFFIXES)


def find_robot(robot: str | Path) -> Path:
    """The robot file that ``robot`` (a name, a path or a URI: see the module docstring) names.

    Raises UnknownRobot for a name found nowhere, ConfigError for a path or URI that does not
    lead to a robot file (naming what it resolved to).
    """
    if not isinstance(robot, str | Path) or not str(robot):
        raise UnknownRobot(repr(robot), available_robots(), robot_path())
    text = str(robot)
    if "://" in text:
        path = resolve_uri(text, where="robot")
    elif isinstance(robot, Path) or is_robot_path(text):
        path = Path(text).expanduser().absolute()  # the working directory's, once
        if not path.is_file():
            raise ConfigError(f"robot: robot file {text!r} ({path}) does not exist")
    else:
        found = [d / f"{text}.yaml" for d in robot_path() if (d / f"{text}.yaml").is_file()]
        found = [p for p in found if _is_robot_file(p)]
        if not found:
            raise UnknownRobot(text, available_robots(), robot_path())
        return found[0]
    if not _is_robot_file(path):
        raise ConfigError(
            f"robot: {text!r} ({path}) is not a robot file: it needs a top-level 'robot:' mapping"
            + (" (this is a ROS parameter file)" if _is_parameter_file(path) else "")
        )
    return path


def robot_params_file(path: Path) -> Path | None:
    """The parameter file that belongs to robot file ``path``, if it has one.

    ``<stem>.params.yaml`` beside it; else, when it lies in a ``robots/`` folder (this package's
    layout, or a user's package laid out the same way), ``../config/<stem>.yaml``.
    """
    path = Path(path)
    stem = path.name[: -len(path.suffix)] if path.suffix else path.name
    beside = path.with_name(stem + PARAMS_SUFFIX)
    if beside.is_file():
        return beside
    config = path.parent.parent / "config" / f"{stem}.yaml"
    if path.parent.name == "robots" and config.is_file():
        return config
    return None


def available_robots() -> list[str]:
    """Names of the robots a bare name finds: every robot file of :func:`robot_path`."""
    names: set[str] = set()
    for folder in robot_path():
        if folder.is_dir():
            names.update(p.stem for p in folder.glob("*.yaml") if _is_robot_file(p))
    return sorted(names)


def _read_yaml(path: Path) -> Any:
    try:
        with Path(path).open() as f:
            return yaml.safe_load(f)
    except (OSError, yaml.YAMLError):
        return None


def _is_robot_file(path: Path) -> bool:
    data = _read_yaml(path)
    return isinstance(data, dict) and isinstance(data.get("robot"), dict)


def _is_parameter_file(path: Path) -> bool:
    data = _read_yaml(path)
    return isinstance(data, dict) and any(
        isinstance(v, dict) and "ros__parameters" in v for v in data.values()
    )


def load_robot(robot: str | Path, params: str | Path | None = None) -> RobotSpec:
    """Load and validate a robot file with its parameter file.

    ``robot``: a name, a path or a URI (:func:`find_robot`). ``params``: its parameter file
    (default: :func:`robot_params_file`'s; none: the table's defaults). Raises UnknownRobot /
    ConfigError.
    """
    path = find_robot(robot)
    spec = load_robot_file(path)
    if params is not None:
        params_path = Path(params).expanduser()
        if not params_path.is_file():
            raise ConfigError(
                f"params: parameter file {str(params)!r} ({params_path.absolute()}) does not exist"
            )
    else:
        found = robot_params_file(path)
        if found is None:
            return spec
        params_path = found
    return replace(
        spec,
        controller=load_parameters(params_path, CONTROLLER_NODE, spec.name, robot_file=path),
        sim=load_parameters(params_path, SIM_NODE, spec.name, robot_file=path),
    )


def names_robot(value: Any, robot_file: Path, name: str) -> bool:
    """Whether a parameter file's ``robot: value`` names the robot of ``robot_file`` (called ``name``).

    Its name, its file's stem, or a path or URI of the same file.
    """
    if not isinstance(value, str) or not value:
        return False
    path = Path(robot_file)
    if value in (name, path.stem):
        return True
    try:
        return find_robot(value).resolve() == path.resolve()
    except ConfigError:
        return False


def with_joint_limits_file(spec: RobotSpec, path: str) -> RobotSpec:
    """``spec`` with the limits of a MoveIt-style joint_limits.yaml over its own (``""``: unchanged)."""
    if not path:
        return spec
    return replace(
        spec, joint_limits=merged_limits(spec.joint_limits, load_joint_limits_file(path, spec.joints))
    )


CONTROLLER_NODE = "reldist_controller"
SIM_NODE = "reldist_sim"


def load_parameters(
    path: Path, node: str, robot: str | None = None, robot_file: Path | None = None
) -> dict[str, Any]:
    """The ``ros__parameters`` of ``node`` in a ROS 2 parameter file (without ``robot``).

    Keys ``node``, ``/node`` and ``/**/node`` name the node; ``/**`` (every node) is merged
    under them. Raises ConfigError if the file is not a parameter file, or names another
    robot than ``robot`` (with ``robot_file``: also a path or URI of that file, or its stem;
    :func:`names_robot`).
    """
    try:
        with Path(path).open() as f:
            data = yaml.safe_load(f)
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read the parameter file: {exc}") from None
    if not isinstance(data, dict) or "robot" in data:
        raise ConfigError(
            f"{path}: not a ROS 2 parameter file (expected '/**/{node}: ros__parameters: ...'"
            + ("; this is a robot description: those live in robots/" if "robot" in (data or {}) else "")
            + ")"
        )
    values: dict[str, Any] = {}
    for key in ("/**", node, f"/{node}", f"/**/{node}"):
        section = data.get(key)
        if section is None:
            continue
        params = section.get("ros__parameters") if isinstance(section, dict) else None
        if not isinstance(params, dict):
            raise ConfigError(f"{path}: '{key}' must hold a 'ros__parameters' mapping")
        values.update(params)
    named = values.pop("robot", robot)
    if (
        robot is not None
        and named != robot
        and (robot_file is None or not names_robot(named, robot_file, robot))
    ):
        at = f" ({robot_file})" if robot_file is not None else ""
        raise ConfigError(f"{path}: {node} has robot: {named!r}, but the file is for {robot!r}{at}")
    return values


ROBOT_KEYS = (
    "name",
    "urdf",
    "joints",
    "locked_joints",
    "home",
    "joint_limits",
    "points",
    "targets",
    "goals",
    "link_edges",
    "report",
    "self_collision",
)
POINT_KEYS = ("name", "frame", "offset", "radius")
TARGET_KEYS = ("name", "topic", "position", "orientation")
GOAL_KEYS = ("name", "point", "target", "attach", "offset", "weight", "k", "desired")
REPORT_KEYS = ("tip_goal", "axis_goal")


def load_robot_file(path: Path) -> RobotSpec:
    """Load and validate one robot YAML file (ConfigError naming the file, the field and the value)."""
    try:
        with Path(path).open() as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the robot file: {exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("robot"), dict):
        raise ConfigError(f"{path}: top level must be a mapping with a 'robot' section")
    other = sorted(set(data) - {"robot"})
    if other:
        raise ConfigError(
            f"{path}: unknown top-level sections {other}: a robot file has only 'robot' "
            "(node parameters go in the parameter file config/<robot>.yaml)"
        )
    r = data["robot"]
    where = f"{path} robot"
    _known_keys(r, ROBOT_KEYS, where)
    name = _str(r, "name", where)
    joints = tuple(_str_list(r, "joints", where))
    if not joints:
        raise ConfigError(f"{where}.joints: at least one controlled joint is needed")
    if len(set(joints)) != len(joints):
        raise ConfigError(f"{where}.joints: duplicate joint names {_duplicates(joints)} in {list(joints)}")
    locked = r.get("locked_joints") or {}
    if not isinstance(locked, dict):
        raise ConfigError(f"{where}.locked_joints: expected a mapping name: value, got {locked!r}")
    locked_joints = {str(k): _finite(v, f"{where}.locked_joints.{k}") for k, v in locked.items()}
    home = tuple(_finite(v, f"{where}.home[{i}]") for i, v in enumerate(_list(r, "home", where)))
    if len(home) != len(joints):
        raise ConfigError(f"{where}.home: expected {len(joints)} values (one per joint), got {len(home)}")

    points = tuple(_point(p, f"{where}.points[{i}]") for i, p in enumerate(_list(r, "points", where)))
    point_names = [p.name for p in points]
    if len(set(point_names)) != len(point_names):
        raise ConfigError(f"{where}.points: duplicate point names {_duplicates(point_names)}")
    targets = tuple(_target(t, f"{where}.targets[{i}]") for i, t in enumerate(_list(r, "targets", where)))
    target_names = [t.name for t in targets]
    if len(set(target_names)) != len(target_names):
        raise ConfigError(f"{where}.targets: duplicate target names {_duplicates(target_names)}")
    goals = tuple(
        _goal(g, f"{where}.goals[{i}]", point_names, target_names)
        for i, g in enumerate(_list(r, "goals", where))
    )
    goal_names = [g.name for g in goals]
    if len(set(goal_names)) != len(goal_names):
        raise ConfigError(f"{where}.goals: duplicate goal names {_duplicates(goal_names)}")
    link_edges = _link_edges(r.get("link_edges", "none"), point_names, f"{where}.link_edges")

    return RobotSpec(
        name=name,
        urdf=resolve_uri(_str(r, "urdf", where), Path(path).parent, where=f"{where}.urdf"),
        joints=joints,
        locked_joints=locked_joints,
        home=home,
        points=points,
        targets=targets,
        goals=goals,
        link_edges=link_edges,
        report=_report(r.get("report"), goal_names, f"{where}.report"),
        source=Path(path),
        self_collision=_self_collision(r.get("self_collision"), points, f"{where}.self_collision"),
        joint_limits=parse_joint_limits(r.get("joint_limits"), joints, f"{where}.joint_limits"),
    )


def _report(v: Any, goal_names: list[str], where: str) -> ReportSpec:
    """The ``report`` section: which goals the tip error and the orientation are measured on."""
    rep = v or {}
    if not isinstance(rep, dict):
        raise ConfigError(f"{where}: expected a mapping {{tip_goal: ..., axis_goal: ...}}, got {rep!r}")
    _known_keys(rep, REPORT_KEYS, where)
    tip_goal = str(rep.get("tip_goal", goal_names[0] if goal_names else ""))
    axis_goal = rep.get("axis_goal")
    for key, g in (("tip_goal", tip_goal), ("axis_goal", axis_goal)):
        if g is not None and g not in goal_names:
            raise ConfigError(f"{where}.{key}: goal {g!r} is not one of the goals {goal_names}")
    return ReportSpec(tip_goal=tip_goal, axis_goal=str(axis_goal) if axis_goal else None)


def _known_keys(d: dict[str, Any], known: tuple[str, ...], where: str) -> None:
    """ConfigError naming the keys of ``d`` that are not ``known`` (a misspelt key is never ignored)."""
    unknown = sorted(str(k) for k in set(d) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown}; known: {list(known)}")


def _duplicates(names: Sequence[str]) -> list[str]:
    return sorted({n for n in names if list(names).count(n) > 1})


def _self_collision(v: Any, points: tuple[PointSpec, ...], where: str) -> tuple[tuple[str, ...], ...]:
    """Groups of point names from names or ``prefix*`` patterns; disjoint, each with a collision point."""
    if v is None:
        return ()
    if not (isinstance(v, list) and len(v) >= 2 and all(isinstance(g, list) and g for g in v)):
        raise ConfigError(
            f"{where}: expected a list of at least two non-empty lists of point names, got {v!r}"
        )
    names = [p.name for p in points]
    groups: list[tuple[str, ...]] = []
    seen: set[str] = set()
    for i, group in enumerate(v):
        members: list[str] = []
        for entry in group:
            if not isinstance(entry, str) or not entry:
                raise ConfigError(f"{where}[{i}]: expected point names, got {entry!r}")
            found = [n for n in names if n.startswith(entry[:-1])] if entry.endswith("*") else [entry]
            if not found or any(n not in names for n in found):
                raise ConfigError(f"{where}[{i}]: {entry!r} matches none of the points {names}")
            members += [n for n in found if n not in members]
        if seen.intersection(members):
            raise ConfigError(f"{where}[{i}]: points {sorted(seen.intersection(members))} are in two groups")
        if not any(p.radius > 0 for p in points if p.name in members):
            raise ConfigError(f"{where}[{i}]: the group has no collision point (radius > 0)")
        seen.update(members)
        groups.append(tuple(members))
    return tuple(groups)


def _str(d: dict[str, Any], key: str, where: object) -> str:
    v = d.get(key)
    if not isinstance(v, str) or not v:
        raise ConfigError(f"{where}.{key}: expected a non-empty string, got {v!r}")
    return v


def _list(d: dict[str, Any], key: str, where: str) -> list[Any]:
    v = d.get(key) or []
    if not isinstance(v, list):
        raise ConfigError(f"{where}.{key}: expected a list, got {v!r}")
    return v


def _str_list(d: dict[str, Any], key: str, where: str) -> list[str]:
    v = _list(d, key, where)
    if not all(isinstance(s, str) and s for s in v):
        raise ConfigError(f"{where}.{key}: expected a list of names, got {v!r}")
    return v


def _finite(v: Any, where: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected a number, got {v!r}") from None
    if not math.isfinite(x):
        raise ConfigError(f"{where}: expected a finite number, got {v!r}")
    return x


def _vec(v: Any, n: int, where: str) -> tuple[float, ...]:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise ConfigError(f"{where}: expected a list of {n} numbers, got {v!r}")
    return tuple(_finite(x, f"{where}[{i}]") for i, x in enumerate(v))


def _point(p: Any, where: str) -> PointSpec:
    if not isinstance(p, dict):
        raise ConfigError(f"{where}: expected a mapping, got {p!r}")
    _known_keys(p, POINT_KEYS, where)
    radius = _finite(p.get("radius", 0.0), f"{where}.radius")
    if radius < 0:
        raise ConfigError(f"{where}.radius: must be >= 0, got {radius}")
    off = _vec(p.get("offset", [0.0, 0.0, 0.0]), 3, f"{where}.offset")
    return PointSpec(_str(p, "name", where), _str(p, "frame", where), (off[0], off[1], off[2]), radius)


def _target(t: Any, where: str) -> TargetSpec:
    if not isinstance(t, dict):
        raise ConfigError(f"{where}: expected a mapping, got {t!r}")
    _known_keys(t, TARGET_KEYS, where)
    pos = _vec(t.get("position", [0.0, 0.0, 0.0]), 3, f"{where}.position")
    quat = _vec(t.get("orientation", [0.0, 0.0, 0.0, 1.0]), 4, f"{where}.orientation")
    norm = float(np.linalg.norm(quat))
    if abs(norm - 1.0) > 1e-6:
        raise ConfigError(f"{where}.orientation: quaternion {quat} is not unit (norm {norm})")
    name = _str(t, "name", where)
    return TargetSpec(
        name, str(t.get("topic", name)), (pos[0], pos[1], pos[2]), (quat[0], quat[1], quat[2], quat[3])
    )


def _goal(g: Any, where: str, points: list[str], targets: list[str]) -> GoalSpec:
    if not isinstance(g, dict):
        raise ConfigError(f"{where}: expected a mapping, got {g!r}")
    _known_keys(g, GOAL_KEYS, where)
    point = _str(g, "point", where)
    if point not in points:
        raise ConfigError(f"{where}.point: {point!r} is not one of the points {points}")
    target, attach = g.get("target"), g.get("attach")
    if (target is None) == (attach is None):
        raise ConfigError(f"{where}: give exactly one of 'target' (a target name) or 'attach' (a point name)")
    if target is not None and target not in targets:
        raise ConfigError(f"{where}.target: {target!r} is not one of the targets {targets}")
    if attach is not None and (attach not in points or attach == point):
        raise ConfigError(f"{where}.attach: {attach!r} must be another of the points {points}")
    weight = _finite(g.get("weight", 1.0), f"{where}.weight")
    k = _finite(g.get("k", 10.0), f"{where}.k")
    if weight <= 0 or k <= 0:
        raise ConfigError(f"{where}: weight and k must be > 0, got weight={weight}, k={k}")
    off = _vec(g.get("offset", [0.0, 0.0, 0.0]), 3, f"{where}.offset")
    return GoalSpec(
        name=_str(g, "name", where),
        point=point,
        target=str(target) if target is not None else None,
        attach=str(attach) if attach is not None else None,
        offset=(off[0], off[1], off[2]),
        weight=weight,
        k=k,
        desired=_finite(g.get("desired", 0.0), f"{where}.desired"),
    )


def _link_edges(v: Any, points: list[str], where: str) -> tuple[tuple[str, str], ...]:
    if v in (None, "none"):
        return ()
    if v == "all":
        return tuple((a, b) for i, a in enumerate(points) for b in points[i + 1 :])
    if not isinstance(v, list):
        raise ConfigError(f"{where}: expected 'none', 'all' or a list of [a, b] pairs, got {v!r}")
    pairs = []
    for i, pair in enumerate(v):
        if not (isinstance(pair, list | tuple) and len(pair) == 2 and all(p in points for p in pair)):
            raise ConfigError(f"{where}[{i}]: expected a pair of point names from {points}, got {pair!r}")
        if pair[0] == pair[1]:
            raise ConfigError(f"{where}[{i}]: an edge needs two different points, got {pair!r}")
        pairs.append((str(pair[0]), str(pair[1])))
    return tuple(pairs)
