"""Clean shutdown on SIGINT and SIGTERM: a stop request that the spin loops check.

rclpy's own signal handlers (installed by ``rclpy.init()``) shut every context down from the
signal and then let Python raise KeyboardInterrupt wherever the main thread happens to be. A
node that is inside a callback at that moment publishes on a dead context
(``RCLError: Failed to publish: publisher's context is invalid``) or gets the
KeyboardInterrupt inside ``deserialize_message``; both end in a traceback. So the nodes start
rclpy with ``SignalHandlerOptions.NO`` and install :func:`install`'s handlers instead, which
only record the request: the spin loop (:func:`spin_until_stopped`) sees it after the callback
in progress returns, stops spinning, and the node is destroyed and the context shut down in
that order, on the main thread. A Python signal handler runs between two bytecodes of the main
thread, so a wait in rcl ends first; the loops wait at most :data:`SPIN_PERIOD` at a time.

The console scripts of the nodes start in :mod:`reldist_ros.entry`, which installs these
handlers before it imports the node module (1-2 s of numpy, pinocchio, PyBullet, rclpy), so
a launch stopped during start-up exits with 0 too. This module imports nothing heavy.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from types import FrameType
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
SPIN_PERIOD = 0.1  # [s] longest wait of a spin loop before it looks at the stop request again


class StopRequest:
    """Set by SIGINT / SIGTERM (or :meth:`request`); never raises in the interrupted code."""

    def __init__(self) -> None:
        """Nothing requested yet; no handler installed."""
        self.signum: int | None = None  # the first signal received, if any
        self.requested = False

    def request(self, signum: int | None = None) -> None:
        """Ask the spin loops to stop (what the signal handlers call)."""
        if not self.requested:
            self.signum = signum
        self.requested = True

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.request(signum)


STOP = StopRequest()  # the process's stop request
_installed = False


def install() -> StopRequest:
    """Install the SIGINT / SIGTERM handlers of :data:`STOP` (once) and return it.

    Only from the main thread (Python's rule for signal handlers); elsewhere nothing is
    installed and :data:`STOP` is returned as it is.
    """
    global _installed
    if not _installed:
        try:
            for sig in SIGNALS:
                signal.signal(sig, STOP._on_signal)
        except ValueError:  # not the main thread
            return STOP
        _installed = True
    return STOP


def spin_until_stopped(
    executor: Any, context: Any, stop: StopRequest, done: Callable[[], bool] | None = None
) -> None:
    """Spin ``executor`` until a stop request, ``done()``, or ``context`` shuts down.

    (A signal handler cannot wake the wait: it runs only once the main thread is back in
    Python, so each wait lasts at most :data:`SPIN_PERIOD`.) Raises whatever a callback
    raises, and rclpy's ExternalShutdownException when the context is shut down from
    elsewhere (a node calling ``context.try_shutdown()``).
    """
    while not stop.requested and context.ok() and not (done is not None and done()):
        executor.spin_once(timeout_sec=SPIN_PERIOD)
