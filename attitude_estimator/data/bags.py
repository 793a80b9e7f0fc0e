"""Read rosbag2 bags (MCAP or SQLite 3) into a :class:`Recording`, ROS-free (rosbags, no rclpy).

Topics (defaults as written by :mod:`.convert`, documented in ``bags/README.md``; every one
can be chosen by name, so a user's own bag — e.g. MAVROS — works too):

* IMU, ``sensor_msgs/msg/Imu``: ``imu_topic`` if given, else ``/imu/data_raw``, else the bag's
  only Imu topic, else the only one whose name ends in ``/data_raw`` (MAVROS records both
  ``/mavros/imu/data`` and ``/mavros/imu/data_raw``); otherwise a :class:`BagError` listing
  them. Sample times are the header stamps, ``ros_convention.stamp_to_seconds(sec,
  nanosec)``, so offline results are bit-identical to the live node's.
* Reference, sensor → ENU (z-up) world: ``reference_topic`` if given, else
  ``/ground_truth/attitude``. Any type of :data:`REFERENCE_TYPES`: ``QuaternionStamped``,
  ``PoseStamped`` / ``PoseWithCovarianceStamped`` / ``TransformStamped`` (motion capture),
  ``nav_msgs/msg/Odometry``, or the orientation of an ``Imu`` (a flight controller's estimate;
  messages with ``orientation_covariance[0] = -1`` carry none and are skipped). Matched to the
  IMU samples by header stamp (:mod:`.reference`): exactly (same nanosecond) for BROAD bags,
  whose reference shares the IMU clock; otherwise interpolated by slerp between the two
  neighbouring reference samples, NaN outside the reference's time span and across gaps
  longer than ``MAX_REFERENCE_GAP`` s. The messages themselves are kept too
  (``reference_stamps_ns``, ``reference_samples``).
* ``/ground_truth/movement`` — ``std_msgs/msg/Bool`` per IMU sample (BROAD's motion phases),
  matched by bag time = IMU header stamp; absent → ``movement is None``.
* Magnetometer, ``sensor_msgs/msg/MagneticField`` (T): ``mag_topic`` if given, else
  ``/imu/mag``, else the only MagneticField topic; none → ``mag is None``. Kept at its own
  header stamps (``mag_stamps_ns``).

``kind`` (:mod:`.recording`): ``"broad"`` if the movement topic is present; else the kind the
converter stored in the bag's metadata (``custom_data`` :data:`KIND_KEY`) for its reference
topic; else for ``/ground_truth/attitude`` ``"px4"`` (an estimate, as the PX4 bags hold), for
an ``Imu`` orientation ``"estimate"``, for every other type ``"truth"`` (motion capture); no
reference → ``"imu"``. The noise variances are the diagonal of the first IMU message's
covariances (``None`` where unknown: zero or negative). Every failure is a :class:`BagError`
(a :class:`LoadError`) with a one-line message naming the bag.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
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
MAG_TOPIC = "/imu/mag"
MAG_TYPE = "sensor_msgs/msg/MagneticField"
KIND_KEY = "attitude_estimator.reference_kind"
"""``custom_data`` key of the bag metadata under which the converter stores ``Recording.kind``."""
PROGRESS_STEP = 2000  # messages between two progress callbacks


def _orientation(path: str) -> Callable[[object], object]:
    """``msg → its orientation`` (a geometry_msgs Quaternion) along the attribute ``path``."""
    names = path.split(".")

    def get(msg: object) -> object:
        for name in names:
            msg = getattr(msg, name)
        return msg

    return get


REFERENCE_TYPES: dict[str, Callable[[object], object]] = {
    REFERENCE_TYPE: _orientation("quaternion"),
    "geometry_msgs/msg/PoseStamped": _orientation("pose.orientation"),
    "geometry_msgs/msg/PoseWithCovarianceStamped": _orientation("pose.pose.orientation"),
    "geometry_msgs/msg/TransformStamped": _orientation("transform.rotation"),
    "nav_msgs/msg/Odometry": _orientation("pose.pose.orientation"),
    IMU_TYPE: _orientation("orientation"),
}
"""Message types a reference can be read from → where their orientation is."""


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

    def count(self, topics: Iterable[str]) -> int:
        """Messages on ``topics`` according to the bag's index."""
        wanted = set(topics)
        return sum(c.msgcount for c in self.reader.connections if c.topic in wanted)

    def custom_data(self) -> dict[str, str]:
        """The metadata's ``custom_data`` (empty for a bare ``.mcap`` / ``.db3`` file)."""
        try:
            return dict(self.reader.readers[0].storage.metadata.custom or {})
        except (AttributeError, IndexError, TypeError):
            return {}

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


