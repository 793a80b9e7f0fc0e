"""Capture the estimator's output (``/attitude``, ``imu/data``) to an estimates CSV or a bag,
and its inputs (``imu/data_raw``, ``imu/mag``) to a bag the tools read back.

Capture (needs ROS 2)::

    python -m attitude_estimator.ros.capture OUTPUT.csv [--topics attitude imu/data] [--count N]
        [--timeout T] [--wait-timeout W]

writes per message one row of the estimates CSV (:mod:`attitude_estimator.data.estimates_csv`,
exact: ``t`` = header stamp as ``sec.nanosec``, the quaternion sensor → world, core order
w, x, y, z, full precision). ``attitude`` is a ``geometry_msgs/msg/QuaternionStamped``,
``imu/data`` a ``sensor_msgs/msg/Imu`` (its orientation). With several topics the first goes to
``OUTPUT.csv``, each further one to ``OUTPUT_<topic>.csv``. An ``OUTPUT`` not ending in ``.csv``
is written as a rosbag2 MCAP bag (raw messages, bag time = receive time); only a bag takes the
inputs too: ``--topics imu/data_raw imu/mag attitude`` records a drone's IMU and magnetometer
beside the estimate, a bag that ``evaluate``, ``replay`` and ``--summarise`` read (the
estimate as ``--reference-topic /attitude``). Capture ends after
``--count`` messages on the first topic, after ``--timeout`` s without any message (once one
arrived), or on Ctrl-C / SIGTERM; with no message within ``--wait-timeout`` s it fails (exit 1).
Subscriptions are reliable if every publisher of the topic is, else best effort (as
``ros2 topic echo`` adapts), depth 100 000.

Summarise (ROS-free, :func:`attitude_estimator.evaluation.bag_summary.summarise`)::

    python -m attitude_estimator.ros.capture OUTPUT.csv --summarise BAG [--plot PNG]
        [--imu-topic T] [--reference-topic T] [--mag-topic T]

prints roll / pitch / yaw over time and the accuracy against the bag's reference (topics as
for ``evaluate``); ``--plot`` draws the error over time with the motion phases shaded and
roll / pitch (its folder must exist). Estimates that match no IMU stamp of the bag are an
error. A progress bar shows the bag being read (on a terminal).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from attitude_estimator.data.estimates_csv import EstimatesWriter
from attitude_estimator.data.loaders import add_topic_arguments, topic_options
from attitude_estimator.data.recording import LoadError
from attitude_estimator.data.ros_convention import quaternion_from_ros

QUEUE_DEPTH = 100_000  # subscription history: nothing lost while the writer catches up
TOPIC_TYPES = {"attitude": "geometry_msgs/msg/QuaternionStamped", "imu/data": "sensor_msgs/msg/Imu",
               "imu/data_raw": "sensor_msgs/msg/Imu",
               "imu/mag": "sensor_msgs/msg/MagneticField"}
"""What can be captured (relative names, remappable with ``--ros-args -r``)."""
ORIENTATION_TOPICS = ("attitude", "imu/data")
"""The topics an estimates CSV can hold (they carry an orientation)."""


class CaptureError(Exception):
    """Capture failed; one-line message."""


def _outputs(output: Path, topics: list[str]) -> list[Path]:
    """The CSV file of each topic: ``OUTPUT.csv``, then ``OUTPUT_<topic>.csv``."""
    if output.suffix != ".csv":
        return [output]
    return [output] + [
        output.with_name(f"{output.stem}_{t.strip('/').replace('/', '_')}.csv") for t in topics[1:]
    ]


def capture(output: str | Path, topics: list[str], count: int | None, timeout: float,
            wait_timeout: float) -> dict[str, int]:
    """Capture ``topics`` into ``output`` (see module doc); returns messages per topic.

    Args:
        output: CSV file, or a bag folder if it does not end in ``.csv``.
        topics: topics to subscribe to (:data:`TOPIC_TYPES`; into a CSV only
            :data:`ORIENTATION_TOPICS`).
        count: stop after this many messages on the first topic (``None``: no limit).
        timeout: stop after this long without any message once one arrived, s.
        wait_timeout: fail if no message arrived within this long, s.

    Raises:
        CaptureError: unknown topic, or no message within ``wait_timeout``.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    output = Path(output)
    types = _topic_types(output, topics)
    output.parent.mkdir(parents=True, exist_ok=True)
    stopping: list[bool] = []
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: KeyboardInterrupt
    session = _Session(output, topics, types, _Limits(count, timeout, wait_timeout))
    try:
        while not stopping:
            session.subscribe_new()
            session.executor.spin_once(timeout_sec=0.05)
            if session.finished():
                break
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
        rclpy.try_shutdown()
    return session.counts


