"""The ``replay`` node: publish the input topics of a bag on the node clock, raw CDR bytes.

Parameters:
    ``bag`` (string, required): the bag folder; a name that is not an existing path is looked
        up among the bags the package installs (``lwr_s4_unexpected`` or
        ``bags/lwr_s4_unexpected`` both find ``share/reldist_ros/bags/lwr_s4_unexpected``), see
        :func:`resolve_bag`.
    ``topics`` (string array): topics to publish, as stored in the bag; default (empty): every
        topic except ``/clock``, ``joint_states``, ``joint_commands``, ``reldist/*`` and
        ``sim/*`` (what the live system makes itself). Relative names in the bag (as in the
        shipped input bags) resolve against the node namespace, absolute ones stay as they are.
    ``use_sim_time`` (bool, standard, default **true** here): with it the replay follows the
        simulator's ``/clock`` exactly and drives the system like the live publisher would.
    ``rate`` (double, default 100 Hz): rate of the steady-clock timer that checks what is due.
    ``loop`` (bool, default false): start over after the last message.
    ``time_origin`` (``first_message`` default, as ``ros2 bag play``; ``zero``: a bag recorded on
    sim time from 0 stays on its own time line, so its header stamps match the replay clock).
    ``lead`` (double, default 0 s): publish each message this long before it is due. With
    ``time_origin: zero`` in lock-step sim time this makes a replay deterministic: the
    controller and the sim hold an input until the state of its header stamp
    (:class:`~reldist_ros.nodes.inputs.StampedInbox`, at most 2 s ahead), so it takes effect
    at exactly its instant provided it arrived before, which a lead of a few hundred
    control periods ensures whatever the scheduling. Each publisher's queue is made deep
    enough for the burst of the first ``lead`` seconds.

Message ``i`` is published as soon as the node clock reaches ``start + (t_i - t_0) - lead``,
where ``t`` is the log time stored in the bag and ``start`` the first clock reading (with sim
time: the first one after a ``/clock`` message has arrived, which may be 0: a lock-step
simulator stands at 0 until the controller answers, and the controller waits for these
messages). Without a lead, messages are never early; they are late by at most one check period
(1 / ``rate``) of the steady clock. Publishers have the bag's message type and the reliability
and durability the recorded publishers offered (default: reliable, volatile); the CDR bytes are
published unchanged (``Publisher.publish(bytes)``). Playback starts once every topic has a
subscriber (or after 5 s), and while the clock stands still (a lock-step simulator waiting for
the controller's first answer) the latest due message of each topic, and every message sent
ahead of its time, is published again every 0.2 s of wall time, as the live scenario node
does, so that a late-matched subscriber gets them. The run ends when the clock reaches the
last message's time (with a lead, that is after the last message went out).

Without ``loop`` the node waits (up to 1 s) until the last messages are acknowledged, then
exits by itself with code 0. :func:`replay` does the same in-process, for tests and tools.
"""

from __future__ import annotations

import sys
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rclpy.clock import Clock, ClockType
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException, ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from rosbags.interfaces import Qos, QosDurability, QosReliability
from rosgraph_msgs.msg import Clock as ClockMsg

from reldist_ros.bag.reader import Playback, bag_qos, load_playback
from reldist_ros.bag.writer import BagError
from reldist_ros.core.exceptions import ReldistError
from reldist_ros.core.params import REPLAY
from reldist_ros.nodes.common import descriptor, run_node
from reldist_ros.nodes.executor import make_executor
from reldist_ros.nodes.inputs import HOLD_MAX_AHEAD_NS
from reldist_ros.nodes.record_node import import_message_class

DEFAULT_RATE = 100.0  # [Hz] check timer
MIN_DEPTH = 10  # [messages] keep-last depth of the replay publishers
ACK_TIMEOUT = 1.0  # [s] wait for reliable subscribers to acknowledge the last messages
REPUBLISH_NS = 200_000_000  # [ns steady] re-publish the latest inputs while the clock stands still
MAX_LEAD = HOLD_MAX_AHEAD_NS * 1e-9  # [s] the subscribers' StampedInbox holds no further ahead
SUBSCRIBER_WAIT_NS = 5_000_000_000  # [ns steady] wait this long at most for every topic's subscriber


