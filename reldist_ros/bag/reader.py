"""Read rosbag2 bags through rosbags, recover bags cut short, and schedule their replay.

- :func:`read_messages` yields ``(topic, msgtype, t_ns, msg)`` with ``msg`` decoded by the Jazzy
  typestore; :func:`read_raw` yields the CDR bytes as stored. Both go through rosbags'
  ``Reader``, in log-time order.
- :func:`recover` rebuilds a complete bag (indexed MCAP file and ``metadata.yaml``) from the
  MCAP file a recorder left when it was killed (SIGKILL, power cut): every complete chunk is
  kept, the partial record at the end is dropped.
- :class:`Playback` is the replay schedule, free of ROS: message ``i`` is due when the clock
  reaches ``start + (t_i - t_0)``. The replay node publishes the raw bytes of what is due.

Replay publishes CDR bytes unchanged: rclpy's ``Publisher.publish`` accepts ``bytes`` (it calls
``publish_raw``; rclpy 7.1, Jazzy), so no conversion to rclpy message classes is needed.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from rosbags.interfaces import MessageDefinitionFormat, Qos
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.metadata import parse_qos
from rosbags.rosbag2.storage_mcap import decompress
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from reldist_ros.bag.writer import BagError, BagWriter, UnknownMessageTypeError, jazzy_typestore

MCAP_MAGIC = b"\x89MCAP0\r\n"

# Topics that a replay does not publish by default: the live system makes them.
LIVE_TOPIC_NAMES = frozenset({"joint_states", "joint_commands"})
LIVE_NAMESPACES = frozenset({"reldist", "sim"})


class RawMessage(NamedTuple):
    """One stored message: topic, ROS 2 type name, log time [ns], CDR bytes."""

    topic: str
    msgtype: str
    t_ns: int
    data: bytes


class BagMessage(NamedTuple):
    """One decoded message: topic, ROS 2 type name, log time [ns], rosbags message object."""

    topic: str
    msgtype: str
    t_ns: int
    msg: Any


def _open_reader(path: str | Path) -> Reader:
    """An open rosbags ``Reader`` of a bag folder (or a complete ``.mcap`` file)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"no bag at {str(path)!r}")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        if any(path.glob("*.mcap")):
            raise BagError(
                f"bag {str(path)!r} has no metadata.yaml: the recorder did not close it "
                "(killed?); rebuild it with reldist_ros.bag.reader.recover(path)"
            )
        raise BagError(f"{str(path)!r} is not a rosbag2 bag (no metadata.yaml, no .mcap file)")
    try:
        reader = Reader(path)
        reader.open()
    except (ReaderError, OSError, KeyError, ValueError) as err:
        raise BagError(f"cannot read bag {str(path)!r}: {err}") from None
    return reader


def bag_topics(path: str | Path) -> dict[str, str]:
    """Topic name -> ROS 2 type name of every connection of a bag.

    Raises:
        BagError: The bag does not exist or cannot be read.
    """
    reader = _open_reader(path)
    try:
        return {c.topic: c.msgtype for c in reader.connections}
    finally:
        reader.close()


def bag_qos(path: str | Path) -> dict[str, list[Qos]]:
    """Topic name -> QoS profiles offered by its publishers when the bag was recorded.

    Raises:
        BagError: The bag does not exist or cannot be read.
    """
    reader = _open_reader(path)
    try:
        out: dict[str, list[Qos]] = {}
        for c in reader.connections:
            out.setdefault(c.topic, []).extend(getattr(c.ext, "offered_qos_profiles", []))
        return out
    finally:
        reader.close()


def _select(reader: Reader, path: str | Path, topics: Collection[str] | None) -> list[Any]:
    connections = list(reader.connections)
    if topics is None:
        return connections
    wanted = set(topics)
    missing = wanted - {c.topic for c in connections}
    if missing:
        raise BagError(
            f"topics {sorted(missing)} are not in bag {str(path)!r}; "
            f"it has {sorted({c.topic for c in connections})}"
        )
    return [c for c in connections if c.topic in wanted]


