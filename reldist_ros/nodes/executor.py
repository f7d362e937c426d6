"""A single-threaded executor that keeps its wait plan between spins.

rclpy's :class:`~rclpy.executors.SingleThreadedExecutor` rebuilds its whole wait set in Python
for every callback it runs (filters every entity of every node, enters each handle through an
``ExitStack``, allocates a new ``WaitSet``), wraps each callback in a ``Task`` and triggers its
own guard condition twice per callback, which wakes the next wait at once for nothing. At a
1 kHz control loop on two cores that overhead is about half of each node's CPU (measured with
py-spy on the controller and the sim).

:class:`LeanExecutor` runs the same callbacks with the same rclpy take functions, but

* collects the entities only when they change (a node creating or destroying one wakes the
  executor, as in rclpy; so does adding or removing a node) and keeps one ``WaitSet``;
* calls each callback directly; a coroutine callback that awaits is resumed on later spins;
* takes subscriptions before timers in a spin (a fresh ``joint_states`` is answered before
  a control timer that fell due in the same wait).

It honours callback groups (one callback at a time in this thread), guard conditions,
waitables (QoS event handlers), services, clients and tasks from :meth:`create_task`.
``RELDIST_EXECUTOR=rclpy`` in the environment makes :func:`make_executor` return rclpy's own.
"""

from __future__ import annotations

import os
from collections.abc import Coroutine
from typing import Any

from rclpy.context import Context
from rclpy.exceptions import InvalidHandle
from rclpy.executors import (
    Executor,
    ExternalShutdownException,
    SingleThreadedExecutor,
    TimeoutObject,
)
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.task import Future
from rclpy.utilities import timeout_sec_to_nsec
from rclpy.waitable import NumberOfEntities

MAX_WAIT_WITH_PENDING_NS = 1_000_000  # [ns] poll this often while a coroutine callback awaits


class _Plan:
    """The entities of all nodes at one moment, and a WaitSet sized for them."""

    def __init__(self, executor: LeanExecutor, nodes: list[Node]) -> None:
        # Entities destroyed by their own destroy() stay listed on their node: leave them out.
        self.subscriptions = [s for n in nodes for s in n.subscriptions if _valid(s.handle)]
        self.timers = [t for n in nodes for t in n.timers if _valid(t.handle)]
        self.services = [s for n in nodes for s in n.services if _valid(s.handle)]
        self.clients = [c for n in nodes for c in n.clients if _valid(c.handle)]
        self.node_guards = [g for n in nodes for g in n.guards if _valid(g.handle)]
        self.waitables = [w for n in nodes for w in n.waitables if _valid(w)]
        self.guards = [*self.node_guards, executor._guard, executor._sigint_gc]
        extra = NumberOfEntities()  # what the waitables add to the wait set
        for w in self.waitables:
            extra += w.get_num_entities()
        self.handles = [
            e.handle
            for group in (self.subscriptions, self.timers, self.services, self.clients, self.guards)
            for e in group
        ]
        with executor.context.handle:
            self.wait_set = _rclpy.WaitSet(
                len(self.subscriptions) + extra.num_subscriptions,
                len(self.guards) + extra.num_guard_conditions,
                len(self.timers) + extra.num_timers,
                len(self.clients) + extra.num_clients,
                len(self.services) + extra.num_services,
                extra.num_events,
                executor.context.handle,
            )


