"""The rclpy internals behind ``attitude_estimator.ros.compat``, and parameter changes that
are validated by the on-set callback and applied by the post-set one.

The compat checks are run on the installed rclpy (it passes) and on made-up ones (a version of
another series, a class without one internal each): each must be refused with one line naming
what is missing and the version found, on import and from the console script. The parameter
tests show the on-set callback changes nothing: a change refused after it (by a later on-set
callback) leaves the estimator and the node as they were.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import pytest
from rcl_interfaces.msg import SetParametersResult
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from sensor_msgs.msg import Imu

from attitude_estimator.ros import codec, compat

ROOT = Path(__file__).resolve().parents[1]
_namespaces = itertools.count()

pytestmark = pytest.mark.dds
"""Every test here needs the real rclpy: the checks read ``Node.__init__`` (outside ``dds``
tests conftest replaces it with one that refuses), the others start nodes."""


# ------------------------------------------------------------------ the checks
def test_the_installed_rclpy_passes() -> None:
    version = compat.installed_version()
    assert version is not None and compat.in_supported_series(version), version
    assert compat.missing_internals(rclpy_implementation) == []
    compat.check(version, [])


@pytest.mark.parametrize("version", ["8.0.0", "7.2.0", "3.3.14", "7", "seven"])
def test_another_series_is_refused_in_one_line(version: str) -> None:
    assert not compat.in_supported_series(version)
    with pytest.raises(compat.RclpyCompatError) as error:
        compat.check(version, [], "/opt/ros/other/rclpy")
    text = str(error.value)
    assert "\n" not in text
    assert f"rclpy {version} at /opt/ros/other/rclpy" in text
    assert "7.1.x" in text and compat.TESTED_VERSION in text


def _without(cls: type, name: str) -> type:
    """A stand-in for ``cls`` with every public method and the context manager, but
    ``name``."""
    names = [n for n in dir(cls) if not n.startswith("_") or n in ("__enter__", "__exit__")]
    return type(cls.__name__, (), {n: (lambda *a: None) for n in names if n != name})


@pytest.mark.parametrize(("kind", "name"), [
    *(("WaitSet", m) for m in compat.WAIT_SET_METHODS),
    *(("Subscription", m) for m in compat.SUBSCRIPTION_HANDLE_METHODS),
])
def test_each_missing_handle_method_is_named(kind: str, name: str) -> None:
    implementation = types.SimpleNamespace(
        WaitSet=rclpy_implementation.WaitSet, Subscription=rclpy_implementation.Subscription)
    setattr(implementation, kind, _without(getattr(rclpy_implementation, kind), name))
    missing = compat.missing_internals(implementation)
    assert missing == [f"_rclpy.{kind}.{name}"]
    with pytest.raises(compat.RclpyCompatError, match=rf"rclpy 7\.1\.6 .*lacks _rclpy\.{kind}"):
        compat.check("7.1.6", missing)


def test_missing_instance_attributes_and_the_post_set_callback_are_named() -> None:
    class OtherNode:  # sets no _parameter_overrides, has no post-set callbacks
        def __init__(self) -> None:
            self.overrides = {}

    class OtherSubscription:  # no CallbackType, its callback setter records nothing
        callback = property(lambda self: None, lambda self, value: None)

    assert compat.missing_internals(rclpy_implementation, OtherNode, OtherSubscription) == [
        "Subscription.CallbackType.WithMessageInfo", "Subscription._callback_type",
        "Node._parameter_overrides", "Node.add_post_set_parameters_callback"]
    assert compat.missing_internals(None) == [
        "rclpy.impl.implementation_singleton.rclpy_implementation"]


_FAKE_VERSION = textwrap.dedent("""
    import importlib.metadata, sys
    real = importlib.metadata.version
    importlib.metadata.version = lambda name: "8.0.0" if "rclpy" in name else real(name)
    sys.argv[0] = "attitude_estimator"
