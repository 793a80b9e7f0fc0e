"""Rest detection: when the sensor is still, the mean gyro rate is its bias.

Run once per correction interval on the interval's :class:`MotionSums`. The interval means
``ω̄`` and ``ā`` are compared with a slow reference (first-order, time constant
:data:`REFERENCE_TAU`) of themselves; the squared deviation from the reference plus the
interval's own variance must stay below ``rest_rate_threshold²`` and ``rest_accel_threshold²``
(and the reference rate below ``gyro_bias_max`` per axis) for ``rest_min_time`` s. Then the
sensor is at rest, and an interval's ``ω̄`` is a direct measurement of the gyro bias, with
the noise of its measured spread (``s²/n``; a noise density over the interval made 10 s of
rest move the bias only ~0.014 °/s). It is fused once the sensor has stayed still for
``rest_min_time`` after that interval as well as before it, so neither the slow end of a
motion nor its slow start (below the thresholds, e.g. the first 0.2 s of a gentle yaw turn)
is taken for bias: before, the start of a 90° turn from rest left 0.05 °/s of bias and 0.3°
of heading error. The bias is then learnt ``rest_min_time`` late (from ``2 rest_min_time``
into a rest on), which a bias that drifts over minutes does not notice.

A jump of the interval means far beyond the thresholds (× :data:`SNAP`: a jolt, the start of
a turn) restarts the reference from the new means instead of letting it decay from the
transient, so a short disturbance does not delay the next rest by ``REFERENCE_TAU``-multiples.
"""

from __future__ import annotations

import math
import operator
from collections import deque
from typing import NamedTuple

from attitude_estimator.core.interval import MotionSums
from attitude_estimator.core.parameters import EstimatorParameters

REFERENCE_TAU = 0.25
"""s: time constant of the reference the interval means are compared with."""
SNAP = 10.0
"""× the rest thresholds: a larger jump of the interval mean restarts the reference."""


class RestReference(NamedTuple):
    """Slow reference of the interval means: rate (rad/s) and specific force (m/s²)."""

    gyro_x: float
    gyro_y: float
    gyro_z: float
    accel_x: float
    accel_y: float
    accel_z: float


class RestMeasurement(NamedTuple):
    """The bias measured at rest: an interval's mean rate (rad/s) and its variance per axis
    (rad²/s², the standard error² from the measured spread)."""

    gyro_x: float
    gyro_y: float
    gyro_z: float
    variance: float


def rate_statistics(m: MotionSums) -> tuple[float, float, float, float]:
    """Mean rate (rad/s, per axis) and the variance about it (rad²/s², summed over the axes)
    of the samples summed in ``m``."""
    inv = 1.0 / m.samples
    mx, my, mz = m.gyro_x * inv, m.gyro_y * inv, m.gyro_z * inv
    return mx, my, mz, max(m.gyro_square * inv - (mx * mx + my * my + mz * mz), 0.0)


class RestDetector:
    """Detects rest from interval statistics (see module docstring)."""

    def __init__(self, params: EstimatorParameters) -> None:
        self.params = params
        self.restart()

    def restart(self) -> None:
        """Forget the reference and the time at rest (after (re)initialisation)."""
        self.at_rest = False
        self.time_at_rest = 0.0
        self.reference: RestReference | None = None
        self._pending: deque[tuple[float, MotionSums]] = deque()  # (time at rest, interval)

    def update(self, span: float, motion: MotionSums) -> RestMeasurement | None:
        """Feed one interval of ``span`` s; the bias measurement of the earlier rest intervals
        that now have ``rest_min_time`` of stillness after them (pooled), if any."""
        p = self.params
        inv = 1.0 / motion.samples
        mgx, mgy, mgz, var_g = rate_statistics(motion)
        max_, may, maz = motion.accel_x * inv, motion.accel_y * inv, motion.accel_z * inv
        var_a = max(motion.accel_square * inv - (max_ * max_ + may * may + maz * maz), 0.0)
        ref = self.reference
        snap_g = (SNAP * p.rest_rate_threshold) ** 2
        snap_a = (SNAP * p.rest_accel_threshold) ** 2
        if ref is None:
            dg = da = math.inf
        else:  # the deviation from the reference so far, before this interval moves it (at
            # low sample rates one interval is one sample, and updating first would hide a step)
            dg = ((mgx - ref.gyro_x) ** 2 + (mgy - ref.gyro_y) ** 2 + (mgz - ref.gyro_z) ** 2
                  + var_g)
            da = ((max_ - ref.accel_x) ** 2 + (may - ref.accel_y) ** 2
                  + (maz - ref.accel_z) ** 2 + var_a)
        if ref is None or dg > snap_g or da > snap_a:  # first interval, or a jolt: afresh
            ref = RestReference(mgx, mgy, mgz, max_, may, maz)
        else:  # first-order step towards this interval's means
            k = min(1.0, span / REFERENCE_TAU)
            ref = RestReference(ref.gyro_x + k * (mgx - ref.gyro_x),
                                ref.gyro_y + k * (mgy - ref.gyro_y),
                                ref.gyro_z + k * (mgz - ref.gyro_z),
                                ref.accel_x + k * (max_ - ref.accel_x),
                                ref.accel_y + k * (may - ref.accel_y),
                                ref.accel_z + k * (maz - ref.accel_z))
        self.reference = ref
        bmax = p.gyro_bias_max
        still = (dg < p.rest_rate_threshold ** 2 and da < p.rest_accel_threshold ** 2
                 and abs(ref.gyro_x) < bmax and abs(ref.gyro_y) < bmax
                 and abs(ref.gyro_z) < bmax)
        self.time_at_rest = self.time_at_rest + span if still else 0.0
        self.at_rest = self.time_at_rest >= p.rest_min_time
        # The measurement is an interval's mean rate with the standard error of its measured
        # spread; it is fused only once the sensor has stayed still for rest_min_time after it
        # too, so the slow onset of a motion (still below the thresholds) is never taken for
        # bias, as the slow end of one is not (at_rest needs rest_min_time before it).
        pending = self._pending
        if not self.at_rest:
            pending.clear()
            return None
        pending.append((self.time_at_rest, motion))
        due = None
        horizon = self.time_at_rest - max(p.rest_min_time, span)
        while pending and pending[0][0] <= horizon + 1e-9:  # (rounding of the sums)
            _, m = pending.popleft()  # (more than one are due when the spans vary: pooled)
            due = m if due is None else MotionSums(*map(operator.add, due, m))
        if due is None:
            return None
        mgx, mgy, mgz, var_g = rate_statistics(due)
        return RestMeasurement(mgx, mgy, mgz, var_g / (3.0 * due.samples))
