"""The controller <-> hardware boundary, seen from the sim: one command source, strict limits, stamps.

* ``command_claim``: the sim takes joint_commands from one publisher (the first), as
  ros2_control lets one controller claim a command interface; a second publisher's commands
  do not move the arm, and the claim passes on once the bound publisher is gone.
* ``strict_limits``: a command above the joint limits is refused, counted and held, as a KUKA
  FRI drive faults; a ramp inside them is accepted, also after a fault.
* Real-time stamps: a state is stamped with the node clock at its publication, also after
  the sim dropped time, and the command answering it is still timed from its physics step.

In-process, as test_sim_node.py (its ``make_rig``); nothing here asserts wall-clock speed:
the lock-step tests step the sim by answering, the real-time ones call the node's timer and
command callbacks by hand. Each feature's counterfactual (the feature off) is a test too.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from test_sim_node import PERIOD_NS, Rig
from test_sim_node import make_rig as make_rig  # the fixture

from reldist_ros.core.limits import command_fault
from reldist_ros.nodes.cdr import JointStateCodec
from reldist_ros.nodes.sim_node import SimNode

DT = 0.002  # [s] control_period


# ----------------------------------------------------------------- command_fault (pure)
def test_command_fault_names_the_first_limit_broken() -> None:
    v_max, a_max = np.array([2.0, 3.0]), np.array([15.0, 20.0])
    q = np.array([0.1, -0.2])
    zero = np.zeros(2)

    def judge(position, velocity, previous=zero, dt=DT):
        return command_fault(np.asarray(position), np.asarray(velocity), previous, dt, q, DT, v_max, a_max)

    assert judge(q, zero) is None
    # Velocity: v_max itself passes (tolerance 1e-6 relative), above it does not.
    ok = np.array([2.0, 0.0])
    assert judge(q + ok * DT, ok, previous=ok) is None
    fault = judge(q, [0.0, 3.001], previous=np.array([0.0, 3.001]))
    assert (fault.joint, fault.kind, fault.limit) == (1, "velocity", 3.0)
    # Acceleration: 0 -> 15 * dt in a period is the limit (1 % tolerance); 0 -> 2 rad/s is not.
    v = np.array([15.0 * DT * 1.009, 0.0])
    assert judge(q + v * DT, v) is None
    fault = judge(q + ok * DT, ok)
    assert (fault.joint, fault.kind) == (0, "acceleration") and fault.value == pytest.approx(1000.0)
    assert judge(q + ok * DT, ok, dt=0.2) is None  # the same change over 0.2 s: 10 rad/s^2
    # Position: at most a period at v_max (5 % + 0.1 mrad) from the measured position.
    assert judge(q + [0.0, 3.0 * DT * 1.05 + 0.9e-4], zero) is None
    fault = judge(q + [0.0, 0.5], zero)
    assert (fault.joint, fault.kind, fault.value) == (1, "position step", pytest.approx(0.5))


# ----------------------------------------------------------------- command_claim
def _second_publisher(rig: Rig) -> tuple[Node, Publisher]:
    """Another node's publisher on the sim's joint_commands, discovered by the sim."""
    node = rclpy.create_node("intruder", namespace=rig.peer.get_namespace(), context=rig.peer.context)
    rig.executor.add_node(node)
    pub = node.create_publisher(JointState, "joint_commands", QoSProfile(depth=10))
    assert rig.spin_until(lambda: rig.sim._commands.get_publisher_count() >= 2)
    return node, pub


def _drop(rig: Rig, node: Node) -> None:
    rig.executor.remove_node(node)
    node.destroy_node()


def _publish(pub: Publisher, rig: Rig, q: np.ndarray, stamp_ns: int) -> None:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.name = list(rig.sim.spec.joints)
    msg.position = [float(x) for x in q]
    msg.velocity = [0.0] * len(q)
    pub.publish(msg)


@pytest.mark.parametrize("claim", [True, False])
def test_a_second_publisher_does_not_move_the_arm(make_rig, claim: bool) -> None:
    """The real command source holds still; another publisher commands +0.5 rad on every joint,
    each time before the real answer. With the claim the arm stays (< 1 mrad); without it
    (command_claim false: the sim mixes the streams, as it did) the arm moves. The strict limits
    are off here: they would refuse the +0.5 rad jump by themselves."""
    rig = make_rig("lwr", lockstep=True, command_claim=claim, strict_limits=False)
    q0 = np.array(rig.states[-1].position)
    rig.answer(q0)  # the real source's first command: it holds the claim from here
    node, intruder = _second_publisher(rig)
    try:
        for _ in range(20):
            stamp = rig.stamp(rig.states[-1])
            seen = rig.sim.stats["refused_source"] + rig.sim.stats["applied"]
            _publish(intruder, rig, q0 + 0.5, stamp)
            assert rig.spin_until(
                lambda seen=seen: rig.sim.stats["refused_source"] + rig.sim.stats["applied"] > seen
            )
            if rig.sim.sim_time_ns == stamp:  # the intruder's was refused: the real source answers
                rig.answer(q0)
            else:  # it was applied; the real answer to that state is stale now
                rig.command(q0, stamp)
                assert rig.spin_until(lambda stamp=stamp: rig.stamp(rig.states[-1]) > stamp)
        moved = float(np.max(np.abs(np.array(rig.states[-1].position) - q0)))
        if claim:
            assert moved < 1e-3
            assert rig.sim.stats["refused_source"] == 20
        else:  # the counterfactual: the same run moves the arm (checked: 0.1 rad and more)
            assert moved > 0.02
            assert rig.sim.stats["refused_source"] == 0
    finally:
        _drop(rig, node)


def test_the_claim_passes_on_once_the_bound_publisher_is_gone(make_rig, capfd) -> None:
    """A restarted controller is taken: the bound publisher goes, the next one's commands move."""
    rig = make_rig("lwr", lockstep=True, strict_limits=False, lockstep_timeout=60.0)
    q0 = np.array(rig.states[-1].position)
    rig.answer(q0)
    node, second = _second_publisher(rig)
    try:
        bound = rig.sim.claim.source
        assert bound is not None
        stamp = rig.stamp(rig.states[-1])
        _publish(second, rig, q0 + 0.01, stamp)
        assert rig.spin_until(lambda: rig.sim.stats["refused_source"] == 1)
        err = capfd.readouterr().err
        assert "joint_commands: refused a command from publisher" in err and "command_claim" in err
        # The graph lists a publisher a little after its first message may have come (a
        # publisher never listed is given SOURCE_GRACE): here it is listed, then it goes.
        assert rig.spin_until(lambda: rig.sim.claim.listed)
        rig.peer.destroy_publisher(rig.commands)  # the controller stops
        assert rig.spin_until(lambda: rig.sim.claim.source is None, timeout=10.0)
        stamp = rig.stamp(rig.states[-1])
        _publish(second, rig, q0 + 0.01, stamp)
        assert rig.spin_until(lambda: rig.stamp(rig.states[-1]) > stamp)
        assert rig.sim.claim.source not in (None, bound)
        assert rig.sim.stats["refused_source"] == 1
    finally:
        _drop(rig, node)


