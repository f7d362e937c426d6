"""The sim node: joint_states, the lock-step protocol, bad commands, obstacles, exit codes.

In-process (rclpy's own test style): a fresh Context, the SimNode and a peer node on one
SingleThreadedExecutor driven by spin_once. Each test runs in its own namespace with
``/clock`` remapped into it, so concurrent runs on the machine never cross. The executable
itself is run as a process for the exit-code checks.
"""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import Point
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from visualization_msgs.msg import Marker, MarkerArray

from reldist_ros.core.config import load_robot
from reldist_ros.core.exceptions import InvalidParameter, UnknownRobot
from reldist_ros.nodes.cdr import JointStateCodec
from reldist_ros.nodes.sim_node import SimNode

pytestmark = pytest.mark.realtime  # the real-time sim's timers and rates

REPO_ROOT = Path(__file__).resolve().parents[2]
PERIOD_NS = 2_000_000  # control_period 0.002 s
# These tests drive the servos and the ramp with step commands (0 to full speed in one period,
# or a position jump), which a strict drive refuses; the strict limits have tests of their own.
STEPS_ALLOWED = {"strict_limits": False}
_ns_counter = itertools.count()


@dataclass
class Rig:
    """A sim node, a peer that talks to it, and the messages the peer received."""

    sim: SimNode
    peer: Node
    executor: SingleThreadedExecutor
    states: list[JointState] = field(default_factory=list)
    clocks: list[int] = field(default_factory=list)  # [ns]
    clearances: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        qos = QoSProfile(depth=100)
        self.peer.create_subscription(JointState, "joint_states", self.states.append, qos)
        self.peer.create_subscription(
            Clock, "clock", lambda m: self.clocks.append(m.clock.sec * 1_000_000_000 + m.clock.nanosec), qos
        )
        self.peer.create_subscription(Float64, "sim/clearance", lambda m: self.clearances.append(m.data), qos)
        self.commands = self.peer.create_publisher(JointState, "joint_commands", qos)
        self.obstacles = self.peer.create_publisher(MarkerArray, "obstacles", qos)

    def spin_until(self, done: Callable[[], bool], timeout: float = 10.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if done():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return done()

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def wait_connected(self) -> None:
        assert self.spin_until(
            lambda: (
                self.commands.get_subscription_count() > 0
                and self.obstacles.get_subscription_count() > 0
                and bool(self.states)
            )
        ), "the sim node and the peer did not discover each other"

    @staticmethod
    def stamp(msg: JointState) -> int:
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def command(self, q: np.ndarray, stamp_ns: int, dq: np.ndarray | None = None, names=None) -> None:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.name = list(names if names is not None else self.sim.spec.joints)
        msg.position = [float(x) for x in q]
        if dq is not None:
            msg.velocity = [float(x) for x in dq]
        self.commands.publish(msg)

    def answer(self, q: np.ndarray, dq: np.ndarray | None = None) -> int:
        """Answer the latest joint_states and wait for the next one; its stamp."""
        last = self.stamp(self.states[-1])
        self.command(q, last, dq)
        assert self.spin_until(lambda: self.stamp(self.states[-1]) > last), "the sim did not advance"
        # sim/clearance (and /clock) are other topics: let their messages of this state in too.
        assert self.spin_until(
            lambda: bool(self.clearances) and self.clearances[-1] == self.sim.last_clearance, timeout=5.0
        )
        return self.stamp(self.states[-1])


@pytest.fixture
def make_rig(ros_context: rclpy.Context) -> Iterator[Callable[..., Rig]]:
    made: list[Rig] = []

    def make(robot: str = "lwr", **params: object) -> Rig:
        ns = f"/sim_test_{os.getpid()}_{next(_ns_counter)}"
        overrides = [Parameter("robot", value=robot)] + [Parameter(k, value=v) for k, v in params.items()]
        sim = SimNode(
            context=ros_context,
            namespace=ns,
            parameter_overrides=overrides,
            cli_args=["--ros-args", "-r", f"/clock:={ns}/clock"],
        )
        peer = rclpy.create_node("peer", namespace=ns, context=ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(sim)
        executor.add_node(peer)
        rig = Rig(sim, peer, executor)
        made.append(rig)
        rig.wait_connected()
        return rig

    try:
        yield make
    finally:
        for rig in made:
            rig.executor.shutdown()
            rig.sim.destroy_node()
            rig.peer.destroy_node()


def sphere(
    ns: str, i: int, centre, diameter: float, action: int = Marker.ADD, lifetime: float = 0.0
) -> Marker:
    m = Marker(ns=ns, id=i, type=Marker.SPHERE, action=action)
    m.header.frame_id = "world"
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(c) for c in centre)
    m.pose.orientation.w = 1.0
    m.scale.x = m.scale.y = m.scale.z = float(diameter)
    m.lifetime.sec, m.lifetime.nanosec = int(lifetime), round((lifetime % 1) * 1e9)
    return m


def test_joint_states_name_the_controlled_joints(make_rig) -> None:
    rig = make_rig("baxter", lockstep=True)
    msg = rig.states[-1]
    spec = load_robot("baxter")
    assert list(msg.name) == list(spec.joints)
    np.testing.assert_allclose(msg.position, spec.home, atol=1e-6)
    assert len(msg.velocity) == len(spec.joints)
    assert rig.stamp(msg) == 0


def test_lockstep_waits_for_the_first_command_then_advances_one_period_per_answer(make_rig) -> None:
    rig = make_rig("lwr", lockstep=True, lockstep_timeout=0.3)
    home = np.asarray(rig.sim.spec.home)
    # Before the first command: no time passes however long we wait (well past the
    # timeout), but the state is re-published for late joiners.
    rig.spin_for(1.0)
    assert {rig.stamp(s) for s in rig.states} == {0}
    assert set(rig.clocks) == {0} and len(rig.states) >= 3
    # Each answered state: exactly one period.
    stamps = [rig.answer(home + 0.001 * k) for k in range(1, 21)]
    assert stamps == [PERIOD_NS * k for k in range(1, 21)]
    # /clock is another topic: its last message may arrive just after the state.
    assert rig.spin_until(lambda: rig.clocks[-1] == stamps[-1], timeout=5.0)
    assert sorted(set(rig.clocks)) == [0, *stamps]  # the clock never skipped nor went back
    assert rig.sim.stats["timeouts"] == 0
    # A stale answer (stamp of an older state) and a future one do not move time.
    now = stamps[-1]
    rig.command(home, now - PERIOD_NS)
    rig.command(home, now + PERIOD_NS)
    rig.spin_until(lambda: rig.sim.stats["stale"] == 1 and rig.sim.stats["dropped"] == 1, timeout=5.0)
    assert rig.sim.sim_time_ns == now
    assert (rig.sim.stats["stale"], rig.sim.stats["dropped"]) == (1, 1)
    # The controller stops answering: after lockstep_timeout the sim advances anyway, holding.
    q_before = np.array(rig.states[-1].position)
    assert rig.spin_until(lambda: rig.sim.stats["timeouts"] >= 2, timeout=10.0)
    assert rig.sim.sim_time_ns >= now + 2 * PERIOD_NS
    assert (rig.sim.sim_time_ns - now) % PERIOD_NS == 0
    np.testing.assert_allclose(rig.states[-1].position, q_before, atol=2e-3)
    # Answers resume the normal pace.
    t = rig.stamp(rig.states[-1])
    assert rig.answer(home) == t + PERIOD_NS


def test_lockstep_commands_move_the_robot(make_rig) -> None:
    rig = make_rig("lwr", lockstep=True, **STEPS_ALLOWED)
    home = np.asarray(rig.sim.spec.home)
    goal = home + np.array([0.2, -0.1, 0.1, 0.1, -0.1, 0.1, 0.3])
    q = home.copy()
    lag = 0.0
    for _ in range(500):  # 1 s of sim time, at most 0.5 rad/s
        dq = np.clip((goal - q) / 0.1, -0.5, 0.5)
        q_cmd = q + dq * 0.002
        rig.answer(q_cmd, dq)
        q = np.array(rig.states[-1].position)
        lag = max(lag, float(np.max(np.abs(q - q_cmd))))
    assert lag < 2e-3  # each period ends where its command said (~ one physics step behind)
    assert np.max(np.abs(q - goal)) < 2e-3
    assert rig.stamp(rig.states[-1]) == 500 * PERIOD_NS


@pytest.mark.parametrize(
    ("names", "position", "velocity", "text"),
    [
        (
            [
                "lwr_joint_1",
                "nope",
                "lwr_joint_3",
                "lwr_joint_4",
                "lwr_joint_5",
                "lwr_joint_6",
                "lwr_joint_7",
            ],
            [0.0] * 7,
            None,
            "unknown joint names",
        ),
        (["lwr_joint_1", "lwr_joint_2"], [0.0] * 2, None, "missing joints"),
        (None, [0.0] * 6, None, "7 names but 6 positions"),
        (None, [0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0], None, "non-finite"),
        (None, [0.0] * 7, [0.0] * 3, "7 names but 3 velocities"),
        (None, [0.0] * 7, [math.inf] + [0.0] * 6, "non-finite"),
    ],
)
def test_bad_commands_are_dropped_with_a_warning(make_rig, capfd, names, position, velocity, text) -> None:
    rig = make_rig("lwr", lockstep=True)
    q0 = np.array(rig.states[-1].position)
    rig.command(np.array(position), 0, None if velocity is None else np.array(velocity), names=names)
    assert rig.spin_until(lambda: rig.sim.stats["dropped"] == 1, timeout=5.0)
    rig.spin_for(0.2)
    assert rig.sim.sim_time_ns == 0 and rig.sim.stats["applied"] == 0
    np.testing.assert_allclose(rig.states[-1].position, q0, atol=1e-9)
    assert text in capfd.readouterr().err
    # A good command afterwards is applied.
    assert rig.answer(q0) == PERIOD_NS


def test_obstacles_change_the_clearance(make_rig, capfd) -> None:
    rig = make_rig("lwr", lockstep=True, obstacle_timeout=0.0)
    home = np.asarray(rig.sim.spec.home)
    rig.answer(home)
    assert rig.clearances[-1] == 1.0  # no obstacle: capped at clearance_max_distance
    elbow = rig.sim.world.link_pose("lwr_link_4")[0]
    rig.obstacles.publish(MarkerArray(markers=[sphere("human", 1, elbow + (0.0, 0.3, 0.0), 0.2)]))
    assert rig.spin_until(lambda: len(rig.sim.world.obstacle_keys) == 1)
    rig.answer(home)
    near = rig.clearances[-1]
    assert 0.1 < near < 0.2  # 0.3 m from the arm axis - 0.06 m link radius - 0.1 m radius
    # MODIFY moves it into the arm: penetration.
    rig.obstacles.publish(MarkerArray(markers=[sphere("human", 1, elbow, 0.2)]))
    assert rig.spin_until(lambda: np.linalg.norm(rig.sim.world.obstacle(("human", 1))[0] - elbow) < 1e-9)
    rig.answer(home)
    assert rig.clearances[-1] < 0.0
    # DELETE removes it; DELETEALL clears several.
    rig.obstacles.publish(MarkerArray(markers=[sphere("human", 1, elbow, 0.2, action=Marker.DELETE)]))
    assert rig.spin_until(lambda: len(rig.sim.world.obstacle_keys) == 0)
    rig.answer(home)
    assert rig.clearances[-1] == 1.0
    rig.obstacles.publish(
        MarkerArray(markers=[sphere("a", i, elbow + (0.0, 0.2 * i, 0.0), 0.1) for i in range(1, 4)])
    )
    assert rig.spin_until(lambda: len(rig.sim.world.obstacle_keys) == 3)
    clear = Marker(action=Marker.DELETEALL)
    rig.obstacles.publish(MarkerArray(markers=[clear]))
    assert rig.spin_until(lambda: len(rig.sim.world.obstacle_keys) == 0)
    # Other types and bad sizes are dropped with a warning.
    arrow = sphere("bad", 1, elbow, 0.2)
    arrow.type = Marker.ARROW
    rig.obstacles.publish(MarkerArray(markers=[arrow, sphere("bad", 2, elbow, -0.1)]))
    rig.spin_for(0.3)
    assert rig.sim.world.obstacle_keys == ()
    assert "supported are SPHERE (2), CUBE (1), CYLINDER (3)" in capfd.readouterr().err
    # A CUBE is a PyBullet box (clearance < 0 at the elbow); a SPHERE_LIST is one sphere per
    # point, and its DELETE removes them all (issue #20).
    cube = sphere("box", 1, elbow, 0.2)
    cube.type = Marker.CUBE
    spheres = sphere("list", 1, (0.0, 0.0, 0.0), 0.1)
    spheres.type = Marker.SPHERE_LIST
    spheres.points = [
        Point(x=float(c[0]), y=float(c[1] + 1.0 + 0.2 * i), z=float(c[2])) for i, c in enumerate([elbow] * 3)
    ]
    rig.obstacles.publish(MarkerArray(markers=[cube, spheres]))
    assert rig.spin_until(lambda: len(rig.sim.world.obstacle_keys) == 4)
    rig.answer(home)
    assert rig.clearances[-1] < 0.0
    rig.obstacles.publish(MarkerArray(markers=[sphere("list", 1, elbow, 0.1, action=Marker.DELETE)]))
    assert rig.spin_until(lambda: rig.sim.world.obstacle_keys == (("box", 1),))


def test_a_static_scene_is_measured_and_stays(make_rig) -> None:
    """scene:=lwr_table: the table's boxes and cylinders are PyBullet bodies from the start, 3.55 cm
    below the pen's last sphere at home (PyBullet: the pen itself is nearer its tip), and stay
    through a DELETEALL."""
    rig = make_rig("lwr", lockstep=True, scene="lwr_table")
    home = np.array(load_robot("lwr").home)
    assert len(rig.sim.world.obstacle_keys) == 5
    rig.answer(home)
    assert 0.03 < rig.clearances[-1] < 0.05
    rig.obstacles.publish(MarkerArray(markers=[Marker(action=Marker.DELETEALL)]))
    rig.spin_for(0.3)
    assert len(rig.sim.world.obstacle_keys) == 5


def test_obstacles_expire_on_sim_time(make_rig) -> None:
    rig = make_rig("lwr", lockstep=True, obstacle_timeout=0.02)
    home = np.asarray(rig.sim.spec.home)
    far = (2.0, 0.0, 0.0)
    rig.obstacles.publish(
        MarkerArray(markers=[sphere("life", 1, far, 0.1, lifetime=0.005), sphere("timeout", 1, far, 0.1)])
    )
    assert rig.spin_until(lambda: len(rig.sim.world.obstacle_keys) == 2)
    rig.spin_for(0.3)  # wall time does not matter in lock-step: sim time is frozen
    assert len(rig.sim.world.obstacle_keys) == 2
    for _ in range(3):  # 6 ms > 5 ms lifetime
        rig.answer(home)
    assert rig.sim.world.obstacle_keys == (("timeout", 1),)
    for _ in range(8):  # 22 ms > 20 ms obstacle_timeout
        rig.answer(home)
    assert rig.sim.world.obstacle_keys == ()


def test_runtime_parameters_take_effect_and_read_only_ones_are_refused(make_rig) -> None:
    """ros2 param set /reldist_sim obstacle_timeout used to report success and be ignored."""
    from rclpy.parameter import Parameter

    rig = make_rig("lwr", lockstep=True, obstacle_timeout=0.0)
    home = np.asarray(rig.sim.spec.home)
    rig.obstacles.publish(MarkerArray(markers=[sphere("stays", 1, (2.0, 0.0, 0.0), 0.1)]))
    assert rig.spin_until(lambda: len(rig.sim.world.obstacle_keys) == 1)
    for _ in range(20):  # 40 ms: timeout 0 keeps it
        rig.answer(home)
    assert rig.sim.world.obstacle_keys == (("stays", 1),)
    assert rig.sim.set_parameters([Parameter("obstacle_timeout", value=0.02)])[0].successful
    for _ in range(12):  # 24 ms > 20 ms without a refresh
        rig.answer(home)
    assert rig.sim.world.obstacle_keys == ()
    for name, value in (("physics_rate", 500.0), ("obstacle_timeout", -1.0), ("robot", "baxter")):
        result = rig.sim.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and result.reason, (name, value)
    assert rig.sim.p["physics_rate"] == 1000.0


def test_lockstep_obstacles_act_at_the_sim_time_of_their_stamp(make_rig) -> None:
    """Clearance is of the scene at each state's instant, however early the marker came."""
    rig = make_rig("lwr", lockstep=True, obstacle_timeout=0.0)
    home = np.asarray(rig.sim.spec.home)
    now = rig.answer(home)
    elbow = rig.sim.world.link_pose("lwr_link_4")[0]
    due = now + 2 * PERIOD_NS
    marker = sphere("human", 1, elbow + (0.0, 0.3, 0.0), 0.2)
    marker.header.stamp.sec, marker.header.stamp.nanosec = divmod(due, 1_000_000_000)
    rig.obstacles.publish(MarkerArray(markers=[marker]))
    assert rig.spin_until(lambda: len(rig.sim.mode.inbox) == 1)
    assert rig.sim.world.obstacle_keys == ()
    assert rig.answer(home) == due - PERIOD_NS
    assert rig.sim.world.obstacle_keys == () and rig.clearances[-1] == 1.0
    assert rig.answer(home) == due
    assert rig.sim.world.obstacle_keys == (("human", 1),)
    assert 0.1 < rig.clearances[-1] < 0.2  # the state stamped `due` already sees it


def test_realtime_mode_follows_commands_and_holds(make_rig) -> None:
    rig = make_rig("lwr", lockstep=False, publish_rate=100.0, command_timeout=0.1, **STEPS_ALLOWED)
    home = np.asarray(rig.sim.spec.home)
    assert rig.spin_until(lambda: len(rig.states) >= 5)
    stamps = [rig.stamp(s) for s in rig.states]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert rig.clocks == []  # no /clock in real time
    goal = home + 0.05
    rig.command(goal, 0)
    # A single command: the robot reaches it and then holds it (the timeout holds position).
    assert rig.spin_until(lambda: np.max(np.abs(np.array(rig.states[-1].position) - goal)) < 1e-3)
    rig.spin_for(0.3)
    assert rig.sim.mode.holding
    np.testing.assert_allclose(rig.states[-1].position, goal, atol=1e-3)
    # A restarted controller resumes.
    rig.command(home, 0)
    assert rig.spin_until(lambda: np.max(np.abs(np.array(rig.states[-1].position) - home)) < 1e-3)
    assert rig.sim.stats["applied"] == 2


def test_parameters_come_from_the_robot_file_and_overrides_win(make_rig) -> None:
    rig = make_rig("baxter", lockstep=True, physics_rate=500.0)
    assert rig.sim.p["gravity_compensation"] is True  # from config/baxter.yaml
    assert rig.sim.p["physics_rate"] == 500.0 and rig.sim.period_steps == 1
    assert rig.answer(np.asarray(rig.sim.spec.home)) == PERIOD_NS


def test_bad_parameters_and_robots_are_refused(ros_context: rclpy.Context) -> None:
    with pytest.raises(UnknownRobot, match=r"available robots are .*lwr"):
        SimNode(context=ros_context, parameter_overrides=[Parameter("robot", value="nope")])
    with pytest.raises(InvalidParameter, match="whole number of physics steps"):
        SimNode(context=ros_context, parameter_overrides=[Parameter("control_period", value=0.0025)])
    with pytest.raises(InvalidParameter, match="clearance_rate"):
        SimNode(context=ros_context, parameter_overrides=[Parameter("clearance_rate", value=0.0)])
    with pytest.raises(InvalidParameter, match="initial_positions"):
        SimNode(context=ros_context, parameter_overrides=[Parameter("initial_positions", value=[9.0] * 7)])


def _run(*ros_args: str, timeout: float = 30.0) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO_ROOT), env.get("PYTHONPATH")]))
    return subprocess.run(
        [sys.executable, "-m", "reldist_ros.nodes.sim_node", "--ros-args", *ros_args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )


def test_wrong_robot_name_exits_2_naming_the_robots() -> None:
    result = _run("-p", "robot:=nope")
    assert result.returncode == 2, result.stderr
    assert "unknown robot 'nope'" in result.stderr
    assert "baxter, iiwa, lwr" in result.stderr
    assert "Traceback" not in result.stderr


def test_bad_parameter_exits_2() -> None:
    result = _run("-p", "robot:=lwr", "-p", "physics_rate:=-1.0")
    assert result.returncode == 2, result.stderr
    assert "physics_rate" in result.stderr and "Traceback" not in result.stderr


def test_realtime_clearance_rate_and_bulk_obstacles(make_rig) -> None:
    rig = make_rig("lwr", lockstep=False, publish_rate=200.0, clearance_rate=20.0, obstacle_timeout=0.0)
    rng = np.random.default_rng(3)
    cloud = rng.uniform(-1.0, 1.0, (500, 3)) + (0.0, 0.0, 1.0)
    rig.obstacles.publish(MarkerArray(markers=[sphere("cloud", i, c, 0.1) for i, c in enumerate(cloud)]))
    assert rig.spin_until(lambda: len(rig.sim.world.obstacle_keys) == 500)
    moved = cloud + 0.01
    rig.obstacles.publish(MarkerArray(markers=[sphere("cloud", i, c, 0.1) for i, c in enumerate(moved)]))
    assert rig.spin_until(lambda: np.allclose(rig.sim.world.obstacle(("cloud", 499))[0], moved[499]))
    assert len(rig.sim.world.obstacle_keys) == 500  # moved in place, none re-created
    assert rig.sim.last_clearance == pytest.approx(rig.sim.world.clearance_brute_force(), abs=0.05)
    states, clearances = len(rig.states), len(rig.clearances)
    rig.spin_for(1.0)
    states, clearances = len(rig.states) - states, len(rig.clearances) - clearances
    assert states > 50 and 0 < clearances <= states / 5  # 20 Hz of clearance, 200 Hz of states


@pytest.mark.parametrize("robot", ["lwr", "baxter"])
def test_lockstep_joints_move_at_the_commanded_velocity(make_rig, robot: str) -> None:
    """Commands from the measured state, as the controller sends them (q + dq dt, dq): each
    period ends where its command said and the joints run at the commanded velocity (with
    the servo aimed two physics steps ahead they ran at 2/3 of it)."""
    rig = make_rig(robot, lockstep=True, **STEPS_ALLOWED)
    q = np.asarray(rig.states[-1].position)
    dq = np.zeros(q.shape[0])
    dq[:2] = (1.0, -1.0)  # [rad/s] shoulder joints of the first arm
    lag, mid = 0.0, q
    for k in range(60):
        q_cmd = q + dq * 0.002
        rig.answer(q_cmd, dq)
        q = np.array(rig.states[-1].position)
        if k >= 10:  # past the start from rest
            lag = max(lag, float(np.max(np.abs(q - q_cmd))))
        if k == 29:
            mid = q
    speed = (q[:2] - mid[:2]) / (30 * 0.002)  # the last 30 periods
    np.testing.assert_allclose(speed, dq[:2], rtol=0.02)
    assert lag < 2e-3  # [rad] (Baxter's heavy shoulder: up to 1.2 mrad off at a period's end)


def _drive_realtime(sim: SimNode, dq: np.ndarray, cycles: int, state_every: int, latency: int) -> float:
    """A controller answering each real-time state the way the node does, on the sim's own steps.

    No spinning and no wall clock: the sim's physics is stepped by hand. Every ``state_every``
    physics steps a state is taken; ``latency`` steps later the command answering it (stamped
    with the state's stamp, ``q + dq * control_period``, ``dq``) arrives. Returns the mean
    speed of joint 0 over the second half of the run [rad/s].
    """
    codec = JointStateCodec(sim.spec.joints)
    half = []
    for k in range(cycles):
        stamp, q = sim.sim_time_ns, sim.world.joint_state()[0]
        if k == cycles // 2:
            half = [q[0], sim.world.steps]
        sim.step_physics(latency)
        sim._on_command(codec.encode(stamp, q + dq * 0.002, dq))
        sim.step_physics(state_every - latency)
    q_end = sim.world.joint_state()[0][0]
    return float((q_end - half[0]) / ((sim.world.steps - half[1]) * sim.world.dt))


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["lwr", "baxter"])
def test_realtime_ramp_runs_on_the_answered_state_time_line(make_rig, robot: str) -> None:
    """A real-time command ends a control period after the state it answers, not after its
    receipt, and its ramp goes on until the next command: a loop whose commands arrive a
    physics step after their state moves the joints at the commanded velocity (a ramp timed
    from the receipt restarts behind the joints every period: half of it)."""
    rig = make_rig(
        robot,
        lockstep=False,
        publish_rate=1.0,
        command_timeout=10.0,
        command_extrapolation=0.002,
        **STEPS_ALLOWED,
    )
    dq = np.zeros(rig.sim.world.nv)
    dq[0] = 0.5  # [rad/s]
    speed = _drive_realtime(rig.sim, dq, cycles=80, state_every=2, latency=1)
    assert speed == pytest.approx(dq[0], rel=0.03)


