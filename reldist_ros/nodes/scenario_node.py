"""The scenario node: publishes a scenario's targets and obstacles on sim time.

Parameters: ``scenario`` (see :mod:`reldist_ros.scenarios`: a paper experiment, or
``<robot>_reach`` / ``_push`` / ``_unexpected`` for any robot), ``robot`` (empty: the
scenario's own; a scenario that does not fit it is refused, exit code 2), ``seed``, ``rate`` [Hz] of the
target publications on the node clock (100), ``obstacle_rate`` [Hz] of the obstacle ones (50),
``world_frame``. Every message is stamped with the scenario instant it describes. Run it with
``use_sim_time:=true`` next to the lock-step simulator: scenario time t is the node clock minus
its first reading, the scene is published whenever the clock passes a multiple of 1/rate, and
also every 0.2 s of wall time while the clock stands still (so that the controller gets its
first target while the lock-step simulator waits for the first command). At the end
(t >= duration) it deletes its obstacles and exits with code 0.

Topics: one PoseStamped per target of the robot file (``target``), ``obstacles``
(MarkerArray: ADD for the spheres present, then for the shapes (a scene's cylinders and boxes:
the segments of lwr_person's tracked person, Marker CYLINDER with pose and scale, as a
motion-capture bridge publishes them), DELETE for the ones that left). A set of obstacles
that stands still is not repeated at ``obstacle_rate``: it goes out when it changes, once more
(the first message at rest: its velocity is zero), then once per second (``STATIC_REFRESH``) of scenario
time for late joiners, and always with the wall-time republication while the clock stands still
(:func:`reldist_ros.scenarios.obstacles_due`; lwr_s6_trap's 25 fixed spheres at 50 Hz made a 5 MB bag).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Hashable
from typing import Any, cast

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from reldist_ros.core.config import load_robot
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.params import SCENARIO
from reldist_ros.nodes.common import descriptor, run_node
from reldist_ros.scenarios import Scene, describe_names, load_scenario, obstacles_due, robot_of

REPUBLISH_PERIOD = 0.2  # [s wall] while the sim clock stands still
OBSTACLE_COLOUR = ColorRGBA(r=0.9, g=0.5, b=0.2, a=0.8)
SHAPE_TYPES = {"cylinder": Marker.CYLINDER, "box": Marker.CUBE}


class ScenarioNode(Node):
    """Streams one scenario's scene on its topics until the scenario ends."""

    def __init__(self, **kwargs: Any) -> None:
        """Declare the parameters and start streaming."""
        super().__init__("reldist_scenario", **kwargs)
        try:
            p = {n: self.declare_parameter(n, s.default, descriptor(s)).value for n, s in SCENARIO.items()}
        except ParameterException as exc:
            raise ConfigError(f"invalid parameter: {exc}") from None
        name, seed, rate = str(p["scenario"]), int(p["seed"]), float(p["rate"])
        self.obstacle_period = 1.0 / float(p["obstacle_rate"])
        self.world_frame = str(p["world_frame"])
        if not 0 < rate <= 1000:
            raise ConfigError(f"rate={rate} must be in (0, 1000] Hz")
        if not 0 < self.obstacle_period < 1e3:
            raise ConfigError("obstacle_rate must be > 0 Hz")
        robot = str(p["robot"]) or robot_of(name)
        if robot is None:
            raise ConfigError(f"unknown scenario {name!r}; scenarios are {describe_names()}")
        self.spec = load_robot(robot)
        self.scenario = load_scenario(name, seed, self.spec)  # refuses a scenario of another robot
        qos = QoSProfile(depth=10)
        self._target_pubs = {
            t.name: self.create_publisher(PoseStamped, t.topic, qos) for t in self.spec.targets
        }
        self._obstacle_pub = self.create_publisher(MarkerArray, "obstacles", qos)
        self._present: set[Hashable] = set()
        self._t0: int | None = None  # node-clock ns of scenario time 0
        self._last_ns: int | None = None
        self._last_wall = 0.0
        self._next_obstacles = 0.0  # [s] scenario time of the next obstacle message
        self._tick_obstacles: dict[Hashable, object] | None = None  # the set at the last obstacle tick
        self._changed_before = False  # did it change at the last obstacle tick?
        self._sent_obstacles_t = -math.inf  # [s] scenario time of the last obstacle message
        self._wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / rate, self._on_tick)
        self.create_timer(REPUBLISH_PERIOD / 2, self._on_wall, clock=self._wall)
        self.get_logger().info(
            f"scenario {name} (seed {seed}): {self.scenario.description}; {self.scenario.duration:.1f} s"
        )

    def _on_tick(self) -> None:
        self._publish_now()

    def _on_wall(self) -> None:
        wall = self._wall.now().nanoseconds * 1e-9
        if wall - self._last_wall >= REPUBLISH_PERIOD:
            self._publish_now(force=True)

    def _publish_now(self, force: bool = False) -> None:
        now = self.get_clock().now().nanoseconds
        if self._t0 is None:
            self._t0 = now
        if now == self._last_ns and not force:
            return
        self._last_ns = now
        self._last_wall = self._wall.now().nanoseconds * 1e-9
        t = (now - self._t0) * 1e-9
        if t >= self.scenario.duration:
            self._finish()
            return
        tick = force or t >= self._next_obstacles
        if tick:
            self._next_obstacles = t + self.obstacle_period
        scene = self.scenario.scene(t)
        obstacles = False
        if tick:
            present = scene.obstacle_set()
            changed = present != self._tick_obstacles
            since = t - self._sent_obstacles_t
            obstacles = force or obstacles_due(present, self._tick_obstacles, self._changed_before, since)
            self._tick_obstacles, self._changed_before = present, changed
            if obstacles:
                self._sent_obstacles_t = t
        self._publish(scene, now, obstacles)

    def _publish(self, scene: Scene, now_ns: int, obstacles: bool) -> None:
        # The stamp is the instant the scene was computed for, so that a subscriber can
        # difference two targets into a velocity.
        stamp = Time(sec=now_ns // 1_000_000_000, nanosec=now_ns % 1_000_000_000)
        for name, (p, q) in scene.targets.items():
            msg = PoseStamped()
            msg.header.frame_id, msg.header.stamp = self.world_frame, stamp
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = q
            self._target_pubs[name].publish(msg)
        if not obstacles:
            return
        markers = MarkerArray()
        for key, (c, r) in scene.obstacles.items():
            m = self._marker(key, Marker.ADD, stamp)
            m.pose.position.x, m.pose.position.y, m.pose.position.z = c
            m.scale.x = m.scale.y = m.scale.z = 2.0 * r
            markers.markers.append(m)
        for key, shape in scene.shapes.items():
            m = self._marker(key, Marker.ADD, stamp, SHAPE_TYPES[shape.kind])
            m.pose.position.x, m.pose.position.y, m.pose.position.z = shape.centre
            o = m.pose.orientation
            o.x, o.y, o.z, o.w = shape.orientation
            m.scale.x, m.scale.y, m.scale.z = shape.size
            markers.markers.append(m)
        keys = set(scene.obstacles) | set(scene.shapes)
        for key in self._present - keys:
            markers.markers.append(self._marker(key, Marker.DELETE, stamp))
        self._present = keys
        if markers.markers:
            self._obstacle_pub.publish(markers)

    def _marker(self, key: Hashable, action: int, stamp: Any, kind: int = Marker.SPHERE) -> Marker:
        ns, i = cast(tuple[Any, Any], key)  # scenario obstacles are keyed (ns, id)
        m = Marker(ns=str(ns), id=int(i), type=kind, action=action, color=OBSTACLE_COLOUR)
        m.header.frame_id, m.header.stamp = self.world_frame, stamp
        m.pose.orientation.w = 1.0
        return m

    def _finish(self) -> None:
        if self._present:
            end = Marker(action=Marker.DELETEALL)
            end.header.frame_id = self.world_frame
            self._obstacle_pub.publish(MarkerArray(markers=[end]))
        self.get_logger().info(f"scenario {self.scenario.name} finished after {self.scenario.duration:.1f} s")
        self.context.try_shutdown()


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``scenario`` executable."""
    return run_node(ScenarioNode, args)


if __name__ == "__main__":
    sys.exit(main())
