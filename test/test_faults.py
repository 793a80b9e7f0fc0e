"""Faults over real DDS against the real node process (``attitude_estimator`` console script).

Run inside the private network namespace (``scripts/test``). The node runs as its own process
with its default best-effort input, as deployed; this test process publishes Imu messages
(stamps = send time unless a scenario says otherwise) and records ``attitude`` and
``/diagnostics``. Scenarios: the IMU stops for 10 s and resumes, the node is killed and
restarted mid-stream, a stream looped 3 times, a publisher restarting with a new clock origin,
a burst of 10,000 messages in about 0.1 s, and parameter changes during a stream. Throughout:
every attitude is a finite unit quaternion and the node stays alive; afterwards it is level
again within 1°.
"""

from __future__ import annotations

import time

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from helpers.fault_rig import INPUT, Clock, Rig
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu

pytestmark = [pytest.mark.dds]


@pytest.mark.slow
def test_imu_stops_for_10_s_and_resumes(rig: Rig) -> None:
    rig.start_node()
    clock = Clock()
    rig.stream(2.0, stamp_ns=clock)
    rig.wait_diagnostics(lambda v: int(v["received"]) > 0)
    gaps = rig.count("re-initialised after gap")
    paused = time.monotonic()
    rig.spin_for(10.0)  # the IMU really stops
    clock.next_ns += round((time.monotonic() - paused) * 1e9)
    stale = [s for s in rig.diagnostics if s.name == INPUT and s.level == DiagnosticStatus.WARN
             and "no IMU message for" in s.message]
    assert stale, [s.message for s in rig.diagnostics[-5:]]
    before = len(rig.attitudes)
    rig.stream(2.0, stamp_ns=clock)
    values = rig.wait_diagnostics(lambda v: int(v["re-initialised after gap"]) > gaps)
    assert int(values["re-initialised after gap"]) == gaps + 1
    assert len(rig.attitudes) > before
    latest = next(s for s in reversed(rig.diagnostics) if s.name == INPUT)
    assert latest.level == DiagnosticStatus.OK, latest.message
    rig.check_outputs()


def test_node_killed_and_restarted_mid_stream(rig: Rig) -> None:
    rig.start_node()
    rig.stream(1.0)
    first_run = len(rig.attitudes)
    assert first_run > 0
    rig.process.kill()  # SIGKILL: no clean shutdown
    rig.process.wait()
    rig.stream(1.0)  # nobody listening
    rig.start_node()
    for _ in range(10):  # until the new process's output arrives (discovery may lag)
        rig.stream(0.5)
        if len(rig.attitudes) > first_run:
            break
    assert len(rig.attitudes) > first_run
    rig.stream(2.0)
    rig.wait_diagnostics(lambda v: int(v["published"]) > 0)
    rig.check_outputs()
    assert rig.stop_node() == 0


def test_stream_looped_three_times_resets_three_times(rig: Rig) -> None:
    rig.start_node()
    origin = 1_000 * 1_000_000_000
    for _ in range(4):  # the recording, then 3 loops whose stamps restart at the origin
        rig.stream(2.0, stamp_ns=Clock(origin))
    values = rig.wait_diagnostics(lambda v: int(v["received"]) >= 4 * 380)
    assert int(values["time resets (backward jump)"]) == 3
    rig.check_outputs()


def test_publisher_restarts_with_new_clock_origin(rig: Rig, peer) -> None:
    rig.start_node()
    rig.stream(1.5, stamp_ns=Clock())  # wall-clock origin
    rig.peer.destroy_publisher(rig.publisher)
    values = rig.wait_diagnostics(lambda v: int(v["received"]) > 0)
    resets, gaps = int(values["time resets (backward jump)"]), int(values["re-initialised "
                                                                          "after gap"])
    for origin_ns in (5 * 1_000_000_000, time.time_ns() + 3_600 * 1_000_000_000):
        # a new publisher (a restarted driver): simulated time from 5 s, then a clock an hour
        # ahead: a backward jump (reset) and then a forward gap (re-initialisation)
        rig.publisher = rig.peer.create_publisher(Imu, f"{rig.namespace}/imu/data_raw",
                                                  qos_profile_sensor_data)
        assert rig.wait_for(lambda: rig.publisher.get_subscription_count() >= 1, 20.0)
        rig.stream(1.5, stamp_ns=Clock(origin_ns))
        if origin_ns < time.time_ns():
            rig.peer.destroy_publisher(rig.publisher)
    values = rig.wait_diagnostics(
        lambda v: int(v["re-initialised after gap"]) > gaps
        and int(v["time resets (backward jump)"]) > resets)
    assert int(values["time resets (backward jump)"]) == resets + 1
    assert int(values["re-initialised after gap"]) == gaps + 1
    rig.check_outputs()


def test_burst_of_10000_messages(rig: Rig) -> None:
    rig.start_node()
    rig.stream(1.0)
    received = rig.wait_diagnostics(lambda v: int(v["received"]) > 0)["received"]
    t0 = time.time_ns()
    publish, make = rig.publisher.publish, rig.templates.next
    for k in range(10_000):  # ~0.1 s of stamps 10 µs apart, as fast as rclpy publishes
        publish(make(t0 + k * 10_000))
    rig.sent += 10_000
    rig.spin_for(max(0.0, (t0 + 100_000_000 - time.time_ns()) * 1e-9) + 0.01)
    rig.stream(2.0)
    values = rig.wait_diagnostics(lambda v: int(v["received"]) > int(received) + 390)
    arrived = int(values["received"])
    assert 0 < arrived <= rig.sent  # queue overflow may drop some: never more than sent
    print(f"burst: node received {arrived} of {rig.sent} sent, "
          f"published {values['published']}, gaps {values['re-initialised after gap']}")
    assert int(values["invalid output suppressed"]) == 0
    rig.check_outputs()
    assert rig.stop_node() == 0


def test_parameter_updates_during_stream(rig: Rig) -> None:
    rig.start_node()
    rig.stream(1.0)
    results = rig.set_parameters(Parameter("use_ekf", value=False))
    assert results[0].successful
    rig.stream(0.5)
    results = rig.set_parameters(Parameter("max_dt", value=-1.0),
                                 Parameter("qos_depth", value=7),
                                 Parameter("world_frame", value="sideways"))
    assert not any(r.successful for r in results)  # out of range, read-only, bad choice
    rig.spin_for(0.5)  # let the diagnostics catch up with every message sent so far
    before = rig.input_values()
    assert rig.set_parameters(Parameter("publish_decimation", value=10))[0].successful
    rig.stream(2.0)
    rig.spin_for(0.5)
    after = rig.input_values()
    received = int(after["received"]) - int(before["received"])
    published = int(after["published"]) - int(before["published"])
    assert 8 * published <= received <= 12 * published  # one output per 10 inputs
    results = rig.set_parameters(Parameter("publish_decimation", value=1),
                                 Parameter("use_ekf", value=True),
                                 Parameter("max_accel", value=100.0))
    assert all(r.successful for r in results)
    rig.stream(1.5)
    rig.check_outputs()
    assert rig.stop_node() == 0
