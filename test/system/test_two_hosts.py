"""The controller on one computer, the robot's hardware node on another, over DDS as users deploy it.

Two network namespaces joined by a veth pair (test/netns.py) stand in for the two computers:
host A runs ``sim`` (the LWR in real time, not lock-step), host B runs ``controller``. DDS is
Fast DDS over UDPv4 only (no shared memory, which would join the hosts through /dev/shm
whatever the link does), discovering by unicast initial peers, ROS_AUTOMATIC_DISCOVERY_RANGE
=SUBNET, on a domain of this run. A tiny rclpy pub/sub crosses the link first.

A process cannot change namespace mid-run, so the test's hands are test/two_hosts_peer.py,
one on each host: on B it publishes the pen target (the LWR's home tip (0.55, 0, 0.25) m, then
+-5 cm in y at up to 5 cm/s, pen axis down) and records the states B gets; on A it records
the states the sim publishes and the commands sent to the sim's host. They are best-effort
readers, so that they take no part in DDS's repairs after a cut, and keep DDS's own reception
and source timestamps, on CLOCK_MONOTONIC, which the namespaces share. When the sim holds and
when it has commands again, and when the controller answers states again, come from the
nodes' own log lines (their wall-clock stamps, on the same clock).

Checks:

1. the loop runs across the link: commands answer the sim's states, the pen follows the target;
2. the link is cut for 3 s (``ip link set <veth> down`` on A: tc netem is not everywhere)
   while the target moves: the arm stops within the sim's ``command_timeout`` of the last
   command it received (plus a little transport) and stays put (velocity 0, positions
   constant) while cut;
3. the link comes back: DDS delivers states again and the controller answers the first it
   sees; its answer reaches the sim at once, or right behind the holds the controller sent
   while cut, which DDS repairs first (the loop topics are reliable, in order); both bounded,
   the figures printed; the pen follows again;
4. the controller is SIGKILLed, then started again: the same.

``test_no_acceleration_step_at_resume`` checks that the commands at each resume stay within
the robot's acceleration limits (``RobotModel.a_max``), as the strict sim does too, and that
the sim refused none of them from the cut or kill to a second after the resume (a refusal in
the steady running between, of a command that came late, is counted: at most one). It
found three faults of the boundary, now fixed: states and commands of a DDS backlog
delivered after the cut were acted on (the controller drops states later than state_timeout,
the sim answers to states older than command_timeout); and the claim of a SIGKILLed
controller held for the DDS lease (~20 s), refusing its restart (it lapses after 2 s of
silence).

Both nodes run as a lab deploys them, with ros2_control's real-time practice: SCHED_FIFO
(``thread_priority``: the sim 60, the controller 50, controller_manager's default). On this
2-core machine at a load of 7-8 (other work), with the normal scheduler the sim refused 7-11
commands a run (answers 10-25 ms late); with these priorities 0-1, in the same hour.

Run with ``-s`` for the measured figures. Needs root and iproute2 (``ip netns``); skipped,
with the reason, where either is missing.
"""

from __future__ import annotations

import os
import re
import signal
import sys
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import netns
import numpy as np
import pytest

from reldist_ros.bench.processes import Launched, NotBuiltError, ros_command
from reldist_ros.core.config import load_robot
from reldist_ros.core.params import SIM
from reldist_ros.core.robot import RobotModel

# realtime: real time across the link: outages, resumes, late commands
pytestmark = [pytest.mark.realtime, pytest.mark.slow, pytest.mark.timeout(240)]

PEER = Path(__file__).resolve().parents[1] / "two_hosts_peer.py"
ROBOT = "lwr"
SIM_PARAMS = SIM.resolve(load_robot(ROBOT).sim)
COMMAND_TIMEOUT = float(SIM_PARAMS["command_timeout"])  # [s] the sim holds after this long
CONTROL_PERIOD = float(SIM_PARAMS["control_period"])  # [s] a command's ramp

# Scenario [s]
TARGET_DELAY = 1.0  # the target moves this long after the first command at the sim
LOOP_TIME = 4.0  # the target moves this long before the cut
CUT_TIME = 3.0
SETTLE_TIME = 1.5  # after a resume, before the pen is asked to follow again
FOLLOW_TIME = 1.5  # the pen is asked to follow for this long
KILLED_TIME = 1.0  # the controller stays dead this long

