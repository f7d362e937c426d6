"""The Session's command stream as a drive sees it: every command reachable from the last one.

A strict drive (KUKA FRI; the sim's strict_limits, limits.command_fault) judges each command
against the one before by their stamps: |dv| <= A dt, dt the stamps' difference (a period
for a repeated stamp, as the sim counts a second answer to one state). Where the drive's
state is no longer the last command's (the first state, a gap, a restarted clock, a drive
that did not follow) the stream starts over from the measured velocity. Holds (stale input,
a failed step) brake at A to exactly zero. Session only, no ROS; the drive is ideal (its next
state is the commanded position, its measured velocity the commanded one) unless a test says
otherwise. :func:`check_stream` is the one check every test applies to its whole stream.

Each test was checked by breaking the session by hand (the comments say how) and seeing
it fail.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
import pytest

from reldist_ros.core.command import Command, Mode
from reldist_ros.core.config import load_robot, quaternion_matrix
from reldist_ros.core.exceptions import ReldistError
from reldist_ros.core.limits import command_fault
from reldist_ros.core.session import TIME_RESET_NS, Session
from reldist_ros.core.stream import HELD_DELAY, HELD_SPEED, MOVING_SPEED, STREAM_GAP, TRACKING_LOST

PERIOD_NS = 2_000_000
DT = PERIOD_NS * 1e-9  # [s]
REL = 1e-9  # relative round-off allowed on the acceleration limit
DOWN = quaternion_matrix((1.0, 0.0, 0.0, 0.0))  # the LWR's pen pointing down
FAR = np.array([0.40, 0.15, 0.35])  # a target the LWR moves to at its velocity limits


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr")


@dataclass(frozen=True)
class Sent:
    """One command, and the velocity its stream started from (None: it continues the stream)."""

    command: Command
    start: np.ndarray | None


class Drive:
    """An ideal drive behind a Session, and the log of the stream it was sent."""

    def __init__(self, session: Session, target: np.ndarray | None = FAR) -> None:
        self.s = session
        self.q = session.model.home.copy()
        self.v = np.zeros(session.model.nv)
        self.stamp = -PERIOD_NS  # the last state's
        self.now = 0  # the receipt clock [ns]
        self.log: list[Sent] = []
        if target is not None:
            session.set_target("target", target, DOWN, 0, 0)

    @property
    def a_max(self) -> np.ndarray:
        return self.s.model.a_max * self.s.ctrl.params.acceleration_scale

    def state(self, stamp: int | None = None, q=None, velocity="ideal") -> Command:
        """Send one joint state (default: the next period, where the last command went)."""
        self.stamp = self.stamp + PERIOD_NS if stamp is None else stamp
        self.now += PERIOD_NS
        q = self.q if q is None else q
        v = self.v if isinstance(velocity, str) else velocity
        c = self.s.counters
        before = (c["stream_restarts"], c["restarts"])
        cmd = self.s.on_state(q, self.stamp, self.now, velocity=v)
        assert cmd is not None
        restarted = not self.log or (c["stream_restarts"], c["restarts"]) != before
        start = None
        if restarted:
            vm = self.s.model.v_max
            start = np.zeros(self.s.model.nv) if v is None else np.clip(v, -vm, vm)
        self.log.append(Sent(cmd, start))
        self.q, self.v = cmd.position, cmd.velocity
        return cmd

    def run(self, steps: int) -> list[Command]:
        return [self.state() for _ in range(steps)]

    def hold(self) -> Command | None:
        """A period later on the receipt clock, no state: the session's hold, if it holds."""
        self.now += PERIOD_NS
        cmd = self.s.hold_if_stale(self.now)
        if cmd is not None:
            self.log.append(Sent(cmd, None))
            self.q, self.v = cmd.position, cmd.velocity
        return cmd

    def speed(self) -> float:
        return float(np.max(np.abs(self.v)))