def shipped_bags_dir() -> Path | None:
    """``share/reldist_ros/bags`` of the installed package, None if it is not installed."""
    try:
        return Path(get_package_share_directory("reldist_ros")) / "bags"
    except (PackageNotFoundError, ValueError, OSError):
        return None


def shipped_bags(folder: Path | None = None) -> list[str]:
    """Names of the bags in ``folder`` (default: :func:`shipped_bags_dir`)."""
    folder = shipped_bags_dir() if folder is None else folder
    if folder is None or not folder.is_dir():
        return []
    return sorted(p.name for p in folder.iterdir() if (p / "metadata.yaml").is_file())


def resolve_bag(name: str, shipped: Path | None = None) -> Path:
    """The bag folder ``name`` means: the path itself if it exists, else a shipped bag.

    A relative ``name`` that does not exist from the working directory is looked up in the
    installed ``share/reldist_ros/`` (``bags/lwr_s2_moving``) and in its ``bags/``
    (``lwr_s2_moving``); ``shipped`` replaces that ``bags/`` folder (tests).

    Raises:
        BagError: No such bag; the message lists the shipped bags.
    """
    path = Path(name).expanduser()
    if path.exists():
        return path
    folder = shipped_bags_dir() if shipped is None else shipped
    if folder is not None and not path.is_absolute():
        for candidate in (folder.parent / path, folder / path):
            if (candidate / "metadata.yaml").is_file():
                return candidate
    where = f"{folder}" if folder is not None else "(reldist_ros is not installed)"
    raise BagError(
        f"no bag at {name!r}: not a path from {Path.cwd()}, nor a bag shipped in {where}; "
        f"shipped bags: {', '.join(shipped_bags(folder)) or 'none'}"
    )


def to_rclpy_qos(offered: Sequence[Qos], min_depth: int = MIN_DEPTH) -> QoSProfile:
    """A publisher QoS like the recorded publishers' (first profile; default reliable, volatile)."""
    reliability = ReliabilityPolicy.RELIABLE
    durability = DurabilityPolicy.VOLATILE
    depth = min_depth
    if offered:
        first = offered[0]
        if first.reliability == QosReliability.BEST_EFFORT:
            reliability = ReliabilityPolicy.BEST_EFFORT
        if first.durability == QosDurability.TRANSIENT_LOCAL:
            durability = DurabilityPolicy.TRANSIENT_LOCAL
        depth = max(min_depth, int(first.depth))
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability
    )


