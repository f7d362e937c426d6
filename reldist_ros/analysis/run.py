"""Reading a recorded run (a rosbag2 folder) into the time series the report measures.

A run is a bag recorded from the controller and the simulator (topics relative to one
namespace: ``joint_states``, ``joint_commands``, ``target``, ``obstacles``, ``sim/clearance``,
``sim/self_clearance``). :func:`read_run` gives a :class:`Run`: the robot (identified from
the joint names, :func:`identify_robot`), the joint positions, the targets' and obstacles'
tracks (:mod:`reldist_ros.analysis.tracks`) and a :class:`RunSeries`:

* **tip error** [mm] per joint-state sample: ``|FK(p_tip) - v_tip|``, p_tip the point of the
  robot file's ``report.tip_goal`` and v_tip its goal vertex: ``target_position + R(target) @
  offset`` with the target pose at the sample's time (:meth:`PoseTrack.at`), or, for an
  ``attach`` goal, the attached robot point from FK (Baxter's bottle tip above the cup);
* **orientation offset** [deg]: the angle between the tool axis ``FK(p_tip) - FK(p_axis)``
  and the desired axis ``v_tip - v_axis`` (``report.axis_goal``; Sec. IV-A's pen axis);
* the clearances of ``sim/clearance`` and ``sim/self_clearance`` [mm], the ``joint_commands``
  stamps and, when the commands carry them, their velocities.

Inputs count as the controller takes them: targets and markers go through the controller's
own validation (:mod:`reldist_ros.nodes.inputs`: the world frame, unit quaternions, SPHERE
markers with 0 < radius <= the obstacle limit, a key once per message); what it refuses is not
a target or an obstacle here (``Run.refused_markers`` counts the markers).

One sample per joint-state stamp (a state published again is the same sample). Times are
header stamps where a topic has them (all non-zero, or any on a run recorded with ``/clock``,
whose sim time starts at 0), else log times; markers: each message's latest stamp, else its
log time; every time is [s] since the run's first joint-state stamp.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from reldist_ros.analysis.tracks import ObstacleEvent, ObstacleTrack, PoseTrack
from reldist_ros.core.config import GoalSpec, RobotSpec, available_robots, load_robot, quaternion_matrix
from reldist_ros.core.exceptions import ConfigError, ReldistError

FloatArray = npt.NDArray[np.float64]

DEFAULT_WORLD_FRAME = "world"  # the controller's default world_frame
JOINT_STATES = "joint_states"
JOINT_COMMANDS = "joint_commands"
OBSTACLES = "obstacles"
CLEARANCE = "sim/clearance"
SELF_CLEARANCE = "sim/self_clearance"
CLOCK = "/clock"
# _on_log_line: header stamps further than this from their log times are on another time line
# (a replay's lead sends inputs up to 2 s early; a sim-time bag replayed on the wall clock is
# 1.8e9 s off). Looser than the controller's core.inbox.OTHER_TIME_LINE_NS (2 s, against its
# clock at receipt): here against the recorder's log times, after the fact.
LOG_TIME_LINE_NS = 60_000_000_000
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"


class ReportError(ReldistError):
    """A bag cannot be reported on (names the bag and the reason)."""


@dataclass(frozen=True)
class RunSeries:
    """The time series of one run; every time is [s] since its first joint state stamp."""

    t: FloatArray  # (N,) joint_states stamps
    tip_error_mm: FloatArray  # (N,) [mm]
    orientation_deg: FloatArray  # (N,) [deg], NaN when the robot has no axis goal
    clearance_t: FloatArray  # (K,) sim/clearance times
    clearance_mm: FloatArray  # (K,) [mm], < 0: penetration
    command_t: FloatArray  # (C,) joint_commands stamps
    self_clearance_t: FloatArray = field(default_factory=lambda: np.zeros(0))  # (S,) sim/self_clearance times
    self_clearance_mm: FloatArray = field(default_factory=lambda: np.zeros(0))  # (S,) [mm] arm <-> arm
    command_velocity_t: FloatArray = field(default_factory=lambda: np.zeros(0))  # (V,) joint_commands stamps
    command_velocity: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))  # (V, nv) [rad/s]
    # (N, nv) [rad/s] the joint states' measured velocities (NaN where a state has none)
    state_velocity: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))


@dataclass(frozen=True)
class Run:
    """Everything :func:`read_run` takes from one bag."""

    bag: Path
    spec: RobotSpec
    t0_ns: int  # first joint_states stamp [ns], the origin of every time here
    q: FloatArray  # (N, nv) [rad], command order
    series: RunSeries
    targets: dict[str, PoseTrack] = field(default_factory=dict)
    obstacles: ObstacleTrack = field(default_factory=lambda: ObstacleTrack(()))
    input_end: float = math.inf  # [s] the last target or obstacle message (inf: none)
    refused_markers: int = 0  # obstacle markers the controller's validation refuses (not obstacles)
    drive_faults: int | None = None  # commands the sim's strict drive refused (None: sim/status not recorded)

    @property
    def name(self) -> str:
        """The bag folder's name (the legend of the plots)."""
        return self.bag.name

    def answered_velocity(self) -> FloatArray:
        """(V, nv) [rad/s] the measured velocity in the state each recorded command answers.

        A command carries the stamp of the state it answers (``series.command_velocity_t``);
        NaN where that state was not recorded or has no velocities.
        """
        s = self.series
        out = np.full(s.command_velocity.shape, np.nan)
        if not s.t.size or len(s.state_velocity) != s.t.size or not s.command_velocity.size:
            return out
        k = np.clip(np.searchsorted(s.t, s.command_velocity_t), 0, s.t.size - 1)
        hit = np.abs(s.t[k] - s.command_velocity_t) < 1e-6
        out[hit] = s.state_velocity[k[hit]]
        return out


