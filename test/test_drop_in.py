"""A drop-in for imu_filter_madgwick users (issue 13, the node's side).

``imu/data`` by default (its content is checked in :mod:`test_node`), imu_filter_madgwick's
parameter names, one start-up warning per parameter given that the node does not use, TF where
``tf2_ros`` exists (here: a stand-in module, since tf2 is not on PyPI) and a clear warning
where it does not, the launch file (run against stand-ins of ``launch`` / ``launch_ros``, which
are not on PyPI either) and ``config/mavros.yaml``.
"""

from __future__ import annotations

import ast
import math
import re
import sys
import types
from pathlib import Path

import pytest
import yaml
from helpers.fault_rig import Rig
from helpers.node_harness import T0_NS, magnetic_field, stamp_ns, still, xyzw
from rclpy.parameter import Parameter

from attitude_estimator.ros.node import AttitudeEstimatorNode
from attitude_estimator.ros.node_parameters import UNUSED_HINTS, parameter_declarations

ROOT = Path(__file__).resolve().parents[1]
DECLARED = {name for name, _, _ in parameter_declarations()}
MADGWICK = {"world_frame": "enu", "use_mag": True, "mag_bias_x": 1e-5, "declination": 0.2,
            "yaw_offset": 0.0, "orientation_stddev": 0.01, "gain": 0.1, "zeta": 0.0,
            "publish_tf": True, "fixed_frame": "odom", "constant_dt": 0.0,
            "remove_gravity_vector": False, "misspelt_max_dt": 0.2}
"""A typical imu_filter_madgwick configuration (plus a typo)."""


def _ros_arg(value: object) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


@pytest.mark.dds
def test_unused_parameters_are_warned_about_once_by_name(rig: Rig) -> None:
    """Every parameter given that the node does not use: one warning naming it (and why);
    publish_tf without tf2_ros: one warning saying so; the names it shares with
    imu_filter_madgwick (world_frame, yaw_offset, orientation_stddev) are simply used."""
    rig.start_node(*(f"{k}:={_ros_arg(v)}" for k, v in MADGWICK.items()))
    rig.stream(1.0)
    rig.wait_diagnostics(lambda v: int(v["published"]) > 0)
    rig.spin_for(0.5)  # a few more diagnostics periods: nothing is repeated
    log = rig.log.read_text()
    unused = sorted(set(MADGWICK) - DECLARED)
    assert {"constant_dt", "gain", "misspelt_max_dt", "remove_gravity_vector",
            "zeta"} <= set(unused)
    for name in unused:
        lines = re.findall(rf"^.*parameter {name} is not used.*$", log, re.MULTILINE)
        assert len(lines) == 1, (name, lines)
        assert UNUSED_HINTS.get(name, "misspelt") in lines[0]
    tf_lines = [line for line in log.splitlines() if "tf2_ros is not importable" in line]
    assert len(tf_lines) == 1 and "publish_tf" in tf_lines[0] and "fixed_frame" in tf_lines[0]
    for name in sorted(set(MADGWICK) & DECLARED - {"fixed_frame", "publish_tf"}):
        assert f"parameter {name} " not in log, name  # world_frame, yaw_offset, ...
    print("start-up warnings:\n" + "\n".join(line for line in log.splitlines() if "WARN" in line))
    rig.check_outputs()


@pytest.mark.dds
def test_the_installed_params_file_starts_without_warnings(rclpy_context, capfd) -> None:
    """config/attitude_estimator.yaml (the launch file's default: every parameter with its
    default) warns about nothing; a fixed_frame of one's own without publish_tf does, once."""
    config = ROOT / "config" / "attitude_estimator.yaml"
    node = AttitudeEstimatorNode(namespace="/quiet",
                                 cli_args=["--ros-args", "--params-file", str(config)])
    node.destroy_node()
    assert "WARN" not in capfd.readouterr().err
    node = AttitudeEstimatorNode(namespace="/tf_unused",
                                 parameter_overrides=[Parameter("fixed_frame", value="map")])
    node.destroy_node()
    err = capfd.readouterr().err
    assert err.count("parameter fixed_frame is not used") == 1, err


@pytest.mark.dds
def test_publish_imu_false_creates_no_imu_data(harness_factory) -> None:
    h = harness_factory([Parameter("publish_imu", value=False)])
    h.send(still(T0_NS, 0.2))
    h.wait_processed(40)
    assert h.node.imu_output is None and not h.imus
    assert h.node.count_publishers(f"{h.namespace}/imu/data") == 0


# ---------------------------------------------------------------------------- TF
class FakeTf2Ros(types.ModuleType):
    """Stands in for tf2_ros: a TransformBroadcaster that records what it is sent."""

    def __init__(self) -> None:
        super().__init__("tf2_ros")
        self.sent: list[object] = []
        fake = self

        class TransformBroadcaster:
            def __init__(self, node: object) -> None:
                fake.node = node

            def sendTransform(self, transform: object) -> None:
                fake.sent.append(transform)

        self.TransformBroadcaster = TransformBroadcaster