# Bounds
STOP_MARGIN = 0.1  # [s] transport and a busy machine, beyond command_timeout
STILL_SPEED = 0.01  # [rad/s] the arm is still below this, on every joint
STILL_SPREAD = 1e-3  # [rad] and its positions spread at most this much while still
# [s] the controller answers a state again -> the answer at the sim: ~0.1 s, and after a cut
# DDS repairs the controller's holds first (0.1-0.4 s measured)
RESUME_MAX = 1.0
RECONNECT_MAX = 6.0  # [s] link up -> states and commands flow again (reliable repair; heartbeats 3 s)
RESTART_MAX = 30.0  # [s] controller started again -> it answers a state and the sim has its commands
ANSWERED_MIN = 0.5  # fraction of the sim's states that the controller answers in a running loop
TIP_MEDIAN_MM = 5.0  # [mm] median pen tip error while following (a busy machine stalls the sim)
ACCEL_WINDOW = 1.0  # [s] after each resume, the commands checked against a_max
MAX_STEADY_REFUSALS = 1  # strict-limit refusals away from the outages (late commands; load-dependent)
ACCEL_TOLERANCE = 1.01  # rounding in a limiter that works on its own period
SIM_PRIORITY = 60  # SCHED_FIFO (thread_priority) of the sim: the drive's side first
CONTROLLER_PRIORITY = 50  # and of the controller (ros2_control controller_manager's default)


# --- the hosts ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Hosts:
    link: netns.Link
    env: dict[str, dict[str, str]]  # host name -> environment additions of its processes
    probe: dict[str, str]  # host name -> what its pub/sub probe printed


