"""Faults as separate processes: the simulator or the controller dies and comes back.

* ``sim`` killed and restarted (lock-step): the controller, not restarted, answers the new
  simulator's states (its clock starts again at 0), so lock-step sim time runs at full speed
  again. Without answers it would crawl at one period per lockstep_timeout.
* ``controller`` killed and restarted (real time): the simulator holds its last commanded
  position with zero velocity, then follows the new controller's commands.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState

from reldist_ros.bench.processes import Launched, ros_command
from reldist_ros.core.config import load_robot

# realtime: a real-time sim and restarts timed on the wall clock
pytestmark = [pytest.mark.realtime, pytest.mark.slow, pytest.mark.timeout(240)]


class Peer:
    """Publishes a target, listens to joint_states."""

    def __init__(self, ctx: rclpy.Context, target: tuple[float, float, float]) -> None:
        self.node = rclpy.create_node("fault_peer", context=ctx)
        self.target = target
        self.states: list[tuple[float, float, np.ndarray, np.ndarray]] = []  # (wall, stamp, q, dq)
        self.node.create_subscription(JointState, "joint_states", self._on_state, 50)
        # The commands as another subscriber sees them: where the sim takes none, whether any
        # were published at all (for the failure message, see :meth:`graph`).
        self.commands = 0
        self.node.create_subscription(JointState, "joint_commands", self._on_command, qos_profile_sensor_data)
        pub = self.node.create_publisher(PoseStamped, "target", 10)
        spec = load_robot("lwr").targets[0]

        def publish() -> None:
            msg = PoseStamped()
            msg.header.frame_id = "world"
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = self.target
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = spec.orientation
            pub.publish(msg)

        self.node.create_timer(0.1, publish)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)

    def _on_state(self, msg: JointState) -> None:
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        self.states.append((time.monotonic(), stamp, np.array(msg.position), np.array(msg.velocity)))

    def _on_command(self, msg: JointState) -> None:
        self.commands += 1

    def graph(self) -> str:
        """joint_commands as the graph lists it here, and the commands this peer received."""
        pubs = self.node.get_publishers_info_by_topic("joint_commands")
        subs = self.node.get_subscriptions_info_by_topic("joint_commands")
        gid = lambda e: ".".join(f"{b:02x}" for b in e.endpoint_gid)  # noqa: E731
        return (
            f"\njoint_commands: {self.commands} received by the peer; publishers "
            f"{[(e.node_name, gid(e)) for e in pubs]}; subscribers {[e.node_name for e in subs]}\n"
        )

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)
            if cond():
                return True
        return False


@pytest.fixture
def peer(ros_context: rclpy.Context) -> Iterator[Peer]:
    p = Peer(ros_context, (0.55, 0.1, 0.30))
    try:
        yield p
    finally:
        p.executor.shutdown()
        p.node.destroy_node()


def start(exe: str, **params: object) -> Launched:
    return Launched(ros_command(exe, params=params))


def test_controller_survives_a_simulator_restart(peer: Peer) -> None:
    controller = start("controller", robot="lwr", use_sim_time=True)
    sim = start("sim", robot="lwr", lockstep=True)
    try:
        assert peer.spin_until(lambda: peer.states and peer.states[-1][1] > 1.0, 60.0), sim.output()
        sim.proc.send_signal(signal.SIGKILL)
        sim.proc.wait(timeout=10)
        peer.spin_for(1.0)
        peer.states.clear()
        sim = start("sim", robot="lwr", lockstep=True)  # its clock starts again at 0
        assert peer.spin_until(lambda: peer.states and peer.states[-1][1] > 1.0, 60.0), (
            "the restarted simulator did not get answers:\n" + controller.output()[-3000:]
        )
        wall = peer.states[-1][0] - next(s[0] for s in peer.states if s[1] > 0.0)
        assert wall < 30.0  # 1 s of sim time; unanswered it would take 500 lockstep timeouts
    finally:
        sim.stop()
        controller.stop()
        assert "Traceback" not in controller.output(), controller.output()


STALL_LIMIT = 5.0  # [s] for the sim's second of states after a controller's SIGKILL (see below)


def test_simulator_holds_while_the_controller_is_away(peer: Peer) -> None:
    sim = start("sim", robot="lwr", lockstep=False, publish_rate=200.0)
    sim.wait_for("robot lwr: 7 joints", timeout=60.0)  # up: the states from here on are its own
    peer.spin_for(0.1)
    peer.states.clear()
    controller = start("controller", robot="lwr")
    try:
        home = load_robot("lwr").home
        assert peer.spin_until(
            lambda: peer.states and np.abs(peer.states[-1][2] - home).max() > 0.05, 60.0
        ), sim.output() + controller.output()
        controller.proc.send_signal(signal.SIGKILL)
        controller.proc.wait(timeout=10)
        peer.spin_for(0.5)  # > command_timeout: the sim holds
        peer.states.clear()
        # A second of states (200 at 200 Hz), waited for up to STALL_LIMIT: in one run (a
        # fresh-clone CI run) none came in the second after the kill. Cause not found: with the
        # sim up before the controller starts, 7 of 7 kills showed no gap over 35 ms (a gap of
        # 0.75-1.6 s measured before that was states of the previous sim, still queued).
        assert peer.spin_until(lambda: len(peer.states) >= 200, STALL_LIMIT), (
            f"{len(peer.states)} states in {STALL_LIMIT} s after the controller's SIGKILL\n"
            + sim.output()[-3000:]
        )
        q = np.array([s[2] for s in peer.states])
        dq = np.array([s[3] for s in peer.states])
        assert np.ptp(q, axis=0).max() < 2e-3  # holds its position ...
        assert np.abs(dq).max() < 0.05  # ... at rest
        held = q[-1]
        peer.target = (0.5, -0.1, 0.3)  # somewhere else: a new controller must move the arm
        peer.commands = 0
        controller = start("controller", robot="lwr")
        assert peer.spin_until(lambda: np.abs(peer.states[-1][2] - held).max() > 1e-2, 60.0), (
            f"{len(peer.states)} states at the peer since the hold began"
            + peer.graph()
            + sim.output()
            + controller.output()
        )
    finally:
        controller.stop()
        sim.stop()