def status_values(bag: str | Path, topic: str, key: str) -> list[str]:
    """The values of ``key`` in a recorded DiagnosticArray ``topic``, in log order (empty: none).

    (sim/status ``limit_faults``, reldist/status ``obstacles`` ...; ``topic`` with or without
    its leading slash.)
    """
    from reldist_ros.bag.reader import bag_topics, read_messages

    stored = {t.lstrip("/"): t for t in bag_topics(bag)}
    name = stored.get(topic.lstrip("/"))
    if name is None:
        return []
    return [
        kv.value
        for _, _, _, m in read_messages(bag, [name])
        for status in m.status
        for kv in status.values
        if kv.key == key
    ]


# --------------------------------------------------------------------------------------------
# Reading


def drive_faults(bag: str | Path) -> int | None:
    """Commands the sim's strict drive refused in a run: sim/status ``limit_faults`` (None: not recorded)."""
    faults = status_values(bag, "sim/status", "limit_faults")
    return int(float(faults[-1])) if faults else None


def _times_ns(msgs: Sequence[tuple[int, Any]], sim_time: bool = False) -> npt.NDArray[np.int64]:
    """Header stamps [ns] when every message has a non-zero one on the log's time line, else log times.

    On ``sim_time`` a zero stamp is real (sim time starts at 0): stamps whenever all
    messages have a header. Stamps on another time line than the log's (:func:`_on_log_line`)
    give way to the log times.
    """
    from reldist_ros.nodes.inputs import header_stamp_ns

    logs = np.array([t for t, _ in msgs], dtype=np.int64)
    if msgs and all(hasattr(m, "header") for _, m in msgs):
        stamps = np.array([header_stamp_ns(m) for _, m in msgs], dtype=np.int64)
        if (sim_time or bool(np.all(stamps > 0))) and _on_log_line(stamps, logs):
            return stamps
    return logs


def _on_log_line(stamps: npt.ArrayLike, logs: npt.ArrayLike) -> bool:
    """Whether header stamps are on the time line of their log times.

    The median of their differences within LOG_TIME_LINE_NS: not where a bag recorded on
    sim time from 0 was replayed on the wall clock, its inputs stamped on the old time line.
    """
    d = np.asarray(stamps, dtype=np.int64) - np.asarray(logs, dtype=np.int64)
    return d.size == 0 or abs(float(np.median(d))) <= LOG_TIME_LINE_NS


