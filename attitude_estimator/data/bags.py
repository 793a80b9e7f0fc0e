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
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from attitude_estimator.data.progress import StepProgress
from attitude_estimator.data.recording import LoadError, Recording, nominal_rate, one_line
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
            reason = f"corrupt, truncated or not a rosbag2 bag ({one_line(error)})"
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
            raise BagError(f"{self.path}: corrupt or truncated bag ({one_line(error)})") from None

    def decode(self, raw: bytes, msgtype: str) -> object:
        """The rosbags message object of one raw CDR message."""
        try:
            return self.reader.deserialize(raw, msgtype)
        except Exception as error:
            raise BagError(f"{self.path}: cannot decode a {msgtype} ({one_line(error)})") from None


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


@dataclass(frozen=True)
class _Choice:
    """The topics :func:`load_bag` reads (the module doc says how each is chosen)."""

    imu: str
    reference: str | None
    mag: str | None
    movement: bool
    """The bag has BROAD's motion phases (``/ground_truth/movement``, a Bool)."""

    @property
    def wanted(self) -> list[str]:
        """Every topic to read, once each: IMU, reference, movement, magnetometer."""
        return list(dict.fromkeys(
            [self.imu] + [self.reference] * (self.reference is not None)
            + [MOVEMENT_TOPIC] * self.movement + [self.mag] * (self.mag is not None)))


def _chosen_topics(topics: dict[str, str], path: Path, imu: str | None,
                   reference: str | None, mag: str | None) -> _Choice:
    """The :class:`_Choice` of a bag with ``topics`` for the requested names (``None``: the
    defaults). Raises :class:`BagError`."""
    return _Choice(imu=imu_topic(topics, path, imu),
                   reference=reference_topic(topics, path, reference),
                   mag=mag_topic(topics, path, mag),
                   movement=topics.get(MOVEMENT_TOPIC) == MOVEMENT_TYPE)


@dataclass
class _Streams:
    """What :func:`_read` decoded, per stream in bag order: the IMU samples (header stamps
    in ns and s, rate rad/s, specific force m/s², the first frame id and noise variances),
    the reference's stamps (ns) and quaternions (w, x, y, z), the motion phases by bag time
    (ns) and the magnetometer's stamps (ns) and field (T)."""

    orientation: Callable[[object], object] | None
    """Where the reference's message type keeps its orientation (:data:`REFERENCE_TYPES`)."""
    imu_ns: list[int] = field(default_factory=list)
    imu_seconds: list[float] = field(default_factory=list)
    gyro: list[tuple[float, float, float]] = field(default_factory=list)
    accel: list[tuple[float, float, float]] = field(default_factory=list)
    frame_id: str = ""
    variances: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
    reference_ns: list[int] = field(default_factory=list)
    reference_q: list[np.ndarray] = field(default_factory=list)
    movement: dict[int, bool] = field(default_factory=dict)
    mag_ns: list[int] = field(default_factory=list)
    mag_field: list[tuple[float, float, float]] = field(default_factory=list)

    def add_imu(self, msg: object) -> None:
        """One ``Imu`` sample; the first one gives the noise variances."""
        stamp = msg.header.stamp
        if not self.imu_ns:
            self.variances = (_variance(msg.angular_velocity_covariance),
                              _variance(msg.linear_acceleration_covariance))
        self.imu_ns.append(stamp_to_nanoseconds(stamp.sec, stamp.nanosec))
        self.imu_seconds.append(stamp_to_seconds(stamp.sec, stamp.nanosec))
        w, a = msg.angular_velocity, msg.linear_acceleration
        self.gyro.append((w.x, w.y, w.z))
        self.accel.append((a.x, a.y, a.z))
        self.frame_id = self.frame_id or msg.header.frame_id

    def add_reference(self, msg: object, msgtype: str) -> None:
        """One reference orientation (skipped: an ``Imu`` that carries none, REP-145)."""
        if msgtype == IMU_TYPE and msg.orientation_covariance[0] == -1.0:
            return
        q = self.orientation(msg)
        self.reference_ns.append(_stamp_ns(msg))
        self.reference_q.append(quaternion_from_ros((q.x, q.y, q.z, q.w)))

    def add_mag(self, msg: object) -> None:
        """One ``MagneticField`` sample."""
        b = msg.magnetic_field
        self.mag_ns.append(_stamp_ns(msg))
        self.mag_field.append((b.x, b.y, b.z))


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
        choice = _chosen_topics(topics, path, imu_topic, reference_topic, mag_topic)
        kind = _kind(bag, topics, choice.reference, choice.movement)
        streams = _read(bag, choice, progress)
    _check_streams(streams, choice, topics, path)
    stamps_ns = np.asarray(streams.imu_ns, dtype=np.int64)
    stamps = np.asarray(streams.imu_seconds, dtype=np.float64)
    ref_ns, ref_q = (None, None) if choice.reference is None else (
        np.asarray(streams.reference_ns, dtype=np.int64).reshape(-1),
        np.asarray(streams.reference_q, dtype=np.float64).reshape(-1, 4))
    return Recording(
        name=path.stem if path.is_file() else path.name,
        stamps=stamps,
        gyro=np.asarray(streams.gyro, dtype=np.float64),
        accel=np.asarray(streams.accel, dtype=np.float64),
        reference=_reference_at_imu(stamps_ns, ref_ns, ref_q, exact=choice.movement),
        movement=(np.array([streams.movement.get(int(t), False) for t in stamps_ns])
                  if choice.movement else None),
        kind=kind,
        source=str(path),
        frame_id=streams.frame_id or "imu_link",
        rate_hz=nominal_rate(stamps),
        stamps_ns=stamps_ns,
        reference_stamps_ns=ref_ns,
        reference_samples=ref_q,
        gyro_variance=streams.variances[0],
        accel_variance=streams.variances[1],
        mag=(None if choice.mag is None
             else np.asarray(streams.mag_field, dtype=np.float64).reshape(-1, 3)),
        mag_stamps_ns=(None if choice.mag is None
                       else np.asarray(streams.mag_ns, dtype=np.int64).reshape(-1)),
        reference_name=("" if choice.reference is None else
                        f"{choice.reference} ({topics[choice.reference].rsplit('/', 1)[-1]})"),
        warnings=_imu_note(topics, path, choice.imu, imu_topic),
    )


