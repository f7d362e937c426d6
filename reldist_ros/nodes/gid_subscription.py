"""A raw subscription whose callback also gets the GID of the message's publisher.

ros2_control lets one controller claim a command interface; the sim does the same with its
``joint_commands`` (``sim_node``), and so must know who published each command. rclcpp's
``MessageInfo`` carries ``publisher_gid``; rclpy's does not in Jazzy (rclpy 7.1.6 gives
``source_timestamp``, ``received_timestamp`` and the two sequence numbers only; the field came
to Rolling with ros2/rclpy#1466, June 2025). So this subscription takes its messages itself,
through rcl's C API (``rcl_take_serialized_message``, via ctypes, on the rcl subscription that
rclpy created), which fills in the whole ``rmw_message_info_t``.

It is an rclpy :class:`~rclpy.waitable.Waitable`: both executors the nodes use
(SingleThreadedExecutor and the EventsExecutor) wait on its one subscription and call
:meth:`take_data` and :meth:`execute` on the executor thread. The callback gets
``(data: bytes, gid: bytes)``: the CDR bytes, as a ``raw=True`` subscription gives them, and
the publisher's 16-byte GID, as :meth:`rclpy.node.Node.get_publishers_info_by_topic` lists it
(``endpoint_gid``).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Any

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.type_support import check_is_valid_msg_type
from rclpy.waitable import NumberOfEntities, Waitable

GID_SIZE = 16  # RMW_GID_STORAGE_SIZE in Jazzy (rmw/types.h); endpoint_gid has as many bytes
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401  # nothing to take
INITIAL_CAPACITY = 1024  # [bytes] the take grows the buffer when a message needs more


class _Allocator(ctypes.Structure):  # rcutils_allocator_t
    _fields_ = [
        ("allocate", ctypes.c_void_p),
        ("deallocate", ctypes.c_void_p),
        ("reallocate", ctypes.c_void_p),
        ("zero_allocate", ctypes.c_void_p),
        ("state", ctypes.c_void_p),
    ]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t = rcl_serialized_message_t
    _fields_ = [
        ("buffer", ctypes.POINTER(ctypes.c_uint8)),
        ("buffer_length", ctypes.c_size_t),
        ("buffer_capacity", ctypes.c_size_t),
        ("allocator", _Allocator),
    ]


class _Gid(ctypes.Structure):  # rmw_gid_t
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [
        ("source_timestamp", ctypes.c_int64),
        ("received_timestamp", ctypes.c_int64),
        ("publication_sequence_number", ctypes.c_uint64),
        ("reception_sequence_number", ctypes.c_uint64),
        ("publisher_gid", _Gid),
        ("from_intra_process", ctypes.c_bool),
    ]


class _Rcl:
    """The three C functions, from the libraries rclpy has loaded already."""

    def __init__(self) -> None:
        rcl = ctypes.CDLL("librcl.so")
        rcutils = ctypes.CDLL("librcutils.so")
        self.take = rcl.rcl_take_serialized_message
        self.take.argtypes = [
            ctypes.c_void_p,  # const rcl_subscription_t *
            ctypes.POINTER(_Uint8Array),
            ctypes.POINTER(_MessageInfo),
            ctypes.c_void_p,  # rmw_subscription_allocation_t * (NULL)
        ]
        self.take.restype = ctypes.c_int
        self.default_allocator = rcutils.rcutils_get_default_allocator
        self.default_allocator.argtypes = []
        self.default_allocator.restype = _Allocator
        self.init = rcutils.rcutils_uint8_array_init
        self.init.argtypes = [ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        self.init.restype = ctypes.c_int
        self.fini = rcutils.rcutils_uint8_array_fini
        self.fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        self.fini.restype = ctypes.c_int


_RCL: _Rcl | None = None


def _rcl() -> _Rcl:
    global _RCL
    if _RCL is None:
        _RCL = _Rcl()
    return _RCL


class GidSubscription(Waitable):
    """A raw subscription on ``topic`` calling ``callback(data, publisher_gid)`` per message."""

    def __init__(
        self,
        node: Node,
        msg_type: Any,
        topic: str,
        callback: Callable[[bytes, bytes], None],
        qos: QoSProfile,
        callback_group: CallbackGroup | None = None,
    ) -> None:
        """Create the rcl subscription on ``node`` and add this waitable to the node."""
        super().__init__(callback_group or node.default_callback_group)
        self._rcl = _rcl()
        check_is_valid_msg_type(msg_type)  # imports the type support, as create_subscription does
        with node.handle:
            self._sub = _rclpy.Subscription(node.handle, msg_type, topic, qos.get_c_qos_profile())
        self.callback = callback
        self.topic_name: str = self._sub.get_topic_name()
        self._index: int | None = None
        self._buffer = _Uint8Array()
        allocator = self._rcl.default_allocator()
        ret = self._rcl.init(ctypes.byref(self._buffer), INITIAL_CAPACITY, ctypes.byref(allocator))
        if ret != RCL_RET_OK:
            raise MemoryError("rcutils_uint8_array_init failed")
        self._info = _MessageInfo()
        self._node = node
        self._destroyed = False
        node.add_waitable(self)

    def get_publisher_count(self) -> int:
        """The number of publishers matched now."""
        with self._sub:
            return int(self._sub.get_publisher_count())

    def destroy(self) -> None:
        """Remove it from the node and free the rcl subscription and the buffer (once)."""
        if self._destroyed:
            return
        self._destroyed = True
        self._node.remove_waitable(self)
        self._sub.destroy_when_not_in_use()
        if self._buffer.buffer:
            self._rcl.fini(ctypes.byref(self._buffer))

    # ----------------------------------------------------------------- Waitable
    def __enter__(self) -> None:
        self._sub.__enter__()

    def __exit__(self, t: Any, v: Any, tb: Any) -> None:
        self._sub.__exit__(t, v, tb)

    def get_num_entities(self) -> NumberOfEntities:
        """One subscription."""
        return NumberOfEntities(num_subs=1)

    def add_to_wait_set(self, wait_set: Any) -> None:
        """Add the subscription to ``wait_set``."""
        self._index = wait_set.add_subscription(self._sub)

    def is_ready(self, wait_set: Any) -> bool:
        """Whether the subscription has a message in ``wait_set``."""
        return self._index is not None and bool(wait_set.is_ready("subscription", self._index))

    def take_data(self) -> tuple[bytes, bytes] | None:
        """One message and its publisher's GID, or None if there was none."""
        with self._sub:
            ret = self._rcl.take(
                self._sub.pointer, ctypes.byref(self._buffer), ctypes.byref(self._info), None
            )
        if ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            return None
        if ret != RCL_RET_OK:
            raise RuntimeError(f"rcl_take_serialized_message on {self.topic_name} failed ({ret})")
        data = ctypes.string_at(self._buffer.buffer, self._buffer.buffer_length)
        return data, bytes(self._info.publisher_gid.data)

    def take_waiting(self) -> None:
        """Call the callback on every message waiting now, outside the executor's turn.

        For a node that must see what has arrived before it acts on the time (the sim's drive
        before its physics catches up with the wall clock). The executor's own later turn for
        a message taken here finds nothing (``take_data`` None) and does nothing.
        """
        while (taken := self.take_data()) is not None:
            self.callback(*taken)

    async def execute(self, taken: tuple[bytes, bytes] | None) -> None:
        """The callback, on the executor thread."""
        if taken is not None:
            self.callback(*taken)