def _joint_state_topic(topics: dict[str, str], bag: Path) -> str:
    found = [
        t
        for t, kind in topics.items()
        if kind == JOINT_STATE_TYPE and (t == JOINT_STATES or t.endswith("/" + JOINT_STATES))
    ]
    if not found:
        raise ReportError(f"bag {str(bag)!r} has no joint_states topic; its topics are {sorted(topics)}")
    if len(found) > 1:
        raise ReportError(f"bag {str(bag)!r} has several joint_states topics {sorted(found)}; keep one")
    return found[0]


def _relative(topics: dict[str, str], prefix: str, name: str) -> str | None:
    """The bag topic of relative ``name`` under ``prefix`` (an absolute name is taken as is)."""
    topic = name if name.startswith("/") else prefix + name
    return topic if topic in topics else None


def identify_robot(joint_names: Iterable[str], robot: str | RobotSpec | None = None) -> RobotSpec:
    """The robot whose controlled joints are all in ``joint_names`` (``robot`` overrides).

    Among several matches the one with the most joints wins (a two-arm robot over one arm).

    Raises:
        ReportError: No robot matches, several match equally, or ``robot`` lacks a joint.
    """
    names = set(joint_names)
    if robot is not None:
        spec = robot if isinstance(robot, RobotSpec) else load_robot(robot)
        missing = [j for j in spec.joints if j not in names]
        if missing:
            raise ReportError(f"robot {spec.name}: joints {missing} are not in joint_states {sorted(names)}")
        return spec
    matches: list[RobotSpec] = []
    for candidate in available_robots():
        try:
            spec = load_robot(candidate)
        except ConfigError:
            continue  # a broken robot file is not a candidate; naming it with --robot says why
        if set(spec.joints) <= names:
            matches.append(spec)
    if not matches:
        raise ReportError(
            f"robot not identifiable: no robot of {available_robots()} has all its joints in "
            f"joint_states {sorted(names)}; name one with --robot"
        )
    most = max(len(s.joints) for s in matches)
    best = [s for s in matches if len(s.joints) == most]
    if len(best) > 1:
        raise ReportError(
            f"robot not identifiable: {[s.name for s in best]} all match the joint names; "
            "name one with --robot"
        )
    return best[0]


def read_run(
    bag: str | Path, robot: str | RobotSpec | None = None, world_frame: str = DEFAULT_WORLD_FRAME
) -> Run:
    """Read one bag and compute its time series.

    Args:
        bag: The bag folder.
        robot: Robot name (or spec); default: identified from the joint names.
        world_frame: The controller's ``world_frame``: targets and markers in another frame
            are refused, as the controller refuses them.

    Raises:
        ReportError: No bag, no joint_states in it, or the robot cannot be identified.
        BagError: The bag cannot be read.
    """
    rec, spec, t_ns, q, dq = _open(Path(bag), robot)

    # Targets of every goal, by target name.
    targets: dict[str, PoseTrack] = {}
    for name in sorted({g.target for g in spec.goals if g.target is not None}):
        targets[name] = _pose_track(spec, name, rec, world_frame)

    clearance_t, clearance_mm = _distances(rec, CLEARANCE)
    self_t, self_mm = _distances(rec, SELF_CLEARANCE)

    command_t, velocity_t, velocity = _commands(spec, rec)

    obstacles, refused_markers = _obstacle_track(spec, rec, world_frame)
    input_times = [track.t[-1] for track in targets.values() if track.t.size]
    input_times += [obstacles.events[-1].t] if obstacles.events else []

    state_t = rec.rel(t_ns)
    tip_error_mm, orientation_deg = _errors(spec, q, state_t, targets)
    series = RunSeries(
        state_t,
        tip_error_mm,
        orientation_deg,
        clearance_t,
        clearance_mm,
        command_t,
        self_t,
        self_mm,
        velocity_t,
        velocity,
        dq,
    )
    input_end = float(max(input_times)) if input_times else math.inf
    faults = drive_faults(rec.path)
    return Run(rec.path, spec, rec.t0_ns, q, series, targets, obstacles, input_end, refused_markers, faults)


