"""Write rosbag2 bags (MCAP storage) through rosbags, with flushes that bound the loss on SIGKILL.

Two entry points:

- :class:`BagWriter` takes raw CDR bytes, one ``(topic, cdr, t_ns)`` at a time; the record node
  feeds it the bytes of its ``raw=True`` subscriptions unchanged.
- :func:`write_bag` takes rosbags message objects (``typestore.types[msgtype](...)``), serializes
  them with the typestore (``serialize_cdr``) and writes a whole bag; it makes the shipped input
  bags and the bags of the tests.

Format. A bag is a folder ``<name>/`` holding ``<name>.mcap`` and, once closed,
``metadata.yaml`` (rosbag2 metadata version 9, as written by Jazzy's rosbag2, storage
identifier ``mcap``). Type names, message definitions and RIHS01 type hashes come from
``get_typestore(Stores.ROS2_JAZZY)`` (never ``Stores.LATEST``, which is another distribution);
each connection stores its offered QoS profiles, in the MCAP channel metadata and in
``metadata.yaml``.

Flushing. rosbags' MCAP writer (``rosbags.rosbag2.storage_mcap.McapWriter``, rosbags 0.11.9)
keeps the current chunk in an in-memory ``BytesIO`` and writes it to the file only when the
chunk exceeds 1 MiB (``2**20`` bytes, not configurable); the file itself is a buffered
``open('xb')`` with Python's default 8 KiB buffer; the summary and footer are written by
``close()`` only. At the rates of this system (a few kB/s) a chunk would stay in memory for
minutes, and a SIGKILL would lose all of it, schemas and channels included (they are written
into the first chunk). :meth:`BagWriter.flush` therefore closes the pending chunk (if it holds
at least one message) and flushes the file buffer to the operating system; the record node
calls it every :data:`FLUSH_PERIOD` = 0.5 s (steady clock). A SIGKILL then loses at most the
messages received in the last 0.5 s (plus the one executor tick it takes to run the timer);
what is on disk is a sequence of complete chunks, possibly followed by one partial record,
which :func:`reldist_ros.bag.reader.recover` turns back into a complete bag. Data handed to the
OS survives the death of the process; ``fsync`` (surviving a power cut) is not done. Small
chunks cost about 100 bytes of index each, i.e. ~200 B/s.

The flush relies on two internals of rosbags' ``McapWriter`` (``chunk`` and ``close_chunk()``),
pinned by the tests; the rosbags ``Writer`` is otherwise used as documented.

A writer must be opened, written and closed on one thread.
"""

from __future__ import annotations

import functools
import math
import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Final, Literal

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from reldist_ros.core.exceptions import ReldistError

BAG_VERSION: Final[Literal[9]] = 9  # rosbag2 metadata version written by Jazzy
STORAGE_ID = "mcap"  # storage_identifier in metadata.yaml
FLUSH_PERIOD = 0.5  # [s] period of BagWriter.flush() in the record node

INFINITE_NS = 2**63 - 1  # [ns] rmw's "infinite" duration (deadline, lifespan, lease)


class BagError(ReldistError):
    """A bag cannot be written or read (names the path and the reason)."""


class UnknownMessageTypeError(BagError):
    """A message type is not in the ROS 2 Jazzy typestore of rosbags."""

    def __init__(self, msgtype: str, topic: str | None = None) -> None:
        self.msgtype = msgtype
        self.topic = topic
        where = f" (topic {topic!r})" if topic else ""
        super().__init__(
            f"message type {msgtype!r}{where} is not in the ROS 2 Jazzy typestore of rosbags; "
            "only the standard interface packages (std_msgs, sensor_msgs, geometry_msgs, "
            "visualization_msgs, diagnostic_msgs, rosgraph_msgs, ...) can be recorded"
        )


@functools.cache
def jazzy_typestore() -> Typestore:
    """The rosbags typestore of ROS 2 Jazzy (one shared instance)."""
    return get_typestore(Stores.ROS2_JAZZY)


def message_class(msgtype: str, typestore: Typestore | None = None) -> Any:
    """The rosbags message class of ``msgtype`` (e.g. ``"geometry_msgs/msg/PoseStamped"``).

    Raises:
        UnknownMessageTypeError: The type is not in the typestore.
    """
    store = typestore or jazzy_typestore()
    try:
        return store.types[msgtype]
    except KeyError:
        raise UnknownMessageTypeError(msgtype) from None


