"""FastLoop in-process over real DDS: same outputs as the plain executor path, /clock served as
it arrives, min_wake_interval batches messages, executor_period spaces the executor's work.

The estimator node runs alone under :class:`FastLoop` (its own executor); the test node of
the harness (:mod:`helpers.node_harness`) publishes and records. Nothing here asserts a speed:
the loop's own counters (wake-ups, messages taken, executor polls) and the node's outputs show
what it did, with wide margins for a loaded 2-core machine (load only makes batches larger and
polls fewer).
"""

from __future__ import annotations

import math
import threading
import time

import pytest
from geometry_msgs.msg import QuaternionStamped
from helpers.dds import spin_until
from helpers.node_harness import (
    T0_NS,
    G,
    Harness,
    Sample,
    imu_message,
    magnetic_field,
    next_ns,
    roll_rotation,
    stamp_ns,
    still,
)
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from attitude_estimator.data.ros_convention import nanoseconds_to_stamp
from attitude_estimator.ros.fast_loop import FastLoop

pytestmark = pytest.mark.dds

SIM_T0_NS = 5_000 * 1_000_000_000  # origin of the simulated /clock


def fast_loop(h: Harness) -> tuple[FastLoop, SingleThreadedExecutor]:
    """``h.node`` under a FastLoop of its own (``period`` etc. from the node's parameters)."""
    executor = SingleThreadedExecutor()
    executor.add_node(h.node)
    return FastLoop(h.node, executor), executor


def test_plain_path_and_fast_loop_give_identical_outputs(harness_factory) -> None:
    """The same stream through the executor callback path and FastLoop → identical /attitude."""
    plain = harness_factory()
    # the fast node runs alone under FastLoop; its recorder shares the plain executor
    fast = harness_factory(executor=plain.executor, add_node_to_executor=False)
    loop, fast_executor = fast_loop(fast)
    a = still(T0_NS, 0.5)
    b = roll_rotation(next_ns(a), 0.5, 1.0)
    bad = [Sample(next_ns(b), accel=(0.0, 0.0, 0.0)), Sample(next_ns(b), gyro=(math.inf, 0, 0))]
    c = still(next_ns(b) - 3_000_000_000, 0.3, accel=(0.0, G * math.sin(0.5), G * math.cos(0.5)))
    stream = a + b + bad + c
    plain.send(stream)
    fast.send(stream)

    def both_done() -> bool:
        loop.spin_once(0.005)
        return (plain.node.counts["received"] == len(stream) == fast.node.counts["received"]
                and len(plain.attitudes) == plain.node.counts["published"]
                and len(fast.attitudes) == fast.node.counts["published"])

    assert spin_until(plain.executor, both_done, 20.0)

    def as_tuple(m: QuaternionStamped):
        q = m.quaternion
        return (stamp_ns(m), m.header.frame_id, q.x, q.y, q.z, q.w)

    assert len(plain.attitudes) > len(a)
    assert [as_tuple(m) for m in plain.attitudes] == [as_tuple(m) for m in fast.attitudes]
    assert plain.node.counts == fast.node.counts
    loop.destroy()
    fast_executor.shutdown()


@pytest.mark.parametrize("when", ["at_start", "at_runtime"])
def test_clock_is_taken_as_it_arrives(harness_factory, when: str) -> None:
    """With use_sim_time (at start, or set at runtime) the node clock follows every /clock
    message while the executor has nothing to do (executor_period 1 s, diagnostics every
    60 s): FastLoop waits on the TimeSource's /clock subscription itself."""
    h = harness_factory([Parameter("use_sim_time", value=when == "at_start"),
                         Parameter("executor_period", value=1.0),
                         Parameter("diagnostics_period", value=60.0)],
                        add_node_to_executor=False)
    loop, executor = fast_loop(h)
    if when == "at_runtime":  # directly, not through the service: no executor work at all
        h.node.set_parameters([Parameter("use_sim_time", value=True)])
    clock = h.peer.create_publisher(Clock, "/clock", 10)

    def spin_loop_until(predicate, timeout: float = 10.0) -> bool:
        def step() -> bool:
            loop.spin_once(0.005)
            return predicate()
        return spin_until(h.executor, step, timeout)

    assert spin_loop_until(lambda: clock.get_subscription_count() >= 1)
    for k in range(3):
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = nanoseconds_to_stamp(SIM_T0_NS + k * 1_000_000_000)
        clock.publish(msg)
        assert spin_loop_until(
            lambda k=k: h.node.get_clock().now().nanoseconds == SIM_T0_NS + k * 1_000_000_000
        ), f"node clock {h.node.get_clock().now()} never took /clock message {k}"
    if when == "at_runtime":  # and off again: the /clock subscription goes, the loop goes on
        h.node.set_parameters([Parameter("use_sim_time", value=False)])
        assert spin_loop_until(
            lambda: abs(h.node.get_clock().now().nanoseconds - time.time_ns()) < 10**9)
    loop.destroy()
    executor.shutdown()


