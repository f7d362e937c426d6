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

KEEP_STAMPS = 64  # unanswered states remembered (an answer older than this is not matched)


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


class LoopStats:
    """Counts and round-trip latencies of state -> command pairs since the last :meth:`reset`."""

    def __init__(self, max_samples: int = 100_000) -> None:
        """Keep at most ``max_samples`` latencies (the most recent)."""
        self._published: OrderedDict[int, float] = OrderedDict()  # stamp -> publish time
        self._current: int | None = None  # stamp of the latest state
        self._latencies: deque[float] = deque(maxlen=max_samples)
        self._states = self._answered = self._in_period = 0

    def reset(self) -> None:
        """Start counting anew (pending states can still be answered)."""
        self._latencies.clear()
        self._states = self._answered = self._in_period = 0

    def state_published(self, stamp_ns: int, t: float) -> None:
        """A state stamped ``stamp_ns`` went out at time ``t``."""
        if stamp_ns == self._current:
            return  # a re-publish of the same state (lock-step waiting)
        self._current = stamp_ns
        self._states += 1
        self._published[stamp_ns] = t
        while len(self._published) > KEEP_STAMPS:
            self._published.popitem(last=False)

    def command_received(self, stamp_ns: int, t: float) -> None:
        """A command answering the state stamped ``stamp_ns`` arrived at time ``t``."""
        sent = self._published.pop(stamp_ns, None)
        if sent is None:
            return  # not ours, answered already, or too old
        self._latencies.append(t - sent)
        self._answered += 1
        if stamp_ns == self._current:
            self._in_period += 1

    def summary(self) -> LoopSummary:
        """Figures since the last reset (NaN latencies before the first answer)."""
        lat = np.fromiter(self._latencies, float) if self._latencies else np.array([math.nan])
        return LoopSummary(
            states=self._states,
            answered=min(self._answered, self._states),
            in_period=min(self._in_period, self._states),
            latency_p50=float(np.percentile(lat, 50)),
            latency_p99=float(np.percentile(lat, 99)),
            latency_max=float(np.max(lat)),
        )
