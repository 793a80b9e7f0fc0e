"""The node in-process over real DDS: attitude, bad input, time jumps, parameters, outputs.

Each test builds a fresh :class:`AttitudeEstimatorNode` in its own namespace plus a test node
that publishes ``sensor_msgs/Imu`` and records the outputs. The estimator node's input is
made reliable with a deep queue here so that no message is lost and counts are exact (the
default best-effort input is exercised by ``test_node_process.py``). FastLoop has its own
tests in ``test_fast_loop.py``; the harness is in :mod:`helpers.node_harness`, its
``harness_factory`` fixture in ``conftest.py``.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from helpers.node_harness import (
    STEP_NS,
    T0_NS,
    G,
    Sample,
    angle_between_deg,
    fresh_namespace,
    imu_message,
    inclination_deg,
    is_unit_finite,
    next_ns,
    offline_attitudes,
    offline_update,
    roll_rotation,
    stamp_ns,
    still,
    xyzw,
    xyzw_to_wxyz,
)
from rclpy.parameter import Parameter

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.data.ros_convention import (
    nanoseconds_to_stamp,
    quaternion_to_ros,
    stamp_to_seconds,
)
from attitude_estimator.ros.imu_output import COVARIANCE_REFRESH
from attitude_estimator.ros.node import AttitudeEstimatorNode
from attitude_estimator.ros.node_parameters import (
    config_yaml,
    parameter_declarations,
    parameters_table,
)

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------------- tests
@pytest.mark.dds
def test_known_rotation_gives_the_right_attitude(harness_factory) -> None:
    """Level → 90° about sensor x in 1 s → still: final attitude = 90° roll (ENU)."""
    h = harness_factory()
    a = still(T0_NS, 1.0)
    b = roll_rotation(next_ns(a), 1.0, math.pi / 2)
    c = still(next_ns(b), 1.0, accel=(0.0, G, 0.0))
    stream = a + b + c
    h.send(stream)
    h.wait_processed(len(stream))
    assert [stamp_ns(m) for m in h.attitudes] == [s.stamp_ns for s in stream]
    assert all(m.header.frame_id == "imu_link" for m in h.attitudes)
    assert all(is_unit_finite(m.quaternion) for m in h.attitudes)
    expected = quat.from_axis_angle([1.0, 0.0, 0.0], math.pi / 2)
    final = xyzw_to_wxyz(h.attitudes[-1].quaternion)
    assert angle_between_deg(final, expected) < 1.0
    assert inclination_deg(xyzw_to_wxyz(h.attitudes[len(a) - 1].quaternion)) < 0.5
    counts = h.node.counts
    assert counts["received"] == counts["published"] == len(stream)
    assert counts["initialised"] == 1 and counts["rejected"] == 0


@pytest.mark.dds
def test_ned_world_frame_at_rest(harness_factory) -> None:
    """world_frame=ned: a level, still FLU sensor is the ENU → NED rotation (x ↔ y, z flips)."""
    h = harness_factory([Parameter("world_frame", value="ned")])
    stream = still(T0_NS, 1.0)
    h.send(stream)
    h.wait_processed(len(stream))
    ned_from_enu = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
    assert angle_between_deg(xyzw_to_wxyz(h.attitudes[-1].quaternion), ned_from_enu) < 0.5


BAD_INPUTS = [
    Sample(0, gyro=(math.nan, 0.0, 0.0)), Sample(0, accel=(0.0, math.inf, G)),
    Sample(0, accel=(-math.inf, 0.0, math.nan)), Sample(0, accel=(0.0, 0.0, 0.0)),
    Sample(0, accel=(0.0, 0.0, 17 * G)), Sample(0, accel=(1e6, 0.0, 0.0)),
    Sample(0, gyro=(0.0, 0.0, 36.0)), Sample(0, gyro=(1e6, 1e6, 1e6)),
    Sample(0, gyro_cov0=-1.0),
]
"""Non-finite values, zero or out-of-range acceleration, out-of-range rates, no gyro: what the
core makes of each (rejected, or gyro only) is the offline estimator's verdict."""