@pytest.mark.dds
def test_publish_tf_broadcasts_the_attitude_where_tf2_ros_exists(harness_factory,
                                                                 monkeypatch) -> None:
    """With tf2_ros importable, publish_tf sends fixed_frame → IMU frame with the attitude's
    stamp and quaternion, one transform per published attitude."""
    fake = FakeTf2Ros()
    monkeypatch.setitem(sys.modules, "tf2_ros", fake)
    h = harness_factory([Parameter("publish_tf", value=True),
                         Parameter("fixed_frame", value="map"),
                         Parameter("yaw_offset", value=math.pi / 4)])
    assert fake.node is h.node
    stream = still(T0_NS, 0.3)
    h.send(stream)
    h.wait_processed(len(stream))
    assert len(fake.sent) == len(h.attitudes) == len(stream)
    for t, att in zip(fake.sent, h.attitudes, strict=True):
        assert (t.header.frame_id, t.child_frame_id) == ("map", "imu_link")
        assert stamp_ns(t) == stamp_ns(att)
        assert xyzw(t.transform.rotation) == xyzw(att.quaternion)
        assert (t.transform.translation.x, t.transform.translation.y,
                t.transform.translation.z) == (0.0, 0.0, 0.0)


@pytest.mark.dds
def test_publish_tf_without_tf2_ros_warns_and_runs(rclpy_context, monkeypatch, capfd) -> None:
    monkeypatch.setitem(sys.modules, "tf2_ros", None)  # import tf2_ros → ImportError
    node = AttitudeEstimatorNode(namespace="/notf", parameter_overrides=[
        Parameter("publish_tf", value=True)])
    try:
        assert node._tf is None
    finally:
        node.destroy_node()
    err = capfd.readouterr().err
    assert err.count("tf2_ros is not importable") == 1, err


# ---------------------------------------------------------------------------- launch
class _Recorded:
    """Any launch class: records its arguments."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.args, self.kwargs = args, kwargs


def _stub_launch_modules(monkeypatch) -> None:
    names = {"launch": ["LaunchDescription"], "launch.actions": ["DeclareLaunchArgument"],
             "launch.substitutions": ["LaunchConfiguration", "PathJoinSubstitution"],
             "launch_ros": [], "launch_ros.actions": ["Node"],
             "launch_ros.substitutions": ["FindPackageShare"]}
    for module, classes in names.items():
        stub = types.ModuleType(module)
        for cls in classes:
            setattr(stub, cls, type(cls, (_Recorded,), {}))
        monkeypatch.setitem(sys.modules, module, stub)


def test_launch_file_names_installed_files_and_declared_parameters(monkeypatch) -> None:
    """launch/attitude_estimator.launch.py (with stand-ins for launch / launch_ros): the
    executable and package exist, the default params file is one setup.py installs, every
    parameter it sets is declared, the remaps are the node's topics, every argument is used."""
    path = ROOT / "launch" / "attitude_estimator.launch.py"
    ast.parse(path.read_text())
    _stub_launch_modules(monkeypatch)
    namespace: dict[str, object] = {}
    exec(compile(path.read_text(), str(path), "exec"), namespace)  # our file, with stand-ins
    description = namespace["generate_launch_description"]()
    (entities,) = description.args
    arguments = {e.args[0]: e.kwargs for e in entities if type(e).__name__ ==
                 "DeclareLaunchArgument"}
    (node,) = [e for e in entities if type(e).__name__ == "Node"]
    kw = node.kwargs
    setup = (ROOT / "setup.py").read_text()
    assert kw["package"] == "attitude_estimator"
    assert f'{kw["executable"]} = {{PACKAGE}}.ros.run:main' in setup
    share, *parts = arguments["params_file"]["default_value"].args[0]
    assert share.args == ("attitude_estimator",) and parts == ["config", "attitude_estimator.yaml"]
    assert (ROOT / "config" / "attitude_estimator.yaml").is_file()
    assert '"config/*.yaml"' in setup and '"launch/*.launch.py"' in setup
    file_param, overrides = kw["parameters"]
    assert file_param.args == ("params_file",)
    assert set(overrides) <= DECLARED | {"use_sim_time"}
    assert {source for source, _ in kw["remappings"]} == {"imu/data_raw", "imu/mag",
                                                          "attitude", "imu/data"}
    used = {a.args[0] for a in [*(t for _, t in kw["remappings"]), *overrides.values(),
                                kw["namespace"], file_param, kw["arguments"][-1]]}
    assert used == set(arguments), set(arguments) ^ used


@pytest.mark.dds
@pytest.mark.parametrize("name", ["mavros.yaml", "attitude_estimator.yaml"])
def test_shipped_configs_set_only_declared_parameters(rclpy_context, name: str) -> None:
    """The shipped params files load into the node and set only parameters it declares (so
    they never trigger an 'is not used' warning)."""
    path = ROOT / "config" / name
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    assert set(values) <= DECLARED
    node = AttitudeEstimatorNode(namespace=f"/cfg_{name.split('.')[0]}",
                                 cli_args=["--ros-args", "--params-file", str(path)])
    try:
        for key, value in values.items():
            assert node.get_parameter(key).value == pytest.approx(value), key
    finally:
        node.destroy_node()


