"""make_executor (reldist_ros.nodes.executor) and the executors it makes, in-process.

Every behaviour test runs on rclpy's EventsExecutor (the nodes' default) and, as the
reference, on SingleThreadedExecutor (the ``rig`` fixture is parametrised ``events`` /
``rclpy``). Where the EventsExecutor of the pinned rclpy behaves differently, the ``events``
case is a strict xfail with the difference as its reason (EVENTS_DIFFERS), so that the list
stays true: a fix in rclpy turns it into an XPASS failure. The nodes use none of those corners
(no coroutine callbacks, no subscription destroyed in a callback, no guard conditions).

Nothing asserts wall-clock speed: waits are spins with deadlines, and a rate is a generous
range of counts over a spin window.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import pytest
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

from reldist_ros.nodes.executor import DEFAULT_EXECUTOR, EXECUTOR_KINDS, make_executor

pytestmark = pytest.mark.realtime  # timer counts over spin windows

EXECUTORS: dict[str, Callable[..., Executor]] = {"events": EventsExecutor, "rclpy": SingleThreadedExecutor}
DEADLINE_S = 5.0  # [s] the longest any wait for an expected event may take
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)

GUARDS = "guard condition callbacks run differently"
# Test (with its other parameters) -> how the pinned rclpy's EventsExecutor differs there.
EVENTS_DIFFERS = {
    "test_subscription_destroyed_in_its_callback_is_not_called_again": (
        "the messages already queued are still delivered after destroy_subscription"
    ),
    "test_two_subscriptions_that_destroy_each_other_run_once": "both run: queued messages outlive it",
    "test_a_timer_destroyed_with_its_own_destroy_does_not_stop_the_others": "the other timers stop",
    "test_coroutine_callback_awaiting_a_client_future_finishes[subscription]": "the coroutine never finishes",
    "test_guard_condition_callback_runs_once_per_trigger": GUARDS,
    "test_a_guard_trigger_is_not_lost_when_another_callback_raises": GUARDS,
    "test_a_guard_trigger_while_its_group_is_busy_runs_later": GUARDS,
    "test_an_exception_in_a_callback_comes_out_of_spin_once[subscription]": (
        "a subscription callback's exception is logged and swallowed"
    ),
    "test_an_exception_in_a_callback_comes_out_of_spin_once[guard]": GUARDS,
    "test_spin_once_after_shutdown_returns_at_once_and_runs_nothing": (
        "after shutdown() spin_once waits out its timeout"
    ),
}
# Cases that crash the process on the EventsExecutor (a segfault would end the test run).
EVENTS_CRASHES = {"test_coroutine_that_raises_after_awaiting_raises_once_and_spinning_goes_on"}


@dataclass
class Rig:
    """One executor and the nodes it spins; everything is destroyed after the test."""

    context: rclpy.Context
    executor: Executor
    nodes: list[Node] = field(default_factory=list)

    def node(self, name: str, **kw) -> Node:
        node = rclpy.create_node(name, context=self.context, **kw)
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, condition: Callable[[], object], timeout: float = DEADLINE_S) -> bool:
        """Spin until ``condition()`` is true or the deadline passes; whether it became true."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.02)
        return True

    def spin_for(self, seconds: float) -> int:
        """Spin for ``seconds`` (whatever happens); the number of spin_once calls."""
        deadline = time.monotonic() + seconds
        spins = 0
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)
            spins += 1
        return spins

    def connect(self, pub, sub) -> None:
        """Wait until ``pub`` and ``sub`` have matched each other."""
        assert self.spin_until(lambda: pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0)


@contextmanager
def running(context: rclpy.Context, executor_class: Callable[..., Executor]) -> Iterator[Rig]:
    """A rig on a new executor of ``executor_class``; its executor and nodes go afterwards."""
    r = Rig(context, executor_class(context=context))
    try:
        yield r
    finally:
        r.executor.shutdown()
        for node in r.nodes:
            node.destroy_node()


def _case(request: pytest.FixtureRequest) -> str:
    """The test's name with its other parameters, without the executor's: ``name[a-b]``."""
    name = request.node.originalname
    callspec = getattr(request.node, "callspec", None)
    others = [str(v) for k, v in (callspec.params.items() if callspec else []) if k != "rig"]
    return f"{name}[{'-'.join(others)}]" if others else name