@pytest.mark.dds
def test_every_bad_input_is_rejected_and_counted(harness_factory) -> None:
    """Every bad sample gets the offline estimator's verdict, counted under the same reason;
    only accepted samples are published, and the node never published a bad value."""
    h = harness_factory()
    good = still(T0_NS, 0.5)
    t = next_ns(good)
    bad = []
    for s in BAD_INPUTS:
        bad.append(Sample(t, s.gyro, s.accel, s.gyro_cov0))
        t += STEP_NS
    # stamp problems: zero stamp, a repeated stamp, a small backward step (< threshold)
    bad += [Sample(0), Sample(good[-1].stamp_ns), Sample(good[-1].stamp_ns - 10 * STEP_NS)]
    after = still(t, 0.5)
    stream = good + bad + after
    h.send(stream)
    h.wait_processed(len(stream))
    offline = AttitudeEstimator(h.node.estimator_parameters)
    accepted = [s for s in stream if s.gyro_cov0 != -1.0 and offline_update(offline, s)]
    counts = h.node.counts
    for reason, n in offline.counts.items():
        assert counts[reason] == n, (reason, counts, offline.counts)
    assert counts["no_gyro"] == 1
    for reason in ("non_finite", "zero_stamp", "stale_stamp"):
        assert counts[reason] > 0, reason
    assert counts["rejected"] == len(stream) - len(accepted)
    assert counts["published"] == len(accepted)
    assert [stamp_ns(m) for m in h.attitudes] == [s.stamp_ns for s in accepted]
    assert all(is_unit_finite(m.quaternion) for m in h.attitudes)
    assert inclination_deg(xyzw_to_wxyz(h.attitudes[-1].quaternion)) < 0.5
    assert counts["reset"] == 0 and counts["gap"] == 0 and counts["initialised"] == 1


@pytest.mark.dds
def test_malformed_bytes_are_counted_not_fatal(harness_factory) -> None:
    """Raw bytes that are no Imu (published raw on the topic) → 'malformed'."""
    h = harness_factory()
    h.publisher.publish(b"\x00\x01\x00\x00" + bytes(8))
    good = still(T0_NS, 0.2)
    h.send(good)
    h.wait_processed(1 + len(good))
    assert h.node.counts["malformed"] == 1
    assert h.node.counts["published"] == len(good)


@pytest.mark.dds
def test_backward_time_jump_resets_and_gap_reinitialises(harness_factory) -> None:
    h = harness_factory()
    first = still(T0_NS, 0.5)
    back = still(T0_NS - 5_000_000_000, 0.5)  # 5 s back (> time_jump_threshold 1 s)
    gap = still(next_ns(back) + 2_000_000_000, 0.5)  # 2 s forward gap (> max_dt)
    stream = first + back + gap
    h.send(stream)
    h.wait_processed(len(stream))
    counts = h.node.counts
    assert counts["reset"] == 1 and counts["gap"] == 1 and counts["initialised"] == 1
    offline = AttitudeEstimator(h.node.estimator_parameters)
    accepted = [s for s in stream if offline_update(offline, s)]
    assert len(accepted) >= len(stream) - 2  # at most the first sample of each jump held
    assert counts["published"] == len(accepted)
    assert [stamp_ns(m) for m in h.attitudes] == [s.stamp_ns for s in accepted]


@pytest.mark.dds
def test_runtime_parameter_change_applies_and_invalid_is_refused(harness_factory) -> None:
    """Changes through the set_parameters service apply from the next sample on and keep the
    filter state: the outputs equal an offline estimator changed at the same sample, bit for
    bit. Invalid changes are refused with a reason and change nothing."""
    h = harness_factory()
    offline = AttitudeEstimator(h.node.estimator_parameters)
    first = still(T0_NS, 0.5)
    h.send(first)
    h.wait_processed(len(first))
    assert [xyzw(m.quaternion) for m in h.attitudes] == offline_attitudes(offline, first)

    results = h.set_parameters(Parameter("frame_id", value="body_imu"),
                               Parameter("publish_decimation", value=2),
                               Parameter("use_ekf", value=False))
    assert all(r.successful for r in results), results
    offline.set_parameters(offline.params.replace(use_ekf=False))
    # a gyro bias the EKF would correct: gyro-only integration drifts in roll
    second = [Sample(s.stamp_ns, gyro=(0.02, 0.0, 0.0)) for s in still(next_ns(first), 0.5)]
    expected = offline_attitudes(offline, second)
    h.send(second)
    h.wait_processed(len(first) + len(second))
    new = h.attitudes[len(first):]
    assert [xyzw(m.quaternion) for m in new] == expected[::2]  # every 2nd, from the first
    assert all(m.header.frame_id == "body_imu" for m in new)

    for bad in (Parameter("integrator", value="rk4"), Parameter("max_dt", value=-1.0),
                Parameter("world_frame", value="nwu"), Parameter("qos_depth", value=3),
                Parameter("publish_decimation", value=0), Parameter("use_ekf", value="yes"),
                Parameter("qos_reliability", value="reliable")):
        before = h.node.get_parameter(bad.name).value
        (result,) = h.set_parameters(bad)
        assert not result.successful, bad.name
        assert result.reason, bad.name
        assert h.node.get_parameter(bad.name).value == before

    (result,) = h.set_parameters(Parameter("integrator", value="first_order"))
    assert result.successful
    offline.set_parameters(offline.params.replace(integrator="first_order"))
    third = roll_rotation(next_ns(second), 0.2, 0.5)
    expected += offline_attitudes(offline, third)
    h.send(third)
    h.wait_processed(len(first) + len(second) + len(third))
    assert [xyzw(m.quaternion) for m in h.attitudes[len(first):]] == expected[::2]


