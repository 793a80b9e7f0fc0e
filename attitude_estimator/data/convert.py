"""Convert recordings into rosbag2 bags (MCAP, metadata v9 as ROS 2 Jazzy writes), ROS-free.

``python -m attitude_estimator.data.convert {broad,px4} INPUT OUTPUT_BAG [--start S]
[--duration D]``

Topics written (see ``bags/README.md``); every bag receive time equals the header stamp:

* ``/imu/data_raw`` ``sensor_msgs/msg/Imu``, frame ``imu_link`` (FLU sensor), orientation
  unknown (``orientation_covariance[0] = -1``, REP-145), rate / specific-force covariances
  diagonal noise variances: BROAD (myon aktos-t, measured at rest) gyro 3·10⁻⁶ (rad/s)²,
  accel 3·10⁻³ (m/s²)²; PX4 the log's ``EKF2_GYR_NOISE²`` / ``EKF2_ACC_NOISE²`` (defaults
  0.015 rad/s, 0.35 m/s²).
* ``/ground_truth/attitude`` ``geometry_msgs/msg/QuaternionStamped``, frame ``world`` (ENU),
  sensor → world: BROAD's optical reference where finite; for PX4 the EKF2 estimate
  (``vehicle_attitude``), a reference, not truth.
* ``/ground_truth/movement`` ``std_msgs/msg/Bool`` per IMU sample (BROAD only).

Stamps: BROAD sample ``k`` at ``t = 1 s + k / rate`` (no stamp is 0, which ROS reads as "unset");
PX4 the log's own µs since boot, ``ns = 1000 · µs``. ``--start`` / ``--duration`` (s) cut a clip
relative to the first IMU sample; a clip keeps its original stamps.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from attitude_estimator.data.bags import (
    IMU_TOPIC,
    IMU_TYPE,
    MOVEMENT_TOPIC,
    MOVEMENT_TYPE,
    REFERENCE_TOPIC,
    REFERENCE_TYPE,
    _typestore,
)
from attitude_estimator.data.ros_convention import (
    nanoseconds_to_stamp,
    quaternion_to_ros,
    seconds_to_stamp,
)

IMU_FRAME = "imu_link"
WORLD_FRAME = "world"
BROAD_TIME_OFFSET = 1.0  # s added to k / rate
BROAD_GYRO_VARIANCE = 3.0e-6  # (rad/s)²
BROAD_ACCEL_VARIANCE = 3.0e-3  # (m/s²)²
PX4_GYRO_NOISE = 0.015  # rad/s, EKF2_GYR_NOISE default
PX4_ACCEL_NOISE = 0.35  # m/s², EKF2_ACC_NOISE default
PX4_RELATIVE_TIMESTAMP_INVALID = 0x7FFFFFFF  # sensor_combined: accel sample missing
# q_ENU←FLU = R ⊗ q_NED←FRD ⊗ S: R turns NED into ENU, S turns FLU into FRD (w, x, y, z).
NED_TO_ENU = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])
FLU_TO_FRD = np.array([0.0, 1.0, 0.0, 0.0])


class ConversionError(Exception):
    """Input cannot be converted; ``str(error)`` is one line naming the file."""


@dataclass
class Samples:
    """What a bag receives: IMU rows and optional reference / movement, stamps in ns."""

    imu_ns: np.ndarray  # (N,) int64
    gyro: np.ndarray  # (N, 3) rad/s, FLU
    accel: np.ndarray  # (N, 3) m/s², FLU
    gyro_variance: float
    accel_variance: float
    reference_ns: np.ndarray | None = None  # (M,) int64
    reference: np.ndarray | None = None  # (M, 4) w, x, y, z sensor → ENU
    movement: np.ndarray | None = None  # (N,) bool, same stamps as the IMU

    def clip(self, start: float | None, duration: float | None) -> Samples:
        """Keep ``[t0 + start, t0 + start + duration)`` with ``t0`` the first IMU stamp."""
        if start is None and duration is None:
            return self
        lo = int(self.imu_ns[0] + round((start or 0.0) * 1e9))
        hi = lo + round(duration * 1e9) if duration is not None else np.iinfo(np.int64).max
        keep = (self.imu_ns >= lo) & (self.imu_ns < hi)
        if not keep.any():
            raise ConversionError(f"--start {start} --duration {duration}: no IMU sample inside")
        ref_ns, ref = self.reference_ns, self.reference
        if ref_ns is not None:
            rkeep = (ref_ns >= lo) & (ref_ns < hi)
            ref_ns, ref = ref_ns[rkeep], ref[rkeep]
        return Samples(
            self.imu_ns[keep],
            self.gyro[keep],
            self.accel[keep],
            self.gyro_variance,
            self.accel_variance,
            ref_ns,
            ref,
            None if self.movement is None else self.movement[keep],
        )


def read_broad(path: Path) -> Samples:
    """BROAD trial → :class:`Samples` (stamps ``1 s + k / rate``, reference where finite)."""
    from attitude_estimator.data.loaders import DatasetError, load_broad

    try:
        rec = load_broad(path)
    except DatasetError as error:
        raise ConversionError(str(error)) from None
    imu_ns = np.array(
        [_ns(*seconds_to_stamp(BROAD_TIME_OFFSET + k / rec.rate_hz)) for k in range(len(rec))],
        dtype=np.int64,
    )
    finite = np.all(np.isfinite(rec.reference), axis=1)
    return Samples(
        imu_ns,
        rec.gyro,
        rec.accel,
        BROAD_GYRO_VARIANCE,
        BROAD_ACCEL_VARIANCE,
        imu_ns[finite],
        rec.reference[finite],
        rec.movement,
    )


def _ns(sec: int, nanosec: int) -> int:
    return sec * 1_000_000_000 + nanosec


def _topic_rows(ulog: object, name: str) -> dict[str, np.ndarray] | None:
    """All samples of topic ``name`` from its fullest instance (``multi_id``), merged over
    repeated subscriptions of that instance, sorted by ``timestamp`` with duplicates dropped."""
    by_instance: dict[int, list] = {}
    for data in ulog.data_list:
        if data.name == name:
            by_instance.setdefault(data.multi_id, []).append(data.data)
    if not by_instance:
        return None
    parts = max(by_instance.values(), key=lambda p: (sum(len(d["timestamp"]) for d in p)))
    fields = set.intersection(*(set(d) for d in parts))
    rows = {f: np.concatenate([np.asarray(d[f]) for d in parts]) for f in fields}
    t = rows["timestamp"].astype(np.int64)
    order = np.argsort(t, kind="stable")
    t = t[order]
    keep = np.r_[True, np.diff(t) > 0] & (t > 0)
    return {f: v[order][keep] for f, v in rows.items()}


def _vector(rows: dict[str, np.ndarray], names: tuple[str, ...], path: Path) -> np.ndarray:
    for name in names:
        if all(f"{name}[{i}]" in rows for i in range(3)):
            return np.column_stack([rows[f"{name}[{i}]"] for i in range(3)]).astype(np.float64)
    raise ConversionError(f"{path}: sensor_combined has no field {names[0]}[3]")


def read_px4(path: Path) -> Samples:
    """PX4 ULog → :class:`Samples`: ``sensor_combined`` gyro / accel turned FRD → FLU
    (negate y, z), ``vehicle_attitude.q`` turned NED/FRD → ENU/FLU (``R ⊗ q ⊗ S``).

    Robust to real logs: the instance with most samples, repeated subscriptions merged,
    timestamps sorted and de-duplicated, rows with a zero stamp, a missing accelerometer
    sample (``accelerometer_timestamp_relative`` invalid) or non-finite values dropped.
    The reference uses ``timestamp_sample`` (the IMU time the estimate belongs to) if logged.
    """
    from pyulog import ULog

    from attitude_estimator.core import quaternion as quat

    try:
        ulog = ULog(str(path), ["sensor_combined", "vehicle_attitude"])
    except Exception as error:  # pyulog raises many types for a bad file
        reason = " ".join(str(error).split()) or type(error).__name__
        raise ConversionError(f"{path}: not a readable PX4 ULog ({reason})") from None
    imu = _topic_rows(ulog, "sensor_combined")
    if imu is None or len(imu["timestamp"]) == 0:
        raise ConversionError(f"{path}: log has no sensor_combined samples")
    gyro = _vector(imu, ("gyro_rad", "gyro_rad_s"), path) * (1.0, -1.0, -1.0)
    accel = _vector(imu, ("accelerometer_m_s2",), path) * (1.0, -1.0, -1.0)
    ok = np.all(np.isfinite(gyro), axis=1) & np.all(np.isfinite(accel), axis=1)
    if "accelerometer_timestamp_relative" in imu:
        ok &= imu["accelerometer_timestamp_relative"] != PX4_RELATIVE_TIMESTAMP_INVALID
    if not ok.any():
        raise ConversionError(f"{path}: sensor_combined has no valid sample")
    params = ulog.initial_parameters
    gyro_noise = float(params.get("EKF2_GYR_NOISE", PX4_GYRO_NOISE))
    accel_noise = float(params.get("EKF2_ACC_NOISE", PX4_ACCEL_NOISE))
    samples = Samples(
        imu["timestamp"][ok].astype(np.int64) * 1000,
        gyro[ok],
        accel[ok],
        gyro_noise**2,
        accel_noise**2,
    )
    att = _topic_rows(ulog, "vehicle_attitude")
    if att is not None and all(f"q[{i}]" in att for i in range(4)):
        t = att["timestamp"].astype(np.int64)
        if "timestamp_sample" in att:
            sample_t = att["timestamp_sample"].astype(np.int64)
            t = np.where(sample_t > 0, sample_t, t)
        q = np.column_stack([att[f"q[{i}]"] for i in range(4)]).astype(np.float64)
        good = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(q, axis=1) > 0.5) & (t > 0)
        order = np.argsort(t[good], kind="stable")
        t, q = t[good][order], q[good][order]
        keep = np.r_[True, np.diff(t) > 0] if len(t) else np.zeros(0, bool)
        if keep.any():
            q_enu = quat.multiply(NED_TO_ENU, quat.multiply(quat.normalize(q[keep]), FLU_TO_FRD))
            samples.reference_ns = t[keep] * 1000
            samples.reference = q_enu
    return samples


def _qos(depth: int):
    """Reliable, volatile, keep-last ``depth``, no deadline/lifespan (rosbag2's "infinite")."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    infinite = QosTime(9223372036, 854775807)
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE,
        QosDurability.VOLATILE,
        infinite,
        infinite,
        QosLiveliness.AUTOMATIC,
        infinite,
        False,
    )


