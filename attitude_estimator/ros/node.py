"""The ROS 2 node: ``sensor_msgs/Imu`` in, attitude out. A thin wrapper of the core.

Topics (relative, remappable; the README's *Topics* table has the QoS):

* in ``imu/data_raw`` (``sensor_msgs/Imu``), taken as raw CDR bytes, decoded by :mod:`.codec`;
* out ``attitude`` (``geometry_msgs/QuaternionStamped``): the orientation sensor → world,
  stamped with the input's stamp, ``frame_id`` the input's unless ``frame_id`` is set;
* out ``imu/data`` (``publish_imu``, on by default): :mod:`.imu_output`; ``/diagnostics``:
  :mod:`.diagnostics`; TF with ``publish_tf`` where tf2_ros exists: :mod:`.tf`.

Per message: decode; use only the locked IMU source (:mod:`.source_lock`); reject a message
without gyro (``angular_velocity_covariance[0] == -1``) or whose stamp is no valid ROS time
(negative, or ``nanosec`` ≥ 10⁹: ``invalid_stamp``); the core judges the rest
(:class:`~.outcome.Outcome`). Rejections are counted and warned about at most once per reason
every 5 s (held stamps, which the next sample decides, are not). Only a finite unit quaternion
with a valid stamp is ever published.

Run it in any rclpy executor (the subscription callback handles one message per call) or as
``attitude_estimator`` (:mod:`.run`, with :class:`~.fast_loop.FastLoop`): identical outputs
(tested). The diagnostics timer runs on the steady clock, so ``/diagnostics`` keep coming with
``use_sim_time``, with or without ``/clock``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from rclpy.subscription import Subscription
from sensor_msgs.msg import Imu, MagneticField

from attitude_estimator.core import quaternion as quat
from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.outcome import Outcome
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data.ros_convention import quaternion_to_ros, stamp_to_seconds
from attitude_estimator.ros import codec
from attitude_estimator.ros.codec import CodecError, decode_imu_fast, decode_imu_sample
from attitude_estimator.ros.diagnostics import (
    REASONS,
    WINDOW_KEYS,
    DiagnosticsSnapshot,
    EventWindow,
    diagnostics_array,
    std_dev_deg,
)
from attitude_estimator.ros.imu_output import ImuOutput, raw_publish
from attitude_estimator.ros.mag_input import MagInput
from attitude_estimator.ros.node_parameters import (
    declare_parameters,
    estimator_field_names,
    unused_parameters,
    validate_node_value,
)
from attitude_estimator.ros.source_lock import (
    OTHER_SOURCE,
    REJECT,
    SWITCH,
    SourceLock,
    frame_key,
    frame_name,
)
from attitude_estimator.ros.tf import make_tf_publisher
from attitude_estimator.ros.throttle import ThrottledLog

NODE_NAME = "attitude_estimator"
WARN_INTERVAL = 5.0
"""s, at most one warning per rejection reason in this interval."""
UNIT_TOLERANCE = 1e-6
"""|‖q‖² − 1| above this (or any non-finite component) → the estimate is not published."""

_USED, _HELD = Outcome.USED, Outcome.HELD
_NO_GYRO, _MALFORMED = Outcome.NO_GYRO.value, Outcome.MALFORMED.value
_INVALID_STAMP = Outcome.INVALID_STAMP.value
_NODE_COUNTS = ("received", "published", "invalid_output", _NO_GYRO, _MALFORMED,
                _INVALID_STAMP, OTHER_SOURCE)
"""Counters of the node itself (the estimator counts the core's outcomes)."""


class AttitudeEstimatorNode(Node):
    """rclpy node around :class:`~.estimator.AttitudeEstimator` (module docstring has topics).

    ``kwargs`` go to :class:`rclpy.node.Node` (e.g. ``parameter_overrides``, ``namespace``).
    Raises ``ValueError`` with a one-line reason if a start-up parameter is invalid.
    """

    def __init__(self, **kwargs: Any) -> None:
        try:
            super().__init__(NODE_NAME, **kwargs)
        except ParameterException as error:  # rclpy's own parameters (use_sim_time, ...)
            raise ValueError(f"parameter {error}") from None
        try:
            self._setup()
        except Exception:
            self.destroy_node()
            raise

    def _setup(self) -> None:
        overrides = self._parameter_overrides  # start-up values: params files and -p
        declare_parameters(self, overrides)  # a wrong start-up value: ValueError, one line
        self._estimator_fields = frozenset(estimator_field_names())
        self.estimator = AttitudeEstimator(
            EstimatorParameters(**{n: self._value(n) for n in self._estimator_fields}))
        self._frame_override: str = self._value("frame_id")
        self._decimation: int = self._value("publish_decimation")
        self._since_publish = self._decimation - 1  # publish the very first estimate
        self._stale_timeout: float = self._value("stale_input_timeout")  # s
        self._threshold: int = self._value("degradation_threshold")
        self._window = EventWindow(self._value("degradation_window"))
        self._lock = SourceLock(self._value("expected_frame_id"), self._value("source_timeout"))

        # per-message state
        self._node_counts = dict.fromkeys(_NODE_COUNTS, 0)
        self._last_arrival: float | None = None  # s, time.monotonic() of the last message
        self._last_key = b""  # frame of the last decodable message (diagnostics)
        self._last_rejection = ""
        self._log = ThrottledLog(self.get_logger(), WARN_INTERVAL)

        # input (raw: decoded by the codec, no rclpy message objects) and outputs
        qos = QoSProfile(
            history=qos_profile_sensor_data.history,
            depth=self._value("qos_depth"),
            reliability=(ReliabilityPolicy.RELIABLE if self._value("qos_reliability") ==
                         "reliable" else ReliabilityPolicy.BEST_EFFORT),
            durability=qos_profile_sensor_data.durability,
        )
        self._raw_handlers: dict[Subscription, Callable[[bytes], None]] = {}
        # the magnetometer first (an executor and FastLoop serve ready subscriptions in this
        # order); either order gives the offline result: the estimator holds each sample
        # until the IMU stream passes its stamp by mag_hold (core/heading.py)
        self.mag_input = MagInput(self.estimator, self._log.warn)
        self.mag_subscription = self._create_raw_subscription(
            MagneticField, "imu/mag", self.mag_input.process, qos)
        self.subscription = self._create_raw_subscription(
            Imu, "imu/data_raw", self.process_imu_bytes, qos)
        self._output_qos = QoSProfile(depth=self._value("attitude_qos_depth"),
                                      reliability=ReliabilityPolicy.RELIABLE)
        self.attitude_publisher = self.create_publisher(
            QuaternionStamped, "attitude", self._output_qos)
        self.imu_output: ImuOutput | None = None
        self._set_publish_imu(self._value("publish_imu"))
        self._tf = make_tf_publisher(self, self._value("publish_tf"), self._value("fixed_frame"),
                                     self.get_logger().warn)

        # diagnostics on the steady clock: with use_sim_time the ROS clock stands still
        # until /clock arrives
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._diag_received = self._diag_rejected = 0
        self._diag_time = time.monotonic()  # s
        self.create_timer(self._value("diagnostics_period"), self.publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

        self.add_on_set_parameters_callback(self._on_set_parameters)
        for line in unused_parameters(overrides, self._parameters):
            self.get_logger().warn(line)
        p = self.estimator.params
        self.get_logger().info(
            f"estimating attitude from {self.subscription.topic_name} "
            f"({self._value('qos_reliability')}, depth {qos.depth}) to "
            f"{self.attitude_publisher.topic_name}"
            f"{' and ' + self.imu_output.publisher.topic_name if self.imu_output else ''}, "
            f"EKF {'on' if p.use_ekf else 'off'}, world {p.world_frame.upper()}")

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
        now = self._last_arrival = time.monotonic()
        try:
            sec, nanosec, gx, gy, gz, gyro_cov0, ax, ay, az, header_end = decode_imu_fast(buf)
            key = buf[16:header_end]
        except CodecError:  # big endian or malformed: the general decoder decides
            try:
                s = decode_imu_sample(buf)
            except CodecError as error:
                self._reject(_MALFORMED, f"undecodable Imu message dropped: {error}")
                return
            sec, nanosec, gx, gy, gz, gyro_cov0, ax, ay, az = s[:2] + s[3:10]
            header_end = 0  # header bytes not reusable
            key = frame_key(s.frame_id)
        lock = self._lock
        new_source = key != lock.key
        if new_source:
            self._last_key = key
            verdict = lock.other(key, now)
            if verdict == REJECT:
                self._reject(OTHER_SOURCE, f"Imu of frame_id '{frame_name(key)}' dropped: "
                             f"using only '{lock.frame_id}' (another IMU on "
                             f"{self.subscription.topic_name}?)")
                return
            if verdict == SWITCH:
                self._switch_source(key)
        else:
            lock.last_seen = now
        if gyro_cov0 == -1.0:
            self._reject(_NO_GYRO, "Imu without angular velocity (covariance[0] == -1) "
                         "dropped: this estimator needs a gyro")
            return
        if nanosec >= 1_000_000_000 or sec < 0:
            self._reject(_INVALID_STAMP, f"Imu with stamp sec={sec} nanosec={nanosec} dropped: "
                         "not a valid ROS time (negative, or nanosec ≥ 10⁹)")
            return
        stamp = stamp_to_seconds(sec, nanosec)
        est = self.estimator
        outcome = est.update(stamp, gx, gy, gz, ax, ay, az)
        if outcome is not _USED:
            if not outcome.accepted:
                if outcome is not _HELD:  # held: the next sample decides, nothing to warn of
                    self._reject(outcome.value, f"Imu sample rejected ({outcome.value}) at "
                                 f"stamp {stamp:.6f} s", counted=True)
                return
            self._log_outcome(outcome, stamp)
        if new_source:
            lock.take(key, now)
        self._since_publish += 1
        if self._since_publish < self._decimation:
            return
        self._since_publish = 0
        x, y, z, w = quaternion_to_ros(est.quaternion)
        if not abs(w * w + x * x + y * y + z * z - 1.0) <= UNIT_TOLERANCE:  # NaN fails too
            counts["invalid_output"] += 1
            self._log.warn("invalid_output", f"estimate (x, y, z, w) = {(x, y, z, w)} is "
                           "not a finite unit quaternion: not published")
            return
        override = self._frame_override
        if header_end and not override:  # copy the input's header bytes
            out = codec.quaternion_stamped_from_header(buf, header_end, x, y, z, w)
        else:
            out = codec.encode_quaternion_stamped(sec, nanosec, override or frame_name(key),
                                                  x, y, z, w)
        self._publish_attitude(out)
        counts["published"] += 1
        if self.imu_output is not None:
            self.imu_output.publish(buf, header_end, stamp, (x, y, z, w), override)
        if self._tf is not None:
            self._tf.publish(sec, nanosec, override or frame_name(key), (x, y, z, w))

    @property
    def attitude_publisher(self) -> Any:
        """The ``attitude`` publisher; assigning one (a test's recorder) also routes the hot
        path's publishing through it (:func:`.imu_output.raw_publish`)."""
        return self._attitude_publisher

    @attitude_publisher.setter
    def attitude_publisher(self, publisher: Any) -> None:
        self._attitude_publisher = publisher
        self._publish_attitude = raw_publish(publisher)

    def _set_publish_imu(self, on: bool) -> None:
        """Create or destroy the ``imu/data`` output (:mod:`.imu_output`)."""
        if on and self.imu_output is None:
            self.imu_output = ImuOutput(self, self._output_qos, self.estimator,
                                        self._value("orientation_stddev"))
        elif not on and self.imu_output is not None:
            output, self.imu_output = self.imu_output, None
            output.destroy()

    def _switch_source(self, key: bytes) -> None:
        """The locked IMU timed out and ``key`` takes over: reset the estimator first."""
        self.estimator.reset()
        self.get_logger().warn(
            f"IMU source switched to frame_id '{frame_name(key)}': the locked one was silent "
            f"for more than source_timeout ({self._lock.timeout:g} s); filter reset")

    # ------------------------------------------------------------------ diagnostics
    def publish_diagnostics(self) -> None:
        """Publish the /diagnostics array stamped with the node clock (timer callback)."""
        snapshot = self.diagnostics_snapshot()
        self._diagnostics_publisher.publish(
            diagnostics_array(snapshot, self.get_clock().now().to_msg()))

    def diagnostics_snapshot(self) -> DiagnosticsSnapshot:
        """Current values for /diagnostics; advances the per-period counters and the window."""
        counts = self.counts
        now = time.monotonic()
        elapsed = max(now - self._diag_time, 1e-9)
        received = counts["received"] - self._diag_received
        rejected = counts["rejected"] - self._diag_rejected
        self._diag_received, self._diag_rejected = counts["received"], counts["rejected"]
        self._diag_time = now
        in_window, in_period = self._window.update(now, {k: counts[k] for k in WINDOW_KEYS})
        est = self.estimator
        cov = est.covariance()
        roll, pitch, yaw = quat.to_euler(est.quaternion)
        since = None if self._last_arrival is None else now - self._last_arrival
        lock = self._lock
        return DiagnosticsSnapshot(
            frame_id=self._frame_override or lock.frame_id or frame_name(self._last_key),
            counts=counts, input_rate_hz=received / elapsed, received_in_period=received,
            rejected_in_period=rejected, seconds_since_input=since,
            stale_input_timeout=self._stale_timeout, initialised=bool(est.initialised),
            use_ekf=bool(self._value("use_ekf")), gating_active=bool(est.gating_active),
            at_rest=bool(est.at_rest), gyro_bias=tuple(float(b) for b in est.gyro_bias),
            std_dev_deg=std_dev_deg((float(cov[0, 0]), float(cov[1, 1]), float(cov[2, 2]))),
            roll_pitch_yaw_deg=(math.degrees(roll), math.degrees(pitch), math.degrees(yaw)),
            topic=self.subscription.topic_name, window_s=self._window.window,
            threshold=self._threshold, in_window=in_window, in_period=in_period,
            other_frames=lock.rejected_since(now - self._window.window),
            expected_frame_id=self._value("expected_frame_id"),
            publishers=self.subscription.get_publisher_count(),
            last_rejection=self._last_rejection, mag=est.magnetometer_status(),
            mag_topic=self.mag_subscription.topic_name,
        )

    @property
    def counts(self) -> dict[str, int]:
        """Outcome counts of the estimator plus the node's own (received, published, ...)."""
        est = self.estimator
        merged = dict.fromkeys(REASONS, 0)
        merged.update({o.value: 0 for o in Outcome})
        merged.update(est.counts)
        merged.update(est.mag_counts)
        for key, n in (*self._node_counts.items(), *self.mag_input.counts.items()):
            merged[key] = merged.get(key, 0) + n
        merged["stamp_outlier"] = getattr(est, "stamp_outliers", 0)
        merged["realigned"] = est.realignments
        merged["source_switch"] = self._lock.switches
        merged["rejected"] = sum(merged[r] for r in REASONS)
        return merged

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
        validation is the authority) and handed to the running estimator, which keeps its
        state. Node fields: checked by :func:`.validate_node_value` (ranges and types by the
        descriptors), then applied by :meth:`_apply_node_parameter`.
        """
        core: dict[str, Any] = {}
        node: dict[str, Any] = {}
        for param in parameters:
            if param.name in self._estimator_fields:
                core[param.name] = param.value
            else:
                reason = validate_node_value(param.name, param.value)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
                node[param.name] = param.value
        if core:
            try:
                new = self.estimator_parameters.replace(**core)
            except (ValueError, TypeError) as error:
                return SetParametersResult(successful=False, reason=str(error))
            old = self.estimator_parameters
            changed = sorted(f for f in core if getattr(old, f) != getattr(new, f))
            self.estimator.set_parameters(new)
            self.get_logger().info(
                f"estimator parameters changed ({', '.join(changed) or 'none'}); state kept")
        for name, value in node.items():
            self._apply_node_parameter(name, value)
        return SetParametersResult(successful=True)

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
            self._set_publish_imu(value)
        elif name == "orientation_stddev" and self.imu_output is not None:
            self.imu_output.stddev = value
            self.imu_output.restart()
        elif name == "degradation_window":
            self._window.window = value
        elif name == "degradation_threshold":
            self._threshold = value
        elif name == "source_timeout":
            self._lock.timeout = value
        elif name == "expected_frame_id":
            before = self._lock.key
            self._lock.configure(value)
            if self._lock.key != before and self.estimator.initialised:
                self.estimator.reset()
                self.get_logger().warn(f"expected_frame_id set to '{value}': filter reset")

    # ------------------------------------------------------------------ logging
    def _reject(self, reason: str, text: str, counted: bool = False) -> None:
        """Count a rejection the node itself detected (``counted``: the core did) and warn."""
        if not counted:
            self._node_counts[reason] += 1
        self._last_rejection = f"{reason}: {text}"
        self._log.warn(reason, text)

    def _log_outcome(self, outcome: Outcome, stamp: float) -> None:
        """Log an accepted sample that was not a plain update: a degraded one as a
        rate-limited warning, a (re-)initialisation at most once a second per kind."""
        if outcome in (Outcome.GYRO_ONLY, Outcome.GYRO_SATURATED):
            self._log.warn(outcome.value, f"Imu sample at stamp {stamp:.6f} s used for gyro "
                           f"propagation only ({outcome.value}: accelerometer out of range "
                           "or gyro saturated)")
            return
        if self.imu_output is not None:
            self.imu_output.restart()  # the covariance restarted too
        if outcome is Outcome.RESET:
            text = (f"IMU stamps jumped back (to {stamp:.6f} s): filter reset and "
                    "re-initialised from the accelerometer")
        elif outcome is Outcome.GAP:
            text = (f"gap in IMU stamps (> max_dt): filter re-initialised from the "
                    f"accelerometer at stamp {stamp:.6f} s")
        else:
            text = f"filter initialised from the accelerometer at stamp {stamp:.6f} s"
        self._log.info("reinit:" + outcome.value, text, 1.0)
