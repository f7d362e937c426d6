"""The stop request's watcher thread and watchdog (reldist_ros.nodes.shutdown), in child processes.

Each child installs the handlers with a short grace, then gets stuck the way a node could: its
main thread in a wait that a signal does not end. Without the watchdog these children would
hang until killed; the test gives them a few seconds.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from reldist_ros.nodes.shutdown import StopRequest

pytestmark = pytest.mark.realtime  # watchdog delays on the wall clock

GRACE = 0.5  # [s] the children's grace
PRELUDE = textwrap.dedent(
    f"""
    import sys, threading, time
    from reldist_ros.nodes.shutdown import install
    stop = install(grace={GRACE})
    print("ready", flush=True)
    """
)


def child(body: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", PRELUDE + textwrap.dedent(body)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    return proc


def stop_and_wait(
    proc: subprocess.Popen[str], sig: int = signal.SIGINT, timeout: float = 8.0
) -> tuple[int, str, float]:
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f"the child did not exit {timeout} s after the signal:\n{out}")
    return proc.returncode, out, time.monotonic() - t0


def test_a_main_thread_stuck_after_the_signal_is_ended_by_the_watchdog_with_its_stacks() -> None:
    # The main thread waits on a lock nobody releases: the Python handler runs, the wait goes on.
    proc = child(
        """
        lock = threading.Lock(); lock.acquire()
        def stuck_here():
            lock.acquire()
        stuck_here()
        """
    )
    code, out, took = stop_and_wait(proc)
    assert code == 1, out  # its work was never closed
    assert f"has not finished after {GRACE:g} s, stuck in the node" in out, out
    assert "stuck_here" in out, out  # the stack says where
    assert GRACE <= took < GRACE + 5.0, took


def test_a_signal_is_seen_while_the_main_thread_never_returns_to_python() -> None:
    # glibc's system() retries its wait on EINTR, in C with the GIL released: Python's own
    # handler never runs. The pipe's watcher still records the request and arms the watchdog.
    proc = child(
        """
        import ctypes
        def seen():
            while not stop.requested:
                time.sleep(0.01)
            print("seen by a thread", flush=True)
        threading.Thread(target=seen, daemon=True).start()
        ctypes.CDLL(None).system(b"exec sleep 9 >/dev/null 2>&1")  # not on our pipe
        """
    )
    code, out, took = stop_and_wait(proc, signal.SIGTERM)
    assert code == 1, out
    assert "seen by a thread" in out and "stop asked by SIGTERM" in out, out
    assert took < GRACE + 5.0, took


def test_the_watchdog_keeps_the_nodes_exit_code_when_only_the_teardown_hangs() -> None:
    proc = child(
        """
        while not stop.requested:
            time.sleep(0.01)
        stop.exit_code = 0  # the node's work is closed; now a teardown that never ends
        threading.Event().wait()
        """
    )
    code, out, _ = stop_and_wait(proc, signal.SIGTERM)
    assert code == 0, out
    assert "stop asked by SIGTERM" in out and "teardown of rcl / DDS" in out, out


@pytest.mark.slow
def test_time_held_by_closing_work_does_not_count_against_the_grace() -> None:
    proc = child(
        f"""
        while not stop.requested:
            time.sleep(0.01)
        with stop.holding():
            time.sleep({4 * GRACE})  # e.g. a bag being closed
        print("closed", flush=True)
        """
    )
    code, out, took = stop_and_wait(proc)
    assert code == 0 and "closed" in out and "has not finished" not in out, out
    assert took >= 4 * GRACE


def test_a_stop_that_finishes_in_time_prints_nothing() -> None:
    proc = child(
        """
        while not stop.requested:
            time.sleep(0.01)
        time.sleep(0.1)
        """
    )
    code, out, _ = stop_and_wait(proc)
    assert code == 0 and out == "", out


def test_a_request_wakes_the_registered_executors_once_each() -> None:
    stop = StopRequest()
    woken: list[str] = []
    stop.add_waker(lambda: woken.append("a"))
    remove_b = stop.add_waker(lambda: woken.append("b"))
    remove_b()
    stop.add_waker(lambda: (_ for _ in ()).throw(RuntimeError("executor gone")))  # ignored
    stop.request(signal.SIGINT)
    assert stop.requested and stop.signum == signal.SIGINT
    assert woken == ["a"]


def test_a_launched_child_goes_when_its_parent_is_killed() -> None:
    """bench.processes.Launched: a benchmark killed with SIGKILL leaves no child running."""
    parent = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import time\n"
            "from reldist_ros.bench.processes import Launched\n"
            "child = Launched(['sleep', '60'])\n"
            "print(child.proc.pid, flush=True)\n"
            "time.sleep(60)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert parent.stdout is not None
    pid = int(parent.stdout.readline())
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 5.0
    while Path(f"/proc/{pid}").exists() and "Z" not in _state(pid):
        assert time.monotonic() < deadline, f"child {pid} still runs 5 s after its parent was killed"
        time.sleep(0.05)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except OSError:
        return "Z"