def qos_time(ns: int) -> QosTime:
    """A rosbags QoS duration from nanoseconds (``INFINITE_NS`` stays rmw's infinite)."""
    ns = max(0, min(int(ns), INFINITE_NS))
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def make_qos(
    *,
    depth: int = 10,
    reliable: bool = True,
    transient_local: bool = False,
) -> Qos:
    """A rosbags QoS profile (keep last ``depth``; deadline, lifespan, lease infinite)."""
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        durability=QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        deadline=qos_time(INFINITE_NS),
        lifespan=qos_time(INFINITE_NS),
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=qos_time(INFINITE_NS),
        avoid_ros_namespace_conventions=False,
    )


class _FlushingMcapWriter(McapWriter):
    """rosbags' MCAP storage writer with an explicit flush (see the module docstring)."""

    def flush(self) -> None:
        """Write the pending chunk (if it holds a message) and hand the file buffer to the OS."""
        if self.chunk.msgs:
            self.close_chunk()
        self.bio.flush()

    def close(self, version: int, metadata: str) -> None:
        """Write the summary; a last chunk without messages gets a valid (empty) time range."""
        if not self.chunk.msgs and self.chunk.bio.tell():  # only schemas / channels in it
            t_ns = self.message_end_time if self.message_start_time <= self.message_end_time else 0
            self.chunk.message_start_time = self.chunk.message_end_time = t_ns
        super().close(version, metadata)


class _Rosbag2Writer(Writer):
    """rosbags' rosbag2 ``Writer`` whose MCAP storage is :class:`_FlushingMcapWriter`."""

    def __init__(self, path: Path, compress: bool = False) -> None:
        super().__init__(path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self.STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _FlushingMcapWriter}
        if compress:  # zstd MCAP chunks, as rosbag2's mcap storage presets write them
            self.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)