# ----------------------------------------------------------------- strict_limits
def _limits(sim: SimNode) -> tuple[np.ndarray, np.ndarray]:
    return sim.limits.v_max, sim.limits.a_max


@pytest.mark.parametrize("strict", [True, False])
def test_lockstep_a_stepping_command_is_refused_and_the_arm_holds(make_rig, capfd, strict: bool) -> None:
    """0 -> full velocity of joint 1 in one period (acceleration v_max / 2 ms = 960 rad/s^2, the
    limit 15), five times from the measured state: each refused, counted, its period passing
    with the arm held. strict_limits false: applied, the joint moves (the counterfactual)."""
    rig = make_rig("lwr", lockstep=True, strict_limits=strict)
    v_max, _ = _limits(rig.sim)
    q0 = np.array(rig.states[-1].position)
    dq = np.zeros(7)
    dq[0] = v_max[0]
    for k in range(1, 6):
        q = np.array(rig.states[-1].position)
        assert rig.answer(q + dq * DT, dq) == k * PERIOD_NS  # the period passes either way
    moved = abs(rig.states[-1].position[0] - q0[0])
    print(f"strict_limits={strict}: joint 1 moved {moved * 1e3:.3f} mrad in 5 periods")
    if strict:
        assert rig.sim.stats["limit_faults"] == 5 and rig.sim.stats["applied"] == 0
        assert moved < 1e-4
        err = capfd.readouterr().err
        assert "lwr_joint_1 acceleration 959.9 exceeds 15" in err and "strict_limits" in err
    else:
        assert rig.sim.stats["limit_faults"] == 0 and rig.sim.stats["applied"] == 5
        assert moved > 3e-3