def write_bag(samples: Samples, output: Path) -> dict[str, int]:
    """Write ``samples`` as a rosbag2 v9 MCAP bag (zstd chunk compression, as rosbag2's
    ``zstd_fast`` preset); returns ``{topic: message count}``. Raises ConversionError."""
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    ts = _typestore()
    T = ts.types
    counts = {IMU_TOPIC: 0}
    try:
        writer = Writer(output, version=9, storage_plugin=StoragePlugin.MCAP)
    except WriterError as error:
        raise ConversionError(str(error)) from None
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    diag = np.zeros(9)
    unknown = diag.copy()
    unknown[0] = -1.0
    gyro_cov, accel_cov = diag.copy(), diag.copy()
    gyro_cov[[0, 4, 8]] = samples.gyro_variance
    accel_cov[[0, 4, 8]] = samples.accel_variance
    events = [(int(t), 0, i) for i, t in enumerate(samples.imu_ns)]
    if samples.reference_ns is not None:
        events += [(int(t), 1, i) for i, t in enumerate(samples.reference_ns)]
        counts[REFERENCE_TOPIC] = 0
    if samples.movement is not None:
        events += [(int(t), 2, i) for i, t in enumerate(samples.imu_ns)]
        counts[MOVEMENT_TOPIC] = 0
    events.sort()
    with writer:
        conn = {0: writer.add_connection(IMU_TOPIC, IMU_TYPE, typestore=ts,
                                         offered_qos_profiles=[_qos(100)])}
        if samples.reference_ns is not None:
            conn[1] = writer.add_connection(REFERENCE_TOPIC, REFERENCE_TYPE, typestore=ts,
                                            offered_qos_profiles=[_qos(100)])
        if samples.movement is not None:
            conn[2] = writer.add_connection(MOVEMENT_TOPIC, MOVEMENT_TYPE, typestore=ts,
                                            offered_qos_profiles=[_qos(100)])
        topic_of = {0: IMU_TOPIC, 1: REFERENCE_TOPIC, 2: MOVEMENT_TOPIC}
        for t, kind, i in events:
            header = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](*nanoseconds_to_stamp(t)),
                frame_id=IMU_FRAME if kind == 0 else WORLD_FRAME,
            )
            if kind == 0:
                msg = T[IMU_TYPE](
                    header=header,
                    orientation=T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
                    orientation_covariance=unknown,
                    angular_velocity=T["geometry_msgs/msg/Vector3"](*samples.gyro[i]),
                    angular_velocity_covariance=gyro_cov,
                    linear_acceleration=T["geometry_msgs/msg/Vector3"](*samples.accel[i]),
                    linear_acceleration_covariance=accel_cov,
                )
            elif kind == 1:
                x, y, z, w = quaternion_to_ros(samples.reference[i])
                msg = T[REFERENCE_TYPE](
                    header=header, quaternion=T["geometry_msgs/msg/Quaternion"](x, y, z, w)
                )
            else:
                msg = T[MOVEMENT_TYPE](data=bool(samples.movement[i]))
            writer.write(conn[kind], t, ts.serialize_cdr(msg, msg.__msgtype__))
            counts[topic_of[kind]] += 1
    return counts


