"""The ROS 2 node: ``sensor_msgs/Imu`` in, attitude out. A thin wrapper of the core.

Topics (relative, remappable):

* in ``imu/data_raw`` (``sensor_msgs/Imu``): sensor-data QoS (best effort, keep last
  ``qos_depth``), taken as raw CDR bytes and decoded by :mod:`.codec`;
* out ``attitude`` (``geometry_msgs/QuaternionStamped``, reliable): the filter's orientation
  sensor → world, ``header.stamp`` = the input's stamp, ``frame_id`` = the input's unless the
  ``frame_id`` parameter is set;
* out ``imu/data`` (``sensor_msgs/Imu``, only with ``publish_imu``): the input message with
  ``orientation`` and ``orientation_covariance`` (world-frame error covariance, rad²) filled in;
* out ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, every ``diagnostics_period``):
  see :mod:`.diagnostics`.

Time: ``dt`` comes from header stamps only (:func:`.ros_convention.stamp_to_seconds`); the
core handles stale, backward, zero and gapped stamps (:class:`~.outcome.Outcome`). Bad input
(non-finite values, zero or > ``max_accel`` acceleration, > ``max_rate`` rates,
``angular_velocity_covariance[0] == -1`` i.e. no gyro, undecodable bytes) is dropped, counted
and warned about (at most once per reason every 5 s). Nothing but a finite unit quaternion is
ever published.

Two ways to run it, with identical outputs (tested): add the node to any rclpy executor (the
subscription callback processes one message per call), or run it with
:class:`~.fast_loop.FastLoop` as :func:`main` does: it waits on every subscription of the
node, takes the raw ones listed in :attr:`AttitudeEstimatorNode.raw_handlers` directly
(every queued message per wake-up) and every ``executor_period`` polls the timers, parameter
services and QoS events, running the executor only when one of them is ready.

The diagnostics timer runs on the steady clock, so ``/diagnostics`` keep coming with
``use_sim_time`` whether or not ``/clock`` is published; their header stamp is the node
clock's now (simulated time then).
"""

from __future__ import annotations

import gc
import math
import signal
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from sensor_msgs.msg import Imu

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.outcome import REJECTION_REASONS, Outcome
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data.ros_convention import quaternion_to_ros, stamp_to_seconds
from attitude_estimator.ros.codec import (
    CodecError,
    decode_imu,
    decode_imu_fast,
    decode_imu_sample,
    encode_imu,
    encode_quaternion_stamped,
    frame_id_of,
    quaternion_stamped_from_header,
    with_orientation,
)
from attitude_estimator.ros.diagnostics import (
    DiagnosticsSnapshot,
    diagnostics_array,
    std_dev_deg,
)
from attitude_estimator.ros.fast_loop import FastLoop
from attitude_estimator.ros.node_parameters import (
    estimator_field_names,
    parameter_declarations,
    validate_node_value,
)

NODE_NAME = "attitude_estimator"
WARN_INTERVAL = 5.0
"""s, at most one warning per rejection reason in this interval."""
UNIT_TOLERANCE = 1e-6
"""|‖q‖² − 1| above this (or any non-finite component) → the estimate is not published."""

_NO_GYRO, _MALFORMED = Outcome.NO_GYRO.value, Outcome.MALFORMED.value
_NODE_COUNTS = ("received", "published", "invalid_output", _NO_GYRO, _MALFORMED)
"""Counters of the node itself (the estimator counts the core's outcomes)."""


