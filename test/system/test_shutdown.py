"""Clean shutdown: SIGINT or SIGTERM to any node, alone or all at once, exits 0 with no traceback.

The cell (sim + controller + scenario, or a replay instead of the scenario) is started as
separate processes, as ``ros2 launch`` would start it, and stopped after a random delay:
often while a process is still importing or building its node, otherwise while the loop runs
(lock-step or real time). Delays count from the moment the executables' own code runs (see
:func:`catches_sigterm` for the instants before it). A launch's Ctrl-C sends SIGINT to every
process at once; a launch that escalates sends SIGTERM. Every process must exit with 0 and
print no traceback. The recorder's bag must be complete (readable without recovery) after
SIGINT. A process still running EXIT_TIMEOUT after its signal fails, with every thread's stack
(SIGUSR1) in the report; since the watchdog of reldist_ros.nodes.shutdown, one stuck in the
teardown of rcl / DDS exits 0 after its grace and is reported as a warning with its stacks
(test/nodes/test_stop_watchdog.py tests the watchdog itself).

Before the fix (rclpy's own signal handlers, KeyboardInterrupt anywhere) stops ended in
``RCLError: Failed to publish: publisher's context is invalid``, a KeyboardInterrupt inside
``deserialize_message`` or, during the imports, a KeyboardInterrupt traceback (exit 1) or
death by SIGTERM (exit -15): run this file against a build of the commit before
"Stop on SIGINT/SIGTERM between callbacks" to see it fail.

RELDIST_SHUTDOWN_ROUNDS sets the number of stops of the loop (default 12: every plan, both
moments, once; CI time is kept for the rest of the suite).
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import time
import warnings
from pathlib import Path

import procs
import pytest

from reldist_ros.bag.reader import read_raw

# realtime: exit delays on the wall clock
pytestmark = [pytest.mark.realtime, pytest.mark.slow]

ROUNDS = int(os.environ.get("RELDIST_SHUTDOWN_ROUNDS", "12"))
EXIT_TIMEOUT = 20.0  # [s] after the signal
LOG_LINE = "[INFO] ["  # a node's first log line: it has been built


def catches_sigterm(pid: int) -> bool:
    """Whether process ``pid`` has a SIGTERM handler: the executable's own code runs.

    Until then (interpreter start-up and the setuptools wrapper's ``importlib.metadata``
    import: tens of ms, 0.6 s seen on a loaded machine) Python's defaults hold, which no
    package can change: SIGINT is a KeyboardInterrupt, SIGTERM kills. Python never catches
    SIGTERM by itself; reldist_ros.entry does first thing.
    """
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
    return bool(caught >> (signal.SIGTERM - 1) & 1)


def wait_started(running: dict[str, procs.Launched], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    for name, p in running.items():
        while not catches_sigterm(p.proc.pid):
            assert p.returncode is None, f"{name} exited with {p.returncode}:\n{p.output()}"
            assert time.monotonic() < deadline, f"{name} installed no SIGTERM handler in {timeout} s"
            time.sleep(0.005)


def cell(kind: str) -> dict[str, tuple[str, dict[str, object]]]:
    """name -> (executable, parameters) of one cell; ``kind``: lockstep | realtime | replay."""
    sim_time = kind != "realtime"
    nodes: dict[str, tuple[str, dict[str, object]]] = {
        "sim": ("sim", {"robot": "lwr", "lockstep": sim_time, "use_sim_time": sim_time}),
        "controller": ("controller", {"robot": "lwr", "use_sim_time": sim_time}),
    }
    if kind == "replay":
        nodes["input"] = ("replay", {"bag": "lwr_s4_unexpected", "use_sim_time": True, "time_origin": "zero"})
    else:
        nodes["input"] = ("scenario", {"scenario": "lwr_s4_unexpected", "use_sim_time": sim_time})
    return nodes


def start(nodes: dict[str, tuple[str, dict[str, object]]]) -> dict[str, procs.Launched]:
    started = {}
    for name, (exe, params) in nodes.items():
        command, env = procs.node_command(exe, params=params)
        started[name] = procs.Launched(command, env=env)
    return started


def wait_built(running: dict[str, procs.Launched], timeout: float = 60.0) -> None:
    for p in running.values():
        p.wait_for(LOG_LINE, timeout=timeout)


def finish(running: dict[str, procs.Launched]) -> dict[str, tuple[int | None, str]]:
    """Wait for every process (SIGKILL after EXIT_TIMEOUT); name -> (exit code, output)."""
    out = {}
    deadline = time.monotonic() + EXIT_TIMEOUT
    for name, p in running.items():
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
            code = p.returncode
        except subprocess.TimeoutExpired:  # still running: a failure, reported below
            code = None
            p.proc.send_signal(signal.SIGUSR1)  # every thread's stack into its output
            time.sleep(0.5)
        p.stop(timeout=1.0)
        out[name] = (code, p.output())
        p.close()
    return out


def problems(results: dict[str, tuple[int | None, str]], label: str) -> list[str]:
    """The failed stops; a stop that the watchdog ended in rcl / DDS teardown is only warned of.

    (That one exits 0 within the grace, as a user's Ctrl-C must, with the stacks in its output.)
    """
    found = []
    for name, (code, output) in results.items():
        if code != 0 or "Traceback" in output:
            found.append(f"{label}: {name} exited with {code}:\n{output[-6000:]}")
        elif "has not finished after" in output:
            message = f"{label}: {name}'s teardown was ended by the watchdog:\n{output[-6000:]}"
            warnings.warn(message, stacklevel=1)
    return found


@pytest.mark.timeout(600)
def test_signals_to_a_cell_in_a_loop_exit_0_without_traceback(domain: int) -> None:
    """ROUNDS stops; the kind of cell, the signal and the moment rotate (seeded)."""
    rng = random.Random(9)
    plans = [
        ("lockstep", "SIGINT to all"),
        ("lockstep", "SIGTERM to all"),
        ("realtime", "SIGINT to all"),
        ("lockstep", "SIGINT to all"),
        ("replay", "SIGINT to all"),
        ("lockstep", "one by one"),
    ]
    failures: list[str] = []
    for i in range(ROUNDS):
        kind, how = plans[i % len(plans)]
        # Even rounds: 0.2-2 s after the executables' code started (often still importing the
        # node modules); odd: after every node is built.
        after_built = i % 2 == 1
        running = start(cell(kind))
        try:
            wait_started(running)
            if after_built:
                wait_built(running)
            delay = rng.uniform(0.2, 2.0)
            time.sleep(delay)
            if how == "one by one":  # the controller alone first, then the others
                running["controller"].proc.send_signal(signal.SIGINT)
                time.sleep(0.3)
                for name in ("input", "sim"):
                    running[name].proc.send_signal(signal.SIGTERM)
            else:
                sig = signal.SIGTERM if how.startswith("SIGTERM") else signal.SIGINT
                for p in running.values():
                    p.proc.send_signal(sig)
        finally:
            results = finish(running)
        label = f"round {i} ({kind}, {how}, {delay:.2f} s after {'built' if after_built else 'start'})"
        failures += problems(results, label)
    assert not failures, f"{len(failures)} of {ROUNDS * 3} stops failed:\n" + "\n".join(failures)


@pytest.mark.timeout(120)
def test_record_bag_is_complete_after_sigint_to_the_whole_cell(domain: int, tmp_path: Path) -> None:
    """A launch's Ctrl-C with the recorder among the nodes: every exit 0, the bag reads as it is."""
    out = tmp_path / "bag"
    nodes = cell("lockstep")
    nodes["record"] = ("record", {"output": str(out), "use_sim_time": True})
    running = start(nodes)
    try:
        wait_built(running)
        running["record"].wait_for("recording /joint_states [", timeout=60.0)
        time.sleep(1.0)
        for p in running.values():
            p.proc.send_signal(signal.SIGINT)
    finally:
        results = finish(running)
    failures = problems(results, "record cell")
    assert not failures, "\n".join(failures)
    assert (out / "metadata.yaml").is_file(), results["record"][1]
    topics = {m.topic for m in read_raw(out)}  # raises on an incomplete bag
    assert "/joint_states" in topics, topics


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _cpu_ticks(pid: int) -> int:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime + stime


def _planner_idle(pid: int, timeout: float = 60.0) -> None:
    """Until the planner child has warmed up and waits for a request (its CPU time stands still)."""
    deadline = time.monotonic() + timeout
    last = -1
    while time.monotonic() < deadline:
        ticks = _cpu_ticks(pid)
        if ticks == last:
            return
        last = ticks
        time.sleep(0.5)
    raise AssertionError(f"the planner process {pid} was still busy after {timeout} s")


@pytest.mark.timeout(180)
@pytest.mark.parametrize("moment", ["waiting", "warming up"])
def test_ctrl_c_to_the_process_group_stops_the_planner_quietly(domain: int, moment: str) -> None:
    """A terminal's Ctrl-C: SIGINT to the whole process group, the controller's planner child
    too (os.killpg; Launched starts the node in a session of its own, so the group is this
    test's). Exit 0, no traceback, and the planner ends with its parent's pipe. Before the
    planner ignored the group's signals this printed the child's KeyboardInterrupt traceback
    from its blocking read (checked by hand: this test failed in both moments)."""
    command, env = procs.node_command("controller", params={"robot": "lwr", "plan_warm": True})
    p = procs.Launched(command, env=env)
    planner = None
    try:
        p.wait_for("planner process starting (plan_warm)", timeout=60.0)
        deadline = time.monotonic() + 30.0
        while not (kids := _children(p.proc.pid)):
            assert time.monotonic() < deadline, "no planner process:\n" + p.output()
            time.sleep(0.05)
        planner = kids[0]
        if moment == "waiting":
            _planner_idle(planner)
        else:
            time.sleep(0.5)  # past the interpreter's start, inside its imports and warm-up
        os.killpg(p.proc.pid, signal.SIGINT)
        code = p.wait(timeout=EXIT_TIMEOUT)
        deadline = time.monotonic() + 5.0
        while Path(f"/proc/{planner}").exists() and "State:\tZ" not in _status(planner):
            assert time.monotonic() < deadline, f"the planner process {planner} outlived its parent"
            time.sleep(0.05)
    finally:
        p.stop(timeout=5.0)
        output = p.output()
        p.close()
    assert code == 0, output
    assert "Traceback" not in output, output
    assert "KeyboardInterrupt" not in output, output


def _status(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return "State:\tZ"  # gone
