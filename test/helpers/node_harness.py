"""The node in-process over real DDS: IMU sample streams, and :class:`Harness` (a fresh
:class:`AttitudeEstimatorNode` in its own namespace plus a test node that publishes
``sensor_msgs/Imu`` and records ``attitude``, ``imu/data`` and ``/diagnostics``).

The estimator node's input is made reliable with a deep queue by default so that no message
is lost and counts are exact. Made through the ``harness_factory`` fixture (``conftest.py``),
which destroys everything after the test.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, MagneticField

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.data.ros_convention import (
    nanoseconds_to_stamp,
    quaternion_to_ros,
    stamp_to_nanoseconds,
    stamp_to_seconds,
)
from attitude_estimator.ros.node import AttitudeEstimatorNode
from helpers.dds import spin_until

G = 9.81
RATE_HZ = 200
STEP_NS = 1_000_000_000 // RATE_HZ
T0_NS = 1_000 * 1_000_000_000  # stamps start at 1000 s
_counter = itertools.count()


def fresh_namespace(prefix: str = "/t") -> str:
    """A namespace no other node of this process has used (``/t0``, ``/t1``, ...)."""
    return f"{prefix}{next(_counter)}"


# ---------------------------------------------------------------------------- streams
@dataclass(frozen=True)
class Sample:
    """One IMU message to send: stamp (ns), gyro (rad/s), accel (m/s²)."""

    stamp_ns: int
    gyro: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel: tuple[float, float, float] = (0.0, 0.0, G)
    gyro_cov0: float = 0.0
    frame_id: str = "imu_link"


def imu_message(s: Sample) -> Imu:
    msg = Imu()
    msg.header.stamp.sec, msg.header.stamp.nanosec = nanoseconds_to_stamp(s.stamp_ns)
    msg.header.frame_id = s.frame_id
    msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z = s.gyro
    msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z = s.accel
    msg.angular_velocity_covariance[0] = s.gyro_cov0
    return msg


def still(start_ns: int, seconds: float, accel=(0.0, 0.0, G)) -> list[Sample]:
    """Level and still: gyro 0, accel +g on z (ENU/FLU sensor)."""
    n = round(seconds * RATE_HZ)
    return [Sample(start_ns + i * STEP_NS, accel=accel) for i in range(n)]


def roll_rotation(start_ns: int, seconds: float, rate: float) -> list[Sample]:
    """Constant rate about sensor x from level: accel = R_x(θ)ᵀ (0, 0, g) = (0, g sinθ, g cosθ)."""
    n = round(seconds * RATE_HZ)
    out = []
    for i in range(1, n + 1):
        theta = rate * i / RATE_HZ
        out.append(Sample(start_ns + (i - 1) * STEP_NS, gyro=(rate, 0.0, 0.0),
                          accel=(0.0, G * math.sin(theta), G * math.cos(theta))))
    return out


def next_ns(samples: list[Sample]) -> int:
    return samples[-1].stamp_ns + STEP_NS


def stamp_ns(msg) -> int:
    """A message's ``header.stamp`` in integer nanoseconds."""
    return stamp_to_nanoseconds(msg.header.stamp.sec, msg.header.stamp.nanosec)


def xyzw_to_wxyz(q) -> np.ndarray:
    return np.array([q.w, q.x, q.y, q.z])


