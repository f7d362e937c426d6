"""The push benchmark's cases through the system: input bags, lock-step and real-time runs.

**Modes** (the same cases, ``--mode``):

* ``core`` (default): the core alone in an ideal loop: q_next = q_cmd at 500 Hz, the obstacles
  given to the controller's space with their exact velocities, PyBullet clearance on the real
  link geometry (a :class:`~reldist_ros.sim.world.World` posed at q) at every step; each run's
  controller starts its command stream from rest (``reset_motion``), and the steps whose
  velocity change exceeds a_max DT (1 + 1e-6) on some joint are counted (``accel_violations``:
  the controller bounds its commands itself, so 0 is expected);
* ``lockstep``: sim + controller over DDS in lock-step sim time: each case is written as an
  input bag (``target`` PoseStamped and ``obstacles`` MarkerArray at 100 Hz, stamped in sim time)
  and replayed with :func:`reldist_ros.bench.system.run_system`; metrics from the recorded run
  (:func:`reldist_ros.analysis.run.read_run`; ``sim/clearance`` is PyBullet's);
* ``realtime``: the same bags through the sim and the controller in real time, as
  a user runs them; times are the recorder's receive times (the sim's stamps are its simulated
  clock, which falls behind the wall when it cannot keep up).

The bags begin with a lead-in (the target held, no obstacle; LEAD_IN: 2 s of sim time in
lock-step, 15 s in real time, since a loaded machine took more than 10 s to start Baxter's
controller): run_system starts the controller last, and the sim does not wait for its first
answer, so without it the case would begin before the controller is up
(0.37 s of sim time had passed at its first command in lock-step on this machine). In real
time the replay starts once the controller is up (run_system), and the lead-in covers its first
states and the discovery. A run whose controller was not commanding when the case began
raises GeneratorError. In every mode the case is first run with ``off`` in that mode, and
must penetrate there too.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, cast

import numpy as np
import numpy.typing as npt
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message
from visualization_msgs.msg import Marker, MarkerArray

from reldist_ros.analysis.metrics import summarise
from reldist_ros.analysis.run import Run, read_run
from reldist_ros.bag.reader import bag_topics, read_messages, recover
from reldist_ros.bag.writer import BagWriter
from reldist_ros.bench.cases import Case
from reldist_ros.bench.core_run import Trace, tip_vertex
from reldist_ros.bench.errors import GeneratorError, SystemRunError
from reldist_ros.bench.laws import law_overrides
from reldist_ros.bench.robot import Robot
from reldist_ros.bench.system import run_system
from reldist_ros.nodes.inputs import header_stamp_ns, markers_stamp_ns

FloatArray = npt.NDArray[np.float64]

BAG_RATE = 100.0  # [Hz] of the input bags
# --------------------------------------------------------------------------------------------
# The system modes: input bags and run_system


BAG_PAD = 1.0  # [s] the input bags go on this long after the case (a replay stops a little early)
# [s] the case starts this long after its bag does: run_system starts the controller last
# (2-4 s of wall time after the replay on this machine) and the sim does not wait for it.
LEAD_IN = {"lockstep": 2.0, "realtime": 15.0}


def write_case_bag(case: Case, robot: Robot, path: Path, pad: float = BAG_PAD, lead_in: float = 0.0) -> None:
    """The case as an input bag: ``target`` PoseStamped and ``obstacles`` MarkerArray at 100 Hz, sim time.

    Stamps and log times are the case's time plus ``lead_in`` (the target held at its start,
    no obstacle, before the case); the bag goes on ``pad`` s after the case (the target held,
    no obstacle), so that a replay covers the whole case.
    """
    world_frame = str(robot.spec.sim.get("world_frame", "world"))
    quat = robot.target.orientation
    present: set[Hashable] = set()
    with BagWriter(path) as bag:
        bag.add_topic(robot.target.topic, "geometry_msgs/msg/PoseStamped")
        bag.add_topic("obstacles", "visualization_msgs/msg/MarkerArray")
        n = math.ceil((case.duration + pad + lead_in) * BAG_RATE - 1e-9)
        for i in range(n + 1):
            t_ns = round(i * 1e9 / BAG_RATE)
            t = t_ns * 1e-9 - lead_in  # case time
            sec, nsec = divmod(t_ns, 1_000_000_000)
            msg = PoseStamped()
            msg.header.frame_id = world_frame
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            p, _ = case.target.at(t)
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in p)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = quat
            bag.write(robot.target.topic, serialize_message(msg), t_ns)
            keys, centres, radii, _ = case.obstacles_at(t)
            markers = MarkerArray()
            for key, c, r in zip(keys, centres, radii, strict=True):
                ns, i = cast(tuple[str, int], key)
                m = Marker(ns=str(ns), id=int(i), type=Marker.SPHERE, action=Marker.ADD)
                m.header.frame_id = world_frame
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(x) for x in c)
                m.pose.orientation.w = 1.0
                m.scale.x = m.scale.y = m.scale.z = 2.0 * float(r)
                markers.markers.append(m)
            for key in present - set(keys):
                ns, i = cast(tuple[str, int], key)
                m = Marker(ns=str(ns), id=int(i), type=Marker.SPHERE, action=Marker.DELETE)
                m.header.frame_id = world_frame
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
                markers.markers.append(m)
            present = set(keys)
            if markers.markers:
                bag.write("obstacles", serialize_message(markers), t_ns)


def run_system_case(
    robot: Robot,
    case: Case,
    law: str,
    input_bag: Path,
    out: Path,
    realtime: bool,
    sim_params: dict[str, Any] | None = None,
    controller_params: dict[str, Any] | None = None,
    processes: Sequence[tuple[str, str, Mapping[str, Any]]] = (),
    ros_args: Mapping[str, Sequence[str]] | None = None,
) -> tuple[Trace, dict[str, Any]]:
    """Replay ``input_bag`` through sim + controller with ``law``; the run as a Trace (case time).

    ``processes`` (run_system's ``extra``) and ``ros_args``: see
    :func:`~reldist_ros.bench.system.run_system`.
    """
    t0 = time.perf_counter()
    run = run_system(
        robot.name,
        out,
        replay=input_bag,
        realtime=realtime,
        # launch.param_value quotes the strings YAML would misread (off, on, yes ...).
        controller_params=law_overrides(law) | dict(controller_params or {}),
        sim_params=sim_params,
        timeout=600.0,
        extra=processes,
        ros_args=ros_args,
    )
    if not run.ok:
        tail = "\n".join(f"--- {n}\n{p.output()[-1500:]}" for n, p in run.procs.items())
        raise SystemRunError(f"{case.name} {law}: the system run did not finish\n{tail}")
    _settled_bag(out)
    rec = read_run(out, robot.spec)  # (the commanded velocities, as report reads them)
    chain = reaction_chain(out, robot, case) if realtime else {}
    t, q, tip, clearance_t, clearance, command_t, velocity_t, rate = (
        _realtime_run(out, robot, case, rec) if realtime else _lockstep_run(rec)
    )
    if not command_t.size or command_t[0] > 0.0:
        raise SystemRunError(f"{case.name} {law}: the controller was not commanding when the case began")
    keep = (t >= 0.0) & (t <= case.duration + 1e-9)  # the case, not the lead-in or the padding
    keep_c = (clearance_t >= 0.0) & (clearance_t <= case.duration + 1e-9)
    if not np.any(keep) or t[-1] < case.duration - 0.05:
        end = float(t[-1]) if t.size else 0.0
        raise SystemRunError(
            f"{case.name} {law}: the run ended at {end:.2f} s, before the case ({case.duration:.2f} s)"
        )
    # A recorder that falls behind loses messages: the largest hole in the recorded clearance.
    holes = np.diff(np.concatenate(([0.0], clearance_t[keep_c], [case.duration])))
    gap = float(holes.max())
    q = q[keep]
    keep_v = (velocity_t >= 0.0) & (velocity_t <= case.duration + 1e-9)
    positions = np.array([robot.model.compute(qi).positions[robot.collision] for qi in q])
    disp = np.max(np.linalg.norm(positions - robot.state.positions[robot.collision], axis=2), axis=1)
    trace = Trace(
        t=t[keep],
        q=q,
        tip_error=tip[keep],
        displacement=disp,
        clearance_t=clearance_t[keep_c],
        clearance=clearance[keep_c],
        wall_time=time.perf_counter() - t0,
        command_t=velocity_t[keep_v],
        command_velocity=rec.series.command_velocity[keep_v],
        command_measured_velocity=rec.answered_velocity()[keep_v],
    )
    inside = command_t[(command_t >= 0.0) & (command_t <= case.duration)]
    worst = float(np.diff(inside).max()) if inside.size > 1 else None
    extra: dict[str, Any] = {
        "control_rate_hz": rate,
        "clearance_gap_s": gap,
        "command_gap_max_ms": _ms(worst),
    }
    extra["bag"] = str(out)
    extra["drive_faults"] = rec.drive_faults
    return trace, extra | chain


class _Series(NamedTuple):
    """A system run's series on the case's time line [s]."""

    t: FloatArray  # (N,) of the joint states
    q: FloatArray  # (N, nv) [rad]
    tip: FloatArray  # (N,) [m] tip error
    clearance_t: FloatArray  # (K,)
    clearance: FloatArray  # (K,) [m]
    command_t: FloatArray  # (C,) receipts of the commands
    velocity_t: FloatArray  # (C,) the commanded velocities' stamps
    rate: float  # [Hz] control rate


def _realtime_run(out: Path, robot: Robot, case: Case, rec: Run) -> _Series:
    """The series of a real-time run (receive times; the commands on their states' stamps)."""
    t, q, tip, clearance_t, clearance, command_t, stamp_offset = _realtime_series(out, robot, case)
    rate = float((command_t.size - 1) / (command_t[-1] - command_t[0])) if command_t.size > 1 else 0.0
    velocity_t = rec.series.command_velocity_t + rec.t0_ns * 1e-9 + stamp_offset
    return _Series(t, q, tip, clearance_t, clearance, command_t, velocity_t, rate)


def _lockstep_run(rec: Run) -> _Series:
    """The series of a lock-step run, from its stamps (sim time = the bag's stamps)."""
    s = rec.series
    offset = rec.t0_ns * 1e-9 - LEAD_IN["lockstep"]
    velocity_t = s.command_velocity_t + offset
    rate = summarise(rec, settle=0.0)["control_rate_hz"] or 0.0
    return _Series(
        s.t + offset,
        rec.q,
        s.tip_error_mm * 1e-3,
        s.clearance_t + offset,
        s.clearance_mm * 1e-3,
        s.command_t + offset,
        velocity_t,
        rate,
    )


def _ms(x: float | None) -> float | None:
    return None if x is None else 1e3 * x


def reaction_chain(bag: Path, robot: Robot, case: Case) -> dict[str, Any]:
    """The chain of the first reaction to the case's obstacles in a real-time run [ms per stage].

    From the controller's ``reldist/chain`` (the first command that avoided after the case's
    first obstacle appeared: the newest obstacle message it used, header stamp and receipt;
    the receipt of the state it answered; its publication) and the recorder's receive times:

    * ``stamp_to_receipt``: the obstacle message's header stamp -> its receipt by the
      controller. The replay publishes the bag's bytes, stamps and all, so a stamp is put on
      the wall clock by the run's fastest delivery (the smallest receive - stamp of the
      recorded obstacles): the stage is the delay beyond that delivery;
    * ``receipt_to_state``: -> the receipt of the joint state the reacting command answers
      (0 if that state came first: the command used an obstacle that came while it waited);
    * ``state_to_command``: -> the command published;
    * ``command_to_state``: the command received by the recorder -> the first joint state
      received after it (the sim's next state, the first to show it);
    * ``total``: the obstacle stamp -> that state.

    The obstacle input the reaction used is the replayed markers where its stamp is one of
    theirs; otherwise it came another way, stamped on the wall clock by its own node (through
    the camera: the frame's stamp, which the perception node's cloud keeps), and its stamp is
    taken as it is.

    Empty if the run has no reaction (no ``reldist/chain`` message after the first obstacle).
    """
    topics = {t.lstrip("/"): t for t in bag_topics(bag)}
    if "reldist/chain" not in topics or "obstacles" not in topics:
        return {}
    obstacles = [(t, m) for _, _, t, m in read_messages(bag, [topics["obstacles"]])]
    delivery = min(t - markers_stamp_ns(m) for t, m in obstacles)  # [ns] wall = stamp + this
    replayed = {markers_stamp_ns(m) for _, m in obstacles}

    def wall_of(stamp: int) -> int:
        """[ns] an obstacle input's stamp on the wall clock."""
        return stamp + delivery if stamp in replayed else stamp

    first = delivery + min(markers_stamp_ns(m) for _, m in obstacles if any(k.action == 0 for k in m.markers))
    onset = None
    for _, _, _, m in read_messages(bag, [topics["reldist/chain"]]):
        v = {kv.key: kv.value for kv in m.status[0].values}
        if wall_of(int(v["obstacle_stamp_ns"])) >= first:
            onset = v
            break
    if onset is None:
        return {}
    o_stamp, o_rx = int(onset["obstacle_stamp_ns"]), int(onset["obstacle_receipt_ns"])
    s_rx, c_ns = int(onset["state_receipt_ns"]), int(onset["command_ns"])
    stamp = int(onset["state_stamp_ns"])
    command_rx = next(
        (t for _, _, t, m in read_messages(bag, [topics["joint_commands"]]) if header_stamp_ns(m) == stamp),
        c_ns,
    )
    shown = next((t for _, _, t, _ in read_messages(bag, [topics["joint_states"]]) if t > command_rx), None)
    wall_stamp = wall_of(o_stamp)
    stages = {
        "stamp_to_receipt": o_rx - wall_stamp,
        "receipt_to_state": max(0, s_rx - o_rx),
        "state_to_command": c_ns - max(s_rx, o_rx),
        "command_to_state": None if shown is None else shown - command_rx,
        "total": None if shown is None else shown - wall_stamp,
    }
    return {f"chain_{k}_ms": (None if v is None else v * 1e-6) for k, v in stages.items()}


def _settled_bag(bag: Path, timeout: float = 15.0) -> None:
    """Wait until the recorder has closed ``bag`` (its metadata.yaml is there), else recover it.

    Seen once under load: run_system returned while the bag still lacked its summary (a
    truncated last record), and the same bag was complete a minute later.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if (bag / "metadata.yaml").is_file():
            return
        time.sleep(0.5)
    recover(bag)  # a recorder that was killed leaves no summary: made readable


def _realtime_series(
    bag: Path, robot: Robot, case: Case
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, float]:
    """(t, q, tip error [m], clearance t, clearance [m], command t, stamp offset [s]), case time.

    In real time every time is the recorder's receive (wall) time: the sim's stamps are its
    simulated clock, which falls behind the wall when it cannot keep up. The case's time 0 is
    LEAD_IN["realtime"] after the replay's start (receive time - stamp of the recorded targets,
    median). The tip error is computed against the case's own target path. The stamp offset
    puts a joint state's stamp on the case's time line (case time = stamp [s] + offset, the
    median over the recorded states): the commands' stamps are those of the states they answer.
    """
    topics = bag_topics(bag)

    def topic(name: str) -> str | None:
        return next((t for t in topics if t.lstrip("/") == name.lstrip("/")), None)

    def messages(name: str) -> list[tuple[int, Any]]:
        found = topic(name)
        return [] if found is None else [(t, m) for _, _, t, m in read_messages(bag, [found])]

    targets = messages(robot.target.topic)
    if not targets:
        raise GeneratorError(f"{bag}: no recorded target to align the case time with")
    start_ns = float(np.median([t - header_stamp_ns(m) for t, m in targets]))

    def case_time(ns: Sequence[int]) -> FloatArray:
        return (np.asarray(ns, dtype=float) - start_ns) * 1e-9 - LEAD_IN["realtime"]

    states = messages("joint_states")
    names = list(robot.spec.joints)
    rows = [(t, m) for t, m in states if set(names) <= set(m.name)]
    q = np.array([[m.position[list(m.name).index(j)] for j in names] for _, m in rows], dtype=float)
    t = case_time([t for t, _ in rows])
    tip = np.zeros(len(rows))
    for i, (qi, ti) in enumerate(zip(q, t, strict=True)):
        positions = robot.model.compute(qi).positions
        tip[i] = float(
            np.linalg.norm(positions[robot.tip_point] - tip_vertex(robot, case, float(ti), positions))
        )
    clearance = messages("sim/clearance")
    commands = messages("joint_commands")
    stamps = np.array([header_stamp_ns(m) for _, m in rows], dtype=float) * 1e-9
    offset = float(np.median(t - stamps)) if rows else 0.0
    return (
        t,
        q,
        tip,
        case_time([t for t, _ in clearance]),
        np.array([float(m.data) for _, m in clearance]),
        case_time([t for t, _ in commands]),
        offset,
    )
