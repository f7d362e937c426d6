"""The sim node's command claim (``command_claim``): one publisher's joint_commands only.

As ros2_control lets one controller claim a command interface, the sim takes
``joint_commands`` from the first publisher whose command arrives, identified by its GID
(:mod:`reldist_ros.nodes.gid_subscription`); commands of any other publisher are refused and
counted (sim/status ``refused_source``) with a throttled warning naming the topic and the GID.
The claim passes to the next publisher once the graph no longer lists the bound one (checked
every SOURCE_CHECK_PERIOD: a controller that stopped is gone at once, one killed when DDS
drops its participant), or once it has been silent for longer than the hold's timeout.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from reldist_ros.nodes.common import WARN_PERIOD

SOURCE_CHECK_PERIOD = 0.2  # [s wall] command_claim: how often the graph is asked whether the source is gone
SOURCE_GRACE = 2.0  # [s wall] a bound source the graph has never listed yet counts as there this long


def gid_text(gid: bytes) -> str:
    """A publisher GID as ``ros2 topic info --verbose`` prints it (hex bytes joined by dots)."""
    return ".".join(f"{b:02x}" for b in gid)


class CommandClaim:
    """Which publisher of ``topic`` the commands are taken from.

    Args:
        node: the sim node (its logger, and the graph's publishers of ``topic``).
        topic: the commands' fully resolved topic name.
        stats: the node's counters (``refused_source`` is counted here).
        silent: [s wall] the hold's timeout now: a source silent for longer is released.
        on_bind: called when a new source is bound (it starts from the measured state).
    """

    def __init__(
        self,
        node: Any,
        topic: str,
        stats: dict[str, int],
        silent: Callable[[], float],
        on_bind: Callable[[], None],
    ) -> None:
        self._node = node
        self._topic = topic
        self._stats = stats
        self._silent = silent
        self._on_bind = on_bind
        self.source: bytes | None = None  # the GID whose commands are taken (None: the next one's)
        self.listed = False  # has the graph listed the bound source yet?
        self._bound_wall = self._heard_wall = 0.0

    def admit(self, gid: bytes) -> bool:
        """Whether a command from publisher ``gid`` is taken (the first publisher binds the claim)."""
        if gid == self.source:
            self._heard_wall = time.monotonic()
        if self.source is None:
            self.source = gid
            self.listed = False
            self._bound_wall = self._heard_wall = time.monotonic()
            self._on_bind()  # a new source starts from the measured state
            self._node.get_logger().info(f"{self._topic}: taking the commands of publisher {gid_text(gid)}")
        elif gid != self.source:
            self._stats["refused_source"] += 1
            self._node.get_logger().warning(
                f"{self._topic}: refused a command from publisher {gid_text(gid)}: "
                f"publisher {gid_text(self.source)} holds the claim (command_claim)",
                throttle_duration_sec=WARN_PERIOD,
            )
            return False
        return True

    def check(self) -> None:
        """Release the claim once its publisher is gone from the graph (every SOURCE_CHECK_PERIOD)."""
        if self.source is None:
            return
        now = time.monotonic()
        # Silent for longer than the hold's timeout: the arm is held anyway, and a publisher
        # that died without a word (SIGKILL) stays in the graph for the DDS lease (~20 s),
        # refusing its restarted controller meanwhile (measured in test_two_hosts).
        silent = self._silent()
        if now - self._heard_wall > max(silent, SOURCE_GRACE):
            why = f"silent for more than {max(silent, SOURCE_GRACE):g} s"
        else:
            gids = {bytes(e.endpoint_gid) for e in self._node.get_publishers_info_by_topic(self._topic)}
            if self.source in gids:
                self.listed = True
                return
            # Not listed: gone, or (just bound) not discovered by the graph yet.
            if not self.listed and now - self._bound_wall < SOURCE_GRACE:
                return
            why = "gone"
        self._node.get_logger().info(
            f"{self._topic}: publisher {gid_text(self.source)} is {why}: "
            "the next publisher's commands are taken"
        )
        self.source = None