def check_stream(drive: Drive) -> None:
    """Every command within A dt of its predecessor (dt: the stamps' difference, a period for a
    repeated stamp), or of the velocity its stream started from, x (1 + 1e-9)."""
    a_max, log = drive.a_max, drive.log
    assert log
    for i, cur in enumerate(log):
        if cur.start is not None:
            ref, dt = cur.start, DT
        else:
            prev = log[i - 1].command
            ref = prev.velocity
            dt = (cur.command.stamp_ns - prev.stamp_ns) * 1e-9
            assert dt >= 0.0, f"command {i}: its stamp goes back without a restart"
            dt = dt or DT
        step = np.abs(cur.command.velocity - ref)
        assert np.all(step <= a_max * dt * (1 + REL)), (
            f"command {i} ({cur.command.mode.value}): |dv| / (A dt) = {np.max(step / (a_max * dt)):.4f}"
        )
        assert np.all(np.abs(cur.command.velocity) <= drive.s.model.v_max * (1 + REL))


def fast_drive(lwr, steps: int = 80, t0: int = 0, **values) -> Drive:
    """A drive the session has moved towards FAR for ``steps`` periods from stamp ``t0`` (over
    1 rad/s by then)."""
    d = Drive(Session(lwr, {"initial_target": "current", "recovery": "off", **values}))
    d.stamp = t0 - PERIOD_NS
    d.run(steps)
    assert d.speed() > 1.0
    return d


# ---------------------------------------------------------------- (a) the first command
@pytest.mark.parametrize("scale", [0.5, 1.7])
def test_the_first_command_ramps_from_the_measured_velocity(lwr, scale: float) -> None:
    """The first state's velocity is where the stream starts (above v_max: v_max).

    Checked by hand: with ``Controller.reset_motion`` a no-op the first command starts from
    rest and this fails.
    """
    d = Drive(Session(lwr, {"initial_target": "current", "recovery": "off"}), target=None)
    vm = d.s.model.v_max
    v = scale * vm * np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0])
    cmd = d.state(0, velocity=v)
    start = np.clip(v, -vm, vm)
    assert np.all(np.abs(cmd.velocity - start) <= d.a_max * DT * (1 + REL))
    assert np.all(np.abs(cmd.velocity) >= np.abs(start) - d.a_max * DT * (1 + REL))  # not from rest
    d.run(300)  # holding the first pose: it brakes within the limits and turns back
    check_stream(d)
    assert d.s.counters["stream_restarts"] == 0


def test_the_first_command_without_a_measured_velocity_starts_from_rest(lwr) -> None:
    d = Drive(Session(lwr, {"initial_target": "current", "recovery": "off"}))
    cmd = d.state(0, velocity=None)
    assert np.all(np.abs(cmd.velocity) <= d.a_max * DT * (1 + REL))
    assert np.max(np.abs(cmd.velocity)) > 0.5 * np.max(d.a_max * DT)  # (it does move towards FAR)
    d.run(100)
    check_stream(d)


# ---------------------------------------------------------------- (b) a gap
@pytest.mark.parametrize("measured", ["ideal", "zero", "none", "reversed"])
def test_after_a_gap_the_stream_starts_over_from_the_measured_velocity(lwr, measured: str) -> None:
    """States back after more than state_timeout: the first command is within A dt of the
    state's velocity (none given: rest), counted as stream_restarts; a gap of up to STREAM_GAP
    periods continues the stream from the last command.

    Checked by hand: without the ``0 < gap <= state_timeout`` test in
    ``CommandStream.since_last`` the first command after the gap continues from the last
    one (over 1 rad/s) and check_stream fails.
    """
    d = fast_drive(lwr)
    last = d.v.copy()
    d.state(d.stamp + int(STREAM_GAP * PERIOD_NS))  # the drive still carries it: the stream goes on
    assert d.s.counters["stream_restarts"] == 0
    v = {"ideal": d.v, "zero": np.zeros(7), "none": None, "reversed": -0.5 * last}[measured]
    cmd = d.state(d.stamp + 300_000_000, velocity=v)
    assert d.s.counters["stream_restarts"] == 1
    start = np.zeros(7) if v is None else v
    assert np.all(np.abs(cmd.velocity - start) <= d.a_max * DT * (1 + REL))
    d.run(100)
    check_stream(d)
    assert d.s.counters["stream_restarts"] == 1


