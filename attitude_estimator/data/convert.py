"""Write a recording into a rosbag2 bag (MCAP, metadata v9 as ROS 2 Jazzy writes), ROS-free.

``python -m attitude_estimator.data.convert INPUT OUTPUT_BAG [--start S] [--duration D]
[--imu-topic T] [--reference-topic T] [--mag-topic T]``

``INPUT`` is any file of the loader registry (:mod:`.loaders`: BROAD ``.hdf5``, PX4 ``.ulg``,
a rosbag2 bag); conversion is :func:`~attitude_estimator.data.loaders.load_file` →
:func:`write_bag`. Topics written (see ``bags/README.md``); every bag receive time equals the
header stamp:

* ``/imu/data_raw`` ``sensor_msgs/msg/Imu``, frame ``Recording.frame_id`` (``imu_link``, FLU
  sensor), orientation unknown (``orientation_covariance[0] = -1``, REP-145), rate /
  specific-force covariances diagonal, the recording's noise variances (zero = unknown when it
  has none): BROAD (myon aktos-t, measured at rest) gyro 3·10⁻⁶ (rad/s)², accel 3·10⁻³ (m/s²)²;
  PX4 the log's ``EKF2_GYR_NOISE²`` / ``EKF2_ACC_NOISE²`` (defaults 0.015 rad/s, 0.35 m/s²).
* ``/ground_truth/attitude`` ``geometry_msgs/msg/QuaternionStamped``, frame ``world`` (ENU),
  sensor → world: the reference at its own stamps if the recording has them (PX4: the EKF2
  estimate ``vehicle_attitude``, a reference, not truth), else at the IMU stamps where finite
  (BROAD's optical reference).
* ``/ground_truth/movement`` ``std_msgs/msg/Bool`` per IMU sample (if the recording has
  motion phases: BROAD).
* ``/imu/mag`` ``sensor_msgs/msg/MagneticField`` (if the recording has a magnetometer), T,
  frame ``Recording.frame_id``, covariance zero (unknown), at its own stamps (PX4) or the IMU
  stamps (BROAD); finite rows only.

The metadata's ``custom_data`` records ``Recording.kind`` under
:data:`~attitude_estimator.data.bags.KIND_KEY`, so the bag reads back with the same kind (a
motion-capture reference stays truth, a flight controller's estimate an estimate). A bag as
input is read with the topics ``--imu-topic`` / ``--reference-topic`` / ``--mag-topic``
choose (:mod:`.bags`; e.g. a MAVROS bag) and written with the topics above.

Stamps: the recording's integer stamps (PX4: the log's µs since boot, ``ns = 1000 · µs``);
a recording with float times only (BROAD, sample ``k`` at ``k / rate``) is put on a clock
starting at :data:`FLOAT_TIME_OFFSET` = 1 s, ``t = 1 s + k / rate`` (no stamp is 0, which ROS
reads as "unset"). ``--start`` / ``--duration`` (s) cut a clip relative to the first IMU
sample; a clip keeps its original stamps.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from attitude_estimator.data.bags import (
    IMU_TOPIC,
    IMU_TYPE,
    KIND_KEY,
    MAG_TOPIC,
    MAG_TYPE,
    MOVEMENT_TOPIC,
    MOVEMENT_TYPE,
    REFERENCE_TOPIC,
    REFERENCE_TYPE,
    is_bag,
    typestore,
)
from attitude_estimator.data.loaders import (
    DEFAULT_OPTIONS,
    DESCRIPTION,
    LoadOptions,
    add_topic_arguments,
    load_file,
    topic_options,
)
from attitude_estimator.data.progress import StepProgress, counting, progress_bar
from attitude_estimator.data.recording import LoadError, Recording
from attitude_estimator.data.ros_convention import (
    NANOSECONDS_PER_SECOND,
    nanoseconds_to_seconds,
    nanoseconds_to_stamp,
    quaternion_to_ros,
    seconds_to_stamp,
    stamp_to_nanoseconds,
)

WORLD_FRAME = "world"
FLOAT_TIME_OFFSET = 1.0  # s added to float-only sample times (BROAD: k / rate)
QOS_DEPTH = 100  # offered keep-last depth of every topic
PROGRESS_STEP = 2000  # messages written between two progress updates


class ConversionError(Exception):
    """Input cannot be converted; ``str(error)`` is one line naming the file."""


def on_bag_clock(recording: Recording) -> Recording:
    """``recording`` with integer-nanosecond stamps: unchanged if it has them, else
    ``FLOAT_TIME_OFFSET + stamps`` rounded to the nanosecond, with ``stamps`` recomputed from
    them as a bag reader gives them back."""
    if recording.stamps_ns is not None:
        return recording
    stamps_ns = np.array(
        [stamp_to_nanoseconds(*seconds_to_stamp(FLOAT_TIME_OFFSET + float(t)))
         for t in recording.stamps], dtype=np.int64)
    stamps = np.array(nanoseconds_to_seconds(stamps_ns))
    return dataclasses.replace(recording, stamps=stamps, stamps_ns=stamps_ns)


def clip(recording: Recording, start: float | None, duration: float | None) -> Recording:
    """Keep ``[t0 + start, t0 + start + duration)`` (s) with ``t0`` the first IMU stamp; the
    recording must have integer stamps (:func:`on_bag_clock`). Raises ConversionError."""
    if start is None and duration is None:
        return recording
    lo = int(recording.stamps_ns[0] + round((start or 0.0) * NANOSECONDS_PER_SECOND))
    hi = (lo + round(duration * NANOSECONDS_PER_SECOND) if duration is not None
          else np.iinfo(np.int64).max)
    part = recording.between(lo, hi)
    if len(part) == 0:
        raise ConversionError(f"--start {start} --duration {duration}: no IMU sample inside")
    return part


def _qos(depth: int) -> object:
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


def _reference_messages(recording: Recording) -> tuple[np.ndarray, np.ndarray] | None:
    """(stamps ns (M,), quaternions (M, 4)) to write on the reference topic, or ``None``."""
    if recording.reference_stamps_ns is not None:
        return recording.reference_stamps_ns, recording.reference_samples
    if recording.reference is None:
        return None
    finite = np.all(np.isfinite(recording.reference), axis=1)
    return recording.stamps_ns[finite], recording.reference[finite]


def _covariance(variance: np.ndarray | None) -> np.ndarray:
    """Row-major 3×3 diagonal covariance of per-axis variances (all zero: unknown)."""
    covariance = np.zeros(9)
    if variance is not None:
        covariance[[0, 4, 8]] = variance
    return covariance


def _mag_messages(recording: Recording) -> tuple[np.ndarray, np.ndarray] | None:
    """(stamps ns (K,), field T (K, 3)) to write on the magnetometer topic, or ``None``."""
    if recording.mag is None:
        return None
    stamps = (recording.mag_stamps_ns if recording.mag_stamps_ns is not None
              else recording.stamps_ns)
    finite = np.all(np.isfinite(recording.mag), axis=1)
    return stamps[finite], recording.mag[finite]


@dataclasses.dataclass(frozen=True)
class _Stream:
    """One topic to write: its messages' stamps and how to build message ``i``.

    Attributes:
        topic, msgtype: where it goes and its ROS type.
        stamps_ns: (M,) header stamp (= bag receive time) of each message, ns.
        frame_id: the header's frame, ``None`` for a message without a header.
        build: ``(i, header or None) → message i`` (a rosbags message object).
    """

    topic: str
    msgtype: str
    stamps_ns: np.ndarray
    frame_id: str | None
    build: Callable[[int, object], object]

    def message(self, i: int, stamp_ns: int, types: dict) -> object:
        """Message ``i``, its header (if it has one) stamped ``stamp_ns`` (ns)."""
        header = None if self.frame_id is None else types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](*nanoseconds_to_stamp(stamp_ns)),
            frame_id=self.frame_id)
        return self.build(i, header)


def _streams(recording: Recording, types: dict) -> list[_Stream]:
    """The topics of ``recording`` to write (module doc), in the order their connections are
    added and messages of equal stamps are written: IMU, reference, movement, magnetometer
    (those it has). ``types``: the type store's message classes by name."""
    streams = (_imu_stream(recording, types), _reference_stream(recording, types),
               _movement_stream(recording, types), _mag_stream(recording, types))
    return [stream for stream in streams if stream is not None]