@pytest.fixture(params=sorted(EXECUTORS))
def rig(request: pytest.FixtureRequest, ros_context: rclpy.Context) -> Iterator[Rig]:
    if request.param == "events":
        case = _case(request)
        if request.node.originalname in EVENTS_CRASHES:
            pytest.skip("crashes the process on the EventsExecutor")
        if case in EVENTS_DIFFERS:
            request.applymarker(
                pytest.mark.xfail(strict=True, reason=f"EventsExecutor: {EVENTS_DIFFERS[case]}")
            )
    with running(ros_context, EXECUTORS[request.param]) as r:
        yield r


# --------------------------------------------------------------------------- subscriptions
def test_subscription_gets_a_burst_in_order_none_lost(rig: Rig) -> None:
    """30 Float64s published at once (QoS depth 50) all arrive, in order."""
    node = rig.node("burst")
    got: list[float] = []
    sub = node.create_subscription(Float64, "burst", lambda m: got.append(m.data), RELIABLE)
    pub = node.create_publisher(Float64, "burst", RELIABLE)
    rig.connect(pub, sub)
    for i in range(30):
        pub.publish(Float64(data=float(i)))
    assert rig.spin_until(lambda: len(got) >= 30)
    rig.spin_for(0.1)
    assert got == [float(i) for i in range(30)]


def test_raw_subscription_gets_the_cdr_bytes(rig: Rig) -> None:
    """raw=True: the callback gets bytes, which deserialise to the message published."""
    node = rig.node("raw")
    got: list[object] = []
    sub = node.create_subscription(Float64, "raw", got.append, RELIABLE, raw=True)
    pub = node.create_publisher(Float64, "raw", RELIABLE)
    rig.connect(pub, sub)
    for x in (1.5, -2.25):
        pub.publish(Float64(data=x))
    assert rig.spin_until(lambda: len(got) >= 2)
    assert all(isinstance(b, bytes) for b in got)
    assert [deserialize_message(b, Float64).data for b in got] == [1.5, -2.25]


def test_subscription_created_in_a_callback_is_picked_up(rig: Rig) -> None:
    """A subscription created from inside a callback receives the messages published after it."""
    node = rig.node("creator")
    late: list[float] = []
    made = []

    def on_first(msg: Float64) -> None:
        if not made:
            made.append(node.create_subscription(Float64, "late", lambda m: late.append(m.data), RELIABLE))

    first_sub = node.create_subscription(Float64, "first", on_first, RELIABLE)
    first_pub = node.create_publisher(Float64, "first", RELIABLE)
    late_pub = node.create_publisher(Float64, "late", RELIABLE)
    rig.connect(first_pub, first_sub)
    first_pub.publish(Float64(data=0.0))
    assert rig.spin_until(lambda: bool(made))
    rig.connect(late_pub, made[0])
    late_pub.publish(Float64(data=7.0))
    assert rig.spin_until(lambda: late == [7.0])


def test_subscription_destroyed_in_its_callback_is_not_called_again(rig: Rig) -> None:
    """A burst of 5 is waiting; the callback destroys its subscription at the first: one call."""
    node = rig.node("selfdestroy")
    calls: list[float] = []
    subs = []

    def once(msg: Float64) -> None:
        calls.append(msg.data)
        node.destroy_subscription(subs[0])

    subs.append(node.create_subscription(Float64, "once", once, RELIABLE))
    pub = node.create_publisher(Float64, "once", RELIABLE)
    rig.connect(pub, subs[0])
    for i in range(5):
        pub.publish(Float64(data=float(i)))
    assert rig.spin_until(lambda: bool(calls))
    rig.spin_for(0.2)
    assert calls == [0.0]


