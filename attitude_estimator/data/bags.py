"""Read rosbag2 bags (MCAP or SQLite 3) into a :class:`Recording`, ROS-free (rosbags, no rclpy).

Topics (as written by :mod:`.convert`, documented in ``bags/README.md``):

* ``/imu/data_raw`` — ``sensor_msgs/msg/Imu`` (or the bag's only Imu topic); sample times are
  the header stamps, ``ros_convention.stamp_to_seconds(sec, nanosec)``, so offline results are
  bit-identical to the live node's.
* ``/ground_truth/attitude`` — ``geometry_msgs/msg/QuaternionStamped``, sensor → ENU world.
  Matched to the IMU samples by header stamp (:mod:`.reference`): exactly (same nanosecond) for
  BROAD bags, whose reference shares the IMU clock; for other bags (PX4 EKF2 at its own rate)
  interpolated by slerp between the two neighbouring reference samples, NaN outside the
  reference's time span and across reference gaps longer than ``MAX_REFERENCE_GAP`` s. The
  reference messages themselves are kept too (``reference_stamps_ns``, ``reference_samples``).
* ``/ground_truth/movement`` — ``std_msgs/msg/Bool`` per IMU sample (BROAD's motion phases),
  matched by bag time = IMU header stamp; absent → ``movement is None``.

``kind`` is ``"broad"`` if the movement topic is present, else ``"px4"`` if a reference is,
else ``"imu"``. The noise variances are the diagonal of the first IMU message's covariances
(``None`` where unknown: zero or negative). Every failure is a :class:`BagError` (a
:class:`LoadError`) with a one-line message naming the bag.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from attitude_estimator.data.recording import LoadError, Recording, nominal_rate
from attitude_estimator.data.reference import interpolate_reference, match_exact
from attitude_estimator.data.ros_convention import (
    quaternion_from_ros,
    stamp_to_nanoseconds,
    stamp_to_seconds,
)

SUFFIXES = (".mcap", ".db3")
METADATA = "metadata.yaml"  # marks a bag folder

IMU_TOPIC = "/imu/data_raw"
REFERENCE_TOPIC = "/ground_truth/attitude"
MOVEMENT_TOPIC = "/ground_truth/movement"
IMU_TYPE = "sensor_msgs/msg/Imu"
REFERENCE_TYPE = "geometry_msgs/msg/QuaternionStamped"
MOVEMENT_TYPE = "std_msgs/msg/Bool"


class BagError(LoadError):
    """A bag cannot be used; ``str(error)`` is one line naming the bag."""


def is_bag(path: Path) -> bool:
    """True for a bag folder (holding ``metadata.yaml``) or a single ``.mcap`` / ``.db3`` file."""
    if path.is_dir():
        return (path / METADATA).is_file()
    return path.is_file() and path.suffix.lower() in SUFFIXES


def typestore() -> object:
    """The rosbags type store of ROS 2 Jazzy's message definitions."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _reason(error: BaseException) -> str:
    """An exception as one line of text."""
    text = " ".join(str(error).split())
    return text or type(error).__name__


class _Bag:
    """An open bag: ``with _Bag(path) as bag`` → ``bag.reader`` (rosbags AnyReader)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __enter__(self) -> _Bag:
        from rosbags.highlevel import AnyReader

        if not self.path.exists():
            raise BagError(f"{self.path}: no such bag")
        try:
            self.reader = AnyReader([self.path], default_typestore=typestore())
            self.reader.open()
        except Exception as error:  # rosbags raises several types for bad files
            reason = f"corrupt, truncated or not a rosbag2 bag ({_reason(error)})"
            raise BagError(f"{self.path}: {reason}") from None
        return self

    def __exit__(self, *exc: object) -> None:
        self.reader.close()

    def topics(self) -> dict[str, str]:
        """``{topic: msgtype}`` of every connection."""
        return {c.topic: c.msgtype for c in self.reader.connections}

    def messages(
        self, topics: Iterable[str], start: int | None = None, stop: int | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, msgtype, bag_time_ns, raw_cdr)`` of ``topics`` in ``[start, stop)``, ns."""
        wanted = set(topics)
        conns = [c for c in self.reader.connections if c.topic in wanted]
        try:
            for conn, bag_time, raw in self.reader.messages(conns, start=start, stop=stop):
                yield conn.topic, conn.msgtype, bag_time, bytes(raw)
        except BagError:
            raise
        except Exception as error:
            raise BagError(f"{self.path}: corrupt or truncated bag ({_reason(error)})") from None

    def decode(self, raw: bytes, msgtype: str) -> object:
        """The rosbags message object of one raw CDR message."""
        try:
            return self.reader.deserialize(raw, msgtype)
        except Exception as error:
            raise BagError(f"{self.path}: cannot decode a {msgtype} ({_reason(error)})") from None


def bag_topics(path: str | Path) -> dict[str, str]:
    """``{topic: msgtype}`` of a bag. Raises :class:`BagError`."""
    with _Bag(path) as bag:
        return bag.topics()


def message_counts(path: str | Path) -> dict[str, int]:
    """``{topic: message count}`` from the bag's index. Raises :class:`BagError`."""
    with _Bag(path) as bag:
        counts: dict[str, int] = {}
        for conn in bag.reader.connections:
            counts[conn.topic] = counts.get(conn.topic, 0) + conn.msgcount
        return counts


def bag_time_span(path: str | Path) -> tuple[int, int]:
    """(first, last) bag receive time, ns. Raises :class:`BagError` for an empty bag."""
    with _Bag(path) as bag:
        if bag.reader.message_count == 0:
            raise BagError(f"{path}: bag holds no messages")
        return bag.reader.start_time, bag.reader.end_time - 1


