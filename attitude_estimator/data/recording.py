"""A recording of IMU samples with optional reference attitude: what every tool exchanges.

ROS-free. The loaders of :mod:`.loaders` (one module per file format: :mod:`.broad`,
:mod:`.bags`, :mod:`.px4`) return a :class:`Recording`; the estimator's batch function,
:mod:`attitude_estimator.evaluation` and the bag writer :mod:`.convert` consume one. Every
loading failure is a :class:`LoadError`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


class LoadError(Exception):
    """A recording cannot be loaded; ``str(error)`` is a one-line message naming the file."""


@dataclass
class Recording:
    """IMU samples in input order; every per-sample array has the same length ``N``.

    Attributes:
        name: short trial name (file stem), used as key in reports.
        stamps: (N,) sample times, s (float64; from ``ros_convention.stamp_to_seconds``
            wherever the source has integer stamps, so offline and live ``Δt`` agree).
        gyro: (N, 3) angular rate, rad/s, sensor frame.
        accel: (N, 3) specific force, m/s², sensor frame (+g on the up axis at rest).
        reference: (N, 4) reference orientation at the IMU stamps, unit quaternion
            (w, x, y, z), sensor → ENU world; NaN rows where there is none. ``None`` if the
            recording has no reference.
        movement: (N,) bool, samples that count for errors (BROAD's motion phases); ``None``
            means every sample counts.
        kind: what the reference is: ``"broad"`` (optical ground truth), ``"px4"`` (PX4 EKF2
            estimate: a reference, not truth) or ``"imu"`` (no reference).
        source: where it was read from (path as text).
        frame_id: the IMU frame (``imu_link`` for converted bags).
        rate_hz: nominal sampling rate, Hz (0 if unknown).
        stamps_ns: (N,) int64 integer-nanosecond stamps, the same instants as ``stamps``
            (``stamps[k] = stamp_to_seconds(*nanoseconds_to_stamp(stamps_ns[k]))``) when the
            source has them (bags, PX4 logs); ``None`` when it has float times only (BROAD).
        reference_stamps_ns: (M,) int64 stamps of the reference at its own rate, ns, or
            ``None`` (then the reference exists only at the IMU stamps, as ``reference``).
        reference_samples: (M, 4) the reference at ``reference_stamps_ns`` as the source
            holds it (w, x, y, z, sensor → ENU), or ``None`` together with
            ``reference_stamps_ns``.
        gyro_variance: (3,) per-axis gyro noise variance, (rad/s)², or ``None`` if unknown.
        accel_variance: (3,) per-axis accelerometer noise variance, (m/s²)², or ``None``.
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
    stamps_ns: np.ndarray | None = None
    reference_stamps_ns: np.ndarray | None = None
    reference_samples: np.ndarray | None = None
    gyro_variance: np.ndarray | None = None
    accel_variance: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.stamps)
        shapes = {
            "gyro": (self.gyro, (n, 3)),
            "accel": (self.accel, (n, 3)),
            "reference": (self.reference, (n, 4)),
            "movement": (self.movement, (n,)),
            "stamps_ns": (self.stamps_ns, (n,)),
            "gyro_variance": (self.gyro_variance, (3,)),
            "accel_variance": (self.accel_variance, (3,)),
        }
        if (self.reference_stamps_ns is None) != (self.reference_samples is None):
            raise ValueError(
                f"{self.name}: reference_stamps_ns and reference_samples go together")
        if self.reference_stamps_ns is not None:
            m = len(self.reference_stamps_ns)
            shapes["reference_stamps_ns"] = (self.reference_stamps_ns, (m,))
            shapes["reference_samples"] = (self.reference_samples, (m, 4))
        for field, (value, shape) in shapes.items():
            if value is not None and np.shape(value) != shape:
                raise ValueError(f"{self.name}: {field} must be {shape}, got {np.shape(value)}")

    def __len__(self) -> int:
        return len(self.stamps)

    def between(self, start_ns: int, stop_ns: int) -> Recording:
        """The samples (and reference samples) stamped in ``[start_ns, stop_ns)``, ns.

        Raises:
            ValueError: the recording has no integer stamps (``stamps_ns is None``).
        """
        if self.stamps_ns is None:
            raise ValueError(f"{self.name}: no integer-nanosecond stamps to cut at")
        keep = (self.stamps_ns >= start_ns) & (self.stamps_ns < stop_ns)

        def cut(values: np.ndarray | None) -> np.ndarray | None:
            return None if values is None else values[keep]

        changes = {f: cut(getattr(self, f)) for f in
                   ("stamps", "gyro", "accel", "reference", "movement", "stamps_ns")}
        if self.reference_stamps_ns is not None:
            inside = (self.reference_stamps_ns >= start_ns) & (self.reference_stamps_ns < stop_ns)
            changes["reference_stamps_ns"] = self.reference_stamps_ns[inside]
            changes["reference_samples"] = self.reference_samples[inside]
        return dataclasses.replace(self, **changes)


def nominal_rate(stamps: np.ndarray) -> float:
    """Nominal sampling rate, Hz: ``1 / median`` of the positive stamp steps (s); 0 if none."""
    dt = np.diff(stamps)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else 0.0