def _absolute(topic: str) -> str:
    """A topic name as the bag stores it: with its leading ``/``."""
    return topic if topic.startswith("/") else "/" + topic


def _choose(topics: dict[str, str], path: str | Path, what: str, requested: str | None,
            types: Iterable[str]) -> str:
    """The requested topic, checked to exist and to have one of ``types``."""
    topic = _absolute(requested)
    allowed = tuple(types)
    if topic not in topics:
        names = ", ".join(sorted(topics)) or "none"
        raise BagError(f"{path}: no topic {topic} for {what} (bag has {names})")
    if topics[topic] not in allowed:
        kinds = " / ".join(t.rsplit("/", 1)[-1] for t in allowed)
        raise BagError(f"{path}: {what} topic {topic} is a {topics[topic]}, not a {kinds}")
    return topic


def imu_topic(topics: dict[str, str], path: str | Path = "", requested: str | None = None
              ) -> str:
    """The IMU topic: ``requested`` if given, else ``/imu/data_raw``, else the only Imu topic,
    else the only one ending in ``/data_raw`` (see module doc). Raises :class:`BagError`."""
    if requested:
        return _choose(topics, path, "the IMU", requested, (IMU_TYPE,))
    if topics.get(IMU_TOPIC) == IMU_TYPE:
        return IMU_TOPIC
    imu = sorted(t for t, m in topics.items() if m == IMU_TYPE)
    raw = [t for t in imu if t.endswith("/data_raw")]
    if len(imu) == 1 or len(raw) == 1:
        return imu[0] if len(imu) == 1 else raw[0]
    if not imu:
        names = ", ".join(sorted(topics)) or "none"
        raise BagError(f"{path}: no {IMU_TYPE} topic (bag has {names})")
    raise BagError(f"{path}: several Imu topics ({', '.join(imu)}): choose one with "
                   "--imu-topic")


def mag_topic(topics: dict[str, str], path: str | Path = "", requested: str | None = None
              ) -> str | None:
    """The magnetometer topic: ``requested``, else ``/imu/mag``, else the only MagneticField
    topic, else ``None``. Raises :class:`BagError` for a bad ``requested`` or several
    candidates."""
    if requested:
        return _choose(topics, path, "the magnetometer", requested, (MAG_TYPE,))
    if topics.get(MAG_TOPIC) == MAG_TYPE:
        return MAG_TOPIC
    mags = sorted(t for t, m in topics.items() if m == MAG_TYPE)
    if len(mags) > 1:
        raise BagError(f"{path}: several MagneticField topics ({', '.join(mags)}): choose one "
                       "with --mag-topic")
    return mags[0] if mags else None


def reference_topic(topics: dict[str, str], path: str | Path = "",
                    requested: str | None = None) -> str | None:
    """The reference topic: ``requested`` (any of :data:`REFERENCE_TYPES`), else
    ``/ground_truth/attitude`` if it is a QuaternionStamped, else ``None``."""
    if requested:
        return _choose(topics, path, "the reference", requested, REFERENCE_TYPES)
    return REFERENCE_TOPIC if topics.get(REFERENCE_TOPIC) == REFERENCE_TYPE else None


def _variance(covariance: object) -> np.ndarray | None:
    """(3,) diagonal of a row-major 3×3 covariance; ``None`` if any is ≤ 0 (unknown / no data)."""
    diagonal = np.asarray(covariance, dtype=np.float64)[[0, 4, 8]]
    return diagonal if np.all(diagonal > 0.0) else None


def _stamp_ns(msg: object) -> int:
    stamp = msg.header.stamp
    return stamp_to_nanoseconds(stamp.sec, stamp.nanosec)


def _kind(bag: _Bag, topics: dict[str, str], ref: str | None, has_mov: bool) -> str:
    """``Recording.kind`` of the chosen reference (see module doc)."""
    if ref is None:
        return "imu"
    if has_mov:
        return "broad"
    stored = bag.custom_data().get(KIND_KEY)
    if ref == REFERENCE_TOPIC and stored in ("broad", "truth", "px4", "estimate"):
        return "truth" if stored == "broad" else stored
    if ref == REFERENCE_TOPIC:
        return "px4"
    return "estimate" if topics[ref] == IMU_TYPE else "truth"


_pick_imu, _pick_reference, _pick_mag = imu_topic, reference_topic, mag_topic
# (load_bag's keyword arguments share these names)


