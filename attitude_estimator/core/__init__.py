"""The estimator core: numpy + filterpy only, no ROS, no file formats.

One module per concept: :mod:`.quaternion` (the paper's algebra, numpy), :mod:`.scalar` (its
hot-path float copies), :mod:`.parameters` (every parameter with unit, range and default),
:mod:`.frames` (the world-frame table), :mod:`.outcome` (what happened to a sample),
:mod:`.interval` (named per-interval sums and low-pass state), :mod:`.estimator` (the per-sample
hot path), :mod:`.ekf` (the error-state Kalman filter), :mod:`.rest` (rest detection),
:mod:`.shock` (shock episodes), :mod:`.realign` (gross-error recovery), :mod:`.stamps`
(stamp sequencing), :mod:`.heading` and :mod:`.magnetometer` (the 9D heading) and
:mod:`.batch` (whole recordings through the same code).
"""

from attitude_estimator.core.batch import BatchResult, estimate_batch
from attitude_estimator.core.estimator import AttitudeEstimator, Snapshot
from attitude_estimator.core.frames import WORLD_FRAMES, WorldFrame, world_frame
from attitude_estimator.core.magnetometer import MagnetometerStatus
from attitude_estimator.core.outcome import REJECTION_REASONS, MagOutcome, Outcome
from attitude_estimator.core.parameters import EstimatorParameters

__all__ = [
    "REJECTION_REASONS", "WORLD_FRAMES", "AttitudeEstimator", "BatchResult",
    "EstimatorParameters", "MagOutcome", "MagnetometerStatus", "Outcome", "Snapshot",
    "WorldFrame", "estimate_batch", "world_frame",
]
