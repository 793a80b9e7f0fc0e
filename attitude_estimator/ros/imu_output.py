"""``imu/data``: the input ``sensor_msgs/Imu`` with the filter's orientation (publish_imu).

What imu_filter_madgwick publishes, so its users can switch: the input message byte for byte
(header, rates, accelerations and their covariances), with ``orientation`` set to the published
attitude and ``orientation_covariance`` to the filter's world-frame attitude error covariance
(rad², row-major) plus ``orientation_stddev``² on the diagonal; REP-145's "unknown" (``-1``
first) if it is not finite. Built by splicing the serialised input (:mod:`.codec`), no message
objects. The covariance is re-evaluated at most every :data:`COVARIANCE_REFRESH` s of stamps
and at once after a (re-)initialisation. Nothing is built while nobody subscribes: the
subscriber count is looked at every :data:`SUBSCRIBER_CHECK` s of stamps (it costs a µs), so a
new subscriber gets its first message at most that much later. Both outputs publish through
:func:`.compat.raw_publish`.
"""

from __future__ import annotations

import math
from typing import Any

from sensor_msgs.msg import Imu

from attitude_estimator.ros import codec, compat

COVARIANCE_REFRESH = 0.01
"""s of stamps between evaluations of the covariance: between corrections it grows by less
than σ_gyro² · 10 ms ≈ 3·10⁻⁷ rad², and evaluating it costs as much as the filter update."""
SUBSCRIBER_CHECK = 0.1
"""s of stamps between looks at the subscriber count."""
UNKNOWN_COVARIANCE = (-1.0,) + (0.0,) * 8
"""REP-145: ``orientation_covariance[0] = -1`` means the orientation is unknown."""


class ImuOutput:
    """The ``imu/data`` publisher of ``node`` (module docstring); ``estimator`` gives the
    covariance, ``stddev`` (rad) is ``orientation_stddev``."""

    def __init__(self, node: Any, qos: Any, estimator: Any, stddev: float) -> None:
        self._node = node
        self.publisher = node.create_publisher(Imu, "imu/data", qos)
        self._publish = compat.raw_publish(self.publisher)
        self._estimator = estimator
        self.stddev = stddev
        self._covariance = UNKNOWN_COVARIANCE
        self._covariance_stamp = -math.inf  # s, stamp of the last evaluation
        self._checked_stamp = -math.inf  # s, stamp of the last look at the subscriber count
        self._subscribed = False

    def restart(self) -> None:
        """Re-evaluate the covariance with the next message (after a (re-)initialisation)."""
        self._covariance_stamp = -math.inf

    def covariance(self) -> tuple[float, ...]:
        """``orientation_covariance`` now (module docstring)."""
        cov = self._estimator.covariance().reshape(9).tolist()
        if self.stddev:
            v = self.stddev * self.stddev
            cov[0] += v
            cov[4] += v
            cov[8] += v
        return tuple(cov) if all(map(math.isfinite, cov)) else UNKNOWN_COVARIANCE

    def publish(self, buf: bytes, header_end: int, stamp: float,
                xyzw: tuple[float, float, float, float], frame_override: str) -> None:
        """Publish the input ``buf`` (``header_end`` from :func:`.codec.decode_imu_fast`, 0 for
        a big-endian buffer) of stamp ``stamp`` (s) with orientation ``xyzw``; ``frame_override``
        replaces its frame_id unless empty."""
        checked = self._checked_stamp
        if not checked <= stamp < checked + SUBSCRIBER_CHECK:
            self._checked_stamp = stamp
            self._subscribed = self.publisher.get_subscription_count() > 0
        if not self._subscribed:
            return
        last = self._covariance_stamp
        if not last <= stamp < last + COVARIANCE_REFRESH:
            self._covariance = self.covariance()
            self._covariance_stamp = stamp
        if header_end and not frame_override:
            out = codec.with_orientation(buf, codec.data_offset(header_end), xyzw,
                                         self._covariance)
        elif header_end:
            sec, nanosec = codec.stamp_of(buf)
            out = codec.with_orientation_and_header(
                buf, codec.data_offset(header_end),
                codec.encode_header(sec, nanosec, frame_override), xyzw, self._covariance)
        else:
            msg = codec.decode_imu(buf)
            out = codec.encode_imu(msg._replace(
                frame_id=frame_override or msg.frame_id, orientation=xyzw,
                orientation_covariance=self._covariance))
        self._publish(out)

    def destroy(self) -> None:
        """Destroy the publisher."""
        self._node.destroy_publisher(self.publisher)