class AttitudeEstimatorNode(Node):
    """rclpy node around :class:`~.estimator.AttitudeEstimator` (module docstring has topics).

    ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``, ``namespace``).
    Raises ``ValueError`` if the initial parameters are invalid.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._setup()
        except Exception:
            self.destroy_node()
            raise

    def _setup(self) -> None:
        # parameters, and the estimator built from them
        for name, default, descriptor in parameter_declarations():
            self.declare_parameter(name, default, descriptor)
        self._estimator_fields = frozenset(estimator_field_names())
        self.estimator = AttitudeEstimator(
            EstimatorParameters(**{n: self._value(n) for n in self._estimator_fields}))
        self._frame_override: str = self._value("frame_id")
        self._decimation: int = self._value("publish_decimation")
        self._since_publish = self._decimation - 1  # publish the very first estimate
        self._stale_timeout: float = self._value("stale_input_timeout")  # s

        # per-message state
        self._node_counts = dict.fromkeys(_NODE_COUNTS, 0)
        self._last_stamp: float | None = None  # s, header stamp of the last accepted sample
        self._last_arrival: float | None = None  # s, time.monotonic() of the last message
        self._last_buf = b""  # last decodable input (frame_id for diagnostics)
        self._warned_at: dict[str, float] = {}  # s, time.monotonic() of the last warning
        self._suppressed: dict[str, int] = {}

        # input (raw: decoded by the codec, no rclpy message objects) and outputs
        qos = QoSProfile(
            history=qos_profile_sensor_data.history,
            depth=self._value("qos_depth"),
            reliability=(ReliabilityPolicy.RELIABLE if self._value("qos_reliability") ==
                         "reliable" else ReliabilityPolicy.BEST_EFFORT),
            durability=qos_profile_sensor_data.durability,
        )
        self._raw_handlers: dict[Subscription, Callable[[bytes], None]] = {}
        self.subscription = self._create_raw_subscription(
            Imu, "imu/data_raw", self.process_imu_bytes, qos)
        self._output_qos = QoSProfile(depth=self._value("attitude_qos_depth"),
                                      reliability=ReliabilityPolicy.RELIABLE)
        self.attitude_publisher = self.create_publisher(
            QuaternionStamped, "attitude", self._output_qos)
        self.imu_publisher = None
        if self._value("publish_imu"):
            self.imu_publisher = self.create_publisher(Imu, "imu/data", self._output_qos)

        # diagnostics on the steady clock: with use_sim_time the ROS clock stands still
        # until /clock arrives
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag_received = 0
        self._diag_rejected = 0
        self._diag_time = time.monotonic()  # s
        self.create_timer(self._value("diagnostics_period"), self.publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

        self.add_on_set_parameters_callback(self._on_set_parameters)
        p = self.estimator.params
        self.get_logger().info(
            f"estimating attitude from {self.subscription.topic_name} "
            f"({self._value('qos_reliability')}, depth {qos.depth}) to "
            f"{self.attitude_publisher.topic_name}, EKF {'on' if p.use_ekf else 'off'}, "
            f"world {p.world_frame.upper()}")

    def _create_raw_subscription(self, msg_type: type, topic: str,
                                 handler: Callable[[bytes], None],
                                 qos: QoSProfile) -> Subscription:
        """A subscription delivering serialised messages to ``handler`` (its callback), listed
        in :attr:`raw_handlers` so that :class:`~.fast_loop.FastLoop` takes it directly."""
        subscription = self.create_subscription(msg_type, topic, handler, qos, raw=True)
        self._raw_handlers[subscription] = handler
        return subscription

    @property
    def raw_handlers(self) -> Mapping[Subscription, Callable[[bytes], None]]:
        """Raw subscription → the handler of its serialised messages (one entry per input)."""
        return self._raw_handlers

    # ------------------------------------------------------------------ per message
    def process_imu_bytes(self, buf: bytes) -> None:
        """Handle one serialised ``sensor_msgs/Imu``: decode, filter, publish (the hot path)."""
        counts = self._node_counts
        counts["received"] += 1
        self._last_arrival = time.monotonic()
        try:
            sec, nanosec, gx, gy, gz, gyro_cov0, ax, ay, az, header_end = decode_imu_fast(buf)
        except CodecError:  # big endian or malformed: the general decoder decides
            try:
                s = decode_imu_sample(buf)
            except CodecError as error:
                self._reject(_MALFORMED, f"undecodable Imu message dropped: {error}")
                return
            sec, nanosec, gx, gy, gz, gyro_cov0, ax, ay, az = s[:2] + s[3:10]
            header_end = 0  # header bytes not reusable
        self._last_buf = buf
        if gyro_cov0 == -1.0:
            self._reject(_NO_GYRO, "Imu without angular velocity (covariance[0] == -1) "
                         "dropped: this estimator needs a gyro")
            return
        stamp = stamp_to_seconds(sec, nanosec)
        est = self.estimator
        outcome = est.update(stamp, gx, gy, gz, ax, ay, az)
        if not outcome.accepted:
            self._reject(outcome.value, f"Imu sample rejected ({outcome.value}) at stamp "
                         f"{stamp:.6f} s")
            return
        if outcome is not Outcome.USED:
            self._log_reinitialisation(outcome, stamp)
        self._last_stamp = stamp
        self._since_publish += 1
        if self._since_publish < self._decimation:
            return
        self._since_publish = 0
        x, y, z, w = quaternion_to_ros(est.quaternion)
        if not abs(w * w + x * x + y * y + z * z - 1.0) <= UNIT_TOLERANCE:  # NaN fails too
            counts["invalid_output"] += 1
            self._warn("invalid_output", f"estimate (x, y, z, w) = {(x, y, z, w)} is not a "
                       "finite unit quaternion: not published")
            return
        override = self._frame_override
        if header_end and not override:  # copy the input's header bytes
            out = quaternion_stamped_from_header(buf, header_end, x, y, z, w)
        else:
            frame_id = override or frame_id_of(buf)
            out = encode_quaternion_stamped(sec, nanosec, frame_id, x, y, z, w)
        self.attitude_publisher.publish(out)
        counts["published"] += 1
        if self.imu_publisher is not None:
            self._publish_imu(buf, (x, y, z, w))

    def _publish_imu(self, buf: bytes, xyzw: tuple[float, float, float, float]) -> None:
        """``imu/data``: the input ``buf`` with orientation ``xyzw`` and the estimator's
        world-frame attitude covariance (rad², row-major; ``-1`` first if not finite)."""
        cov = self.estimator.covariance()
        covariance = tuple(float(v) for v in cov.reshape(9))
        if not all(math.isfinite(v) for v in covariance):
            covariance = (-1.0,) + (0.0,) * 8  # REP-145: -1 = orientation unknown
        msg = decode_imu(buf)
        frame_id = self._frame_override or msg.frame_id
        if buf[1] == 1 and frame_id == msg.frame_id:
            out = with_orientation(buf, decode_imu_sample(buf).data_offset, xyzw, covariance)
        else:
            out = encode_imu(msg._replace(frame_id=frame_id, orientation=xyzw,
                                          orientation_covariance=covariance))
        self.imu_publisher.publish(out)

    # ------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self) -> None:
        """Publish the /diagnostics array stamped with the node clock (timer callback)."""
        snapshot = self.diagnostics_snapshot()
        self._diagnostics_publisher.publish(
            diagnostics_array(snapshot, self.get_clock().now().to_msg()))

    def diagnostics_snapshot(self) -> DiagnosticsSnapshot:
        """Current values for /diagnostics; resets the per-period rate counters."""
        counts = self.counts
        now = time.monotonic()
        elapsed = max(now - self._diag_time, 1e-9)
        received = counts["received"] - self._diag_received
        rejected = counts["rejected"] - self._diag_rejected
        self._diag_received, self._diag_rejected = counts["received"], counts["rejected"]
        self._diag_time = now
        est = self.estimator
        cov = est.covariance()
        w, x, y, z = est.quaternion
        roll, pitch, yaw = quat.to_euler((w, x, y, z))
        since = None if self._last_arrival is None else now - self._last_arrival
        return DiagnosticsSnapshot(
            frame_id=self._frame_override or self._last_frame_id(),
            counts=counts, input_rate_hz=received / elapsed, received_in_period=received,
            rejected_in_period=rejected, seconds_since_input=since,
            stale_input_timeout=self._stale_timeout, initialised=bool(est.initialised),
            use_ekf=bool(self._value("use_ekf")), gating_active=bool(est.gating_active),
            at_rest=bool(est.at_rest), gyro_bias=tuple(float(b) for b in est.gyro_bias),
            std_dev_deg=std_dev_deg((float(cov[0, 0]), float(cov[1, 1]), float(cov[2, 2]))),
            roll_pitch_yaw_deg=(math.degrees(roll), math.degrees(pitch), math.degrees(yaw)),
        )

    @property
    def counts(self) -> dict[str, int]:
        """Outcome counts of the estimator plus the node's own (received, published, ...)."""
        merged = {reason: 0 for reason in REJECTION_REASONS}
        merged.update({o.value: 0 for o in Outcome})
        merged.update(self.estimator.counts)
        merged.update(self._node_counts)
        merged["rejected"] = sum(merged[r] for r in REJECTION_REASONS)
        return merged

    def _last_frame_id(self) -> str:
        try:
            return frame_id_of(self._last_buf)
        except CodecError:
            return ""

    # ------------------------------------------------------------------ parameters
    @property
    def estimator_parameters(self) -> EstimatorParameters:
        """The estimator's current (validated) parameters."""
        return self.estimator.params

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _on_set_parameters(self, parameters: Sequence[Parameter]) -> SetParametersResult:
        """Validate a parameter change as a whole and apply it; refuse it otherwise.

        Estimator fields: a new :class:`EstimatorParameters` is built with ``replace`` (its
        validation is the authority) and applied to the running estimator.
        """
        core_changes: dict[str, Any] = {}
        node_changes: dict[str, Any] = {}
        for param in parameters:
            if param.name in self._estimator_fields:
                core_changes[param.name] = param.value
            else:
                reason = validate_node_value(param.name, param.value)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
                node_changes[param.name] = param.value
        if core_changes:
            try:
                new = self.estimator_parameters.replace(**core_changes)
            except (ValueError, TypeError) as error:
                return SetParametersResult(successful=False, reason=str(error))
            self._apply_estimator_parameters(new)
        for name, value in node_changes.items():
            self._apply_node_parameter(name, value)
        return SetParametersResult(successful=True)

    def _apply_estimator_parameters(self, new: EstimatorParameters) -> None:
        """Hand ``new`` to the running estimator, which keeps its state."""
        old = self.estimator_parameters
        changed = [f for f in self._estimator_fields if getattr(old, f) != getattr(new, f)]
        self.estimator.set_parameters(new)
        self.get_logger().info(
            f"estimator parameters changed ({', '.join(sorted(changed)) or 'none'}); state kept")

    def _apply_node_parameter(self, name: str, value: Any) -> None:
        """Apply a validated change of a node parameter (read-only ones never get here;
        ``use_sim_time`` is rclpy's TimeSource's)."""
        if name == "frame_id":
            self._frame_override = value
        elif name == "publish_decimation":
            self._decimation = value
            self._since_publish = value - 1
        elif name == "stale_input_timeout":
            self._stale_timeout = value
        elif name == "publish_imu":
            if value and self.imu_publisher is None:
                self.imu_publisher = self.create_publisher(Imu, "imu/data", self._output_qos)
            elif not value and self.imu_publisher is not None:
                publisher, self.imu_publisher = self.imu_publisher, None
                self.destroy_publisher(publisher)

    # ------------------------------------------------------------------ logging
    def _reject(self, reason: str, text: str) -> None:
        """Count a rejection the node itself detected (the core counts its own) and warn."""
        if reason in self._node_counts:
            self._node_counts[reason] += 1
        self._warn(reason, text)

    def _warn(self, key: str, text: str) -> None:
        """Log ``text`` at most once per ``key`` every :data:`WARN_INTERVAL` s (cheap when not)."""
        now = time.monotonic()
        last = self._warned_at.get(key)
        if last is not None and now - last < WARN_INTERVAL:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        self._warned_at[key] = now
        more = self._suppressed.pop(key, 0)
        suffix = f" ({more} more since the last warning)" if more else ""
        self.get_logger().warn(text + suffix)

    def _log_reinitialisation(self, outcome: Outcome, stamp: float) -> None:
        """Info log of a (re-)initialisation at ``stamp`` (s), at most once a second per kind."""
        last = self._last_stamp
        if outcome is Outcome.RESET:
            text = (f"time jumped back {last - stamp:.3f} s (stamp {stamp:.6f} s): "
                    "filter reset and re-initialised from the accelerometer"
                    if last is not None else f"filter reset at stamp {stamp:.6f} s")
        elif outcome is Outcome.GAP:
            gap = stamp - last if last is not None else float("nan")
            text = (f"gap of {gap:.3f} s in IMU stamps (> max_dt): filter re-initialised "
                    f"from the accelerometer at stamp {stamp:.6f} s")
        else:
            text = f"filter initialised from the accelerometer at stamp {stamp:.6f} s"
        key = "reinit:" + outcome.value
        now = time.monotonic()
        if now - self._warned_at.get(key, -math.inf) >= 1.0:
            self._warned_at[key] = now
            self.get_logger().info(text)


def main(args: list[str] | None = None) -> None:
    """Console script ``attitude_estimator``: run the node with :class:`~.fast_loop.FastLoop`.

    SIGINT and SIGTERM stop the loop (within ``executor_period``), then the node is destroyed
    and rclpy shut down, all on this thread, exit status 0. The handlers are ours, not
    rclpy's: rclpy's shut the context down from another thread while this one may still be
    tearing down publishers (seen as a segfault in ``destroy_publisher``). Invalid parameters
    exit with status 1 and the reason on stderr.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    loop = None
    status = 0
    stop = [False]

    def on_signal(signum: int, frame: object) -> None:
        stop[0] = True
        if loop is not None:
            loop.request_stop()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = AttitudeEstimatorNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        loop = FastLoop(node, executor)
        gc.collect()
        gc.freeze()  # start-up objects (rclpy, numpy, scipy) out of the collector's way
        if not stop[0]:
            loop.spin()
    except ExternalShutdownException:
        pass
    except ValueError as error:  # invalid parameters (the message names the field)
        print(f"attitude_estimator: {error}", file=sys.stderr)
        status = 1
    finally:
        if loop is not None:
            loop.destroy()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if status:
        sys.exit(status)


if __name__ == "__main__":
    main()
