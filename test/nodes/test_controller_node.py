"""The controller node in-process: parameters, bad input, stale data, invariants.

The node runs on sim time driven by this test: the test publishes /clock and joint_states
(stamped with the sim time), the node answers every state with one command. The "robot" is
perfect: its next state is the commanded position. Nothing depends on wall-clock speed.
The assertions read what the node publishes (commands, reldist/status counters) and its
public session; the session's own logic is tested without DDS in test_session.py.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from reldist_ros.core.exceptions import UnknownRobot
from reldist_ros.nodes.controller_node import ControllerNode

PERIOD_NS = 2_000_000  # 500 Hz


def stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def pose(p: tuple[float, float, float], q=(1.0, 0.0, 0.0, 0.0), frame: str = "world") -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = q
    return msg


def sphere(
    key: tuple[str, int],
    c,
    diameter: float,
    action: int = Marker.ADD,
    kind: int = Marker.SPHERE,
    frame: str = "world",
    lifetime: float = 0.0,
) -> Marker:
    m = Marker(ns=key[0], id=key[1], type=kind, action=action)
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y, m.pose.position.z = c
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = diameter
    m.lifetime = Duration(sec=int(lifetime), nanosec=int((lifetime % 1) * 1e9))
    return m


@dataclass
class Rig:
    """The controller node plus a test peer that plays robot and clock."""

    ctx: rclpy.Context
    node: ControllerNode
    peer: rclpy.node.Node
    executor: SingleThreadedExecutor
    commands: list[JointState] = field(default_factory=list)
    statuses: list[DiagnosticArray] = field(default_factory=list)
    t_ns: int = 0
    q: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.peer.create_subscription(JointState, "joint_commands", self.commands.append, 100)
        self.peer.create_subscription(DiagnosticArray, "reldist/status", self.statuses.append, 100)
        self.js = self.peer.create_publisher(JointState, "joint_states", 10)
        self.clock = self.peer.create_publisher(Clock, "/clock", 10)
        self.target_pub = self.peer.create_publisher(PoseStamped, "target", 10)
        self.obstacle_pub = self.peer.create_publisher(MarkerArray, "obstacles", 10)
        self.q = self.node.model.home.copy()

    def spin(self, times: int = 20) -> None:
        for _ in range(times):
            self.executor.spin_once(timeout_sec=0.01)

    def publish_state(self, names=None, positions=None, stamp_ns=None) -> None:
        msg = JointState(name=list(names if names is not None else self.node.model.joint_names))
        msg.position = list(positions if positions is not None else self.q)
        self.last_state = np.array(msg.position)
        msg.header.stamp = stamp(self.t_ns if stamp_ns is None else stamp_ns)
        self.js.publish(msg)

    def step(self, follow: bool = True) -> JointState | None:
        """Advance sim time one period, publish the state, wait for the command answering it."""
        self.t_ns += PERIOD_NS
        self.clock.publish(Clock(clock=stamp(self.t_ns)))
        self.spin(3)
        n = len(self.commands)
        self.publish_state()
        want = stamp(self.t_ns)
        answers: list[JointState] = []
        for _ in range(100):
            self.executor.spin_once(timeout_sec=0.01)
            answers = [c for c in self.commands[n:] if c.header.stamp == want]
            if answers:
                break
        if not answers:
            return None
        cmd = answers[-1]
        if follow:
            self.q = np.array(cmd.position)
        return cmd

    def target(self, p, **kw) -> None:
        self.target_pub.publish(pose(p, **kw))
        self.spin(5)

    def obstacles(self, *markers: Marker) -> None:
        self.obstacle_pub.publish(MarkerArray(markers=list(markers)))
        self.spin(5)

    def status(self) -> dict[str, str]:
        """The key/values and message of the next reldist/status the node publishes."""
        n = len(self.statuses)
        for _ in range(200):
            self.executor.spin_once(timeout_sec=0.01)
            if len(self.statuses) > n:
                break
        assert len(self.statuses) > n, "no reldist/status published"
        s = self.statuses[-1].status[0]
        return {
            "message": s.message,
            "level": int.from_bytes(s.level, "little"),
            **{kv.key: kv.value for kv in s.values},
        }

    def count(self, key: str) -> int:
        return int(self.status().get(key, "0"))

    def wait_count(self, key: str, value: int, tries: int = 50) -> int:
        """The counter ``key`` once it reads ``value`` (a big message takes a while to arrive)."""
        got = self.count(key)
        for _ in range(tries):
            if got == value:
                break
            self.spin(5)
            got = self.count(key)
        return got


def make_rig(ros_context: rclpy.Context, **params) -> Iterator[Rig]:
    overrides = {"use_sim_time": True, "markers_rate": 0.0, "status_rate": 100.0, "initial_target": "wait"}
    node = ControllerNode(
        context=ros_context,
        parameter_overrides=[Parameter(k, value=v) for k, v in {**overrides, **params}.items()],
    )
    peer = rclpy.create_node("peer", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    r = Rig(ros_context, node, peer, executor)
    r.clock.publish(Clock(clock=stamp(0)))
    r.spin(10)
    try:
        yield r
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()


@pytest.fixture
def rig(ros_context: rclpy.Context) -> Iterator[Rig]:
    yield from make_rig(ros_context)


def assert_safe(rig: Rig, cmd: JointState) -> None:
    m = rig.node.model
    q = np.array(cmd.position)
    dq = np.array(cmd.velocity)
    assert list(cmd.name) == list(m.joint_names)
    assert np.all(np.isfinite(q)) and np.all(np.isfinite(dq))
    assert np.all(q >= m.q_lower) and np.all(q <= m.q_upper)
    assert np.all(np.abs(dq) <= m.v_max * (1 + 1e-9))


def test_parameters_come_from_the_parameter_file_and_overrides_win(ros_context: rclpy.Context) -> None:
    node = ControllerNode(
        context=ros_context,
        parameter_overrides=[Parameter("gain", value=7.5), Parameter("robot", value="baxter")],
    )
    try:
        assert node.get_parameter("robot").value == "baxter"
        # config/baxter.yaml sets obstacle_lookahead 0 (the table's default is 0.1)
        assert (
            node.get_parameter("obstacle_lookahead").value
            == 0.0
            == node.spec.controller["obstacle_lookahead"]
        )
        assert node.get_parameter("gain").value == 7.5
        assert node.session.ctrl.params.gain == 7.5
    finally:
        node.destroy_node()


def test_every_parameter_is_described_with_unit_range_and_mutability(ros_context: rclpy.Context) -> None:
    from reldist_ros.core.params import CONTROLLER

    node = ControllerNode(context=ros_context)
    try:
        for name, p in CONTROLLER.items():
            d = node.describe_parameter(name)
            assert p.description in d.description, name
            assert d.read_only == (not p.runtime), name
            if isinstance(p.default, float) and p.low is not None:
                r = d.floating_point_range[0]
                assert (r.from_value, r.to_value) == (p.low, p.high), name
        # A read-only parameter cannot be set; a runtime one outside its range is refused by ROS.
        assert not node.set_parameters([Parameter("command_type", value="trajectory")])[0].successful
        assert not node.set_parameters([Parameter("gain", value=5000.0)])[0].successful
    finally:
        node.destroy_node()


def test_unknown_robot_is_a_clear_error(ros_context: rclpy.Context) -> None:
    with pytest.raises(UnknownRobot, match=r"available robots are .*lwr"):
        ControllerNode(context=ros_context, parameter_overrides=[Parameter("robot", value="nope")])


@pytest.mark.slow
def test_with_initial_target_wait_nothing_is_commanded_until_the_target_then_every_state(rig: Rig) -> None:
    assert rig.step() is None  # no target yet: nothing is published
    assert rig.status()["mode"] == "waiting"
    rig.target((0.55, 0.05, 0.25))
    cmd = rig.step()
    assert cmd is not None and cmd.header.stamp == stamp(rig.t_ns)  # answers that very state
    for _ in range(400):
        assert_safe(rig, rig.step())
    status = rig.status()
    assert status["mode"] == "tracking" and float(status["goal_error_m"]) < 5e-4
    assert int(status["count/commands"]) == 401


def hold_then_push(rig: Rig) -> tuple[np.ndarray, float]:
    """No target ever: 50 held steps, then a hand overlapping the forearm by 2 cm for 100 more.

    Returns (q before the hand, the sphere-model distance at the end [m]).
    """
    cmd = rig.step()
    assert cmd is not None and np.all(np.array(cmd.velocity) == 0.0)  # holds where it is
    q0 = rig.q.copy()
    for _ in range(50):
        rig.step()
    np.testing.assert_allclose(rig.q, q0, atol=1e-9)
    status = rig.status()
    assert status["mode"] == "holding pose" and "avoiding" in status["message"]
    state = rig.node.model.compute(rig.q)
    forearm = state.positions[rig.node.model.point_index("link4_1")]
    # 7 cm forearm sphere + 5 cm hand, centres 10 cm apart: 2 cm inside.
    rig.obstacles(sphere(("hand", 0), tuple(forearm + [0.0, 0.10, 0.0]), 0.10))
    for _ in range(100):
        rig.step()
    return q0, float(rig.status()["clearance_m"])


@pytest.mark.slow
def test_before_any_target_the_arm_holds_its_pose_and_avoids(ros_context: rclpy.Context) -> None:
    """The default initial_target: an idle arm is protected (issue #10); without avoidance it stays hit."""
    for rig in make_rig(ros_context, initial_target="current", avoidance="none"):
        q0, distance = hold_then_push(rig)
        np.testing.assert_allclose(rig.q, q0, atol=1e-9)
        assert distance < -0.01  # the counterfactual: the hand stays inside the arm
    for rig in make_rig(ros_context, initial_target="current"):
        q0, distance = hold_then_push(rig)
        assert np.linalg.norm(rig.q - q0) > 0.01  # the arm gave way although no target came
        assert distance > 0.0


def test_bad_targets_are_dropped_and_counted(rig: Rig) -> None:
    rig.target((0.55, 0.0, 0.25))
    rig.step()
    good = rig.node.session.space.world_goals.copy()
    bad = (
        pose((math.nan, 0.0, 0.25)),
        pose((0.5, math.inf, 0.25)),
        pose((0.5, 0.0, 0.25), q=(1.0, 0.0, 0.0, 1.0)),  # not unit
        pose((0.5, 0.0, 0.25), q=(0.0, 0.0, 0.0, 0.0)),
        pose((0.5, 0.0, 0.25), frame="base_link"),  # no tf2: refused, not guessed
        pose((0.5, 0.0, 0.25), frame=""),
    )
    for msg in bad:
        rig.target_pub.publish(msg)
        rig.spin(5)
        assert_safe(rig, rig.step())
    np.testing.assert_array_equal(rig.node.session.space.world_goals, good)
    status = rig.status()
    assert int(status["dropped"]) == len(bad)
    assert int(status["dropped/target: frame"]) == 2


def test_bad_obstacles_are_dropped_and_good_ones_kept(rig: Rig) -> None:
    rig.target((0.55, 0.0, 0.25))
    rig.step()
    rig.obstacles(sphere(("a", 0), (0.3, 0.3, 0.6), 0.1))
    assert rig.count("obstacles") == 1
    rig.obstacles(
        sphere(("bad", 0), (math.nan, 0, 0), 0.1),
        sphere(("bad", 1), (0.3, 0.3, 0.6), 0.0),
        sphere(("bad", 2), (0.3, 0.3, 0.6), -0.1),
        sphere(("bad", 3), (0.3, 0.3, 0.6), math.nan),
        sphere(("bad", 4), (0.3, 0.3, 0.6), 1000.0),
        sphere(("bad", 5), (0.3, 0.3, 0.6), 0.1, kind=Marker.ARROW),  # (a CUBE is a box now)
        sphere(("bad", 6), (0.3, 0.3, 0.6), 0.1, frame="map"),
        sphere(("dup", 0), (0.3, 0.3, 0.6), 0.1),
        sphere(("dup", 0), (0.4, 0.3, 0.6), 0.1),
        sphere(("good", 0), (0.3, -0.3, 0.6), 0.1),
        sphere(("never", 9), (0, 0, 0), 0.1, action=Marker.DELETE),  # unknown key: warned, ignored
    )
    assert set(rig.node.session.space.obstacles.keys) == {("a", 0), ("good", 0)}
    status = rig.status()
    assert int(status["dropped/obstacles: frame"]) == 1 and int(status["dropped/obstacles: type"]) == 1
    assert int(status["dropped/obstacles: delete of an unknown key"]) == 1
    rig.obstacles(*[sphere(("flood", i), (0.3, 0.3, 0.6), 0.1) for i in range(1001)])  # > max_markers
    assert rig.wait_count("dropped/obstacles: too many", 1) == 1
    assert rig.count("obstacles") == 2  # refused whole
    assert_safe(rig, rig.step())
    rig.obstacles(sphere(("a", 0), (0, 0, 0), 0.1, action=Marker.DELETE))
    assert set(rig.node.session.space.obstacles.keys) == {("good", 0)}
    rig.obstacles(Marker(action=Marker.DELETEALL))
    assert rig.count("obstacles") == 0


def test_bad_joint_states_are_dropped(rig: Rig) -> None:
    rig.target((0.55, 0.0, 0.25))
    rig.step()
    names = list(rig.node.model.joint_names)
    before = rig.count("count/states")
    stamp_before = rig.t_ns
    bad_states = [
        (names[:-1], list(rig.q[:-1]), None),  # a joint missing
        (names + ["no_such_joint"], list(rig.q) + [0.0], None),  # unknown name
        (names, list(rig.q[:-1]), None),  # lengths differ
        (names, [math.nan] + list(rig.q[1:]), None),  # NaN
        (names, list(rig.q + 0.1), stamp_before - PERIOD_NS),  # stamp goes backwards
    ]
    n = len(rig.commands)
    for names_, positions, s in bad_states:
        rig.publish_state(names_, positions, s)
        rig.spin(5)
    assert len(rig.commands) == n  # none answered
    status = rig.status()
    assert int(status["count/states"]) == before
    assert int(status["dropped/joint_states: bad message"]) == 4
    assert int(status["dropped/joint_states: stamp went backwards"]) == 1
    assert_safe(rig, rig.step())


def test_stale_states_hold_then_resume(rig: Rig) -> None:
    rig.target((0.6, 0.1, 0.3))
    rig.step()
    rig.step()
    assert rig.status()["mode"] == "tracking"
    # The clock runs on but no state comes (a dead driver): after state_timeout the node holds.
    n = len(rig.commands)
    for _ in range(100):  # 0.2 s of sim time
        rig.t_ns += PERIOD_NS
        rig.clock.publish(Clock(clock=stamp(rig.t_ns)))
        rig.spin(2)
    status = rig.status()
    assert status["mode"] == "stale input" and status["level"] == 1  # WARN
    holds = rig.commands[n:]
    # A stop within the acceleration limits (no step to zero), at rest where the braking took
    # the last command: within a period's travel of it.
    model = rig.node.session.model
    dt = PERIOD_NS * 1e-9
    prev = np.array(rig.commands[n - 1].velocity)
    assert holds
    for c in holds:
        v = np.array(c.velocity)
        assert np.all(np.abs(v - prev) <= model.a_max * dt * (1 + 1e-9) + 1e-12)
        assert np.all(np.abs(v) <= np.abs(prev) + 1e-12)
        prev = v
    assert np.all(np.array(holds[-1].velocity) == 0.0)
    travel = np.abs(np.array(rig.commands[n - 1].velocity)) * dt * len(holds)
    assert np.all(
        np.abs(np.array(holds[-1].position) - np.array(rig.commands[n - 1].position)) <= travel + 1e-12
    )
    cmd = rig.step()  # states are back
    assert cmd is not None and np.any(np.array(cmd.velocity) != 0.0)
    assert rig.status()["mode"] == "tracking"


@pytest.mark.slow
def test_obstacles_expire_by_lifetime_and_timeout(ros_context: rclpy.Context) -> None:
    for rig in make_rig(ros_context, obstacle_timeout=1.0):
        rig.target((0.55, 0.0, 0.25))
        rig.step()
        rig.obstacles(
            sphere(("life", 0), (0.3, 0.3, 0.6), 0.1, lifetime=0.1),
            sphere(("stale", 0), (0.3, -0.3, 0.6), 0.1),
        )
        # (however long the message takes on a loaded machine: a fresh clone's run read 0 after
        # rig.obstacles' five spins; the lifetime runs on the states' stamps, not while waiting)
        assert rig.wait_count("obstacles", 2) == 2
        for _ in range(100):  # 0.2 s
            rig.step()
        assert set(rig.node.session.space.obstacles.keys) == {("stale", 0)}
        for _ in range(450):  # obstacle_timeout is 1 s
            rig.step()
        assert rig.count("obstacles") == 0 and rig.count("count/expired") == 2
        # obstacle_timeout 0 (the default): an obstacle stays until deleted.
        assert rig.node.set_parameters([Parameter("obstacle_timeout", value=0.0)])[0].successful
        rig.obstacles(sphere(("stays", 0), (0.3, -0.3, 0.6), 0.1))
        for _ in range(600):
            rig.step()
        assert rig.count("obstacles") == 1


def test_invalid_runtime_parameters_are_refused_and_valid_ones_take_effect(rig: Rig) -> None:
    for name, value in (
        ("gain", -1.0),
        ("rate", 0.0),
        ("damping", math.nan),
        ("obstacle_k", -3.0),
        ("velocity_scale", 2.0),
        ("damping", 0.0),  # would make J^T J singular
        ("safety_influence", 0.01),  # below safety_distance
        ("avoidance", "off"),  # a string, but not one of the choices
        ("command_type", "torque"),
        ("initial_target", "current"),  # read-only
    ):
        result: SetParametersResult = rig.node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and result.reason, (name, value)
    assert rig.node.session.ctrl.params.gain == rig.node.get_parameter("gain").value > 0
    assert rig.node.set_parameters([Parameter("gain", value=5.0)])[0].successful
    assert rig.node.session.ctrl.params.gain == 5.0
    assert rig.node.set_parameters([Parameter("obstacle_influence", value=0.2)])[0].successful
    assert rig.node.session.space.obstacle_edges.influence == 0.2


@pytest.mark.slow
def test_every_command_is_safe_over_random_input_streams(rig: Rig) -> None:
    """Seeded fuzz: valid and invalid targets, obstacles and joint states, interleaved."""
    rng = np.random.default_rng(1234)
    model = rig.node.model
    names = list(model.joint_names)
    rig.target((0.55, 0.0, 0.25))
    checked = 0
    for _ in range(600):
        r = rng.uniform()
        if r < 0.15:  # a target, sometimes absurd (unreachable, inside the robot, NaN)
            p = rng.choice([rng.uniform(-2, 2, 3), rng.uniform(-0.05, 0.05, 3), np.array([np.nan, 0, 0])])
            rig.target_pub.publish(
                pose(tuple(p), q=tuple(rng.normal(size=4) if rng.uniform() < 0.2 else (1, 0, 0, 0)))
            )
        elif r < 0.3:  # obstacles, some right on the arm, some invalid
            ms = [
                sphere(
                    ("f", int(rng.integers(5))),
                    tuple(rng.uniform(-0.8, 0.8, 3) + [0, 0, 0.5]),
                    float(rng.choice([0.1, 0.3, -1.0, np.nan])),
                )
                for _ in range(int(rng.integers(1, 4)))
            ]
            rig.obstacle_pub.publish(MarkerArray(markers=ms))
        elif r < 0.4:  # a broken joint state
            bad = list(rig.q)
            bad[int(rng.integers(len(bad)))] = float(rng.choice([np.nan, np.inf]))
            rig.publish_state(names, bad)
        elif r < 0.45:  # a joint state beyond the limits (an encoder glitch)
            rig.q = model.q_upper + 0.2 if rng.uniform() < 0.5 else model.q_lower - 0.2
        cmd = rig.step()
        if cmd is not None:
            assert_safe(rig, cmd)
            checked += 1
    assert checked > 400


def test_markers_show_what_the_last_step_saw_even_after_obstacles_left(rig: Rig) -> None:
    """Regression: the markers of the last step must not index obstacles that left since."""
    published: list[MarkerArray] = []
    rig.peer.create_subscription(MarkerArray, "reldist/markers", published.append, 10)
    rig.target((0.55, 0.0, 0.25))
    rig.obstacles(*[sphere(("o", i), (0.3, 0.1 * i, 0.6), 0.1) for i in range(3)])
    rig.step()
    rig.obstacles(Marker(action=Marker.DELETEALL))  # after the step, before the markers
    rig.node.reports.publish_markers()
    rig.spin(10)
    assert published, "no markers published"
    lines = {m.ns: m for m in published[-1].markers}
    assert len(lines["edges_obstacle"].points) == 2 * rig.node.session.last.evaluation.count("obstacle") > 0
    assert len(lines["edges_goal"].points) == 2 * len(rig.node.spec.goals)


def test_a_static_scene_is_an_obstacle_and_drawn_in_the_markers(ros_context: rclpy.Context) -> None:
    """scene:=lwr_table: the table's shapes are obstacle edges from the first step and CUBE /
    CYLINDER markers in reldist/markers; a box marker joins them (issue #20)."""
    for rig in make_rig(ros_context, scene="lwr_table"):
        published: list[MarkerArray] = []
        rig.peer.create_subscription(MarkerArray, "reldist/markers", published.append, 10)
        rig.target((0.55, 0.0, 0.25))
        box = sphere(("box", 1), (0.3, 0.3, 0.6), 0.1)
        box.type = Marker.CUBE
        rig.obstacles(box)
        rig.step()
        rig.node.reports.publish_markers()
        rig.spin(10)
        assert published, "no markers published"
        shapes = [m for m in published[-1].markers if m.ns == "shapes"]
        assert sorted(m.type for m in shapes) == [Marker.CUBE] * 2 + [Marker.CYLINDER] * 4
        ev = rig.node.session.last.evaluation
        assert ev.shape_pairs is not None and ev.count("obstacle") > 0
        lines = {m.ns: m for m in published[-1].markers}
        assert len(lines["edges_obstacle"].points) == 2 * ev.count("obstacle")


def test_markers_and_status_never_come_between_a_state_and_its_command(ros_context: rclpy.Context) -> None:
    """Markers and status are built after a command is out, never between a state and its command."""
    for rig in make_rig(ros_context, markers_rate=100.0):
        order: list[str] = []

        def recording(name: str, call):
            def record(*args, **kwargs):
                order.append(name)  # noqa: B023 (one rig: the loop runs once)
                return call(*args, **kwargs)

            return record

        for name in ("_cmd_pub", "_markers_pub", "_status_pub"):
            pub = getattr(rig.node, name)
            pub.publish = recording(name, pub.publish)
        codec = rig.node._codec
        codec.decode = recording("state", codec.decode)
        rig.target((0.55, 0.0, 0.25))
        for _ in range(30):
            rig.step()
        assert "_markers_pub" in order and "_status_pub" in order
        for i, name in enumerate(order[:-1]):
            if name == "state":
                assert order[i + 1] == "_cmd_pub", order[i : i + 3]


def cloud(centres: np.ndarray, radii: np.ndarray, frame: str = "world"):
    from sensor_msgs.msg import PointCloud2, PointField

    pts = np.zeros(len(radii), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("radius", "<f4")])
    pts["x"], pts["y"], pts["z"] = centres.T
    pts["radius"] = radii
    msg = PointCloud2(height=1, width=len(radii), point_step=16, row_step=16 * len(radii), is_dense=True)
    msg.header.frame_id = frame
    msg.fields = [
        PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, n in enumerate(("x", "y", "z", "radius"))
    ]
    msg.data = pts.tobytes()
    return msg