def _imu_stream(recording: Recording, types: dict) -> _Stream:
    """``/imu/data_raw``: rate (rad/s) and specific force (m/s²) with their diagonal noise
    covariances, orientation unknown (``orientation_covariance[0] = -1``, REP-145)."""
    Vector3, Quaternion = types["geometry_msgs/msg/Vector3"], types["geometry_msgs/msg/Quaternion"]
    unknown = np.zeros(9)
    unknown[0] = -1.0
    gyro_cov = _covariance(recording.gyro_variance)
    accel_cov = _covariance(recording.accel_variance)

    def build(i: int, header: object) -> object:
        return types[IMU_TYPE](
            header=header,
            orientation=Quaternion(0.0, 0.0, 0.0, 1.0),
            orientation_covariance=unknown,
            angular_velocity=Vector3(*recording.gyro[i]),
            angular_velocity_covariance=gyro_cov,
            linear_acceleration=Vector3(*recording.accel[i]),
            linear_acceleration_covariance=accel_cov,
        )

    return _Stream(IMU_TOPIC, IMU_TYPE, recording.stamps_ns, recording.frame_id, build)


def _reference_stream(recording: Recording, types: dict) -> _Stream | None:
    """``/ground_truth/attitude``: the reference, sensor → ENU world, at the stamps of
    :func:`_reference_messages`."""
    reference = _reference_messages(recording)
    if reference is None:
        return None
    stamps_ns, q = reference
    Quaternion = types["geometry_msgs/msg/Quaternion"]

    def build(i: int, header: object) -> object:
        return types[REFERENCE_TYPE](header=header,
                                     quaternion=Quaternion(*quaternion_to_ros(q[i])))

    return _Stream(REFERENCE_TOPIC, REFERENCE_TYPE, stamps_ns, WORLD_FRAME, build)