def _ramp(rig: Rig, accel: float, periods: int, joint: int = 0) -> np.ndarray:
    """Answer ``periods`` states with a ramp of joint ``joint`` from rest at ``accel``, as the
    controller commands (the measured position + v dt); the velocities commanded."""
    v = np.zeros(7)
    for _ in range(periods):
        v[joint] += accel * DT
        q = np.array(rig.states[-1].position)
        rig.answer(q + v * DT, v)
    return v


def test_lockstep_a_ramp_within_the_limits_is_accepted_also_after_a_fault(make_rig) -> None:
    rig = make_rig("lwr", lockstep=True)
    _, a_max = _limits(rig.sim)
    q0 = np.array(rig.states[-1].position)
    v = _ramp(rig, 0.95 * a_max[0], 40)  # 0 -> 1.14 rad/s in 80 ms
    assert rig.sim.stats["limit_faults"] == 0 and rig.sim.stats["applied"] == 40
    assert rig.states[-1].position[0] - q0[0] > 0.04
    # A jump in the velocity (twice the limit): refused, the arm holds the measured position.
    q = np.array(rig.states[-1].position)
    jump = v.copy()
    jump[0] += 2 * a_max[0] * DT
    rig.answer(q + jump * DT, jump)
    assert rig.sim.stats["limit_faults"] == 1
    # The hold brakes the joint from 1.14 rad/s; meanwhile a command at rest is judged against
    # the measured velocity and refused too, until the joint has stopped.
    periods, faults = 0, -1
    while faults != rig.sim.stats["limit_faults"] and periods < 20:
        faults = rig.sim.stats["limit_faults"]
        rig.answer(np.array(rig.states[-1].position), np.zeros(7))
        periods += 1
    print(f"the hold stopped the joint within {periods} periods")
    assert periods < 10
    held = np.array(rig.states[-1].position)
    rig.answer(held, np.zeros(7))
    np.testing.assert_allclose(rig.states[-1].position, held, atol=2e-4)
    # At rest, a ramp from rest is accepted again.
    faults = rig.sim.stats["limit_faults"]
    _ramp(rig, 0.95 * a_max[0], 10)
    assert rig.sim.stats["limit_faults"] == faults
    assert rig.states[-1].position[0] - held[0] > 1e-3


def test_joint_limits_file_lowers_what_the_sim_accepts(make_rig, tmp_path: Path) -> None:
    """The robot file's 15 rad/s^2 take a ramp at 10; a joint_limits.yaml with 5 refuses it."""
    path = tmp_path / "joint_limits.yaml"
    path.write_text("joint_limits:\n  lwr_joint_1: {has_acceleration_limits: true, max_acceleration: 5.0}\n")
    default = make_rig("lwr", lockstep=True)
    _ramp(default, 10.0, 5)
    assert default.sim.stats["limit_faults"] == 0
    lowered = make_rig("lwr", lockstep=True, joint_limits_file=str(path))
    assert lowered.sim.limits.a_max[0] == 5.0 and lowered.sim.limits.a_max[1] == 15.0
    _ramp(lowered, 10.0, 1)
    assert lowered.sim.stats["limit_faults"] == 1