class ReplayNode(Node):
    """Replay a bag; see the module docstring.

    Raises:
        BagError: The bag cannot be read, a topic is not in it, or a type is unknown.
        ReldistError: A parameter is invalid.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("replay", **kwargs)
        if "use_sim_time" not in getattr(self, "_parameter_overrides", {}):
            # The standard parameter defaults to false; a replay follows /clock by default.
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        try:
            self.declare_parameter("bag", "", descriptor(REPLAY["bag"]))
            self.declare_parameter("topics", Parameter.Type.STRING_ARRAY, descriptor(REPLAY["topics"]))
            self.declare_parameter("rate", DEFAULT_RATE, descriptor(REPLAY["rate"]))
            self.declare_parameter("loop", False, descriptor(REPLAY["loop"]))
            self.declare_parameter("time_origin", "first_message", descriptor(REPLAY["time_origin"]))
            self.declare_parameter("lead", 0.0, descriptor(REPLAY["lead"]))
        except ParameterException as err:
            raise ReldistError(f"invalid parameter: {err}") from None

        bag = str(self.get_parameter("bag").value or "")
        if not bag:
            raise ReldistError("parameter 'bag' is required: the path of a rosbag2 bag folder")
        try:
            topics = list(self.get_parameter("topics").value or [])
        except ParameterUninitializedException:
            topics = []  # default: the input topics of the bag
        rate = float(self.get_parameter("rate").value)
        if not rate > 0.0:
            raise ReldistError(f"parameter 'rate' must be > 0 [Hz], got {rate!r}")
        self.loop = bool(self.get_parameter("loop").value)
        lead = float(self.get_parameter("lead").value)
        if not 0.0 <= lead <= MAX_LEAD:
            raise ReldistError(f"parameter 'lead' must be in [0, {MAX_LEAD:g}] s, got {lead!r}")
        self.lead_ns = round(lead * 1e9)
        self.use_sim_time = bool(self.get_parameter("use_sim_time").value)

        self.bag_path = resolve_bag(bag)
        origin = str(self.get_parameter("time_origin").value)
        if origin not in ("first_message", "zero"):
            raise ReldistError(f"parameter 'time_origin' must be 'first_message' or 'zero', got {origin!r}")
        self.playback: Playback = load_playback(
            self.bag_path, topics or None, loop=self.loop, t0_ns=0 if origin == "zero" else None
        )
        offered = bag_qos(self.bag_path)
        self._publishers_by_topic: dict[str, Any] = {}
        burst: dict[str, int] = {}  # topic -> messages published at once at the start (lead)
        for m in self.playback.messages:
            if m.t_ns - self.playback.t0 <= 2 * self.lead_ns:
                burst[m.topic] = burst.get(m.topic, 0) + 1
        for topic, msgtype in sorted({(m.topic, m.msgtype) for m in self.playback.messages}):
            self._publishers_by_topic[topic] = self.create_publisher(
                import_message_class(msgtype),
                topic,
                to_rclpy_qos(offered.get(topic, []), min_depth=MIN_DEPTH + burst.get(topic, 0)),
            )
        self._clock_seen = not self.use_sim_time
        self._clock_ns = 0  # [ns] time of the last /clock message (sim time)
        if self.use_sim_time:
            self.create_subscription(ClockMsg, "/clock", self._on_clock, QoSProfile(depth=1))
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._latest: dict[str, bytes] = {}  # topic -> last message published and due
        self._early: deque[tuple[int, str, bytes]] = deque()  # (due, topic, data) sent ahead
        self._last_now_ns: int | None = None
        self._last_publish_wall = 0
        self._wait_start: int | None = None
        self._waited = False
        self.published = 0  # messages published so far
        self.done = not self.playback.messages  # True once the last message is out
        self._timer = self.create_timer(1.0 / rate, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"replaying {len(self.playback.messages)} messages on "
            f"{sorted(self._publishers_by_topic)} from {self.bag_path} "
            f"({'sim' if self.use_sim_time else 'system'} time{', loop' if self.loop else ''})"
        )

    @property
    def topic_publishers(self) -> dict[str, Any]:
        """Bag topic -> publisher (for tests: wait until subscribers are matched)."""
        return dict(self._publishers_by_topic)

    def _on_clock(self, msg: ClockMsg) -> None:
        self._clock_seen = True
        # Publish what is due at each step of a simulator's clock, not only at the wall rate
        # of the timer: a lock-step simulator may run several times faster than real time.
        # The message's time, not the node clock: rclpy's TimeSource updates that from its own
        # /clock subscription, which an EventsExecutor may run after this one.
        self._clock_ns = Time.from_msg(msg.clock).nanoseconds
        self.tick(self._clock_ns)

    def tick(self, now_ns: int | None = None) -> None:
        """Publish every message that is due at ``now_ns`` [ns] (default: the node clock's now)."""
        if self.done:
            return
        if not self._clock_seen:
            return  # no /clock received yet
        if not self._subscribers_ready():
            return
        if now_ns is None:
            # In sim time the last /clock message's time, never the node clock: that one may
            # still lag behind a /clock already handled, and a clock seen going back shifts
            # the playback (due_timed keeps the relative timing) so that messages went out
            # one clock step early.
            now_ns = self._clock_ns if self.use_sim_time else self.get_clock().now().nanoseconds
        wall = self._steady.now().nanoseconds
        for due_ns, msg in self.playback.due_timed(now_ns, self.lead_ns):
            self._publishers_by_topic[msg.topic].publish(msg.data)
            self._early.append((due_ns, msg.topic, msg.data))
            self.published += 1
            self._last_publish_wall = wall
        while self._early and self._early[0][0] <= now_ns:
            _, topic, data = self._early.popleft()
            self._latest[topic] = data
        if now_ns != self._last_now_ns:
            self._last_now_ns = now_ns
            self._last_publish_wall = wall
        elif wall - self._last_publish_wall > REPUBLISH_NS and self._latest:
            # The clock stands still (a lock-step simulator waiting for the controller): say
            # the latest input due again, as the live publisher does, and what went out ahead
            # of time, in case a subscriber joined since (its inbox skips exact repeats).
            for topic, data in self._latest.items():
                self._publishers_by_topic[topic].publish(data)
            for _, topic, data in self._early:
                self._publishers_by_topic[topic].publish(data)
            self._last_publish_wall = wall
        if self.playback.done and now_ns >= self.playback.due_time(len(self.playback.messages) - 1):
            # With a lead, the last messages went out early: stay (and say the latest inputs
            # again if the clock stalls) until the clock reaches them, as without a lead.
            self.done = True
            self._timer.cancel()
            for publisher in self._publishers_by_topic.values():
                publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT))
            self.get_logger().info(f"replayed {self.published} messages from {self.bag_path}")

    def _subscribers_ready(self) -> bool:
        """Every topic has a subscriber, or SUBSCRIBER_WAIT_NS of steady time has passed."""
        if self._waited:
            return True
        now = self._steady.now().nanoseconds
        if self._wait_start is None:
            self._wait_start = now
        ready = all(p.get_subscription_count() > 0 for p in self._publishers_by_topic.values())
        if ready or now - self._wait_start > SUBSCRIBER_WAIT_NS:
            self._waited = True
        return self._waited