@pytest.mark.parametrize("extrapolation", [0.0, 0.004])
def test_realtime_ramp_goes_on_while_the_next_command_is_late(make_rig, extrapolation: float) -> None:
    """States (and so commands) every 3 ms against a 2 ms ramp, as a loaded sim publishes: the
    drive begins its stop for the rest of each cycle without extrapolation (braked at a_max),
    and keeps the commanded velocity with 4 ms of it."""
    rig = make_rig(
        "lwr",
        lockstep=False,
        publish_rate=1.0,
        command_timeout=10.0,
        command_extrapolation=extrapolation,
        **STEPS_ALLOWED,
    )
    dq = np.zeros(rig.sim.world.nv)
    dq[0] = 0.5
    speed = _drive_realtime(rig.sim, dq, cycles=80, state_every=3, latency=1)
    if extrapolation:
        assert speed == pytest.approx(dq[0], rel=0.03)
    else:  # braked at a_max (15 rad/s^2) for part of each cycle: a little behind, no dead stop
        assert dq[0] * 0.99 < speed < dq[0] - 5e-4


def test_realtime_extrapolation_ends_in_a_hold_inside_the_limits(make_rig) -> None:
    """Without a next command the ramp goes on for command_extrapolation, then the drive stops
    within its acceleration limits (never a dead stop), and holds there."""
    rig = make_rig(
        "lwr",
        lockstep=False,
        publish_rate=1.0,
        command_timeout=10.0,
        command_extrapolation=0.01,
        **STEPS_ALLOWED,
    )
    sim = rig.sim
    codec = JointStateCodec(sim.spec.joints)
    q = sim.world.joint_state()[0]
    dq = np.zeros(sim.world.nv)
    dq[1] = 1.0
    sim._on_command(codec.encode(sim.sim_time_ns, q + dq * 0.002, dq))
    sim.step_physics(200)
    # the period's ramp and 10 ms more, then braked at a_max: v^2 / (2 a) further
    expected = q + dq * 0.012 + dq * np.abs(dq) / (2.0 * sim.limits.a_max)
    np.testing.assert_allclose(sim.world.joint_state()[0], expected, atol=2e-4)
    # At a joint limit the hold is the limit.
    top = sim.world.q_upper.copy()
    sim._on_command(codec.encode(sim.sim_time_ns, np.minimum(top, q + 0.001), np.full(sim.world.nv, 5.0)))
    sim.step_physics(300)
    assert np.all(sim.world.joint_state()[0] <= top + 1e-3)


def test_realtime_commands_waiting_are_taken_before_the_physics_catches_up(make_rig) -> None:
    """A command that arrived while the sim was busy waits in the queue when the physics timer
    runs first (it was due first): it is the drive's before the physics steps on to the wall
    clock, not found late after a catch-up that ran past its ramp and extrapolation (nor a
    stream's continuation refused against the drive's stop there). Checked by hand: without
    the take in RealTime.on_timer the command is counted late, and none applied."""
    rig = make_rig("lwr", lockstep=False, publish_rate=1.0, command_timeout=10.0, command_extrapolation=0.01)
    sim = rig.sim
    sim.mode.on_timer()  # a state now
    stamp = sim.sim_time_ns
    applied, late = sim.stats["applied"], sim.stats["late"]
    rig.command(sim.world.joint_state()[0], stamp, np.zeros(sim.world.nv))  # its answer
    time.sleep(0.04)  # it arrives (DDS), and 40 physics steps fall due: past its ramp's 2 + 10
    sim.mode.on_timer()
    rig.spin_for(0.1)  # (the executor's own turn for it, where it was not taken)
    assert (sim.stats["applied"] - applied, sim.stats["late"] - late) == (1, 0)
