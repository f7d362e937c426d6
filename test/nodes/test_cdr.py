"""JointStateCodec (reldist_ros.nodes.cdr) against rclpy's own CDR serialisation.

Both directions on seeded random JointStates: ``decode`` of ``rclpy.serialization.serialize_message``
bytes, and ``rclpy.serialization.deserialize_message`` of ``encode`` bytes, compared field by field
(arrays bit for bit). The names cache is checked on streams whose names change, and ``decode`` is
fuzzed with truncated, bit-flipped and hand-broken messages: it must raise InvalidInput or return a
consistent view (the same one a fresh codec returns), never raise anything else.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from reldist_ros.core.exceptions import InvalidInput
from reldist_ros.nodes.cdr import MAX_JOINTS, JointStateCodec, JointStateView

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
NAME_POOL = [
    "",
    "a",
    "ab",
    "abc",
    "joint_1",
    "joint_2",
    "lwr_arm_3_joint",
    "é",
    "gelenk_ä",
    "关节四",
    "🤖",
    "x" * 37,
    " spaced name ",
]
SPECIAL_VALUES = [0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, 1.7976931348623157e308, -1.0]


def random_text(rng: np.random.Generator) -> str:
    if rng.uniform() < 0.7:
        return str(NAME_POOL[rng.integers(len(NAME_POOL))])
    return "".join(chr(int(c)) for c in rng.integers(0x20, 0x3000, rng.integers(0, 20)))


def random_values(rng: np.random.Generator) -> list[float]:
    n = int(rng.integers(0, 13))
    v = rng.normal(scale=10.0 ** rng.integers(-3, 4), size=n)
    for i in range(n):
        if rng.uniform() < 0.1:
            v[i] = SPECIAL_VALUES[rng.integers(len(SPECIAL_VALUES))]
    return [float(x) for x in v]


def random_stamp(rng: np.random.Generator) -> tuple[int, int]:
    r = rng.uniform()
    if r < 0.1:
        return int(rng.choice([0, INT32_MAX, INT32_MIN, -1, 1])), int(rng.choice([0, 999_999_999]))
    if r < 0.2:
        return int(rng.integers(INT32_MIN, 0)), int(rng.integers(0, 1_000_000_000))
    return int(rng.integers(0, INT32_MAX, endpoint=True)), int(rng.integers(0, 1_000_000_000))


def random_message(rng: np.random.Generator, names: list[str] | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = random_stamp(rng)
    msg.header.frame_id = random_text(rng)
    msg.name = names if names is not None else [random_text(rng) for _ in range(rng.integers(0, 13))]
    msg.position, msg.velocity, msg.effort = (random_values(rng) for _ in range(3))
    return msg


def random_messages(seed: int, n: int) -> list[JointState]:
    """``n`` messages; about half reuse one of a few name lists, so the names cache gets hits."""
    rng = np.random.default_rng(seed)
    fixed = [[random_text(rng) for _ in range(k)] for k in (0, 3, 7, 7)]
    return [
        random_message(rng, list(fixed[rng.integers(len(fixed))]) if rng.uniform() < 0.5 else None)
        for _ in range(n)
    ]


def assert_view_is(view: JointStateView, msg: JointState) -> None:
    """The view holds exactly the message's fields (arrays bit for bit, so NaN and -0.0 count)."""
    stamp = msg.header.stamp
    assert view.stamp_ns == stamp.sec * 1_000_000_000 + stamp.nanosec
    assert type(view.stamp_ns) is int
    assert view.frame_id == msg.header.frame_id
    assert view.name == tuple(msg.name)
    for got, want in (
        (view.position, msg.position),
        (view.velocity, msg.velocity),
        (view.effort, msg.effort),
    ):
        assert got.dtype == np.float64 and got.ndim == 1
        assert got.tobytes() == np.asarray(want, dtype=np.float64).tobytes()


def assert_views_equal(a: JointStateView, b: JointStateView) -> None:
    assert (a.stamp_ns, a.frame_id, a.name) == (b.stamp_ns, b.frame_id, b.name)
    for x, y in ((a.position, b.position), (a.velocity, b.velocity), (a.effort, b.effort)):
        assert x.dtype == y.dtype == np.float64 and x.tobytes() == y.tobytes()


def test_decode_matches_rclpy_serialisation_of_random_messages() -> None:
    """300 seeded random JointStates serialised by rclpy decode to their fields (one codec throughout)."""
    codec = JointStateCodec(["unused"])
    messages = random_messages(seed=20240601, n=300)
    assert any(len(m.name) == 0 for m in messages) and any("" in m.name for m in messages)
    for msg in messages:
        assert_view_is(codec.decode(serialize_message(msg)), msg)


def test_decode_accepts_bytes_bytearray_and_memoryview() -> None:
    """The same message in any of the three buffer types decodes alike."""
    msg = random_messages(seed=3, n=1)[0]
    data = serialize_message(msg)
    for buf in (data, bytearray(data), memoryview(data)):
        assert_view_is(JointStateCodec([]).decode(buf), msg)