def _movement_stream(recording: Recording, types: dict) -> _Stream | None:
    """``/ground_truth/movement``: one Bool (in a motion phase) per IMU sample."""
    if recording.movement is None:
        return None

    def build(i: int, _: object) -> object:
        return types[MOVEMENT_TYPE](data=bool(recording.movement[i]))

    return _Stream(MOVEMENT_TOPIC, MOVEMENT_TYPE, recording.stamps_ns, None, build)


def _mag_stream(recording: Recording, types: dict) -> _Stream | None:
    """``/imu/mag``: the field, T, covariance unknown (zero) (:func:`_mag_messages`)."""
    mag = _mag_messages(recording)
    if mag is None:
        return None
    stamps_ns, field = mag
    Vector3 = types["geometry_msgs/msg/Vector3"]

    def build(i: int, header: object) -> object:
        return types[MAG_TYPE](header=header, magnetic_field=Vector3(*field[i]),
                               magnetic_field_covariance=np.zeros(9))

    return _Stream(MAG_TOPIC, MAG_TYPE, stamps_ns, recording.frame_id, build)


def _bag_order(streams: list[_Stream]) -> list[tuple[int, int, int]]:
    """Every message as ``(stamp ns, stream index, message index)``, sorted: by stamp, equal
    stamps in stream order."""
    events = [(int(t), k, i) for k, stream in enumerate(streams)
              for i, t in enumerate(stream.stamps_ns)]
    events.sort()
    return events


def _open_writer(output: Path, kind: str) -> object:
    """A rosbags ``Writer`` for a v9 MCAP bag at ``output`` (zstd chunk compression, as
    rosbag2's ``zstd_fast`` preset) recording ``kind`` in its metadata; not opened yet.
    Raises ConversionError: the bag cannot be created."""
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    try:
        writer = Writer(output, version=9, storage_plugin=StoragePlugin.MCAP)
    except WriterError as error:
        raise ConversionError(str(error)) from None
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.set_custom_data(KIND_KEY, kind)
    return writer