@dataclass(frozen=True)
class _Recording:
    """The bag being read: its topics, the run's namespace and clock, the origin of its times."""

    path: Path  # the bag folder
    topics: dict[str, str]  # topic -> message type
    prefix: str  # the namespace of the run's topics: its joint_states topic less "joint_states"
    sim_time: bool  # recorded with /clock: stamps are sim time, starting at 0
    t0_ns: int  # the first joint_states stamp [ns], the origin of every time

    def topic(self, name: str) -> str | None:
        """The bag topic of relative ``name`` (an absolute name as is); None if not recorded."""
        return _relative(self.topics, self.prefix, name)

    def rel(self, ns: npt.ArrayLike) -> FloatArray:
        """Times [s] since the first joint state of stamps or log times ``ns`` [ns]."""
        return np.asarray((np.asarray(ns, dtype=np.int64) - self.t0_ns) * 1e-9, dtype=np.float64)


def _open(
    path: Path, robot: str | RobotSpec | None
) -> tuple[_Recording, RobotSpec, npt.NDArray[np.int64], FloatArray, FloatArray]:
    """The bag, its robot, and its joint states: stamps (N,) [ns], q (N, nv) [rad], dq (N, nv) [rad/s].

    Raises:
        ReportError: No bag, no joint_states in it, or the robot cannot be identified.
    """
    from reldist_ros.bag.reader import bag_topics, read_messages

    if not path.exists():
        raise ReportError(f"bag not found: {str(path)!r}")
    topics = bag_topics(path)
    sim_time = CLOCK in topics  # a recording on sim time: stamps start at 0
    js_topic = _joint_state_topic(topics, path)
    prefix = js_topic[: -len(JOINT_STATES)]

    states = [(t, m) for _, _, t, m in read_messages(path, [js_topic])]
    if not states:
        raise ReportError(f"bag {str(path)!r}: topic {js_topic!r} has no messages")
    spec = identify_robot(states[0][1].name, robot)

    t_ns, q, dq = _joint_states(states, spec, sim_time, path)
    return _Recording(path, topics, prefix, sim_time, int(t_ns[0])), spec, t_ns, q, dq


def _distances(rec: _Recording, name: str) -> tuple[FloatArray, FloatArray]:
    """(times [s], values [mm]) of a Float64 distance topic [m] (empty if absent)."""
    from reldist_ros.bag.reader import read_messages

    topic = rec.topic(name)
    if topic is None:
        return np.zeros(0), np.zeros(0)
    values = [(t, float(m.data)) for _, _, t, m in read_messages(rec.path, [topic])]
    if not values:
        return np.zeros(0), np.zeros(0)
    return rec.rel([t for t, _ in values]), 1000.0 * np.array([v for _, v in values])


def _joint_states(
    states: Sequence[tuple[int, Any]], spec: RobotSpec, sim_time: bool, path: Path
) -> tuple[npt.NDArray[np.int64], FloatArray, FloatArray]:
    """Stamps (N,) [ns], positions q (N, nv) [rad] and velocities (N, nv) [rad/s] of the joint states.

    Command order; a state without velocities has NaN ones.

    Messages lacking a joint are skipped. One sample per stamp: a state published again with
    its stamp (a lock-step sim waiting for its answer re-publishes it) is the same sample.
    """
    stamps = _times_ns(states, sim_time)
    qs, dqs, ts = [], [], []
    index_cache: dict[tuple[str, ...], list[int] | None] = {}
    for (_, m), stamp in zip(states, stamps, strict=True):
        idx = _joint_index(index_cache, tuple(m.name), spec.joints)
        if idx is None or len(m.position) != len(m.name):
            continue
        qs.append(np.asarray(m.position, dtype=float)[idx])
        has_velocity = len(m.velocity) == len(m.name)
        dqs.append(np.asarray(m.velocity, dtype=float)[idx] if has_velocity else np.full(len(idx), np.nan))
        ts.append(stamp)
    if not qs:
        raise ReportError(f"bag {str(path)!r}: no joint_states message has all joints of {spec.name}")
    t_ns, first = np.unique(np.array(ts, dtype=np.int64), return_index=True)
    return t_ns, np.array(qs)[first], np.array(dqs)[first]


