"""A system run: sim + controller + (scenario | bag replay) + recorder, each its own process.

Each executable is found where ``ros2 run`` finds it (:mod:`reldist_ros.bench.processes`),
with its own ROS_DOMAIN_ID (unless one is set) and localhost-only discovery. The recorder and
(in lock-step) the input start first, the controller last; in real time the input starts once
the controller is up; the run ends when the input stream does.
:class:`Monitor` listens in for a progress line. There is no ``launch`` package here, so this
is the launch file of the demo, the benchmarks and the system tests.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Float64

from reldist_ros.bench.processes import Launched, ros_command
from reldist_ros.core.config import load_robot
from reldist_ros.nodes.record_node import DEFAULT_TOPICS as RUN_TOPICS

START_TIMEOUT = 60.0  # [s wall] for the recorder to subscribe to the input topics
CONTROLLER_START_TIMEOUT = 120.0  # [s wall] real time: for the controller to come up
CONTROLLER_UP = "waiting for "  # its control timer's first line (mode WAITING): it spins
# Lock-step: a late answer (a loaded machine) waits this long before the sim moves on alone.
SIM_DEFAULTS = {
    "lockstep_timeout": 5.0,
}
# The paper's experiments start with their targets known: the controller answers its first
# state with them (not with the held pose of an idle arm), so that every run starts alike.
CONTROLLER_DEFAULTS = {"initial_target": "wait"}
REPLAY_LEAD = 0.5  # [s sim] the replay publishes this early; at lock-step speed 0.1-0.3 s of wall


def input_topics(robot: str) -> tuple[str, ...]:
    """The topics a scenario publishes for ``robot``: its targets and the obstacles."""
    return (*(t.topic for t in load_robot(robot).targets), "obstacles")


def _figure(status: dict[str, str], key: str, scale: float, width: int, digits: int) -> str:
    """``status[key]`` times ``scale``, formatted; a dash while the controller has not said it."""
    try:
        value = float(status[key]) * scale
    except (KeyError, ValueError):
        return "-".rjust(width)
    return "-".rjust(width) if math.isnan(value) else f"{value:{width}.{digits}f}"


@dataclass
class Run:
    """One system run: what was started and where it recorded."""

    bag: Path
    robot: str
    procs: dict[str, Launched] = field(default_factory=dict)
    wall_time: float = 0.0  # [s]
    ok: bool = False

    def output(self, name: str) -> str:
        """Output of process ``name`` (for error messages)."""
        p = self.procs.get(name)
        return p.output() if p else ""


def default_output(label: str) -> Path:
    """runs/<label>_<YYYYmmdd_HHMMSS> under the current directory."""
    return Path("runs") / f"{label}_{datetime.now().strftime('%Y%m%d_%H%M%S')}"


def isolated_env(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment for the children: localhost-only DDS and a domain of their own."""
    out = dict(os.environ)
    out.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 101))
    out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out.setdefault("PYTHONUNBUFFERED", "1")
    if env:
        out.update(env)
    return out