def iter_raw(
    path: str | Path,
    topics: Iterable[str] | None = None,
    start: int | None = None,
    stop: int | None = None,
) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield ``(topic, msgtype, bag_time_ns, raw_cdr)`` in bag-time order (for the player).

    Args:
        path: bag folder or ``.mcap`` / ``.db3`` file.
        topics: topics to yield (all if ``None``); unknown topics raise :class:`BagError`.
        start, stop: bag-time window ``[start, stop)``, ns (``None``: unbounded).
    """
    with _Bag(path) as bag:
        available = bag.topics()
        chosen = list(available) if topics is None else list(topics)
        missing = [t for t in chosen if t not in available]
        if missing:
            raise BagError(
                f"{path}: no topic {', '.join(missing)} (bag has {', '.join(sorted(available))})"
            )
        yield from bag.messages(chosen, start, stop)


def imu_topic(topics: dict[str, str], path: str | Path = "") -> str:
    """``/imu/data_raw`` if present, else the only Imu topic. Raises :class:`BagError`."""
    if topics.get(IMU_TOPIC) == IMU_TYPE:
        return IMU_TOPIC
    imu = [t for t, m in topics.items() if m == IMU_TYPE]
    if len(imu) == 1:
        return imu[0]
    if not imu:
        names = ", ".join(sorted(topics)) or "none"
        raise BagError(f"{path}: no {IMU_TYPE} topic (bag has {names})")
    raise BagError(f"{path}: several Imu topics ({', '.join(sorted(imu))}) and no {IMU_TOPIC}")


def _variance(covariance: object) -> np.ndarray | None:
    """(3,) diagonal of a row-major 3×3 covariance; ``None`` if any is ≤ 0 (unknown / no data)."""
    diagonal = np.asarray(covariance, dtype=np.float64)[[0, 4, 8]]
    return diagonal if np.all(diagonal > 0.0) else None


def load_bag(path: str | Path) -> Recording:
    """Read a bag's IMU samples, reference attitude and motion phases (see module doc).

    Args:
        path: bag folder (with ``metadata.yaml``) or a single ``.mcap`` / ``.db3`` file.

    Raises:
        BagError: missing / corrupt / truncated bag, no IMU topic or no IMU message.
    """
    path = Path(path)
    with _Bag(path) as bag:
        topics = bag.topics()
        imu = imu_topic(topics, path)
        has_ref = topics.get(REFERENCE_TOPIC) == REFERENCE_TYPE
        has_mov = topics.get(MOVEMENT_TOPIC) == MOVEMENT_TYPE
        wanted = [imu] + [REFERENCE_TOPIC] * has_ref + [MOVEMENT_TOPIC] * has_mov
        imu_ns, imu_sec, gyro, accel = [], [], [], []
        ref_ns, ref_q, mov = [], [], {}
        frame_id = ""
        variances = (None, None)
        for topic, msgtype, bag_time, raw in bag.messages(wanted):
            msg = bag.decode(raw, msgtype)
            if topic == imu:
                stamp = msg.header.stamp
                if not imu_ns:
                    variances = (_variance(msg.angular_velocity_covariance),
                                 _variance(msg.linear_acceleration_covariance))
                imu_ns.append(stamp_to_nanoseconds(stamp.sec, stamp.nanosec))
                imu_sec.append(stamp_to_seconds(stamp.sec, stamp.nanosec))
                w, a = msg.angular_velocity, msg.linear_acceleration
                gyro.append((w.x, w.y, w.z))
                accel.append((a.x, a.y, a.z))
                frame_id = frame_id or msg.header.frame_id
            elif topic == REFERENCE_TOPIC:
                q = msg.quaternion
                ref_ns.append(stamp_to_nanoseconds(msg.header.stamp.sec, msg.header.stamp.nanosec))
                ref_q.append(quaternion_from_ros((q.x, q.y, q.z, q.w)))
            else:
                mov[bag_time] = bool(msg.data)
    if not imu_ns:
        raise BagError(f"{path}: topic {imu} holds no messages")
    stamps_ns = np.asarray(imu_ns, dtype=np.int64)
    reference = ref_ns_arr = ref_q_arr = None
    if has_ref:
        ref_ns_arr = np.asarray(ref_ns, dtype=np.int64).reshape(-1)
        ref_q_arr = np.asarray(ref_q, dtype=np.float64).reshape(-1, 4)
        if has_mov:
            reference = match_exact(stamps_ns, ref_ns_arr, ref_q_arr)
        else:
            reference = interpolate_reference(stamps_ns, ref_ns_arr, ref_q_arr)
    movement = np.array([mov.get(int(t), False) for t in stamps_ns]) if has_mov else None
    stamps = np.asarray(imu_sec, dtype=np.float64)
    kind = "broad" if has_mov else "px4" if has_ref else "imu"
    return Recording(
        name=path.stem if path.is_file() else path.name,
        stamps=stamps,
        gyro=np.asarray(gyro, dtype=np.float64),
        accel=np.asarray(accel, dtype=np.float64),
        reference=reference,
        movement=movement,
        kind=kind,
        source=str(path),
        frame_id=frame_id or "imu_link",
        rate_hz=nominal_rate(stamps),
        stamps_ns=stamps_ns,
        reference_stamps_ns=ref_ns_arr,
        reference_samples=ref_q_arr,
        gyro_variance=variances[0],
        accel_variance=variances[1],
    )