def peer_env(extra: dict[str, str]) -> dict[str, str]:
    """``extra``, and PYTHONPATH so that the peer script imports this reldist_ros."""
    import reldist_ros

    root = str(Path(reldist_ros.__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH", "")
    return {**extra, "PYTHONPATH": root + (os.pathsep + path if path else "")}


@pytest.fixture(scope="module")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Hosts]:
    reason = netns.unavailable()
    if reason is not None:
        print(f"\ntest_two_hosts skipped: {reason}")
        pytest.skip(reason)
    try:
        for exe in ("sim", "controller"):
            ros_command(exe)
    except NotBuiltError as exc:
        pytest.fail(str(exc))
    tmp = tmp_path_factory.mktemp("two_hosts")
    domain_id = 1 + (os.getpid() + zlib.crc32(__name__.encode())) % 101
    with netns.two_hosts() as link:
        env = {
            h.name: peer_env(netns.dds_env(netns.fastdds_profile(h, other, tmp), domain_id))
            for h, other in ((link.a, link.b), (link.b, link.a))
        }
        # A tiny pub/sub first: each side hears the other, over UDP only.
        probes = {
            h.name: Launched(h.command([sys.executable, str(PEER), "probe", h.name]), env=env[h.name])
            for h in (link.a, link.b)
        }
        try:
            for p in probes.values():
                p.wait(timeout=40.0)
        finally:
            for p in probes.values():
                p.stop()
                p.close()
        out = {name: p.output() for name, p in probes.items()}
        for name, p in probes.items():
            assert p.returncode == 0, f"{name}'s probe heard nothing across the link:\n{out[name]}"
        print(f"\nhosts {link.a.name} {link.a.address} (sim) <-> {link.b.name} {link.b.address} (controller)")
        for name, text in out.items():
            print(f"  probe on {name}: {text.strip().splitlines()[-1]}")
        yield Hosts(link, env, out)


def test_a_tiny_pub_sub_crosses_the_link(hosts: Hosts) -> None:
    a, b = hosts.link.a.name, hosts.link.b.name
    assert f"heard {b!r}" in hosts.probe[a] and f"heard {a!r}" in hosts.probe[b]
    for text in hosts.probe.values():
        assert "shared memory: none" in text, text
    for extra in hosts.env.values():
        assert extra["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"


# --- the run --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Stream:
    """One topic as one host received it."""

    t: np.ndarray  # (n,) [s] CLOCK_MONOTONIC at arrival (DDS reception)
    sent: np.ndarray  # (n,) [s] CLOCK_MONOTONIC when its writer sent it
    stamp: np.ndarray  # (n,) [ns] header stamp
    q: np.ndarray  # (n, nv) [rad]
    dq: np.ndarray  # (n, nv) [rad/s]

    @classmethod
    def load(cls, data: dict[str, np.ndarray], topic: str) -> Stream:
        """``topic``'s arrays of a peer's recording, in order of arrival."""
        order = np.argsort(data[f"{topic}_t"], kind="stable")
        return cls(*(data[f"{topic}_{k}"][order] for k in ("t", "sent", "stamp_ns", "q", "dq")))

    def between(self, t0: float, t1: float) -> np.ndarray:
        return (self.t >= t0) & (self.t < t1)

    def last_before(self, t: float) -> int:
        """Index of the last arrival before ``t``."""
        i = int(np.searchsorted(self.t, t)) - 1
        assert i >= 0, f"nothing arrived before {t:.3f}"
        return i


@dataclass(frozen=True)
class Received:
    """What one host received (and, on B, the targets it sent)."""

    states: Stream
    commands: Stream | None  # B records none
    target_t: np.ndarray  # (k,) [s]
    target_xyz: np.ndarray  # (k, 3) [m]
    moving_from: float  # [s] the target's start

    @classmethod
    def load(cls, path: Path) -> Received:
        data = dict(np.load(path))
        return cls(
            Stream.load(data, "joint_states"),
            Stream.load(data, "joint_commands") if "joint_commands_t" in data else None,
            data["target_t"],
            data["target_xyz"],
            float(data["target_moving_from"]),
        )


@dataclass(frozen=True)
class Outage:
    """The link cut, or the controller dead: from ``begin`` (cut/kill) to ``end`` (restored/started)."""

    name: str
    begin: float  # [s] the ip command started / the SIGKILL
    begun: float  # [s] the ip command returned / the process gone
    end: float  # [s] the ip command to restore the link started / the controller started again
    ready: float  # [s] that ip command returned / the new controller's node exists


@dataclass(frozen=True)
class Run:
    a: Received  # on the sim's host
    b: Received  # on the controller's host
    outages: tuple[Outage, Outage]
    start: float  # [s] the first process started
    realtime_offset: float  # [s] CLOCK_REALTIME - CLOCK_MONOTONIC (the logs' clock)
    first_command: float  # [s] the first command at the sim
    end: float  # [s] the end of the scenario
    outputs: dict[str, str]
    runtime: float  # [s] of the scenario

    def logged(self, node: str, after: float, *starts: str) -> float:
        """When ``node`` ("sim", "controller") first logged a message starting so after ``after``."""
        for t, message in self.logs[node]:
            if t > after and message.startswith(starts):
                return t
        raise AssertionError(f"the {node} logged none of {starts} after {after:.3f}:\n{self.outputs}")

    @property
    def logs(self) -> dict[str, list[tuple[float, str]]]:
        """The sim's and the controllers' log lines: (CLOCK_MONOTONIC [s], message)."""
        text = {"sim": self.outputs["sim"], "controller": "".join(self.outputs[k] for k in CONTROLLERS)}
        return {k: log_lines(v, self.realtime_offset) for k, v in text.items()}


CONTROLLERS = ("controller (killed)", "controller")
_LOG = re.compile(r"^\[\w+\] \[(\d+\.\d+)\] \[[\w.]+\]: (.*)$", re.MULTILINE)


def log_lines(text: str, realtime_offset: float) -> list[tuple[float, str]]:
    """A node's log lines (rcutils' default format: its time is CLOCK_REALTIME) on CLOCK_MONOTONIC."""
    return [(float(t) - realtime_offset, message) for t, message in _LOG.findall(text)]


_ARRIVAL = re.compile(r"^joint_commands at (\d+\.\d+)", re.MULTILINE)


def commands_seen(peer: Launched) -> list[float]:
    """Arrival times the peer printed: the first joint_commands and each after a pause."""
    return [float(t) for t in _ARRIVAL.findall(peer.output())]


def wait_commands_after(peer: Launched, t: float, timeout: float, *others: Launched) -> float:
    """Block until ``peer`` prints joint_commands arriving after ``t``; that arrival time."""
    deadline = time.monotonic() + timeout
    while True:
        later = [x for x in commands_seen(peer) if x > t]
        if later:
            return later[0]
        for p in (peer, *others):
            assert p.returncode is None, f"{p.command[:6]} exited with {p.returncode}:\n{p.output()[-3000:]}"
        assert time.monotonic() < deadline, f"no joint_commands within {timeout} s:\n" + "\n".join(
            p.output()[-2000:] for p in (peer, *others)
        )
        time.sleep(0.02)


ANSWERING = re.compile(r"\]: (tracking|holding the first measured pose)")


def wait_answering(controller: Launched, seen: int, timeout: float, *others: Launched) -> float:
    """Block until ``controller`` logs that it answers states (tracking, or holding the first
    pose) for the ``seen + 1``-th time; when this process saw it."""
    deadline = time.monotonic() + timeout
    while len(ANSWERING.findall(controller.output())) <= seen:
        for p in (controller, *others):
            assert p.returncode is None, f"{p.command[:6]} exited with {p.returncode}:\n{p.output()[-3000:]}"
        assert time.monotonic() < deadline, (
            f"the controller did not answer within {timeout} s:\n"
            + "\n".join(p.output()[-2000:] for p in (controller, *others))
        )
        time.sleep(0.01)
    return time.monotonic()


def resumed_at(peer: Launched, since: float, answering: float, *others: Launched) -> float:
    """By when the sim has fresh commands again, after an outage that ended at ``since``.

    The following is judged from the first fresh command at the sim on, not from the
    controller's log (``answering``, when this process saw it say so): on a busy machine the
    first commands to arrive may be the controller's held backlog, the fresh ones up to
    RESUME_MAX later, and the scenario must run SETTLE_TIME + FOLLOW_TIME past them.
    """
    arrived = wait_commands_after(peer, since, RESUME_MAX + 10.0, *others)
    return max(answering, arrived) + RESUME_MAX


def sleep_until(t: float) -> None:
    time.sleep(max(0.0, t - time.monotonic()))


@pytest.fixture(scope="module")
def run(hosts: Hosts, tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The scenario, once for the module's tests: loop, cut, link back, controller killed and back."""
    link, env = hosts.link, hosts.env
    a, b = link.a, link.b
    tmp = tmp_path_factory.mktemp("two_hosts_run")
    records = {h.name: tmp / f"{h.name}.npz" for h in (a, b)}

    def controller() -> Launched:
        return Launched(
            b.command(
                ros_command("controller", params={"robot": ROBOT, "thread_priority": CONTROLLER_PRIORITY})
            ),
            env=env[b.name],
        )

    start = time.monotonic()
    peer_a = Launched(a.command([sys.executable, str(PEER), "record", str(records[a.name])]), env=env[a.name])
    peer_b = Launched(
        # The states only: the sim's host records the commands (and four 500 Hz streams in Python
        # are a load on a 2-core machine).
        b.command(
            [sys.executable, str(PEER), "record", str(records[b.name]), "--target", str(TARGET_DELAY)]
            + ["--topics", "joint_states"]
        ),
        env=env[b.name],
    )
    sim = Launched(
        a.command(
            ros_command("sim", params={"robot": ROBOT, "lockstep": False, "thread_priority": SIM_PRIORITY})
        ),
        env=env[a.name],
    )
    ctl = controller()
    outputs: dict[str, str] = {}
    try:
        first = wait_commands_after(peer_a, 0.0, 90.0, sim, ctl, peer_b)
        peer_b.wait_for("recording", timeout=30.0)
        peer_b.proc.send_signal(signal.SIGUSR1)  # the target moves TARGET_DELAY s from now
        moving_from = time.monotonic() + TARGET_DELAY
        for name, p in (("sim", sim), ("controller", ctl)):  # `ip netns exec` execs them: same pid
            fastdds, shm = netns.dds_mappings(p.proc.pid)
            assert fastdds and not shm, (
                f"the {name} (pid {p.proc.pid}): Fast DDS {fastdds}, shared memory {shm}"
            )
        sleep_until(moving_from + LOOP_TIME)

        answering = len(ANSWERING.findall(ctl.output()))
        cut = time.monotonic()
        link.set_up(False)  # the cable of the sim's computer pulled
        cut_done = time.monotonic()
        sleep_until(cut + CUT_TIME)
        restore = time.monotonic()
        link.set_up(True)
        restored = time.monotonic()
        back = wait_answering(ctl, answering, RECONNECT_MAX + 5.0, sim, peer_a, peer_b)
        sleep_until(resumed_at(peer_a, restore, back, sim, ctl, peer_b) + SETTLE_TIME + FOLLOW_TIME)

        kill = time.monotonic()
        ctl.proc.send_signal(signal.SIGKILL)  # the controller process only, as a crash
        ctl.proc.wait(timeout=10.0)
        killed = time.monotonic()
        ctl.stop()  # whatever it started (its planner process) goes too
        outputs["controller (killed)"] = ctl.output()
        ctl.close()
        sleep_until(kill + KILLED_TIME)
        restart = time.monotonic()
        ctl = controller()
        ctl.wait_for("robot lwr:", timeout=RESTART_MAX, poll=0.01)  # its node exists
        started = time.monotonic()
        back = wait_answering(ctl, 0, RESTART_MAX, sim, peer_a, peer_b)
        sleep_until(resumed_at(peer_a, restart, back, sim, ctl, peer_b) + SETTLE_TIME + FOLLOW_TIME)
        end = time.monotonic()
    finally:
        for p in (ctl, sim, peer_a, peer_b):
            p.stop(timeout=10.0)
            p.close()
        outputs |= {"controller": ctl.output(), "sim": sim.output(), "peer A": peer_a.output()}
        outputs["peer B"] = peer_b.output()
        for name, text in outputs.items():  # (kept with the records, for a failure's reader)
            (tmp / f"{re.sub(r'[^a-z]+', '_', name).strip('_')}.log").write_text(text)
    for name in ("peer A", "peer B"):
        assert "wrote " in outputs[name], outputs[name]
    runtime = time.monotonic() - start
    return Run(
        Received.load(records[a.name]),
        Received.load(records[b.name]),
        (
            Outage("link cut", cut, cut_done, restore, restored),
            Outage("controller killed", kill, killed, restart, started),
        ),
        start,
        time.time() - time.monotonic(),
        first,
        end,
        outputs,
        runtime,
    )


# --- analysis -------------------------------------------------------------------------------
_MODEL: RobotModel | None = None


def model() -> RobotModel:
    global _MODEL
    if _MODEL is None:
        _MODEL = RobotModel(load_robot(ROBOT))
    return _MODEL


@dataclass(frozen=True)
class Following:
    """The pen tip against the target over a window of the sim's states."""

    median_mm: float  # [mm] tip error
    mean_mm: float
    max_mm: float
    target_range_mm: float  # [mm] how far the target moved in y
    answered: float  # fraction of the sim's states answered

    def __str__(self) -> str:
        return (
            f"{self.answered:.0%} of the sim's states answered; pen tip error "
            f"{self.median_mm:.2f} mm median, {self.mean_mm:.2f} mean, {self.max_mm:.1f} max; "
            f"the target over {self.target_range_mm:.0f} mm in y"
        )


def following(run: Run, t0: float, t1: float) -> Following:
    """Pen tip vs target over the sim's states arriving in [t0, t1)."""
    s = run.a.states
    m = s.between(t0, t1)
    assert m.sum() > 50, f"only {m.sum()} states in [{t0:.2f}, {t1:.2f})"
    tip = model().point_index("pen_tip")
    tips = np.array([model().compute(q).positions[tip] for q in s.q[m]])  # (n, 3) [m]
    b = run.b
    target = np.stack([np.interp(s.t[m], b.target_t, b.target_xyz[:, k]) for k in range(3)], axis=1)
    e = np.linalg.norm(tips - target, axis=1) * 1e3  # (n,) [mm]
    answered = float(np.isin(s.stamp[m], run.a.commands.stamp).mean())
    return Following(
        float(np.median(e)), float(e.mean()), float(e.max()), float(np.ptp(target[:, 1]) * 1e3), answered
    )


@dataclass(frozen=True)
class Recovery:
    """One outage, as the hosts saw it."""

    last_command: float  # [s] the last command the sim's host received before the outage
    gap: float  # [s] from it to the next
    stop: float  # [s] last command -> the arm still for good (until the outage ended)
    held_speed: float  # [rad/s] the largest joint speed while still
    held_spread: float  # [rad] the largest spread of a joint's position while still
    hold_said: float  # [s] last command -> the sim logs that it holds (command_timeout)
    reconnect: float  # [s] link up / controller started -> the controller answers a state
    commands_back: float  # [s] link up / controller started -> the sim has commands again
    resume: float  # [s] the controller answers a state -> that answer at the sim
    fresh: int  # index in run.a.commands of the first command answering a state sent afterwards


def recovery(run: Run, out: Outage) -> Recovery:
    """Stop, hold and resume around ``out``, from the recordings and the nodes' logs."""
    states, commands = run.a.states, run.a.commands
    i = commands.last_before(out.end)
    last, next_ = commands.t[i], commands.t[i + 1]
    # Still for good: the first state after which every state is, until the outage ends (the
    # link up, the new controller started: nothing can reach the sim before).
    m = (states.t > last) & (states.t < out.end)
    speed = np.abs(states.dq[m]).max(axis=1)  # (n,) [rad/s]
    moving = np.flatnonzero(speed >= STILL_SPEED)
    k = 0 if moving.size == 0 else moving[-1] + 1
    assert k < speed.size, f"{out.name}: the arm never came to rest (last speed {speed[-1]:.3f} rad/s)"
    still = np.flatnonzero(m)[k:]
    # The first state the controller sees again is the first it answers (after a pause in the
    # states it answers the next at once): it logs its mode then (stale input / waiting ->
    # tracking, or holding the first pose) and sends the answer. The sim logs when it has
    # commands again. After a cut the first to come are the holds the controller sent while
    # cut (the loop topics are reliable, delivered in order: DDS repairs them first); an answer
    # sent before they came reaches the sim right behind them, one sent after at once.
    answered = run.logged("controller", out.end, "tracking", "holding the first measured pose")
    back = run.logged("sim", out.end, "joint_commands are back")
    # The first command answering a state the sim sent after the outage (not its backlog, nor
    # one of the controller's holds, which carry the stamp of the last state it had).
    sent_after = states.stamp[states.sent > out.end]
    fresh = np.flatnonzero((commands.t > out.end) & np.isin(commands.stamp, sent_after))
    assert fresh.size, f"{out.name}: no command answered a state sent after the outage"
    return Recovery(
        last_command=last,
        gap=next_ - last,
        stop=states.t[still[0]] - last,
        held_speed=float(speed[k:].max()),
        held_spread=float(np.ptp(states.q[still], axis=0).max()),
        hold_said=run.logged("sim", last, "no joint_commands for") - last,
        reconnect=answered - out.end,
        commands_back=back - out.end,
        resume=max(back, answered) - answered,
        fresh=int(fresh[0]),
    )


def resume_accelerations(run: Run, rec: Recovery) -> tuple[np.ndarray, bool]:
    """(n, nv) [rad/s^2] the accelerations the commands ask for in ACCEL_WINDOW after a resume,
    as the strict sim judges them (core/limits.command_fault); and whether the first is there.

    From the first command answering a state the sim sent after the outage, in the order they
    arrived: each against the one before it over their stamp difference, or over a control
    period where the stamps do not advance (a hold answers the last state again: the sim's
    rule). The first against the state it answers over one period (the ramp from the arm the
    sim held still), unless that state is moving already: the recorder discovered the new
    controller's publisher after the sim did and missed the start of its ramp (False; the sim
    judged those commands, and refusals are checked from its log).
    """
    c, s = run.a.commands, run.a.states
    r = rec.fresh
    window = np.flatnonzero((c.t >= c.t[r]) & (c.t < c.t[r] + ACCEL_WINDOW))
    window = window[np.argsort(c.t[window], kind="stable")]
    dq = c.dq[window]  # (n, nv)
    dt = np.diff(c.stamp[window]) * 1e-9
    dt[dt <= 0.0] = CONTROL_PERIOD
    rest = np.diff(dq, axis=0) / dt[:, None]
    j = np.flatnonzero(s.stamp == c.stamp[r])
    assert j.size, "the sim's host has no record of the state the first fresh command answers"
    if np.abs(s.dq[j[0]]).max() >= STILL_SPEED:
        return rest, False
    first = (dq[0] - s.dq[j[0]]) / CONTROL_PERIOD
    return np.vstack([first, rest]), True


def around_peak(run: Run, rec: Recovery, k: int, joint: int, whole: bool) -> str:
    """The commands around row ``k`` of resume_accelerations (and what the controller logged then)."""
    c = run.a.commands
    r = rec.fresh
    window = np.flatnonzero((c.t >= c.t[r]) & (c.t < c.t[r] + ACCEL_WINDOW))
    window = window[np.argsort(c.t[window], kind="stable")]
    i = k if whole else k + 1  # the command of row k
    lines = []
    for w in window[max(0, i - 4) : i + 3]:
        lines.append(
            f"  arrived {c.t[w] - c.t[r]:+.4f} s, stamp {(c.stamp[w] - c.stamp[r]) * 1e-6:+9.3f} ms, "
            f"dq[{joint}] {c.dq[w, joint]:+.4f} rad/s" + ("  <- peak" if w == window[i] else "")
        )
    before = np.flatnonzero((c.t < c.t[r]) & (c.t > c.t[r] - 0.1))
    st = run.a.states
    for w in before[-6:]:
        sent = st.sent[st.stamp == c.stamp[w]]
        lines.append(
            f"  before: arrived {c.t[w] - c.t[r]:+.4f} s, stamp {(c.stamp[w] - c.stamp[r]) * 1e-6:+9.3f} ms, "
            f"state sent {sent[0] - c.t[r] if sent.size else float('nan'):+.4f} s, "
            f"dq[{joint}] {c.dq[w, joint]:+.4f} rad/s"
        )
    t_peak = c.t[window[i]]
    logs = run.logs
    lines += [
        f"  {who} {t - t_peak:+.3f} s: {m}"
        for who in ("controller", "sim")
        for t, m in logs[who]
        if abs(t - t_peak) < 0.3
    ]
    return "\n".join(lines)


# --- the tests ------------------------------------------------------------------------------
def test_the_loop_runs_across_the_link_stops_when_cut_and_resumes(run: Run) -> None:
    """Checks 1-4: the loop, the link cut and back, the controller killed and back."""
    assert "Traceback" not in "".join(run.outputs.values()), "\n".join(run.outputs.values())
    assert "SCHED_FIFO not permitted" not in "".join(run.outputs.values())  # (deployed real-time)
    cut, kill = run.outages
    print(
        f"\nscenario {run.runtime:.1f} s: the first command at the sim {run.first_command - run.start:.1f} s "
        f"after the start; {run.a.states.t.size} states and {run.a.commands.t.size} commands at the sim"
    )

    slower = run.outputs["sim"].count("the simulation runs slower than real time")
    stale = sum(run.outputs[k].count("stale input") for k in CONTROLLERS)
    print(
        f"a busy machine: the sim ran slower than real time {slower} times, "
        f"the controller's input went stale {stale} times (the cut and the kill: 2)"
    )

    # 1. The loop across the link: commands answer the sim's states, the pen follows.
    loop = following(run, run.b.moving_from + 0.5, cut.begin)
    print(f"loop: {loop}")
    assert loop.answered >= ANSWERED_MIN
    assert loop.target_range_mm > 40.0  # the target did move
    assert loop.median_mm < TIP_MEDIAN_MM

    for out, follow_until in ((cut, kill.begin), (kill, run.end)):
        rec = recovery(run, out)
        what, back = ("cut", "the link came up") if out is cut else ("kill", "the restart")
        print(
            f"{out.name}: the last command {rec.last_command - out.begin:+.3f} s after the {what} began "
            f"({out.begun - out.begin:.3f} s for it), the next {rec.gap:.2f} s later; the arm still "
            f"{rec.stop * 1e3:.0f} ms after the last command, the sim holding by command_timeout "
            f"({COMMAND_TIMEOUT:g} s) at {rec.hold_said * 1e3:.0f} ms; held within {rec.held_spread:.1e} rad "
            f"at <= {rec.held_speed:.1e} rad/s"
        )
        started = (
            f" (the ip command took {out.ready - out.end:.3f} s)"
            if out is cut
            else f" (its node existed {out.ready - out.end:.2f} s after the start)"
        )
        print(
            f"{out.name}: the controller answered a state {rec.reconnect:.2f} s after {back}{started}, "
            f"the sim had commands again {rec.commands_back:.2f} s after it: the controller's first answer "
            f"reached the sim {rec.resume * 1e3:.0f} ms after the controller saw states again"
        )
        # The gap in commands is this outage (not a stall of a busy machine), and as long as it.
        if out is cut:
            assert out.begin - 0.5 <= rec.last_command <= out.begun + 0.05
            assert rec.gap >= CUT_TIME - 0.5
            # B got no state while cut: the hosts share nothing but the link.
            b_states = run.b.states
            j = b_states.last_before(out.end)
            assert b_states.t[j + 1] - b_states.t[j] >= CUT_TIME - 0.5
        else:
            assert rec.last_command <= out.begun + 0.05
        # 2. / 4. It stops within command_timeout (+ transport) and stays put.
        assert rec.stop <= COMMAND_TIMEOUT + STOP_MARGIN
        assert rec.hold_said <= COMMAND_TIMEOUT + STOP_MARGIN
        assert rec.held_speed < STILL_SPEED
        assert rec.held_spread < STILL_SPREAD
        # 3. / 4. It resumes: DDS reconnects in bounded time, then the commands come at once; the
        # pen follows.
        limit = RECONNECT_MAX if out is cut else RESTART_MAX
        assert rec.reconnect <= limit
        assert rec.commands_back <= limit
        assert rec.resume <= RESUME_MAX
        after = following(run, run.a.commands.t[rec.fresh] + SETTLE_TIME, follow_until)
        print(f"{out.name}, from {SETTLE_TIME:g} s after the resume: {after}")
        assert after.median_mm < TIP_MEDIAN_MM
    holds = run.outputs["sim"].count("holding the last commanded position")
    assert holds >= 2, run.outputs["sim"]


def test_no_acceleration_step_at_resume(run: Run) -> None:
    """Checks 3 and 4, no step: the commands after each resume stay within a_max."""
    a_max = model().a_max  # (nv,) [rad/s^2]
    report, ratios, windows = [], [], []
    for out in run.outages:
        rec = recovery(run, out)
        acc, whole = resume_accelerations(run, rec)  # (n, nv)
        # From the cut or kill to ACCEL_WINDOW after the first fresh command (refusals below).
        windows.append((out.begin, run.a.commands.t[rec.fresh] + ACCEL_WINDOW))
        ratio = np.abs(acc) / a_max
        k, joint = np.unravel_index(int(ratio.argmax()), ratio.shape)
        which = "the first fresh command" if k == 0 and whole else f"command {k + 1 + (not whole)}"
        report.append(
            f"{out.name}: peak {abs(acc[k, joint]):.0f} rad/s^2 on joint {joint + 1} "
            f"(a_max {a_max[joint]:g}), {which} of {len(acc) + (not whole)} in {ACCEL_WINDOW:g} s"
            + ("" if whole else " (the recorder joined after the ramp began)")
        )
        ratios.append(float(ratio.max()))
        if ratio.max() > ACCEL_TOLERANCE:
            report.append(around_peak(run, rec, int(k), int(joint), whole))
    # The sim judged every command, the ones the recorder missed too.
    logs = run.logs
    both = sorted(
        [(t, "sim", m) for t, m in logs["sim"]] + [(t, "controller", m) for t, m in logs["controller"]]
    )
    refused = [t for t, m in logs["sim"] if "(strict_limits): refused" in m]
    # Each refusal with what both nodes logged in the second before it (holds, rebinds, resumes).
    report += ["\n".join(f"{u:.3f} [{who}] {m}" for u, who, m in both if t - 1.0 <= u <= t) for t in refused]
    # The outages and resumes (from the cut or kill to ACCEL_WINDOW after the first fresh
    # command) are what this test is about: no refusal there. Elsewhere the loop runs steadily
    # in real time, and a command that comes late (the drive stops by itself, then judges the
    # next against its rest) depends on this machine's load: counted and printed; at most
    # MAX_STEADY_REFUSALS (measured: 0-1 a run at load 7-8, once 1 at idle; #17).
    at_resume = [t for t in refused if any(t0 <= t <= t1 for t0, t1 in windows)]
    steady = len(refused) - len(at_resume)
    report.append(f"strict-limit refusals: {len(at_resume)} around the outages, {steady} in steady running")
    print("\n" + "\n".join(report))
    assert max(ratios) <= ACCEL_TOLERANCE, "\n".join(report)
    assert not at_resume, "\n".join(report)
    assert steady <= MAX_STEADY_REFUSALS, "\n".join(report)
