"""The controller node's command path: JointStateCodec's kept command layout (nodes/cdr.py).

A command (position and velocity arrays of every joint, no effort) is written into the kept
bytes of the codec's layout instead of field by field; on seeded random stamps and values
(NaN, infinities, -0.0, strided and integer arrays) its bytes equal the field-by-field
encoding's, and rclpy deserialises them to exactly the fields. Successive commands do not
share their bytes.
"""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.nodes.cdr import JointStateCodec

SPECIAL = [np.nan, -0.0, np.inf, -np.inf, 5e-324, 1.7976931348623157e308]


@pytest.mark.parametrize(
    "names, frame_id",
    [(["a"], ""), (["joint_1", "joint_2", "x" * 37], "world"), ([f"j{i}" for i in range(7)], "abcde"),
     (["é", "关节四", ""], "abcdefgh")],
)  # fmt: skip
def test_a_command_in_the_kept_layout_is_the_field_by_field_encoding(names: list[str], frame_id: str) -> None:
    codec = JointStateCodec(names, frame_id)
    rng = np.random.default_rng(len(names))
    n = len(names)
    for i in range(100):
        position, velocity = rng.normal(size=n), rng.normal(size=n)
        position[rng.integers(n)] = SPECIAL[i % len(SPECIAL)]
        if i % 10 == 1:
            velocity = np.arange(2 * n, dtype=np.int64)[::2]  # strided, integer
        stamp_ns = int(rng.integers(-(2**31), 2**31)) * 1_000_000_000 + int(rng.integers(0, 1_000_000_000))
        data = codec.encode(stamp_ns, position, velocity)
        assert data == codec._encode(stamp_ns, position, velocity, None)
        msg = deserialize_message(data, JointState)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp_ns, 1_000_000_000)
        assert msg.header.frame_id == frame_id and list(msg.name) == names
        assert np.asarray(msg.position).tobytes() == position.astype(np.float64).tobytes()
        assert np.asarray(msg.velocity).tobytes() == velocity.astype(np.float64).tobytes()
        assert len(msg.effort) == 0


def test_successive_commands_do_not_share_bytes() -> None:
    codec = JointStateCodec(["a", "b"])
    first = codec.encode(1, np.array([1.0, 2.0]), np.zeros(2))
    second = codec.encode(2, np.array([3.0, 4.0]), np.zeros(2))
    assert list(deserialize_message(first, JointState).position) == [1.0, 2.0]
    assert list(deserialize_message(second, JointState).position) == [3.0, 4.0]


def test_a_stream_from_one_driver_decodes_as_a_fresh_codec_decodes_each_message() -> None:
    """decode reads a message with the last one's frame, names and counts at that one's offsets:
    on a seeded stream whose layout changes now and then (frame, names, counts, a failed
    message in between) every view equals a fresh codec's."""
    rng = np.random.default_rng(5)
    layouts = [
        (["a", "b"], "", 2, 2, 0),
        (["a", "b"], "", 2, 0, 2),
        (["a", "b"], "w", 2, 2, 0),
        (["a", "c"], "", 2, 2, 0),
        (["a", "bb"], "", 2, 2, 0),
        ([f"j{i}" for i in range(7)], "base", 7, 7, 7),
    ]
    reader = JointStateCodec([])
    for i in range(400):
        names, frame, n_p, n_v, n_e = layouts[int(rng.integers(len(layouts)))] if i % 5 == 0 else layouts[0]
        codec = JointStateCodec(names, frame)
        data = codec._encode(int(rng.integers(0, 2**40)), rng.normal(size=n_p), rng.normal(size=n_v),
                             rng.normal(size=n_e) if n_e else None)  # fmt: skip
        if i % 37 == 0:
            with pytest.raises(InvalidInput):
                reader.decode(data[: len(data) - 12])
        got, want = reader.decode(data), JointStateCodec([]).decode(data)
        assert (got.stamp_ns, got.frame_id, got.name) == (want.stamp_ns, want.frame_id, want.name)
        for a, b in ((got.position, want.position), (got.velocity, want.velocity), (got.effort, want.effort)):
            assert a.tobytes() == b.tobytes()
