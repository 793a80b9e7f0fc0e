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
    RESET = "reset"
    GAP = "gap"
    # rejected by the core
    NON_FINITE = "non_finite"
    ACCEL_ZERO = "accel_zero"
    ACCEL_RANGE = "accel_range"
    RATE_RANGE = "rate_range"
    STALE_STAMP = "stale_stamp"
    ZERO_STAMP = "zero_stamp"
    # rejected by the node before the core sees the sample
    NO_GYRO = "no_gyro"
    MALFORMED = "malformed"

    @property
    def accepted(self) -> bool:
        """True if a valid estimate exists after this sample (it reached the state)."""
        return self in ACCEPTED


ACCEPTED = frozenset({Outcome.USED, Outcome.INITIALISED, Outcome.RESET, Outcome.GAP})
NODE_ONLY = frozenset({Outcome.NO_GYRO, Outcome.MALFORMED})
"""Reasons only the ROS node can see: the core never returns (or counts) them."""
CORE_OUTCOMES: tuple[Outcome, ...] = tuple(o for o in Outcome if o not in NODE_ONLY)
"""What :meth:`AttitudeEstimator.update` can return (the keys of its ``counts``)."""
REJECTION_REASONS: tuple[str, ...] = tuple(o.value for o in Outcome if o not in ACCEPTED)
"""Counter keys of every reason a sample can be dropped for, in declaration order."""