def angle_between_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Rotation angle of a ⊗ b⁻¹, degrees."""
    e = quat.multiply(a, quat.inverse(b))
    return math.degrees(2.0 * math.acos(min(1.0, abs(float(e[0])))))


def inclination_deg(q: np.ndarray) -> float:
    """Angle between the sensor z axis rotated to the world and world up."""
    x, y = q[1], q[2]
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))


def is_unit_finite(q) -> bool:
    v = (q.x, q.y, q.z, q.w)
    return all(math.isfinite(c) for c in v) and abs(sum(c * c for c in v) - 1.0) < 1e-6


def offline_update(estimator: AttitudeEstimator, s: Sample) -> bool:
    """Feed ``s`` to an offline estimator exactly as the node does; True if accepted."""
    stamp = stamp_to_seconds(*nanoseconds_to_stamp(s.stamp_ns))
    return estimator.update(stamp, *s.gyro, *s.accel).accepted


def offline_attitudes(estimator: AttitudeEstimator,
                      samples: Iterable[Sample]) -> list[tuple[float, ...]]:
    """ROS (x, y, z, w) attitude after each accepted sample of ``samples``."""
    return [quaternion_to_ros(estimator.quaternion) for s in samples
            if offline_update(estimator, s)]


def xyzw(q) -> tuple[float, float, float, float]:
    return (q.x, q.y, q.z, q.w)


# ---------------------------------------------------------------------------- harness
@dataclass
class Harness:
    """Estimator node + a test node (Imu publisher, attitude/imu/diagnostics recorders)."""

    node: AttitudeEstimatorNode
    peer: Node
    executor: SingleThreadedExecutor
    namespace: str
    publisher: object
    attitudes: list[QuaternionStamped] = field(default_factory=list)
    imus: list[Imu] = field(default_factory=list)
    diagnostics: list[DiagnosticArray] = field(default_factory=list)

    def send(self, samples: Iterable[Sample]) -> None:
        for s in samples:
            self.publisher.publish(imu_message(s))

    def wait_for(self, predicate, timeout: float = 15.0) -> bool:
        return spin_until(self.executor, predicate, timeout)

    def wait_processed(self, received: int, timeout: float = 15.0) -> None:
        """Until the node has received ``received`` messages in total and the outputs of
        those messages arrived (the attitude count stops lagging ``published``)."""
        assert self.wait_for(lambda: self.node.counts["received"] >= received, timeout), (
            f"node received {self.node.counts['received']} of {received}")
        assert self.wait_for(
            lambda: len(self.attitudes) >= self.node.counts["published"], timeout)

    def set_parameters(self, *params: Parameter):
        """Through the node's real set_parameters service; returns the results."""
        client = self.peer.create_client(
            SetParameters, f"{self.namespace}/attitude_estimator/set_parameters")
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(SetParameters.Request(
            parameters=[p.to_parameter_msg() for p in params]))
        assert self.wait_for(future.done, 10.0)
        self.peer.destroy_client(client)
        return future.result().results


def make_harness(overrides: Iterable[Parameter] = (), reliable_input: bool = True,
                 executor: SingleThreadedExecutor | None = None,
                 add_node_to_executor: bool = True) -> Harness:
    namespace = fresh_namespace()
    params = [Parameter("qos_reliability", value="reliable"),
              Parameter("qos_depth", value=5000)] if reliable_input else []
    node = AttitudeEstimatorNode(namespace=namespace,
                                 parameter_overrides=params + list(overrides))
    peer = Node(f"peer{next(_counter)}", namespace=namespace)
    executor = executor or SingleThreadedExecutor()
    if add_node_to_executor:
        executor.add_node(node)
    executor.add_node(peer)
    qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE
                     if reliable_input else ReliabilityPolicy.BEST_EFFORT)
    h = Harness(node, peer, executor, namespace, peer.create_publisher(Imu, "imu/data_raw", qos))
    out_qos = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    peer.create_subscription(QuaternionStamped, "attitude", h.attitudes.append, out_qos)
    peer.create_subscription(Imu, "imu/data", h.imus.append, out_qos)
    peer.create_subscription(DiagnosticArray, "/diagnostics", h.diagnostics.append, 50)
    assert h.wait_for(lambda: h.publisher.get_subscription_count() >= 1
                      and node.attitude_publisher.get_subscription_count() >= 1
                      and (node.imu_output is None
                           or node.imu_output.publisher.get_subscription_count() >= 1), 15.0)
    return h



# ---------------------------------------------------------------------------- magnetometer
def magnetic_field(stamp: int, heading: float, frame_id: str = "imu_link") -> MagneticField:
    """The field a level sensor with ``heading`` (rad, ENU yaw) measures: 50 µT, dip 60°."""
    b, dip = 50e-6, math.radians(60.0)
    north, down = b * math.cos(dip), b * math.sin(dip)
    msg = MagneticField()
    msg.header.stamp.sec, msg.header.stamp.nanosec = nanoseconds_to_stamp(stamp)
    msg.header.frame_id = frame_id
    f = msg.magnetic_field
    f.x, f.y, f.z = math.sin(heading) * north, math.cos(heading) * north, -down
    return msg