def convert(source: str, input_path: str | Path, output: str | Path,
            start: float | None = None, duration: float | None = None) -> dict[str, int]:
    """Convert ``input_path`` (``source`` ``"broad"`` or ``"px4"``) into the bag ``output``.

    Returns ``{topic: message count}``. Raises :class:`ConversionError` (no partial bag left).
    """
    input_path, output = Path(input_path), Path(output)
    if not input_path.is_file():
        raise ConversionError(f"{input_path}: no such file")
    if output.exists():
        raise ConversionError(f"{output}: exists already, not overwriting")
    if (start is not None and start < 0) or (duration is not None and duration <= 0):
        raise ConversionError("--start must be >= 0 and --duration > 0")
    reader = {"broad": read_broad, "px4": read_px4}[source]
    samples = reader(input_path).clip(start, duration)
    try:
        return write_bag(samples, output)
    except BaseException:
        shutil.rmtree(output, ignore_errors=True)
        raise


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; one-line error and exit status 1 on failure."""
    parser = argparse.ArgumentParser(
        prog="python -m attitude_estimator.data.convert",
        description="Convert a BROAD .hdf5 trial or a PX4 .ulg log into a rosbag2 MCAP bag.",
    )
    parser.add_argument("source", choices=("broad", "px4"), help="input format")
    parser.add_argument("input", help="BROAD .hdf5 trial or PX4 .ulg log")
    parser.add_argument("output", help="bag folder to create (must not exist)")
    parser.add_argument("--start", type=float, help="clip start, s after the first IMU sample")
    parser.add_argument("--duration", type=float, help="clip length, s")
    args = parser.parse_args(argv)
    try:
        counts = convert(args.source, args.input, args.output, args.start, args.duration)
    except ConversionError as error:
        print(f"convert: error: {error}", file=sys.stderr)
        return 1
    summary = ", ".join(f"{topic}: {n}" for topic, n in counts.items())
    print(f"wrote {args.output} ({summary})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
