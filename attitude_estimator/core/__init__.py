"""The estimator core: numpy + filterpy only, no ROS, no file formats.

:mod:`.estimator` is the algorithm: :meth:`AttitudeEstimator.update` judges a sample and its
stamp, then steps it through parts that own their state, in this order: :mod:`.stamps` (stamp
sequencing), :mod:`.propagation` (the step's rate, its integration by eq 1.10, the output
predicted by the gyro latency), :mod:`.gravity` (the world-frame gravity low-pass and its shock
episodes), :mod:`.ekf` (the error-state Kalman filter, with :mod:`.rest` detection),
:mod:`.realign` (gross-error recovery) and :mod:`.heading` with :mod:`.magnetometer` (the 9D
heading). Around them: :mod:`.quaternion` (the paper's algebra, numpy), :mod:`.scalar` (its
hot-path float copies), :mod:`.parameters` (every parameter with unit, range and default),
:mod:`.frames` (the world-frame table), :mod:`.outcome` (what happened to a sample),
:mod:`.interval` (what is summed over one correction interval) and :mod:`.batch` (whole
recordings through the same code).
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
