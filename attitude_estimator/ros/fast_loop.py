"""``FastLoop``: a cheaper main loop than ``rclpy.spin`` for one :class:`AttitudeEstimatorNode`.

What it waits on and how each entity is served:

* **every subscription of the node**, in one small wait set reused across wake-ups (plus the
  stop and SIGINT/SIGTERM guard conditions), rebuilt when the node's subscriptions change
  (``use_sim_time`` set at runtime adds ``/clock``);

  * the raw subscriptions the node registered in
    :attr:`~.node.AttitudeEstimatorNode.raw_handlers` (``imu/data_raw``, ``imu/mag``): after
    each wake-up every queued message is taken as bytes and handed to its handler, the same
    function the subscription callback is, so outputs are identical to the plain executor
    path; the inputs are taken in the node's order, magnetometer first (the estimator holds
    each magnetometer sample until the IMU stream passes its stamp, so the order of arrival
    does not change the result);
  * any other subscription (the TimeSource's ``/clock`` with ``use_sim_time``): taken
    directly too, and its callback called as the executor would (with the message, or with
    message and info); it must be a plain function (a coroutine raises ``TypeError``);

* **timers, services, clients, guard conditions and waitables (QoS events)**: polled every
  ``period`` s (``executor_period``) with a zero-timeout wait on a second wait set; only when
  one of them is ready does ``executor.spin_once(timeout_sec=0)`` run (the full executor costs
  ~0.5 ms per call, the poll ~10 µs). Trade-off: the diagnostics timer and parameter requests
  are served up to ``period`` late; a smaller period costs more idle CPU.

Subscriptions are served as soon as they wake the loop, unless ``min_wake_interval`` > 0 and
the last wake-up that took messages began less than that interval ago: then the loop sleeps
until it has passed and takes everything queued meanwhile. So wake-ups that take messages are
at least ``min_wake_interval`` apart: a stream slower than ``1 / min_wake_interval`` is served
exactly as with 0 (no sleep, no added latency), a faster one in batches (each wake-up costs
~20 µs in ``rcl_wait`` alone plus the context switches; a batch shares them), each message
delayed by less than the interval.

Context shutdown is noticed through ``Context.on_shutdown`` (a flag read after every wait)
instead of ``Context.ok()`` per wake-up (2.9 µs a call, measured); ``ok()`` is still asked
before each poll of the executor's entities. The bare wait sets, taking messages from a
subscription's handle and reading how a callback wants its message are rclpy internals, reached
through :mod:`.compat` (which checks them on import).
"""

from __future__ import annotations

import contextlib
import inspect
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor
from rclpy.guard_condition import GuardCondition
from rclpy.signals import (
    SignalHandlerGuardCondition,
    SignalHandlerOptions,
    get_current_signal_handlers_options,
)

from attitude_estimator.ros import compat

if TYPE_CHECKING:
    from attitude_estimator.ros.node import AttitudeEstimatorNode

MAX_EXECUTOR_CALLBACKS = 16
"""Executor callbacks run per poll at most: a steady IMU stream must not starve."""


