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

from attitude_estimator.core.estimator import AttitudeEstimator
from attitude_estimator.core.outcome import Outcome
from attitude_estimator.core.parameters import EstimatorParameters
from attitude_estimator.data.ros_convention import quaternion_to_ros, stamp_to_seconds
from attitude_estimator.ros import compat
from attitude_estimator.ros.codec import (
    CodecError,
    decode_imu_fast,
    decode_imu_sample,
    encode_quaternion_stamped,
    quaternion_stamped_from_header,
)
from attitude_estimator.ros.diagnostics import (
    DiagnosticsPeriod,
    DiagnosticsSnapshot,
    diagnostics_array,
    estimator_fields,
    merged_counts,
)
from attitude_estimator.ros.imu_output import ImuOutput
from attitude_estimator.ros.mag_input import MagInput
from attitude_estimator.ros.node_parameters import (
    declare_parameters,
    estimator_field_names,
    refusal,
    split_changes,
    unused_parameters,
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
        """Parameters, estimator, inputs, outputs, diagnostics, then the parameter callbacks."""
        overrides = compat.parameter_overrides(self)  # start-up values: params files and -p
        declare_parameters(self, overrides)  # a wrong start-up value: ValueError, one line
        self._configure()
        self._create_inputs()
        self._create_outputs()
        self._start_diagnostics()
        self.add_on_set_parameters_callback(self._validate_parameters)  # validates only
        self.add_post_set_parameters_callback(self._apply_parameters)  # then applies
        for line in unused_parameters(overrides, filter(self.has_parameter, overrides)):
            self.get_logger().warn(line)
        p = self.estimator.params
        self.get_logger().info(
            f"estimating attitude from {self.subscription.topic_name} "
            f"({self._value('qos_reliability')}, depth {self._value('qos_depth')}) to "
            f"{self.attitude_publisher.topic_name}"
            f"{' and ' + self.imu_output.publisher.topic_name if self.imu_output else ''}, "
            f"EKF {'on' if p.use_ekf else 'off'}, world {p.world_frame.upper()}")

    def _configure(self) -> None:
        """The estimator and the node's settings from the declared parameters; no message yet."""
        self._estimator_fields = frozenset(estimator_field_names())
        self.estimator = AttitudeEstimator(
            EstimatorParameters(**{n: self._value(n) for n in self._estimator_fields}))
        self._frame_override: str = self._value("frame_id")
        self._decimation: int = self._value("publish_decimation")
        self._since_publish = self._decimation - 1  # publish the very first estimate
        self._stale_timeout: float = self._value("stale_input_timeout")  # s
        self._threshold: int = self._value("degradation_threshold")
        self._lock = SourceLock(self._value("expected_frame_id"), self._value("source_timeout"))
        # per-message state
        self._node_counts = dict.fromkeys(_NODE_COUNTS, 0)
        self._last_arrival: float | None = None  # s, time.monotonic() of the last message
        self._last_key = b""  # frame of the last decodable message (diagnostics)
        self._last_rejection = ""
        self._log = ThrottledLog(self.get_logger(), WARN_INTERVAL)

    def _create_inputs(self) -> None:
        """The raw subscriptions (decoded by the codec, no rclpy message objects), sensor-data
        QoS with ``qos_depth`` and ``qos_reliability``."""
        qos = QoSProfile(
            history=qos_profile_sensor_data.history, depth=self._value("qos_depth"),
            reliability=(ReliabilityPolicy.RELIABLE if self._value("qos_reliability") ==
                         "reliable" else ReliabilityPolicy.BEST_EFFORT),
            durability=qos_profile_sensor_data.durability)
        self._raw_handlers: dict[Subscription, Callable[[bytes], None]] = {}
        # the magnetometer first (an executor and FastLoop serve ready subscriptions in this
        # order); either order gives the offline result: the estimator holds each sample
        # until the IMU stream passes its stamp by mag_hold (core/heading.py)
        self.mag_input = MagInput(self.estimator, self._log.warn)
        self.mag_subscription = self._create_raw_subscription(
            MagneticField, "imu/mag", self.mag_input.process, qos)
        self.subscription = self._create_raw_subscription(
            Imu, "imu/data_raw", self.process_imu_bytes, qos)

    def _create_outputs(self) -> None:
        """``attitude``, ``imu/data`` (``publish_imu``) and TF (``publish_tf``)."""
        self._output_qos = QoSProfile(depth=self._value("attitude_qos_depth"),
                                      reliability=ReliabilityPolicy.RELIABLE)
        self.attitude_publisher = self.create_publisher(
            QuaternionStamped, "attitude", self._output_qos)
        self.imu_output: ImuOutput | None = None
        self._set_publish_imu(self._value("publish_imu"))
        self._tf = make_tf_publisher(self, self._value("publish_tf"), self._value("fixed_frame"),
                                     self.get_logger().warn)

    def _start_diagnostics(self) -> None:
        """``/diagnostics`` on the steady clock: with use_sim_time the ROS clock stands still
        until /clock arrives."""
        self._diagnostics_publisher = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._period = DiagnosticsPeriod(self._value("degradation_window"), time.monotonic())
        self.create_timer(self._value("diagnostics_period"), self.publish_diagnostics,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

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
        """Handle one serialised ``sensor_msgs/Imu``: decode, filter, publish (the hot path).

        A little-endian message of the locked source that the core simply uses runs through
        this method alone (plus the publishing); every rarer case is a named step.
        """
        self._node_counts["received"] += 1
        now = self._last_arrival = time.monotonic()
        try:
            sec, nanosec, gx, gy, gz, gyro_cov0, ax, ay, az, header_end = decode_imu_fast(buf)
            key = buf[16:header_end]
        except CodecError:  # big endian or malformed: the general decoder decides
            sample = self._decode_general(buf)
            if sample is None:
                return
            sec, nanosec, gx, gy, gz, gyro_cov0, ax, ay, az, header_end, key = sample
        lock = self._lock
        new_source = key != lock.key
        if not new_source:
            lock.last_seen = now
        elif not self._admit_source(key, now):
            return
        if gyro_cov0 == -1.0 or nanosec >= 1_000_000_000 or sec < 0:
            self._reject_unusable(sec, nanosec, gyro_cov0)
            return
        stamp = stamp_to_seconds(sec, nanosec)
        outcome = self.estimator.update(stamp, gx, gy, gz, ax, ay, az)
        if outcome is not _USED and not self._accepted(outcome, stamp):
            return
        if new_source:
            lock.take(key, now)
        self._since_publish += 1
        if self._since_publish >= self._decimation:
            self._since_publish = 0
            self._publish_estimate(buf, header_end, sec, nanosec, key, stamp)

    def _decode_general(self, buf: bytes) -> tuple | None:
        """The fields :meth:`process_imu_bytes` needs of a message the fast decoder refused, by
        the general decoder (``header_end`` 0: its header bytes are not reused); None, the
        message rejected, if it is malformed."""
        try:
            s = decode_imu_sample(buf)
        except CodecError as error:
            self._reject(_MALFORMED, f"undecodable Imu message dropped: {error}")
            return None
        return (*s[:2], *s[3:10], 0, frame_key(s.frame_id))

    def _admit_source(self, key: bytes, now: float) -> bool:
        """Whether a message of frame ``key``, not the locked source's, goes on (the lock
        decides: :mod:`.source_lock`); a switch of source resets the estimator first."""
        self._last_key = key
        verdict = self._lock.other(key, now)
        if verdict == REJECT:
            self._reject(OTHER_SOURCE, f"Imu of frame_id '{frame_name(key)}' dropped: "
                         f"using only '{self._lock.frame_id}' (another IMU on "
                         f"{self.subscription.topic_name}?)")
            return False
        if verdict == SWITCH:  # the locked IMU timed out and key takes over
            self.estimator.reset()
            self.get_logger().warn(
                f"IMU source switched to frame_id '{frame_name(key)}': the locked one was "
                f"silent for more than source_timeout ({self._lock.timeout:g} s); filter reset")
        return True

    def _reject_unusable(self, sec: int, nanosec: int, gyro_cov0: float) -> None:
        """Reject a message without gyro, or else one whose stamp is no valid ROS time."""
        if gyro_cov0 == -1.0:
            self._reject(_NO_GYRO, "Imu without angular velocity (covariance[0] == -1) "
                         "dropped: this estimator needs a gyro")
        else:
            self._reject(_INVALID_STAMP, f"Imu with stamp sec={sec} nanosec={nanosec} dropped: "
                         "not a valid ROS time (negative, or nanosec ≥ 10⁹)")

    def _accepted(self, outcome: Outcome, stamp: float) -> bool:
        """Whether a sample the core did not simply use has an estimate to publish: a rejected
        one is warned about (a held one is not: the next sample decides), an accepted one
        logged (:meth:`_log_outcome`)."""
        if not outcome.accepted:
            if outcome is not _HELD:
                self._reject(outcome.value, f"Imu sample rejected ({outcome.value}) at "
                             f"stamp {stamp:.6f} s", counted=True)
            return False
        self._log_outcome(outcome, stamp)
        return True

    def _publish_estimate(self, buf: bytes, header_end: int, sec: int, nanosec: int,
                          key: bytes, stamp: float) -> None:
        """Publish the estimate after the input ``buf`` (its stamp, its frame ``key`` unless
        ``frame_id`` overrides it) on ``attitude``, ``imu/data`` and TF; an estimate that is
        not a finite unit quaternion is counted (``invalid_output``) instead."""
        x, y, z, w = quaternion_to_ros(self.estimator.quaternion)
        if not abs(w * w + x * x + y * y + z * z - 1.0) <= UNIT_TOLERANCE:  # NaN fails too
            self._node_counts["invalid_output"] += 1
            self._log.warn("invalid_output", f"estimate (x, y, z, w) = {(x, y, z, w)} is "
                           "not a finite unit quaternion: not published")
            return
        override = self._frame_override
        if header_end and not override:  # copy the input's header bytes
            out = quaternion_stamped_from_header(buf, header_end, x, y, z, w)
        else:
            out = encode_quaternion_stamped(sec, nanosec, override or frame_name(key),
                                            x, y, z, w)
        self._publish_attitude(out)
        self._node_counts["published"] += 1
        if self.imu_output is not None:
            self.imu_output.publish(buf, header_end, stamp, (x, y, z, w), override)
        if self._tf is not None:
            self._tf.publish(sec, nanosec, override or frame_name(key), (x, y, z, w))

    @property
    def attitude_publisher(self) -> Any:
        """The ``attitude`` publisher; assigning one (a test's recorder) also routes the hot
        path's publishing through it (:func:`.compat.raw_publish`)."""
        return self._attitude_publisher

    @attitude_publisher.setter
    def attitude_publisher(self, publisher: Any) -> None:
        self._attitude_publisher = publisher
        self._publish_attitude = compat.raw_publish(publisher)

    def _set_publish_imu(self, on: bool) -> None:
        """Create or destroy the ``imu/data`` output (:mod:`.imu_output`)."""
        if on and self.imu_output is None:
            self.imu_output = ImuOutput(self, self._output_qos, self.estimator,
                                        self._value("orientation_stddev"))
        elif not on and self.imu_output is not None:
            output, self.imu_output = self.imu_output, None
            output.destroy()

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
        period = self._period.advance(now, counts)
        lock = self._lock
        return DiagnosticsSnapshot(
            frame_id=self._frame_override or lock.frame_id or frame_name(self._last_key),
            counts=counts, **period, **estimator_fields(self.estimator),
            seconds_since_input=None if self._last_arrival is None else now - self._last_arrival,
            stale_input_timeout=self._stale_timeout, use_ekf=bool(self._value("use_ekf")),
            topic=self.subscription.topic_name, threshold=self._threshold,
            other_frames=lock.rejected_since(now - self._period.window.window),
            expected_frame_id=self._value("expected_frame_id"),
            publishers=self.subscription.get_publisher_count(),
            last_rejection=self._last_rejection, mag_topic=self.mag_subscription.topic_name,
        )

    @property
    def counts(self) -> dict[str, int]:
        """Outcome counts of the estimator plus the node's own (received, published, ...)."""
        return merged_counts(self.estimator, self._node_counts, self.mag_input.counts,
                             source_switches=self._lock.switches)

    # ------------------------------------------------------------------ parameters
    @property
    def estimator_parameters(self) -> EstimatorParameters:
        """The estimator's current (validated) parameters."""
        return self.estimator.params

    def _value(self, name: str) -> Any:
        return self.get_parameter(name).value

    def _validate_parameters(self, parameters: Sequence[Parameter]) -> SetParametersResult:
        """On-set callback: accept or refuse a change as a whole (:func:`.refusal`); changes
        nothing (:meth:`_apply_parameters` does, once rclpy has set the values)."""
        reason = refusal(parameters, self.estimator_parameters)
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: Sequence[Parameter]) -> None:
        """Post-set callback: apply an accepted change, the estimator fields first (a new
        :class:`EstimatorParameters` for the running estimator, which keeps its state)."""
        core, node = split_changes(parameters)
        if core:
            old = self.estimator_parameters
            new = old.replace(**core)
            changed = sorted(f for f in core if getattr(old, f) != getattr(new, f))
            self.estimator.set_parameters(new)
            self.get_logger().info(
                f"estimator parameters changed ({', '.join(changed) or 'none'}); state kept")
        for name, value in node.items():
            self._apply_node_parameter(name, value)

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
            self._period.window.window = value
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