def _obstacle_track(spec: RobotSpec, rec: _Recording, world_frame: str) -> tuple[ObstacleTrack, int]:
    """The obstacles the controller takes from the bag's markers, and how many markers it refuses."""
    from reldist_ros.bag.reader import read_messages
    from reldist_ros.core.params import SIM
    from reldist_ros.nodes.inputs import markers_stamp_ns

    # As the sim keeps them (it measures the clearance): config/<robot>.yaml, else its default.
    timeout = float(spec.sim.get("obstacle_timeout", SIM.number("obstacle_timeout")))
    topic = rec.topic(OBSTACLES)
    if topic is None:
        return ObstacleTrack((), timeout), 0
    # At the markers' stamp (a replay with a lead sends them early), else the log time (also
    # where the stamps are on another time line: a sim-time bag replayed on the wall clock).
    events: list[ObstacleEvent] = []
    refused_markers = 0
    messages = [(t, m) for _, _, t, m in read_messages(rec.path, [topic])]
    stamps = [markers_stamp_ns(m) or t for t, m in messages]
    stamped = _on_log_line(stamps, [t for t, _ in messages])
    for (t, m), stamp in zip(messages, stamps, strict=True):
        found, refused = _marker_events(m, float(rec.rel(stamp if stamped else t)), world_frame)
        events += found
        refused_markers += refused
    events.sort(key=lambda e: e.t)  # stable: one message's operations keep their order
    return ObstacleTrack(tuple(events), timeout), refused_markers


def _joint_index(
    cache: dict[tuple[str, ...], list[int] | None], names: tuple[str, ...], joints: Sequence[str]
) -> list[int] | None:
    """Where each of ``joints`` is in a message's ``names`` (None: one is missing); cached."""
    if names not in cache:
        cache[names] = [names.index(j) for j in joints] if set(joints) <= set(names) else None
    return cache[names]