def run_system(
    robot: str,
    bag: Path,
    *,
    scenario: str | None = None,
    replay: Path | None = None,
    realtime: bool = False,
    topics: Sequence[str] = RUN_TOPICS,
    controller_params: Mapping[str, Any] | None = None,
    sim_params: Mapping[str, Any] | None = None,
    env: Mapping[str, str] | None = None,
    timeout: float = 300.0,
    progress: Callable[[str], None] | None = None,
    extra: Sequence[tuple[str, str, Mapping[str, Any]]] = (),
    ros_args: Mapping[str, Sequence[str]] | None = None,
) -> Run:
    """Run sim + controller + (scenario | replay) + record until the input stream ends.

    ``extra``: (name, executable, parameters) of more processes, started before the
    controller (the camera and the perception node); ``ros_args``: more ``--ros-args`` of a
    process by name (remappings). Returns the :class:`Run`; ``run.ok`` is False if the input
    did not end by itself within ``timeout`` wall seconds or a process died.
    """
    if (scenario is None) == (replay is None):
        raise ValueError("give exactly one of scenario or replay")
    bag = Path(bag)
    if bag.exists():
        raise FileExistsError(f"output {bag} exists; not overwriting it")
    bag.parent.mkdir(parents=True, exist_ok=True)
    env = isolated_env(env)
    sim_time = not realtime
    run = Run(bag=bag, robot=robot)
    t_start = time.monotonic()

    def start(name: str, exe: str, params: Mapping[str, Any]) -> None:
        more = (ros_args or {}).get(name, ())
        run.procs[name] = Launched(ros_command(exe, *more, params=params), env=env)

    try:
        # The recorder and the input first, the controller last: in lock-step, sim time
        # stands at 0 until the controller answers, so nothing the input publishes is lost to a
        # recorder that has not subscribed yet.
        start("record", "record", {"topics": list(topics), "output": str(bag), "use_sim_time": sim_time})
        start("sim", "sim", {"robot": robot, "lockstep": sim_time, **SIM_DEFAULTS, **(sim_params or {})})

        def start_input() -> None:
            if scenario is not None:
                start("input", "scenario", {"scenario": scenario, "robot": robot, "use_sim_time": sim_time})
                return
            params = {"bag": str(replay), "use_sim_time": sim_time, "time_origin": "zero"}
            if sim_time:  # lock-step: inputs arrive early and act at their stamps (deterministic)
                params["lead"] = REPLAY_LEAD
            start("input", "replay", params)

        if sim_time:  # (sim time stands at 0 until the controller answers: the input may go first)
            start_input()
        # The targets and the sim's state must be in the bag from their first message (the
        # report's time origin is the first joint state; obstacles come at 50 Hz). In lock-step
        # nothing is lost by waiting: sim time stands at 0 until the controller answers.
        targets = {t.topic for t in load_robot(robot).targets}
        first = targets | {"joint_states", "sim/clearance"}

        def recording(which: set[str]) -> None:
            for t in (t for t in topics if t.lstrip("/") in which):
                run.procs["record"].wait_for(f"recording /{t.lstrip('/')} [", timeout=START_TIMEOUT)

        recording(first if sim_time else first - targets)
        for name, exe, more_params in extra:
            start(name, exe, {"use_sim_time": sim_time, **more_params})
        start(
            "controller",
            "controller",
            {"robot": robot, "use_sim_time": sim_time, **CONTROLLER_DEFAULTS, **(controller_params or {})},
        )
        if not sim_time:
            # Real time: the input's clock runs from its start, so it starts once the controller
            # is up (its control timer spins; the bags' lead-in then covers its first states).
            # On a loaded machine the controller took longer than the 15 s lead-in to come up
            # beside a camera and a perception node, and the case began without it.
            try:
                run.procs["controller"].wait_for(CONTROLLER_UP, timeout=CONTROLLER_START_TIMEOUT)
            except AssertionError:  # it died or hung: run.ok stays False, its output says why
                return run
            start_input()
            recording(targets)  # (the replay's first 10 ms of lead-in, the target held, may be lost)
        monitor = Monitor(env, sim_time) if progress else None
        deadline = time.monotonic() + timeout
        last = 0.0
        while run.procs["input"].returncode is None:
            dead = [n for n, p in run.procs.items() if n != "input" and p.returncode is not None]
            if dead or time.monotonic() > deadline:
                break
            if monitor is not None and progress is not None and time.monotonic() - last >= 1.0:
                last = time.monotonic()
                progress(monitor.line())
            time.sleep(0.05)
        if monitor is not None:
            monitor.close()
        run.ok = run.procs["input"].returncode == 0
    finally:
        # The recorder first, so that it closes the bag while the others still publish.
        for name in ("input", "record", "controller", "sim", *(e[0] for e in extra)):
            if name in run.procs:
                run.procs[name].stop(timeout=10.0)
        run.wall_time = time.monotonic() - t_start
    return run


class Monitor:
    """A small in-process node that listens to the run for the progress line."""

    def __init__(self, env: Mapping[str, str], sim_time: bool) -> None:
        """Start a node on its own context and thread, in the children's domain."""
        os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("reldist_demo_monitor", context=self.context)
        if sim_time:
            self.node.set_parameters([rclpy.parameter.Parameter("use_sim_time", value=True)])
        self.status: dict[str, str] = {}
        self.min_clearance = math.inf
        self.clearance = math.inf
        self.node.create_subscription(DiagnosticArray, "reldist/status", self._on_status, 10)
        self.node.create_subscription(Float64, "sim/clearance", self._on_clearance, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop:
            self.executor.spin_once(timeout_sec=0.1)

    def _on_status(self, msg: Any) -> None:
        if msg.status:
            self.status = {kv.key: kv.value for kv in msg.status[0].values}

    def _on_clearance(self, msg: Any) -> None:
        self.clearance = msg.data
        self.min_clearance = min(self.min_clearance, msg.data)

    def line(self) -> str:
        """One progress line."""
        t = self.node.get_clock().now().nanoseconds * 1e-9
        s = self.status
        clear = "none" if math.isinf(self.clearance) else f"{self.clearance * 1e3:6.1f} mm"
        return (
            f"t = {t:6.2f} s  tip error {_figure(s, 'goal_error_m', 1e3, 7, 2)} mm  clearance {clear}  "
            f"obstacles {s.get('obstacles', '-'):>2}  edges(obs) {s.get('edges_obstacle', '-'):>3}  "
            f"step {_figure(s, 'step_time_us', 1.0, 6, 0)} us"
        )

    def close(self) -> None:
        """Stop the thread and the node."""
        self._stop = True
        self._thread.join(timeout=2.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