def test_decoded_arrays_are_read_only_or_copies_for_a_bytearray() -> None:
    """Writing to the caller's bytearray after decode must not change the view, nor the view the buffer."""
    codec = JointStateCodec(["a"])
    buf = bytearray(codec.encode(1, [1.0], [2.0]))
    view = codec.decode(buf)
    buf[:] = bytes(len(buf))
    assert view.position[0] == 1.0 and view.velocity[0] == 2.0
    assert not view.position.flags.writeable


def test_encode_deserialises_with_rclpy_to_exactly_the_fields() -> None:
    """Seeded random codecs and values: rclpy reads back the stamp, frame, names and arrays."""
    rng = np.random.default_rng(77)
    for _ in range(200):
        names = [random_text(rng) for _ in range(rng.integers(0, 13))]
        frame_id = random_text(rng)
        sec, nanosec = random_stamp(rng)
        stamp_ns = sec * 1_000_000_000 + nanosec
        position, velocity, effort = (random_values(rng) for _ in range(3))
        if rng.uniform() < 0.2:
            velocity = None
        if rng.uniform() < 0.2:
            effort = None
        data = JointStateCodec(names, frame_id).encode(stamp_ns, position, velocity, effort)
        msg = deserialize_message(data, JointState)
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (sec, nanosec)
        assert msg.header.frame_id == frame_id
        assert list(msg.name) == names
        for got, want in ((msg.position, position), (msg.velocity, velocity), (msg.effort, effort)):
            assert (
                np.asarray(got, dtype=np.float64).tobytes()
                == np.asarray(want or [], dtype=np.float64).tobytes()
            )
        # and the codec reads its own bytes back
        assert_view_is(JointStateCodec([]).decode(data), msg)


def test_encode_takes_any_array_like_and_none_means_empty() -> None:
    """ints, tuples and numpy arrays (non-contiguous too) become doubles; None gives empty arrays."""
    codec = JointStateCodec(("j1", "j2", "j3"), frame_id="base")
    q = np.arange(6.0)[::2]  # a strided view: 0, 2, 4
    msg = deserialize_message(codec.encode(2_500_000_000, q, (1, 2, 3)), JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (2, 500_000_000)
    assert msg.header.frame_id == "base" and list(msg.name) == ["j1", "j2", "j3"]
    assert list(msg.position) == [0.0, 2.0, 4.0] and list(msg.velocity) == [1.0, 2.0, 3.0]
    assert len(msg.effort) == 0
    msg = deserialize_message(codec.encode(0, [7.0]), JointState)
    assert list(msg.position) == [7.0] and len(msg.velocity) == 0 and len(msg.effort) == 0


def test_names_that_change_between_messages_are_never_stale() -> None:
    """One codec over a stream whose names change: same count, same lengths, reordered, fewer, none."""
    stream = [
        ["a", "b"],
        ["a", "b"],  # unchanged: the cached names
        ["a", "c"],  # same count, same lengths, one differs
        ["c", "a"],  # same names, another order
        ["a", "c"],
        ["ab", "c"],
        ["a", "bc"],  # same bytes without the lengths
        ["a", "b", "c"],
        ["a", "b"],  # a prefix of the last block
        [],
        ["a", "b"],
        ["", ""],
        ["", "", ""],
        ["é", "b"],
        ["e", "b"],
    ]
    codec = JointStateCodec([])
    rng = np.random.default_rng(5)
    for names in stream:
        msg = random_message(rng, names)
        assert codec.decode(serialize_message(msg)).name == tuple(names)
    # the same stream again through the codec's own encoder (zero padding, unlike rclpy's)
    for names in stream:
        data = JointStateCodec(names, "f").encode(1, [0.0] * len(names))
        assert codec.decode(data).name == tuple(names)


def test_a_malformed_message_does_not_spoil_the_names_cache() -> None:
    """After a message that fails past its names, the next messages still decode to their own names."""
    codec = JointStateCodec([])
    a = JointStateCodec(["a", "b"]).encode(1, [1.0, 2.0])
    b = JointStateCodec(["x", "y"]).encode(2, [3.0, 4.0])
    assert codec.decode(a).name == ("a", "b")
    with pytest.raises(InvalidInput):
        codec.decode(b[: len(b) - 12])  # names complete, position truncated
    assert codec.decode(a).name == ("a", "b")
    assert codec.decode(b).name == ("x", "y")


def check_decode(codec: JointStateCodec, data: bytes, what: str) -> None:
    """decode raises InvalidInput or gives a consistent view, the one a fresh codec gives."""
    try:
        view = codec.decode(data)
    except InvalidInput:
        with pytest.raises(InvalidInput):
            JointStateCodec([]).decode(data)  # a fresh codec (no cache) refuses it too
        return
    except Exception as e:  # anything but InvalidInput is the failure looked for
        pytest.fail(f"{what}: decode raised {type(e).__name__}: {e} (data {bytes(data).hex()})")
    assert isinstance(view, JointStateView)
    assert type(view.stamp_ns) is int and isinstance(view.frame_id, str)
    assert isinstance(view.name, tuple) and all(isinstance(n, str) for n in view.name)
    assert len(view.name) <= MAX_JOINTS
    for a in (view.position, view.velocity, view.effort):
        assert isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1
        assert len(a) <= MAX_JOINTS and 8 * len(a) <= len(data)
    assert_views_equal(view, JointStateCodec([]).decode(data))


def valid_messages(n: int, seed: int) -> list[bytes]:
    msgs = [serialize_message(m) for m in random_messages(seed, n)]
    return msgs + [
        JointStateCodec(m.name, m.header.frame_id).encode(5, m.position)
        for m in random_messages(seed + 1, 10)
    ]


def test_truncated_messages_raise_invalid_input_or_decode_consistently() -> None:
    """Every truncation of 40 valid messages (rclpy's and the codec's own bytes)."""
    codec = JointStateCodec([])
    for data in valid_messages(30, seed=11):
        for end in range(len(data)):
            check_decode(codec, data[:end], f"truncated to {end} of {len(data)}")


def test_corrupted_messages_raise_invalid_input_or_decode_consistently() -> None:
    """4000 seeded corruptions: random bytes overwritten, bits flipped, 32-bit words replaced."""
    rng = np.random.default_rng(99)
    codec = JointStateCodec([])
    bases = valid_messages(40, seed=12)
    big_words = [0, 1, 2, 3, 7, 0xFF, MAX_JOINTS, MAX_JOINTS + 1, 2**31 - 1, 2**31, 2**32 - 1]
    for case in range(4000):
        data = bytearray(bases[rng.integers(len(bases))])
        kind = case % 3
        for _ in range(rng.integers(1, 4)):
            i = int(rng.integers(len(data)))
            if kind == 0:
                data[i] = int(rng.integers(256))
            elif kind == 1:
                data[i] ^= 1 << int(rng.integers(8))
            else:  # a length or count gone wrong: a whole aligned word
                i = 4 + (i // 4) * 4
                if i + 4 <= len(data):
                    word = (
                        big_words[rng.integers(len(big_words))]
                        if rng.uniform() < 0.7
                        else int(rng.integers(2**32))
                    )
                    data[i : i + 4] = struct.pack("<I", word)
        check_decode(codec, bytes(data), f"case {case}")


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\x00",
        b"\x00\x01\x00\x00",
        b"\x00\x01\x00\x00" + bytes(11),  # one byte short of the smallest message
        bytes(64),  # all zeros: big-endian CDR header
        b"\x00\x00\x00\x00" + bytes(36),  # CDR big endian
        b"\x01\x00\x00\x00" + bytes(36),  # not a known encapsulation
        b"\x00\x07\x00\x00" + bytes(36),  # XCDR2 little endian
        b"\xff" * 64,
    ],
    ids=["empty", "1-byte", "header-only", "short", "zeros", "big-endian", "bad-header", "xcdr2", "ff"],
)
def test_not_a_little_endian_cdr_joint_state_is_invalid_input(data: bytes) -> None:
    """Empty, too short or a wrong encapsulation header: InvalidInput."""
    with pytest.raises(InvalidInput):
        JointStateCodec([]).decode(data)