@pytest.mark.parametrize("strict", [True, False])
def test_realtime_a_stepping_command_is_refused_a_ramp_is_not(make_rig, strict: bool) -> None:
    """Real time, stepped by hand: states every period, each answered a physics step later.
    A step to 1 rad/s is refused and held (strict) or applied (the counterfactual); from the
    hold, a ramp at 0.9 of the limit is accepted."""
    rig = make_rig("lwr", lockstep=False, publish_rate=1.0, command_timeout=10.0, strict_limits=strict)
    sim = rig.sim
    codec = JointStateCodec(sim.spec.joints)
    q0 = sim.world.joint_state()[0]

    def cycle(v: np.ndarray) -> None:
        stamp, q = sim.sim_time_ns, sim.world.joint_state()[0]
        sim.step_physics(1)
        sim._on_command(codec.encode(stamp, q + v * DT, v))
        sim.step_physics(1)

    step = np.zeros(7)
    step[0] = 1.0
    for _ in range(10):
        cycle(step)
    moved = sim.world.joint_state()[0][0] - q0[0]
    if not strict:
        assert sim.stats["limit_faults"] == 0 and moved > 0.015  # 20 ms at 1 rad/s
        return
    assert sim.stats["limit_faults"] == 10 and sim.stats["applied"] == 0
    assert abs(moved) < 1e-4
    v = np.zeros(7)
    for _ in range(20):
        v[0] += 0.9 * sim.limits.a_max[0] * DT
        cycle(v)
    assert sim.stats["limit_faults"] == 10 and sim.stats["applied"] == 20
    assert sim.world.joint_state()[0][0] - q0[0] > 5e-3


# ----------------------------------------------------------------- real-time stamps
class _Capture:
    """Stands in for the sim's joint_states publisher: keeps the CDR bytes."""

    def __init__(self) -> None:
        self.data: list[bytes] = []

    def publish(self, data: bytes) -> None:
        self.data.append(data)


def test_realtime_states_are_stamped_with_the_clock_at_publication(make_rig) -> None:
    """Between clock readings taken just before and after each publication, also after the sim
    dropped 0.25 s (a timer that sees a large due). The old stamps (the clock at the node's
    start plus the physics run) fail both: checked by hand with the previous sim_node.py, the
    first 0.15 s early (the start-up), the one after the drop 0.40 s early."""
    rig = make_rig("lwr", lockstep=False, publish_rate=100.0, command_timeout=10.0)
    sim = rig.sim
    codec = JointStateCodec(sim.spec.joints)
    capture = _Capture()
    sim._state_pub = capture  # type: ignore[assignment]
    clock = sim.get_clock()

    def tick() -> int:
        before = clock.now().nanoseconds
        n = len(capture.data)
        sim.mode.on_timer()
        after = clock.now().nanoseconds
        assert len(capture.data) == n + 1
        stamp = codec.decode(capture.data[-1]).stamp_ns
        assert before <= stamp <= after
        return stamp

    sim.mode.wall_start -= 0.01  # a tick 10 ms late: 10 physics steps are due
    tick()
    steps = sim.world.steps
    time.sleep(0.3)  # the executor stalled (a loaded machine): 300 steps due, 250 dropped
    stamp = tick()
    assert sim.world.steps - steps == 50  # MAX_CATCH_UP of physics, the rest dropped
    # A command answering that state is timed from its physics step, not from its receipt.
    sim.step_physics(1)
    q = sim.world.joint_state()[0]
    sim._on_command(codec.encode(stamp, q, np.zeros(7)))
    assert sim.command.end_step == sim.world.steps - 1 + sim.period_steps
