"""Real-time settings: ``cpu_affinity`` and ``thread_priority`` (as ros2_control's controller_manager).

Default off (the process as started); ``thread_priority`` runs the executor thread at
SCHED_FIFO and nothing it starts later (SCHED_RESET_ON_FORK: a planner process at SCHED_FIFO
would take a core); ``cpu_affinity`` pins every thread of the process. What the system does
not permit is one warning naming the parameter, and the node runs on. No figure here:
``loop_bench --compare-realtime`` measures what they bring.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import procs
import pytest
import rclpy
from rclpy.parameter import Parameter

from reldist_ros.bench.loop_options import cpu_list
from reldist_ros.core.exceptions import InvalidParameter
from reldist_ros.core.params import CONTROLLER
from reldist_ros.nodes.common import apply_realtime
from reldist_ros.nodes.controller_node import ControllerNode

pytestmark = pytest.mark.realtime  # scheduling and affinity of running processes

T = TypeVar("T")
FIFO = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK


class Log:
    """A logger that keeps the warnings."""

    def __init__(self) -> None:
        self.warnings: list[str] = []

    def warning(self, text: str) -> None:
        self.warnings.append(text)


def in_thread(fn: Callable[[], T]) -> T:
    """``fn()`` in a thread of its own (a policy set there dies with it); its result."""
    out: list[T] = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join(10.0)
    return out[0]


def fifo_permitted() -> bool:
    def attempt() -> bool:
        try:
            os.sched_setscheduler(0, FIFO, os.sched_param(1))  # this thread only, which then ends
        except OSError:
            return False
        return True

    return in_thread(attempt)


def test_the_settings_are_off_by_default_read_only_and_leave_the_scheduler_alone(
    ros_context: rclpy.Context,
) -> None:
    policy, cpus = os.sched_getscheduler(0), os.sched_getaffinity(0)
    node = ControllerNode(context=ros_context, parameter_overrides=[Parameter("markers_rate", value=0.0)])
    try:
        assert node.get_parameter("cpu_affinity").value == [] == node.p["cpu_affinity"]
        assert node.get_parameter("thread_priority").value == 0
        for name in ("cpu_affinity", "thread_priority"):
            assert node.describe_parameter(name).read_only, name
        assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == (policy, cpus)
    finally:
        node.destroy_node()


def test_bad_values_are_configuration_errors(ros_context: rclpy.Context) -> None:
    assert CONTROLLER["cpu_affinity"].check([0, 1]) == [0, 1]
    assert CONTROLLER["thread_priority"].check(80) == 80
    for name, bad in (
        ("thread_priority", 100),
        ("thread_priority", -1),
        ("cpu_affinity", [-1]),
        ("cpu_affinity", [0.5]),
        ("cpu_affinity", [True]),
    ):
        with pytest.raises(InvalidParameter, match=name):
            CONTROLLER[name].check(bad)
    with pytest.raises(InvalidParameter, match="thread_priority"):
        ControllerNode(context=ros_context, parameter_overrides=[Parameter("thread_priority", value=100)])


CHILD = """
import json, os, subprocess, sys, threading
from reldist_ros.nodes.common import apply_realtime

class Log:
    def warning(self, text):
        print(text, file=sys.stderr)

there, done = threading.Event(), threading.Event()
early = threading.Thread(target=lambda: (there.set(), done.wait()))
early.start()
there.wait()
assert apply_realtime(Log(), [], 3) == []
late = []
t = threading.Thread(target=lambda: late.append(os.sched_getscheduler(0)))
t.start()
t.join()
process = subprocess.run([sys.executable, "-c", "import os; print(os.sched_getscheduler(0))"],
                         capture_output=True, text=True, check=True)
print(json.dumps([os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
                  os.sched_getscheduler(early.native_id), late[0], int(process.stdout)]))
done.set()
"""


def test_thread_priority_is_the_process_s_threads_not_what_they_start() -> None:
    if not fifo_permitted():
        pytest.skip("SCHED_FIFO is not permitted here (the warning is tested below)")
    # It sets every thread of the process: in a process of its own, not pytest's.
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    policy, priority, early, late, process = json.loads(out.stdout)
    assert (policy, priority) == (FIFO, 3)
    assert early == FIFO  # a thread that was there (the DDS threads are)
    assert late == process == os.SCHED_OTHER  # started afterwards: the normal scheduler


def test_what_is_not_permitted_is_one_warning_naming_the_parameter(monkeypatch: pytest.MonkeyPatch) -> None:
    cpus = os.sched_getaffinity(0)
    log = Log()
    # No such CPU: the kernel refuses (EINVAL), the process keeps its CPUs.
    assert len(apply_realtime(log, [1023], 0)) == 1
    assert "cpu_affinity=[1023]" in log.warnings[0]
    assert os.sched_getaffinity(0) == cpus

    def refuse(*_: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    log = Log()
    assert apply_realtime(log, [], 50) == log.warnings
    assert len(log.warnings) == 1 and "thread_priority=50" in log.warnings[0]
    assert "not permitted" in log.warnings[0]


def _policies(pid: int) -> dict[int, tuple[int, set[int]]]:
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            out[int(tid)] = (os.sched_getscheduler(int(tid)), os.sched_getaffinity(int(tid)))
    return out


@pytest.mark.parametrize(
    ("executable", "params"),
    [("controller", {"markers_rate": 0.0, "plan_warm": False}), ("sim", {"status_rate": 0.0})],
)
def test_the_nodes_apply_them_to_their_threads_and_stop_cleanly_on_sigterm(
    domain: int, executable: str, params: dict
) -> None:
    permitted = fifo_permitted()
    params = {"cpu_affinity": [0], "thread_priority": 2, **params}
    with procs.running(executable, params=params) as proc:
        proc.wait_for("robot lwr", timeout=60.0)
        pid = proc.proc.pid
        deadline = time.monotonic() + 20.0
        while True:  # the settings come with the node, the log line with them
            threads = _policies(pid)
            if threads.get(pid, (None,))[0] == (FIFO if permitted else os.SCHED_OTHER):
                break
            assert time.monotonic() < deadline, f"{threads}\n{proc.output()}"
            time.sleep(0.05)
        assert all(cpus == {0} for _, cpus in threads.values()), threads
        dds = {tid for tid in threads if Path(f"/proc/{pid}/task/{tid}/comm").read_text().startswith("dds.")}
        assert dds, threads
        for tid in dds:  # the DDS threads that were there when the node started
            assert threads[tid][0] == (FIFO if permitted else os.SCHED_OTHER), (tid, threads)
        if permitted:
            assert os.sched_getparam(pid).sched_priority == 2
        else:
            proc.wait_for("thread_priority=2", timeout=5.0)
        proc.proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15.0) == 0, proc.output()
    assert "Traceback" not in proc.output()


@pytest.mark.slow
def test_an_empty_cpu_list_on_the_command_line_is_the_default(domain: int) -> None:
    # rcl reads `-p cpu_affinity:=[]` as an untyped empty list (None in rclpy), not as [].
    with procs.running("controller", params={"cpu_affinity": [], "markers_rate": 0.0}) as proc:
        proc.wait_for("robot lwr", timeout=60.0)
        assert proc.returncode is None, proc.output()


def test_loop_bench_reads_cpu_lists_as_taskset_does() -> None:
    assert cpu_list("1") == [1]
    assert cpu_list("0,2-3") == [0, 2, 3]
    with pytest.raises(argparse.ArgumentTypeError, match="CPU list"):
        cpu_list("one")
