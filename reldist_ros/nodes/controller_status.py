"""The controller node's diagnostics: reldist/status, reldist/markers and reldist/chain.

``reldist/status`` (DiagnosticArray) carries the session's status (mode, counters, dropped
inputs by reason, the last step's figures) and the node's timing: latency from a state's
receipt to its command, CPU per state callback, the age of obstacle messages, the loop rate.
``reldist/markers`` draws the edges as lines, coloured as in the paper's Fig. 5;
``reldist/chain`` is a reaction's onset (nodes/reaction_chain.py). All three are published
right after a command (never between a state and its command), or by the status timer while
no command goes out; a failure to build one is logged and never takes the controller down.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Point
from rclpy.node import Node
from rclpy.publisher import Publisher
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from reldist_ros.core.command import Mode
from reldist_ros.core.controller import StepResult
from reldist_ros.core.session import Session
from reldist_ros.core.shapes import BOX, CYLINDER, SPHERE
from reldist_ros.core.space import RelativeDistanceSpace
from reldist_ros.nodes.common import WARN_PERIOD, diagnostic_array
from reldist_ros.nodes.reaction_chain import ReactionChain

NO_CLOCK_WARN_S = 5.0  # [s wall] use_sim_time with no /clock (nor a state) for this long: say so
LEVELS = {
    Mode.WAITING: DiagnosticStatus.WARN,
    Mode.HOLDING_POSE: DiagnosticStatus.OK,
    Mode.INITIAL_TARGET: DiagnosticStatus.OK,
    Mode.TRACKING: DiagnosticStatus.OK,
    Mode.STALE_INPUT: DiagnosticStatus.WARN,
    Mode.FAULT: DiagnosticStatus.ERROR,
    Mode.LOCAL_MINIMUM: DiagnosticStatus.WARN,
    Mode.RECOVERING: DiagnosticStatus.OK,
}

COLOURS = {  # Fig. 5: link grey, obstacle red, goal green
    "link": ColorRGBA(r=0.6, g=0.6, b=0.6, a=0.8),
    "goal": ColorRGBA(r=0.1, g=0.8, b=0.1, a=1.0),
    "obstacle": ColorRGBA(r=0.9, g=0.1, b=0.1, a=0.9),
    "sphere": ColorRGBA(r=0.9, g=0.4, b=0.1, a=0.5),
}


def percentiles(window: deque[float], scale: float) -> tuple[float, float]:
    """(p50, p99) of ``window`` times ``scale``, numpy's linear interpolation, from one sort.

    Status runs between two commands: np.percentile twice on np.array of a 2000-long deque
    costs ~300 us there, this ~30 us.
    """
    a = np.sort(np.fromiter(window, float, len(window)))
    out = []
    for q in (0.5, 0.99):
        at = q * (a.shape[0] - 1)
        lo = int(at)
        hi = min(lo + 1, a.shape[0] - 1)
        out.append(float(a[lo] + (a[hi] - a[lo]) * (at - lo)) * scale)
    return out[0], out[1]


def edge_markers(r: StepResult, space: RelativeDistanceSpace, frame: str, stamp: Time) -> MarkerArray:
    """The edges of step ``r`` as line lists (link, goal, obstacle) and its obstacles as spheres."""
    pos = r.state.positions
    ev = r.evaluation
    lines: dict[str, list[np.ndarray]] = {"link": [], "goal": [], "obstacle": []}
    for a, b in zip(space.links.a, space.links.b, strict=True):
        lines["link"] += [pos[a], pos[b]]
    goal_pos = ev.goal_vertices if ev.goal_vertices is not None else space.world_goals
    goal_pos = np.where((space.goals.attach >= 0)[:, None], pos[np.maximum(space.goals.attach, 0)], goal_pos)
    for j, g in zip(space.goals.point, goal_pos, strict=True):
        lines["goal"] += [pos[j], g]
    # What this evaluation saw: obstacles may have come and gone since.
    centres = ev.obstacle_centres if ev.obstacle_centres is not None else np.zeros((0, 3))
    radii = space.obstacles.arrays()[1][: centres.shape[0]]
    _, jj, ee = ev.obstacle_pairs()
    n_spheres, pairs = centres.shape[0], ev.shape_pairs
    for j, e in zip(jj, ee, strict=True):
        if e < n_spheres:
            lines["obstacle"] += [pos[j], centres[e]]
        elif pairs is not None:  # a shape: the edge ends at its closest point (core/shapes.py)
            k = (
                int(np.searchsorted(space.obstacle_edges.points, j)) * int(pairs.shape.max() + 1)
                + e
                - n_spheres
            )
            lines["obstacle"] += [pos[j], pairs.closest[k]]
    out = MarkerArray()
    for i, (kind, pts) in enumerate(lines.items()):
        m = Marker(ns=f"edges_{kind}", id=i, type=Marker.LINE_LIST, action=Marker.ADD)
        m.header.frame_id, m.header.stamp = frame, stamp
        m.pose.orientation.w = 1.0
        m.scale.x = 0.004
        m.color = COLOURS[kind]
        m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in pts]
        out.markers.append(m)
    spheres = Marker(ns="obstacles", id=10, type=Marker.SPHERE_LIST, action=Marker.ADD)
    spheres.header.frame_id, spheres.header.stamp = frame, stamp
    spheres.pose.orientation.w = 1.0
    # SPHERE_LIST has one scale: use the mean diameter (the exact spheres are in `obstacles`).
    d = float(2 * np.mean(radii)) if radii.size else 0.1
    spheres.scale.x = spheres.scale.y = spheres.scale.z = d
    spheres.color = COLOURS["sphere"]
    spheres.points = [Point(x=float(c[0]), y=float(c[1]), z=float(c[2])) for c in centres]
    out.markers.append(spheres)
    out.markers += shape_markers(space, frame, stamp)
    return out


def shape_markers(space: RelativeDistanceSpace, frame: str, stamp: Time) -> list[Marker]:
    """The shapes (boxes, cylinders, a scene's spheres) as CUBE / CYLINDER / SPHERE markers, ns "shapes".

    A shape deleted later keeps its marker until RViz's lifetime for it runs out: 1 s.
    """
    types = {BOX: Marker.CUBE, CYLINDER: Marker.CYLINDER, SPHERE: Marker.SPHERE}
    out = []
    for i, s in enumerate(space.shapes):
        m = Marker(ns="shapes", id=i, type=types[s.kind], action=Marker.ADD)
        m.header.frame_id, m.header.stamp = frame, stamp
        m.pose.position.x, m.pose.position.y, m.pose.position.z = s.centre
        x, y, z, w = rotation_quaternion(np.array(s.rotation))
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = x, y, z, w
        m.scale.x, m.scale.y, m.scale.z = (2.0 * float(h) for h in s.half)
        m.color = COLOURS["sphere"]
        m.lifetime.sec = 1
        out.append(m)
    return out


def rotation_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of a rotation matrix (3, 3) (Shepperd's method)."""
    t = float(np.trace(r))
    if t > 0.0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s)
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        v = np.zeros(3)
        v[i], v[j], v[k] = 0.25 * s, (r[j, i] + r[i, j]) / s, (r[k, i] + r[i, k]) / s
        q = (v[0], v[1], v[2], (r[k, j] - r[j, k]) / s)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


