"""The chain of a reaction (reldist/chain): from an obstacle input to the command that avoids it.

At the onset of avoidance (a command obstacles shaped, core.controller.is_avoiding, after
CHAIN_QUIET_NS without one) the controller node publishes, on the node clock [ns], the header
stamp and receipt of the newest obstacle input, the stamp and receipt of the state answered
and the command's publication, with the step time, the law and the safety layer's status.
``safety_bench`` reads it for the stages of its latency. No ROS here.
"""

from __future__ import annotations

from typing import Any

from reldist_ros.core.command import Command
from reldist_ros.core.controller import is_avoiding

CHAIN_QUIET_NS = 100_000_000  # [ns] reldist/chain: a new onset of avoidance after this long without


class ReactionChain:
    """The newest obstacle input and state receipt, and a reaction's onset waiting to be published."""

    def __init__(self) -> None:
        """No input seen, no reaction yet."""
        self.obstacle_rx: tuple[int, int] | None = None  # newest obstacle input (header stamp, receipt) [ns]
        self.state_rx_ns = 0  # [ns] the receipt of the state being answered
        self._avoided_ns = -(10**18)  # stamp of the last command that avoided
        self.pending: dict[str, Any] | None = None  # a reaction's onset, published after its command

    def note(self, cmd: Command, published_ns: int, law: str) -> None:
        """Keep the chain of a command that starts avoiding (published after it, on reldist/chain).

        A command avoids when obstacles shaped it (core.controller.is_avoiding). The chain, on
        the node clock [ns]: the header stamp and receipt of the newest obstacle input, the
        stamp and receipt of the state answered, the command's publication.
        """
        r = cmd.step
        avoiding = is_avoiding(r, law)
        # An onset: avoiding after CHAIN_QUIET_NS without (the safety QP's active set comes and
        # goes from one period to the next while a hand stays near: one episode, one chain).
        onset = avoiding and cmd.stamp_ns - self._avoided_ns > CHAIN_QUIET_NS
        if avoiding:
            self._avoided_ns = cmd.stamp_ns
        if onset and self.obstacle_rx is not None:
            self.pending = {
                "obstacle_stamp_ns": self.obstacle_rx[0],
                "obstacle_receipt_ns": self.obstacle_rx[1],
                "state_stamp_ns": cmd.stamp_ns,
                "state_receipt_ns": self.state_rx_ns,
                "command_ns": published_ns,
                "step_us": r.compute_time * 1e6 if r is not None else 0.0,
                "law": law,
                "safety": r.safety.status if r is not None and r.safety is not None else "",
            }

    def take(self) -> dict[str, Any] | None:
        """The onset waiting to be published (None: none), now taken."""
        chain, self.pending = self.pending, None
        return chain
