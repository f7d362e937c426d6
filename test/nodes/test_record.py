"""Recording: the bag library round trip, flush and recovery, and the ``record`` executable.

The library tests write and read bags in a temporary folder, no ROS. The executable tests run
``record`` as a separate process (through ``procs``, as ``ros2 run`` would; ``python -m`` when
the package is not built) and publish from an in-process rclpy node: SIGINT and SIGTERM must
leave a complete bag, SIGKILL a bag that :func:`recover` makes readable with everything older
than ~1.5 s. Each test gets its own ROS_DOMAIN_ID and localhost-only discovery.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import procs
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from reldist_ros.bag.reader import BagError, bag_topics, read_messages, read_raw, recover
from reldist_ros.bag.writer import (
    BAG_VERSION,
    FLUSH_PERIOD,
    BagWriter,
    UnknownMessageTypeError,
    jazzy_typestore,
    make_qos,
    message_class,
    write_bag,
)

F64 = "std_msgs/msg/Float64"
JOINT_STATE = "sensor_msgs/msg/JointState"
CLOCK = "rosgraph_msgs/msg/Clock"
POSE = "geometry_msgs/msg/PoseStamped"


# --- helpers -------------------------------------------------------------------------------


def wait_until(condition: Callable[[], bool], timeout: float, what: str, proc: Any = None) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc is not None and proc.returncode is not None:
            raise AssertionError(
                f"process exited ({proc.returncode}) while waiting for {what}:\n{proc.output()}"
            )
        if time.monotonic() > deadline:
            extra = f":\n{proc.output()}" if proc is not None else ""
            raise AssertionError(f"timed out after {timeout} s waiting for {what}{extra}")
        time.sleep(0.05)


def flushed(bag: Path, scratch: Path) -> dict[str, list[tuple[int, Any]]]:
    """What a live recording has on disk: recover a copy; topic -> [(t_ns, msg)]."""
    copy = scratch / f"copy_{time.monotonic_ns()}"
    shutil.copytree(bag, copy)
    try:
        recover(copy, keep_original=False)
        out: dict[str, list[tuple[int, Any]]] = {}
        for m in read_messages(copy):
            out.setdefault(m.topic, []).append((m.t_ns, m.msg))
        return out
    finally:
        shutil.rmtree(copy, ignore_errors=True)


def read_independently(mcap_file: Path) -> list[tuple[str, str, Any]]:
    """(topic, schema name, message) of every message, decoded by mcap-ros2-support."""
    with mcap_file.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [
            (channel.topic, schema.name if schema else "", msg)
            for schema, channel, _, msg in reader.iter_decoded_messages(log_time_order=True)
        ]


def mc(msgtype: str) -> Any:
    return message_class(msgtype)


def rosbags_pose(i: int) -> Any:
    return mc(POSE)(
        header=mc("std_msgs/msg/Header")(
            stamp=mc("builtin_interfaces/msg/Time")(sec=i, nanosec=0), frame_id="w"
        ),
        pose=mc("geometry_msgs/msg/Pose")(
            position=mc("geometry_msgs/msg/Point")(x=float(i), y=0.0, z=0.0),
            orientation=mc("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )


# --- the library, no ROS -------------------------------------------------------------------


def test_write_bag_round_trip_with_jazzy_hashes(tmp_path: Path) -> None:
    store = jazzy_typestore()
    messages = []
    for i in range(5):
        t_ns = 1_000_000_000 + 100_000_000 * i
        messages.append(("target", rosbags_pose(i), t_ns))
        messages.append(("/cell/sim/clearance", mc(F64)(data=0.5 * i), t_ns + 1))
    counts = write_bag(tmp_path / "bag", messages, qos={"target": [make_qos(transient_local=True)]})
    assert counts == {"target": 5, "/cell/sim/clearance": 5}

    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    assert meta["version"] == BAG_VERSION
    assert meta["relative_file_paths"] == ["bag.mcap"]
    assert meta["message_count"] == 10
    by_name = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert by_name["target"]["topic_metadata"]["type"] == POSE
    assert by_name["target"]["topic_metadata"]["type_description_hash"] == store.hash_rihs01(POSE)
    assert by_name["/cell/sim/clearance"]["topic_metadata"]["type_description_hash"] == store.hash_rihs01(F64)
    assert by_name["target"]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"

    decoded = list(read_messages(tmp_path / "bag"))
    assert [m.t_ns for m in decoded] == sorted(m.t_ns for m in decoded)
    assert [m.msg.pose.position.x for m in decoded if m.topic == "target"] == [0.0, 1.0, 2.0, 3.0, 4.0]
    raw = list(read_raw(tmp_path / "bag", topics=["target"]))
    assert [r.data for r in raw] == [store.serialize_cdr(rosbags_pose(i), POSE) for i in range(5)]

    # The independent decoder of mcap-ros2-support reads the same file.
    independent = read_independently(tmp_path / "bag" / "bag.mcap")
    assert [msg.data for topic, _, msg in independent if topic == "/cell/sim/clearance"] == [
        0.0,
        0.5,
        1.0,
        1.5,
        2.0,
    ]
    assert {schema for _, schema, _ in independent} == {POSE, F64}
    with (tmp_path / "bag" / "bag.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert all("offered_qos_profiles" in c.metadata for c in summary.channels.values())


def test_writer_refuses_existing_folder_and_unknown_types(tmp_path: Path) -> None:
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "keep.txt").write_text("mine")
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "old")
    with pytest.raises(BagError, match="exists already"):
        write_bag(tmp_path / "old", [("x", mc(F64)(data=1.0), 0)])
    assert (tmp_path / "old" / "keep.txt").read_text() == "mine"

    with BagWriter(tmp_path / "new") as bag, pytest.raises(UnknownMessageTypeError, match="foo_msgs/msg/Bar"):
        bag.add_topic("/x", "foo_msgs/msg/Bar")
    with pytest.raises(BagError, match="not a rosbags message"):
        write_bag(tmp_path / "bad", [("x", 1.0, 0)])
    assert not (tmp_path / "bad").exists()  # no partial bag is left behind


def test_reader_errors_are_clear(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no bag at"):
        list(read_messages(tmp_path / "missing"))
    write_bag(tmp_path / "bag", [("x", mc(F64)(data=1.0), 5)])
    with pytest.raises(BagError, match=r"not in bag .* it has \['x'\]"):
        list(read_raw(tmp_path / "bag", topics=["y"]))
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: [a bag")
    with pytest.raises(BagError, match="cannot read bag"):
        bag_topics(tmp_path / "junk")


def test_flush_puts_every_message_on_disk_as_complete_chunks(tmp_path: Path) -> None:
    """What flush() wrote survives a crash: copy the file as it is (a kill), recover the copy."""
    store = jazzy_typestore()
    bag = BagWriter(tmp_path / "live").open()
    bag.add_topic("/x", F64, [make_qos()])
    for i in range(10):
        bag.write("/x", store.serialize_cdr(mc(F64)(data=float(i)), F64), 1000 + i)
    bag.flush()
    bag.add_topic("/late", JOINT_STATE, [make_qos()])  # a topic that appears mid-recording
    for i in range(10, 14):
        bag.write("/x", store.serialize_cdr(mc(F64)(data=float(i)), F64), 1000 + i)
    js = mc(JOINT_STATE)(
        header=mc("std_msgs/msg/Header")(
            stamp=mc("builtin_interfaces/msg/Time")(sec=0, nanosec=0), frame_id=""
        ),
        name=["j1"],
        position=np.array([0.25]),
        velocity=np.array([], dtype=np.float64),
        effort=np.array([], dtype=np.float64),
    )
    bag.write("/late", store.serialize_cdr(js, JOINT_STATE), 1014)
    bag.flush()
    bag.write("/x", store.serialize_cdr(mc(F64)(data=99.0), F64), 2000)  # not flushed
    shutil.copytree(tmp_path / "live", tmp_path / "killed")
    (tmp_path / "killed" / "live.mcap").rename(tmp_path / "killed" / "killed.mcap")
    bag.close()

    with pytest.raises(BagError, match="recover"):
        list(read_raw(tmp_path / "killed"))
    report = recover(tmp_path / "killed")
    assert report.recovered
    assert report.counts == {"/x": 14, "/late": 1}
    assert report.original is not None and report.original.exists()
    values = [m.msg.data for m in read_messages(tmp_path / "killed", topics=["/x"])]
    assert values == [float(i) for i in range(14)]
    (late,) = read_messages(tmp_path / "killed", topics=["/late"])
    assert list(late.msg.position) == [0.25]
    assert bag_topics(tmp_path / "killed") == {"/x": F64, "/late": JOINT_STATE}
    assert recover(tmp_path / "killed").recovered is False  # complete now: left alone
    # The closed live bag has all 16 messages, the unflushed one included.
    assert len(list(read_raw(tmp_path / "live"))) == 16


def test_recover_copes_with_a_cut_at_any_byte(tmp_path: Path) -> None:
    store = jazzy_typestore()
    with BagWriter(tmp_path / "src") as bag:
        bag.add_topic("/x", F64, [make_qos()])
        for i in range(30):
            bag.write("/x", store.serialize_cdr(mc(F64)(data=float(i)), F64), i)
            if i % 5 == 4:
                bag.flush()
    data = (tmp_path / "src" / "src.mcap").read_bytes()
    previous = 0
    cuts = sorted({*range(8, len(data), max(1, len(data) // 40)), *range(len(data) - 40, len(data))})
    for n, cut in enumerate(cuts):
        folder = tmp_path / f"cut{n}"
        folder.mkdir()
        (folder / f"cut{n}.mcap").write_bytes(data[:cut])
        report = recover(folder, keep_original=False)
        values = [m.msg.data for m in read_messages(folder)]
        assert values == [float(i) for i in range(len(values))]  # a prefix, in order
        assert len(values) >= previous  # a longer file never recovers fewer messages
        assert report.message_count == len(values)
        previous = len(values)
    assert previous == 30


# --- the record executable -----------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.timeout(40)
@pytest.mark.parametrize(("stop_signal", "sim_time"), [(signal.SIGINT, False), (signal.SIGTERM, True)])
def test_record_executable_stops_cleanly(
    ctx: Any, tmp_path: Path, stop_signal: signal.Signals, sim_time: bool
) -> None:
    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.duration import Duration
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    bag_dir = tmp_path / "bag"
    node = rclpy.create_node("publisher", namespace="/cell", context=ctx)
    try:
        pub_a = node.create_publisher(Float64, "a", 10)
        pub_b = node.create_publisher(JointState, "b", 10)
        pub_clock = node.create_publisher(Clock, "/clock", 10)
        params = {"output": str(bag_dir), "topics": ["a", "b", "late", "/clock"], "use_sim_time": sim_time}
        with procs.running("record", "-r", "__ns:=/cell", params=params) as rec:

            def clock(sec: int) -> None:
                pub_clock.publish(Clock(clock=Time(sec=sec, nanosec=0)))

            wait_until(
                lambda: pub_a.get_subscription_count() and pub_b.get_subscription_count(), 15, "a, b", rec
            )
            clock_subscribers = 2 if sim_time else 1  # the recording, plus the TimeSource
            wait_until(lambda: pub_clock.get_subscription_count() >= clock_subscribers, 15, "/clock", rec)
            clocks = 0
            if sim_time:  # until the recorder's clock reads 100 s (its /clock log time shows it)

                def clock_at_100() -> bool:
                    nonlocal clocks
                    clock(100)
                    clocks += 1
                    got = flushed(bag_dir, tmp_path).get("/clock", [])
                    return any(t_ns >= 100_000_000_000 for t_ns, _ in got)

                wait_until(clock_at_100, 15, "the recorder's clock to reach 100 s", rec)
            else:
                for sec in range(3):
                    clock(sec)
                    clocks += 1

            for i in range(20):
                pub_a.publish(Float64(data=float(i)))
            for i in range(15):
                pub_b.publish(JointState(name=["j1", "j2"], position=[float(i), -float(i)]))
            # A topic that starts publishing after the recorder started.
            pub_late = node.create_publisher(Float64, "late", 10)
            wait_until(lambda: pub_late.get_subscription_count() > 0, 15, "late", rec)
            for i in range(10):
                pub_late.publish(Float64(data=100.0 + i))
            if sim_time:
                clock(200)
                clocks += 1
            for pub in (pub_a, pub_b, pub_late, pub_clock):
                assert pub.wait_for_all_acked(Duration(seconds=5.0))
            expected = {"/cell/a": 20, "/cell/b": 15, "/cell/late": 10, "/clock": clocks}

            def all_on_disk() -> bool:
                got = flushed(bag_dir, tmp_path)
                return {t: len(v) for t, v in got.items()} == expected

            wait_until(all_on_disk, 10, f"{expected} on disk", rec)
            rec.proc.send_signal(stop_signal)
            assert rec.wait(timeout=10.0) == 0, rec.output()
            assert "Traceback" not in rec.output()
    finally:
        node.destroy_node()

    assert (bag_dir / "metadata.yaml").exists()
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap"
    store = jazzy_typestore()
    types = {"/cell/a": F64, "/cell/b": JOINT_STATE, "/cell/late": F64, "/clock": CLOCK}
    for entry in meta["topics_with_message_count"]:
        topic = entry["topic_metadata"]
        assert topic["type"] == types[topic["name"]]
        assert topic["type_description_hash"] == store.hash_rihs01(topic["type"])
        assert topic["offered_qos_profiles"], topic  # QoS of the publishers stored
        assert topic["offered_qos_profiles"][0]["reliability"] == "reliable"
        assert entry["message_count"] == expected[topic["name"]]

    decoded: dict[str, list[Any]] = {}
    for m in read_messages(bag_dir):
        decoded.setdefault(m.topic, []).append(m)
    assert [m.msg.data for m in decoded["/cell/a"]] == [float(i) for i in range(20)]
    assert [list(m.msg.position) for m in decoded["/cell/b"]] == [[float(i), -float(i)] for i in range(15)]
    assert [m.msg.data for m in decoded["/cell/late"]] == [100.0 + i for i in range(10)]
    if sim_time:  # log times are sim time: between the clock of 100 s and that of 200 s
        for topic in ("/cell/a", "/cell/b", "/cell/late"):
            assert all(100_000_000_000 <= m.t_ns <= 200_000_000_000 for m in decoded[topic]), topic

    independent: dict[str, list[Any]] = {}
    for topic, _, msg in read_independently(bag_dir / "bag.mcap"):
        independent.setdefault(topic, []).append(msg)
    assert {t: len(v) for t, v in independent.items()} == expected
    assert [m.data for m in independent["/cell/late"]] == [100.0 + i for i in range(10)]
    assert [list(m.name) for m in independent["/cell/b"]] == [["j1", "j2"]] * 15


@pytest.mark.timeout(30)
def test_record_refuses_an_existing_output_folder(domain: int, tmp_path: Path) -> None:
    out = tmp_path / "run1"
    out.mkdir()
    (out / "notes.txt").write_text("previous run")
    with procs.running("record", params={"output": str(out), "topics": ["a"]}) as rec:
        code = rec.wait(timeout=20.0)
        output = rec.output()
    assert code == 2, output  # a start-up error: one line, exit 2
    assert "exists already" in output and "not overwriting" in output, output
    assert "Traceback" not in output, output
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "previous run"


@pytest.mark.slow
@pytest.mark.timeout(40)
def test_record_sigkill_loses_at_most_the_last_second(ctx: Any, tmp_path: Path) -> None:
    import rclpy
    from std_msgs.msg import Float64

    bag_dir = tmp_path / "killed"
    node = rclpy.create_node("publisher", context=ctx)
    sent_at: list[float] = []  # [s] monotonic time at which message i was published
    try:
        pub = node.create_publisher(Float64, "seq", 100)
        with procs.running("record", params={"output": str(bag_dir), "topics": ["seq"]}) as rec:
            wait_until(lambda: pub.get_subscription_count() > 0, 15, "seq", rec)
            period = 0.02  # [s] 50 Hz
            start = time.monotonic()
            # The kill lands anywhere in the flush period (discovery and flush timers share a
            # phase, and publishing starts right after a discovery tick).
            duration = 3.0 + float(os.environ.get("RELDIST_KILL_OFFSET", random.uniform(0.0, FLUSH_PERIOD)))
            while time.monotonic() - start < duration:
                pub.publish(Float64(data=float(len(sent_at))))
                sent_at.append(time.monotonic())
                time.sleep(period)
            t_kill = time.monotonic()
            os.kill(rec.proc.pid, signal.SIGKILL)  # while the stream is still running
            assert rec.wait(timeout=10.0) == -signal.SIGKILL
    finally:
        node.destroy_node()

    assert not (bag_dir / "metadata.yaml").exists()
    report = recover(bag_dir)
    assert report.recovered
    values = [m.msg.data for m in read_messages(bag_dir)]
    assert values == [float(i) for i in range(len(values))]  # a gap-free prefix of the stream
    old = [i for i, t in enumerate(sent_at) if t < t_kill - 1.5]
    assert old and len(values) >= len(old), (len(values), len(old))
    lost_s = t_kill - sent_at[len(values) - 1]  # [s] the newest message on disk was this old
    print(
        f"SIGKILL: {len(values)}/{len(sent_at)} messages kept, last one {lost_s:.2f} s before the kill "
        f"(flush period {FLUSH_PERIOD} s)"
    )
    assert lost_s < 1.5
    # The recovered bag reads with the independent decoder too.
    assert len(read_independently(bag_dir / "killed.mcap")) == len(values)


@pytest.mark.timeout(30)
def test_record_node_in_process_skips_types_it_cannot_store(
    ctx: Any, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    """nav_msgs/msg/Goals has rclpy type support but is not in rosbags' Jazzy typestore."""
    import rclpy
    from nav_msgs.msg import Goals
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64

    from reldist_ros.nodes.record_node import RecordNode

    assert "nav_msgs/msg/Goals" not in jazzy_typestore().fielddefs
    overrides = [Parameter("output", value=str(tmp_path / "bag")), Parameter("topics", value=["goals", "ok"])]
    recorder = RecordNode(context=ctx, parameter_overrides=overrides)
    source = rclpy.create_node("source", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(recorder)
    executor.add_node(source)
    try:
        pub_goals = source.create_publisher(Goals, "goals", 10)
        pub_ok = source.create_publisher(Float64, "ok", 10)

        def spin_until(condition: Callable[[], bool], what: str) -> None:
            deadline = time.monotonic() + 10.0
            while not condition():
                assert time.monotonic() < deadline, f"timed out waiting for {what}"
                executor.spin_once(timeout_sec=0.05)

        spin_until(lambda: pub_ok.get_subscription_count() > 0, "/ok subscribed")
        for i in range(5):
            pub_ok.publish(Float64(data=float(i)))
            pub_goals.publish(Goals())
        spin_until(lambda: recorder.bag.counts.get("/ok") == 5, "5 messages on /ok")
        executor.spin_once(timeout_sec=0.6)  # another discovery tick: /goals stays unsubscribed
        assert recorder.recorded_topics == {"/ok": F64}
        assert pub_goals.get_subscription_count() == 0  # not subscribed at all
        # The hash rclpy announces for the publisher is the one the bag stores.
        (info,) = recorder.get_publishers_info_by_topic("/ok")
        assert f"RIHS01_{info.topic_type_hash.value.hex()}" == jazzy_typestore().hash_rihs01(F64)
    finally:
        recorder.close()
        executor.shutdown()
        source.destroy_node()
        recorder.destroy_node()
    err = capfd.readouterr().err
    assert "not recording /goals" in err and "not in the ROS 2 Jazzy typestore" in err, err
    assert "differs" not in err, err
    assert [m.msg.data for m in read_messages(tmp_path / "bag")] == [0.0, 1.0, 2.0, 3.0, 4.0]


def test_qos_adaptation_and_default_output() -> None:
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.interfaces import QosDurability, QosReliability

    from reldist_ros.nodes.record_node import adapted_qos, default_output, to_rosbags_qos

    reliable = QoSProfile(depth=10)
    best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    assert adapted_qos([reliable]).reliability == ReliabilityPolicy.RELIABLE
    assert adapted_qos([reliable, best_effort]).reliability == ReliabilityPolicy.BEST_EFFORT
    assert adapted_qos([latched]).durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert adapted_qos([latched, reliable]).durability == DurabilityPolicy.VOLATILE
    stored = to_rosbags_qos(latched)
    assert (
        stored.durability == QosDurability.TRANSIENT_LOCAL and stored.reliability == QosReliability.RELIABLE
    )
    assert stored.depth == 1

    out = default_output(time.mktime((2024, 5, 23, 14, 5, 9, 0, 0, -1)))
    assert out == Path.cwd() / "runs" / "reldist_20240523_140509"
