"""What happened to one input sample: the one list of outcomes and rejection reasons.

The estimator core returns an :class:`Outcome` from every ``update``; the ROS node adds the two
reasons only it can see (``NO_GYRO``: the message says it has no angular velocity;
``MALFORMED``: the bytes do not decode). Counters, warnings and ``/diagnostics`` all use these
values as their keys, so a new reason is one line here.
"""

from __future__ import annotations

import enum


class Outcome(str, enum.Enum):
    """The fate of one sample; ``value`` is the counter / diagnostics key."""

    # accepted: a valid estimate exists after this sample
    USED = "used"
    INITIALISED = "initialised"
    RESET = "reset"  # the stream jumped back (bag loop, simulator restart): state reset
    GAP = "gap"  # the stream jumped ahead past the gap: tilt re-aligned, bias and heading kept
    GYRO_ONLY = "gyro_only"  # accelerometer zero or over range (impact): gyro propagation only
    GYRO_SATURATED = "gyro_saturated"  # rate over max_rate: propagated at max_rate
    # rejected by the core
    NON_FINITE = "non_finite"
    ACCEL_ZERO = "accel_zero"  # (before initialisation: nothing to propagate)
    ACCEL_RANGE = "accel_range"  # (before initialisation)
    RATE_RANGE = "rate_range"  # implausible rate (far beyond any sensor range): garbage
    STALE_STAMP = "stale_stamp"
    ZERO_STAMP = "zero_stamp"
    INVALID_STAMP = "invalid_stamp"  # negative time, or nanosec ≥ 10⁹ (node)
    HELD = "held"  # out-of-sequence stamp: the next sample decides (outlier, or a real jump)
    # rejected by the node before the core sees the sample
    NO_GYRO = "no_gyro"
    MALFORMED = "malformed"
    OTHER_SOURCE = "other_source"  # another IMU than the locked one on the topic

    @property
    def accepted(self) -> bool:
        """True if a valid estimate exists after this sample (it reached the state)."""
        return self in ACCEPTED


ACCEPTED = frozenset({Outcome.USED, Outcome.INITIALISED, Outcome.RESET, Outcome.GAP,
                      Outcome.GYRO_ONLY, Outcome.GYRO_SATURATED})
NODE_ONLY = frozenset({Outcome.NO_GYRO, Outcome.MALFORMED, Outcome.OTHER_SOURCE})
"""Reasons only the ROS node can see: the core never returns (or counts) them."""
CORE_OUTCOMES: tuple[Outcome, ...] = tuple(o for o in Outcome if o not in NODE_ONLY)
"""What :meth:`AttitudeEstimator.update` can return (the keys of its ``counts``)."""
REJECTION_REASONS: tuple[str, ...] = tuple(o.value for o in Outcome if o not in ACCEPTED)
"""Counter keys of every reason a sample can be dropped for, in declaration order."""


class MagOutcome(str, enum.Enum):
    """The fate of one magnetometer sample (``update_magnetometer``).

    ``value`` is the counter / diagnostics key. It carries a ``mag_`` prefix so that one flat
    dictionary can hold the IMU's :class:`Outcome` counts and these (``non_finite`` and
    ``mag_non_finite`` are different samples).
    """

    # matched to the state by stamp and seen by the disturbance detector
    USED = "mag_used"  # trusted: part of the next heading measurement
    LEARNING = "mag_learning"  # no reference field learnt yet (waiting for a steady field)
    DISTURBED = "mag_disturbed"  # norm or dip off the learnt reference: not fused
    # not matched (the core)
    DISABLED = "mag_disabled"  # use_mag or use_ekf is false
    NO_ESTIMATE = "mag_no_estimate"  # no IMU sample yet: nothing to match against
    NON_FINITE = "mag_non_finite"
    ZERO_STAMP = "mag_zero_stamp"
    INVALID_STAMP = "mag_invalid_stamp"  # negative time, or nanosec ≥ 10⁹ (node)
    ZERO = "mag_zero"  # all-zero reading: drivers (and VQF) use [0 0 0] for "no sample"
    RANGE = "mag_range"  # calibrated norm outside [mag_min_field, mag_max_field] (unit error?)
    STALE = "mag_stale"  # older than the state by more than the matching window
    AHEAD = "mag_ahead"  # newer than the state by more than the matching window
    # rejected by the node before the core sees the sample
    MALFORMED = "mag_malformed"
    # not yet decided: waiting for the IMU stream to pass its stamp (mag_hold)
    QUEUED = "mag_queued"


MAG_MATCHED = frozenset({MagOutcome.USED, MagOutcome.LEARNING, MagOutcome.DISTURBED})
"""Outcomes of samples that were matched to the state (the detector saw them)."""
MAG_NODE_ONLY = frozenset({MagOutcome.MALFORMED})
"""Magnetometer reasons only the ROS node can see."""
MAG_CORE_OUTCOMES: tuple[MagOutcome, ...] = tuple(
    o for o in MagOutcome if o not in MAG_NODE_ONLY and o is not MagOutcome.QUEUED)
"""The final outcomes the core counts, the keys of its ``mag_counts`` (``QUEUED``, what
``update_magnetometer`` returns for a sample that waits, is no outcome)."""
MAG_REJECTION_REASONS: tuple[str, ...] = tuple(
    o.value for o in MagOutcome
    if o not in (MagOutcome.USED, MagOutcome.LEARNING, MagOutcome.DISABLED, MagOutcome.QUEUED))
"""Counter keys of every reason a magnetometer sample was not fused while the magnetometer is
on (``mag_learning`` and ``mag_disabled`` are states, not faults), in declaration order."""