def _commands(spec: RobotSpec, rec: _Recording) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The joint commands: stamps (C,) [s], and the commanded velocities' (V,) [s], (V, nv) [rad/s].

    One per stamp (the first): an answer re-sent for a state the lock-step sim published again
    is the same command. Velocities (command order) come from the JointState commands that
    carry one for each controlled joint; none otherwise (a trajectory command, a test bag).
    """
    from reldist_ros.bag.reader import read_messages

    nv = len(spec.joints)
    topic = rec.topic(JOINT_COMMANDS)
    commands = [(t, m) for _, _, t, m in read_messages(rec.path, [topic])] if topic is not None else []
    if not commands:
        return np.zeros(0), np.zeros(0), np.zeros((0, nv))
    stamps = _times_ns(commands, rec.sim_time)
    command_t = np.unique(rec.rel(stamps))
    rows, row_ns = [], []
    cache: dict[tuple[str, ...], list[int] | None] = {}
    if rec.topics[str(topic)] == JOINT_STATE_TYPE:
        for (_, m), stamp in zip(commands, stamps, strict=True):
            idx = _joint_index(cache, tuple(m.name), spec.joints)
            if idx is not None and len(m.velocity) == len(m.name):
                rows.append(np.asarray(m.velocity, dtype=float)[idx])
                row_ns.append(int(stamp))
    if not rows:
        return command_t, np.zeros(0), np.zeros((0, nv))
    velocity_ns, first = np.unique(np.array(row_ns, dtype=np.int64), return_index=True)
    return command_t, rec.rel(velocity_ns), np.array(rows)[first]


def _pose_track(spec: RobotSpec, name: str, rec: _Recording, world_frame: str) -> PoseTrack:
    """The poses of target ``name`` the controller would take (its own validation)."""
    from reldist_ros.bag.reader import read_messages
    from reldist_ros.core.exceptions import InvalidInput
    from reldist_ros.nodes.inputs import pose_to_arrays

    target = spec.target(name)
    init_p = np.array(target.position, dtype=float)
    init_r = quaternion_matrix(target.orientation)
    topic = rec.topic(target.topic)
    poses = [(t, m) for _, _, t, m in read_messages(rec.path, [topic])] if topic is not None else []
    keep = []
    for t_ns, m in zip(_times_ns(poses, rec.sim_time), [m for _, m in poses], strict=True):
        try:
            pos, rot = pose_to_arrays(m, world_frame, f"target {name}")
        except InvalidInput:
            continue  # the controller drops such a pose too
        keep.append((int(t_ns), pos, rot))
    keep.sort(key=lambda x: x[0])
    if not keep:
        return PoseTrack(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3, 3)), init_p, init_r)
    return PoseTrack(
        rec.rel([k[0] for k in keep]),
        np.array([k[1] for k in keep]),
        np.array([k[2] for k in keep]),
        init_p,
        init_r,
    )


def _marker_events(msg: Any, t: float, world_frame: str) -> tuple[list[ObstacleEvent], int]:
    """The operations of one MarkerArray the controller would apply, and how many it refuses.

    The controller's own validation (:func:`reldist_ros.nodes.inputs.markers_to_updates`):
    the world frame, SPHERE type, finite centre, 0 < radius <= MAX_OBSTACLE_RADIUS, a key given
    once per message, at most MAX_MARKERS markers; a refused marker is not an obstacle here.
    A CUBE or CYLINDER is drawn and measured here as the sphere that encloses it.
    """
    from reldist_ros.nodes.inputs import markers_to_updates

    updates, _ = markers_to_updates(msg, world_frame)
    events = []
    for u in updates:  # a box or cylinder as its enclosing sphere, a SPHERE_LIST as its spheres
        if u.shape == "sphere_list":
            for i, c in enumerate(u.points):
                key = (*u.key, i) if isinstance(u.key, tuple) else (u.key, i)
                events.append(ObstacleEvent(float(t), u.action, key, c, u.radius, u.lifetime))
            continue
        radius = u.radius if u.shape == "sphere" else 0.5 * float(np.linalg.norm(u.size))
        if u.shape == "cylinder":
            radius = 0.5 * float(np.hypot(u.size[0], u.size[2]))
        events.append(ObstacleEvent(float(t), u.action, u.key, u.centre, radius, u.lifetime))
    return events, len(msg.markers) - len(updates)  # each marker taken gives one operation


# --------------------------------------------------------------------------------------------
# Goal geometry


def find_goal(spec: RobotSpec, name: str) -> GoalSpec:
    """The goal ``name`` of the robot file.

    Raises:
        ConfigError: The robot has no such goal (names its goals).
    """
    for g in spec.goals:
        if g.name == name:
            return g
    raise ConfigError(f"{spec.name}: no goal {name!r}; goals are {[g.name for g in spec.goals]}")


def goal_vertices(
    spec: RobotSpec, goal: GoalSpec, positions: FloatArray, t: FloatArray, targets: dict[str, PoseTrack]
) -> FloatArray:
    """World positions (N, 3) [m] of a goal's vertex at times ``t``.

    ``positions`` (N, M, 3) are the FK positions of all points (for an ``attach`` goal).
    """
    if goal.attach is not None:
        return positions[:, spec.point_index(goal.attach)]
    assert goal.target is not None
    p, r = targets[goal.target].at(t)
    return p + r @ np.asarray(goal.offset, dtype=float)


def _errors(
    spec: RobotSpec, q: FloatArray, t: FloatArray, targets: dict[str, PoseTrack]
) -> tuple[FloatArray, FloatArray]:
    """Tip error (N,) [mm] and orientation offset (N,) [deg] of the states ``q`` at times ``t``.

    As the module docstring defines them; the offset is NaN without a ``report.axis_goal``.
    """
    from reldist_ros.core.robot import RobotModel

    model = RobotModel(spec)
    positions = np.array([model.compute(qi).positions for qi in q])  # (N, M, 3)
    tip_goal = find_goal(spec, spec.report.tip_goal)
    tip = positions[:, spec.point_index(tip_goal.point)]
    tip_vertex = goal_vertices(spec, tip_goal, positions, t, targets)
    tip_error_mm = 1000.0 * np.linalg.norm(tip - tip_vertex, axis=1)
    if spec.report.axis_goal is None:
        return tip_error_mm, np.full(len(t), np.nan)
    axis_goal = find_goal(spec, spec.report.axis_goal)
    tool = tip - positions[:, spec.point_index(axis_goal.point)]  # (N, 3)
    desired = tip_vertex - goal_vertices(spec, axis_goal, positions, t, targets)  # (N, 3)
    cross = np.linalg.norm(np.cross(tool, desired), axis=1)
    dot = np.einsum("ij,ij->i", tool, desired)
    return tip_error_mm, np.degrees(np.arctan2(cross, dot))