# ---------------------------------------------------------------- (c) a restarted clock
def test_after_a_time_reset_the_stream_starts_over(lwr) -> None:
    """Stamps back by more than TIME_RESET_NS (a restarted driver): "restarts", and the stream
    starts from the measured velocity.

    Checked by hand: this is caught twice: without ``self.stream.restart()`` in
    ``Session.on_state`` the negative stamp difference still restarts the stream (the gap test);
    without both, the step gets a negative time and the session faults (this fails).
    """
    d = fast_drive(lwr, t0=2 * TIME_RESET_NS)
    v = 0.3 * d.v
    cmd = d.state(0, velocity=v)  # the driver restarted at t = 0 with the arm still moving
    assert d.s.counters["restarts"] == 1 and cmd.mode is Mode.TRACKING
    assert np.all(np.abs(cmd.velocity - v) <= d.a_max * DT * (1 + REL))
    d.run(100)
    check_stream(d)
    assert d.s.counters["restarts"] == 1


# ---------------------------------------------------------------- (d) a drive that did not follow
def test_a_state_far_from_the_last_command_restarts_the_stream(lwr) -> None:
    """A measured position more than TRACKING_LOST from the last command (the drive held
    elsewhere, or something else moved the arm): the stream starts over from the measured
    velocity (at rest: 0).

    Checked by hand: with ``lost`` always False in ``CommandStream.since_last`` the next
    command continues from the last one (over 1 rad/s) and check_stream fails.
    """
    d = fast_drive(lwr)
    held = d.q.copy()
    held[1] -= 2 * TRACKING_LOST
    cmd = d.state(q=held, velocity=np.zeros(7))
    assert d.s.counters["stream_restarts"] == 1
    assert np.all(np.abs(cmd.velocity) <= d.a_max * DT * (1 + REL))
    d.run(100)
    check_stream(d)
    # Just inside TRACKING_LOST the stream goes on.
    near = d.q.copy()
    near[1] -= 0.9 * TRACKING_LOST
    d.state(q=near)  # (moving as commanded: a drive at rest is the held-drive check's)
    assert d.s.counters["stream_restarts"] == 1


def test_a_drive_that_stopped_following_restarts_the_stream(lwr) -> None:
    """States that stay put (velocity 0: the drive faulted and holds) while the commands move
    on: the session should start the stream over before the commands have moved TRACKING_LOST
    (plus a period at v_max) away from the held position, then ramp from rest.
    """
    d = fast_drive(lwr)
    held = d.q.copy()
    moved = np.zeros(7)
    for _ in range(200):
        cmd = d.state(q=held, velocity=np.zeros(7))
        if d.s.counters["stream_restarts"]:
            break
        moved += cmd.velocity * DT
        assert np.max(np.abs(moved)) <= TRACKING_LOST + np.max(d.s.model.v_max) * DT
    assert d.s.counters["stream_restarts"] == 1
    assert np.all(np.abs(cmd.velocity) <= d.a_max * DT * (1 + REL))
    check_stream(d)


def test_a_drive_at_rest_under_a_moving_stream_restarts_it_at_once(lwr) -> None:
    """States where the commands took the arm, but at rest (a drive that holds: a fault, the
    claim of another source, a timeout): the stream starts over from rest at once, before the
    position drifts. A drive that moves, if not as commanded, goes on with the stream.

    Checked by hand: without the check the command continues at over 1 rad/s, refused by a
    drive at rest (check_stream fails on the ramp from 0).
    """
    d = fast_drive(lwr)
    d.state(velocity=0.5 * d.v)  # moving, slower than commanded: a lagging servo
    assert d.s.counters["stream_restarts"] == 0
    cmd = d.state(velocity=np.zeros(7))
    assert d.s.counters["stream_restarts"] == 1
    assert np.all(np.abs(cmd.velocity) <= d.a_max * DT * (1 + REL))
    d.run(50)
    check_stream(d)


