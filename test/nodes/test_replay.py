"""Replay: the schedule (no ROS), the node in-process on a stepped /clock, and the executable.

A bag written with :func:`write_bag` holds a PoseStamped stream at known log times; the replay
must publish every message, in order, each not before its scheduled clock time
``start + (t_i - t_0)``, and exit by itself after the last one. The clock is a /clock that
the test publishes in steps, so nothing depends on wall-clock speed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import procs
import pytest

from reldist_ros.bag.reader import (
    BagError,
    Playback,
    RawMessage,
    default_replay_topics,
    is_live_topic,
    load_playback,
)
from reldist_ros.bag.writer import message_class, write_bag

T0_NS = 50_000_000_000  # [ns] log time of the first message in the bag
DT_NS = 100_000_000  # [ns] spacing of the target stream
N_TARGETS = 12
CLOCK_START_NS = 1_000_000_000  # [ns] first /clock the test publishes
CLOCK_STEP_NS = 30_000_000  # [ns] /clock step (does not divide DT_NS: due times fall inside steps)


# --- helpers -------------------------------------------------------------------------------


def mc(msgtype: str) -> Any:
    return message_class(msgtype)


def stamp(ns: int) -> Any:
    return mc("builtin_interfaces/msg/Time")(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def pose(i: int) -> Any:
    return mc("geometry_msgs/msg/PoseStamped")(
        header=mc("std_msgs/msg/Header")(stamp=stamp(i), frame_id="world"),
        pose=mc("geometry_msgs/msg/Pose")(
            position=mc("geometry_msgs/msg/Point")(x=float(i), y=0.5, z=0.25),
            orientation=mc("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


@pytest.fixture
def target_bag(tmp_path: Path) -> Path:
    """A recording: a target stream, plus topics a replay must leave alone by default."""
    messages: list[tuple[str, Any, int]] = []
    for i in range(N_TARGETS):
        t_ns = T0_NS + i * DT_NS
        messages.append(("target", pose(i), t_ns))  # relative: follows the replay's namespace
        messages.append(("/clock", mc("rosgraph_msgs/msg/Clock")(clock=stamp(t_ns)), t_ns))
        messages.append(("sim/clearance", mc("std_msgs/msg/Float64")(data=0.1), t_ns))
    write_bag(tmp_path / "input", messages)
    return tmp_path / "input"


def scheduled_ns(i: int, start_ns: int) -> int:
    """Clock time [ns] at which target ``i`` is due when the replay starts at ``start_ns``."""
    return start_ns + i * DT_NS


def wait_until(condition: Callable[[], bool], timeout: float, what: str, spin: Callable[[], None]) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        spin()


class ClockDriver:
    """A test node that publishes /clock in steps and records what arrives on a target topic."""

    def __init__(self, context: Any, target_topic: str) -> None:
        import rclpy
        from geometry_msgs.msg import PoseStamped
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock

        self._clock_type = Clock
        self.node = rclpy.create_node("clock_driver", context=context)
        self.clock_pub = self.node.create_publisher(Clock, "/clock", 10)
        self.now_ns = 0  # [ns] the last /clock published
        self.received: list[tuple[int, int]] = []  # (position.x as index, /clock when received)
        self.node.create_subscription(PoseStamped, target_topic, self._on_target, 100)
        self.target_topic = target_topic
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _on_target(self, msg: Any) -> None:
        self.received.append((round(msg.pose.position.x), self.now_ns))

    def spin(self, duration: float = 0.01) -> None:
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.002)

    def publish_clock(self, ns: int) -> None:
        from builtin_interfaces.msg import Time

        self.now_ns = ns
        self.clock_pub.publish(
            self._clock_type(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000))
        )

    def step_until(self, done: Callable[[], bool], limit_ns: int) -> None:
        ns = CLOCK_START_NS
        while not done():
            assert ns < limit_ns, f"replay not done by clock {ns} ns; received {self.received}"
            self.publish_clock(ns)
            self.spin(0.02)
            ns += CLOCK_STEP_NS

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


def check_received(received: list[tuple[int, int]]) -> None:
    """Every target once, in order, none before its clock time (start: the first /clock).

    A repeat of the latest target is allowed: the replay re-publishes its latest inputs when
    the clock stands still for REPUBLISH_NS (here: when this test's process is held up that
    long on a loaded machine, between two of its clock steps).
    """
    indices = [i for n, (i, _) in enumerate(received) if n == 0 or i != received[n - 1][0]]
    assert indices == list(range(N_TARGETS)), received
    for i, clock_ns in received:
        assert clock_ns >= scheduled_ns(i, CLOCK_START_NS), (i, clock_ns)


# --- the schedule, no ROS ------------------------------------------------------------------


def test_default_topics_leave_out_what_the_live_system_publishes() -> None:
    topics = [
        "/clock",
        "target",
        "/cell/target",
        "/cell/target_2",
        "obstacles",
        "joint_states",
        "/cell/joint_commands",
        "reldist/status",
        "/cell/reldist/markers",
        "/cell/sim/clearance",
        "/cell/clock",
    ]
    assert default_replay_topics(topics) == sorted(
        ["target", "/cell/target", "/cell/target_2", "obstacles", "/cell/clock"]
    )
    assert is_live_topic("/clock") and not is_live_topic("/cell/clock")


def raw(t_ns: int, topic: str = "target") -> RawMessage:
    return RawMessage(topic, "std_msgs/msg/Float64", t_ns, b"")


def test_playback_is_never_early_and_complete() -> None:
    times = [T0_NS + d for d in (0, 0, 10, 250, 251, 1000)]
    playback = Playback([raw(t) for t in reversed(times)])  # any order in: sorted by log time
    start = 7_000
    out: list[tuple[RawMessage, int]] = []
    for now in range(start, start + 1200, 37):
        for m in playback.due(now):
            assert start + (m.t_ns - T0_NS) <= now  # never early
            assert now - 37 < start + (m.t_ns - T0_NS) or m.t_ns == T0_NS  # late by < one step
            out.append((m, now))
    assert [m.t_ns for m, _ in out] == times
    assert playback.done


def test_playback_loops_and_follows_a_clock_reset() -> None:
    playback = Playback([raw(T0_NS), raw(T0_NS + 100)], loop=True)
    assert playback.period_ns == 200  # duration 100 + mean spacing 100
    got = [m.t_ns - T0_NS for now in range(0, 650, 50) for m in playback.due(now)]
    assert got == [0, 100, 0, 100, 0, 100, 0]  # passes start at 0, 200, 400, 600
    assert not playback.done

    reset = Playback([raw(T0_NS), raw(T0_NS + 100), raw(T0_NS + 200)])
    assert [m.t_ns for m in reset.due(5_000)] == [T0_NS]
    assert reset.due(5_050) == []
    assert reset.due(10) == []  # the clock jumped back by 5_040: the schedule moves with it
    assert [m.t_ns for m in reset.due(60)] == [T0_NS + 100]
    assert [m.t_ns for m in reset.due(160)] == [T0_NS + 200]
    assert reset.done


def test_playback_with_a_lead_hands_messages_out_that_much_early() -> None:
    playback = Playback([raw(T0_NS + d) for d in (0, 100, 200, 300)])
    lead = 150
    got = [
        (at, m.t_ns - T0_NS, now) for now in range(1000, 1400, 25) for at, m in playback.due_timed(now, lead)
    ]
    # Anchored at the first clock reading (1000), not at 1000 + lead; each out `lead` early.
    assert [(at, d) for at, d, _ in got] == [(1000, 0), (1100, 100), (1200, 200), (1300, 300)]
    for at, _, now in got:
        assert at - lead <= now < max(at - lead, 1000) + 25
    assert playback.done


def test_load_playback_selects_input_topics(target_bag: Path) -> None:
    playback = load_playback(target_bag)
    assert {m.topic for m in playback.messages} == {"target"}
    assert len(playback.messages) == N_TARGETS
    with pytest.raises(BagError, match="not in bag"):
        load_playback(target_bag, ["missing"])
    write_bag(target_bag.parent / "live_only", [("/clock", mc("rosgraph_msgs/msg/Clock")(clock=stamp(0)), 0)])
    with pytest.raises(BagError, match="no input topics"):
        load_playback(target_bag.parent / "live_only")


# --- the node ------------------------------------------------------------------------------


@pytest.mark.timeout(30)
def test_replay_node_follows_a_stepped_clock(ctx: Any, target_bag: Path) -> None:
    from rclpy.parameter import Parameter

    from reldist_ros.nodes.replay_node import ReplayNode

    replay = ReplayNode(
        context=ctx, namespace="/cell", parameter_overrides=[Parameter("bag", value=str(target_bag))]
    )
    driver = ClockDriver(ctx, "/cell/target")
    driver.executor.add_node(replay)
    try:
        assert replay.use_sim_time  # the replay default
        assert sorted(replay.topic_publishers) == ["target"]
        publisher = replay.topic_publishers["target"]
        wait_until(lambda: publisher.get_subscription_count() > 0, 15, "target matched", driver.spin)
        # The replay's TimeSource subscribes /clock.
        wait_until(lambda: driver.clock_pub.get_subscription_count() > 0, 15, "/clock matched", driver.spin)
        driver.spin(0.1)
        assert replay.published == 0  # no /clock yet: nothing is due
        driver.step_until(lambda: replay.done and len(driver.received) >= N_TARGETS, limit_ns=10_000_000_000)
        driver.spin(0.2)
        assert replay.published == N_TARGETS
        check_received(driver.received)
    finally:
        driver.executor.remove_node(replay)
        replay.destroy_node()
        driver.close()


@pytest.mark.timeout(40)
def test_replay_node_with_a_lead_publishes_early_repeats_while_still_and_ends_on_time(
    ctx: Any, target_bag: Path
) -> None:
    from rclpy.parameter import Parameter

    from reldist_ros.nodes.replay_node import ReplayNode

    lead_ns = 250_000_000  # 2.5 target periods
    replay = ReplayNode(
        context=ctx,
        namespace="/lead",
        parameter_overrides=[
            Parameter("bag", value=str(target_bag)),
            Parameter("lead", value=lead_ns * 1e-9),
        ],
    )
    driver = ClockDriver(ctx, "/lead/target")
    driver.executor.add_node(replay)
    try:
        publisher = replay.topic_publishers["target"]
        wait_until(lambda: publisher.get_subscription_count() > 0, 15, "target matched", driver.spin)
        wait_until(lambda: driver.clock_pub.get_subscription_count() > 0, 15, "/clock matched", driver.spin)
        driver.publish_clock(CLOCK_START_NS)
        wait_until(lambda: len(driver.received) >= 3, 10, "the first targets", driver.spin)
        driver.spin(0.5)  # the clock stands still > 0.2 s: the early ones are said again
        standing = [i for i, _ in driver.received]
        assert set(standing) == {0, 1, 2} and len(standing) > 3, standing
        driver.received.clear()
        last_due = scheduled_ns(N_TARGETS - 1, CLOCK_START_NS)
        driver.step_until(lambda: replay.done, limit_ns=10_000_000_000)
        driver.spin(0.2)
        assert driver.now_ns >= last_due  # it ends when the clock reaches the last message
        firsts = {}
        for i, clock_ns in driver.received:
            firsts.setdefault(i, clock_ns)
        assert sorted(firsts) == list(range(3, N_TARGETS))
        for i, clock_ns in firsts.items():
            due = scheduled_ns(i, CLOCK_START_NS)
            # Never more than the lead early; and early: its clock time has not come yet (how
            # late within the lead depends on when this process's executor got to the clock).
            assert due - lead_ns <= clock_ns < due, (i, clock_ns)
    finally:
        driver.executor.remove_node(replay)
        replay.destroy_node()
        driver.close()


@pytest.mark.slow
@pytest.mark.timeout(30)
def test_replay_function_on_system_time(ctx: Any, target_bag: Path) -> None:
    from reldist_ros.nodes.replay_node import replay

    assert replay(target_bag, use_sim_time=False, rate=200.0, context=ctx) == N_TARGETS


@pytest.mark.slow
@pytest.mark.timeout(40)
def test_replay_executable_drives_like_a_live_publisher_and_exits(ctx: Any, target_bag: Path) -> None:
    driver = ClockDriver(ctx, "/cell/target")
    try:
        with procs.running("replay", "-r", "__ns:=/cell", params={"bag": str(target_bag)}) as proc:

            def matched() -> bool:
                assert proc.returncode is None, proc.output()
                return (
                    driver.node.count_publishers("/cell/target") > 0
                    and driver.clock_pub.get_subscription_count() > 0
                )

            wait_until(matched, 20, "the replay process to connect", driver.spin)
            # Discovery is symmetric but not simultaneous: give the replay's side time to match.
            driver.spin(0.5)
            driver.step_until(lambda: proc.returncode is not None, limit_ns=20_000_000_000)
            assert proc.wait(timeout=10.0) == 0, proc.output()
            output = proc.output()
        driver.spin(0.2)
        assert f"replayed {N_TARGETS} messages" in output, output
        check_received(driver.received)
    finally:
        driver.close()


@pytest.mark.slow
@pytest.mark.timeout(30)
def test_replay_executable_reports_bad_input(domain: int, tmp_path: Path) -> None:
    with procs.running("replay", params={"bag": str(tmp_path / "nothing")}) as proc:
        assert proc.wait(timeout=20.0) == 2
        output = proc.output()
    assert "no bag at" in output and "Traceback" not in output, output

    (tmp_path / "not_a_bag").mkdir()
    (tmp_path / "not_a_bag" / "not_a_bag.mcap").write_bytes(b"\x89MCAP0\r\n")
    with procs.running("replay", params={"bag": str(tmp_path / "not_a_bag")}) as proc:
        assert proc.wait(timeout=20.0) == 2
        output = proc.output()
    assert "recover" in output and "Traceback" not in output, output

    with procs.running("replay", params={"bag": ""}) as proc:
        assert proc.wait(timeout=20.0) == 2
        output = proc.output()
    assert "parameter 'bag' is required" in output and "Traceback" not in output, output


# --- finding a bag by name -----------------------------------------------------------------


def shipped_dir() -> Path:
    from reldist_ros.nodes.replay_node import shipped_bags_dir

    folder = shipped_bags_dir()
    assert folder is not None and folder.is_dir(), "reldist_ros is not installed: run scripts/setup.sh"
    return folder


def test_a_shipped_bag_is_found_by_name_from_any_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from reldist_ros.nodes.replay_node import resolve_bag, shipped_bags

    folder = shipped_dir()
    monkeypatch.chdir(tmp_path)  # no bags/ here
    names = shipped_bags()
    assert "lwr_s4_unexpected" in names, names
    for name in names:
        assert resolve_bag(name) == folder / name
        assert resolve_bag(f"bags/{name}") == folder / name
    # A path that exists wins over a shipped bag of the same name.
    write_bag(tmp_path / "bags" / "lwr_s4_unexpected", [("target", pose(0), T0_NS)])
    assert resolve_bag("bags/lwr_s4_unexpected") == Path("bags/lwr_s4_unexpected")
    assert (
        resolve_bag(str(tmp_path / "bags" / "lwr_s4_unexpected")) == tmp_path / "bags" / "lwr_s4_unexpected"
    )


def test_an_unknown_bag_is_one_line_listing_the_shipped_ones(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from reldist_ros.nodes.replay_node import resolve_bag, shipped_bags

    monkeypatch.chdir(tmp_path)
    for name in ("lwr_s9_nothing", "bags/lwr_s9_nothing", str(tmp_path / "lwr_s4_unexpected")):
        with pytest.raises(BagError) as err:
            resolve_bag(name)
        text = str(err.value)
        assert "\n" not in text and repr(name) in text, text
        assert text.endswith("shipped bags: " + ", ".join(shipped_bags())), text
    # A bag folder that is missing its metadata is not taken for a shipped bag either.
    (tmp_path / "bags").mkdir()
    with pytest.raises(BagError, match="shipped bags: none"):
        resolve_bag("x", shipped=tmp_path / "bags")


@pytest.mark.timeout(40)
def test_replay_executable_finds_a_shipped_bag_from_another_directory(domain: int, tmp_path: Path) -> None:
    """``-p bag:=bags/lwr_s1_static`` from a folder without bags/: it replays, SIGINT ends it with 0."""
    folder = shipped_dir()
    command, env = procs.node_command("replay", params={"bag": "bags/lwr_s1_static", "use_sim_time": False})
    proc = procs.Launched(command, env=env, cwd=tmp_path)
    try:
        proc.wait_for("replaying", timeout=30.0)
        assert str(folder / "lwr_s1_static") in proc.output(), proc.output()
        code = proc.stop(timeout=10.0)
        output = proc.output()
    finally:
        proc.stop()
        proc.close()
    assert code == 0 and "Traceback" not in output, output