def yaw_rotated(xyzw_: tuple[float, ...], yaw: float) -> tuple[float, ...]:
    """R_z(yaw) ⊗ q in ROS order, via the core's quaternion algebra."""
    x, y, z, w = xyzw_
    r = quat.multiply((math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)), (w, x, y, z))
    return tuple(float(v) for v in (r[1], r[2], r[3], r[0]))


@pytest.mark.dds
@pytest.mark.parametrize(("world_frame", "frame_id", "stddev", "yaw_offset"), [
    ("enu", "", 0.0, 0.0), ("ned", "", 0.0, 0.0), ("enu", "base_imu", 0.01, math.pi / 2)],
    ids=["enu", "ned", "frame_id-stddev-yaw_offset"])
def test_publish_imu_carries_the_filter_orientation(harness_factory, world_frame: str,
                                                    frame_id: str, stddev: float,
                                                    yaw_offset: float) -> None:
    """imu/data (on by default) = the input with the published orientation (an offline
    estimator fed the same samples and parameters, compared exactly; yaw_offset turns it by
    R_z(yaw_offset)) and the
    estimator's covariance (+ orientation_stddev² on the diagonal), evaluated every
    COVARIANCE_REFRESH s of stamps; rates, accelerations and their covariances unchanged."""
    h = harness_factory([Parameter("world_frame", value=world_frame),
                         Parameter("frame_id", value=frame_id),
                         Parameter("orientation_stddev", value=stddev),
                         Parameter("yaw_offset", value=yaw_offset)])
    offline = AttitudeEstimator(h.node.estimator_parameters)  # yaw_offset is the core's too
    unturned = AttitudeEstimator(replace(h.node.estimator_parameters, yaw_offset=0.0))
    level = still(T0_NS, 0.2)
    stream = level + roll_rotation(next_ns(level), 0.5, 0.5)
    h.send(stream)
    h.wait_processed(len(stream))
    assert h.wait_for(lambda: len(h.imus) == len(stream))
    evaluated_at, expected = -math.inf, None
    for k, (imu, att, s) in enumerate(zip(h.imus, h.attitudes, stream, strict=True)):
        assert offline_update(offline, s)
        assert offline_update(unturned, s)
        assert stamp_ns(imu) == stamp_ns(att) == s.stamp_ns
        assert xyzw(imu.orientation) == xyzw(att.quaternion)
        assert xyzw(att.quaternion) == quaternion_to_ros(offline.quaternion)
        assert xyzw(att.quaternion) == pytest.approx(  # the offset: R_z(yaw_offset) ⊗ q
            yaw_rotated(quaternion_to_ros(unturned.quaternion), yaw_offset), abs=1e-15)
        t = stamp_to_seconds(*nanoseconds_to_stamp(s.stamp_ns))
        if k == 0 or not evaluated_at <= t < evaluated_at + COVARIANCE_REFRESH:
            evaluated_at = t
            expected = [float(v) for v in offline.covariance().reshape(9)]
            for i in (0, 4, 8):
                expected[i] += stddev * stddev
        assert tuple(imu.orientation_covariance) == tuple(expected)
        sent = imu_message(s)
        assert imu.header.stamp == sent.header.stamp
        assert imu.header.frame_id == (frame_id or sent.header.frame_id)
        assert (imu.angular_velocity, imu.linear_acceleration) == (
            sent.angular_velocity, sent.linear_acceleration)
        for name in ("angular_velocity_covariance", "linear_acceleration_covariance"):
            assert tuple(getattr(imu, name)) == tuple(getattr(sent, name)), name
    covariances = {tuple(m.orientation_covariance) for m in h.imus}
    assert len(covariances) > 10  # the covariance evolves
    # switched off at runtime: no more imu/data
    (result,) = h.set_parameters(Parameter("publish_imu", value=False))
    assert result.successful
    more = still(next_ns(stream), 0.1)
    h.send(more)
    h.wait_processed(len(stream) + len(more))
    assert len(h.imus) == len(stream)