def steady_stream(
    session: Session, speed: float, joint: int = 3, periods: int = 40
) -> tuple[np.ndarray, int]:
    """Commands at ``speed`` [rad/s] on ``joint``, a period apart, each answering a state the
    drive followed (the stream's own since_last, the measured velocity that commanded): the
    position and stamp [ns] of the last."""
    st = session.stream
    q = session.model.home.copy()
    v = np.zeros(session.model.nv)
    v[joint] = speed
    for k in range(periods):
        stamp = k * PERIOD_NS
        st.since_last(q, stamp, v if k else None, DT, 0.1)
        q = q + v * DT
        st.sent(Command(stamp, q.copy(), v.copy(), Mode.TRACKING, None))
    return q, (periods - 1) * PERIOD_NS


@pytest.mark.parametrize("factor", [1.5, 0.5])
def test_a_slow_stream_over_a_drive_that_stopped_restarts_where_going_on_would_be_a_step(
    lwr, factor: float
) -> None:
    """A steady stream at ``factor`` x a_max x period on one joint (below MOVING_SPEED), then
    states at rest: the drive stopped by itself (a late command, a real-time drive's controlled
    stop). Going on at 1.5 x what a drive at rest takes in a period would be refused: the
    stream starts over within HELD_DELAY (and a state); at 0.5 x it goes on (the drive takes
    it). And the same stream followed (states as commanded) never starts over.

    Checked by hand: with every joint's moving speed at MOVING_SPEED (0.1 rad/s), as before, the
    1.5 x case goes on (test_two_hosts: refused at 16.4 rad/s^2 against 15).
    """
    s = Session(lwr, {"initial_target": "current", "recovery": "off"})
    moving = s.model.a_max[3] * DT  # what a drive at rest takes in a period (the LWR: 0.03 rad/s)
    speed = factor * moving
    assert 2 * HELD_SPEED < moving < MOVING_SPEED and speed < MOVING_SPEED
    q, stamp = steady_stream(s, speed)
    assert s.counters["stream_restarts"] == 0  # followed: goes on
    v = np.zeros(s.model.nv)
    v[3] = speed
    for k in range(1, round(HELD_DELAY / DT) + 3):
        s.stream.since_last(q, stamp + k * PERIOD_NS, np.zeros(s.model.nv), DT, 0.1)  # at rest
        s.stream.sent(Command(stamp + k * PERIOD_NS, q.copy(), v.copy(), Mode.TRACKING, None))
        if s.counters["stream_restarts"]:
            break
    assert s.counters["stream_restarts"] == (1 if factor > 1.0 else 0)


def test_a_fresh_stream_is_not_taken_for_a_held_drive_while_its_commands_are_in_flight(lwr) -> None:
    """A stream starting from rest, answered by states that show the arm at rest for the first
    5 periods (the commands on their way, in the servo): the stream goes on; the drive has
    taken its ramp, and a step back to rest would be refused. A drive still at rest HELD_DELAY
    after a command asked for motion holds: the stream starts over.

    Checked by hand: with the held-drive check on the last command (not the one the drive
    has had time to carry out) the stream starts over at the 5th state (test_two_hosts: a
    fresh controller's 0.12 rad/s, then 0.03 after the restart, refused at 45 rad/s^2).
    """
    d = Drive(Session(lwr, {"initial_target": "current", "recovery": "off"}))
    home = d.q.copy()
    for _ in range(6):
        d.state(q=home, velocity=np.zeros(7))
    assert d.speed() > 0.1  # (the last command moved: the check on it alone restarts)
    assert d.s.counters["stream_restarts"] == 0
    d.run(20)
    assert d.s.counters["stream_restarts"] == 0
    check_stream(d)
    # At rest from here on: within HELD_DELAY (and a state) the stream starts over.
    at = d.q.copy()
    for _ in range(round(HELD_DELAY / DT) + 2):
        d.state(q=at, velocity=np.zeros(7))
        if d.s.counters["stream_restarts"]:
            break
    assert d.s.counters["stream_restarts"] == 1
    check_stream(d)