class LeanExecutor(Executor):
    """Run callbacks in the spinning thread, with a wait plan rebuilt only on change."""

    def __init__(self, *, context: Context | None = None) -> None:
        """Same as rclpy's executors: ``context`` defaults to the global one."""
        super().__init__(context=context)
        self._plan: _Plan | None = None
        self._generation = 0  # bumped by every change of the entities
        self._pending: list[tuple[Coroutine[Any, Any, Any], Any]] = []  # (awaiting callback, entity)

    # Anything that changes the entity set goes through one of these three.
    def _invalidate(self) -> None:
        self._generation += 1
        self._plan = None

    def wake(self) -> None:
        """Rebuild the wait plan on the next spin (entities changed) and wake a waiting spin."""
        self._invalidate()
        super().wake()

    def add_node(self, node: Node) -> bool:
        """Add ``node``; its entities join the next wait."""
        self._invalidate()
        return super().add_node(node)

    def remove_node(self, node: Node) -> None:
        """Remove ``node``; its entities leave the next wait."""
        self._invalidate()
        super().remove_node(node)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Stop, as rclpy's executors do, and drop the wait plan."""
        self._invalidate()
        return super().shutdown(timeout_sec)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` (None: forever) and run every callback that is ready."""
        self._spin_once(timeout_sec)

    def spin_once_until_future_complete(
        self, future: Future, timeout_sec: float | TimeoutObject | None = None
    ) -> None:
        """One spin that also returns when ``future`` is done."""
        # Only wake the wait: a done future changes no entity, so the plan stays.
        future.add_done_callback(lambda _: Executor.wake(self))
        if not future.done():
            self._spin_once(timeout_sec)

    # ------------------------------------------------------------------ internals
    def _spin_once(self, timeout_sec: float | TimeoutObject | None) -> None:
        if self._is_shutdown:
            return
        self._run_tasks()
        if isinstance(timeout_sec, TimeoutObject):
            timeout_sec = timeout_sec.timeout
        timeout_ns = timeout_sec_to_nsec(timeout_sec)
        if self._pending:
            self._resume_pending()
            if timeout_ns < 0 or timeout_ns > MAX_WAIT_WITH_PENDING_NS:
                timeout_ns = MAX_WAIT_WITH_PENDING_NS
        for _ in range(2):  # a second try with a new plan if an entity died since the last one
            plan = self._current_plan()
            entered: list[Any] = []
            try:
                for h in plan.handles:
                    h.__enter__()
                    entered.append(h)
                for w in plan.waitables:
                    w.__enter__()
                    entered.append(w)
                break
            except InvalidHandle:
                for h in reversed(entered):
                    h.__exit__(None, None, None)
                self._invalidate()
        else:
            return
        # A guard triggered in an earlier wait whose callback did not run yet: trigger it again
        # (a wait resets the trigger), as rclpy's executors do.
        for g in plan.node_guards:
            if g._executor_triggered:
                g.trigger()
        ws = plan.wait_set
        try:
            ws.clear_entities()
            for s in plan.subscriptions:
                ws.add_subscription(s.handle)
            for g in plan.guards:
                ws.add_guard_condition(g.handle)
            for t in plan.timers:
                ws.add_timer(t.handle)
            for c in plan.clients:
                ws.add_client(c.handle)
            for s in plan.services:
                ws.add_service(s.handle)
            for w in plan.waitables:
                w.add_to_wait_set(ws)
            ws.wait(timeout_ns)
            if self._is_shutdown:
                return
            if not self._context.ok():
                raise ExternalShutdownException()
            ready_waitables = [w for w in plan.waitables if w.is_ready(ws)]
            subs_ready = set(ws.get_ready_entities("subscription"))
            timers_ready = set(ws.get_ready_entities("timer")) if plan.timers else ()
            services_ready = set(ws.get_ready_entities("service")) if plan.services else ()
            clients_ready = set(ws.get_ready_entities("client")) if plan.clients else ()
            guards_ready = set(ws.get_ready_entities("guard_condition")) if plan.node_guards else ()
            for g in plan.node_guards:
                if g.handle.pointer in guards_ready:
                    g._executor_triggered = True  # until its callback runs (_take_guard_condition)
        finally:
            for h in reversed(entered):
                h.__exit__(None, None, None)
        for s in plan.subscriptions:
            if s.handle.pointer in subs_ready:
                self._execute(s, self._take_subscription)
        for t in plan.timers:
            if t.handle.pointer in timers_ready and _timer_ready(t):
                self._execute(t, self._take_timer)
        for s in plan.services:
            if s.handle.pointer in services_ready:
                self._execute(s, self._take_service)
        for c in plan.clients:
            if c.handle.pointer in clients_ready:
                self._execute(c, self._take_client)
        for g in plan.node_guards:
            if g._executor_triggered:
                if g.callback is None:
                    g._executor_triggered = False
                else:
                    self._execute(g, self._take_guard_condition)
        for w in ready_waitables:
            self._execute(w, self._take_waitable)

    def _execute(self, entity: Any, take: Any) -> None:
        """Take the entity's data and run its callback now (rclpy's take functions)."""
        group = entity.callback_group
        if group is None:
            run = take(entity)
            if run is not None:
                self._start(run(), entity)
            return
        if not group.beginning_execution(entity):
            return  # its group is busy with an awaiting callback: it stays ready for later
        try:
            run = take(entity)
            if run is not None and self._start(run(), entity):
                return  # still running: the group is released when it finishes
        except BaseException:
            group.ending_execution(entity)
            raise
        group.ending_execution(entity)

    def _start(self, coro: Coroutine[Any, Any, Any], entity: Any) -> bool:
        """Run ``coro`` until it finishes or awaits; True if it awaits (kept pending)."""
        try:
            coro.send(None)
        except StopIteration:
            return False
        self._pending.append((coro, entity))
        return True

    def _resume_pending(self) -> None:
        pending, self._pending = self._pending, []
        for i, (coro, entity) in enumerate(pending):
            try:
                coro.send(None)
            except BaseException as exc:
                if entity.callback_group is not None:
                    entity.callback_group.ending_execution(entity)
                if not isinstance(exc, StopIteration):
                    self._pending.extend(pending[i + 1 :])  # the others stay pending
                    raise
                continue
            self._pending.append((coro, entity))

    def _run_tasks(self) -> None:
        """Step the tasks of :meth:`create_task` (rclpy Task objects) that are not done."""
        if not self._tasks:
            return
        with self._tasks_lock:
            tasks = list(self._tasks)
        try:
            for task, _, _ in tasks:
                if not task.executing() and not task.done():
                    task()
                    if task.done() and task.exception() is not None:
                        raise task.exception()  # as rclpy's executors do
        finally:
            with self._tasks_lock:
                self._tasks = [t for t in self._tasks if not t[0].done() and not t[0].cancelled()]

    def _current_plan(self) -> _Plan:
        plan = self._plan
        if plan is None:
            generation = self._generation
            plan = _Plan(self, self.get_nodes())
            if generation == self._generation:  # nothing changed while it was built
                self._plan = plan
        return plan


def _valid(handle: Any) -> bool:
    """Whether an rclpy handle (or waitable) can still be entered."""
    try:
        with handle:
            return True
    except InvalidHandle:
        return False


def _timer_ready(timer: Any) -> bool:
    try:
        with timer.handle:
            return bool(timer.handle.is_timer_ready())
    except InvalidHandle:
        return False


EXECUTOR_KINDS = ("lean", "events", "rclpy")


def make_executor(context: Context | None = None, kind: str | None = None) -> Executor:
    """The executor the nodes spin in, by ``kind`` (default: RELDIST_EXECUTOR, else ``lean``).

    ``lean``: :class:`LeanExecutor`; ``events``: rclpy.experimental.EventsExecutor;
    ``rclpy``: rclpy's SingleThreadedExecutor.
    """
    kind = kind or os.environ.get("RELDIST_EXECUTOR") or "lean"
    if kind == "rclpy":
        return SingleThreadedExecutor(context=context)
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind != "lean":
        raise ValueError(f"executor kind {kind!r} is not one of {EXECUTOR_KINDS}")
    return LeanExecutor(context=context)