def test_mavros_config_says_what_a_mavros_user_needs() -> None:
    text = (ROOT / "config" / "mavros.yaml").read_text()
    for needed in ("/mavros/imu/data_raw", "/mavros/imu/mag", "best_effort",
                   "set_message_interval", "HIGHRES_IMU", "imu_topic:=/mavros/imu/data_raw",
                   "mag_topic:=/mavros/imu/mag"):
        assert needed in text, needed
    assert yaml.safe_load(text)["/**"]["ros__parameters"]["qos_reliability"] == "best_effort"


# ---------------------------------------------------------------------------- magnetometer
@pytest.mark.dds
@pytest.mark.parametrize("use_mag", [True, False])
def test_imu_mag_gives_the_heading(harness_factory, use_mag: bool) -> None:
    """imu/mag (imu_filter_madgwick's topic, MAVROS' /mavros/imu/mag) with use_mag: the yaw
    goes to the magnetic heading (60° here) within 2 s; use_mag:=false keeps the 6D yaw (0).
    A truncated MagneticField is counted as mag_malformed; /diagnostics report the state."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import MagneticField

    from attitude_estimator.core import quaternion as quat

    h = harness_factory([Parameter("use_mag", value=use_mag),
                         Parameter("diagnostics_period", value=0.2)])
    mag = h.peer.create_publisher(MagneticField, "imu/mag",
                                  QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
    assert h.wait_for(lambda: mag.get_subscription_count() >= 1)
    heading = math.radians(60.0)
    stream = still(T0_NS, 2.0)
    for k, s in enumerate(stream):  # as a driver publishes them: IMU and field interleaved
        h.send([s])
        if k % 4 == 0:
            mag.publish(magnetic_field(s.stamp_ns, heading))
        assert h.wait_for(lambda k=k: h.node.counts["received"] > k)
    mag.publish(b"\x00\x01\x00\x00" + bytes(20))  # truncated
    h.wait_processed(len(stream))
    assert h.wait_for(lambda: h.node.counts["mag_received"] == len(stream) // 4 + 1)
    counts = h.node.counts
    assert counts["mag_malformed"] == 1
    _, _, yaw = quat.to_euler((h.attitudes[-1].quaternion.w, h.attitudes[-1].quaternion.x,
                               h.attitudes[-1].quaternion.y, h.attitudes[-1].quaternion.z))
    print(f"use_mag {use_mag}: yaw {math.degrees(yaw):.2f}°",
          {k: v for k, v in counts.items() if k.startswith("mag") and v})
    if use_mag:
        assert counts["mag_used"] > 0
        assert abs(math.degrees(yaw) - 60.0) < 2.0
    else:
        assert counts["mag_disabled"] == len(stream) // 4
        assert abs(math.degrees(yaw)) < 0.5

    def mag_status() -> str | None:
        for a in reversed(h.diagnostics):
            for st in a.status:
                if st.name == "attitude_estimator: magnetometer" and st.hardware_id == "imu_link":
                    return st.message
        return None

    assert h.wait_for(lambda: (mag_status() or "").startswith("fused" if use_mag else "off"),
                      5.0), mag_status()


def test_imu_data_is_built_only_for_subscribers() -> None:
    """No subscriber, no imu/data work; one appearing gets messages within SUBSCRIBER_CHECK s
    of stamps (the count is looked at every SUBSCRIBER_CHECK s, not per message)."""
    import numpy as np
    from imu_source import ImuTemplates

    from attitude_estimator.ros.codec import decode_imu_fast
    from attitude_estimator.ros.imu_output import SUBSCRIBER_CHECK, ImuOutput

    class Publisher:
        def __init__(self) -> None:
            self.subscribers, self.sent, self.looks = 0, [], 0

        def get_subscription_count(self) -> int:
            self.looks += 1
            return self.subscribers

        def publish(self, buf: bytes) -> None:
            self.sent.append(buf)

    class Node:
        def create_publisher(self, *args: object) -> Publisher:
            return Publisher()

    class Estimator:
        def covariance(self) -> object:
            return np.eye(3) * 1e-4

    out = ImuOutput(Node(), None, Estimator(), 0.0)
    templates = ImuTemplates()
    header_end = decode_imu_fast(templates.next(1))[9]
    stamps = [1000.0 + 0.001 * k for k in range(1000)]  # 1 s at 1 kHz
    for t in stamps[:500]:
        out.publish(templates.next(round(t * 1e9)), header_end, t, (0.0, 0.0, 0.0, 1.0), "")
    assert out.publisher.sent == [] and out.publisher.looks <= 0.5 / SUBSCRIBER_CHECK + 1
    out.publisher.subscribers = 1  # a subscriber appears at stamp 1000.5
    for t in stamps[500:]:
        out.publish(templates.next(round(t * 1e9)), header_end, t, (0.0, 0.0, 0.0, 1.0), "")
    assert 500 - SUBSCRIBER_CHECK * 1000 - 1 <= len(out.publisher.sent) < 500