def run_stream(h: Harness, loop: FastLoop, seconds: float, rate_hz: float) -> float:
    """``loop.spin()`` in a thread while this thread publishes level samples at ``rate_hz``
    (absolute schedule, pre-serialised) for ``seconds``; returns once every message was
    received and the loop has stopped: how long the loop ran, s."""
    step = round(1e9 / rate_hz)
    messages = [serialize_message(imu_message(Sample(T0_NS + k * step)))
                for k in range(round(seconds * rate_hz))]
    thread = threading.Thread(target=loop.spin, daemon=True)
    started = time.monotonic()
    thread.start()
    try:
        start = time.monotonic()
        for k, buf in enumerate(messages):
            h.publisher.publish(buf)
            time.sleep(max(0.0, start + (k + 1) / rate_hz - time.monotonic()))
        deadline = time.monotonic() + 15.0
        while h.node.counts["received"] < len(messages) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        loop.request_stop()
        thread.join(10.0)
    assert not thread.is_alive()
    assert h.node.counts["received"] == len(messages)
    return time.monotonic() - started


@pytest.mark.parametrize(("interval", "at_least", "at_most"), [(0.0, 1.0, 4.0),
                                                               (0.0005, 1.0, 4.0),
                                                               (0.002, 1.5, math.inf),
                                                               (0.02, 10.0, math.inf)])
def test_min_wake_interval_batches_messages(harness_factory, interval: float,
                                            at_least: float, at_most: float) -> None:
    """At 1 kHz, min_wake_interval 0.02 s → each wake-up takes ≥ 10 messages on average (20
    expected); 0 → about one per wake-up (≤ 4 allows for a loaded machine), and so does
    0.5 ms: a stream slower than 1 / min_wake_interval is served on arrival, not batched;
    the default 2 ms takes them in pairs (≥ 1.5 allows for lost sleeps)."""
    h = harness_factory([Parameter("min_wake_interval", value=interval)],
                        add_node_to_executor=False)
    loop, executor = fast_loop(h)
    run_stream(h, loop, 1.0, 1000.0)
    per_wake_up = loop.messages_taken / loop.wake_ups
    print(f"min_wake_interval {interval}: {loop.messages_taken} messages in {loop.wake_ups} "
          f"wake-ups ({per_wake_up:.1f} per wake-up)")
    assert loop.messages_taken >= 0.9 * h.node.counts["received"]  # FastLoop took them itself
    assert at_least <= per_wake_up <= at_most
    loop.destroy()
    executor.shutdown()


def test_executor_period_spaces_the_executor_work(harness_factory) -> None:
    """executor_period 0.5 s, diagnostics due every 0.05 s, a 1 kHz stream waking the loop
    1000 times a second: the executor's entities are polled at most every 0.5 s, so over 2 s
    at most 6 polls and 6 /diagnostics (the default 0.05 s would give ~40 each)."""
    frame_id = "executor_period_imu"
    h = harness_factory([Parameter("executor_period", value=0.5),
                         Parameter("diagnostics_period", value=0.05),
                         Parameter("frame_id", value=frame_id)],
                        add_node_to_executor=False)
    loop, executor = fast_loop(h)
    elapsed = run_stream(h, loop, 2.0, 1000.0)
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:  # collect the diagnostics published meanwhile
        h.executor.spin_once(timeout_sec=0.01)
    ours = [a for a in h.diagnostics if any(s.hardware_id == frame_id for s in a.status)]
    allowed = elapsed / 0.5 + 2  # the first poll is at once, plus rounding
    print(f"{elapsed:.2f} s: {loop.executor_polls} polls, {len(ours)} diagnostics, "
          f"{loop.wake_ups} wake-ups")
    assert 2 <= loop.executor_polls <= allowed
    # a poll runs the executor while it has work: a timer that fell due again during a slow
    # poll (a loaded machine) runs twice in it, still far from the ~40 of the default period
    assert 1 <= len(ours) <= 2 * allowed
    loop.destroy()
    executor.shutdown()


def test_queued_imu_and_magnetometer_are_taken_in_stamp_order(harness_factory) -> None:
    """After a stall, IMU and magnetometer messages wait together: FastLoop hands them to the
    node merged by stamp (as the offline tools do), so every field sample is matched (none is
    stale because the IMU ran ahead, none ahead because the field came first); the plain
    executor path serves one subscription after the other (printed for comparison)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import MagneticField

    def burst(path: str) -> dict[str, int]:
        h = harness_factory([Parameter("use_mag", value=True)],
                            add_node_to_executor=path == "executor")
        mag = h.peer.create_publisher(MagneticField, "imu/mag", QoSProfile(
            depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        assert h.wait_for(lambda: mag.get_subscription_count() >= 1)
        stream = still(T0_NS, 1.0)
        for k, s in enumerate(stream):  # a 1 s burst, nobody taking it yet
            h.send([s])
            if k % 4 == 0:
                mag.publish(magnetic_field(s.stamp_ns, math.radians(30.0)))

        def all_taken() -> bool:
            c = h.node.counts
            return c["mag_received"] == len(stream) // 4 and c["received"] == len(stream)

        if path == "fast_loop":
            loop, executor = fast_loop(h)
            assert spin_until(h.executor, lambda: loop.spin_once(0.01) >= 0 and all_taken(),
                              15.0)
            loop.destroy()
            executor.shutdown()
        else:
            assert h.wait_for(all_taken)
        c = h.node.counts
        return {k: c[k] for k in ("mag_used", "mag_learning", "mag_stale", "mag_ahead",
                                  "mag_no_estimate")}

    results = {path: burst(path) for path in ("fast_loop", "executor")}
    print(f"burst of 200 IMU + 50 magnetometer messages: {results}")
    fast = results["fast_loop"]
    assert fast["mag_stale"] == fast["mag_ahead"] == 0
    assert fast["mag_used"] + fast["mag_learning"] + fast["mag_no_estimate"] == 50
    assert fast["mag_used"] >= 20  # after mag_min_undisturbed_time (0.5 s) of learning