class FastLoop:
    """Run one :class:`~.node.AttitudeEstimatorNode` (see the module docstring).

    ``period`` (s) and ``min_wake_interval`` (s) default to the node's ``executor_period`` and
    ``min_wake_interval`` parameters. ``executor`` must hold the node; it serves timers,
    services and clients. Statistics since construction, for tests and benchmarks:
    :attr:`wake_ups` (wake-ups that took at least one raw message), :attr:`messages_taken`
    (raw messages taken directly) and :attr:`executor_polls` (polls of the executor's
    entities).
    """

    def __init__(self, node: AttitudeEstimatorNode, executor: Executor,
                 period: float | None = None, min_wake_interval: float | None = None) -> None:
        self._node = node
        self._executor = executor
        self._context = node.context
        if period is None:
            period = node.get_parameter("executor_period").value
        if min_wake_interval is None:
            min_wake_interval = node.get_parameter("min_wake_interval").value
        self._period_ns = int(period * 1e9)
        self._min_wake_interval = float(min_wake_interval)
        self._interval_ns = int(self._min_wake_interval * 1e9)
        self._last_take_ns = -self._interval_ns  # monotonic ns, start of the last taking wake-up
        self._shut_down = not self._context.ok()
        self._context.on_shutdown(self._on_context_shutdown)  # weak: gone with the loop
        self.wake_ups = 0
        self.messages_taken = 0
        self.executor_polls = 0
        # wakes the wait when rclpy's own SIGINT/SIGTERM handlers are installed (main() uses
        # its own handlers and request_stop instead)
        self._signal_guard = None
        if get_current_signal_handlers_options() != SignalHandlerOptions.NO:
            self._signal_guard = SignalHandlerGuardCondition(self._context)
        self._stop_guard: GuardCondition | None = GuardCondition(None, None, self._context)
        self._stop_requested = False
        self._guard_handles = [g.handle for g in (self._signal_guard, self._stop_guard)
                               if g is not None]
        self._next_poll_ns = 0
        self._wait_set = self._poll_set = None
        self._wait_sizes: tuple[int, ...] = ()
        self._poll_sizes: tuple[int, ...] = ()
        self._refresh_entities()

    # ------------------------------------------------------------------ entities
    def _refresh_entities(self) -> None:
        """(Re)collect the node's entities; new wait sets where their numbers changed."""
        node = self._node
        raw_handlers = node.raw_handlers
        subscriptions = list(node.subscriptions)
        raw = [s for s in subscriptions if s in raw_handlers]
        self._raw: list[tuple[Callable[[type, bool], Any], type, Callable[[bytes], None]]] = [
            (compat.message_taker(s), s.msg_type, raw_handlers[s]) for s in raw]
        self._direct = [s for s in subscriptions if s not in raw_handlers]
        for s in self._direct:
            if inspect.iscoroutinefunction(s.callback):
                raise TypeError(f"FastLoop calls subscription callbacks directly: the "
                                f"coroutine callback of {s.topic_name} is not supported")
        self._subscription_handles = [s.handle for s in raw + self._direct]
        sizes = (len(self._subscription_handles), len(self._guard_handles))
        if sizes != self._wait_sizes:
            self._wait_sizes = sizes
            self._wait_set = compat.wait_set(self._context, *sizes)

        self._timers = [t.handle for t in node.timers]
        self._services = [s.handle for s in node.services]
        self._clients = [c.handle for c in node.clients]
        self._guards = [g.handle for g in node.guards]
        self._waitables = list(node.waitables)
        events = sum(w.get_num_entities().num_events for w in self._waitables)
        sizes = (0, len(self._guards), len(self._timers), len(self._clients),
                 len(self._services), events)
        if sizes != self._poll_sizes:
            self._poll_sizes = sizes
            self._poll_set = compat.wait_set(self._context, *sizes)

    def _executor_work_ready(self) -> bool:
        """Zero-timeout wait on timers, services, clients, guards and waitables."""
        ws = self._poll_set
        ws.clear_entities()
        for handle in self._guards:
            ws.add_guard_condition(handle)
        for handle in self._timers:
            ws.add_timer(handle)
        for handle in self._services:
            ws.add_service(handle)
        for handle in self._clients:
            ws.add_client(handle)
        for waitable in self._waitables:
            waitable.add_to_wait_set(ws)
        ws.wait(0)
        return bool(ws.get_ready_entities("timer") or ws.get_ready_entities("service")
                    or ws.get_ready_entities("client")
                    or ws.get_ready_entities("guard_condition")
                    or any(w.is_ready(ws) for w in self._waitables))

    def _on_context_shutdown(self) -> None:
        """``Context.on_shutdown`` callback (under the context's lock: a flag only)."""
        self._shut_down = True

    def _take_raw(self) -> int:
        """Take every queued message of the raw subscriptions, one subscription after the
        other in the node's order (the magnetometer before the IMU, as an executor serves
        them), and hand each to its handler; returns how many."""
        taken = 0
        for take, msg_type, handler in self._raw:
            while (message := take(msg_type, True)) is not None:
                handler(message[0])
                taken += 1
        return taken

    def _take_direct(self) -> bool:
        """Take every queued message of the non-raw subscriptions and call their callbacks
        as the executor does; True if any message was taken."""
        took = False
        for sub in self._direct:
            with_info = compat.takes_message_info(sub)
            take = compat.message_taker(sub)
            while True:
                with sub.handle:
                    message = take(sub.msg_type, sub.raw)
                if message is None:
                    break
                took = True
                if with_info:
                    sub.callback(*message)
                else:
                    sub.callback(message[0])
        return took

    # ------------------------------------------------------------------ loop
    def spin_once(self, timeout_sec: float) -> int:
        """Wait ≤ ``timeout_sec`` s on the subscriptions (then, with ``min_wake_interval``, sleep
        until it has passed since the last wake-up that took messages), take every queued
        message, poll the executor's entities when due. Returns the number of raw messages
        taken directly."""
        ws = self._wait_set
        handles = self._subscription_handles
        if not self._enter(handles):
            return 0
        try:
            ws.clear_entities()
            for handle in handles:
                ws.add_subscription(handle)
            for handle in self._guard_handles:
                ws.add_guard_condition(handle)
            ws.wait(int(timeout_sec * 1e9))
            if self._interval_ns:  # at most one taking wake-up per min_wake_interval
                now = time.monotonic_ns()
                not_before = self._last_take_ns + self._interval_ns
                if now < not_before and not self._stop_requested:
                    time.sleep((not_before - now) * 1e-9)
                    now = not_before
            taken = self._take_raw()
            took_other = bool(self._direct) and self._take_direct()
        finally:
            for handle in handles:
                handle.__exit__(None, None, None)
        if taken:
            self.wake_ups += 1
            self.messages_taken += taken
            if self._interval_ns:
                self._last_take_ns = now
        if not (self._stop_requested or self._shut_down):
            self._poll_when_due(took_other)
        return taken

    def _enter(self, handles: list[Any]) -> bool:
        """Enter every subscription handle, so that none is destroyed while the wait set points
        at it. False (nothing left entered, entities re-collected) if one was destroyed since
        the last refresh."""
        entered = 0
        try:
            for handle in handles:
                handle.__enter__()
                entered += 1
        except InvalidHandle:
            for handle in handles[:entered]:
                handle.__exit__(None, None, None)
            self._refresh_entities()
            return False
        return True

    def _poll_when_due(self, took_other: bool) -> None:
        """Poll the executor's entities when ``period`` has passed since the last poll;
        otherwise, if a direct callback ran (``took_other``: it may have created or destroyed
        entities), re-collect the entities."""
        now = time.monotonic_ns()
        if now >= self._next_poll_ns:
            if not self._context.ok():  # shut down without on_shutdown (belt and braces)
                self._shut_down = True
                return
            self._next_poll_ns = now + self._period_ns
            self._poll_executor()
        elif took_other:
            self._refresh_entities()

    def _poll_executor(self) -> None:
        """Run the executor while its entities have work (bounded). Entities are re-collected
        after every callback: one may have created or destroyed some (``use_sim_time`` set to
        false destroys the ``/clock`` subscription and its QoS event handlers)."""
        self.executor_polls += 1
        for _ in range(MAX_EXECUTOR_CALLBACKS):
            try:
                ready = self._executor_work_ready()
            except InvalidHandle:  # destroyed since the last refresh: let the executor see
                ready = True
            if not ready:
                break
            self._executor.spin_once(timeout_sec=0)
            self._refresh_entities()
        self._refresh_entities()

    def request_stop(self) -> None:
        """Make :meth:`spin` return (safe from a signal handler or another thread, any number
        of times, also after :meth:`destroy`)."""
        if self._stop_requested:
            return
        self._stop_requested = True
        guard = self._stop_guard
        if guard is not None:
            with contextlib.suppress(InvalidHandle):  # destroyed meanwhile: nothing to wake
                guard.trigger()

    def spin(self) -> None:
        """Run until :meth:`request_stop` or the context shuts down."""
        spin_once = self.spin_once
        monotonic_ns = time.monotonic_ns
        while not self._stop_requested and not self._shut_down:
            spin_once(max(self._next_poll_ns - monotonic_ns(), 0) * 1e-9)

    def destroy(self) -> None:
        """Release the wait sets and the guard conditions (before the node / context);
        :meth:`request_stop` is a no-op from here on."""
        self._stop_requested = True
        guard, self._stop_guard = self._stop_guard, None
        self._wait_set = self._poll_set = None
        self._raw, self._direct = [], []
        self._subscription_handles = []
        self._timers, self._services, self._clients, self._guards = [], [], [], []
        self._waitables = []
        self._guard_handles = []
        if guard is not None:
            guard.destroy()
        if self._signal_guard is not None:
            self._signal_guard.destroy()
