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

A Python signal handler runs only once the main thread is back in Python. Should the main
thread be stuck in native code (a wait in rcl or DDS that never returns), the handler would
never run and the process would hang until SIGKILL; seen once in 90 stops under CI load, with
no traceback to say where. So the C-level handler also writes the signal number to a pipe
(:func:`signal.set_wakeup_fd`), and a watcher thread reading it records the request, wakes the
executor (:meth:`StopRequest.add_waker`) and starts a watchdog: a stop not finished after
:data:`GRACE` seconds (time in :meth:`StopRequest.holding`, e.g. a bag being closed, does not
count) prints every thread's stack with one line saying so, then ends the process: with the
node's own exit code if it had already closed its work (stuck in the teardown of rcl / DDS),
else with 1.
SIGUSR1 prints the stacks at any time (``kill -USR1 <pid>``).
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)
SPIN_PERIOD = 0.1  # [s] longest wait of a spin loop before it looks at the stop request again
GRACE = 10.0  # [s] from the first signal to a forced exit (ros2 launch escalates at 5 s, kills at 10 s)


class StopRequest:
    """Set by SIGINT / SIGTERM (or :meth:`request`); never raises in the interrupted code."""

    def __init__(self) -> None:
        """Nothing requested yet; no handler installed."""
        self.signum: int | None = None  # the first signal received, if any
        self.requested = False
        self.exit_code: int | None = None  # set once the node's work is closed: only rcl / DDS teardown left
        self._wakers: list[Callable[[], None]] = []
        self._held = 0  # :meth:`holding` depth
        self._lock = threading.Lock()

    def request(self, signum: int | None = None) -> None:
        """Ask the spin loops to stop (what the signal handlers call) and wake them."""
        if not self.requested:
            self.signum = signum
        self.requested = True
        for wake in list(self._wakers):
            with contextlib.suppress(Exception):  # an executor already shut down
                wake()

    def add_waker(self, wake: Callable[[], None]) -> Callable[[], None]:
        """Call ``wake()`` on a request (an executor's ``wake``); returns what removes it."""
        self._wakers.append(wake)
        return lambda: self._wakers.remove(wake) if wake in self._wakers else None

    @contextlib.contextmanager
    def holding(self) -> Iterator[None]:
        """A stretch of legitimate work after the request (closing a bag): the watchdog waits."""
        with self._lock:
            self._held += 1
        try:
            yield
        finally:
            with self._lock:
                self._held -= 1

    @property
    def held(self) -> bool:
        """Whether :meth:`holding` is in progress."""
        return self._held > 0

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.request(signum)


def _watch(read_fd: int, stop: StopRequest, grace: float) -> None:
    """The watcher thread: signal numbers from the wakeup pipe; the watchdog after the first."""
    watchdog: threading.Thread | None = None
    while True:
        try:
            data = os.read(read_fd, 64)
        except OSError:
            return
        signums = [b for b in data if b in SIGNALS]
        if not signums:
            continue
        stop.request(signums[0])
        if watchdog is None:
            watchdog = threading.Thread(
                target=_watchdog, args=(stop, grace), name="reldist-stop-watchdog", daemon=True
            )
            watchdog.start()


def _watchdog(stop: StopRequest, grace: float) -> None:
    """End a stop that has not finished within ``grace`` s (time held does not count)."""
    left = grace
    last = time.monotonic()
    while left > 0:
        time.sleep(min(0.1, left))
        now = time.monotonic()
        if not stop.held:
            left -= now - last
        last = now
    name = signal.Signals(stop.signum).name if stop.signum else "a stop request"
    closed = stop.exit_code is not None
    where = "the teardown of rcl / DDS" if closed else "the node (its work is not closed)"
    print(
        f"[ERROR] reldist_ros: the stop asked by {name} has not finished after {grace:g} s, stuck in "
        f"{where}; every thread's stack follows, then the process exits",
        file=sys.stderr,
        flush=True,
    )
    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    sys.stderr.flush()
    os._exit(stop.exit_code if stop.exit_code is not None else 1)


STOP = StopRequest()  # the process's stop request
_installed = False


def install(grace: float = GRACE) -> StopRequest:
    """Install the SIGINT / SIGTERM handlers of :data:`STOP` (once) and return it.

    Also the wakeup pipe and its watcher thread (see the module's text), and SIGUSR1 as a
    dump of every thread's stack. Only from the main thread (Python's rule for signal
    handlers); elsewhere nothing is installed and :data:`STOP` is returned as it is.
    """
    global _installed
    if not _installed:
        try:
            for sig in SIGNALS:
                signal.signal(sig, STOP._on_signal)
            read_fd, write_fd = os.pipe()
            os.set_blocking(write_fd, False)
            signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
        except ValueError:  # not the main thread
            return STOP
        threading.Thread(target=_watch, args=(read_fd, STOP, grace), name="reldist-stop", daemon=True).start()
        with contextlib.suppress(AttributeError, ValueError, RuntimeError):  # no SIGUSR1 on this OS
            faulthandler.register(signal.SIGUSR1, all_threads=True)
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