def test_an_obstacle_cloud_is_the_current_set_of_spheres(rig: Rig) -> None:
    from sensor_msgs.msg import PointCloud2

    pub = rig.peer.create_publisher(PointCloud2, "obstacle_cloud", 10)
    rig.target((0.55, 0.0, 0.25))
    rig.step()
    rng = np.random.default_rng(0)
    centres = rng.uniform(-1, 1, (500, 3)) + [0.0, 0.0, 1.5]
    radii = np.full(500, 0.05)
    radii[7] = np.nan  # dropped, the rest kept
    pub.publish(cloud(centres, radii))
    rig.spin(20)
    assert rig.count("obstacles") == 499
    np.testing.assert_allclose(
        rig.node.session.space.obstacles.centre_of(("cloud", 3)), centres[3], atol=1e-6
    )
    assert_safe(rig, rig.step())
    pub.publish(cloud(centres[:10], np.full(10, 0.05)))  # the cloud shrank: the rest left
    rig.spin(20)
    assert rig.count("obstacles") == 10
    pub.publish(cloud(centres[:10], np.full(10, 0.05), frame="camera"))  # no tf2: refused
    rig.spin(10)
    assert rig.count("obstacles") == 10 and rig.count("dropped/obstacle_cloud: frame") == 1


def test_a_params_file_overrides_the_shipped_defaults(ros_context: rclpy.Context, tmp_path) -> None:
    params = tmp_path / "controller.yaml"
    params.write_text(
        "/**/reldist_controller:\n  ros__parameters:\n    gain: 12.5\n    obstacle_influence: 0.2\n"
    )
    node = ControllerNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(params)])
    try:
        assert node.session.ctrl.params.gain == 12.5
        assert node.session.space.obstacle_edges.influence == 0.2
        assert node.get_parameter("w_safe").value == 0.5  # untouched: the table's default
    finally:
        node.destroy_node()


