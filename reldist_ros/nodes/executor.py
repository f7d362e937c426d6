"""The executor the nodes spin in: rclpy's EventsExecutor, or its SingleThreadedExecutor.

``loop_bench --compare-executors lean,events,rclpy`` measured rclpy.experimental's
EventsExecutor against the home-made LeanExecutor this module held before (a single-threaded
executor that kept its wait plan between spins, on rclpy's private API) and against
SingleThreadedExecutor, in alternating rounds on the same loaded 2-core machine: the
EventsExecutor did best in every round (1 kHz: median 544 commands/s answered in time vs 306
for LeanExecutor and 267 for SingleThreadedExecutor; round trip p50 1.4 vs 6.3 vs 11.4 ms).
LeanExecutor was not measurably better, so it is gone.

The EventsExecutor is experimental and behaves differently from SingleThreadedExecutor in
corners the nodes do not use (test/nodes/test_executor.py lists them): an exception raised in a
subscription callback is logged and swallowed, not raised from ``spin_once``; a subscription
destroyed in a callback still delivers the messages already queued; guard conditions; and
coroutine callbacks (one crashed the process). ``RELDIST_EXECUTOR=rclpy`` switches every
node to SingleThreadedExecutor.
"""

from __future__ import annotations

import os

from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor

EXECUTOR_KINDS = ("events", "rclpy")
DEFAULT_EXECUTOR = "events"


def make_executor(context: Context | None = None, kind: str | None = None) -> Executor:
    """An executor of ``kind`` (default: RELDIST_EXECUTOR, else :data:`DEFAULT_EXECUTOR`).

    ``events``: rclpy.experimental.EventsExecutor; ``rclpy``: rclpy's SingleThreadedExecutor.

    Raises:
        ValueError: ``kind`` is none of :data:`EXECUTOR_KINDS`.
    """
    kind = kind or os.environ.get("RELDIST_EXECUTOR") or DEFAULT_EXECUTOR
    if kind == "rclpy":
        return SingleThreadedExecutor(context=context)
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    raise ValueError(f"RELDIST_EXECUTOR / executor kind {kind!r} is not one of {EXECUTOR_KINDS}")
