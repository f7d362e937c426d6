"""sensor_msgs/JointState straight to and from its CDR bytes, for the 1 kHz loop.

rclpy turns every message into Python objects (about 14 us to take a 7-joint JointState,
6 us to build one, 20-30 us more to publish a message than its bytes). The two loop topics,
``joint_states`` and ``joint_commands``, always carry the same joint names, so the nodes
subscribe with ``raw=True`` and publish bytes: :class:`JointStateCodec` reads and writes the
CDR encoding (little endian, XCDR1, as rmw_fastrtps writes it) with struct and numpy, and
keeps the names block of the last message it read, so a stream with unchanged names costs
one byte comparison for them.

Layout (offsets relative to the payload, after the 4-byte encapsulation header):
``int32 sec, uint32 nanosec, string frame_id, sequence<string> name,
sequence<double> position, velocity, effort``; a string is a uint32 length counting its NUL,
the bytes and the NUL; a sequence is a uint32 count, then its elements, doubles aligned to 8.
The tests check both directions against rclpy's own serialisation.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from reldist_ros.core.exceptions import InvalidInput

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR little endian
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
MAX_JOINTS = 10_000  # a count beyond this is a corrupt message, not a robot


@dataclass(frozen=True)
class JointStateView:
    """The fields of one JointState the nodes use; arrays are read-only views or copies."""

    stamp_ns: int
    frame_id: str
    name: tuple[str, ...]
    position: npt.NDArray[np.float64]
    velocity: npt.NDArray[np.float64]
    effort: npt.NDArray[np.float64]


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) & ~(n - 1)


def _pad(buf: bytearray, origin: int, n: int) -> None:
    """Append zeros until ``len(buf) - origin`` (an offset in the payload) is a multiple of ``n``."""
    offset = len(buf) - origin
    buf += b"\x00" * (_align(offset, n) - offset)


def _string(text: str) -> bytes:
    raw = text.encode() + b"\x00"
    return _U32.pack(len(raw)) + raw


class JointStateCodec:
    """Encode JointStates with fixed ``names``; decode any JointState."""

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        """Commands carry ``names`` (in this order) and ``frame_id``."""
        self.names = tuple(names)
        # Everything from frame_id to the end of the names: payload offset 8 is body[0].
        body = bytearray(_string(frame_id))
        _pad(body, -8, 4)
        body += _U32.pack(len(self.names))
        for name in self.names:
            _pad(body, -8, 4)
            body += _string(name)
        self._fixed = bytes(body)
        self._seen_block = b""  # names block (count .. last name) of the last message read
        self._seen_names: tuple[str, ...] = ()
        # (payload length, end of the compared bytes, those bytes, frame_id, (count offset,
        # values offset, count) of the three arrays, names) of the last message decoded
        self._seen_layout: (
            tuple[int, int, bytes, str, tuple[tuple[int, int, int], ...], tuple[str, ...]] | None
        ) = None
        # A command (position and velocity of every joint, no effort) has one layout: its bytes
        # are kept and only the stamp and the values are written (see encode).
        n = len(self.names)
        self._buf = bytearray(self._encode(0, np.zeros(n), np.zeros(n), None))
        offsets, at = [], len(ENCAPSULATION) + 8 + len(self._fixed)
        for _ in range(2):  # (as _encode pads them) count at 4, values at 8, relative to the payload
            at = 4 + _align(at - 4, 4) + 4
            at = 4 + _align(at - 4, 8)
            offsets.append(at)
            at += 8 * n
        self._position, self._velocity = np.zeros(0), np.zeros(0)  # no joints: no kept layout
        if n:
            self._position = np.frombuffer(self._buf, dtype="<f8", count=n, offset=offsets[0])
            self._velocity = np.frombuffer(self._buf, dtype="<f8", count=n, offset=offsets[1])

    def encode(
        self,
        stamp_ns: int,
        position: npt.ArrayLike,
        velocity: npt.ArrayLike | None = None,
        effort: npt.ArrayLike | None = None,
    ) -> bytes:
        """The CDR bytes of a JointState stamped ``stamp_ns`` with the codec's names."""
        n = self._position.shape[0]
        if (
            effort is None
            and n
            and isinstance(position, np.ndarray)
            and isinstance(velocity, np.ndarray)
            and position.shape == velocity.shape == (n,)
        ):  # a command: the kept layout, written in place (~1 us instead of ~7)
            _STAMP.pack_into(self._buf, 4, *divmod(int(stamp_ns), 1_000_000_000))
            self._position[:] = position
            self._velocity[:] = velocity
            return bytes(self._buf)
        return self._encode(stamp_ns, position, velocity, effort)

    def _encode(
        self,
        stamp_ns: int,
        position: npt.ArrayLike,
        velocity: npt.ArrayLike | None,
        effort: npt.ArrayLike | None,
    ) -> bytes:
        """The CDR bytes of any JointState with the codec's names, field by field."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        out = bytearray(ENCAPSULATION)
        out += _STAMP.pack(sec, nanosec)
        out += self._fixed
        for values in (position, velocity, effort):
            v = np.zeros(0) if values is None else np.ascontiguousarray(values, dtype="<f8").reshape(-1)
            _pad(out, 4, 4)  # the payload starts after the 4-byte encapsulation header
            out += _U32.pack(v.shape[0])
            if v.shape[0]:
                _pad(out, 4, 8)
                out += v.tobytes()
        # Ends on a count or a double: a multiple of 4 bytes, so no final padding (readers such
        # as rosbags accept at most 3 bytes of it).
        return bytes(out)

    def decode(self, data: bytes | bytearray | memoryview) -> JointStateView:
        """The JointState in ``data``; raises InvalidInput for anything that is not one."""
        buf = memoryview(data if isinstance(data, bytes) else bytes(data))  # views stay read-only
        if len(buf) < 4 + 8 + 4 or bytes(buf[:2]) != ENCAPSULATION[:2]:
            raise InvalidInput("joint state: not a little-endian CDR message")
        p = buf[4:]
        layout = self._seen_layout
        if (
            layout is not None
            and len(p) == layout[0]
            and p[8 : layout[1]] == layout[2]
            and _U32.unpack_from(p, layout[4][1][0])[0] == layout[4][1][2]
            and _U32.unpack_from(p, layout[4][2][0])[0] == layout[4][2][2]
        ):  # the frame, names and counts of the last message read: its offsets, only new values
            sec, nanosec = _STAMP.unpack_from(p, 0)
            arrays = [np.frombuffer(p, "<f8", n, at) if n else np.zeros(0) for _, at, n in layout[4]]
            return JointStateView(sec * 1_000_000_000 + nanosec, layout[3], layout[5], *arrays)
        try:
            sec, nanosec = _STAMP.unpack_from(p, 0)
            frame_id, off = _read_string(p, 8)
            off = _align(off, 4)
            names_start = off
            (count,) = _U32.unpack_from(p, off)
            if count > MAX_JOINTS:
                raise InvalidInput(f"joint state: {count} names")
            off += 4
            end = self._names_end(p, names_start, count)
            if end is not None:
                names, off = self._seen_names, end
            else:
                name_list = []
                for _ in range(count):
                    off = _align(off, 4)
                    text, off = _read_string(p, off)
                    name_list.append(text)
                names = tuple(name_list)
                self._seen_block, self._seen_names = bytes(p[names_start:off]), names
            arrays, where = [], []  # where: (count offset, values offset, count) of each array
            for _ in range(3):
                off = _align(off, 4)
                (n,) = _U32.unpack_from(p, off)
                at = off
                off += 4
                if n > MAX_JOINTS:
                    raise InvalidInput(f"joint state: an array of {n} values")
                if n:
                    off = _align(off, 8)
                    if off + 8 * n > len(p):
                        raise InvalidInput("joint state: truncated")
                    arrays.append(np.frombuffer(p, dtype="<f8", count=n, offset=off))
                    where.append((at, off, n))
                    off += 8 * n
                else:
                    arrays.append(np.zeros(0))
                    where.append((at, off, 0))
        except struct.error:
            raise InvalidInput("joint state: truncated or malformed CDR") from None
        # Frame, names and the position count (bytes 8 .. its end), the other two counts and the
        # length fix every offset: the next message that has the same is read at these.
        end = where[0][0] + 4
        self._seen_layout = (len(p), end, bytes(p[8:end]), frame_id, tuple(where), names)
        return JointStateView(sec * 1_000_000_000 + nanosec, frame_id, names, *arrays)

    def _names_end(self, p: memoryview, start: int, count: int) -> int | None:
        """End of the names block if it equals the last one read (then the names are known)."""
        block = self._seen_block
        if not block or len(self._seen_names) != count:
            return None
        end = start + len(block)
        if p[start:end] == block:
            return end
        return None


def _read_string(p: memoryview, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(p, off)
    off += 4
    if n == 0 or off + n > len(p) or p[off + n - 1] != 0:
        raise InvalidInput("joint state: malformed string")
    try:
        text = bytes(p[off : off + n - 1]).decode()
    except UnicodeDecodeError:
        raise InvalidInput("joint state: a string is not UTF-8") from None
    return text, off + n