@pytest.mark.parametrize("robot", ["lwr", "baxter", "iiwa"])
def test_the_shipped_parameter_files_are_accepted_by_params_file(
    ros_context: rclpy.Context, robot: str
) -> None:
    from reldist_ros.core.config import share_dir

    path = share_dir() / "config" / f"{robot}.yaml"
    node = ControllerNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])
    try:
        assert node.get_parameter("robot").value == robot
        for name, value in node.spec.controller.items():
            assert node.get_parameter(name).value == value
    finally:
        node.destroy_node()


def stamped(msg, ns: int):
    """``msg`` with every header stamped ``ns`` (a PoseStamped, or a MarkerArray's markers)."""
    for m in getattr(msg, "markers", [msg]):
        m.header.stamp = stamp(ns)
    return msg


def test_in_sim_time_an_input_acts_at_the_state_of_its_stamp(rig: Rig) -> None:
    """Early inputs wait in the session's inbox, so arrival order does not change what the node does."""
    from rclpy.serialization import serialize_message

    space = rig.node.session.space
    a, b = np.array([0.55, 0.05, 0.25]), np.array([0.50, 0.10, 0.30])
    rig.target(tuple(a))  # unstamped: at once
    rig.step()
    tip = space.goal_index("tip")
    goal_a = space.world_goals[tip].copy()
    ahead = rig.t_ns + 3 * PERIOD_NS
    data = serialize_message(stamped(pose(tuple(b)), ahead))
    rig.target_pub.publish(data)
    rig.target_pub.publish(data)  # the same bytes again: a replay repeating itself
    rig.spin(10)
    assert rig.node.session.inbox.repeats == 1 and len(rig.node.session.inbox) == 1
    for _ in range(2):
        rig.step()
        np.testing.assert_array_equal(space.world_goals[tip], goal_a)
    rig.step()
    assert rig.t_ns == ahead
    moved = space.world_goals[tip] - goal_a
    assert np.linalg.norm(moved) == pytest.approx(np.linalg.norm(b - a))

    key = ("person", 1)
    due = rig.t_ns + 2 * PERIOD_NS
    rig.obstacles(stamped(sphere(key, (1.5, 0.0, 0.5), 0.2), due))
    assert key not in space.obstacles
    rig.step()
    assert key not in space.obstacles
    rig.step()
    assert key in space.obstacles