@pytest.mark.dds
def test_diagnostics_report_counts_and_stale_input(harness_factory) -> None:
    """After a stream stops: a stale-input WARN with the counts, and the filter status of the
    estimator's final state (an offline estimator fed the same stream, as printed)."""
    h = harness_factory([Parameter("diagnostics_period", value=0.2),
                         Parameter("stale_input_timeout", value=0.3)])
    turn = roll_rotation(T0_NS, 0.5, 1.0)  # tilted: the x and y uncertainties differ
    good = turn + still(next_ns(turn), 0.3, accel=(0.0, G * math.sin(0.5), G * math.cos(0.5)))
    stream = [*good, Sample(next_ns(good), gyro=(math.nan, 0.0, 0.0))]
    h.send(stream)
    h.wait_processed(len(stream))

    def ours(kind: str) -> list[DiagnosticStatus]:
        return [s for a in h.diagnostics for s in a.status
                if s.name == f"attitude_estimator: {kind}" and s.hardware_id == "imu_link"]

    def stale_warned() -> bool:
        return any(s.level == DiagnosticStatus.WARN and "no IMU message" in s.message
                   for s in ours("IMU input"))

    assert h.wait_for(stale_warned, 10.0)
    status = [s for s in ours("IMU input") if "no IMU message" in s.message][-1]
    values = {kv.key: kv.value for kv in status.values}
    assert values["received"] == str(len(stream))
    assert values["rejected: non_finite"] == "1"
    assert values["used"] == str(len(stream) - 2)  # first sample initialises
    filt = {kv.key: kv.value for kv in ours("filter")[-1].values}
    assert filt["initialised"] == "True" and filt["use_ekf"] == "True"
    offline = AttitudeEstimator(h.node.estimator_parameters)  # the state after the stream
    for s in stream:
        offline_update(offline, s)
    cov = offline.covariance()
    roll, pitch, _ = quat.to_euler(offline.quaternion)
    for axis, variance in zip("xyz", np.diag(cov), strict=True):
        assert filt[f"attitude std dev {axis} [deg]"] == f"{math.degrees(math.sqrt(variance)):.6g}"
    for axis, bias in zip("xyz", offline.gyro_bias, strict=True):
        assert filt[f"gyro bias {axis} [rad/s]"] == f"{float(bias):.6g}"
    assert filt["roll [deg]"] == f"{math.degrees(roll):.6g}"
    assert filt["pitch [deg]"] == f"{math.degrees(pitch):.6g}"


def test_config_yaml_lists_every_parameter_with_its_default() -> None:
    config = yaml.safe_load((ROOT / "config" / "attitude_estimator.yaml").read_text())
    listed = config["/**"]["ros__parameters"]  # any node name / namespace
    declared = {name: default for name, default, _ in parameter_declarations()}
    assert set(listed) == set(declared)
    for name, default in declared.items():
        assert type(listed[name]) is type(default), name
        assert listed[name] == pytest.approx(default, rel=1e-6) if isinstance(default, float) \
            else listed[name] == default, name
    text = (ROOT / "config" / "attitude_estimator.yaml").read_text()
    assert text == config_yaml(), "regenerate: python -m attitude_estimator.ros.node_parameters"
    for name in declared:  # every entry has a comment line above it
        lines = text.splitlines()
        i = next(k for k, line in enumerate(lines) if line.strip().startswith(f"{name}:"))
        assert lines[i - 1].strip().startswith("#"), name


def test_readme_parameter_table_is_current() -> None:
    """The README's Parameters table is the generated one."""
    table = parameters_table()
    assert table in (ROOT / "README.md").read_text(), (
        "regenerate: python -m attitude_estimator.ros.node_parameters --table")


@pytest.mark.dds
def test_params_file_loads_and_descriptors_carry_ranges(rclpy_context, tmp_path) -> None:
    """--params-file with the shipped YAML (one value changed) is applied at start-up."""
    text = (ROOT / "config" / "attitude_estimator.yaml").read_text()
    changed = tmp_path / "p.yaml"
    changed.write_text(text.replace("publish_decimation: 1", "publish_decimation: 4"))
    node = AttitudeEstimatorNode(
        namespace=fresh_namespace(),
        cli_args=["--ros-args", "--params-file", str(changed)])
    try:
        assert node.get_parameter("publish_decimation").value == 4
        assert node.get_parameter("use_ekf").value is True
        d = node.describe_parameter("max_rate")
        assert d.floating_point_range[0].to_value == pytest.approx(200.0)
        assert d.description and not d.read_only
        assert node.describe_parameter("qos_depth").read_only
        assert "exponential" in node.describe_parameter("integrator").additional_constraints
    finally:
        node.destroy_node()


@pytest.mark.dds
def test_invalid_initial_parameters_raise(rclpy_context) -> None:
    with pytest.raises(ValueError, match="min_accel"):
        AttitudeEstimatorNode(namespace=fresh_namespace(), parameter_overrides=[
            Parameter("min_accel", value=45.0), Parameter("max_accel", value=40.0)])
