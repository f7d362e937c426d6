"""Which joint states the controller node answers, and when (docs/timing.md).

* sim time: a state is answered when its stamp is one period past the state of the previous
  tick (or earlier than it: a restarted clock), so with the lock-step simulator every state
  is answered exactly once, whatever the machine load;
* wall time: a fresh state (not queued: its delay, receipt - stamp, within a period of the
  smallest delay seen lately) stamped at least 0.9 periods after the state of the previous
  tick is answered at once, any state 0.9 periods after that tick; the rest wait for the
  control timer. A state later than ``state_timeout`` beyond the smallest delay is dropped.

No ROS here: stamps and receipts are node-clock nanoseconds, ticks ``time.perf_counter()``
seconds.
"""

from __future__ import annotations


class AnswerPolicy:
    """The node's answer rule and what it needs to remember: the last tick, the usual delay."""

    def __init__(self, sim_time: bool) -> None:
        """The rule of sim time (``sim_time``) or of wall time."""
        self.sim_time = sim_time
        self.last_tick_stamp_ns: int | None = None  # the stamp of the state the last command answered
        self.last_tick_perf = 0.0  # [s perf] when the last tick ran
        self.delay_floor = 2**62  # [ns] the smallest state delay (receipt - stamp) seen lately
        self.state_seq = 0  # joint states accepted
        self.ticked_seq = 0  # the state the last tick answered

    @property
    def unanswered(self) -> bool:
        """Whether a state came after the last tick (the control timer answers it in wall time)."""
        return self.state_seq != self.ticked_seq

    def too_late(self, stamp_ns: int, rx_ns: int, state_timeout: float, period_ns: int) -> int | None:
        """[ns] how late beyond the usual transport a state is, if by more than ``state_timeout`` [s].

        Wall time only (sim time: the stamps are the clock): later than ``state_timeout``
        beyond the smallest delay seen lately (so a clock offset between two hosts does not
        count) is a backlog DDS delivers after a link outage, oldest first: no state to act on
        now. None: the state is on time.
        """
        late = rx_ns - stamp_ns - self.delay_floor
        if not self.sim_time and late > state_timeout * 1e9:
            self.delay_floor += period_ns // 10  # (as for a state answered: it adapts)
            return late
        return None

    def answers(self, stamp_ns: int, rx_ns: int, rx_perf: float, period_ns: int) -> bool:
        """Whether the state of ``stamp_ns`` received at ``rx_ns`` (``rx_perf``) is answered now."""
        last = self.last_tick_stamp_ns
        if self.sim_time:
            return last is None or stamp_ns - last >= period_ns - 1000 or stamp_ns < last
        # A fresh state stamped a period after the last one answered is answered at once,
        # however late its predecessor's tick ran (measured: with the arrival rule alone,
        # 30% of a 500 Hz sim's states went unanswered under load, each a period the arm
        # held still). Fresh: its delay (receipt - stamp) within a period of the smallest
        # delay seen lately; a state that waited in a queue is answered by the arrival
        # rule only, so a controller that falls behind drops states instead of growing a
        # backlog (measured: obstacles reached it 0.45-0.7 s late when it answered them all).
        delay = rx_ns - stamp_ns
        self.delay_floor = min(delay, self.delay_floor + period_ns // 10)
        fresh = (
            last is not None and stamp_ns - last >= 0.9 * period_ns and delay - self.delay_floor < period_ns
        )
        return fresh or rx_perf - self.last_tick_perf >= 0.9 * period_ns * 1e-9

    def ticked(self, now_perf: float) -> None:
        """A tick ran at ``now_perf`` [s perf]: it answered the newest state."""
        self.last_tick_perf = now_perf
        self.ticked_seq = self.state_seq