def test_two_subscriptions_that_destroy_each_other_run_once(rig: Rig) -> None:
    """Both have a message in the same wait; whichever runs first destroys the other: one call."""
    node = rig.node("mutual")
    calls: list[str] = []
    subs: dict[str, object] = {}

    def make(name: str, other: str):
        def callback(msg: Float64) -> None:
            calls.append(name)
            if other in subs:
                node.destroy_subscription(subs.pop(other))

        return callback

    subs["a"] = node.create_subscription(Float64, "ta", make("a", "b"), RELIABLE)
    subs["b"] = node.create_subscription(Float64, "tb", make("b", "a"), RELIABLE)
    pa = node.create_publisher(Float64, "ta", RELIABLE)
    pb = node.create_publisher(Float64, "tb", RELIABLE)
    rig.connect(pa, subs["a"])
    rig.connect(pb, subs["b"])
    pa.publish(Float64(data=1.0))
    pb.publish(Float64(data=2.0))
    time.sleep(0.1)  # let both messages arrive, so one wait sees both ready (not an assertion)
    assert rig.spin_until(lambda: bool(calls))
    rig.spin_for(0.2)
    assert len(calls) == 1, calls


def test_qos_event_handler_waitable_is_run(rig: Rig) -> None:
    """A subscription's 'matched' event callback (a waitable) runs when a publisher appears."""
    node = rig.node("events")
    matched = []
    events = SubscriptionEventCallbacks(matched=lambda info: matched.append(info.current_count))
    node.create_subscription(Float64, "ev", lambda m: None, RELIABLE, event_callbacks=events)
    rig.spin_for(0.05)
    assert matched == []
    node.create_publisher(Float64, "ev", RELIABLE)
    assert rig.spin_until(lambda: bool(matched))
    assert matched[-1] == 1


# --------------------------------------------------------------------------- timers
def test_timers_fire_at_roughly_their_rate(rig: Rig) -> None:
    """Over a 0.6 s spin window a 50 Hz timer fires about 30 times and a 10 Hz one about 6."""
    node = rig.node("timers")
    fast: list[float] = []
    slow: list[float] = []
    node.create_timer(0.02, lambda: fast.append(time.monotonic()))
    node.create_timer(0.1, lambda: slow.append(time.monotonic()))
    start = time.monotonic()
    rig.spin_for(0.6)
    window = time.monotonic() - start
    # at most one call per period (rcl timers skip missed periods, they never catch up)
    assert 8 <= len(fast) <= window / 0.02 + 2, len(fast)
    assert 2 <= len(slow) <= window / 0.1 + 2, len(slow)
    assert len(fast) >= 2 * len(slow)


def test_cancelled_timer_stops_and_reset_restarts_it(rig: Rig) -> None:
    """cancel(): no more calls while spinning; reset(): calls again."""
    node = rig.node("cancel")
    calls: list[int] = []
    timer = node.create_timer(0.01, lambda: calls.append(1))
    assert rig.spin_until(lambda: len(calls) >= 3)
    timer.cancel()
    n = len(calls)
    rig.spin_for(0.25)
    assert timer.is_canceled() and len(calls) == n
    timer.reset()
    assert rig.spin_until(lambda: len(calls) >= n + 3)


def test_destroyed_timer_is_never_called_again(rig: Rig) -> None:
    """node.destroy_timer from outside and from its own callback (a one-shot); spinning goes on."""
    node = rig.node("destroy")
    ticks: list[int] = []
    outside: list[int] = []
    one_shot: list[int] = []
    node.create_timer(0.01, lambda: ticks.append(1))
    t_out = node.create_timer(0.01, lambda: outside.append(1))
    holder = []

    def fire_once() -> None:
        one_shot.append(1)
        node.destroy_timer(holder[0])

    holder.append(node.create_timer(0.01, fire_once))
    assert rig.spin_until(lambda: len(outside) >= 2 and one_shot)
    assert node.destroy_timer(t_out)
    n_out, n_ticks = len(outside), len(ticks)
    rig.spin_for(0.25)
    assert len(outside) == n_out and one_shot == [1]
    assert len(ticks) >= n_ticks + 5  # the surviving timer kept running


def test_a_timer_destroyed_with_its_own_destroy_does_not_stop_the_others(rig: Rig) -> None:
    """timer.destroy(): that timer stops, the other timer of the node keeps firing."""
    node = rig.node("direct")
    ticks: list[int] = []
    gone: list[int] = []
    node.create_timer(0.01, lambda: ticks.append(1))
    t = node.create_timer(0.01, lambda: gone.append(1))
    assert rig.spin_until(lambda: gone and ticks)
    t.destroy()
    n_gone, n_ticks = len(gone), len(ticks)
    rig.spin_for(0.25)
    assert len(gone) == n_gone
    assert len(ticks) >= n_ticks + 5


