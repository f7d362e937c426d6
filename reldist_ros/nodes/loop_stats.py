"""Loop statistics from the hardware side: was each state answered, and how fast.

The sim publishes a state, stamped t; the controller answers with a command stamped t (the
stamp of the state it answers). :class:`LoopStats` matches the two by stamp:

* latency: the wall time from publishing the state to receiving the command that answers
  it, a round trip through both DDS hops and the controller;
* missed cycle: a state no command answered (within KEEP_STAMPS states); a state answered
  after the next one went out still counts as answered (the loop is pipelined), and is
  counted apart as not answered within its period.

No ROS here; times are ``time.perf_counter()`` seconds.
"""

from __future__ import annotations

import math
from collections import OrderedDict, deque
from dataclasses import dataclass

import numpy as np

KEEP_STAMPS = 64  # an answer more than this many states late is not matched (a missed state)


@dataclass(frozen=True)
class LoopSummary:
    """Figures since the last reset."""

    states: int  # states published
    answered: int  # of them answered by a command (at any time)
    in_period: int  # of them answered before the next state was published
    latency_p50: float  # [s] state published -> answering command received
    latency_p99: float  # [s]
    latency_max: float  # [s]

    @property
    def missed_fraction(self) -> float:
        """States no command answered."""
        return 1.0 - self.answered / self.states if self.states else math.nan

    @property
    def in_period_fraction(self) -> float:
        """States answered before the next state was published."""
        return self.in_period / self.states if self.states else math.nan


class LoopStats:
    """Counts and round-trip latencies of state -> command pairs since the last :meth:`reset`."""

    def __init__(self, max_samples: int = 100_000) -> None:
        """Keep at most ``max_samples`` latencies (the most recent)."""
        # stamp -> (publish time, state number) of the states not answered yet
        self._published: OrderedDict[int, tuple[float, int]] = OrderedDict()
        self._seq = 0  # states published so far
        self._seq_at_reset = 0  # states published before the last reset (they no longer count)
        self._current: int | None = None  # stamp of the latest state
        self._latencies: deque[float] = deque(maxlen=max_samples)
        self._answered = self._in_period = 0

    def reset(self) -> None:
        """Start counting anew: only states published from now on count (and their answers)."""
        self._seq_at_reset = self._seq
        self._latencies.clear()
        self._answered = self._in_period = 0

    def state_published(self, stamp_ns: int, t: float) -> None:
        """A state stamped ``stamp_ns`` went out at time ``t``."""
        if stamp_ns == self._current:
            return  # a re-publish of the same state (lock-step waiting)
        self._current = stamp_ns
        self._seq += 1
        self._published[stamp_ns] = (t, self._seq)
        self._published.move_to_end(stamp_ns)
        while len(self._published) > KEEP_STAMPS:
            self._published.popitem(last=False)

    def command_received(self, stamp_ns: int, t: float) -> None:
        """A command answering the state stamped ``stamp_ns`` arrived at time ``t``."""
        entry = self._published.pop(stamp_ns, None)
        if entry is None:
            return  # not ours, or answered already
        sent, seq = entry
        if seq <= self._seq_at_reset or self._seq - seq >= KEEP_STAMPS:
            return  # published before the last reset, or more than KEEP_STAMPS states ago
        self._latencies.append(t - sent)
        self._answered += 1
        if stamp_ns == self._current:
            self._in_period += 1

    def summary(self) -> LoopSummary:
        """Figures since the last reset (NaN latencies before the first answer)."""
        lat = np.fromiter(self._latencies, float) if self._latencies else np.array([math.nan])
        return LoopSummary(
            states=self._seq - self._seq_at_reset,
            answered=self._answered,
            in_period=self._in_period,
            latency_p50=float(np.percentile(lat, 50)),
            latency_p99=float(np.percentile(lat, 99)),
            latency_max=float(np.max(lat)),
        )