def write_bag(recording: Recording, output: Path,
              progress: Callable[[int, int], None] | None = None) -> dict[str, int]:
    """Write ``recording`` (with integer stamps) as a rosbag2 v9 MCAP bag (zstd chunk
    compression, as rosbag2's ``zstd_fast`` preset); returns ``{topic: message count}``.
    ``progress`` is called now and then with (messages written since its last call,
    messages in all).

    Raises:
        ConversionError: the bag cannot be created.
    """
    ts = typestore()
    writer = _open_writer(output, recording.kind)
    streams = _streams(recording, ts.types)
    events = _bag_order(streams)
    with writer:
        connections = [writer.add_connection(s.topic, s.msgtype, typestore=ts,
                                             offered_qos_profiles=[_qos(QOS_DEPTH)])
                       for s in streams]
        counter = StepProgress(progress, len(events), PROGRESS_STEP)
        for t, k, i in events:
            msg = streams[k].message(i, t, ts.types)
            writer.write(connections[k], t, ts.serialize_cdr(msg, msg.__msgtype__))
            counter.advance()
        counter.finish()
    return {stream.topic: len(stream.stamps_ns) for stream in streams}


def convert(input_path: str | Path, output: str | Path, start: float | None = None,
            duration: float | None = None, options: LoadOptions = DEFAULT_OPTIONS,
            warn: Callable[[str], None] | None = None,
            progress: Callable[[int, int], None] | None = None) -> dict[str, int]:
    """Convert ``input_path`` (any format of :mod:`.loaders`, read with ``options``) into the
    bag ``output``; ``warn`` receives the loader's warnings (e.g. a truncated log), one line
    each; ``progress`` as for :func:`write_bag`.

    Returns ``{topic: message count}``.

    Raises:
        LoadError: the input cannot be read.
        ConversionError: the output exists or its folder does not, a bad clip, the bag cannot
            be written (no partial bag is left).
    """
    input_path, output = Path(input_path), Path(output)
    if not input_path.exists():
        raise ConversionError(f"{input_path}: no such file")
    if output.exists():
        raise ConversionError(f"{output}: exists already, not overwriting")
    if not output.parent.is_dir():
        raise ConversionError(f"{output.parent}: no such folder (nothing is created silently)")
    if (start is not None and start < 0) or (duration is not None and duration <= 0):
        raise ConversionError("--start must be >= 0 and --duration > 0")
    recording = load_file(input_path, options)
    for line in recording.warnings:
        if warn is not None:
            warn(line)
    recording = clip(on_bag_clock(recording), start, duration)
    try:
        return write_bag(recording, output, progress)
    except BaseException:
        shutil.rmtree(output, ignore_errors=True)
        raise


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; one-line error and exit status 1 on failure."""
    parser = argparse.ArgumentParser(
        prog="python -m attitude_estimator.data.convert",
        description=f"Convert a recording ({DESCRIPTION}) into a rosbag2 MCAP bag\n"
                    "with the topics /imu/data_raw, /ground_truth/attitude, "
                    "/ground_truth/movement and /imu/mag\n(those the recording has).",
        epilog="example:\n  python -m attitude_estimator.data.convert flight.ulg bags/flight "
               "--start 10 --duration 60",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("input", help=f"the recording: {DESCRIPTION}")
    parser.add_argument("output", help="bag folder to create (must not exist)")
    parser.add_argument("--start", type=float, help="clip start, s after the first IMU sample")
    parser.add_argument("--duration", type=float, help="clip length, s")
    add_topic_arguments(parser)
    args = parser.parse_args(argv)
    try:
        with progress_bar(f"reading {args.input}", shown=is_bag(Path(args.input))) as reading, \
                progress_bar(f"writing {args.output}") as writing:
            counts = convert(args.input, args.output, args.start, args.duration,
                             topic_options(args, counting(reading)),
                             warn=lambda line: print(f"convert: warning: {line}",
                                                     file=sys.stderr),
                             progress=counting(writing))
    except (ConversionError, LoadError) as error:
        print(f"convert: error: {error}", file=sys.stderr)
        return 1
    summary = ", ".join(f"{topic}: {n}" for topic, n in counts.items())
    print(f"wrote {args.output} ({summary})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