# --------------------------------------------------------------------------- services, coroutines
def set_bool_service(node: Node, calls: list[bool] | None = None, **kw):
    def handle(request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if calls is not None:
            calls.append(request.data)
        response.success = request.data
        response.message = f"got {request.data}"
        return response

    return node.create_service(SetBool, "set_bool", handle, **kw)


def test_service_and_client_on_one_executor(rig: Rig) -> None:
    """call_async + spin_until_future_complete gets each response."""
    server = rig.node("server")
    client_node = rig.node("client")
    calls: list[bool] = []
    set_bool_service(server, calls)
    client = client_node.create_client(SetBool, "set_bool")
    assert client.wait_for_service(timeout_sec=DEADLINE_S)
    for data in (True, False, True):
        future = client.call_async(SetBool.Request(data=data))
        rig.executor.spin_until_future_complete(future, timeout_sec=DEADLINE_S)
        assert future.done()
        assert (future.result().success, future.result().message) == (data, f"got {data}")
    assert calls == [True, False, True]


def test_spin_until_future_complete_returns_at_its_timeout(rig: Rig) -> None:
    """A future nobody completes: spin_until_future_complete gives up (generous bound)."""
    rig.node("idle").create_timer(0.01, lambda: None)
    future = Future()
    start = time.monotonic()
    rig.executor.spin_until_future_complete(future, timeout_sec=0.3)
    assert not future.done()
    assert 0.25 <= time.monotonic() - start < 3.0


@pytest.mark.slow
@pytest.mark.parametrize("trigger", ["timer", "subscription"])
def test_coroutine_callback_awaiting_a_client_future_finishes(rig: Rig, trigger: str) -> None:
    """An async callback awaits client.call_async(); it is resumed and finishes; then runs again."""
    node = rig.node("coro")
    set_bool_service(rig.node("coro_server"))  # not in the group the awaiting callback holds
    client = node.create_client(SetBool, "set_bool", callback_group=MutuallyExclusiveCallbackGroup())
    assert client.wait_for_service(timeout_sec=DEADLINE_S)
    started: list[int] = []
    finished: list[str] = []

    async def callback(*_: object) -> None:
        started.append(1)
        response = await client.call_async(SetBool.Request(data=True))
        finished.append(response.message)

    if trigger == "timer":
        node.create_timer(0.02, callback)
    else:
        sub = node.create_subscription(Float64, "go", callback, RELIABLE)
        pub = node.create_publisher(Float64, "go", RELIABLE)
        rig.connect(pub, sub)
        for i in range(3):
            pub.publish(Float64(data=float(i)))
    # a second run needs the callback group released by the first one's end
    assert rig.spin_until(lambda: len(finished) >= 2)
    assert finished[:2] == ["got True", "got True"]
    assert len(started) - len(finished) <= 1


def test_coroutine_that_raises_after_awaiting_raises_once_and_spinning_goes_on(rig: Rig) -> None:
    """The exception comes out of one spin_once; later spins run the other callbacks normally."""
    node = rig.node("coro_raise")
    gate = Future()
    started: list[int] = []

    async def fails_later() -> None:
        started.append(1)
        await gate
        raise ValueError("late boom")

    holder = [node.create_timer(0.01, fails_later)]
    assert rig.spin_until(lambda: bool(started))
    node.destroy_timer(holder[0])  # one run of it is enough
    ticks: list[int] = []
    node.create_timer(0.01, lambda: ticks.append(1))
    gate.set_result(None)
    errors: list[BaseException] = []
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:
        try:
            rig.executor.spin_once(timeout_sec=0.02)
        except Exception as e:  # counted below
            errors.append(e)
    assert len(errors) == 1 and isinstance(errors[0], ValueError), errors[:3]
    assert len(ticks) >= 5


# --------------------------------------------------------------------------- guards, tasks
def test_guard_condition_callback_runs_once_per_trigger(rig: Rig) -> None:
    """Not before trigger(); once after it."""
    node = rig.node("guard")
    calls: list[int] = []
    gc = node.create_guard_condition(lambda: calls.append(1))
    rig.spin_for(0.1)
    assert calls == []
    gc.trigger()
    assert rig.spin_until(lambda: bool(calls))
    rig.spin_for(0.1)
    assert calls == [1]
    gc.trigger()
    assert rig.spin_until(lambda: len(calls) == 2)


def test_a_guard_trigger_is_not_lost_when_another_callback_raises(rig: Rig) -> None:
    """Two guards triggered before one wait; the first one's callback raises; the second still runs."""
    node = rig.node("guard_raise")
    calls: list[str] = []

    def bad() -> None:
        calls.append("bad")
        raise RuntimeError("guard boom")

    g_bad = node.create_guard_condition(bad)
    g_good = node.create_guard_condition(lambda: calls.append("good"))
    rig.spin_for(0.05)
    g_bad.trigger()
    g_good.trigger()
    with pytest.raises(RuntimeError, match="guard boom"):
        rig.spin_until(lambda: False, timeout=1.0)
    assert rig.spin_until(lambda: "good" in calls, timeout=1.0), calls


def test_a_guard_trigger_while_its_group_is_busy_runs_later(rig: Rig) -> None:
    """A coroutine of the node's default group awaits; the guard is triggered; it runs after."""
    node = rig.node("guard_busy")
    gate = Future()
    calls: list[str] = []

    async def waits() -> None:
        calls.append("wait")
        await gate
        calls.append("done")

    holder = [node.create_timer(0.01, waits)]
    gc = node.create_guard_condition(lambda: calls.append("gc"))
    assert rig.spin_until(lambda: "wait" in calls)
    node.destroy_timer(holder[0])
    gc.trigger()
    rig.spin_for(0.1)
    assert "gc" not in calls  # mutually exclusive with the awaiting coroutine
    gate.set_result(None)
    assert rig.spin_until(lambda: "gc" in calls, timeout=1.0), calls
    assert calls == ["wait", "done", "gc"]


def test_create_task_runs_functions_and_coroutines(rig: Rig) -> None:
    """create_task(fn, *args, **kw) runs fn once and holds its result; a coroutine task too."""
    node = rig.node("tasks")
    calls: list[tuple] = []

    def fn(a: int, b: int = 0) -> int:
        calls.append((a, b))
        return a + b

    task = rig.executor.create_task(fn, 2, b=3)
    rig.executor.spin_until_future_complete(task, timeout_sec=DEADLINE_S)
    assert task.done() and task.result() == 5 and calls == [(2, 3)]

    gate = Future()
    node.create_timer(0.02, lambda: gate.done() or gate.set_result(11))

    async def coro(x: int) -> int:
        return x + await gate

    task = rig.executor.create_task(coro, 4)
    rig.executor.spin_until_future_complete(task, timeout_sec=DEADLINE_S)
    assert task.done() and task.result() == 15
    rig.spin_for(0.05)
    assert calls == [(2, 3)]


# --------------------------------------------------------------------------- exceptions
@pytest.mark.slow
@pytest.mark.parametrize("kind", ["timer", "subscription", "guard"])
def test_an_exception_in_a_callback_comes_out_of_spin_once(rig: Rig, kind: str) -> None:
    """The callback's exception propagates from spin_once; the next spins run callbacks again."""
    node = rig.node("raiser")
    calls: list[int] = []

    def callback(*_: object) -> None:
        calls.append(1)
        if len(calls) == 1:
            raise ValueError(f"boom from {kind}")

    if kind == "timer":
        node.create_timer(0.01, callback)
    elif kind == "subscription":
        sub = node.create_subscription(Float64, "raise", callback, RELIABLE)
        pub = node.create_publisher(Float64, "raise", RELIABLE)
        rig.connect(pub, sub)
        pub.publish(Float64(data=1.0))
        pub.publish(Float64(data=2.0))
    else:
        gc = node.create_guard_condition(callback)
        gc.trigger()
    with pytest.raises(ValueError, match=f"boom from {kind}"):
        rig.spin_until(lambda: False, timeout=DEADLINE_S)
    if kind == "guard":
        gc.trigger()
    assert rig.spin_until(lambda: len(calls) >= 2)


# --------------------------------------------------------------------------- parameters
def test_parameters_are_set_through_the_parameter_services(rig: Rig) -> None:
    """Another node's AsyncParameterClient sets a declared parameter; a rejecting callback refuses."""
    target = rig.node("target")
    target.declare_parameter("gain", 1.0)
    caller = rig.node("caller")
    client = AsyncParameterClient(caller, "target")
    assert client.wait_for_services(timeout_sec=DEADLINE_S)

    def set_gain(value: float):
        future = client.set_parameters([Parameter("gain", value=value)])
        rig.executor.spin_until_future_complete(future, timeout_sec=DEADLINE_S)
        assert future.done()
        return future.result().results[0]

    assert set_gain(2.5).successful
    assert target.get_parameter("gain").value == 2.5
    future = client.get_parameters(["gain"])
    rig.executor.spin_until_future_complete(future, timeout_sec=DEADLINE_S)
    assert future.result().values[0].double_value == 2.5

    def reject_big(params: list[Parameter]) -> SetParametersResult:
        ok = all(p.value < 10.0 for p in params if p.name == "gain")
        return SetParametersResult(successful=ok, reason="" if ok else "gain too big")

    target.add_on_set_parameters_callback(reject_big)
    result = set_gain(50.0)
    assert not result.successful and result.reason == "gain too big"
    assert target.get_parameter("gain").value == 2.5
    assert set_gain(3.0).successful and target.get_parameter("gain").value == 3.0


# --------------------------------------------------------------------------- nodes, shutdown
def test_a_removed_node_no_longer_runs_and_a_re_added_one_does(rig: Rig) -> None:
    """remove_node stops its callbacks, the other node's go on; add_node again resumes them."""
    a = rig.node("a")
    b = rig.node("b")
    ticks = {"a": 0, "b": 0}

    def count(name: str) -> Callable[[], None]:
        def callback() -> None:
            ticks[name] += 1

        return callback

    a.create_timer(0.01, count("a"))
    b.create_timer(0.01, count("b"))
    assert not rig.executor.add_node(b)  # already there
    assert rig.spin_until(lambda: ticks["a"] >= 2 and ticks["b"] >= 2)
    rig.executor.remove_node(b)
    assert set(rig.executor.get_nodes()) == {a}
    n_a, n_b = ticks["a"], ticks["b"]
    rig.spin_for(0.25)
    assert ticks["b"] == n_b and ticks["a"] >= n_a + 5
    assert rig.executor.add_node(b)
    assert rig.spin_until(lambda: ticks["b"] >= n_b + 3)


@pytest.mark.slow
def test_spin_once_after_shutdown_returns_at_once_and_runs_nothing(rig: Rig) -> None:
    """After shutdown(), spin_once returns (even with a long timeout) without running callbacks."""
    node = rig.node("down")
    calls: list[int] = []
    node.create_timer(0.01, lambda: calls.append(1))
    assert rig.spin_until(lambda: bool(calls))
    assert rig.executor.shutdown()
    n = len(calls)
    time.sleep(0.05)  # the timer is due again
    start = time.monotonic()
    for _ in range(3):
        rig.executor.spin_once(timeout_sec=5.0)
        if time.monotonic() - start >= 2.5:
            break  # it waited out a timeout: the assertion below fails now as after three
    assert time.monotonic() - start < 2.5  # it did not wait out a 5 s timeout
    assert len(calls) == n
    assert rig.executor.get_nodes() == []


# --------------------------------------------------------------------------- make_executor
def test_make_executor_is_events_by_default_and_rclpys_on_request(
    ros_context: rclpy.Context, monkeypatch: pytest.MonkeyPatch
) -> None:
    """RELDIST_EXECUTOR unset or 'events': EventsExecutor; 'rclpy': SingleThreadedExecutor; else an error."""
    assert DEFAULT_EXECUTOR == "events" and set(EXECUTOR_KINDS) == set(EXECUTORS)
    events_type = type(EventsExecutor(context=ros_context))
    made = []
    try:
        monkeypatch.delenv("RELDIST_EXECUTOR", raising=False)
        made.append(make_executor(context=ros_context))
        assert type(made[-1]) is events_type
        monkeypatch.setenv("RELDIST_EXECUTOR", "rclpy")
        made.append(make_executor(context=ros_context))
        assert type(made[-1]) is SingleThreadedExecutor and made[-1].context is ros_context
        made.append(make_executor(context=ros_context, kind="events"))
        assert type(made[-1]) is events_type
        monkeypatch.setenv("RELDIST_EXECUTOR", "lean")
        with pytest.raises(ValueError, match="'lean' is not one of"):
            make_executor(context=ros_context)
    finally:
        for e in made:
            e.shutdown()