def _topic_types(output: Path, topics: list[str]) -> dict[str, str]:
    """Topic → message type of each of ``topics``; :class:`CaptureError` for an unknown topic,
    or an input topic (no orientation) to be captured into a CSV."""
    unknown = [t for t in topics if t.strip("/") not in TOPIC_TYPES]
    if unknown:
        raise CaptureError(f"cannot capture {', '.join(unknown)} (known: {', '.join(TOPIC_TYPES)})")
    inputs = [t for t in topics if t.strip("/") not in ORIENTATION_TOPICS]
    if inputs and output.suffix == ".csv":
        raise CaptureError(f"{', '.join(inputs)} carry no orientation: capture them into a "
                           "bag (an OUTPUT not ending in .csv)")
    return {t: TOPIC_TYPES[t.strip("/")] for t in topics}


@dataclass(frozen=True)
class _Limits:
    """When a capture ends: :func:`capture`'s ``count``, ``timeout`` and ``wait_timeout``."""

    count: int | None
    timeout: float  # s
    wait_timeout: float  # s


class _Session:
    """One capture: its node and executor, a subscription per topic once the topic has a
    publisher, the sink, the messages counted per topic."""

    def __init__(self, output: Path, topics: list[str], types: dict[str, str],
                 limits: _Limits) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.topics, self.types, self.limits = topics, types, limits
        self.node = Node("attitude_capture")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.counts = {t: 0 for t in topics}
        self.sink = _BagSink(output, types) if output.suffix != ".csv" else _CsvSink(output, topics)
        self.subscribed: set[str] = set()
        self.start = time.monotonic()  # s
        self.last = 0.0  # s, time.monotonic() of the last message; 0: none yet
        self.done_at = 0.0  # s, when the first topic reached the count

    def subscribe_new(self) -> None:
        """Subscribe to every topic not subscribed yet that has publishers now: reliable if all
        of them are, else best effort (as ``ros2 topic echo`` adapts), depth QUEUE_DEPTH."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from attitude_estimator.ros.replay import message_class

        for topic in self.topics:
            if topic in self.subscribed:
                continue
            name = self.node.resolve_topic_name(topic)
            infos = self.node.get_publishers_info_by_topic(name)
            if not infos:
                continue
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE
                             if reliable else ReliabilityPolicy.BEST_EFFORT)
            cls = message_class(self.types[topic])
            self.node.create_subscription(cls, topic, self._writer(topic, cls), qos, raw=True)
            self.subscribed.add(topic)
            print(f"capture: subscribed to {name} ({'reliable' if reliable else 'best effort'})",
                  flush=True)

    def _writer(self, topic: str, cls: type) -> Callable[[bytes], None]:
        """The callback of ``topic``'s raw subscription: count, then write to the sink."""
        from rclpy.serialization import deserialize_message

        def on_message(raw: bytes) -> None:
            self.last = time.monotonic()
            self.counts[topic] += 1
            self.sink.write(topic, raw, cls, deserialize_message)

        return on_message

    def finished(self) -> bool:
        """Whether the capture is over (the module docstring); :class:`CaptureError` if no
        message came within ``wait_timeout``."""
        limits, counts, now = self.limits, self.counts, time.monotonic()
        if limits.count is not None and counts[self.topics[0]] >= limits.count:
            self.done_at = self.done_at or now  # let the other topics' last messages arrive
            if all(counts[t] >= limits.count for t in self.topics) or now - self.done_at > 1.0:
                return True
        if self.last == 0.0 and now - self.start > limits.wait_timeout:
            raise CaptureError(f"no message on {', '.join(self.topics)} within "
                               f"{limits.wait_timeout:g} s")
        return bool(self.last) and now - self.last > limits.timeout

    def close(self) -> None:
        """Close the sink, then the executor and the node."""
        self.sink.close()
        self.executor.shutdown()
        self.node.destroy_node()