def test_a_strict_drive_takes_commands_again_after_one_refusal(lwr) -> None:
    """A drive that judges as limits.command_fault (the sim's strict_limits) and, after a
    refusal, holds its measured position at rest and judges the next command against that
    rest. One command refused mid-motion: the drive should take commands again within 0.1 s.
    (Measured: it refuses every command after it, the arm stays where it was.)
    """
    d = fast_drive(lwr)
    m = d.s.model
    last: tuple[int, np.ndarray] | None = (d.stamp, d.v.copy())
    refused = []
    for k in range(150):
        cmd = d.s.on_state(d.q, d.stamp + PERIOD_NS, d.now + PERIOD_NS, velocity=d.v)
        assert cmd is not None
        d.stamp, d.now = cmd.stamp_ns, d.now + PERIOD_NS
        previous, dt = (d.v, DT) if last is None else (last[1], (cmd.stamp_ns - last[0]) * 1e-9 or DT)
        fault = command_fault(cmd.position, cmd.velocity, previous, dt, d.q, DT, m.v_max, m.a_max)
        if k == 0 or fault is not None:  # (the first one refused for a reason of the drive's own)
            refused.append(k)
            last, d.v = None, np.zeros(7)  # holds where it is
        else:
            last = (cmd.stamp_ns, cmd.velocity)
            d.q, d.v = cmd.position, cmd.velocity
    assert max(refused) < 50, f"{len(refused)} of 150 commands refused"


# ---------------------------------------------------------------- (e) holds
def test_a_stale_input_hold_brakes_at_a_to_exactly_zero(lwr) -> None:
    """No states for longer than state_timeout: each hold brakes every joint by A per period
    (repeated stamps: a period each) to exactly zero, from the last command's position on;
    then states come back and the stream starts over from the measured velocity.

    Checked by hand: with ``CommandStream.hold`` commanding zero velocity (a step to rest),
    check_stream fails; with ``Controller.brake`` braking at A / 2 the number of holds to rest
    is wrong.
    """
    d = fast_drive(lwr)
    v0 = d.v.copy()
    timeout_periods = round(float(d.s.params["state_timeout"]) / DT)
    for _ in range(timeout_periods):
        assert d.hold() is None  # not stale yet
    holds = []
    for _ in range(200):
        cmd = d.hold()
        assert cmd is not None and cmd.mode is Mode.STALE_INPUT and cmd.stamp_ns == d.stamp
        holds.append(cmd)
    speeds = np.array([np.abs(c.velocity) for c in holds])
    # At A per period to exactly zero: joint i rests after ceil(|v_i| / (A_i dt)) holds.
    periods = np.ceil(np.abs(v0) / (d.a_max * DT) - 1e-9).astype(int)
    for i in range(7):
        if periods[i] > 0:
            assert speeds[periods[i] - 1, i] == 0.0 and (periods[i] == 1 or speeds[periods[i] - 2, i] > 0)
    assert np.all(speeds[-1] == 0.0)
    for a, b in itertools.pairwise(holds):  # never a step in position either
        np.testing.assert_allclose(b.position, d.s.model.clamp(a.position + b.velocity * DT), atol=1e-12)
    check_stream(d)
    d.state(d.stamp + 500_000_000)  # back, 0.5 s on: the stream starts over (at rest)
    assert d.s.counters["stream_restarts"] == 1
    d.run(50)
    check_stream(d)


@pytest.mark.parametrize("failures", [1, 3, 100])
def test_a_failed_step_holds_by_braking_and_the_stream_goes_on(lwr, monkeypatch, failures: int) -> None:
    """Controller.step raising (ReldistError) for ``failures`` states mid-motion: each is a FAULT
    hold braked by A per period, down to exactly zero; the steps after it continue the stream.

    Found here: a fault hold kept the stamp of the command before it as the stream's, so
    the next step spread its velocity change over two periods while the drive, judging by
    the stamps, sees one: 2 A (fixed in CommandStream.hold). Checked by hand: with that
    line removed check_stream fails (2.0000 A) after a single failure; with ``CommandStream.hold``
    commanding zero velocity it fails at the hold.
    """
    d = fast_drive(lwr)
    ctrl, step = d.s.ctrl, d.s.ctrl.step
    left = {"n": failures}

    def flaky(*args, **kwargs):
        if left["n"] > 0:
            left["n"] -= 1
            raise ReldistError("a step that fails")
        return step(*args, **kwargs)

    monkeypatch.setattr(ctrl, "step", flaky)
    before = d.v.copy()
    faults = [d.state() for _ in range(failures)]
    assert all(c.mode is Mode.FAULT for c in faults)
    np.testing.assert_allclose(
        np.abs(faults[0].velocity), np.maximum(np.abs(before) - d.a_max * DT, 0.0), atol=1e-12
    )
    if failures == 100:
        assert np.all(faults[-1].velocity == 0.0)
    after = d.run(100)
    assert after[0].mode is Mode.TRACKING
    check_stream(d)
    assert d.s.counters["stream_restarts"] == 0 and d.s.counters["faults"] == failures


