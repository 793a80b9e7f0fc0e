"""Gross-error recovery: notice when the estimated vertical is plainly wrong.

Once per correction interval, on the interval's :class:`MotionSums`: the interval is
*quasi-static* when its mean rate is below ``rest_rate_threshold`` plus the largest bias the
filter may hold (the bias itself may be what went wrong), and both ``||ā| − g|`` and the
specific-force spread are below ``rest_accel_threshold``. Then ``ā`` is gravity, and a
disagreement between ``R(q) ā`` and world up larger than ``realign_angle`` means the estimate
is wrong (started upside down and turned over, or garbage in), where the linearised EKF pulls
back slowly or, at 180°, not at all. If it persists for ``realign_time`` (one interval during
``init_time``, when nothing has been learnt yet) the estimator re-aligns its tilt from the
accelerometer. Flight does not get there: a sustained horizontal acceleration large enough to
tilt ``ā`` by ``realign_angle`` makes ``|ā|`` exceed ``g`` by far more than the threshold.
"""

from __future__ import annotations

import math

from attitude_estimator.core.interval import MotionSums
from attitude_estimator.core.parameters import EstimatorParameters


class GrossErrorMonitor:
    """Quasi-static check and divergence timer (see module docstring)."""

    def __init__(self, params: EstimatorParameters) -> None:
        self.configure(params)
        self.restart()

    def configure(self, params: EstimatorParameters) -> None:
        """Derived thresholds from validated parameters."""
        self.params = params
        self._cos_realign = math.cos(params.realign_angle)
        rate_limit = params.rest_rate_threshold + math.sqrt(3.0) * params.gyro_bias_max
        self._rate_limit2 = rate_limit * rate_limit

    def restart(self) -> None:
        """Nothing observed yet (after (re)initialisation)."""
        self.quasi_static = False
        self.diverged_for = 0.0

    def diverged(self, motion: MotionSums, q: tuple[float, float, float, float],
                 span: float, initialising: bool) -> bool:
        """Judge the finished interval (``span`` s) against the orientation ``q`` (sensor →
        ENU); True when the tilt must be re-aligned. Sets :attr:`quasi_static`."""
        p = self.params
        inv = 1.0 / motion.samples
        gx, gy, gz = motion.gyro_x * inv, motion.gyro_y * inv, motion.gyro_z * inv
        ax, ay, az = motion.accel_x * inv, motion.accel_y * inv, motion.accel_z * inv
        a2 = ax * ax + ay * ay + az * az
        anorm = math.sqrt(a2)
        spread = motion.accel_square * inv - a2
        self.quasi_static = not (gx * gx + gy * gy + gz * gz > self._rate_limit2
                                 or abs(anorm - p.gravity) > p.rest_accel_threshold
                                 or spread > p.rest_accel_threshold ** 2)
        if not self.quasi_static:
            self.diverged_for = 0.0
            return False
        # world z of R(q) ā (third row of the rotation matrix)
        qw, qx, qy, qz = q
        up = (2.0 * (qx * qz - qw * qy) * ax + 2.0 * (qy * qz + qw * qx) * ay
              + (1.0 - 2.0 * (qx * qx + qy * qy)) * az)
        if up >= self._cos_realign * anorm:
            self.diverged_for = 0.0
            return False
        self.diverged_for += span
        return self.diverged_for >= p.realign_time or initialising