def test_huge_counts_and_lengths_are_invalid_input() -> None:
    """A names count, string length or array count far beyond the data: InvalidInput, at once."""
    header = b"\x00\x01\x00\x00" + struct.pack("<iI", 1, 2)
    frame = struct.pack("<I", 2) + b"w\x00" + b"\x00\x00"
    for count in (MAX_JOINTS, MAX_JOINTS + 1, 2**31, 2**32 - 1):
        with pytest.raises(InvalidInput):
            JointStateCodec([]).decode(header + frame + struct.pack("<I", count) + bytes(16))
    for length in (0, 2**31, 2**32 - 1):  # the frame_id length
        with pytest.raises(InvalidInput):
            JointStateCodec([]).decode(header + struct.pack("<I", length) + bytes(32))
    no_names = header + frame + struct.pack("<I", 0)
    for count in (1, MAX_JOINTS, MAX_JOINTS + 1, 2**32 - 1):  # position count
        with pytest.raises(InvalidInput):
            JointStateCodec([]).decode(no_names + struct.pack("<I", count) + bytes(12))
    # and the same skeleton with honest counts is a valid, empty JointState
    view = JointStateCodec([]).decode(no_names + bytes(12))
    assert (view.stamp_ns, view.frame_id, view.name, len(view.position)) == (1_000_000_002, "w", (), 0)


def test_broken_strings_are_invalid_input() -> None:
    """A string without its NUL, or with bytes that are not UTF-8: InvalidInput."""
    header = b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 0)
    tail = struct.pack("<I", 0) + bytes(12)  # no names, empty arrays
    for frame in (b"ab", b"\xff\xfe", b"\xc3"):  # no NUL; not UTF-8; a cut UTF-8 sequence
        raw = frame if frame == b"ab" else frame + b"\x00"
        body = struct.pack("<I", len(raw)) + raw
        body += bytes(-len(body) % 4)
        with pytest.raises(InvalidInput):
            JointStateCodec([]).decode(header + body + tail)