class _CsvSink:
    """One estimates CSV per topic (decodes each message)."""

    def __init__(self, output: Path, topics: list[str]) -> None:
        self.writers = {t: EstimatesWriter(p)
                        for t, p in zip(topics, _outputs(output, topics), strict=True)}

    def write(self, topic: str, raw: bytes, cls: type,
              deserialize: Callable[[bytes, type], object]) -> None:
        msg = deserialize(raw, cls)
        q = msg.quaternion if hasattr(msg, "quaternion") else msg.orientation
        stamp = msg.header.stamp
        self.writers[topic].write(stamp.sec, stamp.nanosec,
                                  quaternion_from_ros((q.x, q.y, q.z, q.w)))

    def close(self) -> None:
        for writer in self.writers.values():
            writer.close()


class _BagSink:
    """A rosbag2 MCAP bag of the raw messages, bag time = receive time."""

    def __init__(self, output: Path, types: dict[str, str]) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        from attitude_estimator.data.bags import typestore

        ts = typestore()
        self.writer = Writer(output, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.conns = {t: self.writer.add_connection("/" + t.strip("/"), m, typestore=ts)
                      for t, m in types.items()}

    def write(self, topic: str, raw: bytes, cls: type,
              deserialize: Callable[[bytes, type], object]) -> None:
        self.writer.write(self.conns[topic], time.time_ns(), raw)

    def close(self) -> None:
        self.writer.close()


def main(argv: list[str] | None = None) -> int:
    """CLI: exit 0 when done, 1 with a one-line error."""
    parser = argparse.ArgumentParser(
        prog="python -m attitude_estimator.ros.capture",
        description="Capture /attitude (and imu/data) into an estimates CSV t,qw,qx,qy,qz "
                    "(or a bag), or summarise one against a bag.",
        epilog="examples:\n"
               "  python -m attitude_estimator.ros.capture out/attitude.csv --count 17143\n"
               "  python -m attitude_estimator.ros.capture out/flight --topics imu/data_raw "
               "imu/mag attitude\n"
               "  python -m attitude_estimator.ros.capture out/attitude.csv --summarise "
               "bags/broad_09_breaks_clip --plot out/attitude.png",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("output", help="CSV file (or bag folder if not ending in .csv)")
    parser.add_argument("--topics", nargs="+", default=["attitude"],
                        help=f"of {', '.join(TOPIC_TYPES)} (default: attitude; the inputs "
                             "only into a bag)")
    parser.add_argument("--count", type=int, help="stop after N messages on the first topic")
    parser.add_argument("--timeout", type=float, default=5.0,
                        help="stop after T s without messages (default 5)")
    parser.add_argument("--wait-timeout", type=float, default=60.0,
                        help="fail if no message within W s (default 60)")
    parser.add_argument("--summarise", metavar="BAG",
                        help="do not capture: summarise OUTPUT.csv against BAG")
    parser.add_argument("--plot", metavar="PNG",
                        help="with --summarise: error over time and roll/pitch figure")
    add_topic_arguments(parser)
    args = parser.parse_args(argv)
    if not args.summarise and (args.plot or args.imu_topic or args.reference_topic
                               or args.mag_topic):
        parser.error("--plot and the topic options go with --summarise BAG")
    try:
        if args.summarise:
            from attitude_estimator.data.progress import counting, progress_bar
            from attitude_estimator.evaluation.bag_summary import summarise

            with progress_bar(f"reading {args.summarise}") as bar:
                text = summarise(args.output, args.summarise, plot=args.plot,
                                 options=topic_options(args, counting(bar)))
            print(text)
            return 0
        if Path(args.output).suffix != ".csv" and Path(args.output).exists():
            raise CaptureError(f"{args.output}: exists already, not overwriting")
        counts = capture(args.output, args.topics, args.count, args.timeout, args.wait_timeout)
    except (CaptureError, LoadError) as error:
        print(f"capture: error: {error}", file=sys.stderr)
        return 1
    print("capture: " + ", ".join(f"{t}: {n}" for t, n in counts.items()) + f" -> {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