@pytest.mark.slow
def test_the_first_command_that_avoids_publishes_its_chain(ros_context: rclpy.Context) -> None:
    """reldist/chain: one message when the arm starts avoiding a hand, none without avoidance.

    It names the obstacle input the reacting command used (header stamp, receipt), the state
    it answered and its publication, in that order on the node clock (sim time here).
    """
    for law, expected in (("none", 0), ("qp", 1)):
        for rig in make_rig(ros_context, initial_target="current", avoidance=law):
            chains: list[DiagnosticArray] = []
            rig.peer.create_subscription(DiagnosticArray, "reldist/chain", chains.append, 10)
            rig.spin(5)
            hold_then_push(rig)
            rig.spin(20)
            assert len(chains) == expected, law
    values = {kv.key: int(kv.value) for kv in chains[0].status[0].values if kv.key.endswith("_ns")}
    assert values["obstacle_receipt_ns"] <= values["state_receipt_ns"] <= values["command_ns"]
    assert values["obstacle_stamp_ns"] <= values["obstacle_receipt_ns"]
    assert values["state_stamp_ns"] % PERIOD_NS == 0 and values["state_stamp_ns"] > 0
    assert {kv.key: kv.value for kv in chains[0].status[0].values}["safety"] in ("qp", "slack")


