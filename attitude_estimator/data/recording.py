"""A recording of IMU samples with optional reference attitude: what every tool exchanges.

ROS-free. The loaders of :mod:`.loaders` (one module per file format: :mod:`.broad`,
:mod:`.bags`, :mod:`.px4`) return a :class:`Recording`; the estimator's batch function,
:mod:`attitude_estimator.evaluation` and the bag writer :mod:`.convert` consume one. Every
loading failure is a :class:`LoadError`; what a loader could read but doubts (a truncated
log) is a line in ``Recording.warnings``.

What a reference is (``kind``), and so whether it may lag the gyro:

========== ============================================================ ==========
kind       reference                                                    nature
========== ============================================================ ==========
``broad``  BROAD's optical motion capture (bags with motion phases too)  truth
``truth``  any other external reference (motion capture ``PoseStamped``  truth
           / ``Odometry`` / ``QuaternionStamped`` chosen from a bag)
``px4``    PX4's EKF2 ``vehicle_attitude`` (``.ulg``, converted bags)    estimate
``estimate`` an estimate from the same IMU (``Imu`` orientation, e.g.    estimate
           MAVROS ``/mavros/imu/data``)
``imu``    no reference                                                 —
========== ============================================================ ==========
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


class LoadError(Exception):
    """A recording cannot be loaded; ``str(error)`` is a one-line message naming the file."""


KINDS = ("broad", "truth", "px4", "estimate", "imu")
"""Every ``Recording.kind`` (see the module doc)."""
ESTIMATE_KINDS = frozenset({"px4", "estimate"})
"""Kinds whose reference is an estimate computed from the same IMU (it lags the gyro)."""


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
        kind: what the reference is, one of :data:`KINDS` (module doc): ``"broad"`` /
            ``"truth"`` (ground truth), ``"px4"`` / ``"estimate"`` (an estimate from the same
            IMU: a reference, not truth) or ``"imu"`` (no reference).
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
        mag: (K, 3) magnetic field, T (tesla), sensor frame, or ``None`` (no magnetometer).
            Carried through loading, decimation and conversion; no estimate uses it yet.
        mag_stamps_ns: (K,) int64 stamps of ``mag``, ns; ``None`` with a ``mag`` means the
            field was sampled with the IMU (``K = N``, row ``k`` at ``stamps[k]``: BROAD).
        reference_name: what the reference is, for messages (e.g. ``"/mavros/imu/data
            (Imu orientation)"``); empty when there is none.
        warnings: one-line warnings of the loader (e.g. a truncated log and how many
            samples were read); the tools print them.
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
    mag: np.ndarray | None = None
    mag_stamps_ns: np.ndarray | None = None
    reference_name: str = ""
    warnings: tuple[str, ...] = ()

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
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: kind must be one of {', '.join(KINDS)}, "
                             f"got {self.kind!r}")
        if self.mag is None and self.mag_stamps_ns is not None:
            raise ValueError(f"{self.name}: mag_stamps_ns without mag")
        if self.mag is not None:
            k = n if self.mag_stamps_ns is None else len(self.mag_stamps_ns)
            shapes["mag"] = (self.mag, (k, 3))
        for field, (value, shape) in shapes.items():
            if value is not None and np.shape(value) != shape:
                raise ValueError(f"{self.name}: {field} must be {shape}, got {np.shape(value)}")

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def reference_is_estimate(self) -> bool:
        """True if the reference is an estimate from the same IMU (kind ``px4`` /
        ``estimate``), which lags the gyro; false for ground truth or no reference."""
        return self.kind in ESTIMATE_KINDS

    def decimate(self, factor: int) -> Recording:
        """Every ``factor``-th IMU sample (``0, factor, 2·factor, …``), as a sensor sampling at
        ``rate_hz / factor`` would give them: everything per IMU sample (reference,
        movement, a magnetometer sampled with the IMU) is decimated alike; streams at their
        own stamps (``reference_samples``, ``mag`` with ``mag_stamps_ns``) stay as they are.

        Raises:
            ValueError: ``factor < 1``.
        """
        if factor < 1:
            raise ValueError(f"decimation factor must be >= 1, got {factor}")
        if factor == 1:
            return self
        keep = slice(None, None, factor)
        changes = {f: None if getattr(self, f) is None else getattr(self, f)[keep]
                   for f in ("stamps", "gyro", "accel", "reference", "movement", "stamps_ns")}
        if self.mag is not None and self.mag_stamps_ns is None:
            changes["mag"] = self.mag[keep]
        return dataclasses.replace(self, rate_hz=self.rate_hz / factor, **changes)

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
        if self.mag is not None:
            if self.mag_stamps_ns is None:
                changes["mag"] = self.mag[keep]
            else:
                inside = (self.mag_stamps_ns >= start_ns) & (self.mag_stamps_ns < stop_ns)
                changes["mag"] = self.mag[inside]
                changes["mag_stamps_ns"] = self.mag_stamps_ns[inside]
        return dataclasses.replace(self, **changes)


def nominal_rate(stamps: np.ndarray) -> float:
    """Nominal sampling rate, Hz: ``1 / median`` of the positive stamp steps (s); 0 if none."""
    dt = np.diff(stamps)
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else 0.0


def stamp_order(stamps: np.ndarray) -> np.ndarray:
    """Indices that put ``stamps`` (any unit) in increasing order, the first of equal stamps
    kept (a stable sort): ``stamps[stamp_order(stamps)]`` is strictly increasing."""
    order = np.argsort(stamps, kind="stable")
    if len(order) == 0:
        return order
    return order[np.r_[True, np.diff(stamps[order]) > 0]]


def one_line(error: BaseException) -> str:
    """An exception as one line of text: its message with white space folded, else the name
    of its type (for the one-line :class:`LoadError` messages)."""
    return " ".join(str(error).split()) or type(error).__name__
