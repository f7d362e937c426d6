"""Inputs held until the clock reaches their stamp: lock-step determinism, free of ROS."""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Hashable

HOLD_MAX_AHEAD_NS = 2_000_000_000  # a stamp further ahead of the clock is on another time line
# A stamp further from the input clock, either way, is on another time line (a sim-time bag
# replayed on the wall clock, a capture PC whose clock is not synchronised): the trackers carry
# such an input on from its receipt (core/obstacles.py, core/targets.py).
OTHER_TIME_LINE_NS = HOLD_MAX_AHEAD_NS

HOLD_CAPACITY = 1000  # [messages] held at most; beyond, the earliest is applied at once


def on_input_clock(stamp_ns: int, received_ns: int) -> int:
    """[ns] The time an input's extrapolation counts from.

    Its stamp, or its receipt where the stamp is more than OTHER_TIME_LINE_NS from it
    (another time line).
    """
    return stamp_ns if abs(stamp_ns - received_ns) <= OTHER_TIME_LINE_NS else received_ns


class StampedInbox:
    """Inputs held until the node's clock reaches their header stamp (lock-step sim time).

    A node in lock-step sim time runs its tick for stamp t when the joint state t arrives; an
    input meant for t (stamped t) may arrive just before or just after it, as the executors
    of three processes happen to run. Held here, an input is applied by :meth:`release` at
    the first tick whose clock reaches its stamp, so what the node does depends on the stamps
    alone, provided inputs come early (the ``replay`` node's ``lead``). An input stamped at or
    before the clock, unstamped (0), or more than ``max_ahead_ns`` ahead (another time line:
    nothing to wait for) is applied at once; beyond ``capacity`` held inputs the earliest is
    applied at once. Inputs are applied in stamp order, ties in arrival order. Nothing is
    dropped but exact repeats: an input offered with the ``key`` (its serialised bytes) of one
    still held is the same message again (a replay repeating itself while the clock stands
    still) and is skipped.
    """

    def __init__(self, max_ahead_ns: int = HOLD_MAX_AHEAD_NS, capacity: int = HOLD_CAPACITY) -> None:
        self.max_ahead_ns = int(max_ahead_ns)
        self.capacity = int(capacity)
        self.overflows = 0  # inputs applied early because the inbox was full
        self.repeats = 0  # exact repeats of held inputs skipped
        self._held: list[tuple[int, int, Callable[[], None], Hashable]] = []
        self._keys: set[Hashable] = set()
        self._order = itertools.count()

    def __len__(self) -> int:
        return len(self._held)

    def offer(self, stamp: int, now_ns: int, apply: Callable[[], None], key: Hashable = None) -> None:
        """Apply ``apply`` now, or hold it until :meth:`release` reaches ``stamp`` [ns]."""
        if stamp <= 0 or stamp <= now_ns or stamp - now_ns > self.max_ahead_ns:
            apply()
            return
        if key is not None:
            if key in self._keys:
                self.repeats += 1
                return
            self._keys.add(key)
        heapq.heappush(self._held, (stamp, next(self._order), apply, key))
        if len(self._held) > self.capacity:
            self.overflows += 1
            self._pop()

    def release(self, now_ns: int) -> None:
        """Apply every held input stamped at or before ``now_ns``, in stamp order."""
        while self._held and self._held[0][0] <= now_ns:
            self._pop()

    def flush(self) -> None:
        """Apply everything held (the clock jumped back: the stamps belong to the old run)."""
        while self._held:
            self._pop()

    def _pop(self) -> None:
        _, _, apply, key = heapq.heappop(self._held)
        self._keys.discard(key)
        apply()