# ---------------------------------------------------------------- (f) all of it in one stream
def test_one_stream_through_every_event(lwr, monkeypatch) -> None:
    """A gap, a far state, a failed step, stale input, a restarted clock and a lowered
    acceleration_scale in one stream: check_stream holds across all of it."""
    d = fast_drive(lwr, 60, t0=3 * TIME_RESET_NS)
    d.state(d.stamp + 250_000_000, velocity=0.5 * d.v)  # a gap
    d.run(40)
    far = d.q.copy()
    far[3] += 0.1
    d.state(q=d.s.model.clamp(far), velocity=np.zeros(7))  # a drive held elsewhere
    d.run(40)
    step = d.s.ctrl.step
    left = {"n": 2}

    def flaky(*args, **kwargs):
        if left["n"] > 0:
            left["n"] -= 1
            raise ReldistError("a step that fails")
        return step(*args, **kwargs)

    monkeypatch.setattr(d.s.ctrl, "step", flaky)
    d.run(40)
    for _ in range(80):
        d.hold()  # stale
    d.state(d.stamp + 400_000_000)
    d.run(30)
    check_stream(d)
    d.s.set_parameters({"acceleration_scale": 0.5})  # (the stream below is judged at A / 2)
    d.log = d.log[-1:]
    d.log[0] = Sent(d.log[0].command, d.log[0].command.velocity)  # (a new judge: from here)
    d.run(40)
    d.state(0, velocity=d.v)  # the clock restarted
    d.run(40)
    check_stream(d)
    c = d.s.counters
    assert (c["stream_restarts"], c["restarts"], c["faults"]) == (3, 1, 2)


# ---------------------------------------------------------------- (f) the stream against the sim's drive
def _late_loop(
    lwr, seed: int, late_every: int, busy: tuple[int, int] = (0, 0), hiccup_every: int = 0, **values
) -> tuple[int, int]:
    """The session answering states of a simulated strict drive (sim.drive: the ramp, its brief
    extrapolation, its stop within a_max, StrictLimits) on a 1 ms physics clock. States come
    every 1-3 ms; the controller, when free, answers the newest one, its answer arriving 1-3 ms
    later and, one time in ``late_every``, 10-40 ms later (a loaded machine). ``busy``: the
    controller is free again that many ms (lo, hi) after taking a state (a controller slower
    than the states), and one time in ``hiccup_every`` 11-15 ms after (0: never). Returns
    (commands judged, refused)."""
    from reldist_ros.sim.drive import Command as DriveCommand
    from reldist_ros.sim.drive import StrictLimits

    rng = np.random.default_rng(seed)
    s = Session(lwr, {"initial_target": "current", "recovery": "off", **values})
    s.set_target("target", FAR, DOWN, 0, 0)
    m = s.model
    limits = StrictLimits(m.v_max, m.a_max)
    dt_ns, period_steps, extra = 1_000_000, 2, 10  # physics step, a ramp, command_extrapolation
    q, v = m.home.copy(), np.zeros(m.nv)
    ramp = DriveCommand(q.copy(), np.zeros(m.nv), 0)
    newest: tuple[int, np.ndarray, np.ndarray] | None = None  # the newest state published
    pending: tuple[int, int, object] | None = None  # (arrival step, state step, command)
    judged = refused = 0
    next_state = free = 0
    for step in range(3000):
        if pending is not None and pending[0] == step:
            _, state_step, cmd = pending
            pending = None
            if state_step + period_steps + extra > step:  # (else its ramp is over: late, the sim's rule)
                if ramp.stopping(step):
                    limits.restart("the stop after a late command")
                judged += 1
                age = (step - state_step) * 1e-3
                if limits.judge(cmd.position, cmd.velocity, cmd.stamp_ns, (q, v), 0.002, age) is None:
                    ramp = DriveCommand(cmd.position, cmd.velocity, state_step + period_steps, extra, m.a_max)
                else:
                    refused += 1
                    ramp = DriveCommand(q.copy(), np.zeros(m.nv), step)
        if step == next_state:
            newest = (step, q.copy(), v.copy())
            next_state = step + int(rng.integers(1, 4))
        if pending is None and newest is not None and step >= free:  # free: the newest state
            state_step, q_s, v_s = newest
            newest = None
            free = step + int(rng.integers(busy[0], busy[1] + 1))
            if hiccup_every and rng.integers(hiccup_every) == 0:
                free = step + int(rng.integers(11, 16))
            cmd = s.on_state(q_s, state_step * dt_ns, state_step * dt_ns, velocity=v_s)
            if cmd is not None:
                late = rng.integers(10, 41) if rng.integers(late_every) == 0 else rng.integers(1, 4)
                pending = (step + int(late), state_step, cmd)
        q_next, v_next = ramp.target(step + 1, 1e-3)  # an ideal servo: on the ramp at the step's end
        q, v = np.minimum(np.maximum(q_next, m.q_lower), m.q_upper), v_next
    return judged, refused


