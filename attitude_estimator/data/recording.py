"""A recording of IMU samples with optional reference attitude: what every tool exchanges.

ROS-free. Loaders (:mod:`.datasets` for BROAD ``.hdf5``, :mod:`.bagio` for rosbag2) return a
:class:`Recording`; the estimator's batch function and :mod:`.evaluate` consume one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Recording:
    """IMU samples in input order, all arrays of the same length ``N``.

    Attributes:
        name: short trial name (file stem), used as key in reports.
        stamps: (N,) sample times, s (float64; from ``ros_convention.stamp_to_seconds``
            for bags).
        gyro: (N, 3) angular rate, rad/s, sensor frame.
        accel: (N, 3) specific force, m/s², sensor frame (+g on the up axis at rest).
        reference: (N, 4) reference orientation, unit quaternion (w, x, y, z), sensor → ENU
            world; NaN rows where there is none. ``None`` if the recording has no reference.
        movement: (N,) bool, samples that count for errors (BROAD's motion phases); ``None``
            means every sample counts.
        kind: ``"broad"`` (optical ground truth) or ``"px4"`` (PX4 EKF2 estimate: a reference,
            not truth) or ``"imu"`` (no reference).
        source: where it was read from (path as text).
        frame_id: the IMU frame (``imu_link`` for converted bags).
        rate_hz: nominal sampling rate, Hz (0 if unknown).
    """

    name: str
    stamps: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    reference: np.ndarray | None = None
    movement: np.ndarray | None = None
    kind: str = "imu"
    source: str = ""
    frame_id: str = "imu_link"
    rate_hz: float = 0.0
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.stamps)
        if self.gyro.shape != (n, 3) or self.accel.shape != (n, 3):
            raise ValueError(
                f"{self.name}: gyro/accel must be ({n}, 3), "
                f"got {self.gyro.shape}/{self.accel.shape}"
            )
        if self.reference is not None and self.reference.shape != (n, 4):
            raise ValueError(f"{self.name}: reference must be ({n}, 4), got {self.reference.shape}")
        if self.movement is not None and self.movement.shape != (n,):
            raise ValueError(f"{self.name}: movement must be ({n},), got {self.movement.shape}")

    def __len__(self) -> int:
        return len(self.stamps)