class BagWriter:
    """A rosbag2 MCAP bag written from raw CDR bytes, one connection per topic.

    Example::

        with BagWriter("runs/demo") as bag:
            bag.add_topic("/target", "geometry_msgs/msg/PoseStamped")
            bag.write("/target", cdr_bytes, t_ns)

    Args:
        path: The bag folder; it must not exist (a bag is never overwritten).
        typestore: Typestore for message definitions and hashes; default: ROS 2 Jazzy.
        compress: zstd-compress the MCAP chunks (rosbag2 and rosbags read them as they are);
            a camera's clouds, NaN where no depth, shrink some twentyfold.

    Raises:
        BagError: ``path`` exists already.
    """

    def __init__(
        self, path: str | Path, *, typestore: Typestore | None = None, compress: bool = False
    ) -> None:
        self.path = Path(path)
        self.typestore = typestore or jazzy_typestore()
        if self.path.exists():
            raise BagError(f"output {str(self.path)!r} exists already; not overwriting it")
        self._writer = _Rosbag2Writer(self.path, compress)
        self._connections: dict[str, Any] = {}  # topic -> rosbags Connection
        self._msgtypes: dict[str, str] = {}  # topic -> msgtype
        self.counts: dict[str, int] = {}  # topic -> messages written
        self._open = False

    @property
    def mcap_path(self) -> Path:
        """The MCAP file inside the bag folder."""
        return self.path / f"{self.path.name}.mcap"

    @property
    def is_open(self) -> bool:
        """Whether the bag is open for writing."""
        return self._open

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> message type of every connection added so far."""
        return dict(self._msgtypes)

    def open(self) -> BagWriter:
        """Create the bag folder and the MCAP file.

        Raises:
            BagError: The folder exists already or cannot be created.
        """
        try:
            self._writer.open()
        except WriterError as err:
            raise BagError(f"cannot create bag {str(self.path)!r}: {err}") from None
        except OSError as err:
            raise BagError(f"cannot create bag {str(self.path)!r}: {err.strerror}") from None
        self._open = True
        return self

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Add a connection for ``topic`` (type name, definition and RIHS01 hash from the store).

        Args:
            topic: Fully qualified topic name, e.g. ``"/cell/joint_states"``.
            msgtype: ROS 2 type name, e.g. ``"sensor_msgs/msg/JointState"``.
            qos: The QoS profiles offered by the publishers of the topic.

        Raises:
            UnknownMessageTypeError: The type is not in the typestore.
            BagError: The bag is not open, or the topic was added with another type.
        """
        self._check_open()
        if topic in self._msgtypes:
            if self._msgtypes[topic] != msgtype:
                raise BagError(f"topic {topic!r} is in the bag as {self._msgtypes[topic]!r}, not {msgtype!r}")
            return
        if msgtype not in self.typestore.fielddefs:
            raise UnknownMessageTypeError(msgtype, topic)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(qos)
        )
        self._msgtypes[topic] = msgtype
        self.counts[topic] = 0

    def write(self, topic: str, cdr: bytes | memoryview, t_ns: int) -> None:
        """Write one serialized message (CDR bytes, unchanged) received at ``t_ns`` [ns]."""
        self._check_open()
        try:
            connection = self._connections[topic]
        except KeyError:
            raise BagError(f"topic {topic!r} was not added to bag {str(self.path)!r}") from None
        self._writer.write(connection, int(t_ns), cdr)
        self.counts[topic] += 1

    def flush(self) -> None:
        """Put every message written so far into the file, as complete MCAP chunks."""
        if self._open and self._writer.storage is not None:
            storage = self._writer.storage
            assert isinstance(storage, _FlushingMcapWriter)
            storage.flush()

    def close(self) -> None:
        """Write the MCAP summary and footer and ``metadata.yaml``; idempotent."""
        if not self._open:
            return
        self._open = False
        self._writer.close()

    def abort(self) -> None:
        """Close the file without summary or metadata (the bag needs :func:`recover`)."""
        if self._open:
            self._open = False
            self._writer.abort()

    def _check_open(self) -> None:
        if not self._open:
            raise BagError(f"bag {str(self.path)!r} is not open")

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def write_bag(
    path: str | Path,
    messages: Iterable[tuple[str, Any, int]],
    *,
    qos: dict[str, Sequence[Qos]] | None = None,
    typestore: Typestore | None = None,
) -> dict[str, int]:
    """Write a bag from ``(topic, message, t_ns)`` triples of rosbags message objects.

    The type of each topic is the ``__msgtype__`` of its first message; each message is
    serialized with ``typestore.serialize_cdr``. Make messages with :func:`message_class`,
    e.g. ``message_class("std_msgs/msg/Float64")(data=1.0)``.

    Args:
        path: The bag folder to create (must not exist).
        messages: The messages, in any order; ``t_ns`` [ns] is the log (receive) time.
        qos: Offered QoS profiles per topic; default: reliable, volatile, keep last 10.
        typestore: Default: ROS 2 Jazzy.

    Returns:
        The number of messages written per topic.

    Raises:
        BagError: The folder exists, a message is not a rosbags message, a topic changes type,
            or a time is not a finite non-negative integer.
    """
    store = typestore or jazzy_typestore()
    qos = qos or {}
    bag = BagWriter(path, typestore=store).open()
    try:
        _write_all(bag, messages, qos, store)
    except BaseException:
        bag.abort()
        shutil.rmtree(bag.path, ignore_errors=True)  # created by this call: no partial bag left
        raise
    bag.close()
    return dict(bag.counts)


def _write_all(
    bag: BagWriter,
    messages: Iterable[tuple[str, Any, int]],
    qos: dict[str, Sequence[Qos]],
    store: Typestore,
) -> None:
    for topic, msg, t_ns in messages:
        msgtype = getattr(msg, "__msgtype__", None)
        if not isinstance(msgtype, str):
            raise BagError(
                f"message on {topic!r} is a {type(msg).__name__}, not a rosbags message "
                "(make it with reldist_ros.bag.writer.message_class)"
            )
        if (isinstance(t_ns, float) and not math.isfinite(t_ns)) or int(t_ns) < 0:
            raise BagError(f"message on {topic!r} has an invalid time {t_ns!r} [ns]")
        bag.add_topic(topic, msgtype, qos.get(topic, (make_qos(),)))
        bag.write(topic, store.serialize_cdr(msg, msgtype), int(t_ns))