""")


def test_import_with_another_rclpy_fails_with_the_message() -> None:
    code = _FAKE_VERSION + textwrap.dedent("""
        try:
            import attitude_estimator.ros.node
        except ImportError as error:
            print(type(error).__name__, error)
    """)
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("RclpyCompatError rclpy 8.0.0 at "), result.stdout
    assert "not supported" in result.stdout and "7.1.x" in result.stdout


def test_the_console_script_says_it_in_one_line(rclpy_context) -> None:
    """(``rclpy_context``: if the check failed to stop it, the node would start on DDS.)"""
    code = _FAKE_VERSION + textwrap.dedent("""
        from attitude_estimator.ros import run
        sys.exit(run.main(["attitude_estimator"]))
    """)
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    assert result.returncode == 1, lines
    assert len(lines) == 1, lines
    assert lines[0].startswith("attitude_estimator: cannot start: rclpy 8.0.0 at "), lines


# ------------------------------------------------------------------ the accessors
@pytest.fixture
def plain_node(rclpy_context):
    node = Node("compat_probe", namespace=f"/compat{next(_namespaces)}",
                parameter_overrides=[Parameter("gain", value=0.1)])
    yield node
    node.destroy_node()


def test_parameter_overrides_are_the_start_up_values(plain_node) -> None:
    overrides = compat.parameter_overrides(plain_node)
    assert set(overrides) == {"gain"} and overrides["gain"].value == 0.1
    assert not plain_node.has_parameter("gain")  # given, never declared


def test_takes_message_info_follows_the_callback(plain_node) -> None:
    alone = plain_node.create_subscription(Imu, "imu", lambda msg: None, 1)
    with_info = plain_node.create_subscription(Imu, "imu", lambda msg, info: None, 1)
    assert not compat.takes_message_info(alone)
    assert compat.takes_message_info(with_info)
    assert with_info._callback_type is Subscription.CallbackType.WithMessageInfo


def test_raw_publish_takes_the_handle_or_falls_back(plain_node) -> None:
    publisher = plain_node.create_publisher(Imu, "imu", 1)
    assert compat.raw_publish(publisher) == publisher.handle.publish_raw

    class Recorder:
        def publish(self, raw: bytes) -> None: ...

    recorder = Recorder()
    assert compat.raw_publish(recorder) == recorder.publish
    recorder.handle = object()  # a handle without publish_raw
    assert compat.raw_publish(recorder) == recorder.publish


def test_wait_set_and_message_taker_serve_a_raw_subscription(plain_node) -> None:
    subscription = plain_node.create_subscription(Imu, "raw_probe", lambda raw: None, 10,
                                                  raw=True)
    publisher = plain_node.create_publisher(Imu, "raw_probe", 10)
    msg = Imu()
    msg.header.frame_id = "probe"
    ws = compat.wait_set(plain_node.context, subscriptions=1)
    take = compat.message_taker(subscription)
    taken = None
    for _ in range(500):  # discovery within the process: a few ms, at most 5 s
        publisher.publish(msg)
        with subscription.handle:
            ws.clear_entities()
            ws.add_subscription(subscription.handle)
            ws.wait(10_000_000)
            taken = take(Imu, True)
        if taken is not None:
            break
    assert taken is not None and codec.frame_id_of(taken[0]) == "probe"


# ------------------------------------------------------------------ parameters
@pytest.fixture
def estimator_node(rclpy_context):
    from attitude_estimator.ros.node import AttitudeEstimatorNode

    node = AttitudeEstimatorNode(namespace=f"/compat{next(_namespaces)}")
    yield node
    node.destroy_node()


def test_on_set_validation_changes_nothing(estimator_node) -> None:
    node = estimator_node
    before = node.estimator_parameters
    result = node._validate_parameters([Parameter("use_ekf", value=False),
                                        Parameter("publish_imu", value=False)])
    assert result.successful
    assert node.estimator_parameters is before and node.imu_output is not None
    refused = node._validate_parameters([Parameter("qos_reliability", value="bogus")])
    assert not refused.successful and "bogus" in refused.reason


def test_a_change_refused_after_validation_is_not_applied(estimator_node) -> None:
    """Another on-set callback, called after the node's, refuses: rclpy sets nothing, and the
    node must have changed nothing either (no side effect before the post-set callback)."""
    node = estimator_node
    node.remove_on_set_parameters_callback(node._validate_parameters)
    node.add_on_set_parameters_callback(
        lambda params: SetParametersResult(successful=False, reason="no"))
    node.add_on_set_parameters_callback(node._validate_parameters)  # called first
    before = node.estimator_parameters
    result = node.set_parameters_atomically(
        [Parameter("use_ekf", value=False), Parameter("publish_imu", value=False),
         Parameter("frame_id", value="elsewhere")])
    assert not result.successful and result.reason == "no"
    assert node.estimator_parameters is before and before.use_ekf
    assert node.imu_output is not None
    assert node.get_parameter("frame_id").value == "" and node._frame_override == ""


def test_an_accepted_change_is_applied_once_set(estimator_node) -> None:
    node = estimator_node
    result = node.set_parameters_atomically(
        [Parameter("use_ekf", value=False), Parameter("publish_imu", value=False)])
    assert result.successful
    assert not node.estimator_parameters.use_ekf and node.imu_output is None