def read_raw(path: str | Path, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
    """Yield the messages of a bag as stored (CDR bytes), in log-time order.

    Args:
        path: The bag folder.
        topics: Only these topics (exact names as stored); default: all.

    Raises:
        BagError: The bag cannot be read, or a requested topic is not in it.
    """
    for connection, t_ns, data in _stored(path, topics, decode=False):
        yield RawMessage(connection.topic, connection.msgtype, t_ns, data)


def _typestore_for(connections: Iterable[Any]) -> Typestore:
    """The Jazzy typestore, plus the types of the bag that it does not know (from their msgdef)."""
    store = jazzy_typestore()
    unknown = [c for c in connections if c.msgtype not in store.fielddefs]
    if not unknown:
        return store
    store = get_typestore(Stores.ROS2_JAZZY)  # a private copy: never extend the shared one
    for connection in unknown:
        if connection.msgdef.format != MessageDefinitionFormat.MSG or not connection.msgdef.data:
            raise UnknownMessageTypeError(connection.msgtype, connection.topic)
        try:
            store.register(get_types_from_msg(connection.msgdef.data, connection.msgtype))
        except Exception as err:  # rosbags raises several parse errors
            raise BagError(
                f"cannot use the definition of {connection.msgtype!r} stored in the bag: {err}"
            ) from None
    return store


def read_messages(path: str | Path, topics: Collection[str] | None = None) -> Iterator[BagMessage]:
    """Yield the messages of a bag decoded with the Jazzy typestore, in log-time order.

    Types that the Jazzy typestore does not have are decoded with the definition stored in the
    bag.

    Args:
        path: The bag folder.
        topics: Only these topics (exact names as stored); default: all.

    Raises:
        BagError: The bag cannot be read, or a requested topic is not in it.
    """
    for connection, t_ns, msg in _stored(path, topics, decode=True):
        yield BagMessage(connection.topic, connection.msgtype, t_ns, msg)


def _stored(
    path: str | Path, topics: Collection[str] | None, *, decode: bool
) -> Iterator[tuple[Any, int, Any]]:
    """(connection, log time, CDR bytes or decoded message) of a bag, in log-time order."""
    reader = _open_reader(path)
    try:
        connections = _select(reader, path, topics)
        if not connections:
            return
        store = _typestore_for(connections) if decode else None
        try:
            for connection, t_ns, data in reader.messages(connections=connections):
                yield (
                    connection,
                    t_ns,
                    store.deserialize_cdr(data, connection.msgtype) if store else bytes(data),
                )
        except ReaderError as err:
            raise BagError(f"cannot read bag {str(path)!r}: {err}") from None
    finally:
        reader.close()


# --------------------------------------------------------------------------------------------
# Recovery of a bag whose recorder was killed


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover` did."""

    path: Path  # the bag folder
    recovered: bool  # False: the bag was complete, nothing was changed
    counts: dict[str, int] = field(default_factory=dict)  # topic -> messages in the bag
    dropped_bytes: int = 0  # bytes at the end of the damaged file that held no complete chunk
    original: Path | None = None  # where the damaged MCAP file was kept (None: deleted)

    @property
    def message_count(self) -> int:
        """Messages in the recovered bag."""
        return sum(self.counts.values())


@dataclass
class _Scan:
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)  # id -> name, enc, def
    channels: dict[int, tuple[int, str, str, bytes]] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # channel, t_ns, data
    good_end: int = 0  # offset after the last complete record


def _u16(buf: bytes, at: int) -> int:
    return int.from_bytes(buf[at : at + 2], "little")


def _u32(buf: bytes, at: int) -> int:
    return int.from_bytes(buf[at : at + 4], "little")


def _u64(buf: bytes, at: int) -> int:
    return int.from_bytes(buf[at : at + 8], "little")


def _string(buf: bytes, at: int) -> tuple[bytes, int]:
    size = _u32(buf, at)
    end = at + 4 + size
    if end > len(buf):
        raise ValueError("string exceeds its record")
    return buf[at + 4 : end], end


def _scan_records(buf: bytes, scan: _Scan, *, top_level: bool) -> int:
    """Parse MCAP records from ``buf``; return the offset after the last complete one."""
    pos = 0
    while pos + 9 <= len(buf):
        opcode = buf[pos]
        size = _u64(buf, pos + 1)
        body_start = pos + 9
        body_end = body_start + size
        if body_end > len(buf):
            break  # cut short
        body = buf[body_start:body_end]
        if opcode == 0x03:  # Schema
            name, at = _string(body, 2)
            encoding, at = _string(body, at)
            data, _ = _string(body, at)
            scan.schemas[_u16(body, 0)] = (name.decode(), encoding.decode(), data.decode())
        elif opcode == 0x04:  # Channel
            topic, at = _string(body, 4)
            encoding, at = _string(body, at)
            metadata, _ = _string(body, at)
            scan.channels[_u16(body, 0)] = (
                _u16(body, 2),
                topic.decode(),
                encoding.decode(),
                metadata,
            )
        elif opcode == 0x05:  # Message: channel u16, sequence u32, log_time u64, publish_time
            scan.messages.append((_u16(body, 0), _u64(body, 6), bytes(body[22:])))
        elif opcode == 0x06 and top_level:  # Chunk
            uncompressed_size = _u64(body, 16)
            crc = _u32(body, 24)
            compression, at = _string(body, 28)
            compressed_size = _u64(body, at)
            records = body[at + 8 : at + 8 + compressed_size]
            raw = decompress(records, compression.decode(), uncompressed_size, crc)
            _scan_records(raw, scan, top_level=False)
        elif opcode in {0x02, 0x0F} and top_level:  # Footer, DataEnd: the summary follows
            return pos
        pos = body_end
    return pos


def _scan_mcap(path: Path) -> _Scan:
    buf = path.read_bytes()
    scan = _Scan()
    if len(buf) < len(MCAP_MAGIC) and MCAP_MAGIC.startswith(buf):
        return scan  # killed before anything reached the disk: an empty recording
    if not buf.startswith(MCAP_MAGIC):
        raise BagError(f"{str(path)!r} is not an MCAP file (bad magic)")
    body = buf[len(MCAP_MAGIC) :]
    try:
        scan.good_end = len(MCAP_MAGIC) + _scan_records(body, scan, top_level=True)
    except (ValueError, ReaderError, UnicodeDecodeError) as err:
        raise BagError(f"cannot recover {str(path)!r}: {err}") from None
    return scan


def _qos_of(metadata: bytes) -> list[Qos]:
    at = 0
    while at < len(metadata):
        key, at = _string(metadata, at)
        value, at = _string(metadata, at)
        if key == b"offered_qos_profiles":
            return parse_qos(value.decode())
    return []


def _complete(path: Path) -> bool:
    try:
        reader = _open_reader(path)
    except BagError:
        return False
    reader.close()
    return True


def recover(path: str | Path, *, keep_original: bool = True) -> RecoveryReport:
    """Make a bag that a killed recorder left (no ``metadata.yaml``, no MCAP summary) readable.

    The damaged ``<bag>/<name>.mcap`` is scanned record by record; schemas, channels (with their
    QoS profiles) and the messages of every complete chunk are written into a new, indexed
    ``<name>.mcap`` with ``metadata.yaml``, through the same writer as a live recording. A bag
    that opens already is left as it is.

    Args:
        path: The bag folder.
        keep_original: Keep the damaged file as ``<name>.mcap.damaged`` (else delete it).

    Returns:
        What was recovered.

    Raises:
        BagError: No bag folder, not exactly one ``.mcap`` file in it, or not an MCAP file.
    """
    path = Path(path)
    if not path.is_dir():
        raise BagError(f"no bag folder at {str(path)!r}")
    if _complete(path):
        return RecoveryReport(path, recovered=False, counts=_counts(path))
    mcaps = sorted(path.glob("*.mcap"))
    if len(mcaps) != 1:
        raise BagError(
            f"cannot recover {str(path)!r}: expected one .mcap file, found {[m.name for m in mcaps]}"
        )
    damaged = mcaps[0]
    damaged_size = damaged.stat().st_size  # [bytes]
    scan = _scan_mcap(damaged)

    store = jazzy_typestore()
    tmp_root = Path(tempfile.mkdtemp(prefix=".recover-", dir=path))
    try:
        rebuilt = tmp_root / damaged.stem  # BagWriter names the file <folder>/<folder>.mcap
        bag = BagWriter(rebuilt, typestore=store).open()
        try:
            topic_of: dict[int, str] = {}
            for cid, (schema_id, topic, _, metadata) in sorted(scan.channels.items()):
                msgtype = scan.schemas.get(schema_id, ("", "", ""))[0]
                if not msgtype:
                    continue  # schemaless channel: not a ROS 2 message
                bag.add_topic(topic, msgtype, _qos_of(metadata))
                topic_of[cid] = topic
            for cid, t_ns, data in scan.messages:
                if cid in topic_of:
                    bag.write(topic_of[cid], data, t_ns)
        except BaseException:
            bag.abort()
            raise
        bag.close()
        counts = dict(bag.counts)
        original: Path | None = None
        if keep_original:
            original = damaged.with_name(damaged.name + ".damaged")
            damaged.replace(original)
        else:
            damaged.unlink()
        (rebuilt / f"{damaged.stem}.mcap").replace(path / f"{damaged.stem}.mcap")
        (rebuilt / "metadata.yaml").replace(path / "metadata.yaml")
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return RecoveryReport(path, True, counts, max(0, damaged_size - scan.good_end), original)


def _counts(path: Path) -> dict[str, int]:
    reader = _open_reader(path)
    try:
        counts: dict[str, int] = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        return counts
    finally:
        reader.close()


# --------------------------------------------------------------------------------------------
# Replay schedule


def is_live_topic(topic: str) -> bool:
    """Whether the live system publishes ``topic`` (not replayed by default).

    ``/clock``, ``joint_states``, ``joint_commands`` and everything under ``reldist/`` and
    ``sim/``, in any namespace.
    """
    parts = [p for p in topic.split("/") if p]
    if not parts:
        return False
    if parts == ["clock"] and topic.startswith("/"):
        return True
    if parts[-1] in LIVE_TOPIC_NAMES:
        return True
    return any(p in LIVE_NAMESPACES for p in parts[:-1])


def default_replay_topics(topics: Iterable[str]) -> list[str]:
    """The topics of a bag that a replay publishes by default (the inputs of the system)."""
    return sorted(t for t in topics if not is_live_topic(t))


class Playback:
    """When each message of a recording is due: ``start + (t_i - t_0)`` on the replay clock.

    Args:
        messages: The messages to replay, any order (sorted by log time, stable).
        loop: Start over after the last message; the next pass starts one mean message
            spacing after the last message (1 s for a bag of one instant).
        t0_ns: The bag time that maps to ``start`` (default: the first message's). 0 keeps a
            bag recorded on sim time from 0 on its own time line: message i is due at
            ``start + t_i``, so its header stamps still match the replay clock.

    The clock is whatever the caller passes to :meth:`due` ([ns]): the node clock, which with
    ``use_sim_time`` follows ``/clock``. If the clock goes backwards (a simulation reset), the
    rest of the schedule moves back with it.
    """

    def __init__(
        self, messages: Iterable[RawMessage], *, loop: bool = False, t0_ns: int | None = None
    ) -> None:
        self.messages: list[RawMessage] = sorted(messages, key=lambda m: m.t_ns)
        self.loop = loop
        first = self.messages[0].t_ns if self.messages else 0
        self.t0 = first if t0_ns is None else min(int(t0_ns), first)
        duration = self.messages[-1].t_ns - self.t0 if self.messages else 0
        n = len(self.messages)
        gap = duration // (n - 1) if n > 1 and duration > 0 else 1_000_000_000  # [ns]
        self.period_ns = duration + gap  # [ns] between the starts of two passes
        self.start_ns: int | None = None
        self.index = 0  # next message to publish
        self.passes = 0  # passes completed before the current one (loop)
        self._last_now: int | None = None

    @property
    def started(self) -> bool:
        """Whether :meth:`start` was called."""
        return self.start_ns is not None

    @property
    def done(self) -> bool:
        """Whether every message was handed out (never, with ``loop``, unless empty)."""
        return not self.messages or (not self.loop and self.index >= len(self.messages))

    def start(self, now_ns: int) -> None:
        """Anchor the schedule: the first message is due at ``now_ns``."""
        self.start_ns = int(now_ns)
        self._last_now = int(now_ns)

    def due_time(self, i: int) -> int:
        """Clock time [ns] at which message ``i`` of the current pass is due."""
        assert self.start_ns is not None
        return self.start_ns + (self.messages[i].t_ns - self.t0)

    def due(self, now_ns: int, lead_ns: int = 0) -> list[RawMessage]:
        """The messages due by ``now_ns + lead_ns`` not handed out yet, in order.

        The schedule is anchored at the first ``now_ns`` (:meth:`start`), not at ``now_ns +
        lead_ns``: with a lead, each message comes that much before its time.
        """
        return [m for _, m in self.due_timed(now_ns, lead_ns)]

    def due_timed(self, now_ns: int, lead_ns: int = 0) -> list[tuple[int, RawMessage]]:
        """As :meth:`due`, each message with the clock time [ns] it is due at."""
        if self.start_ns is None:
            self.start(now_ns)
        assert self.start_ns is not None and self._last_now is not None
        now_ns = int(now_ns)
        if now_ns < self._last_now:  # clock jumped back: keep the remaining relative timing
            self.start_ns -= self._last_now - now_ns
        self._last_now = now_ns
        out: list[tuple[int, RawMessage]] = []
        while not self.done:
            if self.index >= len(self.messages):  # loop: next pass
                self.index = 0
                self.passes += 1
                self.start_ns += self.period_ns
                if self.start_ns + self.period_ns < now_ns:  # far behind: do not burst
                    self.start_ns = now_ns
                continue
            at = self.due_time(self.index)
            if at > now_ns + lead_ns:
                break
            out.append((at, self.messages[self.index]))
            self.index += 1
        return out


def load_playback(
    path: str | Path, topics: Sequence[str] | None = None, *, loop: bool = False, t0_ns: int | None = None
) -> Playback:
    """A :class:`Playback` of a bag's ``topics`` (default: :func:`default_replay_topics`).

    Raises:
        BagError: The bag cannot be read, a topic is not in it, or nothing is left to replay.
    """
    available = bag_topics(path)
    selected = list(topics) if topics else default_replay_topics(available)
    if not selected:
        raise BagError(
            f"bag {str(path)!r} has no input topics to replay (it has {sorted(available)}); "
            "name them with the 'topics' parameter"
        )
    return Playback(read_raw(path, selected), loop=loop, t0_ns=t0_ns)