def test_in_wall_time_a_fresh_state_is_answered_at_once_and_a_queued_one_is_not(
    ros_context: rclpy.Context,
) -> None:
    """Wall time, stamps on the node's clock (as a driver stamps them). A state stamped a period
    after the last answered one is answered at once even if it arrives right after that tick
    (the arrival rule alone waits 0.9 periods). States that waited in a queue (their delay,
    receipt - stamp, well above the smallest seen) are not all answered: the controller drops
    a backlog instead of working through it."""
    import time

    def stamps(commands: list[JointState]) -> list[int]:
        return [c.header.stamp.sec * 1_000_000_000 + c.header.stamp.nanosec for c in commands]

    for rig in make_rig(ros_context, use_sim_time=False, initial_target="current"):
        ahead = 50_000_000  # [ns] stamps ahead of the wall: a stall of the test cannot make them stale
        base = time.time_ns() + ahead
        for k in range(4):  # the delay floor: states on time
            rig.publish_state(stamp_ns=base + k * 5 * PERIOD_NS)
            rig.spin(5)
        n = len(rig.commands)
        a = base + 4 * 5 * PERIOD_NS
        rig.publish_state(stamp_ns=a)
        while len(rig.commands) == n:  # A's command, then at once B
            rig.executor.spin_once(timeout_sec=0.01)
        n = len(rig.commands)
        b = a + 20 * PERIOD_NS  # stamped later, published right after A's tick
        timing = rig.node.timing
        seq = timing.state_seq
        rig.publish_state(stamp_ns=b)
        # However long DDS takes to deliver B on a loaded machine: the callback that takes it
        # answers it (not the control timer, a spin later).
        deadline = time.monotonic() + 5.0
        while timing.state_seq == seq and time.monotonic() < deadline:
            rig.executor.spin_once(timeout_sec=0.01)
        assert timing.state_seq == seq + 1 and not timing.unanswered
        assert timing.last_tick_stamp_ns == b
        while b not in stamps(rig.commands[n:]) and time.monotonic() < deadline:
            rig.executor.spin_once(timeout_sec=0.01)
        assert b in stamps(rig.commands[n:])


def test_status_tells_a_clock_held_at_0_with_states_from_no_clock(rig: Rig) -> None:
    """use_sim_time with the clock at 0: "no /clock yet" until a joint state comes; with states
    (a lock-step sim holds its clock at 0 until the first answer) the status says so instead,
    as the node's warning does (ControllerStatus.check_clock)."""
    assert rig.status()["clock"].startswith("no /clock yet")
    rig.publish_state(stamp_ns=0)  # the clock stays at 0
    rig.spin(10)
    assert rig.status()["clock"].startswith("at 0 with joint_states coming")


def test_status_still_tells_no_clock_after_the_warning(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    """The warning of a missing /clock is said once; the status goes on saying "no /clock yet"
    (before 28e359e the warning marked the clock as seen, and the status lost the key)."""
    import reldist_ros.nodes.controller_status as controller_status

    monkeypatch.setattr(controller_status, "NO_CLOCK_WARN_S", 0.0)
    rig.spin(10)  # (the timer's check_clock: the warning)
    assert rig.node.reports._clock_warned
    rig.spin(10)
    assert rig.status()["clock"].startswith("no /clock yet")