class ControllerStatus:
    """What the controller node reports, and the timing windows behind it.

    ``now_ns`` reads the node clock [ns]; the publishers are the node's (created there).
    """

    def __init__(
        self,
        node: Node,
        session: Session,
        publishers: tuple[Publisher, Publisher, Publisher],
        now_ns: Callable[[], int],
    ) -> None:
        """Reports of ``node`` on ``session``; ``publishers``: (status, markers, chain)."""
        self.node = node
        self.session = session
        self._status_pub, self._markers_pub, self._chain_pub = publishers
        self._now_ns = now_ns
        self.sim_time = session.inputs_at_stamps
        self.tick_times: deque[int] = deque(maxlen=2000)  # node-clock ns of recent commands
        self.latencies: deque[float] = deque(maxlen=2000)  # [s] state received -> command published
        self.cpu: deque[float] = deque(maxlen=2000)  # [s] CPU of a whole state callback
        self.obstacle_age: deque[float] = deque(maxlen=500)  # [s] receipt - header stamp (wall time)
        self.chain = ReactionChain()
        self._due = {"status": 0.0, "markers": 0.0}  # [s perf] when each is next due
        self._start_wall = time.monotonic()
        self._clock_warned = False
        self.clock_seen = False  # a /clock > 0 came: the sim-time clock runs

    def after_command(self) -> None:
        """Status and markers when due: right after a command, never between a state and its command."""
        if self.chain.pending is not None:
            self.guarded(self.publish_chain)
        p = self.session.params
        now = time.perf_counter()
        if now >= self._due["status"]:
            self._due["status"] = now + 1.0 / float(p["status_rate"])
            self.guarded(self.publish_status)
        rate = float(p["markers_rate"])
        if rate > 0 and now >= self._due["markers"]:
            self._due["markers"] = now + 1.0 / rate
            self.guarded(self.publish_markers)

    def on_timer(self) -> None:
        """Status while no command goes out (waiting, holding, no /clock)."""
        if self.sim_time:
            self.check_clock()
        period = 1.0 / float(self.session.params["status_rate"])
        if time.perf_counter() >= self._due["status"] + period:
            self._due["status"] = time.perf_counter() + period
            self.guarded(self.publish_status)

    def clock_state(self) -> str | None:
        """Where the sim-time clock stands: None (it runs, or no sim time), "held" or "missing".

        "held": at 0 with joint states coming (a lock-step sim holds its clock at 0 until the
        controller's first answer, and the states prove it is there); "missing": at 0, no state.
        """
        if not self.sim_time or self.clock_seen or self._now_ns() > 0:
            return None
        return "held" if self.session.counters["states"] > 0 else "missing"

    def check_clock(self) -> None:
        """use_sim_time without /clock (nor a state): everything waits; say so once."""
        state = self.clock_state()
        if state is None:
            self.clock_seen = True  # (it ran: a clock back at 0 later is a restarted sim's)
        elif (
            state == "missing"
            and not self._clock_warned
            and time.monotonic() - self._start_wall > NO_CLOCK_WARN_S
        ):
            self.node.get_logger().warning(
                "use_sim_time is true but no /clock has arrived: the node clock stands at 0 "
                "(start the lock-step sim, a bag replay, or set use_sim_time:=false)"
            )
            self._clock_warned = True

    def publish_chain(self) -> None:
        """reldist/chain: the reaction's onset noted after the last command, if any."""
        chain = self.chain.take()
        if chain is not None:
            msg = diagnostic_array(
                self.node,
                "reldist_controller/chain",
                self.session.spec.name,
                DiagnosticStatus.OK,
                "avoiding",
                chain,
            )
            self._chain_pub.publish(msg)

    def publish_status(self) -> None:
        """reldist/status: the session's status and the node's timing."""
        s = self.session.status()
        values = dict(s.values)
        values["inbox_held"] = len(self.session.inbox)
        if self.latencies:
            values["latency_us_p50"], values["latency_us_p99"] = percentiles(self.latencies, 1e6)
        if self.cpu:
            values["cpu_us_per_cycle_p50"], values["cpu_us_per_cycle_p99"] = percentiles(self.cpu, 1e6)
        if self.obstacle_age:
            p50, _ = percentiles(self.obstacle_age, 1e3)
            values["obstacle_age_ms_p50"] = p50
            values["obstacle_age_ms_max"] = float(max(self.obstacle_age) * 1e3)
        if len(self.tick_times) > 1:
            span = (self.tick_times[-1] - self.tick_times[0]) * 1e-9
            values["loop_rate_hz"] = (len(self.tick_times) - 1) / span if span > 0 else math.nan
        clock = self.clock_state()
        if clock is not None:
            values["clock"] = (
                "at 0 with joint_states coming (a lock-step sim holds it until the first answer)"
                if clock == "held"
                else "no /clock yet (use_sim_time is true)"
            )
        name = self.session.spec.name
        self._status_pub.publish(
            diagnostic_array(self.node, "reldist_controller", name, LEVELS[s.mode], s.message, values)
        )

    def publish_markers(self) -> None:
        """reldist/markers: the edges of the last step (nothing before the first)."""
        r = self.session.last
        if r is None:
            return
        stamp = self.node.get_clock().now().to_msg()
        frame = self.session.params["world_frame"]
        self._markers_pub.publish(edge_markers(r, self.session.space, frame, stamp))

    def guarded(self, publish: Callable[[], None]) -> None:
        """Run a diagnostics publisher; its failure is logged, never takes the controller down."""
        try:
            publish()
        except Exception as exc:
            name = f"_{publish.__name__}"  # ("_publish_status failed: ...", as the log has always said)
            self.node.get_logger().error(
                f"{name} failed: {type(exc).__name__}: {exc}", throttle_duration_sec=WARN_PERIOD
            )