def _read(bag: _Bag, choice: _Choice, progress: Callable[[int, int], None] | None
          ) -> _Streams:
    """Decode the chosen topics of an open bag, in bag order; ``progress`` as for
    :func:`load_bag`."""
    streams = _Streams(REFERENCE_TYPES.get(bag.topics().get(choice.reference, "")))
    wanted = choice.wanted
    counter = StepProgress(progress, bag.count(wanted), PROGRESS_STEP)
    for topic, msgtype, bag_time, raw in bag.messages(wanted):
        msg = bag.decode(raw, msgtype)
        if topic == choice.imu:
            streams.add_imu(msg)
        if topic == choice.reference:
            streams.add_reference(msg, msgtype)
        if topic == MOVEMENT_TOPIC:
            streams.movement[bag_time] = bool(msg.data)
        if topic == choice.mag:
            streams.add_mag(msg)
        counter.advance()
    counter.finish()
    return streams


def _check_streams(streams: _Streams, choice: _Choice, topics: dict[str, str],
                   path: Path) -> None:
    """Refuse a bag whose IMU topic is empty or whose reference topic has no orientation
    (:class:`BagError`)."""
    if not streams.imu_ns:
        raise BagError(f"{path}: topic {choice.imu} holds no messages")
    if choice.reference is not None and not streams.reference_ns:
        raise BagError(f"{path}: reference topic {choice.reference} holds no orientation"
                       + (" (orientation_covariance[0] = -1 in every message)"
                          if topics[choice.reference] == IMU_TYPE else ""))


def _reference_at_imu(stamps_ns: np.ndarray, ref_ns: np.ndarray | None,
                      ref_q: np.ndarray | None, exact: bool) -> np.ndarray | None:
    """(N, 4) the reference at the IMU stamps (ns): matched exactly where it shares the IMU
    clock (``exact``: BROAD bags), else slerped (:mod:`.reference`); ``None`` without one."""
    if ref_ns is None:
        return None
    if exact:
        return match_exact(stamps_ns, ref_ns, ref_q)
    return interpolate_reference(stamps_ns, ref_ns, ref_q)


def _imu_note(topics: dict[str, str], path: Path, imu: str, requested: str | None
              ) -> tuple[str, ...]:
    """A warning when the IMU topic was picked among several ``Imu`` topics unasked."""
    if requested is None and sum(m == IMU_TYPE for m in topics.values()) > 1:
        return (f"{path}: IMU from {imu} (the bag has several Imu topics; choose with "
                "--imu-topic)",)
    return ()