def load_bag(path: str | Path, imu_topic: str | None = None,
             reference_topic: str | None = None, mag_topic: str | None = None,
             progress: Callable[[int, int], None] | None = None) -> Recording:
    """Read a bag's IMU samples, reference attitude, motion phases and magnetometer (see
    module doc).

    Args:
        path: bag folder (with ``metadata.yaml``) or a single ``.mcap`` / ``.db3`` file.
        imu_topic, reference_topic, mag_topic: topics to read (``None``: the defaults of the
            module doc); names with or without the leading ``/``.
        progress: called now and then with (messages read since its last call, messages to
            read in all).

    Raises:
        BagError: missing / corrupt / truncated bag, a chosen topic missing or of the wrong
            type, no IMU message, a reference topic without any orientation.
    """
    path = Path(path)
    with _Bag(path) as bag:
        topics = bag.topics()
        imu = _pick_imu(topics, path, imu_topic)
        ref = _pick_reference(topics, path, reference_topic)
        mag = _pick_mag(topics, path, mag_topic)
        has_mov = topics.get(MOVEMENT_TOPIC) == MOVEMENT_TYPE
        wanted = list(dict.fromkeys(
            [imu] + [ref] * (ref is not None) + [MOVEMENT_TOPIC] * has_mov
            + [mag] * (mag is not None)))
        kind = _kind(bag, topics, ref, has_mov)
        streams = _read(bag, wanted, imu, ref, mag, progress)
    imu_ns, imu_sec, gyro, accel, frame_id, variances, ref_ns, ref_q, mov, mag_ns, field = streams
    if not imu_ns:
        raise BagError(f"{path}: topic {imu} holds no messages")
    if ref is not None and not ref_ns:
        raise BagError(f"{path}: reference topic {ref} holds no orientation"
                       + (" (orientation_covariance[0] = -1 in every message)"
                          if topics[ref] == IMU_TYPE else ""))
    stamps_ns = np.asarray(imu_ns, dtype=np.int64)
    reference = ref_ns_arr = ref_q_arr = None
    if ref is not None:
        ref_ns_arr = np.asarray(ref_ns, dtype=np.int64).reshape(-1)
        ref_q_arr = np.asarray(ref_q, dtype=np.float64).reshape(-1, 4)
        if has_mov:
            reference = match_exact(stamps_ns, ref_ns_arr, ref_q_arr)
        else:
            reference = interpolate_reference(stamps_ns, ref_ns_arr, ref_q_arr)
    movement = np.array([mov.get(int(t), False) for t in stamps_ns]) if has_mov else None
    stamps = np.asarray(imu_sec, dtype=np.float64)
    notes = []
    if imu_topic is None and sum(m == IMU_TYPE for m in topics.values()) > 1:
        notes.append(f"{path}: IMU from {imu} (the bag has several Imu topics; choose with "
                     "--imu-topic)")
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
        mag=None if mag is None else np.asarray(field, dtype=np.float64).reshape(-1, 3),
        mag_stamps_ns=None if mag is None else np.asarray(mag_ns, dtype=np.int64).reshape(-1),
        reference_name="" if ref is None else f"{ref} ({topics[ref].rsplit('/', 1)[-1]})",
        warnings=tuple(notes),
    )


def _read(bag: _Bag, wanted: list[str], imu: str, ref: str | None, mag: str | None,
          progress: Callable[[int, int], None] | None) -> tuple:
    """Decode the ``wanted`` topics of an open bag into per-stream lists."""
    imu_ns, imu_sec, gyro, accel = [], [], [], []
    ref_ns, ref_q, mov, mag_ns, field = [], [], {}, [], []
    frame_id = ""
    variances = (None, None)
    orientation = REFERENCE_TYPES.get(bag.topics().get(ref, ""))
    pending, total = 0, bag.count(wanted)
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
        if topic == ref and not (msgtype == IMU_TYPE and msg.orientation_covariance[0] == -1.0):
            q = orientation(msg)
            ref_ns.append(_stamp_ns(msg))
            ref_q.append(quaternion_from_ros((q.x, q.y, q.z, q.w)))
        if topic == MOVEMENT_TOPIC:
            mov[bag_time] = bool(msg.data)
        if topic == mag:
            b = msg.magnetic_field
            mag_ns.append(_stamp_ns(msg))
            field.append((b.x, b.y, b.z))
        pending += 1
        if progress is not None and pending >= PROGRESS_STEP:
            progress(pending, total)
            pending = 0
    if progress is not None and pending:
        progress(pending, total)
    return imu_ns, imu_sec, gyro, accel, frame_id, variances, ref_ns, ref_q, mov, mag_ns, field
