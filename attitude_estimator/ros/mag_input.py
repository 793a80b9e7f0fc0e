"""``imu/mag``: magnetometer samples (``sensor_msgs/MagneticField``) for the 9D heading.

imu_filter_madgwick's topic and parameters (``use_mag``, ``mag_bias_x/y/z``, ``declination``):
the field (T) must be in the IMU's own frame (as MAVROS' ``/mavros/imu/mag`` and most drivers
publish it; there is no TF lookup). Each sample is decoded from raw CDR and handed to
:meth:`~.estimator.AttitudeEstimator.update_magnetometer`, which matches it to the state by
stamp and judges it (:class:`~.outcome.MagOutcome`); the node itself rejects what does not
decode (``mag_malformed``) and stamps that are no valid ROS time (``mag_invalid_stamp``).
Samples are never waited for: without any the estimator is the 6D one, bit for bit. The
subscription exists whatever ``use_mag`` says, so it can be switched at runtime.

Live equals offline bit for bit: the estimator itself holds each sample until the IMU stream
passes its stamp by ``mag_hold`` (:mod:`~attitude_estimator.core.heading`), so it does not
matter which of the two subscriptions the executor serves first, nor whether the sample
arrives a little before or after the IMU message stamped like it.
"""

from __future__ import annotations

from typing import Any

from attitude_estimator.core.outcome import MagOutcome
from attitude_estimator.data.ros_convention import stamp_to_seconds
from attitude_estimator.ros.codec import CodecError, decode_magnetic_field

_MALFORMED, _INVALID_STAMP = MagOutcome.MALFORMED.value, MagOutcome.INVALID_STAMP.value


class MagInput:
    """The magnetometer input of a node (module docstring); ``reject(reason, text)`` counts
    nothing itself, it logs (rate-limited)."""

    def __init__(self, estimator: Any, reject: Any) -> None:
        self._estimator = estimator
        self._reject = reject
        self.counts = {_MALFORMED: 0, _INVALID_STAMP: 0, "mag_received": 0}

    def process(self, buf: bytes) -> None:
        """Handle one serialised ``sensor_msgs/MagneticField``."""
        self.counts["mag_received"] += 1
        try:
            sec, nanosec, _, x, y, z = decode_magnetic_field(buf)
        except CodecError as error:
            self.counts[_MALFORMED] += 1
            self._reject(_MALFORMED, f"undecodable MagneticField dropped: {error}")
            return
        if nanosec >= 1_000_000_000 or sec < 0:
            self.counts[_INVALID_STAMP] += 1
            self._reject(_INVALID_STAMP, f"MagneticField with stamp sec={sec} "
                         f"nanosec={nanosec} dropped: not a valid ROS time")
            return
        self._estimator.update_magnetometer(stamp_to_seconds(sec, nanosec), x, y, z)