@pytest.mark.parametrize("seed", range(3))
def test_a_strict_drive_takes_every_command_of_a_late_controller(lwr, seed: int) -> None:
    """States every 1-3 ms, answers 1-3 ms late and one in five 10-40 ms late: the drive, which
    stops within a_max once a ramp and its extrapolation are over and then judges against its
    own velocity, refuses none of the commands (measured before the stream started over after
    a gap of more than STREAM_GAP periods: 11-18 % of them refused, the drive stopping and
    refusing the stream's continuation from the last command)."""
    judged, refused = _late_loop(lwr, seed, late_every=5)
    assert judged > 300
    assert refused == 0, f"{refused} of {judged} commands refused"


@pytest.mark.parametrize("seed", range(3))
def test_a_strict_drive_takes_every_command_of_a_controller_slower_than_the_states(lwr, seed: int) -> None:
    """States every 1-3 ms, a controller free again 5-8 ms after taking the newest (about 150 Hz:
    it learns that pace, 3 of which are longer than the drive carries a command on) and one time
    in five 11-15 ms after: the drive, which goes on with a command for 2 + 10 ms and then stops,
    refuses none. Checked by hand: with the gap judged against STREAM_GAP of the learnt pace
    alone (``drive_extrapolation`` 1 s here) 15-81 of about 380 were refused (seeds 0-5)."""
    judged, refused = _late_loop(lwr, seed, late_every=10**9, busy=(5, 8), hiccup_every=5)
    assert judged > 300
    assert refused == 0, f"{refused} of {judged} commands refused"


def test_a_steady_slow_stream_is_not_a_gap_but_a_late_state_in_it_is(lwr) -> None:
    """States every 5 periods (a 100 Hz driver under a 500 Hz controller, carrying each command
    on until the next): after the states' pace is learnt (a few states) the stream goes on, and
    a state 5 paces late starts it over.

    Checked by hand: with the gap judged against the period alone (no pace) every state
    restarted the stream, and an arm fed no velocity never left rest (test_scenarios'
    lwr_s6_trap counterfactual: +98 mm, the patch never reached). Such a drive goes on with a
    command for longer than its 10 ms between states, and says so: ``drive_extrapolation``
    (the default 10 ms is the sim's drive, which stops 10 ms after a command's period).
    """
    d = fast_drive(lwr, drive_extrapolation=0.05)
    slow = 5 * PERIOD_NS

    def carried(gap_ns: int) -> None:  # the drive went on at the command's velocity until now
        d.state(d.stamp + gap_ns, q=d.q + d.v * (gap_ns * 1e-9 - DT))

    for _ in range(40):
        carried(slow)
    before = d.s.counters["stream_restarts"]
    for _ in range(20):
        carried(slow)
    assert d.s.counters["stream_restarts"] == before, "a steady slow stream restarted"
    carried(5 * slow)
    assert d.s.counters["stream_restarts"] == before + 1