def replay(
    bag: str | Path,
    *,
    topics: Sequence[str] | None = None,
    loop: bool = False,
    rate: float = DEFAULT_RATE,
    use_sim_time: bool = True,
    lead: float = 0.0,
    namespace: str = "",
    context: Context | None = None,
    timeout_sec: float | None = None,
) -> int:
    """Replay a bag in this process until its last message is out; returns the count published.

    The rclpy ``context`` must be initialised (default: the global one, ``rclpy.init()``).
    With ``loop`` it runs until the context shuts down or ``timeout_sec`` [s, steady] passes.

    Raises:
        BagError: The bag cannot be read.
        ReldistError: A parameter is invalid.
    """
    overrides = [
        Parameter("bag", Parameter.Type.STRING, str(bag)),
        Parameter("loop", Parameter.Type.BOOL, loop),
        Parameter("rate", Parameter.Type.DOUBLE, float(rate)),
        Parameter("use_sim_time", Parameter.Type.BOOL, use_sim_time),
        Parameter("lead", Parameter.Type.DOUBLE, float(lead)),
    ]
    if topics:
        overrides.append(Parameter("topics", Parameter.Type.STRING_ARRAY, list(topics)))
    node = ReplayNode(context=context, namespace=namespace, parameter_overrides=overrides)
    executor = make_executor(context=context)
    executor.add_node(node)
    steady = Clock(clock_type=ClockType.STEADY_TIME)
    deadline = None if timeout_sec is None else steady.now() + Duration(seconds=timeout_sec)
    try:
        while not node.done and executor.context.ok():
            if deadline is not None and steady.now() >= deadline:
                break
            executor.spin_once(timeout_sec=0.1)
        return node.published
    finally:
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``replay`` executable; returns the exit code (2: bad bag or parameter, one line)."""
    return run_node(ReplayNode, args, done=lambda node: node.done)


if __name__ == "__main__":
    sys.exit(main())
